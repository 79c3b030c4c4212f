"""reports/README.md as a one-minute summary: order, size, links, banner, new notebooks.

The summary is rendered from the committed full run in ``reports/`` (whatever its age: the
layout, not the numbers, is under test) and from small synthetic output folders.
"""

import json
import re
from pathlib import Path

import pytest

from supercav.runner import reproduce as rp
from supercav.runner.nbparams import load_registry
from supercav.runner.reproduce import NotebookSpec, render_summary
from supercav.runner.summary import SUMMARY_SIZE_LIMIT

ROOT = Path(__file__).resolve().parents[1]
REPORTS = ROOT / "reports"
load_registry()

ORDER = ["## Claims of the paper", "## Figures of the paper", "## Errata",
         "## Notebooks, tables and figures", "## Environment", "## Timing tables"]


@pytest.fixture(scope="module")
def committed_summary():
    if not (REPORTS / "tables" / "claims.csv").is_file():
        pytest.skip("no committed full run in reports/")
    return render_summary(REPORTS, rp.NOTEBOOKS, ROOT)


def test_committed_summary_is_small(committed_summary):
    size = len(committed_summary.encode("utf-8"))
    assert size < SUMMARY_SIZE_LIMIT == 25_000, size


def test_committed_summary_order(committed_summary):
    headings = [line for line in committed_summary.splitlines() if line.startswith("## ")]
    positions = [next(i for i, h in enumerate(headings) if h.startswith(want)) for want in ORDER]
    assert positions == sorted(positions), headings
    assert headings[0].startswith("## Claims of the paper")  # the claims table first
    assert headings[-1] == "## Timing tables"  # timing tables last
    assert "Quick run" not in committed_summary  # a full run has no banner


def test_committed_summary_inlines_figures_2_to_7_only(committed_summary):
    inlined = re.findall(r'<img src="figures/(fig(\d+)_[^"]+)" alt="[^"]+" width="(\d+)"', committed_summary)
    numbers = sorted({int(n) for _, n, _ in inlined})
    assert numbers == [2, 3, 4, 5, 6, 7]
    assert all(400 <= int(width) <= 800 for _, _, width in inlined)
    assert committed_summary.count("<img ") == len(inlined)  # no other images (thumbnails)
    claims = committed_summary.index("## Claims of the paper")
    assert all(committed_summary.index(f"figures/{f}\"") > claims for f, _, _ in inlined)


def test_committed_summary_links_every_table_and_inlines_only_claims_and_errata(committed_summary):
    tables = sorted(p for p in (REPORTS / "tables").iterdir() if p.suffix in (".md", ".csv"))
    for stem in sorted({p.stem for p in tables}):  # each table linked (its Markdown copy, else its CSV)
        rels = [f"tables/{stem}{ext}" for ext in (".md", ".csv") if (REPORTS / "tables" / f"{stem}{ext}").is_file()]
        assert any(f"]({rel})" in committed_summary for rel in rels), stem
    errata = committed_summary.index("## Errata")
    for path in (REPORTS / "tables").glob("*.md"):
        rows = [line for line in path.read_text(encoding="utf-8").splitlines() if line.startswith("| ")]
        if len(rows) < 3:
            continue
        rel = path.relative_to(REPORTS).as_posix()
        if "errata" in path.stem:  # inlined in the errata section (without its longest columns)
            first_id = rows[2].split("|")[1].strip()
            assert committed_summary.index(f"| {first_id} |", errata) and f"Full table: [{rel}]" in committed_summary
        else:
            assert rows[2] not in committed_summary, path.name
    index = committed_summary.index("## Notebooks, tables and figures")
    for name in ("01_model", "04_case1", "05_case2", "07_claims"):
        assert committed_summary.index(f"### {name}", index) > index
    timing = committed_summary.index("## Timing tables")
    for rel in ("tables/benchmarks.md", "tables/scaling_cost.csv"):
        assert committed_summary.index(f"({rel})") > timing, rel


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


def test_new_notebook_and_tables_are_picked_up_from_the_registry(tmp_path):
    """A notebook 08 registered with new tables appears without any change to the builder."""
    out = tmp_path / "reports"
    big_rows = "".join(f"| {i} | {i * i} |\n" for i in range(20000))  # ~300 KB: linked, never inlined
    nb08 = NotebookSpec("08_prop1", "notebooks/08_prop1.ipynb", "none", {"n_cases": 3},
                        ("tables/prop1_counterexamples.csv", "tables/prop1_counterexamples.md",
                         "figures/08_worst_case.png"),
                        "Proposition 1: counterexample search",
                        timing_outputs=("tables/prop1_search_time.csv",))
    nb07 = next(nb for nb in rp.NOTEBOOKS if nb.name == "07_claims")
    _write(out, "tables/prop1_counterexamples.md", "**Worst cases found**\n\n| a | b |\n|---|---|\n" + big_rows)
    _write(out, "tables/prop1_counterexamples.csv", "a,b\n1,2\n3,4\n")
    _write(out, "figures/08_worst_case.png")
    _write(out, "tables/prop1_search_time.csv", "n,seconds\n1,0.5\n")
    _write(out, "tables/design_sensitivity.md", "**Sensitivity**\n\n| x |\n|---|\n| 7 |\n")
    _write(out, "summary_sections/08_prop1.md", "## Proposition 1 search\n\nNo counterexample among 3.\n")
    _write(out, "summary_sections/07_claims.md", "## Claims of the paper, checked\n\n| id |\n|---|\n| C1 |\n")
    _executed(out, "08_prop1", {"n_cases": 3})
    text = render_summary(out, [nb07, nb08], tmp_path)
    assert len(text.encode()) < 5000
    # only the claims sections are inlined; other summary sections are linked from the index
    assert "## Claims of the paper" in text and "## Proposition 1 search" not in text
    assert "[08_prop1](summary_sections/08_prop1.md)" in text
    section = text[text.index("### 08_prop1"):]
    assert "Tables: [prop1_counterexamples](tables/prop1_counterexamples.md)" in section
    assert "Figures: 1, shown in the executed copy" in section
    assert "| 19999 |" not in text
    other = text.index("### Other outputs")
    assert text.index("[design_sensitivity](tables/design_sensitivity.md)") > other
    timing = text.index("## Timing tables")
    assert text.index("(tables/prop1_search_time.csv)") > timing
    assert "— from 08_prop1" in text[timing:]
    # the quick banner opens the page, right after the title
    lines = text.splitlines()
    assert lines[0] == "# Reproduction report" and lines[2].startswith("> **Quick run (`--quick`).** `08_prop1`")
    assert "parameters: `n_cases=3` (`--quick`)" in section


def test_custom_parameters_banner_and_no_banner_for_defaults(tmp_path):
    out = tmp_path / "reports"
    nb = NotebookSpec("09_x", "notebooks/09_x.ipynb", "none", {"n": 1}, (), "x")
    _executed(out, "09_x", {"n": 5})
    assert "> **Non-default parameters:** `09_x`" in render_summary(out, [nb], tmp_path)
    _executed(out, "09_x", {})
    text = render_summary(out, [nb], tmp_path)
    assert "Quick run" not in text and "Non-default" not in text and "(default parameters)." in text
