"""The session's quick regeneration (``quick_reports``, tests/conftest.py), per notebook.

The one quick regeneration of the session is the smoke test of every notebook: each test below
checks that notebook's files exist and that its key numbers are in range. That a rerun is
byte-identical is what CI's ``reproduce --check`` proves against the committed reports/.
"""

import numpy as np
import pandas as pd
import pytest

from conftest import beside
from supercav.studies.notebook_params import NOTEBOOKS

pytestmark = pytest.mark.notebook


def test_every_expected_output_written(quick_reports):
    assert len(NOTEBOOKS) == 11
    for nb in NOTEBOOKS:
        assert (quick_reports / "notebooks" / f"{nb.name}.ipynb").is_file(), nb.name
        for rel in nb.outputs:
            p = quick_reports / rel
            assert p.is_file() and p.stat().st_size > 0, f"{nb.name}: {rel}"
    summary = (quick_reports / "README.md").read_text()
    assert "Claims of the paper" in summary and "numpy" in summary
    assert beside(quick_reports) == ["quick"]  # no staging left


def test_notebook_01_model(quick_reports):
    pz = pd.read_csv(quick_reports / "tables/model_poles_zeros.csv")
    assert set(pz.columns) >= {"variant", "channel", "poles", "zeros", "nonminimum_phase"}
    assert len(pz) == 4
    fin = pz.set_index(["variant", "channel"])["nonminimum_phase"]
    assert bool(fin[("paper", "fin")]) and not bool(fin[("consistent", "fin")])
    err = pd.read_csv(quick_reports / "tables/linearization_errata.csv")
    assert err["status"].str.startswith("confirmed").all()


def test_notebook_04_case1(quick_reports):
    conv = pd.read_csv(quick_reports / "tables/case1_convergence.csv")
    adaptive = conv[(conv.method == "adaptive POILC") & (conv.qd_scale == 1.0)]
    assert len(adaptive) == 2
    assert (adaptive.worst_ratio <= 1 + 1e-12).all()  # monotone with the exact model
    assert (adaptive.final_ratio < 0.1).all()
    long = pd.read_csv(quick_reports / "tables/case1_error_norms.csv")
    assert list(long.columns) == ["variant", "method", "qd_scale", "w", "trial", "error_norm"]
    eq = pd.read_csv(quick_reports / "tables/case1_qd_w_equivalence.csv")
    assert (eq.max_rel_diff_below <= 1e-11).all()  # rounding noise, written as its bound
    for v in ("paper", "consistent"):
        with np.load(quick_reports / f"data/case1_{v}.npz") as z:
            assert set(z.files) >= {"H", "r", "d", "w", "mu", "Qd", "P0", "n_trials", "t"}
            assert z["H"].shape == (z["r"].size, z["r"].size)


def _check_w_sensitivity(table, n_trials):
    """The w table's shape (issue 30): columns, labels, both variants, six decades with the default."""
    from supercav.studies.penalty import METHODS

    assert list(table.columns[:5]) == ["variant", "method", "w", "trials_to_1e-3", "final_ratio"]
    assert set(table.variant) == {"paper", "consistent"} and tuple(dict.fromkeys(table.method)) == METHODS
    for (v, m), g in table.groupby(["variant", "method"]):
        logs = np.log10(np.sort(g.w.to_numpy()))
        assert logs[-1] - logs[0] >= 6 and np.all(np.diff(logs) <= 0.5 + 1e-6), (v, m)  # CSV: 8 digits
        assert g.default_w.sum() == 1 and g.loc[g.default_w, "w"].iloc[0] == pytest.approx(2.5e-7, rel=1e-12)
    reached = table["trials_to_1e-3"].dropna()
    assert ((reached >= 0) & (reached <= n_trials)).all() and (table.trials_run == n_trials).all()
    # a run that reaches 1e-3 ends below 1e-3 only if it kept converging; one that never does ends above it
    never = table[table["trials_to_1e-3"].isna()]
    assert (never.final_ratio > 1e-3).all()


def test_notebook_04_w_sensitivity(quick_reports):
    """The quick copy's w table against a rerun of its default-w rows with the quick parameters."""
    from supercav.studies.notebook_params import notebook
    from supercav.studies import penalty
    from supercav.vehicle.params import load_scenario, load_vehicle
    from supercav.vehicle.scenario import build_vehicle_ilc
    from conftest import ROOT

    quick = notebook("04_case1").quick
    table = pd.read_csv(quick_reports / "tables/w_sensitivity.csv")
    _check_w_sensitivity(table, quick["n_trials"])
    assert (quick_reports / "figures/04_w_sensitivity.png").stat().st_size > 0
    scenario = load_scenario(ROOT / "data" / "scenarios" / "default.toml")
    vehicle = load_vehicle(scenario.vehicle_path(ROOT))
    setups = {v: build_vehicle_ilc(vehicle, v, scenario, horizon=quick["horizon"]) for v in ("paper", "consistent")}
    ilc = dict(scenario.ilc)
    fresh = penalty.w_sensitivity(setups, ilc, quick["n_trials"], w_values=[ilc["w"]])
    written = table[table.default_w].reset_index(drop=True)
    pd.testing.assert_series_equal(fresh["trials_to_1e-3"], written["trials_to_1e-3"], check_dtype=False)
    np.testing.assert_allclose(fresh.final_ratio, written.final_ratio, rtol=1e-6)
    scaled = pd.read_csv(quick_reports / "tables/penalty_error_scaled.csv")
    assert set(scaled.penalty) == {"constant", "error_scaled"}
    assert set(scaled.removes_slowdown.dropna()) <= {"yes", "no", "no slowdown from w"}


def test_notebook_10_penalty(quick_reports):
    table = pd.read_csv(quick_reports / "tables/other_plants_penalty.csv")
    plants = pd.read_csv(quick_reports / "tables/other_plants.csv")
    assert set(table.plant) == set(plants.plant) and set(table.penalty) == {"constant", "error_scaled"}
    scaled = table[table.penalty == "error_scaled"]
    assert set(scaled.removes_slowdown) <= {"yes", "no", "no slowdown from w"}
    assert (scaled.slowdown_from_w == ~scaled.removes_slowdown.eq("no slowdown from w")).all()


def test_case1_npz_reruns_independently(quick_reports):
    """Re-implement eqs. (48)-(54) from the npz alone and match the published norms."""
    long = pd.read_csv(quick_reports / "tables/case1_error_norms.csv")
    for v in ("paper", "consistent"):
        with np.load(quick_reports / f"data/case1_{v}.npz") as z:
            H, r, d, w, mu, Qd, P = z["H"], z["r"], z["d"], float(z["w"]), float(z["mu"]), z["Qd"], z["P0"].copy()
            n = int(z["n_trials"])
        u = np.zeros(r.size)
        norms = []
        for _ in range(n + 1):
            e = r - d - H @ u
            norms.append(np.linalg.norm(e))
            P = P + mu * H.T @ (Qd - H @ P - P.T @ H.T)
            g = H @ (P @ e)
            u = u + (e @ g) / (w + g @ g) * (P @ e)
        ref = long[(long.variant == v) & (long.method == "adaptive POILC") & (long.qd_scale == 1.0)]
        np.testing.assert_allclose(norms, ref.error_norm.to_numpy(), rtol=1e-8)


def test_notebook_05_case2(quick_reports):
    dist = pd.read_csv(quick_reports / "tables/case2_delta_distribution.csv")
    assert (dist.delta_min > 0).all() and (dist.delta_max >= dist.delta_median).all()
    conv = pd.read_csv(quick_reports / "tables/case2_convergence.csv")
    worst = conv[conv.case.str.startswith("worst case")]
    assert len(worst) == 2 and (worst.final_ratio > 1).all()  # Delta = -1.2 I diverges
    small = conv[conv.delta_norm < 1]
    assert (small.monotone_fraction == 1).all()


def test_notebook_07_claims(quick_reports):
    claims = pd.read_csv(quick_reports / "tables/claims.csv")
    required = {"C1", "C2", "C3", "C3c", "C4", "C5", "C6", "C7", "C8", "C9", "C10", "C11", "P1c", "B0"}
    assert required <= set(claims.claim_id)
    verdicts = set(claims.verdict_paper) | set(claims.verdict_consistent)
    assert verdicts <= {"holds", "fails", "partly", "not testable", "not evaluated", "true by construction"}
    by = claims.set_index("claim_id")
    assert by.loc["C1", "verdict_paper"] == "holds" and by.loc["C1", "verdict_consistent"] == "fails"
    errata = pd.read_csv(quick_reports / "tables/paper_errata.csv").set_index("id")
    assert "all equal" in errata.loc["P4", "effect_in_this_run"]
    assert not errata["effect_in_this_run"].str.startswith("not evaluated").any()


def test_design_sensitivity_has_a_row_per_map_point(quick_reports):
    from supercav.studies.section3 import DESIGN_COLUMNS

    design = pd.read_csv(quick_reports / "tables/design_sensitivity.csv")
    dmap = pd.read_csv(quick_reports / "tables/ilc_definiteness_map.csv")
    assert tuple(design.columns) == DESIGN_COLUMNS
    points = lambda df, dt: sorted(zip(df.variant, df.q_pitch_rate.round(12), df[dt].round(12)))  # noqa: E731
    assert points(design, "dt") == points(dmap, "dt_s") and len(design) == len(dmap)
    merged = design.merge(dmap, left_on=["variant", "q_pitch_rate", "dt"], right_on=["variant", "q_pitch_rate", "dt_s"])
    assert (merged.n_positive_x == merged.n_positive_y).all()
    # a stall needs an indefinite H + H^T
    assert not (design.stalls & (design.n_positive == 0)).any()


def test_prop1_search_tables(quick_reports):
    from supercav.studies.uncertainty import COUNTEREXAMPLE_COLUMNS

    t = pd.read_csv(quick_reports / "tables/prop1_counterexamples.csv")
    assert tuple(t.columns) == COUNTEREXAMPLE_COLUMNS
    assert {"shift", "lti_toeplitz", "causal_random", "parameter", "worst_rank_one", "dense_gaussian"} <= set(t.family)
    assert not t[t.family.isin(["worst_rank_one", "dense_gaussian"])].causal.any()
    assert t[t.family.isin(["shift", "lti_toeplitz", "causal_random", "parameter"])].causal.all()
    exact = pd.read_csv(quick_reports / "tables/prop1_exact_expression.csv")
    # rounding noise: notebook 05 checks it against a bound and writes the bound (<= 1e-12 < 1e-10)
    assert "max_rel_error_of_expression" not in exact and (exact.max_rel_error_of_expression_below < 1e-10).all()
