"""Two checkouts at different absolute paths produce byte-identical reports.

``reproduce --quick --only 01,04`` runs in two copies of this checkout (each with its own
``reports/``, ``python -m supercav`` started inside it, no ``PYTHONPATH``); every file written
must be byte-identical between the two, except the timing tables (wall-clock measurements),
and no file may contain an absolute path of the machine: either checkout's path, the
temporary folder, the Python environment or the home directory.
"""

import os
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

from supercav.runner import reproduce as rp
from supercav.runner.nbparams import ROOT_ENV, load_registry

ROOT = Path(__file__).resolve().parents[1]

#: Files that may differ between the two runs: the wall-clock timings, as named in the registry
#: (``NotebookSpec.timing_outputs``) and by the bench command (none from 01 and 04 today).
load_registry()
TIMING_FILES = {*rp.BENCH_OUTPUTS, *(rel for nb in rp.NOTEBOOKS for rel in nb.timing_outputs)}


def _clone(target: Path) -> Path:
    target.mkdir(parents=True)
    for folder in ("supercav", "notebooks", "data"):
        shutil.copytree(ROOT / folder, target / folder,
                        ignore=shutil.ignore_patterns("__pycache__", ".ipynb_checkpoints"))
    shutil.copy2(ROOT / "pyproject.toml", target)
    return target


def _files(root: Path) -> dict[str, bytes]:
    return {p.relative_to(root).as_posix(): p.read_bytes() for p in sorted(root.rglob("*")) if p.is_file()}


@pytest.mark.notebook
def test_two_clones_at_different_paths_write_identical_reports(tmp_path):
    clones = [_clone(tmp_path / "first" / "supercav-ilc"), _clone(tmp_path / "second" / "x" / "repo")]
    env = {k: v for k, v in os.environ.items() if k not in ("PYTHONPATH", ROOT_ENV)}
    # both runs at once (wall time of one run on two cores)
    runs = [subprocess.Popen([sys.executable, "-m", "supercav", "reproduce", "--quick", "--only", "01,04"],
                             cwd=clone, env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
            for clone in clones]
    for run in runs:
        try:
            _, stderr = run.communicate(timeout=900)
        except subprocess.TimeoutExpired:
            for other in runs:
                other.kill()
            raise
        assert run.returncode == 0, stderr[-3000:]
    outputs = [_files(clone / "reports") for clone in clones]
    first, second = outputs
    assert "tables/scaling_cost.csv" in TIMING_FILES
    assert sorted(first) == sorted(second)
    assert any(rel.startswith("notebooks/") for rel in first) and "README.md" in first
    differing = sorted(rel for rel in first if first[rel] != second[rel] and rel not in TIMING_FILES)
    assert not differing
    machine = {str(tmp_path), str(tmp_path.resolve()), sys.prefix, sys.base_prefix, str(Path.home()),
               str(ROOT), "PosixPath("}
    machine |= {str(c) for c in clones}
    for rel, data in first.items():
        text = data.decode("utf-8", errors="replace")
        found = sorted(m for m in machine if m and m in text)
        assert not found, f"{rel} contains {found}"


def test_display_path_and_machine_paths_in_an_executed_copy(tmp_path):
    from supercav.runner.executed import _machine_path_replacements, _replace_strings, display_path

    assert display_path(ROOT / "reports", ROOT) == "reports"
    assert display_path(ROOT, ROOT) == "."
    assert display_path(tmp_path / "r", ROOT) == str((tmp_path / "r").resolve())
    staging = ROOT / "reports" / ".reproduce-staging-abc"
    cell = [f'out_dir = "{staging}"', f"{ROOT}/data/vehicles/v.toml", f"{ROOT / 'reports'}/figures"]
    for old, new in _machine_path_replacements(staging, ROOT / "reports", ROOT, "reports"):
        cell = _replace_strings(cell, old, new)
    assert cell == ['out_dir = "reports"', "data/vehicles/v.toml", "reports/figures"]
