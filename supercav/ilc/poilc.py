"""Parameter-optimal ILC: classical (eqs. (40)-(47)) and with adaptive compensation matrix
(eqs. (48)-(56)), and the gain penalty w of eq. (43).

Sign convention of the adaptive method: eq. (52), ``H P + P^T H^T = Q_d``.  The
paper's eq. (1) writes ``-Q_d``; its choice "Q_d = -I" under eq. (52) therefore
means ``H P + P^T H^T = -I`` here, i.e. pass ``Qd=-1.0``.
"""

from __future__ import annotations

import warnings

import numpy as np

from supercav.ilc.gi import (
    exact_lyapunov_solution,
    gi_lyapunov_bound,
    gi_lyapunov_solve,
    DEFAULT_MU_FRACTION,
)
from supercav.ilc import fast as _fast
from supercav.ilc.base import ILCAlgorithm, _finite_scalar, _nonnegative, _positive
from supercav.ilc.lifted import LiftedPlant
from supercav.ilc.stall import first_order_decrease

__all__ = ["ClassicalPOILC", "AdaptivePOILC", "PENALTIES", "penalty_weight"]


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
def _gain_and_info(e: np.ndarray, g: np.ndarray, w_j: float, **extra) -> tuple[float, dict]:
    """The POILC gain for the direction ``g`` (``H e`` classical, ``H P e`` adaptive) and the trial's record.

    ``w_j`` is eq. (43)'s penalty on this trial; the record holds the gain and its predicted cost
    (eqs. (44)/(50), (51)), the penalty and rho = ||g||^2 / (w_j + ||g||^2), ``extra`` (the adaptive
    method's Lyapunov residual), the Rayleigh quotient 2 <e, g> / ||e||^2 (limit points of
    POILC make it 0) and the normalised first-order decrease of :mod:`supercav.ilc.stall`.
    """
    alpha, cost = _poilc_gain(e, g, w_j)
    ee = float(e @ e)
    return alpha, {"alpha": alpha, "cost_predicted": cost, "penalty_w": w_j, "penalty_rho": _penalty_rho(g, w_j),
                   **extra, "sym_rayleigh": 2.0 * float(e @ g) / ee if ee > 0 else np.nan,
                   "first_order": first_order_decrease(e, g)}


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
        alpha, info = _gain_and_info(e, self._He(e), penalty_weight(self.w, self.penalty, e))  # g = H e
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
        alpha, info = _gain_and_info(e, HPe, penalty_weight(self.w, self.penalty, e),  # g = H P_{j+1} e, eq. (50)
                                     lyapunov_residual=residual)
        return u + alpha * Pe, info  # eq. (48)

