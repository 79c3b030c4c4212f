"""supercav.studies.notebook_params: the notebooks' parameter models and their strict validation.

Unknown names, wrong types, bools for ints, NaN and infinity, bounds, list lengths and items, bad
scenario and vehicle files, trials of too many samples: each a one-line NotebookParameterError
naming the notebook, the parameter, what was expected and the value given.
"""

import math
import subprocess
import sys
import textwrap
from pathlib import Path

import pytest

from supercav.paths import repo_root
from supercav.studies.notebook_params import (MAX_NOTEBOOK_SAMPLES, NOTEBOOKS, SCRATCH_DIR, Notebook, NotebookParameterError,
                                      NotebookParams, check_parameters, notebook, validate_parameters)
from supercav.vehicle.params import MAX_DRAWS, MAX_TRIALS, ParameterError

ROOT = Path(__file__).resolve().parents[1]
SCENARIO = ROOT / "data" / "scenarios" / "default.toml"
CASE1 = notebook("04_case1")


def _refused(values, nb=CASE1):
    with pytest.raises(NotebookParameterError) as info:
        check_parameters(nb, values)
    message = str(info.value)
    assert "\n" not in message and nb.name in message, message
    return message


def test_the_ten_notebooks_in_run_order():
    assert [nb.name for nb in NOTEBOOKS] == ["01_model", "02_ilc_channel", "03_gi_solver", "04_case1", "05_case2",
                                             "06_scaling", "08_nonlinear", "10_other_plants", "11_fair_comparison", "07_claims",
                                             "09_sweeps"]
    assert {nb.name: nb.timeout_s for nb in NOTEBOOKS} == {
        "01_model": 120, "02_ilc_channel": 240, "03_gi_solver": 120, "04_case1": 180, "05_case2": 1000,
        "06_scaling": 1500, "08_nonlinear": 600.0, "10_other_plants": 150, "11_fair_comparison": 120,
        "07_claims": 120, "09_sweeps": 300}
    for nb in NOTEBOOKS:
        assert nb.path == Path(f"notebooks/{nb.name}.ipynb") and (ROOT / nb.path).is_file()
        assert nb.executed_path == f"notebooks/{nb.name}.ipynb"
        assert nb.outputs and len(set(nb.outputs)) == len(nb.outputs) and nb.description
        assert all(o.split("/")[0] in ("tables", "figures", "data", "summary_sections") for o in nb.outputs)
    assert notebook("06_scaling").timing_outputs == ("tables/scaling_cost.csv", "figures/06_cost_vs_N.png",
                                                     "notebooks/06_scaling.ipynb")
    assert len(notebook("05_case2").outputs) == 22 and "data/case1_paper.npz" in CASE1.outputs


def test_quick_values_are_todays_and_all_validate(tmp_path):
    assert {nb.name: nb.quick for nb in NOTEBOOKS} == {
        "01_model": {"step_duration": 1.0},
        "02_ilc_channel": {"n_trials": 20, "q_pitch_rate_grid": [0.01, 10.0], "dt_grid": [0.01, 0.02],
                           "map_horizon": 1.0},
        "03_gi_solver": {"gi_horizon": 0.5, "max_iter": 3000, "n_trials": 20},
        "04_case1": {"n_trials": 20, "horizon": 1.5, "figure2_trials": [0, 1, 2, 20, 200]},
        "05_case2": {"n_draws": 6, "n_trials_small": 15, "n_trials_large": 5},
        "06_scaling": {"sizes": [50, 100, 200], "n_trials": 5, "repeats": 1, "dt_values": [0.02, 0.01],
                       "dt_n_trials": 30},
        "08_nonlinear": {"n_trials": 15, "n_trials_conditions": 10, "seeds": [1], "noise_sigmas": [0.001, 0.01]},
        "10_other_plants": {"n_trials": 20, "horizon_scales": [0.5, 1.0], "stall_trials": 200,
                            "certificate_scales": [0.125, 1.0]},
        "11_fair_comparison": {},
        "07_claims": {}, "09_sweeps": {}}
    for nb in NOTEBOOKS:
        params = check_parameters(nb, {**nb.quick, "out_dir": str(tmp_path)})
        assert isinstance(params, nb.params) and params.out_dir == str(tmp_path)
        assert {k: getattr(params, k) for k in nb.quick} == nb.quick
        assert validate_parameters({}, nb.name).out_dir == SCRATCH_DIR  # the defaults validate
    CASE1.quick["figure2_trials"].append(99)  # a copy: the declaration is unchanged
    assert CASE1.quick["figure2_trials"] == [0, 1, 2, 20, 200]


def test_unknown_names_are_refused_with_the_allowed_ones():
    message = _refused({"n_trails": 3})
    assert message.startswith("unknown parameter 'n_trails' for notebook 04_case1; allowed: out_dir, ")
    assert "n_trials" in message and "horizon" in message
    assert _refused({"zzz": 1, "n_trails": 3}).startswith("unknown parameters 'zzz', 'n_trails'")


@pytest.mark.parametrize("values, expected", [
    ({"n_trials": "20"}, "parameter 'n_trials': expected a valid integer, got str '20'"),
    ({"n_trials": 20.0}, "parameter 'n_trials': expected a valid integer, got float 20.0"),
    ({"n_trials": True}, "parameter 'n_trials': expected a valid integer, got bool True"),
    ({"horizon": False}, "parameter 'horizon': expected a valid number, got bool False"),
    ({"horizon": "1.5"}, "parameter 'horizon': expected a valid number, got str '1.5'"),
    ({"implementation": "fast"}, "parameter 'implementation': expected 'auto' or 'literal', got 'fast'"),
    ({"scenario_file": 3}, "parameter 'scenario_file': expected a valid string, got int 3"),
    ({"figure2_trials": (0, 1)}, "parameter 'figure2_trials': expected a valid list, got tuple (0, 1)"),
])
def test_strict_types(values, expected):
    assert _refused(values) == f"notebook 04_case1: {expected}"


def test_an_int_is_a_float_and_the_model_is_frozen():
    params = check_parameters(CASE1, {"horizon": 2, "qd_equivalence_factors": [2, 3.5]})
    assert params.horizon == 2.0 and isinstance(params.horizon, float)
    assert params.qd_equivalence_factors == [2.0, 3.5] and isinstance(params.qd_equivalence_factors[0], float)
    with pytest.raises(ValueError, match="frozen"):
        params.n_trials = 5


@pytest.mark.parametrize("bad", [math.nan, math.inf, -math.inf])
def test_non_finite_numbers_are_refused(bad):
    assert _refused({"horizon": bad}).endswith(f"parameter 'horizon': expected a finite number, got {bad!r}")
    assert f"parameter 'qd_equivalence_factors' item 1: expected a finite number, got {bad!r}" in \
        _refused({"qd_equivalence_factors": [2.0, bad]})


def test_bounds_name_the_bound_and_the_value():
    assert _refused({"n_trials": -1}).endswith("'n_trials': expected greater than or equal to 0, got -1")
    assert _refused({"n_trials": MAX_TRIALS + 1}).endswith(
        f"'n_trials': expected less than or equal to {MAX_TRIALS}, got {MAX_TRIALS + 1}")
    assert _refused({"horizon": -0.5}).endswith("'horizon': expected greater than or equal to 0, got -0.5")
    assert _refused({"n_draws": MAX_DRAWS + 1}, notebook("05_case2")).endswith(f"got {MAX_DRAWS + 1}")
    assert _refused({"sizes": [100, 4001]}, notebook("06_scaling")).endswith(
        "'sizes' item 1: expected less than or equal to 4000, got 4001")
    assert _refused({"qd_equivalence_factors": [0.0]}).endswith(
        "'qd_equivalence_factors' item 0: expected greater than 0, got 0.0")


def test_list_lengths_and_items():
    assert _refused({"figure2_trials": []}).endswith(
        "'figure2_trials': expected a list with at least 1 item, got 0")
    assert _refused({"figure2_trials": list(range(21))}).endswith(
        "'figure2_trials': expected a list with at most 20 items, got 21")
    assert _refused({"figure2_trials": [0, 1.5]}).endswith(
        "'figure2_trials' item 1: expected a valid integer, got float 1.5")
    assert _refused({"figure2_trials": [0, "1"]}).endswith("item 1: expected a valid integer, got str '1'")
    assert _refused({"variants": ["paper", "paper"]}).endswith(
        "'variants': expected distinct items, got ['paper', 'paper']")
    assert _refused({"variants": ["exact"]}).endswith(
        "'variants' item 0: expected 'paper' or 'consistent', got 'exact'")
    assert _refused({"variants": "paper"}).endswith(
        "got str 'paper' (pass a list with papermill's -y, e.g. -y 'variants: [...]', not -p)")


def test_a_bad_scenario_file_names_the_file_and_the_key(tmp_path):
    bad = tmp_path / "bad.toml"
    bad.write_text(SCENARIO.read_text().replace("dt      = { value = 0.01,", 'dt      = { value = "fast",', 1))
    message = _refused({"scenario_file": str(bad)})
    assert message.startswith(f"notebook 04_case1: parameter 'scenario_file': {bad} [sampling].dt: expected "), message
    assert "not found" in _refused({"scenario_file": "no/such.toml"})
    # the scenario's [meta].vehicle_file is loaded too
    text = SCENARIO.read_text()
    assert 'vehicle_file = "data/' in text
    (tmp_path / "orphan.toml").write_text(text.replace('vehicle_file = "data/', 'vehicle_file = "nowhere/', 1))
    message = _refused({"scenario_file": str(tmp_path / "orphan.toml")})
    assert "nowhere/" in message and "not found" in message
    vehicle = ROOT / "data" / "vehicles" / "dzielski_kurdila.toml"
    (tmp_path / "v.toml").write_text(vehicle.read_text().replace("value = 75.0", 'value = "fast"', 1))
    message = _refused({"vehicle_file": str(tmp_path / "v.toml")}, notebook("01_model"))
    assert f"parameter 'vehicle_file': {tmp_path / 'v.toml'} [vehicle].speed: expected" in message
    assert "'sweeps_dir': expected an existing path, got 'no/such'" in \
        _refused({"sweeps_dir": "no/such"}, notebook("07_claims"))


def test_relative_paths_are_from_the_repository_root(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    assert check_parameters(CASE1, {"scenario_file": "data/scenarios/default.toml"}).scenario_file
    assert check_parameters(CASE1, {"scenario_file": str(SCENARIO)}).scenario_file == str(SCENARIO)


def test_the_scenario_cross_checks():
    # a horizon that ends before the command starts, or is no whole number of samples
    assert "(with horizon = 0.1) [sampling].horizon: expected a horizon longer than" in _refused({"horizon": 0.1})
    assert "expected a whole number of samples" in _refused({"horizon": 1.555})
    # trials of more than MAX_NOTEBOOK_SAMPLES samples (the cost of a dense N x N model)
    message = _refused({"step_duration": 20.0, "dt": 1e-4}, notebook("01_model"))
    assert f"expected trials of at most {MAX_NOTEBOOK_SAMPLES} samples" in message
    assert "step_duration / dt 0.0001 = 200000" in message
    assert "map_horizon / dt_grid 0.0001 = 30000" in _refused({"dt_grid": [0.01, 1e-4]}, notebook("02_ilc_channel"))
    assert "dt_horizon / dt_values" in _refused({"dt_values": [1e-4]}, notebook("06_scaling"))
    check_parameters(notebook("02_ilc_channel"), {"map_horizon": 5.0, "dt_grid": [0.001]})  # N = 5000
    # the Q-filter cutoff below the Nyquist frequency of the scenario's dt
    assert "parameter 'q_cutoff_hz': expected a frequency in (0, 50) Hz" in \
        _refused({"q_cutoff_hz": 50.0}, notebook("08_nonlinear"))


def test_validate_parameters_on_a_namespace():
    import os

    namespace = {"os": os, "Path": Path, "validate_parameters": validate_parameters, "print": print, "_": 1,
                 "__name__": "__main__", "n_trials": 4, "horizon": 1.5, "out_dir": "/tmp/x"}
    params = validate_parameters(namespace, "04_case1")
    assert (params.n_trials, params.horizon, params.out_dir, params.variants) == (4, 1.5, "/tmp/x",
                                                                                  ["paper", "consistent"])
    with pytest.raises(NotebookParameterError, match="^unknown parameter 'n_trails' for notebook 04_case1"):
        validate_parameters({**namespace, "n_trails": 5}, "04_case1")
    with pytest.raises(NotebookParameterError, match="^notebook 04_case1: parameter 'n_trials'"):
        validate_parameters({"n_trials": -3}, "04_case1")
    with pytest.raises(NotebookParameterError, match="unknown notebook 'nope'; known: 01_model, "):
        validate_parameters({}, "nope")


def test_a_model_of_ones_own():
    class Tiny(NotebookParams):
        n: int = 1

    assert validate_parameters({"n": 3}, Tiny).n == 3
    with pytest.raises(NotebookParameterError, match="^unknown parameter 'm' for notebook Tiny; allowed: out_dir, n"):
        validate_parameters({"m": 3}, Tiny)
    nb = Notebook("tiny", Tiny, ("tables/t.csv",), path="tests/t.ipynb")
    assert nb.path == Path("tests/t.ipynb") and nb.quick == {} and nb.timeout_s == 600.0
    assert check_parameters(nb, {}).out_dir == SCRATCH_DIR


def test_errors_show_as_one_line_in_a_notebook():
    for cls in (NotebookParameterError, ParameterError):
        assert cls("parameter 'x': expected int")._render_traceback_() == [f"{cls.__name__}: parameter 'x': expected int"]


def test_importing_nbparams_loads_no_papermill_nbclient_or_dask():
    code = textwrap.dedent("""
        import sys
        import supercav.studies.notebook_params as n
        n.validate_parameters({"n_trials": 5}, "04_case1")
        n.parameters_cell(n.notebook("05_case2").params)
        print(sorted({m.split(".")[0] for m in sys.modules} & {"papermill", "nbclient", "dask", "distributed"}))
    """)
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, cwd=repo_root(), timeout=120)
    assert out.returncode == 0 and out.stdout.strip() == "[]", out.stderr
