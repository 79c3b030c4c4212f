"""Runs by hand write into the git-ignored scratch folder, never into the committed reports/.

A notebook executed with its default parameters (no papermill, the kernel in ``notebooks/``,
as JupyterLab starts it) and ``python -m supercav bench --quick`` leave ``git status``
unchanged; only ``reproduce`` or an explicit ``out_dir``/``--out`` write ``reports/``.
"""

import subprocess
from pathlib import Path

import pytest

from supercav.runner import bench
from supercav.studies.notebook_params import NOTEBOOKS, SCRATCH_DIR

ROOT = Path(__file__).resolve().parents[1]


def _git(*args):
    return subprocess.run(["git", "-C", str(ROOT), *args], capture_output=True, text=True)


needs_git = pytest.mark.skipif(_git("rev-parse", "--git-dir").returncode != 0,
                               reason="not a git checkout")


def _reports_snapshot():
    """(path, mtime_ns, size) of every file under reports/: a rewrite with equal bytes shows too."""
    return sorted((str(p), p.stat().st_mtime_ns, p.stat().st_size)
                  for p in (ROOT / "reports").rglob("*") if p.is_file())


def _status():
    result = _git("status", "--porcelain", "--untracked-files=all")
    assert result.returncode == 0, result.stderr
    return result.stdout


def test_every_notebook_defaults_to_the_scratch_folder():
    assert len(NOTEBOOKS) == 11  # the registry is filled on import, whatever ran before
    for nb in NOTEBOOKS:
        assert nb.params.model_fields["out_dir"].default == SCRATCH_DIR, nb.name


@needs_git
def test_scratch_folder_is_ignored():
    assert _git("check-ignore", "-q", f"{SCRATCH_DIR}/tables/claims.csv").returncode == 0
    assert _git("check-ignore", "-q", "reports/tables/claims.csv").returncode != 0


@needs_git
@pytest.mark.notebook
@pytest.mark.parametrize("name", ["01_model", "07_claims"])
def test_notebook_run_by_hand_leaves_git_status_unchanged(name, monkeypatch):
    import nbformat
    from nbclient import NotebookClient

    before, reports = _status(), _reports_snapshot()
    monkeypatch.setenv("PYTHONPATH", str(ROOT))  # this checkout's package, whatever is installed
    nb = nbformat.read(ROOT / "notebooks" / f"{name}.ipynb", as_version=4)
    NotebookClient(nb, timeout=600, kernel_name="python3",
                   resources={"metadata": {"path": str(ROOT / "notebooks")}}).execute()
    assert _status() == before
    assert _reports_snapshot() == reports
    expected = next(n for n in NOTEBOOKS if n.name == name).outputs
    assert all((ROOT / SCRATCH_DIR / rel).is_file() for rel in expected)


@needs_git
def test_bench_quick_leaves_git_status_unchanged():
    before, reports = _status(), _reports_snapshot()
    assert bench.main(["--quick", "--sizes", "20", "--trials", "3", "--no-memory"]) == 0
    assert _status() == before
    assert _reports_snapshot() == reports
    assert (ROOT / SCRATCH_DIR / "tables" / "benchmarks.csv").is_file()
