"""Exact fast paths for the parameter-optimal ILC updates (same mathematics, less arithmetic).

The literal implementations in :mod:`supercav.ilc.poilc` are the reference; every path here
computes the same iterates up to rounding (tests require every ``||e_j||`` within 1e-9
relative over 200 trials).  :class:`~supercav.ilc.poilc.ClassicalPOILC` and
:class:`~supercav.ilc.poilc.AdaptivePOILC` reach them through their ``implementation`` option.

Paths
-----
``classical`` (Toeplitz plants)
    ``H e`` by an FFT Toeplitz product (:class:`ToeplitzOperator`, the arithmetic of
    ``scipy.linalg.matmul_toeplitz`` with the column's spectrum cached), O(N log N) per
    trial instead of O(N^2); dense product for non-Toeplitz (time-varying) plants.
``spectral`` (any plant, ``Qd = q I``, ``P0 = 0``)
    Every iterate is a polynomial in the Gram matrix ``H H^T = U diag(lam) U^T``:
    ``P_j = H^T U diag(c_j) U^T``, ``c_{j+1} = mu q + (1 - 2 mu lam) c_j``, ``c_0 = 0``, so
    ``H P_j = (q/2)(I - (I - 2 mu H H^T)^j)`` and the residual of eq. (52) is
    ``||q - 2 lam c_j||``, exact.  One ``eigh`` (driver ``evd``; for a Toeplitz H of
    :func:`toeplitz_gram`, ``H H^T = J H^T H J``), then an O(N) GI step and, to apply
    ``P_j`` to the measured ``e``, two passes of ``U`` and one ``H^T`` product per trial.
    Squared condition number: ``eigh`` errs by ``~eps lam_max`` per eigenvalue and
    ``lam c_j`` is Lipschitz in ``lam`` (constant ``mu |q| j``), so ``H P_j`` errs by
    ``~j eps |q|`` whatever ``kappa(H H^T)`` (tests: within 1e-11 of the literal path up to
    ``kappa = 1e48``).  Above ``SPECTRAL_MAX_KAPPA = 1 / eps`` the smallest computed
    eigenvalues have no correct digit (``lam_min <= 0`` counts as infinite) and the path
    hands over to ``svd``, whose ``s^2`` err by ``~eps s_max s`` only (RuntimeWarning).
``svd`` (any plant, any symmetric ``Qd``, any ``P0``)
    With ``H = U S V^T`` write ``P = V X U^T``.  Then ``H P = U S X U^T`` and the GI step
    ``P <- P + mu H^T (Qd - H P - P^T H^T)`` becomes
    ``X <- X + mu S (Qhat - S X - X^T S)``, ``Qhat = U^T Qd U``, and the residual norm is
    ``||Qhat - S X - X^T S||_F`` (U is orthogonal): O(N^2) elementwise work per step
    instead of two N x N matrix products, after one SVD.
``toeplitz`` (Toeplitz plants, ``Qd = q I``, ``P0 = 0``)
    Unrolling the GI recursion gives ``P_j = mu q sum_{k<j} M^k H^T`` with
    ``M = I - 2 mu H^T H`` (proof: ``H P_j`` is symmetric, so
    ``P_{j+1} = P_j + mu q H^T - 2 mu^2 q sum_k H^T H M^k H^T``).  ``P_j e`` is evaluated
    by Horner's rule, ``j - 1`` Gram products (four FFTs each) and two FFT products, never
    forming ``P`` or ``H``: about ``J^2 / 2`` Gram products for J trials, O(N) memory.
    The products of a trial form a chain (each needs the previous), so they cannot share
    an FFT call (bench's ``gram_product`` rows: what sharing would gain).  ``||R_j||_F =
    |q| (sum_i (1 - 2 mu lam_i)^(2 j))^(1/2)`` from one ``eigvalsh`` of the Gram matrix;
    with ``track_residual=False`` that is skipped, ``lam_max`` comes from Lanczos
    (``eigsh``) and the residual is NaN.

Choosing (``implementation`` of :class:`~supercav.ilc.poilc.AdaptivePOILC`)
----------------------------------------------------------------------
``"literal"`` the reference; ``"spectral"`` / ``"svd"`` / ``"toeplitz"`` force a path;
``"auto"`` and ``"fast"`` take, for ``Qd = q I`` and ``P0 = 0``, the cheaper of ``spectral``
and ``toeplitz`` by :func:`path_seconds` of N and ``ILCAlgorithm.planned_trials`` (set by
``run_trials``; unknown: ``spectral``, flat in the trials), else ``svd``; ``"auto"`` is
``"literal"`` for ``lyapunov="gi_solve"`` / ``"exact"`` (``P`` fixed, mat-vecs already).
"""

from __future__ import annotations

import warnings

import numpy as np
import scipy.fft
import scipy.linalg
import scipy.sparse.linalg

from supercav.ilc.lifted import LiftedPlant

__all__ = ["CLASSICAL_IMPLEMENTATIONS", "ADAPTIVE_IMPLEMENTATIONS", "SPECTRAL_MAX_KAPPA", "COST_SECONDS",
           "ToeplitzOperator", "toeplitz_gram", "classical_operator", "is_scalar_identity",
           "is_zero_initial", "adaptive_path", "path_seconds", "SpectralGIState", "SVDGIState",
           "ToeplitzGIState", "prepare_adaptive"]

#: Values of ``ClassicalPOILC(implementation=...)``.
CLASSICAL_IMPLEMENTATIONS = ("auto", "literal", "fast")
#: Values of ``AdaptivePOILC(implementation=...)``.
ADAPTIVE_IMPLEMENTATIONS = ("auto", "literal", "fast", "spectral", "svd", "toeplitz")
#: ``kappa(H H^T)`` above which the spectral path hands over to ``svd``: ``1 / eps`` (module notes).
SPECTRAL_MAX_KAPPA = 1.0 / np.finfo(float).eps
#: Cost model of :func:`path_seconds` (s), measured on a 2-core OpenBLAS machine: ``eigh`` /
#: ``eigvalsh`` per N^3, a pass of an N x N matrix over a vector per N^2, a real FFT of the
#: length L >= 2N - 1 used: ``fft_call`` + ``fft`` per L log2 L (the call dominates below N ~ 1300).
COST_SECONDS = {"eigh": 2.3e-10, "eigvalsh": 4.5e-11, "matvec": 4e-10, "fft_call": 1e-5, "fft": 3e-10}


def check_implementation(value, allowed) -> str:
    """Return ``value`` if it is one of ``allowed``, else raise ValueError."""
    if not isinstance(value, str) or value not in allowed:
        raise ValueError(f"implementation must be one of {allowed}, got {value!r}")
    return value


# ---------------------------------------------------------------------------
# Toeplitz products
# ---------------------------------------------------------------------------
class ToeplitzOperator:
    """Lower-triangular Toeplitz ``H`` (first column ``c``) applied by FFT.

    ``H x`` is the first N samples of the linear convolution ``c * x``; ``H^T y`` the
    correlation ``sum_m c[m] y[i + m]``.  Both use a zero-padded real FFT of length
    ``>= 2N - 1`` (no wrap-around), as ``scipy.linalg.matmul_toeplitz`` does, but the
    column's spectrum is computed once.

    Parameters
    ----------
    column : array_like, shape (N,)
        First column ``h[l:l+N]`` (e.g. ``LiftedPlant.h_column``).

    Examples
    --------
    >>> op = ToeplitzOperator([1.0, 0.5])
    >>> op.matvec(np.array([1.0, 1.0])), op.rmatvec(np.array([1.0, 1.0]))
    (array([1. , 1.5]), array([1.5, 1. ]))
    """

    def __init__(self, column):
        c = np.asarray(column, dtype=float)
        if c.ndim != 1 or c.size == 0 or not np.all(np.isfinite(c)):
            raise ValueError(f"column must be a finite non-empty 1-D array, got shape {c.shape}")
        self.column = c
        self.N = c.size
        self.nfft = scipy.fft.next_fast_len(2 * self.N - 1, real=True)
        self._C = scipy.fft.rfft(c, self.nfft)
        self._Cc = np.conj(self._C)

    def _apply(self, spectrum, x):
        x = np.asarray(x, dtype=float)
        if x.shape[0] != self.N or x.ndim not in (1, 2):
            raise ValueError(f"x must have shape ({self.N},) or ({self.N}, K), got {x.shape}")
        spec = spectrum if x.ndim == 1 else spectrum[:, None]
        X = scipy.fft.rfft(x, self.nfft, axis=0)
        return scipy.fft.irfft(X * spec, self.nfft, axis=0)[: self.N]

    def matvec(self, x) -> np.ndarray:
        """``H @ x`` for x of shape (N,) or (N, K)."""
        return self._apply(self._C, x)

    def rmatvec(self, y) -> np.ndarray:
        """``H.T @ y`` for y of shape (N,) or (N, K)."""
        return self._apply(self._Cc, y)

    def gram_matvec(self, x) -> np.ndarray:
        """``H.T @ (H @ x)`` for x of shape (N,): four FFTs, no checks (the Horner loop's product)."""
        n, N, fft = self.nfft, self.N, scipy.fft
        z = fft.irfft(fft.rfft(x, n) * self._C, n)[:N]
        return fft.irfft(fft.rfft(z, n) * self._Cc, n)[:N]

    def dense(self) -> np.ndarray:
        """The dense ``H`` (for checks)."""
        return scipy.linalg.toeplitz(self.column, np.zeros(self.N))


def toeplitz_gram(column) -> np.ndarray:
    """``H^T H`` of the lower-triangular Toeplitz ``H`` with first column ``c``, in O(N^2).

    ``G[i, j] = sum_{k >= max(i, j)} c[k-i] c[k-j]`` satisfies
    ``G[i, j] = G[i+1, j+1] + a[i] a[j]`` with ``a = c[::-1]``, filled row by row from the
    bottom.

    Examples
    --------
    >>> toeplitz_gram([1.0, 0.5])
    array([[1.25, 0.5 ],
           [0.5 , 1.  ]])
    """
    c = np.asarray(column, dtype=float)
    N = c.size
    a = c[::-1].copy()
    G = np.empty((N, N))
    G[N - 1, :] = a[N - 1] * a
    for i in range(N - 2, -1, -1):
        np.add(G[i + 1, 1:], a[i] * a[: N - 1], out=G[i, : N - 1])
        G[i, N - 1] = a[i] * a[N - 1]
    return G


# ---------------------------------------------------------------------------
# classical POILC
# ---------------------------------------------------------------------------
def classical_operator(model: LiftedPlant, implementation: str = "auto"):
    """The product ``e -> H e`` used by classical POILC.

    ``"auto"``: ``model.matvec`` (dense below ``STRUCTURED_THRESHOLD``, FFT above: the
    historical behaviour); ``"literal"``: the dense product; ``"fast"``: the FFT Toeplitz
    product (:class:`ToeplitzOperator`) for Toeplitz plants, the dense product otherwise.
    """
    check_implementation(implementation, CLASSICAL_IMPLEMENTATIONS)
    if implementation == "auto":
        return model.matvec
    if implementation == "fast" and model.is_toeplitz:
        return ToeplitzOperator(model.h_column).matvec
    H = model.dense()
    return lambda e: H @ e


# ---------------------------------------------------------------------------
# adaptive POILC: which path
# ---------------------------------------------------------------------------
def is_scalar_identity(Qd) -> float | None:
    """``q`` if ``Qd`` is the scalar ``q`` or exactly ``q I``, else None."""
    if np.ndim(Qd) == 0:
        return float(Qd)
    Qd = np.asarray(Qd, dtype=float)
    q = float(Qd[0, 0])
    if np.all(np.diag(Qd) == q) and np.count_nonzero(Qd - np.diag(np.diag(Qd))) == 0:
        return q
    return None


def is_zero_initial(P0) -> bool:
    """True for ``P0 = "zero"`` or an all-zero array."""
    if isinstance(P0, str):
        return P0 == "zero"
    return not np.any(P0)


def path_seconds(path: str, N: int, n_trials: int, track_residual: bool = True) -> float:
    """Predicted seconds of ``n_trials`` on the ``"spectral"`` path (one ``eigh``, two N^2 passes a trial)
    or the ``"toeplitz"`` path (``eigvalsh`` for the residual, ``J (J + 1) / 2`` Gram products of four FFTs)."""
    c, L = COST_SECONDS, scipy.fft.next_fast_len(2 * N - 1, real=True)
    if path == "spectral":
        return c["eigh"] * N**3 + 2 * c["matvec"] * N**2 * n_trials
    return (c["eigvalsh"] * N**3 if track_residual else 0.0) + (
        4 * (c["fft_call"] + c["fft"] * L * np.log2(L)) * n_trials * (n_trials + 1) / 2)


def adaptive_path(implementation: str, lyapunov: str, model: LiftedPlant, Qd, P0,
                  n_trials: int | None = None, track_residual: bool = True) -> str | None:
    """The fast path ``"spectral"`` / ``"svd"`` / ``"toeplitz"`` to use, or None for the literal one.

    ``lyapunov`` is ``AdaptivePOILC.lyapunov`` (only ``"gi_step"`` has fast paths), ``Qd`` as
    given (scaling keeps ``q I`` a multiple of ``I``), ``n_trials`` the planned trials for the
    cost model (None: unknown, ``"spectral"``).
    """
    check_implementation(implementation, ADAPTIVE_IMPLEMENTATIONS)
    if implementation == "literal":
        return None
    if lyapunov != "gi_step":
        if implementation == "auto":
            return None
        raise ValueError(
            f"implementation={implementation!r} has no fast path for lyapunov={lyapunov!r} "
            "(P is fixed there, the per-trial cost is already mat-vecs); use 'auto' or 'literal'"
        )
    polynomial = is_scalar_identity(Qd) is not None and is_zero_initial(P0)
    if implementation in ("spectral", "toeplitz") and not (polynomial and (
            implementation == "spectral" or model.is_toeplitz)):
        raise ValueError(f"implementation={implementation!r} needs Qd = q I, P0 = 0" + (
            " and a Toeplitz (LTI) model" * (implementation == "toeplitz")) + "; use 'svd' (any model, Qd, P0)")
    if implementation in ("spectral", "svd", "toeplitz"):
        return implementation
    if not polynomial:
        return "svd"
    toeplitz_cheaper = model.is_toeplitz and n_trials is not None and (
        path_seconds("toeplitz", model.N, n_trials, track_residual) < path_seconds("spectral", model.N, n_trials))
    return "toeplitz" if toeplitz_cheaper else "spectral"


# ---------------------------------------------------------------------------
# adaptive POILC: states
# ---------------------------------------------------------------------------
class _ImplicitP:
    """Shared by the states that never form ``P``."""

    def dense_P(self) -> np.ndarray:
        """The current ``P_j``, column by column from :meth:`apply` (N x N, for checks)."""
        return np.column_stack([self.apply(col)[0] for col in np.eye(self.N)])


class SpectralGIState(_ImplicitP):
    """GI iterate ``P_j = H^T U diag(c_j) U^T`` for ``Qd = q I`` (``q`` scaled), ``P_0 = 0`` (module notes).

    ``kappa``: ``lam_max / lam_min`` of ``H H^T`` as computed (inf when ``lam_min <= 0``).
    """

    path = "spectral"

    def __init__(self, model: LiftedPlant, q: float):
        self.N, self.q = model.N, float(q)
        if model.is_toeplitz:  # H H^T = J (H^T H) J (Toeplitz: persymmetric), so U = J V: no dense H
            self.op = ToeplitzOperator(model.h_column)
            self.lam, V = scipy.linalg.eigh(toeplitz_gram(model.h_column), driver="evd", overwrite_a=True,
                                            check_finite=False)
            self._Ut = lambda e: V.T @ e[::-1]
            self._U = lambda Z: (V @ Z)[::-1]
            self._HT = self.op.rmatvec
        else:
            H = model.dense()
            self.lam, U = scipy.linalg.eigh(H @ H.T, driver="evd", overwrite_a=True, check_finite=False)
            self._Ut, self._U, self._HT = U.T.__matmul__, U.__matmul__, H.T.__matmul__
        lam_max = float(self.lam[-1])
        self.kappa = lam_max / self.lam[0] if self.lam[0] > 0 else np.inf
        self.mu_bound = 1.0 / lam_max if lam_max > 0 else None
        self.mu = None

    def start(self, mu: float) -> None:
        """Set the step; ``c_0 = 0`` (``P_0 = 0``), residual ``||q I||_F``."""
        self.mu = float(mu)
        self._m = 1.0 - 2.0 * self.mu * self.lam
        self.c = np.zeros(self.N)
        self.residual = abs(self.q) * np.sqrt(self.N)

    def advance(self) -> None:
        """One GI step: ``c <- mu q + (1 - 2 mu lam) c``; residual ``||q - 2 lam c||`` (eq. 52)."""
        self.c = self.mu * self.q + self._m * self.c
        self.residual = float(np.linalg.norm(self.q - 2.0 * self.lam * self.c))

    def apply(self, e: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """``(P e, H P e) = (H^T U (c ê), U (lam c ê))``, ``ê = U^T e``: one pass of U over both."""
        z = self.c * self._Ut(e)
        W = self._U(np.column_stack((z, self.lam * z)))
        return self._HT(W[:, 0]), W[:, 1]


class SVDGIState:
    """GI iterate ``P = V X U^T`` in the SVD basis of ``H = U S V^T``.

    Call :meth:`start` with ``mu`` before :meth:`advance` / :meth:`apply`.

    Parameters
    ----------
    H : ndarray, shape (N, N)
    Qd : float or ndarray, shape (N, N)
        Scalar ``q`` (meaning ``q I``) or a symmetric matrix (already scaled).
    P0 : {"zero", "identity"} or ndarray, shape (N, N)
    op : ToeplitzOperator, optional
        For a Toeplitz ``H``: ``H P e`` is then ``H (P e)`` by FFT instead of
        ``U S X U^T e`` (one N^2 mat-vec fewer per trial).

    Attributes
    ----------
    diagonal : bool
        True when ``X`` stays diagonal (``Qd = q I``, ``P0 = 0``).
    mu_bound : float
        ``1 / s_max^2`` (eq. 56).
    residual : float
        ``||Qd - H P - P^T H^T||_F`` of the current ``P``.
    """

    path = "svd"

    def __init__(self, H, Qd, P0, op: "ToeplitzOperator | None" = None):
        self.op = op
        H = np.asarray(H, dtype=float)
        N = H.shape[0]
        self.N = N
        self.U, self.s, self.Vt = scipy.linalg.svd(H, lapack_driver="gesdd")
        if not np.all(np.isfinite(self.s)):  # pragma: no cover - LAPACK failure
            raise ValueError("SVD of H failed (non-finite singular values)")
        self.mu_bound = float(1.0 / self.s[0] ** 2) if self.s[0] > 0 else None
        q = is_scalar_identity(Qd)
        self.q = q
        self.diagonal = q is not None and is_zero_initial(P0)
        self._Qd = Qd
        self._P0 = P0
        self.mu = None

    def start(self, mu: float) -> None:
        """Set the step and ``X_0 = V^T P_0 U``; compute the initial residual."""
        self.mu = float(mu)
        N, s = self.N, self.s
        if self.diagonal:
            self.x = np.zeros(N)
            self._rdiag = self.q - 2.0 * s * self.x
            self.residual = float(np.linalg.norm(self._rdiag))
            return
        if isinstance(self._P0, str):
            self.X = np.zeros((N, N)) if self._P0 == "zero" else self.Vt @ self.U
        else:
            self.X = self.Vt @ (np.asarray(self._P0, dtype=float) @ self.U)
        self.Qhat = None if self.q is not None else self.U.T @ (self._Qd @ self.U)
        self.Qhat = None if self.Qhat is None else 0.5 * (self.Qhat + self.Qhat.T)
        self._SX = np.empty((N, N))
        self.R = np.empty((N, N))
        self._residual_update()

    def _residual_update(self) -> None:
        np.multiply(self.s[:, None], self.X, out=self._SX)  # S X
        if self.Qhat is None:
            np.negative(self._SX, out=self.R)
            self.R -= self._SX.T  # - S X - X^T S
            self.R.flat[:: self.N + 1] += self.q
        else:
            np.subtract(self.Qhat, self._SX, out=self.R)
            self.R -= self._SX.T
        self.residual = float(np.linalg.norm(self.R))

    def advance(self) -> None:
        """One GI step ``X <- X + mu S (Qhat - S X - X^T S)``."""
        if self.diagonal:
            self.x = self.x + self.mu * self.s * self._rdiag
            self._rdiag = self.q - 2.0 * self.s * self.x
            self.residual = float(np.linalg.norm(self._rdiag))
            return
        self.R *= self.mu * self.s[:, None]
        self.X += self.R
        self._residual_update()

    def apply(self, e: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """``(P e, H P e)`` for the current ``P``."""
        eh = self.U.T @ e
        z = self.x * eh if self.diagonal else self.X @ eh
        Pe = self.Vt.T @ z
        return Pe, (self.op.matvec(Pe) if self.op is not None else self.U @ (self.s * z))

    def dense_P(self) -> np.ndarray:
        """The current ``P = V X U^T`` (N x N, for checks)."""
        X = np.diag(self.x) if self.diagonal else self.X
        return self.Vt.T @ (X @ self.U.T)


class ToeplitzGIState(_ImplicitP):
    """GI iterate ``P_j = mu q sum_{k<j} (I - 2 mu H^T H)^k H^T`` applied by FFT products.

    Valid for a Toeplitz ``H``, ``Qd = q I`` and ``P_0 = 0``.

    Parameters
    ----------
    model : LiftedPlant
        Toeplitz plant.
    q : float
        ``Qd = q I`` (already scaled).
    track_residual : bool, optional
        Compute the eigenvalues of ``H^T H`` (one O(N^3) ``eigvalsh``) to report the exact
        residual each trial; if False the residual is NaN and ``lambda_max`` comes from
        Lanczos.
    """

    path = "toeplitz"

    def __init__(self, model: LiftedPlant, q: float, track_residual: bool = True):
        if not model.is_toeplitz:
            raise ValueError("ToeplitzGIState needs a Toeplitz model")
        self.op, self.N, self.q, self.track_residual = ToeplitzOperator(model.h_column), model.N, float(q), bool(
            track_residual)
        if self.track_residual:
            self.lam = scipy.linalg.eigvalsh(toeplitz_gram(model.h_column), overwrite_a=True,
                                             check_finite=False)
            lam_max = float(self.lam[-1])
        else:
            self.lam = None
            lam_max = self._lanczos_lambda_max()
        self.mu_bound = float(1.0 / lam_max) if lam_max > 0 else None
        self.mu = None
        self.j = 0

    def _lanczos_lambda_max(self) -> float:
        N = self.N
        if N <= 3:
            return float(scipy.linalg.eigvalsh(toeplitz_gram(self.op.column))[-1])
        A = scipy.sparse.linalg.LinearOperator((N, N), matvec=self.op.gram_matvec, dtype=float)
        v0 = np.ones(N) / np.sqrt(N)
        val = scipy.sparse.linalg.eigsh(A, k=1, which="LA", tol=0, v0=v0,
                                        return_eigenvectors=False)
        return float(val[0])

    def start(self, mu: float) -> None:
        """Set the step; ``P_0 = 0``, residual ``||q I||_F``."""
        self.mu = float(mu)
        self.j = 0
        if self.track_residual:
            self._m = 1.0 - 2.0 * self.mu * self.lam
        self._set_residual()

    def _set_residual(self) -> None:
        self.residual = float(abs(self.q) * np.linalg.norm(self._m ** self.j)) if self.track_residual else np.nan

    def advance(self) -> None:
        """``P_j -> P_{j+1}`` (one more term of the sum)."""
        self.j += 1
        self._set_residual()

    def apply(self, e: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """``(P_j e, H P_j e)`` by Horner's rule: ``2 j + 1`` FFT products."""
        op, two_mu = self.op, 2.0 * self.mu
        if self.j == 0:
            z = np.zeros(self.N)
            return z, z.copy()
        y = op.rmatvec(e)
        acc = y.copy()
        for _ in range(self.j - 1):  # acc <- y + (I - 2 mu H^T H) acc
            acc += y - two_mu * op.gram_matvec(acc)
        Pe = (self.mu * self.q) * acc
        return Pe, op.matvec(Pe)


def prepare_adaptive(alg, model: LiftedPlant, path: str, track_residual: bool = True):
    """Build the fast state for an :class:`~supercav.ilc.poilc.AdaptivePOILC` and set its attributes.

    Mirrors the literal ``_reset``: ``Qd`` (scalar ``q`` or the symmetrised matrix, times
    ``Qd_scale``), ``mu_bound`` (eq. 56), ``mu`` (default ``alg.mu_fraction *
    mu_bound``, checked against the bound unless ``allow_unstable_mu``), ``P0``.
    Sets ``alg.Qd`` (the scalar ``q`` when Qd is ``q I`` given as a scalar, else the matrix),
    ``alg.mu``, ``alg.mu_bound``; ``alg.P`` is None (use ``alg.fast_state.dense_P()``).

    Returns
    -------
    SpectralGIState, SVDGIState or ToeplitzGIState
    """
    N = model.N
    if np.ndim(alg.Qd_input) == 0:
        Qd = alg.Qd_scale * float(alg.Qd_input)
    else:
        if alg.Qd_input.shape != (N, N):
            raise ValueError(f"Qd must have shape ({N}, {N}) to match the model, got {alg.Qd_input.shape}")
        Qd = alg.Qd_scale * (0.5 * (alg.Qd_input + alg.Qd_input.T))
    P0 = alg.P0
    if not isinstance(P0, str) and P0.shape != (N, N):
        raise ValueError(f"P0 must have shape ({N}, {N}) to match the model, got {P0.shape}")
    state = None
    if path == "spectral":
        state = SpectralGIState(model, is_scalar_identity(Qd))
        if not state.kappa <= SPECTRAL_MAX_KAPPA:
            warnings.warn(f"spectral path: kappa(H H^T) = {state.kappa:.3g} > SPECTRAL_MAX_KAPPA = "
                          f"{SPECTRAL_MAX_KAPPA:g}; using the SVD path instead", RuntimeWarning, stacklevel=4)
            path = "svd"
    if path == "toeplitz":
        state = ToeplitzGIState(model, is_scalar_identity(Qd), track_residual=track_residual)
    elif path == "svd":
        op = ToeplitzOperator(model.h_column) if model.is_toeplitz else None
        state = SVDGIState(model.dense(), Qd, P0, op=op)
    elif state is None:
        raise ValueError(f"unknown fast path {path!r}")
    if state.mu_bound is None:
        raise ValueError("H is zero: the GI step bound is undefined")
    mu = alg.mu_fraction * state.mu_bound if alg.mu_input is None else alg.mu_input
    if not alg.allow_unstable_mu and not mu < state.mu_bound:
        raise ValueError(
            f"mu must be in (0, 1/lambda_max(H H^T)) = (0, {state.mu_bound:.6g}) (eq. 56), "
            f"got mu = {mu:.6g}; pass allow_unstable_mu=True to run anyway"
        )
    state.start(mu)
    alg.Qd = Qd
    alg.mu = float(mu)
    alg.mu_bound = state.mu_bound
    alg.P = None
    return state
