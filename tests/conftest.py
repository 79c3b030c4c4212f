"""Shared fixtures: repository paths and the default vehicle."""

from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
VEHICLE_FILE = ROOT / "data" / "vehicles" / "dzielski_kurdila.toml"


@pytest.fixture(scope="session")
def root():
    return ROOT


@pytest.fixture(scope="session")
def vehicle():
    from supercav.params import load_vehicle
    return load_vehicle(VEHICLE_FILE)
