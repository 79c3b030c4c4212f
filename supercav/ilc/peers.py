"""The peer ILC laws on the same lifted plant: Arimoto P-type, gradient (with a model and
model-free), norm-optimal, model inverse, and the zero-phase Q-filter around any law.
"""

from __future__ import annotations

import numpy as np
import scipy.linalg

from supercav.ilc.base import ILCAlgorithm, _WrapperILC, _finite_scalar, _nonnegative, _positive

__all__ = [
    "ArimotoPType",
    "GradientILC",
    "NormOptimalILC",
    "ModelInverseILC",
    "ModelFreeGradientILC",
    "QFilteredILC",
    "estimate_plant_gain",
]


# ---------------------------------------------------------------------------
# peer methods on the same lifted plant
# ---------------------------------------------------------------------------
class ArimotoPType(ILCAlgorithm):
    """Arimoto P-type ILC ``u <- u + gamma e``.

    The lifted error is already shifted by the relative degree ``l``
    (``e = [e(l), ..., e(l+N-1)]``), so this is the classical
    ``u_{j+1}(k) = u_j(k) + gamma e_j(k + l)``.

    Parameters
    ----------
    gamma : float
        Fixed learning gain.
    name : str, optional

    Examples
    --------
    >>> from supercav.ilc.lifted import LiftedPlant
    >>> alg = ArimotoPType(0.5)
    >>> alg.reset(LiftedPlant.from_dense(np.eye(2)))
    >>> alg.update(np.zeros(2), np.ones(2))[0]
    array([0.5, 0.5])
    """

    def __init__(self, gamma: float, name: str = "Arimoto P-type"):
        super().__init__()
        self.gamma = _finite_scalar(gamma, "gamma")
        self.name = name

    def _update(self, u, e):
        return u + self.gamma * e, {}


class GradientILC(ILCAlgorithm):
    """Gradient (adjoint) ILC ``u <- u + beta H^T e``.

    Monotone in ``||e||`` on the exact model for ``0 < beta < 2 / ||H||_2^2``. On the exact
    model ``e <- (I - beta H H^T) e``: the i-th left singular direction contracts by
    ``|1 - beta sigma_i^2|``, whatever the sign of ``H + H^T``.

    Parameters
    ----------
    beta : float, optional
        Step; default ``1 / ||H||_2^2`` computed in :meth:`reset`.
    name : str, optional
    line_search : bool
        Step of each trial by exact line search on the model,
        ``beta_j = ||H^T e||^2 / ||H H^T e||^2`` (steepest descent), instead of a fixed beta.

    Examples
    --------
    >>> from supercav.ilc.lifted import LiftedPlant
    >>> alg = GradientILC()
    >>> alg.reset(LiftedPlant.from_dense(2 * np.eye(2)))
    >>> alg.update(np.zeros(2), np.ones(2))[0]
    array([0.5, 0.5])
    """

    def __init__(self, beta: float | None = None, name: str = "gradient", line_search: bool = False):
        super().__init__()
        if line_search and beta is not None:
            raise ValueError("give either a fixed step beta or line_search=True, not both")
        self.beta_input = None if beta is None else _positive(beta, "beta")
        self.beta: float | None = None
        self.line_search = bool(line_search)
        self.name = name

    def _reset(self, model):
        if self.beta_input is None:
            s = model.norm2()
            if s == 0:
                raise ValueError("the model H is zero: no default beta = 1/||H||^2")
            self.beta = 1.0 / s**2
        else:
            self.beta = self.beta_input

    def _update(self, u, e):
        g = self.model.rmatvec(e)
        if self.line_search:  # exact line search on the model: min_beta ||e - beta H H^T e||
            Hg = self.model.matvec(g)
            d = float(Hg @ Hg)
            beta = float(g @ g) / d if d > 0 else 0.0
            return u + beta * g, {"beta": beta}
        return u + self.beta * g, {"beta": self.beta}


class NormOptimalILC(ILCAlgorithm):
    """Norm-optimal ILC (Amann-Owens; general form after Norrlof).

    Simple form, ``NormOptimalILC(r_weight=r)`` (Q = I, R = r I, minimising
    ``||e_{j+1}||^2 + r ||u_{j+1} - u_j||^2``)::

        u_{j+1} = u_j + (r I + H^T H)^{-1} H^T e_j,

    so on the exact model ``e_{j+1} = (I + H H^T / r)^{-1} e_j``.

    General form, ``NormOptimalILC(rho=rho, lam=lam)`` (minimising
    ``||e_{j+1}||^2 + rho ||u_{j+1}||^2 + lam ||u_{j+1} - u_j||^2``)::

        u_{j+1} = Q (u_j + L e_j),
        Q = ((rho + lam) I + H^T H)^{-1} (lam I + H^T H),
        L = (lam I + H^T H)^{-1} H^T.

    ``rho = 0, lam = r`` is the simple form.  ``lam = 0, rho = r`` gives
    ``u_{j+1} = (r I + H^T H)^{-1} H^T (e_j + H u_j)``; on the exact model
    ``e_j + H u_j = r - d`` is constant, so it jumps in one trial to the
    Tikhonov solution ``(r I + H^T H)^{-1} H^T (r - d)`` and stays there.

    Parameters
    ----------
    r_weight : float, optional
        ``r > 0`` of the simple form.
    rho : float, optional
        Input-size weight ``>= 0`` of the general form.
    lam : float, optional
        Input-change weight ``>= 0`` of the general form (``lam = 0`` needs
        ``H^T H`` invertible).
    name : str, optional

    Examples
    --------
    >>> from supercav.ilc.lifted import LiftedPlant
    >>> alg = NormOptimalILC(r_weight=1.0)
    >>> alg.reset(LiftedPlant.from_dense(np.eye(2)))
    >>> alg.update(np.zeros(2), np.ones(2))[0]
    array([0.5, 0.5])
    """

    def __init__(self, r_weight: float | None = None, *, rho: float | None = None,
                 lam: float | None = None, name: str | None = None):
        super().__init__()
        general = rho is not None or lam is not None
        if general and r_weight is not None:
            raise ValueError("give either r_weight (simple form) or rho and lam (general form), not both")
        if not general and r_weight is None:
            raise ValueError("r_weight must be given (or rho and lam for the general form)")
        self.general = general
        if general:
            self.rho = _nonnegative(0.0 if rho is None else rho, "rho")
            self.lam = _nonnegative(0.0 if lam is None else lam, "lam")
            self.r_weight = None
        else:
            self.r_weight = _positive(r_weight, "r_weight")
            self.rho, self.lam = 0.0, self.r_weight
        self.name = name if name is not None else (
            f"norm-optimal (rho={self.rho:g}, lam={self.lam:g})" if general
            else f"norm-optimal (r={self.r_weight:g})"
        )

    @staticmethod
    def _cho(M: np.ndarray, what: str):
        try:
            return scipy.linalg.cho_factor(M)
        except np.linalg.LinAlgError as exc:
            raise ValueError(f"{what} is not positive definite (singular H^T H with zero weight?): {exc}") from exc

    def _reset(self, model):
        H = model.dense()
        N = model.N
        HtH = H.T @ H
        self._H = H
        if not self.general:
            self._cf = self._cho(self.r_weight * np.eye(N) + HtH, "r I + H^T H")
        else:
            self._cf_L = self._cho(self.lam * np.eye(N) + HtH, "lam I + H^T H")
            self._cf_Q = self._cho((self.rho + self.lam) * np.eye(N) + HtH, "(rho + lam) I + H^T H")

    def _update(self, u, e):
        Hte = self._H.T @ e
        if not self.general:
            return u + scipy.linalg.cho_solve(self._cf, Hte), {}
        v = u + scipy.linalg.cho_solve(self._cf_L, Hte)  # u + L e
        rhs = self.lam * v + self._H.T @ (self._H @ v)  # (lam I + H^T H) v
        return scipy.linalg.cho_solve(self._cf_Q, rhs), {}  # Q (u + L e)


class ModelInverseILC(ILCAlgorithm):
    """Model-inverse ILC ``u <- u + gamma H^{-1} e``.

    On the exact model with ``gamma = 1`` the error is zero after one trial.

    Parameters
    ----------
    gamma : float, optional
        Gain (default 1).
    max_condition : float, optional
        ``reset`` raises ValueError if ``cond(H)`` exceeds this (or is infinite).
    name : str, optional

    Examples
    --------
    >>> from supercav.ilc.lifted import LiftedPlant
    >>> alg = ModelInverseILC()
    >>> alg.reset(LiftedPlant.from_dense([[2.0, 0.0], [1.0, 2.0]]))
    >>> alg.update(np.zeros(2), np.array([2.0, 3.0]))[0]
    array([1., 1.])
    """

    def __init__(self, gamma: float = 1.0, max_condition: float = 1e12, name: str = "model inverse"):
        super().__init__()
        self.gamma = _finite_scalar(gamma, "gamma")
        self.max_condition = _positive(max_condition, "max_condition")
        self.name = name

    def _reset(self, model):
        H = model.dense()
        with np.errstate(divide="ignore", invalid="ignore"):
            cond = float(np.linalg.cond(H))
        if not np.isfinite(cond) or cond > self.max_condition:
            raise ValueError(
                f"H is singular or ill-conditioned: condition number {cond:.3g} exceeds "
                f"max_condition = {self.max_condition:.3g}"
            )
        self._H = H
        self._lower = bool(np.all(np.triu(H, 1) == 0))
        self._lu = None if self._lower else scipy.linalg.lu_factor(H)
        self.condition_number = cond

    def _update(self, u, e):
        if self._lower:
            du = scipy.linalg.solve_triangular(self._H, e, lower=True)
        else:
            du = scipy.linalg.lu_solve(self._lu, e)
        return u + self.gamma * du, {}


# ---------------------------------------------------------------------------
# model-free methods: the adjoint and the gain measured on the plant
# ---------------------------------------------------------------------------
def _reverse(x: np.ndarray) -> np.ndarray:
    """Time reversal T of a lifted signal (T = T^T = T^{-1})."""
    return np.ascontiguousarray(x[..., ::-1])


class ModelFreeGradientILC(ILCAlgorithm):
    """Gradient ILC without a model: H^T e from one time-reversed experiment per trial.

    For a lifted LTI plant H is lower-triangular Toeplitz, so ``H^T = T H T`` with T the
    time reversal. Before each update the runner applies the probe input
    ``u_j + gamma T e_j`` (:meth:`probe_inputs`, one extra experiment); its error is
    ``e' = e_j - gamma H T e_j``, so ``H^T e_j = T (e_j - e') / gamma`` and
    ``u_{j+1} = u_j + beta H^T e_j``: the gradient ILC ``u + beta H^T e`` with the adjoint
    measured on the plant (the model-free ILC of IterativeLearningControl2.jl). On a
    nonlinear or time-varying plant the probe gives the adjoint of its LTI part only.

    Parameters
    ----------
    beta : float
        Step (> 0); ``1 / ||H||_2^2`` is the usual choice (monotone below ``2 / ||H||_2^2``).
    gamma : float
        Probe gain (> 0): the probe perturbs u by ``gamma T e_j``.
    name : str, optional

    Examples
    --------
    >>> from supercav.ilc.lifted import LiftedPlant, ILCProblem
    >>> from supercav.ilc.trials import run_trials
    >>> prob = ILCProblem(LiftedPlant.from_markov([0.0, 1.0, 0.5], N=2), np.ones(2), np.zeros(2), 1)
    >>> res = run_trials(ModelFreeGradientILC(beta=0.5, gamma=1.0), prob, 1)
    >>> np.allclose(res.u[1], 0.5 * prob.plant.rmatvec(np.ones(2))), res.experiments.tolist()
    (True, [1, 3])
    """

    n_probes = 1

    def __init__(self, beta: float, gamma: float = 1.0, name: str = "model-free gradient"):
        super().__init__()
        self.beta = _positive(beta, "beta")
        self.gamma = _positive(gamma, "gamma")
        self.name = name
        self._probe_e = None

    def probe_inputs(self, u, e):
        self._probe_e = np.array(e, dtype=float)
        return (np.asarray(u, dtype=float) + self.gamma * _reverse(self._probe_e))[None, :]

    def receive_probe_errors(self, E):
        E = np.asarray(E, dtype=float)
        self._adjoint = _reverse(self._probe_e - E[0]) / self.gamma  # = H^T e_j (LTI plant)

    def _update(self, u, e):
        if self._probe_e is None or not np.array_equal(self._probe_e, e):
            raise RuntimeError("ModelFreeGradientILC needs its probe experiment for this e "
                               "(run it through run_trials)")
        self._probe_e = None
        return u + self.beta * self._adjoint, {"beta": self.beta}


def estimate_plant_gain(plant, n_iter: int = 6, seed: int = 0, scale: float = 1e-3) -> tuple[float, int]:
    """Estimate ``||H||_2`` of a plant from experiments only (power iteration on H^T H).

    ``H v`` is measured as ``e(0) - e(s v)`` over s and ``H^T w`` with the time-reversal
    trick (see :class:`ModelFreeGradientILC`); each iteration costs two experiments, plus
    one for e(0).

    Parameters
    ----------
    plant : TrialPlant
    n_iter : int
        Power iterations.
    seed : int
        Seed of the random start vector.
    scale : float
        Norm of the probe perturbations (input units), small for a nonlinear plant.

    Returns
    -------
    gain : float
        Estimated largest singular value.
    n_experiments : int

    Examples
    --------
    >>> from supercav.ilc.lifted import LiftedPlant, ILCProblem
    >>> H = LiftedPlant.from_markov([0.0, 1.0, 0.5, 0.25], N=3)
    >>> prob = ILCProblem(H, np.ones(3), np.zeros(3), 1)
    >>> g, n = estimate_plant_gain(prob, n_iter=30)
    >>> bool(np.isclose(g, H.norm2())), n
    (True, 61)
    """
    if isinstance(n_iter, bool) or int(n_iter) != n_iter or n_iter < 1:
        raise ValueError(f"n_iter must be an integer >= 1, got {n_iter!r}")
    scale = _positive(scale, "scale")
    N = plant.N
    e0 = np.asarray(plant.error(np.zeros(N)), dtype=float)
    n_exp = 1
    v = np.random.default_rng(seed).standard_normal(N)
    v /= np.linalg.norm(v)
    gain = 0.0
    for _ in range(int(n_iter)):
        Hv = (e0 - np.asarray(plant.error(scale * v))) / scale
        nHv = float(np.linalg.norm(Hv))
        w = Hv / nHv if nHv > 0 else Hv
        HtW = _reverse(e0 - np.asarray(plant.error(scale * _reverse(w)))) / scale
        n_exp += 2
        gain = nHv  # ||H v|| with ||v|| = 1: tends to sigma_max as v -> top singular vector
        nrm = float(np.linalg.norm(HtW))
        if nrm == 0:
            break
        v = HtW / nrm
    return gain, n_exp


# ---------------------------------------------------------------------------
# Q-filter around another law
# ---------------------------------------------------------------------------
class QFilteredILC(_WrapperILC):
    """Zero-phase Q-filter around another update: ``u_{j+1} = Q(update(u_j, e_j))``.

    Q is a Butterworth low-pass applied forward and backward
    (``scipy.signal.sosfiltfilt``), so it has zero phase and squared magnitude; it stops
    the learning at frequencies above the cutoff, where measurement noise dominates.

    Parameters
    ----------
    inner : ILCAlgorithm
        The update law being filtered (its probes and model updates pass through).
    cutoff_hz : float
        Cutoff frequency in Hz, 0 < cutoff < the Nyquist frequency 1 / (2 dt).
    dt : float
        Sample time (s).
    order : int
        Butterworth order (the forward-backward filter has twice this order).

    Examples
    --------
    >>> from supercav.ilc.lifted import LiftedPlant
    >>> alg = QFilteredILC(ArimotoPType(1.0), cutoff_hz=5.0, dt=0.01)
    >>> alg.reset(LiftedPlant.from_dense(np.eye(64)))
    >>> u, _ = alg.update(np.zeros(64), np.ones(64))
    >>> bool(np.allclose(u, 1.0))
    True
    """

    def __init__(self, inner: ILCAlgorithm, cutoff_hz: float, dt: float, order: int = 2):
        super().__init__(inner)
        from scipy.signal import butter

        self.dt = _positive(dt, "dt")
        nyquist = 0.5 / self.dt
        cutoff = _positive(cutoff_hz, "cutoff_hz")
        if not cutoff < nyquist:
            raise ValueError(f"cutoff_hz must be below the Nyquist frequency 1/(2 dt) = "
                             f"{nyquist:g} Hz, got {cutoff_hz!r}")
        if isinstance(order, bool) or int(order) != order or order < 1:
            raise ValueError(f"order must be an integer >= 1, got {order!r}")
        self.cutoff_hz = cutoff
        self.order = int(order)
        self._sos = butter(self.order, cutoff, btype="low", fs=1.0 / self.dt, output="sos")
        self.name = f"{inner.name} + Q ({cutoff:g} Hz)"

    def _update(self, u, e):
        from scipy.signal import sosfiltfilt

        v, info = self.inner.update(u, e)
        info = {k: x for k, x in info.items() if k != "first_order"}  # the filtered step has another direction
        return sosfiltfilt(self._sos, v), info
