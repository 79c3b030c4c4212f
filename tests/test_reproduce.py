"""Tests for supercav.runner.reproduce: staged, all-or-nothing batch regeneration.

The fixture notebooks in ``tests/fixtures`` register their parameter specs
from ``fixture_specs.py`` inside the kernel; the same module is imported
here so that the runner's pre-checks see the same specs. Seven kernel
start-ups in total (tests marked ``notebook``); the other tests replace the
kernel by :func:`fake_execute`, which writes outputs like a notebook would.
"""

import json
import os
import re
import shutil
import sys
from pathlib import Path

import pytest

from supercav.runner import reproduce as rp
from supercav.runner.nbparams import repo_root
from supercav.runner.reproduce import NotebookSpec, reproduce, select_notebooks, write_summary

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


from conftest import Capture  # noqa: E402  (shared log collector)


def _files(root):
    return {
        p.relative_to(root).as_posix(): p.read_bytes() for p in sorted(root.rglob("*")) if p.is_file()
    }


def _staging_dirs(out_dir):
    out_dir = Path(out_dir)
    return [*out_dir.parent.glob(rp.STAGING_PREFIX + "*"), *out_dir.glob(rp.STAGING_PREFIX + "*")]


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
    assert "Figures: 1, shown in the executed copy" in summary  # fx_a (png and svg) of nb_ok_a
    assert summary.index("### nb_ok_a") < summary.index("### nb_ok_b")
    assert "[fx_a](tables/fx_a.md)" in summary  # tables are linked ...
    assert "| 0.50 | 0.2500 |" not in summary  # ... not inlined (tests/test_summary.py)
    # summary_sections/nb_ok_a.md is linked, not inlined (only claims sections are inlined)
    assert "](summary_sections/nb_ok_a.md)" in summary and "CLAIM-A holds." not in summary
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


def _old_reports(out):
    """A previous run's out_dir: old outputs of nb_ok_a and nb_fail, copies, summary."""
    for rel in [*A_OUTPUTS, "data/fx_a_extra.txt", "tables/fx_fail.csv"]:
        (out / rel).parent.mkdir(parents=True, exist_ok=True)
        (out / rel).write_bytes(b"old " + rel.encode() + b"\n")
    (out / "notebooks").mkdir()
    (out / "notebooks" / "nb_ok_a.ipynb").write_text('{"old": "a"}\n')
    (out / "notebooks" / "nb_fail.ipynb").write_text('{"old": true}\n')
    (out / "README.md").write_text("old summary\n")
    return _files(out)


@pytest.mark.notebook
def test_failing_notebook_leaves_previous_files_and_summary(tmp_path):
    out = tmp_path / "reports"
    before = _old_reports(out)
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
    assert "nothing was written to" in err.text and "1 notebook(s) that completed" in err.text
    assert "[1/2] nb_ok_a ... ok" in log.text and "[2/2] nb_fail ... FAILED" in log.text
    # all or nothing: the succeeding notebook's previous outputs are untouched too
    assert _files(out) == before
    assert not (out / rp.COMMIT_MARKER).exists()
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

    def fake_execute(source, executed, parameters, repo, **kwargs):
        partial = Path(parameters["out_dir"]) / "tables" / "partial.csv"
        partial.write_text("half\n")
        raise exception if exception is not None else DeadKernelError("kernel died")

    monkeypatch.setattr(rp, "_execute_notebook", fake_execute)
    out, err = tmp_path / "reports", Capture()
    assert reproduce(out, notebooks=[NB_A], log=Capture(), error_log=err) == 1
    assert message in err.text
    assert _files(out) == {}
    assert not _staging_dirs(out)


# --------------------------------------------------------------------------- all or nothing
# (no kernels: fake_execute writes what the fixture notebooks write)


def fake_execute(behaviour):
    """A stand-in for ``_execute_notebook``; ``behaviour[spec-file stem]`` says what to do."""
    import nbformat

    def execute(source, executed, parameters, repo, **kwargs):
        out = Path(parameters["out_dir"])
        action = behaviour.get(Path(source).stem, "ok")
        if action in ("ok", "delete_a_table"):
            name = Path(source).stem
            for rel in {"nb_ok_a": [*A_OUTPUTS, "data/fx_a_extra.txt"],
                        "nb_ok_b": ["tables/fx_b.csv", "figures/fx_b.png"]}[name]:
                (out / rel).parent.mkdir(parents=True, exist_ok=True)
                (out / rel).write_text(f"new {rel}\n")
            if action == "delete_a_table":
                (out / "tables" / "fx_a.csv").unlink()
            nbformat.write(nbformat.v4.new_notebook(), str(executed))
            return
        (out / "tables" / "partial.csv").write_text("half\n")
        if action == "interrupt":
            raise KeyboardInterrupt
        if action == "dead":
            from nbclient.exceptions import DeadKernelError

            raise DeadKernelError("kernel died")
        if action == "cell_error":
            from papermill.exceptions import PapermillExecutionError

            raise PapermillExecutionError(3, 1, "x = 1 / 0", "ZeroDivisionError",
                                          "division by zero", [])
        if action == "no_output":
            nbformat.write(nbformat.v4.new_notebook(), str(executed))
            return
        raise AssertionError(action)

    return execute


def _old_ab(out):
    """A previous successful run's out_dir for [NB_A, NB_B] (old bytes everywhere)."""
    for rel in [*A_OUTPUTS, "tables/fx_b.csv", "figures/fx_b.png", "notebooks/nb_ok_a.ipynb",
                "notebooks/nb_ok_b.ipynb", "README.md", "tables/unrelated.csv"]:
        (out / rel).parent.mkdir(parents=True, exist_ok=True)
        (out / rel).write_bytes(b"old " + rel.encode() + b"\n")
    return _files(out)


@pytest.mark.parametrize(
    "action, message",
    [
        ("cell_error", "notebook nb_ok_b failed in cell"),
        ("interrupt", "notebook nb_ok_b: interrupted"),
        ("dead", "notebook nb_ok_b: the kernel died"),
        ("no_output", "notebook nb_ok_b did not write its expected outputs: tables/fx_b.csv (not "
                      "written by this run; only the previous run's copy exists), figures/fx_b.png"),
    ],
)
def test_failure_after_a_success_leaves_out_dir_byte_identical(tmp_path, monkeypatch, action,
                                                                message):
    monkeypatch.setattr(rp, "_execute_notebook", fake_execute({"nb_ok_b": action}))
    out = tmp_path / "reports"
    before = _old_ab(out)
    mtimes = {p: p.stat().st_mtime_ns for p in out.rglob("*")}
    log, err = Capture(), Capture()
    assert reproduce(out, notebooks=[NB_A, NB_B], log=log, error_log=err) == 1
    assert message in err.text
    assert "stopped at nb_ok_b; nothing was written to" in err.text
    assert "[1/2] nb_ok_a ... ok" in log.text and "[2/2] nb_ok_b ... FAILED" in log.text
    assert _files(out) == before  # including nb_ok_a's previous outputs and executed copy
    assert {p: p.stat().st_mtime_ns for p in out.rglob("*")} == mtimes
    assert not _staging_dirs(out)


def test_failure_does_not_create_out_dir(tmp_path, monkeypatch):
    monkeypatch.setattr(rp, "_execute_notebook", fake_execute({"nb_ok_a": "interrupt"}))
    out = tmp_path / "new" / "reports"
    assert reproduce(out, notebooks=[NB_A], log=Capture(), error_log=Capture()) == 1
    assert not out.exists() and not _staging_dirs(out)


def test_interrupt_outside_the_kernel_is_a_clean_failure(tmp_path, monkeypatch):
    def interrupt(*args):
        raise KeyboardInterrupt

    monkeypatch.setattr(rp, "_execute_notebook", fake_execute({}))
    monkeypatch.setattr(rp, "normalise_executed_file", interrupt)
    out = tmp_path / "reports"
    before = _old_ab(out)
    err = Capture()
    assert reproduce(out, notebooks=[NB_A, NB_B], log=Capture(), error_log=err) == 1
    assert "interrupted; nothing was changed in" in err.text
    assert _files(out) == before and not _staging_dirs(out)


def test_expected_output_removed_by_a_later_notebook_fails(tmp_path, monkeypatch):
    monkeypatch.setattr(rp, "_execute_notebook", fake_execute({"nb_ok_b": "delete_a_table"}))
    out = tmp_path / "reports"
    before = _old_ab(out)
    err = Capture()
    b_spec = NotebookSpec("nb_ok_b", NB_B.path, "fixture_b", {}, ["tables/fx_b.csv"])
    assert reproduce(out, notebooks=[NB_A, b_spec], log=Capture(), error_log=err) == 1
    assert "nb_ok_a: tables/fx_a.csv (missing)" in err.text
    assert _files(out) == before


def test_success_swaps_changed_entries_with_the_journal_and_removes_it(tmp_path, monkeypatch):
    from supercav.runner import staging

    monkeypatch.setattr(rp, "_execute_notebook", fake_execute({}))
    renames = []
    real_rename = staging._rename

    def recording_rename(src, dst):
        renames.append((Path(src).relative_to(out).as_posix(), Path(dst).relative_to(out).as_posix(),
                        (out / rp.COMMIT_MARKER).exists()))
        real_rename(src, dst)

    monkeypatch.setattr(staging, "_rename", recording_rename)
    out = tmp_path / "reports"
    _old_ab(out)
    (out / "mine").mkdir()
    (out / "mine" / "notes.txt").write_text("the user's file\n")
    log = Capture()
    assert reproduce(out, notebooks=[NB_A, NB_B], log=log, error_log=Capture()) == 0
    assert all(marker for *_, marker in renames), renames  # the journal exists throughout
    moved_in = [dst for src, dst, _ in renames if "/tree/" in f"/{src}"]
    assert moved_in == ["data", "figures", "notebooks", "tables", "README.md"]  # summary last
    assert not (out / rp.COMMIT_MARKER).exists()
    assert (out / "tables" / "fx_a.csv").read_text() == "new tables/fx_a.csv\n"
    assert (out / "tables" / "unrelated.csv").read_bytes() == b"old tables/unrelated.csv\n"
    assert (out / "mine" / "notes.txt").read_text() == "the user's file\n"  # not even moved
    assert "Warning" not in (out / "README.md").read_text()
    assert "committed 7 output file(s) and 2 executed notebook(s)" in log.text
    assert not _staging_dirs(out)


def test_only_keeps_other_notebooks_outputs_and_copies(tmp_path, monkeypatch):
    monkeypatch.setattr(rp, "_execute_notebook", fake_execute({}))
    out = tmp_path / "reports"
    before = _old_ab(out)
    assert reproduce(out, notebooks=[NB_A, NB_B], only="nb_ok_b", log=Capture(),
                     error_log=Capture()) == 0
    after = _files(out)
    for rel in [*A_OUTPUTS, "notebooks/nb_ok_a.ipynb", "tables/unrelated.csv"]:
        assert after[rel] == before[rel], rel
    assert after["tables/fx_b.csv"] == b"new tables/fx_b.csv\n"
    assert b"nb_ok_b.ipynb" in after["README.md"] and b"nb_ok_a.ipynb" in after["README.md"]


class _Killed(BaseException):
    """Stands in for SIGKILL: no except clause of the runner catches it."""


def test_killed_during_the_swap_is_completed_by_the_next_run(tmp_path, monkeypatch):
    from supercav.runner import staging

    monkeypatch.setattr(rp, "_execute_notebook", fake_execute({}))
    out = tmp_path / "reports"
    _old_ab(out)
    real_rename = staging._rename
    calls = []

    def rename_then_die(src, dst):
        calls.append(dst)
        if len(calls) == 5:  # data/ (new), figures/ (2 renames), then between notebooks/' two
            raise _Killed
        real_rename(src, dst)

    monkeypatch.setattr(staging, "_rename", rename_then_die)
    monkeypatch.setattr(staging.Staging, "close", staging.Staging.release)  # no clean-up
    with pytest.raises(_Killed):
        reproduce(out, notebooks=[NB_A, NB_B], log=Capture(), error_log=Capture())
    assert not (out / "notebooks").exists() and (out / rp.COMMIT_MARKER).exists()
    monkeypatch.undo()
    monkeypatch.setattr(rp, "_execute_notebook", fake_execute({"nb_ok_a": "cell_error"}))
    err = Capture()
    # even a run that fails first completes the killed run's swap (it was complete and checked)
    assert reproduce(out, notebooks=[NB_A], log=Capture(), error_log=err) == 1
    assert "completed the commit that pid" in err.lines[0]
    assert not (out / rp.COMMIT_MARKER).exists() and not _staging_dirs(out)
    assert (out / "figures" / "fx_b.png").read_text() == "new figures/fx_b.png\n"
    assert (out / "tables" / "fx_a.csv").read_text() == "new tables/fx_a.csv\n"
    assert "nb_ok_b" in (out / "README.md").read_text()
    assert sorted(p.name for p in (out / "notebooks").iterdir()) == ["nb_ok_a.ipynb", "nb_ok_b.ipynb"]


def test_unrecoverable_marker_warns_and_is_kept_until_its_notebooks_ran(tmp_path, monkeypatch):
    monkeypatch.setattr(rp, "_execute_notebook", fake_execute({}))
    out = tmp_path / "reports"
    _old_ab(out)
    (out / rp.COMMIT_MARKER).write_text('{"notebooks": ["nb_ok_a", "nb_ok_b"]}')  # no staging
    summary = write_summary(out, [NB_A, NB_B], repo=tmp_path).read_text()
    assert "may be inconsistent" in summary and "`nb_ok_a`, `nb_ok_b`" in summary
    err = Capture()
    assert reproduce(out, notebooks=[NB_A, NB_B], only="nb_ok_a", log=Capture(), error_log=err) == 0
    assert "a previous run was interrupted while committing" in err.lines[0]
    assert "nb_ok_a, nb_ok_b there may mix two runs" in err.lines[0]
    assert rp.read_commit_marker(out) == ["nb_ok_b"]
    summary = (out / "README.md").read_text()
    assert "may be inconsistent" in summary and "`nb_ok_b`" in summary and "`nb_ok_a`" not in summary
    assert "nb_ok_b in" in err.text and "kept until they are regenerated" in err.text
    err = Capture()
    assert reproduce(out, notebooks=[NB_A, NB_B], log=Capture(), error_log=err) == 0
    assert "interrupted while committing" in err.lines[0]
    assert not (out / rp.COMMIT_MARKER).exists()
    assert "may be inconsistent" not in (out / "README.md").read_text()


def test_unreadable_marker_counts_as_all_notebooks(tmp_path):
    out = tmp_path / "reports"
    out.mkdir()
    (out / rp.COMMIT_MARKER).write_text("garbage")
    assert rp.read_commit_marker(out, [NB_A, NB_B]) == ["nb_ok_a", "nb_ok_b"]
    assert rp.read_commit_marker(tmp_path) is None


def test_marker_appearing_during_the_run_aborts_before_moving(tmp_path, monkeypatch):
    out = tmp_path / "reports"
    before = _old_ab(out)
    inner = fake_execute({})

    def execute_and_start_a_concurrent_commit(source, executed, parameters, repo, **kwargs):
        inner(source, executed, parameters, repo)
        (out / rp.COMMIT_MARKER).write_text('{"notebooks": ["nb_ok_a"]}')

    monkeypatch.setattr(rp, "_execute_notebook", execute_and_start_a_concurrent_commit)
    err = Capture()
    assert reproduce(out, notebooks=[NB_A], log=Capture(), error_log=err) == 1
    assert "appeared or changed while this run was in progress" in err.text
    after = _files(out)
    assert after.pop(rp.COMMIT_MARKER) == b'{"notebooks": ["nb_ok_a"]}'
    assert after == before


def test_out_dir_changed_during_the_run_aborts_before_moving(tmp_path, monkeypatch):
    out = tmp_path / "reports"
    _old_ab(out)
    inner = fake_execute({})

    def execute_and_edit_out_dir(source, executed, parameters, repo, **kwargs):
        inner(source, executed, parameters, repo)
        (out / "tables" / "fx_b.csv").write_text("edited by hand meanwhile\n")

    monkeypatch.setattr(rp, "_execute_notebook", execute_and_edit_out_dir)
    err = Capture()
    assert reproduce(out, notebooks=[NB_A], log=Capture(), error_log=err) == 1
    assert "changed while this run was in progress (tables/fx_b.csv)" in err.text
    assert (out / "tables" / "fx_a.csv").read_bytes() == b"old tables/fx_a.csv\n"
    assert not (out / rp.COMMIT_MARKER).exists()


def test_obstacles_are_found_before_anything_runs(tmp_path, no_execution):
    from supercav.runner import staging

    out = tmp_path / "reports"
    (out / "figures" / "fx_a.png").mkdir(parents=True)  # a folder where a file goes
    (out / "tables").mkdir()
    (out / "tables" / "fx_a.csv").write_text("old\n")
    before = _files(out)
    err = Capture()
    assert reproduce(out, notebooks=[NB_A], log=Capture(), error_log=err) == 2
    assert f"{out / 'figures' / 'fx_a.png'} is a folder where the run writes the file" in err.text
    assert len(err.lines) == 1 and _files(out) == before and not _staging_dirs(out)
    (tmp_path / "x" / "data").mkdir(parents=True)
    (tmp_path / "x" / "data" / "sub").write_text("a file where a folder goes\n")
    assert staging.out_tree_problems(tmp_path / "x", ["data/sub/a.npz", "data/b.npz"]) == [
        f"{tmp_path / 'x' / 'data' / 'sub'} is not a folder, but data/sub/a.npz goes below it"]


@pytest.mark.parametrize("failing", [1, 2, 4])
def test_a_failing_rename_is_undone_and_out_dir_byte_identical(tmp_path, monkeypatch, failing):
    from supercav.runner import staging

    monkeypatch.setattr(rp, "_execute_notebook", fake_execute({}))
    real_rename = staging._rename
    calls = []

    def full_disk(src, dst):
        calls.append(dst)
        if len(calls) == failing:
            raise OSError(28, "No space left on device")
        real_rename(src, dst)

    monkeypatch.setattr(staging, "_rename", full_disk)
    out = tmp_path / "reports"
    before = _old_ab(out)
    err = Capture()
    assert reproduce(out, notebooks=[NB_A, NB_B], log=Capture(), error_log=err) == 1
    assert "No space left on device" in err.text and "the renames done were undone" in err.text
    assert _files(out) == before and not _staging_dirs(out)


def test_swap_refused_when_a_folder_is_on_another_filesystem(tmp_path, monkeypatch):
    from supercav.runner import staging

    out = tmp_path / "reports"
    _old_ab(out)
    real_lstat = os.lstat

    class Other:
        def __init__(self, st):
            self._st = st

        def __getattr__(self, name):
            return 1 + self._st.st_dev if name == "st_dev" else getattr(self._st, name)

    monkeypatch.setattr(staging.os, "lstat",
                        lambda p: Other(real_lstat(p)) if Path(p).name == "tables" else real_lstat(p))
    assert staging.swap_problems(out, tmp_path / "elsewhere", ["tables"]) == [
        f"{out / 'tables'} is on another filesystem than {out}"]


def test_seeding_copies_everything_but_the_runner_files(tmp_path, monkeypatch):
    seen = {}

    def execute(source, executed, parameters, repo, **kwargs):
        staging = Path(parameters["out_dir"])
        seen["files"] = sorted(p.relative_to(staging).as_posix() for p in staging.rglob("*")
                               if p.is_file())
        fake_execute({})(source, executed, parameters, repo)

    monkeypatch.setattr(rp, "_execute_notebook", execute)
    out = tmp_path / "reports"
    _old_ab(out)
    (out / ".README-abc.md").write_text("left over")
    assert reproduce(out, notebooks=[NB_A], log=Capture(), error_log=Capture()) == 0
    assert "README.md" not in seen["files"] and ".README-abc.md" not in seen["files"]
    assert "notebooks/nb_ok_b.ipynb" in seen["files"]  # other notebooks' copies survive
    assert "tables/unrelated.csv" in seen["files"]
    assert (out / ".README-abc.md").read_text() == "left over"  # dot entries: never touched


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
    (repo / "data" / "scenarios").mkdir(parents=True)
    (repo / "data" / "scenarios" / "vehicle.toml").write_text("a = 1\n")
    (repo / "data" / "scenarios" / "case.toml").write_text("b = 2\n")
    (repo / "data" / "vehicles").mkdir()
    (repo / "data" / "vehicles" / "v1.toml").write_text("c = 3\n")
    (repo / "data" / "sweeps").mkdir()  # the sweep command's inputs: not hashed here
    (repo / "data" / "sweeps" / "s.toml").write_text("d = 4\n")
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
    assert f"| `data/scenarios/vehicle.toml` | `{digest}` |" in text
    assert text.index("data/scenarios/case.toml") < text.index("data/scenarios/vehicle.toml")
    assert text.index("data/scenarios/vehicle.toml") < text.index("data/vehicles/v1.toml")
    assert "data/sweeps/s.toml" not in text
    assert text.index("[a_table](tables/a_table.md)") < text.index("[b_table](tables/b_table.md)")
    assert text.index("### nb_ok_a") < text.index("### Other outputs")
    assert text.index("[alpha](figures/alpha.pdf)") < text.index("[zeta](figures/zeta.png)")
    assert "### nb_ok_a\n\nfixture A. Not run into this folder." in text


def test_main_handles_sigterm_like_ctrl_c_and_restores_the_handler(tmp_path, no_execution):
    import signal

    before = signal.getsignal(signal.SIGTERM)
    assert rp.main(["--only", "nosuch", "--out", str(tmp_path / "r")]) == 2
    assert signal.getsignal(signal.SIGTERM) is before
    with pytest.raises(KeyboardInterrupt):
        rp._interrupt_on_sigterm(signal.SIGTERM, None)


def test_kernel_environment_puts_repo_first(tmp_path):
    env = rp.kernel_environment(tmp_path, {"PYTHONPATH": os.pathsep.join(["/x", str(tmp_path)])})
    assert env["PYTHONPATH"].split(os.pathsep) == [str(tmp_path), "/x"]


@pytest.mark.parametrize("caller", [
    {},
    {"MPLBACKEND": "module://matplotlib_inline.backend_inline", "OPENBLAS_NUM_THREADS": "2"},
    {"MPLBACKEND": "svg", "OPENBLAS_NUM_THREADS": "1", "OMP_NUM_THREADS": "8", "OPENBLAS_CORETYPE": "Prescott"},
])
def test_kernel_environment_does_not_depend_on_the_caller(tmp_path, caller):
    # the kernels' backend and BLAS threads are the runner's, whatever the caller set
    env = rp.kernel_environment(tmp_path, caller)
    assert env["MPLBACKEND"] == "Agg"
    assert env["OPENBLAS_NUM_THREADS"] == env["OMP_NUM_THREADS"] == env["MKL_NUM_THREADS"] == "1"
    assert env.get("OPENBLAS_CORETYPE") == rp.cpu_pinning_environment().get("OPENBLAS_CORETYPE")


def test_cpu_pinning_only_where_the_pinned_kernels_run():
    pinned = rp.cpu_pinning_environment("x86_64", {"avx", "avx2", "fma", "sse2"})
    assert pinned["OPENBLAS_CORETYPE"] == "Haswell"
    assert "AVX512F" in pinned["NPY_DISABLE_CPU_FEATURES"].split()
    assert rp.cpu_pinning_environment("x86_64", {"avx", "sse2"}) == {}  # no AVX2: Haswell kernels would crash
    assert rp.cpu_pinning_environment("aarch64", {"asimd"}) == {}


def test_pinned_kernel_environment_imports_numpy_and_runs_blas(tmp_path):
    # the pinned variables must not break numpy or OpenBLAS on this machine
    import subprocess
    env = rp.kernel_environment(tmp_path, dict(os.environ))
    code = "import numpy as np; a = np.arange(9.0).reshape(3, 3); print(float((a @ a).sum()))"
    out = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True, timeout=120)
    assert out.returncode == 0, out.stderr
    import numpy as np
    a = np.arange(9.0).reshape(3, 3)
    assert float(out.stdout) == float((a @ a).sum()) == 486.0


def test_kernel_is_not_interrupted_when_it_is_shut_down(tmp_path):
    # jupyter_client sends SIGINT before every shutdown; ipykernel then logs a stray
    # "KeyboardInterrupt caught in kernel" in a passing run. The runner's kernels get none.
    import asyncio
    import signal as _signal

    manager_class = rp._kernel_manager_class(rp.kernel_environment(tmp_path), tmp_path, tmp_path)
    sent = []

    class Recording(manager_class):
        async def _async_signal_kernel(self, signum):
            sent.append(signum)
            await super()._async_signal_kernel(signum)

    async def run():
        km = Recording(kernel_name="python3")
        await km.start_kernel()
        try:
            await km.interrupt_kernel()  # an interrupt while running still goes through
        finally:
            await km.shutdown_kernel()

    asyncio.run(run())
    assert sent == [_signal.SIGINT]
