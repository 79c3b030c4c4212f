"""Notebook 10's plants and study (issue 26, "Other plants"): the plant files and their loader, the lifted
matrices against python-control, the monotone-error properties the theory promises, the "not applicable"
cases, bad plant files, and the claims rows O1-O7."""

from pathlib import Path

import control
import numpy as np
import pandas as pd
import pytest

from supercav.ilc.peers import ModelInverseILC
from supercav.ilc.poilc import ClassicalPOILC
from supercav.ilc.trials import run_trials
from supercav.ilc.plants import PlantError, load_plant, plant_problem, plant_system
from supercav.ilc.stall import reachable_floor, run_stall
from supercav.studies.notebook_params import NotebookParameterError, check_parameters, notebook
from supercav.report.tables import significant, value_or_bound
from supercav.studies import other_plants as op
from supercav.studies.claims import PLANT_CLAIMS

ROOT = Path(__file__).resolve().parents[1]
PLANT_FILES = sorted((ROOT / "data" / "plants").glob("*.toml"))
NMP = ("freeman2005_nmp_facility", "longman2000_robot_joint", "owens_chu2010_discrete_nmp")


@pytest.fixture(scope="module")
def setups():
    """The reference and every plant file, at half their horizons (the properties do not need more)."""
    specs = [load_plant(p) for p in PLANT_FILES]
    return [op.reference_setup(op.REFERENCE_HORIZON / 2)] + [op.plant_setup(s, s.horizon / 2) for s in specs]


@pytest.fixture(scope="module")
def tables(setups):
    return pd.concat([op.run_plant(s, 15)[0] for s in setups], ignore_index=True)


def test_the_plant_files_and_their_kinds():
    specs = {s.name: s for s in map(load_plant, PLANT_FILES)}
    assert set(NMP) < set(specs) and "moore2006_tutorial" in specs
    for s in specs.values():
        assert s.source.strip() and all(src.strip() for src in s.sources.values())
    zeros = {name: np.asarray(plant_system(s).zeros()) for name, s in specs.items()}
    # a continuous plant with a right-half-plane zero, sampled: exp(4 dt) and a sampling zero outside
    freeman = specs["freeman2005_nmp_facility"]
    assert freeman.domain == "continuous" and np.any(np.roots(freeman.numerator).real > 0)
    assert np.sum(np.abs(zeros["freeman2005_nmp_facility"]) > 1) == 2
    # minimum phase in continuous time, relative degree 3: the sampling zero is outside the unit circle
    longman = specs["longman2000_robot_joint"]
    assert len(longman.numerator) == 1 and len(longman.denominator) == 4  # no finite zero, relative degree 3
    assert np.min(zeros["longman2000_robot_joint"].real) < -1
    # a discrete plant with a zero outside the unit circle and relative degree 2
    oc = specs["owens_chu2010_discrete_nmp"]
    assert oc.domain == "discrete" and np.any(np.abs(zeros[oc.name]) > 1) and plant_problem(oc).l == 2
    assert np.all(np.abs(zeros["moore2006_tutorial"]) < 1)


@pytest.mark.parametrize("path", PLANT_FILES, ids=lambda p: p.stem)
def test_lifted_matrix_matches_forced_response(path):
    spec = load_plant(path)
    problem = plant_problem(spec)
    sys = plant_system(spec)
    n = int(round(spec.horizon / spec.dt)) + 1
    u = np.random.default_rng(3).standard_normal(problem.N)
    u_full = np.zeros(n)
    u_full[:problem.N] = u  # u(0 .. N-1) drives y(l .. l+N-1)
    y = np.asarray(control.forced_response(sys, np.arange(n) * spec.dt, u_full).outputs).reshape(n)
    Hu = problem.plant.dense() @ u
    assert np.max(np.abs(y[problem.l:problem.l + problem.N] - Hu)) <= 1e-10 * max(1.0, np.max(np.abs(y)))
    assert np.allclose(problem.r + problem.plant.matvec(np.zeros(problem.N)), problem.r)


def test_reference_lifted_matrix_matches_forced_response():
    s = op.reference_setup()
    n = s.problem.N + s.problem.l
    u_full = np.zeros(n)
    u_full[:s.problem.N] = np.random.default_rng(4).standard_normal(s.problem.N)
    y = np.asarray(control.forced_response(s.system, np.arange(n) * s.dt, u_full).outputs).reshape(n)
    assert np.max(np.abs(y[s.problem.l:] - s.H.dense() @ u_full[:s.problem.N])) <= 1e-10 * max(1.0, np.abs(y).max())


#: Methods whose ||e_j|| is monotone on the exact model whatever the plant: POILC's optimal gain (eqs. (47),
#: (51)), gradient ILC with beta < 2 / ||H||^2 or the exact line search, norm-optimal ILC.
MONOTONE = ("classical POILC", "adaptive POILC (P0 = 0)", "adaptive POILC (P0 = I)", "gradient (1/||H||^2)",
            "gradient (1.9/||H||^2)", "gradient (exact line search)", "norm-optimal (r = 0.01 ||H||^2)")


def test_monotone_where_theory_promises_it(tables):
    rows = tables[tables["method"].isin(MONOTONE)]
    assert len(rows) == len(MONOTONE) * (len(PLANT_FILES) + 1)
    assert rows["applicable"].all() and rows["monotone"].all(), rows[["plant", "method", "worst_ratio_above_floor"]]
    assert (rows["worst_ratio_above_floor"] <= 1 + 1e-9).all()


def test_not_applicable_cases(tables):
    inverse = tables[tables["method"] == "model inverse"].set_index("plant")
    for name in ("freeman2005_nmp_facility", "longman2000_robot_joint"):
        # a sampling zero near -3.4: cond(H) grows like 3.4^N, beyond ModelInverseILC's 1e12 already at N = 100
        assert not inverse.loc[name, "applicable"] and "condition number" in inverse.loc[name, "not_applicable_reason"]
        assert np.isnan(inverse.loc[name, "final_ratio"])
    for name in ("moore2006_tutorial", op.REFERENCE):  # minimum phase: one trial to rounding level
        # rounding level: written as the bound 1e-13 (final_ratio_below), the value left empty
        assert inverse.loc[name, "applicable"] and np.isnan(inverse.loc[name, "final_ratio"])
        assert inverse.loc[name, "final_ratio_below"] == 1e-13
    assert tables[tables["method"] != "model inverse"]["applicable"].all()
    # the zero at 1.25: cond(H) ~ 1.25^N is below 1e12 at N = 99 (half the horizon) and above it at N = 199
    oc = load_plant(ROOT / "data" / "plants" / "owens_chu2010_discrete_nmp.toml")
    assert inverse.loc[oc.name, "applicable"]
    with pytest.raises(ValueError, match="condition number"):
        ModelInverseILC().reset(plant_problem(oc).plant)


def test_plant_rows_certified_radius(setups):
    rows = op.plant_rows(setups).set_index("plant")
    moore = rows.loc["moore2006_tutorial"]
    assert moore["H+H^T"] == "definite" and 0.3 < moore["r_cert_trial1"] < 1  # sigma_min / sigma_max
    # the same number from notebook 05's certificate: r_cert(1) = 1 / sqrt(kappa_1) of H P_1 (P_0 = 0)
    from supercav.studies.prop1_radius import certified_radius, condition_numbers
    s = next(s for s in setups if s.name == "moore2006_tutorial")
    sigma = np.linalg.svd(s.H.dense(), compute_uv=False)
    r1 = certified_radius(condition_numbers(sigma, 0.9 / sigma[0] ** 2, -1.0, 1))[0]
    # the table keeps the digits the kernel families agree on (op.DOUBLE_RATIO_DIGITS): r1 to those digits
    assert significant(r1, op.DOUBLE_RATIO_DIGITS) == moore["r_cert_trial1"]
    assert abs(r1 - moore["r_cert_trial1"]) <= 0.5 * 10.0 ** (np.floor(np.log10(r1)) - op.DOUBLE_RATIO_DIGITS + 1)
    for name in NMP:
        assert rows.loc[name, "zeros_outside_unit_circle"] >= 1
        # sigma_min at rounding level: r_cert(1) is written as its bound N eps, not as a value
        r = rows.loc[name]
        if r["sigma_min_at_rounding_level"]:
            n_samples = next(x.problem.N for x in setups if x.name == name)
            assert np.isnan(r["r_cert_trial1"]) and np.isnan(r["sigma_min"])
            assert r["r_cert_trial1_below"] == pytest.approx(n_samples * np.finfo(float).eps)
        else:
            assert np.isnan(r["r_cert_trial1_below"]) and r["r_cert_trial1"] < 1e-8
        assert value_or_bound(rows, "r_cert_trial1").loc[name] < 1e-8
    assert rows["sigma_min_at_rounding_level"].any()  # the bound columns are exercised
    assert rows.loc[op.REFERENCE, "zeros_outside_unit_circle"] == 0


GOOD = (PLANT_FILES[0]).read_text()
FREEMAN_DEN = "[1.0, 21.0, 164.25, 506.25, 0.0]"  # s (s + 9) (s^2 + 12 s + 56.25): an integrator, |z| = 1
ALLOW = '\nallow_unstable = { value = true, reason = "a test" }\n\n[sampling]'


def test_unstable_plant_loads_with_its_reason_and_the_shipped_plants_are_stable(tmp_path):
    """|z| of the sampled poles: exp(Re(s) dt) of the continuous ones (independently of the ZOH)."""
    from supercav.ilc.plants import plant_poles

    path = tmp_path / "unstable.toml"
    path.write_text(GOOD.replace(FREEMAN_DEN, "[1.0, 21.0, 164.25, 506.25, -10.0]").replace("\n[sampling]", ALLOW))
    spec = load_plant(path)
    poles = plant_poles(spec)
    assert spec.allow_unstable == "a test" and 1 < poles.max() < 1.001
    discrete = plant_system(spec).poles()
    assert np.allclose(np.sort(np.abs(discrete)), np.sort(poles), rtol=1e-9)  # the ZOH maps s to exp(s dt)
    for file in PLANT_FILES:  # stable, or on the unit circle (Freeman's integrator)
        assert plant_poles(load_plant(file)).max() <= 1 + 1e-9 and not load_plant(file).allow_unstable, file


@pytest.mark.parametrize("edit, where", [
    (lambda t: t.replace('unit = "s", source = "chosen: 100 Hz', 'unit = "ms", source = "chosen: 100 Hz'),
     "[sampling].dt.unit"),
    (lambda t: t.replace('horizon = { value = 2.0,', 'horizon = { value = 2.005,'), "[sampling].horizon"),
    (lambda t: t.replace('domain = "continuous"', 'domain = "hybrid"'), "[meta].domain"),
    (lambda t: t.replace('[reference]\n', '[reference]\nshape = "step"\n'), "[reference].shape: unknown key"),
    (lambda t: t.replace('numerator = { value = [-1.202, 4.808]', 'numerator = { value = [1.0, 2, 3, 4, 5, 6]'),
     "[plant].numerator: expected a proper transfer function"),
    (lambda t: t.replace('mu_fraction = { value = 0.9', 'mu_fraction = { value = 1.5'), "[ilc].mu_fraction: expected a value in (0, 1), got 1.5"),
    (lambda t: t.replace('w = { value = 1e-8, unit = "-", source = "chosen: small', 'w = { value = 1e-8, unit = "-", '
                         'source = "  ", note = "chosen: small'), "[ilc].w.source"),
    (lambda t: t.replace('w = { value = 1e-8', 'x = { value = 1e-8'), "[ilc]."),
    (lambda t: t.replace('amplitude = { value = 1.0', 'amplitude = { value = nan'),
     "[reference].amplitude: expected a finite number, got nan"),
    (lambda t: t.split("[ilc]")[0], "[ilc]: missing section"),
    # the numerical checks before a run (they failed late, in notebook 10, with a traceback)
    (lambda t: t.replace("denominator = { value = [1.0, 21.0", "denominator = { value = [1e-300, 21.0"),
     "[plant].denominator: expected a leading coefficient that is not negligible"),
    (lambda t: t.replace("numerator = { value = [-1.202, 4.808]", "numerator = { value = [-1.202, 1e308]"),
     "[plant].numerator: expected coefficients at most 1e+12 times the denominator's leading one"),
    (lambda t: t.replace(FREEMAN_DEN, "[" + ", ".join(["1.0"] + ["-2.0"] * 19) + "]"),
     "[plant].denominator: expected an order of at most 10"),
    (lambda t: t.replace(FREEMAN_DEN, "[1.0, 21.0, 164.25, 506.25, -10.0]"),
     "[plant].denominator: expected a stable plant (no pole of the sampled plant outside the unit circle), "
     "got a pole with |z| = 1.0002"),
    (lambda t: t.replace(FREEMAN_DEN, "[1.0, 1.0, -380.0, 0.0, 0.0]").replace("\n[sampling]", ALLOW),
     "[plant].denominator: expected Markov parameters that grow at most 1e+08-fold over the horizon"),
    (lambda t: t.replace("\n[sampling]", ALLOW.replace('reason = "a test"', 'reason = " "')),
     "[plant].allow_unstable.reason"),
])
def test_bad_plant_file_names_file_and_key(tmp_path, edit, where):
    bad = tmp_path / "bad.toml"
    text = edit(GOOD)
    assert text != GOOD
    bad.write_text(text)
    with pytest.raises(PlantError) as info:
        load_plant(bad)
    message = str(info.value)
    assert str(bad) in message and where in message and "\n" not in message, message


def test_bad_plant_file_is_a_notebook_parameter_error(tmp_path):
    bad = tmp_path / "bad.toml"
    bad.write_text(GOOD.replace('amplitude = { value = 1.0', 'amplitude = { value = 0.0'))
    with pytest.raises(NotebookParameterError) as info:  # the runner's exit 2, one line
        check_parameters(notebook("10_other_plants"), {"plant_files": [str(bad)]})
    message = str(info.value)
    assert "10_other_plants" in message and str(bad) in message and "[reference].amplitude" in message
    with pytest.raises(PlantError, match="plant file not found"):
        load_plant(tmp_path / "missing.toml")
    bad.write_text(GOOD.replace("denominator = { value = [1.0, 21.0", "denominator = { value = [1e-300, 21.0"))
    with pytest.raises(NotebookParameterError, match=r"\[plant\]\.denominator: expected a leading coefficient"):
        check_parameters(notebook("10_other_plants"), {"plant_files": [str(bad)]})  # exit 2, before the run


def _stalls_table(**changes):
    df = pd.DataFrame({"plant": ["a", "b", "c"], "horizon_s": [1.0, 1.0, 2.0], "H+H^T": ["indefinite", "indefinite",
                       "definite"], "stalls": [True, True, False], "stall_trial": [4.0, 62.0, np.nan],
                       "classical_final_ratio": [0.9, 0.5, 1e-6]})
    for k, v in changes.items():
        df[k] = v
    return df


def test_stall_claims_count_every_case():
    holds = PLANT_CLAIMS[0].evaluate({"other_plants_stalls": _stalls_table()}, "paper")
    assert holds[0] == "holds" and "M = 2" in holds[1] and "fixed points from trial 4 to 62" in holds[1]
    fails = PLANT_CLAIMS[0].evaluate({"other_plants_stalls": _stalls_table(stalls=[True, False, False],
                                                                             stall_trial=[4.0, np.nan, np.nan])},
                                        "paper")
    assert fails[0] == "fails" and "b at 1 s (||e_n||/||e_0|| = 0.5, no fixed point)" in fails[1]
    o2 = PLANT_CLAIMS[1].evaluate({"other_plants_stalls": _stalls_table(stalls=[True, True, True],
                                                                          stall_trial=[4.0, 62.0, 7.0])}, "consistent")
    assert o2[0] == "fails" and "c at 2 s (||e_n||/||e_0|| = 1e-06, a fixed point at trial 7)" in o2[1]
    # the vehicle variant does not enter: one verdict and one evidence, said once ("both") in the summary
    assert PLANT_CLAIMS[1].evaluate({"other_plants_stalls": _stalls_table(stalls=[True, True, True],
                                                                          stall_trial=[4.0, 62.0, 7.0])}, "paper") == o2


def test_stall_search_is_the_fixed_point_test_not_the_level():
    """The robot joint at 2 s is a fixed point at 0.0056 of ||e_0|| (the level test called it converged);
    the double mass at pi/4 s after 200 trials still decreases at 0.17 (the level test called it stalled)."""
    joint = op.plant_setup(load_plant(ROOT / "data/plants/longman2000_robot_joint.toml"), 2.0)
    mass = op.reference_setup(np.pi / 4)
    df = op.stall_search([(2.0, joint), (np.pi / 4, mass)], 200).set_index("plant")
    j, m = df.loc["longman2000_robot_joint"], df.loc[op.REFERENCE]
    assert j.classical_final_ratio < 1e-2 and j.stalls and 0 < j.stall_trial < 190
    assert m.classical_final_ratio > 1e-2 and not m.stalls and np.isnan(m.stall_trial)
    # independently: ||e|| unchanged after the joint's stall trial, c_j = cos(e_j, H e_j) at rounding level there;
    # the double mass's last cosine far above it
    for setup, row in ((joint, j), (mass, m)):
        res = run_trials(ClassicalPOILC(w=setup.ilc["w"]), setup.problem, 200)
        H, en = setup.H.dense(), res.error_norms
        c = np.array([abs(e @ H @ e) / (np.linalg.norm(e) * np.linalg.norm(H @ e)) for e in res.e[:-1]])
        if row.stalls:
            k = int(row.stall_trial)
            assert c[k] <= 1e-8 < c[k - 1] * 1e3 and np.ptp(en[k:]) <= 1e-10 * en[k]
        else:
            assert c[-1] > 1e-6 and en[-11] - en[-1] > 1e-10 * en[-1]
    # the floor: not at rounding level on the plant with a zero outside the unit circle, a bound on the other
    assert 1e-7 < j.floor_ratio < 1e-3 and np.isnan(j.floor_ratio_below)
    assert np.isnan(m.floor_ratio) and m.floor_ratio_below == op.FLOOR_RATIO_ROUNDING


def test_run_plant_stall_column_is_the_fixed_point_test():
    joint = op.plant_setup(load_plant(ROOT / "data/plants/longman2000_robot_joint.toml"), 2.0)
    table, runs = op.run_plant(joint, 200)
    t = table.set_index("method")
    assert t.loc["classical POILC", "stalls"] and t.loc["classical POILC", "final_ratio"] < 1e-2
    floor = reachable_floor(joint.H, runs["classical POILC"].e[0])
    for method, res in runs.items():
        expected = res.diverged_at is None and run_stall(res, joint.H, floor).stalled
        assert bool(t.loc[method, "stalls"]) == expected, method
    assert not t.loc["norm-optimal (r = 0.01 ||H||^2)", "stalls"]  # still learning


@pytest.mark.notebook
def test_notebook_10_rows_in_the_claims_and_the_summary(quick_reports):
    claims = pd.read_csv(quick_reports / "tables/claims.csv").set_index("claim_id")
    ids = [c.claim_id for c in PLANT_CLAIMS]
    assert set(ids) <= set(claims.index)
    assert (claims.loc[ids, "verdict_paper"] != "not evaluated").all(), claims.loc[ids, "evidence_paper"]
    assert (claims.loc[ids, "verdict_paper"] == claims.loc[ids, "verdict_consistent"]).all()
    summary = (quick_reports / "README.md").read_text()
    assert all(f"| {i} |" in summary for i in ids) and "10_other_plants" in summary
    methods = pd.read_csv(quick_reports / "tables/other_plants_methods.csv")
    assert set(methods["plant"]) == {op.REFERENCE, *NMP, "freeman2005_nmp_facility_s1", "moore2006_tutorial"}
