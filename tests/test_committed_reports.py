"""The committed ``reports/`` must match what the committed code and data produce.

Re-runs the Case 1 configuration (default scenario, both variants, every Q_d scale) and the
model tables, and compares them with the committed CSVs, so that a commit that changes
``supercav/`` or ``data/`` without regenerating ``reports/`` fails CI.

Tolerance: relative 1e-8 on error norms (the same arithmetic re-run on another machine or
BLAS can differ in the last bits; genuine changes are many orders larger).
"""

import hashlib
import re

import numpy as np
import pandas as pd
import pytest

from supercav.studies.experiments import adaptive_from_scenario
from supercav.ilc.poilc import ClassicalPOILC
from supercav.ilc.trials import run_trials
from supercav.vehicle.model import poles_zeros_table
from supercav.vehicle.params import load_scenario, load_vehicle
from supercav.vehicle.scenario import build_vehicle_ilc

from conftest import ROOT

REPORTS = ROOT / "reports"
SCENARIO = ROOT / "data" / "scenarios" / "default.toml"
RTOL = 1e-8


@pytest.fixture(scope="module")
def committed_case1():
    path = REPORTS / "tables" / "case1_error_norms.csv"
    assert path.is_file(), "reports/ has not been regenerated and committed (case1_error_norms.csv missing)"
    return pd.read_csv(path)


@pytest.mark.parametrize("variant", ["paper", "consistent"])
def test_case1_error_norms_match_committed(committed_case1, variant):
    scenario = load_scenario(SCENARIO)
    vehicle = load_vehicle(scenario.vehicle_path(ROOT))
    with np.load(REPORTS / "data" / f"case1_{variant}.npz") as z:
        n_trials = int(z["n_trials"])
    setup = build_vehicle_ilc(vehicle, variant, scenario)
    ilc = dict(scenario.ilc)
    sub = committed_case1[committed_case1.variant == variant]
    classical = run_trials(ClassicalPOILC(w=ilc["w"]), setup.problem, n_trials).error_norms
    ref = sub[sub.method == "classical POILC"].error_norm.to_numpy()
    np.testing.assert_allclose(classical, ref, rtol=RTOL, err_msg="classical POILC: reports/ is stale")
    for c in sorted(set(ilc["qd_scales"]) | {1.0}):
        got = run_trials(adaptive_from_scenario(setup, ilc, qd_scale=c), setup.problem, n_trials).error_norms
        ref = sub[(sub.method == "adaptive POILC") & np.isclose(sub.qd_scale, c)].error_norm.to_numpy()
        np.testing.assert_allclose(got, ref, rtol=RTOL, err_msg=f"adaptive POILC x{c}: reports/ is stale")


def test_w_sensitivity_matches_committed():
    """reports/tables/w_sensitivity.csv (notebook 04, issue 30): its shape, and its rows at the default w and
    at w / 100 re-run from the committed code (trials to 1e-3 exactly, final ratios to 1e-6: 8 digits)."""
    from supercav.studies import penalty
    from test_reproduction import _check_w_sensitivity

    path = REPORTS / "tables" / "w_sensitivity.csv"
    assert path.is_file(), "reports/ has not been regenerated and committed (w_sensitivity.csv missing)"
    table = pd.read_csv(path)
    _check_w_sensitivity(table, 200)
    scenario = load_scenario(SCENARIO)
    vehicle = load_vehicle(scenario.vehicle_path(ROOT))
    setups = {v: build_vehicle_ilc(vehicle, v, scenario) for v in ("paper", "consistent")}
    ilc = dict(scenario.ilc)
    fresh = penalty.w_sensitivity(setups, ilc, 200, w_values=[ilc["w"] / 100, ilc["w"]])
    for _, row in fresh.iterrows():
        at = table[(table.variant == row.variant) & (table.method == row.method)
                   & np.isclose(table.w, row.w, rtol=1e-7, atol=0.0)]
        assert len(at) == 1, f"w = {row.w:g} ({row.variant}, {row.method}) is not a row of the committed table"
        committed = at.iloc[0]
        assert (np.isnan(row["trials_to_1e-3"]) and np.isnan(committed["trials_to_1e-3"])) or (
            row["trials_to_1e-3"] == committed["trials_to_1e-3"]), (row.variant, row.method, row.w)
        np.testing.assert_allclose(row.final_ratio, committed.final_ratio, rtol=1e-6)


def test_model_tables_match_committed():
    committed = pd.read_csv(REPORTS / "tables" / "model_poles_zeros.csv")
    vehicle = load_vehicle(ROOT / "data" / "vehicles" / "dzielski_kurdila.toml")
    fresh = poles_zeros_table(vehicle, dt=float(committed["dt_s"].iloc[0]))
    for col in ("variant", "channel", "nonminimum_phase", "discrete_nonminimum_phase"):
        assert list(fresh[col]) == list(committed[col]), col
    for col in ("zeros", "poles"):
        for a, b in zip(fresh[col], committed[col]):
            fa = [complex(x.replace("j", "j")) for x in str(a).split()]
            fb = [complex(x) for x in str(b).split()]
            np.testing.assert_allclose(fa, fb, rtol=1e-5)


def test_parameter_file_hashes_recorded_in_summary():
    """reports/README.md records the SHA-256 of every parameter file the notebooks read."""
    from supercav.runner.summary import NOTEBOOK_INPUT_FOLDERS

    summary = (REPORTS / "README.md").read_text(encoding="utf-8")
    assert (ROOT / "data/vehicles/dzielski_kurdila.toml").is_file()
    for path in sorted(p for folder in NOTEBOOK_INPUT_FOLDERS for p in (ROOT / folder).rglob("*.toml")):
        digest = hashlib.sha256(path.read_bytes()).hexdigest()
        rel = path.relative_to(ROOT).as_posix()
        assert re.search(re.escape(digest), summary), f"{rel} changed since reports/ was regenerated"


def test_committed_markdown_tables_render():
    """Every Markdown table under reports/ has as many cells per row as its header.

    (Fails on reports written before the table writer escaped every cell and header: rows
    C8, C9, C9b and C10 of the claims table and the header of gi_p0_effect.md.)
    """
    from markdown_check import markdown_table_problems

    problems = markdown_table_problems(REPORTS)
    assert not problems, "Markdown tables that do not render:\n" + "\n".join(problems)
