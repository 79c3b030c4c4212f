"""``python -m supercav model``: output, and bad input (exit 2, one line, no traceback)."""

import contextlib
import io
import json
import re
import subprocess
import sys
import types

import pytest

from conftest import ROOT, VEHICLE_FILE


def run_cli(*args):
    """``python -m supercav ARGS`` in this process (an uncaught exception fails the test)."""
    from supercav.runner.cli import main

    out, err = io.StringIO(), io.StringIO()
    with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
        code = main(list(args))
    return types.SimpleNamespace(returncode=code, stdout=out.getvalue(), stderr=err.getvalue())


@pytest.mark.parametrize("variant,fin_nmp", [("paper", True), ("consistent", False)])
def test_model_json(variant, fin_nmp):
    p = run_cli("model", "--params", str(VEHICLE_FILE), "--variant", variant, "--json")
    assert p.returncode == 0, p.stderr
    d = json.loads(p.stdout)
    assert d["variant"] == variant
    assert len(d["A"]) == 2 and len(d["B"][0]) == 2 and d["C"] == [[0.0, 1.0]]
    assert d["channels"]["fin"]["nonminimum_phase"] is fin_nmp
    assert d["trim"]["residual"] < 1e-10


def test_model_text():
    p = run_cli("model", "--params", str(VEHICLE_FILE), "--variant", "paper")
    assert p.returncode == 0
    for word in ("trim", "A:", "B:", "C:", "poles", "zeros"):
        assert word in p.stdout


def _mutated(tmp_path, old, new):
    text = VEHICLE_FILE.read_text()
    assert re.search(old, text, flags=re.M)
    path = tmp_path / "bad.toml"
    path.write_text(re.sub(old, new, text, flags=re.M))
    return path


BAD = [
    ("missing key", r"^speed .*$", "", r"\[vehicle\]\.speed: missing key; expected the keys: water_density, speed, "),
    ("unknown key", r"^\[vehicle\]$", '[vehicle]\nwingspan = { value = 1.0, unit = "m", source = "x" }', r"\[vehicle\]\.wingspan: unknown key; expected the keys: water_density, speed, "),
    ("wrong type", r"^mass .*$", 'mass = { value = "22", unit = "kg", source = "x" }', r"\[vehicle\]\.mass: expected a valid number, got str '22'$"),
    ("non-finite", r"^mass .*$", 'mass = { value = nan, unit = "kg", source = "x" }', r"mass: expected a finite number"),
    ("non-positive mass", r"^mass .*$", 'mass = { value = -1.0, unit = "kg", source = "x" }', r"mass: expected a value > 0"),
    ("non-positive length", r"^vehicle_length .*$", 'vehicle_length = { value = 0.0, unit = "m", source = "x" }', r"vehicle_length: expected a value > 0"),
    ("non-positive speed", r"^speed .*$", 'speed = { value = 0.0, unit = "m/s", source = "x" }', r"speed: expected a value > 0"),
    ("non-positive inertia", r"^pitch_inertia .*$", 'pitch_inertia = { value = 0.0, unit = "kg m^2", source = "x" }', r"pitch_inertia: expected a value > 0"),
]


@pytest.mark.parametrize("label,old,new,pattern", BAD, ids=[b[0] for b in BAD])
def test_model_bad_parameter_file(tmp_path, label, old, new, pattern):
    path = _mutated(tmp_path, old, new)
    p = run_cli("model", "--params", str(path), "--variant", "paper")
    assert p.returncode == 2
    assert "Traceback" not in p.stderr
    lines = [ln for ln in p.stderr.splitlines() if ln.strip()]
    assert len(lines) == 1, p.stderr
    assert re.search(pattern, lines[0]) and str(path) in lines[0]


def test_model_missing_file(tmp_path):  # the real command: one line, no traceback
    p = subprocess.run([sys.executable, "-m", "supercav", "model", "--params", str(tmp_path / "none.toml"),
                        "--variant", "paper"], cwd=ROOT, capture_output=True, text=True, timeout=120)
    assert p.returncode == 2 and "not found" in p.stderr and "Traceback" not in p.stderr


def test_version_and_help_texts(capsys):
    from supercav import __version__
    from supercav.runner.cli import main
    assert main(["--version"]) == 0
    assert capsys.readouterr().out.strip() == f"supercav-ilc {__version__}"
    assert main(["-h"]) == 0
    assert "130" in capsys.readouterr().out
    assert main(["model", "-h"]) == 0
    text = capsys.readouterr().out
    assert "poles and zeros" in text and "Jacobian of the printed nonlinear" in text


def test_relative_params_resolve_against_the_repository_root(tmp_path, monkeypatch, capsys):
    from supercav.runner.cli import main
    monkeypatch.chdir(tmp_path)  # not the repository root
    assert main(["model", "--params", "data/vehicles/dzielski_kurdila.toml", "--variant", "paper"]) == 0
    assert "parameter_file: data/vehicles/dzielski_kurdila.toml" in capsys.readouterr().out
    assert main(["model", "--params", "data/vehicles/nope.toml", "--variant", "paper"]) == 2
    err = capsys.readouterr().err
    assert f"looked in {tmp_path}" in err and "repository root" in err
