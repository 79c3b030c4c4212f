"""Case 1 of the paper (Section 4.1, Figures 1-5): the computations notebook 04 shows.

Each function takes the vehicle's ILC set-ups (``{variant: VehicleILC}``) and the scenario's
``[ilc]`` table and returns the data of one table or figure; the notebook writes and draws them.
"""

from __future__ import annotations

import numpy as np
import pandas as pd

from supercav.ilc.poilc import ClassicalPOILC
from supercav.ilc.trials import run_trials
from supercav.report import plots
from supercav.report.tables import Columns, write_npz
from supercav.studies import baselines as bl
from supercav.studies.experiments import (CONVERGENCE, DATA_DIGITS, adaptive_from_scenario, convergence_summary,
                                          long_error_table)
from supercav.studies.uncertainty import rises_beyond_rounding
from supercav.vehicle.scenario import definiteness, trial_peaks

__all__ = ["CASE1_SETUP", "CASE1_BASELINES", "CASE1_CONVERGENCE", "P_STRUCTURE", "P_DEFINITENESS", "setup_table", "method_runs", "error_norm_series", "qd_series", "tracking_outputs", "baseline_study",
           "baseline_lines", "peak_label", "convergence_tables", "p_structure_study", "write_loop_data",
           "P0_CHOICES", "SYMMETRY_DEFECT_BOUND"]

#: The two initial matrices P_0 of the GI iteration compared in claims C4 and C4b.
P0_CHOICES = ("zero", "identity")
#: Rounding bound of the symmetry defect ||H P - (H P)^T||_F / ||H P||_F with P_0 = 0 (exactly 0 in exact
#: arithmetic, reproduction notes section 6): checked, and the table states the bound, not the noise.
SYMMETRY_DEFECT_BOUND = 1e-13
#: Line styles of Figure 4's Q_d scalings, in turn.
QD_STYLES = ("-", "--", "-.", ":")
#: Line styles of the baselines' horizontal lines in the baselines figure, in turn.
BASELINE_STYLES = ("--", ":", "-.", (0, (1, 3)), (0, (5, 2)))


#: Columns of ``tables/case1_setup.csv`` (:func:`setup_table`; claims C2, C2b, C3 read them).
CASE1_SETUP = Columns((
    "variant", "dt", "horizon", "q_alpha", "q_pitch_rate", "r_fin", "M", "N", "l", "K_alpha", "K_q", "N_r", "h_l",
    "HHt_eig_min", "HHt_eig_max", "HHt_n_positive", "HHt_verdict"), table="case1_setup")


def setup_table(setups: dict) -> pd.DataFrame:
    """Fin LQR gains and the definiteness of H + H^T per variant (table ``case1_setup``).

    Parameters
    ----------
    setups : dict
        ``{variant: VehicleILC}``.

    Returns
    -------
    pandas.DataFrame
        One row per variant: the set-up's settings, K_alpha, K_q, N_r, the first Markov parameter
        h_l and the extreme eigenvalues, positive count and verdict of H + H^T.
    """
    rows = []
    for v, s in setups.items():
        dfn = definiteness(s.H)
        rows.append({"variant": v, **s.settings, "K_alpha": s.fin.K[0, 0], "K_q": s.fin.K[0, 1],
                     "N_r": s.fin.N_r, "h_l": s.H.h_column[0], "HHt_eig_min": dfn["eig_min"],
                     "HHt_eig_max": dfn["eig_max"], "HHt_n_positive": dfn["n_positive"],
                     "HHt_verdict": dfn["verdict"]})
    return CASE1_SETUP.frame(rows)


def method_runs(setups: dict, ilc: dict, qd_scales, n_trials: int, implementation: str) -> tuple[dict, dict]:
    """Classical POILC (eqs. (40), (44)) and adaptive POILC (eqs. (48)-(54)) for every Q_d scaling.

    Parameters
    ----------
    setups : dict
        ``{variant: VehicleILC}``.
    ilc : dict
        The scenario's ``[ilc]`` table (w, qd, mu, p0, ...).
    qd_scales : sequence of float
        Factors c of Q_d = c qd I; must contain 1 (the "proposed" run of Figure 3).
    n_trials : int
        Trials per run.
    implementation : str
        Adaptive POILC's implementation (``"auto"`` or ``"literal"``).

    Returns
    -------
    runs : dict
        ``{(variant, "classical POILC" | "adaptive POILC"): TrialResult}``, adaptive with Q_d = qd I.
    qd_runs : dict
        ``{(variant, c): TrialResult}`` of adaptive POILC with Q_d = c qd I.
    """
    runs, qd_runs = {}, {}
    for v, s in setups.items():
        runs[(v, "classical POILC")] = run_trials(ClassicalPOILC(w=ilc["w"]), s.problem, n_trials)
        for c in qd_scales:
            qd_runs[(v, c)] = run_trials(adaptive_from_scenario(s, ilc, qd_scale=c, implementation=implementation),
                                         s.problem, n_trials)
        runs[(v, "adaptive POILC")] = qd_runs[(v, 1.0)]
    return runs, qd_runs


def error_norm_series(runs: dict) -> list[dict]:
    """Figure 3's curves: ||e_j|| (rad/s) of every run, adaptive solid, classical dashed."""
    return [{"trial": res.table["trial"], "value": res.error_norms, "label": f"{v}: {m}",
             "color": plots.VARIANT_COLORS[v], "ls": "-" if m.startswith("adaptive") else "--"}
            for (v, m), res in runs.items()]


def qd_series(qd_runs: dict, qd: float) -> list[dict]:
    """Figure 4's curves: ||e_j|| of adaptive POILC for every Q_d = c (qd I)."""
    return [{"trial": r.table["trial"], "value": r.error_norms, "label": f"{v}: Q_d = {c:g} x ({qd:g} I)",
             "color": plots.VARIANT_COLORS[v], "ls": QD_STYLES[i % len(QD_STYLES)]}
            for i, ((v, c), r) in enumerate(qd_runs.items())]


def tracking_outputs(setup, result, trials, n_trials: int) -> dict:
    """Figure 2's outputs: q of the chosen trials, simulated in the time domain.

    The inputs u_j are simulated with ``control.forced_response`` of the closed loop
    (:meth:`VehicleILC.simulate`), independently of the lifted model; ``max_lifted_difference`` is
    the largest |q_sim - (r - e_j)| (rad/s) over the learnable samples, which is rounding if the
    lifted model d + H u_j is right.

    Parameters
    ----------
    setup : VehicleILC
        One variant's set-up.
    result : TrialResult
        The adaptive POILC run.
    trials : sequence of int
        Trials to draw; those beyond the run are named in ``note`` and not drawn.
    n_trials : int
        The run's requested trials (for the note).

    Returns
    -------
    dict
        ``outputs`` (list of {"q", "label"}), ``max_lifted_difference`` (rad/s), ``note`` (str or None).
    """
    not_run = [j for j in trials if j >= len(result.u)]
    note = (f"figure2_trials {not_run} not drawn: the run has trials 0-{len(result.u) - 1} "
            f"(n_trials = {n_trials})" if not_run else None)
    outputs, worst = [], 0.0
    for j in (j for j in trials if j not in not_run):
        sim = setup.simulate(result.u[j])
        worst = max(worst, np.max(np.abs(sim["q"][setup.problem.l:] - (setup.problem.r - result.e[j]))))
        outputs.append({"q": sim["q"], "label": f"trial {j}" + (" (LQR only)" if j == 0 else "")})
    return {"outputs": outputs, "max_lifted_difference": worst, "note": note}


#: Columns of ``tables/case1_baselines.csv`` (:func:`baseline_study`; claim C6).
CASE1_BASELINES = Columns((
    "variant", "baseline", "error_norm", "ilc_beats_at_trial", "n_trials", "alpha_max_rad", "delta_f_max_rad",
    "inside_bound", "rho"), table="case1_baselines")


def baseline_study(setups: dict, runs: dict, fin_lqr: dict, bound: float) -> tuple[pd.DataFrame, dict]:
    """The baselines of claim C6 and Figure 5's curves (``supercav/studies/baselines.py``).

    The ILC starts from the LQR trial, so "better than the LQR after two trials" holds for any
    monotone ILC. The references: zero output (||r||), the LQR with N_r = 0 (the loop stays at rest,
    so the same), and a finite-horizon fin preview feed-forward with the LQR's weight ratio and
    (almost) pure least squares. H depends only on K, so none of them changes H.

    Parameters
    ----------
    setups : dict
        ``{variant: VehicleILC}``.
    runs : dict
        From :func:`method_runs`.
    fin_lqr : dict
        The scenario's ``[fin_lqr]`` table.
    bound : float
        Small-angle bound (rad) of the scenario's ``[validity]``.

    Returns
    -------
    table : pandas.DataFrame
        Table ``case1_baselines``.
    curves : dict
        ``{variant: list of dict}``, the curves of Figure 5 (``lqr_vs_ilc_plot``'s ``runs``).
    """
    tables, curves = [], {}
    for v, s in setups.items():
        res = runs[(v, "adaptive POILC")]
        weights = bl.preview_weights(s, fin_lqr)
        rows = bl.baseline_rows(s, res.error_norms, weights, bound)
        tables.append(pd.DataFrame(rows).assign(variant=v, n_trials=len(res.error_norms) - 1))
        lqr = s.simulate(np.zeros(s.H.N))
        second = min(2, len(res.u) - 1)
        ilc2 = s.simulate(res.u[second])
        preview = bl.fin_preview(s, weights[list(weights)[-1]])
        zeros = np.zeros_like(s.t_full)
        curves[v] = [
            {**lqr, "label": f"LQR only (||e|| = {res.error_norms[0]:.3g})", "ls": "--"},
            {**ilc2, "label": f"LQR + ILC, trial 2 (||e|| = {res.error_norms[second]:.3g})"},
            {**preview, "label": f"fin least-squares preview, no ILC (||e|| = {preview['error_norm']:.3g})", "ls": ":"},
            {"q": zeros, "delta_f": zeros, "delta_c": zeros,
             "label": f"zero output = LQR with N_r = 0 (||e|| = ||r|| = {np.linalg.norm(s.problem.r):.3g})", "ls": "-."}]
    table = pd.concat(tables, ignore_index=True)
    table = table[["variant", "baseline", "error_norm", "ilc_beats_at_trial", "n_trials", "alpha_max_rad",
                   "delta_f_max_rad", "inside_bound", "rho"]]
    return table, curves


def baseline_lines(setups: dict, runs: dict, baselines: pd.DataFrame) -> tuple[list[dict], list[tuple]]:
    """The baselines figure: adaptive POILC's ||e_j|| and each baseline's ||e|| as a horizontal line.

    The LQR with N_r = 0 is left out: it is identical to the zero output.

    Returns
    -------
    series : list of dict
        ``error_norms`` curves.
    lines : list of tuple
        ``(value, label, colour, line style)``.
    """
    series = [{"trial": runs[(v, "adaptive POILC")].table["trial"], "value": runs[(v, "adaptive POILC")].error_norms,
               "label": f"{v}: adaptive POILC", "color": plots.VARIANT_COLORS[v], "ls": "-"} for v in setups]
    lines = [(val, f"{v}: {b}", plots.VARIANT_COLORS[v], ls) for (v, b, val), ls in zip(
        baselines[["variant", "baseline", "error_norm"]].itertuples(index=False, name=None),
        list(BASELINE_STYLES) * 4) if "N_r = 0" not in b]
    return series, lines


def peak_label(setup, label: dict, result, bound: float) -> dict:
    """A run's label and its peaks over all trials (rad, rad/s), for :func:`convergence_summary`.

    Parameters
    ----------
    setup : VehicleILC
        The run's set-up.
    label : dict
        ``variant``, ``method``, ``qd_scale`` of the run.
    result : TrialResult
        The run.
    bound : float
        Small-angle bound (rad).

    Returns
    -------
    dict
        The label, the largest |alpha|, |q|, |delta_f|, |delta_c| over the trials, |alpha| of trial 0,
        the number of trials outside the bound, and the bound.
    """
    pk = trial_peaks(setup, result.u, bound)
    return {**{k: label[k] for k in ("variant", "method", "qd_scale")},
            "alpha_max_rad": pk["alpha_max_rad"].max(), "q_max_rad_s": pk["q_max_rad_s"].max(),
            "delta_f_max_rad": pk["delta_f_max_rad"].max(), "delta_c_max_rad": pk["delta_c_max_rad"].max(),
            "trial0_alpha_max_rad": pk["alpha_max_rad"].iloc[0], "trials_outside_bound": int((~pk["inside_bound"]).sum()),
            "small_angle_bound_rad": bound}


#: Columns of ``tables/case1_convergence.csv`` (:func:`convergence_tables`; claims C3b, C4, C5, C6); the error norms
#: ``e_<trial>`` at :data:`~supercav.studies.experiments.CHECKPOINTS`.
CASE1_CONVERGENCE = Columns((
    "variant", "method", "qd_scale", "alpha_max_rad", "q_max_rad_s", "delta_f_max_rad", "delta_c_max_rad",
    "trial0_alpha_max_rad", "trials_outside_bound", "small_angle_bound_rad", "e_0", "e_1", "e_2", "e_5", "e_10",
    "e_20", "e_50", "e_100", "e_200", "trials_to_0.1", "trials_to_0.01", "trials_to_0.001", "worst_ratio",
    "rises_beyond_rounding", "final_ratio", "u_peak_rad", "u_energy_rad2_s"), table="case1_convergence")


def convergence_tables(setups: dict, runs: dict, qd_runs: dict, w: float, bound: float) -> tuple[pd.DataFrame, pd.DataFrame]:
    """Tables ``case1_convergence`` (one row per run) and ``case1_error_norms`` (||e_j|| per trial, long).

    Returns
    -------
    convergence, error_norms : pandas.DataFrame
    """
    labelled = [({"variant": v, "method": "classical POILC", "qd_scale": np.nan, "w": w}, runs[(v, "classical POILC")])
                for v in setups]
    labelled += [({"variant": v, "method": "adaptive POILC", "qd_scale": c, "w": w}, r) for (v, c), r in qd_runs.items()]
    conv = pd.DataFrame([convergence_summary(r, setups[lab["variant"]].dt,
                                             peak_label(setups[lab["variant"]], lab, r, bound)) for lab, r in labelled])
    return conv, long_error_table(labelled)


def _ratios(error_norms) -> tuple[float, float, int]:
    """Final ||e_n|| / ||e_0||, worst ||e_(j+1)|| / ||e_j|| and the rises beyond rounding of a run
    (:func:`~supercav.studies.uncertainty.rises_beyond_rounding`, at full precision)."""
    en = np.asarray(error_norms)
    return float(en[-1] / en[0]), float(np.max(en[1:] / en[:-1])), rises_beyond_rounding(en)


#: Columns of ``tables/case1_p_structure.csv`` (:func:`p_structure_study`'s ``structure``; claims C4, C4b).
P_STRUCTURE = Columns((
    "variant", "p0", "trial", "eig_min", "eig_max", "lyapunov_residual", "qd_norm", "symmetry_defect_below",
    "final_ratio", "worst_ratio", "rises_beyond_rounding"), table="case1_p_structure")


#: Columns of ``tables/case1_p_definiteness.csv`` (:func:`p_structure_study`'s ``definite``; claim C4b).
P_DEFINITENESS = Columns((
    "variant", "p0", "trial", "definite"), table="case1_p_definiteness")


def p_structure_study(setups: dict, ilc: dict, runs: dict, n_trials: int) -> dict:
    """What makes the proposed method converge (claims C4, C4b): the structure of H P_j.

    With P_0 = 0 and Q_d = q I every GI iterate is P_j = H^T s_j(H H^T), so H P_j is symmetric and
    H P_j + P_j^T H^T has the sign of q from trial 1 on (reproduction notes section 6).

    Parameters
    ----------
    setups : dict
        ``{variant: VehicleILC}``.
    ilc : dict
        The scenario's ``[ilc]`` table.
    runs : dict
        From :func:`method_runs` (its adaptive runs are the P_0 = 0 runs).
    n_trials : int
        Trials.

    Returns
    -------
    dict
        ``structure``: table ``case1_p_structure`` (dense P_j at checkpoints, both P_0, with the runs'
        final and worst ratios; the symmetry defect of P_0 = 0 as the bound
        :data:`SYMMETRY_DEFECT_BOUND`, checked: RuntimeError if a defect exceeds it); ``symmetry_defect_max``: the largest measured defect with
        P_0 = 0; ``definite``: table ``case1_p_definiteness`` (every trial, both P_0); ``series``: the
        curves of figure ``case1_p_structure``.
    """
    checkpoints = sorted({t for t in (1, 2, 10, 50) if t <= n_trials} | {n_trials})
    rows = [row for v, s in setups.items() for p0 in P0_CHOICES for row in bl.p_structure_rows(s, ilc, checkpoints, p0=p0)]
    structure = pd.DataFrame(rows)
    zero_rows = structure.p0 == "zero"
    defect_max = float(structure.loc[zero_rows, "symmetry_defect"].max())
    if not defect_max <= SYMMETRY_DEFECT_BOUND:  # the table states the bound: it must hold
        raise RuntimeError(f"symmetry defect of H P_j with P_0 = 0 is {defect_max:.3g}, above the bound "
                           f"{SYMMETRY_DEFECT_BOUND:g} that case1_p_structure states")
    structure.loc[zero_rows, "symmetry_defect_below"] = SYMMETRY_DEFECT_BOUND
    structure = structure.drop(columns="symmetry_defect")
    definite = P_DEFINITENESS.frame([row for v, s in setups.items() for p0 in P0_CHOICES
                                     for row in bl.p_definiteness_by_trial(s, ilc, n_trials, p0=p0)])
    for p0 in P0_CHOICES:
        final, worst, rises = {}, {}, {}
        for v, s in setups.items():
            res = runs[(v, "adaptive POILC")] if p0 == "zero" else run_trials(
                adaptive_from_scenario(s, {**ilc, "p0": "identity"}, implementation="svd"), s.problem, n_trials)
            final[v], worst[v], rises[v] = _ratios(res.error_norms)
        at = structure.p0 == p0
        structure.loc[at, "final_ratio"] = structure.loc[at, "variant"].map(final)
        structure.loc[at, CONVERGENCE.worst_ratio] = structure.loc[at, "variant"].map(worst)
        structure.loc[at, CONVERGENCE.rises_beyond_rounding] = structure.loc[at, "variant"].map(rises)
    structure[CONVERGENCE.rises_beyond_rounding] = structure[CONVERGENCE.rises_beyond_rounding].astype(int)
    series = []
    for v, s in setups.items():
        st = bl.p_structure_by_trial(s, ilc, n_trials)
        c = plots.VARIANT_COLORS[v]
        series += [{"trial": st["trial"], "value": -st["eig_max"], "label": f"{v}: -lambda_max(H P_j + P_j^T H^T)",
                    "color": c, "ls": "-"},
                   {"trial": st["trial"], "value": -st["eig_min"], "label": f"{v}: -lambda_min", "color": c, "ls": "--"},
                   {"trial": st["trial"], "value": st["lyapunov_residual"], "label": f"{v}: ||Q_d - H P_j - P_j^T H^T||_F",
                    "color": c, "ls": ":"}]
    return {"structure": structure, "symmetry_defect_max": defect_max, "definite": definite, "series": series}


def write_loop_data(setups: dict, ilc: dict, n_trials: int, data_dir) -> list[str]:
    """Write ``case1_<variant>.npz``: H, r, d, w, mu, Q_d, P_0, n_trials and t.

    Enough to re-implement eqs. (48)-(54) from scratch and compare with ``case1_error_norms.csv``.

    Returns
    -------
    list of str
        The names of the ``case1_*.npz`` files in ``data_dir``, sorted.
    """
    for v, s in setups.items():
        alg = adaptive_from_scenario(s, ilc, implementation="literal")  # dense Q_d, P_0 for the file
        alg.reset(s.H)
        N = s.H.N
        write_npz(data_dir / f"case1_{v}.npz", significant_digits=DATA_DIGITS, H=s.H.dense(), r=s.problem.r,
                  d=s.problem.d,
                  w=ilc["w"], mu=alg.mu, Qd=alg.Qd, P0=np.zeros((N, N)) if ilc["p0"] == "zero" else np.eye(N),
                  n_trials=n_trials, t=s.problem.t)
    return sorted(p.name for p in data_dir.glob("case1_*.npz"))
