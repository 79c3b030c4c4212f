"""Shared fixtures: repository paths, the default vehicle, and ONE quick regeneration per session.

``quick_reports`` runs ``python -m supercav reproduce --quick`` (all ten notebooks, the notebook
smoke test) once, in a copy of the repository at another path, with its default output folder
(``scratch/quick``); every test that reads a regeneration's outputs shares it.
"""

import os
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
VEHICLE_FILE = ROOT / "data" / "vehicles" / "dzielski_kurdila.toml"
#: What a copy of the repository needs to run the notebooks (notebook 09 reads reports/sweeps).
CLONE_PARTS = ("supercav", "notebooks", "data", "reports/sweeps", "pyproject.toml")


class Capture:
    """Collects log lines (a ``log=`` callable for supercav.runner.reproduce)."""

    def __init__(self):
        self.lines = []

    def __call__(self, line):
        self.lines.append(line)

    @property
    def text(self):
        return "\n".join(self.lines)


def beside(out: Path) -> list[str]:
    """What is in ``out``'s parent, except the run locks ``.NAME.lock`` (kept by design)."""
    return sorted(p.name for p in out.parent.iterdir() if not p.name.endswith(".lock"))


def clone_repository(target: Path) -> Path:
    """A copy of the parts of this checkout the notebooks need, at ``target``."""
    for part in CLONE_PARTS:
        if (ROOT / part).is_dir():
            shutil.copytree(ROOT / part, target / part,
                            ignore=shutil.ignore_patterns("__pycache__", ".ipynb_checkpoints"))
        else:
            target.mkdir(parents=True, exist_ok=True)
            shutil.copy2(ROOT / part, target / part)
    return target


def pytest_collection_modifyitems(items):
    """The tests that read the session's quick regeneration run on one xdist worker, so that it
    runs once (``--dist loadgroup`` in pyproject.toml's addopts)."""
    for item in items:
        if {"quick_clone", "quick_reports"} & set(getattr(item, "fixturenames", ())):
            item.add_marker(pytest.mark.xdist_group("quick_regeneration"))


@pytest.fixture(scope="session")
def root():
    return ROOT


@pytest.fixture(scope="session")
def vehicle():
    from supercav.vehicle.params import load_vehicle
    return load_vehicle(VEHICLE_FILE)


@pytest.fixture(scope="session")
def quick_clone(tmp_path_factory):
    """(clone, completed process) of ``reproduce --quick`` run inside a copy of the repository."""
    clone = clone_repository(tmp_path_factory.mktemp("clone") / "supercav-ilc")
    env = {k: v for k, v in os.environ.items() if k not in ("PYTHONPATH", "SUPERCAV_ROOT")}
    result = subprocess.run([sys.executable, "-m", "supercav", "reproduce", "--quick"], cwd=clone,
                            env=env, capture_output=True, text=True, timeout=900)
    assert result.returncode == 0, result.stdout[-2000:] + result.stderr[-4000:]
    return clone, result


@pytest.fixture(scope="session")
def quick_reports(quick_clone):
    """The output folder of the session's quick regeneration (``<clone>/scratch/quick``)."""
    return quick_clone[0] / "scratch" / "quick"


# Hypothesis: the same examples on every run (CI is deterministic), no example database.
try:
    from hypothesis import settings

    settings.register_profile("deterministic", derandomize=True, database=None, deadline=None)
    settings.load_profile("deterministic")
except ImportError:  # pragma: no cover - hypothesis is in the requirements
    pass


@pytest.fixture
def deterministic_style():
    """The figures' deterministic style for one test (tests/test_figures.py, test_figure_content.py), figures closed after."""
    import matplotlib
    import matplotlib.pyplot as plt

    from supercav.report.figures import apply_deterministic_style

    with matplotlib.rc_context():
        apply_deterministic_style()
        yield
    plt.close("all")
