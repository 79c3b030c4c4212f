"""Gradient-iterative (GI) solution of ``A X + X^T B = F`` (paper Section 3.2).

The GI algorithm of eq. (54) is gradient descent on ``0.5 ||F - A X - X^T B||_F^2``
with step ``mu / 2``: writing ``L(X) = A X + X^T B`` (adjoint
``L*(R) = A^T R + B R^T``), one step is ``X <- X + (mu/2) L*(R)``.  The step
bound of eq. (55) guarantees ``(mu/2) ||L||^2 < 2``, so the residual norm is
non-increasing.  For the Lyapunov-like special case ``A = H``, ``B = H^T``,
``F = Q_d`` symmetric (eq. 52), the bound becomes eq. (56) and is tight:
``||L|| = 2 sigma_max(H)``, so any ``mu > 1 / sigma_max(H)^2`` diverges.

Sign convention: eq. (52) ``H P + P^T H^T = Q_d`` (eq. (1) of the paper writes
``-Q_d``; here the sign lives in ``Q_d`` itself, e.g. ``Q_d = -I``).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import scipy.linalg

__all__ = [
    "GIDivergenceError",
    "GIResult",
    "gi_step",
    "gi_step_bound",
    "gi_lyapunov_bound",
    "gi_lyapunov_step",
    "lyapunov_residual",
    "relative_lyapunov_residual",
    "gi_solve",
    "gi_lyapunov_solve",
    "exact_lyapunov_solution",
    "commutation_matrix",
    "ax_xtb_kron_matrix",
    "solve_ax_xtb_kron",
]

#: Default step as a fraction of the bound mu_0 when ``mu=None``.
DEFAULT_MU_FRACTION = 0.9

#: Largest number of unknowns ``m * n`` accepted by the Kronecker solver.
KRON_MAX_UNKNOWNS = 2500


class GIDivergenceError(ValueError):
    """The GI residual became non-finite or blew up."""


# ---------------------------------------------------------------------------
# validation
# ---------------------------------------------------------------------------
def _matrix(M, name: str) -> np.ndarray:
    """Return a finite 2-D float array or raise ValueError naming it."""
    M = np.asarray(M, dtype=float)
    if M.ndim != 2:
        raise ValueError(f"{name} must be a 2-D array, got shape {M.shape}")
    if not np.all(np.isfinite(M)):
        raise ValueError(f"{name} must be finite")
    return M


def _check_shapes(A, B, F, X=None):
    """Check ``A (n,m)``, ``B (m,n)``, ``F (n,n)``, ``X (m,n)``; return (n, m)."""
    A = _matrix(A, "A")
    B = _matrix(B, "B")
    F = _matrix(F, "F")
    n, m = A.shape
    if B.shape != (m, n) or F.shape != (n, n) or (X is not None and np.shape(X) != (m, n)):
        xs = "" if X is None else f", X {np.shape(X)}"
        raise ValueError(
            "A X + X^T B = F needs A (n, m), X (m, n), B (m, n), F (n, n); got "
            f"A {A.shape}, B {B.shape}, F {F.shape}{xs}"
        )
    return A, B, F


def _square(H, name: str = "H") -> np.ndarray:
    H = _matrix(H, name)
    if H.shape[0] != H.shape[1]:
        raise ValueError(f"{name} must be square, got shape {H.shape}")
    return H


def _check_lyapunov(H, Qd):
    """Validate ``H`` (N, N) and ``Qd`` (N, N) (or a scalar meaning ``q I``)."""
    H = _square(H, "H")
    if np.ndim(Qd) == 0:
        Qd = float(Qd) * np.eye(H.shape[0])
    Qd = _matrix(Qd, "Qd")
    if Qd.shape != H.shape:
        raise ValueError(f"Qd must have the shape of H {H.shape}, got {Qd.shape}")
    return H, Qd


def _real_scalar(value) -> bool:
    """Whether ``value`` is a real number (not a bool, string or array)."""
    return isinstance(value, (int, float, np.integer, np.floating)) and not isinstance(
        value, (bool, np.bool_)
    )


def _check_step(mu) -> float:
    """``mu`` as a finite float > 0 (no bound check), else ValueError."""
    if not _real_scalar(mu) or not np.isfinite(mu) or not mu > 0:
        raise ValueError(f"mu must be a finite number > 0, got {mu!r}")
    return float(mu)


def _check_mu(mu, bound: float, allow_unstable_mu: bool) -> float:
    if not _real_scalar(mu) or not np.isfinite(mu):
        raise ValueError(f"mu must be a finite scalar, got {mu!r}")
    mu = float(mu)
    if not allow_unstable_mu and not (0.0 < mu < bound):
        raise ValueError(
            f"mu must be in (0, mu_0) with mu_0 = {bound:.6g} (eq. 55/56) for guaranteed "
            f"convergence, got mu = {mu:.6g}; pass allow_unstable_mu=True to run anyway"
        )
    return mu


# ---------------------------------------------------------------------------
# steps and bounds
# ---------------------------------------------------------------------------
def gi_step(X, A, B, F, mu: float) -> np.ndarray:
    """One gradient-iterative step for ``A X + X^T B = F``, eq. (54).

    Parameters
    ----------
    X : array_like, shape (m, n)
        Current iterate ``X(j-1)``.
    A : array_like, shape (n, m)
    B : array_like, shape (m, n)
    F : array_like, shape (n, n)
    mu : float
        Step size (convergent for ``0 < mu < gi_step_bound(A, B)``).

    Returns
    -------
    X_next : ndarray, shape (m, n)
        ``(X1 + X2) / 2`` with ``X1 = X + mu A^T R``, ``X2 = X + mu B R^T`` and
        ``R = F - A X - X^T B``.

    Examples
    --------
    >>> gi_step(np.zeros((1, 1)), [[1.0]], [[1.0]], [[2.0]], 0.5)
    array([[1.]])
    """
    A, B, F = _check_shapes(A, B, F, X)
    X = _matrix(X, "X")
    mu = _check_step(mu)
    R = F - A @ X - X.T @ B  # residual of eq. (53)
    X1 = X + mu * (A.T @ R)  # eq. (54)
    X2 = X + mu * (B @ R.T)  # eq. (54)
    return 0.5 * (X1 + X2)  # eq. (54)


def gi_step_bound(A, B) -> float:
    """Step bound ``mu_0`` of eq. (55).

    Parameters
    ----------
    A : array_like, shape (n, m)
    B : array_like, shape (m, n)

    Returns
    -------
    mu_0 : float
        ``2 / (lambda_max(A A^T) + lambda_max(B B^T))``.

    Examples
    --------
    >>> gi_step_bound(np.eye(2), 2 * np.eye(2))
    0.4
    """
    A = _matrix(A, "A")
    B = _matrix(B, "B")
    if B.shape != A.shape[::-1]:
        raise ValueError(f"B must have shape {A.shape[::-1]} (A is {A.shape}), got {B.shape}")
    # lambda_max(M M^T) = ||M||_2^2
    denom = np.linalg.norm(A, 2) ** 2 + np.linalg.norm(B, 2) ** 2
    if denom == 0:
        raise ValueError("A and B are both zero: the GI step bound is undefined")
    return float(2.0 / denom)  # eq. (55)


def gi_lyapunov_bound(H) -> float:
    """Step bound of eq. (56) for ``H P + P^T H^T = Q_d``.

    Parameters
    ----------
    H : array_like, shape (N, N)

    Returns
    -------
    float
        ``1 / lambda_max(H H^T) = sigma_max(H)^-2``.

    Examples
    --------
    >>> gi_lyapunov_bound(2 * np.eye(3))
    0.25
    """
    H = _square(H, "H")
    s = np.linalg.norm(H, 2)
    if s == 0:
        raise ValueError("H is zero: the GI step bound is undefined")
    return float(1.0 / s**2)  # eq. (56)


def gi_lyapunov_step(P, H, Qd, mu: float) -> np.ndarray:
    """One GI step for ``H P + P^T H^T = Q_d`` (eq. 54 with A = H, B = H^T, F = Q_d).

    With ``F = Q_d`` symmetric the residual ``R = Q_d - H P - P^T H^T`` is
    symmetric, so ``X1 = X + mu H^T R`` and ``X2 = X + mu H^T R^T`` coincide and
    the step is ``P + mu H^T R``.

    Parameters
    ----------
    P : array_like, shape (N, N)
    H : array_like, shape (N, N)
    Qd : array_like, shape (N, N), symmetric
    mu : float
        Step, convergent for ``0 < mu < gi_lyapunov_bound(H)``.

    Returns
    -------
    P_next : ndarray, shape (N, N)

    Examples
    --------
    >>> gi_lyapunov_step(np.zeros((1, 1)), [[1.0]], [[-1.0]], 0.5)
    array([[-0.5]])
    """
    H, Qd = _check_lyapunov(H, Qd)
    P = _matrix(P, "P")
    if P.shape != H.shape:
        raise ValueError(f"P must have the shape of H {H.shape}, got {P.shape}")
    mu = _check_step(mu)
    HP = H @ P
    R = Qd - HP - HP.T  # eq. (52) residual
    return P + mu * (H.T @ R)  # eq. (54), X1 = X2


def lyapunov_residual(P, H, Qd) -> float:
    """Frobenius norm of ``H P + P^T H^T - Q_d`` (eq. 52).

    Parameters
    ----------
    P, H : array_like, shape (N, N)
    Qd : array_like, shape (N, N), or scalar q meaning q I

    Returns
    -------
    float

    Examples
    --------
    >>> lyapunov_residual(np.eye(2), np.eye(2), 2.0)
    0.0
    """
    H, Qd = _check_lyapunov(H, Qd)
    P = _matrix(P, "P")
    if P.shape != H.shape:
        raise ValueError(f"P must have the shape of H {H.shape}, got {P.shape}")
    HP = H @ P
    return float(np.linalg.norm(HP + HP.T - Qd, "fro"))


def relative_lyapunov_residual(P, H, Qd) -> float:
    """``||H P + P^T H^T - Q_d||_F / ||Q_d||_F``.

    Parameters
    ----------
    P, H : array_like, shape (N, N)
    Qd : array_like, shape (N, N), or scalar

    Returns
    -------
    float

    Examples
    --------
    >>> relative_lyapunov_residual(np.zeros((2, 2)), np.eye(2), -1.0)
    1.0
    """
    H, Qd = _check_lyapunov(H, Qd)
    nq = np.linalg.norm(Qd, "fro")
    if nq == 0:
        raise ValueError("Qd is zero: the relative residual is undefined")
    return float(lyapunov_residual(P, H, Qd) / nq)


# ---------------------------------------------------------------------------
# iterative solver
# ---------------------------------------------------------------------------
@dataclass
class GIResult:
    """Result of :func:`gi_solve`.

    Attributes
    ----------
    X : ndarray, shape (m, n)
        Last iterate.
    residual_history : ndarray, shape (n_iter + 1,)
        ``||F - A X(j) - X(j)^T B||_F`` for ``j = 0 .. n_iter`` (index 0 is ``X0``).
    n_iter : int
    converged : bool
        True when the relative residual reached ``tol``.
    mu : float
    mu_bound : float
        The bound ``mu_0`` of eq. (55).
    diverged : bool
        True when the run stopped on a non-finite or blown-up residual
        (only possible with ``allow_unstable_mu=True``).
    """

    X: np.ndarray
    residual_history: np.ndarray
    n_iter: int
    converged: bool
    mu: float
    mu_bound: float
    diverged: bool = False

    @property
    def residual(self) -> float:
        """Final residual norm."""
        return float(self.residual_history[-1])


def gi_solve(
    A,
    B,
    F,
    mu: float | None = None,
    X0=None,
    tol: float = 1e-10,
    max_iter: int = 10_000,
    allow_unstable_mu: bool = False,
    divergence_factor: float = 1e12,
) -> GIResult:
    """Iterate eq. (54) until the relative residual is below ``tol``.

    Parameters
    ----------
    A : array_like, shape (n, m)
    B : array_like, shape (m, n)
    F : array_like, shape (n, n)
    mu : float, optional
        Step; default ``DEFAULT_MU_FRACTION * mu_0`` (0.9 of the bound of eq. 55).
        Values outside ``(0, mu_0)`` raise ValueError unless ``allow_unstable_mu``.
    X0 : array_like, shape (m, n), optional
        Initial iterate (default zero; from zero GI converges to the
        minimum-norm least-squares solution).
    tol : float, optional
        Stop when ``||R||_F <= tol * ||F||_F`` (absolute ``tol`` if F = 0).
    max_iter : int, optional
    allow_unstable_mu : bool, optional
        Accept any ``mu > 0`` and, on divergence, stop and record instead of raising.
    divergence_factor : float, optional
        The run counts as divergent when the residual exceeds
        ``divergence_factor`` times the initial one, or is non-finite.

    Returns
    -------
    GIResult

    Examples
    --------
    >>> res = gi_solve(np.eye(2), np.eye(2), 2 * np.eye(2))
    >>> res.converged, np.allclose(res.X + res.X.T, 2 * np.eye(2))
    (True, True)
    """
    A, B, F = _check_shapes(A, B, F, X0)
    bound = gi_step_bound(A, B)
    mu = DEFAULT_MU_FRACTION * bound if mu is None else _check_mu(mu, bound, allow_unstable_mu)
    if mu <= 0:
        raise ValueError(f"mu must be > 0, got {mu}")
    if not _real_scalar(tol) or not tol > 0:
        raise ValueError(f"tol must be > 0 (a number), got {tol!r}")
    if not _real_scalar(max_iter) or int(max_iter) != max_iter or max_iter < 0:
        raise ValueError(f"max_iter must be an integer >= 0, got {max_iter!r}")
    if not _real_scalar(divergence_factor) or not np.isfinite(divergence_factor) \
            or not divergence_factor >= 1:
        raise ValueError(f"divergence_factor must be a finite number >= 1, got {divergence_factor!r}")
    n, m = A.shape
    X = np.zeros((m, n)) if X0 is None else _matrix(X0, "X0").copy()

    with np.errstate(over="ignore", invalid="ignore"):
        scale = float(np.linalg.norm(F, "fro")) or 1.0
    R = F - A @ X - X.T @ B
    with np.errstate(over="ignore", invalid="ignore"):
        history = [float(np.linalg.norm(R, "fro"))]
    limit = divergence_factor * max(history[0], np.finfo(float).tiny)
    converged = history[0] <= tol * scale
    diverged = False
    it = 0
    if not (np.isfinite(history[0]) and np.isfinite(scale)):
        if not allow_unstable_mu:
            raise GIDivergenceError(
                f"GI residual is {history[0]:.3g} at iteration 0 (||F||_F = {scale:.3g}): the "
                "data are too large to iterate on in floating point; rescale F"
            )
        converged, diverged = False, True
        max_iter = 0
    while not converged and it < max_iter:
        X = X + 0.5 * mu * (A.T @ R + B @ R.T)  # eq. (54): (X1 + X2) / 2
        R = F - A @ X - X.T @ B
        it += 1
        res = float(np.linalg.norm(R, "fro"))
        history.append(res)
        if not np.isfinite(res) or res > limit:
            if not allow_unstable_mu:
                raise GIDivergenceError(
                    f"GI residual became {res:.3g} at iteration {it} (initial {history[0]:.3g}) "
                    f"with mu = {mu:.6g}, mu_0 = {bound:.6g}"
                )
            diverged = True
            break
        converged = res <= tol * scale
    return GIResult(
        X=X,
        residual_history=np.asarray(history),
        n_iter=it,
        converged=bool(converged),
        mu=mu,
        mu_bound=bound,
        diverged=diverged,
    )


def gi_lyapunov_solve(H, Qd, mu: float | None = None, P0=None, **kwargs) -> GIResult:
    """Solve ``H P + P^T H^T = Q_d`` (eq. 52) by GI with the bound of eq. (56).

    Parameters
    ----------
    H : array_like, shape (N, N)
    Qd : array_like, shape (N, N), symmetric, or scalar q meaning q I
    mu : float, optional
        Step in ``(0, 1 / lambda_max(H H^T))``; default 0.9 of the bound.
    P0 : array_like, shape (N, N), optional
        Initial iterate (default zero).
    **kwargs
        Passed to :func:`gi_solve` (``tol``, ``max_iter``, ``allow_unstable_mu``, ...).

    Returns
    -------
    GIResult
        ``X`` holds ``P``; ``mu_bound`` equals eq. (56).

    Examples
    --------
    >>> res = gi_lyapunov_solve(np.eye(3), -1.0)
    >>> np.allclose(res.X, -0.5 * np.eye(3))
    True
    """
    H, Qd = _check_lyapunov(H, Qd)
    if not np.allclose(Qd, Qd.T, rtol=0, atol=1e-12 * max(1.0, np.abs(Qd).max())):
        raise ValueError("Qd must be symmetric for H P + P^T H^T = Qd to be solvable")
    return gi_solve(H, H.T, Qd, mu=mu, X0=P0, **kwargs)


def exact_lyapunov_solution(H, Qd, max_condition: float | None = 1e12) -> np.ndarray:
    """The particular solution ``P = 0.5 H^{-1} Q_d`` of ``H P + P^T H^T = Q_d``.

    Valid for symmetric ``Q_d`` and invertible ``H`` (then ``H P = Q_d / 2`` is
    symmetric).  Solutions are not unique: ``P + H^{-1} S`` also solves it for
    any skew-symmetric ``S``.

    Parameters
    ----------
    H : array_like, shape (N, N), invertible
    Qd : array_like, shape (N, N), symmetric, or scalar
    max_condition : float or None, optional
        Raise ValueError if ``cond(H)`` exceeds this (the computed inverse would
        be dominated by rounding); None skips the check.

    Returns
    -------
    P : ndarray, shape (N, N)

    Examples
    --------
    >>> P = exact_lyapunov_solution(2 * np.eye(2), -1.0)
    >>> np.allclose(P, -0.25 * np.eye(2))
    True
    """
    H, Qd = _check_lyapunov(H, Qd)
    if not np.allclose(Qd, Qd.T, rtol=0, atol=1e-12 * max(1.0, np.abs(Qd).max())):
        raise ValueError("Qd must be symmetric for P = 0.5 H^-1 Qd to solve H P + P^T H^T = Qd")
    if max_condition is not None:
        with np.errstate(divide="ignore", invalid="ignore"):
            cond = float(np.linalg.cond(H))
        if not np.isfinite(cond) or cond > max_condition:
            raise ValueError(
                f"H must be invertible and well conditioned for the exact solution: condition "
                f"number {cond:.3g} exceeds max_condition = {max_condition:.3g}"
            )
    try:
        return 0.5 * scipy.linalg.solve(H, Qd)
    except (np.linalg.LinAlgError, scipy.linalg.LinAlgError) as exc:
        raise ValueError(f"H must be invertible for the exact solution: {exc}") from exc


# ---------------------------------------------------------------------------
# Kronecker oracle
# ---------------------------------------------------------------------------
def commutation_matrix(m: int, n: int) -> np.ndarray:
    """Commutation matrix ``T`` with ``vec(X^T) = T vec(X)`` for ``X`` of shape (m, n).

    ``vec`` stacks columns (Fortran order).

    Parameters
    ----------
    m, n : int

    Returns
    -------
    T : ndarray, shape (m n, m n)

    Examples
    --------
    >>> X = np.arange(6.0).reshape(2, 3)
    >>> T = commutation_matrix(2, 3)
    >>> np.array_equal(T @ X.ravel(order="F"), X.T.ravel(order="F"))
    True
    """
    T = np.zeros((m * n, m * n))
    i, j = np.meshgrid(np.arange(m), np.arange(n), indexing="ij")
    # X[i, j] is vec(X)[i + j m] and vec(X^T)[j + i n]
    T[(j + i * n).ravel(), (i + j * m).ravel()] = 1.0
    return T


def ax_xtb_kron_matrix(A, B) -> np.ndarray:
    """Matrix ``K`` of the linear map ``vec(X) -> vec(A X + X^T B)``.

    ``K = (I_n kron A) + (B^T kron I_n) T_{m,n}``, with ``T`` from
    :func:`commutation_matrix` and column-stacking ``vec``.

    Parameters
    ----------
    A : array_like, shape (n, m)
    B : array_like, shape (m, n)

    Returns
    -------
    K : ndarray, shape (n^2, m n)

    Examples
    --------
    >>> ax_xtb_kron_matrix([[1.0]], [[2.0]])
    array([[3.]])
    """
    A = _matrix(A, "A")
    B = _matrix(B, "B")
    n, m = A.shape
    if B.shape != (m, n):
        raise ValueError(f"B must have shape {(m, n)} (A is {A.shape}), got {B.shape}")
    if m * n > KRON_MAX_UNKNOWNS:
        raise ValueError(
            f"the Kronecker form has m * n = {m * n} unknowns, above the limit "
            f"KRON_MAX_UNKNOWNS = {KRON_MAX_UNKNOWNS}; use gi_solve for large sizes"
        )
    return np.kron(np.eye(n), A) + np.kron(B.T, np.eye(n)) @ commutation_matrix(m, n)


def solve_ax_xtb_kron(A, B, F) -> np.ndarray:
    """Minimum-norm least-squares solution of ``A X + X^T B = F`` by vec/Kronecker.

    Solves ``K vec(X) = vec(F)`` (see :func:`ax_xtb_kron_matrix`) with
    ``np.linalg.lstsq``; exact when the equation is consistent.  For small sizes
    only (``m n <= KRON_MAX_UNKNOWNS``).

    Parameters
    ----------
    A : array_like, shape (n, m)
    B : array_like, shape (m, n)
    F : array_like, shape (n, n)

    Returns
    -------
    X : ndarray, shape (m, n)

    Examples
    --------
    >>> solve_ax_xtb_kron([[1.0]], [[1.0]], [[4.0]])
    array([[2.]])
    """
    A, B, F = _check_shapes(A, B, F)
    n, m = A.shape
    K = ax_xtb_kron_matrix(A, B)
    x, *_ = np.linalg.lstsq(K, F.ravel(order="F"), rcond=None)
    return x.reshape((m, n), order="F")
