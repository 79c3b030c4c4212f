"""Executed copies do not depend on how the kernel happened to cut its printed text.

Seen in CI: two runs of notebook 04 at once wrote one ``print`` as one stream output in one run
and as the text plus a separate ``"\\n"`` output in the other (the kernel flushes its stdout
buffer on a timer), so two clones disagreed on ``notebooks/04_case1.ipynb``.
"""

from __future__ import annotations

import copy
import json
from pathlib import Path

import nbformat
import pytest

from supercav.runner.executed import normalise_executed_notebook

REPO = Path(__file__).resolve().parents[1]


def _stream(name, text):
    return nbformat.v4.new_output("stream", name=name, text=text)


def _notebook(outputs):
    nb = nbformat.v4.new_notebook()
    cell = nbformat.v4.new_code_cell("print(...)")
    cell.id = "cell-1"
    cell.outputs = outputs
    nb.cells = [cell]
    return nb


def _written(nb) -> str:
    clean = normalise_executed_notebook(json.loads(nbformat.writes(nb)), "/nonexistent/staging",
                                        "reports", "notebooks/x.ipynb", "notebooks/x.ipynb")
    return nbformat.writes(nbformat.from_dict(clean))


def test_a_print_cut_into_two_stream_messages_gives_the_same_file():
    figure = nbformat.v4.new_output("display_data", data={"text/plain": "<Figure>"})
    whole = [_stream("stdout", "paper: max |q_sim - q_lifted| = 4.9e-17 rad/s\nconsistent: 4.94e-17 rad/s\n"),
             figure, _stream("stderr", "warning\n"), _stream("stdout", "after\n")]
    cut = [_stream("stdout", "paper: max |q_sim - q_lifted| = 4.9e-17 rad/s\n"),
           _stream("stdout", "consistent: 4.94e-17 rad/s"), _stream("stdout", "\n"),
           figure, _stream("stderr", "warn"), _stream("stderr", "ing\n"), _stream("stdout", "after\n")]
    assert _written(_notebook(cut)) == _written(_notebook(whole))
    # what is not the same text stays apart: a display between two prints, stderr beside stdout
    kinds = [(o["output_type"], o.get("name")) for o in json.loads(_written(_notebook(cut)))["cells"][0]["outputs"]]
    assert kinds == [("stream", "stdout"), ("display_data", None), ("stream", "stderr"), ("stream", "stdout")]


def test_different_text_still_gives_different_files():
    assert _written(_notebook([_stream("stdout", "a\n")])) != _written(_notebook([_stream("stdout", "b\n")]))


@pytest.mark.parametrize("path", sorted((REPO / "reports" / "notebooks").glob("*.ipynb")), ids=lambda p: p.name)
def test_committed_executed_copies_are_fixed_points_of_the_normaliser(path):
    text = path.read_text(encoding="utf-8")
    raw = json.loads(text)
    meta = raw["metadata"]["papermill"]
    clean = normalise_executed_notebook(copy.deepcopy(raw), "/nonexistent/staging", "reports",
                                        meta["input_path"], meta["output_path"])
    # nbformat.write (what the runner uses) is nbformat.writes plus a final newline
    assert nbformat.writes(nbformat.from_dict(clean)) + "\n" == text
