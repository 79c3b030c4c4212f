"""Helpers of the paper's Section 3 notebooks (02_ilc_channel, 03_gi_solver).

Section 3 / 3.1 (notebook 02): sign-definiteness of H + H^T on the vehicle's ILC channel,
classical against adaptive POILC and the peer ILC methods, and the Rayleigh quotient
``e^T (H + H^T) e / ||e||^2`` that goes to 0 where classical POILC stalls.

Section 3.2 (notebook 03): the gradient-iterative (GI) solver of ``A X + X^T B = F``
(eq. 54) and its Lyapunov case ``H P + P^T H^T = Q_d`` (eq. 52): step-size sweep against
the bound of eq. (56), exact / minimum-norm / non-unique solutions, the general form with
``A != B^T`` and the effect of the initial iterate ``P_0``.

Everything here is a pure function of its arguments; the figures of notebooks 02 and 03 are in
:mod:`supercav.report.plots`.
"""

from __future__ import annotations

import numpy as np
import pandas as pd

from supercav.report.tables import Columns, ROUNDING_BOUND, bound_rounding, digits_fixed, significant
from supercav.studies.experiments import adaptive_from_scenario, convergence_summary
from supercav.ilc.gi import (
    exact_lyapunov_solution,
    gi_lyapunov_bound,
    gi_lyapunov_solve,
    gi_solve,
    gi_step_bound,
    relative_lyapunov_residual,
    solve_ax_xtb_kron,
    ax_xtb_kron_matrix,
)
from supercav.ilc.base import ILCAlgorithm
from supercav.ilc.peers import ArimotoPType, GradientILC, ModelInverseILC, NormOptimalILC
from supercav.ilc.poilc import ClassicalPOILC
from supercav.ilc.trials import TrialResult, run_trials
from supercav.ilc.lifted import ILCProblem, LiftedPlant
from supercav.ilc.stall import run_stall

__all__ = ["DESIGN", "DEFINITENESS_HORIZON", "GRADIENT_CONDITIONING", "METHOD_COMPARISON", "GI_MU_SWEEP", "GI_EXACT_COMPARISON", "GI_P0_EFFECT", 
    "dense", "definiteness_rows", "definiteness_vs_horizon", "mark_chosen", "describe_map", "arimoto_gain",
    "comparison_methods", "gradient_methods", "gradient_conditioning", "run_comparison", "worst_ratio_above_floor", "ratio_digits", "resolved_worst_ratio", "at_floor", "comparison_table", "sym_rayleigh",
    "rayleigh_by_error_trial", "random_skew", "random_well_conditioned", "min_norm_certificate",
    "mu_sweep", "lyapunov_exact_checks", "small_case_checks", "general_form_checks",
    "bound_identity", "p0_gi_comparison", "first_update_diagnostics", "cosine",
]


def dense(H) -> np.ndarray:
    """``H`` as a dense float array (accepts a :class:`LiftedPlant`)."""
    return H.dense() if isinstance(H, LiftedPlant) else np.asarray(H, dtype=float)


def cosine(a, b) -> float:
    """Cosine of the angle between two vectors (NaN if either is zero).

    Examples
    --------
    >>> cosine([1.0, 0.0], [2.0, 0.0])
    1.0
    """
    a, b = np.ravel(a).astype(float), np.ravel(b).astype(float)
    na, nb = np.linalg.norm(a), np.linalg.norm(b)
    if na == 0 or nb == 0:
        return float("nan")
    return float(a @ b / (na * nb))


# ======================================================================================
# notebook 02: definiteness of H + H^T
# ======================================================================================
def definiteness_rows(setups: dict, definiteness_fn) -> pd.DataFrame:
    """Table of the definiteness of H + H^T, one row per labelled set-up.

    Parameters
    ----------
    setups : dict
        ``{(variant, design): VehicleILC}``.
    definiteness_fn : callable
        :func:`supercav.vehicle.scenario.definiteness`.

    Returns
    -------
    DataFrame
        variant, design, q_pitch_rate, dt_s, N, eig_min, eig_max, n_positive, n_negative,
        verdict.
    """
    rows = []
    for (variant, design), s in setups.items():
        d = definiteness_fn(s.H)
        rows.append({"variant": variant, "design": design,
                     "q_pitch_rate": s.settings["q_pitch_rate"], "dt_s": s.settings["dt"],
                     "N": s.H.N, "eig_min": d["eig_min"], "eig_max": d["eig_max"],
                     "n_positive": d["n_positive"], "n_negative": d["n_negative"],
                     "verdict": d["verdict"]})
    return pd.DataFrame(rows)


def mark_chosen(df: pd.DataFrame, q_pitch_rate: float, dt: float) -> pd.DataFrame:
    """Copy of a definiteness map with a boolean ``chosen`` column for the scenario point.

    Examples
    --------
    >>> df = pd.DataFrame({"q_pitch_rate": [0.01, 1.0], "dt_s": [0.01, 0.01]})
    >>> mark_chosen(df, 0.01, 0.01)["chosen"].tolist()
    [True, False]
    """
    out = df.copy()
    out["chosen"] = np.isclose(out["q_pitch_rate"], q_pitch_rate) & np.isclose(out["dt_s"], dt)
    return out


#: Columns of ``tables/ilc_definiteness_horizon.csv`` (:func:`definiteness_vs_horizon`; errata P11, the regions of
#: C2, C2b).
DEFINITENESS_HORIZON = Columns((
    "variant", "horizon_s", "N", "eig_min", "eig_max", "n_positive", "verdict"), table="ilc_definiteness_horizon")


def definiteness_vs_horizon(build, definiteness_fn, variants, horizons, **build_kwargs) -> pd.DataFrame:
    """Definiteness of H + H^T against the trial length, one row per (variant, horizon).

    Parameters
    ----------
    build : callable
        ``build(variant, horizon=..., **build_kwargs) -> VehicleILC``, e.g.
        ``lambda v, **kw: build_vehicle_ilc(vehicle, v, scenario, **kw)``.
    definiteness_fn : callable
        :func:`supercav.vehicle.scenario.definiteness`.
    """
    rows = []
    for v in variants:
        for h in horizons:
            s = build(v, horizon=h, **build_kwargs)
            d = definiteness_fn(s.H)
            rows.append({"variant": v, "horizon_s": float(h), "N": s.H.N, "eig_min": d["eig_min"],
                         "eig_max": d["eig_max"], "n_positive": d["n_positive"], "verdict": d["verdict"]})
    return DEFINITENESS_HORIZON.frame(rows)


def describe_map(df: pd.DataFrame) -> pd.DataFrame:
    """Per-variant summary of a definiteness map.

    Returns one row per variant: grid points, how many are indefinite, the largest q weight
    that is indefinite at some dt, the smallest q weight that is definite at every dt, and the
    largest eigenvalue of H + H^T over the grid.
    """
    rows = []
    for variant, sub in df.groupby("variant", sort=False):
        indef = sub[sub["n_positive"] > 0]
        qs = np.sort(sub["q_pitch_rate"].unique())
        definite_all = [q for q in qs if (sub[sub["q_pitch_rate"] == q]["n_positive"] == 0).all()]
        rows.append({
            "variant": variant, "points": len(sub), "indefinite_points": len(indef),
            "max_positive_eigs": int(sub["n_positive"].max()),
            "largest_q_indefinite": float(indef["q_pitch_rate"].max()) if len(indef) else np.nan,
            "smallest_q_definite_at_all_dt": float(min(definite_all)) if definite_all else np.nan,
            "max_eig_over_grid": float(sub["eig_max"].max()),
        })
    return pd.DataFrame(rows)


# ======================================================================================
# notebook 02: design sensitivity of the classical POILC stall (claim C3; a stall is a fixed point,
# supercav.ilc.stall)
# ======================================================================================
#: Columns of ``tables/design_sensitivity.csv`` (issue 9; ``stall_trial`` added by issue 30).
DESIGN_COLUMNS = ("variant", "q_alpha", "q_pitch_rate", "r_fin", "dt", "n_positive", "classical_final_ratio",
                  "stalls", "stall_trial", "final_sym_rayleigh")
#: The same columns by name, for the readers (claims C2, C3, C3c): ``DESIGN.n_positive == "n_positive"``.
DESIGN = Columns(DESIGN_COLUMNS, table="design_sensitivity")
#: The Rayleigh quotient of a stalled run is rounding noise near 0: written rounded to this
#: absolute precision, so that a re-run cannot change it.
RAYLEIGH_DECIMALS = 12
#: Floor of the trial-to-trial ratios (relative to ||e_0||): a ratio ||e_(j+1)|| / ||e_j|| counts only
#: when both norms are above it, where rounding noise of ROUNDING_BOUND ||e_0|| in each norm moves
#: the ratio by at most 2e-3 relative; below it the ratios of a run at the noise floor are noise.
RATIO_FLOOR = 1e-10
#: Floor of the error-norm and Rayleigh-quotient figures (relative to ||e_0||, resp. to
#: max |lambda(H + H^T)|): values below it are drawn at it, over a grey band, not as one CPU's
#: rounding noise (a value just above ROUNDING_BOUND carries noise of its own size, which moves
#: the drawn line by a fraction of a pixel from one CPU's kernels to another's).
FIGURE_FLOOR = 1e-10
#: Significant digits of ``ilc_gradient_conditioning``'s slowest mode, measured and predicted
#: (Haswell against Sandybridge kernels: 4.1e-8 and, from the line search's steps, 1.0e-11
#: relative; digits_fixed with a margin of 100) and of its final ratios (2.2e-10 relative),
#: docs/reproducibility.md.
SLOWEST_MODE_DIGITS = digits_fixed(4.1e-8)
GRADIENT_FINAL_RATIO_DIGITS = digits_fixed(2.2e-10)


def design_point(vehicle, scenario, variant: str, q_alpha: float, q_pitch_rate: float, r_fin: float,
                 dt: float, horizon: float | None = None, n_trials: int = 200, w: float | None = None,
                 n_positive: int | None = None) -> dict:
    """Classical POILC at one fin design: definiteness of H + H^T and whether it stalls (pure).

    Parameters
    ----------
    vehicle : VehicleParams
    scenario : ScenarioParams
        Command and horizon (``horizon`` overrides); w from ``[ilc]`` unless given.
    variant : {"paper", "consistent"}
    q_alpha, q_pitch_rate, r_fin : float
        Fin LQR weights.
    dt : float
        Sample time (s).
    n_trials : int
        Classical POILC trials (FFT fast path).
    n_positive : int, optional
        Positive eigenvalues of H + H^T if already known (e.g. from the definiteness map);
        computed otherwise.

    Returns
    -------
    dict
        The :data:`DESIGN_COLUMNS`. ``stalls`` and ``stall_trial`` are the fixed-point test of
        :func:`supercav.ilc.stall.run_stall` (the first trial j whose normalised first-order
        decrease is at rounding level with ||e|| unchanged after it, above the reachable floor;
        NaN without a stall); ``final_sym_rayleigh`` is e_n^T (H + H^T) e_n / ||e_n||^2 of the
        last error, rounded to :data:`RAYLEIGH_DECIMALS` decimals (0 at a fixed point of the
        classical update).
    """
    from supercav.ilc.poilc import ClassicalPOILC
    from supercav.ilc.trials import run_trials
    from supercav.vehicle.scenario import build_vehicle_ilc, definiteness

    setup = build_vehicle_ilc(vehicle, variant, scenario, dt=dt, horizon=horizon, q_alpha=q_alpha,
                              q_pitch_rate=q_pitch_rate, r_fin=r_fin)
    w = scenario.ilc["w"] if w is None else w
    res = run_trials(ClassicalPOILC(w=w, implementation="fast"), setup.problem, n_trials)
    en = res.error_norms
    stall = run_stall(res, setup.H)
    quotient = float(sym_rayleigh(setup.H, res.e[-1][None, :])[0])
    return {"variant": variant, "q_alpha": float(q_alpha), "q_pitch_rate": float(q_pitch_rate), "r_fin": float(r_fin),
            "dt": float(dt),
            "n_positive": int(definiteness(setup.H)["n_positive"] if n_positive is None else n_positive),
            "classical_final_ratio": float(en[-1] / en[0]), "stalls": stall.stalled,
            "stall_trial": np.nan if stall.trial is None else int(stall.trial),
            "final_sym_rayleigh": float(np.round(quotient, RAYLEIGH_DECIMALS)) + 0.0}


# ======================================================================================
# notebook 02: method comparison
# ======================================================================================
def arimoto_gain(H, fraction: float = 0.5) -> float:
    """Arimoto P-type gain ``gamma = fraction / h_l`` for a lower-triangular Toeplitz H.

    ``I - gamma H`` is then lower triangular with every diagonal entry ``1 - fraction``, so
    its spectral radius is ``|1 - fraction|`` and the P-type iteration is asymptotically
    stable for ``0 < fraction < 2`` (not necessarily monotone in ||e||).

    Examples
    --------
    >>> arimoto_gain([[2.0, 0.0], [1.0, 2.0]], 0.5)
    0.25
    """
    H = dense(H)
    diag = np.diag(H)
    if diag.size == 0 or diag[0] == 0 or not np.allclose(diag, diag[0], rtol=1e-9, atol=0):
        raise ValueError("arimoto_gain needs a lower-triangular H with a constant non-zero diagonal h_l")
    if not np.allclose(np.triu(H, 1), 0.0):
        raise ValueError("arimoto_gain needs a lower-triangular H")
    if not 0 < fraction < 2:
        raise ValueError(f"fraction must be in (0, 2) for a stable P-type gain, got {fraction}")
    return float(fraction / diag[0])


def comparison_methods(setup, ilc: dict, arimoto_fraction: float = 0.5,
                       norm_optimal_r: float = 1.0) -> list[ILCAlgorithm]:
    """Classical and adaptive POILC plus the peer methods, configured for one set-up.

    Classical POILC with the scenario's w; adaptive POILC from the scenario's [ilc] section
    (:func:`supercav.studies.experiments.adaptive_from_scenario`); Arimoto P-type with
    :func:`arimoto_gain`; gradient ILC with beta = 1 / ||H||^2; norm-optimal ILC with
    ``r = norm_optimal_r``; model-inverse ILC with gamma = 1.
    """
    gamma = arimoto_gain(setup.H, arimoto_fraction)
    return [
        ClassicalPOILC(w=ilc["w"], name="classical POILC"),
        adaptive_from_scenario(setup, ilc, name="adaptive POILC"),
        ArimotoPType(gamma, name=f"Arimoto P-type ({arimoto_fraction:g}/h_l)"),
        *gradient_methods(setup),
        NormOptimalILC(r_weight=norm_optimal_r),
        ModelInverseILC(),
    ]


def gradient_methods(setup) -> list[ILCAlgorithm]:
    """Gradient ILC with three steps: 1/||H||^2, 1.9/||H||^2 (near the monotonicity bound 2/||H||^2)
    and an exact line search per trial."""
    s = setup.H.norm2()
    return [GradientILC(name="gradient (1/||H||^2)"),
            GradientILC(beta=1.9 / s ** 2, name="gradient (1.9/||H||^2)"),
            GradientILC(line_search=True, name="gradient (exact line search)")]


#: Columns of ``tables/ilc_gradient_conditioning.csv`` (notebook 02: the rows of :func:`gradient_conditioning`; claim
#: C11).
GRADIENT_CONDITIONING = Columns((
    "variant", "sigma_min", "sigma_max", "sigma_ratio", "method", "trials", "final_ratio", "slowest_mode_predicted",
    "slowest_mode_measured", "prediction_holds"), table="ilc_gradient_conditioning")


def gradient_conditioning(setup, runs: dict) -> list[dict]:
    """Why gradient ILC is slow on H: its conditioning, checked mode by mode.

    On the exact model gradient ILC gives e_(j+1) = (I - beta_j H H^T) e_j, so the component of
    e along the left singular vector of sigma_min contracts by |1 - beta_j sigma_min^2| per
    trial, whatever the sign of H + H^T. For each gradient run: the predicted contraction of
    that component over the run, prod_j |1 - beta_j sigma_min^2|, and the measured one,
    |u_min^T e_n| / |u_min^T e_0| (both to :data:`SLOWEST_MODE_DIGITS` significant digits, the final
    ratio to :data:`GRADIENT_FINAL_RATIO_DIGITS`: the digits the CPU's vector kernels fix;
    ``prediction_holds`` is judged at full precision).
    """
    import scipy.linalg

    H = setup.H.dense()
    U, sv, _ = scipy.linalg.svd(H)
    u_min, s_min = U[:, -1], sv[-1]
    rows = []
    for name, res in runs.items():
        if not name.startswith("gradient"):
            continue
        betas = res.table["beta"].to_numpy(float)[1:]
        predicted = float(np.prod(np.abs(1.0 - betas * s_min ** 2)))
        measured = float(abs(u_min @ res.e[-1]) / abs(u_min @ res.e[0]))
        rows.append({"variant": setup.variant, "sigma_min": float(s_min), "sigma_max": float(sv[0]),
                     "sigma_ratio": float(s_min / sv[0]), "method": name, "trials": int(betas.size),
                     "final_ratio": significant(float(res.error_norms[-1] / res.error_norms[0]), GRADIENT_FINAL_RATIO_DIGITS),
                     "slowest_mode_predicted": significant(predicted, SLOWEST_MODE_DIGITS),
                     "slowest_mode_measured": significant(measured, SLOWEST_MODE_DIGITS),
                     "prediction_holds": bool(abs(measured - predicted) <= 1e-6 * max(predicted, 1e-300) + 1e-12)})
    return rows


def run_comparison(methods, problem: ILCProblem, n_trials: int) -> dict[str, TrialResult]:
    """Run every method for ``n_trials`` on the same problem (a divergent run stops early)."""
    return {m.name: run_trials(m, problem, n_trials, stop_on_divergence=False) for m in methods}


def worst_ratio_above_floor(error_norms, floor: float = 1e-10) -> float:
    """Largest ``||e_{j+1}|| / ||e_j||`` over the trials with ``||e_j|| > floor ||e_0||``.

    Once a method has reached rounding level (~1e-15 ||e_0||) the ratios are noise; this
    ignores them. NaN if no trial qualifies. Full precision: see :func:`resolved_worst_ratio`
    for the published value.

    Examples
    --------
    >>> worst_ratio_above_floor([1.0, 0.5, 1e-16, 2e-16])
    0.5
    """
    en = np.asarray(error_norms, dtype=float)
    if en.size < 2:
        return float("nan")
    keep = en[:-1] > floor * en[0]
    if not keep.any():
        return float("nan")
    return float(np.max(en[1:][keep] / en[:-1][keep]))


def ratio_digits(noise: float) -> int:
    """Significant digits of a ratio whose relative uncertainty is ``noise``:
    ``floor(-log10(noise))``, between 1 and 12.

    Examples
    --------
    >>> ratio_digits(2e-3), ratio_digits(1e-20)
    (2, 12)
    """
    return int(min(12, max(1, np.floor(-np.log10(max(noise, 1e-300))))))


def resolved_worst_ratio(error_norms, floor: float = RATIO_FLOOR, bound: float = ROUNDING_BOUND) -> float:
    """The worst ratio ``||e_{j+1}|| / ||e_j||`` over the pairs whose **both** norms are above
    ``floor ||e_0||``, to the significant digits that rounding noise leaves it.

    Each norm is taken to carry noise up to ``bound ||e_0||`` (the rounding bound of the error
    norms' columns), so the ratio of pair j is known to ``u_j = bound ||e_0|| (1/||e_j|| +
    1/||e_{j+1}||)`` relative (at most ``2 bound / floor``). The maximum is kept to
    :func:`ratio_digits` of the largest ``u_j`` among the pairs that could be the maximum (those
    within their own and the maximum's uncertainty of it). NaN if no pair qualifies. A pair with
    one norm at the noise floor is left out: its ratio is noise, on every CPU a different one.

    Examples
    --------
    >>> resolved_worst_ratio([1.0, 0.61234567891234, 1e-14, 3e-14])
    0.612345678912
    >>> resolved_worst_ratio([1.0, 1e-9, 0.7e-9])
    0.7
    """
    en = np.asarray(error_norms, dtype=float)
    if en.size < 2:
        return float("nan")
    keep = (en[:-1] > floor * en[0]) & (en[1:] > floor * en[0])
    if not keep.any():
        return float("nan")
    a, b = en[:-1][keep], en[1:][keep]
    ratios = b / a
    u = bound * en[0] * (1.0 / a + 1.0 / b)
    top = int(np.argmax(ratios))
    rivals = ratios * (1.0 + u) >= ratios[top] * (1.0 - u[top])
    return significant(float(ratios[top]), ratio_digits(float(np.max(u[rivals]))))


def at_floor(values, floor: float):
    """``values`` with the entries below ``floor`` (an absolute level) raised to it: what a figure
    draws over its floor band (:data:`FIGURE_FLOOR`), not the rounding noise below it."""
    return np.maximum(np.asarray(values, dtype=float), floor)


#: Columns of ``tables/ilc_method_comparison.csv`` (notebook 02: :func:`comparison_table` per variant with its labels
#: and :func:`peak_columns`; claim C11).
METHOD_COMPARISON = Columns((
    "variant", "H+H^T", "method", "e_0", "e_1", "e_1_below", "e_2", "e_2_below", "e_5", "e_5_below", "e_10",
    "e_10_below", "e_20", "e_20_below", "e_50", "e_50_below", "e_100", "e_100_below", "e_200", "e_200_below",
    "trials_to_0.1", "trials_to_0.01", "trials_to_0.001", "worst_ratio", "rises_beyond_rounding", "final_ratio", "final_ratio_below",
    "u_peak_rad", "u_energy_rad2_s", "trials_run", "diverged_at", "worst_ratio_above_floor", "monotone",
    "final_sym_rayleigh", "alpha_max_rad", "q_max_rad_s", "delta_f_max_rad", "delta_c_max_rad",
    "trials_outside_bound"), table="ilc_method_comparison")


def comparison_table(runs: dict[str, TrialResult], dt: float, label: dict | None = None,
                     floor: float = 1e-10) -> pd.DataFrame:
    """Convergence table of a comparison, with monotonicity and divergence columns.

    Columns from :func:`supercav.studies.experiments.convergence_summary` plus ``trials_run``,
    ``diverged_at``, ``worst_ratio_above_floor`` (see :func:`worst_ratio_above_floor`),
    ``monotone`` (that ratio <= 1 + 1e-9) and ``final_sym_rayleigh`` (POILC methods: the last
    recorded Rayleigh quotient, rounded to :data:`RAYLEIGH_DECIMALS`).

    A run that reaches rounding level (an exact method, or a fast one on a well-conditioned
    plant) ends in noise: an ``||e_j||`` at or below :data:`~supercav.report.tables.ROUNDING_BOUND`
    ``||e_0||`` and a ratio at or below that bound are written as the bound (``*_below`` columns,
    :func:`supercav.report.tables.bound_rounding`), and ``worst_ratio`` is taken over the trials
    whose ``||e_j||`` and ``||e_{j+1}||`` are both above :data:`RATIO_FLOOR` ``||e_0||``
    (:func:`resolved_worst_ratio`: a ratio with a norm at the noise floor is noise too), as is
    ``worst_ratio_above_floor`` (above ``floor``; ``monotone`` is judged on it at full precision).
    The other norms and ratios keep the digits above that bound (rounding noise of that size
    leaves them alone).
    """
    rows = []
    for res in runs.values():
        row = convergence_summary(res, dt, label)
        row["worst_ratio"] = resolved_worst_ratio(res.error_norms, RATIO_FLOOR)
        row["trials_run"] = int(res.table["trial"].iloc[-1])
        row["diverged_at"] = np.nan if res.diverged_at is None else int(res.diverged_at)
        row["worst_ratio_above_floor"] = resolved_worst_ratio(res.error_norms, floor)
        row["monotone"] = bool(worst_ratio_above_floor(res.error_norms, floor) <= 1.0 + 1e-9)
        col = res.table.get("sym_rayleigh")
        row["final_sym_rayleigh"] = (float(np.round(col.iloc[-1], RAYLEIGH_DECIMALS)) + 0.0
                                     if col is not None else np.nan)
        rows.append(row)
    table = pd.DataFrame(rows)
    norms = [c for c in table.columns if c.startswith("e_") and c != "e_0"]
    table = bound_rounding(table, norms, scale="e_0")
    return bound_rounding(table, ["worst_ratio", "final_ratio", "worst_ratio_above_floor"])


def peak_columns(setup, runs: dict[str, TrialResult], small_angle_bound: float) -> dict[str, list]:
    """Per run: peak |alpha|, |q|, |delta_f|, |delta_c| over its trials and the trials outside the bound.

    Uses :func:`supercav.vehicle.scenario.trial_peaks` (time-domain loop driven by each trial's input).
    """
    from supercav.vehicle.scenario import PEAK_COLUMNS, trial_peaks

    out = {c: [] for c in (*PEAK_COLUMNS, "trials_outside_bound")}
    for res in runs.values():
        pk = trial_peaks(setup, res.u, small_angle_bound)
        for c in PEAK_COLUMNS:
            out[c].append(float(pk[c].max()))
        out["trials_outside_bound"].append(int((~pk["inside_bound"]).sum()))
    return out


def sym_rayleigh(H, E) -> np.ndarray:
    """``e^T (H + H^T) e / ||e||^2`` for each row e of E (NaN for e = 0).

    Lies in [lambda_min, lambda_max] of H + H^T; limit points of classical POILC make it 0.

    Examples
    --------
    >>> sym_rayleigh(np.eye(2), [[1.0, 0.0], [0.0, 0.0]])
    array([ 2., nan])
    """
    H = dense(H)
    E = np.atleast_2d(np.asarray(E, dtype=float))
    num = 2.0 * np.einsum("ij,ij->i", E, E @ H.T)
    den = np.einsum("ij,ij->i", E, E)
    with np.errstate(invalid="ignore", divide="ignore"):
        return np.where(den > 0, num / np.where(den > 0, den, 1.0), np.nan)


def rayleigh_by_error_trial(result: TrialResult) -> tuple[np.ndarray, np.ndarray]:
    """The runner's ``sym_rayleigh`` column re-indexed by the error it was computed from.

    Row ``j`` of the table holds the quotient of ``e_{j-1}`` (computed in the update that
    formed ``u_j``), so this returns trials ``0 .. n-1`` and the column's rows ``1 .. n``.
    For classical POILC it equals :func:`sym_rayleigh` of ``e_0 .. e_{n-1}``; for adaptive
    POILC it is ``e^T (H P + P^T H^T) e / ||e||^2`` with the P of that update.
    """
    if "sym_rayleigh" not in result.table:
        raise ValueError(f"{result.method}: the trial table has no sym_rayleigh column")
    vals = result.table["sym_rayleigh"].to_numpy()[1:]
    return np.arange(vals.size), vals


# ======================================================================================
# notebook 03: GI solver
# ======================================================================================
def random_skew(N: int, rng: np.random.Generator) -> np.ndarray:
    """A random skew-symmetric N x N matrix (S = -S^T)."""
    G = rng.standard_normal((N, N))
    return G - G.T


def random_well_conditioned(N: int, rng: np.random.Generator, shift: float = 2.0) -> np.ndarray:
    """A random dense N x N matrix ``G / sqrt(N) + shift I`` (well conditioned for shift >~ 2)."""
    return rng.standard_normal((N, N)) / np.sqrt(N) + shift * np.eye(N)


def min_norm_certificate(H, P) -> float:
    """Relative asymmetry of ``Y = H^{-T} P``: 0 iff P is the minimum-norm solution.

    The map ``L(P) = H P + P^T H^T`` has adjoint ``L*(R) = 2 H^T R`` on symmetric R, so
    ``range(L*) = {H^T Y : Y symmetric}``. A solution of ``L(P) = Q_d`` has minimum
    Frobenius norm iff it lies in ``range(L*)`` (it is orthogonal to the null space
    ``{H^{-1} S : S skew}``), i.e. iff ``H^{-T} P`` is symmetric. Needs H invertible;
    costs O(N^3), so it works where the Kronecker form (N^2 unknowns) is too big.

    Returns
    -------
    float
        ``||Y - Y^T||_F / ||Y||_F`` (0 for P = 0).
    """
    H = dense(H)
    Y = np.linalg.solve(H.T, np.asarray(P, dtype=float))
    ny = np.linalg.norm(Y)
    return 0.0 if ny == 0 else float(np.linalg.norm(Y - Y.T) / ny)


#: Significant digits of a GI run's final residual in a table. The residual ||Q_d - H P - P^T H^T||
#: at the stopping tolerance (1e-8 relative) is a difference of terms of size ||Q_d||, so its rounding
#: error is about eps / 1e-8 = 1e-8 of it: OpenBLAS's Sandybridge kernels changed it by up to
#: 4.4e-9 relative against the pinned Haswell ones (gi_mu_sweep, gi_p0_effect); with a margin of
#: 100 that leaves 6 digits (:func:`supercav.report.tables.digits_fixed`).
GI_RESIDUAL_DIGITS = digits_fixed(4.4e-9)


#: Columns of ``tables/gi_mu_sweep.csv`` (notebook 03: the variant, N and :func:`mu_sweep`'s table; claim C7).
GI_MU_SWEEP = Columns((
    "variant", "N", "mu_fraction", "mu", "mu_bound", "converged", "iterations", "iterations_run",
    "initial_residual", "final_residual", "final_relative_residual", "diverged", "residual_monotone"), table="gi_mu_sweep")


#: Columns of ``tables/gi_exact_comparison.csv`` (notebook 03's checks of GI against the exact solutions; errata P8).
GI_EXACT_COMPARISON = Columns((
    "seed", "case", "N", "check", "value", "value_below", "expected"), table="gi_exact_comparison")


#: Columns of ``tables/gi_p0_effect.csv`` (notebook 03: GI and adaptive POILC from P_0 = 0 and I; errata P7).
GI_P0_EFFECT = Columns((
    "P0", "variant", "gi_N", "ilc_N", "gi_initial_residual", "gi_iterations_to_tol", "gi_final_relative_residual",
    "gi_limit_dist_from_min_norm", "gi_limit_min_norm_certificate", "gi_limit_min_norm_certificate_below", "method",
    "e_1/e_0", "e_2/e_0", "e_10/e_0", "e_final/e_0", "trials", "cos(u_1, classical u_1)", "cos(u_1, gradient u_1)",
    "||P_1 - P_0||_2", "final_lyapunov_residual"), table="gi_p0_effect")


def mu_sweep(H, Qd, fractions, max_iter: int, tol: float = 1e-8, P0=None):
    """GI on ``H P + P^T H^T = Q_d`` for ``mu = fraction x`` the bound of eq. (56).

    Runs :func:`supercav.ilc.gi.gi_lyapunov_solve` with ``allow_unstable_mu=True`` (so runs past
    the bound stop and are recorded as divergent instead of raising).

    Returns
    -------
    table : DataFrame
        mu_fraction, mu, mu_bound, converged, iterations (to ``tol`` relative residual; NaN
        if not reached), iterations_run, initial_residual, final_residual,
        final_relative_residual (both to :data:`GI_RESIDUAL_DIGITS` significant digits), diverged,
        residual_monotone (never increased).
    histories : dict
        ``{fraction: residual history (Frobenius norm, index 0 = P0)}``.
    """
    H = dense(H)
    bound = gi_lyapunov_bound(H)
    nq = np.linalg.norm(Qd * np.eye(H.shape[0]) if np.ndim(Qd) == 0 else Qd)
    rows, histories = [], {}
    for f in fractions:
        res = gi_lyapunov_solve(H, Qd, mu=f * bound, P0=P0, tol=tol, max_iter=max_iter,
                                allow_unstable_mu=True)
        h = res.residual_history
        histories[f] = h
        rows.append({
            "mu_fraction": float(f), "mu": res.mu, "mu_bound": bound, "converged": res.converged,
            "iterations": int(res.n_iter) if res.converged else np.nan,
            "iterations_run": int(res.n_iter), "initial_residual": float(h[0]),
            # to the digits the computation fixes (GI_RESIDUAL_DIGITS); the history keeps them all
            "final_residual": significant(float(h[-1]), GI_RESIDUAL_DIGITS),
            "final_relative_residual": significant(float(h[-1] / nq), GI_RESIDUAL_DIGITS),
            "diverged": bool(res.diverged or h[-1] > h[0]),
            "residual_monotone": bool(np.all(np.diff(h) <= 1e-12 * h[0])),
        })
    return pd.DataFrame(rows), histories


def _row(case: str, check: str, value: float, expected: str, N=None) -> dict:
    return {"case": case, "N": N, "check": check, "value": float(value), "expected": expected}


def lyapunov_exact_checks(H, Qd, rng: np.random.Generator, case: str = "vehicle H",
                          mu_fraction: float = 0.9, tol: float = 1e-12, max_iter: int = 100_000):
    """Exact solution, GI limit, minimum norm and non-uniqueness for one (H, Q_d).

    Returns
    -------
    rows : list of dict
        case, N, check, value, expected.
    P_gi : ndarray
        The GI limit from P0 = 0.
    """
    H = dense(H)
    N = H.shape[0]
    Qd = Qd * np.eye(N) if np.ndim(Qd) == 0 else np.asarray(Qd, dtype=float)
    bound = gi_lyapunov_bound(H)
    P_ex = exact_lyapunov_solution(H, Qd)
    gi = gi_lyapunov_solve(H, Qd, mu=mu_fraction * bound, tol=tol, max_iter=max_iter)
    S = random_skew(N, rng)
    dP = np.linalg.solve(H, S)
    dP *= np.linalg.norm(P_ex) / np.linalg.norm(dP)  # H^{-1} S' with S' skew, size of P_exact
    D = H @ (gi.X - P_ex)
    rows = [
        _row(case, "relative residual of P_exact = 0.5 H^-1 Qd", relative_lyapunov_residual(P_ex, H, Qd),
             "~1e-15 (exact)", N),
        _row(case, f"relative residual of GI limit (P0 = 0, mu = {mu_fraction:g} x bound)",
             relative_lyapunov_residual(gi.X, H, Qd), f"<= tol = {tol:g}", N),
        _row(case, "GI iterations to tol", gi.n_iter, "finite", N),
        _row(case, "||P_gi - P_exact||_F / ||P_exact||_F", np.linalg.norm(gi.X - P_ex) / np.linalg.norm(P_ex),
             "0 iff P_exact is the min-norm solution (true when Qd = q I)", N),
        _row(case, "||sym(H (P_gi - P_exact))||_F / ||Qd||_F", np.linalg.norm(D + D.T) / np.linalg.norm(Qd),
             "~tol: P_gi - P_exact = H^-1 S with S skew", N),
        _row(case, "min-norm certificate of P_gi: asym(H^-T P_gi)", min_norm_certificate(H, gi.X),
             "~0: GI from P0 = 0 gives the minimum-norm solution", N),
        _row(case, "min-norm certificate of P_exact: asym(H^-T P_exact)", min_norm_certificate(H, P_ex),
             "0 iff (H H^T)^-1 Qd is symmetric", N),
        _row(case, "relative residual of P_exact + H^-1 S (random skew S)",
             relative_lyapunov_residual(P_ex + dP, H, Qd), "~1e-15: solutions are not unique", N),
        _row(case, "||H^-1 S||_F / ||P_exact||_F (size of the added term)",
             np.linalg.norm(dP) / np.linalg.norm(P_ex), "1 (by construction)", N),
    ]
    return rows, gi.X


def small_case_checks(N: int, rng: np.random.Generator, tol: float = 1e-12):
    """Small random H and symmetric negative-definite Q_d: GI and P_exact against Kronecker lstsq.

    The Kronecker form has N^2 unknowns, so this is for small N only (N <= 50).
    """
    case = f"random H, random Qd < 0 (N = {N})"
    H = random_well_conditioned(N, rng)
    G = rng.standard_normal((N, N))
    Qd = -(G @ G.T / N + np.eye(N))
    P_min = solve_ax_xtb_kron(H, H.T, Qd)
    K = ax_xtb_kron_matrix(H, H.T)
    rank = np.linalg.matrix_rank(K)
    rows, P_gi = lyapunov_exact_checks(H, Qd, rng, case=case, tol=tol)
    P_ex = exact_lyapunov_solution(H, Qd)
    rows += [
        _row(case, "rank of the Kronecker matrix K (N^2 x N^2)", rank, f"N(N+1)/2 = {N * (N + 1) // 2}", N),
        _row(case, "relative residual of Kronecker min-norm P_min", relative_lyapunov_residual(P_min, H, Qd),
             "~1e-15", N),
        _row(case, "||P_gi - P_min||_F / ||P_min||_F", np.linalg.norm(P_gi - P_min) / np.linalg.norm(P_min),
             "~tol: GI from 0 converges to the min-norm solution", N),
        _row(case, "||P_exact - P_min||_F / ||P_min||_F", np.linalg.norm(P_ex - P_min) / np.linalg.norm(P_min),
             "> 0: P_exact is another solution", N),
        _row(case, "||P_exact||_F / ||P_min||_F", np.linalg.norm(P_ex) / np.linalg.norm(P_min), ">= 1", N),
    ]
    return rows


def general_form_checks(n: int, m: int, rng: np.random.Generator, tol: float = 1e-12,
                        max_iter: int = 200_000):
    """Eq. (54) with ``A != B^T``: GI from zero against the Kronecker lstsq solution.

    ``A (n, m)``, ``B (m, n)`` random, ``F`` random (n, n). For n = m the map is generically
    invertible (unique solution); for m > n it is underdetermined and both give the
    minimum-norm solution.
    """
    case = f"A X + X^T B = F, A {n}x{m} != B^T, random"
    A = 0.5 * rng.standard_normal((n, m)) / np.sqrt(m) + 2.0 * np.eye(n, m)
    B = 0.5 * rng.standard_normal((m, n)) / np.sqrt(n) + np.eye(m, n)
    X_true = rng.standard_normal((m, n))
    F = A @ X_true + X_true.T @ B  # consistent right-hand side
    X_k = solve_ax_xtb_kron(A, B, F)
    gi = gi_solve(A, B, F, tol=tol, max_iter=max_iter)
    K = ax_xtb_kron_matrix(A, B)
    nf = np.linalg.norm(F)
    return [
        _row(case, "rank of K / number of unknowns m n", np.linalg.matrix_rank(K) / (m * n),
             "1: unique solution" if m <= n else "< 1: underdetermined", n),
        _row(case, "relative residual of Kronecker solution", np.linalg.norm(F - A @ X_k - X_k.T @ B) / nf,
             "~1e-15", n),
        _row(case, "relative residual of GI (mu = 0.9 x bound (55))", gi.residual / nf, f"<= tol = {tol:g}", n),
        _row(case, "GI iterations to tol", gi.n_iter, "finite", n),
        _row(case, "||X_gi - X_kron||_F / ||X_kron||_F", np.linalg.norm(gi.X - X_k) / np.linalg.norm(X_k),
             "~tol", n),
    ]


def bound_identity(H) -> list[dict]:
    """Bound (55) with ``A = H, B = H^T`` against bound (56): they are the same number."""
    H = dense(H)
    b55 = gi_step_bound(H, H.T)
    b56 = gi_lyapunov_bound(H)
    N = H.shape[0]
    return [
        _row("vehicle H", "mu_0 of eq. (55) with A = H, B = H^T", b55, "2 / (2 lambda_max(H H^T))", N),
        _row("vehicle H", "bound of eq. (56)", b56, "1 / lambda_max(H H^T)", N),
        _row("vehicle H", "|(55) - (56)| / (56)", abs(b55 - b56) / b56, "~1e-16", N),
    ]


def p0_gi_comparison(H, Qd, mu_fraction: float = 0.9, tol: float = 1e-8, max_iter: int = 100_000):
    """GI on ``H P + P^T H^T = Q_d`` from ``P0 = 0`` and ``P0 = I``.

    Returns
    -------
    rows : dict
        ``{p0: {...}}`` with initial residual, iterations to tol, final relative residual,
        distance of the limit from the minimum-norm solution (the GI limit from 0) and its
        min-norm certificate.
    histories : dict
        ``{p0: residual history}``.
    """
    H = dense(H)
    N = H.shape[0]
    mu = mu_fraction * gi_lyapunov_bound(H)
    runs = {p0: gi_lyapunov_solve(H, Qd, mu=mu, P0=np.zeros((N, N)) if p0 == "zero" else np.eye(N),
                                  tol=tol, max_iter=max_iter)
            for p0 in ("zero", "identity")}
    P_min = runs["zero"].X
    rows = {}
    for p0, r in runs.items():
        rows[p0] = {
            "gi_initial_residual": float(r.residual_history[0]),
            "gi_iterations_to_tol": int(r.n_iter) if r.converged else np.nan,
            "gi_final_relative_residual": significant(relative_lyapunov_residual(r.X, H, Qd), GI_RESIDUAL_DIGITS),
            "gi_limit_dist_from_min_norm": float(np.linalg.norm(r.X - P_min) / np.linalg.norm(P_min)),
            "gi_limit_min_norm_certificate": min_norm_certificate(H, r.X),
        }
    return rows, {p0: r.residual_history for p0, r in runs.items()}


def first_update_diagnostics(setup, ilc: dict, n_trials: int):
    """Adaptive POILC with P0 = 0 and P0 = I on the vehicle channel, against classical POILC.

    The adaptive update after trial j uses ``P_{j+1}`` (one GI step from ``P_j`` first), so
    ``u_1 = alpha_1 P_1 e_0`` with ``P_1 = P_0 + mu H^T (Q_d - H P_0 - P_0^T H^T)``.

    Returns
    -------
    rows : dict
        ``{label: {...}}`` for "zero", "identity", "classical" with ||e_j|| / ||e_0|| at
        1, 2, 10 and the end, the cosines of ``u_1`` with the classical-POILC and the
        gradient-ILC first input, and ``||P_1 - P_0||_2`` (how far the used P is from P_0).
    runs : dict
        ``{label: TrialResult}``.
    """
    H = setup.H.dense()
    N = H.shape[0]
    runs = {p0: run_trials(adaptive_from_scenario(setup, {**ilc, "p0": p0}, name=f"adaptive POILC (P0 = {p0})"),
                           setup.problem, n_trials) for p0 in ("zero", "identity")}
    runs["classical"] = run_trials(ClassicalPOILC(w=ilc["w"], name="classical POILC"), setup.problem, n_trials)
    u1_classical = runs["classical"].u[1] if n_trials >= 1 else np.zeros(N)
    u1_gradient = run_trials(GradientILC(), setup.problem, 1).u[1]
    mu = ilc["mu_fraction"] * gi_lyapunov_bound(H)
    Qd = ilc["qd"] * np.eye(N)
    rows = {}
    for label, r in runs.items():
        en = r.error_norms
        row = {"method": r.method}
        for j in (1, 2, 10):
            row[f"e_{j}/e_0"] = float(en[j] / en[0]) if j < en.size else np.nan
        row["e_final/e_0"] = float(en[-1] / en[0])
        row["trials"] = int(en.size - 1)
        row["cos(u_1, classical u_1)"] = cosine(r.u[1], u1_classical) if n_trials >= 1 else np.nan
        row["cos(u_1, gradient u_1)"] = cosine(r.u[1], u1_gradient) if n_trials >= 1 else np.nan
        if label in ("zero", "identity"):
            P0 = np.zeros((N, N)) if label == "zero" else np.eye(N)
            HP = H @ P0
            P1 = P0 + mu * H.T @ (Qd - HP - HP.T)
            row["||P_1 - P_0||_2"] = float(np.linalg.norm(P1 - P0, 2))
            row["final_lyapunov_residual"] = float(r.table["lyapunov_residual"].iloc[-1])
        else:
            row["||P_1 - P_0||_2"] = np.nan
            row["final_lyapunov_residual"] = np.nan
        rows[label] = row
    return rows, runs
