"""The committed sweep results (reports/sweeps/) and their summaries (supercav.studies.sweep_report).

These read the committed tables only (no sweep runs): what theory promises must hold in them
(a classical stall needs an indefinite H + H^T; a shift Delta = c S^k has ||Delta|| = |c|;
a perturbed loop is a causal plant), and the status says when inputs changed.
"""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from supercav.studies import sweep_report as sr

ROOT = Path(__file__).resolve().parents[1]
SWEEPS = ROOT / "reports" / "sweeps"


def _results(name):
    df = sr.read_results(SWEEPS, name)
    if df is None:
        pytest.fail(f"reports/sweeps/{name}: no committed results")
    return df


def test_every_committed_sweep_has_a_manifest_and_a_table():
    status = sr.sweep_status(SWEEPS, ROOT)
    assert list(status["sweep"]) == list(sr.SWEEPS)
    assert (status["done"] > 0).all()
    for name in sr.SWEEPS:
        m = sr.read_manifest(SWEEPS, name)
        table = SWEEPS / name / ("results.csv" if m["complete"] else "results_partial.csv")
        assert len(pd.read_csv(table)["key"].unique()) == m["n_done"]
        assert not Path(m["sweep_file"]).is_absolute() and "/work/" not in json.dumps(m)


def test_design_map_stalls_only_where_h_plus_ht_is_indefinite():
    df = _results("design_map")
    assert len(df) == 660 and df["key"].is_unique
    assert df["q_pitch_rate"].nunique() == 11 and df["r_fin"].nunique() == 10 and df["dt"].nunique() == 3
    assert (df["indefinite"] == (df["eig_max"] > 0)).all()  # H + H^T always has negative eigenvalues
    assert not (df["classical_stalls"] & ~df["indefinite"]).any()  # Section 3: stall needs indefinite
    assert not df[df.variant == "consistent"]["indefinite"].any()
    assert df["adaptive_monotone"].all()  # perfect model: adaptive POILC decreases (eq. (51))
    s = sr.design_map_summary(df)
    assert (s["stalls_if_definite"] == 0).all() and s["points"].sum() == 660


def test_case2_draws_are_causal_and_complete():
    for name, n, draws in (("case2_n300", 300, 2000), ("case2_n2000", 2000, 200)):
        df = _results(name)
        assert (df["N"] == n).all() and df["causal"].all() and df["seed"].is_unique
        per_variant = df.groupby("variant").size()
        assert (per_variant <= draws).all()
        m = sr.read_manifest(SWEEPS, name)
        if m["complete"]:
            assert (per_variant == draws).all()
        assert (df["monotone"] == (df["n_rises"] == 0)).all()
    s = sr.case2_summary(pd.concat([_results("case2_n300"), _results("case2_n2000")]))
    assert set(s["N"]) == {300, 2000}


def test_prop1_shift_levels_are_exact_norms_and_counterexamples_are_admissible_rises():
    df = _results("prop1_shift")
    assert (df["condition"] == "shift").all() and df["causal"].all()
    np.testing.assert_array_equal(df["delta_norm"], df["level"])
    expect = df["causal"] & (df["delta_norm"] < 1) & (df["n_rises"] > 0)
    assert (df["counterexample"] == expect).all()
    summary = sr.prop1_summary({n: _results(n) for n in ("prop1_shift", "prop1_random", "prop1_lti", "prop1_worst")})
    assert set(summary["family"]) >= {"shift", "causal_random", "lti_toeplitz", "worst_rank_one"}
    nc = summary[summary["family"].isin(["worst_rank_one", "worst_rank_one_fixed", "dense_gaussian"])]
    assert not nc["causal"].any() and (nc["counterexamples"] == 0).all()  # never admissible


def test_status_flags_changed_inputs(tmp_path):
    root = tmp_path / "repo"
    for rel in ("data/scenarios/default.toml", "data/vehicles/dzielski_kurdila.toml",
                "data/sweeps/design_map.toml"):
        (root / rel).parent.mkdir(parents=True, exist_ok=True)
        shutil.copy(ROOT / rel, root / rel)
    before = sr.sweep_status(SWEEPS, root, names=["design_map"]).iloc[0]
    scen = root / "data/scenarios/default.toml"
    scen.write_text(scen.read_text().replace("n_trials    = 200", "n_trials    = 201"))
    after = sr.sweep_status(SWEEPS, root, names=["design_map"]).iloc[0]
    assert before["current"] and not after["current"]
    assert sr.age_text("2026-01-01T00:00:00Z", now=pd.Timestamp("2026-01-01T06:00:00Z").to_pydatetime()) == "6.0 h ago"
