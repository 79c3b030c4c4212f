"""Rows O1, O2, ... of the claims table: beyond the vehicle, on the plants of notebook 10.

Evaluated from notebook 10's tables (:data:`supercav.studies.other_plants.TABLES`); the vehicle
variant does not enter, so each row has one verdict, shown in both columns.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pandas as pd

from supercav.report.tables import value_or_bound
from supercav.studies.claims.base import FAILS, HOLDS, NOT_TESTABLE, Claim, _table, evaluate_claim_rows, read_tables
from supercav.studies.other_plants import (PLANT_HORIZONS as OP_HZ, PLANT_METHODS as OP_METHODS, PLANTS, STALL_COLUMNS
                                           as STALLS, TABLES, TARGET)

__all__ = ["PLANT_CLAIMS", "evaluate_plant_claims"]


# ======================================================================================
# claims rows O1, O2, ... (notebook 07 appends them; the vehicle variant does not enter)
# ======================================================================================
def _same_for_both(evaluate):
    """The vehicle variant does not enter: one verdict, shown in both columns (the summary says "both")."""
    return lambda tables, variant: evaluate(tables)


def _stall_text(r: dict) -> str:
    """One case (a record) of ``other_plants_stalls``: its final ratio and its fixed point (supercav.ilc.stall)."""
    trial = r.get(STALLS.stall_trial, np.nan)
    at = "no fixed point" if pd.isna(trial) else f"a fixed point at trial {int(trial)}"
    return f"{r[STALLS.plant]} at {r[STALLS.horizon_s]:g} s (||e_n||/||e_0|| = {r[STALLS.classical_final_ratio]:.3g}, {at})"


def _stalls_iff(definite: bool):

    def evaluate(tables):
        df = _table(tables, "other_plants_stalls")
        cases = df[df[STALLS.H_H_T] == ("definite" if definite else "indefinite")]
        stalled = cases[STALLS.stalls].astype(bool)
        bad = cases[stalled == definite]
        listed = "; ".join(_stall_text(r) for r in bad.to_dict("records"))
        what = "stalls" if definite else "does not stall"
        if cases.empty:
            return NOT_TESTABLE, f"no (plant, horizon) with a {'definite' if definite else 'indefinite'} H + H^T"
        if bad.empty:
            trials = cases.loc[stalled, STALLS.stall_trial].dropna() if STALLS.stall_trial in cases else []
            where = f"; fixed points from trial {int(min(trials))} to {int(max(trials))}" if len(trials) else ""
            return HOLDS, f"no counterexample among the M = {len(cases)} (plant, horizon) cases tried{where}"
        return FAILS, f"{len(bad)} of {len(cases)} cases: classical POILC {what}: {listed}"
    return evaluate


def _adaptive_rows(tables) -> pd.DataFrame:
    df = _table(tables, "other_plants_methods")
    return df[df[OP_METHODS.method].str.startswith("adaptive POILC") & df[OP_METHODS.applicable].astype(bool)]


def _adaptive_reaches(tables):
    rows = _adaptive_rows(tables)
    miss = rows[rows[f"trials_to_{TARGET:g}"].isna()]
    if miss.empty:
        return HOLDS, f"every one of the M = {len(rows)} (plant, P0) runs reaches {TARGET:g} ||e_0||"
    return FAILS, (f"{len(miss)} of {len(rows)} (plant, P0) runs do not reach {TARGET:g} ||e_0|| in "
                   f"{int(rows[OP_METHODS.trials_run].max())} trials: " + "; ".join(
                       f"{r[OP_METHODS.plant]}, {r[OP_METHODS.method]}: ||e_n||/||e_0|| = "
                       f"{r[OP_METHODS.final_ratio]:.3g}" for r in miss.to_dict("records")))


def _adaptive_monotone(tables):
    rows = _adaptive_rows(tables)
    bad = rows[~rows[OP_METHODS.monotone].astype(bool)]
    if bad.empty:
        return HOLDS, (f"no counterexample among the M = {len(rows)} (plant, P0) runs; worst ||e_j+1||/||e_j|| "
                       f"= {rows[OP_METHODS.worst_ratio_above_floor].max():.9g}")
    return FAILS, "not monotone: " + "; ".join(f"{r[OP_METHODS.plant]}, {r[OP_METHODS.method]} "
                                               f"({r[OP_METHODS.worst_ratio_above_floor]:.4g})"
                                              for r in bad.to_dict("records"))


def _r_cert_text(r: dict) -> str:
    """One plant's (a record of ``other_plants``) r_cert(1): the value, or the double-precision bound and the true
    value beside it."""
    below = r.get(PLANTS.r_cert_trial1_below, np.nan)
    true = r.get(PLANTS.r_cert_trial1_true, np.nan)
    if pd.notna(below):
        return f"<= {below:.3g} (double-precision floor; true {true:.2g}, extended precision)"
    return f"{r[PLANTS.r_cert_trial1]:.3g}"


def _per_horizon(tables, nmp_ok, mp_ok=None) -> str:
    """Over ``other_plants_horizons``: how many (plant, horizon) cases satisfy the row, and which do not."""
    h = tables.get("other_plants_horizons")
    if h is None:
        return "per horizon: not evaluated (table other_plants_horizons missing)"
    nmp, mp = h[h[OP_HZ.zeros_outside_unit_circle] > 0], h[h[OP_HZ.zeros_outside_unit_circle] == 0]
    ok = nmp_ok(nmp).astype(bool)
    text = (f"per horizon: it holds at {int(ok.sum())} of the M = {len(nmp)} (plant, horizon) cases with a zero "
            "outside the unit circle")
    if 0 < ok.sum() < len(nmp):  # name the smaller side
        few, word = (nmp[ok], "holds") if ok.sum() <= (~ok).sum() else (nmp[~ok], "fails")
        text += f" ({word} at " + ", ".join(f"{r[OP_HZ.plant]} {r[OP_HZ.horizon_s]:g} s" for r in few.to_dict("records")) + ")"
    if mp_ok is not None:
        text += f"; the minimum-phase cases as the row requires: {int(mp_ok(mp).astype(bool).sum())} of {len(mp)}"
    return text


def _certificate_informative(tables):
    df = _table(tables, "other_plants")
    nmp = df[df[PLANTS.zeros_outside_unit_circle] > 0]
    true = pd.to_numeric(nmp[PLANTS.r_cert_trial1_true], errors="coerce") if PLANTS.r_cert_trial1_true in nmp else \
        value_or_bound(nmp, PLANTS.r_cert_trial1)
    low = nmp[true < TARGET]
    text = ", ".join(f"{r[PLANTS.plant]}: {_r_cert_text(r)}" for r in nmp.to_dict("records"))
    ref = df[df[PLANTS.zeros_outside_unit_circle] == 0]
    ref_text = "; ".join(f"{r[PLANTS.plant]}: {_r_cert_text(r)}" for r in ref.to_dict("records"))
    verdict = HOLDS if len(low) == 0 else FAILS
    per = _per_horizon(tables, lambda h: h[f"certifies_{TARGET:g}"].astype(bool))
    return verdict, (f"r_cert(1) = sigma_min/sigma_max < {TARGET:g} on {len(low)} of the M = {len(nmp)} plants with "
                     f"a discrete zero outside the unit circle at notebook 10's horizons; {per}; {text}"
                     + (f" (minimum-phase: {ref_text})" if ref_text else ""))


def _inverse_not_applicable(tables):
    df = _table(tables, "other_plants_methods").merge(
        _table(tables, "other_plants")[[PLANTS.plant, PLANTS.zeros_outside_unit_circle]], on=PLANTS.plant)
    inv = df[df[OP_METHODS.method] == "model inverse"]
    nmp, mp = inv[inv[PLANTS.zeros_outside_unit_circle] > 0], inv[inv[PLANTS.zeros_outside_unit_circle] == 0]
    bad = pd.concat([nmp[nmp[OP_METHODS.applicable].astype(bool)], mp[~mp[OP_METHODS.applicable].astype(bool)]])
    per = _per_horizon(tables, lambda h: ~h[OP_HZ.model_inverse_applicable].astype(bool),
                       lambda h: h[OP_HZ.model_inverse_applicable].astype(bool))
    if bad.empty:
        return HOLDS, (f"not applicable on all {len(nmp)} plants with a zero z outside the unit circle at notebook "
                       f"10's horizons (cond(H) > 1e12; it grows like |z|^N), applicable on the {len(mp)} "
                       f"minimum-phase one(s); {per}")
    return FAILS, "counterexamples: " + ", ".join(bad[OP_METHODS.plant]) + f"; {per}"


def _adaptive_where_classical_stalls(tables):
    df = _table(tables, "other_plants_methods")
    final = df.pivot_table(index=OP_METHODS.plant, columns=OP_METHODS.method, values=OP_METHODS.final_ratio, aggfunc="first")
    stalled = df[(df[OP_METHODS.method] == "classical POILC") & df[OP_METHODS.stalls].astype(bool)][OP_METHODS.plant]
    if stalled.empty:
        return NOT_TESTABLE, "classical POILC stalls on none of the plants"
    parts = [f"{p}: {final.loc[p, 'adaptive POILC (P0 = 0)']:.3g} vs {final.loc[p, 'classical POILC']:.3g}"
             for p in stalled]
    bad = [p for p in stalled if not final.loc[p, "adaptive POILC (P0 = 0)"] < final.loc[p, "classical POILC"]]
    return (HOLDS if not bad else FAILS), (f"M = {len(stalled)} plants where classical POILC stalls, "
                                           "||e_n||/||e_0|| adaptive (P0 = 0) vs classical: " + "; ".join(parts))


def _claim(cid: str, claim: str, where: str, criterion: str, figure: str, evaluate, reads: tuple[str, ...]) -> Claim:
    return Claim(cid, f"Beyond the vehicle: {claim}", where, criterion, f"figures/{figure}.png",
                 _same_for_both(evaluate), reads)


PLANT_CLAIMS = [
    _claim("O1", "classical POILC stalls on every plant and horizon where H + H^T is indefinite",
           "Section 3 ties the failure of classical POILC to an indefinite H + H^T",
           "search over the plants of notebook 10 and its horizons (tables/other_plants_stalls.csv); a stall is "
           "a fixed point above the reachable floor (supercav.ilc.stall, the test of claim C3)",
           "10_methods_freeman2005_nmp_facility", _stalls_iff(False),
           reads=("other_plants_stalls",)),
    _claim("O2", "classical POILC does not stall where H + H^T is definite",
           "Section 3 (definite H + H^T: zero convergence)", "as O1, the definite cases",
           "10_methods_moore2006_tutorial", _stalls_iff(True),
           reads=("other_plants_stalls",)),
    _claim("O3", f"the paper's adaptive POILC reaches {TARGET:g} of ||e_0|| on every plant (P_0 = 0 and P_0 = I)",
           "Section 3.1 proposes it as the remedy for indefinite H + H^T",
           "tables/other_plants_methods.csv, trials_to_0.001 within notebook 10's trials",
           "10_methods_owens_chu2010_discrete_nmp", _adaptive_reaches,
           reads=("other_plants_methods",)),
    _claim("O4", "adaptive POILC decreases ||e_j|| monotonically on every plant (perfect model)",
           "eq. (51): the predicted cost", "||e_j+1|| <= ||e_j|| (1 + 1e-9) above the 1e-10 ||e_0|| floor, every "
           "plant, P_0 = 0 and I", "10_methods_owens_chu2010_discrete_nmp", _adaptive_monotone,
           reads=("other_plants_methods",)),
    _claim("O5", f"the corrected Proposition 1 certifies a radius of at least {TARGET:g} at trial 1 on the "
           "non-minimum-phase plants", "Proposition 1, corrected (notebook 05)",
           "r_cert(1) = sigma_min(H) / sigma_max(H) >= 1e-3 (its true value: extended precision below the "
           "double-precision floor) on every plant with a discrete zero outside the unit circle "
           "(tables/other_plants.csv); per horizon: tables/other_plants_horizons.csv", "10_singular_values",
           _certificate_informative, reads=("other_plants", "other_plants_horizons")),
    _claim("O6", "model-inverse ILC is not applicable on the plants with a discrete zero outside the unit circle",
           "peer method of notebook 02", "ModelInverseILC refuses cond(H) > 1e12 on every such plant and runs on "
           "the minimum-phase ones (per horizon: tables/other_plants_horizons.csv)", "10_singular_values",
           _inverse_not_applicable, reads=("other_plants_methods", "other_plants", "other_plants_horizons")),
    _claim("O7", "where classical POILC stalls, the paper's adaptive POILC ends with a smaller error",
           "Section 3.1 (the remedy)", "final ||e_n|| / ||e_0|| of adaptive POILC (P_0 = 0) below classical "
           "POILC's on every plant of notebook 10 where classical POILC stalls (a fixed point, "
           "supercav.ilc.stall)",
           "10_methods_double_mass", _adaptive_where_classical_stalls,
           reads=("other_plants_methods",)),
]


def evaluate_plant_claims(tables_dir: str | Path) -> pd.DataFrame:
    """Evaluate :data:`PLANT_CLAIMS` from notebook 10's tables (missing tables: "not evaluated")."""
    return evaluate_claim_rows(PLANT_CLAIMS, read_tables(tables_dir, TABLES))
