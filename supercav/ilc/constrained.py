"""ILC under the cavitator's input limits: norm-optimal ILC with the deflection box (bounded
least squares) or with the box and the rate limit (a QP, OSQP), and any law clipped to the box.
"""

from __future__ import annotations

import numpy as np

from supercav.ilc.base import ILCAlgorithm, _WrapperILC, _finite_scalar, _positive

__all__ = ["ConstrainedNormOptimalILC", "ClippedILC", "RateConstrainedNormOptimalILC"]


class ConstrainedNormOptimalILC(ILCAlgorithm):
    """Norm-optimal ILC with a box on the cavitator deflection (bounded least squares).

    Each trial solves, with ``scipy.optimize.lsq_linear``,
    ``min ||e_j - H du||^2 + r ||du||^2`` subject to
    ``lower <= offset + u_j + du <= upper``, and sets ``u_{j+1} = u_j + du``: the
    simple-form :class:`NormOptimalILC` when the box is inactive. ``offset`` is the trim
    deflection, so the box is on the absolute delta_c.

    Parameters
    ----------
    r_weight : float
        Input-change weight r > 0.
    lower, upper : float
        Bounds on the absolute cavitator deflection (rad), lower < upper.
    offset : float
        Trim deflection added to u to give delta_c (rad).
    name : str, optional

    Examples
    --------
    >>> from supercav.ilc.lifted import LiftedPlant
    >>> alg = ConstrainedNormOptimalILC(1e-6, lower=-0.5, upper=0.5)
    >>> alg.reset(LiftedPlant.from_dense(np.eye(2)))
    >>> np.round(alg.update(np.zeros(2), np.array([2.0, 0.25]))[0], 6)
    array([0.5 , 0.25])
    """

    def __init__(self, r_weight: float, lower: float, upper: float, offset: float = 0.0,
                 name: str | None = None):
        super().__init__()
        self.r_weight = _positive(r_weight, "r_weight")
        self.lower = float(lower)
        self.upper = float(upper)
        if not (np.isfinite(self.lower) and np.isfinite(self.upper) and self.lower < self.upper):
            raise ValueError(f"the box must have finite lower < upper, got [{lower!r}, {upper!r}]")
        self.offset = _finite_scalar(offset, "offset")
        self.name = name if name is not None else f"constrained norm-optimal (r={self.r_weight:g})"

    def _reset(self, model):
        H = model.dense()
        N = model.N
        self._A = np.vstack([H, np.sqrt(self.r_weight) * np.eye(N)])
        self._zeros = np.zeros(N)

    def _update(self, u, e):
        from scipy.optimize import lsq_linear

        lo = self.lower - self.offset - u
        hi = self.upper - self.offset - u
        lo = np.minimum(lo, 0.0)  # u_j itself may sit outside the box (saturating plant)
        hi = np.maximum(hi, 0.0)
        sol = lsq_linear(self._A, np.concatenate([e, self._zeros]), bounds=(lo, hi),
                         method="bvls", tol=1e-12)
        du = sol.x
        active = float(np.mean((du <= lo + 1e-12) | (du >= hi - 1e-12)))
        return u + du, {"box_active_fraction": active}


class ClippedILC(_WrapperILC):
    """Another update with its result projected onto the deflection box each trial.

    ``u_{j+1} = clip(update(u_j, e_j), lower - offset, upper - offset)``: the input the next
    update starts from is the one the plant can apply (no wind-up of a requested input beyond
    the box). The rate limit is not projected (the plant still saturates it).

    Parameters
    ----------
    inner : ILCAlgorithm
    lower, upper : float
        Bounds on the absolute cavitator deflection (rad), lower < upper.
    offset : float
        Trim deflection added to u (rad).

    Examples
    --------
    >>> from supercav.ilc.lifted import LiftedPlant
    >>> from supercav.ilc.peers import ArimotoPType
    >>> alg = ClippedILC(ArimotoPType(1.0), lower=-0.5, upper=0.5)
    >>> alg.reset(LiftedPlant.from_dense(np.eye(2)))
    >>> alg.update(np.zeros(2), np.array([2.0, 0.25]))[0]
    array([0.5 , 0.25])
    """

    def __init__(self, inner: ILCAlgorithm, lower: float, upper: float, offset: float = 0.0):
        super().__init__(inner)
        self.lower, self.upper = float(lower), float(upper)
        if not (np.isfinite(self.lower) and np.isfinite(self.upper) and self.lower < self.upper):
            raise ValueError(f"the box must have finite lower < upper, got [{lower!r}, {upper!r}]")
        self.offset = _finite_scalar(offset, "offset")
        self.name = f"{inner.name} (clipped)"

    def _update(self, u, e):
        v, info = self.inner.update(u, e)
        info = {k: x for k, x in info.items() if k != "first_order"}  # the clipped step has another direction
        return np.clip(v, self.lower - self.offset, self.upper - self.offset), info


class RateConstrainedNormOptimalILC(ILCAlgorithm):
    """Norm-optimal ILC with the deflection box and the rate limit in the update (a QP, OSQP).

    Each trial solves ``min ||e_j - H du||^2 + r ||du||^2`` subject to
    ``lower <= offset + u_j + du <= upper`` and
    ``|delta_c(k) - delta_c(k-1)| <= rate_max dt`` for every sample (``delta_c(-1)`` the trim
    ``offset``), the limits of the plant's saturation, with OSQP (tolerances 1e-6, solution
    polished); then ``u_{j+1} = u_j + du``. Without active constraints it is the simple-form
    :class:`NormOptimalILC`.

    Parameters
    ----------
    r_weight : float
        Input-change weight r > 0.
    lower, upper : float
        Bounds on the absolute cavitator deflection (rad).
    rate_max : float
        Rate limit (rad/s), > 0.
    dt : float
        Sample time (s).
    offset : float
        Trim deflection (rad).
    name : str, optional

    Examples
    --------
    >>> from supercav.ilc.lifted import LiftedPlant
    >>> alg = RateConstrainedNormOptimalILC(1e-9, lower=-1.0, upper=1.0, rate_max=10.0, dt=0.1)
    >>> alg.reset(LiftedPlant.from_dense(np.eye(3)))
    >>> np.round(alg.update(np.zeros(3), np.array([0.5, 3.0, 0.0]))[0], 6)
    array([0.5, 1. , 0. ])
    """

    def __init__(self, r_weight: float, lower: float, upper: float, rate_max: float, dt: float,
                 offset: float = 0.0, name: str | None = None):
        super().__init__()
        self.r_weight = _positive(r_weight, "r_weight")
        self.lower, self.upper = float(lower), float(upper)
        if not (np.isfinite(self.lower) and np.isfinite(self.upper) and self.lower < self.upper):
            raise ValueError(f"the box must have finite lower < upper, got [{lower!r}, {upper!r}]")
        self.rate_max = _positive(rate_max, "rate_max")
        self.dt = _positive(dt, "dt")
        self.offset = _finite_scalar(offset, "offset")
        self.name = name if name is not None else f"constrained norm-optimal (box + rate, QP, r={self.r_weight:g})"

    def _reset(self, model):
        import osqp
        import scipy.sparse as sp

        H = model.dense()
        N = model.N
        self._H = H
        P = sp.csc_matrix(np.triu(2.0 * (H.T @ H + self.r_weight * np.eye(N))))
        D = sp.eye(N, format="csc") - sp.eye(N, k=-1, format="csc")  # (D x)_k = x_k - x_(k-1), x_(-1) = 0
        self._D = D
        A = sp.vstack([sp.eye(N, format="csc"), D], format="csc")
        self._solver = osqp.OSQP()
        zeros = np.zeros(N)
        self._solver.setup(P, zeros, A, np.full(2 * N, -np.inf), np.full(2 * N, np.inf), verbose=False,
                           eps_abs=1e-6, eps_rel=1e-6, max_iter=200_000, polishing=True, warm_starting=True)

    def _update(self, u, e):
        step = self.rate_max * self.dt
        lo = np.concatenate([self.lower - self.offset - u, -step - self._D @ u])
        hi = np.concatenate([self.upper - self.offset - u, step - self._D @ u])
        lo, hi = np.minimum(lo, 0.0), np.maximum(hi, 0.0)  # u_j itself may violate a limit: du = 0 stays feasible
        self._solver.update(q=-2.0 * (self._H.T @ e), l=lo, u=hi)
        res = self._solver.solve(raise_error=False)
        status = str(res.info.status)
        if status.lower() != "solved" or res.x is None or not np.all(np.isfinite(res.x)):
            raise FloatingPointError(f"{self.name}: OSQP did not solve the update QP (status {status!r})")
        du = np.asarray(res.x, dtype=float)
        return u + du, {"qp_iterations": float(res.info.iter)}
