"""Lifted (supervector) operators and free responses.

Conventions (paper Section 3, eqs. (33)-(37))
---------------------------------------------
For a SISO discrete-time system the trial input is the supervector
``u = [u(0), ..., u(N-1)]`` and the trial error is
``e = [e(l), ..., e(l+N-1)]``, where ``l`` is the relative degree (eq. 36) and
``N`` the number of learnable samples (``N = M - l + 1`` in the paper).  On those
samples the output is ``y = d + H u`` and the error is ``e = r - d - H u``, with

* ``H`` the lifted plant (eq. 37), ``H[i, j] = d y(l+i) / d u(j)``,
* ``d`` the *free response*: the part of the output not caused by the ILC input
  (initial state, other input paths), on the samples ``l, ..., l+N-1``,
* ``r`` the reference on the same samples.

Markov parameters are indexed so that ``h[0] = D`` and ``h[k] = C A^(k-1) B``
for ``k >= 1``; the first column of ``H`` is ``h[l:l+N]``. They and the relative degree are
computed in :mod:`supercav.ilc.markov`.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
import scipy.linalg

from supercav.ilc.markov import (DEFAULT_RELATIVE_DEGREE_TOL, _as_vector, _siso_matrices, _ss_from_system,
                                  markov_parameters, relative_degree)

__all__ = [
    "lifted_matrix",
    "lifted_matrix_ltv",
    "free_response",
    "free_response_ltv",
    "LiftedPlant",
    "ILCProblem",
    "STRUCTURED_THRESHOLD",
]

#: With ``structured=None``, Toeplitz plants with ``N >= STRUCTURED_THRESHOLD`` use the FFT product.
STRUCTURED_THRESHOLD = 512


# ---------------------------------------------------------------------------
# input validation helpers
# ---------------------------------------------------------------------------
def _check_positive_int(value, name: str, minimum: int = 1) -> int:
    """Return ``value`` as an int >= minimum, else raise ValueError naming it."""
    if isinstance(value, bool) or not np.isscalar(value) or int(value) != value or value < minimum:
        raise ValueError(f"{name} must be an integer >= {minimum}, got {value!r}")
    return int(value)


def _finite(x: np.ndarray, name: str) -> np.ndarray:
    """Return ``x`` if all its entries are finite, else raise ValueError naming it."""
    if not np.all(np.isfinite(x)):
        bad = np.flatnonzero(~np.isfinite(np.ravel(x)))
        raise ValueError(
            f"{name} must be finite: {bad.size} nan/inf entr{'y' if bad.size == 1 else 'ies'} "
            f"(first at flat index {int(bad[0])})"
        )
    return x


def _check_l_not_above_relative_degree(h: np.ndarray, l: int) -> None:
    """Raise if an explicit ``l`` skips non-zero Markov parameters ``h[k]``, ``k < l``.

    Such an ``l`` would silently drop the leading part of the impulse response from ``H``
    (a wrong model). The zero test is the one of :func:`relative_degree`.
    """
    if l == 0:
        return
    finite = np.abs(h[np.isfinite(h)])
    scale = finite.max() if finite.size else 0.0
    lead = np.abs(h[:l])
    nonzero = np.flatnonzero(lead > DEFAULT_RELATIVE_DEGREE_TOL * scale)
    if scale > 0 and nonzero.size:
        k = int(nonzero[0])
        raise ValueError(
            f"l = {l} exceeds the relative degree: h[{k}] = {h[k]:.3g} is non-zero "
            f"(relative_degree(h) = {k}), so H would leave out the first Markov parameters"
        )


# ---------------------------------------------------------------------------
# lifted matrices
# ---------------------------------------------------------------------------
def lifted_matrix(h, N: int, l: int | None = None) -> np.ndarray:
    """Dense lower-triangular Toeplitz lifted plant, eq. (37).

    Parameters
    ----------
    h : array_like, shape (K,)
        Markov parameters (``h[0] = D``).
    N : int
        Number of learnable samples (size of ``H``).
    l : int, optional
        Relative degree; computed by :func:`relative_degree` if None.

    Returns
    -------
    H : ndarray, shape (N, N)
        ``H[i, j] = h[l + i - j]`` for ``i >= j``, else 0.

    Examples
    --------
    >>> lifted_matrix([0.0, 1.0, 0.5, 0.25], N=3)
    array([[1.  , 0.  , 0.  ],
           [0.5 , 1.  , 0.  ],
           [0.25, 0.5 , 1.  ]])
    """
    col, _ = _markov_column(h, N, l)
    return scipy.linalg.toeplitz(col, np.zeros(col.size))  # eq. (37)


def _markov_column(h, N: int, l: int | None) -> tuple[np.ndarray, int]:
    """The first column ``h[l:l+N]`` of eq. (37)'s H and the relative degree ``l`` (computed if None),
    both checked: ``N`` positive, ``l`` at most the relative degree, ``h`` long enough and finite."""
    h = _as_vector(h, "h")
    N = _check_positive_int(N, "N")
    if l is None:
        l = relative_degree(h)
    l = _check_positive_int(l, "l", minimum=0)
    if h.size < l + N:
        raise ValueError(f"h must have at least l + N = {l + N} Markov parameters, got {h.size}")
    _finite(h[: l + N], "h")
    _check_l_not_above_relative_degree(h, l)
    return h[l : l + N], l


def _sequence(seq, name: str, length: int, shape: tuple[int, ...]) -> np.ndarray:
    """Stack a sequence of matrices into shape ``(length, *shape)``, checking sizes.

    Singleton axes are ignored when comparing shapes, so a column vector may be
    given as ``(n,)`` or ``(n, 1)`` and a row vector as ``(n,)`` or ``(1, n)``.

    Parameters
    ----------
    seq : array_like, shape (K, ...)
    name : str
        Parameter name used in error messages.
    length : int
        Number of leading elements needed (``K >= length``).
    shape : tuple of int
        Shape of one element.

    Returns
    -------
    ndarray, shape (length, *shape)

    Examples
    --------
    >>> _sequence([[1.0], [2.0]], "C_seq", 2, (1,)).shape
    (2, 1)
    """
    arr = np.asarray(seq, dtype=float)
    if arr.ndim < 1 or arr.shape[0] < length:
        raise ValueError(
            f"{name} must be a sequence of at least {length} arrays of shape {shape}, "
            f"got an array of shape {arr.shape}"
        )
    core = tuple(s for s in arr.shape[1:] if s != 1)
    want = tuple(s for s in shape if s != 1)
    if core != want:
        raise ValueError(f"each element of {name} must have shape {shape}, got {arr.shape[1:]}")
    return arr[:length].reshape((length,) + shape)


def lifted_matrix_ltv(A_seq, B_seq, C_seq, D_seq=None, l: int = 1, N: int | None = None) -> np.ndarray:
    """Lifted plant of a SISO linear time-varying system.

    The system is ``x(k+1) = A_k x(k) + B_k u(k)``, ``y(k) = C_k x(k) + D_k u(k)``.
    The returned matrix is ``H[i, j] = d y(l+i) / d u(j)``, i.e.::

        H[i, j] = C_{l+i} Phi(l+i, j+1) B_j   if l + i > j
                = D_{l+i}                     if l + i == j
                = 0                           otherwise,

    with ``Phi(k, s) = A_{k-1} A_{k-2} ... A_s`` and ``Phi(s, s) = I``.  It is
    computed column-block-wise by propagating the input-to-state sensitivity
    ``Z_k = d x(k) / d u`` (shape n x N): ``Z_0 = 0``,
    ``Z_{k+1} = A_k Z_k + B_k e_k^T``, and row ``i`` of ``H`` is
    ``C_{l+i} Z_{l+i} + D_{l+i} e_{l+i}^T``, which expands to the products above.

    Parameters
    ----------
    A_seq : array_like, shape (K_A, n, n)
        ``A_k`` for ``k = 0, 1, ...``; at least ``l + N - 1`` are used.
    B_seq : array_like, shape (K_B, n) or (K_B, n, 1)
        ``B_k``; at least ``N`` are used.
    C_seq : array_like, shape (K_C, n) or (K_C, 1, n)
        ``C_k``; at least ``l + N`` are used.
    D_seq : array_like, shape (K_D,), optional
        ``D_k`` (default all zero); at least ``l + N`` are used when given.
    l : int, optional
        First output sample of the error supervector (the relative degree), default 1.
    N : int, optional
        Number of learnable samples; default ``len(B_seq)``.

    Returns
    -------
    H : ndarray, shape (N, N)

    Examples
    --------
    >>> A = [[[0.5]]] * 3
    >>> B = [[1.0]] * 3
    >>> C = [[1.0]] * 4
    >>> lifted_matrix_ltv(A, B, C, l=1)
    array([[1.  , 0.  , 0.  ],
           [0.5 , 1.  , 0.  ],
           [0.25, 0.5 , 1.  ]])
    """
    l = _check_positive_int(l, "l", minimum=0)
    B_arr = np.asarray(B_seq, dtype=float)
    if B_arr.ndim < 2:
        raise ValueError(f"B_seq must be a sequence of input vectors, got shape {B_arr.shape}")
    N = B_arr.shape[0] if N is None else _check_positive_int(N, "N")
    A_arr = np.asarray(A_seq, dtype=float)
    if A_arr.ndim != 3 or A_arr.shape[1] != A_arr.shape[2]:
        raise ValueError(f"A_seq must have shape (K, n, n), got {A_arr.shape}")
    n = A_arr.shape[1]
    n_steps = l + N  # output samples 0 .. l+N-1
    A_arr = _sequence(A_arr, "A_seq", max(n_steps - 1, 0), (n, n)) if n_steps > 1 else A_arr[:0]
    B_arr = _sequence(B_arr, "B_seq", N, (n,))
    C_arr = _sequence(C_seq, "C_seq", n_steps, (n,))
    D_arr = np.zeros(n_steps) if D_seq is None else _sequence(D_seq, "D_seq", n_steps, ())
    for name, arr in (("A_seq", A_arr), ("B_seq", B_arr), ("C_seq", C_arr), ("D_seq", D_arr)):
        _finite(arr, name)

    H = np.zeros((N, N))
    Z = np.zeros((n, N))  # Z_k = d x(k) / d u
    for k in range(n_steps):
        if k >= l:
            i = k - l
            H[i] = C_arr[k] @ Z
            if k < N:
                H[i, k] += D_arr[k]
        if k < n_steps - 1:
            Z = A_arr[k] @ Z
            if k < N:
                Z[:, k] += B_arr[k]
    return H


# ---------------------------------------------------------------------------
# free responses
# ---------------------------------------------------------------------------
def _other_inputs(B_other, w_other, D_other, n: int, n_steps: int):
    """Normalise the 'other input' path to (B (n, p), W (n_steps, p), D (p,))."""
    if B_other is None and w_other is None:
        return np.zeros((n, 0)), np.zeros((n_steps, 0)), np.zeros(0)
    if B_other is None or w_other is None:
        raise ValueError("B_other and w_other must be given together (or both None)")
    B_other = np.asarray(B_other, dtype=float)
    if B_other.ndim == 1:
        B_other = B_other[:, None]
    if B_other.ndim != 2 or B_other.shape[0] != n:
        raise ValueError(f"B_other must have shape ({n},) or ({n}, p), got {B_other.shape}")
    p = B_other.shape[1]
    W = np.asarray(w_other, dtype=float)
    if W.ndim == 1:
        W = W[:, None]
    if W.ndim != 2 or W.shape[1] != p or W.shape[0] < n_steps:
        raise ValueError(
            f"w_other must have shape (>= {n_steps},) or (>= {n_steps}, {p}), got {np.shape(w_other)}"
        )
    D = np.zeros(p) if D_other is None else np.asarray(D_other, dtype=float).reshape(-1)
    if D.shape != (p,):
        raise ValueError(f"D_other must have {p} entries, got shape {np.shape(D_other)}")
    return B_other, W[:n_steps], D


def free_response(A, B_other, C, x0, w_other, n_samples: int, l: int, D_other=None) -> np.ndarray:
    """Free response ``d`` of an LTI system on the learnable samples.

    Simulates ``x(k+1) = A x(k) + B_other w(k)``, ``y(k) = C x(k) + D_other w(k)``
    from ``x(0) = x0`` for ``k = 0, ..., l + n_samples - 1`` (the ILC input is
    held at zero) and returns ``y(l), ..., y(l + n_samples - 1)``.

    Parameters
    ----------
    A : array_like, shape (n, n)
    B_other : array_like, shape (n,) or (n, p), or None
        Input matrix of the other (non-ILC) inputs; None if there are none.
    C : array_like, shape (n,) or (1, n)
    x0 : array_like, shape (n,), or None
        Initial state (None = zero).
    w_other : array_like, shape (K,) or (K, p), or None
        Other inputs on samples ``0 .. K-1``, ``K >= l + n_samples``.
    n_samples : int
        Number of learnable samples ``N`` returned.
    l : int
        Relative degree; the first returned sample is ``y(l)``.
    D_other : array_like, shape (p,), optional
        Feed-through of the other inputs (default 0).

    Returns
    -------
    d : ndarray, shape (n_samples,)

    Examples
    --------
    >>> free_response([[0.5]], None, [1.0], [1.0], None, n_samples=3, l=1)
    array([0.5  , 0.25 , 0.125])
    """
    A = np.atleast_2d(np.asarray(A, dtype=float))
    if A.ndim != 2 or A.shape[0] != A.shape[1]:
        raise ValueError(f"A must be a square 2-D array, got shape {A.shape}")
    n = A.shape[0]
    N = _check_positive_int(n_samples, "n_samples")
    l = _check_positive_int(l, "l", minimum=0)
    n_steps = l + N
    return free_response_ltv(
        np.broadcast_to(A, (n_steps, n, n)),
        None if B_other is None else np.broadcast_to(
            np.asarray(B_other, dtype=float), (n_steps,) + np.shape(B_other)
        ),
        np.broadcast_to(np.asarray(C, dtype=float).reshape(n), (n_steps, n)),
        x0,
        w_other,
        N,
        l,
        None if D_other is None else np.broadcast_to(
            np.asarray(D_other, dtype=float).reshape(-1),
            (n_steps, np.asarray(D_other).size),
        ),
    )


def free_response_ltv(
    A_seq, B_other_seq, C_seq, x0, w_other, n_samples: int, l: int, D_other_seq=None
) -> np.ndarray:
    """Free response ``d`` of an LTV system on the learnable samples.

    Simulates ``x(k+1) = A_k x(k) + B_k w(k)``, ``y(k) = C_k x(k) + D_k w(k)``
    (the ILC input held at zero) and returns ``y(l), ..., y(l + n_samples - 1)``.

    Parameters
    ----------
    A_seq : array_like, shape (K, n, n), K >= l + n_samples - 1
    B_other_seq : array_like, shape (K, n) or (K, n, p), or None
    C_seq : array_like, shape (K, n) or (K, 1, n), K >= l + n_samples
    x0 : array_like, shape (n,), or None
    w_other : array_like, shape (K,) or (K, p), or None
    n_samples : int
        Number ``N`` of returned samples.
    l : int
        Relative degree.
    D_other_seq : array_like, shape (K,) or (K, p), optional

    Returns
    -------
    d : ndarray, shape (n_samples,)

    Examples
    --------
    >>> free_response_ltv([[[0.5]], [[2.0]]], None, [[1.0]] * 3, [1.0], None, 2, 1)
    array([0.5, 1. ])
    """
    N = _check_positive_int(n_samples, "n_samples")
    l = _check_positive_int(l, "l", minimum=0)
    n_steps = l + N
    A_arr = np.asarray(A_seq, dtype=float)
    if A_arr.ndim != 3 or A_arr.shape[1] != A_arr.shape[2]:
        raise ValueError(f"A_seq must have shape (K, n, n), got {A_arr.shape}")
    n = A_arr.shape[1]
    A_arr = _finite(_sequence(A_arr, "A_seq", n_steps - 1, (n, n)) if n_steps > 1 else A_arr[:0],
                    "A_seq")
    C_arr = _finite(_sequence(C_seq, "C_seq", n_steps, (n,)), "C_seq")
    x = np.zeros(n) if x0 is None else _finite(_as_vector(x0, "x0", n).copy(), "x0")

    if B_other_seq is None and w_other is None:
        B_arr = np.zeros((n_steps, n, 0))
        W = np.zeros((n_steps, 0))
        D_arr = np.zeros((n_steps, 0))
    elif B_other_seq is None or w_other is None:
        raise ValueError("B_other and w_other must be given together (or both None)")
    else:
        B_arr = np.asarray(B_other_seq, dtype=float)
        if B_arr.ndim == 2:
            B_arr = B_arr[:, :, None]
        if B_arr.ndim != 3 or B_arr.shape[1] != n or B_arr.shape[0] < n_steps:
            raise ValueError(
                f"B_other must have shape (>= {n_steps}, {n}) or (>= {n_steps}, {n}, p), "
                f"got {np.shape(B_other_seq)}"
            )
        p = B_arr.shape[2]
        _, W, _ = _other_inputs(B_arr[0], w_other, None, n, n_steps)
        if D_other_seq is None:
            D_arr = np.zeros((n_steps, p))
        else:
            D_arr = np.asarray(D_other_seq, dtype=float)
            if D_arr.ndim == 1:
                D_arr = D_arr[:, None]
            if D_arr.ndim != 2 or D_arr.shape[0] < n_steps or D_arr.shape[1] != p:
                raise ValueError(
                    f"D_other must have shape (>= {n_steps},) or (>= {n_steps}, {p}), "
                    f"got {np.shape(D_other_seq)}"
                )
        _finite(B_arr[:n_steps], "B_other")
        _finite(W, "w_other")
        _finite(D_arr[:n_steps], "D_other")

    y = np.empty(n_steps)
    for k in range(n_steps):
        y[k] = C_arr[k] @ x + D_arr[k] @ W[k]
        if k < n_steps - 1:
            x = A_arr[k] @ x + B_arr[k] @ W[k]
    return y[l:]


# ---------------------------------------------------------------------------
# lifted operator
# ---------------------------------------------------------------------------
class LiftedPlant:
    """Lifted (supervector) plant operator ``H`` (eq. 37), dense or Toeplitz.

    Use the constructors :meth:`from_markov`, :meth:`from_dense`,
    :meth:`from_state_space` and :meth:`from_system` rather than ``__init__``.

    Attributes
    ----------
    N : int
        Number of learnable samples (H is N x N).
    l : int or None
        Relative degree, if known.
    h_column : ndarray or None
        First column ``h[l:l+N]`` when the plant is Toeplitz (LTI), else None.
    is_toeplitz : bool

    Examples
    --------
    >>> P = LiftedPlant.from_markov([0.0, 1.0, 0.5, 0.25], N=3)
    >>> P.matvec([1.0, 0.0, 0.0])
    array([1.  , 0.5 , 0.25])
    >>> P.rmatvec([0.0, 0.0, 1.0])
    array([0.25, 0.5 , 1.  ])
    """

    def __init__(self, *, dense: np.ndarray | None = None, h_column: np.ndarray | None = None,
                 l: int | None = None):
        if (dense is None) == (h_column is None):
            raise ValueError("give exactly one of dense or h_column")
        self._dense: np.ndarray | None = None
        self._norm2: float | None = None
        self.l = l
        if h_column is not None:
            h_column = _as_vector(h_column, "h_column").copy()
            if h_column.size == 0:
                raise ValueError("h_column must be non-empty")
            if not np.all(np.isfinite(h_column)):
                raise ValueError("h_column must be finite")
            h_column.setflags(write=False)
            self.h_column = h_column
            self.N = h_column.size
        else:
            H = np.array(dense, dtype=float)
            if H.ndim != 2 or H.shape[0] != H.shape[1] or H.shape[0] == 0:
                raise ValueError(f"H must be a non-empty square 2-D array, got shape {H.shape}")
            if not np.all(np.isfinite(H)):
                raise ValueError("H must be finite")
            H.setflags(write=False)
            self._dense = H
            self.h_column = None
            self.N = H.shape[0]

    # -- constructors -------------------------------------------------------
    @classmethod
    def from_markov(cls, h, N: int, l: int | None = None) -> "LiftedPlant":
        """Toeplitz plant from Markov parameters (first column ``h[l:l+N]``).

        Parameters
        ----------
        h : array_like
            Markov parameters with ``h[0] = D``.
        N : int
            Number of learnable samples.
        l : int, optional
            Relative degree (computed if None).

        Returns
        -------
        LiftedPlant

        Examples
        --------
        >>> LiftedPlant.from_markov([0.0, 2.0, 1.0], N=2).dense()
        array([[2., 0.],
               [1., 2.]])
        """
        col, l = _markov_column(h, N, l)
        return cls(h_column=col, l=l)

    @classmethod
    def from_dense(cls, H, l: int | None = None) -> "LiftedPlant":
        """Plant from an explicit N x N matrix (e.g. an LTV lifted matrix).

        Parameters
        ----------
        H : array_like, shape (N, N)
        l : int, optional
            Relative degree, recorded for information.

        Returns
        -------
        LiftedPlant

        Examples
        --------
        >>> LiftedPlant.from_dense([[1.0, 0.0], [0.5, 1.0]]).N
        2
        """
        return cls(dense=H, l=l)

    @classmethod
    def from_state_space(cls, A, B, C, D=0.0, N: int = None) -> "LiftedPlant":
        """Toeplitz plant of a SISO LTI state-space model; computes ``l`` itself.

        ``l`` is found from ``h[0..n]`` only: by Cayley-Hamilton, if
        ``h[1..n]`` are all zero then every Markov parameter is zero.

        Parameters
        ----------
        A, B, C, D
            SISO state-space matrices (see :func:`markov_parameters`).
        N : int
            Number of learnable samples.

        Returns
        -------
        LiftedPlant

        Examples
        --------
        >>> P = LiftedPlant.from_state_space([[0.5]], [1.0], [1.0], 0.0, N=2)
        >>> P.l, P.h_column
        (1, array([1. , 0.5]))
        """
        A, b, c, d = _siso_matrices(A, B, C, D)
        N = _check_positive_int(N, "N")
        n = A.shape[0]
        h = markov_parameters(A, b, c, d, n_terms=N + n + 1)
        l = relative_degree(h[: n + 1])
        return cls.from_markov(h, N, l)

    @classmethod
    def from_system(cls, sys, N: int) -> "LiftedPlant":
        """Toeplitz plant of a discrete SISO python-control system.

        Parameters
        ----------
        sys : control.StateSpace or control.TransferFunction
        N : int

        Returns
        -------
        LiftedPlant

        Examples
        --------
        >>> import control
        >>> LiftedPlant.from_system(control.tf([1.0], [1.0, -0.5], 1.0), 2).h_column
        array([1. , 0.5])
        """
        A, B, C, D, _ = _ss_from_system(sys)
        if A.size == 0:
            return cls.from_markov(np.concatenate([[float(D.reshape(()))], np.zeros(N)]), N, 0)
        return cls.from_state_space(A, B, C, D, N)

    # -- operator -----------------------------------------------------------
    @property
    def is_toeplitz(self) -> bool:
        """True when the plant is stored by its Toeplitz first column."""
        return self.h_column is not None

    @property
    def shape(self) -> tuple[int, int]:
        """``(N, N)``."""
        return (self.N, self.N)

    def dense(self) -> np.ndarray:
        """Dense ``H`` (read-only, cached).

        Returns
        -------
        H : ndarray, shape (N, N)

        Examples
        --------
        >>> LiftedPlant.from_markov([1.0, 0.5], N=2).dense()
        array([[1. , 0. ],
               [0.5, 1. ]])
        """
        if self._dense is None:
            H = scipy.linalg.toeplitz(self.h_column, np.zeros(self.N))  # eq. (37)
            H.setflags(write=False)
            self._dense = H
        return self._dense

    def _check_x(self, x) -> np.ndarray:
        x = np.asarray(x, dtype=float)
        if x.shape[0] != self.N or x.ndim not in (1, 2):
            raise ValueError(f"x must have shape ({self.N},) or ({self.N}, K), got {x.shape}")
        return x

    def _use_fft(self, structured: bool | None) -> bool:
        """Whether to use the FFT Toeplitz product (only possible for Toeplitz plants)."""
        if not self.is_toeplitz:
            return False
        if structured is None:
            return self.N >= STRUCTURED_THRESHOLD
        return bool(structured)

    def matvec(self, x, structured: bool | None = None) -> np.ndarray:
        """Apply ``H``.

        Parameters
        ----------
        x : array_like, shape (N,) or (N, K)
        structured : bool or None, optional
            For Toeplitz plants, True uses the FFT product
            ``scipy.linalg.matmul_toeplitz``, False the dense one; None (default)
            picks dense for ``N < STRUCTURED_THRESHOLD`` and FFT above.  Dense
            plants always use the dense product.

        Returns
        -------
        ndarray
            ``H @ x``.

        Examples
        --------
        >>> LiftedPlant.from_markov([1.0, 0.5], N=2).matvec([1.0, 1.0], structured=True)
        array([1. , 1.5])
        """
        x = self._check_x(x)
        if self._use_fft(structured):
            return scipy.linalg.matmul_toeplitz((self.h_column, np.zeros(self.N)), x)
        return self.dense() @ x

    def rmatvec(self, x, structured: bool | None = None) -> np.ndarray:
        """Apply ``H^T``.

        Parameters
        ----------
        x : array_like, shape (N,) or (N, K)
        structured : bool or None, optional
            As in :meth:`matvec` (``H^T`` is upper-triangular Toeplitz).

        Returns
        -------
        ndarray
            ``H.T @ x``.

        Examples
        --------
        >>> LiftedPlant.from_markov([1.0, 0.5], N=2).rmatvec([1.0, 1.0])
        array([1.5, 1. ])
        """
        x = self._check_x(x)
        if self._use_fft(structured):
            first_col = np.zeros(self.N)
            first_col[0] = self.h_column[0]
            return scipy.linalg.matmul_toeplitz((first_col, self.h_column), x)
        return self.dense().T @ x

    def norm2(self) -> float:
        """Spectral norm ``||H||_2 = sigma_max(H)`` (cached).

        Returns
        -------
        float

        Examples
        --------
        >>> LiftedPlant.from_dense(2.0 * np.eye(3)).norm2()
        2.0
        """
        if self._norm2 is None:
            self._norm2 = float(np.linalg.norm(self.dense(), 2))
        return self._norm2

    def __repr__(self) -> str:
        kind = "toeplitz" if self.is_toeplitz else "dense"
        return f"LiftedPlant(N={self.N}, l={self.l}, {kind})"


# ---------------------------------------------------------------------------
# ILC problem
# ---------------------------------------------------------------------------
@dataclass
class ILCProblem:
    """A lifted ILC tracking problem ``e = r - d - H u``.

    Parameters
    ----------
    plant : LiftedPlant
        The TRUE plant that produces the errors.
    r : ndarray, shape (N,)
        Reference on the learnable samples ``l .. l+N-1``.
    d : ndarray, shape (N,)
        Free response on the same samples.
    l : int
        Relative degree (first learnable sample).
    dt : float, optional
        Sample time.
    t : ndarray, shape (N,), optional
        Times of the learnable samples.

    Examples
    --------
    >>> P = LiftedPlant.from_markov([0.0, 1.0, 0.5], N=2)
    >>> prob = ILCProblem(P, r=np.ones(2), d=np.zeros(2), l=1)
    >>> prob.error(np.zeros(2))
    array([1., 1.])
    """

    plant: LiftedPlant
    r: np.ndarray
    d: np.ndarray
    l: int
    dt: float | None = None
    t: np.ndarray | None = field(default=None)

    def __post_init__(self):
        if not isinstance(self.plant, LiftedPlant):
            raise ValueError(f"plant must be a LiftedPlant, got {type(self.plant).__name__}")
        N = self.plant.N
        self.r = _as_vector(self.r, "r", N)
        self.d = _as_vector(self.d, "d", N)
        if not (np.all(np.isfinite(self.r)) and np.all(np.isfinite(self.d))):
            raise ValueError("r and d must be finite")
        self.l = _check_positive_int(self.l, "l", minimum=0)
        if self.plant.l is not None and self.plant.l != self.l:
            raise ValueError(
                f"l = {self.l} does not match the plant's relative degree l = {self.plant.l}: "
                "r and d would be aligned with the wrong output samples"
            )
        if self.dt is not None and (
            isinstance(self.dt, (bool, str)) or not np.isscalar(self.dt)
            or not np.isfinite(self.dt) or not self.dt > 0
        ):
            raise ValueError(f"dt must be a finite number > 0 or None, got {self.dt!r}")
        if self.t is not None:
            self.t = _finite(_as_vector(self.t, "t", N), "t")

    @property
    def N(self) -> int:
        """Number of learnable samples."""
        return self.plant.N

    def error(self, u) -> np.ndarray:
        """Trial error ``e = r - d - H u`` of the true plant.

        Parameters
        ----------
        u : array_like, shape (N,)

        Returns
        -------
        e : ndarray, shape (N,)

        Examples
        --------
        >>> prob = ILCProblem(LiftedPlant.from_dense(np.eye(2)), np.ones(2), np.zeros(2), 0)
        >>> prob.error([1.0, 0.0])
        array([0., 1.])
        """
        u = _as_vector(u, "u", self.N)
        return self.r - self.d - self.plant.matvec(u)

    def error_batch(self, U, members=None) -> np.ndarray:
        """Errors of several independent trials at once, one input per row.

        The lifted plant is deterministic, so ``members`` (which run of a batch each row
        belongs to, see :class:`supercav.ilc.trials.TrialPlant`) is accepted and ignored.

        Parameters
        ----------
        U : array_like, shape (B, N)
        members : sequence of int, optional

        Returns
        -------
        E : ndarray, shape (B, N)

        Examples
        --------
        >>> prob = ILCProblem(LiftedPlant.from_dense(np.eye(2)), np.ones(2), np.zeros(2), 0)
        >>> prob.error_batch([[1.0, 0.0], [0.0, 1.0]])
        array([[0., 1.],
               [1., 0.]])
        """
        U = np.asarray(U, dtype=float)
        if U.ndim != 2 or U.shape[1] != self.N:
            raise ValueError(f"U must have shape (B, {self.N}), got {U.shape}")
        return (self.r - self.d)[None, :] - self.plant.matvec(U.T).T

    @classmethod
    def from_systems(cls, G_r, G_u, r_full, x0=None, x0_u=None) -> "ILCProblem":
        """Pose a problem as ``y = G_r r + G_u u`` (discrete python-control systems).

        ``d`` is the simulated response of ``G_r`` to ``r_full`` from ``x0`` plus the
        zero-input response of ``G_u`` from ``x0_u``; ``H`` comes from the Markov
        parameters of ``G_u``; ``l`` is the relative degree of ``G_u``.  With
        ``r_full`` on samples ``0 .. M``, ``N = M - l + 1`` and
        ``r = r_full[l:]``, ``d = (G_r r_full)[l:]``.

        Parameters
        ----------
        G_r : control.StateSpace or control.TransferFunction or None
            Reference-to-output system (None: no reference path, ``d`` from
            ``x0_u`` only).
        G_u : control.StateSpace or control.TransferFunction
            ILC-input-to-output system, discrete SISO, same ``dt`` as ``G_r``.
        r_full : array_like, shape (M + 1,)
            Reference on samples ``0 .. M``.
        x0 : array_like, optional
            Initial state of ``G_r`` (in python-control's realization of it).
        x0_u : array_like, optional
            Initial state of ``G_u``.

        Returns
        -------
        ILCProblem

        Examples
        --------
        >>> import control
        >>> Gu = control.tf([1.0], [1.0, -0.5], 0.1)
        >>> prob = ILCProblem.from_systems(None, Gu, np.ones(5))
        >>> prob.l, prob.N
        (1, 4)
        """
        import control

        A_u, B_u, C_u, D_u, dt = _ss_from_system(G_u)
        if G_r is not None:
            _ss_from_system(G_r)  # validates SISO / discrete
            if G_r.dt != G_u.dt:
                raise ValueError(f"G_r and G_u must have the same dt, got {G_r.dt} and {G_u.dt}")
        r_full = _as_vector(r_full, "r_full")
        n_samples = r_full.size
        n = A_u.shape[0]
        if n == 0:
            h = np.concatenate([[float(D_u.reshape(()))], np.zeros(n_samples)])
            l = relative_degree(h[:1])
        else:
            h = markov_parameters(A_u, B_u, C_u, D_u, n_terms=n_samples + n + 1)
            l = relative_degree(h[: n + 1])
        N = n_samples - l
        if N < 1:
            raise ValueError(
                f"r_full must have more than l = {l} samples (relative degree of G_u), got {n_samples}"
            )
        plant = LiftedPlant.from_markov(h, N, l)

        step = 1.0 if dt is True or dt is None else float(dt)
        T = np.arange(n_samples) * step
        y_free = np.zeros(n_samples)
        if G_r is not None:
            resp = control.forced_response(G_r, T, r_full, X0=0 if x0 is None else x0)
            y_free += np.asarray(resp.outputs, dtype=float).reshape(n_samples)
        if x0_u is not None:
            resp = control.forced_response(G_u, T, np.zeros(n_samples), X0=x0_u)
            y_free += np.asarray(resp.outputs, dtype=float).reshape(n_samples)
        return cls(
            plant=plant,
            r=r_full[l:],
            d=y_free[l:],
            l=l,
            dt=None if dt is True or dt is None else float(dt),
            t=T[l:],
        )
