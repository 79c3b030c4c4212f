"""Tests of supercav.studies.section3: the helpers of notebooks 02 (ILC channel) and 03 (GI solver)."""

import types

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
import pandas as pd  # noqa: E402
import pytest  # noqa: E402

from supercav.report import plots  # noqa: E402
from supercav.ilc.stall import run_stall  # noqa: E402
from supercav.studies import section3 as s3  # noqa: E402
from supercav.ilc.gi import exact_lyapunov_solution, gi_lyapunov_bound, solve_ax_xtb_kron  # noqa: E402
from supercav.ilc.peers import GradientILC, ModelInverseILC  # noqa: E402
from supercav.ilc.poilc import ClassicalPOILC  # noqa: E402
from supercav.ilc.trials import run_trials  # noqa: E402
from supercav.ilc.lifted import ILCProblem, LiftedPlant  # noqa: E402
from supercav.vehicle.scenario import definiteness  # noqa: E402

ILC = {"w": 1e-4, "qd": -1.0, "mu_fraction": 0.9, "p0": "zero"}


def toeplitz_plant(N=30):
    """Lower-triangular Toeplitz plant, h_l = -1, h_{l+k} = 0.5 * 0.7^k: indefinite H + H^T for N >= 20."""
    k = np.arange(N)
    h = np.concatenate([[0.0], np.where(k == 0, -1.0, 0.5 * 0.7 ** k)])
    return LiftedPlant.from_markov(h, N=N, l=1)


def small_setup(N=30, seed=0):
    plant = toeplitz_plant(N)
    rng = np.random.default_rng(seed)
    r = np.sin(np.linspace(0, np.pi, N)) + 0.1 * rng.standard_normal(N)
    prob = ILCProblem(plant, r=r, d=np.zeros(N), l=1, dt=0.01)
    return types.SimpleNamespace(H=plant, problem=prob, dt=0.01,
                                 settings={"q_pitch_rate": 0.5, "dt": 0.01})


@pytest.fixture(autouse=True)
def _close_figures():
    yield
    plt.close("all")


# --------------------------------------------------------------------------- notebook 02
def test_cosine():
    assert s3.cosine([1.0, 0.0], [3.0, 0.0]) == pytest.approx(1.0)
    assert s3.cosine([1.0, 0.0], [0.0, 2.0]) == pytest.approx(0.0)
    assert s3.cosine([1.0, 1.0], [-1.0, -1.0]) == pytest.approx(-1.0)
    assert np.isnan(s3.cosine([0.0, 0.0], [1.0, 0.0]))


def test_toeplitz_fixture_is_indefinite():
    assert definiteness(toeplitz_plant())["verdict"] == "indefinite"


def test_definiteness_rows():
    setups = {("a", "x"): small_setup(), ("b", "y"): types.SimpleNamespace(
        H=LiftedPlant.from_dense(-np.eye(4)), settings={"q_pitch_rate": 1.0, "dt": 0.02})}
    df = s3.definiteness_rows(setups, definiteness)
    assert list(df["variant"]) == ["a", "b"]
    assert df.loc[1, "verdict"] == "negative definite" and df.loc[1, "n_negative"] == 4
    assert df.loc[1, "eig_min"] == pytest.approx(-2.0) and df.loc[1, "eig_max"] == pytest.approx(-2.0)
    assert df.loc[0, "n_positive"] >= 1


def test_mark_chosen_and_describe_map():
    df = pd.DataFrame({
        "variant": ["p"] * 4 + ["c"] * 4,
        "q_pitch_rate": [0.01, 0.01, 1.0, 1.0] * 2,
        "dt_s": [0.01, 0.02] * 4,
        "eig_max": [1.0, 0.5, -1.0, -2.0, -3.0, -3.0, -4.0, -4.0],
        "n_positive": [1, 1, 0, 0, 0, 0, 0, 0],
    })
    m = s3.mark_chosen(df, 0.01, 0.01)
    assert m["chosen"].sum() == 2 and "chosen" not in df
    summ = s3.describe_map(df).set_index("variant")
    assert summ.loc["p", "indefinite_points"] == 2
    assert summ.loc["p", "largest_q_indefinite"] == 0.01
    assert summ.loc["p", "smallest_q_definite_at_all_dt"] == 1.0
    assert np.isnan(summ.loc["c", "largest_q_indefinite"])
    assert summ.loc["c", "max_eig_over_grid"] == -3.0


def test_definiteness_vs_horizon_interlacing(vehicle):
    """Shorter trials give leading principal submatrices: eig_max is non-decreasing in N."""
    from supercav.vehicle.params import load_scenario
    from supercav.studies.notebook_params import repo_root
    from supercav.vehicle.scenario import build_vehicle_ilc

    scenario = load_scenario(repo_root() / "data/scenarios/default.toml")
    hz = s3.definiteness_vs_horizon(lambda v, **kw: build_vehicle_ilc(vehicle, v, scenario, **kw),
                                    definiteness, ["paper"], [0.5, 1.0, 2.0, 3.0])
    assert list(hz["N"]) == [50, 100, 200, 300]
    assert np.all(np.diff(hz["eig_max"]) >= -1e-9)
    assert np.all(np.diff(hz["eig_min"]) <= 1e-9)
    # the printed model's default design: definite for short trials, indefinite at 3 s
    assert hz["n_positive"].iloc[0] == 0 and hz["n_positive"].iloc[-1] >= 1


def test_arimoto_gain_spectrum():
    H = toeplitz_plant().dense()
    for frac in (0.3, 0.5, 1.5):
        g = s3.arimoto_gain(H, frac)
        M = np.eye(H.shape[0]) - g * H
        assert np.allclose(np.triu(M, 1), 0.0)
        assert np.allclose(np.diag(M), 1.0 - frac)


def test_arimoto_gain_converges_on_problem():
    setup = small_setup()
    from supercav.ilc.peers import ArimotoPType
    res = run_trials(ArimotoPType(s3.arimoto_gain(setup.H, 0.5)), setup.problem, 200,
                     stop_on_divergence=False)
    assert res.error_norms[-1] < 1e-8 * res.error_norms[0]


@pytest.mark.parametrize("H, frac, match", [
    ([[1.0, 1.0], [0.0, 1.0]], 0.5, "lower-triangular"),
    ([[1.0, 0.0], [0.0, 2.0]], 0.5, "constant"),
    ([[0.0, 0.0], [1.0, 0.0]], 0.5, "non-zero"),
    ([[1.0, 0.0], [1.0, 1.0]], 2.0, "fraction"),
])
def test_arimoto_gain_rejects(H, frac, match):
    with pytest.raises(ValueError, match=match):
        s3.arimoto_gain(H, frac)


def test_sym_rayleigh_formula_and_bounds():
    rng = np.random.default_rng(1)
    H = rng.standard_normal((6, 6))
    E = rng.standard_normal((20, 6))
    got = s3.sym_rayleigh(H, E)
    want = [e @ (H + H.T) @ e / (e @ e) for e in E]
    assert np.allclose(got, want)
    ev = np.linalg.eigvalsh(H + H.T)
    assert np.all(got >= ev[0] - 1e-12) and np.all(got <= ev[-1] + 1e-12)
    assert np.isnan(s3.sym_rayleigh(H, np.zeros((1, 6)))[0])


def test_rayleigh_by_error_trial_matches_direct():
    setup = small_setup()
    res = run_trials(ClassicalPOILC(w=1e-4), setup.problem, 40)
    trials, col = s3.rayleigh_by_error_trial(res)
    assert list(trials) == list(range(40))
    assert np.allclose(col, s3.sym_rayleigh(setup.H, res.e[:-1]), rtol=1e-10, atol=1e-12)
    with pytest.raises(ValueError, match="sym_rayleigh"):
        s3.rayleigh_by_error_trial(run_trials(GradientILC(), setup.problem, 2))


def test_classical_poilc_stalls_where_rayleigh_vanishes():
    setup = small_setup()
    res = run_trials(ClassicalPOILC(w=1e-4), setup.problem, 400)
    _, col = s3.rayleigh_by_error_trial(res)
    assert res.error_norms[-1] > 0.5 * res.error_norms[0]  # ends high (H + H^T indefinite) ...
    assert run_stall(res, setup.H).stalled  # ... at a fixed point (supercav.ilc.stall)
    assert abs(col[-1]) < 1e-9 * np.abs(col).max()


def test_worst_ratio_above_floor():
    assert s3.worst_ratio_above_floor([1.0, 0.5, 1e-16, 2e-16]) == 0.5
    assert s3.worst_ratio_above_floor([1.0, 2.0, 1.0]) == 2.0
    assert np.isnan(s3.worst_ratio_above_floor([1.0]))


def test_comparison_methods_and_table():
    setup = small_setup()
    methods = s3.comparison_methods(setup, ILC, arimoto_fraction=0.5, norm_optimal_r=1.0)
    names = [m.name for m in methods]
    assert names[0] == "classical POILC" and names[1] == "adaptive POILC" and len(set(names)) == 8  # 3 gradient steps
    runs = s3.run_comparison(methods, setup.problem, 30)
    table = s3.comparison_table(runs, setup.dt, {"variant": "toy"})
    assert len(table) == 8 and (table["variant"] == "toy").all()
    assert (table["trials_run"] == 30).all()
    by = table.set_index("method")
    # monotone on the exact model: POILC (cost identity), gradient, norm-optimal, model inverse
    for name in ("classical POILC", "adaptive POILC", "gradient (1/||H||^2)", "gradient (1.9/||H||^2)",
                 "gradient (exact line search)", "norm-optimal (r=1)", "model inverse"):
        assert by.loc[name, "monotone"], name
    # rounding level: the model inverse's e_1 is written as the bound 1e-13 ||e_0|| (e_1_below)
    assert np.isnan(by.loc["model inverse", "e_1"])
    assert by.loc["model inverse", "e_1_below"] == pytest.approx(1e-13 * by.loc["model inverse", "e_0"])
    assert np.isfinite(by.loc["classical POILC", "final_sym_rayleigh"])
    assert np.isnan(by.loc["model inverse", "final_sym_rayleigh"])


# --------------------------------------------------------------------------- notebook 03
def test_random_skew_and_well_conditioned():
    rng = np.random.default_rng(2)
    S = s3.random_skew(7, rng)
    assert np.allclose(S, -S.T)
    H = s3.random_well_conditioned(20, rng)
    assert np.linalg.cond(H) < 20


def test_min_norm_certificate():
    rng = np.random.default_rng(3)
    N = 6
    H = s3.random_well_conditioned(N, rng)
    G = rng.standard_normal((N, N))
    Qd = -(G @ G.T + np.eye(N))
    P_min = solve_ax_xtb_kron(H, H.T, Qd)
    assert s3.min_norm_certificate(H, P_min) < 1e-10
    P_other = exact_lyapunov_solution(H, Qd) + np.linalg.solve(H, s3.random_skew(N, rng))
    assert s3.min_norm_certificate(H, P_other) > 1e-3
    assert s3.min_norm_certificate(H, np.zeros((N, N))) == 0.0
    # Qd = q I: P_exact is the minimum-norm solution
    assert s3.min_norm_certificate(H, exact_lyapunov_solution(H, -1.0)) < 1e-12


def test_mu_sweep_converges_inside_bound_and_diverges_past_it():
    H = toeplitz_plant(20).dense()
    table, hist = s3.mu_sweep(H, -1.0, [0.5, 0.9, 1.5], max_iter=20000, tol=1e-8)
    t = table.set_index("mu_fraction")
    assert t.loc[0.5, "converged"] and t.loc[0.9, "converged"]
    assert t.loc[0.5, "residual_monotone"] and t.loc[0.9, "residual_monotone"]
    assert t.loc[0.9, "iterations"] < t.loc[0.5, "iterations"]
    assert t.loc[0.5, "final_relative_residual"] <= 1e-8
    assert t.loc[1.5, "diverged"] and not t.loc[1.5, "converged"] and np.isnan(t.loc[1.5, "iterations"])
    assert t.loc[0.5, "mu"] == pytest.approx(0.5 * gi_lyapunov_bound(H))
    assert set(hist) == {0.5, 0.9, 1.5} and hist[0.5][0] == pytest.approx(np.sqrt(20))


def _values(rows):
    return {r["check"]: r["value"] for r in rows}


def test_lyapunov_exact_checks_scalar_qd():
    rng = np.random.default_rng(4)
    H = toeplitz_plant(15).dense()
    rows, P_gi = s3.lyapunov_exact_checks(H, -1.0, rng, tol=1e-12)
    v = _values(rows)
    assert v["relative residual of P_exact = 0.5 H^-1 Qd"] < 1e-13
    assert v["||P_gi - P_exact||_F / ||P_exact||_F"] < 1e-9
    assert v["min-norm certificate of P_gi: asym(H^-T P_gi)"] < 1e-10
    assert v["relative residual of P_exact + H^-1 S (random skew S)"] < 1e-12
    assert np.allclose(H @ P_gi + P_gi.T @ H.T, -np.eye(15), atol=1e-10)


def test_small_case_checks():
    rows = s3.small_case_checks(6, np.random.default_rng(5))
    v = _values(rows)
    assert v["rank of the Kronecker matrix K (N^2 x N^2)"] == 21
    assert v["||P_gi - P_min||_F / ||P_min||_F"] < 1e-9
    assert v["||P_exact - P_min||_F / ||P_min||_F"] > 1e-3
    assert v["||P_exact||_F / ||P_min||_F"] >= 1.0


@pytest.mark.parametrize("n, m, full", [(5, 5, True), (3, 5, False)])
def test_general_form_checks(n, m, full):
    v = _values(s3.general_form_checks(n, m, np.random.default_rng(6)))
    assert (v["rank of K / number of unknowns m n"] == 1.0) is full
    assert v["relative residual of GI (mu = 0.9 x bound (55))"] <= 1e-12
    assert v["||X_gi - X_kron||_F / ||X_kron||_F"] < 1e-9


def test_bound_identity():
    v = _values(s3.bound_identity(toeplitz_plant(12)))
    assert v["|(55) - (56)| / (56)"] < 1e-14


def test_p0_gi_comparison():
    H = toeplitz_plant(15).dense()
    rows, hist = s3.p0_gi_comparison(H, -1.0, tol=1e-10)
    assert rows["zero"]["gi_limit_dist_from_min_norm"] == 0.0
    assert rows["zero"]["gi_limit_min_norm_certificate"] < 1e-8
    assert rows["identity"]["gi_limit_dist_from_min_norm"] > 1e-3  # another solution
    assert rows["identity"]["gi_final_relative_residual"] <= 1e-10
    assert hist["identity"][0] > hist["zero"][0]


def test_first_update_diagnostics():
    setup = small_setup()
    rows, runs = s3.first_update_diagnostics(setup, ILC, 10)
    assert set(rows) == {"zero", "identity", "classical"}
    # P0 = 0: P_1 = mu H^T Qd, so u_1 is parallel to the gradient step H^T e_0 (sign of Qd)
    assert abs(rows["zero"]["cos(u_1, gradient u_1)"]) == pytest.approx(1.0, abs=1e-12)
    assert rows["classical"]["cos(u_1, classical u_1)"] == pytest.approx(1.0)
    mu = 0.9 * gi_lyapunov_bound(setup.H.dense())
    assert rows["zero"]["||P_1 - P_0||_2"] == pytest.approx(mu * np.linalg.norm(setup.H.dense(), 2))
    for r in runs.values():
        assert np.all(np.diff(r.error_norms) <= 1e-12 * r.error_norms[0])


def test_figures_return_figures():
    ev = {"a": np.array([-2.0, -1.0, 0.5]), "b": np.array([-3.0, -2.0, -1.0])}
    assert isinstance(plots.eigenvalue_figure(ev, "t", n_top=2), plt.Figure)
    series = [{"trial": np.arange(3), "value": np.array([-1.0, -0.1, -1e-3]), "label": "x"}]
    assert isinstance(plots.rayleigh_figure(series, "t"), plt.Figure)
    hist = {0.5: np.array([1.0, 0.1]), 1.5: np.array([1.0, 10.0])}
    assert isinstance(plots.gi_residual_figure(hist, 1.0, "t"), plt.Figure)
    setup = small_setup()
    runs = {"zero": run_trials(ModelInverseILC(), setup.problem, 2)}
    assert isinstance(plots.p0_effect_figure({"zero": np.array([1.0, 0.1])}, 1.0, runs, "t"), plt.Figure)
