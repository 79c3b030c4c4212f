"""Exact fast paths (supercav.ilc.fast) against the literal implementations of supercav.ilc.poilc."""

import numpy as np
import pytest
import scipy.linalg

from supercav.ilc import fast
from supercav.ilc.poilc import AdaptivePOILC, ClassicalPOILC
from supercav.ilc.trials import run_trials
from supercav.ilc.lifted import ILCProblem, LiftedPlant, lifted_matrix_ltv

N_TRIALS = 200


# ---------------------------------------------------------------------------
# plants
# ---------------------------------------------------------------------------
def toeplitz_plant(seed, N=40):
    """Random decaying impulse response (lower-triangular Toeplitz), H + H^T indefinite."""
    rng = np.random.default_rng(seed)
    k = np.arange(N)
    col = 0.85**k * np.cos(0.7 * k + rng.uniform(0, np.pi)) * (1 + 0.2 * rng.standard_normal(N))
    col[0] = 0.5 + 0.2 * rng.uniform()
    return LiftedPlant.from_markov(np.concatenate([[0.0], col]), N)


def dense_plant(seed, N=40):
    """Random dense lower-triangular plant (no Toeplitz structure)."""
    rng = np.random.default_rng(seed)
    H = np.tril(rng.standard_normal((N, N)) * 0.7 ** np.subtract.outer(np.arange(N), np.arange(N)).clip(0))
    H[np.diag_indices(N)] = 1.0 + 0.3 * rng.standard_normal(N)
    return LiftedPlant.from_dense(H, l=1)


def ltv_plant(seed, N=40):
    """Lifted matrix of a random linear time-varying system (supercav.ilc.lifted.lifted_matrix_ltv)."""
    rng = np.random.default_rng(seed)
    A = np.array([[0.6, 0.3], [-0.3, 0.6]]) + 0.15 * rng.standard_normal((N + 2, 2, 2))
    B = np.array([1.0, 0.5]) + 0.2 * rng.standard_normal((N + 2, 2))
    C = np.array([1.0, -0.4]) + 0.2 * rng.standard_normal((N + 2, 2))
    H = lifted_matrix_ltv(A, B, C, l=1, N=N)
    return LiftedPlant.from_dense(H, l=1)


def make_problem(plant, seed=0):
    N = plant.N
    rng = np.random.default_rng(1000 + seed)
    t = np.linspace(0, 1, N)
    r = np.sin(2 * np.pi * t) + 0.1 * rng.standard_normal(N)
    return ILCProblem(plant, r=r, d=np.zeros(N), l=1)


@pytest.fixture(scope="module")
def vehicle_problem(vehicle):
    from supercav.vehicle.params import load_scenario
    from tests.conftest import ROOT

    from supercav.vehicle.scenario import build_vehicle_ilc

    scenario = load_scenario(ROOT / "data" / "scenarios" / "default.toml")
    setup = build_vehicle_ilc(vehicle, "paper", scenario, horizon=1.5)
    return setup.problem, dict(scenario.ilc)


def spd(N, seed, sign=-1.0):
    rng = np.random.default_rng(seed)
    Q = rng.standard_normal((N, N))
    return sign * (Q @ Q.T / N + 0.5 * np.eye(N))


# ---------------------------------------------------------------------------
# helpers
# ---------------------------------------------------------------------------
def assert_same_run(res, ref, tol=1e-9):
    a, b = res.error_norms, ref.error_norms
    assert a.shape == b.shape
    rel = np.abs(a - b) / np.maximum(b, 1e-300)
    assert rel.max() <= tol, f"max rel diff of ||e_j|| = {rel.max():.3g}"
    scale = np.abs(ref.u).max()
    np.testing.assert_allclose(res.u, ref.u, rtol=0, atol=1e-8 * scale)
    ra = res.table["lyapunov_residual"].to_numpy()[1:]
    rb = ref.table["lyapunov_residual"].to_numpy()[1:]
    if np.all(np.isfinite(ra)):
        np.testing.assert_allclose(ra, rb, rtol=1e-8, atol=1e-12 * rb.max())


def run(problem, implementation, n_trials=N_TRIALS, **kw):
    alg = AdaptivePOILC(implementation=implementation, **kw)
    return alg, run_trials(alg, problem, n_trials)


# ---------------------------------------------------------------------------
# building blocks
# ---------------------------------------------------------------------------
@pytest.mark.parametrize("N", [1, 2, 7, 64])
def test_toeplitz_operator_matches_dense_and_scipy(N):
    rng = np.random.default_rng(N)
    c = rng.standard_normal(N)
    op = fast.ToeplitzOperator(c)
    H = scipy.linalg.toeplitz(c, np.zeros(N))
    x = rng.standard_normal(N)
    X = rng.standard_normal((N, 3))
    np.testing.assert_allclose(op.matvec(x), H @ x, atol=1e-12)
    np.testing.assert_allclose(op.matvec(x), scipy.linalg.matmul_toeplitz((c, np.zeros(N)), x), atol=1e-12)
    np.testing.assert_allclose(op.rmatvec(x), H.T @ x, atol=1e-12)
    np.testing.assert_allclose(op.matvec(X), H @ X, atol=1e-12)
    np.testing.assert_allclose(op.rmatvec(X), H.T @ X, atol=1e-12)
    np.testing.assert_allclose(op.gram_matvec(x), H.T @ (H @ x), atol=1e-11)
    np.testing.assert_allclose(fast.toeplitz_gram(c), H.T @ H, atol=1e-12)


def test_toeplitz_operator_rejects_bad_input():
    with pytest.raises(ValueError):
        fast.ToeplitzOperator([])
    with pytest.raises(ValueError):
        fast.ToeplitzOperator([1.0, np.nan])
    with pytest.raises(ValueError):
        fast.ToeplitzOperator([1.0, 2.0]).matvec(np.ones(3))


# ---------------------------------------------------------------------------
# classical POILC: structured vs dense
# ---------------------------------------------------------------------------
@pytest.mark.parametrize("make", [toeplitz_plant, dense_plant, ltv_plant])
@pytest.mark.parametrize("seed", [0, 1])
def test_classical_structured_equals_dense(make, seed):
    prob = make_problem(make(seed, N=60), seed)
    ref = run_trials(ClassicalPOILC(1e-3, implementation="literal"), prob, N_TRIALS)
    for impl in ("fast", "auto"):
        res = run_trials(ClassicalPOILC(1e-3, implementation=impl), prob, N_TRIALS)
        rel = np.abs(res.error_norms - ref.error_norms) / ref.error_norms
        assert rel.max() <= 1e-9
        np.testing.assert_allclose(res.u, ref.u, atol=1e-8 * np.abs(ref.u).max())


def test_classical_default_is_model_matvec_and_validates():
    prob = make_problem(toeplitz_plant(3, N=30))
    a = run_trials(ClassicalPOILC(1e-3), prob, 20)
    b = run_trials(ClassicalPOILC(1e-3, implementation="auto"), prob, 20)
    np.testing.assert_array_equal(a.u, b.u)
    with pytest.raises(ValueError, match="implementation"):
        ClassicalPOILC(1.0, implementation="svd")


def test_classical_fast_on_vehicle(vehicle_problem):
    prob, ilc = vehicle_problem
    ref = run_trials(ClassicalPOILC(ilc["w"], implementation="literal"), prob, N_TRIALS)
    res = run_trials(ClassicalPOILC(ilc["w"], implementation="fast"), prob, N_TRIALS)
    assert (np.abs(res.error_norms - ref.error_norms) / ref.error_norms).max() <= 1e-9


# ---------------------------------------------------------------------------
# adaptive POILC: every fast path vs the literal GI step
# ---------------------------------------------------------------------------
CONFIGS = {
    "P0=0, Qd=qI": dict(P0="zero", Qd=-1.0),
    "P0=I, Qd=qI": dict(P0="identity", Qd=-1.0),
    "P0=0, Qd general": dict(P0="zero", Qd="spd"),
    "P0=I, Qd general": dict(P0="identity", Qd="spd"),
}


def _kwargs(config, N, seed):
    kw = dict(CONFIGS[config])
    if isinstance(kw["Qd"], str):
        kw["Qd"] = spd(N, seed)
    return kw


@pytest.mark.parametrize("config", list(CONFIGS))
@pytest.mark.parametrize("make,seed", [(toeplitz_plant, 0), (toeplitz_plant, 1), (dense_plant, 2),
                                       (ltv_plant, 3)])
def test_adaptive_fast_paths_equal_literal(make, seed, config):
    plant = make(seed)
    prob = make_problem(plant, seed)
    kw = _kwargs(config, plant.N, seed)
    _, ref = run(prob, "literal", w=1e-3, **kw)
    impls = ["svd", "fast", "auto"]
    if plant.is_toeplitz and config == "P0=0, Qd=qI":
        impls.append("toeplitz")
    for impl in impls:
        alg, res = run(prob, impl, w=1e-3, **kw)
        assert alg.fast_state is not None
        assert_same_run(res, ref)


@pytest.mark.parametrize("config", list(CONFIGS))
def test_adaptive_fast_paths_on_vehicle(vehicle_problem, config):
    prob, ilc = vehicle_problem
    kw = _kwargs(config, prob.N, 7)
    _, ref = run(prob, "literal", w=ilc["w"], **kw)
    impls = ["svd", "toeplitz", "spectral"] if config == "P0=0, Qd=qI" else ["svd"]
    for impl in impls:
        _, res = run(prob, impl, w=ilc["w"], **kw)
        assert_same_run(res, ref)


def test_fast_state_reproduces_literal_P_and_attributes():
    plant = toeplitz_plant(5, N=25)
    prob = make_problem(plant)
    fast_max = fast.SPECTRAL_MAX_KAPPA
    fast.SPECTRAL_MAX_KAPPA = np.inf  # this plant's kappa is ~1e16: the spectral path itself
    for kw, impls in ((dict(P0="zero", Qd=-2.0), ("svd", "toeplitz", "spectral")),
                      (dict(P0="identity", Qd=spd(25, 1)), ("svd",))):
        lit, _ = run(prob, "literal", n_trials=7, w=1e-2, **kw)
        for impl in impls:
            alg, _ = run(prob, impl, n_trials=7, w=1e-2, **kw)
            assert alg.P is None and alg.fast_state.path == impl
            np.testing.assert_allclose(alg.fast_state.dense_P(), lit.P, atol=1e-11 * np.abs(lit.P).max())
            assert alg.mu == pytest.approx(lit.mu, rel=1e-12)
            assert alg.mu_bound == pytest.approx(lit.mu_bound, rel=1e-12)
            np.testing.assert_allclose(np.broadcast_to(alg.Qd, lit.Qd.shape) * np.where(
                np.ndim(alg.Qd) == 0, np.eye(25), 1.0), lit.Qd, atol=1e-15)
    fast.SPECTRAL_MAX_KAPPA = fast_max


def nmp_plant(z, N, p=0.5):
    """``G(q) = (q - z) / (q (q - p))``: a zero at ``z`` (outside the unit circle for |z| > 1)."""
    h = np.zeros(N + 1)
    h[1] = 1.0
    h[2:] = p ** np.arange(N - 1) * (p - z)
    return LiftedPlant.from_markov(h, N)


@pytest.mark.parametrize("plant", [dense_plant(2), ltv_plant(3), nmp_plant(1.1, 40), nmp_plant(1.5, 40)],
                         ids=["dense", "ltv", "nmp z=1.1", "nmp z=1.5"])
def test_spectral_path_equals_literal_and_svd_with_the_exact_residual(plant):
    """||e_j||, u_j and the eq. (52) residual within 1e-9 (measured: <= 4e-12) of the literal and SVD runs,
    kappa(H H^T) from 1e3 to 2e14 (below SPECTRAL_MAX_KAPPA: no fallback)."""
    prob = make_problem(plant)
    alg, res = run(prob, "spectral", w=1e-3)
    assert alg.fast_state.path == "spectral" and alg.fast_state.kappa < fast.SPECTRAL_MAX_KAPPA
    for impl in ("literal", "svd"):
        assert_same_run(res, run(prob, impl, w=1e-3)[1])
    R = alg.Qd * np.eye(plant.N) - 2 * plant.dense() @ alg.fast_state.dense_P()  # H P symmetric: eq. (52)
    assert alg.fast_state.residual == pytest.approx(np.linalg.norm(R), rel=1e-9)


def test_spectral_falls_back_to_svd_above_the_kappa_threshold():
    plant = nmp_plant(2.0, 100)  # kappa(H H^T) ~ 1e48: lam_min computed <= 0
    prob = make_problem(plant)
    with pytest.warns(RuntimeWarning, match="SPECTRAL_MAX_KAPPA"):
        alg, res = run(prob, "auto", w=1e-3)
    assert alg.fast_state.path == "svd"
    assert_same_run(res, run(prob, "literal", w=1e-3)[1])


def test_qd_scale_and_custom_mu_on_fast_paths():
    plant = toeplitz_plant(6)
    prob = make_problem(plant)
    _, ref = run(prob, "literal", w=1e-3, Qd=-1.0, Qd_scale=2.5, mu=0.5 / plant.norm2() ** 2)
    for impl in ("svd", "toeplitz", "spectral"):
        _, res = run(prob, impl, w=1e-3, Qd=-1.0, Qd_scale=2.5, mu=0.5 / plant.norm2() ** 2)
        assert_same_run(res, ref)


def test_toeplitz_without_residual_tracking():
    plant = toeplitz_plant(8)
    prob = make_problem(plant)
    _, ref = run(prob, "literal", w=1e-3)
    alg = AdaptivePOILC(1e-3, implementation="toeplitz")
    alg.track_residual = False
    res = run_trials(alg, prob, N_TRIALS)
    assert np.all(np.isnan(res.table["lyapunov_residual"].to_numpy()[1:]))
    assert (np.abs(res.error_norms - ref.error_norms) / ref.error_norms).max() <= 1e-9
    assert alg.mu == pytest.approx(0.9 / plant.norm2() ** 2, rel=1e-10)


# ---------------------------------------------------------------------------
# dispatch and validation
# ---------------------------------------------------------------------------
@pytest.mark.filterwarnings("ignore:GI did not reach")
def test_default_is_auto_literal_on_request_and_auto_falls_back():
    plant = toeplitz_plant(9, N=10)
    alg = AdaptivePOILC(1.0)  # the default, as the notebooks use: the exact fast path for gi_step
    alg.reset(plant)
    assert alg.implementation == "auto" and alg.fast_state.path == "spectral" and alg.P is None
    alg = AdaptivePOILC(1.0, implementation="literal")
    alg.reset(plant)
    assert alg.fast_state is None and alg.P is not None
    for lyap in ("exact", "gi_solve"):
        alg = AdaptivePOILC(1.0, lyapunov=lyap, implementation="auto", gi_max_iter=20)
        alg.reset(plant)
        assert alg.fast_state is None
    alg = AdaptivePOILC(1.0, implementation="auto")
    alg.reset(nmp_plant(1.1, 10))
    assert alg.fast_state.path == "spectral"
    alg = AdaptivePOILC(1.0, P0="identity", implementation="auto")
    alg.reset(plant)
    assert alg.fast_state.path == "svd"


def test_auto_choice_by_the_cost_model():
    """Toeplitz (J^2 / 2 Gram products) for few trials at large N, spectral (one eigh) for many trials or
    small N; the choice is the smaller of path_seconds (the bench compares it with the measured times)."""
    choose = lambda N, J, **kw: fast.adaptive_path("auto", "gi_step", LiftedPlant.from_markov(
        np.r_[0.0, 0.9 ** np.arange(N)], N), -1.0, "zero", J, **kw)
    assert (choose(4000, 200), choose(4000, 2000), choose(300, 200), choose(4000, None)) == (
        "toeplitz", "spectral", "spectral", "spectral")
    assert choose(10_000, 200) == "toeplitz" and choose(10_000, 200, track_residual=False) == "toeplitz"
    for N, J in ((300, 200), (4000, 200), (4000, 2000)):
        t, s = (fast.path_seconds(p, N, J) for p in ("toeplitz", "spectral"))
        assert choose(N, J) == ("toeplitz" if t < s else "spectral")
    assert fast.path_seconds("toeplitz", 4000, 200, False) < fast.path_seconds("toeplitz", 4000, 200)
    assert fast.adaptive_path("auto", "gi_step", dense_plant(0, 20), -1.0, "zero", 10) == "spectral"
    assert fast.adaptive_path("fast", "gi_step", toeplitz_plant(0, 20), -1.0, "identity", 10) == "svd"
    assert fast.adaptive_path("literal", "gi_step", toeplitz_plant(0, 20), -1.0, "zero") is None
    alg = AdaptivePOILC(1e-3, implementation="auto")
    run_trials(alg, make_problem(nmp_plant(1.1, 20)), 3)
    assert alg.planned_trials == 3  # run_trials tells the algorithm before reset


def test_fast_path_errors():
    with pytest.raises(ValueError, match="no fast path"):
        AdaptivePOILC(1.0, lyapunov="exact", implementation="fast")
    with pytest.raises(ValueError, match="implementation"):
        AdaptivePOILC(1.0, implementation="quick")
    with pytest.raises(ValueError, match="Toeplitz"):
        AdaptivePOILC(1.0, implementation="toeplitz").reset(dense_plant(0, 5))
    with pytest.raises(ValueError, match="Toeplitz"):
        AdaptivePOILC(1.0, P0="identity", implementation="toeplitz").reset(toeplitz_plant(0, 5))
    with pytest.raises(ValueError, match="Qd = q I, P0 = 0; use 'svd'"):
        AdaptivePOILC(1.0, Qd=spd(5, 0), implementation="spectral").reset(dense_plant(0, 5))
    plant = toeplitz_plant(0, 8)
    bound = 1.0 / plant.norm2() ** 2
    for impl in ("svd", "toeplitz", "spectral"):
        with pytest.raises(ValueError, match="eq. 56"):
            AdaptivePOILC(1.0, mu=1.5 * bound, implementation=impl).reset(plant)
        AdaptivePOILC(1.0, mu=1.5 * bound, allow_unstable_mu=True, implementation=impl).reset(plant)
        with pytest.raises(ValueError, match="shape"):
            AdaptivePOILC(1.0, Qd=np.eye(3), implementation="svd").reset(plant)
    with pytest.raises(ValueError, match="H is zero"):
        AdaptivePOILC(1.0, implementation="svd").reset(LiftedPlant.from_dense(np.zeros((3, 3))))
