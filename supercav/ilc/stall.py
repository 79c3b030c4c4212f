"""A stall is a fixed point, not a level: the one test every table, claim and sweep uses.

An update ``u_{j+1} = u_j + alpha_j L_j e_j`` on the perfect model gives
``e_{j+1} = e_j - alpha_j g_j`` with ``g_j = H L_j e_j``. Its first-order effect on ``||e||^2`` is
``-2 alpha_j <e_j, g_j>``, and the parameter-optimal gain makes the whole decrease
``<e_j, g_j>^2 (2 w + ||g_j||^2) / (w + ||g_j||^2)^2`` (eq. (47) with eq. (44) / (50)). Since
``G (2 w + G) / (w + G)^2 = 1 - w^2 / (w + G)^2 <= 1`` (G = ||g_j||^2), that decrease is at most
``c_j^2 ||e_j||^2``, with the normalised first-order decrease

    c_j = |<e_j, g_j>| / (||e_j|| ||g_j||)        (the cosine between e_j and its update direction).

A run **stalls at trial j** when

1. ``c_j <= first_order_tol`` (default :data:`FIRST_ORDER_TOL` = 1e-8, about sqrt(eps): the decrease
   ``c_j^2 ||e_j||^2`` that the update can make is then below double precision of ``||e_j||^2``);
2. ``||e||`` is unchanged over the following trials: ``max_k>j | ||e_k|| - ||e_j|| | <= change_rtol ||e_j||``
   (default :data:`CHANGE_RTOL` = 1e-10) with at least ``min_following`` trials after j; and
3. ``||e_j||`` is above what the plant can reach: ``||e_j|| > (1 + floor_rtol) ||e*||`` with ``e*`` the
   least-squares residual of the error against the range of H (:func:`reachable_floor`); at the
   floor every method stops, and that is the reference's unlearnable part, not a stall.

The level of ``||e_j|| / ||e_0||`` plays no part: a fixed point at 0.005 of ``||e_0||`` is a stall, a
slow but steady decrease at 0.7 is not.
"""

from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np

__all__ = ["FIRST_ORDER_TOL", "CHANGE_RTOL", "FLOOR_RTOL", "MIN_FOLLOWING", "Stall", "StrictDecrease",
           "first_order_decrease", "poilc_decrease", "strict_decrease", "first_order_from_run", "reachable_floor", "fixed_point_stall", "run_stall"]

#: c_j at or below this is "at rounding level": the decrease c_j^2 ||e_j||^2 is below double precision (sqrt(eps)).
FIRST_ORDER_TOL = 1e-8
#: ||e|| "unchanged" over the following trials: relative to ||e_j||.
CHANGE_RTOL = 1e-10
#: ||e_j|| must exceed the reachable floor ||e*|| by this fraction to count as a stall.
FLOOR_RTOL = 1e-6
#: Trials after j needed to call ||e|| unchanged (fewer: not decided, no stall reported).
MIN_FOLLOWING = 10


@dataclass(frozen=True)
class Stall:
    """The outcome of :func:`fixed_point_stall`.

    Attributes
    ----------
    stalled : bool
        A stall trial exists.
    trial : int or None
        The first trial j that is a stall (conditions 1-3 of the module docstring).
    first_order : float
        c_j at that trial (at the last trial when there is no stall).
    error_norm : float
        ||e_j|| at that trial (at the last trial when there is no stall).
    floor : float
        ||e*||, the error no input reaches (NaN when :func:`run_stall` did not need it).
    """

    stalled: bool
    trial: int | None
    first_order: float
    error_norm: float
    floor: float


def first_order_decrease(e, g) -> float:
    """The normalised first-order decrease ``|<e, g>| / (||e|| ||g||)`` of an update along ``g``.

    0 when ``e`` or ``g`` is zero (there is no first-order decrease to make).

    Examples
    --------
    >>> first_order_decrease([1.0, 0.0], [0.0, 2.0]), round(first_order_decrease([1.0, 1.0], [2.0, 2.0]), 12)
    (0.0, 1.0)
    """
    e, g = np.asarray(e, dtype=float), np.asarray(g, dtype=float)
    ne, ng = float(np.linalg.norm(e)), float(np.linalg.norm(g))
    if ne == 0.0 or ng == 0.0:
        return 0.0
    return min(1.0, abs(float(e @ g)) / (ne * ng))


def first_order_from_run(result, H=None, direction=None) -> np.ndarray:
    """c_j for every trial j = 0 .. n-1 of a run (perfect model).

    In order of preference: the run's ``first_order`` column (written by the POILC updates, from g_j
    before the gain scales it); ``direction(j, e_j) -> g_j`` when given (e.g. ``H e_j`` for classical
    POILC); otherwise the direction ``H (u_{j+1} - u_j)`` of the update that was applied (``H`` needed:
    a dense array or an object with ``matvec``). The last is exact for methods whose step does not
    vanish; near a POILC fixed point the step is so small that ``u_{j+1} - u_j`` loses the digits
    that decide c_j, so POILC runs use the first two.
    """
    table = result.table
    if "first_order" in table and table["first_order"].iloc[1:].notna().all():
        return table["first_order"].to_numpy(float)[1:]
    E = np.asarray(result.e, dtype=float)
    if direction is not None:
        return np.array([first_order_decrease(E[j], direction(j, E[j])) for j in range(len(E) - 1)])
    if H is None:
        raise ValueError(f"{result.method}: the run has no first_order column; pass H or direction to compute it")
    matvec = H.matvec if hasattr(H, "matvec") else (lambda x: np.asarray(H, dtype=float) @ x)
    U = np.asarray(result.u, dtype=float)
    return np.array([first_order_decrease(E[j], matvec(U[j + 1] - U[j])) for j in range(len(U) - 1)])


def reachable_floor(H, e, rtol: float | None = None) -> float:
    """``||e*||``: the part of ``e`` that no input reaches, ``min_u ||e - H u||`` in double precision.

    ``e* = (I - U U^T) e`` with U the left singular vectors of H whose singular values exceed
    ``rtol * sigma_max`` (default ``N * eps``, numpy's ``matrix_rank`` tolerance). Every error of a
    run ``e_j = e_0 - H u_j`` has the same floor. Directions below the tolerance count as
    unreachable: no method learns them in double precision.

    Examples
    --------
    >>> round(reachable_floor(np.diag([1.0, 0.0]), [3.0, 4.0]), 12)
    4.0
    """
    A = np.asarray(H.dense() if hasattr(H, "dense") else H, dtype=float)
    e = np.asarray(e, dtype=float)
    U, s, _ = np.linalg.svd(A)
    tol = (max(A.shape) * np.finfo(float).eps if rtol is None else rtol) * (s[0] if s.size else 0.0)
    Ur = U[:, s > tol]
    return float(np.linalg.norm(e - Ur @ (Ur.T @ e)))


def fixed_point_stall(error_norms, first_order, floor: float = 0.0, *, first_order_tol: float = FIRST_ORDER_TOL,
                      change_rtol: float = CHANGE_RTOL, floor_rtol: float = FLOOR_RTOL,
                      min_following: int = MIN_FOLLOWING) -> Stall:
    """The first trial at which a run stalls, by the fixed-point test of the module docstring.

    Parameters
    ----------
    error_norms : array_like, shape (n + 1,)
        ||e_0|| .. ||e_n|| at full precision (the run in memory, never a rounded table).
    first_order : array_like, shape (n,)
        c_0 .. c_{n-1} (:func:`first_order_from_run`): c_j belongs to the update from trial j.
    floor : float
        ||e*|| (:func:`reachable_floor`); 0 for a plant whose H has full numerical rank.
    first_order_tol, change_rtol, floor_rtol : float
    min_following : int
        Trials after j needed to call ||e|| unchanged.

    Returns
    -------
    Stall

    Examples
    --------
    A fixed point at 0.005 of ||e_0|| stalls; a slow, steady decrease far above it does not:

    >>> en = [1.0, 0.5, 0.1, 0.01] + [0.005] * 12
    >>> fixed_point_stall(en, [0.9, 0.8, 0.5, 0.3] + [1e-15] * 11).trial
    4
    >>> slow = 0.7 * 0.999 ** np.arange(16)
    >>> fixed_point_stall(slow, [1e-3] * 15).stalled
    False
    """
    en = np.asarray(error_norms, dtype=float)
    c = np.asarray(first_order, dtype=float)
    if en.ndim != 1 or c.ndim != 1 or c.size != en.size - 1:
        raise ValueError(f"error_norms (n + 1 values) and first_order (n values) do not match: "
                         f"{en.size} and {c.size}")
    if not (np.all(np.isfinite(en)) and np.all(np.isfinite(c))):
        raise ValueError("error_norms and first_order must be finite")
    n = c.size
    for j in range(max(0, n - min_following + 1)):
        if c[j] > first_order_tol or en[j] <= (1.0 + floor_rtol) * floor:
            continue
        if np.max(np.abs(en[j + 1:] - en[j])) <= change_rtol * en[j]:
            return Stall(True, j, float(c[j]), float(en[j]), float(floor))
    return Stall(False, None, float(c[-1]) if n else float("nan"), float(en[-1]), float(floor))


def run_stall(result, H=None, floor: float | None = None, direction=None, **kwargs) -> Stall:
    """:func:`fixed_point_stall` of a :class:`~supercav.ilc.trials.TrialResult` (perfect model).

    ``floor`` defaults to :func:`reachable_floor` of ``e_0`` (``H`` needed then). That floor (an SVD
    of H) is computed only when the run has a fixed point above zero: a floor only removes
    candidates, so a run without one does not stall at any floor, and its ``Stall.floor`` is NaN
    (not computed). ``direction`` as in :func:`first_order_from_run`.
    """
    if floor is None and H is None:
        raise ValueError("run_stall needs H or floor")
    en, c = result.error_norms, first_order_from_run(result, H, direction)
    if floor is None:
        at_zero = fixed_point_stall(en, c, 0.0, **kwargs)
        if not at_zero.stalled:
            return replace(at_zero, floor=float("nan"))
        floor = reachable_floor(H, result.e[0])
    return fixed_point_stall(en, c, floor, **kwargs)


@dataclass(frozen=True)
class StrictDecrease:
    """The strict decrease of eq. (46) for a POILC run, judged from its closed form (:func:`strict_decrease`).

    Attributes
    ----------
    n_trials : int
        Updates judged (trials 0 .. n-1 of the run).
    n_x_zero : int
        Trials with ``X_j = <e_j, g_j>`` exactly 0 (no decrease: eq. (46)'s strict reading fails there).
    below_eps_from : int or None
        The first trial j from which the predicted decrease is below ``eps ||e_j||^2`` on every later
        trial: from there the computed norms cannot show the decrease (equal, or moving by rounding).
    total_below_eps : float
        The predicted decrease of ``||e||^2`` summed from ``below_eps_from`` on, relative to
        ``||e_below_eps_from||^2`` (0 when there is no such trial).
    rounding_changes : int
        Trials (from ``below_eps_from`` on) whose computed ``||e||`` changed at all, up or down: rounding.
    """

    n_trials: int
    n_x_zero: int
    below_eps_from: int | None
    total_below_eps: float
    rounding_changes: int

    @property
    def strict(self) -> bool:
        """Eq. (46) holds strictly on every trial: the closed form's decrease is positive wherever X_j != 0."""
        return self.n_x_zero == 0


def poilc_decrease(e, g, w: float) -> float:
    """The exact one-trial decrease of ``||e||^2`` under the parameter-optimal gain along ``g``.

    ``||e||^2 - ||e - alpha g||^2 = X^2 (2 w + ||g||^2) / (w + ||g||^2)^2`` with ``X = <e, g>`` and
    ``alpha = X / (w + ||g||^2)`` (eqs. (44) / (50) in (45) / (49)): positive whenever ``X != 0``.

    Examples
    --------
    >>> poilc_decrease([1.0, 0.0], [1.0, 0.0], 1.0)
    0.75
    """
    e, g = np.asarray(e, dtype=float), np.asarray(g, dtype=float)
    x, gg = float(e @ g), float(g @ g)
    return x * x * (2.0 * w + gg) / (w + gg) ** 2


def strict_decrease(result, directions, w) -> StrictDecrease:
    """Eq. (46)'s strict decrease of a POILC run, judged from the closed form at full precision.

    Parameters
    ----------
    result : TrialResult
        The run (its ``e`` at full precision).
    directions : callable
        ``directions(j, e_j) -> g_j``, the update direction of trial j (``H e_j`` for classical POILC).
    w : float or array_like
        The gain penalty of each trial (one value: constant).

    Returns
    -------
    StrictDecrease
    """
    E = np.asarray(result.e, dtype=float)
    n = len(E) - 1
    wj = np.broadcast_to(np.asarray(w, dtype=float), (n,))
    x_zero, dec = 0, np.empty(n)
    for j in range(n):
        g = np.asarray(directions(j, E[j]), dtype=float)
        x_zero += float(E[j] @ g) == 0.0 and float(E[j] @ E[j]) > 0.0
        dec[j] = poilc_decrease(E[j], g, wj[j])
    ee = np.einsum("ij,ij->i", E[:-1], E[:-1])
    small = dec < np.finfo(float).eps * ee
    tail = np.flatnonzero(~small)
    start = (int(tail[-1]) + 1 if tail.size else 0) if small[-1] else None
    if start is None:
        return StrictDecrease(n, x_zero, None, 0.0, 0)
    norms = np.sqrt(np.einsum("ij,ij->i", E, E))
    changes = int(np.count_nonzero(np.diff(norms[start:]) != 0.0))
    return StrictDecrease(n, x_zero, start, float(dec[start:].sum() / ee[start]), changes)
