"""Claims rows F1-F3: other plants judged fairly (notebook 11's tables).

Rows of the registry (:mod:`supercav.studies.claims.registry`, group ``fair``), evaluated from the tables notebook 11
writes: ``nmp_family`` (the family of non-minimum-phase plants, both references), ``tuned_peers`` (each
method's rule member per plant) and ``speed_robustness`` (every method over its tuning family). The
statements are those of notebook 11's ``nmp_family_summary``, counted by the same function
(:func:`supercav.studies.fair_comparison.family_summary`), so the claims table and that table cannot
disagree. Notebook 07 appends these rows to the claims table; a missing table gives "not evaluated".

* F1: adaptive POILC reaches 1e-3 of the learnable part wherever norm-optimal ILC does (family members
  and the plants' rule members; P_0 = 0 and P_0 = I: "partly" when one of them holds);
* F2: the plateau ||e_n|| equals the unlearnable part ||e*|| within 1 % on the runs that reach the
  target with ||e*|| >= 1e-3 ||e_0|| (the other counts of notebook 11 as context);
* F3: the paper's adaptive POILC (P_0 = 0) is on the speed-robustness front of the vehicle (per variant:
  ``vehicle_paper``, ``vehicle_consistent``).
"""

from __future__ import annotations

from pathlib import Path

import pandas as pd

from supercav.ilc.learnable import DEFAULT_TARGET
from supercav.studies.fair_comparison import FAMILY_SUMMARY as FAMILY, SPEED_ROBUSTNESS as FRONT
from supercav.studies.claims.base import (FAILS, HOLDS, NOT_TESTABLE, PARTLY, Claim, _table, evaluate_claim_rows,
                                          read_tables)

__all__ = ["FAIR_TABLES", "FAIR_CLAIMS", "fair_summary", "evaluate_fair_claims"]

#: Notebook 11's tables the rows read.
FAIR_TABLES = ("nmp_family", "tuned_peers", "speed_robustness")
ADAPTIVE = ("adaptive POILC (P0 = 0)", "adaptive POILC (P0 = I)")


def fair_summary(tables: dict) -> pd.DataFrame:
    """Notebook 11's ``nmp_family_summary`` recomputed from its three tables (the rows' one source)."""
    from supercav.studies.fair_comparison import family_summary  # on use: it imports the vehicle and the sweeps

    return family_summary(_table(tables, "nmp_family"), _table(tables, "tuned_peers"),
                          _table(tables, "speed_robustness"), DEFAULT_TARGET)


def _row(summary: pd.DataFrame, starts: str, contains: str = "") -> pd.Series:
    rows = summary[summary[FAMILY.statement].str.startswith(starts) & summary[FAMILY.statement].str.contains(contains,
                                                                                                    regex=False)]
    if rows.empty:
        raise KeyError(f"nmp_family_summary: no statement {starts!r} ... {contains!r}")
    return rows.iloc[0]


def _counts(r: pd.Series) -> str:
    text = f"{int(r[FAMILY.holds_in])} of {int(r[FAMILY.cases])}"
    return text + (f" (not: {r[FAMILY.counterexamples]})" if isinstance(r[FAMILY.counterexamples], str) and r[FAMILY.counterexamples]
                   else "")


def _reaches_where_norm_optimal(tables, variant):
    """F1: both starts over the family and the plants' rule members."""
    s = fair_summary(tables)
    parts, held = [], []
    for m in ADAPTIVE:
        fam, plants = _row(s, m, "(family)"), _row(s, m, "(plants")
        if int(fam[FAMILY.cases]) + int(plants[FAMILY.cases]) == 0:
            return NOT_TESTABLE, "norm-optimal ILC reaches the target on no member and no plant"
        ok = fam[FAMILY.verdict] == HOLDS and plants[FAMILY.verdict] == HOLDS
        held.append(ok)
        parts.append(f"{m}: family members {_counts(fam)}, plants (rule members) {_counts(plants)}")
    verdict = HOLDS if all(held) else PARTLY if any(held) else FAILS
    return verdict, (f"where norm-optimal ILC reaches {DEFAULT_TARGET:g} of the learnable part, "
                     + "; ".join(parts))


def _plateau_is_unlearnable(tables, variant):
    """F2: the first plateau statement is the criterion, the two others are context."""
    s = fair_summary(tables)
    rows = s[s[FAMILY.statement].str.startswith("the plateau")]
    if rows.empty:
        raise KeyError("nmp_family_summary: no plateau statement")
    main = rows.iloc[0]
    if int(main[FAMILY.cases]) == 0:
        return NOT_TESTABLE, "no run reaches the target with ||e*|| >= 1e-3 ||e_0||"
    verdict = HOLDS if int(main[FAMILY.holds_in]) == int(main[FAMILY.cases]) else FAILS
    context = "; ".join(f"{r[FAMILY.statement].split('(', 1)[1].rstrip(')')}: {int(r[FAMILY.holds_in])} of "
                        f"{int(r[FAMILY.cases])} "
                        f"({r[FAMILY.verdict].split('; ', 1)[-1]})" for r in rows.iloc[1:].to_dict("records"))
    return verdict, (f"within 1 % in {int(main[FAMILY.holds_in])} of the M = {int(main[FAMILY.cases])} family runs "
                     "that reach "
                     f"the target with ||e*|| >= 1e-3 ||e_0|| ({main[FAMILY.verdict].split('; ', 1)[-1]}); {context}")


def _on_the_front(tables, variant):
    """F3: the variant's vehicle, adaptive POILC (P0 = 0) over its tuning family."""
    s = fair_summary(tables)
    r = _row(s, "the paper's adaptive POILC", f"front of vehicle_{variant}")
    if int(r[FAMILY.cases]) == 0:
        raise KeyError(f"speed_robustness: no adaptive POILC (P0 = 0) rows of vehicle_{variant}")
    front = _table(tables, "speed_robustness")
    f = front[(front[FRONT.plant] == f"vehicle_{variant}") & (front[FRONT.method] == ADAPTIVE[0])]
    trials = pd.to_numeric(f[FRONT.trials_to_1e_3], errors="coerce")
    tunings = "; ".join(f"w / ||H e_0||^2 = {k:g}: " + (f"{t:g} trials" if pd.notna(t) else "1e-3 not reached")
                        + f", radius_min {rad:.3g}" for k, t, rad in zip(f[FRONT.tuning], trials, f[FRONT.radius_min]))
    verdict = HOLDS if int(r[FAMILY.holds_in]) > 0 else FAILS
    return verdict, (f"{int(r[FAMILY.holds_in])} of its {int(r[FAMILY.cases])} tunings on the front of "
                     f"vehicle_{variant} "
                     f"{r[FAMILY.verdict].split(' ', 1)[1]}; {tunings}")


def _claim(cid: str, claim: str, where: str, criterion: str, figure: str, evaluate) -> Claim:
    return Claim(cid, f"Judged fairly: {claim}", where, criterion, f"figures/{figure}.png", evaluate, FAIR_TABLES)


FAIR_CLAIMS = [
    _claim("F1", f"adaptive POILC reaches {DEFAULT_TARGET:g} of the learnable part wherever norm-optimal ILC does "
           "(P_0 = 0 and P_0 = I)", "Section 3.1 proposes it as the remedy; notebook 11 (issue 31)",
           "tables/nmp_family.csv (every member of the non-minimum-phase family, both references, rule members) "
           "and tables/tuned_peers.csv (the plants and the vehicle, rule members): trials to 1e-3 of "
           "||e_0 - e*|| finite for adaptive POILC wherever it is for norm-optimal ILC (r = 0.01 ||H||^2)",
           "11_family_trials", _reaches_where_norm_optimal),
    _claim("F2", "where a plant has an unlearnable part, the plateau equals it",
           "notebook 10 read the plateau of non-minimum-phase plants as slow learning; notebook 11 (issue 31)",
           "tables/nmp_family.csv: | ||e_n|| - ||e*|| | / ||e*|| <= 1e-2 on every run that reaches 1e-3 of the "
           "learnable part with ||e*|| >= 1e-3 ||e_0||", "11_family_learnable", _plateau_is_unlearnable),
    _claim("F3", "the paper's adaptive POILC (P_0 = 0) is on the speed-robustness front of the vehicle",
           "Section 3.3 (Proposition 1: robustness); notebook 11 (issue 31)",
           "tables/speed_robustness.csv: at least one of its tunings (w / ||H e_0||^2) is Pareto-optimal in "
           "(trials to 1e-3 of the learnable part, radius_min) among every method's family on the variant's "
           "vehicle", "11_front_vehicle_paper", _on_the_front),
]


def evaluate_fair_claims(tables_dir: str | Path, variants=("paper", "consistent")) -> pd.DataFrame:
    """Evaluate :data:`FAIR_CLAIMS` from notebook 11's tables in ``tables_dir`` (missing: "not evaluated")."""
    return evaluate_claim_rows(FAIR_CLAIMS, read_tables(tables_dir, FAIR_TABLES), variants)
