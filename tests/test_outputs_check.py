"""``reproduce --check``: the committed reports/ are what the code produces.

The unit tests pin down the comparison (bytes, timing outputs by structure, stale and new
files). The notebook tests regenerate notebook 04 in copies of this checkout under different
caller environments (backend, BLAS threads, working directory) and compare with the committed
reports/, and show that a deliberately changed committed table fails the check. The full
regeneration is checked by ``.ci/run`` (``python -m supercav reproduce --check``).
"""

import io
import json
import os
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

from supercav.runner import outputs_check as oc
from supercav.runner import reproduce as rp
from supercav.runner.nbparams import ROOT_ENV, load_registry

ROOT = Path(__file__).resolve().parents[1]


def _png(width_in: float) -> bytes:
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    fig = plt.figure(figsize=(width_in, 2), dpi=50)
    buf = io.BytesIO()
    fig.savefig(buf, format="png")
    plt.close(fig)
    return buf.getvalue()


def _tree(root: Path, files: dict) -> Path:
    for rel, data in files.items():
        path = root / rel
        path.parent.mkdir(parents=True, exist_ok=True)
        path.write_bytes(data if isinstance(data, bytes) else data.encode())
    return root


def _notebook(outputs) -> str:
    return json.dumps({"cells": [{"cell_type": "code", "source": "x = 1", "outputs": outputs}]})


def test_identical_trees_have_no_differences(tmp_path):
    files = {"tables/a.csv": "x,y\n1,2\n", "README.md": "# r\n"}
    new, old = _tree(tmp_path / "new", files), _tree(tmp_path / "old", files)
    assert oc.compare_trees(new, old, files, complete=True) == []


def test_a_changed_table_is_named_with_its_first_differing_line(tmp_path):
    new = _tree(tmp_path / "new", {"tables/a.csv": "x,y\n1,2\n3,4\n"})
    old = _tree(tmp_path / "old", {"tables/a.csv": "x,y\n1,2\n3,5\n"})
    assert oc.compare_trees(new, old, ["tables/a.csv"]) == [
        oc.Difference("tables/a.csv", "differs", "first at line 3")]


def test_timing_outputs_are_compared_by_structure_only(tmp_path):
    timing = ["tables/t.csv", "figures/t.png", "notebooks/t.ipynb"]
    new = _tree(tmp_path / "new", {"tables/t.csv": "N,method,seconds\n100,svd,0.5\n",
                                   "figures/t.png": _png(3),
                                   "notebooks/t.ipynb": _notebook([{"output_type": "stream"}])})
    same = _tree(tmp_path / "same", {"tables/t.csv": "N,method,seconds\n100,svd,0.75\n",
                                     "figures/t.png": _png(3),
                                     "notebooks/t.ipynb": _notebook([{"output_type": "stream", "text": "1 s"}])})
    assert oc.compare_trees(new, same, timing, timing) == []
    other = _tree(tmp_path / "other", {"tables/t.csv": "N,method,seconds\n100,toeplitz,0.5\n",
                                       "figures/t.png": _png(4),
                                       "notebooks/t.ipynb": _notebook([])})
    found = {d.path: d for d in oc.compare_trees(new, other, timing, timing)}
    assert {d.kind for d in found.values()} == {"structure"}
    assert found["tables/t.csv"].detail == "non-numeric cells differ at line 2"
    assert found["figures/t.png"].detail == "150x100 px regenerated, 200x100 px committed"
    assert "cell 0" in found["notebooks/t.ipynb"].detail
    # the same tables, not named as timing outputs, must match byte for byte
    assert [d.path for d in oc.compare_trees(new, same, timing)] == ["notebooks/t.ipynb", "tables/t.csv"]


def test_stale_new_and_foreign_files(tmp_path):
    new = _tree(tmp_path / "new", {"tables/a.csv": "1\n", "tables/b.csv": "2\n"})
    old = _tree(tmp_path / "old", {"tables/a.csv": "1\n", "tables/gone.csv": "3\n",
                                   "sweeps/s/results.csv": "4\n", "tables/benchmarks.csv": "5\n",
                                   ".regeneration-in-progress": "{}"})
    written = ["tables/a.csv", "tables/b.csv"]
    foreign = rp.FOREIGN_OUTPUTS
    assert oc.compare_trees(new, old, written, foreign=foreign) == [
        oc.Difference("tables/b.csv", "not committed", "written by the run, absent from the committed tree")]
    complete = oc.compare_trees(new, old, written, complete=True, foreign=foreign)
    assert [(d.path, d.kind) for d in complete] == [("tables/b.csv", "not committed"),
                                                   ("tables/gone.csv", "stale")]


def test_report_lines_name_every_file(tmp_path):
    lines = oc.format_report([oc.Difference("tables/a.csv", "differs", "first at line 3")], "reports", 5, [])
    assert lines[0].startswith("check: 1 file(s) of reports differ")
    assert lines[1] == "  tables/a.csv: differs (first at line 3)"
    ok = oc.format_report([], "reports", 5, ["tables/scaling_cost.csv"])
    assert ok == ["check: the regenerated outputs are identical to reports (5 file(s) compared; "
                  "timing outputs compared by structure: tables/scaling_cost.csv)"]


def test_check_refuses_quick_and_leaves_no_output_folder(tmp_path):
    errors = []
    code = rp.reproduce(tmp_path / "none", quick=True, only="01", check=True, error_log=errors.append)
    assert code == rp.EXIT_BAD_INPUT and "--quick" in errors[0]
    code = rp.reproduce(tmp_path / "none", only="01", check=True, error_log=errors.append)
    assert code == rp.EXIT_BAD_INPUT and "not a folder of committed outputs" in errors[-1]
    assert not (tmp_path / "none").exists()


# ------------------------------------------------------------------ against the committed reports


def _copy_checkout(target: Path) -> Path:
    target.mkdir(parents=True)
    ignore = shutil.ignore_patterns("__pycache__", ".ipynb_checkpoints", ".reproduce-staging-*", "shards",
                                    "failed")
    for folder in ("supercav", "notebooks", "data", "reports"):
        shutil.copytree(ROOT / folder, target / folder, ignore=ignore)
    for name in ("pyproject.toml", "requirements-lock.txt"):
        shutil.copy2(ROOT / name, target)
    return target


def _lock_mismatch() -> str | None:
    problems = oc.environment_differences(ROOT / "requirements-lock.txt")
    if problems:
        return ("the committed reports are byte-reproducible in the environment of requirements-lock.txt; "
                f"this one differs ({'; '.join(problems[:3])})")
    return None


def _check(checkout: Path, env_changes: dict, cwd: Path, only: str) -> subprocess.CompletedProcess:
    env = {k: v for k, v in os.environ.items() if k not in ("PYTHONPATH", ROOT_ENV)}
    for key, value in env_changes.items():
        if value is None:
            env.pop(key, None)
        else:
            env[key] = value
    env[ROOT_ENV] = str(checkout)
    env["PYTHONPATH"] = str(checkout)
    return subprocess.Popen([sys.executable, "-m", "supercav", "reproduce", "--check", "--only", only],
                            cwd=cwd, env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)


CALLER_ENVIRONMENTS = {
    "no backend, BLAS threads unset": {"MPLBACKEND": None, "OPENBLAS_NUM_THREADS": None, "OMP_NUM_THREADS": None},
    "svg backend, 2 BLAS threads": {"MPLBACKEND": "svg", "OPENBLAS_NUM_THREADS": "2", "OMP_NUM_THREADS": "2"},
    "inline backend, 1 BLAS thread": {"MPLBACKEND": "module://matplotlib_inline.backend_inline",
                                      "OPENBLAS_NUM_THREADS": "1"},
}


@pytest.mark.notebook
def test_committed_reports_regenerate_identically_whatever_the_callers_environment(tmp_path):
    reason = _lock_mismatch()
    if reason:
        pytest.skip(reason)
    load_registry()
    runs = {}
    for index, (label, changes) in enumerate(CALLER_ENVIRONMENTS.items()):
        checkout = _copy_checkout(tmp_path / f"c{index}" / "repo")
        cwd = tmp_path / f"c{index}" / "elsewhere"  # not the repository root
        cwd.mkdir()
        runs[label] = _check(checkout, changes, cwd, "04")
    failed = []
    for label, run in runs.items():
        out, err = run.communicate(timeout=900)
        if run.returncode != 0:
            failed.append(f"--- caller environment: {label} (exit {run.returncode})\n{(out + err)[-1500:]}")
    assert not failed, "\n".join(failed)


@pytest.mark.notebook
def test_a_stale_committed_table_fails_the_check_and_names_it(tmp_path):
    reason = _lock_mismatch()
    if reason:
        pytest.skip(reason)
    checkout = _copy_checkout(tmp_path / "repo")
    load_registry()
    spec = next(nb for nb in rp.NOTEBOOKS if nb.name == "01_model")
    table = next(rel for rel in spec.expected_outputs if rel.endswith(".csv"))
    path = checkout / "reports" / table
    lines = path.read_text().splitlines(keepends=True)
    path.write_text("".join(lines[:-1]) + lines[-1].replace(",", ",9", 1))  # a changed result
    before = {p: p.read_bytes() for p in (checkout / "reports").rglob("*") if p.is_file()}
    run = _check(checkout, {}, tmp_path, "01")
    out, err = run.communicate(timeout=600)
    assert run.returncode == 1, out + err
    assert f"  {table}: differs" in err
    after = {p: p.read_bytes() for p in (checkout / "reports").rglob("*") if p.is_file()}
    assert after == before  # the check never changes the output folder


def test_environment_differences_against_a_lock(tmp_path, monkeypatch):
    import importlib.metadata
    lock = tmp_path / "lock.txt"
    numpy_version = importlib.metadata.version("numpy")
    lock.write_text(f"# header\nnumpy=={numpy_version}\nscipy==0.0.1\nunrelated==1.0\n-e .\n")
    assert oc.environment_differences(lock, ("numpy", "scipy", "absent")) == [
        f"scipy {importlib.metadata.version('scipy')} installed, 0.0.1 locked"]
