"""ILC algorithms behind one interface, and the trial runner (paper Section 3).

Every algorithm is used as::

    alg.reset(model)                 # model: the LiftedPlant the update USES
    u_next, info = alg.update(u, e)  # e = error of trial j (true plant), u = its input

so comparing methods is a loop over algorithm objects passed to :func:`run_trials`.
``model`` may differ from the true plant held by the :class:`~supercav.ilc.lifted.ILCProblem`
(model uncertainty, Section 3.3).

Sign convention of the adaptive method: eq. (52), ``H P + P^T H^T = Q_d``.  The
paper's eq. (1) writes ``-Q_d``; its choice "Q_d = -I" under eq. (52) therefore
means ``H P + P^T H^T = -I`` here, i.e. pass ``Qd=-1.0``.
"""

from __future__ import annotations

import abc
import warnings
from dataclasses import dataclass
from typing import Protocol, runtime_checkable

import numpy as np
import pandas as pd
import scipy.linalg

from supercav.ilc.gi import (
    exact_lyapunov_solution,
    gi_lyapunov_bound,
    gi_lyapunov_solve,
    DEFAULT_MU_FRACTION,
)
from supercav.ilc import fast as _fast
from supercav.ilc.lifted import LiftedPlant
from supercav.ilc.stall import first_order_decrease

__all__ = [
    "ILCAlgorithm",
    "ClassicalPOILC",
    "AdaptivePOILC",
    "ArimotoPType",
    "GradientILC",
    "NormOptimalILC",
    "ModelInverseILC",
    "ModelFreeGradientILC",
    "ClippedILC",
    "RateConstrainedNormOptimalILC",
    "ConstrainedNormOptimalILC",
    "QFilteredILC",
    "estimate_plant_gain",
    "TrialDivergenceError",
    "TrialResult",
    "TrialPlant",
    "run_trials",
    "run_trials_batch",
    "TABLE_COLUMNS",
    "MAX_TRIALS",
    "PENALTIES",
    "penalty_weight",
]

#: Largest ``n_trials`` of :func:`run_trials` and :func:`run_trials_batch`, the notebooks' and scenario
#: files' bound (``supercav.vehicle.params.MAX_TRIALS``): a trial costs ~10 ms at N = 300.
MAX_TRIALS = 5_000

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


#: Values of the ``penalty`` option of :class:`ClassicalPOILC` and :class:`AdaptivePOILC`:
#: ``"constant"`` the paper's fixed w of eq. (43), ``"error_scaled"`` w_j = w_0 ||e_j||^2.
PENALTIES = ("constant", "error_scaled")


def _check_penalty(value) -> str:
    """Return ``value`` if it is one of :data:`PENALTIES`, else raise ValueError naming ``penalty``."""
    if not isinstance(value, str) or value not in PENALTIES:
        raise ValueError(f"penalty must be one of {PENALTIES}, got {value!r}")
    return value


def penalty_weight(w: float, penalty: str, e: np.ndarray) -> float:
    """The gain penalty w_j applied on the trial with error ``e`` (eq. 43).

    Parameters
    ----------
    w : float
        ``"constant"``: the penalty itself (units of ||e||^2); ``"error_scaled"``: the
        dimensionless w_0.
    penalty : {"constant", "error_scaled"}
    e : ndarray
        Error e_j of the trial.

    Returns
    -------
    float
        ``w`` (constant, the paper's) or ``w ||e_j||^2`` (error-scaled: the gain
        ``<e, G e> / (w_0 ||e||^2 + ||G e||^2)`` is then invariant under e -> c e).

    Examples
    --------
    >>> penalty_weight(0.5, "constant", np.array([3.0, 4.0])), penalty_weight(0.5, "error_scaled", np.array([3.0, 4.0]))
    (0.5, 12.5)
    """
    if _check_penalty(penalty) == "constant":
        return w
    return w * float(e @ e)


def _penalty_rho(Ge: np.ndarray, w_j: float) -> float:
    """``rho = ||G e||^2 / (w_j + ||G e||^2)``: the step against the w -> 0 limit (1: the penalty does not act)."""
    g2 = float(Ge @ Ge)
    return g2 / (w_j + g2) if w_j + g2 > 0 else 0.0


def _finite_scalar(value, name: str) -> float:
    if not np.isscalar(value) or isinstance(value, (bool, str)) or not np.isfinite(value):
        raise ValueError(f"{name} must be a finite number, got {value!r}")
    return float(value)


# ---------------------------------------------------------------------------
# the true plant
# ---------------------------------------------------------------------------
@runtime_checkable
class TrialPlant(Protocol):
    """What :func:`run_trials` needs of the TRUE plant: the error of an input trial.

    Implementations: :class:`~supercav.ilc.lifted.ILCProblem` (the lifted linear model,
    ``e = r - d - H u``) and :class:`supercav.vehicle.nonlinear.NonlinearLoopPlant` (the nonlinear
    sampled-data loop). Optionally a plant also has

    * ``error_batch(U, members) -> E``: the errors of the rows of ``U`` (shape ``(B, N)``)
      in one call, row ``i`` belonging to run ``members[i]`` of a batch of independent runs
      (its own noise and initial-condition draws), used by :func:`run_trials_batch`;
    * ``last_info``: after each call, one dict per row; its scalar entries become table
      columns, a non-empty ``"divergence"`` string says the trial left the plant's domain;
    * ``nominal_model``: the :class:`~supercav.ilc.lifted.LiftedPlant` an update uses by default.

    Attributes
    ----------
    N : int
        Learnable samples per trial.
    l : int
        Relative degree (first learnable output sample).
    """

    N: int
    l: int

    def error(self, u) -> np.ndarray:
        """Error ``e = r - y`` (shape (N,)) of one trial with input ``u`` (shape (N,))."""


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
        Gain penalty of the parameter-optimal cost (eq. 43); None for other methods. With
        ``penalty == "error_scaled"`` the dimensionless w_0 of w_j = w_0 ||e_j||^2 (the
        penalty applied on each trial is its info key ``penalty_w``).
    penalty : str or None
        ``"constant"`` or ``"error_scaled"`` (:data:`PENALTIES`) for the POILC laws, None
        for other methods.
    """

    name: str = "ilc"
    w: float | None = None
    penalty: str | None = None
    #: Extra plant experiments per update (model-free methods); counted by the runner.
    n_probes: int = 0
    #: Trials the runner will ask for, set by :func:`run_trials` before :meth:`reset` (None: unknown).
    planned_trials: int | None = None

    def __init__(self) -> None:
        self.model: LiftedPlant | None = None

    def attach_plant(self, plant) -> None:
        """Called by the runner with the true plant before :meth:`reset` (default: unused)."""

    def probe_inputs(self, u, e) -> np.ndarray:
        """Inputs of the extra experiments the next update needs, shape (n_probes, N)."""
        return np.zeros((0, np.size(u)))

    def receive_probe_errors(self, E) -> None:
        """Errors of the experiments asked for by :meth:`probe_inputs` (same order)."""

    def update_model(self, model: LiftedPlant) -> None:
        """Replace the model the update uses, e.g. after a re-linearisation.

        Default: :meth:`reset` with the new model. Methods with state that should survive
        a model change (the adaptive compensation matrix P) override this.
        """
        self.reset(model)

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
        Gain penalty applied on this trial (:func:`penalty_weight`).

    Returns
    -------
    alpha : float
        ``<e, G e> / (w + ||G e||^2)``; 0 when the denominator is 0 (only with the
        error-scaled penalty at e = 0, where there is nothing to learn).
    cost_predicted : float
        ``||e||^2 - <e, G e>^2 / (w + ||G e||^2)`` (eqs. 47 / 51).

    Examples
    --------
    >>> _poilc_gain(np.array([1.0]), np.array([1.0]), 1.0)
    (0.5, 0.5)
    """
    eGe = float(e @ Ge)
    denom = w + float(Ge @ Ge)
    if denom == 0.0:  # w_j = 0 and G e = 0: e = 0 under the error-scaled penalty
        return 0.0, float(e @ e)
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
        How ``H e`` is computed (:func:`supercav.ilc.fast.classical_operator`): ``"auto"``
        (default) ``model.matvec`` (dense below ``STRUCTURED_THRESHOLD``, FFT above);
        ``"literal"`` the dense product; ``"fast"`` the FFT Toeplitz product for Toeplitz
        models (dense fallback for time-varying ones).
    penalty : {"constant", "error_scaled"}, optional
        ``"constant"`` (default, the paper's eq. (43)): the penalty is ``w``.
        ``"error_scaled"``: ``w_j = w ||e_j||^2`` with ``w`` the dimensionless w_0, so that
        alpha is invariant under e -> c e (:func:`penalty_weight`).

    Examples
    --------
    >>> from supercav.ilc.lifted import LiftedPlant
    >>> alg = ClassicalPOILC(w=1.0)
    >>> alg.reset(LiftedPlant.from_dense(np.eye(2)))
    >>> u, info = alg.update(np.zeros(2), np.ones(2))
    >>> u, info["alpha"]
    (array([0.66666667, 0.66666667]), 0.6666666666666666)
    """

    def __init__(self, w: float, name: str = "POILC", implementation: str = "auto", penalty: str = "constant"):
        super().__init__()
        self.w = _positive(w, "w")
        self.penalty = _check_penalty(penalty)
        self.name = name
        self.implementation = _fast.check_implementation(implementation, _fast.CLASSICAL_IMPLEMENTATIONS)

    def _reset(self, model):
        self._He = _fast.classical_operator(model, self.implementation)

    def _update(self, u, e):
        He = self._He(e)
        w_j = penalty_weight(self.w, self.penalty, e)  # eq. (43)'s w on this trial
        alpha, cost = _poilc_gain(e, He, w_j)
        ee = float(e @ e)
        info = {
            "alpha": alpha,
            "cost_predicted": cost,
            "penalty_w": w_j,
            "penalty_rho": _penalty_rho(He, w_j),
            # e^T (H + H^T) e / ||e||^2; limit points of POILC make this 0
            "sym_rayleigh": 2.0 * float(e @ He) / ee if ee > 0 else np.nan,
            "first_order": first_order_decrease(e, He),  # c_j of g = H e (supercav.ilc.stall)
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
        Default ``-1.0`` (the paper's ``Q_d = -I``).  ``qd`` is the same keyword in the
        spelling of the plant and scenario files (``[ilc].qd``); give one of them.
    mu : float, optional
        GI step in ``(0, 1 / lambda_max(H H^T))`` (eq. 56); default
        ``0.9`` times that bound.  Unused for ``lyapunov="exact"``.
    mu_fraction : float, optional
        The GI step as a fraction of the bound (56), as in the plant and scenario files
        (``[ilc].mu_fraction``): ``mu = mu_fraction / lambda_max(H H^T)``
        (:func:`~supercav.ilc.gi.gi_lyapunov_bound`) for the model of :meth:`reset`, finite
        and > 0 (``>= 1`` only with ``allow_unstable_mu``).  Give ``mu`` or ``mu_fraction``,
        not both; without either, ``mu_fraction = 0.9``.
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
    implementation : {"auto", "literal", "fast", "spectral", "svd", "toeplitz"}, optional
        ``"auto"`` (default, as the notebooks use): ``"fast"`` for ``gi_step``, else
        literal.  ``"literal"``: the dense GI step above, the reference (needed by
        :meth:`update_model`).  The others use the exact fast paths of
        :mod:`supercav.ilc.fast` for ``lyapunov="gi_step"`` (same iterates up to rounding,
        tests/test_fast.py): ``"spectral"`` (eigenbasis of H H^T, ``Qd = q I``,
        ``P0 = 0``), ``"svd"`` (``P = V X U^T`` in the SVD basis of H, any model / Qd /
        P0), ``"toeplitz"`` (FFT products, Toeplitz model, ``Qd = q I``, ``P0 = 0``),
        ``"fast"`` (the cheapest applicable one by a cost model of N and
        ``planned_trials``).  On a
        fast path ``P`` is None (see
        ``fast_state.dense_P()``) and ``Qd`` stays the scalar ``q`` when given as a scalar;
        set ``track_residual = False`` to skip the residual on the Toeplitz path.
    penalty : {"constant", "error_scaled"}, optional
        ``"constant"`` (default, the paper's eq. (43)): the penalty is ``w``.
        ``"error_scaled"``: ``w_j = w ||e_j||^2`` with ``w`` the dimensionless w_0, so that
        alpha is invariant under e -> c e (:func:`penalty_weight`); every implementation.

    Examples
    --------
    >>> from supercav.ilc.lifted import LiftedPlant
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
        Qd=None,
        mu: float | None = None,
        P0="zero",
        lyapunov: str = "gi_step",
        Qd_scale: float = 1.0,
        allow_unstable_mu: bool = False,
        gi_tol: float = 1e-10,
        gi_max_iter: int = 10_000,
        symmetry_tol: float = 1e-10,
        name: str | None = None,
        implementation: str = "auto",
        penalty: str = "constant",
        *,
        qd=None,
        mu_fraction: float | None = None,
    ):
        super().__init__()
        self.w = _positive(w, "w")
        self.penalty = _check_penalty(penalty)
        if Qd is not None and qd is not None:
            raise ValueError("give Qd or its alias qd (the files' spelling), not both")
        Qd = -1.0 if Qd is None and qd is None else (qd if Qd is None else Qd)  # default: the paper's Q_d = -I
        if mu is not None and mu_fraction is not None:
            raise ValueError(f"give mu or mu_fraction (mu = mu_fraction x the bound (56)), not both; "
                             f"got mu = {mu!r} and mu_fraction = {mu_fraction!r}")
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
        #: mu / bound (56) when mu is not given (None when it is)
        self.mu_fraction = (None if mu is not None else DEFAULT_MU_FRACTION if mu_fraction is None
                            else _positive(mu_fraction, "mu_fraction"))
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
        path = _fast.adaptive_path(self.implementation, self.lyapunov, model, self.Qd_input, self.P0,
                                   self.planned_trials, self.track_residual)
        if path is not None:  # exact fast path (supercav.ilc.fast)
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
            mu = self.mu_fraction * self.mu_bound if self.mu_input is None else self.mu_input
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

    def update_model(self, model: LiftedPlant) -> None:
        """Use a new model H (a re-linearisation) but keep the compensation matrix P.

        GI carries on from the current P towards the solution of eq. (52) for the new H;
        mu keeps its fraction of the step bound of eq. (56) (recomputed for the new H).
        Only the literal dense path supports this (the fast paths are built for one H).
        """
        if self.model is None or self.fast_state is not None or self.lyapunov != "gi_step":
            if self.fast_state is not None:
                raise ValueError("update_model needs implementation='literal' (the fast paths "
                                 "are exact for one fixed H)")
            self.reset(model)
            return
        if not isinstance(model, LiftedPlant) or model.N != self.model.N:
            raise ValueError(f"model must be a LiftedPlant with N = {self.model.N}")
        fraction = self.mu / self.mu_bound
        self.model = model
        H = model.dense()
        self.mu_bound = gi_lyapunov_bound(H)
        self.mu = fraction * self.mu_bound
        self._H = H
        self._HP = H @ self.P
        self._R = self.Qd - self._HP - self._HP.T
        self._residual = float(np.linalg.norm(self._R, "fro"))

    def _gi_advance(self) -> None:
        """One GI step on P (eq. 54, X1 = X2), reusing the cached residual."""
        self.P = self.P + self.mu * (self._H.T @ self._R)
        self._HP = self._H @ self.P
        self._R = self.Qd - self._HP - self._HP.T
        self._residual = float(np.linalg.norm(self._R, "fro"))

    def _update(self, u, e):
        if self.fast_state is not None:  # same step in other coordinates (supercav.ilc.fast)
            self.fast_state.advance()
            Pe, HPe = self.fast_state.apply(e)
            residual = self.fast_state.residual
        else:
            if self.lyapunov == "gi_step":
                self._gi_advance()  # P_{j+1} from P_j
            Pe = self.P @ e
            HPe = self._HP @ e
            residual = self._residual
        w_j = penalty_weight(self.w, self.penalty, e)  # eq. (43)'s w on this trial
        alpha, cost = _poilc_gain(e, HPe, w_j)  # eqs. (50), (51)
        ee = float(e @ e)
        info = {
            "alpha": alpha,
            "cost_predicted": cost,
            "penalty_w": w_j,
            "penalty_rho": _penalty_rho(HPe, w_j),
            "lyapunov_residual": residual,
            "sym_rayleigh": 2.0 * float(e @ HPe) / ee if ee > 0 else np.nan,
            "first_order": first_order_decrease(e, HPe),  # c_j of g = H P_{j+1} e (supercav.ilc.stall)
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
# methods for the true (nonlinear, noisy, limited) plant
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


class _WrapperILC(ILCAlgorithm):
    """An update law that transforms another one's result: probes, the plant and model
    updates pass through to ``inner``; subclasses define ``_update``."""

    def __init__(self, inner: ILCAlgorithm):
        super().__init__()
        if not isinstance(inner, ILCAlgorithm):
            raise ValueError(f"inner must be an ILCAlgorithm, got {type(inner).__name__}")
        self.inner = inner
        self.w = inner.w
        self.penalty = inner.penalty
        self.n_probes = inner.n_probes

    def attach_plant(self, plant):
        self.inner.attach_plant(plant)

    def probe_inputs(self, u, e):
        return self.inner.probe_inputs(u, e)

    def receive_probe_errors(self, E):
        self.inner.receive_probe_errors(E)

    def _reset(self, model):
        self.inner.reset(model)

    def update_model(self, model):
        self.model = model
        self.inner.update_model(model)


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
        algorithm's prediction of it made at trial ``j - 1`` (NaN at trial 0). The POILC
        updates add ``first_order``: at row ``j`` the normalised first-order decrease
        c_{j-1} of the direction g that formed ``u_j`` (:mod:`supercav.ilc.stall`).
    u : ndarray, shape (n + 1, N)
    e : ndarray, shape (n + 1, N)
    method : str
    diverged_at : int or None
        Trial at which divergence was detected (``stop_on_divergence=False``);
        that trial's row is included and the run stops there.
    experiments : ndarray of int, shape (n + 1,)
        Plant experiments used up to and including trial ``j``: one per trial plus the
        probe experiments of model-free methods (:attr:`ILCAlgorithm.n_probes`).
    plant_info : dict or None
        The plant's ``last_info`` entry of the last recorded trial (e.g. its trajectory).
    """

    table: pd.DataFrame
    u: np.ndarray
    e: np.ndarray
    method: str
    diverged_at: int | None = None
    experiments: np.ndarray | None = None
    plant_info: dict | None = None

    @property
    def error_norms(self) -> np.ndarray:
        """``||e_j||`` for each recorded trial."""
        return self.table["error_norm"].to_numpy()


def _check_plant(plant) -> None:
    """Raise ValueError unless ``plant`` implements :class:`TrialPlant`."""
    if not isinstance(plant, TrialPlant):
        raise ValueError(
            "problem must be a TrialPlant (attributes N and l, a method error(u)), e.g. an "
            f"ILCProblem or a supercav.vehicle.nonlinear.NonlinearLoopPlant; got {type(plant).__name__}")


def _plant_errors(plant, U: np.ndarray, members: list[int]) -> tuple[np.ndarray, list[dict]]:
    """Errors of the rows of U on the plant (batched when it can), and its per-row info."""
    if hasattr(plant, "error_batch"):
        E = np.asarray(plant.error_batch(U, members), dtype=float)
    else:
        E = np.vstack([np.asarray(plant.error(u), dtype=float) for u in U])
    info = getattr(plant, "last_info", None)
    if info is None or len(info) != len(U):
        info = [{} for _ in range(len(U))]
    return E, info


def _trial_count(n_trials) -> int:
    """``n_trials`` as an int in [1, MAX_TRIALS] (an integral float is accepted), else ValueError."""
    whole = (isinstance(n_trials, (int, np.integer)) and not isinstance(n_trials, (bool, np.bool_))) or (
        isinstance(n_trials, (float, np.floating)) and np.isfinite(n_trials) and float(n_trials).is_integer())
    if not whole or not 1 <= n_trials <= MAX_TRIALS:
        raise ValueError(f"n_trials must be an integer in [1, {MAX_TRIALS}], got {n_trials!r}")
    return int(n_trials)


def run_trials(
    algorithm: ILCAlgorithm,
    problem,
    n_trials: int,
    model: LiftedPlant | None = None,
    u0=None,
    stop_on_divergence: bool = True,
    divergence_factor: float = 1e6,
    model_update=None,
) -> TrialResult:
    """Run ``n_trials`` ILC trials of ``algorithm`` on ``problem``.

    Trial ``j`` applies ``u_j`` to the true plant (``problem.error``) and the
    algorithm forms ``u_{j+1}`` from ``(u_j, e_j)`` using ``model``.

    Parameters
    ----------
    algorithm : ILCAlgorithm
    problem : TrialPlant
        The TRUE plant: an :class:`~supercav.ilc.lifted.ILCProblem` (lifted linear model) or
        any object with ``N``, ``l`` and ``error(u)`` (e.g. the nonlinear sampled-data
        loop of :mod:`supercav.vehicle.nonlinear`).
    n_trials : int
        Number of updates (the result has ``n_trials + 1`` rows), in ``[1, MAX_TRIALS]``
        (5000, the notebooks' bound); anything else raises ValueError.
    model : LiftedPlant, optional
        Plant the algorithm uses; default ``problem.plant`` (perfect model) for an
        ILCProblem, else ``problem.nominal_model``.
    u0 : array_like, shape (N,), optional
        Input of trial 0 (default zero).
    stop_on_divergence : bool, optional
        Raise :class:`TrialDivergenceError` on divergence (default); if False,
        stop, keep the rows so far (including the divergent trial) and set
        ``diverged_at``.
    divergence_factor : float, optional
        Divergence when ``||e_j|| > divergence_factor * ||e_0||`` or ``e_j`` is
        non-finite, or when the plant reports that the trial left its domain.
    model_update : callable, optional
        ``model_update(j, plant_info) -> LiftedPlant or None``, called after trial ``j``
        with the plant's info of that trial (for the nonlinear plant: its trajectory);
        a returned model replaces the one the update uses
        (:meth:`ILCAlgorithm.update_model`), e.g. an LTV re-linearisation.

    Returns
    -------
    TrialResult

    Examples
    --------
    >>> from supercav.ilc.lifted import LiftedPlant, ILCProblem
    >>> prob = ILCProblem(LiftedPlant.from_dense(np.eye(3)), np.ones(3), np.zeros(3), l=0)
    >>> res = run_trials(ModelInverseILC(), prob, 2)
    >>> res.error_norms
    array([1.73205081, 0.        , 0.        ])
    """
    if not isinstance(algorithm, ILCAlgorithm):
        raise ValueError(f"algorithm must be an ILCAlgorithm, got {type(algorithm).__name__}")
    return run_trials_batch([algorithm], problem, n_trials, models=None if model is None else [model],
                            u0=None if u0 is None else [u0], stop_on_divergence=stop_on_divergence,
                            divergence_factor=divergence_factor, model_update=model_update)[0]


def run_trials_batch(
    algorithms,
    problem,
    n_trials: int,
    models=None,
    u0=None,
    stop_on_divergence: bool = True,
    divergence_factor: float = 1e6,
    model_update=None,
    members=None,
) -> list[TrialResult]:
    """Run independent ILC runs side by side, one plant call per trial for all of them.

    Run ``i`` uses ``algorithms[i]`` (its own object: algorithms keep state) and is member
    ``members[i]`` of the plant's batch (its noise stream and initial-condition draws, for a
    plant that has them). Each trial, the inputs of all runs still going (and the probe
    experiments of model-free methods) go to ``problem.error_batch`` together when the
    plant has it, so a vectorised plant simulates them in one pass. Every run gives the
    same :class:`TrialResult` as :func:`run_trials` would alone.

    Parameters
    ----------
    algorithms : sequence of ILCAlgorithm
    problem : TrialPlant
    n_trials : int
        In ``[1, MAX_TRIALS]``, as in :func:`run_trials`.
    models : sequence of LiftedPlant, optional
        One per run (default: the plant's, as in :func:`run_trials`).
    u0 : sequence of array_like, optional
        One initial input per run (default zero).
    stop_on_divergence, divergence_factor, model_update
        As in :func:`run_trials` (``model_update`` is shared by the runs).
    members : sequence of int, optional
        Plant batch member of each run; default ``0, 1, ..., len(algorithms) - 1``.

    Returns
    -------
    list of TrialResult

    Examples
    --------
    >>> from supercav.ilc.lifted import LiftedPlant, ILCProblem
    >>> prob = ILCProblem(LiftedPlant.from_dense(np.eye(2)), np.ones(2), np.zeros(2), l=0)
    >>> res = run_trials_batch([ArimotoPType(0.5), ArimotoPType(1.0)], prob, 1)
    >>> [float(r.error_norms[-1]) for r in res]
    [0.7071067811865476, 0.0]
    """
    algorithms = list(algorithms)
    if not algorithms:
        raise ValueError("algorithms must be a non-empty sequence of ILCAlgorithm")
    for a in algorithms:
        if not isinstance(a, ILCAlgorithm):
            raise ValueError(f"algorithm must be an ILCAlgorithm, got {type(a).__name__}")
    if len({id(a) for a in algorithms}) != len(algorithms):
        raise ValueError("each run needs its own algorithm object (they keep state between trials)")
    _check_plant(problem)
    n_trials = _trial_count(n_trials)
    divergence_factor = _positive(divergence_factor, "divergence_factor")
    n_runs = len(algorithms)
    if models is None:
        default = getattr(problem, "plant", None)
        if not isinstance(default, LiftedPlant):
            default = getattr(problem, "nominal_model", None)
        models = [default] * n_runs
    models = list(models)
    if len(models) != n_runs:
        raise ValueError(f"models must have one entry per algorithm ({n_runs}), got {len(models)}")
    N = int(problem.N)
    for model in models:
        if not isinstance(model, LiftedPlant):
            raise ValueError(f"model must be a LiftedPlant, got {type(model).__name__}")
        if model.N != N:
            raise ValueError(f"model has N = {model.N} but the true plant has N = {N}; they must match")
        if model.l is not None and model.l != problem.l:
            raise ValueError(
                f"model has relative degree l = {model.l} but the problem has l = {problem.l}: "
                "its errors would be aligned with other output samples"
            )
    members = list(range(n_runs)) if members is None else [int(m) for m in members]
    if len(members) != n_runs:
        raise ValueError(f"members must have one entry per algorithm ({n_runs}), got {len(members)}")
    if u0 is None:
        us0 = [np.zeros(N) for _ in range(n_runs)]
    else:
        us0 = [np.array(x, dtype=float) for x in u0]
        if len(us0) != n_runs:
            raise ValueError(f"u0 must have one entry per algorithm ({n_runs}), got {len(us0)}")
    for u in us0:
        if u.shape != (N,):
            raise ValueError(f"u0 must have shape ({N},), got {u.shape}")
    for alg, model in zip(algorithms, models):
        alg.attach_plant(problem)
        alg.planned_trials = n_trials
        alg.reset(model)

    runs = [_Run(alg, m, u) for alg, m, u in zip(algorithms, members, us0)]
    E, infos = _plant_errors(problem, np.vstack(us0), members)
    for run, e, info in zip(runs, E, infos):
        run.start(e, info, stop_on_divergence, divergence_factor)
    with np.errstate(over="ignore", invalid="ignore"):
        for j in range(1, n_trials + 1):
            active = [r for r in runs if r.going]
            if not active:
                break
            for run in active:  # the model the update uses (re-linearised after trial j - 1)
                if model_update is not None:
                    new_model = model_update(j - 1, run.last_info)
                    if new_model is not None:
                        run.alg.update_model(new_model)
            probing = [r for r in active if r.alg.n_probes > 0]
            if probing:  # extra experiments of model-free methods, batched with each other
                P = [r.alg.probe_inputs(r.u, r.e) for r in probing]
                rows = np.vstack(P)
                owners = [m for r, p in zip(probing, P) for m in [r.member] * len(p)]
                EP, _ = _plant_errors(problem, rows, owners)
                k = 0
                for r, p in zip(probing, P):
                    r.alg.receive_probe_errors(EP[k:k + len(p)])
                    r.n_experiments += len(p)
                    k += len(p)
            U = []
            for run in active:
                u, info = run.alg.update(run.u, run.e)
                run.pending_info = info
                U.append(u)
            E, infos = _plant_errors(problem, np.vstack(U), [r.member for r in active])
            for run, u, e, pinfo in zip(active, U, E, infos):
                run.step(j, u, e, pinfo, stop_on_divergence)
    return [run.result() for run in runs]


class _Run:
    """Book-keeping of one run inside :func:`run_trials_batch`."""

    def __init__(self, alg: ILCAlgorithm, member: int, u: np.ndarray):
        self.alg, self.member, self.u = alg, member, u
        self.us, self.es, self.rows, self.experiments = [], [], [], []
        self.diverged_at = None
        self.going = True
        self.n_experiments = 0
        self.last_info: dict = {}
        self.residual_1 = float("nan")

    @staticmethod
    def _plant_columns(row: dict, info: dict) -> None:
        for key, value in info.items():
            if key not in row and np.isscalar(value) and isinstance(value, (int, float, np.number)):
                row[key] = float(value)

    def _diverge(self, j: int, what: str, stop: bool) -> None:
        if stop:
            raise TrialDivergenceError(f"{self.alg.name}: trial {j} diverged, {what}")
        self.diverged_at = j
        self.going = False

    def start(self, e, info, stop: bool, divergence_factor: float) -> None:
        nan = float("nan")
        self.divergence_factor = divergence_factor
        self.n_experiments = 1
        self.e, self.last_info = e, info
        exit_msg = info.get("divergence")
        row = _row(0, e, self.u, nan, nan, {}, self.alg.name)
        self._plant_columns(row, info)
        self.us.append(self.u)
        self.es.append(e)
        self.rows.append(row)
        self.experiments.append(self.n_experiments)
        if exit_msg:
            row["error_norm"] = float(np.linalg.norm(np.where(np.isfinite(e), e, 0.0)))
            self._diverge(0, f"the plant left its domain ({exit_msg})", stop)
            return
        e0_norm = float(np.linalg.norm(e))
        if not np.isfinite(e0_norm):
            raise ValueError("the initial error e_0 is not finite")
        self.threshold = divergence_factor * e0_norm if e0_norm > 0 else np.inf

    def step(self, j: int, u, e, pinfo: dict, stop: bool) -> None:
        nan = float("nan")
        info = self.pending_info
        w = info.get("penalty_w", self.alg.w)  # the penalty applied on this trial (eq. 43)
        alpha = float(info.get("alpha", nan))
        cost_actual = float(e @ e) + w * alpha * alpha if w is not None else nan
        row = _row(j, e, u, alpha, cost_actual, info, self.alg.name)
        self._plant_columns(row, pinfo)
        self.n_experiments += 1
        self.u, self.e, self.last_info = u, e, pinfo
        self.us.append(u)
        self.es.append(e)
        self.rows.append(row)
        self.experiments.append(self.n_experiments)
        norm = row["error_norm"]
        residual = row["lyapunov_residual"]
        if j == 1:
            self.residual_1 = residual
        what = None
        exit_msg = pinfo.get("divergence")
        if exit_msg:
            row["error_norm"] = float(np.linalg.norm(np.where(np.isfinite(e), e, 0.0)))
            what = f"the plant left its domain ({exit_msg})"
        elif not np.isfinite(norm) or norm > self.threshold:
            what = "error norm ||e_%d|| is %s" % (j, "non-finite" if not np.isfinite(norm) else (
                f"{norm:.3g} > divergence_factor * ||e_0|| = {self.threshold:.3g}"))
        elif not np.all(np.isfinite(u)):
            what = f"input u_{j} is non-finite"
        elif "alpha" in info and not np.isfinite(alpha):
            what = f"gain alpha_{j} is non-finite"
        elif "lyapunov_residual" in info and np.isfinite(self.residual_1) and (
                not np.isfinite(residual)
                or residual > self.divergence_factor * max(self.residual_1, 1e-300)):
            what = (f"Lyapunov residual ||H P + P^T H^T - Q_d||_F is {residual:.3g} "
                    f"(> divergence_factor * its trial-1 value {self.residual_1:.3g}, or non-finite)")
        if what is not None:
            self._diverge(j, what, stop)

    def result(self) -> TrialResult:
        table = pd.DataFrame(self.rows)
        ordered = list(TABLE_COLUMNS) + [c for c in table.columns if c not in TABLE_COLUMNS]
        return TrialResult(table=table[ordered], u=np.vstack(self.us), e=np.vstack(self.es),
                           method=self.alg.name, diverged_at=self.diverged_at,
                           experiments=np.asarray(self.experiments, dtype=int),
                           plant_info=self.last_info or None)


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
