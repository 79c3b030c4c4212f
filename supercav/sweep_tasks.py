"""Task functions of the sweeps (:mod:`supercav.sweep`): pure functions ``(spec, context) -> rows``.

Each task kind reads its parameters from the :class:`~supercav.sweep.TaskSpec`, the scenario
and vehicle from the :class:`~supercav.sweep.SweepContext` (text, parsed once per process),
and returns a list of row dicts of plain scalars. Randomness comes only from ``spec.seed``.

Task kinds:

``design_point``
    One point of the design map (fin LQR weights q_alpha, q_pitch_rate, r_fin; dt; horizon):
    definiteness of H + H^T, classical POILC (final ratio, stall) and adaptive POILC (final
    ratio, monotone), perfect model.
``case2_draw``
    One Case-2 uncertainty draw: the entries of the continuous A, B, C perturbed by
    1 + U(-spread, spread) (eq. (57)), the fin LQR kept nominal; the true lifted plant is then
    lower-triangular Toeplitz, so Delta = H_true H^-1 - I is causal (LTI). ||Delta||_2,
    monotonicity and the final ratio of the method run on the true plant with the nominal
    model.
``prop1_shift``
    Proposition 1 counterexample search over shifts: Delta = sign * level * S^k (S the
    one-sample delay), i.e. a true plant (1 + c z^-k) H, causal, ||Delta||_2 = level exactly;
    rises of ||e_j|| and violations of eq. (60).
``selftest``
    No model: returns its replicate and a seeded draw, optionally sleeps, and raises on
    purpose for one replicate. For checking a cluster set-up and the runner's failure path.
"""

from __future__ import annotations

import functools
import time
import tomllib

import numpy as np
import scipy.linalg

from .sweep import SweepParam, TaskKind, register_task

__all__ = ["design_point", "case2_draw", "prop1_shift", "selftest", "toeplitz_norm2",
           "causal_delta_column", "MAX_SWEEP_SAMPLES", "STALL_RATIO"]

#: Most samples horizon / dt a sweep task may use (dense N x N eigenvalues, an SVD per task).
MAX_SWEEP_SAMPLES = 4000
#: Default stall criterion of classical POILC: ||e_n|| / ||e_0|| above this after n trials.
STALL_RATIO = 0.1
VARIANTS = ("paper", "consistent")
METHODS = ("adaptive", "classical")


# --------------------------------------------------------------------------------------
# inputs, parsed once per process
# --------------------------------------------------------------------------------------
@functools.lru_cache(maxsize=4)
def _inputs(scenario_text: str, vehicle_text: str, scenario_file: str, vehicle_file: str):
    from .params import scenario_from_dict, vehicle_from_dict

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
    from .scenario import build_vehicle_ilc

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
def _choice(*allowed):
    def check(v):
        return None if v in allowed else "one of " + ", ".join(repr(a) for a in allowed)
    return check


def _positive(v):
    return None if v > 0 else "a value > 0"


def _non_negative(v):
    return None if v >= 0 else "a value >= 0"


def _int_range(lo, hi):
    def check(v):
        return None if lo <= v <= hi else f"an integer in [{lo}, {hi}]"
    return check


def _open_unit(v):
    return None if 0 < v < 1 else "a value in (0, 1)"


def _level(v):
    return None if 0 < v <= 10 else "a value in (0, 10]"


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
        SweepParam("variant", "str", None, "paper", _choice(*VARIANTS), "model variant"),
        SweepParam("q_alpha", "float", "1/rad^2", lambda s: s.fin_lqr["q_alpha"], _non_negative,
                   "fin LQR weight on alpha"),
        SweepParam("q_pitch_rate", "float", "s^2/rad^2", lambda s: s.fin_lqr["q_pitch_rate"],
                   _non_negative, "fin LQR weight on q"),
        SweepParam("r_fin", "float", "1/rad^2", lambda s: s.fin_lqr["r_fin"], _positive,
                   "fin LQR weight on the fin"),
        SweepParam("dt", "float", "s", lambda s: s.sampling["dt"], _positive, "sample time"),
        SweepParam("horizon", "float", "s", lambda s: s.sampling["horizon"], _positive, "trial length"),
        SweepParam("n_trials", "int", None, n_trials_default, _int_range(1, 5000), "ILC trials per run"),
    )


# --------------------------------------------------------------------------------------
# helpers
# --------------------------------------------------------------------------------------
def _method(name: str, setup, ilc: dict):
    from .experiments import adaptive_from_scenario
    from .ilc import ClassicalPOILC

    if name == "classical":
        return ClassicalPOILC(w=ilc["w"])
    return adaptive_from_scenario(setup, ilc)


def _norm_stats(en: np.ndarray) -> dict:
    """Ratios of a run's ||e_j||: rises (> 1 + 1e-12 relative), worst and final ratio."""
    ratios = en[1:] / en[:-1] if en.size > 1 else np.array([np.nan])
    rises = np.nonzero(ratios > 1 + 1e-12)[0]
    return {"n_rises": int(rises.size), "first_rise": int(rises[0] + 1) if rises.size else -1,
            "monotone": bool(rises.size == 0), "worst_ratio": float(np.max(ratios)),
            "final_ratio": float(en[-1] / en[0]), "e0_norm": float(en[0])}


def causal_delta_column(h_true, h_model) -> np.ndarray:
    """First column of Delta = H_true H_model^-1 - I for lower-triangular Toeplitz H's.

    Lower-triangular Toeplitz matrices commute, so Delta = H_model^-1 (H_true - H_model) is
    lower-triangular Toeplitz too (causal, LTI), with first column
    H_model^-1 (h_true - h_model): one triangular solve, O(N^2).
    """
    h_true, h_model = np.asarray(h_true, float), np.asarray(h_model, float)
    H = scipy.linalg.toeplitz(h_model, np.zeros_like(h_model))
    return scipy.linalg.solve_triangular(H, h_true - h_model, lower=True)


def toeplitz_norm2(column, dense_max_n: int = 600) -> float:
    """Spectral norm of the lower-triangular Toeplitz matrix T with this first column.

    Up to ``dense_max_n`` the largest dense singular value (``scipy.linalg.svdvals``); above,
    the square root of the largest eigenvalue of T^T T, formed in O(N^2) by
    :func:`supercav.fast.toeplitz_gram` and taken alone by ``scipy.linalg.eigh``
    (``subset_by_index``): about 3 times faster than the SVD at N = 2000, and as accurate
    for the largest singular value (tests compare both with ``numpy.linalg.norm(., 2)``).
    ARPACK is not used: the top singular values of a Toeplitz matrix cluster near the peak
    of its symbol, and it then fails to converge.
    """
    from .fast import ToeplitzOperator, toeplitz_gram

    c = np.asarray(column, dtype=float)
    N = c.size
    if N <= dense_max_n:
        return float(scipy.linalg.svdvals(ToeplitzOperator(c).dense())[0])
    lam = scipy.linalg.eigh(toeplitz_gram(c), eigvals_only=True, subset_by_index=[N - 1, N - 1],
                            driver="evr")
    return float(np.sqrt(max(lam[0], 0.0)))


# --------------------------------------------------------------------------------------
# design_point
# --------------------------------------------------------------------------------------
def design_point(spec, context) -> list[dict]:
    """Definiteness, classical stall and adaptive convergence at one design point."""
    from .ilc import run_trials
    from .scenario import definiteness

    setup = _setup(spec, context)
    _, scenario = _load(context)
    ilc = dict(scenario.ilc)
    n = spec.param("n_trials")
    d = definiteness(setup.H)
    cls = run_trials(_method("classical", setup, ilc), setup.problem, n, stop_on_divergence=False)
    ada = run_trials(_method("adaptive", setup, ilc), setup.problem, n, stop_on_divergence=False)
    c, a = _norm_stats(cls.error_norms), _norm_stats(ada.error_norms)
    stall = spec.param("stall_ratio")
    return [{"N": setup.H.N, "eig_min": d["eig_min"], "eig_max": d["eig_max"],
             "n_positive": d["n_positive"], "indefinite": d["verdict"] == "indefinite",
             "classical_final_ratio": c["final_ratio"], "classical_stalls": c["final_ratio"] > stall,
             "classical_monotone": c["monotone"], "adaptive_final_ratio": a["final_ratio"],
             "adaptive_monotone": a["monotone"], "adaptive_worst_ratio": a["worst_ratio"],
             "e0_norm": c["e0_norm"],
             "diverged": cls.diverged_at is not None or ada.diverged_at is not None}]


register_task(TaskKind(
    "design_point", design_point,
    _design_params(lambda s: s.ilc["n_trials"]) + (
        SweepParam("stall_ratio", "float", "-", STALL_RATIO, _open_unit,
                   "classical POILC stalls when ||e_n|| / ||e_0|| exceeds this after n trials"),),
    version=1, check=_sampling_check,
    doc="design map point: H + H^T definiteness, classical stall, adaptive final ratio"))


# --------------------------------------------------------------------------------------
# case2_draw
# --------------------------------------------------------------------------------------
def case2_draw(spec, context) -> list[dict]:
    """One seeded parameter-perturbation draw: ||Delta||, monotonicity, final ratio."""
    from .experiments import perturb_matrices
    from .ilc import run_trials
    from .lifted import ILCProblem, LiftedPlant
    from .model import linearize, trim
    from .scenario import build_vehicle_ilc

    vehicle, scenario = _load(context)
    ilc = dict(scenario.ilc)
    nominal = _setup(spec, context)
    p = spec.param
    rng = np.random.default_rng(spec.seed)
    lin = linearize(vehicle, spec.variant, trim(vehicle))
    mats = perturb_matrices(lin.A, lin.B, lin.C, p("spread"), rng)  # eq. (57)
    true = build_vehicle_ilc(vehicle, spec.variant, scenario, dt=p("dt"), horizon=p("horizon"),
                             q_alpha=p("q_alpha"), q_pitch_rate=p("q_pitch_rate"),
                             r_fin=p("r_fin"), matrices=mats)
    if true.problem.l != nominal.problem.l:
        raise ValueError(f"perturbed plant has relative degree {true.problem.l}, nominal "
                         f"{nominal.problem.l}")
    delta_col = causal_delta_column(true.H.h_column, nominal.H.h_column)
    delta_norm = toeplitz_norm2(delta_col)
    res = run_trials(_method(spec.method, nominal, ilc), true.problem, p("n_trials"),
                     model=nominal.H, stop_on_divergence=False)
    st = _norm_stats(res.error_norms)
    return [{"N": nominal.H.N, "delta_norm": delta_norm, "causal": True,
             "delta_below_bound_small": delta_norm < scenario.uncertainty["bound_small"],
             "delta_below_one": delta_norm < 1.0, **st,
             "diverged_at": -1 if res.diverged_at is None else int(res.diverged_at)}]


register_task(TaskKind(
    "case2_draw", case2_draw,
    _design_params(lambda s: s.uncertainty["n_trials_small"]) + (
        SweepParam("method", "str", None, "adaptive", _choice(*METHODS), "ILC method"),
        SweepParam("condition", "str", None, "parameters", _choice("parameters"),
                   "uncertainty family: 'parameters' = entries of A, B, C (eq. (57))"),
        SweepParam("spread", "float", "-", lambda s: s.uncertainty["relative_spread"], _open_unit,
                   "relative spread of the entries"),),
    version=1, check=_sampling_check,
    doc="Case 2 draw: causal parameter uncertainty, ||Delta||, monotonicity, final ratio"))


# --------------------------------------------------------------------------------------
# prop1_shift
# --------------------------------------------------------------------------------------
def prop1_shift(spec, context) -> list[dict]:
    """Proposition 1 under Delta = sign * level * S^k: rises of ||e_j||, eq. (60) violations."""
    from .experiments import proposition1_check
    from .ilc import run_trials
    from .lifted import ILCProblem, LiftedPlant

    _, scenario = _load(context)
    ilc = dict(scenario.ilc)
    nominal = _setup(spec, context)
    p = spec.param
    k, c = p("shift"), p("sign") * p("level")
    h = nominal.H.h_column
    h_true = h + c * np.concatenate([np.zeros(k), h[:-k]])  # (1 + c z^-k) H: causal
    prob = nominal.problem
    true = ILCProblem(plant=LiftedPlant(h_column=h_true, l=prob.l), r=prob.r, d=prob.d, l=prob.l,
                      dt=prob.dt, t=prob.t)
    res = run_trials(_method(spec.method, nominal, ilc), true, p("n_trials"), model=nominal.H,
                     stop_on_divergence=False)
    st = _norm_stats(res.error_norms)
    row = {"N": nominal.H.N, "delta_norm": abs(c), "causal": True, **st,
           "diverged_at": -1 if res.diverged_at is None else int(res.diverged_at)}
    if spec.method == "adaptive":
        chk = proposition1_check(res, ilc["w"], abs(c))
        row["eq60_violations"] = int((~chk["bound_holds"].astype(bool)).sum())
    else:
        row["eq60_violations"] = -1  # eq. (60) is a statement about the adaptive method
    return [row]


register_task(TaskKind(
    "prop1_shift", prop1_shift,
    _design_params(lambda s: s.uncertainty["n_trials_small"]) + (
        SweepParam("method", "str", None, "adaptive", _choice(*METHODS), "ILC method"),
        SweepParam("condition", "str", None, "shift", _choice("shift"), "uncertainty family"),
        SweepParam("shift", "int", None, 1, _int_range(1, MAX_SWEEP_SAMPLES), "delay k of S^k (samples)"),
        SweepParam("sign", "int", None, 1, _choice(-1, 1), "sign of c in Delta = c S^k"),
        SweepParam("level", "float", "-", 0.5, _level, "||Delta||_2 = |c|"),),
    version=1, check=_sampling_check,
    doc="Proposition 1 search over Delta = c S^k"))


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
