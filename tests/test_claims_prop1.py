"""The corrected Proposition 1 (row P1c) and the rows C9, C10: its mathematics, scope and bracket.

The mode gains, the certified radius and the causal worst case (first asked for in issue 17), and
the scope and bracket of issue 25.

The tests on ``reports/tables`` fail on the tables of the base commit 5eda634 (no
``prop1_trial_varying``, no ``r_causal_exact``, a "bracket" that fails in 5 rows) and pass once
the lead regenerates ``reports/``; the others fail on the base commit's code (no
``run_trial_varying``, ``gain_step_rows``, ``rcert_minimum_case``; C9, C10 and P1c evidence).
"""

import numpy as np
import pandas as pd
import pytest

from supercav.studies import prop1_radius as p1
from supercav.studies.claims import CLAIMS, evaluate_claims
from supercav.studies.uncertainty import DeltaSpec, nominal_channel, run_under_delta
from supercav.vehicle.params import load_scenario
from supercav.vehicle.scenario import build_vehicle_ilc

from conftest import ROOT

TABLES = ROOT / "reports" / "tables"
SWEEPS = ROOT / "reports" / "sweeps"
VARIANTS = ("paper", "consistent")


@pytest.fixture(scope="module")
def channels(vehicle):
    sc = load_scenario(ROOT / "data/scenarios/default.toml")
    return {v: nominal_channel(build_vehicle_ilc(vehicle, v, sc), dict(sc.ilc)) for v in VARIANTS}


@pytest.fixture(scope="module")
def radius(channels):
    return {v: p1.radius_table(ch, 100) for v, ch in channels.items()}


def _committed(name):
    path = TABLES / f"{name}.csv"
    assert path.is_file(), f"{name}.csv not in reports/tables (regenerate reports/)"
    return pd.read_csv(path)


# --------------------------------------------------------------------------------------
# scope: a plant that changes between trials
# --------------------------------------------------------------------------------------
def test_trial_varying_run_is_the_fixed_plant_run_when_the_plant_does_not_change(channels):
    ch = channels["paper"]
    D = -0.5 * np.eye(ch.N, k=-3)
    fixed = p1.run_fixed_delta(ch, lambda x: D @ x, 30)
    run = p1.run_trial_varying(ch, lambda t, x: D @ x, 30)
    np.testing.assert_allclose(run["error_norms"], fixed, rtol=1e-9)
    np.testing.assert_allclose(run["incremental_norms"], fixed, rtol=1e-9)
    assert not np.any(run["input_terms"])


@pytest.mark.parametrize("variant, t0, ratio", [("paper", 10, 1.011), ("paper", 60, 82.99),
                                                ("consistent", 10, 87.58), ("consistent", 60, 635.8)])
def test_a_gain_step_between_trials_makes_the_error_rise(channels, radius, variant, t0, ratio):
    """Delta_t = 0.5 r_cert(t0) I from trial t0 on: the error rises at t0 (the review's numbers),
    inside the bounds i - 1 <= ratio <= 1 + i of the input term; the incremental recursion with the
    same Delta_t does not rise; the fixed plant after the switch is monotone on every certified trial."""
    rows = pd.DataFrame(p1.gain_step_rows(channels[variant], radius[variant]["r_cert"], [t0], 100))
    up = rows[rows.gain_step > 0].iloc[0]
    assert up["ratio_at_switch"] == pytest.approx(ratio, rel=1e-3)
    assert (rows["ratio_at_switch"] > 1).all()
    assert (rows["lower_bound"] <= rows["ratio_at_switch"]).all() and (rows["ratio_at_switch"] <= rows["upper_bound"]).all()
    assert (rows["incremental_ratio_at_switch"] <= 1).all()
    assert (rows["trials_after_certified"] == 100 - t0).all() and (rows["rises_after_certified"] == 0).all()
    assert (rows["worst_ratio_after"] < 1).all()


def test_committed_trial_varying_table_shows_the_rise():
    t = _committed("prop1_trial_varying")
    up = t[t.gain_step > 0].set_index(["variant", "switch_trial"])["ratio_at_switch"]
    assert up[("paper", 10)] == pytest.approx(1.011, rel=1e-3) and up[("paper", 60)] == pytest.approx(82.99, rel=1e-3)
    assert up[("consistent", 10)] == pytest.approx(87.58, rel=1e-3) and up[("consistent", 60)] > 600
    assert (t["rises_after_certified"] == 0).all() and (t["incremental_ratio_at_switch"] <= 1).all()


# --------------------------------------------------------------------------------------
# the unproved step: min_t r_cert = sigma_min / sigma_max
# --------------------------------------------------------------------------------------
def test_min_rcert_is_at_trial_one_on_the_channels(channels):
    for v, ch in channels.items():
        kappa = p1.condition_numbers(ch.gi.s, ch.mu, ch.q, 400)
        r = p1.certified_radius(kappa)
        assert abs(r[0] - ch.gi.s[-1] / ch.gi.s[0]) <= 1e-12 * r[0], v  # kappa_1 = (sigma_max / sigma_min)^2
        assert p1.rcert_minimum_case(ch.gi.s, ch.mu) == "bounded", v   # 2 mu sigma_max^2 = 1.8
        assert np.all(kappa[1:] <= kappa[0]), v
        assert np.any(np.diff(kappa) > 0), v  # kappa_t is NOT monotone here (kappa_2 < kappa_3 for paper)
        # with 2 mu sigma_max^2 <= 1 it is
        mu = 0.5 * ch.gi.mu_bound
        assert p1.rcert_minimum_case(ch.gi.s, mu) == "monotone"
        assert np.all(np.diff(p1.condition_numbers(ch.gi.s, mu, ch.q, 400)) <= 1e-12 * kappa[0])


def test_rcert_minimum_cases_are_theorems_and_the_condition_is_needed():
    rng = np.random.default_rng(25)
    for _ in range(200):
        x = np.sort(rng.uniform(1e-3, 0.999, rng.integers(2, 6)))
        sigma, mu = np.sqrt(x), 1.0
        kappa = p1.condition_numbers(sigma, mu, -1.0, 60)
        case = p1.rcert_minimum_case(sigma, mu)
        if case:
            assert np.all(kappa <= kappa[0] * (1 + 1e-12)), x
        if case == "monotone":
            assert np.all(np.diff(kappa) <= 1e-12 * kappa[0]), x
    sigma = np.sqrt([0.5, 0.99])  # x_min > 2 x_max (1 - x_max): kappa_2 = 25 > kappa_1 = 1.98
    assert p1.rcert_minimum_case(sigma, 1.0) == ""
    kappa = p1.condition_numbers(sigma, 1.0, -1.0, 2)
    assert kappa[0] == pytest.approx(1.98) and kappa[1] == pytest.approx(25.25, rel=1e-3)


# --------------------------------------------------------------------------------------
# refinement and bracket
# --------------------------------------------------------------------------------------
def test_rho_bar_refinement_states_its_assumption():
    assert "every earlier trial was monotone" in " ".join(p1.radius_table.__doc__.split())
    nb = (ROOT / "notebooks" / "05_case2.py").read_text()
    assert "assumes ‖e_{t−1}‖ ≤ ‖e_0‖, i.e. that every earlier trial was monotone" in " ".join(nb.replace("# ", "").split())
    assert "the same or another on" not in nb  # the scope claimed before issue 25


def test_bracket_holds_on_every_trial_of_the_nominal_trajectory(radius):
    for v, R in radius.items():
        assert np.all(R["r_cert"] <= R["r_unstructured_exact"] * (1 + 1e-9)), v
        assert np.all(R["r_unstructured_exact"] <= R["r_causal_one_step"] * (1 + 1e-9)), v
        assert np.all(R["r_unstructured_exact"] <= 1 + 1e-12), v  # f(c, rho) <= f(1, rho) = 1 (C10)


def test_committed_radius_table_is_a_bracket_in_every_row():
    t = _committed("prop1_radius")
    assert list(t.columns) == list(p1.RADIUS_COLUMNS)
    assert set(t.variant) == set(VARIANTS) and (t.groupby("variant").size() == 100).all()
    assert (t["r_cert"] <= t["r_unstructured_exact"] * (1 + 1e-9)).all()
    assert (t["r_unstructured_exact"] <= t["r_causal_exact"] * (1 + 1e-9)).all()  # failed in 5 rows before
    fixed = t.dropna(subset=["r_fixed_causal_counterexample"])
    assert len(fixed) and (fixed["r_fixed_causal_counterexample"] >= fixed["r_cert"]).all()
    assert (fixed["r_unstructured_exact"] > fixed["r_fixed_causal_counterexample"]).any()  # not a bracket end


# --------------------------------------------------------------------------------------
# claims rows: P1c, C9, C10
# --------------------------------------------------------------------------------------
SUMMARY = {"variant": "paper", "n_trials": 100, "r_cert_min": 0.0354, "r_cert_min_trial": 1,
           "r_cert_min_proof": "bounded", "r_cert_last": 0.45, "r_cert_refined": 0.067, "r_unstructured_min": 0.136,
           "r_unstructured_min_trial": 8, "r_unstructured_max": 0.98, "r_unstructured_max_trial": 43,
           "r_causal_one_step_min": 0.153, "bracket_rows": 100, "bracket_rows_ordered": 100,
           "causal_counterexample": 0.242, "causal_counterexample_method": "causal_history",
           "verification_runs": 10, "verification_trials_certified": 500, "verification_rises_certified": 0,
           "closest_approach_ratio": 0.999, "sweep_runs_below_rcert": 4, "sweep_rises_below_rcert": 0,
           "cost_delta": 0.2, "cost_text": "x", "switch_runs": 4, "switch_rises": 4, "switch_rise_max": 83.5,
           "switch_text": "t0 = 10: 1.011x", "after_switch_trials_certified": 260, "after_switch_rises_certified": 0,
           "slowest_causal_run": "shift k=3", "slowest_sweep_trials": 100, "slowest_sweep_final_ratio": 0.879,
           "slowest_long_trials": 400, "slowest_long_final_ratio": 0.0135, "large_cases": 2, "large_cases_rising": 1,
           "large_rise_text": "worst case -1.2 I: first rise at trial 1"}


def _p1c(tmp_path, **change):
    pd.DataFrame([dict(SUMMARY, **change)]).to_csv(tmp_path / "prop1_radius_summary.csv", index=False)
    c = evaluate_claims(tmp_path, variants=("paper",)).set_index("claim_id")
    return c.loc["P1c", "verdict_paper"], c.loc["P1c", "evidence_paper"]


def test_p1c_states_its_scope_and_fails_on_a_rise_after_a_switch_or_a_broken_bracket(tmp_path):
    claim = next(c for c in CLAIMS if c.claim_id == "P1c")
    assert "the same on trials t-1 and t" in claim.claim and "not for a plant that changes between trials" in claim.claim
    verdict, ev = _p1c(tmp_path)
    assert verdict == "holds"
    assert "in 100 of 100 trials" in ev and "fixed-plant causal bracket [0.0354, 0.242]" in ev
    assert "rise at the switch in 4 of 4 gain steps (+0.5 r_cert(t0): t0 = 10: 1.011x)" in ev
    assert "sigma_min/sigma_max, proved: kappa_t <= kappa_1" in ev
    assert _p1c(tmp_path, after_switch_rises_certified=1)[0] == "fails"
    assert _p1c(tmp_path, bracket_rows_ordered=99)[0] == "fails"
    assert "measured, not proved" in _p1c(tmp_path, r_cert_min_proof=np.nan)[1]


def test_c9_shows_convergence_with_a_long_run(tmp_path, channels):
    rows = [dict(variant="paper", family="shift", params="k=3; sign=-1", delta_norm=0.99, causal=True, n_trials=100,
                 n_rises=44, worst_ratio=1.02, final_ratio=0.879)]
    pd.DataFrame(rows).to_csv(tmp_path / "prop1_counterexamples.csv", index=False)
    pd.DataFrame([SUMMARY]).to_csv(tmp_path / "prop1_radius_summary.csv", index=False)
    ev = evaluate_claims(tmp_path, variants=("paper",)).set_index("claim_id").loc["C9", "evidence_paper"]
    assert "converges all the same: run for 400 trials it reaches ||e_400||/||e_0|| = 0.0135" in ev
    # the number: the slowest causal run of the sweeps, -0.99 S^3, re-run for 400 trials (exact fast path)
    en = run_under_delta(channels["paper"], DeltaSpec("shift", 0.99, (("k", 3), ("sign", -1))), 400)["error_norms"]
    assert en[100] / en[0] == pytest.approx(0.879, abs=5e-4) and en[400] / en[0] == pytest.approx(0.0135, abs=5e-4)


def test_c10_rests_on_the_runs_and_says_the_radius_bound_decides_it(tmp_path):
    base = {"variant": "paper", "case": "worst case -1.2 I", "delta_norm": 1.2, "final_ratio": 5.0, "worst_ratio": 1.197,
            "rises_beyond_rounding": 40}
    pd.DataFrame([SUMMARY]).to_csv(tmp_path / "prop1_radius_summary.csv", index=False)
    pd.DataFrame([base]).to_csv(tmp_path / "case2_convergence.csv", index=False)
    c = evaluate_claims(tmp_path, variants=("paper",)).set_index("claim_id")
    ev = c.loc["C10", "evidence_paper"]
    assert c.loc["C10", "verdict_paper"] == "holds" and "first rise at trial 1" in ev
    assert "follows from the radius bound" in ev and "f(1, rho) = 1 < 1.2 (largest 0.98, first within 1e-8 of it at trial 43 of 100)" in ev
    pd.DataFrame([dict(base, worst_ratio=0.99, final_ratio=0.5, rises_beyond_rounding=0)]).to_csv(
        tmp_path / "case2_convergence.csv", index=False)
    assert evaluate_claims(tmp_path, variants=("paper",)).set_index("claim_id").loc["C10", "verdict_paper"] == "fails"
    # the count at full precision decides, not the rounded ratio: a rise the 12 digits hide still counts
    pd.DataFrame([dict(base, worst_ratio=1.0, final_ratio=0.5, rises_beyond_rounding=1)]).to_csv(
        tmp_path / "case2_convergence.csv", index=False)
    assert evaluate_claims(tmp_path, variants=("paper",)).set_index("claim_id").loc["C10", "verdict_paper"] == "holds"
    pd.DataFrame([{k: v for k, v in base.items() if k != "rises_beyond_rounding"}]).to_csv(
        tmp_path / "case2_convergence.csv", index=False)
    assert evaluate_claims(tmp_path, variants=("paper",)).set_index("claim_id").loc["C10", "verdict_paper"] == "not evaluated"
    assert p1.one_step_radius(1.0, np.linspace(0.01, 0.99, 9)) == pytest.approx(1.0, rel=1e-12)


# --------------------------------------------------------------------------------------
# the corrected Proposition 1: mode gains, the certified radius, the causal worst case
# --------------------------------------------------------------------------------------
def test_mode_gains_are_the_gi_iterate(channels):
    import copy

    ch = channels["paper"]
    gi = copy.copy(ch.gi)
    gi.start(ch.mu)
    lam = p1.mode_gains(ch.gi.s, ch.mu, ch.q, [1, 2, 7, 30])
    got = []
    for t in range(1, 31):
        gi.advance()
        if t in (1, 2, 7, 30):
            got.append(gi.s * gi.x)
    np.testing.assert_allclose(np.array(got), lam, rtol=1e-12, atol=1e-15)
    assert np.all(lam < 0)  # sign of q on every mode: H P_t is negative definite


def test_certified_radius_is_the_kantorovich_limit_and_f_is_monotone():
    kappa = np.array([1.0, 2.0, 41.4, 797.3])
    np.testing.assert_allclose(p1.one_step_radius(p1.kantorovich_cosine(kappa), 1.0), 1 / np.sqrt(kappa), rtol=1e-12)
    c, rho = np.meshgrid(np.linspace(0.05, 1, 40), np.linspace(0.01, 0.99, 40))
    f = p1.one_step_radius(c, rho)
    assert np.all(np.diff(f, axis=1) > 0)  # up in c
    assert np.all(np.diff(f[:, :-1], axis=0) < 0) and np.allclose(f[:, -1], 1.0)  # down in rho (flat at c = 1)
    # the bound is attained: unstructured exact radius = f(cosine, rho) on a random SPD step
    rng = np.random.default_rng(1)
    Q, _ = np.linalg.qr(rng.standard_normal((20, 20)))
    M = Q @ np.diag(rng.uniform(0.1, 2.0, 20)) @ Q.T
    e = rng.standard_normal(20)
    g = M @ e
    a = e @ g / (1e-3 + g @ g)
    cos = e @ g / (np.linalg.norm(e) * np.linalg.norm(g))
    assert p1.unstructured_radius(e, g, a) == pytest.approx(float(p1.one_step_radius(cos, g @ g / (1e-3 + g @ g))),
                                                            rel=1e-10)


def test_causal_worst_case_is_attained_and_not_beaten():
    from scipy.optimize import minimize

    rng = np.random.default_rng(4)
    n, d = 5, 0.4
    idx = np.tril_indices(n)
    for _ in range(3):
        e, g, a = rng.standard_normal(n), rng.standard_normal(n), 0.4 * rng.standard_normal()
        wc = p1.causal_worst_case(e, g, a, d)
        D = p1.causal_delta_matrix(g, wc["y"], d * (1 + 1e-12))
        assert not np.any(np.triu(D, 1)) and np.linalg.norm(D, 2) <= d * (1 + 1e-9)
        assert np.linalg.norm(e - a * (g + D @ g)) ** 2 == pytest.approx(wc["e_next_sq"], rel=1e-12)

        def neg(p):
            M = np.zeros((n, n))
            M[idx] = p
            return -np.linalg.norm(e - a * (g + d * M / np.linalg.norm(M, 2) @ g)) ** 2

        best = max(-minimize(neg, rng.standard_normal(idx[0].size), method="Nelder-Mead",
                             options={"maxiter": 3000}).fun for _ in range(6))
        assert best <= wc["e_next_sq"] * (1 + 1e-9)
        r = p1.causal_radius(e, g, a)
        if np.isfinite(r) and r > 0:
            assert p1.causal_worst_case(e, g, a, r)["e_next_sq"] == pytest.approx(float(e @ e), rel=1e-10)


@pytest.mark.parametrize("variant", ["paper", "consistent"])
def test_search_at_099_rcert_finds_no_rise_and_above_the_unstructured_radius_one_does(channels, variant):
    """The certificate is not beaten by any family at 0.99 min r_cert; the rank-one worst case
    just above the exact unstructured radius of trial 1 makes that trial rise."""
    ch = channels[variant]
    R = p1.radius_table(ch, 60)
    assert np.all(R["r_cert"] <= R["r_unstructured_exact"] * (1 + 1e-9))
    ver = p1.verification_search(ch, R["r_cert"], [0.99 * R["r_cert"].min()], 60, seed=3, n_random=1,
                                 shifts=(0, 1, 3, 20))
    assert ver["rises_certified"] == 0 and ver["trials_certified"] == ver["runs"] * 60
    assert ver["closest_ratio"] < 1
    above = run_under_delta(ch, DeltaSpec("worst_rank_one", 1.01 * R["r_unstructured_exact"][0],
                                          (("per_trial", True),)), 1)["error_norms"]
    assert above[1] > above[0]


def test_smallest_causal_counterexample_is_a_fixed_causal_plant(channels):
    ch = channels["consistent"]
    res = p1.targeted_counterexample(ch, 1, 40, rel_tol=1e-3)
    assert res["is_causal"] and res["first_rise_trial"] == 1
    assert res["delta_norm"] == pytest.approx(res["one_step_causal_radius"], rel=2e-3)
    assert res["delta_norm"] >= p1.certified_radius(p1.condition_numbers(ch.gi.s, ch.mu, ch.q, 1))[0]


def test_damped_step_is_monotone_against_the_worst_delta(channels):
    ch = channels["paper"]
    for rule in ("online", "a_priori"):
        run = p1.run_damped(ch, 0.5, 60, rule=rule, adversary="worst_rank_one")
        en = run["error_norms"]
        assert np.all(en[1:] <= en[:-1] * (1 + 1e-12)), rule
    undamped = p1.run_damped(ch, 0.5, 60, rule="online")["beta"]
    assert (undamped < 1).any()  # the rule did have to reduce the step


def test_p1c_row_follows_from_its_summary(tmp_path):
    row = {"variant": "paper", "n_trials": 100, "r_cert_min": 0.0354, "r_cert_min_trial": 1, "r_cert_last": 0.45,
           "r_cert_refined": 0.067, "r_unstructured_min": 0.136, "r_unstructured_min_trial": 8,
           "causal_counterexample": 0.242, "causal_counterexample_method": "causal_history",
           "verification_runs": 10, "verification_trials_certified": 500, "verification_rises_certified": 0,
           "closest_approach_ratio": 0.999, "sweep_runs_below_rcert": 4, "sweep_rises_below_rcert": 0,
           "cost_delta": 0.2, "cost_text": "x"}
    row = dict(SUMMARY, **row)
    pd.DataFrame([row]).to_csv(tmp_path / "prop1_radius_summary.csv", index=False)
    c = evaluate_claims(tmp_path, variants=("paper",)).set_index("claim_id")
    assert c.loc["P1c", "verdict_paper"] == "holds" and "causal bracket [0.0354, 0.242]" in c.loc["P1c", "evidence_paper"]
    pd.DataFrame([dict(row, verification_rises_certified=1)]).to_csv(tmp_path / "prop1_radius_summary.csv", index=False)
    assert evaluate_claims(tmp_path, variants=("paper",)).set_index("claim_id").loc["P1c", "verdict_paper"] == "fails"


def test_adversarial_sweep_is_committed_and_current():
    from supercav.studies import sweep_report as sr

    st = sr.sweep_status(SWEEPS, ROOT, ("prop1_adversarial",)).iloc[0]
    assert st["complete"] and st["current"]
    adv = sr.read_results(SWEEPS, "prop1_adversarial")
    found = adv[adv.found.astype(bool)]
    best = found.groupby("variant")["delta_norm"].min()
    assert best["paper"] < 0.3 < 0.7 and best["consistent"] < 0.5  # below the prop1 sweeps' 0.7
    assert (found["delta_norm"] >= found["r_cert_target"]).all()
