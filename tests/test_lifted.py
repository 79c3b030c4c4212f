"""Tests of supercav.ilc.lifted: Markov parameters, lifted operators, free responses.

The independent computations are python-control's ``forced_response`` (LTI) and a
plain time loop (LTV); the lifted form must reproduce them.
"""

import control
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from supercav.ilc.lifted import (ILCProblem, LiftedPlant, free_response, free_response_ltv, lifted_matrix,
                                 lifted_matrix_ltv)
from supercav.ilc.markov import (markov_parameters, markov_parameters_from_system,
                                 markov_parameters_matrix_power, markov_parameters_vectorised,
                                 relative_degree)

ORDERS = [1, 2, 4, 6]


def random_stable_ss(rng, n, n_inputs=1, radius=0.9, D=0.0):
    """Random discrete SISO (or multi-input) system with spectral radius `radius`."""
    A = rng.standard_normal((n, n))
    A *= radius / max(np.abs(np.linalg.eigvals(A)).max(), 1e-12)
    B = rng.standard_normal((n, n_inputs))
    C = rng.standard_normal((1, n))
    Dm = np.atleast_2d(np.asarray(D, dtype=float)) * np.ones((1, n_inputs))
    return A, B, C, Dm


def rel_err(a, b):
    return np.linalg.norm(a - b) / max(np.linalg.norm(b), 1e-300)


def simulate_ltv(A_seq, B_seq, C_seq, D_seq, u, x0, n_steps):
    """Plain time loop for x(k+1) = A_k x + B_k u, y = C_k x + D_k u (independent oracle)."""
    x = np.array(x0, dtype=float)
    y = np.zeros(n_steps)
    for k in range(n_steps):
        y[k] = C_seq[k] @ x + D_seq[k] * u[k]
        x = A_seq[k] @ x + B_seq[k] * u[k]
    return y


# ---------------------------------------------------------------------------
# Markov parameters
# ---------------------------------------------------------------------------
@pytest.mark.parametrize("n", ORDERS)
@pytest.mark.parametrize("D", [0.0, 0.7])
def test_three_markov_implementations_agree(n, D):
    rng = np.random.default_rng(100 + n)
    A, B, C, _ = random_stable_ss(rng, n)
    h1 = markov_parameters(A, B, C, D, n_terms=80)
    h2 = markov_parameters_matrix_power(A, B, C, D, n_terms=80)
    h3 = markov_parameters_vectorised(A, B, C, D, n_terms=80)
    scale = np.abs(h2).max()
    assert h1[0] == D and h3[0] == D
    assert np.abs(h1 - h2).max() <= 1e-12 * scale
    assert np.abs(h3 - h2).max() <= 1e-12 * scale


@settings(max_examples=30, deadline=None)
@given(seed=st.integers(0, 10_000), n=st.integers(1, 5), n_terms=st.integers(1, 70))
def test_markov_implementations_agree_any_length(seed, n, n_terms):
    rng = np.random.default_rng(seed)
    A, B, C, _ = random_stable_ss(rng, n, radius=1.05)  # also mildly unstable
    h_ref = markov_parameters_matrix_power(A, B, C, 0.3, n_terms=n_terms)
    scale = max(np.abs(h_ref).max(), 1e-300)
    for f in (markov_parameters, markov_parameters_vectorised):
        h = f(A, B, C, 0.3, n_terms=n_terms)
        assert h.shape == (n_terms,)
        assert np.abs(h - h_ref).max() <= 1e-12 * scale


def test_markov_parameters_known_values():
    # first-order h[k] = 0.5^(k-1)
    h = markov_parameters([[0.5]], [[1.0]], [[1.0]], 0.0, n_terms=5)
    np.testing.assert_allclose(h, [0, 1, 0.5, 0.25, 0.125], rtol=0, atol=0)
    # positional n_terms also works
    assert markov_parameters([[0.5]], [1.0], [1.0], 0.0, 3).shape == (3,)


def test_markov_from_system_matches_ss_and_tf():
    rng = np.random.default_rng(7)
    A, B, C, D = random_stable_ss(rng, 3, D=0.4)
    sys_ss = control.ss(A, B, C, D, 0.05)
    h_ss = markov_parameters_from_system(sys_ss, 30)
    np.testing.assert_allclose(h_ss, markov_parameters(A, B, C, D, n_terms=30), rtol=1e-13, atol=0)
    h_tf = markov_parameters_from_system(control.tf(sys_ss), 30)
    np.testing.assert_allclose(h_tf, h_ss, rtol=1e-9, atol=1e-12)


def test_markov_from_system_rejects_mimo_and_continuous():
    mimo = control.ss(np.eye(2) * 0.5, np.eye(2), np.eye(2), np.zeros((2, 2)), 1.0)
    with pytest.raises(ValueError, match=r"SISO.*\(2, 2\)"):
        markov_parameters_from_system(mimo, 5)
    with pytest.raises(ValueError, match="discrete"):
        markov_parameters_from_system(control.tf([1], [1, 1]), 5)


# ---------------------------------------------------------------------------
# relative degree
# ---------------------------------------------------------------------------
@pytest.mark.parametrize(
    "h, expected",
    [
        ([0.3, 1.0, 2.0], 0),
        ([0.0, 1.0, 2.0], 1),
        ([0.0, 0.0, 0.0, -2.0, 1.0], 3),
        ([0.0, 1e-20, 1.0], 2),  # below the relative tolerance: counts as zero
    ],
)
def test_relative_degree_cases(h, expected):
    assert relative_degree(h) == expected


def test_relative_degree_of_chain_system():
    # x1 -> x2 -> x3 chain: C B = C A B = 0, C A^2 B != 0  => l = 3
    A = np.array([[0.5, 0, 0], [1.0, 0.4, 0], [0, 1.0, 0.3]])
    B = np.array([1.0, 0, 0])
    C = np.array([0, 0, 1.0])
    assert relative_degree(markov_parameters(A, B, C, 0.0, n_terms=10)) == 3
    assert LiftedPlant.from_state_space(A, B, C, 0.0, N=5).l == 3


def test_relative_degree_bad_inputs():
    with pytest.raises(ValueError, match="all 4 Markov parameters are zero"):
        relative_degree(np.zeros(4))
    with pytest.raises(ValueError, match="empty"):
        relative_degree([])
    with pytest.raises(ValueError, match="tol must be >= 0"):
        relative_degree([1.0], tol=-1.0)


# ---------------------------------------------------------------------------
# lifted H against forced_response
# ---------------------------------------------------------------------------
@pytest.mark.parametrize("n", ORDERS)
@pytest.mark.parametrize("D", [0.0, -0.8])
def test_lifted_matrix_matches_forced_response(n, D):
    rng = np.random.default_rng(200 + n)
    A, B, C, Dm = random_stable_ss(rng, n, D=D)
    N = 40
    sys = control.ss(A, B, C, Dm, 0.1)
    h = markov_parameters_from_system(sys, N + n + 1)
    l = relative_degree(h)
    assert l == (0 if D != 0 else 1)
    H = lifted_matrix(h, N, l)
    u = rng.standard_normal(N)
    # inputs after sample N-1 must not affect y(l..l+N-1): pad with noise
    u_full = np.concatenate([u, rng.standard_normal(l)])
    T = np.arange(N + l) * 0.1
    y = control.forced_response(sys, T, u_full).outputs
    assert rel_err(H @ u, y[l : l + N]) <= 1e-10
    plant = LiftedPlant.from_state_space(A, B, C, Dm, N)
    assert plant.l == l
    assert rel_err(plant.matvec(u), y[l : l + N]) <= 1e-10


def test_lifted_matrix_relative_degree_two_matches_forced_response():
    rng = np.random.default_rng(3)
    G = control.tf([1.0, -0.2], [1.0, -1.1, 0.5, -0.06], 1.0)  # l = 2
    N = 35
    plant = LiftedPlant.from_system(G, N)
    assert plant.l == 2
    u = rng.standard_normal(N)
    y = control.forced_response(G, np.arange(N + 2), np.concatenate([u, [5.0, -3.0]])).outputs
    assert rel_err(plant.matvec(u), y[2 : 2 + N]) <= 1e-10


def test_lifted_matrix_structure():
    h = np.array([0.0, 1.0, 0.5, 0.25, 0.125])
    H = lifted_matrix(h, 4)
    np.testing.assert_array_equal(H, np.tril(H))
    np.testing.assert_array_equal(H[:, 0], h[1:5])
    np.testing.assert_array_equal(np.diag(H), np.ones(4))
    with pytest.raises(ValueError, match="at least l \\+ N = 6"):
        lifted_matrix(h, 5, l=1)
    with pytest.raises(ValueError, match="N must be an integer >= 1"):
        lifted_matrix(h, 0)


# ---------------------------------------------------------------------------
# LTV
# ---------------------------------------------------------------------------
def random_ltv(rng, n, K):
    A_seq = np.stack([0.6 * np.eye(n) + 0.3 * rng.standard_normal((n, n)) / np.sqrt(n) for _ in range(K)])
    B_seq = rng.standard_normal((K, n))
    C_seq = rng.standard_normal((K, n))
    return A_seq, B_seq, C_seq


@pytest.mark.parametrize("n, l, with_D", [(1, 1, False), (3, 1, False), (4, 0, True), (2, 2, False)])
def test_lifted_matrix_ltv_matches_time_loop(n, l, with_D):
    rng = np.random.default_rng(10 * n + l)
    N = 30
    K = N + l
    A_seq, B_seq, C_seq = random_ltv(rng, n, K)
    D_seq = rng.standard_normal(K) if with_D else np.zeros(K)
    H = lifted_matrix_ltv(A_seq, B_seq, C_seq, D_seq if with_D else None, l=l, N=N)
    u_full = rng.standard_normal(K)
    u_full[N:] = 0.0  # H only describes u(0..N-1)
    y = simulate_ltv(A_seq, B_seq, C_seq, D_seq, u_full, np.zeros(n), K)
    assert rel_err(H @ u_full[:N], y[l:]) <= 1e-10
    np.testing.assert_array_equal(H, np.tril(H, l))


def test_lifted_matrix_ltv_element_formula():
    # H[i, j] = C_{l+i} A_{l+i-1} ... A_{j+1} B_j  (l + i > j)
    rng = np.random.default_rng(5)
    n, N, l = 3, 6, 1
    A_seq, B_seq, C_seq = random_ltv(rng, n, N + l)
    H = lifted_matrix_ltv(A_seq, B_seq, C_seq, l=l, N=N)
    i, j = 4, 1
    Phi = np.eye(n)
    for k in range(j + 1, l + i):
        Phi = A_seq[k] @ Phi
    assert np.isclose(H[i, j], C_seq[l + i] @ Phi @ B_seq[j], rtol=1e-13)


def test_lifted_matrix_ltv_constant_equals_toeplitz():
    rng = np.random.default_rng(11)
    A, B, C, _ = random_stable_ss(rng, 3)
    N = 25
    H_ltv = lifted_matrix_ltv([A] * N, [B[:, 0]] * N, [C] * (N + 1), l=1)
    H_lti = lifted_matrix(markov_parameters(A, B, C, 0.0, n_terms=N + 1), N, 1)
    np.testing.assert_allclose(H_ltv, H_lti, rtol=1e-12, atol=1e-14)


def test_lifted_matrix_ltv_bad_inputs():
    with pytest.raises(ValueError, match="C_seq must be a sequence of at least 4"):
        lifted_matrix_ltv(np.zeros((3, 2, 2)), np.zeros((3, 2)), np.zeros((3, 2)), l=1)
    with pytest.raises(ValueError, match=r"A_seq must have shape \(K, n, n\)"):
        lifted_matrix_ltv(np.zeros((3, 2, 3)), np.zeros((3, 2)), np.zeros((4, 2)), l=1)
    with pytest.raises(ValueError, match="each element of B_seq"):
        lifted_matrix_ltv(np.zeros((3, 2, 2)), np.zeros((3, 3)), np.zeros((4, 2)), l=1)


# ---------------------------------------------------------------------------
# free response
# ---------------------------------------------------------------------------
@pytest.mark.parametrize("n", [1, 3, 5])
def test_free_response_matches_forced_response_with_x0(n):
    rng = np.random.default_rng(300 + n)
    A, B, C, _ = random_stable_ss(rng, n)
    N, l = 30, 1
    x0 = rng.standard_normal(n)
    sys = control.ss(A, B, C, 0.0, 1.0)
    y = control.forced_response(sys, np.arange(N + l), np.zeros(N + l), X0=x0).outputs
    d = free_response(A, None, C, x0, None, N, l)
    assert rel_err(d, y[l:]) <= 1e-10


def test_free_response_plus_lifted_equals_two_input_simulation():
    # y = d + H u, with d from x0 and a second ("other") input path.
    rng = np.random.default_rng(21)
    n, N = 4, 40
    A, B2, C, _ = random_stable_ss(rng, n, n_inputs=2)
    D_other = 0.3
    sys = control.ss(A, B2, C, [[0.0, D_other]], 1.0)
    x0 = rng.standard_normal(n)
    plant = LiftedPlant.from_state_space(A, B2[:, 0], C, 0.0, N)
    l = plant.l
    u = rng.standard_normal(N)
    w = rng.standard_normal(N + l)
    U = np.vstack([np.concatenate([u, np.zeros(l)]), w])
    y = np.asarray(control.forced_response(sys, np.arange(N + l), U, X0=x0).outputs).reshape(-1)
    d = free_response(A, B2[:, 1], C, x0, w, N, l, D_other=[D_other])
    assert rel_err(d + plant.matvec(u), y[l : l + N]) <= 1e-10


def test_free_response_ltv_matches_time_loop():
    rng = np.random.default_rng(8)
    n, N, l = 3, 20, 1
    A_seq, Bw_seq, C_seq = random_ltv(rng, n, N + l)
    x0 = rng.standard_normal(n)
    w = rng.standard_normal(N + l)
    D_seq = rng.standard_normal(N + l)
    y = simulate_ltv(A_seq, Bw_seq, C_seq, D_seq, w, x0, N + l)
    d = free_response_ltv(A_seq, Bw_seq, C_seq, x0, w, N, l, D_other_seq=D_seq)
    assert rel_err(d, y[l:]) <= 1e-12


def test_free_response_bad_inputs():
    with pytest.raises(ValueError, match="given together"):
        free_response([[0.5]], [1.0], [1.0], None, None, 3, 1)
    with pytest.raises(ValueError, match="x0 must have length 1"):
        free_response([[0.5]], None, [1.0], [1.0, 2.0], None, 3, 1)
    with pytest.raises(ValueError, match="w_other must have shape"):
        free_response([[0.5]], [1.0], [1.0], None, np.ones(2), 3, 1)
    with pytest.raises(ValueError, match="n_samples must be an integer >= 1"):
        free_response([[0.5]], None, [1.0], None, None, 0, 1)


# ---------------------------------------------------------------------------
# LiftedPlant
# ---------------------------------------------------------------------------
def test_lifted_plant_structured_and_dense_agree():
    rng = np.random.default_rng(4)
    h = rng.standard_normal(70)
    h[0] = 0.0
    plant = LiftedPlant.from_markov(h, 64)
    assert plant.is_toeplitz and plant.l == 1
    H = plant.dense()
    x = rng.standard_normal(64)
    X = rng.standard_normal((64, 3))
    for v in (x, X):
        np.testing.assert_allclose(plant.matvec(v, structured=True), H @ v, rtol=1e-10, atol=1e-12)
        np.testing.assert_allclose(plant.rmatvec(v, structured=True), H.T @ v, rtol=1e-10, atol=1e-12)
        np.testing.assert_array_equal(plant.matvec(v), H @ v)  # small N: dense by default
        np.testing.assert_array_equal(plant.rmatvec(v), H.T @ v)
    big = LiftedPlant.from_markov(np.concatenate([[0.0], 0.9 ** np.arange(600)]), 600)
    xb = rng.standard_normal(600)
    np.testing.assert_allclose(big.matvec(xb), big.matvec(xb, structured=False), rtol=1e-10)
    np.testing.assert_allclose(big.rmatvec(xb), big.rmatvec(xb, structured=False), rtol=1e-10)
    assert plant.norm2() == pytest.approx(np.linalg.norm(H, 2))


def test_lifted_plant_from_dense():
    rng = np.random.default_rng(0)
    H = np.tril(rng.standard_normal((5, 5)))
    plant = LiftedPlant.from_dense(H)
    assert not plant.is_toeplitz and plant.h_column is None and plant.N == 5
    x = rng.standard_normal(5)
    np.testing.assert_array_equal(plant.matvec(x, structured=True), H @ x)  # no-op for dense
    with pytest.raises(ValueError):  # cached dense copy is read-only
        plant.dense()[0, 0] = 1.0
    with pytest.raises(ValueError, match=r"x must have shape \(5,\)"):
        plant.matvec(np.ones(4))
    with pytest.raises(ValueError, match="square"):
        LiftedPlant.from_dense(np.ones((2, 3)))


def test_state_space_validation_messages():
    with pytest.raises(ValueError, match=r"B must have shape \(2,\) or \(2, 1\)"):
        LiftedPlant.from_state_space(np.eye(2), np.ones(3), np.ones(2), 0.0, N=3)
    with pytest.raises(ValueError, match="A must be a square"):
        markov_parameters(np.ones((2, 3)), np.ones(2), np.ones(2), n_terms=3)
    with pytest.raises(ValueError, match="n_terms is required"):
        markov_parameters(np.eye(2), np.ones(2), np.ones(2))


# ---------------------------------------------------------------------------
# ILCProblem.from_systems
# ---------------------------------------------------------------------------
@pytest.mark.parametrize(
    "G_u, l_expected",
    [
        (control.tf([0.5, -0.6], [1.0, -1.2, 0.45], 0.01), 1),
        (control.tf([1.0], [1.0, -0.9, 0.2], 0.01), 2),
        (control.tf([1.0, -0.3], [1.0, -0.5], 0.01), 0),
    ],
)
def test_from_systems_matches_direct_simulation(G_u, l_expected):
    rng = np.random.default_rng(12)
    M = 50
    A, B, C, D = random_stable_ss(rng, 3, D=0.1)
    G_r = control.ss(A, B, C, D, 0.01)
    x0 = rng.standard_normal(3)
    r_full = np.sin(np.linspace(0, 3, M + 1))
    prob = ILCProblem.from_systems(G_r, G_u, r_full, x0=x0)
    l = prob.l
    assert l == l_expected and prob.N == M + 1 - l and prob.dt == 0.01
    u = rng.standard_normal(prob.N)
    T = np.arange(M + 1) * 0.01
    u_full = np.concatenate([u, np.zeros(l)])
    y = (
        control.forced_response(G_r, T, r_full, X0=x0).outputs
        + control.forced_response(G_u, T, u_full).outputs
    )
    e_direct = (r_full - y)[l:]
    assert rel_err(prob.error(u), e_direct) <= 1e-10
    np.testing.assert_allclose(prob.t, T[l:])


def test_from_systems_with_initial_state_of_G_u_and_no_G_r():
    G_u = control.ss([[0.8]], [[1.0]], [[2.0]], [[0.0]], True)
    prob = ILCProblem.from_systems(None, G_u, np.ones(6), x0_u=[1.0])
    # d(k) = 2 * 0.8^k on k = 1..5
    np.testing.assert_allclose(prob.d, 2 * 0.8 ** np.arange(1, 6), rtol=1e-12)
    assert prob.dt is None


def test_from_systems_bad_inputs():
    G1 = control.tf([1.0], [1.0, -0.5], 0.1)
    G2 = control.tf([1.0], [1.0, -0.5], 0.2)
    with pytest.raises(ValueError, match="same dt"):
        ILCProblem.from_systems(G1, G2, np.ones(5))
    with pytest.raises(ValueError, match="r_full must have more than l = 1"):
        ILCProblem.from_systems(G1, G1, np.ones(1))
    plant = LiftedPlant.from_dense(np.eye(3))
    with pytest.raises(ValueError, match="r must have length 3"):
        ILCProblem(plant, np.ones(2), np.zeros(3), 0)
    with pytest.raises(ValueError, match="u must have length 3"):
        ILCProblem(plant, np.ones(3), np.zeros(3), 0).error(np.ones(4))
