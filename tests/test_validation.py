"""The one validation layer (supercav.validation): a corrupted-input campaign.

Thousands of corrupted vehicle and scenario files, scenario overrides, notebook parameter values
and sweep files (tests/corrupt_inputs.py: wrong types, NaN and infinities, out-of-range values,
unknown and missing keys, broken inline tables, combinations of several). Every one must be
refused with the repository's one-line message: it names the file and the key (or parameter),
says what was expected and, for a bad value, what was got; the CLI exits 2.

The notebook parameters are pydantic models (supercav.studies.notebook_params); their campaign is built
here from each model's fields (defaults of other types, bounds crossed, NaN in lists, lists too
long, lists given as strings, unknown names).
"""

import json
import math
import random
import re
import tomllib

import pytest

import corrupt_inputs as ci
from supercav.runner import cli, sweep
from supercav.studies.notebook_params import (NOTEBOOKS, NotebookParameterError, check_parameters, notebook,
                                      parameter_names_in_cell, validate_parameters)
from supercav.vehicle.params import ParameterError, load_scenario, load_vehicle, override_scenario
from supercav.runner.sweep import SweepSpecError, load_sweep
from supercav.validation import STRICT

ROOT = ci.ROOT
VEHICLE = ROOT / "data" / "vehicles" / "dzielski_kurdila.toml"
SCENARIO = ROOT / "data" / "scenarios" / "default.toml"
SAYS_WHAT = re.compile(r"expected|unknown|missing|must|no scenario entry|not found")


def _assert_one_line(message, where):
    assert "\n" not in message, message
    assert message.startswith(str(where)), message
    assert SAYS_WHAT.search(message), message


def _names_a_key(message, keys):
    return any(re.search(rf"\b{re.escape(k)}\b", message) for k in keys)


def _bad_value(keys):
    """A value corruption (not a removed or an unknown key): the message says what was got."""
    return not any(k in ("bogus_section", "bogus_key", "aaa", "zzz", "note", "source") for k in keys)


def test_strict_configuration():
    assert STRICT["extra"] == "forbid" and STRICT["strict"] and not STRICT["allow_inf_nan"]


@pytest.mark.parametrize("path, load", [(VEHICLE, load_vehicle), (SCENARIO, load_scenario)],
                         ids=["vehicle", "scenario"])
def test_corrupted_parameter_files(tmp_path, path, load):
    cases = ci.document_cases(path)
    assert len(cases) > 500
    refused = 0
    for i, (label, doc, keys) in enumerate(cases):
        if not isinstance(doc, dict):
            continue
        try:
            text = ci.dump_toml(doc)
        except TypeError:  # None values: not expressible in TOML
            continue
        file = tmp_path / f"case{i}.toml"
        file.write_text(text)
        try:
            tomllib.loads(text)
        except tomllib.TOMLDecodeError:
            continue
        try:
            load(file)
        except ParameterError as exc:
            refused += 1
            message = str(exc)
            _assert_one_line(message, file)
            assert _names_a_key(message, keys) or "must fit in the horizon" in message \
                or "samples" in message, (label, message)
            if len(keys) <= 3 and _bad_value(keys) and keys[-1] not in ("unit",) \
                    and "missing" not in message and "unknown" not in message:
                assert "got" in message or "must" in message, (label, message)
        else:
            assert "MISSING" not in label or "note" in label, label  # nothing required was removed
    assert refused > 250


def test_corrupted_scenario_overrides():
    scenario = load_scenario(SCENARIO)
    cases = ci.override_cases(tomllib.loads(SCENARIO.read_text()))
    refused = 0
    for dotted, value in cases:
        section, _, key = dotted.partition(".")
        try:
            override_scenario(scenario, {dotted: value}, "a test", command="fit")
        except ParameterError as exc:
            refused += 1
            message = str(exc)
            _assert_one_line(message, f"{SCENARIO} (with a test)")
            assert key in message or dotted in message or "[command]" in message, message
            if "no scenario entry" not in message and "[command]" not in message:
                assert "got" in message, message
    assert refused > 250


def _notebook_cases(seed=0, n_combined=300):
    """(notebook, given parameters): corruptions of every field of every notebook, and combinations."""
    rng = random.Random(seed)
    out = []
    for nb in NOTEBOOKS:
        out += [(nb, {"no_such_param": 1}), (nb, {"n_trails": 1, "zzz": 2})]
        pools = {}
        for name, field in nb.params.model_fields.items():
            schema = nb.params.model_json_schema()["properties"][name]
            bounds = schema.get("items", schema)
            pool = [None, True, "1", 1.5, -1, [1], {"a": 1}, math.nan, math.inf, "", "[1, 2]"]
            pool += [b + d for k in ("minimum", "maximum") if k in bounds for b in [bounds[k]] for d in (-1, 1)]
            if isinstance(field.default, list):
                pool += [field.default * 30, [], field.default[:1] + [math.nan], tuple(field.default), [[1, 2]],
                         [bounds.get("maximum", 1e9) * 10]]
            pools[name] = pool
            out += [(nb, {name: v}) for v in pool]
        for _ in range(n_combined // len(NOTEBOOKS)):
            names = rng.sample(sorted(pools), min(3, len(pools)))
            out.append((nb, {name: rng.choice(pools[name]) for name in names}))
    return out


def test_corrupted_notebook_parameters():
    refused = 0
    for nb, given in _notebook_cases():
        for run in (lambda: validate_parameters(given, nb.name), lambda: check_parameters(nb, given)):
            try:
                run()
            except NotebookParameterError as exc:
                refused += 1
                message = str(exc)
                assert "\n" not in message and nb.name in message, message
                if message.startswith("unknown"):
                    assert all(repr(k) in message for k in given if k in ("zzz", "n_trails")), message
                    assert "allowed:" in message and f"notebook {nb.name}" in message
                    continue
                bad = re.match(rf"notebook {nb.name}: parameter '(\w+)'", message)
                if bad is None:  # a cross-check of the scenario: names the file, the key or the trial length
                    assert "expected" in message and ("scenario" in message or ".toml" in message), message
                    continue
                assert bad.group(1) in given, message
                assert "expected" in message and "got" in message or "parameter file not found" in message, message
    assert refused > 1500


def test_corrupted_sweep_files(tmp_path):
    refused = 0
    for f in sorted((ROOT / "data" / "sweeps").glob("*.toml"))[:4]:
        for i, (label, text, keys) in enumerate(ci.sweep_cases(f, n_combined=20)):
            file = tmp_path / f"{f.stem}_{i}.toml"
            file.write_text(text)
            try:
                load_sweep(file, root=ROOT)
            except SweepSpecError as exc:
                refused += 1
                message = str(exc)
                _assert_one_line(message, file)
                assert _names_a_key(message, keys) or "[grid]" in message or "[fixed]" in message \
                    or "[sweep]" in message, (label, message)
    assert refused > 250


def test_nan_and_inf_are_refused_everywhere(tmp_path):
    for bad in (math.nan, math.inf, -math.inf):
        with pytest.raises(NotebookParameterError, match="'dt': expected a finite number"):
            validate_parameters({"dt": bad}, "01_model")
        with pytest.raises(NotebookParameterError, match="'dt_grid' item 1: expected a finite number"):
            validate_parameters({"dt_grid": [0.01, bad]}, "02_ilc_channel")
        with pytest.raises(ParameterError, match=r"\[sampling\]\.dt: expected a finite number"):
            override_scenario(load_scenario(SCENARIO), {"sampling.dt": bad}, "x")
    text = VEHICLE.read_text().replace("value = 75.0", "value = nan")
    (tmp_path / "v.toml").write_text(text)
    with pytest.raises(ParameterError, match=r"v\.toml \[vehicle\]\.speed: expected a finite number, got nan"):
        load_vehicle(tmp_path / "v.toml")


def _one_error_line(err):
    lines = [line for line in err.splitlines() if line.strip()]
    assert len(lines) == 1, err
    return lines[0]


@pytest.mark.parametrize("old, new, key", [
    ("value = 75.0", 'value = "fast"', "speed"),
    ("value = 75.0", "value = inf", "speed"),
    ("value = 75.0", "value = 1e9", "speed"),
    ('unit = "m/s"', 'unit = "km/h"', "speed"),
    ("[vehicle]", "[vehicle]\nwingspan = 1.0", "wingspan"),
])
def test_cli_model_bad_vehicle_exits_2(tmp_path, capsys, old, new, key):
    file = tmp_path / "vehicle.toml"
    file.write_text(VEHICLE.read_text().replace(old, new, 1))
    assert cli.main(["model", "--params", str(file), "--variant", "paper"]) == 2
    line = _one_error_line(capsys.readouterr().err)
    assert str(file) in line and key in line and ("expected" in line or "must" in line)


@pytest.mark.parametrize("old, new, key", [
    ("seed          = 20261213", "seed = -1", "seed"),
    ("seed          = 20261213", "seed = 1.5", "seed"),
    ("replicates    = 200", "replicates = 200\nworkers = 3", "workers"),
    ('reason = "both model variants"', 'reason = ""', "reason"),
    ('values = ["paper", "consistent"]', 'values = ["paper", "paper"]', "values"),
    ("value = 0.0015", "value = nan", "dt"),
])
def test_cli_sweep_bad_file_exits_2(tmp_path, capsys, old, new, key):
    file = tmp_path / "sweep.toml"
    text = (ROOT / "data" / "sweeps" / "case2_n2000.toml").read_text()
    assert old in text
    file.write_text(text.replace(old, new, 1))
    assert sweep.main([str(file), "--out", str(tmp_path / "out")]) == 2
    line = _one_error_line(capsys.readouterr().err)
    assert str(file) in line and key in line and "expected" in line, line
    assert not (tmp_path / "out").exists()


def _notebook(path, source, metadata):
    path.write_text(json.dumps({"cells": [{"id": "p", "cell_type": "code", "execution_count": None,
                                           "metadata": {"tags": ["parameters"]}, "outputs": [],
                                           "source": source}],
                                "metadata": metadata, "nbformat": 4, "nbformat_minor": 5}))
    return path


def test_parameters_cell_is_read_by_papermill(tmp_path):
    kernel = {"kernelspec": {"name": "python3", "language": "python"}}
    cell = 'n: int = 3  # trials\nxs = [1,\n      2]\nlabel = "a"\n'
    assert parameter_names_in_cell(_notebook(tmp_path / "nb.ipynb", cell, kernel)) == ["n", "xs", "label"]
    with pytest.raises(NotebookParameterError, match=r"nb\.ipynb: cannot read its parameters cell"):
        parameter_names_in_cell(_notebook(tmp_path / "nb.ipynb", cell, {}))  # no kernel language
    (tmp_path / "junk.ipynb").write_text("{not json")
    with pytest.raises(NotebookParameterError, match=r"junk\.ipynb: cannot read its parameters cell"):
        parameter_names_in_cell(tmp_path / "junk.ipynb")
    assert notebook("04_case1").params.model_fields["n_trials"].default == 0  # 0: the scenario's [ilc] n_trials


# ------------------------------------------------------------------------ the one vocabulary of checks
def test_the_checks_say_what_they_expect_and_pass_what_they_allow():
    from supercav.validation import (at_least, each, greater_than, integer_in, interval, less_than, non_empty,
                                     non_zero, one_of, plausible, positive)

    assert positive(1e-300) is None and positive(0) == "a value > 0" and greater_than(2)(2) == "a value > 2"
    assert at_least(0)(0) is None and at_least(0)(-1e-300) == "a value >= 0"
    assert less_than(0, "aft of the CG")(0) == "a value < 0 (aft of the CG)" and less_than(0)(-1) is None
    assert [interval(0, 1, b)(x) is None for b in ("()", "(]", "[]") for x in (0, 1)] == \
        [False, False, False, True, True, True]
    assert interval(0, 10, "(]")(11) == "a value in (0, 10]"
    assert interval(1, 5000, what="an integer")(0) == "an integer in [1, 5000]"
    assert integer_in(1, 5000, "a trial costs time")(0) == "an integer >= 1"  # the lower bound first
    assert integer_in(1, 5000, "a trial costs time")(5001) == "an integer in [1, 5000] (a trial costs time)"
    assert integer_in(1, 5000)(5000) is None
    rho = plausible(950.0, 1100.0, "kg/m^3", "liquid water", positive)
    assert rho(-1.0) == "a value > 0" and rho(1000.0) is None
    assert rho(1200.0) == "a plausible value in [950, 1100] kg/m^3 (liquid water)"
    assert plausible(1e-3, 1e3, "-", "why", non_zero(), magnitude=True)(-5e3) == \
        "a plausible |value| in [0.001, 1000] (why)"
    assert non_zero("sign-definite", "number")(0.0) == "a non-zero number (sign-definite)"
    assert one_of("zero", "identity")("one") == "one of 'zero', 'identity'" and non_empty()(" ") == "a non-empty string"
    scales = each(interval(1e-3, 1e3, what="values"), name_bad=True, first=each(positive, "values all > 0"))
    assert scales([1.0, -2.0]) == "values all > 0" and scales([1.0, 5e3]) == "values in [0.001, 1000]; 5000.0 is not"
    assert scales([1.0, 2.0]) is None


def test_the_annotated_types_carry_their_reason_and_refuse_with_it():
    from supercav.validation import (CHECK, Fraction, PositiveNumber, Text, adapter, errors, model, one_line,
                                     ValidationError)

    doc = model("doc", {"dt": PositiveNumber, "mu": Fraction, "name": Text})
    schema = doc.model_json_schema()["properties"]
    assert (schema["dt"]["description"], schema["mu"]["description"], schema["name"]["description"]) == \
        ("a value > 0", "a value in (0, 1)", "a non-empty string")
    two = adapter(PositiveNumber).validate_python(2)
    assert two == 2.0 and isinstance(two, float)
    for bad, line in [({"dt": -1.0, "mu": 0.5, "name": "x"}, "f [dt]: expected a value > 0, got -1.0"),
                      ({"dt": 1.0, "mu": 1.0, "name": "x"}, "f [mu]: expected a value in (0, 1), got 1.0"),
                      ({"dt": "1", "mu": 0.5, "name": "x"}, "f [dt]: expected a valid number, got str '1'"),
                      ({"dt": 1.0, "mu": math.nan, "name": "x"}, "f [mu]: expected a finite number, got nan"),
                      ({"dt": 1.0, "mu": 0.5, "name": " "}, "f [name]: expected a non-empty string, got ' '"),
                      ({"dt": 1.0, "mu": 0.5}, "f [name]: missing key; expected the keys: dt, mu, name"),
                      ({"dt": 1.0, "mu": 0.5, "name": "x", "zz": 1}, "f [zz]: unknown key; expected the keys: "
                                                                     "dt, mu, name")]:
        with pytest.raises(ValidationError) as exc:
            doc.model_validate(bad)
        issue = errors(exc.value)[0]
        keys = list(doc.model_fields) if issue.extra or issue.missing else None
        assert one_line(issue, f"f [{issue.loc[0]}]", keys=keys) == line
        assert issue.type == CHECK or "expected a value" not in line


def test_place_names_the_file_the_section_and_the_key():
    """``FILE [section].key``: an entry's value by its key, its other fields and list items after it."""
    from supercav.validation import Issue, place

    def at(*loc, kind="check"):
        return place("f.toml", Issue(tuple(loc), kind, None, {}))

    assert at() == "f.toml" and at("meta") == "f.toml [meta]" and at("meta", "name") == "f.toml [meta].name"
    assert at("vehicle", "speed", "value") == "f.toml [vehicle].speed"  # the value is the key's
    assert at("vehicle", "speed", "unit") == "f.toml [vehicle].speed.unit"
    assert at("ilc", "qd_scales", "value", 2) == "f.toml [ilc].qd_scales[2]"
    assert at("vehicle", "speed", "value", kind="missing") == "f.toml [vehicle].speed.value"  # which key is missing
    assert at("grid", "dt", "values", 1) == "f.toml [grid].dt.values[1]"
    assert place("f.toml", Issue((1,), "check", None, {}), prefix=("ilc", "qd_scales")) == "f.toml [ilc].qd_scales[1]"


def test_problem_reports_the_first_issue_in_file_order_with_the_keys_of_its_table():
    from supercav.validation import (PositiveNumber, ValidationError, entry, file_order, errors, keys_at, model,
                                     problem, table)

    inner = model("inner", {"dt": entry("s", PositiveNumber), "n": int})
    doc = model("doc", {"a": table(inner, "a table of parameters"), "b": int})
    assert keys_at(doc, ("zz",)) == ["a", "b"] and keys_at(doc, ("a", "zz")) == ["dt", "n"]
    assert keys_at(doc, ("a", "dt", "zz")) == ["value", "unit", "source", "note"] and keys_at(doc, ("b", "c")) is None
    cases = [  # (document, the one line): the issue met first reading the document from the top
        ({"b": "x", "a": {"n": 1, "dt": {"value": -1.0, "unit": "s", "source": "x"}}}, "f [b]: expected a valid integer, got str 'x'"),
        ({"a": {"n": 1.5, "dt": {"value": -1.0, "unit": "s", "source": "x"}}, "b": 1}, "f [a].n: expected a valid integer, got float 1.5"),
        ({"a": {"dt": {"value": -1.0, "unit": "ms", "source": ""}, "n": 1}, "b": 1}, "f [a].dt: expected a value > 0, got -1.0"),
        ({"a": {"dt": {"unit": "ms", "value": 1.0, "source": "x"}, "n": 1}, "b": 1}, "f [a].dt.unit: expected 's', got 'ms'"),
        ({"a": {"dt": {"value": 1.0, "unit": "s", "source": " "}, "n": 1}, "b": 1},
         "f [a].dt.source: expected a non-empty string (a citation, 'derived: how' or 'chosen: why'), got ' '"),
        ({"a": {"zz": 1, "dt": 2.0}, "b": 1},
         "f [a].zz: unknown key; expected the keys: dt, n"),  # before the bad entry after it, and the missing n
        ({"a": {"dt": 2.0}, "b": 1},
         'f [a].dt: expected an inline table { value = ..., unit = "s", source = "..." }, got float 2.0'),
        ({"a": {"n": 1}, "b": 1}, "f [a].dt: missing key; expected the keys: dt, n"),
        ({"a": [1]}, "f [a]: expected a table of parameters, got list [1]"),
        ({"zz": 1, "b": 1}, "f [zz]: unknown section; expected the sections: a, b"),  # before the missing [a]
        ({"b": 1}, "f [a]: missing section; expected the sections: a, b"),
    ]
    for raw, line in cases:
        with pytest.raises(ValidationError) as exc:
            doc.model_validate(raw)
        assert problem(exc.value, "f", doc, raw) == line, raw
        assert min(errors(exc.value), key=file_order(raw)).loc[0] == line.split("[")[1].split("]")[0]
    with pytest.raises(ValidationError) as exc:  # without the document: pydantic's order (declared fields first)
        doc.model_validate({"b": "x", "a": {"n": 1.5, "dt": 1.0}})
    assert problem(exc.value, "f").startswith("f [a].dt: expected an inline table")
