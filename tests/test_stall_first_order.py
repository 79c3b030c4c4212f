"""The POILC updates' ``first_order`` column (supercav.ilc.stall's c_j) against an independent computation.

c_j = |<e_j, g_j>| / (||e_j|| ||g_j||) with g_j = H e_j (classical POILC, eq. (44)) or
g_j = H P_{j+1} e_j (adaptive POILC, eq. (50); P_{j+1} one GI step of eq. (54) from P_j). Row j of
the trial table holds c_{j-1}, the direction that formed u_j. Every implementation path (literal,
FFT, spectral, SVD, Toeplitz; run_trials and run_trials_batch) must give the same column.
"""

import numpy as np
import pytest

from supercav.ilc.constrained import ClippedILC
from supercav.ilc.peers import ArimotoPType, QFilteredILC
from supercav.ilc.poilc import AdaptivePOILC, ClassicalPOILC
from supercav.ilc.trials import run_trials, run_trials_batch
from supercav.ilc.gi import DEFAULT_MU_FRACTION, gi_lyapunov_bound
from supercav.ilc.lifted import ILCProblem, LiftedPlant
from supercav.ilc.stall import first_order_decrease, first_order_from_run

N = 24


def _toeplitz_problem(seed=3):
    rng = np.random.default_rng(seed)
    # a lower-triangular Toeplitz H whose H + H^T is indefinite (a sign change in the Markov parameters)
    h = np.r_[0.4, -1.0, 0.6, rng.normal(scale=0.2, size=N - 3)]
    H = LiftedPlant.from_markov(h, N, l=0)
    r = np.sin(np.linspace(0.0, 3.0, N)) + 0.1 * rng.normal(size=N)
    return ILCProblem(H, r, np.zeros(N), l=0), H.dense()


def _independent_cosines(E, directions):
    """|<e, g>| / (||e|| ||g||) by hand (no supercav.ilc.stall); 0 for a zero step (no decrease to make)."""
    out = []
    for e, g in zip(E, directions):
        ng = float(np.sqrt(g @ g))
        out.append(abs(float(np.dot(e, g))) / (float(np.sqrt(e @ e)) * ng) if ng > 0 else 0.0)
    return np.array(out)


def _gi_directions(H, E, qd, mu, P0):
    """g_j = H P_{j+1} e_j with P_{j+1} = P_j + mu H^T (Q_d - H P_j - P_j^T H^T), Q_d = qd I (eq. (54))."""
    P, Qd, out = P0.copy(), qd * np.eye(len(H)), []
    for e in E:
        P = P + mu * H.T @ (Qd - H @ P - P.T @ H.T)
        out.append(H @ (P @ e))
    return out


def _directions(res, H):
    """g_j of a classical or adaptive (P_0 = 0, Q_d = -I) run, by hand."""
    if res.method.startswith("POILC"):
        return [H @ e for e in res.e[:-1]]
    return _gi_directions(H, res.e[:-1], -1.0, DEFAULT_MU_FRACTION * gi_lyapunov_bound(H), np.zeros((N, N)))


@pytest.mark.parametrize("implementation", ["literal", "fast", "auto"])
def test_classical_first_order_column_is_the_cosine_of_e_and_H_e(implementation):
    problem, H = _toeplitz_problem()
    res = run_trials(ClassicalPOILC(w=1e-8, implementation=implementation), problem, 40)
    col = res.table["first_order"].to_numpy()
    assert np.isnan(col[0])  # no update formed u_0
    expected = _independent_cosines(res.e[:-1], [H @ e for e in res.e[:-1]])
    np.testing.assert_allclose(col[1:], expected, rtol=1e-9, atol=1e-15)
    assert expected.max() > 1e-3  # not a trivially zero column


@pytest.mark.parametrize("implementation,P0", [("literal", "zero"), ("literal", "identity"), ("spectral", "zero"),
                                               ("svd", "zero"), ("svd", "identity"), ("toeplitz", "zero")])
def test_adaptive_first_order_column_is_the_cosine_of_e_and_H_P_e(implementation, P0):
    problem, H = _toeplitz_problem()
    alg = AdaptivePOILC(w=1e-8, Qd=-1.0, P0=P0, implementation=implementation)
    res = run_trials(alg, problem, 30)
    P0_dense = np.zeros((N, N)) if P0 == "zero" else np.eye(N)
    expected = _independent_cosines(res.e[:-1], _gi_directions(H, res.e[:-1], -1.0, alg.mu, P0_dense))
    np.testing.assert_allclose(res.table["first_order"].to_numpy()[1:], expected, rtol=1e-7, atol=1e-13)


def test_batch_runner_gives_the_same_first_order_columns_as_single_runs():
    problem, H = _toeplitz_problem()
    algs = [ClassicalPOILC(w=1e-8), AdaptivePOILC(w=1e-8, implementation="spectral"), ArimotoPType(0.5)]
    batch = run_trials_batch(algs, problem, 15)
    single = [run_trials(a, problem, 15) for a in (ClassicalPOILC(w=1e-8),
                                                   AdaptivePOILC(w=1e-8, implementation="spectral"))]
    for b, s in zip(batch[:2], single):  # the batch plant call rounds differently: c_j agrees to rounding
        np.testing.assert_allclose(b.table["first_order"].to_numpy(), s.table["first_order"].to_numpy(),
                                   rtol=1e-9, atol=1e-14)
        np.testing.assert_allclose(b.table["first_order"].to_numpy()[1:],
                                   [first_order_decrease(e, g) for e, g in zip(b.e[:-1], _directions(b, H))],
                                   rtol=1e-7, atol=1e-14)
    assert "first_order" not in batch[2].table  # not a POILC update: computed from H (u_j+1 - u_j) on demand
    du = np.diff(batch[2].u, axis=0)
    np.testing.assert_allclose(first_order_from_run(batch[2], H), _independent_cosines(batch[2].e[:-1], du @ H.T),
                               rtol=1e-12)


@pytest.mark.parametrize("wrap", ["clip", "q_filter"])
def test_wrapped_poilc_drops_the_inner_direction_and_uses_the_applied_step(wrap):
    problem, H = _toeplitz_problem()
    inner = ClassicalPOILC(w=1e-8)
    alg = ClippedILC(inner, -0.3, 0.3) if wrap == "clip" else QFilteredILC(inner, cutoff_hz=10.0, dt=0.01)
    res = run_trials(alg, problem, 20)
    assert "first_order" not in res.table  # the inner c_j is not the direction the wrapper applied
    applied = [H @ d for d in np.diff(res.u, axis=0)]
    np.testing.assert_allclose(first_order_from_run(res, H), _independent_cosines(res.e[:-1], applied), rtol=1e-12)
    assert first_order_from_run(res, H)[0] == pytest.approx(first_order_decrease(res.e[0], H @ (res.u[1] - res.u[0])))
