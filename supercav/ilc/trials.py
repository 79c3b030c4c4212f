"""The trial loop (paper Section 3): :func:`run_trials` applies an ILC law trial after trial to
the true plant, :func:`run_trials_batch` runs independent runs side by side, one plant call
per trial.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Protocol, runtime_checkable

import numpy as np
import pandas as pd

from supercav.ilc.base import ILCAlgorithm, _positive
from supercav.ilc.lifted import LiftedPlant

__all__ = [
    "TrialDivergenceError",
    "TrialResult",
    "TrialPlant",
    "run_trials",
    "run_trials_batch",
    "TABLE_COLUMNS",
    "MAX_TRIALS",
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
    >>> from supercav.ilc.peers import ModelInverseILC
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
    >>> from supercav.ilc.peers import ArimotoPType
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
