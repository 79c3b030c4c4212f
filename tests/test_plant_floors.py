"""Issue 31, items 4 and 5: the plants' provenance, claims O5 and O6 per horizon, values below the
double-precision floor written as a bound with their true value (extended precision), unit-neutral
input columns on the plants, the singular-value figure without rounding noise, and the claims rows
F1-F3 from notebook 11's tables."""

from pathlib import Path

import mpmath
import numpy as np
import pandas as pd
import pytest

from supercav.ilc.plants import PROVENANCE_KINDS, PlantError, load_plant
from supercav.report.tables import significant
from supercav.studies import other_plants as op

ROOT = Path(__file__).resolve().parents[1]
PLANTS = ROOT / "data" / "plants"
PLANT_FILES = sorted(PLANTS.glob("*.toml"))
EPS = np.finfo(float).eps


def _spec(name):
    return load_plant(PLANTS / f"{name}.toml")


# --------------------------------------------------------------------------------------
# provenance
# --------------------------------------------------------------------------------------
def test_every_plant_states_its_provenance_and_the_table_shows_it():
    kinds = {}
    for path in PLANT_FILES:
        spec = load_plant(path)
        kind, _, citation = spec.provenance.partition(": ")
        assert kind in PROVENANCE_KINDS and citation.strip(), path
        kinds[spec.name] = kind
    assert kinds == {"freeman2005_nmp_facility": "unverified", "freeman2005_nmp_facility_s1": "unverified",
                     "longman2000_robot_joint": "unverified", "moore2006_tutorial": "secondary",
                     "owens_chu2010_discrete_nmp": "constructed"}
    moore = _spec("moore2006_tutorial")
    assert "Moore, Chen & Ahn" in moore.provenance and "45th IEEE CDC (2006)" in moore.provenance
    assert "big picture view" in moore.source and "not read" in moore.provenance
    assert "our constructed example" in _spec("owens_chu2010_discrete_nmp").provenance
    # the Freeman facility in both readings: the continuous zero at s = 4 (as recalled) and s = 1 (public copy)
    for name, zero in (("freeman2005_nmp_facility", 4.0), ("freeman2005_nmp_facility_s1", 1.0)):
        spec = _spec(name)
        assert np.allclose(np.roots(spec.numerator), [zero]) and f"s = {zero:g}" in spec.provenance
    s4, s1 = _spec("freeman2005_nmp_facility"), _spec("freeman2005_nmp_facility_s1")
    assert s4.denominator == s1.denominator and s4.numerator[0] == s1.numerator[0]  # gain and poles the same
    specs = [load_plant(p) for p in PLANT_FILES]
    setups = [op.reference_setup(op.REFERENCE_HORIZON / 4)] + [op.plant_setup(s, 0.25 * s.horizon) for s in specs]
    rows = op.plant_rows(setups)
    assert rows["provenance"].str.match(rf"^({'|'.join(PROVENANCE_KINDS)}): \S").all()
    assert len(rows) == len(PLANT_FILES) + 1


def test_notebook_10_runs_both_freeman_readings():
    from supercav.studies.notebook_params import notebook

    nb = notebook("10_other_plants")
    files = nb.params.model_fields["plant_files"].default
    assert {"data/plants/freeman2005_nmp_facility.toml", "data/plants/freeman2005_nmp_facility_s1.toml"} <= set(files)
    assert "figures/10_methods_freeman2005_nmp_facility_s1.png" in nb.outputs
    assert "tables/other_plants_horizons.csv" in nb.outputs


def test_a_bad_provenance_names_the_key(tmp_path):
    good = (PLANTS / "moore2006_tutorial.toml").read_text()
    for bad_value in ("maybe: from somewhere", "secondary", ""):
        bad = tmp_path / "bad.toml"
        bad.write_text(good.replace('provenance = "secondary: ', f'provenance = "{bad_value}" #'))
        with pytest.raises(PlantError, match=r"\[meta\]\.provenance"):
            load_plant(bad)
    bad.write_text("\n".join(line for line in good.splitlines() if not line.startswith("provenance")))
    with pytest.raises(PlantError, match=r"\[meta\]\.provenance: missing key"):
        load_plant(bad)


# --------------------------------------------------------------------------------------
# values below the double-precision floor: the bound and the true value
# --------------------------------------------------------------------------------------
def _sigma_min_by_inverse(H) -> float:
    """sigma_min / sigma_max = 1 / (sigma_max ||H^-1||_2), independently of the module: the first column of
    the lower-triangular Toeplitz H^-1 by forward substitution in mpmath (plain sums, 60 digits), H^-1
    rounded to double (its 2-norm is well conditioned there), the norms in double."""
    H = np.asarray(H)
    h = [mpmath.mpf(float(x)) for x in H[:, 0]]
    N = len(h)
    with mpmath.workdps(60):
        c = [1 / h[0]]
        for n in range(1, N):
            c.append(-sum(h[i] * c[n - i] for i in range(1, n + 1)) / h[0])
        scale = max(abs(x) for x in c)
        col = np.array([float(x / scale) for x in c])
    Hinv_scaled = np.zeros((N, N))
    for k in range(N):
        Hinv_scaled[k:, k] = col[:N - k]
    return float(1.0 / (np.linalg.norm(H, 2) * np.linalg.norm(Hinv_scaled, 2) * float(scale)))


@pytest.fixture(scope="module")
def horizon_table():
    """The discrete plant at 0.25, 0.5 and 2 s and the Freeman facility at 0.5 s (N = 24, 49, 199, 50)."""
    oc, fr = _spec("owens_chu2010_discrete_nmp"), _spec("freeman2005_nmp_facility")
    cases = [(T, op.plant_setup(oc, T)) for T in (0.25, 0.5, 2.0)] + [(0.5, op.plant_setup(fr, 0.5)),
                                                                     (50.0, op.plant_setup(_spec("moore2006_tutorial"),
                                                                                           50.0))]
    return op.horizon_rows(cases), dict(((s.name, T), s) for T, s in cases)


def test_per_horizon_certificate_and_inverse_against_a_direct_computation(horizon_table):
    t, setups = horizon_table
    t = t.set_index(["plant", "horizon_s"])
    oc = "owens_chu2010_discrete_nmp"
    for T in (0.25, 0.5):  # resolved in double: the table's value is the SVD's
        H = setups[(oc, T)].H.dense()
        sv = np.linalg.svd(H, compute_uv=False)
        r = t.loc[(oc, T)]
        # the SVD's value to the digits the kernel families agree on (op.DOUBLE_RATIO_DIGITS)
        digits = op.DOUBLE_RATIO_DIGITS
        assert r["r_cert_trial1"] == significant(sv[-1] / sv[0], digits) and np.isnan(r["r_cert_trial1_below"])
        assert r["r_cert_trial1_true_from"] == "double" and r["r_cert_trial1_true"] == r["r_cert_trial1"]
        # cond(H) = 10^-log10(r_cert(1)), its log10 to `digits` decimals and the value to `digits` digits
        assert r["cond_H_true"] == significant(10.0 ** -round(float(np.log10(sv[-1] / sv[0])), digits), digits)
        assert r["cond_H_true"] == pytest.approx(np.linalg.cond(H), rel=10.0 ** -digits * 5)
        assert bool(r["model_inverse_applicable"]) == (np.linalg.cond(H) <= 1e12)
        assert bool(r["certifies_0.001"]) == (sv[-1] / sv[0] >= 1e-3)
    # the numbers: cond(H) = 262 at 0.25 s (O5 holds there), 7.2e4 at 0.5 s (the inverse runs: O6 fails)
    assert round(t.loc[(oc, 0.25), "cond_H_true"]) == 262 and t.loc[(oc, 0.25), "certifies_0.001"]
    assert f"{t.loc[(oc, 0.5), 'cond_H_true']:.2g}" == "7.2e+04" and not t.loc[(oc, 0.5), "certifies_0.001"]
    assert t.loc[(oc, 0.5), "model_inverse_applicable"]
    assert not t.loc[(oc, 2.0), "model_inverse_applicable"] and t.loc[(oc, 2.0), "model_inverse_reason"] == \
        "cond(H) = 2.51e+19 (true value) exceeds max_condition = 1e+12"


@pytest.mark.parametrize("plant, T, expected", [("owens_chu2010_discrete_nmp", 2.0, 4e-20),
                                                ("freeman2005_nmp_facility", 0.5, 2.9e-31)])
def test_below_the_floor_a_bound_and_the_true_value(horizon_table, plant, T, expected):
    t, setups = horizon_table
    r = t.set_index(["plant", "horizon_s"]).loc[(plant, T)]
    H = setups[(plant, T)].H.dense()
    N = H.shape[0]
    sv = np.linalg.svd(H, compute_uv=False)
    assert sv[-1] / sv[0] <= N * EPS  # double precision cannot resolve it: rounding noise
    assert np.isnan(r["r_cert_trial1"]) and r["r_cert_trial1_below"] == pytest.approx(N * EPS, rel=1e-2)
    assert r["r_cert_trial1_true_from"].startswith("mpmath")
    true = _sigma_min_by_inverse(H)
    assert true < 1e-16 and r["r_cert_trial1_true"] == pytest.approx(true, rel=1e-6)
    assert f"{true:.1g}" == f"{expected:.1g}"
    assert r["log10_r_cert_trial1_true"] == pytest.approx(np.log10(true), abs=1e-6)
    assert not r["certifies_0.001"] and not r["model_inverse_applicable"]


def test_the_plants_table_keeps_the_bound_and_adds_the_true_value():
    rows = op.plant_rows([op.plant_setup(_spec("owens_chu2010_discrete_nmp"))]).iloc[0]
    assert rows["sigma_min_at_rounding_level"] and np.isnan(rows["r_cert_trial1"])
    assert rows["r_cert_trial1_below"] == pytest.approx(199 * EPS) and f"{rows['r_cert_trial1_true']:.1g}" == "4e-20"


def test_o5_o6_evaluated_per_horizon(horizon_table):
    from supercav.studies.claims.other_plants import PLANT_CLAIMS
    from supercav.studies.claims.space import ROW_SPACE

    t, setups = horizon_table
    plants = op.plant_rows([setups[("owens_chu2010_discrete_nmp", 2.0)], setups[("moore2006_tutorial", 50.0)]])
    inverse = pd.DataFrame({"plant": plants["plant"], "method": "model inverse",
                            "applicable": [False, True]})
    tables = {"other_plants": plants, "other_plants_methods": inverse, "other_plants_horizons": t}
    o5 = next(c for c in PLANT_CLAIMS if c.claim_id == "O5")
    o6 = next(c for c in PLANT_CLAIMS if c.claim_id == "O6")
    v5, e5 = o5.evaluate(tables, "paper")
    assert v5 == "fails" and "true 4e-20" in e5 and "<= 4.42e-14 (double-precision floor" in e5
    assert "per horizon: it holds at 1 of the M = 4 (plant, horizon) cases" in e5
    assert "holds at owens_chu2010_discrete_nmp 0.25 s" in e5
    v6, e6 = o6.evaluate(tables, "paper")
    assert v6 == "holds" and "per horizon: it holds at 2 of the M = 4" in e6
    assert "the minimum-phase cases as the row requires: 1 of 1" in e6
    where5 = ROW_SPACE["O5"].region(tables, "paper")
    where6 = ROW_SPACE["O6"].region(tables, "paper")
    # over these four cases the certificate holds only at the shortest horizon, the inverse refusal above 0.5 s
    assert where5.startswith("(plant, horizon) cases: holds for horizon_s <= 0.25 s, fails above (M = 4"), where5
    assert ("holds for horizon_s >= t, fails below, with t = 2 s over the other choices" in where6
            and "for every horizon_s at plant = freeman2005_nmp_facility" in where6), where6


# --------------------------------------------------------------------------------------
# smaller items: input columns, the figure
# --------------------------------------------------------------------------------------
def test_plant_tables_name_the_input_without_the_vehicles_radians():
    table, _ = op.run_plant(op.plant_setup(_spec("moore2006_tutorial"), 20.0), 3)
    assert {"u_peak", "u_energy", "u_unit"} <= set(table.columns)
    assert not any(c.endswith("_rad") or "rad2" in c for c in table.columns)
    assert (table["u_unit"] == op.INPUT_UNIT).all()


def test_singular_value_figure_draws_no_rounding_noise():
    import matplotlib

    matplotlib.use("Agg")
    from supercav.report import plots

    s = op.plant_setup(_spec("owens_chu2010_discrete_nmp"))
    sv = op.singular_values(s)
    assert sv[-1] / sv[0] < sv.size * EPS  # one value is rounding noise
    fig = plots.singular_values_figure({"oc": sv, "flat": np.ones(10)}, "t", true_min={"oc": 4e-20})
    ax = fig.axes[0]
    lines = {ln.get_label(): ln for ln in ax.get_lines() if not ln.get_label().startswith("_")}
    oc = next(ln for k, ln in lines.items() if k.startswith("oc"))
    y = np.asarray(oc.get_ydata(), dtype=float)
    assert np.isnan(y[-1]) and np.nanmin(y) > sv.size * EPS  # the noise is not drawn
    assert "1 below the floor; true sigma_min/sigma_max = 4e-20" in oc.get_label()
    assert ax.get_ylim()[0] > 1e-20  # the axis is not stretched to the noise
    import matplotlib.pyplot as plt
    plt.close(fig)


# --------------------------------------------------------------------------------------
# claims F1-F3 (notebook 11's tables)
# --------------------------------------------------------------------------------------
def _fair_tables():
    tables = ROOT / "reports" / "tables"
    return {name: pd.read_csv(tables / f"{name}.csv") for name in ("nmp_family", "tuned_peers", "speed_robustness")}


def test_fair_claims_agree_with_notebook_11s_summary():
    from supercav.studies.claims import evaluate_claim_rows
    from supercav.studies.claims.fair import FAIR_CLAIMS

    tables = _fair_tables()
    summary = pd.read_csv(ROOT / "reports" / "tables" / "nmp_family_summary.csv").set_index("statement")
    rows = evaluate_claim_rows(FAIR_CLAIMS, tables).set_index("claim_id")
    assert list(rows.index) == ["F1", "F2", "F3"]

    def counts(start, contains):
        r = summary.loc[[s for s in summary.index if s.startswith(start) and contains in s][0]]
        return int(r["holds_in"]), int(r["cases"]), r["verdict"].split(";")[0].split(" (")[0]

    ok = [counts(m, "(family)")[2] == "holds" and counts(m, "(plants")[2] == "holds"
          for m in ("adaptive POILC (P0 = 0)", "adaptive POILC (P0 = I)")]
    expected = "holds" if all(ok) else "partly" if any(ok) else "fails"
    assert (rows.loc["F1", ["verdict_paper", "verdict_consistent"]] == expected).all()
    k, n, _ = counts("adaptive POILC (P0 = 0)", "(family)")
    assert f"family members {k} of {n}" in rows.loc["F1", "evidence_paper"]
    k, n, v = counts("the plateau", "||e*|| >= 1e-3")
    assert rows.loc["F2", "verdict_paper"] == ("holds" if k == n else "fails") and f"in {k} of the M = {n}" in \
        rows.loc["F2", "evidence_paper"]
    for variant in ("paper", "consistent"):
        k, n, v = counts("the paper's adaptive POILC", f"vehicle_{variant}")
        assert rows.loc["F3", f"verdict_{variant}"] == ("holds" if k else "fails")
        assert f"{k} of its {n} tunings on the front of vehicle_{variant}" in rows.loc["F3", f"evidence_{variant}"]


def test_fair_claims_can_fail_and_hold_and_need_their_tables():
    from supercav.studies.claims import evaluate_claim_rows
    from supercav.studies.claims.space import ROW_SPACE, add_choice_columns
    from supercav.studies.claims.fair import FAIR_CLAIMS

    tables = _fair_tables()
    front = tables["speed_robustness"]
    for variant in ("paper", "consistent"):  # F3 against a constructed front: the row turns with it
        at = (front["plant"] == f"vehicle_{variant}") & (front["method"] == "adaptive POILC (P0 = 0)")
        for on in (True, False):
            edited = front.copy()
            edited.loc[at, "pareto"] = False
            if on:
                edited.loc[edited.index[at][0], "pareto"] = True
            rows = evaluate_claim_rows(FAIR_CLAIMS[2:], {**tables, "speed_robustness": edited}).iloc[0]
            assert rows[f"verdict_{variant}"] == ("holds" if on else "fails")
            where = ROW_SPACE["F3"].region({**tables, "speed_robustness": edited}, variant)
            assert where.startswith("adaptive POILC (P0 = 0) over w / ||H e_0||^2: " +
                                    ("holds for tuning <= 1e-12, fails above" if on else "fails on the whole grid"))
    # F2 against a constructed family: every qualifying plateau within 1 % -> holds
    fam = tables["nmp_family"].copy()
    fam["plateau_vs_unlearnable"] = 0.0
    rows = evaluate_claim_rows(FAIR_CLAIMS[1:2], {**tables, "nmp_family": fam}).iloc[0]
    assert rows["verdict_paper"] == "holds"
    missing = evaluate_claim_rows(FAIR_CLAIMS, {}).set_index("claim_id")
    assert (missing["verdict_paper"] == "not evaluated").all()
    df = add_choice_columns(evaluate_claim_rows(FAIR_CLAIMS, tables), tables)
    assert df["falsifier"].str.len().gt(20).all() and df["choices"].str.contains("plant|w").all()
    assert not df["where_paper"].str.startswith("not evaluated").any(), df["where_paper"].tolist()
