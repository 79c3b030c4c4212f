"""The claims' common ground: a row (:class:`Claim`), the verdicts, reading the tables, evaluating rows.

Verdicts: ``holds``, ``fails``, ``partly`` (holds only in part, or only literally),
``not testable`` (the experiment ran but could not exercise the claim, e.g. its premise does
not arise or trial 0 already left the model's domain; the evidence gives the reason),
``not evaluated`` (a table or a value the verdict needs is missing, or NaN) and ``true by
construction`` (the row cannot fail: :mod:`supercav.studies.claims.space` gives the reason). A claim
that is a bound is judged by the worst case found, not by a share of samples.
"""

from __future__ import annotations

import re
from dataclasses import dataclass
from pathlib import Path
from typing import Callable

import numpy as np
import pandas as pd

from supercav.report.tables import Columns

__all__ = ["Claim", "CLAIMS_TABLE", "claims_columns", "VARIANTS", "HOLDS", "FAILS", "PARTLY", "NOT_TESTABLE", "NOT_EVALUATED", "TRUE_BY_CONSTRUCTION",
           "VERDICTS", "bound_text", "headline", "read_tables", "tables_read", "evaluate_claim_rows"]

VARIANTS = ("paper", "consistent")
HOLDS, FAILS, PARTLY, NOT_TESTABLE, NOT_EVALUATED = "holds", "fails", "partly", "not testable", "not evaluated"
#: A row that cannot fail (supercav.studies.claims.space.ROW_SPACE gives the reason).
TRUE_BY_CONSTRUCTION = "true by construction"
#: Every verdict a row may have.
VERDICTS = (HOLDS, FAILS, PARTLY, NOT_TESTABLE, NOT_EVALUATED, TRUE_BY_CONSTRUCTION)


def claims_columns(variants=VARIANTS) -> tuple[str, ...]:
    """The claims table's columns (``tables/claims.csv``) for ``variants``: written by
    :func:`evaluate_claim_rows` and :func:`supercav.studies.claims.space.add_choice_columns`
    (``choices``, ``falsifier``, ``where_<variant>``)."""
    per_variant = tuple(f"{kind}_{v}" for v in variants for kind in ("verdict", "evidence", "where"))
    return ("claim_id", "claim", "where", "criterion", "choices", "falsifier", *per_variant, "figure")


#: Columns of ``tables/claims.csv`` (notebook 07), by name; per variant ``verdict_<v>``, ``evidence_<v>``,
#: ``where_<v>`` (``CLAIMS_TABLE.verdict_paper``).
CLAIMS_TABLE = Columns(claims_columns(), table="claims")
#: A NaN in the evidence means a number the verdict was computed from is NaN (issue 19).
_NAN = re.compile(r"\bnan\b", re.IGNORECASE)


@dataclass(frozen=True)
class Claim:
    """One claim: id, wording, where it is made, criterion, figure, its evaluator and the tables it reads.

    ``evaluate(tables, variant)`` returns (verdict, evidence text). ``reads``: the names of the
    tables the evaluator may read (``tables/NAME.csv``; ``"sweep:NAME"`` a committed sweep's results,
    ``"sweep_status"`` whether their inputs are current), checked by tests/test_claims_registry.py.
    """

    claim_id: str
    claim: str
    where: str
    criterion: str
    figure: str
    evaluate: Callable[[dict, str], tuple[str, str]]
    reads: tuple[str, ...] = ()


class _Missing(Exception):
    pass


class _NotFinite(Exception):
    """A value a verdict needs is NaN or infinite."""


def _finite(x, what: str) -> float:
    """``float(x)``, or :class:`_NotFinite` naming ``what`` when it is NaN or infinite."""
    x = float(x)
    if not np.isfinite(x):
        raise _NotFinite(f"{what} is {x}")
    return x


def _count(values, what: str):
    """A table's count (or column of counts) as ``int``; :class:`_NotFinite` naming ``what`` if NaN or not a number."""
    number = pd.to_numeric(values, errors="coerce")
    if not np.all(np.isfinite(np.asarray(number, dtype=float))):
        raise _NotFinite(f"{what} is not a count (NaN, missing or not a number)")
    return number.astype(int) if isinstance(number, pd.Series) else int(number)


def bound_text(value: float, bound: float) -> str:
    """``"<= bound"`` for a rounding-level quantity known to be below ``bound`` (a re-run cannot
    change the text), else the value itself.

    Examples
    --------
    >>> bound_text(3.6e-15, 1e-13), bound_text(2e-9, 1e-13)
    ('<= 1e-13', '2e-9')
    """
    return f"<= {bound:.0e}".replace("e-0", "e-") if value <= bound else f"{value:.1g}".replace("e-0", "e-")


def headline(evidence: str) -> str:
    """The evidence up to its first top-level ``"; "`` (not inside brackets): the summary's line.

    Examples
    --------
    >>> headline("a (b; c); d")
    'a (b; c)'
    """
    depth = 0
    for i, ch in enumerate(evidence):
        if ch in "([":
            depth += 1
        elif ch in ")]":
            depth = max(0, depth - 1)
        elif ch == ";" and depth == 0 and evidence[i + 1:i + 2] == " ":
            return evidence[:i]
    return evidence


def _table(tables: dict, name: str) -> pd.DataFrame:
    if tables.get(name) is None:
        raise _Missing(name)
    return tables[name]


def _rows(df: pd.DataFrame, **eq) -> pd.DataFrame:
    mask = np.ones(len(df), dtype=bool)
    for k, v in eq.items():
        col = df[k]
        mask &= (col.isna().to_numpy() if (isinstance(v, float) and np.isnan(v)) else (col == v).to_numpy())
    return df[mask]


def _truthy(col: pd.Series) -> pd.Series:
    return col.astype(str).str.lower().isin(["true", "1", "yes"])



def read_tables(tables_dir: str | Path, names) -> dict:
    """The CSV tables ``names`` (``tables_dir/NAME.csv``); a missing table maps to None.

    The committed sweeps are read by :func:`supercav.studies.claims.registry.load_tables`.
    """
    tables_dir = Path(tables_dir)
    return {name: pd.read_csv(tables_dir / f"{name}.csv") if (tables_dir / f"{name}.csv").is_file() else None
            for name in names}


def tables_read(claims) -> tuple[tuple[str, ...], tuple[str, ...]]:
    """(tables, sweeps) that ``claims`` read (:attr:`Claim.reads`), each once, in the rows' order."""
    names = dict.fromkeys(n for c in claims for n in c.reads)
    return (tuple(n for n in names if ":" not in n and n != "sweep_status"),
            tuple(n.split(":", 1)[1] for n in names if n.startswith("sweep:")))


def _verdict_of(claim: Claim, tables: dict, variant: str) -> tuple[str, str]:
    """(verdict, evidence) of one claim and variant, with every failure mode made explicit."""
    try:
        verdict, evidence = claim.evaluate(tables, variant)
    except _Missing as exc:
        return NOT_EVALUATED, f"table {exc} missing"
    except _NotFinite as exc:
        return NOT_EVALUATED, f"a value the verdict needs is not finite: {exc}"
    except (KeyError, IndexError) as exc:
        return NOT_EVALUATED, f"needed data absent ({exc!r})"
    if verdict not in VERDICTS:
        raise ValueError(f"claim {claim.claim_id}: verdict {verdict!r} is not one of {VERDICTS}")
    if verdict != NOT_EVALUATED and _NAN.search(evidence):
        return NOT_EVALUATED, f"a number the verdict is computed from is NaN: {evidence}"
    return verdict, evidence


def evaluate_claim_rows(claims, tables: dict, variants=VARIANTS) -> pd.DataFrame:
    """The claims table for ``claims``: each evaluated per variant on the loaded ``tables``.

    A claim whose table is absent, whose table lacks the rows it needs, or whose verdict would
    rest on a NaN, is "not evaluated" with the reason. Used by :func:`supercav.studies.claims.registry.evaluate_rows` (every row at once) and the
    per-group ``evaluate_*`` functions.

    Returns
    -------
    DataFrame
        claim_id, claim, where, criterion, verdict_<variant>, evidence_<variant>, figure.
    """
    rows = []
    for c in claims:
        row = {CLAIMS_TABLE.claim_id: c.claim_id, CLAIMS_TABLE.claim: c.claim, CLAIMS_TABLE.where: c.where,
               CLAIMS_TABLE.criterion: c.criterion}
        for v in variants:
            row[f"verdict_{v}"], row[f"evidence_{v}"] = _verdict_of(c, tables, v)
        row[CLAIMS_TABLE.figure] = c.figure
        rows.append(row)
    return pd.DataFrame(rows)

