"""The paper's Section 4 experiments, as functions that notebooks 04 and 05 call.

Case 1 (perfect model): classical POILC against adaptive-compensation POILC, several Q_d,
the Q_d / w scaling equivalence, and convergence tables.
Case 2 (uncertainty, Sections 3.3 and 4.2): multiplicative uncertainty H_true = (I + Delta) H,
parameter perturbations of A, B, C, and a trial-by-trial check of Proposition 1 (eq. (60)).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import pandas as pd
import scipy.linalg

from supercav.ilc.gi import gi_lyapunov_bound
from supercav.ilc.poilc import AdaptivePOILC
from supercav.ilc.trials import TrialResult, run_trials
from supercav.studies.uncertainty import rises_beyond_rounding
from supercav.report.tables import Columns, digits_fixed
from supercav.ilc.lifted import ILCProblem, LiftedPlant
from supercav.report.tables import CSV_DIGITS
from supercav.vehicle.model import POLES_ZEROS_COLUMNS, linearize, trim
from supercav.vehicle.scenario import VehicleILC, build_vehicle_ilc, trial_peaks

__all__ = ["QD_W_EQUIVALENCE", "POLES_ZEROS",
    "CHECKPOINTS", "adaptive_from_scenario", "convergence_summary", "long_error_table",
    "qd_w_equivalence", "multiplicative_uncertainty", "perturb_matrices",
    "uncertainty_draws", "random_delta", "delta_generator", "problem_with_true_plant", "proposition1_check",
    "UncertainDraw", "CASE2_CHECKPOINTS", "DeltaCase", "UncertaintyRuns", "run_uncertainty_cases",
    "STRICT_DECREASE_COLUMNS", "STRICT_DECREASE", "TABLE_DIGITS_DECREASE", "classical_strict_decrease",
    "CLASSICAL_POILC", "CONVERGENCE", "error_column",
    "ERROR_NORM_DIGITS", "CONVERGENCE_DIGITS", "BASELINE_DIGITS", "DATA_DIGITS",
]

# Significant digits that the computations fix, from the largest relative difference between
# OpenBLAS's Haswell kernels (the runner's pinning) and its Sandybridge kernels with numpy's SSE4.2
# baseline (tools/other_kernels.py; docs/reproducibility.md), with a margin of 100 (digits_fixed):
#: error norms after a run of many trials (case1_error_norms: up to 8.5e-12 relative): 9.
ERROR_NORM_DIGITS = digits_fixed(8.5e-12)
#: the convergence summaries (case1_convergence, case1_p_structure: up to 1.9e-12 relative), with a
#: margin of 10: 10 digits, as the verdict grid's check against case1_convergence needs (its final
#: ratios to 1e-9 relative, tests/test_verdict_grid.py), which 9 digits (up to 1.8e-9) do not give.
CONVERGENCE_DIGITS = digits_fixed(1.9e-12, margin=10)
#: the baselines' error norms (case1_baselines, a least-squares preview on an ill-conditioned H:
#: 2.5e-10): 7.
BASELINE_DIGITS = digits_fixed(2.5e-10)
#: the data products reports/data/case1_*.npz, to this many digits of each array's largest entry
#: (supercav.report.tables.quantized; the file's key significant_digits): their entries moved by
#: up to 5.9e-15 of that entry (d; H 3.3e-16): 12. Re-running eqs. (48)-(54) from the rounded
#: arrays reproduces case1_error_norms to 1.2e-10 relative.
DATA_DIGITS = digits_fixed(5.9e-15)

CHECKPOINTS = (0, 1, 2, 5, 10, 20, 50, 100, 200)

#: The method label of classical POILC in the Case 1 tables (``case1_convergence``, ``case1_strict_decrease``).
CLASSICAL_POILC = "classical POILC"

#: Columns of ``tables/case1_strict_decrease.csv`` (claim C3b), written by :func:`classical_strict_decrease`.
STRICT_DECREASE_COLUMNS = ("variant", "method", "n_trials", "n_x_zero", "strict", "below_table_digits_from",
                           "below_eps_from", "stall_trial", "error_norm_at_stall")
#: The same columns by name, for the readers: ``STRICT_DECREASE.n_x_zero == "n_x_zero"``.
STRICT_DECREASE = Columns(STRICT_DECREASE_COLUMNS, table="case1_strict_decrease")
#: The computed columns of a :func:`convergence_summary` row (``tables/case1_convergence.csv``), by name; the
#: error norms at the checkpoints are :func:`error_column`, the labels (variant, method, ...) the caller's.
CONVERGENCE_COLUMNS = ("method", "worst_ratio", "rises_beyond_rounding", "final_ratio", "u_peak_rad", "u_energy_rad2_s")
CONVERGENCE = Columns(CONVERGENCE_COLUMNS, table="case1_convergence")
#: Columns of ``tables/model_poles_zeros.csv`` (notebook 01: :func:`supercav.vehicle.model.poles_zeros_table`, which
#: declares them; claim C1).
POLES_ZEROS = Columns(POLES_ZEROS_COLUMNS, table="model_poles_zeros")


def error_column(trial: int) -> str:
    """The column of ||e_trial|| in a :func:`convergence_summary` row: ``e_<trial>``."""
    return f"e_{trial}"
#: A decrease of ||e|| below this fraction of ||e_j|| does not show in the tables' CSV_DIGITS (12) significant
#: digits (supercav.report.tables.FLOAT_FORMAT, the writer's format).
TABLE_DIGITS_DECREASE = 10.0 ** -CSV_DIGITS


def classical_strict_decrease(variant: str, result: TrialResult, H, w: float) -> dict:
    """Eq. (46)'s strict decrease of a classical POILC run, judged at full precision (claim C3b).

    From the closed form ``||e_j||^2 - ||e_(j+1)||^2 = X^2 (2w + ||He||^2) / (w + ||He||^2)^2``,
    ``X = <e_j, H e_j>`` (:func:`supercav.ilc.stall.strict_decrease`), never from the rounded norms: the
    decrease is strict on every trial with ``X != 0``. Also where the decrease stops showing: in the
    tables' :data:`~supercav.report.tables.CSV_DIGITS` significant digits (``below_table_digits_from``:
    the first trial from which ``||e||`` falls by less than :data:`TABLE_DIGITS_DECREASE` ``||e_j||`` on every later trial) and in double precision
    (``below_eps_from``), and the fixed point of :func:`supercav.ilc.stall.run_stall` (claim C3's stall).

    Returns
    -------
    dict
        The :data:`STRICT_DECREASE_COLUMNS`; trials that do not exist are None.
    """
    from supercav.ilc.stall import poilc_decrease, run_stall, strict_decrease

    dense = H.dense() if hasattr(H, "dense") else np.asarray(H, dtype=float)
    direction = lambda j, e: dense @ e  # noqa: E731  (g_j = H e_j, eq. (44))
    sd = strict_decrease(result, direction, w)
    E = np.asarray(result.e, dtype=float)
    ee = np.einsum("ij,ij->i", E[:-1], E[:-1])
    # ||e_j|| - ||e_(j+1)|| ~ decrease / (2 ||e_j||), relative to ||e_j||: decrease / (2 ||e_j||^2)
    rel = np.array([poilc_decrease(E[j], direction(j, E[j]), w) for j in range(len(ee))]) / (2.0 * ee)
    shows = np.flatnonzero(rel >= TABLE_DIGITS_DECREASE)
    below_digits = (int(shows[-1]) + 2 if shows.size else 1) if rel[-1] < TABLE_DIGITS_DECREASE else None
    stall = run_stall(result, dense, direction=direction)
    return STRICT_DECREASE.row((variant, CLASSICAL_POILC, sd.n_trials, sd.n_x_zero, sd.strict, below_digits,
                                  None if sd.below_eps_from is None else sd.below_eps_from + 1, stall.trial,
                                  stall.error_norm if stall.stalled else None))


def adaptive_from_scenario(setup: VehicleILC, ilc: dict, qd_scale: float = 1.0, w: float | None = None,
                           mu_bound: float | None = None, **kwargs) -> AdaptivePOILC:
    """The adaptive-compensation POILC configured from a scenario's [ilc] section.

    mu = ``mu_fraction`` times the bound of eq. (56) for this plant; Q_d = qd * qd_scale * I.
    ``mu_bound``: that bound, ``gi_lyapunov_bound(setup.H.dense())``, when the caller already
    has it (one SVD fewer per algorithm in a grid of runs); None computes it.
    ``implementation`` (keyword) defaults to "auto": the exact fast path of
    :mod:`supercav.ilc.fast`, equal to the literal path to rounding (tests/test_fast.py).
    Other keywords (``P0`` excepted: it is ``ilc["p0"]``; ``penalty``, ``name``, ...) go to
    :class:`~supercav.ilc.poilc.AdaptivePOILC`.
    """
    mu = ilc["mu_fraction"] * (gi_lyapunov_bound(setup.H.dense()) if mu_bound is None else mu_bound)
    kwargs.setdefault("implementation", "auto")  # exact fast path; "literal" forces the dense GI step
    return AdaptivePOILC(w=ilc["w"] if w is None else w, Qd=ilc["qd"], Qd_scale=qd_scale, mu=mu,
                         P0=ilc["p0"], name=kwargs.pop("name", f"adaptive POILC (Qd x {qd_scale:g})"),
                         **kwargs)


def convergence_summary(result: TrialResult, dt: float, label: dict | None = None,
                        checkpoints=CHECKPOINTS) -> dict:
    """One row of the convergence table for a run.

    Holds ||e_j|| at the checkpoints (NaN past the run's end), the first trial reaching
    1e-1, 1e-2 and 1e-3 of ||e_0|| (NaN if never), the worst ratio ||e_{j+1}|| / ||e_j||, the
    trials that raise ||e|| beyond rounding
    (:func:`~supercav.studies.uncertainty.rises_beyond_rounding`, at full precision),
    and the peak |u| (rad) and energy sum(u^2) dt (rad^2 s) of the final input.
    """
    en = result.error_norms
    row = dict(label or {})
    row.setdefault(CONVERGENCE.method, result.method)
    for c in checkpoints:
        row[error_column(c)] = float(en[c]) if c < en.size else np.nan
    for frac in (1e-1, 1e-2, 1e-3):
        hit = np.nonzero(en <= frac * en[0])[0]
        row[f"trials_to_{frac:g}"] = int(hit[0]) if hit.size else np.nan
    ratios = en[1:] / en[:-1] if en.size > 1 else np.array([np.nan])
    row[CONVERGENCE.worst_ratio] = float(np.max(ratios))
    row[CONVERGENCE.rises_beyond_rounding] = rises_beyond_rounding(en)
    row[CONVERGENCE.final_ratio] = float(en[-1] / en[0])
    u = result.u[-1]
    row[CONVERGENCE.u_peak_rad] = float(np.max(np.abs(u)))
    row[CONVERGENCE.u_energy_rad2_s] = float(np.sum(u ** 2) * dt)
    return row


def long_error_table(results: list[tuple[dict, TrialResult]]) -> pd.DataFrame:
    """Long-form table of ||e_j||: one row per (label..., trial)."""
    frames = []
    for label, res in results:
        df = pd.DataFrame({"trial": res.table["trial"].to_numpy(), "error_norm": res.error_norms})
        for k, v in reversed(list(label.items())):
            df.insert(0, k, v)
        frames.append(df)
    return pd.concat(frames, ignore_index=True)


#: Columns of ``tables/case1_qd_w_equivalence.csv`` (notebook 04: the variant and :func:`qd_w_equivalence`'s row, its
#: ``max_rel_diff`` written as the bound ``max_rel_diff_below``; claim C5).
QD_W_EQUIVALENCE = Columns((
    "variant", "c", "w", "w_over_c2", "p0", "final_norm_qd_scaled", "final_norm_w_scaled", "max_rel_diff_below"), table="case1_qd_w_equivalence")


def qd_w_equivalence(setup: VehicleILC, ilc: dict, c: float, n_trials: int,
                     implementation: str = "auto") -> dict:
    """Check that Q_d -> c Q_d acts like w -> w / c^2 (notes §4).

    With P_0 = 0 the GI iterates scale exactly, P_j(c Q_d) = c P_j(Q_d), so
    alpha_j(c) c P_j = alpha_j(w / c^2) P_j and both runs give the same errors to rounding.
    Returns the largest relative difference of ||e_j|| between the two runs.
    """
    a = run_trials(adaptive_from_scenario(setup, ilc, qd_scale=c, implementation=implementation),
                   setup.problem, n_trials)
    b = run_trials(adaptive_from_scenario(setup, ilc, qd_scale=1.0, w=ilc["w"] / c ** 2,
                                          implementation=implementation), setup.problem, n_trials)
    rel = np.abs(a.error_norms - b.error_norms) / np.maximum(b.error_norms, 1e-300)
    return {"c": c, "w": ilc["w"], "w_over_c2": ilc["w"] / c ** 2, "p0": ilc["p0"],
            "max_rel_diff": float(rel.max()), "final_norm_qd_scaled": float(a.error_norms[-1]),
            "final_norm_w_scaled": float(b.error_norms[-1])}


# --------------------------------------------------------------------------------------
# uncertainty (Case 2)
# --------------------------------------------------------------------------------------
def multiplicative_uncertainty(H_true, H_model, max_condition: float = 1e12) -> np.ndarray:
    """Delta with H_true = (I + Delta) H_model, i.e. Delta = H_true H_model^-1 - I.

    A lower-triangular H_model is inverted with a triangular solve, any other with an LU
    solve. Raises ValueError if H_model is singular or cond(H_model) > max_condition.
    """
    Ht = H_true.dense() if isinstance(H_true, LiftedPlant) else np.asarray(H_true, dtype=float)
    Hm = H_model.dense() if isinstance(H_model, LiftedPlant) else np.asarray(H_model, dtype=float)
    if Ht.shape != Hm.shape:
        raise ValueError(f"H_true has shape {Ht.shape} but H_model has shape {Hm.shape}")
    if not (np.all(np.isfinite(Ht)) and np.all(np.isfinite(Hm))):
        raise ValueError("H_true and H_model must be finite")
    with np.errstate(divide="ignore", invalid="ignore"):
        cond = float(np.linalg.cond(Hm))
    if not np.isfinite(cond) or cond > max_condition:
        raise ValueError(f"H_model is singular or ill-conditioned (condition number {cond:.3g} > "
                         f"max_condition = {max_condition:.3g}): Delta is undefined")
    # X Hm = Ht  <=>  Hm^T X^T = Ht^T
    if np.any(np.triu(Hm, 1)):  # not lower triangular (e.g. a dense LTV model)
        X = scipy.linalg.solve(Hm.T, Ht.T).T
    else:
        X = scipy.linalg.solve_triangular(Hm.T, Ht.T, lower=False).T
    return X - np.eye(Hm.shape[0])


def perturb_matrices(A, B, C, spread: float, rng: np.random.Generator):
    """Entries of (A, B, C) each multiplied by 1 + U(-spread, spread) (eq. (57))."""
    out = []
    for M in (A, B, C):
        M = np.asarray(M, dtype=float)
        out.append(M * (1.0 + rng.uniform(-spread, spread, size=M.shape)))
    return tuple(out)


@dataclass
class UncertainDraw:
    """One perturbed plant: its index, ||Delta||_2, and the true ILC problem."""

    index: int
    delta_norm: float
    problem: ILCProblem
    matrices: tuple


def uncertainty_draws(vehicle, variant: str, scenario, nominal: VehicleILC, spread: float,
                      n_draws: int, seed: int) -> list[UncertainDraw]:
    """Seeded random perturbations of the continuous (A, B, C); the fin LQR stays nominal.

    Each draw's true loop is rebuilt (same K, N_r, command), giving its lifted H_true and
    free response; ||Delta||_2 is computed against the nominal H.
    """
    rng = np.random.default_rng(seed)
    lin = linearize(vehicle, variant, trim(vehicle))
    draws = []
    s = nominal.settings
    for i in range(n_draws):
        mats = perturb_matrices(lin.A, lin.B, lin.C, spread, rng)
        true = build_vehicle_ilc(vehicle, variant, scenario, dt=s["dt"], horizon=s["horizon"],
                                 q_alpha=s["q_alpha"], q_pitch_rate=s["q_pitch_rate"],
                                 r_fin=s["r_fin"], matrices=mats)
        delta = multiplicative_uncertainty(true.H, nominal.H)
        draws.append(UncertainDraw(i, float(np.linalg.norm(delta, 2)), true.problem, mats))
    return draws


RANDOM_DELTA_CASES = ("random Delta 0.2", "random Delta 1.2", "random Delta 0.5", "random Delta 0.9")


def delta_generator(seed: int, variant: str, case: str) -> tuple[np.random.Generator, str]:
    """A generator of its own for each (variant, random-Delta case), and its key as text.

    Keyed by [seed, 1, variant index, case index], so a run of one variant or one case draws
    the same Delta as the full run; the key is recorded in the output tables.
    """
    key = [int(seed), 1, ("paper", "consistent").index(variant), RANDOM_DELTA_CASES.index(case)]
    return np.random.default_rng(key), "-".join(map(str, key))


def random_delta(N: int, norm: float, rng: np.random.Generator) -> np.ndarray:
    """A Gaussian random N x N Delta scaled to the given spectral norm."""
    D = rng.standard_normal((N, N))
    return D * (norm / np.linalg.norm(D, 2))


def problem_with_true_plant(nominal: ILCProblem, delta: np.ndarray) -> ILCProblem:
    """The nominal problem with the true plant H_true = (I + Delta) H (same r and d)."""
    H = nominal.plant.dense()
    Ht = H + delta @ H
    return ILCProblem(plant=LiftedPlant.from_dense(Ht, l=nominal.l), r=nominal.r, d=nominal.d,
                      l=nominal.l, dt=nominal.dt, t=nominal.t)


def proposition1_check(result: TrialResult, w: float, sigma: float) -> pd.DataFrame:
    """Trial-by-trial check of eq. (60) and of monotone decrease.

    For each update j -> j+1 (with g = H P_{j+1} e_j computed on the model), eq. (60) claims
    ||e_{j+1}||^2 + w alpha^2 < ||e_j||^2 - (1 - sigma^2) X / n - w sigma^2 X / n^2,
    X = <e_j, g>^2, n = w + ||g||^2. X / n and n are recovered exactly from the recorded
    gain and predicted cost: X / n = ||e_j||^2 - J_pred, <e_j, g> = (X / n) / alpha.

    Returns
    -------
    DataFrame
        trial (j+1), lhs, rhs, bound_holds, monotone (||e_{j+1}|| <= ||e_j||).
    """
    tab = result.table
    en = result.error_norms
    rows = []
    for j in range(1, len(tab)):
        alpha = float(tab["alpha"].iloc[j])
        jpred = float(tab["cost_predicted"].iloc[j])
        e2 = en[j - 1] ** 2
        x_over_n = e2 - jpred
        if alpha == 0 or not np.isfinite(alpha):
            rows.append({"trial": j, "lhs": en[j] ** 2, "rhs": e2, "bound_holds": en[j] ** 2 <= e2,
                         "monotone": en[j] <= en[j - 1]})
            continue
        inner = x_over_n / alpha
        n = inner / alpha
        X = x_over_n * n
        lhs = en[j] ** 2 + w * alpha ** 2
        rhs = e2 - (1 - sigma ** 2) * X / n - w * sigma ** 2 * X / n ** 2
        rows.append({"trial": j, "lhs": lhs, "rhs": rhs, "bound_holds": bool(lhs <= rhs * (1 + 1e-12)),
                     "monotone": bool(en[j] <= en[j - 1] * (1 + 1e-12))})
    return pd.DataFrame(rows)


#: Checkpoints of the Case 2 convergence table (trials).
CASE2_CHECKPOINTS = (0, 1, 2, 5, 10, 20, 50, 100)


@dataclass(frozen=True)
class DeltaCase:
    """A constructed uncertainty of Case 2, run for every variant after the parameter draws.

    Attributes
    ----------
    case : str
        Its label in the tables (``case`` column). For ``kind="random"`` also the key of its
        generator (:func:`delta_generator`), so one of :data:`RANDOM_DELTA_CASES`.
    kind : {"random", "scaled_identity"}
        ``"random"``: Delta = :func:`random_delta` (Gaussian, scaled to ``delta_norm``);
        ``"scaled_identity"``: Delta = -delta_norm I (the true plant is (1 - delta_norm) H).
    delta_norm : float
        ||Delta||_2 (dimensionless), also the sigma of the eq. (60) check.
    legend : str
        Legend text after ``"variant: "``; ``{n_draws}`` is replaced by the number of
        parameter draws shown for that variant.
    ls : str
        Line style.
    marker : str or None
        Marker.
    """

    case: str
    kind: str
    delta_norm: float
    legend: str
    ls: str = "-"
    marker: str | None = None

    def delta(self, N: int, seed: int, variant: str) -> tuple[np.ndarray, str]:
        """The N x N Delta of this case for one variant, and its seed key ("" if not random)."""
        if self.kind == "random":
            rng, key = delta_generator(seed, variant, self.case)
            return random_delta(N, self.delta_norm, rng), key
        if self.kind == "scaled_identity":
            return -self.delta_norm * np.eye(N), ""
        raise ValueError(f"DeltaCase.kind must be 'random' or 'scaled_identity', got {self.kind!r}")


@dataclass(frozen=True)
class UncertaintyRuns:
    """The runs of one Case 2 figure (:func:`run_uncertainty_cases`).

    Attributes
    ----------
    runs : dict
        (variant, case) -> :class:`~supercav.ilc.trials.TrialResult`.
    checks : list of DataFrame
        Per run, :func:`proposition1_check` with the columns variant, case, delta_norm added.
    rows : list of dict
        Per run, one row of the convergence table (:func:`convergence_summary` at
        :data:`CASE2_CHECKPOINTS`, with the peaks of the nominal loop driven by the run's
        inputs in rad and rad/s, the fractions of trials where eq. (60) holds and where
        ||e_j|| decreased, and the trial of divergence).
    series : list of dict
        Per run, ||e_j|| / ||e_0|| against the trial, for
        :func:`supercav.report.plots.error_norms`: the parameter draws without a label (thin
        lines with ``unlabelled_lw``), the constructed cases labelled.
    """

    runs: dict
    checks: list
    rows: list
    series: list


def run_uncertainty_cases(setups: dict, ilc: dict, n_trials: int, cases=(), *, seed: int, bound: float,
                          draws: dict | None = None, max_draws: int = 0,
                          implementation: str = "auto") -> UncertaintyRuns:
    """Run adaptive POILC under parameter draws and constructed Deltas (Case 2, notebook 05).

    For each variant, in this order: the parameter draws given (smallest ||Delta|| first, at
    most ``max_draws``), then each of ``cases``. Every run uses the nominal model H and the
    true plant of the draw or (I + Delta) H, does not stop on divergence (factor 1e8), and
    is checked trial by trial against eq. (60) with sigma = ||Delta||.

    Parameters
    ----------
    setups : dict
        variant -> :class:`~supercav.vehicle.scenario.VehicleILC`, the nominal set-ups.
    ilc : dict
        The scenario's ``[ilc]`` section (w, qd, mu_fraction, p0).
    n_trials : int
        Trials per run.
    cases : sequence of DeltaCase
        The constructed uncertainties, run for every variant.
    seed : int
        The scenario's ``[uncertainty].seed``: the seed of the random Deltas (one generator
        per variant and case, :func:`delta_generator`) and of the draws' keys.
    bound : float
        rad, the scenario's ``[validity].small_angle_bound``: a trial whose alpha, delta_f
        or delta_c exceeds it counts in ``trials_outside_bound``.
    draws : dict, optional
        variant -> list of :class:`UncertainDraw`, the parameter draws to run (already
        selected, e.g. those with ||Delta|| <= 0.2); ``None``: none.
    max_draws : int
        At most this many draws per variant, the smallest ||Delta|| first (0: all).
    implementation : {"auto", "literal"}
        Adaptive POILC's GI step (:func:`adaptive_from_scenario`).

    Returns
    -------
    UncertaintyRuns
        The runs, their eq. (60) checks, convergence rows and the series of the figure.

    Examples
    --------
    >>> from supercav.vehicle.params import load_scenario, load_vehicle
    >>> sc = load_scenario("data/scenarios/default.toml")
    >>> s = build_vehicle_ilc(load_vehicle(sc.vehicle_path(".")), "paper", sc, horizon=0.5)
    >>> out = run_uncertainty_cases({"paper": s}, sc.ilc, 3, [DeltaCase("worst", "scaled_identity", 0.5, "-0.5 I")],
    ...                             seed=0, bound=0.1)
    >>> [(r["case"], r["delta_norm"]) for r in out.rows], out.series[0]["label"]
    ([('worst', 0.5)], 'paper: -0.5 I')
    """
    from supercav.report.plots import VARIANT_COLORS  # here: the sweeps' workers import this module, not pyplot

    runs, checks, rows, series = {}, [], [], []

    def run_case(v, label, problem, sigma, seed_key=""):
        s = setups[v]
        res = run_trials(adaptive_from_scenario(s, ilc, name="adaptive POILC", implementation=implementation),
                         problem, n_trials, model=s.H, stop_on_divergence=False, divergence_factor=1e8)
        chk = proposition1_check(res, ilc["w"], sigma)
        runs[(v, label)] = res
        checks.append(chk.assign(variant=v, case=label, delta_norm=sigma))
        pk = trial_peaks(s, res.u, bound)  # the nominal loop driven by the run's inputs
        rows.append(convergence_summary(res, s.dt, {
            "variant": v, "case": label, "delta_norm": sigma, "seed_key": seed_key,
            "alpha_max_rad": pk["alpha_max_rad"].max(), "q_max_rad_s": pk["q_max_rad_s"].max(),
            "delta_f_max_rad": pk["delta_f_max_rad"].max(), "delta_c_max_rad": pk["delta_c_max_rad"].max(),
            "trials_outside_bound": int((~pk["inside_bound"]).sum()),
            "eq60_holds_fraction": float(chk["bound_holds"].mean()) if len(chk) else np.nan,
            "monotone_fraction": float(chk["monotone"].mean()) if len(chk) else np.nan,
            "diverged_at": res.diverged_at if res.diverged_at is not None else np.nan},
            checkpoints=CASE2_CHECKPOINTS))
        return res

    for v, s in setups.items():
        shown = sorted((draws or {}).get(v, []), key=lambda d: d.delta_norm)
        shown = shown if max_draws == 0 else shown[:max_draws]
        for d in shown:
            res = run_case(v, f"draw {d.index}", d.problem, d.delta_norm, f"{seed}/draw {d.index}")
            series.append({"trial": res.table["trial"], "value": res.error_norms / res.error_norms[0],
                           "label": None, "color": VARIANT_COLORS[v], "ls": "-"})
        for case in cases:
            delta, key = case.delta(s.H.N, seed, v)
            res = run_case(v, case.case, problem_with_true_plant(s.problem, delta), case.delta_norm, key)
            series.append({"trial": res.table["trial"], "value": res.error_norms / res.error_norms[0],
                           "label": f"{v}: {case.legend.format(n_draws=len(shown))}", "color": VARIANT_COLORS[v],
                           "ls": case.ls, "marker": case.marker})
    return UncertaintyRuns(runs=runs, checks=checks, rows=rows, series=series)
