"""Executed copies: the same file on every machine, whatever the kernel's flushes or paths.

Seen in CI: two runs of notebook 04 at once wrote one ``print`` as one stream output in one run
and as the text plus a separate ``"\\n"`` output in the other (the kernel flushes its stdout
buffer on a timer), so two clones disagreed on ``notebooks/04_case1.ipynb``.
"""

from __future__ import annotations

import json
from pathlib import Path

import nbformat
import pytest

from supercav.runner.executed import normalise, normalise_executed_file

REPO = Path(__file__).resolve().parents[1]
STAGING = "/home/someone/supercav-ilc/.reports-stage-x1y2"


def _stream(name, text):
    return nbformat.v4.new_output("stream", name=name, text=text)


def _notebook(outputs):
    nb = nbformat.v4.new_notebook()
    cell = nbformat.v4.new_code_cell("print(...)")
    cell.id = "cell-1"
    cell.outputs = outputs
    nb.cells = [cell]
    return nb


def _written(nb, tmp_path: Path, replacements=None) -> str:
    path = tmp_path / "x.ipynb"
    nbformat.write(nb, path)
    normalise_executed_file(path, replacements or {STAGING: "reports"})
    assert [p.name for p in tmp_path.iterdir()] == ["x.ipynb"]  # no temporary file left
    return path.read_text(encoding="utf-8")


def test_a_print_cut_into_two_stream_messages_gives_the_same_file(tmp_path):
    figure = nbformat.v4.new_output("display_data", data={"text/plain": "<Figure>"})
    whole = [_stream("stdout", "paper: max |q_sim - q_lifted| = 4.9e-17 rad/s\n"), figure,
             _stream("stderr", "warning\n"), _stream("stdout", "after\n")]
    cut = [_stream("stdout", "paper: max |q_sim - q_lifted| = 4.9e-17 rad/s"), _stream("stdout", "\n"),
           figure, _stream("stderr", "warn"), _stream("stderr", "ing\n"), _stream("stdout", "after\n")]
    text = _written(_notebook(cut), tmp_path)
    assert text == _written(_notebook(whole), tmp_path)
    # what is not the same text stays apart: a display between two prints, stderr beside stdout
    kinds = [(o["output_type"], o.get("name")) for o in json.loads(text)["cells"][0]["outputs"]]
    assert kinds == [("stream", "stdout"), ("display_data", None), ("stream", "stderr"), ("stream", "stdout")]
    assert _written(_notebook([_stream("stdout", "a\n")]), tmp_path) != text


def test_no_machine_path_timing_or_patch_release_remains(tmp_path):
    nb = _notebook([_stream("stdout", f"wrote {STAGING}/tables/x.csv\n"),
                    nbformat.v4.new_output("execute_result", data={"text/plain": f"'{STAGING}/figures'"})])
    injected = nbformat.v4.new_code_cell(f'# Parameters\nout_dir = "{STAGING}"\n')
    injected.metadata = {"tags": ["injected-parameters"], "papermill": {"status": "completed", "duration": 1.5}}
    nb.cells.insert(0, injected)
    nb.cells[1].metadata = {"execution": {"iopub.status.busy": "2026-12-21T13:00:00Z"}, "vscode": {"x": 1},
                            "papermill": {"start_time": "2026", "end_time": "2026", "status": "completed"}}
    nb.metadata = {"language_info": {"name": "python", "version": "3.11.7"},
                   "papermill": {"input_path": "/home/someone/supercav-ilc/notebooks/x.ipynb",
                                 "output_path": f"{STAGING}/notebooks/x.ipynb", "duration": 9.1,
                                 "start_time": "2026", "parameters": {"out_dir": STAGING}}}
    text = _written(nb, tmp_path, {STAGING: "reports", f"{STAGING}/notebooks/x.ipynb": "notebooks/x.ipynb",
                                   "/home/someone/supercav-ilc/": ""})
    assert "/home/" not in text and "2026" not in text and "vscode" not in text
    clean = nbformat.reads(text, as_version=4)
    assert clean["metadata"]["papermill"] == {"input_path": "notebooks/x.ipynb", "output_path": "notebooks/x.ipynb",
                                              "parameters": {"out_dir": "reports"}}
    assert clean["metadata"]["language_info"] == {"name": "python", "version": "3.11"}
    assert clean["cells"][0]["id"] == "injected-parameters"
    assert clean["cells"][0]["source"] == '# Parameters\nout_dir = "reports"\n'
    assert clean["cells"][1]["metadata"] == {"papermill": {"status": "completed"}}
    assert "wrote reports/tables/x.csv" in clean["cells"][1]["outputs"][0]["text"]


@pytest.mark.parametrize("path", sorted((REPO / "reports" / "notebooks").glob("*.ipynb")), ids=lambda p: p.name)
def test_committed_executed_copies_are_fixed_points_of_the_normaliser(path, tmp_path):
    copy = tmp_path / path.name
    copy.write_bytes(path.read_bytes())
    normalise_executed_file(copy, {STAGING: "reports"})
    assert copy.read_bytes() == path.read_bytes()
    assert normalise(nbformat.read(path, as_version=4), {}) == nbformat.read(path, as_version=4)
