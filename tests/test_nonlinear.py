"""The nonlinear sampled-data trial plant (supercav.vehicle.nonlinear) and the methods run on it."""

import dataclasses

import numpy as np
import pytest

from supercav.ilc.constrained import ConstrainedNormOptimalILC
from supercav.ilc.peers import GradientILC, ModelFreeGradientILC, NormOptimalILC, QFilteredILC, ArimotoPType
from supercav.ilc.trials import TrialDivergenceError, TrialPlant, run_trials, run_trials_batch
from supercav.ilc.lifted import ILCProblem, LiftedPlant
from supercav.vehicle.model import state_derivative
from supercav.paths import repo_root
from supercav.vehicle.nonlinear import (
    InputLimits, LTVRelinearization, NonlinearLoopPlant, ltv_lifted_model, reference_solve_ivp,
    rhs_coefficients, rhs_held, simulate_loop, yaw_lifted_plant, yaw_state_derivative,
    YAW_STATE_MAP,
)
from supercav.vehicle.params import load_scenario, load_vehicle
from supercav.vehicle.scenario import build_vehicle_ilc

ROOT = repo_root()


@pytest.fixture(scope="module")
def scenario():
    return load_scenario(ROOT / "data/scenarios/default.toml")


@pytest.fixture(scope="module")
def vehicle(scenario):
    return load_vehicle(scenario.vehicle_path(ROOT))


@pytest.fixture(scope="module")
def setup(vehicle, scenario):
    return build_vehicle_ilc(vehicle, "consistent", scenario)


def _probe_input(N, scale=0.005):
    t = np.linspace(0.0, 1.0, N)
    return scale * np.sin(2 * np.pi * 3 * t) * np.exp(-((t - 0.4) / 0.2) ** 2)


def test_rhs_matches_state_derivative(vehicle):
    """The Horner right-hand side is eqs. (5)-(6) as model.state_derivative computes them."""
    c = rhs_coefficients(vehicle)
    rng = np.random.default_rng(1)
    for _ in range(50):
        a, q, dc, df = rng.uniform(-0.3, 0.3, 4) * np.array([1.0, 3.0, 1.0, 1.0])
        ref = state_derivative(vehicle, (a, q), (dc, df))
        got = np.array(rhs_held(c, a, q, dc, df))
        assert np.allclose(got, ref, rtol=1e-12, atol=1e-12 * np.abs(ref).max())


def test_loop_matches_solve_ivp(setup):
    """Default RK4 substeps: q within 1e-8 rad/s of solve_ivp (DOP853, rtol 1e-10)."""
    u = _probe_input(setup.problem.N, 0.01)
    x0 = np.array([0.004, -0.01])
    ref = reference_solve_ivp(setup, u, x0=x0, rtol=1e-10)
    sim = simulate_loop(setup, u, x0)
    assert np.max(np.abs(sim["x"][0, :, 1] - ref[:, 1])) < 1e-8
    assert np.max(np.abs(sim["x"][0, :, 0] - ref[:, 0])) < 1e-8
    assert np.max(np.abs(ref[:, 1])) > 0.1  # a real manoeuvre, not a trivially small one


def test_batched_equals_single(setup):
    """The numpy batch loop and the single-run float loop are the same arithmetic."""
    N = setup.problem.N
    U = np.vstack([_probe_input(N, s) for s in (0.0, 0.01, 0.03)])
    X0 = np.array([[0.0, 0.0], [0.003, 0.01], [-0.002, 0.02]])
    lim = InputLimits(delta_c_max=0.02, rate_max=0.4)
    batch = simulate_loop(setup, U, X0, limits=lim)
    for i in range(3):
        one = simulate_loop(setup, U[i], X0[i], limits=lim)
        assert np.allclose(one["x"][0], batch["x"][i], rtol=0, atol=1e-13)
        assert np.array_equal(one["saturated"][0], batch["saturated"][i])


def test_second_order_approach_to_lifted_consistent(vehicle, scenario):
    """Small commands: the nonlinear loop approaches the lifted consistent model.

    The model is odd about the zero trim (every term of eqs. (19)-(22), (7) has odd degree
    in (alpha, q, delta_c, delta_f)), so the deviation from the linear prediction is cubic in
    the amplitude: relative to the response it is second order (log-log slope 2), in absolute
    terms third order (slope 3).
    """
    amps = np.array([0.0125, 0.025, 0.05, 0.1])
    dev, rel = [], []
    for a in amps:
        sc = dataclasses.replace(scenario, command={**scenario.command, "amplitude": float(a)})
        s = build_vehicle_ilc(vehicle, "consistent", sc)
        u = _probe_input(s.problem.N, 0.2 * a)
        e_nl = NonlinearLoopPlant(s).error(u)
        e_lin = s.problem.error(u)
        dev.append(np.linalg.norm(e_nl - e_lin))
        rel.append(dev[-1] / np.linalg.norm(s.problem.r - e_lin))
    slope_rel = np.polyfit(np.log(amps), np.log(rel), 1)[0]
    slope_abs = np.polyfit(np.log(amps), np.log(dev), 1)[0]
    assert abs(slope_rel - 2.0) < 0.2, slope_rel
    assert abs(slope_abs - 3.0) < 0.2, slope_abs


def test_protocol_and_batch_plant(setup):
    plant = NonlinearLoopPlant(setup)
    assert isinstance(plant, TrialPlant) and isinstance(setup.problem, TrialPlant)
    U = np.vstack([_probe_input(setup.problem.N, s) for s in (0.0, 0.01)])
    E = plant.error_batch(U, [0, 1])
    assert np.allclose(E[1], plant.error(U[1]), atol=1e-13)
    assert np.allclose(setup.problem.error_batch(U), np.vstack([setup.problem.error(u) for u in U]))


def test_noise_and_initial_condition_draws_are_seeded(setup):
    N = setup.problem.N
    mk = lambda seed: NonlinearLoopPlant(setup, noise_sigma=[1e-3, 1e-2], x0_sigma=(0.002, 0.005),
                                         seed=seed)
    a, b, c = mk(3), mk(3), mk(4)
    Ea = a.error_batch(np.zeros((2, N)), [0, 1])
    assert np.array_equal(Ea, b.error_batch(np.zeros((2, N)), [0, 1]))
    assert not np.allclose(Ea, c.error_batch(np.zeros((2, N)), [0, 1]))
    clean = NonlinearLoopPlant(setup).error(np.zeros(N))
    assert 0.5e-2 * np.sqrt(N) < np.linalg.norm(Ea[1] - clean) < 2e-2 * np.sqrt(N) + 1.0
    # a fresh draw each experiment
    assert not np.array_equal(a.error_batch(np.zeros((2, N)), [0, 1]), Ea)


def test_saturation_in_plant(setup):
    lim = InputLimits(delta_c_max=0.01, rate_max=0.3)
    u = _probe_input(setup.problem.N, 0.05)
    sim = simulate_loop(setup, u, limits=lim)
    dc = sim["delta_c"][0]
    assert np.max(np.abs(dc)) <= 0.01 + 1e-15
    assert np.max(np.abs(np.diff(np.concatenate([[0.0], dc])))) <= 0.3 * setup.dt + 1e-15
    assert 0 < sim["saturated"].mean() < 1
    with pytest.raises(ValueError, match="delta_c_max"):
        InputLimits(delta_c_max=0.0)
    with pytest.raises(ValueError, match="rate_max"):
        InputLimits(rate_max=-1.0)


def test_divergence_named_and_recorded(vehicle, scenario):
    """The paper variant's fin LQR does not stabilise the nonlinear vehicle: trial 0 exits."""
    s = build_vehicle_ilc(vehicle, "paper", scenario)
    plant = NonlinearLoopPlant(s, alpha_bound=0.35)
    with pytest.raises(TrialDivergenceError, match=r"trial 0 .*alpha"):
        run_trials(NormOptimalILC(r_weight=1e-4), plant, 3)
    res = run_trials(NormOptimalILC(r_weight=1e-4), plant, 3, stop_on_divergence=False)
    assert res.diverged_at == 0 and len(res.table) == 1
    assert np.all(np.isfinite(res.table["error_norm"]))


def test_ltv_model_at_trim_is_the_lti_model(setup):
    """Along the trim trajectory (no command, no input) the LTV model is the LTI H."""
    M = setup.r_full.size - 1
    tp = NonlinearLoopPlant(setup).trim
    traj = {"x": np.tile(tp.x, (M + 1, 1)), "delta_c": np.full(M, tp.delta_c),
            "delta_f": np.full(M, tp.delta_f)}
    H = ltv_lifted_model(setup, traj).dense()
    assert np.allclose(H, setup.H.dense(), rtol=0, atol=1e-10 * np.abs(setup.H.dense()).max())


def test_ltv_model_predicts_perturbations_better(setup):
    """Along a real trajectory, the re-linearised model predicts a small input change of
    the nonlinear loop to second order in the change, better than the trim model."""
    plant = NonlinearLoopPlant(setup)
    N = setup.problem.N
    u = _probe_input(N, 0.02)
    e = plant.error(u)
    H_ltv = ltv_lifted_model(setup, plant.last_info[0]["trajectory"]).dense()
    resid_ltv, resid_lti = [], []
    for eps in (1e-3, 5e-4):
        du = eps * np.cos(np.linspace(0, 9, N))
        de = plant.error(u + du) - e
        resid_ltv.append(np.linalg.norm(de + H_ltv @ du))
        resid_lti.append(np.linalg.norm(de + setup.H.dense() @ du))
    assert resid_ltv[0] < 0.2 * resid_lti[0]
    # the ZOH-frozen linearisation is first order in dt; the residual still falls with eps
    assert resid_ltv[1] < 0.6 * resid_ltv[0]


def test_relinearization_interval_validated(setup):
    with pytest.raises(ValueError, match="relinearize_every"):
        LTVRelinearization(setup, every=0)


def test_model_free_gradient_equals_gradient_on_lti_plant(setup):
    """The time-reversed probe measures H^T e exactly on a lifted LTI plant."""
    beta = 1.0 / setup.H.norm2() ** 2
    a = run_trials(ModelFreeGradientILC(beta=beta, gamma=0.7), setup.problem, 5)
    b = run_trials(GradientILC(beta=beta), setup.problem, 5)
    assert np.allclose(a.u, b.u, rtol=0, atol=1e-12)
    assert a.experiments.tolist() == [1, 3, 5, 7, 9, 11]


def test_constrained_norm_optimal(setup):
    H = setup.H
    e = setup.problem.error(np.zeros(H.N))
    wide = ConstrainedNormOptimalILC(1e-4, lower=-10.0, upper=10.0)
    plain = NormOptimalILC(r_weight=1e-4)
    wide.reset(H)
    plain.reset(H)
    assert np.allclose(wide.update(np.zeros(H.N), e)[0], plain.update(np.zeros(H.N), e)[0],
                       atol=1e-9)
    u_free = plain.update(np.zeros(H.N), e)[0]
    b = 0.5 * np.max(np.abs(u_free))  # a box that binds
    box = ConstrainedNormOptimalILC(1e-4, lower=-b, upper=b)
    box.reset(H)
    u1, info = box.update(np.zeros(H.N), e)
    assert np.all(np.abs(u1) <= b * (1 + 1e-12)) and info["box_active_fraction"] > 0
    # KKT: zero gradient off the bounds, pointing out of the box where a bound is active
    Hd = H.dense()
    g = Hd.T @ (Hd @ u1 - e) + 1e-4 * u1
    tol = 1e-9 * b
    free = np.abs(np.abs(u1) - b) > tol
    assert np.max(np.abs(g[free])) < 1e-6 * np.max(np.abs(g))
    assert np.all(g[u1 >= b - tol] <= 1e-12) and np.all(g[u1 <= -b + tol] >= -1e-12)


def test_q_filter_is_zero_phase_and_validated(setup):
    alg = QFilteredILC(ArimotoPType(1.0), cutoff_hz=5.0, dt=setup.dt)
    alg.reset(setup.H)
    N = setup.H.N
    t = np.arange(N) * setup.dt
    slow = np.sin(2 * np.pi * 0.5 * t) * np.hanning(N)
    fast = 0.1 * np.sin(2 * np.pi * 40.0 * t) * np.hanning(N)
    u, _ = alg.update(np.zeros(N), slow + fast)
    assert np.max(np.abs(u - slow)) < 0.02  # no lag on the slow part, the fast part gone
    with pytest.raises(ValueError, match="cutoff_hz"):
        QFilteredILC(ArimotoPType(1.0), cutoff_hz=50.0, dt=0.01)


def test_batch_runs_equal_single_runs(setup):
    """run_trials_batch on the noisy nonlinear plant gives each run's single-run result."""
    plant = lambda: NonlinearLoopPlant(setup, noise_sigma=[1e-3, 1e-2], seed=5)
    mk = lambda: [NormOptimalILC(r_weight=1e-3), NormOptimalILC(r_weight=1e-3)]
    batch = run_trials_batch(mk(), plant(), 4)
    p = plant()
    for m, res in enumerate(batch):
        single = run_trials_batch([mk()[0]], p, 4, members=[m])[0]
        assert np.allclose(single.e, res.e, rtol=0, atol=1e-12)


def test_yaw_lifted_plant_is_pitch_up_to_sign_map(setup, vehicle):
    """Axisymmetric, gravity-free: the yaw-channel H equals the pitch one (the sign map
    alpha = beta, q = -r, delta -> -delta flips both the input and the output)."""
    H_yaw, K_yaw = yaw_lifted_plant(setup)
    assert np.allclose(H_yaw.dense(), setup.H.dense(), rtol=0, atol=1e-10 * np.abs(setup.H.dense()).max())
    assert np.allclose(K_yaw, -setup.fin.K @ YAW_STATE_MAP, atol=1e-10)
    x, u = np.array([0.05, -0.2]), np.array([0.01, -0.02])
    assert np.allclose(yaw_state_derivative(vehicle, x, u),
                       YAW_STATE_MAP @ state_derivative(vehicle, YAW_STATE_MAP @ x, -u))
