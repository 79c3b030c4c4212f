"""What an ILC method can learn: the split of the error into its learnable part and the floor e*.

Every error of a run on the lifted plant is ``e_j = (r - d) - H u_j`` (eq. (37)), so every run shares
the least-squares floor ``e* = (I - U U^T)(r - d)``, with U an orthonormal basis of the range of H.
H of a plant with a discrete zero outside the unit circle at radius rho is invertible but has one
singular value of order ``rho^-N sigma_max`` per such zero: in double precision those directions are
rounding noise (below ``N eps sigma_max``), and no method learns them in any number of trials it can
run. Here "the range of H" is the span of the left singular vectors with ``sigma > rtol sigma_max``
(a stated rank tolerance, default ``N eps``, numpy's ``matrix_rank`` and
:func:`supercav.ilc.stall.reachable_floor`'s), so

    r - d = e_learnable + e*,   e_learnable in range_rtol(H),   e* orthogonal to it.

:func:`learnable_split` computes the split in double precision (SVD). :func:`smallest_singular`
computes the smallest singular values of a lower-triangular Toeplitz H and their left singular
vectors in extended precision (mpmath) where they are below the double-precision floor: block
inverse iteration on ``H^-T H^-1`` (whose dominant eigenvectors are H's left singular vectors of the
smallest singular values), the inverse applied as a convolution with the inverse's Markov
parameters, at the digits the separation of the singular values needs, bounded in time.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass

import numpy as np

__all__ = ["DEFAULT_TARGET", "LearnableSplit", "SmallSingular", "default_rtol", "learnable_split",
           "relative_to_learnable", "trials_to_target", "toeplitz_markov", "smallest_singular",
           "needed_digits", "unlearnable_count"]

#: The fraction of ||e_0 - e*|| that counts as learned (the issue's 1e-3).
DEFAULT_TARGET = 1e-3
#: Largest working precision (decimal digits) :func:`smallest_singular` accepts; beyond it the run would be slow.
MAX_DIGITS = 2000


def _dense(H) -> np.ndarray:
    return np.asarray(H.dense() if hasattr(H, "dense") else H, dtype=float)


def default_rtol(N: int) -> float:
    """The default rank tolerance relative to sigma_max: ``N eps`` (numpy's ``matrix_rank``)."""
    return float(N * np.finfo(float).eps)


@dataclass(frozen=True)
class LearnableSplit:
    """``r - d = e_learnable + e_star`` (double precision, SVD with rank tolerance ``rtol``).

    Attributes
    ----------
    e_learnable, e_star : ndarray, shape (N,)
        The projection on the span of the left singular vectors with ``sigma > rtol sigma_max`` and
        its orthogonal complement (the floor no input reaches).
    rank : int
        Singular values above the tolerance.
    rtol : float
        The rank tolerance relative to sigma_max.
    sigma : ndarray
        The singular values of H (double precision, descending; those below ``N eps sigma_max`` are
        rounding noise).
    """

    e_learnable: np.ndarray
    e_star: np.ndarray
    rank: int
    rtol: float
    sigma: np.ndarray

    @property
    def learnable_fraction(self) -> float:
        """``||e_learnable|| / ||r - d||`` (1 for a reachable reference)."""
        total = math.hypot(float(np.linalg.norm(self.e_learnable)), float(np.linalg.norm(self.e_star)))
        return float(np.linalg.norm(self.e_learnable) / total) if total > 0 else float("nan")

    @property
    def unlearnable_norm(self) -> float:
        """``||e*||``."""
        return float(np.linalg.norm(self.e_star))


def learnable_split(H, e0, rtol: float | None = None) -> LearnableSplit:
    """Split ``e0 = r - d`` into its part in the range of H and the floor ``e* = (I - U U^T) e0``.

    Parameters
    ----------
    H : LiftedPlant or array_like, shape (N, N)
    e0 : array_like, shape (N,)
        The error of u = 0 (``r - d``); any ``e_j`` of a run gives the same ``e*``.
    rtol : float, optional
        Rank tolerance relative to sigma_max (default :func:`default_rtol`).

    Returns
    -------
    LearnableSplit

    Examples
    --------
    >>> s = learnable_split(np.diag([1.0, 0.0]), [3.0, 4.0])
    >>> s.e_star.tolist(), s.rank, round(s.learnable_fraction, 12)
    ([0.0, 4.0], 1, 0.6)
    """
    A = _dense(H)
    e0 = np.asarray(e0, dtype=float)
    if A.ndim != 2 or A.shape[0] != A.shape[1] or e0.shape != (A.shape[0],):
        raise ValueError(f"learnable_split needs a square H and a vector of its size, got {A.shape} and {e0.shape}")
    rtol = default_rtol(A.shape[0]) if rtol is None else float(rtol)
    if not (np.isfinite(rtol) and 0 < rtol < 1):
        raise ValueError(f"rtol must be in (0, 1), got {rtol!r}")
    U, s, _ = np.linalg.svd(A)
    keep = s > rtol * s[0]
    Ur = U[:, keep]
    learn = Ur @ (Ur.T @ e0)
    return LearnableSplit(learn, e0 - learn, int(keep.sum()), rtol, s)


def relative_to_learnable(E, e_star) -> np.ndarray:
    """``||e_j - e*|| / ||e_0 - e*||`` for the rows ``e_j`` of ``E`` (NaN if e_0 = e*)."""
    E = np.atleast_2d(np.asarray(E, dtype=float))
    d = np.linalg.norm(E - np.asarray(e_star, dtype=float)[None, :], axis=1)
    return d / d[0] if d[0] > 0 else np.full(d.shape, np.nan)


def trials_to_target(ratios, target: float = DEFAULT_TARGET) -> float:
    """The first trial j with ``ratios[j] <= target`` (NaN if none; ratios[0] is trial 0).

    Examples
    --------
    >>> trials_to_target([1.0, 0.1, 1e-4], 1e-3)
    2.0
    """
    r = np.asarray(ratios, dtype=float)
    hit = np.flatnonzero(r <= target)
    return float(hit[0]) if hit.size else float("nan")


# --------------------------------------------------------------------------------------
# extended precision
# --------------------------------------------------------------------------------------
def toeplitz_markov(H, rtol: float = 1e-12) -> np.ndarray:
    """The first column of a lower-triangular Toeplitz H (its Markov parameters h_l, h_l+1, ...).

    Raises ValueError if H is not lower-triangular Toeplitz (to ``rtol`` of its largest entry) or h_l = 0.
    """
    A = _dense(H)
    h = A[:, 0].copy()
    N = A.shape[0]
    scale = float(np.max(np.abs(A))) if A.size else 0.0
    rebuilt = np.zeros_like(A)
    for k in range(N):
        rebuilt[k:, k] = h[:N - k]
    if h.size == 0 or h[0] == 0 or np.max(np.abs(rebuilt - A)) > rtol * scale:
        raise ValueError("toeplitz_markov needs a lower-triangular Toeplitz H with h_l != 0 (an LTI plant's lifted model)")
    return h


def unlearnable_count(zeros, N: int, rtol: float) -> int:
    """Discrete zeros z with ``|z|^-N < rtol``: the expected number of singular values below ``rtol sigma_max``.

    (Each zero outside the unit circle gives one singular value of order ``|z|^-N sigma_max``.)
    """
    z = np.abs(np.asarray(zeros, dtype=complex))
    return int(np.sum((z > 1.0) & (-N * np.log10(np.maximum(z, 1.0)) < math.log10(rtol))))


def needed_digits(zeros, N: int, k: int) -> int:
    """Working digits for the k smallest singular values: ``2 (p_1 - p_k) + 40`` with ``p_i = N log10 |z_i|``.

    The k-th direction is the k-th largest eigenvalue of ``H^-T H^-1``; separating it from the first
    in one block needs about twice the decades between their singular values, plus the answer's digits.
    """
    logs = sorted((N * math.log10(abs(z)) for z in np.asarray(zeros, dtype=complex) if abs(z) > 1.0), reverse=True)
    logs = logs + [0.0] * k
    return int(math.ceil(2.0 * (logs[0] - logs[k - 1]) + 40))


@dataclass(frozen=True)
class SmallSingular:
    """The k smallest singular values of a lower-triangular Toeplitz H in extended precision.

    Attributes
    ----------
    sigma_ratio_log10 : ndarray, shape (k,)
        ``log10(sigma_i / sigma_max)``, ascending sigma_i (sigma_max from double precision: it is
        resolved there).
    sigma_ratio : ndarray, shape (k,)
        The same as floats (0.0 below the double range, ~1e-308: then read the log10).
    directions : ndarray, shape (N, k)
        The left singular vectors (rounded to double), unit norm.
    digits : int
        Working precision (decimal digits).
    iterations : int
        Block inverse iterations done.
    ritz_change : float
        Relative change of the Ritz values over the last iteration (the stopping test).
    seconds : float
    """

    sigma_ratio_log10: np.ndarray
    sigma_ratio: np.ndarray
    directions: np.ndarray
    digits: int
    iterations: int
    ritz_change: float
    seconds: float


def smallest_singular(H, k: int = 1, digits: int = 40, max_iter: int = 60, rtol: float = 1e-20,
                      max_seconds: float = 120.0) -> SmallSingular:
    """The k smallest singular values of a lower-triangular Toeplitz H and their left singular vectors, in mpmath.

    Block inverse iteration on ``A = H^-T H^-1``: ``X <- orth(A X)``, Rayleigh-Ritz on ``X^T A X``,
    until the Ritz values change by less than ``rtol`` relatively. ``H^-1`` is lower-triangular
    Toeplitz with first column c, ``c_0 = 1/h_0``, ``c_n = -(1/h_0) sum_{i=1..n} h_i c_{n-i}``,
    applied as a convolution; ``H^-T x`` is the reversed convolution of the reversed x.

    Parameters
    ----------
    H : LiftedPlant or array_like
        Lower-triangular Toeplitz (:func:`toeplitz_markov`); its entries are taken as exact.
    k : int
        How many of the smallest singular values.
    digits : int
        Working precision in decimal digits, in [20, MAX_DIGITS] (:func:`needed_digits`).
    max_iter : int
    rtol : float
        Stopping tolerance on the Ritz values.
    max_seconds : float
        Wall-clock bound: raises TimeoutError beyond it (the cost is about ``k N^2`` operations at
        ``digits`` per iteration).

    Returns
    -------
    SmallSingular
    """
    import mpmath

    if not (isinstance(k, int) and k >= 1):
        raise ValueError(f"k must be an integer >= 1, got {k!r}")
    if not (isinstance(digits, int) and 20 <= digits <= MAX_DIGITS):
        raise ValueError(f"digits must be an integer in [20, {MAX_DIGITS}], got {digits!r}")
    h = toeplitz_markov(H)
    N = h.size
    if k > N:
        raise ValueError(f"k = {k} exceeds N = {N}")
    sigma_max = float(np.linalg.norm(_dense(H), 2))
    start = time.perf_counter()
    ctx = mpmath.MPContext()
    ctx.dps = digits
    mpf, fdot = ctx.mpf, ctx.fdot
    hm = [mpf(float(x)) for x in h]
    inv0 = 1 / hm[0]
    c = [inv0]
    for n in range(1, N):  # c_n = -(1/h_0) sum_{i=1..n} h_i c_{n-i}
        c.append(-inv0 * fdot(hm[1:n + 1], c[n - 1::-1]))
    c_rev = c[::-1]

    def inv(x):  # H^-1 x: y_n = sum_{i<=n} c_{n-i} x_i
        return [fdot(c_rev[N - 1 - n:], x[:n + 1]) for n in range(N)]

    def inv_t(x):  # H^-T x = reverse(H^-1 reverse(x))
        return inv(x[::-1])[::-1]

    def apply(x):
        return inv_t(inv(x))

    def orth(cols):  # modified Gram-Schmidt, twice
        out = []
        for v in cols:
            v = list(v)
            for _ in range(2):
                for q in out:
                    a = fdot(q, v)
                    v = [vi - a * qi for vi, qi in zip(v, q)]
            nrm = ctx.sqrt(fdot(v, v))
            out.append([vi / nrm for vi in v])
        return out

    # deterministic start: the geometric vectors of the zeros would do; a fixed pseudo-random block is plainer
    rng = np.random.default_rng(20261223)
    X = orth([[mpf(float(v)) for v in rng.standard_normal(N)] for _ in range(k)])
    ritz_old, change, it = None, float("inf"), 0
    for it in range(1, max_iter + 1):
        Y = [apply(x) for x in X]
        B = ctx.matrix(k, k)
        for a in range(k):
            for b in range(k):
                B[a, b] = fdot(X[a], Y[b])
        B = (B + B.T) / 2
        ev, Q = ctx.eigsy(B)
        order = sorted(range(k), key=lambda i: -ev[i])  # largest eigenvalue of A = smallest sigma
        ritz = [ev[i] for i in order]
        # the next block: orth(A X) rotated by the Ritz vectors
        Yr = [[ctx.fsum(Q[b, i] * Y[b][n] for b in range(k)) for n in range(N)] for i in order]
        X = orth(Yr)
        if ritz_old is not None:
            change = float(max(abs((r1 - r0) / r1) for r0, r1 in zip(ritz_old, ritz)))
            if change < rtol:
                break
        ritz_old = ritz
        if time.perf_counter() - start > max_seconds:
            raise TimeoutError(f"smallest_singular: {it} iterations at {digits} digits took more than "
                               f"{max_seconds:g} s (N = {N}, k = {k})")
    # final Ritz values of the converged block
    Y = [apply(x) for x in X]
    lam = [fdot(x, y) for x, y in zip(X, Y)]  # ~ sigma_i^-2
    log10_ratio = np.array([float(-0.5 * ctx.log10(l)) - math.log10(sigma_max) for l in lam])
    directions = np.array([[float(v) for v in x] for x in X]).T
    return SmallSingular(log10_ratio, np.power(10.0, log10_ratio), directions, digits, it, change,
                         time.perf_counter() - start)
