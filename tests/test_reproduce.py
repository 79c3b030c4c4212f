"""Tests for supercav.reproduce: staged, per-notebook-atomic batch regeneration.

The fixture notebooks in ``tests/fixtures`` register their parameter specs
from ``fixture_specs.py`` inside the kernel; the same module is imported
here so that the runner's pre-checks see the same specs. Seven kernel
start-ups in total.
"""

import json
import os
import re
import shutil
import sys
from pathlib import Path

import pytest

from supercav import reproduce as rp
from supercav.nbparams import repo_root
from supercav.reproduce import NotebookSpec, reproduce, select_notebooks, write_summary

FIXTURES = Path(__file__).parent / "fixtures"
sys.path.insert(0, str(FIXTURES))
import fixture_specs  # noqa: E402,F401  (registers the fixture specs)

A_OUTPUTS = ["tables/fx_a.csv", "tables/fx_a.md", "figures/fx_a.png", "figures/fx_a.svg"]
NB_A = NotebookSpec(
    "nb_ok_a", FIXTURES / "nb_ok_a.ipynb", "fixture_ok", {"n_points": 3}, A_OUTPUTS, "fixture A"
)
NB_B = NotebookSpec(
    "nb_ok_b",
    "tests/fixtures/nb_ok_b.ipynb",
    "fixture_b",
    {},
    ["tables/fx_b.csv", "figures/fx_b.png"],
    "fixture B (reads A's table)",
)


class Capture:
    """Collects log lines."""

    def __init__(self):
        self.lines = []

    def __call__(self, line):
        self.lines.append(line)

    @property
    def text(self):
        return "\n".join(self.lines)


def _files(root):
    return {
        p.relative_to(root).as_posix(): p.read_bytes() for p in sorted(root.rglob("*")) if p.is_file()
    }


def _staging_dirs(out_dir):
    return list(Path(out_dir).parent.glob(rp.STAGING_PREFIX + "*"))


@pytest.fixture(scope="module")
def first_run(tmp_path_factory):
    out = tmp_path_factory.mktemp("run") / "reports"
    log, err = Capture(), Capture()
    code = reproduce(out, notebooks=[NB_A, NB_B], log=log, error_log=err)
    return out, code, log, err


# --------------------------------------------------------------------------- success


@pytest.mark.notebook
def test_success_writes_outputs_copies_and_summary(first_run):
    out, code, log, err = first_run
    assert code == 0, err.text
    for rel in [*A_OUTPUTS, "tables/fx_b.csv", "figures/fx_b.png"]:
        assert (out / rel).stat().st_size > 0, rel
    assert (out / "notebooks" / "nb_ok_a.ipynb").is_file()
    assert (out / "notebooks" / "nb_ok_b.ipynb").is_file()
    # files not listed as expected outputs are moved too
    assert (out / "data" / "fx_a_extra.txt").read_text() == "not an expected output\n"
    assert not _staging_dirs(out)
    assert re.search(r"^\[1/2\] nb_ok_a \.\.\. ok \(\d+\.\d s\)$", log.text, re.M)
    assert re.search(r"^\[2/2\] nb_ok_b \.\.\. ok \(\d+\.\d s\)$", log.text, re.M)


@pytest.mark.notebook
def test_summary_content(first_run):
    out = first_run[0]
    summary = (out / "README.md").read_text()
    assert "[notebooks/nb_ok_a.ipynb](notebooks/nb_ok_a.ipynb)" in summary
    assert '[<img src="figures/fx_a.png"' in summary and "[svg](figures/fx_a.svg)" in summary
    assert summary.index("### nb_ok_a") < summary.index("### nb_ok_b")
    assert "### Fx a" in summary and "| 0.50 | 0.2500 |" in summary  # table inline
    assert "CLAIM-A holds." in summary  # summary_sections/nb_ok_a.md
    assert "`n_points=3`" not in summary  # not a --quick run
    for package in ("python", "numpy", "scipy", "control", "matplotlib", "pandas", "papermill"):
        assert f"| {package} |" in summary
    assert not re.search(r"\d{4}-\d\d-\d\dT\d\d:\d\d", summary)  # no timestamps
    assert str(out) not in summary  # relative links only


@pytest.mark.notebook
def test_kernel_runs_current_interpreter_in_repo_root(first_run):
    kernel = json.loads((first_run[0] / "data" / "fx_a_kernel.json").read_text())
    assert os.path.realpath(kernel["executable"]) == os.path.realpath(sys.executable)
    assert kernel["cwd"] == str(repo_root())
    assert kernel["pythonpath"][0] == str(repo_root())


@pytest.mark.notebook
def test_executed_copy_has_no_volatile_metadata(first_run):
    out = first_run[0]
    text = (out / "notebooks" / "nb_ok_a.ipynb").read_text()
    assert rp.STAGING_PREFIX not in text
    nb = json.loads(text)
    meta = nb["metadata"]["papermill"]
    assert not {"start_time", "end_time", "duration"} & set(meta)
    assert meta["parameters"] == {"out_dir": str(out)}
    assert meta["input_path"] == "tests/fixtures/nb_ok_a.ipynb"
    for cell in nb["cells"]:
        assert "execution" not in cell["metadata"]
        assert not {"start_time", "end_time", "duration"} & set(cell["metadata"]["papermill"])
    assert nb["cells"][2]["id"] == "injected-parameters"


@pytest.mark.notebook
def test_rerun_is_byte_identical(first_run):
    out, code, _, _ = first_run
    assert code == 0
    before = _files(out)
    assert reproduce(out, notebooks=[NB_A, NB_B], log=Capture(), error_log=Capture()) == 0
    after = _files(out)
    assert sorted(after) == sorted(before)
    changed = [rel for rel in before if before[rel] != after[rel]]
    assert changed == []
    assert {".csv", ".png", ".svg", ".ipynb", ".md"} <= {Path(r).suffix for r in before}


# --------------------------------------------------------------------------- failures


@pytest.mark.notebook
def test_failing_notebook_leaves_previous_files_and_summary(tmp_path):
    out = tmp_path / "reports"
    (out / "tables").mkdir(parents=True)
    (out / "notebooks").mkdir()
    (out / "tables" / "fx_fail.csv").write_text("old\n")
    (out / "notebooks" / "nb_fail.ipynb").write_text('{"old": true}\n')
    (out / "README.md").write_text("old summary\n")
    before = _files(out)
    failing_copy = tmp_path / "copy" / "nb_fail.ipynb"
    failing_copy.parent.mkdir()
    shutil.copy(FIXTURES / "nb_fail.ipynb", failing_copy)
    nb_fail = NotebookSpec("nb_fail", failing_copy, "fixture_fail", {}, ["tables/fx_fail.csv"])
    log, err = Capture(), Capture()

    code = reproduce(out, notebooks=[NB_A, nb_fail], log=log, error_log=err)

    assert code == 1
    assert "notebook nb_fail failed in cell 4" in err.text
    assert "ZeroDivisionError: division by zero" in err.text
    assert "value = 1 / (params.n - 1)" in err.text
    assert "README.md not updated" in err.text
    assert "[2/2] nb_fail ... FAILED" in log.text
    after = _files(out)
    for rel in ("tables/fx_fail.csv", "notebooks/nb_fail.ipynb", "README.md"):
        assert after[rel] == before[rel], rel
    # policy: the notebook that completed before the failure stays committed
    assert "tables/fx_a.csv" in after and "notebooks/nb_ok_a.ipynb" in after
    assert not _staging_dirs(out)


@pytest.mark.notebook
def test_missing_expected_output_fails_naming_the_file(tmp_path):
    out = tmp_path / "reports"
    spec = NotebookSpec("nb_ok_a", NB_A.path, "fixture_ok", {}, [*A_OUTPUTS, "tables/never.csv"])
    err = Capture()
    assert reproduce(out, notebooks=[spec], log=Capture(), error_log=err) == 1
    assert "notebook nb_ok_a did not write its expected outputs: tables/never.csv (missing)" in err.text
    assert _files(out) == {}
    assert not _staging_dirs(out)


@pytest.mark.parametrize(
    "exception, message",
    [(KeyboardInterrupt(), "notebook nb_ok_a: interrupted"), (None, "the kernel died")],
)
def test_interrupt_and_dead_kernel(tmp_path, monkeypatch, exception, message):
    from nbclient.exceptions import DeadKernelError

    def fake_execute(source, executed, parameters, repo):
        partial = Path(parameters["out_dir"]) / "tables" / "partial.csv"
        partial.write_text("half\n")
        raise exception if exception is not None else DeadKernelError("kernel died")

    monkeypatch.setattr(rp, "_execute_notebook", fake_execute)
    out, err = tmp_path / "reports", Capture()
    assert reproduce(out, notebooks=[NB_A], log=Capture(), error_log=err) == 1
    assert message in err.text
    assert _files(out) == {}
    assert not _staging_dirs(out)


# --------------------------------------------------------------------------- bad input


@pytest.fixture
def no_execution(monkeypatch):
    def fail(*args):
        raise AssertionError("a notebook was executed")

    monkeypatch.setattr(rp, "_execute_notebook", fail)


@pytest.mark.parametrize(
    "kwargs, expected",
    [
        (
            {"notebooks": [NotebookSpec("nb_ok_a", NB_A.path, "fixture_ok", {"n_trails": 3})],
             "quick": True},
            "notebook nb_ok_a: unknown parameter 'n_trails' for notebook fixture_ok; allowed: ",
        ),
        (
            {"notebooks": [NB_A], "parameters": {"nb_ok_a": {"scale": 99.0}}},
            "'scale' for notebook fixture_ok: expected a value in [0.0, 10.0], got 99.0",
        ),
        (
            {"notebooks": [NB_A], "parameters": {"nb_ok_a": {"out_dir": "/tmp"}}},
            "parameter 'out_dir' is set by the runner",
        ),
        ({"notebooks": [NB_A, NB_B], "only": ["nb_ok_b,nosuch"]},
         "unknown notebook 'nosuch' for --only; known: nb_ok_a, nb_ok_b"),
        ({"notebooks": [NotebookSpec("x", "no/such.ipynb", "fixture_ok")]}, "file not found"),
        ({"notebooks": [NotebookSpec("x", NB_A.path, "no_spec")]},
         "no parameter spec registered for notebook 'no_spec'"),
        ({"notebooks": [NotebookSpec("x", NB_A.path, "fixture_b")]},
         "parameters cell assigns ['n_points', 'scale', 'label'], not in spec fixture_b"),
    ],
)
def test_bad_input_exits_2_before_anything_runs(tmp_path, no_execution, kwargs, expected):
    out, err = tmp_path / "reports", Capture()
    assert reproduce(out, log=Capture(), error_log=err, **kwargs) == 2
    assert len(err.lines) == 1 and err.lines[0].startswith("error: ")
    assert expected in err.text
    assert not out.exists()
    assert not _staging_dirs(out)


def test_select_notebooks_by_name_prefix_and_comma():
    c = NotebookSpec("04_case1", "x.ipynb", "s")
    d = NotebookSpec("05_case2", "y.ipynb", "s")
    assert select_notebooks([c, d], None) == [c, d]
    assert select_notebooks([c, d], ["04"]) == [c]
    assert select_notebooks([c, d], ["05_case2,04"]) == [c, d]  # run order kept
    with pytest.raises(ValueError, match="unknown notebook 'x'.*known: 04_case1, 05_case2"):
        select_notebooks([c, d], "x")


def test_notebook_spec_validation_and_registry(monkeypatch):
    with pytest.raises(ValueError, match="relative path inside the output root"):
        NotebookSpec("n", "n.ipynb", "s", expected_outputs=["../x.csv"])
    with pytest.raises(ValueError, match="relative path inside the output root"):
        NotebookSpec("n", "n.ipynb", "s", expected_outputs=["/abs.csv"])
    with pytest.raises(ValueError, match="list of paths"):
        NotebookSpec("n", "n.ipynb", "s", expected_outputs="tables/x.csv")
    monkeypatch.setattr(rp, "NOTEBOOKS", [])
    first = rp.register_notebook(NotebookSpec("n", "n.ipynb", "s"))
    rp.register_notebook(NotebookSpec("m", "m.ipynb", "s"))
    second = rp.register_notebook(NotebookSpec("n", "n2.ipynb", "s"))
    assert [nb.path for nb in rp.NOTEBOOKS] == [Path("n2.ipynb"), Path("m.ipynb")]
    assert first is not second


# --------------------------------------------------------------------------- units


def test_normalise_executed_notebook():
    nb = {
        "metadata": {"papermill": {"start_time": "t", "end_time": "t", "duration": 1.0,
                                   "parameters": {"out_dir": "/s/.reproduce-staging-1"},
                                   "input_path": "/abs/in.ipynb", "output_path": "/s/x"}},
        "cells": [{"id": "r4nd0m", "metadata": {"tags": ["injected-parameters"],
                                                 "execution": {"iopub": "t"},
                                                 "papermill": {"duration": 2, "status": "completed"}},
                   "source": 'out_dir = "/s/.reproduce-staging-1"\n'}],
    }
    clean = rp.normalise_executed_notebook(nb, "/s/.reproduce-staging-1", "/out", "in.ipynb",
                                           "notebooks/x.ipynb")
    assert clean["metadata"]["papermill"] == {
        "parameters": {"out_dir": "/out"}, "input_path": "in.ipynb",
        "output_path": "notebooks/x.ipynb"}
    cell = clean["cells"][0]
    assert cell["id"] == "injected-parameters" and cell["source"] == 'out_dir = "/out"\n'
    assert cell["metadata"] == {"tags": ["injected-parameters"], "papermill": {"status": "completed"}}


def test_write_summary_is_deterministic_and_hashes_parameter_files(tmp_path):
    repo, out = tmp_path / "repo", tmp_path / "out"
    (repo / "data").mkdir(parents=True)
    (repo / "data" / "vehicle.toml").write_text("a = 1\n")
    (repo / "data" / "case.toml").write_text("b = 2\n")
    (repo / "data" / "vehicles").mkdir()
    (repo / "data" / "vehicles" / "v1.toml").write_text("c = 3\n")
    (out / "figures").mkdir(parents=True)
    for name in ("zeta.png", "alpha.pdf", "fx_a.png"):
        (out / "figures" / name).write_bytes(b"x")
    (out / "tables").mkdir()
    (out / "tables" / "b_table.md").write_text("| b |\n|---|\n| 2 |\n")
    (out / "tables" / "a_table.md").write_text("| a |\n|---|\n| 1 |\n")
    path = write_summary(out, [NB_A], repo=repo)
    text = path.read_text()
    assert write_summary(out, [NB_A], repo=repo).read_text() == text
    import hashlib

    digest = hashlib.sha256(b"a = 1\n").hexdigest()
    assert f"| `data/vehicle.toml` | `{digest}` |" in text
    assert text.index("data/case.toml") < text.index("data/vehicle.toml")
    assert text.index("data/vehicle.toml") < text.index("data/vehicles/v1.toml")
    assert text.index("### A table") < text.index("### B table")
    assert text.index("### nb_ok_a") < text.index("### Other figures")
    assert text.index("**alpha**") < text.index("**zeta**")
    assert "[pdf](figures/alpha.pdf)" in text and "| nb_ok_a | fixture A | not run |" in text


def test_kernel_environment_puts_repo_first(tmp_path):
    env = rp.kernel_environment(tmp_path, {"PYTHONPATH": os.pathsep.join(["/x", str(tmp_path)])})
    assert env["PYTHONPATH"].split(os.pathsep) == [str(tmp_path), "/x"]
