"""The numbers the README's findings quote are the committed results (issue 30: the findings follow the verdicts).

Each check reads the committed table or sweep a number comes from, formats it as the README does, and
asserts that the README says it: changing a result without changing the text fails here.
"""

from pathlib import Path

import pandas as pd
import pytest

ROOT = Path(__file__).resolve().parents[1]
README = (ROOT / "README.md").read_text(encoding="utf-8")
FINDINGS = README.split("## What we found")[1].split("\n## ")[0].replace("\n  ", " ")
TABLES = ROOT / "reports" / "tables"
SWEEPS = ROOT / "reports" / "sweeps"


def _csv(name):
    return pd.read_csv(TABLES / f"{name}.csv")


def _claims():
    return _csv("claims").set_index("claim_id")


def _w(variant, method, w):
    t = _csv("w_sensitivity")
    return t[(t.variant == variant) & (t.method == method) & (t.w.sub(w).abs() < 1e-3 * w)].iloc[0]


def test_the_gain_penalty_numbers():
    a = "adaptive POILC (P0 = 0)"
    default, small = _w("paper", a, 2.5e-7), _w("paper", a, 2.5e-9)
    cons, cons_small = _w("consistent", a, 2.5e-7), _w("consistent", a, 2.5e-9)
    assert (f"at trial {int(default['trials_to_1e-3'])} (printed) and {int(cons['trials_to_1e-3'])} (consistent) "
            f"with the scenario's w = 2.5 × 10⁻⁷, at {int(small['trials_to_1e-3'])} and "
            f"{int(cons_small['trials_to_1e-3'])} with w/100") in FINDINGS
    big = _csv("w_sensitivity")
    big = big[(big.method == a) & (big.w >= 2.4e-6)]
    assert big["trials_to_1e-3"].isna().all() and "not within 200 trials from w = 2.5 × 10⁻⁶" in FINDINGS
    assert f"0.0067 printed, {cons['final_rho']:.2g} consistent" in FINDINGS and f"{default['final_rho']:.2g}" == "0.0067"
    es = _csv("penalty_error_scaled")
    es = es[(es.method == a) & (es.penalty == "error_scaled")]
    assert set(es[es.variant == "paper"]["trials_to_1e-3"]) == {int(small["trials_to_1e-3"])}
    assert set(es[es.variant == "consistent"]["trials_to_1e-3"]) == {int(cons_small["trials_to_1e-3"])}


def test_the_grid_numbers():
    grid = pd.read_csv(SWEEPS / "verdict_grid" / "results.csv")
    shift = pd.read_csv(SWEEPS / "verdict_grid_shift" / "results.csv")
    points = shift[(shift.variant == "paper") & (shift.level < 1)].groupby(["w", "horizon"])
    assert len(points) == 45 and points["rises"].sum().gt(0).all() and points["p1c_rises"].sum().eq(0).all()
    assert points.size().iloc[0] == 32 and "(45, with 32 causal shifts each)" in FINDINGS
    adaptive = grid[(grid.variant == "paper") & (grid.method == "adaptive POILC (P0 = 0)")]
    assert len(adaptive) == 180 and "at all 180 (w, μ, horizon) points of the grid" in FINDINGS
    assert "all 180" in _claims().loc["C11", "where_paper"] or "fails on the whole grid (M = 180" in \
        _claims().loc["C11", "where_paper"]
    cls = grid[(grid.variant == "paper") & (grid.method == "classical POILC")]
    stalled = cls.groupby("horizon")["stalls"].all()
    assert stalled.loc[2.5] and stalled.loc[3.0] and not cls[cls.horizon == 4.0]["stalls"].any()
    assert "it stalls at every w at 2.5 and 3 s, but not within 200 trials at 4 s" in FINDINGS
    ident = grid[grid.method == "adaptive POILC (P0 = I)"]
    assert pd.to_numeric(ident["final_ratio"], errors="coerce").min() > 1e-2
    assert "above 10⁻² of it at every w, μ and horizon of the grid" in FINDINGS


def test_the_strict_decrease_and_stall_numbers():
    sd = _csv("case1_strict_decrease").set_index("variant").loc["paper"]
    assert sd["n_x_zero"] == 0 and sd["n_trials"] == 200
    assert (f"a fixed point from trial {int(sd['stall_trial'])}" in FINDINGS
            and f"12 digits from trial {int(sd['below_table_digits_from'])}" in FINDINGS
            and f"double precision from trial {int(sd['below_eps_from'])}" in FINDINGS)
    stalls = _csv("other_plants_stalls")
    ind = stalls[stalls["H+H^T"] == "indefinite"]
    assert len(ind) == 20 and ind["stalls"].all() and not stalls[stalls["H+H^T"] == "definite"]["stalls"].any()
    assert "in all 20 indefinite (plant, horizon) cases" in FINDINGS and "none of the 4 definite ones" in FINDINGS
    lowest = float(ind["classical_final_ratio"].min())
    assert 8.5e-4 < lowest < 9.5e-4 and "down to 9 × 10⁻⁴ of ‖e₀‖" in FINDINGS


def test_the_fair_comparison_numbers():
    summary = _csv("nmp_family_summary").set_index("statement")
    row = summary.loc[[s for s in summary.index if s.startswith("adaptive POILC (P0 = 0)") and "(family)" in s][0]]
    assert f"{int(row['holds_in'])} of {int(row['cases'])} members" in FINDINGS
    ident = summary.loc[[s for s in summary.index if s.startswith("adaptive POILC (P0 = I)") and "(family)" in s][0]]
    assert f"from P₀ = I in {int(ident['holds_in'])} of {int(ident['cases'])}" in FINDINGS
    plants = summary.loc[[s for s in summary.index if s.startswith("adaptive POILC (P0 = 0)") and "plants" in s][0]]
    assert f"{int(plants['holds_in'])} of {int(plants['cases'])} plants" in FINDINGS
    learn = _csv("learnable_part")
    star = learn[(learn.plant == "owens_chu2010_discrete_nmp") & (learn.reference == "own")]["unlearnable_norm"].iloc[0]
    assert f"‖e*‖ = {star:.3g}" in FINDINGS


@pytest.mark.parametrize("claim, text", [("C9", "97 of 3190"), ("C9", "0.879"), ("C9", "0.0135"), ("C9", "0.242"),
                                         ("P1c", "0.0354"), ("C11", "trial 94"), ("C3c", "6 of 17")])
def test_numbers_from_the_claims_evidence(claim, text):
    assert text in _claims().loc[claim, "evidence_paper"]
    shown = {"0.242": "0.24", "0.0354": "0.035", "trial 94": "needs 94", "6 of 17": "6 of the 17"}.get(text, text)
    assert shown in FINDINGS


NUMBER_WORDS = {2: "two", 3: "three", 4: "four", 5: "five"}


def test_notebook_10_prose_on_p0_matches_its_table():
    """Notebook 10's sentence on P_0 = I against P_0 = 0 is the committed table's count and difference."""
    t = _csv("other_plants_methods")
    final = t[t.method.str.startswith("adaptive POILC")].pivot_table(index="plant", columns="method",
                                                                      values="final_ratio", aggfunc="first")
    zero, ident = final["adaptive POILC (P0 = 0)"], final["adaptive POILC (P0 = I)"]
    higher = int((ident > zero).sum())
    lower = final.index[ident < zero]
    assert list(lower) == ["freeman2005_nmp_facility", "freeman2005_nmp_facility_s1"]  # both readings of its zero
    pct = 100 * (zero - ident).loc[lower] / zero.loc[lower]
    prose = (ROOT / "notebooks" / "10_other_plants.py").read_text(encoding="utf-8").replace("\n#   ", " ")
    assert (f"P_0 = I ends higher than P_0 = 0 on {NUMBER_WORDS[higher]} plants and lower on both readings of the "
            f"Freeman facility ({pct.iloc[0]:.2f} % at s = 4, {pct.iloc[1]:.2f} % at s = 1)") in prose
