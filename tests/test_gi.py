"""Tests of supercav.ilc.gi: the gradient-iterative solver of A X + X^T B = F (Section 3.2)."""

import re

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from supercav.ilc.gi import (
    GIDivergenceError,
    ax_xtb_kron_matrix,
    commutation_matrix,
    exact_lyapunov_solution,
    gi_lyapunov_bound,
    gi_lyapunov_solve,
    gi_lyapunov_step,
    gi_solve,
    gi_step,
    gi_step_bound,
    lyapunov_residual,
    relative_lyapunov_residual,
    solve_ax_xtb_kron,
)


def residual(A, B, F, X):
    return np.linalg.norm(F - A @ X - X.T @ B, "fro")


def well_conditioned_lower(rng, N, spread=0.3):
    """Lower-triangular H = I + spread * strictly-lower noise / sqrt(N) (cond ~ O(1))."""
    return np.eye(N) + spread * np.tril(rng.standard_normal((N, N)), -1) / np.sqrt(N)


def random_sym(rng, N):
    S = rng.standard_normal((N, N))
    return S + S.T


# ---------------------------------------------------------------------------
# exact / Kronecker oracles
# ---------------------------------------------------------------------------
@pytest.mark.parametrize("N", [3, 10, 40])
def test_exact_solution_residual_is_roundoff(N):
    rng = np.random.default_rng(N)
    H = well_conditioned_lower(rng, N)
    Qd = random_sym(rng, N)
    P = exact_lyapunov_solution(H, Qd)
    assert relative_lyapunov_residual(P, H, Qd) <= 1e-12


def test_solutions_are_not_unique():
    # P + H^{-1} S (S skew) also solves H P + P^T H^T = Qd
    rng = np.random.default_rng(1)
    H = well_conditioned_lower(rng, 6)
    P = exact_lyapunov_solution(H, -1.0)
    S = rng.standard_normal((6, 6))
    P2 = P + np.linalg.solve(H, S - S.T)
    assert lyapunov_residual(P2, H, -1.0) <= 1e-12
    assert np.linalg.norm(P2 - P) > 1.0


def test_commutation_and_kron_matrix_apply_the_map():
    rng = np.random.default_rng(2)
    n, m = 3, 4
    A = rng.standard_normal((n, m))
    B = rng.standard_normal((m, n))
    X = rng.standard_normal((m, n))
    T = commutation_matrix(m, n)
    np.testing.assert_array_equal(T @ X.ravel(order="F"), X.T.ravel(order="F"))
    K = ax_xtb_kron_matrix(A, B)
    np.testing.assert_allclose(K @ X.ravel(order="F"), (A @ X + X.T @ B).ravel(order="F"), atol=1e-12)


def test_kron_solve_is_exact_on_consistent_system():
    rng = np.random.default_rng(3)
    n, m = 4, 5
    A = rng.standard_normal((n, m))
    B = rng.standard_normal((m, n))
    F = A @ rng.standard_normal((m, n)) + rng.standard_normal((m, n)).T @ B
    X = solve_ax_xtb_kron(A, B, F)
    assert residual(A, B, F, X) <= 1e-12 * np.linalg.norm(F)


def test_kron_size_limit():
    with pytest.raises(ValueError, match="above the limit"):
        solve_ax_xtb_kron(np.eye(60), np.eye(60), np.eye(60))


# ---------------------------------------------------------------------------
# single steps and bounds
# ---------------------------------------------------------------------------
def test_general_step_equals_special_step():
    rng = np.random.default_rng(4)
    N = 8
    H = rng.standard_normal((N, N))
    Qd = random_sym(rng, N)
    P = rng.standard_normal((N, N))
    mu = 0.5 * gi_lyapunov_bound(H)
    np.testing.assert_allclose(gi_step(P, H, H.T, Qd, mu), gi_lyapunov_step(P, H, Qd, mu), atol=1e-12)


def test_step_bounds_formulas():
    rng = np.random.default_rng(5)
    A = rng.standard_normal((3, 4))
    B = rng.standard_normal((4, 3))
    lam = lambda M: np.linalg.eigvalsh(M @ M.T).max()
    assert gi_step_bound(A, B) == pytest.approx(2 / (lam(A) + lam(B)), rel=1e-12)  # eq. (55)
    H = rng.standard_normal((5, 5))
    assert gi_lyapunov_bound(H) == pytest.approx(1 / lam(H), rel=1e-12)  # eq. (56)
    assert gi_step_bound(H, H.T) == pytest.approx(gi_lyapunov_bound(H), rel=1e-12)


def test_shape_errors_name_the_shapes():
    with pytest.raises(ValueError, match=r"A \(3, 4\), B \(3, 4\), F \(3, 3\)"):
        gi_step(np.zeros((4, 3)), np.zeros((3, 4)), np.zeros((3, 4)), np.zeros((3, 3)), 0.1)
    with pytest.raises(ValueError, match=r"X \(3, 3\)"):
        gi_step(np.zeros((3, 3)), np.zeros((3, 4)), np.zeros((4, 3)), np.zeros((3, 3)), 0.1)
    with pytest.raises(ValueError, match=r"Qd must have the shape of H \(2, 2\)"):
        lyapunov_residual(np.eye(2), np.eye(2), np.eye(3))
    with pytest.raises(ValueError, match="square"):
        gi_lyapunov_bound(np.ones((2, 3)))


# ---------------------------------------------------------------------------
# iterative solve
# ---------------------------------------------------------------------------
@pytest.mark.parametrize("seed", range(4))
def test_gi_converges_on_general_consistent_equation(seed):
    rng = np.random.default_rng(10 + seed)
    n, m = 3, 4
    A = rng.standard_normal((n, m)) + 2 * np.eye(n, m)
    B = rng.standard_normal((m, n))
    F = A @ rng.standard_normal((m, n)) + rng.standard_normal((m, n)).T @ B
    res = gi_solve(A, B, F, tol=1e-10, max_iter=50_000)
    assert res.converged
    assert res.residual <= 1e-10 * np.linalg.norm(F)
    # the Kronecker oracle also solves it exactly; both residuals are ~0
    X_kron = solve_ax_xtb_kron(A, B, F)
    assert residual(A, B, F, X_kron) <= 1e-10 * np.linalg.norm(F)
    assert res.mu == pytest.approx(0.9 * gi_step_bound(A, B))
    assert len(res.residual_history) == res.n_iter + 1


@pytest.mark.parametrize("N", [4, 8, 12])
def test_gi_lyapunov_from_zero_reaches_minimum_norm_solution(N):
    rng = np.random.default_rng(20 + N)
    H = well_conditioned_lower(rng, N)
    Qd = -np.eye(N) + 0.2 * random_sym(rng, N) / N
    res = gi_lyapunov_solve(H, Qd, tol=1e-12, max_iter=50_000)
    assert res.converged
    # GI from X0 = 0 stays in range(L*) and converges to the minimum-norm solution,
    # i.e. the lstsq solution of the Kronecker system (not the particular 0.5 H^-1 Qd)
    X_min = solve_ax_xtb_kron(H, H.T, Qd)
    np.testing.assert_allclose(res.X, X_min, atol=1e-9)
    assert np.linalg.norm(X_min) <= np.linalg.norm(exact_lyapunov_solution(H, Qd)) + 1e-12


@pytest.mark.parametrize("seed", range(5))
def test_residual_monotone_inside_bound(seed):
    rng = np.random.default_rng(30 + seed)
    N = 10
    H = rng.standard_normal((N, N))  # arbitrary, possibly ill-conditioned
    bound = gi_lyapunov_bound(H)
    res = gi_lyapunov_solve(H, -1.0, mu=0.99 * bound, max_iter=300, P0=rng.standard_normal((N, N)))
    r = res.residual_history
    assert np.all(np.diff(r) <= 1e-12 * r[0])
    assert r[-1] < r[0]


@settings(max_examples=30, deadline=None)
@given(
    seed=st.integers(0, 100_000),
    n=st.integers(1, 5),
    m=st.integers(1, 5),
    frac=st.floats(0.05, 0.999),
)
def test_residual_monotone_inside_bound_general_hypothesis(seed, n, m, frac):
    rng = np.random.default_rng(seed)
    A = rng.standard_normal((n, m))
    B = rng.standard_normal((m, n))
    F = rng.standard_normal((n, n))  # possibly inconsistent: residual still non-increasing
    res = gi_solve(A, B, F, mu=frac * gi_step_bound(A, B), max_iter=200,
                   X0=rng.standard_normal((m, n)))
    r = res.residual_history
    assert np.all(np.diff(r) <= 1e-12 * max(r[0], 1.0))


def test_divergence_above_bound_is_recorded():
    rng = np.random.default_rng(40)
    H = well_conditioned_lower(rng, 6)
    bound = gi_lyapunov_bound(H)
    res = gi_lyapunov_solve(H, -1.0, mu=1.5 * bound, allow_unstable_mu=True, max_iter=5000)
    assert res.diverged and not res.converged
    assert res.residual_history[-1] > 1e6 * res.residual_history[0] or not np.isfinite(res.residual)
    # the bound (56) is tight for the Lyapunov case: just above it also grows
    res2 = gi_lyapunov_solve(H, -1.0, mu=1.05 * bound, allow_unstable_mu=True, max_iter=300)
    assert res2.residual_history[-1] > res2.residual_history[0]


@pytest.mark.parametrize("factor", [1.5, 1.0, 0.0, -1.0])
def test_mu_out_of_bounds_raises_with_bound_in_message(factor):
    rng = np.random.default_rng(41)
    A = rng.standard_normal((3, 3))
    bound = gi_step_bound(A, A.T)
    with pytest.raises(ValueError, match=re.escape(f"{bound:.6g}")):
        gi_solve(A, A.T, np.eye(3), mu=factor * bound)
    with pytest.raises(ValueError, match="mu_0"):
        gi_lyapunov_solve(A, -1.0, mu=factor * bound)


def test_gi_solve_other_bad_inputs():
    with pytest.raises(ValueError, match="tol must be > 0"):
        gi_solve(np.eye(2), np.eye(2), np.eye(2), tol=0)
    with pytest.raises(ValueError, match="max_iter"):
        gi_solve(np.eye(2), np.eye(2), np.eye(2), max_iter=-1)
    with pytest.raises(ValueError, match="symmetric"):
        gi_lyapunov_solve(np.eye(2), np.array([[1.0, 1.0], [0.0, 1.0]]))
    with pytest.raises(ValueError, match="invertible"):
        exact_lyapunov_solution(np.zeros((2, 2)), -1.0)
    assert issubclass(GIDivergenceError, ValueError)


def test_qd_scaling_scales_solution():
    # Scaling Qd by c scales the GI iterates from zero by c (notes §4)
    rng = np.random.default_rng(50)
    H = well_conditioned_lower(rng, 5)
    r1 = gi_lyapunov_solve(H, -1.0, max_iter=40, tol=1e-30)
    r3 = gi_lyapunov_solve(H, -3.0, max_iter=40, tol=1e-30)
    np.testing.assert_allclose(r3.X, 3 * r1.X, rtol=1e-12, atol=1e-14)
