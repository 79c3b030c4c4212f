"""Exact fast paths for the parameter-optimal ILC updates (same mathematics, less arithmetic).

The literal implementations in :mod:`supercav.ilc.algorithms` are the reference; every path here
computes the same iterates up to rounding (tests require every ``||e_j||`` within 1e-9
relative over 200 trials).  :class:`~supercav.ilc.algorithms.ClassicalPOILC` and
:class:`~supercav.ilc.algorithms.AdaptivePOILC` reach them through their ``implementation`` option.

Paths
-----
``classical`` (Toeplitz plants)
    ``H e`` by an FFT Toeplitz product (:class:`ToeplitzOperator`, the arithmetic of
    ``scipy.linalg.matmul_toeplitz`` with the column's spectrum cached), O(N log N) per
    trial instead of O(N^2); dense product for non-Toeplitz (time-varying) plants.
``svd`` (any plant, any symmetric ``Qd``, any ``P0``)
    With ``H = U S V^T`` write ``P = V X U^T``.  Then ``H P = U S X U^T`` and the GI step
    ``P <- P + mu H^T (Qd - H P - P^T H^T)`` becomes
    ``X <- X + mu S (Qhat - S X - X^T S)``, ``Qhat = U^T Qd U``, and the residual norm is
    ``||Qhat - S X - X^T S||_F`` (U is orthogonal).  ``S`` is diagonal, so a step is
    O(N^2) elementwise work instead of two N x N matrix products.  With ``Qd = q I`` and
    ``P0 = 0``, ``X`` stays diagonal, ``x <- x + mu s (q - 2 s x)``: O(N) per step.
    Applying the update needs ``P e = V X U^T e`` and ``H P e = U S X U^T e``: three
    (diagonal) or four (general) mat-vecs, one fewer for Toeplitz plants, where ``H P e`` is
    the FFT product ``H (P e)``.  One SVD (O(N^3), once) replaces
    2 x n_trials dense products.
``toeplitz`` (Toeplitz plants, ``Qd = q I``, ``P0 = 0``)
    Unrolling the GI recursion gives ``P_j = mu q sum_{k<j} M^k H^T`` with
    ``M = I - 2 mu H^T H`` (proof: ``H P_j`` is symmetric, so
    ``P_{j+1} = P_j + mu q H^T - 2 mu^2 q sum_k H^T H M^k H^T``).  ``P_j e`` is evaluated
    by Horner's rule with ``2 j - 1`` FFT Toeplitz products, never forming ``P`` or
    ``H``: O(j N log N) time and O(N) memory per trial.  ``||R_j||_F =
    |q| (sum_i (1 - 2 mu lambda_i)^(2 j))^(1/2)`` with ``lambda_i`` the eigenvalues of
    ``H^T H``; those (and ``mu_0 = 1/lambda_max``) come from one ``eigvalsh`` of the Gram
    matrix, which is built in O(N^2) from the Toeplitz column.  With
    ``track_residual=False`` the eigenvalues are skipped, ``lambda_max`` comes from
    Lanczos (``eigsh``) and the residual is reported as NaN.

Choosing (``implementation`` of :class:`~supercav.ilc.algorithms.AdaptivePOILC`)
----------------------------------------------------------------------
``"literal"`` the reference; ``"svd"`` / ``"toeplitz"`` force a path; ``"fast"`` picks
``"toeplitz"`` when it applies and ``N >= TOEPLITZ_MIN_N`` (its cost grows with the trial
index, the SVD's does not), else ``"svd"``; ``"auto"`` is ``"fast"`` when the GI-step mode
is used and ``"literal"`` otherwise (``lyapunov="gi_solve"`` / ``"exact"`` hold ``P`` fixed
and cost only mat-vecs per trial already).
"""

from __future__ import annotations

import numpy as np
import scipy.fft
import scipy.linalg
import scipy.sparse.linalg

from supercav.ilc.lifted import LiftedPlant

__all__ = [
    "CLASSICAL_IMPLEMENTATIONS",
    "ADAPTIVE_IMPLEMENTATIONS",
    "TOEPLITZ_MIN_N",
    "ToeplitzOperator",
    "toeplitz_gram",
    "classical_operator",
    "is_scalar_identity",
    "is_zero_initial",
    "adaptive_path",
    "SVDGIState",
    "ToeplitzGIState",
    "prepare_adaptive",
]

#: Values of ``ClassicalPOILC(implementation=...)``.
CLASSICAL_IMPLEMENTATIONS = ("auto", "literal", "fast")
#: Values of ``AdaptivePOILC(implementation=...)``.
ADAPTIVE_IMPLEMENTATIONS = ("auto", "literal", "fast", "svd", "toeplitz")
#: ``"fast"`` uses the polynomial Toeplitz path from this N on (when it applies).
TOEPLITZ_MIN_N = 1024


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
        """``H.T @ (H @ x)``."""
        return self.rmatvec(self.matvec(x))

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


def adaptive_path(implementation: str, lyapunov: str, model: LiftedPlant, Qd, P0) -> str | None:
    """The fast path ``"svd"`` / ``"toeplitz"`` to use, or None for the literal one.

    Parameters
    ----------
    implementation : {"auto", "literal", "fast", "svd", "toeplitz"}
    lyapunov : str
        ``AdaptivePOILC.lyapunov``; only ``"gi_step"`` has fast paths.
    model : LiftedPlant
    Qd : float or ndarray
        ``Qd`` as given (before scaling; scaling keeps ``q I`` a multiple of ``I``).
    P0 : str or ndarray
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
    toeplitz_ok = model.is_toeplitz and is_scalar_identity(Qd) is not None and is_zero_initial(P0)
    if implementation == "toeplitz":
        if not toeplitz_ok:
            raise ValueError(
                "implementation='toeplitz' needs a Toeplitz (LTI) model, Qd = q I and P0 = 0; "
                "use 'svd' (any model, Qd, P0)"
            )
        return "toeplitz"
    if implementation == "svd":
        return "svd"
    return "toeplitz" if toeplitz_ok and model.N >= TOEPLITZ_MIN_N else "svd"


# ---------------------------------------------------------------------------
# adaptive POILC: states
# ---------------------------------------------------------------------------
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


class ToeplitzGIState:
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
        self.op = ToeplitzOperator(model.h_column)
        self.N = model.N
        self.q = float(q)
        self.track_residual = bool(track_residual)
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
        if not self.track_residual:
            self.residual = float("nan")
        else:
            self.residual = float(abs(self.q) * np.linalg.norm(self._m ** self.j))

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
            acc = y + acc - two_mu * op.gram_matvec(acc)
        Pe = (self.mu * self.q) * acc
        return Pe, op.matvec(Pe)

    def dense_P(self) -> np.ndarray:
        """The current ``P_j`` (N x N, for checks; O(j N^2 log N))."""
        H = self.op.dense()
        M = np.eye(self.N) - 2.0 * self.mu * (H.T @ H)
        acc = np.zeros((self.N, self.N))
        for _ in range(self.j):
            acc = H.T + M @ acc
        return self.mu * self.q * acc


def prepare_adaptive(alg, model: LiftedPlant, path: str, track_residual: bool = True):
    """Build the fast state for an :class:`~supercav.ilc.algorithms.AdaptivePOILC` and set its attributes.

    Mirrors the literal ``_reset``: ``Qd`` (scalar ``q`` or the symmetrised matrix, times
    ``Qd_scale``), ``mu_bound`` (eq. 56), ``mu`` (default ``DEFAULT_MU_FRACTION *
    mu_bound``, checked against the bound unless ``allow_unstable_mu``), ``P0``.
    Sets ``alg.Qd`` (the scalar ``q`` when Qd is ``q I`` given as a scalar, else the matrix),
    ``alg.mu``, ``alg.mu_bound``; ``alg.P`` is None (use ``alg.fast_state.dense_P()``).

    Returns
    -------
    SVDGIState or ToeplitzGIState
    """
    from supercav.ilc.gi import DEFAULT_MU_FRACTION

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
    if path == "toeplitz":
        state = ToeplitzGIState(model, is_scalar_identity(Qd), track_residual=track_residual)
    elif path == "svd":
        op = ToeplitzOperator(model.h_column) if model.is_toeplitz else None
        state = SVDGIState(model.dense(), Qd, P0, op=op)
    else:
        raise ValueError(f"unknown fast path {path!r}")
    if state.mu_bound is None:
        raise ValueError("H is zero: the GI step bound is undefined")
    mu = DEFAULT_MU_FRACTION * state.mu_bound if alg.mu_input is None else alg.mu_input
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
