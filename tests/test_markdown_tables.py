"""Every Markdown table the repository writes renders with the columns its header announces.

A bare ``|`` inside a cell (``||Delta||``, ``||P_1 - P_0||_2``) splits the cell on a code
host: GitHub then drops the extra cells and the row loses its verdict. All tables go
through :func:`supercav.report.tables.markdown_table`, which escapes every header and cell.
"""

import numpy as np
import pandas as pd
import pytest
from hypothesis import given, strategies as st

from supercav.studies.claims import claims_markdown, evaluate_claims
from supercav.report.tables import escape_cell, markdown_table, to_markdown, write_table

from markdown_check import markdown_table_problems, markdown_tables, split_markdown_row

from conftest import ROOT

PIPE_TEXT = st.text(alphabet=st.sampled_from(list("ab |\\`*_-\n")), max_size=20)


@given(st.lists(PIPE_TEXT, min_size=1, max_size=6))
def test_escaped_row_splits_back_into_the_same_number_of_cells(cells):
    header = [f"h{i}" for i in range(len(cells))]
    (table,) = markdown_tables(markdown_table(header, [cells]))
    assert len(table["header"]) == len(cells)
    assert [len(c) for _, c in table["rows"]] == [len(cells)]


def test_escape_keeps_markdown_and_existing_escapes():
    assert escape_cell("**holds**") == "**holds**"
    assert escape_cell("a \\| b") == "a \\| b"          # already escaped: not doubled
    assert escape_cell("||e||\nnext") == "\\|\\|e\\|\\| next"


def test_split_follows_the_unescaped_pipes():
    assert split_markdown_row("| a | b \\| c | `d` |") == ["a", "b \\| c", "`d`"]
    assert split_markdown_row("| ||x|| |") == ["", "", "x", "", ""]


def test_to_markdown_escapes_headers_and_cells(tmp_path):
    df = pd.DataFrame({"||P_1 - P_0||_2": [1.5, np.nan], "what": ["||Delta|| < 1", "a|b"], "ok": [True, False]})
    write_table(df, tmp_path, "pipes", title="title with | pipe")
    text = (tmp_path / "tables" / "pipes.md").read_text()
    (table,) = markdown_tables(text)
    assert len(table["header"]) == 3 and all(len(c) == 3 for _, c in table["rows"])
    assert markdown_table_problems(tmp_path) == []


def test_row_length_mismatch_is_an_error():
    with pytest.raises(ValueError, match="row 0 has 1 cells, the header has 2"):
        markdown_table(["a", "b"], [["x"]])


def test_detector_flags_a_table_broken_by_a_bare_pipe(tmp_path):
    (tmp_path / "bad.md").write_text("| id | claim |\n|---|---|\n| C9 | ||Delta|| < 1 |\n")
    problems = markdown_table_problems(tmp_path)
    assert problems == ["bad.md:3: 6 cells, header (line 1) has 2"]


def test_claims_section_renders_from_the_committed_tables(tmp_path):
    """The claims section written afresh from reports/tables has 4 cells in every row
    (id, claim, the two verdicts; the evidence follows in a list below the table, then the glossary)."""
    claims = evaluate_claims(ROOT / "reports" / "tables")
    assert claims["claim"].str.contains("\\|\\|", regex=True).any()  # the case that broke
    (tmp_path / "07_claims.md").write_text(claims_markdown(claims))
    table, glossary = markdown_tables((tmp_path / "07_claims.md").read_text())
    assert len(table["header"]) == 4 and len(table["rows"]) == len(claims)
    assert glossary["header"] == ["symbol", "meaning"]
    assert markdown_table_problems(tmp_path) == []


def test_csv_digits_sets_the_significant_digits_of_one_table(tmp_path):
    df = pd.DataFrame({"ratio": [9.19321413224e-06, 9.19321413226e-06], "name": ["a", "b"]})
    write_table(df, tmp_path, "full", markdown=False)
    write_table(df, tmp_path, "eight", markdown=False, csv_digits=8)
    full = (tmp_path / "tables/full.csv").read_text().splitlines()
    eight = (tmp_path / "tables/eight.csv").read_text().splitlines()
    assert full[1:] == ["9.19321413224e-06,a", "9.19321413226e-06,b"]
    # the two differ at the 12th digit only: at 8 digits they are one value
    assert eight[1:] == ["9.1932141e-06,a", "9.1932141e-06,b"]
    with pytest.raises(ValueError, match="csv_digits"):
        write_table(df, tmp_path, "bad", csv_digits=0)


def test_design_sensitivity_is_written_with_8_significant_digits():
    header, *rows = (ROOT / "reports/tables/design_sensitivity.csv").read_text().splitlines()
    columns = [header.split(",").index(c) for c in ("classical_final_ratio", "final_sym_rayleigh")]
    mantissas = [r.split(",")[i].split("e")[0].lstrip("-") for r in rows for i in columns]
    digits = [len(m.replace(".", "").lstrip("0")) for m in mantissas if m not in ("0",)]
    assert digits and max(digits) <= 8


def test_every_markdown_table_under_reports_renders():
    """Every table of the committed reports/ (the summary README.md too) has its header's cell count."""
    assert markdown_table_problems(ROOT / "reports") == []
