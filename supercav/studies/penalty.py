"""The gain penalty w of eq. (43): a choice the paper leaves open (issue 30, notebooks 04 and 10).

Eq. (43) asks only w > 0. The POILC gain is ``alpha = <e, g> / (w + ||g||^2)`` (``g = H e``
classical, eq. (44); ``g = H P e`` adaptive, eq. (50)), so once ``||g||^2`` is comparable with w
the step is ``rho = ||g||^2 / (w + ||g||^2)`` of the w -> 0 step: a constant w sets the late
convergence. This module

* runs the three POILC methods of Case 1 over a grid of w (:func:`w_grid`, :func:`w_sensitivity`),
  with w also relative to ``||H e_0||^2`` (:func:`he0_squared`) so that it transfers between plants;
* compares the paper's constant w with the error-scaled penalty ``w_j = w_0 ||e_j||^2``
  (``penalty="error_scaled"`` of :class:`~supercav.ilc.poilc.ClassicalPOILC` and
  :class:`~supercav.ilc.poilc.AdaptivePOILC`; the gain is then invariant under e -> c e), on
  the vehicle and on the plants of notebook 10 (:func:`penalty_comparison`).

Every function is pure: set-ups and the ``[ilc]`` dict in, tables out; the figure is
:func:`supercav.report.plots.w_sensitivity_figure`.
"""

from __future__ import annotations

import numpy as np
import pandas as pd

from supercav.ilc.poilc import ClassicalPOILC
from supercav.ilc.trials import TrialResult, run_trials
from supercav.ilc.gi import gi_lyapunov_bound
from supercav.studies.experiments import adaptive_from_scenario, convergence_summary

__all__ = ["METHODS", "TARGET", "W_EXPONENTS", "W_PER_DECADE", "W0_FACTORS", "RHO_SLOW", "FINAL_RATIO_FLOOR",
           "w_grid", "he0_squared", "poilc_methods", "run_methods", "run_row", "w_sensitivity",
           "penalty_comparison", "W_SENSITIVITY_COLUMNS"]

#: Method labels, as in the other tables (classical, adaptive from P_0 = 0 and from P_0 = I).
METHODS = ("classical POILC", "adaptive POILC (P0 = 0)", "adaptive POILC (P0 = I)")
_P0 = {"adaptive POILC (P0 = 0)": "zero", "adaptive POILC (P0 = I)": "identity"}
#: The fraction of ||e_0|| that counts as converged.
TARGET = 1e-3
#: Exponents k of the grid w = w_default * 10^(k / W_PER_DECADE): 7 decades around the default.
W_EXPONENTS = tuple(range(-10, 5))
W_PER_DECADE = 2
#: w_0 of the error-scaled runs as multiples of the one that equals the constant w at trial 0.
W0_FACTORS = (1.0, 1e-2, 1e-4)
#: rho of the last update below this: the penalty, not the error, sets the late step (issue 30).
RHO_SLOW = 0.5
#: ||e_n|| / ||e_0|| below this is rounding noise of e = r - d - H u (observed 1e-16 to 4e-16 at
#: N = 300); such a ratio is written as this bound (``final_ratio_below``), never as data.
FINAL_RATIO_FLOOR = 1e-13
#: The columns of :func:`w_sensitivity`, in order (the first five are the issue's).
W_SENSITIVITY_COLUMNS = ("variant", "method", "w", "trials_to_1e-3", "final_ratio",
                         "final_ratio_below", "final_rho", "w_rel", "w_over_default", "default_w", "penalty",
                         "trials_run")
_TRIALS = "trials_to_1e-3"


def w_grid(w_default: float, exponents=W_EXPONENTS, per_decade: int = W_PER_DECADE) -> np.ndarray:
    """The w of the sensitivity table: ``w_default * 10^(k / per_decade)`` for k in ``exponents``.

    Parameters
    ----------
    w_default : float
        The scenario's w (``[ilc] w``), > 0.
    exponents : sequence of int
        k; 0 gives ``w_default`` itself.
    per_decade : int
        Points per decade.

    Returns
    -------
    ndarray
        Increasing w.

    Examples
    --------
    >>> [float(f"{w:.4g}") for w in w_grid(2.5e-7, range(-2, 1))]
    [2.5e-08, 7.906e-08, 2.5e-07]
    """
    if not (np.isfinite(w_default) and w_default > 0):
        raise ValueError(f"w_default must be a finite number > 0, got {w_default!r}")
    if int(per_decade) != per_decade or per_decade < 1:
        raise ValueError(f"per_decade must be an integer >= 1, got {per_decade!r}")
    k = np.array(sorted(set(int(x) for x in exponents)), dtype=float)
    if k.size == 0:
        raise ValueError("exponents must be non-empty")
    return w_default * 10.0 ** (k / per_decade)


def he0_squared(setup) -> float:
    """``||H e_0||^2`` with e_0 the error of u_0 = 0 (the scale of ||g||^2 that w competes with).

    Parameters
    ----------
    setup
        A set-up with ``H`` (LiftedPlant) and ``problem`` (its ``error(u)``).

    Returns
    -------
    float
        In the squared units of the error (for the vehicle (rad/s)^2, times the gain of H squared).
    """
    e0 = setup.problem.error(np.zeros(setup.problem.N))
    he0 = setup.H.matvec(e0)
    return float(he0 @ he0)


def poilc_methods(setup, ilc: dict, w: float, penalty: str = "constant", implementation: str = "auto",
                  mu_bound: float | None = None) -> list:
    """Classical POILC and adaptive POILC from P_0 = 0 and P_0 = I, labelled as :data:`METHODS`.

    Parameters
    ----------
    setup
        A set-up with ``H`` and ``problem`` (:func:`supercav.vehicle.scenario.build_vehicle_ilc`,
        :func:`supercav.studies.other_plants.plant_setup`).
    ilc : dict
        ``w`` (unused: ``w`` is given), ``qd``, ``mu_fraction``; adaptive POILC is built by
        :func:`supercav.studies.experiments.adaptive_from_scenario` (Q_d = qd I, mu = mu_fraction
        times the bound of eq. (56)).
    w : float
        The penalty (``"constant"``) or the dimensionless w_0 (``"error_scaled"``).
    penalty : {"constant", "error_scaled"}
    implementation : str
        Adaptive POILC from P_0 = 0: ``"auto"`` (the exact fast path) or any path of
        :class:`~supercav.ilc.poilc.AdaptivePOILC`; from P_0 = I always ``"svd"`` (the exact
        path for any P_0). Classical POILC: ``"fast"`` (FFT product for a Toeplitz H).
    mu_bound : float, optional
        The bound of eq. (56) if already computed.

    Returns
    -------
    list of ILCAlgorithm
        Fresh algorithm objects in the order of :data:`METHODS`, named by their labels.
    """
    bound = gi_lyapunov_bound(setup.H.dense()) if mu_bound is None else mu_bound
    out = [ClassicalPOILC(w=w, name=METHODS[0], implementation="fast", penalty=penalty)]
    for label, p0 in _P0.items():
        out.append(adaptive_from_scenario(setup, {**ilc, "p0": p0}, w=w, mu_bound=bound, name=label, penalty=penalty,
                                          implementation=implementation if p0 == "zero" else "svd"))
    return out


def run_methods(setup, ilc: dict, w: float, n_trials: int, penalty: str = "constant", implementation: str = "auto",
                mu_bound: float | None = None) -> dict[str, TrialResult]:
    """:func:`poilc_methods` run for ``n_trials`` from u_0 = 0 (perfect model).

    Parameters
    ----------
    setup, ilc, w, penalty, implementation, mu_bound
        As in :func:`poilc_methods`.
    n_trials : int
        Trials per run (a diverging run stops early and keeps its rows).

    Returns
    -------
    dict
        Method label -> :class:`~supercav.ilc.trials.TrialResult`.
    """
    return {alg.name: run_trials(alg, setup.problem, n_trials, stop_on_divergence=False)
            for alg in poilc_methods(setup, ilc, w, penalty, implementation, mu_bound)}


def run_row(result: TrialResult, dt: float) -> dict:
    """Trials to 1e-3 of ||e_0|| (NaN: never), final ratio (or its rounding bound), rho of the last update.

    Parameters
    ----------
    result : TrialResult
        A POILC run (its table has the ``penalty_rho`` column).
    dt : float
        Sample time in s (for :func:`~supercav.studies.experiments.convergence_summary`).

    Returns
    -------
    dict
        ``trials_to_1e-3``, ``final_ratio``, ``final_ratio_below``, ``final_rho``, ``trials_run``.

    Trials to the target come from :func:`supercav.studies.experiments.convergence_summary`.
    ``final_rho`` is ``||g||^2 / (w_j + ||g||^2)`` of the last update (the runner's
    ``penalty_rho``): near 1 the penalty does not act, small the penalty sets the step. Below
    :data:`FINAL_RATIO_FLOOR` the final ratio is rounding noise and so is its rho: both NaN and
    ``final_ratio_below`` holds the bound.
    """
    with np.errstate(invalid="ignore", divide="ignore"):  # a run that reached e = 0 exactly: 0 / 0 ratios, unused
        summary = convergence_summary(result, dt)
    final = float(summary["final_ratio"])
    rho = result.table["penalty_rho"].to_numpy()
    at_floor = final < FINAL_RATIO_FLOOR
    return {_TRIALS: summary[f"trials_to_{TARGET:g}"],
            "final_ratio": np.nan if at_floor else final,
            "final_ratio_below": FINAL_RATIO_FLOOR if at_floor else np.nan,
            "final_rho": np.nan if at_floor or rho.size < 2 else float(rho[-1]),
            "trials_run": int(result.table["trial"].iloc[-1])}


def w_sensitivity(setups: dict, ilc: dict, n_trials: int, w_values=None, implementation: str = "auto") -> pd.DataFrame:
    """The table ``w_sensitivity``: the three POILC methods over a grid of constant w.

    Parameters
    ----------
    setups : dict
        variant -> Case 1 set-up (:func:`supercav.vehicle.scenario.build_vehicle_ilc`).
    ilc : dict
        The scenario's ``[ilc]`` section; its ``w`` is the default, marked ``default_w``.
    n_trials : int
        Trials per run (Case 1: 200).
    w_values : array_like, optional
        Default :func:`w_grid` of ``ilc["w"]`` (15 values, 2.5e-12 to 2.5e-5 for the default).
    implementation : str
        Adaptive POILC from P_0 = 0 (:func:`poilc_methods`).

    Returns
    -------
    DataFrame
        :data:`W_SENSITIVITY_COLUMNS`: ``variant``, ``method``, ``w``, ``trials_to_1e-3`` (NaN:
        not within ``n_trials``), ``final_ratio`` (NaN when at rounding level, then
        ``final_ratio_below``), ``final_rho`` (:func:`run_row`), ``w_rel`` = w / ||H e_0||^2,
        ``w_over_default``, ``default_w``, ``penalty`` ("constant"), ``trials_run``.
    """
    w_default = float(ilc["w"])
    grid = w_grid(w_default) if w_values is None else np.asarray(w_values, dtype=float)
    if w_values is not None and not np.any(np.isclose(grid, w_default, rtol=1e-12, atol=0.0)):
        grid = np.sort(np.append(grid, w_default))
    rows = []
    for variant, s in setups.items():
        he0, bound = he0_squared(s), gi_lyapunov_bound(s.H.dense())
        for w in grid:
            for label, res in run_methods(s, ilc, float(w), n_trials, "constant", implementation, bound).items():
                rows.append({"variant": variant, "method": label, "w": float(w), **run_row(res, s.dt),
                             "w_rel": float(w) / he0, "w_over_default": float(w) / w_default,
                             "default_w": bool(np.isclose(w, w_default, rtol=1e-12, atol=0.0)), "penalty": "constant"})
    return pd.DataFrame(rows)[list(W_SENSITIVITY_COLUMNS)]


def _later(a, b) -> bool:
    """True if trial count ``a`` is later than ``b`` (NaN: never, later than any count)."""
    a = np.inf if pd.isna(a) else a
    b = np.inf if pd.isna(b) else b
    return bool(a > b)


def _ratio_or_bound(row) -> float:
    return row["final_ratio_below"] if pd.isna(row["final_ratio"]) else row["final_ratio"]


def penalty_comparison(setups: dict, n_trials: int, w0_factors=W0_FACTORS, implementation: str = "auto",
                       kind: str = "variant") -> pd.DataFrame:
    """Constant w (each set-up's own) against the error-scaled penalty w_j = w_0 ||e_j||^2.

    For each set-up and method: one run with the constant w of the set-up's ``ilc["w"]`` (the
    paper's penalty), and error-scaled runs with ``w_0 = f * w / ||e_0||^2`` for f in
    ``w0_factors`` (f = 1: the same penalty as the constant run at trial 0, then scaled with the
    error). ``w_rel`` is the penalty of trial 0 over ``||H e_0||^2`` for both.

    Parameters
    ----------
    setups : dict
        name -> (set-up, ilc dict with ``w``, ``qd``, ``mu_fraction``): vehicle variants or the
        plants of notebook 10 (:func:`supercav.studies.other_plants.plant_setup`).
    n_trials : int
    w0_factors : sequence of float
    implementation : str
        Adaptive POILC from P_0 = 0 (:func:`poilc_methods`; ``"svd"`` for plants whose
        kappa(H H^T) is beyond the spectral path's).
    kind : str
        Name of the first column (``"variant"`` or ``"plant"``).

    Returns
    -------
    DataFrame
        ``kind``, ``method``, ``penalty``, ``w`` (the constant w, or w_0), ``w0_factor``, ``w_rel``,
        ``trials_to_1e-3``, ``final_ratio``, ``final_ratio_below``, ``final_rho`` (:func:`run_row`),
        ``slowdown_from_w`` (the constant run's last rho < :data:`RHO_SLOW`: the penalty sets its
        late step), and for the error-scaled rows ``removes_slowdown``: ``"no slowdown from w"``
        when the constant run has none, else ``"yes"`` when the error-scaled run's last rho is
        >= :data:`RHO_SLOW` (or it reached rounding level), it reaches 1e-3 no later and ends no
        higher, ``"no"`` otherwise (empty for the constant rows).
    """
    rows = []
    for name, (s, ilc) in setups.items():
        w, he0, bound = float(ilc["w"]), he0_squared(s), gi_lyapunov_bound(s.H.dense())
        e0 = s.problem.error(np.zeros(s.problem.N))
        ee0 = float(e0 @ e0)
        base = {}
        for label, res in run_methods(s, ilc, w, n_trials, "constant", implementation, bound).items():
            base[label] = {kind: name, "method": label, "penalty": "constant", "w": w, "w0_factor": np.nan,
                           "w_rel": w / he0, **run_row(res, s.dt)}
            base[label]["slowdown_from_w"] = bool(base[label]["final_rho"] < RHO_SLOW)
            base[label]["removes_slowdown"] = ""
            rows.append(base[label])
        for f in w0_factors:
            w0 = float(f) * w / ee0
            for label, res in run_methods(s, ilc, w0, n_trials, "error_scaled", implementation, bound).items():
                row = {kind: name, "method": label, "penalty": "error_scaled", "w": w0, "w0_factor": float(f),
                       "w_rel": w0 * ee0 / he0, **run_row(res, s.dt)}
                b = base[label]
                row["slowdown_from_w"] = b["slowdown_from_w"]
                free = pd.isna(row["final_rho"]) or row["final_rho"] >= RHO_SLOW  # the penalty no longer acts
                no_worse = (not _later(row[_TRIALS], b[_TRIALS])) and _ratio_or_bound(row) <= _ratio_or_bound(b)
                row["removes_slowdown"] = ("no slowdown from w" if not b["slowdown_from_w"]
                                           else "yes" if free and no_worse else "no")
                rows.append(row)
    cols = [kind, "method", "penalty", "w", "w0_factor", "w_rel", _TRIALS, "final_ratio", "final_ratio_below",
            "final_rho", "slowdown_from_w", "removes_slowdown", "trials_run"]
    return pd.DataFrame(rows)[cols]
