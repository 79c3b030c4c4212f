"""Case 2 of the paper (Sections 3.3 and 4.2, Figures 6-7): the computations notebook 05 shows.

The size of Delta under "10 % parameter uncertainty" (claim C8), the exact one-trial error under
Delta, the worst causal counterexample of the committed sweeps, and the corrected Proposition 1
(claim P1c): its certified radius, the bracket of exact one-step radii, the search for a rise
inside the certificate, the cost of a monotone step and a plant that changes between trials.
Each function returns the data of tables and figures; the notebook writes and draws them. The
mathematics these tables rest on is asserted in ``tests/test_case2_study.py``.
"""

from __future__ import annotations

import numpy as np
import pandas as pd

from supercav.ilc.trials import run_trials
from supercav.report import plots
from supercav.report.tables import Columns, digits_fixed, round_significant, significant
from supercav.studies import prop1_radius as p1
from supercav.studies.delta_size import MATRIX_SETS, horizon_rows, nominal_loop, reading_row, vertex_search
from supercav.studies.experiments import adaptive_from_scenario, problem_with_true_plant
from supercav.studies.uncertainty import RISE_RTOL, DeltaSpec, one_trial_terms, run_under_delta

__all__ = ["CASE2_CONVERGENCE", "PROPOSITION1_SUMMARY", "DELTA_DISTRIBUTION", "DELTA_READINGS", "DELTA_WORST_CORNER", "DELTA_HORIZON", "RADIUS_SUMMARY", "HORIZONS_DELTA", "EXPRESSION_BOUND", "BRACKET_TOL", "COST_DELTAS", "SWITCH_TRIALS", "delta_distribution",
           "delta_readings", "exact_expression", "worst_causal_series", "causal_below_one", "fixed_causal_counterexample",
           "slowest_causal_run", "large_rises", "prop1_verification_levels", "bracket_ordered", "corrected_proposition1",
           "convergence_table", "proposition1_trials", "first_near_max"]

#: Trial lengths (s) of table ``case2_delta_horizon``: how ||Delta|| grows with the trial length.
HORIZONS_DELTA = (1.0, 1.5, 3.0, 6.0)
#: Rounding bound of the exact one-trial expression's relative error (table ``prop1_exact_expression``).
EXPRESSION_BOUND = 1e-12
#: The bracket's ends are computed by different formulas: they may cross by rounding only.
BRACKET_TOL = 1 + 1e-9
#: ||Delta|| of table ``prop1_step_cost`` besides the scenario's bound_small (0.2).
COST_DELTAS = (0.1, 0.5, 0.9)
#: Trials t0 of the gain steps of table ``prop1_trial_varying`` (the review's 10 and 60).
SWITCH_TRIALS = (10, 60)
# Significant digits that the computations fix, from the largest relative difference between the
# runner's pinned kernels and OpenBLAS Sandybridge with numpy's SSE4.2 baseline
# (tools/other_kernels.py; docs/reproducibility.md), with a margin of 100 (digits_fixed):
#: ``case2_convergence``'s error norms and ratios (200 trials under Delta; 2.3e-12): 9.
CONVERGENCE_DIGITS = digits_fixed(2.3e-12)
#: ``case2_proposition1_trials``' two sides of eq. (60) (9.8e-12): 9; ``bound_holds`` and
#: ``monotone`` are judged at full precision.
EQ60_DIGITS = digits_fixed(9.8e-12)
#: ``prop1_radius``'s exact unstructured radius and its minimum and maximum in
#: ``prop1_radius_summary`` (1.0e-12): 10.
RADIUS_DIGITS = digits_fixed(1.0e-12)
#: ``prop1_step_cost``'s final and worst ratios (8.8e-12): 9.
STEP_COST_DIGITS = digits_fixed(8.8e-12)
#: Radii within this relative distance of their maximum are ties: ``r_unstructured_max_trial`` is the
#: first trial among them (the radius saturates at 1, where an argmax picks one CPU's rounding).
MAX_TIE_RTOL = 1e-8
#: Columns of ``case2_convergence`` rounded to :data:`CONVERGENCE_DIGITS`.
CONVERGENCE_ROUNDED = ("e_1", "e_2", "e_5", "e_10", "e_20", "e_50", "e_100", "worst_ratio", "final_ratio",
                       "u_peak_rad", "u_energy_rad2_s")
#: Columns of ``prop1_step_cost`` rounded to :data:`STEP_COST_DIGITS`.
STEP_COST_ROUNDED = ("final_ratio", "undamped_final_ratio", "worst_ratio_under_worst_delta")


#: Columns of ``tables/case2_convergence.csv`` (:func:`convergence_table`; claim C10).
CASE2_CONVERGENCE = Columns((
    "variant", "case", "delta_norm", "seed_key", "alpha_max_rad", "q_max_rad_s", "delta_f_max_rad",
    "delta_c_max_rad", "trials_outside_bound", "eq60_holds_fraction", "monotone_fraction", "diverged_at", "method",
    "e_0", "e_1", "e_2", "e_5", "e_10", "e_20", "e_50", "e_100", "trials_to_0.1", "trials_to_0.01",
    "trials_to_0.001", "worst_ratio", "rises_beyond_rounding", "final_ratio", "u_peak_rad", "u_energy_rad2_s"), table="case2_convergence")


def convergence_table(rows) -> pd.DataFrame:
    """Table ``case2_convergence`` from the rows of :func:`~supercav.studies.experiments.run_uncertainty_cases`:
    the error norms after trial 0 and the ratios to :data:`CONVERGENCE_DIGITS` significant digits."""
    return round_significant(pd.DataFrame(rows), CONVERGENCE_ROUNDED, CONVERGENCE_DIGITS)


#: Columns of ``tables/case2_proposition1_summary.csv`` (notebook 05: :func:`proposition1_trials` counted per
#: (variant, case); errata P6, P13).
PROPOSITION1_SUMMARY = Columns((
    "variant", "case", "delta_norm", "trials", "eq60_holds", "monotone"), table="case2_proposition1_summary")


def proposition1_trials(checks) -> pd.DataFrame:
    """Table ``case2_proposition1_trials`` from the eq. (60) checks of the runs: ``lhs`` and ``rhs``
    to :data:`EQ60_DIGITS` significant digits (their comparison, ``bound_holds``, was made at full precision)."""
    return round_significant(pd.concat(checks, ignore_index=True), ("lhs", "rhs"), EQ60_DIGITS)


def first_near_max(values, rtol: float = MAX_TIE_RTOL) -> int:
    """Index of the first entry within ``rtol`` (relative) of the maximum of ``values``: a stable
    argmax over near-ties.

    Examples
    --------
    >>> first_near_max([0.5, 1.0 - 1e-12, 1.0, 1.0 - 1e-13]), first_near_max([0.5, 0.9, 0.7])
    (1, 1)
    """
    v = np.asarray(values, dtype=float)
    return int(np.flatnonzero(v >= np.nanmax(v) * (1.0 - rtol))[0])


#: Columns of ``tables/case2_delta_distribution.csv`` (:func:`delta_distribution`; claim C8).
DELTA_DISTRIBUTION = Columns((
    "variant", "seed", "n_draws", "spread", "delta_min", "delta_median", "delta_p90", "delta_max",
    "fraction_below_0.2", "fraction_below_1"), table="case2_delta_distribution")


def delta_distribution(draws: dict, unc: dict, seed: int) -> pd.DataFrame:
    """Table ``case2_delta_distribution``: ||Delta||_2 of the parameter draws (eq. (57)) per variant.

    Parameters
    ----------
    draws : dict
        ``{variant: list of UncertainDraw}``.
    unc : dict
        The scenario's ``[uncertainty]`` table (relative_spread, bound_small).
    seed : int
        The draws' seed (a column of the table).

    Returns
    -------
    pandas.DataFrame
        Minimum, median, 90th percentile and maximum of ||Delta||, the fractions below 0.2 and 1.
    """
    rows = []
    for v, ds in draws.items():
        dn = np.array([d.delta_norm for d in ds])
        rows.append({"variant": v, "seed": seed, "n_draws": dn.size, "spread": unc["relative_spread"],
                     "delta_min": dn.min(), "delta_median": np.median(dn), "delta_p90": np.quantile(dn, 0.9),
                     "delta_max": dn.max(), "fraction_below_0.2": float(np.mean(dn < unc["bound_small"])),
                     "fraction_below_1": float(np.mean(dn < 1.0))})
    return DELTA_DISTRIBUTION.frame(rows)


#: Columns of ``tables/case2_delta_readings.csv`` (:func:`delta_readings`' ``readings``; claim C8).
DELTA_READINGS = Columns((
    "variant", "reading", "perturbed", "distribution", "spread", "n_draws", "seed", "delta_median",
    "fraction_below_bound", "delta_max", "horizon_s"), table="case2_delta_readings")


#: Columns of ``tables/case2_delta_worst_corner.csv`` (:func:`delta_readings`' ``corners``; claim C8).
DELTA_WORST_CORNER = Columns((
    "variant", "reading", "delta_max", "evaluations", "passes", "corner", "seed"), table="case2_delta_worst_corner")


#: Columns of ``tables/case2_delta_horizon.csv`` (:func:`delta_readings`' ``horizon``; claim C8 and its region).
DELTA_HORIZON = Columns((
    "variant", "horizon_s", "N", "n_draws", "delta_median", "fraction_below_bound", "delta_max"), table="case2_delta_horizon")


def delta_readings(setups: dict, spread: float, n_draws: int, seed: int, bound: float) -> dict:
    """Every reading of "parameters within 10 % of nominal" (claim C8, ``supercav/studies/delta_size.py``).

    Parameters
    ----------
    setups : dict
        ``{variant: VehicleILC}``.
    spread : float
        Relative spread (0.1).
    n_draws : int
        Draws per reading.
    seed : int
        Base seed (each reading its own stream).
    bound : float
        The 0.2 of eq. (63).

    Returns
    -------
    dict of pandas.DataFrame
        ``readings`` (each matrix alone and together, uniform and normal, the physical
        parameters), ``corners`` (worst corner of the box, seeded vertex search), ``horizon``
        (||Delta|| against the trial length, :data:`HORIZONS_DELTA`).
    """
    reading_rows, corner_rows, horizon_table = [], [], []
    for vi, (v, s) in enumerate(setups.items()):
        loop = nominal_loop(s)
        readings = [(f"entries of {name}, {dist}", "matrix", which, dist)
                    for name, which in MATRIX_SETS.items() for dist in ("uniform", "normal")]
        readings += [(f"physical parameters, {dist}", "physical", (), dist) for dist in ("uniform", "normal")]
        for ri, (name, kind, which, dist) in enumerate(readings):
            reading_rows.append(reading_row(loop, name, kind, which, dist, spread, n_draws, (seed, 8, vi, ri), bound=bound))
        for ki, kind in enumerate(("matrix", "physical")):
            corner_rows.append(vertex_search(loop, kind, spread, (seed, 9, vi, ki)))
        loop_long = nominal_loop(s, n_max=int(round(max(HORIZONS_DELTA) / s.dt)) - s.problem.l + 1)
        horizon_table += horizon_rows(loop_long, list(HORIZONS_DELTA), spread, n_draws, (seed, 10, vi), bound=bound)
    return {"readings": DELTA_READINGS.frame(reading_rows), "corners": DELTA_WORST_CORNER.frame(corner_rows),
            "horizon": DELTA_HORIZON.frame(horizon_table)}


def exact_expression(setups: dict, draws: dict, ilc: dict, n_trials: int, implementation: str) -> pd.DataFrame:
    """Table ``prop1_exact_expression``: the exact one-trial error against the simulation.

    ||e_(j+1)||^2 = ||v||^2 - 2 alpha <v, Delta g> + alpha^2 ||Delta g||^2 with v = e_j - alpha g
    (``uncertainty.one_trial_terms``), g recovered from the recorded inputs
    (u_(j+1) - u_j = alpha P e_j), on a shift -0.9 S^2 and on the first parameter draw.

    Returns
    -------
    pandas.DataFrame
        Per (variant, case): trials, the largest cross term over ||e_j||^2 and the bound
        :data:`EXPRESSION_BOUND` of the expression's relative error.

    Raises
    ------
    RuntimeError
        If the expression's relative error exceeds the bound the table states.
    """
    rows = []
    for v, s in setups.items():
        N = s.H.N
        for label, delta in (("shift -0.9 S^2", -0.9 * np.eye(N, k=-2)), ("parameter draw 0", None)):
            prob = draws[v][0].problem if delta is None else problem_with_true_plant(s.problem, delta)
            Ht = prob.plant.dense()
            res = run_trials(adaptive_from_scenario(s, ilc, name="adaptive POILC", implementation=implementation),
                             prob, n_trials, model=s.H)
            H = s.H.dense()
            worst, cross_max = 0.0, 0.0
            for j in range(len(res.e) - 1):
                a = float(res.table["alpha"].iloc[j + 1])
                g = H @ (res.u[j + 1] - res.u[j]) / a
                t = one_trial_terms(res.e[j], g, a, Ht @ ((res.u[j + 1] - res.u[j]) / a) - g, ilc["w"])
                actual = float(res.e[j + 1] @ res.e[j + 1])
                worst = max(worst, abs(t["e_next_sq"] - actual) / actual)
                cross_max = max(cross_max, t["cross"] / float(res.e[j] @ res.e[j]))
            if not worst <= EXPRESSION_BOUND:
                raise RuntimeError(f"{v}, {label}: the exact one-trial expression is off by {worst:.3g} relative, "
                                   f"above the bound {EXPRESSION_BOUND:g} that prop1_exact_expression states")
            rows.append({"variant": v, "case": label, "trials": len(res.e) - 1, "max_cross_term_over_e_j_sq": cross_max})
    return pd.DataFrame(rows).assign(max_rel_error_of_expression_below=EXPRESSION_BOUND)


def causal_below_one(search: pd.DataFrame, variant: str, N: int) -> pd.DataFrame:
    """The searched causal Delta with ||Delta|| < 1 of one variant at size N, parameter draws left out."""
    return search[(search.variant == variant) & search.causal & (search.delta_norm < 1) & (search.N == N)
                  & (search.family != "parameter")]


def worst_causal_series(channels: dict, search: pd.DataFrame, n_trials: int, delta_spec) -> list[dict]:
    """Curves of figure ``prop1_counterexamples``: the worst causal Delta (< 1) of the sweeps, re-run.

    Parameters
    ----------
    channels : dict
        ``{variant: NominalChannel}``.
    search : pandas.DataFrame
        The committed search (``uncertainty.search_rows_from_sweeps``).
    n_trials : int
        Trials of the nominal run drawn beside it.
    delta_spec : callable
        Sweep row -> DeltaSpec (``sweep_tasks.prop1_delta_spec``).

    Returns
    -------
    list of dict
        ``error_norms`` curves, ||e_j|| / ||e_0||.

    Raises
    ------
    RuntimeError
        If the re-run does not reproduce the sweep's worst ratio (to 1e-9 relative).
    """
    series = []
    for v, ch in channels.items():
        causal = causal_below_one(search, v, ch.N)
        if causal.empty:
            continue
        worst = causal.loc[causal["worst_ratio"].idxmax()]
        run = run_under_delta(ch, delta_spec(worst), int(worst["n_trials"]))
        again = np.max(run["error_norms"][1:] / run["error_norms"][:-1])
        if not np.isclose(again, worst["worst_ratio"], rtol=1e-9):
            raise RuntimeError(f"{v}: re-running the sweep's worst causal Delta gives worst ratio {again:.12g}, "
                               f"the sweep says {worst['worst_ratio']:.12g}")
        nominal = run_under_delta(ch, DeltaSpec("shift", 0.0, (("k", 0), ("sign", 1))), n_trials)
        series.append({"trial": np.arange(run["error_norms"].size), "value": run["error_norms"] / run["error_norms"][0],
                       "label": f"{v}: {worst['family']} ({worst['delta_params']}), ||Delta|| = {worst['delta_norm']:g}",
                       "color": plots.VARIANT_COLORS[v], "ls": "-"})
        series.append({"trial": np.arange(nominal["error_norms"].size),
                       "value": nominal["error_norms"] / nominal["error_norms"][0],
                       "label": f"{v}: nominal (Delta = 0)", "color": plots.VARIANT_COLORS[v], "ls": ":"})
    return series


def prop1_verification_levels(r_cert: np.ndarray, n_trials: int) -> list[float]:
    """||Delta|| levels of the per-trial search: just inside the certificate (0.99 r_cert) at its
    minimum, at trial 10 and at the last trial."""
    return sorted({0.99 * float(r_cert.min()), *(0.99 * float(r_cert[t - 1]) for t in (10, n_trials) if t <= n_trials)})


def fixed_causal_counterexample(channel, adversarial: pd.DataFrame) -> dict:
    """The smallest fixed causal counterexample of the ``prop1_adversarial`` sweep, rebuilt and re-run.

    Parameters
    ----------
    channel : NominalChannel
        One variant's nominal channel.
    adversarial : pandas.DataFrame
        That variant's found rows of the sweep.

    Returns
    -------
    dict
        ``best`` (the sweep row, or None), ``delta`` (the rebuilt matrix, None for an FIR row or
        no row), ``norms`` (||e_j|| of the rebuilt run from trial 1, or None), ``top`` (its
        ||Delta||, NaN without a row) and ``method`` (how it was found).
    """
    if not len(adversarial):
        return {"best": None, "delta": None, "norms": None, "top": np.nan, "method": ""}
    best = adversarial.loc[adversarial["delta_norm"].idxmin()]
    t_target = int(best["target_trial"])
    hist = 0 if best["condition"] == "causal_one_step" else int(best["history_iterations"])
    D = norms = None
    if best["condition"] != "lti_fir":
        D = p1.targeted_delta(channel, t_target, float(best["level"]), hist)
        norms = p1.run_fixed_delta(channel, lambda x: D @ x, int(best["n_trials"]))
    method = (f"{best['condition']}, aimed at trial {t_target}, first rise at trial {int(best['first_rise_trial'])}, "
              f"sweep prop1_adversarial")
    return {"best": best, "delta": D, "norms": norms, "top": float(best["delta_norm"]), "method": method}


def slowest_causal_run(channel, search: pd.DataFrame, delta_spec) -> dict:
    """Claim C9: the slowest causal run of the sweeps below ||Delta|| = 1, re-run four times as long.

    Returns
    -------
    dict
        ``row`` (the sweep row, or None), ``sweep_trials`` (its trials, 0 without a row) and
        ``long_norms`` (||e_j|| over 4 x its trials; one NaN without a row).
    """
    slow_set = causal_below_one(search, channel.variant, channel.N)
    slow = slow_set.loc[slow_set["final_ratio"].idxmax()] if len(slow_set) else None
    n_sw = int(slow["n_trials"]) if slow is not None else 0
    long_norms = run_under_delta(channel, delta_spec(slow), 4 * n_sw)["error_norms"] if n_sw else np.full(1, np.nan)
    return {"row": slow, "sweep_trials": n_sw, "long_norms": long_norms}


def large_rises(large_runs: dict, variant: str) -> tuple[list[str], int]:
    """Claim C10: where the runs of Figure 7 (||Delta|| = 1.2) first rise.

    Returns
    -------
    parts : list of str
        One sentence per case.
    rising : int
        Cases whose error rises on some trial (by more than RISE_RTOL).
    """
    parts, rising = [], 0
    for (lv, case), res in large_runs.items():
        if lv != variant:
            continue
        ratio = res.error_norms[1:] / res.error_norms[:-1]
        rise = np.nonzero(ratio > 1 + RISE_RTOL)[0]
        rising += bool(rise.size)
        parts.append(f"{case}: first rise at trial {rise[0] + 1} (||e_j||/||e_(j-1)|| = {ratio[rise[0]]:.4g}), "
                     f"worst at trial {int(np.argmax(ratio)) + 1}" if rise.size else
                     f"{case}: no rise in {ratio.size} trials")
    return parts, rising


def _radius_rows(variant: str, R: dict, adversarial: pd.DataFrame) -> list[dict]:
    """Rows of table ``prop1_radius`` for one variant: the bracket per trial, and the fixed causal
    counterexample at the trial where its run first rises."""
    rows = []
    for i, t in enumerate(R["trial"]):
        at = adversarial[adversarial["first_rise_trial"] == t]
        row = {"variant": variant, "trial": int(t), "kappa": float(R["kappa"][i]), "r_cert": float(R["r_cert"][i]),
               "r_unstructured_exact": significant(float(R["r_unstructured_exact"][i]), RADIUS_DIGITS),
               "r_causal_exact": float(R["r_causal_one_step"][i]), "r_fixed_causal_counterexample": np.nan,
               "method": "exact one-step radii from the nominal e_(t-1); no fixed causal counterexample first rises here"}
        if len(at):
            b = at.loc[at["delta_norm"].idxmin()]
            row["r_fixed_causal_counterexample"] = float(b["delta_norm"])
            row["method"] = (f"exact one-step radii from the nominal e_(t-1); fixed causal counterexample (from trial 1, "
                             f"its own trajectory): {b['condition']} aimed at trial {int(b['target_trial'])} "
                             "(prop1_adversarial sweep)")
        rows.append(row)
    return rows


def _cost_text(cost: pd.DataFrame, delta: float) -> str:
    """The sentence on the online rule's cost at ||Delta|| = delta."""
    c = cost[(cost["delta"] == delta) & (cost["rule"] == "online")].iloc[0]
    fmt = lambda x: "not within the trials" if pd.isna(x) else f"trial {int(x)}"  # noqa: E731
    same = c["trials_to_1e-3"] == c["undamped_trials_to_1e-3"] or (pd.isna(c["trials_to_1e-3"])
                                                                   and pd.isna(c["undamped_trials_to_1e-3"]))
    return (f"the online rule reaches 1e-3 ||e_0|| at {fmt(c['trials_to_1e-3'])}"
            + (", as the undamped rule does" if same else f" instead of {fmt(c['undamped_trials_to_1e-3'])}")
            + f", worst ratio against the per-trial worst Delta {c['worst_ratio_under_worst_delta']:.4g}")


def bracket_ordered(R: dict) -> np.ndarray:
    """Per trial: r_cert <= r_unstructured_exact <= r_causal_one_step, to :data:`BRACKET_TOL`."""
    return ((R["r_cert"] <= R["r_unstructured_exact"] * BRACKET_TOL)
            & (R["r_unstructured_exact"] <= R["r_causal_one_step"] * BRACKET_TOL))


#: Columns of ``tables/prop1_radius_summary.csv`` (:func:`corrected_proposition1`'s ``summary``; claims C9, C10,
#: P1c).
RADIUS_SUMMARY = Columns((
    "variant", "n_trials", "r_cert_min", "r_cert_min_trial", "r_cert_min_proof", "kappa_monotone", "r_cert_last",
    "r_cert_refined", "r_cert_rho_gain_max_if_monotone", "r_unstructured_min", "r_unstructured_min_trial",
    "r_unstructured_max", "r_unstructured_max_trial", "r_causal_one_step_min", "bracket_rows",
    "bracket_rows_ordered", "causal_counterexample", "causal_counterexample_method", "sweep_counterexample",
    "sweep_counterexample_source", "verification_runs", "verification_trials_certified",
    "verification_rises_certified", "closest_approach_ratio", "min_delta_over_rcert_at_rise",
    "sweep_runs_below_rcert", "sweep_rises_below_rcert", "sweep_closest_ratio", "cost_delta", "cost_text",
    "switch_runs", "switch_rises", "switch_rise_max", "switch_text", "after_switch_trials_certified",
    "after_switch_rises_certified", "slowest_causal_run", "slowest_sweep_trials", "slowest_sweep_final_ratio",
    "slowest_long_trials", "slowest_long_final_ratio", "large_cases", "large_cases_rising", "large_rise_text"), table="prop1_radius_summary")


def corrected_proposition1(channels: dict, search: pd.DataFrame, adversarial: pd.DataFrame, large_runs: dict, *,
                           n_trials: int, seed: int, bound_small: float, cost_trials: int, delta_spec) -> dict:
    """The corrected Proposition 1 (claim P1c) and its checks, for every variant.

    Parameters
    ----------
    channels : dict
        ``{variant: NominalChannel}``.
    search : pandas.DataFrame
        The committed search over Delta (``uncertainty.search_rows_from_sweeps``).
    adversarial : pandas.DataFrame
        The found rows of the ``prop1_adversarial`` sweep (may be empty).
    large_runs : dict
        ``{(variant, case): TrialResult}`` of Figure 7 (||Delta|| = 1.2).
    n_trials : int
        Trials of the radius table and the searches (the scenario's n_trials_small).
    seed : int
        Seed of the per-trial verification search.
    bound_small : float
        The 0.2 of eq. (63): the ||Delta|| of the cost sentence.
    cost_trials : int
        Trials of the cost runs (the scenario's ilc n_trials).
    delta_spec : callable
        Sweep row -> DeltaSpec (``sweep_tasks.prop1_delta_spec``).

    Returns
    -------
    dict
        ``radius`` ({variant: ``prop1_radius.radius_table``}), tables ``radius_rows``
        (``prop1_radius``), ``summary`` (``prop1_radius_summary``: the row claim P1c reads),
        ``trial_varying`` (``prop1_trial_varying``), ``step_cost`` (``prop1_step_cost``), and
        ``bracket_top`` ({variant: smallest fixed causal counterexample}) for the figure.
    """
    radius = {v: p1.radius_table(ch, n_trials) for v, ch in channels.items()}
    radius_rows, summary_rows, cost_tables, switch_tables = [], [], [], []
    for v, ch in channels.items():
        R = radius[v]
        ordered = bracket_ordered(R)                                          # (ii)
        min_case = p1.rcert_minimum_case(ch.gi.s, ch.mu)
        rc_min = float(R["r_cert"].min())
        # (i) per-trial search at levels just inside the certificate, and the committed sweeps
        ver = p1.verification_search(ch, R["r_cert"], prop1_verification_levels(R["r_cert"], n_trials), n_trials, seed,
                                     n_random=1, shifts=(0, 1, 2, 5, 20))
        sw = p1.sweep_below_certificate(search[search.variant == v], rc_min)
        a = adversarial[adversarial.variant == v]
        fixed = fixed_causal_counterexample(ch, a)                            # (iii)
        radius_rows += _radius_rows(v, R, a)
        cost = round_significant(pd.DataFrame(p1.cost_rows(ch, [COST_DELTAS[0], float(bound_small), *COST_DELTAS[1:]],
                                                           cost_trials)), STEP_COST_ROUNDED, STEP_COST_DIGITS)
        cost_tables.append(cost)                                              # (iv)
        sw_rows = pd.DataFrame(p1.gain_step_rows(ch, R["r_cert"], [t for t in SWITCH_TRIALS if t < n_trials], n_trials))
        switch_tables.append(sw_rows)
        up = sw_rows[sw_rows["gain_step"] > 0]
        switch_text = ", ".join(f"t0 = {int(r.switch_trial)}: {r.ratio_at_switch:.4g}x (input term {r.input_over_error:.3g} "
                                "||e_(t0-1)||)" for r in up.itertuples())
        slowest = slowest_causal_run(ch, search, delta_spec)                   # C9
        slow, n_sw, long_norms = slowest["row"], slowest["sweep_trials"], slowest["long_norms"]
        large_parts, large_rising = large_rises(large_runs, v)               # C10
        sweep_top = search[(search.variant == v) & search.causal & (search.delta_norm < 1) & (search.n_rises > 0)]
        sweep_best = sweep_top.loc[sweep_top["delta_norm"].idxmin()] if len(sweep_top) else None
        # the lower end with the exact trial-1 causal radius (trial 1 starts from e_0 whatever the plant)
        refined = min(float(R["r_causal_one_step"][0]), float(R["r_cert"][1:].min())) if n_trials > 1 else rc_min
        summary_rows.append({
            "variant": v, "n_trials": n_trials, "r_cert_min": rc_min, "r_cert_min_trial": int(np.argmin(R["r_cert"]) + 1),
            "r_cert_min_proof": min_case, "kappa_monotone": bool(np.all(np.diff(R["kappa"]) <= 0)),
            "r_cert_last": float(R["r_cert"][-1]), "r_cert_refined": refined,
            "r_cert_rho_gain_max_if_monotone": float(np.max(R["r_cert_rho"] / R["r_cert"] - 1)),
            "r_unstructured_min": significant(float(R["r_unstructured_exact"].min()), RADIUS_DIGITS),
            "r_unstructured_min_trial": int(np.argmin(R["r_unstructured_exact"]) + 1),
            "r_unstructured_max": significant(float(R["r_unstructured_exact"].max()), RADIUS_DIGITS),
            "r_unstructured_max_trial": first_near_max(R["r_unstructured_exact"]) + 1,  # ties: MAX_TIE_RTOL
            "r_causal_one_step_min": float(R["r_causal_one_step"].min()),
            "bracket_rows": int(ordered.size), "bracket_rows_ordered": int(ordered.sum()),
            "causal_counterexample": fixed["top"], "causal_counterexample_method": fixed["method"],
            "sweep_counterexample": float(sweep_best["delta_norm"]) if sweep_best is not None else np.nan,
            "sweep_counterexample_source": (f"{sweep_best['family']} {sweep_best['params']}" if sweep_best is not None else ""),
            "verification_runs": ver["runs"], "verification_trials_certified": ver["trials_certified"],
            "verification_rises_certified": ver["rises_certified"], "closest_approach_ratio": ver["closest_ratio"],
            "min_delta_over_rcert_at_rise": ver["min_delta_over_rcert_at_rise"],
            "sweep_runs_below_rcert": sw["runs"], "sweep_rises_below_rcert": sw["rises"],
            "sweep_closest_ratio": sw["closest_ratio"], "cost_delta": float(bound_small),
            "cost_text": _cost_text(cost, bound_small),
            "switch_runs": len(sw_rows), "switch_rises": int((sw_rows["ratio_at_switch"] > 1 + RISE_RTOL).sum()),
            "switch_rise_max": float(sw_rows["ratio_at_switch"].max()) if len(sw_rows) else np.nan,
            "switch_text": switch_text or "no switch within the trials",
            "after_switch_trials_certified": int(sw_rows["trials_after_certified"].sum()),
            "after_switch_rises_certified": int(sw_rows["rises_after_certified"].sum()),
            "slowest_causal_run": f"{slow['family']} {slow['params']}, ||Delta|| = {float(slow['delta_norm']):g}" if n_sw else "",
            "slowest_sweep_trials": n_sw, "slowest_sweep_final_ratio": float(slow["final_ratio"]) if n_sw else np.nan,
            "slowest_long_trials": long_norms.size - 1, "slowest_long_final_ratio": float(long_norms[-1] / long_norms[0]),
            "large_cases": len(large_parts), "large_cases_rising": large_rising, "large_rise_text": "; ".join(large_parts)})
    return {"radius": radius, "radius_rows": pd.DataFrame(radius_rows)[list(p1.RADIUS_COLUMNS)],
            "summary": RADIUS_SUMMARY.frame(summary_rows), "trial_varying": pd.concat(switch_tables, ignore_index=True),
            "step_cost": pd.concat(cost_tables, ignore_index=True),
            "bracket_top": {r["variant"]: r["causal_counterexample"] for r in summary_rows}}
