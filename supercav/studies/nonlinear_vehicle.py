"""The studies of notebook 08: the ILC on the nonlinear vehicle under noise, IC error and limits.

Each study runs ILC methods on :class:`supercav.vehicle.nonlinear.NonlinearLoopPlant` (the true
plant) with a model for the update: ``lti`` (model (a), the lifted model at trim of the
variant), ``ltv`` (model (b), re-linearised along the previous trial every k trials) or
``none`` (model (c), the model-free gradient ILC with one probe experiment per trial).
Results go into one long table (:data:`LONG_COLUMNS`), from which the floors and the
beyond-the-paper claims (:mod:`supercav.studies.claims.nonlinear`) are computed.
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pandas as pd

from supercav.report.tables import Columns, bound_rounding, digits_fixed, ratios_above, significant, trimmed_above
from supercav.studies.experiments import adaptive_from_scenario
from supercav.ilc.constrained import ClippedILC, ConstrainedNormOptimalILC, RateConstrainedNormOptimalILC
from supercav.ilc.peers import ModelFreeGradientILC, NormOptimalILC, QFilteredILC, estimate_plant_gain
from supercav.ilc.trials import TrialResult, run_trials_batch
from supercav.vehicle.nonlinear import (InputLimits, LTVRelinearization, NonlinearLoopPlant, simulate_loop,
                                       yaw_lifted_plant)
from supercav.vehicle.scenario import build_vehicle_ilc

__all__ = ["NONLINEAR_SUMMARY", "NONLINEAR_FIN_LQR",
    "LONG_COLUMNS", "METHODS", "MODELS", "check_study_parameters", "setups_at", "RunSpec",
    "run_specs", "long_rows", "floor_summary", "NONLINEAR_ROUNDING", "NPZ_DIGITS",
    "VALIDITY_GAP_DIGITS", "U_PEAK_DIGITS", "yaw_check_text", "nominal_npz_arrays", "peak_state", "true_floors", "fin_lqr_rows",
]

#: Columns of reports/tables/nonlinear_trials.csv, in order (issue 12).
LONG_COLUMNS = ("variant", "method", "model", "condition", "level", "seed", "trial",
                "error_norm", "error_norm_below", "u_peak_rad", "saturated_fraction", "diverged")
METHODS = ("proposed", "norm-optimal", "model-free gradient", "constrained norm-optimal",
           "proposed (clipped)", "norm-optimal (clipped)", "constrained norm-optimal (box + rate, QP)")
MODELS = ("lti", "ltv", "none")
#: Relative size (of ||e_0||) at or below which an error norm of a nonlinear run is rounding noise:
#: ten times :data:`supercav.report.tables.ROUNDING_BOUND`: a norm-optimal run on the nonlinear loop
#: converges to noise up to about 2e-13 ||e_0|| (measured: 2.1e-14 at ||e_0|| = 0.134 rad/s).
NONLINEAR_ROUNDING = 1e-12
#: Significant digits of ``relative_gap_to_lifted`` (``nonlinear_validity``): the gap is the norm of a
#: difference of two near-equal error vectors, and OpenBLAS's Haswell and Sandybridge kernels gave
#: values differing by 2.4e-11 relative (docs/reproducibility.md).
VALIDITY_GAP_DIGITS = digits_fixed(2.4e-11)
#: Significant digits of the input peaks ``u_peak_rad`` (``nonlinear_trials``, ``nonlinear_summary``):
#: the kernels move the inputs by up to 5e-15 of their peak (measured, Haswell against Sandybridge),
#: and the trial table holds about 4e3 peaks, so the margin is 1e5 rather than 100.
U_PEAK_DIGITS = digits_fixed(5e-15, margin=1e5)


def _bad(name: str, expected: str, value) -> ValueError:
    return ValueError(f"parameter {name!r}: expected {expected}, got {value!r}")


def check_study_parameters(*, noise_sigmas, q_cutoff_hz, dt, relinearize_every, limits=None) -> None:
    """Raise ValueError naming the parameter for values no study can run with.

    Negative or non-finite noise levels, a Q-filter cutoff at or above the Nyquist frequency
    1/(2 dt), limits <= 0, a re-linearisation interval < 1.
    """
    for s in noise_sigmas:
        if isinstance(s, bool) or not isinstance(s, (int, float)) or not math.isfinite(s) or s < 0:
            raise _bad("noise_sigmas", "finite numbers >= 0 (rad/s)", noise_sigmas)
    nyq = 0.5 / dt
    if isinstance(q_cutoff_hz, bool) or not isinstance(q_cutoff_hz, (int, float)) or not (
            math.isfinite(q_cutoff_hz) and 0 < q_cutoff_hz < nyq):
        raise _bad("q_cutoff_hz", f"a cutoff in (0, {nyq:g}) Hz, below the Nyquist frequency "
                                  f"1/(2 dt) of dt = {dt:g} s", q_cutoff_hz)
    if isinstance(relinearize_every, bool) or not isinstance(relinearize_every, int) or relinearize_every < 1:
        raise _bad("relinearize_every", "an integer >= 1 (trials)", relinearize_every)
    if limits is not None:
        for name in ("delta_c_max", "delta_c_rate_max"):
            v = limits[name]
            if not (math.isfinite(v) and v > 0):
                raise _bad(name, "a limit > 0", v)


def setups_at(vehicle, scenario, variants, amplitude: float) -> dict:
    """The linear scenario of each variant with the command amplitude replaced."""
    sc = dataclasses.replace(scenario, command={**scenario.command, "amplitude": float(amplitude)})
    return {v: build_vehicle_ilc(vehicle, v, sc) for v in variants}


@dataclasses.dataclass
class RunSpec:
    """One ILC run of a study: labels, how to build its method, and its plant member."""

    variant: str
    method: str
    model: str
    condition: str
    level: float
    seed: int
    noise_sigma: float = 0.0
    x0_sigma: tuple = (0.0, 0.0)
    q_filter: bool = False


def _method(spec: RunSpec, setup, ilc: dict, *, w_scale: float, r_weight: float, q_cutoff_hz: float,
            gain: float | None, limits: InputLimits | None, trim_dc: float):
    if spec.method == "proposed":
        alg = adaptive_from_scenario(setup, ilc, w=ilc["w"] * w_scale, name="proposed",
                                     implementation="literal" if spec.model == "ltv" else "auto")
    elif spec.method == "norm-optimal":
        alg = NormOptimalILC(r_weight=r_weight, name="norm-optimal")
    elif spec.method == "model-free gradient":
        alg = ModelFreeGradientILC(beta=1.0 / gain ** 2, gamma=1.0 / gain, name="model-free gradient")
    elif spec.method == "constrained norm-optimal":
        alg = ConstrainedNormOptimalILC(r_weight, lower=-limits.delta_c_max, upper=limits.delta_c_max,
                                        offset=trim_dc, name="constrained norm-optimal")
    elif spec.method == "constrained norm-optimal (box + rate, QP)":
        alg = RateConstrainedNormOptimalILC(r_weight, lower=-limits.delta_c_max, upper=limits.delta_c_max,
                                            rate_max=limits.rate_max, dt=setup.dt, offset=trim_dc, name=spec.method)
    elif spec.method in ("proposed (clipped)", "norm-optimal (clipped)"):
        inner = _method(dataclasses.replace(spec, method=spec.method.split(" (")[0], q_filter=False), setup, ilc,
                        w_scale=w_scale, r_weight=r_weight, q_cutoff_hz=q_cutoff_hz, gain=gain, limits=limits,
                        trim_dc=trim_dc)
        alg = ClippedILC(inner, lower=-limits.delta_c_max, upper=limits.delta_c_max, offset=trim_dc)
        alg.name = spec.method
    else:
        raise ValueError(f"unknown method {spec.method!r}; expected one of {METHODS}")
    if spec.q_filter:
        alg = QFilteredILC(alg, q_cutoff_hz, setup.dt)
    return alg


def run_specs(specs: list[RunSpec], setups: dict, ilc: dict, n_trials: int, *, w_scale: float = 1.0,
              r_weight: float, q_cutoff_hz: float, relinearize_every: int, alpha_bound: float,
              limits: InputLimits | None = None, key_base: int = 0) -> list[tuple[RunSpec, TrialResult, int]]:
    """Run the specs, batched on one nonlinear plant per variant (the ``ltv`` runs, whose
    model update is shared by a batch, on a plant of their own): one simulation per trial
    for all runs of a batch. Each run's draws come from its own key, so a run's result does
    not depend on the batch it is part of.

    Returns (spec, result, extra experiments) per spec, where the extra experiments are
    those spent before the run (the model-free method's gain estimate, shared by its runs of
    one batch and counted for each).
    """
    out = []
    groups: dict = {}
    for i, spec in enumerate(specs):
        groups.setdefault((spec.variant, "ltv" if spec.model == "ltv" else "fixed"), []).append((i, spec))
    results: dict = {}
    for (variant, model), members in groups.items():
        setup = setups[variant]
        keys = [(key_base, i, s.seed) for i, s in members]
        plant = NonlinearLoopPlant(setup, noise_sigma=[s.noise_sigma for _, s in members],
                                   x0_sigma=[s.x0_sigma for _, s in members], limits=limits,
                                   alpha_bound=alpha_bound, keys=keys, record=True)
        gain, gain_experiments = None, 0
        if any(s.method == "model-free gradient" for _, s in members):
            clean = NonlinearLoopPlant(setup, limits=limits, alpha_bound=alpha_bound, record=False)
            try:  # the gain from experiments on the (noise-free) vehicle
                gain, gain_experiments = estimate_plant_gain(clean, n_iter=6, seed=key_base)
            except FloatingPointError:
                gain = None
            if gain is None or not np.isfinite(gain) or gain <= 0:  # e.g. a diverging loop
                gain, gain_experiments = setup.H.norm2(), 0
        algs = [_method(s, setup, ilc, w_scale=w_scale, r_weight=r_weight, q_cutoff_hz=q_cutoff_hz,
                        gain=gain, limits=limits, trim_dc=plant.trim.delta_c) for _, s in members]
        update = LTVRelinearization(setup, relinearize_every) if model == "ltv" else None
        res = run_trials_batch(algs, plant, n_trials, stop_on_divergence=False, model_update=update)
        for (i, s), r in zip(members, res):
            results[i] = (s, r, gain_experiments if s.method == "model-free gradient" else 0)
    for i in range(len(specs)):
        out.append(results[i])
    return out


def long_rows(runs) -> pd.DataFrame:
    """The long table of issue 12 from :func:`run_specs` output (no NaN: diverged is a flag).

    An ``||e_j||`` at rounding level (at or below :data:`NONLINEAR_ROUNDING`
    ``||e_0||``: a run that converged to machine precision) is written as that bound in
    ``error_norm_below``, its ``error_norm`` empty; ``error_norm_below`` is empty elsewhere. The
    other norms keep only the significant digits above that bound
    (:func:`supercav.report.tables.trimmed_above`): the kernels' rounding moves ||e_j|| by about
    5e-16 ||e_0|| absolute (measured between OpenBLAS's Haswell and Sandybridge kernels), so the
    digits of a norm near the bound are noise even where its leading ones are not.
    """
    frames = []
    for spec, res, _ in runs:
        t = res.table
        n = len(t)
        diverged = np.zeros(n, dtype=bool)
        if res.diverged_at is not None:
            diverged[-1] = True
        en = t["error_norm"].to_numpy(dtype=float)
        noise = (en <= NONLINEAR_ROUNDING * en[0]) & (en != 0)
        frames.append(pd.DataFrame({
            "variant": spec.variant, "method": spec.method, "model": spec.model,
            "condition": spec.condition, "level": float(spec.level), "seed": int(spec.seed),
            "trial": t["trial"].to_numpy(),
            "error_norm": np.where(noise, np.nan, trimmed_above(en, NONLINEAR_ROUNDING * en[0])),
            "error_norm_below": np.where(noise, NONLINEAR_ROUNDING * en[0], np.nan),
            "u_peak_rad": significant(t["u_peak_rad"].to_numpy(dtype=float), U_PEAK_DIGITS),
            "saturated_fraction": t["saturated_fraction"].to_numpy(), "diverged": diverged,
        }))
    df = pd.concat(frames, ignore_index=True)[list(LONG_COLUMNS)]
    if (df[["u_peak_rad", "saturated_fraction"]].isna().any().any()
            or (df["error_norm"].isna() & df["error_norm_below"].isna()).any()):
        raise ValueError("NaN in the nonlinear trial table (a diverged trial must be flagged, "
                         "not written as NaN)")
    return df


#: Columns of ``tables/nonlinear_summary.csv`` (:func:`floor_summary`; claims B1-B6).
NONLINEAR_SUMMARY = Columns((
    "variant", "method", "model", "condition", "level", "seed", "trials", "diverged_at", "e_0", "e_final",
    "e_final_below", "floor", "floor_below", "noise_floor", "true_floor", "trial_reaching_floor", "monotone",
    "max_rise_ratio", "u_peak_rad", "saturated_fraction", "experiments"), table="nonlinear_summary")


def floor_summary(runs, N: int, tail: int = 10, within: float = 1.1, true: dict | None = None) -> pd.DataFrame:
    """Per run: e_0, final error, the floor and the trial reaching it, and experiments used.

    The floor is the mean ||e_j|| over the last ``tail`` trials; the trial reaching it is
    the first with ``||e_j|| <= within * floor``. ``noise_floor`` is sigma sqrt(N), the
    measured error of perfect tracking. ``experiments`` counts every plant experiment
    (trials, probes, the model-free gain estimate); ``monotone`` says whether ||e_j|| never
    rose by more than 1e-9 relative (or 1e-12 absolute) from one trial to the next.
    ``true_floor`` comes from ``true`` (:func:`true_floors`, by run index; NaN if absent).

    A run that converges to rounding level (||e_j|| <= :data:`NONLINEAR_ROUNDING`
    ||e_0||) ends in noise: its ``e_final`` and ``floor`` are written as that bound (``*_below``
    columns; the other values keep the digits above it), the trial reaching the floor is the first at
    that level, and ``max_rise_ratio`` is
    taken over the pairs of trials both above it (a ratio with a noise value is noise), each ratio
    to the digits its smaller norm keeps above the level (:func:`supercav.report.tables.ratios_above`).
    """
    rows = []
    for i, (spec, res, extra) in enumerate(runs):
        en = res.error_norms
        level = NONLINEAR_ROUNDING * en[0]
        floor = float(np.mean(en[-tail:])) if res.diverged_at is None else np.nan
        target = level if floor <= level else within * floor
        hit = np.nonzero(en <= target)[0] if np.isfinite(floor) else np.array([])
        rise = np.diff(en) - (1e-9 * en[:-1] + 1e-12)
        ratios = ratios_above(en, level)
        rows.append({
            "variant": spec.variant, "method": spec.method, "model": spec.model,
            "condition": spec.condition, "level": float(spec.level), "seed": int(spec.seed),
            "trials": int(len(en) - 1), "diverged_at": -1 if res.diverged_at is None else int(res.diverged_at),
            "e_0": float(en[0]), "e_final": float(en[-1]), "floor": floor,
            "noise_floor": float(spec.noise_sigma * np.sqrt(N)),
            "true_floor": float((true or {}).get(i, np.nan)),
            "trial_reaching_floor": int(hit[0]) if hit.size else -1,
            "monotone": bool(np.all(rise <= 0)) if res.diverged_at is None else False,
            "max_rise_ratio": float(np.max(ratios)) if ratios.size else np.nan,
            "u_peak_rad": significant(float(res.table["u_peak_rad"].iloc[-1]), U_PEAK_DIGITS),
            "saturated_fraction": float(res.table["saturated_fraction"].iloc[-1]),
            "experiments": int(res.experiments[-1] + extra),
        })
    return bound_rounding(pd.DataFrame(rows), ["e_final", "floor"], bound=NONLINEAR_ROUNDING, scale="e_0")


#: Significant digits (of each array's largest entry, :func:`supercav.report.tables.quantized`) of
#: ``reports/data/nonlinear_<variant>.npz``: the trajectories differ between OpenBLAS's Haswell and
#: Sandybridge kernels by up to 2.7e-15 of each array's largest entry; none of their 3010 entries flips at
#: 12 digits (measured).
NPZ_DIGITS = 12


def nominal_npz_arrays(setup, res: TrialResult, vehicle_file: str) -> dict:
    """Arrays of reports/data/nonlinear_<variant>.npz for the last trial of a run.

    ``t``, ``r_full`` on samples 0..M; ``x0`` the absolute initial state [alpha, q];
    ``delta_c``, ``delta_f`` the absolute deflections applied on each interval (M,);
    ``q`` the sampled pitch rate (M+1,) (NaN after a domain exit); ``dt``; ``l``;
    ``vehicle_file``.
    """
    tr = res.plant_info["trajectory"]
    return {"t": setup.t_full, "r_full": setup.r_full, "x0": tr["x0"], "delta_c": tr["delta_c"],
            "delta_f": tr["delta_f"], "q": tr["x"][:, 1], "dt": np.float64(setup.dt),
            "l": np.int64(setup.problem.l), "vehicle_file": np.str_(vehicle_file)}


def peak_state(setup, res: TrialResult) -> dict:
    """Peaks of |alpha|, |alpha_c| (rad) and |q| (rad/s) of the last trial of a run."""
    tr = res.plant_info["trajectory"]
    x = tr["x"]
    v = setup.vehicle
    ac = x[:-1, 0] + tr["delta_c"] - v.cavitator_arm / v.speed * x[:-1, 1]
    return {"alpha_peak_rad": float(np.nanmax(np.abs(x[:, 0]))),
            "alpha_c_peak_rad": float(np.nanmax(np.abs(ac))),
            "q_peak_rad_s": float(np.nanmax(np.abs(x[:, 1])))}


def validity_row(setup, res: TrialResult, small_angle_bound: float) -> dict:
    """How far the last trial of a run is into the nonlinearity.

    Peaks of |alpha|, |alpha_c|, |q| against the scenario's small-angle bound; the change of
    the cavitator normal-force slope, 3 k2 alpha_c^2 / |k3 - k1| (eq. (10) at delta_c = 0);
    and the relative gap between the nonlinear error and the lifted prediction for the same
    input, ||e_nl - e_lifted|| / ||r|| (to :data:`VALIDITY_GAP_DIGITS` significant digits).
    """
    v = setup.vehicle
    p = peak_state(setup, res)
    u = res.u[-1]
    gap = np.linalg.norm(res.e[-1] - setup.problem.error(u)) / np.linalg.norm(setup.problem.r)
    return {"variant": setup.variant, "amplitude_rad_s": float(np.max(np.abs(setup.r_full))), **p,
            "small_angle_bound_rad": float(small_angle_bound),
            "inside_bound": bool(p["alpha_peak_rad"] <= small_angle_bound
                                 and p["alpha_c_peak_rad"] <= small_angle_bound),
            "cavitator_slope_change": float(3 * v.k2 * p["alpha_c_peak_rad"] ** 2 / abs(v.k3 - v.k1)),
            # the norm of a difference of near-equal vectors: to the digits the kernels fix
            "relative_gap_to_lifted": significant(float(gap), VALIDITY_GAP_DIGITS)}


def yaw_check_text(setup, bound: float = 1e-13, digits: int = 6) -> str:
    """The yaw channel against the pitch one (the sign map), as notebook 08 prints it.

    The yaw lifted H (built independently, :func:`supercav.vehicle.nonlinear.yaw_lifted_plant`) equals
    the pitch one up to rounding: ``max |H_yaw - H_pitch|`` is written as the bound ``bound max |H|``
    it is checked against (ValueError if it exceeds it), not as one CPU's digits of the noise; the
    gains K_yaw and K_pitch (= -K_yaw S, S = diag(1, -1)) to ``digits`` significant digits.
    """
    H_yaw, K_yaw = yaw_lifted_plant(setup)
    Hp = setup.H.dense()
    scale = float(np.max(np.abs(Hp)))
    if not float(np.max(np.abs(H_yaw.dense() - Hp))) <= bound * scale:
        raise ValueError(f"yaw lifted H differs from the pitch one by more than {bound:g} max |H|")
    gains = lambda K: "[" + ", ".join(f"{k:.{digits}g}" for k in np.ravel(K)) + "]"  # noqa: E731
    return (f"max |H_yaw - H_pitch| <= {bound:g} max |H| (max |H| = {scale:.{digits}g}); "
            f"K_yaw = {gains(K_yaw)}, K_pitch = {gains(setup.fin.K)}")


def true_floors(runs, setups: dict, tail: int = 10, conditions=("noise", "noise_qfilter")) -> dict:
    """Per run index: the true floor, mean ||r - q|| over the last ``tail`` trials when each
    trial's learnt input is replayed on the noise-free loop (trim initial state, no limits).

    The measured error of a noisy run includes the noise of that experiment, so its floor is
    at least about sigma sqrt(N) by construction; the true floor is what the learnt input
    does. Runs of other conditions, and diverged runs, get NaN. The replays of one variant
    are simulated in one batch.
    """
    out = {i: float("nan") for i in range(len(runs))}
    by_variant: dict = {}
    for i, (spec, res, _) in enumerate(runs):
        if spec.condition in conditions and res.diverged_at is None:
            by_variant.setdefault(spec.variant, []).append((i, np.vstack(res.u[-tail:])))
    for variant, items in by_variant.items():
        setup = setups[variant]
        sim = simulate_loop(setup, np.vstack([U for _, U in items]))
        l, N = setup.problem.l, setup.problem.N
        norms = np.linalg.norm(setup.r_full[l:l + N][None, :] - sim["x"][:, l:l + N, 1], axis=1)
        k = 0
        for i, U in items:
            out[i] = float(np.mean(norms[k:k + U.shape[0]]))
            k += U.shape[0]
    return out


def _moduli_text(z) -> str:
    return "{" + ", ".join(f"{m:.4g}" for m in sorted(np.abs(z))) + "}"


#: Columns of ``tables/nonlinear_fin_lqr.csv`` (:func:`fin_lqr_rows`; claim B0).
NONLINEAR_FIN_LQR = Columns((
    "variant", "K_alpha", "K_q", "closed_loop_moduli", "closed_loop_max_modulus", "closed_loop_growth_rate",
    "open_loop_poles", "design_moduli", "trial0_exit_sample", "trial0_exit_time_s"), table="nonlinear_fin_lqr")


def fin_lqr_rows(setups: dict, alpha_bound: float) -> pd.DataFrame:
    """Row B0: each variant's fin LQR gain on the true Jacobian (the nonlinear model at trim).

    The gain K of the variant's linear scenario (designed on its own linearisation: for
    ``paper`` eqs. (27)-(28)) closes the loop on the ZOH discretisation of the consistent
    Jacobian; the table gives the closed-loop pole moduli and the growth rate ln(max |z|) / dt,
    the open-loop poles of the Jacobian (continuous), the moduli on the design model, and the
    sample at which trial 0 of the nonlinear loop (no ILC input) leaves the domain.
    """
    import control

    from supercav.vehicle.model import jacobian_consistent, trim

    rows = []
    for v, s in setups.items():
        veh = s.vehicle
        tp = trim(veh)
        A, B = jacobian_consistent(veh, tp)
        sysd = control.c2d(control.ss(A, B, [[0.0, 1.0]], np.zeros((1, 2))), s.dt, method="zoh")
        Ad, Bd = np.asarray(sysd.A), np.asarray(sysd.B)
        K = np.asarray(s.fin.K, dtype=float).reshape(1, 2)
        z_true = np.linalg.eigvals(Ad - Bd[:, [1]] @ K)
        Ad_m, Bd_m = np.asarray(s.sysd.A), np.asarray(s.sysd.B)
        z_model = np.linalg.eigvals(Ad_m - Bd_m[:, [1]] @ K)
        sim = simulate_loop(s, np.zeros((1, s.problem.N)), alpha_bound=alpha_bound)
        exit_k = int(sim["exit_sample"][0])
        rows.append({"variant": v, "K_alpha": float(K[0, 0]), "K_q": float(K[0, 1]),
                     "closed_loop_moduli": _moduli_text(z_true),
                     "closed_loop_max_modulus": float(np.abs(z_true).max()),
                     "closed_loop_growth_rate": float(np.log(np.abs(z_true).max()) / s.dt),
                     "open_loop_poles": " ".join(f"{p:.4g}" for p in sorted(np.linalg.eigvals(A), key=lambda c: (c.real, c.imag))),
                     "design_moduli": _moduli_text(z_model),
                     "trial0_exit_sample": exit_k,
                     "trial0_exit_time_s": float(exit_k * s.dt) if exit_k >= 0 else float("nan")})
    return NONLINEAR_FIN_LQR.frame(rows)
