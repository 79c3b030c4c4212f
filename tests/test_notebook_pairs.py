"""Each notebook is paired with its jupytext py:percent source, and the two are in sync.

The ``.py`` is what a reviewer reads in a diff; the ``.ipynb`` is what JupyterLab and papermill
open. Re-reading the ``.py`` with jupytext must give the ``.ipynb``'s cells: same kinds, same
sources, same tags. Stored notebooks carry no outputs, and the ``.py`` header no jupytext
version (``jupytext.toml``), so that a newer jupytext does not rewrite every file.
"""

from pathlib import Path

import nbformat
import pytest

jupytext = pytest.importorskip("jupytext")

NOTEBOOKS = Path(__file__).resolve().parents[1] / "notebooks"
PAIRS = sorted(NOTEBOOKS.glob("*.ipynb"))


def _cells(nb):
    return [(c.cell_type, c.source.strip("\n"), sorted(c.metadata.get("tags", []))) for c in nb.cells]


def test_every_notebook_has_a_source_and_every_source_a_notebook():
    assert PAIRS
    assert sorted(p.stem for p in NOTEBOOKS.glob("*.py")) == [p.stem for p in PAIRS]


@pytest.mark.parametrize("ipynb", PAIRS, ids=[p.stem for p in PAIRS])
def test_pair_in_sync(ipynb):
    source = ipynb.with_suffix(".py")
    from_text = jupytext.read(source)
    stored = nbformat.read(ipynb, as_version=4)
    assert _cells(from_text) == _cells(stored), (
        f"{source.name} and {ipynb.name} differ: edit the .py, then `jupytext --sync {source}`")
    assert stored.metadata["jupytext"]["formats"] == "ipynb,py:percent"


@pytest.mark.parametrize("ipynb", PAIRS, ids=[p.stem for p in PAIRS])
def test_stored_notebook_is_clean_and_header_is_version_free(ipynb):
    stored = nbformat.read(ipynb, as_version=4)
    code = [c for c in stored.cells if c.cell_type == "code"]
    assert all(not c.outputs and c.execution_count is None for c in code)
    assert "parameters" in code[0].metadata.get("tags", [])  # first code cell, for papermill
    header = ipynb.with_suffix(".py").read_text(encoding="utf-8").split("# ---", 2)[1]
    assert "formats: ipynb,py:percent" in header and "jupytext_version:" not in header
