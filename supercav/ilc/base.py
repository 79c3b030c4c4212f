"""The interface every ILC update law implements (paper Section 3), and the laws' parameter checks.

Every algorithm is used as::

    alg.reset(model)                 # model: the LiftedPlant the update USES
    u_next, info = alg.update(u, e)  # e = error of trial j (true plant), u = its input

so comparing methods is a loop over algorithm objects passed to
:func:`supercav.ilc.trials.run_trials`. ``model`` may differ from the true plant held by the
:class:`~supercav.ilc.lifted.ILCProblem` (model uncertainty, Section 3.3). The laws:
:mod:`supercav.ilc.poilc` (parameter-optimal), :mod:`supercav.ilc.peers` (the peers),
:mod:`supercav.ilc.constrained` (input limits).
"""

from __future__ import annotations

import abc

import numpy as np

from supercav.ilc.lifted import LiftedPlant

__all__ = ["ILCAlgorithm"]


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


# ---------------------------------------------------------------------------
# a law around another (supercav.ilc.peers.QFilteredILC, supercav.ilc.constrained.ClippedILC)
# ---------------------------------------------------------------------------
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
