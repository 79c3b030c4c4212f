"""The notebooks' one-line set-up (supercav.studies.notebook) and notebook 05's run-and-plot function."""

import ast
import dataclasses
import subprocess
import sys
import types
from pathlib import Path

import matplotlib
import numpy as np
import pandas as pd
import pytest

from conftest import ROOT
from supercav.ilc.trials import run_trials
from supercav.paths import repo_root
from supercav.report import plots
from supercav.report.figures import DETERMINISTIC_RC
from supercav.studies.experiments import (CASE2_CHECKPOINTS, DeltaCase, adaptive_from_scenario, convergence_summary,
                                          delta_generator, problem_with_true_plant, proposition1_check, random_delta,
                                          run_uncertainty_cases, uncertainty_draws)
from supercav.studies.notebook import NotebookContext, notebook_context
from supercav.vehicle.params import ParameterError, load_scenario, load_vehicle
from supercav.vehicle.scenario import build_vehicle_ilc, trial_peaks

SCENARIO = "data/scenarios/default.toml"
NOTEBOOK_SOURCES = sorted((ROOT / "notebooks").glob("[0-9][0-9]_*.py"))


@pytest.fixture(autouse=True)
def _restore_rcparams():
    """notebook_context applies the figure style globally; give the other tests theirs back."""
    with matplotlib.rc_context():
        yield


# --------------------------------------------------------------------------------------
# notebook_context
# --------------------------------------------------------------------------------------
def test_context_loads_what_loading_directly_gives(tmp_path):
    ctx = notebook_context(types.SimpleNamespace(scenario_file=SCENARIO, out_dir=str(tmp_path / "out")))
    scenario = load_scenario(ROOT / SCENARIO)
    assert isinstance(ctx, NotebookContext)
    assert ctx.root == repo_root() == ROOT
    assert ctx.scenario == scenario
    assert ctx.vehicle == load_vehicle(scenario.vehicle_path(ROOT))
    assert ctx.sweeps is None
    with pytest.raises(dataclasses.FrozenInstanceError):
        ctx.scenario = None


def test_context_creates_the_output_folders_under_out_dir(tmp_path):
    out = tmp_path / "nested" / "out"
    ctx = notebook_context(types.SimpleNamespace(out_dir=str(out)))
    assert ctx.out["root"] == out
    for name in ("tables", "figures", "data", "summary_sections"):
        assert ctx.out[name] == out / name and (out / name).is_dir()
    assert sorted(p.name for p in out.iterdir()) == ["data", "figures", "summary_sections", "tables"]
    assert ctx.scenario is None and ctx.vehicle is None and ctx.sweeps is None


def test_relative_out_dir_is_under_the_given_root(tmp_path):
    ctx = notebook_context(types.SimpleNamespace(out_dir="scratch_ctx"), root=tmp_path)
    assert ctx.root == tmp_path and (tmp_path / "scratch_ctx" / "figures").is_dir()


def test_vehicle_file_parameter_wins_over_the_scenarios_vehicle(tmp_path):
    text = (ROOT / "data/vehicles/dzielski_kurdila.toml").read_text(encoding="utf-8")
    other = tmp_path / "other.toml"
    other.write_text(text.replace('name = "dzielski_kurdila"', 'name = "other_vehicle"', 1), encoding="utf-8")
    params = types.SimpleNamespace(scenario_file=SCENARIO, vehicle_file=str(other), out_dir=str(tmp_path / "out"))
    ctx = notebook_context(params)
    assert ctx.vehicle == load_vehicle(other) and ctx.vehicle.name == "other_vehicle"
    assert ctx.scenario == load_scenario(ROOT / SCENARIO)


def test_sweeps_dir_is_under_the_root(tmp_path):
    ctx = notebook_context(types.SimpleNamespace(sweeps_dir="reports/sweeps", out_dir=str(tmp_path)))
    assert ctx.sweeps == ROOT / "reports" / "sweeps"


def test_missing_scenario_file_gives_the_loaders_error(tmp_path):
    params = types.SimpleNamespace(scenario_file="data/scenarios/no_such.toml", out_dir=str(tmp_path / "out"))
    with pytest.raises(ParameterError, match=r"no_such\.toml: parameter file not found"):
        notebook_context(params)


def test_context_applies_the_deterministic_style(tmp_path):
    matplotlib.rcParams["lines.linewidth"] = 7.0  # a local change the style resets
    matplotlib.rcParams["savefig.dpi"] = 33
    notebook_context(types.SimpleNamespace(out_dir=str(tmp_path)))
    assert {k: matplotlib.rcParams[k] for k in DETERMINISTIC_RC} == DETERMINISTIC_RC
    assert matplotlib.rcParams["lines.linewidth"] == matplotlib.rcParamsDefault["lines.linewidth"]


def test_every_notebooks_default_parameters_set_up(tmp_path):
    from supercav.studies.notebook_params import NOTEBOOKS, check_parameters

    for nb in NOTEBOOKS:
        params = check_parameters(nb, {"out_dir": str(tmp_path / nb.name)})  # the defaults
        values = params.model_dump()
        ctx = notebook_context(params)
        assert (ctx.scenario is None) == ("scenario_file" not in values), nb.name
        assert (ctx.vehicle is None) == ("scenario_file" not in values and "vehicle_file" not in values), nb.name
        assert (ctx.sweeps is None) == ("sweeps_dir" not in values), nb.name


@pytest.mark.parametrize("source", NOTEBOOK_SOURCES, ids=lambda p: p.stem)
def test_notebook_sets_itself_up_in_one_call(source):
    text = source.read_text(encoding="utf-8")
    assert text.count("ctx = notebook_context(params)") == 1
    for repeated in ("apply_deterministic_style(", "output_dirs(", "repo_root(", "load_scenario(", "load_vehicle("):
        assert repeated not in text, (source.name, repeated)


def test_the_set_up_module_never_imports_the_runner():
    tree = ast.parse((ROOT / "supercav" / "studies" / "notebook.py").read_text(encoding="utf-8"))
    modules = [n.module for n in ast.walk(tree) if isinstance(n, ast.ImportFrom)]
    modules += [a.name for n in ast.walk(tree) if isinstance(n, ast.Import) for a in n.names]
    assert modules and not [m for m in modules if m and m.startswith("supercav.runner")]
    code = ("import sys, supercav.studies.notebook; "
            "print(sorted(m for m in sys.modules if m.startswith('supercav.runner')))")
    out = subprocess.run([sys.executable, "-c", code], cwd=ROOT, capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "[]"


# --------------------------------------------------------------------------------------
# run_uncertainty_cases (notebook 05's Figure 6, 0.2-1 and Figure 7 cells)
# --------------------------------------------------------------------------------------
@pytest.fixture(scope="module")
def small_case2():
    scenario = load_scenario(ROOT / SCENARIO)
    vehicle = load_vehicle(scenario.vehicle_path(ROOT))
    setup = build_vehicle_ilc(vehicle, "paper", scenario, horizon=0.5)
    draws = uncertainty_draws(vehicle, "paper", scenario, setup, 0.1, 4, seed=11)
    return scenario, setup, draws


def _direct(setup, ilc, problem, n):
    return run_trials(adaptive_from_scenario(setup, ilc, name="adaptive POILC"), problem, n, model=setup.H,
                      stop_on_divergence=False, divergence_factor=1e8)


def test_uncertainty_cases_equal_a_direct_computation(small_case2):
    scenario, s, draws = small_case2
    ilc, seed, n, bound = dict(scenario.ilc), 7, 6, scenario.validity["small_angle_bound"]
    cases = [DeltaCase("random Delta 0.5", "random", 0.5, "random ({n_draws} draws)", ls="--"),
             DeltaCase("worst case -1.2 I", "scaled_identity", 1.2, "-1.2 I", ls=":", marker="s")]
    out = run_uncertainty_cases({"paper": s}, ilc, n, cases, seed=seed, bound=bound, draws={"paper": draws},
                                max_draws=2)
    shown = sorted(draws, key=lambda d: d.delta_norm)[:2]
    labels = [f"draw {d.index}" for d in shown] + ["random Delta 0.5", "worst case -1.2 I"]
    assert [r["case"] for r in out.rows] == labels
    assert list(out.runs) == [("paper", label) for label in labels]

    rng, key = delta_generator(seed, "paper", "random Delta 0.5")
    direct = {f"draw {d.index}": (d.problem, d.delta_norm, f"{seed}/draw {d.index}") for d in shown}
    direct["random Delta 0.5"] = (problem_with_true_plant(s.problem, random_delta(s.H.N, 0.5, rng)), 0.5, key)
    direct["worst case -1.2 I"] = (problem_with_true_plant(s.problem, -1.2 * np.eye(s.H.N)), 1.2, "")
    for row, check, series, label in zip(out.rows, out.checks, out.series, labels):
        problem, sigma, seed_key = direct[label]
        res = _direct(s, ilc, problem, n)
        np.testing.assert_array_equal(out.runs[("paper", label)].error_norms, res.error_norms)
        np.testing.assert_array_equal(series["value"], res.error_norms / res.error_norms[0])
        np.testing.assert_array_equal(series["trial"], np.arange(n + 1))
        chk = proposition1_check(res, ilc["w"], sigma)
        pd.testing.assert_frame_equal(check, chk.assign(variant="paper", case=label, delta_norm=sigma))
        expected = convergence_summary(res, s.dt, checkpoints=CASE2_CHECKPOINTS)
        assert {k: row[k] for k in expected} == pytest.approx(expected, nan_ok=True)
        assert row["seed_key"] == seed_key and row["delta_norm"] == sigma
        pk = trial_peaks(s, res.u, bound)
        assert row["alpha_max_rad"] == pk["alpha_max_rad"].max()
        assert row["trials_outside_bound"] == int((~pk["inside_bound"]).sum())
        assert row["eq60_holds_fraction"] == float(chk["bound_holds"].mean())
    # the legends: draws unlabelled (drawn thin), cases "variant: legend" with the number of draws shown
    assert [s_["label"] for s_ in out.series] == [None, None, "paper: random (2 draws)", "paper: -1.2 I"]
    assert [(s_["ls"], s_.get("marker")) for s_ in out.series[2:]] == [("--", None), (":", "s")]
    # -1.2 I reverses the plant (true plant -0.2 H): the error grows
    assert out.rows[-1]["final_ratio"] > 1


def test_uncertainty_cases_without_draws_and_max_draws_zero(small_case2):
    scenario, s, draws = small_case2
    ilc = dict(scenario.ilc)
    none = run_uncertainty_cases({"paper": s}, ilc, 2, [DeltaCase("c", "scaled_identity", 0.5, "c")], seed=0, bound=0.1)
    assert [r["case"] for r in none.rows] == ["c"]
    every = run_uncertainty_cases({"paper": s}, ilc, 2, (), seed=0, bound=0.1, draws={"paper": draws}, max_draws=0)
    assert len(every.rows) == len(draws)
    assert [r["delta_norm"] for r in every.rows] == sorted(d.delta_norm for d in draws)
    with pytest.raises(ValueError, match="kind must be"):
        run_uncertainty_cases({"paper": s}, ilc, 2, [DeltaCase("c", "dense", 0.5, "c")], seed=0, bound=0.1)


def test_error_norms_draws_unlabelled_series_thin():
    series = [{"trial": [0, 1], "value": [1.0, 0.5], "label": None},
              {"trial": [0, 1], "value": [1.0, 0.2], "label": "case"}]
    fig = plots.error_norms(series, "t", unlabelled_lw=0.6)
    thin, labelled = fig.axes[0].lines
    assert thin.get_linewidth() == 0.6
    assert labelled.get_linewidth() == matplotlib.rcParams["lines.linewidth"] != 0.6
    default = plots.error_norms(series, "t").axes[0].lines[0]
    assert default.get_linewidth() == matplotlib.rcParams["lines.linewidth"]
    import matplotlib.pyplot as plt
    plt.close("all")
