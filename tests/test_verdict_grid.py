"""Every verdict over its space (issue 30): the verdict-grid task functions against direct runs,
the closed-form strict decrease of classical POILC against its norms, and the sweep files."""

from pathlib import Path

import numpy as np
import pytest

from supercav.ilc.peers import ArimotoPType, NormOptimalILC
from supercav.ilc.poilc import AdaptivePOILC, ClassicalPOILC
from supercav.ilc.trials import run_trials
from supercav.ilc.gi import gi_lyapunov_bound
from supercav.ilc.lifted import ILCProblem, LiftedPlant
from supercav.ilc.stall import run_stall
from supercav.studies import sweep_tasks as st
from supercav.studies import verdict_grid as vg
from supercav.studies.experiments import problem_with_true_plant
from supercav.studies.prop1_radius import certified_radius, condition_numbers
from supercav.studies.section3 import arimoto_gain
from supercav.studies.uncertainty import nominal_channel
from supercav.vehicle.params import load_scenario, load_vehicle
from supercav.vehicle.scenario import build_vehicle_ilc

ROOT = Path(__file__).resolve().parents[1]


@pytest.fixture(scope="module")
def small():
    """Both variants at dt = 0.05 s over 2.5 s (N = 50): the scenario's command, a tiny H."""
    scenario = load_scenario(ROOT / "data" / "scenarios" / "default.toml")
    vehicle = load_vehicle(ROOT / scenario.meta["vehicle_file"])
    setups = {v: build_vehicle_ilc(vehicle, v, scenario, dt=0.05, horizon=2.5) for v in ("paper", "consistent")}
    return setups, dict(scenario.ilc)


def _facts_by_hand(en):
    """trials to 1e-3, rises (> 1e-12 relative, above 1e-10 ||e_0||), e_2 / e_0, final ratio: plain loops."""
    first = next((j for j, x in enumerate(en) if x <= 1e-3 * en[0]), None)
    rises = sum(1 for j in range(len(en) - 1) if en[j] > 1e-10 * en[0] and en[j + 1] > en[j] * (1 + 1e-12))
    return first, rises, en[2] / en[0], en[-1] / en[0]


def _ratio(row, name, want):
    """A ratio column equals ``want`` (rel 1e-9), or is empty with its bound when want is at rounding level."""
    if want < 1e-12:
        assert row[name] is None and row[f"{name}_below"] == 1e-12
    else:
        assert row[name] == pytest.approx(want, rel=1e-9) and row[f"{name}_below"] is None


def _check_facts(row, en):
    first, rises, e2, final = _facts_by_hand(en)
    assert row["trials_to_1e-3"] == first and row["rises"] == rises
    _ratio(row, "e2_ratio", e2)
    _ratio(row, "final_ratio", final)


@pytest.mark.parametrize("variant", ["paper", "consistent"])
@pytest.mark.parametrize("w", [2.5e-10, 2.5e-7])
def test_case1_rows_give_the_numbers_of_direct_literal_runs(small, variant, w):
    setups, ilc = small
    setup, n = setups[variant], 40
    H = setup.H.dense()
    qd_scales = (0.5, 1.0, 2.0)
    (cls,) = vg.case1_rows(setup, ilc, "classical POILC", w, (0.5, 0.9), qd_scales, n)
    ref = run_trials(ClassicalPOILC(w=w, implementation="literal"), setup.problem, n)
    _check_facts(cls, ref.error_norms)
    assert cls["mu_fraction"] is None and cls["final_ratio_qd_1"] is None
    assert cls["stalls"] == run_stall(ref, H).stalled and cls["path"].startswith("classical")
    for p0, label in (("zero", "adaptive POILC (P0 = 0)"), ("identity", "adaptive POILC (P0 = I)")):
        rows = vg.case1_rows(setup, ilc, label, w, (0.5, 0.9), qd_scales, n)
        assert [r["mu_fraction"] for r in rows] == [0.5, 0.9]
        for row in rows:
            mu = row["mu_fraction"] * gi_lyapunov_bound(H)
            ref = run_trials(AdaptivePOILC(w=w, Qd=ilc["qd"], mu=mu, P0=p0, implementation="literal"),
                             setup.problem, n)
            _check_facts(row, ref.error_norms)
            assert row["path"] == ("adaptive spectral" if p0 == "zero" else "adaptive svd")
            assert row["stalls"] == run_stall(ref, H).stalled and row["n_x_zero"] is None
            for s in qd_scales:
                if p0 == "identity":
                    assert row[f"final_ratio_qd_{s:g}"] is None
                    continue
                other = run_trials(AdaptivePOILC(w=w, Qd=ilc["qd"], Qd_scale=s, mu=mu, implementation="literal"),
                                   setup.problem, n).error_norms
                _ratio(row, f"final_ratio_qd_{s:g}", other[-1] / other[0])


def test_w_over_He0_sq_scales_with_w(small):
    setups, ilc = small
    setup = setups["paper"]
    e0 = setup.problem.r - setup.problem.d
    (row,) = vg.case1_rows(setup, ilc, "classical POILC", 2.5e-7, (0.9,), (1.0,), 3)
    assert row["w_over_He0_sq"] == pytest.approx(2.5e-7 / np.sum((setup.H.dense() @ e0) ** 2), rel=1e-12)


def test_closed_form_decrease_of_classical_poilc_is_the_runs_decrease(small):
    setups, _ = small
    for setup in setups.values():
        w = 2.5e-7
        res = run_trials(ClassicalPOILC(w=w, implementation="literal"), setup.problem, 60)
        dec = vg.classical_decrease(setup.H.dense(), res.e, w)
        en2 = res.error_norms ** 2
        # ||e_(j+1)||^2 = ||e_j||^2 - X^2 (2 w + G) / (w + G)^2, to rounding of ||e_j||^2
        np.testing.assert_allclose(en2[:-1] - dec["decrease"], en2[1:], rtol=0, atol=1e-12 * en2[0])
        np.testing.assert_allclose(dec["e_sq"], en2[:-1], rtol=1e-13)
        assert np.all(dec["decrease"] >= 0)


def test_strict_decrease_facts_on_constructed_runs():
    # X = <e, H e> = 0 exactly: alpha = 0 on every trial, the decrease is 0 from trial 0 on
    H = np.diag([1.0, -1.0])
    prob = ILCProblem(LiftedPlant.from_dense(H), np.array([1.0, 1.0]), np.zeros(2), l=0)
    res = run_trials(ClassicalPOILC(w=1e-6), prob, 10)
    dec = vg.classical_decrease(H, res.e, 1e-6)
    assert dec["n_x_zero"] == 10 and dec["decrease_below_eps_from"] == 0 and np.all(dec["decrease"] == 0)
    assert dec["decrease_total_below"] == pytest.approx(10 * vg.EPS)  # ||e|| constant over 10 updates
    # H = 2 I: a large decrease on every trial of a short run, never below eps
    H = 2.0 * np.eye(3)
    prob = ILCProblem(LiftedPlant.from_dense(H), np.array([1.0, -2.0, 0.5]), np.zeros(3), l=0)
    res = run_trials(ClassicalPOILC(w=1e-6), prob, 2)
    dec = vg.classical_decrease(H, res.e, 1e-6)
    assert dec["n_x_zero"] == 0 and dec["decrease_below_eps_from"] is None
    # 1 x 1, H = 1, w = 1: decrease_j / ||e_j||^2 = e^2 (2 + e^2) / (1 + e^2)^2 ~ 2 e^2, below eps for e = 1e-9;
    # the tail from the last update above eps on
    E = np.array([[1.0], [1e-3], [1e-9], [1e-10], [1e-3], [1e-10], [1e-10], [1e-10]])
    dec = vg.classical_decrease(np.eye(1), E, 1.0)
    assert list(dec["decrease"] < vg.EPS * dec["e_sq"]) == [False, False, True, True, False, True, True]
    assert dec["decrease_below_eps_from"] == 5
    assert dec["decrease_total_below"] == pytest.approx(2 * vg.EPS)
    assert np.sum(dec["decrease"][5:]) / dec["e_sq"][5] < dec["decrease_total_below"]
    assert vg.classical_decrease(np.eye(1), E[[0, 1, 2, 4, 0]], 1.0)["decrease_below_eps_from"] is None


def test_peer_rows_give_the_numbers_of_direct_runs(small):
    setups, _ = small
    setup, n = setups["paper"], 40
    s2 = setup.H.norm2() ** 2
    rows = vg.peer_rows(setup, "norm-optimal", n, arimoto_gain)
    assert [r["tuning"] for r in rows] == ["r = 0.001 ||H||^2", "r = 0.01 ||H||^2", "r = 0.1 ||H||^2"]
    for row, r in zip(rows, (1e-3, 1e-2, 1e-1)):
        _check_facts(row, run_trials(NormOptimalILC(r_weight=r * s2), setup.problem, n).error_norms)
    h_l = setup.H.dense()[0, 0]
    rows = vg.peer_rows(setup, "Arimoto P-type", n, arimoto_gain)
    for row, f in zip(rows, (0.25, 0.5, 1.0)):
        ref = run_trials(ArimotoPType(f / h_l), setup.problem, n, stop_on_divergence=False)
        _check_facts(row, ref.error_norms)
        assert row["diverged"] == (ref.diverged_at is not None)
    eig = np.linalg.eigvalsh(setup.H.dense() + setup.H.dense().T)
    assert rows[0]["indefinite"] == bool(eig.min() < 0 < eig.max())
    with pytest.raises(ValueError, match="method must be one of"):
        vg.peer_rows(setup, "P-type", n, arimoto_gain)


def _gi_kappa(H, q, mu, n):
    """kappa(H P_t), t = 1..n, from the literal GI recursion (eq. (54)), P_0 = 0."""
    N = H.shape[0]
    P, out = np.zeros((N, N)), []
    for _ in range(n):
        R = q * np.eye(N) - H @ P - (H @ P).T
        P = P + mu * H.T @ R
        lam = np.abs(np.linalg.eigvalsh(0.5 * (H @ P + (H @ P).T)))
        out.append(lam.max() / lam.min())
    return np.array(out)


def test_shift_rows_match_a_direct_run_on_the_shifted_plant(small):
    setups, ilc = small
    setup, n = setups["paper"], 30
    H = setup.H.dense()
    N = H.shape[0]
    mu = ilc["mu_fraction"] * gi_lyapunov_bound(H)
    r_cert = 1.0 / np.sqrt(_gi_kappa(H, ilc["qd"], mu, n))
    for w in (2.5e-7, 2.5e-11):
        channel = nominal_channel(setup, {**ilc, "w": w, "p0": "zero"})
        r_prop1 = certified_radius(condition_numbers(channel.gi.s, channel.mu, channel.q, n))
        np.testing.assert_allclose(r_prop1, r_cert, rtol=1e-6)
        rows = vg.shift_uncertainty_rows(channel, 2, (0.3, 0.99), n, r_prop1)
        assert [(r["sign"], r["level"]) for r in rows] == [(-1, 0.3), (-1, 0.99), (1, 0.3), (1, 0.99)]
        for row in rows:
            c = row["sign"] * row["level"]
            delta = c * np.eye(N, k=-2)  # c S^2
            ref = run_trials(AdaptivePOILC(w=w, Qd=ilc["qd"], mu=mu, implementation="literal"),
                             problem_with_true_plant(setup.problem, delta), n, model=setup.H).error_norms
            rose = ref[1:] > ref[:-1] * (1 + 1e-12)
            assert row["rises"] == int(rose.sum()) and row["causal"]
            assert row["first_rise_trial"] == (int(np.argmax(rose)) + 1 if rose.any() else None)
            assert row["p1c_rises"] == int(np.sum(rose & (row["level"] <= r_cert)))
            assert row["r_cert_min"] == pytest.approx(r_cert.min(), rel=1e-6)
            _ratio(row, "final_ratio", ref[-1] / ref[0])


def test_w_grid_is_the_default_times_half_decades():
    w = vg.w_grid()
    np.testing.assert_allclose(w, 2.5e-7 * 10.0 ** (np.arange(-10, 5) / 2), rtol=1e-14)
    assert w[10] == 2.5e-7 and np.log10(w[-1] / w[0]) == pytest.approx(7.0)


@pytest.mark.parametrize("name, tasks", [("verdict_grid", 2 * 3 * 15 * 3), ("verdict_grid_peers", 2 * 3 * 4),
                                         ("verdict_grid_shift", 2 * 3 * 15 * 4)])
def test_the_verdict_grid_sweep_files_load_and_expand(name, tasks):
    sweep = st.load_sweep(ROOT / "data" / "sweeps" / f"{name}.toml", root=ROOT)
    assert len(sweep.tasks) == tasks and len({t.key for t in sweep.tasks}) == tasks
    assert {t.param("horizon") for t in sweep.tasks} == {2.5, 3.0, 4.0}
    if name != "verdict_grid_peers":
        assert sorted({t.param("w") for t in sweep.tasks}) == list(vg.w_grid())
    if name == "verdict_grid":
        assert {t.method for t in sweep.tasks} == set(vg.METHOD_LABELS.values())
        assert {t.param("mu_fractions") for t in sweep.tasks} == {"0.25, 0.5, 0.9, 0.99"}
    text, refused = st.estimate(sweep, 2)
    assert refused is None and all(0 < st.task_seconds(t) < 60 for t in sweep.tasks)


@pytest.mark.parametrize("old, new, key", [('"0.25, 0.5, 0.9, 0.99"', '"0.25, 1.0"', "mu_fractions"),
                                           ('"0.25, 0.5, 0.9, 0.99"', '"0.25, x"', "mu_fractions"),
                                           ('"adaptive POILC (P0 = I)"]', '"adaptive POILC (P0 = 1)"]', "method")])
def test_a_bad_verdict_grid_value_is_one_line_naming_the_key(tmp_path, old, new, key):
    text = (ROOT / "data" / "sweeps" / "verdict_grid.toml").read_text()
    assert old in text
    bad = tmp_path / "verdict_grid.toml"
    bad.write_text(text.replace(old, new))
    with pytest.raises(st.SweepSpecError, match=rf"{key}.*expected") as err:
        st.load_sweep(bad, root=ROOT)
    assert "\n" not in str(err.value)


def test_case1_point_task_is_case1_rows(small):
    """The registered task gives the rows of the study function for its spec (one row per GI fraction)."""
    sweep = st.load_sweep(ROOT / "data" / "sweeps" / "verdict_grid.toml", root=ROOT)
    spec = next(t for t in sweep.tasks if t.variant == "consistent" and t.method == "adaptive POILC (P0 = I)"
                and t.param("horizon") == 2.5 and t.param("w") == 2.5e-5)
    rows = st.TASKS["case1_point"].function(spec, sweep.context)
    assert [r["mu_fraction"] for r in rows] == [0.25, 0.5, 0.9, 0.99]
    scenario = load_scenario(ROOT / "data" / "scenarios" / "default.toml")
    setup = build_vehicle_ilc(load_vehicle(ROOT / scenario.meta["vehicle_file"]), "consistent", scenario, horizon=2.5)
    direct = vg.case1_rows(setup, dict(scenario.ilc), "adaptive POILC (P0 = I)", 2.5e-5, (0.25, 0.5, 0.9, 0.99),
                           (0.5, 1.0, 2.0, 4.0), 200)
    assert rows == direct
    from supercav.runner.sweep import rows_problem  # the runner keeps them: the kind's row count and missing columns
    assert rows_problem(rows, "case1_point") is None


def test_committed_verdict_grid_rows_pass_the_runners_shard_checks():
    """Every committed row of these sweeps, grouped by task, is an outcome the runner accepts as a shard."""
    import pandas as pd

    from supercav.runner.sweep import rows_problem

    spec_columns = {"key", "task", "variant", "method", "condition", "replicate", "seed"}
    for name in ("verdict_grid", "verdict_grid_peers", "verdict_grid_shift", "nmp_family", "speed_robustness",
                 "design_map"):
        table = pd.read_csv(SWEEPS / name / "results.csv")
        params = set(st.load_sweep(ROOT / "data" / "sweeps" / f"{name}.toml", root=ROOT).tasks[0].as_dict())
        for _, rows in table.groupby("key"):
            out = rows.drop(columns=[c for c in rows.columns if c in spec_columns | params]).to_dict("records")
            assert rows_problem(out, rows["task"].iloc[0]) is None, name


# --------------------------------------------------------------------------------------
# the committed sweeps (reports/sweeps/verdict_grid*): complete, and what theory promises holds in them
# --------------------------------------------------------------------------------------
SWEEPS = ROOT / "reports" / "sweeps"


@pytest.fixture(scope="module")
def grid():
    import pandas as pd

    return pd.read_csv(SWEEPS / "verdict_grid" / "results.csv")


def test_committed_verdict_grid_has_one_classical_row_and_a_row_per_mu_for_adaptive(grid):
    assert len(grid) == 2 * 3 * 15 * (1 + 4 + 4)
    per_point = grid.groupby(["variant", "horizon", "w", "method"]).size()
    assert set(per_point.xs("classical POILC", level="method")) == {1}
    assert set(per_point.drop("classical POILC", level="method")) == {4}
    cls = grid[grid["method"] == "classical POILC"]
    assert cls["mu_fraction"].isna().all() and cls["n_x_zero"].notna().all()
    assert set(grid.loc[grid["method"] == "adaptive POILC (P0 = I)", "path"]) == {"adaptive svd"}


def test_no_poilc_run_on_the_perfect_model_rises(grid):
    # alpha = 0 is feasible in eq. (43), so the optimal cost never exceeds ||e_j||^2: no trial rises
    assert (grid["rises"] == 0).all() and (grid["worst_ratio"] <= 1 + 1e-12).all()


def test_committed_default_point_is_notebook_04s_case1_table(grid):
    import pandas as pd

    ref = pd.read_csv(ROOT / "reports" / "tables" / "case1_convergence.csv")
    at = grid[(grid["horizon"] == 3.0) & (grid["w"] == 2.5e-7)]
    for variant in ("paper", "consistent"):
        cls = at[(at["variant"] == variant) & (at["method"] == "classical POILC")].iloc[0]
        r = ref[(ref["variant"] == variant) & (ref["method"] == "classical POILC")].iloc[0]
        assert cls["final_ratio"] == pytest.approx(r["final_ratio"], rel=1e-9)
        ada = at[(at["variant"] == variant) & (at["method"] == "adaptive POILC (P0 = 0)")
                 & (at["mu_fraction"] == 0.9)].iloc[0]
        for s in (0.5, 1, 2, 4):
            r = ref[(ref["variant"] == variant) & (ref["method"] == "adaptive POILC") & (ref["qd_scale"] == s)].iloc[0]
            assert ada[f"final_ratio_qd_{s:g}"] == pytest.approx(r["final_ratio"], rel=1e-9)
        r = ref[(ref["variant"] == variant) & (ref["method"] == "adaptive POILC") & (ref["qd_scale"] == 1)].iloc[0]
        assert ada["trials_to_1e-3"] == r["trials_to_0.001"]


def test_verdict_grid_summaries_read_the_committed_tables(grid):
    from supercav.studies import sweep_report as sr

    s = sr.verdict_grid_summary(grid)
    assert len(s) == 2 * 3 * (1 + 4 + 4)
    # claim C6 (||e_2|| < ||e_0||) and no rise on the whole grid; C5's order only on the P_0 = 0 rows
    assert set(s["e2_below_e0"]) == {"all w"} and set(s["rises"]) == {"none"}
    assert set(s.loc[s["method"] != "adaptive POILC (P0 = 0)", "qd_order_c5"]) == {""}
    peers = sr.verdict_grid_peers_summary(sr.read_results(SWEEPS, "verdict_grid_peers"))
    assert len(peers) == 2 * 9 and set(peers["indefinite"]) <= {"all horizons", "none", "some"}
    shift = sr.verdict_grid_shift_summary(sr.read_results(SWEEPS, "verdict_grid_shift"))
    assert shift["runs"].sum() == 2 * 3 * 15 * 4 * 8
    fig = sr.verdict_grid_figure(grid)
    assert len(fig.axes) == 6
