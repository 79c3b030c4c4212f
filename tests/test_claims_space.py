"""The choice space of the claims (supercav.studies.claims.space): every row declared, the region rule, and
each "true by construction" reason checked by a test that fails if the construction were broken."""

import numpy as np
import pandas as pd
import pytest

from supercav.ilc.poilc import AdaptivePOILC, ClassicalPOILC
from supercav.ilc.trials import run_trials
from supercav.ilc.gi import gi_lyapunov_bound, gi_lyapunov_step
from supercav.ilc.lifted import ILCProblem, LiftedPlant
from supercav.studies.claims import (BEYOND_CLAIMS, CHOICES, CLAIMS, FAIR_CLAIMS, PLANT_CLAIMS, ROW_SPACE,
                                     TRUE_BY_CONSTRUCTION, VERDICTS, add_choice_columns, region_text)


def _causal(N, seed):
    rng = np.random.default_rng(seed)
    markov = np.concatenate([[0.0], 1.0 + 0.3 * rng.normal(size=1), 0.5 * rng.normal(size=N)])
    return LiftedPlant.from_markov(markov, N=N)


def test_every_row_is_declared_with_known_choices_and_a_falsifier():
    ids = [c.claim_id for c in (*CLAIMS, *BEYOND_CLAIMS, *PLANT_CLAIMS, *FAIR_CLAIMS)]
    assert sorted(ids) == sorted(ROW_SPACE)
    for cid, space in ROW_SPACE.items():
        assert space.choices and set(space.choices) <= set(CHOICES), cid
        assert len(space.falsifier) > 20, cid
        assert space.region is not None or space.not_swept, cid
    assert TRUE_BY_CONSTRUCTION in VERDICTS


def test_an_undeclared_row_is_an_error_and_a_by_construction_row_gets_its_verdict():
    df = pd.DataFrame([{"claim_id": "C10", "claim": "x", "where": "", "criterion": "", "verdict_paper": "holds",
                        "evidence_paper": "e", "verdict_consistent": "holds", "evidence_consistent": "e", "figure": ""}])
    out = add_choice_columns(df, {})
    assert out.loc[0, "verdict_paper"] == TRUE_BY_CONSTRUCTION and out.loc[0, "evidence_paper"].startswith("e; why true by construction: Delta = -1.2 I")
    assert out.loc[0, "where_paper"].startswith("at the reproduction point only")
    with pytest.raises(KeyError):
        add_choice_columns(df.assign(claim_id="C99"), {})


def test_region_rule_names_a_threshold_and_says_when_it_moves():
    pts = pd.DataFrame([(w, h) for w in (1e-9, 1e-8, 1e-7, 1e-6) for h in (2, 3, 4)], columns=["w", "horizon"])
    fixed = [w <= 1e-8 for w in pts.w]
    assert region_text(pts, fixed, ["w", "horizon"]).startswith("holds for w <= 1e-08, fails above")
    moving = [w <= {2: 1e-7, 3: 1e-8, 4: 1e-8}[h] for w, h in zip(pts.w, pts.horizon)]
    text = region_text(pts, moving, ["w", "horizon"], {"horizon": " s"})
    assert "with t from 1e-08 to 1e-07" in text and "tightest at horizon = 3 s" in text
    assert region_text(pts, [False] * 12, ["w", "horizon"]).startswith("fails on the whole grid (M = 12 points")
    scattered = [(i % 5 == 0) for i in range(12)]
    assert region_text(pts, scattered, ["w", "horizon"]).startswith("holds at 3 of 12 points; fails at 9")


# --------------------------------------------------------------------------------------
# the reasons of the rows that are true by construction
# --------------------------------------------------------------------------------------
def test_c7_gi_residual_evolves_by_the_modes_one_minus_mu_lambda_i_plus_lambda_j():
    # with A = H, B = H^T: R_(k+1) = R_k - mu (M R_k + R_k M), M = H H^T, whose eigenvalues are
    # 1 - mu (lambda_i + lambda_j); bound (56) = 1 / lambda_max(M) puts the extreme mode at exactly -1
    rng = np.random.default_rng(7)
    H = np.tril(rng.normal(size=(5, 5))) + 2 * np.eye(5)
    Qd, P = -np.eye(5), rng.normal(size=(5, 5))
    M, bound = H @ H.T, gi_lyapunov_bound(H)
    mu = 0.7 * bound
    R = Qd - H @ P - P.T @ H.T
    P1 = gi_lyapunov_step(P, H, Qd, mu)
    np.testing.assert_allclose(Qd - H @ P1 - P1.T @ H.T, R - mu * (M @ R + R @ M), atol=1e-10)
    lam, V = np.linalg.eigh(M)
    modes = 1 - mu * (lam[:, None] + lam[None, :])
    Rt = V.T @ R @ V  # R in the eigenbasis of M: each entry is one mode
    np.testing.assert_allclose(V.T @ (R - mu * (M @ R + R @ M)) @ V, modes * Rt, atol=1e-9)
    assert 1 - bound * 2 * lam.max() == pytest.approx(-1.0, abs=1e-12)


def test_c10_a_sign_flip_of_norm_1_2_makes_the_first_trial_rise():
    H = _causal(40, 3)
    problem = ILCProblem(H, np.sin(np.linspace(0, 3, 40)), np.zeros(40), l=1)
    flipped = ILCProblem(LiftedPlant.from_dense(-0.2 * H.dense()), problem.r, problem.d, l=1)  # (I - 1.2 I) H
    for alg in (ClassicalPOILC(w=1e-8), AdaptivePOILC(w=1e-8, Qd=-1.0 if H.dense()[0, 0] > 0 else 1.0)):
        res = run_trials(alg, flipped, 3, model=H, stop_on_divergence=False)
        assert res.error_norms[1] > res.error_norms[0]


def test_o4_the_optimal_gain_never_raises_the_cost_on_a_perfect_model():
    # alpha = 0 is feasible in eq. (43): ||e_(j+1)||^2 + w alpha^2 = ||e_j||^2 - X^2 / (w + ||g||^2) <= ||e_j||^2
    H = _causal(30, 5)
    problem = ILCProblem(H, np.cos(np.linspace(0, 2, 30)), np.zeros(30), l=1)
    for alg in (ClassicalPOILC(w=1e-6), AdaptivePOILC(w=1e-6, Qd=-1.0, P0="identity"),
                AdaptivePOILC(w=1e-6, Qd=-1.0, P0="zero")):
        t = run_trials(alg, problem, 25).table
        actual, predicted = t["cost_actual"].to_numpy()[1:], t["cost_predicted"].to_numpy()[1:]
        np.testing.assert_allclose(actual, predicted, rtol=1e-9)
        assert np.all(predicted <= t["error_norm"].to_numpy()[:-1] ** 2 * (1 + 1e-12))
