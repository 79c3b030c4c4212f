"""ILC algorithms behind one interface, and the trial runner (paper Section 3).

Every algorithm is used as::

    alg.reset(model)                 # model: the LiftedPlant the update USES
    u_next, info = alg.update(u, e)  # e = error of trial j (true plant), u = its input

so comparing methods is a loop over algorithm objects passed to :func:`run_trials`.
``model`` may differ from the true plant held by the :class:`~supercav.lifted.ILCProblem`
(model uncertainty, Section 3.3).

Sign convention of the adaptive method: eq. (52), ``H P + P^T H^T = Q_d``.  The
paper's eq. (1) writes ``-Q_d``; its choice "Q_d = -I" under eq. (52) therefore
means ``H P + P^T H^T = -I`` here, i.e. pass ``Qd=-1.0``.
"""

from __future__ import annotations

import abc
import warnings
from dataclasses import dataclass

import numpy as np
import pandas as pd
import scipy.linalg

from .gi import (
    exact_lyapunov_solution,
    gi_lyapunov_bound,
    gi_lyapunov_solve,
    DEFAULT_MU_FRACTION,
)
from . import fast as _fast
from .lifted import ILCProblem, LiftedPlant

__all__ = [
    "ILCAlgorithm",
    "ClassicalPOILC",
    "AdaptivePOILC",
    "ArimotoPType",
    "GradientILC",
    "NormOptimalILC",
    "ModelInverseILC",
    "TrialDivergenceError",
    "TrialResult",
    "run_trials",
    "TABLE_COLUMNS",
]

#: Fixed columns of :attr:`TrialResult.table` (extra scalar info keys follow).
TABLE_COLUMNS = (
    "trial",
    "error_norm",
    "alpha",
    "cost_actual",
    "cost_predicted",
    "lyapunov_residual",
    "u_norm",
    "method",
)


# ---------------------------------------------------------------------------
# validation helpers
# ---------------------------------------------------------------------------
def _positive(value, name: str) -> float:
    """Return ``value`` as a float > 0, else raise ValueError naming it."""
    if not np.isscalar(value) or isinstance(value, (bool, str)) or not np.isfinite(value) or value <= 0:
        raise ValueError(f"{name} must be a finite number > 0, got {value!r}")
    return float(value)


def _nonnegative(value, name: str) -> float:
    if not np.isscalar(value) or isinstance(value, (bool, str)) or not np.isfinite(value) or value < 0:
        raise ValueError(f"{name} must be a finite number >= 0, got {value!r}")
    return float(value)


def _finite_scalar(value, name: str) -> float:
    if not np.isscalar(value) or isinstance(value, (bool, str)) or not np.isfinite(value):
        raise ValueError(f"{name} must be a finite number, got {value!r}")
    return float(value)


# ---------------------------------------------------------------------------
# interface
# ---------------------------------------------------------------------------
class ILCAlgorithm(abc.ABC):
    """Common interface of the ILC update laws.

    Attributes
    ----------
    name : str
        Label used in result tables.
    w : float or None
        Gain penalty of the parameter-optimal cost (eq. 43); None for other methods.
    """

    name: str = "ilc"
    w: float | None = None

    def __init__(self) -> None:
        self.model: LiftedPlant | None = None

    def reset(self, model: LiftedPlant) -> None:
        """Prepare for a new run with the plant model the update uses.

        Parameters
        ----------
        model : LiftedPlant
            Model used inside the update law (may differ from the true plant).
        """
        if not isinstance(model, LiftedPlant):
            raise ValueError(f"model must be a LiftedPlant, got {type(model).__name__}")
        self.model = model
        self._reset(model)

    def update(self, u, e) -> tuple[np.ndarray, dict]:
        """Compute the next trial input.

        Parameters
        ----------
        u : array_like, shape (N,)
            Input of trial j.
        e : array_like, shape (N,)
            Error of trial j.

        Returns
        -------
        u_next : ndarray, shape (N,)
        info : dict
            Method-specific scalars (e.g. ``alpha``, ``cost_predicted``).
        """
        if self.model is None:
            raise RuntimeError(f"{type(self).__name__}.reset(model) must be called before update")
        N = self.model.N
        u = np.asarray(u, dtype=float)
        e = np.asarray(e, dtype=float)
        if u.shape != (N,) or e.shape != (N,):
            raise ValueError(f"u and e must have shape ({N},), got {u.shape} and {e.shape}")
        return self._update(u, e)

    def _reset(self, model: LiftedPlant) -> None:  # pragma: no cover - default no-op
        """Hook for subclasses: precompute what the update needs."""

    @abc.abstractmethod
    def _update(self, u: np.ndarray, e: np.ndarray) -> tuple[np.ndarray, dict]:
        """Hook for subclasses: the update law on validated arrays."""

    def __repr__(self) -> str:
        return f"{type(self).__name__}(name={self.name!r})"


def _poilc_gain(e: np.ndarray, Ge: np.ndarray, w: float) -> tuple[float, float]:
    """Parameter-optimal gain and predicted cost for the operator ``G`` applied to e.

    Parameters
    ----------
    e : ndarray
        Current error ``e_j``.
    Ge : ndarray
        ``G e_j`` with ``G = H`` (eq. 44) or ``G = H P`` (eq. 50).
    w : float
        Gain penalty.

    Returns
    -------
    alpha : float
        ``<e, G e> / (w + ||G e||^2)``.
    cost_predicted : float
        ``||e||^2 - <e, G e>^2 / (w + ||G e||^2)`` (eqs. 47 / 51).

    Examples
    --------
    >>> _poilc_gain(np.array([1.0]), np.array([1.0]), 1.0)
    (0.5, 0.5)
    """
    eGe = float(e @ Ge)
    denom = w + float(Ge @ Ge)
    alpha = eGe / denom  # eq. (44) / (50)
    cost = float(e @ e) - eGe * (eGe / denom)  # eq. (47) / (51); no ** (OverflowError)
    return alpha, cost


# ---------------------------------------------------------------------------
# parameter-optimal ILC
# ---------------------------------------------------------------------------
class ClassicalPOILC(ILCAlgorithm):
    """Classical parameter-optimal ILC, eqs. (40)-(47).

    ``alpha = <e, H e> / (w + ||H e||^2)`` and ``u <- u + alpha e``.

    Parameters
    ----------
    w : float
        Gain penalty ``w > 0`` of eq. (43).
    name : str, optional
    implementation : {"auto", "literal", "fast"}, optional
        How ``H e`` is computed (:func:`supercav.fast.classical_operator`): ``"auto"``
        (default) ``model.matvec`` (dense below ``STRUCTURED_THRESHOLD``, FFT above);
        ``"literal"`` the dense product; ``"fast"`` the FFT Toeplitz product for Toeplitz
        models (dense fallback for time-varying ones).

    Examples
    --------
    >>> from supercav.lifted import LiftedPlant
    >>> alg = ClassicalPOILC(w=1.0)
    >>> alg.reset(LiftedPlant.from_dense(np.eye(2)))
    >>> u, info = alg.update(np.zeros(2), np.ones(2))
    >>> u, info["alpha"]
    (array([0.66666667, 0.66666667]), 0.6666666666666666)
    """

    def __init__(self, w: float, name: str = "POILC", implementation: str = "auto"):
        super().__init__()
        self.w = _positive(w, "w")
        self.name = name
        self.implementation = _fast.check_implementation(implementation, _fast.CLASSICAL_IMPLEMENTATIONS)

    def _reset(self, model):
        self._He = _fast.classical_operator(model, self.implementation)

    def _update(self, u, e):
        He = self._He(e)
        alpha, cost = _poilc_gain(e, He, self.w)
        ee = float(e @ e)
        info = {
            "alpha": alpha,
            "cost_predicted": cost,
            # e^T (H + H^T) e / ||e||^2; limit points of POILC make this 0
            "sym_rayleigh": 2.0 * float(e @ He) / ee if ee > 0 else np.nan,
        }
        return u + alpha * e, info  # eq. (40)


class AdaptivePOILC(ILCAlgorithm):
    """Parameter-optimal ILC with adaptive compensation matrix, eqs. (48)-(52).

    Each trial ``u <- u + alpha P e`` with
    ``alpha = <e, H P e> / (w + ||H P e||^2)`` (eq. 50), where ``P`` approximates
    a solution of ``H P + P^T H^T = Q_d`` (eq. 52):

    * ``lyapunov="gi_step"`` (default): one GI step per trial,
      ``P_{j+1} = P_j + mu H^T (Q_d - H P_j - P_j^T H^T)`` (eq. 54 with
      ``A = H``, ``B = H^T``), starting from ``P0``.  The update after trial
      ``j`` uses ``P_{j+1}``, so with ``P0="zero"`` the first update uses
      ``P_1 = mu H^T Q_d`` (an adjoint/gradient-type step).
    * ``lyapunov="gi_solve"``: ``P`` from GI iterated to convergence from ``P0``
      once in :meth:`reset` (``gi_tol``, ``gi_max_iter``), then held fixed.
    * ``lyapunov="exact"``: ``P = 0.5 H^{-1} Q_d``, held fixed.

    Parameters
    ----------
    w : float
        Gain penalty ``w > 0``.
    Qd : float or array_like, shape (N, N), optional
        Desired sign-definite symmetric matrix; a scalar ``q`` means ``q I``.
        Default ``-1.0`` (the paper's ``Q_d = -I``).
    mu : float, optional
        GI step in ``(0, 1 / lambda_max(H H^T))`` (eq. 56); default
        ``0.9`` times that bound.  Unused for ``lyapunov="exact"``.
    P0 : {"zero", "identity"} or array_like, shape (N, N), optional
        Initial compensation matrix for the GI modes.
    lyapunov : {"gi_step", "gi_solve", "exact"}, optional
    Qd_scale : float, optional
        Multiplies ``Qd`` (non-zero).
    allow_unstable_mu : bool, optional
        Skip the check of ``mu`` against eq. (56).
    gi_tol, gi_max_iter : optional
        Stopping rule for ``lyapunov="gi_solve"``.
    symmetry_tol : float, optional
        Relative tolerance of the symmetry check of ``Qd``.
    name : str, optional
    implementation : {"literal", "auto", "fast", "svd", "toeplitz"}, optional
        ``"literal"`` (default): the dense GI step above, the reference.  The others use
        the exact fast paths of :mod:`supercav.fast` for ``lyapunov="gi_step"`` (same
        iterates up to rounding): ``"svd"`` (``P = V X U^T`` in the SVD basis of H, any
        model / Qd / P0), ``"toeplitz"`` (FFT products, Toeplitz model, ``Qd = q I``,
        ``P0 = 0``), ``"fast"`` (the better applicable one), ``"auto"`` (``"fast"`` for
        ``gi_step``, else literal).  On a fast path ``P`` is None (see
        ``fast_state.dense_P()``) and ``Qd`` stays the scalar ``q`` when given as a scalar;
        set ``track_residual = False`` to skip the residual on the Toeplitz path.

    Examples
    --------
    >>> from supercav.lifted import LiftedPlant
    >>> alg = AdaptivePOILC(w=1e-6, Qd=-1.0, lyapunov="exact")
    >>> alg.reset(LiftedPlant.from_dense(2 * np.eye(2)))
    >>> u, info = alg.update(np.zeros(2), np.ones(2))
    >>> np.allclose(u, 0.5), info["lyapunov_residual"] < 1e-12
    (True, True)
    """

    P0_OPTIONS = ("zero", "identity")
    LYAPUNOV_OPTIONS = ("gi_step", "gi_solve", "exact")

    def __init__(
        self,
        w: float,
        Qd=-1.0,
        mu: float | None = None,
        P0="zero",
        lyapunov: str = "gi_step",
        Qd_scale: float = 1.0,
        allow_unstable_mu: bool = False,
        gi_tol: float = 1e-10,
        gi_max_iter: int = 10_000,
        symmetry_tol: float = 1e-10,
        name: str | None = None,
        implementation: str = "literal",
    ):
        super().__init__()
        self.w = _positive(w, "w")
        self.implementation = _fast.check_implementation(implementation, _fast.ADAPTIVE_IMPLEMENTATIONS)
        self.track_residual = True
        self.fast_state = None
        if lyapunov not in self.LYAPUNOV_OPTIONS:
            raise ValueError(f"lyapunov must be one of {self.LYAPUNOV_OPTIONS}, got {lyapunov!r}")
        self.lyapunov = lyapunov
        if isinstance(P0, str):
            if P0 not in self.P0_OPTIONS:
                raise ValueError(f"P0 must be one of {self.P0_OPTIONS} or an (N, N) array, got {P0!r}")
        else:
            P0 = np.array(P0, dtype=float)
            if P0.ndim != 2 or not np.all(np.isfinite(P0)):
                raise ValueError(f"P0 must be a finite (N, N) array, got shape {P0.shape}")
        self.P0 = P0
        if np.ndim(Qd) == 0:
            Qd = _finite_scalar(Qd, "Qd")
            if Qd == 0:
                raise ValueError("Qd must be sign-definite, got the scalar 0 (Qd = 0 I)")
        else:
            Qd = np.array(Qd, dtype=float)
            if Qd.ndim != 2 or Qd.shape[0] != Qd.shape[1]:
                raise ValueError(f"Qd must be a scalar or a square (N, N) array, got shape {Qd.shape}")
            self._check_Qd(Qd, symmetry_tol)
        self.Qd_input = Qd
        self.Qd_scale = _finite_scalar(Qd_scale, "Qd_scale")
        if self.Qd_scale == 0:
            raise ValueError("Qd_scale must be non-zero, got 0")
        self.mu_input = None if mu is None else _positive(mu, "mu")
        self.allow_unstable_mu = bool(allow_unstable_mu)
        self.gi_tol = _positive(gi_tol, "gi_tol")
        if (isinstance(gi_max_iter, (bool, np.bool_))
                or not isinstance(gi_max_iter, (int, np.integer)) or gi_max_iter < 0):
            raise ValueError(f"gi_max_iter must be an integer >= 0, got {gi_max_iter!r}")
        self.gi_max_iter = int(gi_max_iter)
        self.symmetry_tol = _nonnegative(symmetry_tol, "symmetry_tol")
        self.name = name if name is not None else f"adaptive POILC ({lyapunov})"
        self.P: np.ndarray | None = None
        self.Qd: np.ndarray | None = None
        self.mu: float | None = None
        self.mu_bound: float | None = None
        self.gi_result = None
        if self.implementation not in ("auto", "literal") and lyapunov != "gi_step":
            raise ValueError(
                f"implementation={implementation!r} has no fast path for lyapunov={lyapunov!r}; "
                "use 'auto' or 'literal'"
            )

    @staticmethod
    def _check_Qd(Qd: np.ndarray, symmetry_tol: float) -> None:
        """Raise ValueError unless Qd is finite, symmetric and sign-definite."""
        if not np.all(np.isfinite(Qd)):
            raise ValueError("Qd must be finite")
        scale = max(np.abs(Qd).max(), np.finfo(float).tiny)
        asym = np.abs(Qd - Qd.T).max()
        if asym > symmetry_tol * scale:
            raise ValueError(
                f"Qd must be symmetric: max |Qd - Qd^T| = {asym:.3g} exceeds "
                f"symmetry_tol * max|Qd| = {symmetry_tol * scale:.3g}"
            )
        eig = np.linalg.eigvalsh(0.5 * (Qd + Qd.T))
        thresh = 1e-12 * np.abs(eig).max()
        if not (np.all(eig > thresh) or np.all(eig < -thresh)):
            raise ValueError(
                "Qd must be sign-definite (all eigenvalues of one strict sign), got eigenvalues "
                f"from {eig.min():.3g} to {eig.max():.3g}"
            )

    def _reset(self, model):
        path = _fast.adaptive_path(self.implementation, self.lyapunov, model, self.Qd_input, self.P0)
        if path is not None:  # exact fast path (supercav.fast)
            self.fast_state = _fast.prepare_adaptive(self, model, path, self.track_residual)
            return
        self.fast_state = None
        H = model.dense()
        N = model.N
        if np.ndim(self.Qd_input) == 0:
            Qd = self.Qd_input * np.eye(N)
        else:
            if self.Qd_input.shape != (N, N):
                raise ValueError(f"Qd must have shape ({N}, {N}) to match the model, got {self.Qd_input.shape}")
            Qd = 0.5 * (self.Qd_input + self.Qd_input.T)
        self.Qd = self.Qd_scale * Qd

        if self.lyapunov == "exact":
            self.mu = None
            self.mu_bound = None
            self.P = exact_lyapunov_solution(H, self.Qd)
        else:
            self.mu_bound = gi_lyapunov_bound(H)  # eq. (56)
            mu = DEFAULT_MU_FRACTION * self.mu_bound if self.mu_input is None else self.mu_input
            if not self.allow_unstable_mu and not mu < self.mu_bound:
                raise ValueError(
                    f"mu must be in (0, 1/lambda_max(H H^T)) = (0, {self.mu_bound:.6g}) (eq. 56), "
                    f"got mu = {mu:.6g}; pass allow_unstable_mu=True to run anyway"
                )
            self.mu = mu
            if isinstance(self.P0, str):
                P0 = np.zeros((N, N)) if self.P0 == "zero" else np.eye(N)
            else:
                if self.P0.shape != (N, N):
                    raise ValueError(f"P0 must have shape ({N}, {N}) to match the model, got {self.P0.shape}")
                P0 = self.P0.copy()
            if self.lyapunov == "gi_solve":
                self.gi_result = gi_lyapunov_solve(
                    H, self.Qd, mu=mu, P0=P0, tol=self.gi_tol, max_iter=self.gi_max_iter,
                    allow_unstable_mu=self.allow_unstable_mu,
                )
                if not self.gi_result.converged:
                    warnings.warn(
                        f"GI did not reach tol={self.gi_tol:g} in {self.gi_result.n_iter} iterations "
                        f"(residual {self.gi_result.residual:.3g})",
                        RuntimeWarning,
                        stacklevel=3,
                    )
                self.P = self.gi_result.X
            else:
                self.P = P0
        self._H = H
        self._HP = H @ self.P
        self._R = self.Qd - self._HP - self._HP.T  # residual of eq. (52)
        self._residual = float(np.linalg.norm(self._R, "fro"))

    def _gi_advance(self) -> None:
        """One GI step on P (eq. 54, X1 = X2), reusing the cached residual."""
        self.P = self.P + self.mu * (self._H.T @ self._R)
        self._HP = self._H @ self.P
        self._R = self.Qd - self._HP - self._HP.T
        self._residual = float(np.linalg.norm(self._R, "fro"))

    def _update(self, u, e):
        if self.fast_state is not None:  # same step in other coordinates (supercav.fast)
            self.fast_state.advance()
            Pe, HPe = self.fast_state.apply(e)
            residual = self.fast_state.residual
        else:
            if self.lyapunov == "gi_step":
                self._gi_advance()  # P_{j+1} from P_j
            Pe = self.P @ e
            HPe = self._HP @ e
            residual = self._residual
        alpha, cost = _poilc_gain(e, HPe, self.w)  # eqs. (50), (51)
        ee = float(e @ e)
        info = {
            "alpha": alpha,
            "cost_predicted": cost,
            "lyapunov_residual": residual,
            "sym_rayleigh": 2.0 * float(e @ HPe) / ee if ee > 0 else np.nan,
        }
        return u + alpha * Pe, info  # eq. (48)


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
    >>> from supercav.lifted import LiftedPlant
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

    Monotone in ``||e||`` on the exact model for ``0 < beta < 2 / ||H||_2^2``.

    Parameters
    ----------
    beta : float, optional
        Step; default ``1 / ||H||_2^2`` computed in :meth:`reset`.
    name : str, optional

    Examples
    --------
    >>> from supercav.lifted import LiftedPlant
    >>> alg = GradientILC()
    >>> alg.reset(LiftedPlant.from_dense(2 * np.eye(2)))
    >>> alg.update(np.zeros(2), np.ones(2))[0]
    array([0.5, 0.5])
    """

    def __init__(self, beta: float | None = None, name: str = "gradient"):
        super().__init__()
        self.beta_input = None if beta is None else _positive(beta, "beta")
        self.beta: float | None = None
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
        return u + self.beta * self.model.rmatvec(e), {"beta": self.beta}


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
    >>> from supercav.lifted import LiftedPlant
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
    >>> from supercav.lifted import LiftedPlant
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
# trial runner
# ---------------------------------------------------------------------------
class TrialDivergenceError(ValueError):
    """The trial error became non-finite or exceeded the divergence threshold."""


@dataclass
class TrialResult:
    """Output of :func:`run_trials`.

    Attributes
    ----------
    table : pandas.DataFrame
        One row per trial ``j = 0 .. n`` with the columns of ``TABLE_COLUMNS``
        (plus extra scalar info keys of the algorithm).  Row ``j`` holds
        ``e_j``, ``u_j`` and the gain ``alpha_j`` used to form ``u_j``;
        ``cost_actual = ||e_j||^2 + w alpha_j^2`` and ``cost_predicted`` is the
        algorithm's prediction of it made at trial ``j - 1`` (NaN at trial 0).
    u : ndarray, shape (n + 1, N)
    e : ndarray, shape (n + 1, N)
    method : str
    diverged_at : int or None
        Trial at which divergence was detected (``stop_on_divergence=False``);
        that trial's row is included and the run stops there.
    """

    table: pd.DataFrame
    u: np.ndarray
    e: np.ndarray
    method: str
    diverged_at: int | None = None

    @property
    def error_norms(self) -> np.ndarray:
        """``||e_j||`` for each recorded trial."""
        return self.table["error_norm"].to_numpy()


def run_trials(
    algorithm: ILCAlgorithm,
    problem: ILCProblem,
    n_trials: int,
    model: LiftedPlant | None = None,
    u0=None,
    stop_on_divergence: bool = True,
    divergence_factor: float = 1e6,
) -> TrialResult:
    """Run ``n_trials`` ILC trials of ``algorithm`` on ``problem``.

    Trial ``j`` applies ``u_j`` to the true plant (``problem.error``) and the
    algorithm forms ``u_{j+1}`` from ``(u_j, e_j)`` using ``model``.

    Parameters
    ----------
    algorithm : ILCAlgorithm
    problem : ILCProblem
        Holds the TRUE plant.
    n_trials : int
        Number of updates (the result has ``n_trials + 1`` rows).
    model : LiftedPlant, optional
        Plant the algorithm uses; default ``problem.plant`` (perfect model).
    u0 : array_like, shape (N,), optional
        Input of trial 0 (default zero).
    stop_on_divergence : bool, optional
        Raise :class:`TrialDivergenceError` on divergence (default); if False,
        stop, keep the rows so far (including the divergent trial) and set
        ``diverged_at``.
    divergence_factor : float, optional
        Divergence when ``||e_j|| > divergence_factor * ||e_0||`` or ``e_j`` is
        non-finite.

    Returns
    -------
    TrialResult

    Examples
    --------
    >>> from supercav.lifted import LiftedPlant, ILCProblem
    >>> prob = ILCProblem(LiftedPlant.from_dense(np.eye(3)), np.ones(3), np.zeros(3), l=0)
    >>> res = run_trials(ModelInverseILC(), prob, 2)
    >>> res.error_norms
    array([1.73205081, 0.        , 0.        ])
    """
    if not isinstance(algorithm, ILCAlgorithm):
        raise ValueError(f"algorithm must be an ILCAlgorithm, got {type(algorithm).__name__}")
    if not isinstance(problem, ILCProblem):
        raise ValueError(f"problem must be an ILCProblem, got {type(problem).__name__}")
    if isinstance(n_trials, bool) or int(n_trials) != n_trials or n_trials < 0:
        raise ValueError(f"n_trials must be an integer >= 0, got {n_trials!r}")
    n_trials = int(n_trials)
    divergence_factor = _positive(divergence_factor, "divergence_factor")
    model = problem.plant if model is None else model
    if not isinstance(model, LiftedPlant):
        raise ValueError(f"model must be a LiftedPlant, got {type(model).__name__}")
    N = problem.N
    if model.N != N:
        raise ValueError(f"model has N = {model.N} but the true plant has N = {N}; they must match")
    if model.l is not None and model.l != problem.l:
        raise ValueError(
            f"model has relative degree l = {model.l} but the problem has l = {problem.l}: "
            "its errors would be aligned with other output samples"
        )
    u = np.zeros(N) if u0 is None else np.array(u0, dtype=float)
    if u.shape != (N,):
        raise ValueError(f"u0 must have shape ({N},), got {u.shape}")

    algorithm.reset(model)
    w = algorithm.w
    e = problem.error(u)
    e0_norm = float(np.linalg.norm(e))
    if not np.isfinite(e0_norm):
        raise ValueError("the initial error e_0 is not finite")
    threshold = divergence_factor * e0_norm if e0_norm > 0 else np.inf

    nan = float("nan")
    us, es = [u], [e]
    rows = [_row(0, e, u, nan, nan, {}, algorithm.name)]
    diverged_at = None
    with np.errstate(over="ignore", invalid="ignore"):
        for j in range(1, n_trials + 1):
            u, info = algorithm.update(u, e)
            e = problem.error(u)
            alpha = float(info.get("alpha", nan))
            cost_actual = float(e @ e) + w * alpha * alpha if w is not None else nan
            rows.append(_row(j, e, u, alpha, cost_actual, info, algorithm.name))
            us.append(u)
            es.append(e)
            norm = rows[-1]["error_norm"]
            residual = rows[-1]["lyapunov_residual"]
            if j == 1:
                residual_1 = residual
            what = None
            if not np.isfinite(norm) or norm > threshold:
                what = "error norm ||e_%d|| is %s" % (j, "non-finite" if not np.isfinite(norm) else (
                    f"{norm:.3g} > divergence_factor * ||e_0|| = {threshold:.3g}"))
            elif not np.all(np.isfinite(u)):
                what = f"input u_{j} is non-finite"
            elif "alpha" in info and not np.isfinite(alpha):
                what = f"gain alpha_{j} is non-finite"
            elif "lyapunov_residual" in info and np.isfinite(residual_1) and (
                    not np.isfinite(residual) or residual > divergence_factor * max(residual_1, 1e-300)):
                what = (f"Lyapunov residual ||H P + P^T H^T - Q_d||_F is {residual:.3g} "
                        f"(> divergence_factor * its trial-1 value {residual_1:.3g}, or non-finite)")
            if what is not None:
                if stop_on_divergence:
                    raise TrialDivergenceError(f"{algorithm.name}: trial {j} diverged, {what}")
                diverged_at = j
                break

    table = pd.DataFrame(rows)
    ordered = list(TABLE_COLUMNS) + [c for c in table.columns if c not in TABLE_COLUMNS]
    return TrialResult(
        table=table[ordered],
        u=np.vstack(us),
        e=np.vstack(es),
        method=algorithm.name,
        diverged_at=diverged_at,
    )


def _row(j: int, e: np.ndarray, u: np.ndarray, alpha: float, cost_actual: float,
         info: dict, method: str) -> dict:
    """One tidy table row; scalar numeric info entries become extra columns."""
    nan = float("nan")
    row = {
        "trial": j,
        "error_norm": float(np.linalg.norm(e)),
        "alpha": alpha,
        "cost_actual": cost_actual,
        "cost_predicted": float(info.get("cost_predicted", nan)),
        "lyapunov_residual": float(info.get("lyapunov_residual", nan)),
        "u_norm": float(np.linalg.norm(u)),
        "method": method,
    }
    for key, value in info.items():
        if key not in row and np.isscalar(value) and isinstance(value, (int, float, np.number)):
            row[key] = float(value)
    return row
