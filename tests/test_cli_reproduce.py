"""Tests for the ``python -m supercav`` command line."""

import json
import subprocess
import sys
import types
from pathlib import Path

import pytest

from supercav.runner import cli

REPO = Path(__file__).resolve().parent.parent


def test_reproduce_only_unknown_name_exits_2():
    result = subprocess.run(
        [sys.executable, "-m", "supercav", "reproduce", "--only", "nosuch"],
        cwd=REPO,
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert result.returncode == 2, result.stderr
    assert "unknown notebook 'nosuch'" in result.stderr
    assert "Traceback" not in result.stderr


def test_reproduce_help_is_forwarded(capsys):
    assert cli.main(["reproduce", "--help"]) == 0
    out = capsys.readouterr().out
    assert "python -m supercav reproduce" in out and "--only" in out and "--quick" in out


def test_unknown_command_exits_2(capsys):
    assert cli.main(["nosuch"]) == 2
    assert "invalid choice" in capsys.readouterr().err


DESCRIPTION = {
    "variant": "paper",
    "trim": {"alpha": 0.0123456789, "delta_f": -0.5},
    "A": [[-1.5, 2.0], [0.25, -3.0]],
    "poles": [-1.0, -2.5],
    "zeros": {"channel_0": [], "channel_1": [0.5]},
}


@pytest.fixture
def fake_model(monkeypatch):
    calls = []

    def describe_model(params_path, variant):
        calls.append((params_path, variant))
        if params_path == "bad.toml":
            raise ValueError("bad.toml: key 'vehicle.mass' expected a positive number, got -1")
        if params_path == "missing.toml":
            raise FileNotFoundError("missing.toml")
        return DESCRIPTION

    module = types.ModuleType("supercav.vehicle.model")
    module.describe_model = describe_model
    monkeypatch.setitem(sys.modules, "supercav.vehicle.model", module)
    return calls


def test_model_json(fake_model, capsys):
    assert cli.main(["model", "--params", "v.toml", "--variant", "paper", "--json"]) == 0
    assert json.loads(capsys.readouterr().out) == DESCRIPTION
    assert fake_model == [("v.toml", "paper")]


def test_model_text_keeps_key_order_and_matrix_rows(fake_model, capsys):
    assert cli.main(["model", "--params", "v.toml", "--variant", "consistent"]) == 0
    lines = capsys.readouterr().out.splitlines()
    assert lines == [
        "variant: paper",
        "trim:",
        "  alpha: 0.0123457",
        "  delta_f: -0.5",
        "A:",
        "  [-1.5     2]",
        "  [0.25    -3]",
        "poles: [-1, -2.5]",
        "zeros:",
        "  channel_0: []",
        "  channel_1: [0.5]",
    ]


@pytest.mark.parametrize("params", ["bad.toml", "missing.toml"])
def test_model_errors_are_one_line_exit_2(fake_model, capsys, params):
    assert cli.main(["model", "--params", params, "--variant", "paper"]) == 2
    err = capsys.readouterr().err
    assert err.startswith("error: ") and err.count("\n") == 1 and params in err


def test_model_bad_variant_exits_2(fake_model, capsys):
    assert cli.main(["model", "--params", "v.toml", "--variant", "other"]) == 2
    assert fake_model == []


def test_bench_forwards_arguments(monkeypatch):
    received = []
    module = types.ModuleType("supercav.runner.bench")
    module.main = lambda argv: received.append(argv) or 0
    monkeypatch.setitem(sys.modules, "supercav.runner.bench", module)
    assert cli.main(["bench", "--trials", "3", "-h"]) == 0
    assert received == [["--trials", "3", "-h"]]
