"""Markov parameters of a SISO system and its relative degree (paper Section 3, eqs. (33)-(36)).

Markov parameters are indexed so that ``h[0] = D`` and ``h[k] = C A^(k-1) B``
for ``k >= 1``; the first column of the lifted plant ``H`` (:mod:`supercav.ilc.lifted`, eq. (37))
is ``h[l:l+N]``, ``l`` the relative degree (eq. 36).

Three implementations of the same quantity: :func:`markov_parameters` (the recurrence
``v <- A v``, the one the lifted plants use), :func:`markov_parameters_matrix_power` (the literal
formula, a reference) and :func:`markov_parameters_vectorised` (block doubling of the Krylov
matrix); tests/test_lifted.py checks that they agree, ``supercav.studies.benchmarks`` times them.
"""

from __future__ import annotations

import numpy as np

__all__ = [
    "markov_parameters",
    "markov_parameters_matrix_power",
    "markov_parameters_vectorised",
    "markov_parameters_from_system",
    "relative_degree",
    "DEFAULT_RELATIVE_DEGREE_TOL",
]

#: Default relative tolerance below which a Markov parameter counts as zero.
DEFAULT_RELATIVE_DEGREE_TOL = 1e-12


# ---------------------------------------------------------------------------
# input validation helpers
# ---------------------------------------------------------------------------
def _siso_matrices(A, B, C, D=0.0):
    """Validate and reshape SISO state-space matrices.

    Parameters
    ----------
    A : array_like, shape (n, n)
    B : array_like, shape (n,) or (n, 1)
    C : array_like, shape (n,) or (1, n)
    D : float or array_like of size 1

    Returns
    -------
    A : ndarray, shape (n, n)
    b : ndarray, shape (n,)
    c : ndarray, shape (n,)
    d : float

    Examples
    --------
    >>> A, b, c, d = _siso_matrices([[0.5]], [1.0], [2.0])
    >>> b.shape, c.shape, d
    ((1,), (1,), 0.0)
    """
    A = np.atleast_2d(np.asarray(A, dtype=float))
    if A.ndim != 2 or A.shape[0] != A.shape[1]:
        raise ValueError(f"A must be a square 2-D array, got shape {A.shape}")
    n = A.shape[0]
    B = np.asarray(B, dtype=float)
    if B.shape not in ((n,), (n, 1)):
        raise ValueError(
            f"B must have shape ({n},) or ({n}, 1) for a SISO system, got {B.shape}"
        )
    C = np.asarray(C, dtype=float)
    if C.shape not in ((n,), (1, n)):
        raise ValueError(
            f"C must have shape ({n},) or (1, {n}) for a SISO system, got {C.shape}"
        )
    D = np.asarray(D, dtype=float)
    if D.size != 1:
        raise ValueError(f"D must be a scalar for a SISO system, got shape {D.shape}")
    for name, M in (("A", A), ("B", B), ("C", C), ("D", D)):
        if not np.all(np.isfinite(M)):
            raise ValueError(f"{name} must be finite (no nan or inf entries)")
    return A, B.reshape(n), C.reshape(n), float(D.reshape(()))


def _check_n_terms(n_terms) -> int:
    """Return ``n_terms`` as an int >= 1, else raise ValueError."""
    if n_terms is None:
        raise ValueError("n_terms is required (number of Markov parameters h[0..n_terms-1])")
    if isinstance(n_terms, bool) or int(n_terms) != n_terms or n_terms < 1:
        raise ValueError(f"n_terms must be an integer >= 1, got {n_terms!r}")
    return int(n_terms)


def _as_vector(x, name: str, length: int | None = None) -> np.ndarray:
    """Return a 1-D float array, checking its length if given (finiteness: see _finite)."""
    x = np.asarray(x, dtype=float)
    if x.ndim != 1:
        raise ValueError(f"{name} must be a 1-D array, got shape {x.shape}")
    if length is not None and x.shape[0] != length:
        raise ValueError(f"{name} must have length {length}, got {x.shape[0]}")
    return x



# ---------------------------------------------------------------------------
# Markov parameters: three implementations of the same quantity
# ---------------------------------------------------------------------------
def markov_parameters(A, B, C, D=0.0, n_terms=None) -> np.ndarray:
    """Markov parameters of a SISO system by the recurrence ``v <- A v``.

    Parameters
    ----------
    A : array_like, shape (n, n)
        State matrix of ``x(k+1) = A x(k) + B u(k)`` (eq. 33).
    B : array_like, shape (n,) or (n, 1)
        Input matrix.
    C : array_like, shape (n,) or (1, n)
        Output matrix of ``y(k) = C x(k) + D u(k)`` (eq. 34).
    D : float, optional
        Feed-through (default 0).
    n_terms : int
        Number of parameters to return (required).

    Returns
    -------
    h : ndarray, shape (n_terms,)
        ``h[0] = D`` and ``h[k] = C A^(k-1) B`` for ``k >= 1``.

    Examples
    --------
    >>> markov_parameters([[0.5]], [1.0], [1.0], 0.0, n_terms=4)
    array([0.  , 1.  , 0.5 , 0.25])
    """
    A, b, c, d = _siso_matrices(A, B, C, D)
    n_terms = _check_n_terms(n_terms)
    h = np.empty(n_terms)
    h[0] = d
    v = b.copy()  # v = A^(k-1) B
    for k in range(1, n_terms):
        h[k] = c @ v
        v = A @ v
    return h


def markov_parameters_matrix_power(A, B, C, D=0.0, n_terms=None) -> np.ndarray:
    """Markov parameters by the literal formula ``C A^(k-1) B`` (reference version).

    Uses ``np.linalg.matrix_power`` for each term; O(n_terms n^3 log k) and meant
    only as a benchmark / cross-check of :func:`markov_parameters`.

    Parameters
    ----------
    A, B, C, D, n_terms
        As in :func:`markov_parameters`.

    Returns
    -------
    h : ndarray, shape (n_terms,)

    Examples
    --------
    >>> markov_parameters_matrix_power([[0.5]], [1.0], [1.0], 2.0, n_terms=3)
    array([2. , 1. , 0.5])
    """
    A, b, c, d = _siso_matrices(A, B, C, D)
    n_terms = _check_n_terms(n_terms)
    h = np.empty(n_terms)
    h[0] = d
    for k in range(1, n_terms):
        h[k] = c @ np.linalg.matrix_power(A, k - 1) @ b
    return h


def markov_parameters_vectorised(A, B, C, D=0.0, n_terms=None) -> np.ndarray:
    """Markov parameters by block doubling of the Krylov matrix.

    Starting from ``K = [B]`` and ``P = A``, repeat ``K <- [K, P K]``,
    ``P <- P @ P``; after ``s`` doublings ``K = [B, AB, ..., A^(2^s - 1) B]``.
    Only ``ceil(log2(n_terms))`` matrix-matrix products are needed, and the
    result is ``C K``.

    Parameters
    ----------
    A, B, C, D, n_terms
        As in :func:`markov_parameters`.

    Returns
    -------
    h : ndarray, shape (n_terms,)

    Examples
    --------
    >>> markov_parameters_vectorised([[0.5]], [1.0], [1.0], 0.0, n_terms=4)
    array([0.  , 1.  , 0.5 , 0.25])
    """
    A, b, c, d = _siso_matrices(A, B, C, D)
    n_terms = _check_n_terms(n_terms)
    needed = n_terms - 1  # columns A^0 B ... A^(needed-1) B
    h = np.empty(n_terms)
    h[0] = d
    if needed == 0:
        return h
    K = b[:, None]
    P = A.copy()
    while K.shape[1] < needed:
        K = np.hstack([K, P @ K])
        if K.shape[1] < needed:
            P = P @ P
    h[1:] = c @ K[:, :needed]
    return h


def _ss_from_system(sys):
    """Return (A, B, C, D, dt) of a SISO python-control system.

    Parameters
    ----------
    sys : control.StateSpace or control.TransferFunction
        Discrete-time SISO system.

    Returns
    -------
    A, B, C, D : ndarray
    dt : float or True

    Examples
    --------
    >>> import control
    >>> A, B, C, D, dt = _ss_from_system(control.ss([[0.5]], [[1]], [[1]], [[0]], 0.1))
    >>> dt
    0.1
    """
    import control

    if not isinstance(sys, (control.StateSpace, control.TransferFunction)):
        raise ValueError(
            f"sys must be a python-control StateSpace or TransferFunction, got {type(sys).__name__}"
        )
    if sys.ninputs != 1 or sys.noutputs != 1:
        raise ValueError(
            "sys must be SISO, got (noutputs, ninputs) = "
            f"({sys.noutputs}, {sys.ninputs})"
        )
    if sys.dt == 0:
        raise ValueError("sys must be a discrete-time system (dt != 0), got a continuous-time one")
    ss = control.ss(sys)
    return (
        np.asarray(ss.A, dtype=float),
        np.asarray(ss.B, dtype=float),
        np.asarray(ss.C, dtype=float),
        np.asarray(ss.D, dtype=float),
        sys.dt,
    )


def markov_parameters_from_system(sys, n_terms) -> np.ndarray:
    """Markov parameters of a discrete SISO python-control system.

    Parameters
    ----------
    sys : control.StateSpace or control.TransferFunction
        Discrete-time SISO system.  MIMO systems raise ValueError.
    n_terms : int
        Number of parameters.

    Returns
    -------
    h : ndarray, shape (n_terms,)
        ``h[0] = D``, ``h[k] = C A^(k-1) B``.

    Examples
    --------
    >>> import control
    >>> G = control.tf([1.0], [1.0, -0.5], 1.0)
    >>> markov_parameters_from_system(G, 4)
    array([0.  , 1.  , 0.5 , 0.25])
    """
    A, B, C, D, _ = _ss_from_system(sys)
    if A.size == 0:  # static gain
        n_terms = _check_n_terms(n_terms)
        h = np.zeros(n_terms)
        h[0] = float(D.reshape(()))
        return h
    return markov_parameters(A, B, C, D, n_terms=n_terms)


def relative_degree(h, tol: float = DEFAULT_RELATIVE_DEGREE_TOL) -> int:
    """Relative degree from Markov parameters, eq. (36).

    Parameters
    ----------
    h : array_like, shape (K,)
        Markov parameters with ``h[0] = D``.
    tol : float, optional
        A parameter counts as zero when ``|h[k]| <= tol * max|h|``.

    Returns
    -------
    l : int
        0 if ``h[0] != 0``, else the smallest ``k`` with ``h[k] != 0``.

    Examples
    --------
    >>> relative_degree([0.0, 0.0, 2.0, 1.0])
    2
    >>> relative_degree([1.0, 0.5])
    0
    """
    h = _as_vector(h, "h")
    if h.size == 0:
        raise ValueError("h must contain at least one Markov parameter, got an empty array")
    if not np.all(np.isfinite(h)):
        raise ValueError("h must be finite")
    if not tol >= 0:
        raise ValueError(f"tol must be >= 0, got {tol}")
    scale = np.max(np.abs(h))
    if scale == 0:
        raise ValueError(
            f"all {h.size} Markov parameters are zero: the input does not reach the output "
            "within this horizon, so the relative degree is undefined"
        )
    nonzero = np.flatnonzero(np.abs(h) > tol * scale)
    return int(nonzero[0])
