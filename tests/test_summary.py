"""reports/README.md as a one-minute summary: the committed page is what the code renders, in
order, small, linking every table; a new notebook's outputs appear; banners for reduced runs.
"""

import json
import re
import stat
from collections import namedtuple
from pathlib import Path

import pytest

from supercav.runner.summary import SUMMARY_NAME, SUMMARY_SIZE_LIMIT, render_summary, write_summary

ROOT = Path(__file__).resolve().parents[1]
REPORTS = ROOT / "reports"
COMMITTED = (REPORTS / SUMMARY_NAME).read_text(encoding="utf-8")
ORDER = ["## Claims of the paper", "## Figures of the paper", "## Errata",
         "## Notebooks, tables and figures", "## Environment", "## Timing tables"]

#: The fields of ``notebook_params.Notebook`` the summary reads.
Row = namedtuple("Row", "name outputs timing_outputs description executed_path")


def row(name, outputs=(), timing_outputs=(), description="x"):
    return Row(name, tuple(outputs), tuple(timing_outputs), description, f"notebooks/{name}.ipynb")


def test_the_committed_summary_is_what_the_code_renders_from_the_committed_reports():
    from supercav.studies import notebook_params

    if not hasattr(notebook_params, "NOTEBOOKS") or not hasattr(notebook_params.NOTEBOOKS[0], "outputs"):
        pytest.skip("notebook_params.NOTEBOOKS (the Notebook rows of branch i24-params) is not merged yet")
    assert render_summary(REPORTS, notebook_params.NOTEBOOKS, ROOT) == COMMITTED


def test_committed_summary_is_small_and_in_order():
    assert len(COMMITTED.encode("utf-8")) < SUMMARY_SIZE_LIMIT == 25_000
    headings = [line for line in COMMITTED.splitlines() if line.startswith("## ")]
    positions = [next(i for i, h in enumerate(headings) if h.startswith(want)) for want in ORDER]
    assert positions == sorted(positions) and positions[0] == 0, headings  # the claims first
    assert headings[-1] == "## Timing tables"
    assert "Quick run" not in COMMITTED and "Non-default" not in COMMITTED  # a full run: no banner


def test_committed_summary_inlines_figures_2_to_7_and_links_every_table():
    inlined = re.findall(r'<img src="figures/(fig(\d+)_[^"]+)" alt="[^"]+" width="(\d+)"', COMMITTED)
    assert sorted({int(n) for _, n, _ in inlined}) == [2, 3, 4, 5, 6, 7]
    assert COMMITTED.count("<img ") == len(inlined)
    for stem in sorted({p.stem for p in (REPORTS / "tables").iterdir() if p.suffix in (".md", ".csv")}):
        rels = [f"tables/{stem}{ext}" for ext in (".md", ".csv") if (REPORTS / "tables" / f"{stem}{ext}").is_file()]
        assert any(f"]({rel})" in COMMITTED for rel in rels), stem
    errata = COMMITTED.index("## Errata")
    for path in sorted((REPORTS / "tables").glob("*errata*.md")):
        assert f"Full table: [tables/{path.name}]" in COMMITTED[errata:]
    timing = COMMITTED.index("## Timing tables")
    for rel in ("tables/benchmarks.md", "tables/scaling_cost.csv"):
        assert COMMITTED.index(f"({rel})") > timing, rel


def _executed(out, name, parameters):
    path = out / "notebooks" / f"{name}.ipynb"
    path.parent.mkdir(parents=True, exist_ok=True)
    nb = {"cells": [], "metadata": {"papermill": {"parameters": {**parameters, "out_dir": "reports"}}},
          "nbformat": 4, "nbformat_minor": 5}
    path.write_text(json.dumps(nb), encoding="utf-8")


def _write(out, rel, text="x"):
    path = out / rel
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(text, encoding="utf-8")


def test_a_new_notebook_and_its_tables_appear_and_a_quick_run_says_so(tmp_path):
    out = tmp_path / "reports"
    big_rows = "".join(f"| {i} | {i * i} |\n" for i in range(20000))  # ~300 KB: linked, never inlined
    nb10 = row("10_prop1", ("tables/prop1_counterexamples.csv", "tables/prop1_counterexamples.md",
                            "figures/10_worst_case.png"), ("tables/prop1_search_time.csv",),
               "Proposition 1: counterexample search")
    _write(out, "tables/prop1_counterexamples.md", "**Worst cases found**\n\n| a | b |\n|---|---|\n" + big_rows)
    _write(out, "tables/prop1_counterexamples.csv", "a,b\n1,2\n3,4\n")
    _write(out, "figures/10_worst_case.png")
    _write(out, "tables/prop1_search_time.csv", "n,seconds\n1,0.5\n")
    _write(out, "tables/design_sensitivity.md", "**Sensitivity**\n\n| x |\n|---|\n| 7 |\n")
    _write(out, "summary_sections/10_prop1.md", "## Proposition 1 search\n\nNo counterexample among 3.\n")
    _write(out, "summary_sections/07_claims.md", "## Claims of the paper, checked\n\n| id |\n|---|\n| C1 |\n")
    (out / "tables" / "linked.md").symlink_to(tmp_path / "outside.md")  # a link is not listed
    _executed(out, "10_prop1", {"n_cases": 3})
    text = render_summary(out, [row("07_claims", ("tables/claims.csv",)), nb10], tmp_path, quick=True)
    assert len(text.encode()) < 5000 and "| 19999 |" not in text and "tables/linked" not in text
    # only the claims sections are inlined; other summary sections are linked from the index
    assert "## Claims of the paper" in text and "## Proposition 1 search" not in text
    assert "[10_prop1](summary_sections/10_prop1.md)" in text
    section = text[text.index("### 10_prop1"):]
    assert "Tables: [prop1_counterexamples](tables/prop1_counterexamples.md)" in section
    assert "Figures: 1.\n" in section
    assert "parameters: `n_cases=3` (`--quick`)" in section
    assert "07_claims\n\nx. Not run into this folder." in text
    assert text.index("[design_sensitivity](tables/design_sensitivity.md)") > text.index("### Other outputs")
    timing = text.index("## Timing tables")
    assert text.index("(tables/prop1_search_time.csv)") > timing and "— from 10_prop1" in text[timing:]
    lines = text.splitlines()  # the quick banner opens the page, right after the title
    assert lines[0] == "# Reproduction report" and lines[2].startswith("> **Quick run (`--quick`).** `10_prop1`")


def test_non_default_parameters_have_a_banner_and_defaults_none(tmp_path):
    out = tmp_path / "reports"
    nb = row("09_x")
    _executed(out, "09_x", {"n": 5})
    assert "> **Non-default parameters:** `09_x`" in render_summary(out, [nb], tmp_path)
    _executed(out, "09_x", {})
    (out / "notebooks" / "10_y.ipynb").write_text("[" * 100_000)  # an untrusted copy: no traceback
    assert "### 10_y\n\nx. [Executed copy](notebooks/10_y.ipynb).\n" \
        in render_summary(out, [row("10_y")], tmp_path)  # default parameters: nothing more to say
    for quick in (False, True):
        text = render_summary(out, [nb], tmp_path, quick=quick)
        assert "Quick run" not in text and "Non-default" not in text and "[Executed copy](notebooks/09_x.ipynb).\n" in text


def test_write_summary_replaces_the_page_and_leaves_no_temporary_file(tmp_path):
    out = tmp_path / "reports"
    out.mkdir()
    (out / SUMMARY_NAME).write_text("old")
    path = write_summary(out, [row("01_model")], tmp_path)
    assert path == out / SUMMARY_NAME and path.read_text() == render_summary(out, [row("01_model")], tmp_path)
    assert [p.name for p in out.iterdir()] == [SUMMARY_NAME]
    assert stat.S_IMODE(path.stat().st_mode) == 0o644
