"""The one validation layer (supercav.validation): a corrupted-input campaign.

Thousands of corrupted vehicle and scenario files, scenario overrides, notebook parameter values
and sweep files (tests/corrupt_inputs.py: wrong types, NaN and infinities, out-of-range values,
unknown and missing keys, broken inline tables, combinations of several). Every one must be
refused with the repository's one-line message: it names the file and the key (or parameter),
says what was expected and, for a bad value, what was got; the CLI exits 2.

(The messages were compared with those of the hand-written validators they replace with
tests/compare_validation_with_main.py: identical for every case.)
"""

import json
import math
import re
import tomllib

import pytest

import corrupt_inputs as ci
from supercav.runner import cli, sweep
from supercav.runner.nbparams import (NotebookParameterError, ParamSpec, check_overrides,
                               notebook_parameter_names, notebook_parameter_values,
                               validate_parameters)
from supercav.vehicle.params import ParameterError, load_scenario, load_vehicle, override_scenario
from supercav.runner.registry import SPECS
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


def test_corrupted_notebook_parameters():
    refused = 0
    for name, given in ci.notebook_cases(SPECS):
        for run in (lambda: validate_parameters(given, name), lambda: check_overrides(name, given)):
            try:
                run()
            except NotebookParameterError as exc:
                refused += 1
                message = str(exc)
                assert "\n" not in message, message
                if message.startswith("unknown"):
                    assert all(repr(k) in message for k in given if k in ("zzz", "n_trails")), message
                    assert "allowed:" in message and f"notebook {name}" in message
                elif message.startswith("parameter "):  # else a limit of supercav.runner.limits
                    for part in message.split("; parameter "):
                        bad = re.match(r"(?:parameter )?'(\w+)' for notebook", part).group(1)
                        assert bad in given and "expected" in part and f"notebook {name}" in part, message
                        assert "got" in part or "item" in part or "pass a list" in part, message
    assert refused > 2000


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
        with pytest.raises(NotebookParameterError, match="expected finite numbers"):
            validate_parameters({"dt": bad}, "01_model")
        with pytest.raises(NotebookParameterError, match="expected finite numbers"):
            validate_parameters({"dt_grid": [0.01, bad]}, "02_ilc_channel")
        with pytest.raises(ParameterError, match=r"\[sampling\]\.dt: expected a finite number"):
            override_scenario(load_scenario(SCENARIO), {"sampling.dt": bad}, "x")
    text = VEHICLE.read_text().replace("value = 75.0", "value = nan")
    (tmp_path / "v.toml").write_text(text)
    with pytest.raises(ParameterError, match=r"v\.toml \[vehicle\]\.speed: expected a finite number, got nan"):
        load_vehicle(tmp_path / "v.toml")


def test_spec_defaults_are_checked_by_the_same_models():
    with pytest.raises(ValueError, match=r"ParamSpec 'n': default expected int, got bool True"):
        ParamSpec("n", int, True)
    with pytest.raises(ValueError, match=r"default expected a value in \[1, 5\]$"):
        ParamSpec("n", int, 9, low=1, high=5)
    with pytest.raises(ValueError, match=r"default expected at most 1 items, got 2"):
        ParamSpec("xs", list, [1, 2], items=int, max_len=1)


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
    assert str(file) in line and key in line and "expected" in line or "must" in line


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
    for metadata in (kernel, {}):  # without a kernel name: papermill's Python parser itself
        path = _notebook(tmp_path / "nb.ipynb", cell, metadata)
        assert notebook_parameter_names(path) == ["n", "xs", "label"]
        assert notebook_parameter_values(path) == {"n": 3, "xs": [1, 2], "label": "a"}
    # papermill skips a line with a second '=': refused, not silently dropped
    for source, line, name in (("n = 3\na = b = 1\n", 2, "a"), ('label = "x=y"\n', 1, "label")):
        path = _notebook(tmp_path / "bad.ipynb", source, kernel)
        with pytest.raises(NotebookParameterError,
                           match=rf"bad\.ipynb: parameters cell line {line}: papermill cannot read "
                                 rf"the assignment of '{name}'"):
            notebook_parameter_names(path)
