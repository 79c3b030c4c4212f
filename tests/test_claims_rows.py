"""The verdict rules of the C and B rows: what makes a row hold, fail, "not testable" or "not evaluated".

The verdicts a referee would overturn (C2b, C8, C11), the rows C3c, B0, "not testable" and "not
evaluated" for a NaN, B3/B4 on the true error, B6 against clipped baselines, and evidence written as
bounds where it is rounding noise (first asked for in issues 16, 17 and 19; each test failed on the
base commit 2562a35). The corrected Proposition 1 and row P1c: tests/test_claims_prop1.py.
"""

import numpy as np
import pandas as pd
import pytest

from supercav.studies.claims import (CLAIMS, NOT_EVALUATED, NOT_TESTABLE, PAPER_ERRATA, claims_markdown, evaluate_claim_rows,
                             evaluate_claims, load_tables, paper_errata_table, TABLES_USED)
from supercav.vehicle.params import load_scenario
from supercav.vehicle.scenario import build_vehicle_ilc
from supercav.studies.uncertainty import nominal_channel, search_rows_from_sweeps

from conftest import ROOT

TABLES = ROOT / "reports" / "tables"  # the committed tables (of the base commit until the lead regenerates)
SWEEPS = ROOT / "reports" / "sweeps"


@pytest.fixture(scope="module")
def scenario():
    return load_scenario(ROOT / "data/scenarios/default.toml")


@pytest.fixture(scope="module")
def channels(vehicle, scenario):
    return {v: nominal_channel(build_vehicle_ilc(vehicle, v, scenario), dict(scenario.ilc)) for v in ("paper", "consistent")}


@pytest.fixture(scope="module")
def committed():
    return evaluate_claims(TABLES, sweeps_dir=SWEEPS, root=ROOT).set_index("claim_id")


# --------------------------------------------------------------------------------------
# 1. verdicts to change
# --------------------------------------------------------------------------------------
def test_c11_fails_for_paper_and_is_not_testable_without_an_indefinite_h(committed):
    """Three conventional methods reach 1e-3 ||e_0|| before the proposed one (was "partly")."""
    assert committed.loc["C11", "verdict_paper"] == "fails"
    ev = committed.loc["C11", "evidence_paper"]
    assert ev.startswith("3 of ") and "norm-optimal (r=1): trial 14" and "proposed (adaptive POILC): trial 94" in ev
    assert committed.loc["C11", "verdict_consistent"] == NOT_TESTABLE  # H + H^T negative definite


def test_c11_gives_the_cause_of_the_slow_gradient(channels, vehicle, scenario):
    from supercav.studies import section3 as s3
    from supercav.vehicle.scenario import definiteness

    s = build_vehicle_ilc(vehicle, "paper", scenario)
    runs = s3.run_comparison(s3.gradient_methods(s), s.problem, 200)
    rows = pd.DataFrame(s3.gradient_conditioning(s, runs))
    assert rows["prediction_holds"].all()  # the slowest mode contracts by prod |1 - beta_j sigma_min^2|
    assert rows["sigma_ratio"].iloc[0] == pytest.approx(0.0354, abs=5e-4)
    assert (rows["final_ratio"] > 0.1).all()  # a larger step or a line search does not fix it
    tables = load_tables(TABLES, TABLES_USED)
    tables["ilc_gradient_conditioning"] = rows
    comp = tables["ilc_method_comparison"]
    tables["ilc_method_comparison"] = comp[comp.variant == "paper"].assign(**{"H+H^T": definiteness(s.H)["verdict"]})
    verdict, ev = next(c for c in CLAIMS if c.claim_id == "C11").evaluate(tables, "paper")
    assert verdict == "fails" and "conditioning, not indefiniteness" in ev and "0.0354" in ev


def test_c8_is_judged_by_the_worst_case(committed):
    """eq. (63) is a bound: the worst corner (0.528 > 0.2) fails it for consistent (was "partly")."""
    assert committed.loc["C8", "verdict_consistent"] == "fails"
    assert committed.loc["C8", "evidence_consistent"].startswith("worst ||Delta||_2 found 0.528")
    assert committed.loc["C8", "verdict_paper"] == "fails"


def test_c2b_fails_when_neither_reading_holds(committed):
    assert committed.loc["C2b", "verdict_consistent"] == "fails"
    assert committed.loc["C2b", "verdict_paper"] == "partly"


def test_c3c_counts_indefinite_designs_that_converge(committed):
    assert committed.loc["C3c", "verdict_paper"] == "fails"
    ev = committed.loc["C3c", "evidence_paper"]
    assert ev.startswith("'possible only if' (the paper's words): fails: 6 of 17 indefinite designs")  # issue 25
    assert "design_map sweep" in ev
    assert committed.loc["C3c", "verdict_consistent"] == NOT_TESTABLE


def test_stall_is_a_true_stall_point(vehicle, scenario):
    from supercav.studies import section3 as s3

    lq = scenario.fin_lqr
    row = s3.design_point(vehicle, scenario, "paper", lq["q_alpha"], lq["q_pitch_rate"], lq["r_fin"], 0.01,
                          horizon=3.0, n_trials=200)
    assert row["stalls"] and row["final_sym_rayleigh"] == 0.0  # |e^T (H + H^T) e| / ||e||^2 < 5e-13
    assert 0 < row["stall_trial"] < 190  # a fixed point (supercav.ilc.stall), with trials after it
    conv = s3.design_point(vehicle, scenario, "paper", lq["q_alpha"], 0.1, lq["r_fin"], 0.01, horizon=3.0,
                           n_trials=200)
    assert not conv["stalls"] and conv["final_sym_rayleigh"] < -1  # converges: far from a fixed point
    assert np.isnan(conv["stall_trial"])


def test_c6_says_the_least_squares_preview_uses_the_same_model(committed):
    assert committed.loc["C6", "verdict_paper"] == "partly"
    assert "same perfect model as Case 1's ILC" in committed.loc["C6", "evidence_paper"]


# --------------------------------------------------------------------------------------
# 2. not testable, not evaluated, B0
# --------------------------------------------------------------------------------------
def _nonlinear_summary(paper_diverged_at=0):
    rows = []
    for v in ("paper", "consistent"):
        d = paper_diverged_at if v == "paper" else -1
        base = dict(variant=v, model="lti", seed=1, trials=10, diverged_at=d, e_0=1.0, e_final=1e-3, floor=1e-3,
                    noise_floor=1e-4, true_floor=5e-4, monotone=True, max_rise_ratio=0.9, u_peak_rad=0.01,
                    saturated_fraction=0.0, experiments=11, trial_reaching_floor=3)
        rows.append(dict(base, method="proposed", condition="nominal", level=0.005, e_final=1e-5))
        rows.append(dict(base, method="proposed", condition="noise", level=1e-3))
        rows.append(dict(base, method="proposed", condition="noise_qfilter", level=1e-3, true_floor=2e-4))
        rows.append(dict(base, method="proposed", condition="initial_condition", level=1.0))
        rows.append(dict(base, method="proposed", condition="input_limits", level=0.02, e_final=0.4))
        rows.append(dict(base, method="constrained norm-optimal (box + rate, QP)", condition="input_limits",
                         level=0.02, e_final=0.3))
    return pd.DataFrame(rows)


def test_rows_whose_trial_0_left_the_domain_are_not_testable(tmp_path):
    from supercav.studies.claims import evaluate_beyond_claims

    _nonlinear_summary().to_csv(tmp_path / "nonlinear_summary.csv", index=False)
    c = evaluate_beyond_claims(tmp_path).set_index("claim_id")
    for b in ("B1", "B2", "B3", "B4", "B5", "B6"):
        assert c.loc[b, "verdict_paper"] == NOT_TESTABLE, b
        assert "trial 0" in c.loc[b, "evidence_paper"] and "B0" in c.loc[b, "evidence_paper"]
        assert c.loc[b, "verdict_consistent"] == "holds", (b, c.loc[b, "evidence_consistent"])
    # a run that leaves the domain later, during learning, is a failure of the claim
    _nonlinear_summary(paper_diverged_at=4).to_csv(tmp_path / "nonlinear_summary.csv", index=False)
    assert evaluate_beyond_claims(tmp_path).set_index("claim_id").loc["B1", "verdict_paper"] == "fails"
    section = claims_markdown(evaluate_beyond_claims(tmp_path / "none"))
    assert "*not evaluated*" in section and "**not evaluated**" not in section


def test_not_testable_renders_distinctly(tmp_path):
    _nonlinear_summary().to_csv(tmp_path / "nonlinear_summary.csv", index=False)
    from supercav.studies.claims import evaluate_beyond_claims

    text = claims_markdown(evaluate_beyond_claims(tmp_path))
    assert "| *not testable* |" in text and "| **holds** |" in text
    header = next(line for line in text.splitlines() if line.startswith("| id"))
    assert header == "| id | claim | paper | consistent |"  # verdicts only; evidence below the table
    assert "- **B1** paper: every run left the model's domain at trial 0" in text
    assert "- **B3** paper: *as B1* · consistent: true floor" in text  # the same reason, said once


def test_b0_the_printed_models_lqr_destabilises_the_nonlinear_vehicle(vehicle, scenario, tmp_path):
    from supercav.studies.claims import evaluate_beyond_claims
    from supercav.studies.nonlinear_vehicle import fin_lqr_rows, setups_at

    rows = fin_lqr_rows(setups_at(vehicle, scenario, ("paper", "consistent"), 0.005),
                        scenario.nonlinear["alpha_bound"]).set_index("variant")
    assert rows.loc["paper", "closed_loop_max_modulus"] == pytest.approx(1.365, abs=2e-3)
    assert rows.loc["paper", "trial0_exit_sample"] > 0
    assert rows.loc["consistent", "closed_loop_max_modulus"] < 1 and rows.loc["consistent", "trial0_exit_sample"] == -1
    assert "-2.74" in rows.loc["paper", "open_loop_poles"] and "10.6" in rows.loc["paper", "open_loop_poles"]
    rows.reset_index().to_csv(tmp_path / "nonlinear_fin_lqr.csv", index=False)
    c = evaluate_beyond_claims(tmp_path).set_index("claim_id")
    assert c.loc["B0", "verdict_paper"] == "fails" and c.loc["B0", "verdict_consistent"] == "holds"
    assert "leaves the domain at t =" in c.loc["B0", "evidence_paper"]


def test_a_nan_gives_not_evaluated_not_fails(tmp_path):
    """Issue 19: a NaN reaching the claims evaluation must not give "fails" with "worst ratio nan"."""
    conv = pd.DataFrame([{"variant": "paper", "method": "classical POILC", "qd_scale": np.nan, "worst_ratio": np.nan,
                          "final_ratio": 0.5, "e_0": 1.0, "e_2": 0.9, "e_200": 0.5}])
    conv.to_csv(tmp_path / "case1_convergence.csv", index=False)
    c = evaluate_claims(tmp_path, variants=("paper",)).set_index("claim_id")
    assert c.loc["C3b", "verdict_paper"] == NOT_EVALUATED
    assert "nan" in c.loc["C3b", "evidence_paper"].lower()
    # the generic guard: any evaluator whose evidence carries a NaN
    from supercav.studies.claims import Claim

    nan_claim = Claim("X", "x", "x", "x", "figures/x.png", lambda t, v: ("holds", "ratio nan"))
    row = evaluate_claim_rows([nan_claim], {}, ("paper",)).iloc[0]
    assert row["verdict_paper"] == NOT_EVALUATED


# --------------------------------------------------------------------------------------
# 3. B3, B4 on the true error; B6 with clipped baselines and the rate limit in a QP
# --------------------------------------------------------------------------------------
def test_b3_b4_use_the_true_error(tmp_path):
    from supercav.studies.claims import evaluate_beyond_claims

    df = _nonlinear_summary()
    # measured floor far above sigma sqrt(N), but the learnt input tracks like the noise-free run:
    df.loc[(df.variant == "consistent") & (df.condition == "noise"), "true_floor"] = 5e-4 * 1e-3
    df.to_csv(tmp_path / "nonlinear_summary.csv", index=False)
    c = evaluate_beyond_claims(tmp_path).set_index("claim_id")
    assert c.loc["B3", "verdict_consistent"] == "fails" and "true floor" in c.loc["B3", "evidence_consistent"]


def test_true_floor_replays_the_learnt_input_without_noise(vehicle, scenario):
    from supercav.studies.nonlinear_vehicle import RunSpec, run_specs, setups_at, true_floors

    st = setups_at(vehicle, scenario, ("consistent",), 0.005)
    common = dict(r_weight=1e-4, q_cutoff_hz=5.0, relinearize_every=5, alpha_bound=scenario.nonlinear["alpha_bound"])
    runs = run_specs([RunSpec("consistent", "proposed", "lti", "noise", 0.0, 1, noise_sigma=0.0),
                      RunSpec("consistent", "proposed", "lti", "noise", 1e-3, 1, noise_sigma=1e-3)],
                     st, scenario.ilc, 12, **common)
    tf = true_floors(runs, st, tail=3)
    clean = runs[0][1].error_norms
    assert tf[0] == pytest.approx(np.mean(clean[-3:]), rel=1e-12)  # no noise: true = measured
    assert tf[1] < np.mean(runs[1][1].error_norms[-3:])  # with noise the measured floor is larger


def test_rate_constrained_update_respects_both_limits_and_is_norm_optimal_when_inactive():
    from supercav.ilc.constrained import ClippedILC, RateConstrainedNormOptimalILC
    from supercav.ilc.peers import NormOptimalILC
    from supercav.ilc.lifted import LiftedPlant

    rng = np.random.default_rng(0)
    N = 40
    H = LiftedPlant.from_markov(0.5 ** np.arange(N) + 0.1, N)
    e = rng.standard_normal(N)
    qp = RateConstrainedNormOptimalILC(1e-2, lower=-0.3, upper=0.3, rate_max=2.0, dt=0.1, offset=0.05)
    qp.reset(H)
    u, _ = qp.update(np.zeros(N), e)
    dc = 0.05 + u
    assert np.all(np.abs(dc) <= 0.3 + 1e-6) and np.all(np.abs(np.diff(np.r_[0.05, dc])) <= 0.2 + 1e-6)
    free = RateConstrainedNormOptimalILC(1e-2, lower=-1e3, upper=1e3, rate_max=1e6, dt=0.1)
    free.reset(H)
    no = NormOptimalILC(r_weight=1e-2)
    no.reset(H)
    np.testing.assert_allclose(free.update(np.zeros(N), 1e-2 * e)[0], no.update(np.zeros(N), 1e-2 * e)[0], atol=1e-8)
    clip = ClippedILC(NormOptimalILC(r_weight=1e-6), lower=-0.1, upper=0.1, offset=0.02)
    clip.reset(H)
    assert np.max(clip.update(np.zeros(N), 10 * e)[0]) <= 0.08 + 1e-15


def test_b6_compares_with_clipped_baselines_and_the_qp(tmp_path):
    from supercav.studies.claims import evaluate_beyond_claims

    df = _nonlinear_summary()
    extra = df[(df.condition == "input_limits") & (df.method == "proposed")].assign(method="proposed (clipped)",
                                                                                   e_final=0.25)
    pd.concat([df, extra]).to_csv(tmp_path / "nonlinear_summary.csv", index=False)
    c = evaluate_beyond_claims(tmp_path).set_index("claim_id")
    assert c.loc["B6", "verdict_consistent"] == "fails" and "proposed (clipped)" in c.loc["B6", "evidence_consistent"]


# --------------------------------------------------------------------------------------
# 4. evidence that was wrong or partial
# --------------------------------------------------------------------------------------
def test_c4_checks_every_trial_and_says_it_rests_on_p0_zero(vehicle, scenario, committed):
    from supercav.studies import baselines as bl

    last = {}
    for v in ("paper", "consistent"):
        s = build_vehicle_ilc(vehicle, v, scenario)
        rows = pd.DataFrame(bl.p_definiteness_by_trial(s, dict(scenario.ilc), 60, p0="identity"))
        bad = rows[~rows.definite]
        last[v] = int(bad.trial.max())
        assert pd.DataFrame(bl.p_definiteness_by_trial(s, dict(scenario.ilc), 60)).definite.all()  # P_0 = 0
    assert last == {"paper": 27, "consistent": 17}  # not 10 and 1 (checkpoints 1, 2, 10, 50, 200 only)
    assert "the verdict rests on P_0 = 0" in committed.loc["C4", "evidence_paper"]


def test_c9_is_about_monotone_convergence_and_takes_the_sweeps_smallest(tmp_path):
    from supercav.studies import sweep_report as sr

    frames = {n: sr.read_results(SWEEPS, n) for n in ("prop1_shift", "prop1_random", "prop1_lti", "prop1_worst",
                                                      "case2_n300", "case2_n2000")}
    search = search_rows_from_sweeps(frames)
    from supercav.studies.uncertainty import COUNTEREXAMPLE_COLUMNS, EQ60_COLUMNS

    search[list(COUNTEREXAMPLE_COLUMNS)].to_csv(tmp_path / "prop1_counterexamples.csv", index=False)
    search[list(EQ60_COLUMNS)].to_csv(tmp_path / "prop1_eq60_search.csv", index=False)
    long = {"causal_counterexample": np.nan, "slowest_causal_run": "shift", "slowest_sweep_trials": 100,  # issue 25: C9's
            "slowest_sweep_final_ratio": 0.879, "slowest_long_trials": 400, "slowest_long_final_ratio": 0.0135}  # long run
    pd.DataFrame([dict(long, variant=v) for v in ("paper", "consistent")]).to_csv(tmp_path / "prop1_radius_summary.csv",
                                                                                  index=False)
    c = evaluate_claims(tmp_path).set_index("claim_id")
    assert c.loc["C9", "claim"].startswith("Monotone convergence")
    for v in ("paper", "consistent"):
        ev = c.loc["C9", f"evidence_{v}"]
        assert c.loc["C9", f"verdict_{v}"] == "fails"
        assert "smallest ||Delta|| with a rise 0.7 (" in ev and "sweep=prop1_" in ev
        assert "converges all the same" in ev


def test_rounding_noise_is_written_as_a_bound(committed):
    assert "defect <= 1e-13" in committed.loc["C4", "evidence_paper"]
    assert "same as w/c^2 to <= 1e-11" in committed.loc["C5", "evidence_paper"]
    errata = paper_errata_table(TABLES).set_index("id")
    assert errata.loc["P8", "effect_in_this_run"] == "|(55) - (56)| / (56): <= 1e-14 (rounding)"


def test_eq60_middle_line_misprint_is_in_the_errata():
    (p13,) = [e for e in PAPER_ERRATA if e[0] == "P13"]
    assert "eq. (60)" in p13[1] and "n^2" in p13[3]
