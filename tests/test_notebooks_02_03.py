"""Notebooks 02_ilc_channel and 03_gi_solver under papermill with their quick parameters.

Their outputs are those of the session's quick regeneration (``quick_reports`` in
tests/conftest.py: every notebook run by ``reproduce --quick``), checked here for what they show.

The parameter models of "02_ilc_channel" and "03_gi_solver" are in
``supercav.studies.notebook_params``; the kernel runs from the repository root with the root first on
PYTHONPATH, so it imports this checkout's ``supercav``.
"""

import json
from pathlib import Path

import pandas as pd
import pytest

from supercav.report.tables import value_or_bound

ROOT = Path(__file__).resolve().parents[1]

QUICK_02 = {"n_trials": 20, "q_pitch_rate_grid": [0.01, 10.0], "dt_grid": [0.01, 0.02], "map_horizon": 1.0}
QUICK_03 = {"gi_horizon": 0.5, "max_iter": 3000, "n_trials": 20}

OUTPUTS_02 = [
    "tables/ilc_definiteness.csv", "tables/ilc_definiteness.md",
    "tables/ilc_definiteness_map.csv", "tables/ilc_definiteness_map.md",
    "tables/ilc_definiteness_horizon.csv", "tables/ilc_definiteness_horizon.md",
    "tables/ilc_method_comparison.csv", "tables/ilc_method_comparison.md",
    "figures/02_eigenvalues_HHt.png", "figures/02_definiteness_map.png",
    "figures/02_methods_paper.png", "figures/02_methods_consistent.png", "figures/02_rayleigh.png",
]
OUTPUTS_03 = [
    "tables/gi_mu_sweep.csv", "tables/gi_mu_sweep.md",
    "tables/gi_exact_comparison.csv", "tables/gi_exact_comparison.md",
    "tables/gi_p0_effect.csv", "tables/gi_p0_effect.md",
    "figures/03_gi_residual_vs_mu.png", "figures/03_gi_p0_effect.png",
]


def _quick_run(name: str, params: dict, quick_reports: Path) -> Path:
    """The session's quick regeneration (tests/conftest.py) ran ``name`` with these parameters."""
    from supercav.studies.notebook_params import check_parameters, notebook

    assert notebook(name).quick == params  # the quick values declared in the model
    check_parameters(notebook(name), params)
    executed = json.loads((quick_reports / "notebooks" / f"{name}.ipynb").read_text(encoding="utf-8"))
    injected = next(c for c in executed["cells"] if "injected-parameters" in c["metadata"].get("tags", []))
    for key, value in params.items():
        assert f"{key} = {value!r}" in "".join(injected["source"]), (key, injected["source"])
    return quick_reports


def _missing(out: Path, outputs) -> list[str]:
    return [p for p in outputs if not (out / p).is_file() or (out / p).stat().st_size == 0]


def _no_stored_outputs(name: str):
    nb = json.loads((ROOT / "notebooks" / f"{name}.ipynb").read_text(encoding="utf-8"))
    code = [c for c in nb["cells"] if c["cell_type"] == "code"]
    assert "parameters" in code[0]["metadata"].get("tags", [])
    assert "validate_parameters(globals(), " in "".join(code[1]["source"])
    assert all(not c.get("outputs") and c.get("execution_count") is None for c in code)


@pytest.mark.notebook
def test_notebook_02_ilc_channel(quick_reports):
    _no_stored_outputs("02_ilc_channel")
    tmp_path = _quick_run("02_ilc_channel", QUICK_02, quick_reports)
    assert _missing(tmp_path, OUTPUTS_02) == []
    tables = tmp_path / "tables"

    dfn = pd.read_csv(tables / "ilc_definiteness.csv")
    paper_default = dfn[(dfn["variant"] == "paper") & dfn["design"].str.startswith("default")]
    assert len(paper_default) == 1 and paper_default["n_positive"].iloc[0] >= 1
    assert (dfn[dfn["design"].str.startswith("definite")]["n_positive"] == 0).all()
    assert (dfn[dfn["variant"] == "consistent"]["n_positive"] == 0).all()

    dmap = pd.read_csv(tables / "ilc_definiteness_map.csv")
    assert len(dmap) == 2 * len(QUICK_02["q_pitch_rate_grid"]) * len(QUICK_02["dt_grid"])
    assert dmap["chosen"].sum() == 2

    hz = pd.read_csv(tables / "ilc_definiteness_horizon.csv")
    for _, sub in hz.groupby("variant"):
        assert (sub["eig_max"].diff().dropna() >= -1e-9).all()  # Cauchy interlacing

    comp = pd.read_csv(tables / "ilc_method_comparison.csv").set_index(["variant", "method"])
    n = QUICK_02["n_trials"]
    assert (comp["trials_run"] == n).all()
    for v in ("paper", "consistent"):
        assert comp.loc[(v, "classical POILC"), "monotone"]
        assert comp.loc[(v, "adaptive POILC"), "monotone"]
        # the model inverse's e_1 is rounding noise: written as its bound 1e-13 ||e_0|| (e_1_below)
        assert pd.isna(comp.loc[(v, "model inverse"), "e_1"])
        assert value_or_bound(comp, "e_1").loc[(v, "model inverse")] < 1e-10 * comp.loc[(v, "model inverse"), "e_0"]
    # classical POILC ends high on the printed model (its fixed point, from trial 60, is past the quick
    # run's trials), adaptive keeps going
    assert comp.loc[("paper", "classical POILC"), "final_ratio"] > 0.5
    assert comp.loc[("paper", "adaptive POILC"), "final_ratio"] < comp.loc[("paper", "classical POILC"), "final_ratio"]


@pytest.mark.notebook
def test_notebook_03_gi_solver(quick_reports):
    _no_stored_outputs("03_gi_solver")
    tmp_path = _quick_run("03_gi_solver", QUICK_03, quick_reports)
    assert _missing(tmp_path, OUTPUTS_03) == []
    tables = tmp_path / "tables"

    sweep = pd.read_csv(tables / "gi_mu_sweep.csv").query("variant == 'paper'").set_index("mu_fraction")  # both variants
    assert bool(sweep.loc[0.5, "converged"]) and not bool(sweep.loc[0.5, "diverged"])
    assert sweep.loc[0.5, "final_relative_residual"] <= 1e-8
    assert bool(sweep.loc[1.5, "diverged"]) and not bool(sweep.loc[1.5, "converged"])
    inside = sweep[sweep.index < 1]
    assert inside["converged"].astype(bool).all() and inside["residual_monotone"].astype(bool).all()

    exact = pd.read_csv(tables / "gi_exact_comparison.csv")
    # rounding-level values are written as their bound (value_below): the value or that bound
    val = dict(zip(exact["check"] + " @ " + exact["case"], value_or_bound(exact, "value")))
    def get(prefix):
        hits = [v for k, v in val.items() if k.startswith(prefix)]
        assert hits, prefix
        return hits
    assert max(get("relative residual of P_exact = 0.5 H^-1 Qd")) < 1e-12
    assert max(get("relative residual of P_exact + H^-1 S")) < 1e-12
    assert max(get("||P_gi - P_min||_F")) < 1e-8
    assert max(get("||X_gi - X_kron||_F")) < 1e-8
    assert max(get("|(55) - (56)| / (56)")) <= 1e-14
    assert exact["value_below"].dropna().eq(1e-14).all() and exact["value"].dropna().abs().gt(1e-14).all()

    p0 = pd.read_csv(tables / "gi_p0_effect.csv").set_index("P0")
    assert abs(p0.loc["zero", "cos(u_1, gradient u_1)"]) == pytest.approx(1.0, abs=1e-9)
    assert p0.loc["identity", "gi_limit_dist_from_min_norm"] > 1e-3
    assert p0.loc["zero", "e_final/e_0"] < 1.0
