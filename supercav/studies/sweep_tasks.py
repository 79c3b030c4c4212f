"""The sweeps' task kinds and files: pure task functions ``(spec, context) -> rows``, and
:func:`load_sweep`, which validates a sweep file (``data/sweeps/*.toml``) against its task kind's
parameters and expands it into :class:`TaskSpec` (run by :mod:`supercav.runner.sweep`).

Each task kind reads its parameters from the :class:`TaskSpec`, the scenario and vehicle from the
:class:`SweepContext` (text, parsed once per process), and returns a list of row dicts of plain
scalars. Randomness comes only from ``spec.seed``, derived from the sweep seed and the task.

Task kinds (thin wrappers over the pure functions of :mod:`supercav.studies.section3` and
:mod:`supercav.studies.uncertainty`):

``design_point``
    One point of the design map (fin LQR weights q_alpha, q_pitch_rate, r_fin; dt; horizon):
    definiteness of H + H^T, classical POILC's final ratio and stall
    (:func:`supercav.studies.section3.design_point`: a fixed point, :func:`supercav.ilc.stall.run_stall`) and
    adaptive POILC's final ratio and monotonicity, perfect model.
``case2_draw``
    One Case-2 uncertainty draw: the entries of the continuous A, B, C multiplied by
    1 + U(-spread, spread) (eq. (57)), the fin LQR kept nominal, run by
    :func:`supercav.studies.uncertainty.true_plant_row`: ||Delta||_2 (Delta = H_true H^-1 - I,
    causal: both are lower-triangular Toeplitz), monotonicity, final ratio, eq. (60).
``prop1_search``
    One Delta of the Proposition 1 counterexample search
    (:func:`supercav.studies.uncertainty.search_row`): a family (``condition``: shift c S^k, LTI
    Toeplitz, causal random, the causal worst-case projection, the non-causal rank-one worst
    cases, dense Gaussian), a ||Delta|| level, and for shifts the depth k and the sign.
``prop1_adversarial``
    The top of the causal bracket of the corrected Proposition 1 (claim P1c,
    :mod:`supercav.studies.prop1_radius`): a fixed causal Delta aimed at one trial (``target_trial``)
    and bisected on its norm, each level checked by a full run; ``condition``
    ``causal_one_step`` (the exact one-step causal worst case from the nominal trajectory),
    ``causal_history`` (re-aimed along its own trajectory) or ``lti_fir`` (a causal FIR of
    bounded H-infinity norm, gradient ascent). A rise found is a genuine counterexample.
``case1_point``, ``case1_peers``, ``case1_shift``
    Every verdict over its space (issue 30, :mod:`supercav.studies.verdict_grid`): one POILC method at one
    (variant, horizon, w) of Case 1 at full precision (final ratio, trials to 1e-3, rises, ||e_2||, the
    fixed-point stall, the closed-form strict decrease, C5's Q_d scales), one row per GI fraction; the
    conventional methods of claim C11 with their tunings; Delta = c S^k at one w (C9, C9b, P1c).
``nmp_member``
    One member of notebook 11's non-minimum-phase family (:func:`supercav.studies.nmp_family.member_rows`):
    sigma_min / sigma_max (extended precision below the double floor), the learnable fraction and each
    tuned method's trials to 1e-3 of the learnable part and plateau.
``speed_robustness``
    One method's tuning family on one plant or vehicle variant (notebook 11,
    :func:`supercav.studies.speed_robustness.run_row`): trials to 1e-3 of the learnable part and the
    rank-one radius of I + Delta (the plant files are read from ``data/plants`` of the checkout).
``selftest``
    No model: a seeded draw, an optional sleep, and a failure on purpose for one replicate.
    For checking a cluster set-up and the runner's failure path.
"""

from __future__ import annotations

import functools
import hashlib
import itertools
import json
import math
import time
import tomllib
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Annotated, Any, Callable, Literal

import numpy as np

from supercav.report.tables import Columns
from supercav.validation import (Bound, Check, InputFileError, Number, OneLineError, Text, ValidationError, adapter,
                                 checked, distinct, interval, load_toml, model, non_empty, non_negative, one_of,
                                 positive, problem, read_regular_file)

__all__ = ["SWEEP_STATUS", "DESIGN_MAP", "CASE2_DRAWS", "VERDICT_GRID", "VERDICT_GRID_PEERS", "VERDICT_GRID_SHIFT", "SweepParam", "TaskKind", "TASKS", "register_task", "SweepSpecError", "TaskSpec", "SweepContext",
           "Sweep", "load_sweep", "task_seconds", "estimate", "design_point", "case2_draw", "prop1_search", "prop1_delta_spec", "prop1_adversarial", "case1_point", "case1_peers", "case1_shift", "nmp_member", "speed_robustness", "selftest",
           "MAX_SWEEP_SAMPLES"]

#: Most samples horizon / dt a sweep task may use (dense N x N eigenvalues, an SVD per task).
MAX_SWEEP_SAMPLES = 4000
VARIANTS = ("paper", "consistent")


# --------------------------------------------------------------------------------------
# task kinds and their parameters
# --------------------------------------------------------------------------------------
@dataclass(frozen=True)
class SweepParam:
    """One parameter of a task kind, as a sweep file may set it.

    Parameters
    ----------
    name : str
        Key in ``[grid]`` or ``[fixed]``.
    kind : {"float", "int", "str"}
    unit : str or None
        Unit the file must state (``None``: a plain value such as a name or a count).
    default : object or callable
        Value when the file does not set it; a callable ``default(scenario)`` reads it from
        the scenario (so that the spec, and hence its key, holds the value used).
    check : callable, optional
        ``check(value) -> str | None``: what was expected, when the value is bad.
    doc : str
    """

    name: str
    kind: str
    unit: str | None
    default: Any
    check: Callable[[Any], str | None] | None = None
    doc: str = ""


@dataclass(frozen=True)
class TaskKind:
    """A pure task function and the parameters it takes.

    ``function(spec, context) -> list[dict]``: rows of plain scalars (str, int, float,
    bool). ``version`` enters every task key: bump it when the function's output changes, so
    old shards are not reused. ``check(params, scenario)`` returns ``(name, what is wrong)``
    for a parameter combination the function cannot run (checked when the file is loaded).
    ``columns``, if given, are the columns of every row: a shard whose rows have others is
    refused (without it, the columns most of the sweep's shards have are expected).
    ``n_rows``: the rows of every outcome (None: any number, at least one). ``missing``: the
    columns whose value may be missing (NaN or null: "none found", "not defined"); every other
    number must be finite and no other value null, in a shard read back as in a task's outcome.
    """

    name: str
    function: Callable[[Any, Any], list[dict]]  # (TaskSpec, SweepContext) of supercav.runner.sweep
    params: tuple[SweepParam, ...]
    version: int = 1
    doc: str = ""
    check: Callable[[dict, Any], tuple[str, str] | None] | None = None
    columns: tuple[str, ...] | None = None
    n_rows: int | None = 1
    missing: tuple[str, ...] = ()

    def param(self, name: str) -> SweepParam | None:
        return next((p for p in self.params if p.name == name), None)


TASKS: dict[str, TaskKind] = {}


def register_task(kind: TaskKind) -> TaskKind:
    """Add a task kind to :data:`TASKS` (the names a sweep file's ``task`` may use)."""
    TASKS[kind.name] = kind
    return kind


# --------------------------------------------------------------------------------------
# inputs, parsed once per process
# --------------------------------------------------------------------------------------
@functools.lru_cache(maxsize=4)
def _inputs(scenario_text: str, vehicle_text: str, scenario_file: str, vehicle_file: str):
    from supercav.vehicle.params import scenario_from_dict, vehicle_from_dict

    scenario = scenario_from_dict(tomllib.loads(scenario_text), where=scenario_file)
    vehicle = vehicle_from_dict(tomllib.loads(vehicle_text), where=vehicle_file)
    return vehicle, scenario


def _load(context):
    return _inputs(context.scenario_text, context.vehicle_text, context.scenario_file,
                   context.vehicle_file)


@functools.lru_cache(maxsize=8)
def _nominal(context, variant: str, dt: float, horizon: float, q_alpha: float,
             q_pitch_rate: float, r_fin: float):
    """The nominal set-up (cached: several draws of one sweep share it; read-only)."""
    from supercav.vehicle.scenario import build_vehicle_ilc

    vehicle, scenario = _load(context)
    return build_vehicle_ilc(vehicle, variant, scenario, dt=dt, horizon=horizon, q_alpha=q_alpha,
                             q_pitch_rate=q_pitch_rate, r_fin=r_fin)


def _setup(spec, context):
    p = spec.param
    return _nominal(context, spec.variant, p("dt"), p("horizon"), p("q_alpha"), p("q_pitch_rate"),
                    p("r_fin"))


# --------------------------------------------------------------------------------------
# parameter checks
# --------------------------------------------------------------------------------------
def _sampling_check(params: dict, scenario):
    """Whole number of samples, at most MAX_SWEEP_SAMPLES, command inside the horizon."""
    dt, horizon = params["dt"], params["horizon"]
    ratio = horizon / dt
    if abs(ratio - round(ratio)) > 1e-9 * ratio:
        return "horizon", f"expected a whole number of samples dt (horizon / dt = {ratio:.12g})"
    if not 5 <= round(ratio) <= MAX_SWEEP_SAMPLES:
        return "horizon", f"expected 5 to {MAX_SWEEP_SAMPLES} samples, got horizon / dt = {round(ratio)}"
    c = scenario.command
    if c["start_time"] + 2 * c["rise_time"] + c["hold_time"] > horizon * (1 + 1e-12):
        return "horizon", ("expected the scenario's command (start_time + 2 rise_time + hold_time) "
                           "to fit in the horizon")
    if "shift" in params and params["shift"] >= round(ratio):
        return "shift", f"expected a shift below the number of samples ({round(ratio)})"
    return None


def _design_params(n_trials_default) -> tuple[SweepParam, ...]:
    return (
        SweepParam("variant", "str", None, "paper", one_of(*VARIANTS), "model variant"),
        SweepParam("q_alpha", "float", "1/rad^2", lambda s: s.fin_lqr["q_alpha"], non_negative,
                   "fin LQR weight on alpha"),
        SweepParam("q_pitch_rate", "float", "s^2/rad^2", lambda s: s.fin_lqr["q_pitch_rate"],
                   non_negative, "fin LQR weight on q"),
        SweepParam("r_fin", "float", "1/rad^2", lambda s: s.fin_lqr["r_fin"], positive,
                   "fin LQR weight on the fin"),
        SweepParam("dt", "float", "s", lambda s: s.sampling["dt"], positive, "sample time"),
        SweepParam("horizon", "float", "s", lambda s: s.sampling["horizon"], positive, "trial length"),
        SweepParam("n_trials", "int", None, n_trials_default, interval(1, 5000, what="an integer"),
                   "ILC trials per run"),
    )


# --------------------------------------------------------------------------------------
# helpers
# --------------------------------------------------------------------------------------
def _norm_stats(en: np.ndarray) -> dict:
    """Ratios of a run's ||e_j||: rises (relative tolerance RISE_RTOL), worst and final ratio."""
    from supercav.studies.uncertainty import RISE_RTOL

    ratios = en[1:] / en[:-1] if en.size > 1 else np.array([np.nan])
    rises = np.nonzero(en[1:] > en[:-1] * (1 + RISE_RTOL))[0]
    return {"n_rises": int(rises.size), "monotone": bool(rises.size == 0),
            "worst_ratio": float(np.max(ratios)), "final_ratio": float(en[-1] / en[0])}


@functools.lru_cache(maxsize=4)
def _channel(context, variant: str, dt: float, horizon: float, q_alpha: float,
             q_pitch_rate: float, r_fin: float):
    """The nominal channel of :mod:`supercav.studies.uncertainty` (its SVD done once per process)."""
    from supercav.studies.uncertainty import nominal_channel

    _, scenario = _load(context)
    setup = _nominal(context, variant, dt, horizon, q_alpha, q_pitch_rate, r_fin)
    return nominal_channel(setup, dict(scenario.ilc))


def _design(spec):
    p = spec.param
    return spec.variant, p("dt"), p("horizon"), p("q_alpha"), p("q_pitch_rate"), p("r_fin")


#: Columns of an uncertainty run's row that are NaN when the run has no ratio (it diverged at once).
_UNDEFINED_RATIOS = ("worst_ratio", "eq60_max_violation_rel", "cross_term_max_rel",
                     # value-or-bound pairs (supercav.studies.uncertainty._value_or_bound): one of the two is empty
                     "eq60_max_violation_rel_below", "cross_term_max_rel_below")


def _search_columns(row: dict) -> dict:
    """A row of supercav.studies.uncertainty without the fields the spec already holds."""
    out = {k: v for k, v in row.items() if k not in ("variant", "family", "params", "n_trials")}
    out["trials_run"] = row["n_trials"]  # fewer than n_trials when the run diverged
    out["monotone"] = out["n_rises"] == 0
    return out


# --------------------------------------------------------------------------------------
# design_point
# --------------------------------------------------------------------------------------
#: Columns of ``reports/sweeps/design_map/results.csv``: the runner's key, task and parameters, then
#: :func:`design_point`'s row (claim C3c).
DESIGN_MAP = Columns((
    "key", "task", "variant", "method", "condition", "replicate", "seed", "dt", "horizon", "n_trials", "q_alpha",
    "q_pitch_rate", "r_fin", "N", "eig_min", "eig_max", "n_positive", "indefinite", "classical_final_ratio",
    "classical_stalls", "classical_stall_trial", "adaptive_final_ratio", "adaptive_monotone",
    "adaptive_worst_ratio", "adaptive_diverged"), table="sweep:design_map")


def design_point(spec, context) -> list[dict]:
    """Definiteness, classical stall (:func:`supercav.studies.section3.design_point`) and adaptive
    POILC's final ratio at one design point, perfect model."""
    from supercav.studies.experiments import adaptive_from_scenario
    from supercav.ilc.trials import run_trials
    from supercav.vehicle.scenario import definiteness
    from supercav.studies.section3 import design_point as classical_design_point

    vehicle, scenario = _load(context)
    variant, dt, horizon, q_alpha, q_pitch_rate, r_fin = _design(spec)
    n = spec.param("n_trials")
    cls = classical_design_point(vehicle, scenario, variant, q_alpha, q_pitch_rate, r_fin, dt,
                                 horizon=horizon, n_trials=n)
    setup = _setup(spec, context)
    d = definiteness(setup.H)
    ada = run_trials(adaptive_from_scenario(setup, dict(scenario.ilc)), setup.problem, n,
                     stop_on_divergence=False)
    a = _norm_stats(ada.error_norms)
    return [{"N": setup.H.N, "eig_min": d["eig_min"], "eig_max": d["eig_max"],
             "n_positive": cls["n_positive"], "indefinite": d["verdict"] == "indefinite",
             "classical_final_ratio": cls["classical_final_ratio"], "classical_stalls": cls["stalls"],
             "classical_stall_trial": cls["stall_trial"],
             "adaptive_final_ratio": a["final_ratio"], "adaptive_monotone": a["monotone"],
             "adaptive_worst_ratio": a["worst_ratio"], "adaptive_diverged": ada.diverged_at is not None}]


register_task(TaskKind(
    "design_point", design_point, _design_params(lambda s: s.ilc["n_trials"]),
    version=3, check=_sampling_check, missing=("classical_stall_trial",),  # no fixed point: no trial
    doc="design map point: H + H^T definiteness, classical stall (a fixed point, ilc.stall), adaptive final ratio"))


# --------------------------------------------------------------------------------------
# case2_draw
# --------------------------------------------------------------------------------------
#: Columns of ``reports/sweeps/case2_n300/results.csv`` (and ``case2_n2000``): the runner's key, task and parameters,
#: then :func:`case2_draw`'s row (claim C8).
CASE2_DRAWS = Columns((
    "key", "task", "variant", "method", "condition", "replicate", "seed", "dt", "horizon", "n_trials", "q_alpha",
    "q_pitch_rate", "r_fin", "spread", "N", "delta_norm", "causal", "n_rises", "worst_ratio", "final_ratio",
    "eq60_violations", "eq60_max_violation_rel", "eq60_max_violation_rel_below", "cross_term_max_rel",
    "cross_term_max_rel_below", "trials_run", "monotone", "delta_below_bound_small", "delta_below_one"),
    table="sweep:case2_n300")


def case2_draw(spec, context) -> list[dict]:
    """One seeded parameter-perturbation draw (eq. (57)): ||Delta||, monotonicity, final ratio.

    The true loop (perturbed A, B, C; nominal fin LQR) gives H_true and its own e_0;
    :func:`supercav.studies.uncertainty.true_plant_row` runs adaptive POILC on the nominal model
    against it and reports ||Delta||_2 of Delta = H_true H^-1 - I and its causality.
    """
    from supercav.studies.experiments import perturb_matrices
    from supercav.vehicle.model import linearize, trim
    from supercav.vehicle.scenario import build_vehicle_ilc
    from supercav.studies.uncertainty import true_plant_row

    vehicle, scenario = _load(context)
    variant, dt, horizon, q_alpha, q_pitch_rate, r_fin = _design(spec)
    channel = _channel(context, *_design(spec))
    rng = np.random.default_rng(spec.seed)
    lin = linearize(vehicle, variant, trim(vehicle))
    mats = perturb_matrices(lin.A, lin.B, lin.C, spec.param("spread"), rng)  # eq. (57)
    true = build_vehicle_ilc(vehicle, variant, scenario, dt=dt, horizon=horizon, q_alpha=q_alpha,
                             q_pitch_rate=q_pitch_rate, r_fin=r_fin, matrices=mats)
    l_nominal = _setup(spec, context).problem.l
    if true.problem.l != l_nominal:
        raise ValueError(f"perturbed plant has relative degree {true.problem.l}, the nominal {l_nominal}")
    row = true_plant_row(channel, true.H.dense(), true.problem.r - true.problem.d, spec.condition,
                         f"seed={spec.seed}", spec.param("n_trials"))
    out = {"N": channel.N, **_search_columns(row)}
    out["delta_below_bound_small"] = out["delta_norm"] < scenario.uncertainty["bound_small"]
    out["delta_below_one"] = out["delta_norm"] < 1.0
    return [out]


register_task(TaskKind(
    "case2_draw", case2_draw,
    _design_params(lambda s: s.uncertainty["n_trials_small"]) + (
        SweepParam("method", "str", None, "adaptive", one_of("adaptive"), "ILC method"),
        SweepParam("condition", "str", None, "parameters", one_of("parameters"),
                   "uncertainty family: 'parameters' = entries of A, B, C (eq. (57))"),
        SweepParam("spread", "float", "-", lambda s: s.uncertainty["relative_spread"], interval(0, 1, "()"),
                   "relative spread of the entries"),),
    version=2, check=_sampling_check, missing=_UNDEFINED_RATIOS,
    doc="Case 2 draw: causal parameter uncertainty, ||Delta||, monotonicity, final ratio"))


# --------------------------------------------------------------------------------------
# prop1_search
# --------------------------------------------------------------------------------------
def _delta_spec(spec):
    """The :class:`supercav.studies.uncertainty.DeltaSpec` of a task (random families seeded by spec.seed)."""
    from supercav.studies.uncertainty import DeltaSpec

    fam, level = spec.condition, spec.param("level")
    if fam == "shift":
        params = (("k", spec.param("shift")), ("sign", spec.param("sign")))
    elif fam == "lti_toeplitz":
        params = (("seed", (spec.seed,)), ("decay", spec.param("decay")))
    elif fam in ("causal_random", "dense_gaussian"):
        params = (("seed", (spec.seed,)),)
    elif fam == "worst_rank_one":
        params = (("per_trial", True),)
    else:  # worst_tril_fixed, worst_rank_one_fixed
        params = (("at_trial", 1),)
    return DeltaSpec(fam, level, params)


def prop1_delta_spec(row):
    """The :class:`supercav.studies.uncertainty.DeltaSpec` of one row of a ``prop1_search`` sweep's
    results (the same as its task's), so that a notebook can re-run a Delta it read."""
    from supercav.studies.uncertainty import DeltaSpec

    fam, level = str(row["condition"]), float(row["level"])
    if fam == "shift":
        params = (("k", int(row["shift"])), ("sign", int(row["sign"])))
    elif fam == "lti_toeplitz":
        params = (("seed", (int(row["seed"]),)), ("decay", float(row["decay"])))
    elif fam in ("causal_random", "dense_gaussian"):
        params = (("seed", (int(row["seed"]),)),)
    elif fam == "worst_rank_one":
        params = (("per_trial", True),)
    else:
        params = (("at_trial", 1),)
    return DeltaSpec(fam, level, params)


def prop1_search(spec, context) -> list[dict]:
    """One Delta of the Proposition 1 counterexample search (:func:`supercav.studies.uncertainty.search_row`)."""
    from supercav.studies.uncertainty import search_row

    channel = _channel(context, *_design(spec))
    delta = _delta_spec(spec)
    row = _search_columns(search_row(channel, delta, spec.param("n_trials")))
    row["N"] = channel.N
    row["delta_params"] = delta.label
    # a counterexample to "||e_j|| decreases for every causal Delta with ||Delta|| < 1"
    row["counterexample"] = bool(row["causal"] and row["delta_norm"] < 1 and row["n_rises"] > 0)
    return [row]


def _prop1_check(params: dict, scenario):
    problem = _sampling_check(params, scenario)
    if problem:
        return problem
    fam = params["condition"]
    if fam != "shift" and (params["shift"], params["sign"]) != (1, 1):
        return "shift", f"shift and sign apply to condition 'shift' only, not {fam!r}"
    if fam != "lti_toeplitz" and params["decay"] != 1.0:
        return "decay", f"decay applies to condition 'lti_toeplitz' only, not {fam!r}"
    return None


def _family(v):
    from supercav.studies.uncertainty import FAMILIES

    return one_of(*FAMILIES)(v)


register_task(TaskKind(
    "prop1_search", prop1_search,
    _design_params(lambda s: s.uncertainty["n_trials_small"]) + (
        SweepParam("method", "str", None, "adaptive", one_of("adaptive"), "ILC method"),
        SweepParam("condition", "str", None, "shift", _family, "uncertainty family of supercav.studies.uncertainty"),
        SweepParam("level", "float", "-", 0.5, interval(0, 10, "(]"), "||Delta||_2"),
        SweepParam("shift", "int", None, 1, interval(0, MAX_SWEEP_SAMPLES, what="an integer"),
                   "delay k of Delta = c S^k (samples; 0: Delta = c I)"),
        SweepParam("sign", "int", None, 1, one_of(-1, 1), "sign of c in Delta = c S^k"),
        SweepParam("decay", "float", "-", 1.0, interval(0, 1, "(]"),
                   "decay of the first column of an lti_toeplitz Delta"),),
    version=1, check=_prop1_check, missing=_UNDEFINED_RATIOS,
    doc="Proposition 1 counterexample search: one Delta (family, level, shift, sign)"))


# --------------------------------------------------------------------------------------
# prop1_adversarial
# --------------------------------------------------------------------------------------
ADVERSARIAL_FAMILIES = ("causal_one_step", "causal_history", "lti_fir")


def prop1_adversarial(spec, context) -> list[dict]:
    """The smallest fixed causal Delta found that makes ||e_j|| rise, aimed at one trial
    (:func:`supercav.studies.prop1_radius.targeted_counterexample`, :func:`~supercav.studies.prop1_radius.fir_adversary`).

    The row also gives, at the target trial on the nominal trajectory, the certified radius
    1 / sqrt(kappa_t) and the exact one-step radii (unstructured, causal).
    """
    from supercav.studies.prop1_radius import (_steps_under, causal_radius, certified_radius, condition_numbers,
                               fir_adversary, targeted_counterexample, unstructured_radius)

    channel = _channel(context, *_design(spec))
    fam, t, n = spec.condition, spec.param("target_trial"), spec.param("n_trials")
    if fam == "lti_fir":
        res = fir_adversary(channel, t, n, taps=spec.param("taps"), seed=spec.seed, hi=spec.param("level_max"))
        params = f"target_trial={t}; taps={spec.param('taps')}"
    else:
        hist = spec.param("history_iterations") if fam == "causal_history" else 0
        res = targeted_counterexample(channel, t, n, hi=spec.param("level_max"), history_iterations=hist)
        params = f"target_trial={t}; history_iterations={hist}"
    e, g, a = _steps_under(channel, None, t)
    kappa = condition_numbers(channel.gi.s, channel.mu, channel.q, t)[-1]
    found = res["delta"] is not None
    return [{"N": channel.N, "found": found, "level": res["delta"] if found else np.nan,
             "delta_norm": res["delta_norm"], "first_rise_trial": res["first_rise_trial"],
             "worst_ratio": res["worst_ratio"], "causal": True, "evaluations": res["evaluations"],
             "kappa_target": float(kappa), "r_cert_target": float(certified_radius(kappa)),
             "r_unstructured_target": unstructured_radius(e, g, a), "r_causal_one_step_target": causal_radius(e, g, a),
             "delta_params": params}]


def _adversarial_check(params: dict, scenario):
    problem = _sampling_check(params, scenario)
    if problem:
        return problem
    if params["target_trial"] > params["n_trials"]:
        return "target_trial", f"expected a target trial at most n_trials ({params['n_trials']})"
    return None


register_task(TaskKind(
    "prop1_adversarial", prop1_adversarial,
    _design_params(lambda s: s.uncertainty["n_trials_small"]) + (
        SweepParam("method", "str", None, "adaptive", one_of("adaptive"), "ILC method"),
        SweepParam("condition", "str", None, "causal_one_step", one_of(*ADVERSARIAL_FAMILIES),
                   "how the fixed causal Delta is aimed"),
        SweepParam("target_trial", "int", None, 1, interval(1, 5000, what="an integer"),
                   "trial whose rise the Delta aims at"),
        SweepParam("history_iterations", "int", None, 20, interval(0, 200, what="an integer"),
                   "re-aims along the Delta's own trajectory (causal_history)"),
        SweepParam("taps", "int", None, 150, interval(1, MAX_SWEEP_SAMPLES, what="an integer"), "FIR length (lti_fir)"),
        SweepParam("level_max", "float", "-", 1.0, interval(0, 10, "(]"),
                   "largest ||Delta|| tried (the top of the bisection)"),),
    version=1, check=_adversarial_check, missing=("level", "delta_norm", "worst_ratio"),
    doc="corrected Proposition 1: smallest fixed causal Delta found that makes ||e_j|| rise (aimed at one trial)"))


# --------------------------------------------------------------------------------------
# case1_point, case1_peers, case1_shift: every verdict over its space (issue 30)
# --------------------------------------------------------------------------------------
def _number_list(lo: float, hi: float, hi_open: bool = False) -> Check:
    """Check of a comma-separated list of distinct numbers in (lo, hi] (``(lo, hi)`` with hi_open)."""
    inside = interval(lo, hi, "()" if hi_open else "(]", what="comma-separated distinct numbers")

    def ok(v: str) -> bool:
        from supercav.studies.verdict_grid import parse_values

        try:
            values = parse_values(v, "list")
        except ValueError:
            return False
        return bool(values) and not any(inside(x) for x in values)

    return Check(ok, inside.expected)


def _values(spec, name: str) -> tuple[float, ...]:
    from supercav.studies.verdict_grid import parse_values

    return parse_values(spec.param(name), name)


#: Columns of ``reports/sweeps/verdict_grid/results.csv``: the runner's key, task and parameters, then
#: :func:`case1_point`'s rows (:func:`supercav.studies.verdict_grid.case1_rows`; the regions of C3-C6).
#: ``final_ratio_qd_<scale>`` for the scenario's Q_d scales.
VERDICT_GRID = Columns((
    "key", "task", "variant", "method", "condition", "replicate", "seed", "dt", "horizon", "mu_fractions",
    "n_trials", "q_alpha", "q_pitch_rate", "qd_scales", "r_fin", "w", "mu_fraction", "path", "N", "w_over_He0_sq",
    "trials_run", "final_ratio", "final_ratio_below", "trials_to_1e-3", "worst_ratio", "worst_ratio_below", "rises",
    "e2_ratio", "e2_ratio_below", "stalls", "stall_trial", "final_ratio_qd_0.5", "final_ratio_qd_0.5_below",
    "final_ratio_qd_1", "final_ratio_qd_1_below", "final_ratio_qd_2", "final_ratio_qd_2_below", "final_ratio_qd_4",
    "final_ratio_qd_4_below", "n_x_zero", "decrease_below_eps_from", "decrease_total_below"), table="sweep:verdict_grid")


def case1_point(spec, context) -> list[dict]:
    """One POILC method at one (variant, horizon, w) of Case 1 (:func:`supercav.studies.verdict_grid.case1_rows`):
    classical once, adaptive at every GI fraction of ``mu_fractions``, full precision."""
    from supercav.studies.verdict_grid import case1_rows

    _, scenario = _load(context)
    return case1_rows(_setup(spec, context), dict(scenario.ilc), spec.method, spec.param("w"),
                      _values(spec, "mu_fractions"), _values(spec, "qd_scales"), spec.param("n_trials"))


#: Columns of ``reports/sweeps/verdict_grid_peers/results.csv``: the runner's key, task and parameters, then
#: :func:`case1_peers`'s rows (the region of C11).
VERDICT_GRID_PEERS = Columns((
    "key", "task", "variant", "method", "condition", "replicate", "seed", "dt", "horizon", "n_trials", "q_alpha",
    "q_pitch_rate", "r_fin", "tuning", "N", "indefinite", "eig_min", "eig_max", "diverged", "trials_run",
    "final_ratio", "final_ratio_below", "trials_to_1e-3", "worst_ratio", "worst_ratio_below", "rises", "e2_ratio",
    "e2_ratio_below"), table="sweep:verdict_grid_peers")


def case1_peers(spec, context) -> list[dict]:
    """One conventional method of claim C11 at each of its tunings (:func:`supercav.studies.verdict_grid.peer_rows`)."""
    from supercav.studies.section3 import arimoto_gain
    from supercav.studies.verdict_grid import peer_rows

    return peer_rows(_setup(spec, context), spec.method, spec.param("n_trials"), arimoto_gain)


#: Columns of ``reports/sweeps/verdict_grid_shift/results.csv``: the runner's key, task and parameters, then
#: :func:`case1_shift`'s rows (the regions of C9, C9b, P1c).
VERDICT_GRID_SHIFT = Columns((
    "key", "task", "variant", "method", "condition", "replicate", "seed", "dt", "horizon", "levels", "n_trials",
    "q_alpha", "q_pitch_rate", "r_fin", "shift", "w", "sign", "level", "N", "causal", "trials_run", "rises",
    "first_rise_trial", "eq60_violations", "r_cert_min", "p1c_rises", "first_p1c_trial", "worst_ratio",
    "worst_ratio_below", "final_ratio", "final_ratio_below"), table="sweep:verdict_grid_shift")


def case1_shift(spec, context) -> list[dict]:
    """Delta = +-level S^k at one w: rises, eq. (60), P1c (:func:`supercav.studies.verdict_grid.shift_uncertainty_rows`)."""
    from supercav.studies.prop1_radius import certified_radius, condition_numbers
    from supercav.studies.uncertainty import nominal_channel
    from supercav.studies.verdict_grid import shift_uncertainty_rows

    _, scenario = _load(context)
    n = spec.param("n_trials")
    channel = nominal_channel(_setup(spec, context), {**scenario.ilc, "w": spec.param("w"), "p0": "zero"})
    r_cert = certified_radius(condition_numbers(channel.gi.s, channel.mu, channel.q, n))  # r_cert(t), t = 1..n
    return shift_uncertainty_rows(channel, spec.param("shift"), _values(spec, "levels"), n, r_cert)


def _case1_methods():
    from supercav.studies.verdict_grid import METHOD_LABELS

    return tuple(METHOD_LABELS.values())


def _peer_methods():
    from supercav.studies.verdict_grid import PEER_TUNINGS

    return tuple(PEER_TUNINGS)


_W = SweepParam("w", "float", "-", lambda s: s.ilc["w"], positive, "gain penalty of eq. (43)")


def _pairs(*names) -> tuple[str, ...]:
    """A ratio and its bound column (supercav.studies.verdict_grid.ratio_columns): one of the two is missing."""
    return tuple(c for n in names for c in (n, f"{n}_below"))


#: Columns of the verdict-grid rows that may be missing: "never" (trials to 1e-3, a stall, a first rise),
#: not defined for the method (classical POILC has no mu; only it has the strict-decrease facts; only P_0 = 0
#: rows have the Q_d scales: the scenario's 0.5, 1, 2, 4), or a ratio written as its bound.
_CASE1_MISSING = ("mu_fraction", "trials_to_1e-3", "stall_trial", "n_x_zero", "decrease_below_eps_from",
                  "decrease_total_below") + _pairs("final_ratio", "worst_ratio", "e2_ratio",
                                                   *(f"final_ratio_qd_{q:g}" for q in (0.5, 1, 2, 4)))
_PEERS_MISSING = ("trials_to_1e-3",) + _pairs("final_ratio", "worst_ratio", "e2_ratio")
_SHIFT_MISSING = ("first_rise_trial", "first_p1c_trial") + _pairs("worst_ratio", "final_ratio")

register_task(TaskKind(
    "case1_point", case1_point,
    _design_params(lambda s: s.ilc["n_trials"]) + (
        SweepParam("method", "str", None, "adaptive POILC (P0 = 0)", lambda v: one_of(*_case1_methods())(v),
                   "POILC method (P_0 of the adaptive one in its label)"),
        _W,
        SweepParam("mu_fractions", "str", None, lambda s: f"{s.ilc['mu_fraction']:g}", _number_list(0.0, 1.0, hi_open=True),
                   "GI step as fractions of bound (56), comma-separated (one row each; classical POILC: unused)"),
        SweepParam("qd_scales", "str", None, lambda s: ", ".join(f"{q:g}" for q in s.ilc["qd_scales"]),
                   _number_list(0.0, 1e3), "multiples of Q_d = qd I for claim C5 (P_0 = 0 rows), comma-separated")),
    version=1, check=_sampling_check, n_rows=None, missing=_CASE1_MISSING,
    doc="Case 1 over w, mu, P_0: final ratio, trials to 1e-3, rises, e_2, fixed-point stall, strict decrease"))

register_task(TaskKind(
    "case1_peers", case1_peers,
    _design_params(lambda s: s.ilc["n_trials"]) + (
        SweepParam("method", "str", None, "model inverse", lambda v: one_of(*_peer_methods())(v),
                   "conventional ILC method of claim C11 (its tunings: supercav.studies.verdict_grid.PEER_TUNINGS)"),),
    version=1, check=_sampling_check, n_rows=None, missing=_PEERS_MISSING,
    doc="Claim C11's peers with their tunings: trials to 1e-3, final ratio, H + H^T indefinite"))

register_task(TaskKind(
    "case1_shift", case1_shift,
    _design_params(lambda s: s.uncertainty["n_trials_small"]) + (
        SweepParam("method", "str", None, "adaptive POILC (P0 = 0)", one_of("adaptive POILC (P0 = 0)"),
                   "ILC method (the scenario's mu and Q_d)"),
        _W,
        SweepParam("shift", "int", None, 1, interval(1, MAX_SWEEP_SAMPLES, what="an integer"),
                   "delay k of Delta = c S^k (samples)"),
        SweepParam("levels", "str", None, "0.3, 0.6, 0.9, 0.99", _number_list(0.0, 10.0),
                   "|c| = ||Delta||_2, each with both signs, comma-separated")),
    version=1, check=_sampling_check, n_rows=None, missing=_SHIFT_MISSING,
    doc="C9, C9b, P1c over w: Delta = c S^k, a rise, eq. (60) violated, a rise with ||Delta|| <= r_cert(t)"))


# --------------------------------------------------------------------------------------
# nmp_member, speed_robustness (notebook 11)
# --------------------------------------------------------------------------------------
NMP_KINDS = ("continuous_rd1", "continuous_rd3", "discrete")


def nmp_member(spec, context) -> list[dict]:
    """One member of the non-minimum-phase family (:func:`supercav.studies.nmp_family.member_rows`).

    ``family`` and ``position_index`` (into CONTINUOUS_RATIOS or DISCRETE_RADII) name the formula and
    the zero's position, ``samples`` the learnable samples N.
    """
    from supercav.studies import nmp_family as nf

    kind = spec.param("family")
    values = nf.DISCRETE_RADII if kind == "discrete" else nf.CONTINUOUS_RATIOS
    setup = nf.member_setup(kind, float(values[spec.param("position_index")]), spec.param("samples"))
    return nf.member_rows(setup, spec.param("n_trials"))


register_task(TaskKind(
    "nmp_member", nmp_member,
    (SweepParam("family", "str", None, "discrete", one_of(*NMP_KINDS), "formula of supercav.studies.nmp_family"),
     SweepParam("position_index", "int", None, 0, interval(0, 4, what="an integer"),
                "index of the zero's position in the formula's list"),
     SweepParam("samples", "int", None, 80, interval(10, 600, what="an integer"), "learnable samples N"),
     SweepParam("n_trials", "int", None, 100, interval(1, 5000, what="an integer"), "ILC trials per method")),
    version=2, n_rows=None, missing=("trials_to_0.001_learnable", "trials_to_0.001_e0", "diverged_at")
    + _pairs("sigma_ratio_double", "unlearnable_norm", "final_ratio", "final_learnable_ratio", "plateau",
             "plateau_vs_unlearnable"),
    doc="non-minimum-phase family: sigma ratio (extended precision), learnable fraction, each method's "
                   "trials to 1e-3 of the learnable part and plateau"))

FRONT_GROUPS = ("classical POILC", "adaptive POILC (P0 = 0)", "adaptive POILC (P0 = I)", "Arimoto P-type",
                "Q-filtered P-type", "gradient", "norm-optimal", "model inverse")
FRONT_PLANTS = ("double_mass", "freeman2005_nmp_facility", "longman2000_robot_joint", "owens_chu2010_discrete_nmp",
                "moore2006_tutorial", "vehicle_paper", "vehicle_consistent")


@functools.lru_cache(maxsize=2)
def _front_setup(context, plant: str):
    from supercav.studies.fair_comparison import named_setup

    vehicle, scenario = _load(context) if plant.startswith("vehicle_") else (None, None)
    return named_setup(plant, vehicle, scenario)


def speed_robustness(spec, context) -> list[dict]:
    """One method's tuning family on one plant (:func:`supercav.studies.speed_robustness.run_row`).

    ``rule_member`` marks the family member the stated rule picks (:func:`supercav.studies.tuning.rule_methods`).
    """
    from supercav.ilc.learnable import learnable_split
    from supercav.studies import speed_robustness as sr
    from supercav.studies import tuning

    setup = _front_setup(context, spec.param("plant"))
    e0 = setup.problem.r - setup.problem.d
    e_star = learnable_split(setup.H, e0).e_star
    group = spec.param("group")
    h = setup.H.dense()[:, 0]
    rule_k = {"Arimoto P-type": None, "Q-filtered P-type": None}
    band = {}
    if group in rule_k:
        chosen = tuning.ptype_rule(h, setup.dt, filtered=group.startswith("Q"), H=setup.H)
        rule_k[group] = chosen.k
        band = {"band_rule_accepted": bool(chosen.accepted), "band_rule_margin": float(chosen.margin)}
    rows = []
    for method, text, k, alg in tuning.method_grid(setup, e0):
        if not method.startswith(group):
            continue
        row = sr.run_row(setup, method, text, k, alg, e_star, spec.param("n_trials"))
        rule = (rule_k.get(group) if group in rule_k else tuning.RULE.get(
            "POILC" if "POILC" in group else group))
        row["rule_member"] = bool(rule is not None and np.isclose(k, rule, rtol=1e-9, atol=0.0))  # relative: the tunings span decades
        if band:  # the band rule's verdict and margin of its member (the same on every row of the family)
            row.update(band)
        row["plant"] = spec.param("plant")
        rows.append({k2: (v if not isinstance(v, np.generic) else v.item()) for k2, v in row.items()})
    return rows


register_task(TaskKind(
    "speed_robustness", speed_robustness,
    (SweepParam("plant", "str", None, "double_mass", one_of(*FRONT_PLANTS), "plant (data/plants stem, the "
                "double-mass reference or the vehicle's variant)"),
     SweepParam("group", "str", None, "gradient", one_of(*FRONT_GROUPS), "method whose tuning family runs"),
     SweepParam("n_trials", "int", None, 200, interval(1, 5000, what="an integer"), "ILC trials per run")),
    version=4, n_rows=None,
    missing=("trials_to_0.001", "radius_trial_1", "radius_min", "diverged_at", "monotone", "converges", "note",
             "band_rule_accepted", "band_rule_margin") + _pairs("final_ratio", "final_learnable_ratio"),
    doc="speed against robustness: one method's tuning family on one plant"))


# --------------------------------------------------------------------------------------
# selftest
# --------------------------------------------------------------------------------------
class SelfTestFailure(RuntimeError):
    """Raised on purpose by the ``selftest`` task for its ``fail_replicate``."""


def selftest(spec, context) -> list[dict]:
    """A seeded draw, an optional sleep, and a deliberate failure for one replicate."""
    if spec.replicate == spec.param("fail_replicate"):
        raise SelfTestFailure(f"selftest: replicate {spec.replicate} fails on purpose")
    time.sleep(spec.param("sleep_s"))
    rng = np.random.default_rng(spec.seed)
    return [{"draw": float(rng.standard_normal()), "scale_draw": spec.param("scale") * float(rng.uniform())}]


register_task(TaskKind(
    "selftest", selftest,
    (SweepParam("scale", "float", "-", 1.0, None, "multiplies the second draw (an axis to sweep)"),
     SweepParam("sleep_s", "float", "s", 0.0, lambda v: None if 0 <= v <= 60 else "a value in [0, 60]",
                "sleep per task"),
     SweepParam("fail_replicate", "int", None, -1, None, "replicate that raises (-1: none)")),
    version=1, doc="runner self-test (no model)"))


# --------------------------------------------------------------------------------------
# sweep files and their tasks
# --------------------------------------------------------------------------------------
MAX_TASKS = 50_000  # a typo in a grid must not mean a week
MAX_TASK_ESTIMATED_S, MAX_SWEEP_ESTIMATED_S = 1800.0, 24 * 3600.0  # one task (as a notebook), all
SPEC_FIELDS = ("task", "variant", "method", "condition", "replicate", "seed")
#: task kind -> (ILC runs of n_trials trials, dense N x N decompositions); other kinds (2, 3).
#: The verdict-grid kinds count equivalent runs: their exact fast paths (supercav.ilc.fast) make a run far
#: cheaper than the literal one this model was fitted on (measured: case1_point at N = 400 takes 0.2-4 s).
TASK_WORK = {"design_point": (2, 2), "case2_draw": (1, 3), "prop1_search": (1, 3),
             "case1_point": (1, 3), "case1_peers": (1, 3), "case1_shift": (1, 1)}


class SweepSpecError(OneLineError):
    """Bad input (exit 2): the sweep file, its estimate, ``--out`` or ``--scheduler``; one line naming it."""


def _sha256(obj: Any) -> bytes:
    """SHA-256 of bytes, or of an object's canonical JSON (the shard keys and seeds)."""
    data = obj if isinstance(obj, bytes) else json.dumps(obj, sort_keys=True, separators=(",", ":"),
                                                         allow_nan=False).encode()
    return hashlib.sha256(data).digest()


@dataclass(frozen=True)
class TaskSpec:
    """One task: its fields, the other parameters sorted by name, the inputs' fingerprint."""

    task: str
    variant: str
    method: str
    condition: str  # "-": none
    replicate: int
    seed: int
    overrides: tuple[tuple[str, Any], ...]
    context: str
    version: int = 1

    def param(self, name: str) -> Any:
        """Value of a spec field or an override (KeyError if none)."""
        return self.as_dict()[name]

    def as_dict(self) -> dict:
        return {**{k: getattr(self, k) for k in SPEC_FIELDS}, **dict(self.overrides)}

    @property
    def key(self) -> str:
        """SHA-256 (hex) of the whole spec: the name of its shard."""
        return _sha256(asdict(self)).hex()


#: Columns of :func:`supercav.studies.sweep_report.sweep_status` (``tables/sweeps_status.csv``, notebook 09; the
#: claims read it as ``sweep_status``): declared here, beside the fingerprint that decides ``current``, because the
#: claims cannot import sweep_report without deepening the import graph (tests/test_layout.py).
SWEEP_STATUS = Columns(("sweep", "tasks", "done", "complete", "finished_utc", "current", "task_seconds_mean",
                        "task_seconds_sum"), table="sweeps_status")


@dataclass(frozen=True)
class SweepContext:
    """The scenario and vehicle files as text (a remote worker needs only the package)."""

    scenario_text: str
    vehicle_text: str
    scenario_file: str
    vehicle_file: str

    @functools.cached_property  # every task's key holds it: parse the two files once
    def fingerprint(self) -> str:
        """16 hex digits of the SHA-256 of the two files' parsed contents (canonical JSON of their
        TOML values): a comment or a layout change leaves it, and every shard key, as it was;
        any value a task could read changes it."""
        return _sha256(_sha256(_toml_values(self.scenario_text)) + _sha256(_toml_values(self.vehicle_text))).hex()[:16]


def _toml_values(text: str) -> bytes:
    """Canonical JSON of a TOML document's values: its comments and layout left out."""
    return json.dumps(tomllib.loads(text), sort_keys=True, separators=(",", ":"), default=str).encode()


@dataclass(frozen=True)
class Sweep:
    """A validated sweep file, expanded into its tasks (in a fixed order)."""

    name: str
    description: str
    task: str
    path: str
    seed: int
    tasks: tuple[TaskSpec, ...]
    context: SweepContext
    axes: tuple[str, ...]
    file_sha256: str




_HEAD = model("sweep_file", {"sweep": model("sweep", {
    "name": Annotated[Text, checked(Check(lambda v: v.replace("_", "").replace("-", "").isalnum(),
                                                   "letters, digits, '_' or '-'"))],
    "description": Text, "scenario_file": Text,
    "task": Annotated[str, checked(lambda v: None if v in TASKS else f"one of {', '.join(sorted(TASKS))}")],
    "seed": Annotated[int, Bound(ge=0)], "replicates": (Annotated[int, Bound(ge=1)], 1)}),
    "grid": (dict, None), "fixed": (dict, None)})


def _item(p: SweepParam) -> Any:
    kind = {"float": Number, "int": int, "str": str}[p.kind]
    return Annotated[kind, checked(p.check)] if p.check else kind


def _file_model(kind: TaskKind) -> type:
    """``[grid]`` entries ``{values = [...], unit, reason}``, ``[fixed]`` ``{value = ..., unit, reason}``."""
    def entry(p: SweepParam, listed: bool) -> type:
        values = Annotated[list[_item(p)], Bound(min_length=1),
                           checked(distinct())]
        return model(f"{p.name}_entry", {"values" if listed else "value": values if listed else _item(p),
                                         "reason": non_empty("a non-empty string saying why").type(str),
                                         **({"unit": Literal[p.unit]} if p.unit else {})})
    tables = {sec: (model(sec, {p.name: (entry(p, sec == "grid"), None) for p in kind.params}), None)
              for sec in ("grid", "fixed")}
    return model("sweep_file", {"sweep": dict, **tables})


def _validate(top: type, data: Any, where: str) -> Any:
    """``top.model_validate(data)``, or SweepSpecError ``where: [sec].key: expected ..., got ...``."""
    try:
        return top.model_validate(data)
    except ValidationError as exc:
        raise SweepSpecError(problem(exc, f"{where}:", top, data)) from None


def load_sweep(path: str | Path, root: str | Path | None = None) -> Sweep:
    """Read, validate and expand a sweep file (``scenario_file`` relative to ``root``, default the
    repository root); SweepSpecError, one line naming the file and the key, if it is invalid."""
    from supercav.paths import repo_root
    from supercav.vehicle.params import ParameterError, scenario_from_dict, vehicle_from_dict

    where, root, doc = str(path), repo_root() if root is None else Path(root), None
    def read(file: Path) -> str:  # a regular file, bounded in size (a FIFO or /dev/zero: refused)
        return read_regular_file(file).decode("utf-8")

    try:
        raw_bytes = read_regular_file(path)
        raw = load_toml(where, text=raw_bytes.decode("utf-8"))
        head = _validate(_HEAD, raw, where).sweep
        doc = _validate(_file_model(kind := TASKS[head.task]), raw, where)
        files = [head.scenario_file, read(root / head.scenario_file)]
        scenario = scenario_from_dict(load_toml(files[0], text=files[1]), where=files[0])
        files += [(vehicle := scenario.meta["vehicle_file"]), read(root / vehicle)]
        vehicle_from_dict(load_toml(vehicle, text=files[3]), where=vehicle)
    except SweepSpecError:
        raise
    except InputFileError as exc:  # names the file: the sweep file, its scenario or vehicle file
        raise SweepSpecError(f"{where}: {'sweep file' if doc is None else '[sweep].scenario_file'}: {exc}"
                             if not str(exc).startswith(where) else str(exc)) from None
    except ParameterError as exc:  # the scenario or vehicle file, named in the message
        raise SweepSpecError(f"{where}: [sweep].scenario_file: {exc}") from None
    except (OSError, ValueError) as exc:  # unreadable, not UTF-8, not TOML (the sweep file or an input)
        raise SweepSpecError(f"{where}: {'sweep file' if doc is None else '[sweep].scenario_file'}: expected "
                             f"a readable UTF-8 TOML file ({type(exc).__name__}: "
                             f"{str(exc).splitlines()[0] if str(exc) else ''})") from None
    context = SweepContext(files[1], files[3], files[0], files[2])
    grid, fixed = ({k: v for k, v in (table or ()) if v is not None} for table in (doc.grid, doc.fixed))
    if set(grid) & set(fixed):
        raise SweepSpecError(f"{where}: [fixed].{min(set(grid) & set(fixed))}: also in [grid]; "
                             "expected each parameter once")
    axes = [(p.name, grid[p.name].values if p.name in grid else [fixed[p.name].value] if p.name in fixed else
             [adapter(_item(p)).validate_python(p.default(scenario) if callable(p.default) else p.default)])
            for p in kind.params]  # the task kind's order, whatever the file's
    if (n_tasks := math.prod(len(v) for _, v in axes) * head.replicates) > MAX_TASKS:
        raise SweepSpecError(f"{where}: [grid]: expected at most {MAX_TASKS} tasks, got {n_tasks}")
    tasks = []
    for combo in itertools.product(*(v for _, v in axes)):
        params = dict(zip((n for n, _ in axes), combo))
        if problem := kind.check(params, scenario) if kind.check else None:
            sec = "grid" if problem[0] in grid else "fixed" if problem[0] in fixed else "sweep"
            raise SweepSpecError(f"{where}: [{sec}].{problem[0]}: {problem[1]} (at {params})")
        ident = [params.pop(k, "-") for k in ("variant", "method", "condition")]
        overrides = tuple(sorted(params.items()))
        for rep in range(head.replicates):  # the seed: a hash of the sweep seed and the task's identity
            seed = _sha256([int(head.seed), kind.name, *ident, rep, [list(kv) for kv in overrides]])
            seed = int.from_bytes(seed[:8], "big") >> 1
            tasks.append(TaskSpec(kind.name, *ident, rep, seed, overrides, context.fingerprint, kind.version))
    return Sweep(head.name, head.description, kind.name, where, head.seed, tuple(tasks),
                 context, tuple(raw.get("grid", {})), _sha256(raw_bytes).hex())


def task_seconds(spec: TaskSpec) -> float | None:
    """Upper estimate of one task (s): a trial ~ N^2, a decomposition ~ N^3, fitted generously on a
    loaded 2-core machine (N = 4000, 5000 trials: a design point is 6.8 h); None without a model."""
    if spec.task == "selftest":
        return float(spec.param("sleep_s"))
    try:
        n, trials = max(1, round(spec.param("horizon") / spec.param("dt"))), spec.param("n_trials")
    except KeyError:
        return None
    runs, decompositions = TASK_WORK.get(spec.task, (2, 3))
    return runs * trials * (5e-3 + 1.5e-7 * n ** 2) + decompositions * (1e-3 + 2e-9 * n ** 3)


def estimate(sweep: Sweep, workers: int = 0) -> tuple[str, str | None]:
    """The estimate on ``workers`` workers as one line, and why it needs ``--allow-long`` (or None)."""
    def _duration(s: float) -> str:
        return f"{s:.3g} s" if s < 120 else f"{s / 60:.3g} min" if s < 7200 else f"{s / 3600:.3g} h"
    secs = [task_seconds(spec) for spec in sweep.tasks]
    known = [s for s in secs if s is not None]
    total, longest = sum(known), max(known, default=0.0)
    text = (f"{len(sweep.tasks)} tasks, at most about {_duration(total)} of task time in all"
            + (f", about {_duration(total / workers)} on {workers} workers" if workers > 1 else "")
            + f"; longest task {_duration(longest)}"
            + (f"; {len(secs) - len(known)} task(s) without a cost model not counted" if None in secs else "")
            + " (upper estimate)")
    for value, limit, what in ((longest, MAX_TASK_ESTIMATED_S, "one task is estimated at {}"),
                               (total, MAX_SWEEP_ESTIMATED_S, "the tasks are estimated at {} in all")):
        if value > limit:
            return text, f"{what.format(_duration(value))}, above {_duration(limit)}"
    return text, None
