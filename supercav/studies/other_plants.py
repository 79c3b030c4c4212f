"""Beyond the vehicle (notebook 10): the paper's method and its peers on other plants from the ILC literature.

For each plant of ``data/plants/*.toml`` (:mod:`supercav.ilc.plants`) and the minimum-phase reference
(the double-mass benchmark of :mod:`supercav.ilc.problems`): classical POILC (eq. (44)), the paper's
adaptive POILC (eqs. (48)-(54), one GI step per trial, the literal dense GI step)
with P_0 = 0 and P_0 = I, and the peers of notebook 02 (Arimoto P-type, gradient, norm-optimal,
model inverse) plus a zero-phase Q-filtered P-type law. A method that cannot be set up on a plant
(an H too ill-conditioned to invert) is a row "not applicable" with the reason.

:func:`plant_rows` describes each plant (zeros, definiteness of H + H^T, sigma_min / sigma_max of H,
which is the certified radius r_cert(1) = 1 / sqrt(kappa_1) of the corrected Proposition 1 at trial 1:
with P_0 = 0 the mode gains of H P_1 are q mu sigma_i^2, so kappa_1 = (sigma_max / sigma_min)^2).
:func:`stall_search` runs classical POILC over the plants and several horizons. :data:`PLANT_CLAIMS`
are the claims rows (O1, ...), evaluated from the notebook's tables.
"""

from __future__ import annotations

from pathlib import Path
from types import SimpleNamespace

import numpy as np
import pandas as pd
import scipy.linalg

from supercav.ilc.peers import ArimotoPType, ModelInverseILC, NormOptimalILC, QFilteredILC
from supercav.ilc.poilc import AdaptivePOILC, ClassicalPOILC
from supercav.ilc.trials import run_trials
from supercav.ilc.gi import gi_lyapunov_bound
from supercav.ilc.lifted import ILCProblem
from supercav.ilc.plants import PlantSpec, plant_problem, plant_system
from supercav.ilc.stall import reachable_floor, run_stall
from supercav.report.tables import value_or_bound
from supercav.studies import section3 as s3
from supercav.studies.claims import FAILS, HOLDS, NOT_TESTABLE, Claim, _table, evaluate_claim_rows, load_tables

__all__ = ["REFERENCE", "reference_setup", "plant_setup", "plant_methods", "run_plant", "plant_rows",
           "horizon_cases", "stall_search", "PLANT_CLAIMS", "evaluate_plant_claims", "TABLES"]

REFERENCE = "double_mass (reference, minimum phase)"
#: Horizon of the double-mass reference (s): pi instead of the tutorial's 3 pi keeps N = 157.
REFERENCE_HORIZON = np.pi
#: Norm-optimal weight r relative to ||H||_2^2 (chosen: the plants' gains differ by orders of magnitude).
NORM_OPTIMAL_R_REL = 1e-2
#: Q-filter cutoff as a fraction of the Nyquist frequency (chosen).
Q_CUTOFF_FRACTION = 0.2
ARIMOTO_FRACTION = 0.5
#: The fraction of ||e_0|| that counts as converged (the issue's 1e-3).
TARGET = 1e-3
TABLES = ("other_plants", "other_plants_methods", "other_plants_stalls")


def reference_setup(horizon: float = REFERENCE_HORIZON, w: float = 1e-6, qd: float = -1.0,
                    mu_fraction: float = 0.9) -> SimpleNamespace:
    """The double-mass benchmark (:func:`supercav.ilc.problems.double_mass_problem`) as a set-up.

    ``w``, ``qd``, ``mu_fraction`` are chosen like the plant files' (w small against ||H e_0||^2).
    """
    from supercav.ilc.problems import double_mass_problem

    G_r, G_u, r, _ = double_mass_problem(T=horizon)
    problem = ILCProblem.from_systems(G_r, G_u, r)
    return SimpleNamespace(name=REFERENCE, key="double_mass", domain="discrete (closed loop, ZOH)",
                           source="ControlSystems.jl ILC tutorial (supercav/ilc/problems.py)", system=G_u,
                           problem=problem, H=problem.plant,
                           dt=problem.dt, ilc={"w": w, "qd": qd, "mu_fraction": mu_fraction})


def plant_setup(spec: PlantSpec, horizon: float | None = None) -> SimpleNamespace:
    """A plant file as the set-up the methods take (``H``, ``problem``, ``dt``, ``ilc``)."""
    problem = plant_problem(spec, horizon)
    return SimpleNamespace(name=spec.name, key=spec.name, source=spec.source, domain=spec.domain,
                           system=plant_system(spec), problem=problem, H=problem.plant, dt=spec.dt,
                           ilc={"w": spec.w, "qd": spec.qd, "mu_fraction": spec.mu_fraction})


def plant_methods(setup) -> list:
    """The methods, configured for one plant, as in notebook 02 (fresh objects, in table order)."""
    ilc, H = setup.ilc, setup.H
    mu = ilc["mu_fraction"] * gi_lyapunov_bound(H.dense())  # eq. (56)
    gamma = s3.arimoto_gain(H, ARIMOTO_FRACTION)
    cutoff = Q_CUTOFF_FRACTION * 0.5 / setup.dt
    q_filtered = QFilteredILC(ArimotoPType(gamma), cutoff, setup.dt)
    q_filtered.name = f"Q-filtered P-type (cutoff {Q_CUTOFF_FRACTION:g} x Nyquist)"
    return [ClassicalPOILC(w=ilc["w"], name="classical POILC"),
            *(AdaptivePOILC(w=ilc["w"], Qd=ilc["qd"], mu=mu, P0=p0, name=f"adaptive POILC (P0 = {label})",
                            implementation="literal")  # the committed results' path
              for p0, label in (("zero", "0"), ("identity", "I"))),
            ArimotoPType(gamma, name=f"Arimoto P-type ({ARIMOTO_FRACTION:g}/h_l)"), *s3.gradient_methods(setup),
            NormOptimalILC(r_weight=NORM_OPTIMAL_R_REL * H.norm2() ** 2,
                           name=f"norm-optimal (r = {NORM_OPTIMAL_R_REL:g} ||H||^2)"),
            ModelInverseILC(), q_filtered]


def run_plant(setup, n_trials: int) -> tuple[pd.DataFrame, dict]:
    """Every method on one plant for ``n_trials`` (perfect model, u_0 = 0).

    Returns
    -------
    table : DataFrame
        :func:`supercav.studies.section3.comparison_table`'s columns, plus ``applicable``,
        ``not_applicable_reason`` (a method whose set-up raises ValueError, e.g. cond(H) beyond
        ModelInverseILC's limit: its numbers are NaN) and ``stalls`` (the fixed-point test
        :func:`supercav.ilc.stall.run_stall`; false for a run that diverged).
    runs : dict
        method -> TrialResult (applicable methods only).
    """
    methods, runs, reasons = plant_methods(setup), {}, {}
    for alg in methods:
        try:
            runs[alg.name] = run_trials(alg, setup.problem, n_trials, stop_on_divergence=False)
        except ValueError as exc:
            reasons[alg.name] = str(exc)
    table = s3.comparison_table(runs, setup.dt).set_index("method").reindex([m.name for m in methods]).reset_index()
    table.insert(0, "plant", setup.name)
    table["applicable"] = table["method"].isin(list(runs))
    table["not_applicable_reason"] = [reasons.get(m, "") for m in table["method"]]
    floor = reachable_floor(setup.H, setup.problem.error(np.zeros(setup.problem.N)))  # ||e*||, every run's e_0
    table["stalls"] = [(runs[m].diverged_at is None and run_stall(runs[m], setup.H, floor).stalled)
                       if m in runs else np.nan for m in table["method"]]
    table["final_sym_rayleigh"] = np.round(table["final_sym_rayleigh"], s3.RAYLEIGH_DECIMALS) + 0.0  # as notebook 02
    return table, runs


def _zeros_text(zeros) -> str:
    return ", ".join(f"{z.real:.4g}" if abs(z.imag) < 1e-12 else f"{z.real:.4g}{z.imag:+.4g}j"
                     for z in sorted(zeros, key=lambda z: (-abs(z), z.real)))


def singular_values(setup) -> np.ndarray:
    """The singular values of the set-up's lifted H, descending."""
    return scipy.linalg.svdvals(setup.H.dense())


def plant_rows(setups) -> pd.DataFrame:
    """One row per plant: source, N, l, discrete zeros, H + H^T, sigma_min / sigma_max = r_cert(1).

    A sigma_min below N eps sigma_max is rounding noise: it is written as that bound (columns
    ``sigma_min_below`` and ``r_cert_trial1_below``, the values left empty) with
    ``sigma_min_at_rounding_level`` true.
    """
    rows = []
    for s in setups:
        H = s.H.dense()
        ev = scipy.linalg.eigvalsh(H + H.T)
        sv = singular_values(s)
        zeros = np.asarray(s.system.zeros())
        floor = sv[0] * sv.size * np.finfo(float).eps  # below it sigma_min is rounding noise
        rows.append({"plant": s.name, "domain": s.domain, "dt_s": float(s.dt), "N": s.problem.N,
                     "relative_degree_l": s.problem.l, "discrete_zeros": _zeros_text(zeros),
                     "zeros_outside_unit_circle": int(np.sum(np.abs(zeros) > 1.0)),
                     "n_positive": int(np.sum(ev > 0)), "n_negative": int(np.sum(ev < 0)),
                     "eig_min": float(ev[0]), "eig_max": float(ev[-1]),
                     "H+H^T": "indefinite" if ev[0] < 0 < ev[-1] else "definite",
                     "sigma_max": float(sv[0]), "sigma_min": float(max(sv[-1], floor)),
                     "sigma_min_at_rounding_level": bool(sv[-1] <= floor),
                     "r_cert_trial1": float(max(sv[-1], floor) / sv[0]), "source": s.source})
    table = pd.DataFrame(rows)
    noise = table["sigma_min_at_rounding_level"].astype(bool)
    for c in ("sigma_min", "r_cert_trial1"):  # the bound, not one CPU's digits of sigma_min
        table.insert(table.columns.get_loc(c) + 1, c + "_below", table[c].where(noise))
        table[c] = table[c].where(~noise)
    return table


def horizon_cases(specs, scales) -> list:
    """(horizon_s, set-up) of the reference and each plant at each multiple ``scales`` of its horizon."""
    return [(k * h, reference_setup(k * h) if spec is None else plant_setup(spec, k * h))
            for k in scales for spec, h in [(None, REFERENCE_HORIZON), *((p, p.horizon) for p in specs)]]


#: ||e*|| / ||e_0|| below this is rounding level: ``other_plants_stalls`` writes the bound (``floor_ratio_below``).
FLOOR_RATIO_ROUNDING = 1e-12


def stall_search(setups_by_horizon, n_trials: int) -> pd.DataFrame:
    """Classical POILC at each (plant, horizon): definiteness of H + H^T and the fixed-point stall test.

    ``setups_by_horizon``: iterable of (horizon_s, set-up). ``stalls`` / ``stall_trial`` are
    :func:`supercav.ilc.stall.run_stall` (the one stall test of every table; claim C3's too): the
    first trial j at which the normalised first-order decrease is at rounding level and ||e|| stays
    unchanged over the following trials, while ||e_j|| is above the reachable floor ||e*||
    (:func:`supercav.ilc.stall.reachable_floor`, default rank tolerance N eps sigma_max: on a
    plant with a discrete zero outside the unit circle the smallest singular values of H fall
    below it once the horizon is long enough, and ||e*|| is then not at rounding level).
    ``floor_ratio`` = ||e*|| / ||e_0||, written as the bound ``floor_ratio_below`` =
    :data:`FLOOR_RATIO_ROUNDING` when below it;
    ``final_sym_rayleigh`` is e_n^T (H + H^T) e_n / ||e_n||^2, 0 at a fixed point of the classical
    update.
    """
    rows = []
    for horizon, s in setups_by_horizon:
        ev = scipy.linalg.eigvalsh(s.H.dense() + s.H.dense().T)
        res = run_trials(ClassicalPOILC(w=s.ilc["w"]), s.problem, n_trials)
        en = res.error_norms
        floor = reachable_floor(s.H, res.e[0])
        stall, floor_ratio = run_stall(res, s.H, floor), floor / en[0]
        rounding = floor_ratio < FLOOR_RATIO_ROUNDING
        rows.append({"plant": s.name, "horizon_s": float(horizon), "N": s.problem.N, "n_positive": int(np.sum(ev > 0)),
                     "H+H^T": "indefinite" if ev[0] < 0 < ev[-1] else "definite",
                     "classical_final_ratio": float(en[-1] / en[0]), "stalls": stall.stalled,
                     "stall_trial": np.nan if stall.trial is None else int(stall.trial),
                     "floor_ratio": np.nan if rounding else float(floor_ratio),
                     "floor_ratio_below": FLOOR_RATIO_ROUNDING if rounding else np.nan,
                     "final_sym_rayleigh": float(np.round(s3.sym_rayleigh(s.H, res.e[-1][None, :])[0],
                                                         s3.RAYLEIGH_DECIMALS)) + 0.0})
    return pd.DataFrame(rows)


# ======================================================================================
# claims rows O1, O2, ... (notebook 07 appends them; the vehicle variant does not enter)
# ======================================================================================
def _same_for_both(evaluate):
    """The vehicle variant does not enter: one verdict, shown in both columns (the summary says "both")."""
    return lambda tables, variant: evaluate(tables)


def _stall_text(r) -> str:
    """One case of ``other_plants_stalls``: its final ratio and its fixed point (supercav.ilc.stall)."""
    trial = getattr(r, "stall_trial", np.nan)
    at = "no fixed point" if pd.isna(trial) else f"a fixed point at trial {int(trial)}"
    return f"{r.plant} at {r.horizon_s:g} s (||e_n||/||e_0|| = {r.classical_final_ratio:.3g}, {at})"


def _stalls_iff(definite: bool):
    def evaluate(tables):
        df = _table(tables, "other_plants_stalls")
        cases = df[df["H+H^T"] == ("definite" if definite else "indefinite")]
        stalled = cases["stalls"].astype(bool)
        bad = cases[stalled == definite]
        listed = "; ".join(_stall_text(r) for r in bad.itertuples())
        what = "stalls" if definite else "does not stall"
        if cases.empty:
            return NOT_TESTABLE, f"no (plant, horizon) with a {'definite' if definite else 'indefinite'} H + H^T"
        if bad.empty:
            trials = cases.loc[stalled, "stall_trial"].dropna() if "stall_trial" in cases else []
            where = f"; fixed points from trial {int(min(trials))} to {int(max(trials))}" if len(trials) else ""
            return HOLDS, f"no counterexample among the M = {len(cases)} (plant, horizon) cases tried{where}"
        return FAILS, f"{len(bad)} of {len(cases)} cases: classical POILC {what}: {listed}"
    return evaluate


def _adaptive_rows(tables) -> pd.DataFrame:
    df = _table(tables, "other_plants_methods")
    return df[df["method"].str.startswith("adaptive POILC") & df["applicable"].astype(bool)]


def _adaptive_reaches(tables):
    rows = _adaptive_rows(tables)
    miss = rows[rows[f"trials_to_{TARGET:g}"].isna()]
    if miss.empty:
        return HOLDS, f"every one of the M = {len(rows)} (plant, P0) runs reaches {TARGET:g} ||e_0||"
    return FAILS, (f"{len(miss)} of {len(rows)} (plant, P0) runs do not reach {TARGET:g} ||e_0|| in "
                   f"{int(rows['trials_run'].max())} trials: " + "; ".join(
                       f"{r.plant}, {r.method}: ||e_n||/||e_0|| = {r.final_ratio:.3g}" for r in miss.itertuples()))


def _adaptive_monotone(tables):
    rows = _adaptive_rows(tables)
    bad = rows[~rows["monotone"].astype(bool)]
    if bad.empty:
        return HOLDS, (f"no counterexample among the M = {len(rows)} (plant, P0) runs; worst ||e_j+1||/||e_j|| "
                       f"= {rows['worst_ratio_above_floor'].max():.9g}")
    return FAILS, "not monotone: " + "; ".join(f"{r.plant}, {r.method} ({r.worst_ratio_above_floor:.4g})"
                                              for r in bad.itertuples())


def _certificate_informative(tables):
    df = _table(tables, "other_plants")
    nmp = df[df["zeros_outside_unit_circle"] > 0]
    low = nmp[value_or_bound(nmp, "r_cert_trial1") < TARGET]
    def value(r):
        return f"{r.plant}: " + (f"<= {r.r_cert_trial1_below:.3g} (sigma_min at rounding level)"
                                 if r.sigma_min_at_rounding_level else f"{r.r_cert_trial1:.3g}")
    text = ", ".join(value(r) for r in nmp.itertuples())
    ref = df[df["zeros_outside_unit_circle"] == 0]
    ref_text = "; ".join(value(r) for r in ref.itertuples())
    verdict = HOLDS if len(low) == 0 else FAILS
    return verdict, (f"r_cert(1) = sigma_min/sigma_max < {TARGET:g} on {len(low)} of the M = {len(nmp)} plants with "
                     f"a discrete zero outside the unit circle; {text}" + (f" (minimum-phase: {ref_text})"
                                                                           if ref_text else ""))


def _inverse_not_applicable(tables):
    df = _table(tables, "other_plants_methods").merge(
        _table(tables, "other_plants")[["plant", "zeros_outside_unit_circle"]], on="plant")
    inv = df[df["method"] == "model inverse"]
    nmp, mp = inv[inv["zeros_outside_unit_circle"] > 0], inv[inv["zeros_outside_unit_circle"] == 0]
    bad = pd.concat([nmp[nmp["applicable"].astype(bool)], mp[~mp["applicable"].astype(bool)]])
    if bad.empty:
        return HOLDS, (f"not applicable on all {len(nmp)} plants with a zero z outside the unit circle at notebook "
                       f"10's horizons (cond(H) > 1e12; it grows like |z|^N), applicable on the {len(mp)} "
                       "minimum-phase one(s)")
    return FAILS, "counterexamples: " + ", ".join(bad["plant"])


def _adaptive_where_classical_stalls(tables):
    df = _table(tables, "other_plants_methods")
    final = df.pivot_table(index="plant", columns="method", values="final_ratio", aggfunc="first")
    stalled = df[(df["method"] == "classical POILC") & df["stalls"].astype(bool)]["plant"]
    if stalled.empty:
        return NOT_TESTABLE, "classical POILC stalls on none of the plants"
    parts = [f"{p}: {final.loc[p, 'adaptive POILC (P0 = 0)']:.3g} vs {final.loc[p, 'classical POILC']:.3g}"
             for p in stalled]
    bad = [p for p in stalled if not final.loc[p, "adaptive POILC (P0 = 0)"] < final.loc[p, "classical POILC"]]
    return (HOLDS if not bad else FAILS), (f"M = {len(stalled)} plants where classical POILC stalls, "
                                           "||e_n||/||e_0|| adaptive (P0 = 0) vs classical: " + "; ".join(parts))


def _claim(cid: str, claim: str, where: str, criterion: str, figure: str, evaluate) -> Claim:
    return Claim(cid, f"Beyond the vehicle: {claim}", where, criterion, f"figures/{figure}.png",
                 _same_for_both(evaluate))


PLANT_CLAIMS = [
    _claim("O1", "classical POILC stalls on every plant and horizon where H + H^T is indefinite",
           "Section 3 ties the failure of classical POILC to an indefinite H + H^T",
           "search over the plants of notebook 10 and its horizons (tables/other_plants_stalls.csv); a stall is "
           "a fixed point above the reachable floor (supercav.ilc.stall, the test of claim C3)",
           "10_methods_freeman2005_nmp_facility", _stalls_iff(False)),
    _claim("O2", "classical POILC does not stall where H + H^T is definite",
           "Section 3 (definite H + H^T: zero convergence)", "as O1, the definite cases",
           "10_methods_moore2006_tutorial", _stalls_iff(True)),
    _claim("O3", f"the paper's adaptive POILC reaches {TARGET:g} of ||e_0|| on every plant (P_0 = 0 and P_0 = I)",
           "Section 3.1 proposes it as the remedy for indefinite H + H^T",
           "tables/other_plants_methods.csv, trials_to_0.001 within notebook 10's trials",
           "10_methods_owens_chu2010_discrete_nmp", _adaptive_reaches),
    _claim("O4", "adaptive POILC decreases ||e_j|| monotonically on every plant (perfect model)",
           "eq. (51): the predicted cost", "||e_j+1|| <= ||e_j|| (1 + 1e-9) above the 1e-10 ||e_0|| floor, every "
           "plant, P_0 = 0 and I", "10_methods_owens_chu2010_discrete_nmp", _adaptive_monotone),
    _claim("O5", f"the corrected Proposition 1 certifies a radius of at least {TARGET:g} at trial 1 on the "
           "non-minimum-phase plants", "Proposition 1, corrected (notebook 05)",
           "r_cert(1) = sigma_min(H) / sigma_max(H) >= 1e-3 on every plant with a discrete zero outside the unit "
           "circle (tables/other_plants.csv)", "10_singular_values", _certificate_informative),
    _claim("O6", "model-inverse ILC is not applicable on the plants with a discrete zero outside the unit circle",
           "peer method of notebook 02", "ModelInverseILC refuses cond(H) > 1e12 on every such plant and runs on "
           "the minimum-phase ones", "10_singular_values", _inverse_not_applicable),
    _claim("O7", "where classical POILC stalls, the paper's adaptive POILC ends with a smaller error",
           "Section 3.1 (the remedy)", "final ||e_n|| / ||e_0|| of adaptive POILC (P_0 = 0) below classical "
           "POILC's on every plant of notebook 10 where classical POILC stalls (a fixed point, "
           "supercav.ilc.stall)",
           "10_methods_double_mass", _adaptive_where_classical_stalls),
]


def evaluate_plant_claims(tables_dir: str | Path) -> pd.DataFrame:
    """Evaluate :data:`PLANT_CLAIMS` from notebook 10's tables (missing tables: "not evaluated")."""
    return evaluate_claim_rows(PLANT_CLAIMS, load_tables(tables_dir, TABLES))
