"""Shared fixtures: repository paths and the default vehicle."""

from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
VEHICLE_FILE = ROOT / "data" / "vehicles" / "dzielski_kurdila.toml"


class Capture:
    """Collects log lines (a ``log=`` callable for supercav.runner.reproduce)."""

    def __init__(self):
        self.lines = []

    def __call__(self, line):
        self.lines.append(line)

    @property
    def text(self):
        return "\n".join(self.lines)


@pytest.fixture(scope="session")
def root():
    return ROOT


@pytest.fixture(scope="session")
def vehicle():
    from supercav.vehicle.params import load_vehicle
    return load_vehicle(VEHICLE_FILE)


# Hypothesis: the same examples on every run (CI is deterministic), no example database.
try:
    from hypothesis import settings

    settings.register_profile("deterministic", derandomize=True, database=None, deadline=None)
    settings.load_profile("deterministic")
except ImportError:  # pragma: no cover - hypothesis is in the requirements
    pass
