"""The claims table: every row (C, P, B, O), its verdict per model variant, its choices and falsifier.

One home for the claims. Open :mod:`~supercav.studies.claims.registry` first: :data:`ROWS` lists every
row with the tables it reads, the choices it depends on and how it could fail, and
:func:`evaluate_rows` evaluates each row once (notebook 07).

Modules
-------
base          A row (:class:`Claim`), the verdicts, reading the tables, evaluating rows.
paper         Rows C and P: the paper's claims (notebooks 01-05), and the paper's errata.
nonlinear     Rows B: beyond the paper, the nonlinear vehicle (notebook 08).
other_plants  Rows O: beyond the vehicle, the plants of notebook 10.
fair          Rows F: other plants judged fairly (notebook 11).
space         The choices the paper leaves open, and per row its choices, falsifier and region.
registry      The rows side by side (:data:`ROWS`) and :func:`evaluate_rows`.
render        The table as text: ``tables/claims.csv`` and ``.md``, the summary's section.

The tables a row reads are written by the notebooks through the studies; each table's columns are
declared once beside the function that writes it, as a :class:`supercav.report.tables.Columns` (e.g.
:data:`supercav.studies.case1.CASE1_SETUP`, ``CASE1_SETUP.HHt_verdict == "HHt_verdict"``), and the rows
index the tables by those attributes, never by a string (tests/test_claims_columns.py).
"""

from supercav.studies.claims.base import (FAILS, HOLDS, NOT_EVALUATED, NOT_TESTABLE, PARTLY, TRUE_BY_CONSTRUCTION,
                                          VARIANTS, VERDICTS, Claim, bound_text, evaluate_claim_rows, headline)
from supercav.studies.claims.fair import FAIR_CLAIMS, FAIR_TABLES, evaluate_fair_claims
from supercav.studies.claims.nonlinear import BEYOND_CLAIMS, evaluate_beyond_claims
from supercav.studies.claims.other_plants import PLANT_CLAIMS, evaluate_plant_claims
from supercav.studies.claims.paper import CLAIMS, PAPER_ERRATA, SWEEPS_USED, TABLES_USED, paper_errata_table
from supercav.studies.claims.registry import GROUPS, ROWS, Row, evaluate_claims, evaluate_rows, load_tables, row
from supercav.studies.claims.render import claims_markdown, compact_where, where_label, write_claims
from supercav.studies.claims.space import CHOICES, ROW_SPACE, RowSpace, add_choice_columns, region_text

__all__ = ["Claim", "CLAIMS", "BEYOND_CLAIMS", "PLANT_CLAIMS", "FAIR_CLAIMS", "FAIR_TABLES", "evaluate_fair_claims", "ROWS", "Row", "GROUPS", "row", "evaluate_rows",
           "evaluate_claims", "evaluate_beyond_claims", "evaluate_plant_claims", "evaluate_claim_rows", "load_tables",
           "TABLES_USED", "SWEEPS_USED", "claims_markdown", "write_claims", "compact_where", "where_label",
           "PAPER_ERRATA", "paper_errata_table", "VARIANTS", "VERDICTS", "HOLDS", "FAILS", "PARTLY", "NOT_TESTABLE",
           "NOT_EVALUATED", "TRUE_BY_CONSTRUCTION", "headline", "bound_text", "CHOICES", "ROW_SPACE", "RowSpace",
           "add_choice_columns", "region_text"]
