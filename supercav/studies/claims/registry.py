"""The one registry of the claims rows: C, P, B and O side by side, each evaluated once.

A row (:class:`Row`) is its claim (:class:`~supercav.studies.claims.base.Claim`: wording, criterion,
evaluator and the tables it reads) joined with its place in the choice space
(:class:`~supercav.studies.claims.space.RowSpace`: the choices it depends on, its falsifier, why it is
true by construction, where on the grids it holds). :data:`ROWS` holds every row in the table's order;
:func:`evaluate_rows` reads every table the chosen rows need once, evaluates each row once and adds
the choice columns. Notebook 07 builds the claims table with it; notebook 10 shows its O rows with
the same call, so both show the same verdicts.

Where the rows are defined: C and P rows in :mod:`~supercav.studies.claims.paper`, B rows in
:mod:`~supercav.studies.claims.nonlinear`, O rows in :mod:`~supercav.studies.claims.other_plants`, F rows in
:mod:`~supercav.studies.claims.fair`,
their choice space in :mod:`~supercav.studies.claims.space`.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import pandas as pd

from supercav.studies.claims.base import VARIANTS, Claim, evaluate_claim_rows, read_tables, tables_read
from supercav.studies.claims.fair import FAIR_CLAIMS
from supercav.studies.claims.nonlinear import BEYOND_CLAIMS, SUMMARY, with_bounds_filled
from supercav.studies.claims.other_plants import PLANT_CLAIMS
from supercav.studies.claims.paper import CLAIMS, SWEEPS_USED, TABLES_USED
from supercav.studies.claims.space import REGION_SWEEPS, REGION_TABLES, ROW_SPACE, RowSpace, add_choice_columns

__all__ = ["Row", "GROUPS", "ROWS", "row", "load_tables", "evaluate_rows", "evaluate_claims"]

#: The rows by group, in the claims table's order: the paper's (C, P), beyond the paper on the
#: nonlinear vehicle (B, notebook 08), beyond the vehicle on other plants (O, notebook 10), other
#: plants judged fairly (F, notebook 11).
GROUPS: dict[str, tuple[Claim, ...]] = {"paper": tuple(CLAIMS), "nonlinear": tuple(BEYOND_CLAIMS),
                                         "other_plants": tuple(PLANT_CLAIMS), "fair": tuple(FAIR_CLAIMS)}


@dataclass(frozen=True)
class Row:
    """One row of the claims table: its claim and its choice space."""

    claim: Claim
    space: RowSpace
    group: str

    @property
    def claim_id(self) -> str:
        return self.claim.claim_id

    @property
    def reads(self) -> tuple[str, ...]:
        """The tables the verdict reads (``tables/NAME.csv``; ``sweep:NAME`` a committed sweep)."""
        return self.claim.reads

    @property
    def choices(self) -> tuple[str, ...]:
        """Keys of :data:`supercav.studies.claims.space.CHOICES` the verdict depends on."""
        return self.space.choices

    @property
    def falsifier(self) -> str:
        """The outcome that would make the row fail."""
        return self.space.falsifier


def _rows() -> tuple[Row, ...]:
    ids = [c.claim_id for claims in GROUPS.values() for c in claims]
    if len(set(ids)) != len(ids) or set(ids) != set(ROW_SPACE):
        raise ValueError(f"the claims rows {sorted(set(ids) ^ set(ROW_SPACE))} are not each declared once in "
                         "supercav.studies.claims.space.ROW_SPACE, or an id is used twice")
    return tuple(Row(c, ROW_SPACE[c.claim_id], group) for group, claims in GROUPS.items() for c in claims)


#: Every row, in the claims table's order.
ROWS: tuple[Row, ...] = _rows()


def row(claim_id: str) -> Row:
    """The row ``claim_id`` of :data:`ROWS`."""
    found = [r for r in ROWS if r.claim_id == claim_id]
    if not found:
        raise KeyError(f"no claims row {claim_id!r}; known: {', '.join(r.claim_id for r in ROWS)}")
    return found[0]


def load_tables(tables_dir: str | Path, names, sweeps_dir: str | Path | None = None,
                root: str | Path | None = None, sweeps=()) -> dict:
    """Read the CSV tables ``names`` (``tables_dir/NAME.csv``); a missing table maps to None.

    With ``sweeps_dir`` the committed sweeps ``sweeps`` are read too, as ``"sweep:NAME"`` (their
    ``results.csv``, or the finished part), and, with ``root``, ``"sweep_status"`` says whether their
    inputs are still current (against the files under ``root``).
    """
    out = read_tables(tables_dir, names)
    if sweeps_dir is not None:
        from supercav.studies.sweep_report import read_results, sweep_status

        for name in sweeps:
            out[f"sweep:{name}"] = read_results(sweeps_dir, name)
        if root is not None:
            out["sweep_status"] = sweep_status(sweeps_dir, root, sweeps)
    return out


def evaluate_rows(tables_dir: str | Path, sweeps_dir: str | Path | None = None, root: str | Path | None = None,
                  groups=tuple(GROUPS), variants=VARIANTS) -> pd.DataFrame:
    """The claims table of the rows of ``groups``: each row evaluated once, with its choice columns.

    Every table the rows read (:attr:`Row.reads`) and their regions read
    (:data:`~supercav.studies.claims.space.REGION_TABLES`, ``REGION_SWEEPS``) is read once from
    ``tables_dir`` (and the committed sweeps from ``sweeps_dir``; ``root`` for whether they are
    current). A missing table gives "not evaluated" (naming it), never a silent pass.

    Returns
    -------
    DataFrame
        claim_id, claim, where, criterion, choices, falsifier, verdict_<variant>,
        evidence_<variant>, where_<variant>, figure (:func:`~supercav.studies.claims.space.add_choice_columns`).
    """
    unknown = [g for g in groups if g not in GROUPS]
    if unknown:
        raise ValueError(f"groups: expected some of {', '.join(GROUPS)}, got {', '.join(map(repr, unknown))}")
    chosen = [r for r in ROWS if r.group in groups]
    names, sweeps = tables_read(r.claim for r in chosen)
    names += tuple(n for n in REGION_TABLES if n not in names)
    sweeps += tuple(n for n in REGION_SWEEPS if n not in sweeps)
    tables = load_tables(tables_dir, names, sweeps_dir=sweeps_dir, root=root, sweeps=sweeps)
    verdict_tables = dict(tables)  # the B rows read the nonlinear summary with its bounds filled in
    if verdict_tables.get(SUMMARY[:-4]) is not None:
        verdict_tables[SUMMARY[:-4]] = with_bounds_filled(verdict_tables[SUMMARY[:-4]])
    claims = evaluate_claim_rows([r.claim for r in chosen], verdict_tables, variants)
    return add_choice_columns(claims, tables, variants)


def evaluate_claims(tables_dir: str | Path, variants=VARIANTS, sweeps_dir: str | Path | None = None,
                    root: str | Path | None = None) -> pd.DataFrame:
    """The paper's rows (C, P) alone, without the choice columns (tests; notebook 07 uses :func:`evaluate_rows`).

    Returns
    -------
    DataFrame
        claim_id, claim, where, criterion, verdict_<variant>, evidence_<variant>, figure.
    """
    tables = load_tables(tables_dir, TABLES_USED, sweeps_dir=sweeps_dir, root=root, sweeps=SWEEPS_USED)
    return evaluate_claim_rows(CLAIMS, tables, variants)
