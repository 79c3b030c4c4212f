"""Notebooks stay thin (issue 34): prose, a call, a table or a figure; the logic lives in ``supercav/``.

No code cell of any notebook is longer than :data:`MAX_CODE_LINES` lines, and no code cell builds a
matplotlib figure itself (figures are drawn by ``supercav/report/`` functions).
"""

import re
from pathlib import Path

import nbformat
import pytest

NOTEBOOKS = sorted((Path(__file__).resolve().parents[1] / "notebooks").glob("*.ipynb"))
MAX_CODE_LINES = 30
#: Drawing calls that belong in ``supercav/report/``.
INLINE_FIGURE = re.compile(r"\bplt\.|\bsubplots\(|^\s*import matplotlib|\bax\.(plot|hist|set_|axhline|axvline)", re.M)


def _code_cells(path):
    return [c.source for c in nbformat.read(path, as_version=4).cells if c.cell_type == "code"]


def _lines(source: str) -> int:
    return len(source.strip("\n").splitlines())


@pytest.mark.parametrize("path", NOTEBOOKS, ids=[p.stem for p in NOTEBOOKS])
def test_no_code_cell_is_over_30_lines(path):
    long = [(i, _lines(src)) for i, src in enumerate(_code_cells(path)) if _lines(src) > MAX_CODE_LINES]
    assert not long, f"{path.name}: code cells (index, lines) over {MAX_CODE_LINES} lines: {long}"


@pytest.mark.parametrize("path", NOTEBOOKS, ids=[p.stem for p in NOTEBOOKS])
def test_no_code_cell_draws_a_figure_itself(path):
    inline = [i for i, src in enumerate(_code_cells(path)) if INLINE_FIGURE.search(src)]
    assert not inline, f"{path.name}: code cells {inline} build a matplotlib figure; move it to supercav/report/"


def test_the_checks_catch_a_long_cell_and_an_inline_figure():
    assert _lines("\n".join(["x = 1"] * 31)) > MAX_CODE_LINES and _lines("x = 1\n" * 30) == MAX_CODE_LINES
    assert INLINE_FIGURE.search("fig, ax = plt.subplots()") and INLINE_FIGURE.search("    ax.hist(x)")
    assert not INLINE_FIGURE.search("fig = plots.error_norms(series, 'title')")
