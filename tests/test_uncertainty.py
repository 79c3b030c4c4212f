"""Causal uncertainty families and the Proposition 1 counterexample search (supercav.studies.uncertainty)."""

import pickle

import numpy as np
import pytest

from supercav.studies.experiments import adaptive_from_scenario, problem_with_true_plant
from supercav.ilc.trials import run_trials
from supercav.vehicle.params import load_scenario
from supercav.vehicle.scenario import build_vehicle_ilc
from supercav.studies.uncertainty import (CAUSAL_FAMILIES, COUNTEREXAMPLE_COLUMNS, DeltaSpec, default_search_specs,
                                  is_causal, make_delta, nominal_channel, one_trial_terms, run_under_delta,
                                  search_row, shift_apply, spectral_norm, true_plant_row,
                                  worst_rank_one_delta)

from conftest import ROOT


@pytest.fixture(scope="module")
def paper_setup(vehicle):
    scenario = load_scenario(ROOT / "data/scenarios/default.toml")
    return build_vehicle_ilc(vehicle, "paper", scenario), dict(scenario.ilc)


@pytest.fixture(scope="module")
def channel(paper_setup):
    setup, ilc = paper_setup
    return nominal_channel(setup, ilc)


def test_exact_next_error_expression_matches_simulation(paper_setup):
    """||e_(j+1)||^2 = ||e_j||^2 - <e,g>^2/(w+||g||^2) - w alpha^2 - 2 alpha <v, Delta g> + alpha^2 ||Delta g||^2."""
    setup, ilc = paper_setup
    N = setup.H.N
    delta = make_delta(DeltaSpec("causal_random", 0.7, (("seed", (5,)),)), N)
    alg = adaptive_from_scenario(setup, ilc, implementation="literal")
    res = run_trials(alg, problem_with_true_plant(setup.problem, delta), 15, model=setup.H)
    # rebuild g_j = H P_(j+1) e_j from the literal run's inputs: u_(j+1) - u_j = alpha P e_j
    H = setup.H.dense()
    worst = 0.0
    for j in range(15):
        alpha = res.table["alpha"].iloc[j + 1]
        g = H @ (res.u[j + 1] - res.u[j]) / alpha
        terms = one_trial_terms(res.e[j], g, alpha, delta @ g, ilc["w"])
        actual = float(res.e[j + 1] @ res.e[j + 1])
        worst = max(worst, abs(terms["e_next_sq"] - actual) / actual)
    assert worst < 1e-10


def test_fast_search_run_matches_run_trials(paper_setup, channel):
    setup, ilc = paper_setup
    for spec in (DeltaSpec("lti_toeplitz", 0.6, (("seed", (1,)), ("decay", 0.95))),
                 DeltaSpec("dense_gaussian", 0.3, (("seed", (2,)),))):
        delta = make_delta(spec, channel.N)
        ref = run_trials(adaptive_from_scenario(setup, ilc), problem_with_true_plant(setup.problem, delta), 20,
                         model=setup.H).error_norms
        got = run_under_delta(channel, spec, 20)["error_norms"]
        np.testing.assert_allclose(got, ref, rtol=1e-10)
    spec = DeltaSpec("shift", 0.9, (("k", 3), ("sign", -1)))
    S3 = np.eye(channel.N, k=-3)
    ref = run_trials(adaptive_from_scenario(setup, ilc), problem_with_true_plant(setup.problem, -0.9 * S3), 20,
                     model=setup.H).error_norms
    np.testing.assert_allclose(run_under_delta(channel, spec, 20)["error_norms"], ref, rtol=1e-10)


def test_every_delta_of_the_causal_families_is_lower_triangular(channel):
    N = channel.N
    specs = default_search_specs([0.2, 0.9], n_random=2, shifts=(0, 1, 7, N - 1))
    assert {s.family for s in specs} >= set(CAUSAL_FAMILIES)
    eye = np.eye(N)
    for spec in specs:
        if spec.family == "shift":
            D = np.column_stack([shift_apply(eye[:, i], spec.get("k"), spec.get("sign") * spec.delta_norm)
                                 for i in range(N)])
        elif spec.family in ("worst_tril_fixed", "worst_rank_one_fixed"):
            D = run_under_delta(channel, spec, 1)["delta_first"]
        else:
            D = make_delta(spec, N)
            if D is None:  # worst_rank_one: trial-varying, checked below
                continue
        assert np.isclose(spectral_norm(D), spec.delta_norm, rtol=1e-10), spec
        assert is_causal(D) == spec.causal, spec
        if spec.causal:
            assert not np.any(np.triu(D, 1)), spec
    row = search_row(channel, DeltaSpec("worst_rank_one", 0.5), 3)
    assert row["causal"] is False


def test_worst_rank_one_is_the_closed_form_maximiser(channel):
    rng = np.random.default_rng(0)
    e, g = rng.standard_normal(8), rng.standard_normal(8)
    alpha, sigma = 0.7, 0.4
    D = worst_rank_one_delta(e, g, alpha, sigma)
    v = e - alpha * g
    best = np.linalg.norm(v - alpha * D @ g)
    assert np.isclose(best, np.linalg.norm(v) + sigma * abs(alpha) * np.linalg.norm(g), rtol=1e-12)
    assert np.isclose(spectral_norm(D), sigma)
    for _ in range(200):
        R = rng.standard_normal((8, 8))
        R *= sigma / spectral_norm(R)
        assert np.linalg.norm(v - alpha * R @ g) <= best + 1e-12


def test_search_finds_a_constructed_causal_violation(channel):
    """Build, independently of the search, a shift c S^k with |c| < 1 that raises ||e_1||; the search must report it."""
    gi = __import__("copy").copy(channel.gi)
    gi.start(channel.mu)
    gi.advance()
    e0 = channel.e0
    _, g = gi.apply(e0)
    alpha = (e0 @ g) / (channel.w + g @ g)
    found = None
    for k in range(0, 60):
        for sign in (1, -1):
            S = np.eye(channel.N, k=-k)
            e1 = e0 - alpha * (g + sign * 0.95 * S @ g)
            if np.linalg.norm(e1) > 1.001 * np.linalg.norm(e0):
                found = (k, sign, np.linalg.norm(e1) / np.linalg.norm(e0))
                break
        if found:
            break
    assert found is not None, "no rising shift constructed; the test premise changed"
    k, sign, ratio = found
    row = search_row(channel, DeltaSpec("shift", 0.95, (("k", k), ("sign", sign))), 5)
    assert row["causal"] and row["n_rises"] >= 1
    assert row["worst_ratio"] >= ratio * (1 - 1e-12)
    assert row["delta_norm"] < 1


def test_rows_have_the_issue_columns_and_pickle(channel, paper_setup):
    spec = DeltaSpec("shift", 0.2, (("k", 1), ("sign", 1)))
    row = search_row(*pickle.loads(pickle.dumps((channel, spec))), 4)
    assert set(COUNTEREXAMPLE_COLUMNS) <= set(row)
    assert row["params"] == "k=1; sign=1" and row["n_trials"] == 4
    setup, _ = paper_setup
    prow = true_plant_row(channel, setup.H.dense(), channel.e0, "parameter", "nominal", 4)
    assert prow["delta_norm"] < 1e-12 and prow["causal"] and prow["n_rises"] == 0


def test_bad_spec_is_a_clear_error():
    with pytest.raises(ValueError, match="family must be one of"):
        DeltaSpec("gaussian", 0.2)
    with pytest.raises(ValueError, match="delta_norm"):
        DeltaSpec("shift", -1.0)
