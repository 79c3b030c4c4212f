"""The Case 1 and Section 3 rows (C2-C7, C11): the evidence each verdict rests on (C9, C10, P1c:
tests/test_claims_prop1.py).

First asked for in issue 25; each test failed on the base commit 5eda634: C7 judged on each variant's own H, C3b under the strict eq. (46), C4 / C4b split by P_0, C2 / C3
naming the design choice, C3c under both readings, C11 resting on the methods that reach 1e-3 first,
and the README's findings against the tables.
"""

import re

import numpy as np
import pandas as pd
import pytest

from supercav.studies import section3 as s3
from supercav.studies.claims import CLAIMS, NOT_EVALUATED, NOT_TESTABLE, evaluate_claim_rows, evaluate_claims, headline, \
    load_tables, TABLES_USED
from supercav.vehicle.params import load_scenario
from supercav.vehicle.scenario import build_vehicle_ilc

from conftest import ROOT

TABLES = ROOT / "reports" / "tables"  # the committed tables (of the base commit until the lead regenerates)
SWEEPS = ROOT / "reports" / "sweeps"


@pytest.fixture(scope="module")
def committed():
    return evaluate_claims(TABLES, sweeps_dir=SWEEPS, root=ROOT).set_index("claim_id")


@pytest.fixture(scope="module")
def tables():
    return load_tables(TABLES, TABLES_USED)


@pytest.fixture(scope="module")
def scenario():
    return load_scenario(ROOT / "data/scenarios/default.toml")


def _claim(claim_id, tables, variants=("paper", "consistent")):
    return evaluate_claim_rows([c for c in CLAIMS if c.claim_id == claim_id], tables, variants).iloc[0]


def _what_we_found() -> str:
    text = (ROOT / "README.md").read_text(encoding="utf-8")
    return text[text.index("## What we found"):text.index("\n## ", text.index("## What we found") + 3)]


# --------------------------------------------------------------------------------------
# C7: each variant on its own H, no fallback
# --------------------------------------------------------------------------------------
def test_c7_judges_each_variant_on_its_own_h(tables, vehicle, scenario):
    only_paper = dict(tables, gi_mu_sweep=tables["gi_mu_sweep"].query("variant == 'paper'"))
    row = _claim("C7", only_paper)
    assert row["verdict_consistent"] == NOT_TESTABLE and "on the consistent H" in row["evidence_consistent"]
    assert row["verdict_paper"] == "holds" and row["evidence_paper"].startswith("on the paper H (N = 100)")
    # the consistent H's own sweep (a short trial: N = 30)
    H = build_vehicle_ilc(vehicle, "consistent", scenario, horizon=0.3).H.dense()
    sweep, _ = s3.mu_sweep(H, -np.eye(len(H)), [0.5, 0.99, 1.05], 3000)
    own = sweep.assign(variant="consistent", N=len(H))
    assert own.converged.tolist() == [True, True, False] and bool(own.diverged.iloc[2])
    row = _claim("C7", dict(tables, gi_mu_sweep=pd.concat([only_paper["gi_mu_sweep"], own], ignore_index=True)))
    assert row["verdict_consistent"] == "holds"
    assert row["evidence_consistent"] == "on the consistent H (N = 30): converged for mu/bound in [0.5, 0.99]; diverged for [1.05]"
    broken = own.assign(converged=[False, True, False])  # a step below the bound that does not converge
    row = _claim("C7", dict(tables, gi_mu_sweep=broken), ("consistent",))
    assert row["verdict_consistent"] == "fails" and "; not converged for [0.5]" in row["evidence_consistent"]


def test_notebook_03_sweeps_every_variants_h(quick_reports):
    sweep = pd.read_csv(quick_reports / "tables/gi_mu_sweep.csv")
    assert sorted(sweep.variant.unique()) == ["consistent", "paper"]
    bounds = sweep.groupby("variant").mu_bound.unique()
    assert bounds["paper"] != pytest.approx(bounds["consistent"])  # each its own H, its own bound (56)
    cons = sweep[sweep.variant == "consistent"].set_index("mu_fraction")
    assert cons.loc[cons.index < 1, "converged"].all() and cons.loc[1.05, "diverged"]
    claims = pd.read_csv(quick_reports / "tables/claims.csv").set_index("claim_id")
    assert claims.loc["C7", "evidence_consistent"].startswith("on the consistent H")  # then why it cannot fail


# --------------------------------------------------------------------------------------
# C3b: eq. (46) is strict
# --------------------------------------------------------------------------------------
def test_c3b_is_judged_from_the_closed_form_not_from_rounded_norms(committed, tables):
    ev = committed.loc["C3b", "evidence_paper"]
    assert committed.loc["C3b", "verdict_paper"] == "holds"
    assert ev.startswith("strict reading (eq. (46), ||e_(j+1)|| < ||e_j||): holds: X_j = <e_j, H e_j> != 0 on 200 of "
                         "200 trials")
    assert "no longer shows in the tables' 12 digits from trial 46" in ev and "C3's fixed point" in ev
    assert "non-strict reading (<=): holds" in ev
    assert committed.loc["C3b", "verdict_consistent"] == "holds"
    # a rise beyond rounding fails both readings of C3b and C4, even where the rounded worst ratio is 1
    conv = tables["case1_convergence"].copy()
    conv.loc[conv.variant == "paper", "rises_beyond_rounding"] = 1
    row = _claim("C3b", dict(tables, case1_convergence=conv), ("paper",))
    assert row["verdict_paper"] == "fails" and "non-strict reading (<=): fails: 1 trial raise" in row["evidence_paper"]
    assert _claim("C4", dict(tables, case1_convergence=conv), ("paper",))["verdict_paper"] == "fails"
    # a trial with X_j = 0 exactly (no decrease by eq. (47)) fails the strict reading, whatever the norms say
    sd = tables["case1_strict_decrease"].copy()
    sd.loc[sd.variant == "consistent", "n_x_zero"] = 3
    row = _claim("C3b", dict(tables, case1_strict_decrease=sd), ("consistent",))
    assert row["verdict_consistent"] == "fails" and "on 197 of 200 trials" in row["evidence_consistent"]


# --------------------------------------------------------------------------------------
# C4 from P_0 = 0, C4b from P_0 = I
# --------------------------------------------------------------------------------------
def test_c4_is_split_by_p0_and_names_the_papers_choice(committed, tables, quick_reports):
    assert committed.loc["C4", "claim"].endswith("from P_0 = 0")
    assert "the paper gives no P_0" in committed.loc["C4", "evidence_paper"]
    assert "the verdict rests on P_0 = 0 (P_0 = I, row C4b: ||e_n||/||e_0|| = 0.705)" in committed.loc["C4", "evidence_paper"]
    assert "P7" in committed.loc["C4b", "criterion"] and "neither row is the paper's choice" in committed.loc["C4b", "criterion"]
    # C4b's verdict from P_0 = I: monotone is "no rise beyond rounding", counted at full precision by
    # notebook 04 (rises_beyond_rounding), never read off the rounded worst ratio
    ps = tables["case1_p_structure"]
    for rises, worst, final, verdict in ((0, None, None, "partly"), (0, None, 1e-3, "holds"), (1, 1.02, None, "fails"),
                                         (1, 1.0, None, "fails"), (0, 1.0, None, "partly")):
        t = ps.copy()
        ident = t.p0 == "identity"
        t.loc[ident, "rises_beyond_rounding"] = rises
        if worst is not None:  # a rise of 1e-13 shows as 1.0 in the table's 12 digits: the count decides
            t.loc[ident, "worst_ratio"] = worst
        if final is not None:
            t.loc[ident, "final_ratio"] = final
        row = _claim("C4b", dict(tables, case1_p_structure=t), ("paper",))
        assert row["verdict_paper"] == verdict, (rises, worst, final, row["evidence_paper"])
    row = _claim("C4b", dict(tables, case1_p_structure=ps.drop(columns="rises_beyond_rounding")), ("paper",))
    assert row["verdict_paper"] == NOT_EVALUATED and "rises_beyond_rounding" in row["evidence_paper"]
    assert "||e_200||/||e_0|| = 0.705 from P_0 = I" in _claim("C4b", dict(tables, case1_p_structure=ps))["evidence_paper"]
    # notebook 04 writes the worst ratio and the rises, and notebook 07 evaluates C4b from them
    quick = pd.read_csv(quick_reports / "tables/case1_p_structure.csv")
    assert (quick.worst_ratio <= 1).all() and quick.worst_ratio.notna().all()
    assert (quick.rises_beyond_rounding == 0).all() and quick.rises_beyond_rounding.dtype.kind == "i"
    claims = pd.read_csv(quick_reports / "tables/claims.csv").set_index("claim_id")
    assert claims.loc["C4b", "verdict_paper"] not in (NOT_EVALUATED, NOT_TESTABLE)
    assert "from P_0 = I" in claims.loc["C4b", "evidence_paper"]


# --------------------------------------------------------------------------------------
# C2 / C3: the default design was chosen to make H + H^T indefinite
# --------------------------------------------------------------------------------------
def test_c2_c3_say_the_design_was_chosen_and_how_often_it_is_indefinite(committed, tables):
    d = tables["design_sensitivity"].query("variant == 'paper'")
    count = f"as it is at {int((d.n_positive > 0).sum())} of the {len(d)} designs of notebook 02's map"
    assert count == "as it is at 17 of the 27 designs of notebook 02's map"
    for claim_id in ("C2", "C3"):
        ev = committed.loc[claim_id, "evidence_paper"]
        assert committed.loc[claim_id, "verdict_paper"] == "holds"
        assert "q_pitch_rate = 0.01 s^2/rad^2 was chosen to make the printed model's H + H^T indefinite" in ev
        assert count in ev and "the verdict rests on that choice" in ev
        assert "chosen" not in committed.loc[claim_id, "evidence_consistent"]  # not the consistent model's verdict


# --------------------------------------------------------------------------------------
# C3c: both readings
# --------------------------------------------------------------------------------------
def test_c3c_gives_the_verdict_of_both_readings(committed, vehicle, scenario):
    ev = committed.loc["C3c", "evidence_paper"]
    assert committed.loc["C3c", "verdict_paper"] == "fails"
    assert "'possible only if' (the paper's words): fails: 6 of 17" in ev
    assert "'guaranteed only if' (for every e_0): holds, trivially" in ev
    # why 'guaranteed only if' is trivial: an e_0 with e_0^T (H + H^T) e_0 = 0 is a fixed point of eq. (45)
    s = build_vehicle_ilc(vehicle, "paper", scenario)
    H = s.H.dense()
    lam, V = np.linalg.eigh(H + H.T)
    e0 = np.sqrt(lam[-1]) * V[:, 0] + np.sqrt(-lam[0]) * V[:, -1]  # lam[0] < 0 < lam[-1]
    assert lam[0] < 0 < lam[-1] and abs(e0 @ (H + H.T) @ e0) <= 1e-12 * (e0 @ e0) * np.abs(lam).max()
    alpha = (e0 @ H @ e0) / (dict(scenario.ilc)["w"] + np.sum((H @ e0) ** 2))  # eq. (44)
    assert np.linalg.norm(e0 - alpha * H @ e0) == pytest.approx(np.linalg.norm(e0), rel=1e-12)


# --------------------------------------------------------------------------------------
# C11 and the README
# --------------------------------------------------------------------------------------
def test_c11_rests_on_the_methods_that_reach_1e3_first(committed):
    head = headline(committed.loc["C11", "evidence_paper"])
    assert head == ("3 of 6 conventional methods reach 1e-3 ||e_0|| before the proposed method (trial 94): model "
                    "inverse: trial 1, norm-optimal (r=1): trial 14, Arimoto P-type (0.5/h_l): trial 19")
    ev = committed.loc["C11", "evidence_paper"]
    assert "gradient (1.9/||H||^2): not within 200 trials (final ratio 0.152)" in ev
    assert "gradient ILC is slow" not in head


def _power_of_ten(x: float) -> str:
    mantissa, exponent = f"{x:.1e}".split("e")
    sup = str.maketrans("-0123456789", "⁻⁰¹²³⁴⁵⁶⁷⁸⁹")
    return f"{mantissa} × 10{str(int(exponent)).translate(sup)}"


def test_readme_findings_match_the_tables(tables):
    found = re.sub(r"\s+", " ", _what_we_found())
    assert "never close to solved" not in found
    ps = tables["case1_p_structure"].query("p0 == 'zero'")
    last = ps[ps.trial == ps.trial.max()].set_index("variant")
    rel = last.lyapunov_residual / last.qd_norm
    assert f"{100 * rel['paper']:.1f} %" == "3.7 %" and _power_of_ten(rel["consistent"]) == "4.9 × 10⁻⁵"
    assert f"3.7 % and 4.9 × 10⁻⁵ at trial 200" in found
    ident = tables["case1_p_structure"].query("p0 == 'identity'").groupby("variant").final_ratio.first()
    assert f"still {ident['paper']:.2f} (printed) and {ident['consistent']:.2f} (consistent)" in found
    comp = tables["ilc_method_comparison"].query("variant == 'paper'").set_index("method")["trials_to_0.001"]
    assert (f"The model inverse reaches 10⁻³ of the initial error in {int(comp['model inverse'])} trial, norm-optimal "
            f"ILC in {int(comp['norm-optimal (r=1)'])} and Arimoto P-type ILC in {int(comp['Arimoto P-type (0.5/h_l)'])}, "
            f"where the adaptive method needs {int(comp['adaptive POILC'])}") in found
    assert comp[comp.index.str.startswith("gradient")].isna().all() and "Gradient ILC never gets there in 200 trials" in found
    sd = tables["case1_strict_decrease"].set_index("variant").loc["paper"]  # eq. (46) from the closed form
    assert f"12 digits from trial {int(sd['below_table_digits_from'])}" in found and "17 of the 27 designs of the map" in found
