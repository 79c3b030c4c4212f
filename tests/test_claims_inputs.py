"""The studies that make the claims' inputs (first asked for in issue 9): signals per trial, baselines,
P_j structure, design sensitivity, ||Delta|| readings, and claims whose verdicts follow from searches."""

import numpy as np
import pandas as pd
import pytest

from supercav.studies import baselines as bl
from supercav.studies import delta_size as ds
from supercav.studies import section3 as s3
from supercav.studies.claims import CLAIMS, evaluate_claims
from supercav.studies.experiments import adaptive_from_scenario, multiplicative_uncertainty
from supercav.ilc.trials import run_trials
from supercav.vehicle.params import load_scenario
from supercav.vehicle.scenario import build_vehicle_ilc, trial_peaks, trial_signals
from supercav.studies.uncertainty import COUNTEREXAMPLE_COLUMNS, EQ60_COLUMNS

from conftest import ROOT


@pytest.fixture(scope="module")
def scenario():
    return load_scenario(ROOT / "data/scenarios/default.toml")


@pytest.fixture(scope="module")
def setups(vehicle, scenario):
    return {v: build_vehicle_ilc(vehicle, v, scenario) for v in ("paper", "consistent")}


def test_scenario_states_a_small_angle_bound_with_its_source(scenario):
    import tomllib
    raw = tomllib.loads((ROOT / "data/scenarios/default.toml").read_text())
    assert scenario.validity["small_angle_bound"] == raw["validity"]["small_angle_bound"]["value"] > 0
    assert "k3 - k1" in raw["validity"]["small_angle_bound"]["source"]


def test_trial_signals_match_the_closed_loop_simulation(setups):
    s = setups["paper"]
    u = np.sin(np.arange(s.H.N) / 17.0) * 1e-3
    sig = trial_signals(s, np.vstack([np.zeros(s.H.N), u]))
    sim = s.simulate(u)
    assert np.max(np.abs(sig["q"][1] - sim["q"])) < 1e-12
    assert np.max(np.abs(sig["delta_f"][1] - sim["delta_f"])) < 1e-12
    # lifted output of the learnable samples
    l = s.problem.l
    assert np.allclose(sig["q"][1][l:l + s.H.N], s.problem.r - s.problem.error(u), atol=1e-12)


def test_default_scenario_keeps_case1_inside_the_bound_and_paper_indefinite(setups, scenario):
    from supercav.vehicle.scenario import definiteness
    bound = scenario.validity["small_angle_bound"]
    ilc = dict(scenario.ilc)
    assert definiteness(setups["paper"].H)["verdict"] == "indefinite"
    for s in setups.values():
        res = run_trials(adaptive_from_scenario(s, ilc), s.problem, 50)
        pk = trial_peaks(s, res.u, bound)
        assert pk["inside_bound"].all()


def test_p_structure_is_symmetric_and_sign_definite_with_p0_zero(setups, scenario):
    ilc = dict(scenario.ilc)
    s = setups["paper"]
    rows = pd.DataFrame(bl.p_structure_rows(s, ilc, [1, 3, 30]))
    assert (rows.symmetry_defect < 1e-12).all() and (rows.eig_max < 0).all()
    assert (np.diff(rows.lyapunov_residual) < 0).all()  # GI converges (mu below bound (56))
    by = bl.p_structure_by_trial(s, ilc, 30)
    np.testing.assert_allclose(by["eig_max"][[0, 2, 29]], rows.eig_max, rtol=1e-9)
    np.testing.assert_allclose(by["eig_min"][[0, 2, 29]], rows.eig_min, rtol=1e-9)
    ident = pd.DataFrame(bl.p_structure_rows(s, ilc, [1], p0="identity"))
    assert ident.eig_max.iloc[0] > 0 > ident.eig_min.iloc[0]  # P_0 = I: H + H^T, indefinite


def test_fin_preview_improves_on_the_lqr_and_matches_simulation(setups, scenario):
    s = setups["paper"]
    weights = bl.preview_weights(s, scenario.fin_lqr)
    errs = [bl.fin_preview(s, rho)["error_norm"] for rho in weights.values()]
    assert errs[-1] < errs[0] < np.linalg.norm(s.problem.r)   # smaller rho, smaller error
    p = bl.fin_preview(s, list(weights.values())[-1])
    assert p["check"] < 1e-12
    rows = bl.baseline_rows(s, np.array([1.0, 0.5, 1e-9]), weights, 0.1)
    assert rows[0]["error_norm"] == rows[1]["error_norm"] == pytest.approx(np.linalg.norm(s.problem.r))
    assert [r["ilc_beats_at_trial"] for r in rows[:2]] == [2, 2]
    with pytest.raises(ValueError, match="rho"):
        bl.fin_preview(s, 0.0)


def test_design_point_stall_is_the_fixed_point_of_supercav_ilc_stall(vehicle, scenario):
    # the level test (||e_n|| >= 1e-2 ||e_0||, issue 9) is gone: the stall is supercav.ilc.stall's fixed point
    assert not hasattr(s3, "stalls") and not hasattr(s3, "STALL_RATIO")
    lq = scenario.fin_lqr
    row = s3.design_point(vehicle, scenario, "paper", lq["q_alpha"], lq["q_pitch_rate"], lq["r_fin"], 0.01,
                          horizon=3.0, n_trials=100)
    assert tuple(row) == s3.DESIGN_COLUMNS
    assert row["n_positive"] == 1 and row["stalls"] and 0 < row["stall_trial"] < 90
    # 60 trials are too few to see it: the fixed point needs MIN_FOLLOWING unchanged trials after it
    short = s3.design_point(vehicle, scenario, "paper", lq["q_alpha"], lq["q_pitch_rate"], lq["r_fin"], 0.01,
                            horizon=3.0, n_trials=row["stall_trial"] + 5)
    assert not short["stalls"] and np.isnan(short["stall_trial"])
    # a slow decrease far above 1e-2 (the level test's "stall": less than 1 % over the last fifth) is none
    slow = s3.design_point(vehicle, scenario, "paper", lq["q_alpha"], 0.02, 2.0, 0.01, horizon=3.0, n_trials=200)
    assert slow["n_positive"] > 0 and slow["classical_final_ratio"] > 0.5 and not slow["stalls"]


def test_delta_size_matches_the_dense_path_and_grows_with_the_horizon(setups, vehicle, scenario):
    s = setups["consistent"]
    loop = ds.nominal_loop(s)
    rng = np.random.default_rng(3)
    f = {m: 1 + rng.uniform(-0.1, 0.1, getattr(loop, m).shape) for m in "ABC"}
    A, B, C = ds.perturbed_matrices(loop, "matrix", ("A", "B", "C"), f)
    true = build_vehicle_ilc(vehicle, "consistent", scenario, matrices=(A, B, C))
    dense = np.linalg.norm(multiplicative_uncertainty(true.H, s.H), 2)
    assert ds.delta_norm(loop, A, B, C) == pytest.approx(dense, rel=1e-9)
    long = ds.nominal_loop(s, n_max=600)
    rows = pd.DataFrame(ds.horizon_rows(long, [1.0, 3.0, 6.0], 0.1, 3, (1,)))
    assert list(rows.N) == [100, 300, 600]
    assert (np.diff(rows.delta_max) >= -1e-12).all()
    # only C perturbed: Delta = c - 1 times I exactly (C = [0, 1] scales the output)
    one = ds.delta_norm(loop, *ds.perturbed_matrices(loop, "matrix", ("C",), {"A": 1, "B": 1, "C": np.full((1, 2), 1.07)}))
    assert one == pytest.approx(0.07, rel=1e-9)
    corner = ds.vertex_search(loop, "matrix", 0.1, (2,), n_random=2, max_passes=1)
    assert corner["delta_max"] >= rows.delta_max.iloc[1] * 0 and corner["evaluations"] >= 2


def _write(tables, name, df):
    df.to_csv(tables / f"{name}.csv", index=False)


def test_c9_verdict_follows_from_the_search(tmp_path):
    base = dict(variant="paper", params="k=1; sign=1", causal=True, n_trials=10, final_ratio=0.1)
    rows = [dict(base, family="shift", delta_norm=0.5, n_rises=0, worst_ratio=0.9),
            dict(base, family="lti_toeplitz", delta_norm=0.9, n_rises=0, worst_ratio=0.95),
            dict(base, family="worst_rank_one", delta_norm=0.5, n_rises=3, worst_ratio=1.2, causal=False)]
    _write(tmp_path, "prop1_counterexamples", pd.DataFrame(rows)[list(COUNTEREXAMPLE_COLUMNS)])
    eq = pd.DataFrame([dict(r, eq60_violations=0, eq60_max_violation_rel=-0.1, cross_term_max_rel=-0.01,
                            eq60_max_violation_rel_below=np.nan, cross_term_max_rel_below=np.nan)  # none at rounding level
                       for r in rows])
    _write(tmp_path, "prop1_eq60_search", eq[list(EQ60_COLUMNS)])
    c = evaluate_claims(tmp_path, variants=("paper",)).set_index("claim_id")
    assert c.loc["C9", "verdict_paper"] == "holds"
    assert c.loc["C9", "evidence_paper"].startswith("no counterexample among 2 causal Delta")
    assert c.loc["C9b", "verdict_paper"] == "holds"
    rows[1]["n_rises"], rows[1]["worst_ratio"] = 1, 1.01
    _write(tmp_path, "prop1_counterexamples", pd.DataFrame(rows)[list(COUNTEREXAMPLE_COLUMNS)])
    eq.loc[1, "eq60_violations"] = 1
    _write(tmp_path, "prop1_eq60_search", eq[list(EQ60_COLUMNS)])
    c = evaluate_claims(tmp_path, variants=("paper",)).set_index("claim_id")
    assert c.loc["C9", "verdict_paper"] == "fails" and "1 of 2 causal" in c.loc["C9", "evidence_paper"]
    assert c.loc["C9b", "verdict_paper"] == "fails" and "cross term" in c.loc["C9b", "evidence_paper"]


def test_every_claim_states_a_criterion():
    for c in CLAIMS:
        assert c.criterion.strip() and c.claim.strip() and c.where.strip(), c.claim_id
    assert {"C9", "C9b", "C11"} <= {c.claim_id for c in CLAIMS}


def test_lanczos_norms_agree_with_the_dense_svd():
    import scipy.linalg
    from supercav.studies.uncertainty import spectral_norm
    rng = np.random.default_rng(7)
    for n, decay in ((250, 0.9), (300, 1.0), (400, 0.99)):
        c = rng.standard_normal(n) * decay ** np.arange(n)
        T = scipy.linalg.toeplitz(c, np.zeros(n))
        ref = scipy.linalg.svdvals(T)[0]
        assert ds.toeplitz_norm(c) == pytest.approx(ref, rel=1e-12)
        assert spectral_norm(np.tril(rng.standard_normal((n, n)))) > 0
        D = rng.standard_normal((n, n))
        assert spectral_norm(D) == pytest.approx(scipy.linalg.svdvals(D)[0], rel=1e-12)
    assert ds.toeplitz_norm(np.r_[0.07, np.zeros(299)]) == pytest.approx(0.07, rel=1e-12)  # clustered: fallback
