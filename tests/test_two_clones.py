"""A regeneration in another checkout records no path of the machine, and --quick stays in scratch/.

The session's quick regeneration (``quick_clone``, tests/conftest.py) ran
``python -m supercav reproduce --quick`` inside a copy of this checkout at a temporary path, with
no ``PYTHONPATH``: no file it wrote may contain that path, this checkout's, the temporary folder,
the Python environment or the home directory. That two checkouts write byte-identical reports is
what CI's ``reproduce --check`` (a checkout at another path) proves against reports/.
"""

import json
import sys
from pathlib import Path

import pytest

from supercav.runner.executed import display_path

ROOT = Path(__file__).resolve().parents[1]
pytestmark = pytest.mark.notebook


def test_no_machine_path_in_any_output(quick_clone, quick_reports):
    clone, _ = quick_clone
    machine = {str(clone), str(clone.resolve()), str(clone.parent), sys.prefix, sys.base_prefix,
               str(Path.home()), str(ROOT), "PosixPath("}
    files = [p for p in quick_reports.rglob("*") if p.is_file()]
    assert len(files) > 50 and any(p.suffix == ".ipynb" for p in files)
    for path in files:
        text = path.read_bytes().decode("utf-8", errors="replace")
        found = sorted(m for m in machine if m in text)
        assert not found, f"{path.relative_to(quick_reports)} contains {found}"


def test_quick_writes_into_scratch_says_so_and_leaves_reports_alone(quick_clone, quick_reports):
    clone, result = quick_clone
    assert f"--quick: writing into {quick_reports}" in result.stdout
    assert "not the reproduction" in result.stdout
    assert not (clone / "reports" / "tables").exists()  # the clone's reports/ holds sweeps/ only
    assert sorted(p.name for p in (clone / "reports").iterdir()) == ["sweeps"]
    executed = json.loads((quick_reports / "notebooks" / "01_model.ipynb").read_text("utf-8"))
    injected = [c for c in executed["cells"] if "injected-parameters" in c["metadata"].get("tags", [])]
    assert 'out_dir = "scratch/quick"' in "".join(injected[0]["source"])  # repository-relative


def test_quick_summary_says_it_is_not_the_reproduction(quick_reports):
    text = (quick_reports / "README.md").read_text(encoding="utf-8")
    assert "--quick" in text and "not the reproduction" in text.lower()


def test_display_path(tmp_path):
    assert display_path(ROOT / "reports", ROOT) == "reports"
    assert display_path(ROOT, ROOT) == "."
    assert display_path(tmp_path / "x", ROOT) == str((tmp_path / "x").resolve())
