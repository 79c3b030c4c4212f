"""Corrupted inputs for the validation campaign (tests/test_validation.py).

Deterministic generators of bad vehicle and scenario documents, scenario overrides, notebook
parameter values and sweep files: wrong types, NaN and infinities, out-of-range values,
unknown and missing keys, broken inline tables, and random combinations of several of them
(so the order in which problems are reported is exercised too). Each case carries what it
corrupted (``keys``), so a test can check that the message names it.
"""

from __future__ import annotations

import copy
import json
import math
import random
import tomllib
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
NAN, INF = float("nan"), float("inf")

NUMBER_VALUES = ["1.0", True, NAN, INF, -INF, 0, -1, 0.0, 1e9, -1e9, [1.0], {}, 3, 1e-300, None]
INT_VALUES = [1.5, True, "3", 0, -1, 10 ** 6, 2 ** 63, NAN, [1], None]
STR_VALUES = [1, True, "", " ", "bogus", ["a"], NAN, None]
LIST_VALUES = [[], [1, "a"], [NAN], [0.0], [1e9], "x", 1.0, [True], (1.0, 2.0), [1.0, INF, "b"], None]
class _Missing:
    def __repr__(self):
        return "MISSING"


MISSING = _Missing()  # a key removed


def _values_like(value):
    if isinstance(value, bool):
        return [1, "true", NAN, None]
    if isinstance(value, int):
        return INT_VALUES
    if isinstance(value, float):
        return NUMBER_VALUES
    if isinstance(value, str):
        return STR_VALUES
    if isinstance(value, list):
        return LIST_VALUES
    return NUMBER_VALUES


def _set(doc, path, value):
    target = doc
    for part in path[:-1]:
        if not isinstance(target, dict):
            return
        target = target.setdefault(part, {})
    if not isinstance(target, dict):
        return
    if value is MISSING:
        target.pop(path[-1], None)
    elif value is not None:
        target[path[-1]] = value


def _toml_mutations(doc):
    """Single corruptions of a parsed vehicle or scenario file: (path, value) pairs."""
    out = [((), "not a document"), (("bogus_section",), {"x": 1})]
    for section, table in doc.items():
        out += [((section,), 1), ((section,), MISSING), ((section, "bogus_key"), 1.0),
                ((section, "aaa"), 1)]
        for key, entry in table.items():
            out.append(((section, key), MISSING))
            if isinstance(entry, dict):
                out += [((section, key), 1.5), ((section, key, "unit"), "kg"),
                        ((section, key, "unit"), 1), ((section, key, "source"), ""),
                        ((section, key, "source"), 2), ((section, key, "source"), " "),
                        ((section, key, "note"), 3), ((section, key, "zzz"), "x"),
                        ((section, key, "value"), MISSING), ((section, key, "unit"), MISSING),
                        ((section, key, "source"), MISSING)]
                out += [((section, key, "value"), v) for v in _values_like(entry["value"])]
            else:
                out += [((section, key), v) for v in _values_like(entry)]
    return out


def _apply(doc, mutations):
    doc = copy.deepcopy(doc)
    for path, value in mutations:
        if path == ():
            return value
        _set(doc, path, value)
    return doc


def document_cases(path, n_combined=300, seed=0):
    """(label, raw document, keys) for one TOML file: each single corruption, then combinations."""
    doc = tomllib.loads(Path(path).read_text())
    single = _toml_mutations(doc)
    rng = random.Random(seed)
    cases = [(f"{p}={v!r}", _apply(doc, [(p, v)]), [str(k) for k in p]) for p, v in single]
    for _ in range(n_combined):
        picked = rng.sample([m for m in single if m[0] != ()], 3)
        cases.append((" & ".join(f"{p}={v!r}" for p, v in picked), _apply(doc, picked),
                      [str(k) for p, _ in picked for k in p]))
    return cases


def override_cases(scenario_doc):
    """(dotted key, value) overrides of every scenario entry, and unknown entries."""
    out = [("sampling.bogus", 1.0), ("nosuch.dt", 1.0)]
    for section, table in scenario_doc.items():
        if section == "meta":
            continue
        for key, entry in table.items():
            value = entry["value"] if isinstance(entry, dict) else entry
            out += [(f"{section}.{key}", v) for v in _values_like(value) if v is not None]
    return out


def notebook_cases(specs, seed=0, n_combined=400):
    """(spec name, given parameters) for the registered notebook specs."""
    rng = random.Random(seed)
    out = []
    for name, params in specs.items():
        out.append((name, {"no_such_param": 1}))
        out.append((name, {"n_trails": 1, "zzz": 2}))
        for spec in params:
            pool = _values_like(spec.default) + [spec.low, spec.high]
            if spec.low is not None:
                pool += [spec.low - 1, spec.low - 0.5, [spec.low - 1]]
            if spec.high is not None:
                pool += [spec.high + 1, spec.high * 10 + 1, [spec.high + 1]]
            if isinstance(spec.default, list):
                pool += [spec.default * 30, list(spec.default[:1]) + [NAN], tuple(spec.default),
                         [{"a": NAN}], [[1, 2]], "[1, 2]"]
            out += [(name, {spec.name: v}) for v in pool if v is not None]
        names = [spec.name for spec in params]
        for _ in range(n_combined // len(specs)):
            given = {}
            for param in rng.sample(names, min(3, len(names))):
                spec = next(s for s in params if s.name == param)
                given[param] = rng.choice([v for v in _values_like(spec.default) if v is not None])
            out.append((name, given))
    return out


def _toml_value(value):
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, float):
        return "nan" if math.isnan(value) else ("inf" if value > 0 else "-inf") if math.isinf(value) \
            else repr(value)
    if isinstance(value, int):
        return str(value)
    if isinstance(value, str):
        return json.dumps(value)
    if isinstance(value, (list, tuple)):
        return "[" + ", ".join(_toml_value(v) for v in value) + "]"
    if isinstance(value, dict):
        return "{ " + ", ".join(f"{k} = {_toml_value(v)}" for k, v in value.items()) + " }"
    raise TypeError(value)


def dump_toml(doc):
    """A TOML text of a document of tables (values: scalars, lists, inline tables)."""
    lines = []
    for section, table in doc.items():
        if not isinstance(table, dict):
            lines.append(f"{section} = {_toml_value(table)}")
            continue
        lines.append(f"[{section}]")
        lines += [f"{key} = {_toml_value(value)}" for key, value in table.items()]
    return "\n".join(lines) + "\n"


def sweep_cases(path, n_combined=60, seed=0):
    """(label, TOML text, keys) corruptions of a sweep file."""
    doc = tomllib.loads(Path(path).read_text())
    doc.setdefault("grid", {})
    doc.setdefault("fixed", {})
    single = [(("bogus",), {"a": 1}), (("sweep",), MISSING), (("sweep", "extra"), 1),
              (("grid",), 3), (("grid", "no_param"), {"values": [1], "reason": "r"}),
              (("fixed", "no_param"), {"value": 1, "reason": "r"})]
    for key, value in doc["sweep"].items():
        single.append((("sweep", key), MISSING))
        single += [(("sweep", key), v) for v in _values_like(value) if v is not None and not (
            isinstance(v, float) and not math.isfinite(v))]  # TOML cannot say nan in a str key
        if key in ("name", "description", "scenario_file"):
            single += [(("sweep", key), "  "), (("sweep", key), "a b")]
    single += [(("sweep", "seed"), -5), (("sweep", "replicates"), 0), (("sweep", "task"), "nope"),
               (("sweep", "scenario_file"), "data/scenarios/none.toml")]
    for section in ("grid", "fixed"):
        vkey = "values" if section == "grid" else "value"
        for key, entry in doc[section].items():
            base = (section, key)
            single += [(base, 1), (base + ("reason",), ""), (base + ("reason",), 3),
                       (base + ("reason",), MISSING), (base + (vkey,), MISSING),
                       (base + ("zzz",), 1), (base + ("unit",), "furlong"),
                       (base + ("unit",), MISSING), (base + ("unit",), 2)]
            sample = entry[vkey][0] if section == "grid" else entry[vkey]
            for v in _values_like(sample):
                if v is None:
                    continue
                single.append((base + (vkey,), [v, v] if section == "grid" else v))
                if section == "grid":
                    single.append((base + (vkey,), [sample, v]))
            if section == "grid":
                single += [(base + (vkey,), []), (base + (vkey,), sample),
                           (base + (vkey,), [sample, sample])]
    rng = random.Random(seed)
    cases = [(f"{p}={v!r}", _apply(doc, [(p, v)]), [str(k) for k in p]) for p, v in single]
    for _ in range(n_combined):
        picked = rng.sample(single, 2)
        cases.append((" & ".join(f"{p}={v!r}" for p, v in picked), _apply(doc, picked),
                      [str(k) for p, _ in picked for k in p]))
    out = []
    for label, case, keys in cases:
        try:
            text = dump_toml(case)
        except TypeError:
            continue
        out.append((label, text, keys))
    return out
