"""``reproduce`` on the fixture notebooks (tests/fixtures): what a user sees, in-process.

One module-scoped run of nb_ok_a and nb_ok_b into an output folder that already holds a user's
file and a sweep; each test works on its own copy of the result. Failures, interrupts and a full
disk must leave the output folder byte for byte as it was; bad input is exit 2 before anything
runs. The kill test of the real command is tests/test_reliability.py.
"""

import dataclasses
import errno
import json
import os
import shutil
import sys
from pathlib import Path

import pytest

from conftest import ROOT, Capture, beside
from supercav.runner import executed, reproduce as rp

sys.path.insert(0, str(ROOT / "tests" / "fixtures"))
from fixture_specs import FIXTURE_NOTEBOOKS  # noqa: E402

FIX = {nb.name: nb for nb in FIXTURE_NOTEBOOKS}
NB_A, NB_B, NB_FAIL = FIX["nb_ok_a"], FIX["nb_ok_b"], FIX["nb_fail"]
USER_FILES = {"mine.txt": "the user's notes\n", "sweeps/s/results.csv": "a,b\n1,2\n"}


def tree(root: Path) -> dict:
    """Every entry below ``root``: bytes (or link target) and mode; what 'unchanged' compares."""
    state = {}
    for path in sorted(root.rglob("*")):
        rel, stat = path.relative_to(root).as_posix(), path.lstat()
        content = os.readlink(path) if path.is_symlink() else path.read_bytes() if path.is_file() else None
        state[rel] = (content, stat.st_mode)
    return state


def _run(out, notebooks=(NB_A, NB_B), **kwargs):
    log, err = Capture(), Capture()
    code = rp.reproduce(out, notebooks=list(notebooks), repo=ROOT, log=log, error_log=err, **kwargs)
    return code, log, err


def _user_folder(out: Path) -> Path:
    for rel, text in USER_FILES.items():
        (out / rel).parent.mkdir(parents=True, exist_ok=True)
        (out / rel).write_text(text)
    return out


@pytest.fixture(scope="module")
def first_run(tmp_path_factory):
    out = _user_folder(tmp_path_factory.mktemp("first") / "OUT")
    code, log, err = _run(out)
    assert code == 0, err.text
    return out, log


@pytest.fixture
def out(first_run, tmp_path):
    """A copy of the first run's output folder, alone in its parent."""
    copy = tmp_path / "OUT"
    shutil.copytree(first_run[0], copy, symlinks=True)
    return copy


def test_success_writes_outputs_copies_summary_and_keeps_the_users_files(first_run):
    out, log = first_run
    for nb in (NB_A, NB_B):
        assert all((out / rel).stat().st_size > 0 for rel in nb.outputs), nb.name
        assert (out / nb.executed_path).is_file()
    assert (out / "README.md").is_file()
    assert all((out / rel).read_text() == text for rel, text in USER_FILES.items())
    assert beside(out) == ["OUT"]  # no staging folder left
    assert log.lines[0] == "[1/2] nb_ok_a ..." and log.lines[1].startswith("[1/2] nb_ok_a ... ok (")
    assert f"into {out}" in log.lines[-1]


def test_kernel_runs_this_interpreter_in_the_repository(first_run):
    kernel = json.loads((first_run[0] / "data" / "fx_a_kernel.json").read_text())
    assert kernel["executable"] == sys.executable
    assert kernel["cwd"] == str(ROOT) and kernel["pythonpath"][0] == str(ROOT)


def test_executed_copy_has_no_staging_path_and_no_timings(first_run, tmp_path_factory):
    out = first_run[0]
    text = (out / NB_A.executed_path).read_text(encoding="utf-8")
    assert f'out_dir = \\"{out}\\"' in text  # OUT outside the repository: shown as it is
    rest = text.replace(str(out), "OUT")
    assert str(out.parent) not in rest and str(ROOT) not in rest
    assert '"start_time"' not in rest and '"duration"' not in rest and '"execution"' not in rest


def test_check_identical_then_different_never_changes_out(first_run):
    out = first_run[0]  # the run's own folder: the executed copies record its path
    before = tree(out)
    code, log, err = _run(out, check=True, only="nb_ok_a")
    assert code == 0, err.text
    assert "identical" in log.text and tree(out) == before
    # not the repository's reports/: compared with OUT as it is, and said so
    assert f"identical to {out} as it is (OUT is not the repository's reports/, so not git HEAD)" in log.text
    table = out / "tables" / "fx_a.csv"
    original = table.read_bytes()
    try:
        table.write_text("edited\n")
        edited = tree(out)
        code, log, err = _run(out, check=True, only="nb_ok_a")
        assert code == 1 and "tables/fx_a.csv: differs" in err.text
        assert tree(out) == edited and beside(out) == ["OUT"]
    finally:
        table.write_bytes(original)


def test_check_names_a_committed_output_that_no_notebook_writes(first_run):
    """A full --check: a table left in tables/ that no notebook writes any more is a difference."""
    out = first_run[0]
    stale = out / "tables" / "gone.csv"
    stale.write_text("a\n1\n")
    try:
        code, log, err = _run(out, check=True)
        assert code == 1 and "tables/gone.csv: stale (committed, but no notebook writes it)" in err.text
        assert "mine.txt" not in err.text and "sweeps/" not in err.text  # the user's and the sweeps' files
    finally:
        stale.unlink()


def test_only_keeps_the_other_notebooks_outputs_and_the_users_files(out):
    (out / "tables" / "fx_a.csv").write_text("x,y\n0.5,0.25\n1.0,1.0\n")  # what nb_ok_b reads
    before = tree(out)
    code, _, err = _run(out, [NB_A, NB_B], only="nb_ok_b")
    assert code == 0, err.text
    after = tree(out)
    assert after["tables/fx_a.csv"] == before["tables/fx_a.csv"]
    assert (out / "tables" / "fx_b.csv").read_text().splitlines()[1] == "1.000000,0.500000"
    assert all(after[rel] == before[rel] for rel in USER_FILES)


def test_failing_notebook_names_the_cell_and_leaves_out_unchanged(out):
    before = tree(out)
    code, log, err = _run(out, [NB_FAIL])  # writes fx_fail.csv, then fails
    assert code == 1
    cells = json.loads((ROOT / NB_FAIL.path).read_text())["cells"]
    failing = max(i for i, c in enumerate(cells) if "1 / (" in "".join(c["source"]))
    assert f"notebook nb_fail failed in cell {failing} of {ROOT / NB_FAIL.path}" in err.lines[0]
    assert "ZeroDivisionError" in err.lines[0] and "[1/1] nb_fail ... FAILED" in log.text
    assert tree(out) == before and beside(out) == ["OUT"]


def test_missing_and_stale_expected_outputs_fail_naming_them(out):
    (out / "tables" / "stale.csv").write_text("from an earlier run\n")
    before = tree(out)
    nb = dataclasses.replace(NB_B, outputs=(*NB_B.outputs, "tables/never.csv", "tables/stale.csv"))
    code, _, err = _run(out, [nb])
    assert code == 1
    assert "tables/never.csv (missing)" in err.text and "tables/stale.csv (not written by this run" in err.text
    assert tree(out) == before


@pytest.fixture
def no_execution(monkeypatch):
    import papermill

    def refuse(*args, **kwargs):
        raise AssertionError("a notebook ran although the request was invalid")

    monkeypatch.setattr(papermill, "execute_notebook", refuse)


def _undeclared_parameter(tmp_path):
    nb = json.loads((ROOT / NB_A.path).read_text())
    cell = next(c for c in nb["cells"] if "parameters" in c["metadata"].get("tags", []))
    cell["source"] = "".join(cell["source"]) + "\nsurprise = 1\n"
    path = tmp_path / "nb_ok_a.ipynb"
    path.write_text(json.dumps(nb))
    return dataclasses.replace(NB_A, path=path)


@pytest.mark.parametrize("kwargs, expected", [
    ({"only": "nosuch"}, "--only: unknown notebook 'nosuch'; known: nb_ok_a, nb_ok_b"),
    ({"only": ["nb_ok_a,"]}, "--only: empty notebook name"),
    ({"timeout": 0}, "--timeout: expected seconds in (0, 14400]"),
    ({"timeout": float("nan")}, "--timeout: expected seconds"),
    ({"timeout": 1e9}, "--timeout: expected seconds"),
    ({"check": True, "quick": True}, "--check compares a full run"),
    ({"notebooks": [dataclasses.replace(NB_A, path=Path("tests/fixtures/nope.ipynb"))]},
     "notebook nb_ok_a: file not found"),
    ({"notebooks": "undeclared"}, "assigns surprise, not declared in its parameters model"),
])
def test_bad_input_exits_2_in_one_line_before_anything_runs(tmp_path, no_execution, kwargs, expected):
    out = tmp_path / "OUT"
    if kwargs.get("notebooks") == "undeclared":
        kwargs["notebooks"] = [_undeclared_parameter(tmp_path)]
    kwargs.setdefault("notebooks", [NB_A, NB_B])
    code, log, err = _run(out, **kwargs)
    assert code == 2 and len(err.lines) == 1 and expected in err.lines[0], err.text
    assert not out.exists() and not log.lines


def test_bad_out_and_quick_over_reports_exit_2(tmp_path, no_execution):
    (tmp_path / "file").write_text("x")
    code, _, err = _run(tmp_path / "file" / "OUT")
    assert code == 2 and "file" in err.text and len(err.lines) == 1
    code, _, err = _run(ROOT / "reports", quick=True)
    assert code == 2 and "a quick run never writes over the committed results" in err.text


def test_interrupt_exits_130_and_leaves_out_unchanged(out, monkeypatch):
    import papermill

    def interrupted(*args, **kwargs):
        raise KeyboardInterrupt

    monkeypatch.setattr(papermill, "execute_notebook", interrupted)
    before = tree(out)
    code, _, err = _run(out)
    assert code == 130 and err.lines == [f"error: interrupted; {out} unchanged"]
    assert tree(out) == before and beside(out) == ["OUT"]


def test_full_disk_is_one_line_exit_1_and_leaves_out_unchanged(out, monkeypatch):
    import papermill

    def fake_execute(source, target, parameters, **kwargs):  # writes what nb_ok_a writes
        for rel in NB_A.outputs:
            (Path(parameters["out_dir"]) / rel).write_text("new\n")
        Path(target).write_text((out / NB_A.executed_path).read_text())

    def full(path, replacements):
        raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC), str(path))

    monkeypatch.setattr(papermill, "execute_notebook", fake_execute)
    monkeypatch.setattr(executed, "normalise_executed_file", full)
    before = tree(out)
    code, _, err = _run(out, [NB_A])
    assert code == 1 and len(err.lines) == 1 and "No space left on device" in err.lines[0]
    assert tree(out) == before and beside(out) == ["OUT"]


@pytest.mark.notebook
def test_a_hung_notebook_times_out_naming_notebook_and_cell(out, tmp_path):
    nb = json.loads((ROOT / NB_FAIL.path).read_text())
    hung = 1 + next(i for i, c in enumerate(nb["cells"]) if "parameters" in c["metadata"].get("tags", []))
    nb["cells"].insert(hung, {"cell_type": "code", "metadata": {}, "outputs": [], "execution_count": None,
                           "source": "import time\ntime.sleep(120)  # a hung computation"})
    path = tmp_path / "nb_sleep.ipynb"
    path.write_text(json.dumps(nb))
    before = tree(out)
    code, _, err = _run(out, [dataclasses.replace(NB_FAIL, path=path)], timeout=3)
    assert code == 1
    assert f"notebook nb_fail failed in cell {hung} of {path} (starts with: import time): timed out after 3 s" \
        in err.lines[0]
    assert tree(out) == before


def test_main_handles_sigterm_like_ctrl_c_and_restores_the_handler(tmp_path, no_execution):
    import signal

    before = signal.getsignal(signal.SIGTERM)
    assert rp.main(["--only", "nosuch", "--out", str(tmp_path / "r")]) == 2
    assert signal.getsignal(signal.SIGTERM) is before


def test_kernel_environment_puts_repo_first(tmp_path):
    env = rp.kernel_environment(tmp_path, {"PYTHONPATH": os.pathsep.join(["/x", str(tmp_path)])})
    assert env["PYTHONPATH"].split(os.pathsep) == [str(tmp_path), "/x"]


@pytest.mark.parametrize("caller", [
    {},
    {"MPLBACKEND": "module://matplotlib_inline.backend_inline", "OPENBLAS_NUM_THREADS": "2"},
    {"MPLBACKEND": "svg", "OMP_NUM_THREADS": "8", "OPENBLAS_CORETYPE": "Prescott", "MATPLOTLIBRC": "/x"},
])
def test_kernel_environment_does_not_depend_on_the_caller(tmp_path, caller):
    env = rp.kernel_environment(tmp_path, caller)
    assert env["MPLBACKEND"] == "Agg" and env["PYTHONHASHSEED"] == "0" and "MATPLOTLIBRC" not in env
    assert env["OPENBLAS_NUM_THREADS"] == env["OMP_NUM_THREADS"] == env["MKL_NUM_THREADS"] == "1"
    assert env.get("OPENBLAS_CORETYPE") == rp.cpu_pinning_environment().get("OPENBLAS_CORETYPE")


def test_cpu_pinning_only_where_the_pinned_kernels_run():
    pinned = rp.cpu_pinning_environment("x86_64", {"avx", "avx2", "fma", "sse2"})
    assert pinned["OPENBLAS_CORETYPE"] == "Haswell"
    disabled = set(pinned["NPY_DISABLE_CPU_FEATURES"].split())
    assert disabled and disabled <= set(rp._NUMPY_AVX512_FEATURES)  # only AVX-512 names this numpy dispatches
    assert rp.cpu_pinning_environment("x86_64", {"avx", "sse2"}) == {}  # no AVX2: Haswell would crash
    assert rp.cpu_pinning_environment("aarch64", {"asimd"}) == {}


def test_pinned_kernel_environment_imports_numpy_and_runs_blas(tmp_path):
    import subprocess

    env = rp.kernel_environment(tmp_path, dict(os.environ))
    code = "import numpy as np; a = np.arange(9.0).reshape(3, 3); print(float((a @ a).sum()))"
    result = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True,
                            timeout=120)
    assert result.returncode == 0 and float(result.stdout) == 486.0, result.stderr


def test_kernel_is_not_interrupted_when_it_is_shut_down(tmp_path):
    # jupyter_client sends SIGINT before every shutdown; ipykernel then logs a stray
    # "KeyboardInterrupt caught in kernel" in a passing run. The runner's kernels get none.
    import asyncio
    import signal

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
            assert Path(km.connection_file).parent == tmp_path  # not the shared runtime folder
            await km.interrupt_kernel()  # an interrupt while running still goes through
        finally:
            await km.shutdown_kernel()

    asyncio.run(run())
    assert sent == [signal.SIGINT]
