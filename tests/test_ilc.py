"""Tests of the ILC update laws (supercav.ilc.poilc, .peers, .constrained) and the runner (.trials)."""

import control
import numpy as np
import pytest

from supercav.ilc.gi import gi_lyapunov_bound, gi_lyapunov_step
from supercav.ilc.stall import run_stall
from supercav.ilc.peers import ArimotoPType, GradientILC, ModelInverseILC, NormOptimalILC
from supercav.ilc.poilc import AdaptivePOILC, ClassicalPOILC
from supercav.ilc.trials import TABLE_COLUMNS, TrialDivergenceError, run_trials
from supercav.ilc.lifted import ILCProblem, LiftedPlant


# ---------------------------------------------------------------------------
# test plants
# ---------------------------------------------------------------------------
def definite_plant(rng, N):
    """Toeplitz plant with a dominant diagonal: H + H^T positive definite."""
    h = np.zeros(N + 1)
    h[1] = 1.0
    h[2:] = 0.2 * rng.standard_normal(N - 1) * 0.5 ** np.arange(N - 1)
    plant = LiftedPlant.from_markov(h, N)
    assert np.linalg.eigvalsh(plant.dense() + plant.dense().T).min() > 0
    return plant


def nmp_plant(N, zero=1.1):
    """Non-minimum-phase plant (z - zero)/((z - 0.6)(z - 0.3)): H + H^T indefinite."""
    G = control.tf([1.0, -zero], np.polymul([1.0, -0.6], [1.0, -0.3]), 1.0)
    return LiftedPlant.from_system(G, N)


def oscillatory_plant(rng, N):
    """Oscillatory impulse response (randomly perturbed): H + H^T indefinite, cond(H) ~ 1e2."""
    k = np.arange(N)
    h = np.concatenate([[0.0], 0.8**k * np.cos(0.9 * k + 0.8) * (1 + 0.05 * rng.standard_normal(N))])
    return LiftedPlant.from_markov(h, N)


def is_indefinite(plant):
    """True when H + H^T has eigenvalues of both signs."""
    ev = np.linalg.eigvalsh(plant.dense() + plant.dense().T)
    return ev.min() < 0 < ev.max()


def problem(plant, rng=None):
    N = plant.N
    r = np.sin(np.linspace(0, 2 * np.pi, N)) if rng is None else rng.standard_normal(N)
    return ILCProblem(plant, r=r, d=np.zeros(N), l=plant.l or 0)


def plants(seed, N=25):
    rng = np.random.default_rng(seed)
    out = {
        "definite": definite_plant(rng, N),
        "nmp": nmp_plant(N),
        "oscillatory": oscillatory_plant(rng, N),
    }
    assert is_indefinite(out["nmp"]) and is_indefinite(out["oscillatory"])
    return out


def rel(a, b):
    return abs(a - b) / max(abs(b), 1e-300)


# ---------------------------------------------------------------------------
# POILC cost identity (eqs. 43-47, 50-51)
# ---------------------------------------------------------------------------
@pytest.mark.parametrize("seed", range(3))
@pytest.mark.parametrize("kind", ["definite", "nmp", "oscillatory"])
@pytest.mark.parametrize("w", [1e-3, 1.0])
def test_poilc_cost_identity(seed, kind, w):
    rng = np.random.default_rng(seed)
    plant = plants(seed)[kind]
    H = plant.dense()
    alg = ClassicalPOILC(w)
    alg.reset(plant)
    e = rng.standard_normal(plant.N)
    u = rng.standard_normal(plant.N)
    u_next, info = alg.update(u, e)
    e_next = e - H @ (u_next - u)  # exact model: e_{j+1} = (I - alpha H) e_j, eq. (45)
    He = H @ e
    lhs = e_next @ e_next + w * info["alpha"] ** 2
    rhs = e @ e - (e @ He) ** 2 / (w + He @ He)  # eq. (47)
    assert rel(lhs, rhs) <= 1e-12
    assert rel(info["cost_predicted"], rhs) <= 1e-12
    np.testing.assert_allclose(e_next, (np.eye(plant.N) - info["alpha"] * H) @ e, atol=1e-12)


@pytest.mark.parametrize("seed", range(3))
@pytest.mark.parametrize("kind", ["definite", "nmp", "oscillatory"])
@pytest.mark.parametrize("lyapunov", ["gi_step", "exact"])
def test_adaptive_cost_identity(seed, kind, lyapunov):
    rng = np.random.default_rng(seed)
    plant = plants(seed)[kind]
    H = plant.dense()
    w = 0.1
    N = plant.N
    alg = AdaptivePOILC(w, Qd=-1.0, P0=rng.standard_normal((N, N)), lyapunov=lyapunov, implementation="literal")
    alg.reset(plant)
    e = rng.standard_normal(N)
    u = rng.standard_normal(N)
    u_next, info = alg.update(u, e)
    HP = H @ alg.P  # P_{j+1} used by this update
    e_next = e - H @ (u_next - u)  # eq. (49)
    HPe = HP @ e
    lhs = e_next @ e_next + w * info["alpha"] ** 2
    rhs = e @ e - (e @ HPe) ** 2 / (w + HPe @ HPe)  # eq. (51)
    assert rel(lhs, rhs) <= 1e-12
    assert rel(info["cost_predicted"], rhs) <= 1e-12
    Qd = -np.eye(N)
    assert rel(info["lyapunov_residual"], np.linalg.norm(HP + HP.T - Qd)) <= 1e-12


@pytest.mark.parametrize("implementation", ["literal", "auto"])
def test_runner_cost_actual_equals_predicted_on_exact_model(implementation):
    plant = nmp_plant(30)
    res = run_trials(AdaptivePOILC(1e-2, implementation=implementation), problem(plant), 20)
    t = res.table.iloc[1:]
    np.testing.assert_allclose(t["cost_actual"], t["cost_predicted"], rtol=1e-12)
    assert list(res.table.columns[: len(TABLE_COLUMNS)]) == list(TABLE_COLUMNS)
    assert np.isnan(res.table["alpha"].iloc[0]) and len(res.table) == 21
    assert res.u.shape == (21, 30) and res.e.shape == (21, 30)
    np.testing.assert_allclose(res.table["error_norm"], np.linalg.norm(res.e, axis=1))


# ---------------------------------------------------------------------------
# monotonicity
# ---------------------------------------------------------------------------
@pytest.mark.parametrize("seed", range(3))
@pytest.mark.parametrize("kind", ["definite", "nmp", "oscillatory"])
def test_error_norms_monotone_poilc_and_adaptive(seed, kind):
    rng = np.random.default_rng(100 + seed)
    plant = plants(seed)[kind]
    prob = problem(plant, rng)
    for alg in (ClassicalPOILC(1e-2), AdaptivePOILC(1e-2, implementation="literal"), AdaptivePOILC(1e-2),
                AdaptivePOILC(1e-2, P0="identity", implementation="literal"), AdaptivePOILC(1e-2, P0="identity"),
                AdaptivePOILC(1e-2, Qd=2.0, lyapunov="exact")):
        norms = run_trials(alg, prob, 60).error_norms
        assert np.all(np.diff(norms) <= 1e-12 * norms[0]), alg.name


# ---------------------------------------------------------------------------
# stall of classical POILC vs. convergence of the adaptive method
# ---------------------------------------------------------------------------
@pytest.mark.parametrize("implementation", ["literal", "auto"])
def test_classical_stalls_where_adaptive_converges(implementation):
    N, w, n_trials = 30, 1e-4, 400
    plant = nmp_plant(N, zero=1.1)
    assert is_indefinite(plant)
    prob = problem(plant)
    classical = run_trials(ClassicalPOILC(w), prob, n_trials)
    c = classical.error_norms
    # limit points of POILC satisfy e^T (H + H^T) e = 0 (Owens & Feng)
    e_end = classical.e[-1]
    H = plant.dense()
    assert abs(e_end @ (H + H.T) @ e_end) / (e_end @ e_end) < 1e-3
    assert c[-1] > 0.9 * c[0]  # well above zero ...
    stall = run_stall(classical, plant)  # ... at a fixed point (supercav.ilc.stall)
    assert stall.stalled and stall.error_norm > 0.9 * c[0]
    adaptive = run_trials(AdaptivePOILC(w, Qd=-1.0, implementation=implementation), prob, n_trials)  # 1 GI step/trial
    a = adaptive.error_norms
    assert a[-1] < 1e-2 * a[0]
    assert adaptive.table["lyapunov_residual"].iloc[-1] < adaptive.table["lyapunov_residual"].iloc[1]
    exact = run_trials(AdaptivePOILC(w, Qd=-1.0, lyapunov="exact"), prob, n_trials).error_norms
    assert exact[-1] < 1e-3 * exact[0]


def test_gi_step_mode_follows_pure_gi_step_and_p0_zero_convention():
    rng = np.random.default_rng(7)
    plant = nmp_plant(12)
    H = plant.dense()
    alg = AdaptivePOILC(0.1, Qd=-1.0, implementation="literal")  # alg.P: the dense path
    alg.reset(plant)
    mu = alg.mu
    assert mu == pytest.approx(0.9 * gi_lyapunov_bound(H))
    P = np.zeros((12, 12))
    u = np.zeros(12)
    for j in range(5):
        u, _ = alg.update(u, rng.standard_normal(12))
        P = gi_lyapunov_step(P, H, -np.eye(12), mu)
        if j == 0:  # P_1 = mu H^T Qd for P_0 = 0
            np.testing.assert_allclose(alg.P, -mu * H.T, atol=1e-14)
        np.testing.assert_allclose(alg.P, P, atol=1e-12)


def test_gi_solve_mode_and_qd_scale():
    plant = definite_plant(np.random.default_rng(3), 10)
    alg = AdaptivePOILC(1.0, Qd=-1.0, Qd_scale=2.0, lyapunov="gi_solve", gi_tol=1e-12)
    alg.reset(plant)
    assert alg.gi_result.converged
    np.testing.assert_allclose(alg.Qd, -2.0 * np.eye(10))
    _, info = alg.update(np.zeros(10), np.ones(10))
    assert info["lyapunov_residual"] <= 1e-10


# ---------------------------------------------------------------------------
# peers
# ---------------------------------------------------------------------------
@pytest.mark.parametrize("kind", ["definite", "nmp"])
def test_norm_optimal_error_recursion(kind):
    plant = plants(1)[kind]
    H = plant.dense()
    N = plant.N
    r = 0.5
    res = run_trials(NormOptimalILC(r_weight=r), problem(plant), 10)
    M = np.linalg.inv(np.eye(N) + H @ H.T / r)
    for j in range(10):
        np.testing.assert_allclose(res.e[j + 1], M @ res.e[j], rtol=0, atol=1e-10 * np.linalg.norm(res.e[0]))
    assert np.all(np.diff(res.error_norms) < 0)


def test_norm_optimal_general_form_reductions():
    plant = plants(2)["nmp"]
    H = plant.dense()
    prob = problem(plant)
    r = 0.3
    simple = run_trials(NormOptimalILC(r_weight=r), prob, 8)
    # rho = 0, lam = r: identical to the simple (Amann-Owens) form
    general = run_trials(NormOptimalILC(rho=0.0, lam=r), prob, 8)
    np.testing.assert_allclose(general.u, simple.u, atol=1e-10)
    # lam = 0, rho = r: u_1 = Tikhonov solution (r I + H^T H)^-1 H^T (r - d), then fixed
    tik = run_trials(NormOptimalILC(rho=r, lam=0.0), prob, 5)
    u_star = np.linalg.solve(r * np.eye(plant.N) + H.T @ H, H.T @ (prob.r - prob.d))
    for j in range(1, 6):
        np.testing.assert_allclose(tik.u[j], u_star, atol=1e-9)


def test_model_inverse_one_trial_and_singular_raises():
    plant = plants(0)["nmp"]
    res = run_trials(ModelInverseILC(gamma=1.0), problem(plant), 3)
    assert res.error_norms[1] <= 1e-10 * res.error_norms[0]
    singular = LiftedPlant.from_markov([0.0, 0.0, 1.0, 0.5], N=3, l=1)  # h_l = 0
    with pytest.raises(ValueError, match="condition number"):
        ModelInverseILC().reset(singular)
    # a dense non-triangular model uses an LU solve
    rng = np.random.default_rng(0)
    M = np.eye(4) + 0.1 * rng.standard_normal((4, 4))
    dense_prob = ILCProblem(LiftedPlant.from_dense(M), np.ones(4), np.zeros(4), 0)
    assert run_trials(ModelInverseILC(), dense_prob, 1).error_norms[1] < 1e-12


@pytest.mark.parametrize("kind", ["definite", "nmp", "oscillatory"])
def test_gradient_monotone_below_two_over_norm_squared(kind):
    plant = plants(4)[kind]
    s = plant.norm2()
    for beta in (None, 1.9 / s**2):
        alg = GradientILC(beta)
        norms = run_trials(alg, problem(plant), 50).error_norms
        assert np.all(np.diff(norms) <= 1e-12 * norms[0])
        assert norms[-1] < norms[0]
    alg = GradientILC()
    alg.reset(plant)
    assert alg.beta == pytest.approx(1 / s**2)


def test_arimoto_error_recursion():
    plant = plants(5)["definite"]
    H = plant.dense()
    gamma = 0.4
    res = run_trials(ArimotoPType(gamma), problem(plant), 5)
    for j in range(5):
        np.testing.assert_allclose(res.e[j + 1], res.e[j] - gamma * H @ res.e[j], atol=1e-12)
    assert res.table["cost_actual"].isna().all()


# ---------------------------------------------------------------------------
# runner
# ---------------------------------------------------------------------------
def test_runner_model_size_mismatch():
    prob = problem(nmp_plant(10))
    with pytest.raises(ValueError, match="N = 8.*N = 10"):
        run_trials(ClassicalPOILC(1.0), prob, 3, model=nmp_plant(8))


def test_runner_divergence_raises_and_records():
    prob = ILCProblem(LiftedPlant.from_dense(np.eye(4)), np.ones(4), np.zeros(4), 0)
    # e_{j+1} = (1 - gamma) e_j = 2 e_j; 2^20 > 1e6 first at trial 20
    with pytest.raises(TrialDivergenceError, match="trial 20"):
        run_trials(ArimotoPType(-1.0), prob, 50)
    res = run_trials(ArimotoPType(-1.0), prob, 50, stop_on_divergence=False)
    assert res.diverged_at == 20
    assert len(res.table) == 21 and res.u.shape == (21, 4)
    assert res.table["trial"].iloc[-1] == 20
    # non-finite errors are caught as well
    with pytest.raises(TrialDivergenceError, match="non-finite"):
        run_trials(ArimotoPType(-1e300), prob, 5, divergence_factor=1e308)


def test_runner_uses_model_not_plant():
    # the model is 10% off: cost prediction no longer exact, but the runner applies
    # u to the true plant and the update uses the model
    true_plant = nmp_plant(20)
    model = LiftedPlant.from_markov(np.concatenate([[0.0], 1.1 * true_plant.h_column]), 20)
    prob = problem(true_plant)
    res = run_trials(ModelInverseILC(), prob, 1, model=model)
    np.testing.assert_allclose(res.e[1], prob.error(np.linalg.solve(model.dense(), prob.r)), atol=1e-12)
    assert res.error_norms[1] == pytest.approx(res.error_norms[0] * (1 - 1 / 1.1), rel=1e-9)


def test_runner_bad_arguments():
    prob = problem(nmp_plant(5))
    with pytest.raises(ValueError, match="n_trials"):
        run_trials(ClassicalPOILC(1.0), prob, -1)
    with pytest.raises(ValueError, match=r"u0 must have shape \(5,\)"):
        run_trials(ClassicalPOILC(1.0), prob, 1, u0=np.zeros(3))


# ---------------------------------------------------------------------------
# bad settings
# ---------------------------------------------------------------------------
@pytest.mark.parametrize("w", [0.0, -1.0, np.nan])
def test_w_must_be_positive(w):
    with pytest.raises(ValueError, match="w must be a finite number > 0"):
        ClassicalPOILC(w)
    with pytest.raises(ValueError, match="w must be a finite number > 0"):
        AdaptivePOILC(w)


def test_qd_validation():
    with pytest.raises(ValueError, match="Qd must be symmetric"):
        AdaptivePOILC(1.0, Qd=np.array([[1.0, 0.5], [0.0, 1.0]]))
    with pytest.raises(ValueError, match="Qd must be sign-definite"):
        AdaptivePOILC(1.0, Qd=np.diag([1.0, -1.0]))
    with pytest.raises(ValueError, match="Qd must be sign-definite"):
        AdaptivePOILC(1.0, Qd=np.diag([1.0, 0.0]))
    with pytest.raises(ValueError, match="Qd must be sign-definite"):
        AdaptivePOILC(1.0, Qd=0.0)
    with pytest.raises(ValueError, match="square"):
        AdaptivePOILC(1.0, Qd=np.ones((2, 3)))
    alg = AdaptivePOILC(1.0, Qd=np.eye(3))
    with pytest.raises(ValueError, match=r"Qd must have shape \(5, 5\)"):
        alg.reset(nmp_plant(5))
    AdaptivePOILC(1.0, Qd=-np.diag([1.0, 2.0, 3.0])).reset(nmp_plant(3))  # negative definite is fine


def test_mu_outside_bound_raises_with_bound():
    plant = nmp_plant(10)
    bound = gi_lyapunov_bound(plant.dense())
    with pytest.raises(ValueError, match=f"{bound:.6g}".replace(".", r"\.")):
        AdaptivePOILC(1.0, mu=1.5 * bound).reset(plant)
    with pytest.raises(ValueError, match="mu must be a finite number > 0"):
        AdaptivePOILC(1.0, mu=-0.1)
    AdaptivePOILC(1.0, mu=1.5 * bound, allow_unstable_mu=True).reset(plant)  # allowed explicitly


def test_other_bad_settings():
    with pytest.raises(ValueError, match="lyapunov must be one of"):
        AdaptivePOILC(1.0, lyapunov="magic")
    with pytest.raises(ValueError, match="P0 must be one of"):
        AdaptivePOILC(1.0, P0="ones")
    with pytest.raises(ValueError, match="either r_weight"):
        NormOptimalILC(1.0, rho=1.0)
    with pytest.raises(ValueError, match="r_weight must be a finite number > 0"):
        NormOptimalILC(0.0)
    with pytest.raises(ValueError, match="beta must be a finite number > 0"):
        GradientILC(-1.0)
    with pytest.raises(ValueError, match="not positive definite"):
        NormOptimalILC(rho=1.0, lam=0.0).reset(LiftedPlant.from_dense(np.zeros((3, 3))))
    with pytest.raises(RuntimeError, match="reset"):
        ClassicalPOILC(1.0).update(np.zeros(2), np.zeros(2))


@pytest.mark.parametrize("implementation", ["literal", "auto"])
def test_qd_scale_acts_like_dividing_w_by_c_squared(implementation):
    # P_j is linear in Qd (GI from P0 = 0), and alpha * P is invariant under
    # (w, c Qd) -> (w / c^2, Qd): identical trajectories (notes §4, Figure 4).
    plant = nmp_plant(20)
    prob = problem(plant)
    c, w = 3.0, 0.05
    a = run_trials(AdaptivePOILC(w, Qd=-c, implementation=implementation), prob, 30)
    b = run_trials(AdaptivePOILC(w / c**2, Qd=-1.0, implementation=implementation), prob, 30)
    np.testing.assert_allclose(a.u, b.u, rtol=1e-9, atol=1e-12)


def test_exact_mode_refuses_ill_conditioned_model():
    k = np.arange(25)
    h = np.concatenate([[0.0], 0.95**k * np.cos(0.8 * k + 1.5)])  # cond(H) ~ 1e16
    plant = LiftedPlant.from_markov(h, 25)
    with pytest.raises(ValueError, match="condition number"):
        AdaptivePOILC(1.0, lyapunov="exact").reset(plant)
