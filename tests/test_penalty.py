"""The gain penalty of eq. (43): the error-scaled option and the w study (issue 30, items 3 and 4).

``penalty="error_scaled"`` makes the penalty of trial j w_0 ||e_j||^2, so the POILC gain
<e, g> / (w_0 ||e||^2 + ||g||^2) is invariant under e -> c e: a run with r, d -> c r, c d gives
e_j(c) = c e_j(1). With the paper's constant w that holds only if w -> c^2 w as well.
"""

from types import SimpleNamespace

import numpy as np
import pandas as pd
import pytest

from supercav.ilc.constrained import ClippedILC
from supercav.ilc.poilc import PENALTIES, AdaptivePOILC, ClassicalPOILC, penalty_weight
from supercav.ilc.trials import run_trials, run_trials_batch
from supercav.ilc.fast import ADAPTIVE_IMPLEMENTATIONS, CLASSICAL_IMPLEMENTATIONS
from supercav.ilc.gi import gi_lyapunov_bound
from supercav.ilc.lifted import ILCProblem, LiftedPlant
from supercav.studies import penalty as pen

N = 30
N_TRIALS = 40
#: Adaptive paths that accept P_0 = I (spectral and toeplitz need P_0 = 0).
ANY_P0 = ("literal", "auto", "fast", "svd")


def toeplitz_plant(N=N, seed=3):
    """Decaying oscillating impulse response: lower-triangular Toeplitz H with H + H^T indefinite."""
    rng = np.random.default_rng(seed)
    k = np.arange(N)
    col = 0.8 ** k * np.cos(0.9 * k + 0.4) * (1 + 0.2 * rng.standard_normal(N))
    col[0] = 0.6
    return LiftedPlant.from_markov(np.concatenate([[0.0], col]), N)


def problem(c=1.0, plant=None):
    """r and d of a fixed shape, both times c."""
    plant = toeplitz_plant() if plant is None else plant
    t = np.linspace(0.0, 1.0, plant.N)
    return ILCProblem(plant, r=c * np.sin(2 * np.pi * t) ** 2, d=c * 0.3 * np.cos(3 * t), l=1)


def classical(w, implementation, penalty):
    return ClassicalPOILC(w=w, implementation=implementation, penalty=penalty)


def adaptive(w, implementation, penalty, p0="zero", plant=None):
    mu = 0.9 * gi_lyapunov_bound((toeplitz_plant() if plant is None else plant).dense())
    return AdaptivePOILC(w=w, Qd=-1.0, mu=mu, P0=p0, implementation=implementation, penalty=penalty)


def errors(alg, c=1.0):
    return run_trials(alg, problem(c), N_TRIALS).e


def he0_squared():
    p = problem()
    g = p.plant.matvec(p.error(np.zeros(N)))
    return float(g @ g)


ADAPTIVE_CASES = [(impl, "zero") for impl in ADAPTIVE_IMPLEMENTATIONS] + [(impl, "identity") for impl in ANY_P0]


# ---------------------------------------------------------------------------
# the option
# ---------------------------------------------------------------------------
@pytest.mark.parametrize("make", [lambda p: ClassicalPOILC(w=1e-3, penalty=p),
                                  lambda p: AdaptivePOILC(w=1e-3, penalty=p)])
@pytest.mark.parametrize("bad", ["Error_scaled", "scaled", "", None, 1.0])
def test_bad_penalty_names_the_parameter_and_the_choices(make, bad):
    with pytest.raises(ValueError, match=r"penalty must be one of \('constant', 'error_scaled'\)"):
        make(bad)


def test_default_is_the_papers_constant_w():
    assert ClassicalPOILC(w=1e-3).penalty == AdaptivePOILC(w=1e-3).penalty == "constant" == PENALTIES[0]
    e = np.array([3.0, 4.0])
    assert penalty_weight(0.5, "constant", e) == 0.5 and penalty_weight(0.5, "error_scaled", e) == 12.5


def test_the_applied_penalty_and_the_runners_cost_use_w_j():
    """penalty_w = w_0 ||e_j||^2 on every trial; cost_actual = ||e_{j+1}||^2 + w_j alpha^2 = cost_predicted (eq. 47)."""
    w0 = 0.05
    for alg in (classical(w0, "auto", "error_scaled"), adaptive(w0, "auto", "error_scaled")):
        res = run_trials(alg, problem(), N_TRIALS)
        tab, en = res.table, res.error_norms
        np.testing.assert_allclose(tab["penalty_w"].to_numpy()[1:], w0 * en[:-1] ** 2, rtol=1e-14)
        expected = en[1:] ** 2 + tab["penalty_w"].to_numpy()[1:] * tab["alpha"].to_numpy()[1:] ** 2
        np.testing.assert_allclose(tab["cost_actual"].to_numpy()[1:], expected, rtol=1e-14)
        np.testing.assert_allclose(tab["cost_actual"].to_numpy()[1:], tab["cost_predicted"].to_numpy()[1:],
                                   rtol=1e-9, atol=1e-14 * en[0] ** 2)
        # the same run with the constant w = w0 would have a different cost: the runner reads w_j, not alg.w
        assert not np.allclose(tab["cost_actual"].to_numpy()[1:], en[1:] ** 2 + w0 * tab["alpha"].to_numpy()[1:] ** 2)


def test_batch_runner_and_a_wrapper_apply_each_runs_own_penalty():
    w0 = 0.05
    algs = [classical(w0, "auto", "error_scaled"), classical(w0, "auto", "constant"),
            adaptive(w0, "auto", "error_scaled")]
    batch = run_trials_batch(algs, problem(), N_TRIALS)
    alone = [run_trials(a, problem(), N_TRIALS) for a in (classical(w0, "auto", "error_scaled"),
                                                          classical(w0, "auto", "constant"),
                                                          adaptive(w0, "auto", "error_scaled"))]
    for b, a in zip(batch, alone):
        pd.testing.assert_frame_equal(b.table, a.table)
    wide = ClippedILC(classical(w0, "auto", "error_scaled"), -1e9, 1e9)
    assert wide.penalty == "error_scaled"
    clipped = run_trials(wide, problem(), N_TRIALS).table
    np.testing.assert_allclose(clipped["cost_actual"], alone[0].table["cost_actual"], rtol=1e-14)


def test_zero_error_gives_zero_gain_not_nan():
    """w_j = 0 at e = 0: the gain is 0 (nothing to learn), as with a constant w."""
    for alg in (ClassicalPOILC(w=1.0, penalty="error_scaled"), AdaptivePOILC(w=1.0, penalty="error_scaled",
                                                                              lyapunov="exact")):
        alg.reset(LiftedPlant.from_dense(2 * np.eye(3)))
        u, info = alg.update(np.ones(3), np.zeros(3))
        assert info["alpha"] == 0.0 and info["penalty_w"] == 0.0 and np.array_equal(u, np.ones(3))


# ---------------------------------------------------------------------------
# invariance under e -> c e
# ---------------------------------------------------------------------------
def _scaled_gap(make, c):
    """max_j ||e_j(c) / c - e_j(1)|| / ||e_0(1)|| for two runs of fresh algorithms."""
    E1, Ec = errors(make(), 1.0), errors(make(), c)
    return float(np.max(np.linalg.norm(Ec / c - E1, axis=1)) / np.linalg.norm(E1[0]))


@pytest.mark.parametrize("c", [1e-3, 7.5])
@pytest.mark.parametrize("implementation", CLASSICAL_IMPLEMENTATIONS)
def test_error_scaled_classical_is_invariant_under_scaling(implementation, c):
    assert _scaled_gap(lambda: classical(0.05, implementation, "error_scaled"), c) <= 1e-12


@pytest.mark.parametrize("c", [1e-3, 7.5])
@pytest.mark.parametrize("implementation,p0", ADAPTIVE_CASES)
def test_error_scaled_adaptive_is_invariant_under_scaling(implementation, p0, c):
    assert _scaled_gap(lambda: adaptive(0.05, implementation, "error_scaled", p0), c) <= 1e-11


@pytest.mark.parametrize("implementation", CLASSICAL_IMPLEMENTATIONS)
def test_constant_w_classical_is_invariant_only_with_w_times_c2(implementation):
    c, w = 1e-3, 0.1 * he0_squared()  # w comparable with ||H e_0||^2, so that it acts
    E1 = errors(classical(w, implementation, "constant"))
    same_w = errors(classical(w, implementation, "constant"), c)
    scaled_w = errors(classical(c ** 2 * w, implementation, "constant"), c)
    norm0 = np.linalg.norm(E1[0])
    assert np.max(np.linalg.norm(same_w / c - E1, axis=1)) / norm0 > 1e-2  # NOT invariant with w fixed
    assert np.max(np.linalg.norm(scaled_w / c - E1, axis=1)) / norm0 <= 1e-12


@pytest.mark.parametrize("implementation,p0", ADAPTIVE_CASES)
def test_constant_w_adaptive_is_invariant_only_with_w_times_c2(implementation, p0):
    c, w = 1e-3, 1e-3 * he0_squared()
    E1 = errors(adaptive(w, implementation, "constant", p0))
    same_w = errors(adaptive(w, implementation, "constant", p0), c)
    scaled_w = errors(adaptive(c ** 2 * w, implementation, "constant", p0), c)
    norm0 = np.linalg.norm(E1[0])
    assert np.max(np.linalg.norm(same_w / c - E1, axis=1)) / norm0 > 1e-2
    assert np.max(np.linalg.norm(scaled_w / c - E1, axis=1)) / norm0 <= 1e-11


@pytest.mark.parametrize("implementation,p0", ADAPTIVE_CASES)
def test_error_scaled_paths_agree_with_the_literal_one(implementation, p0):
    ref = run_trials(adaptive(0.05, "literal", "error_scaled", p0), problem(), N_TRIALS).error_norms
    got = run_trials(adaptive(0.05, implementation, "error_scaled", p0), problem(), N_TRIALS).error_norms
    np.testing.assert_allclose(got, ref, rtol=1e-9)


# ---------------------------------------------------------------------------
# the closed form of a classical trial
# ---------------------------------------------------------------------------
@pytest.mark.parametrize("penalty,w", [("constant", 0.02), ("error_scaled", 0.05), ("error_scaled", 1e-6)])
@pytest.mark.parametrize("implementation", CLASSICAL_IMPLEMENTATIONS)
def test_classical_trial_closed_form(penalty, w, implementation):
    """||e_{j+1}||^2 = ||e_j||^2 - X^2 (2 w_j + ||H e_j||^2) / (w_j + ||H e_j||^2)^2, X = <e_j, H e_j>."""
    res = run_trials(classical(w, implementation, penalty), problem(), N_TRIALS)
    H = toeplitz_plant().dense()
    E = res.e
    e2 = np.einsum("ij,ij->i", E, E)
    HE = E @ H.T
    X = np.einsum("ij,ij->i", E, HE)[:-1]
    g2 = np.einsum("ij,ij->i", HE, HE)[:-1]
    w_j = w * e2[:-1] if penalty == "error_scaled" else np.full(N_TRIALS, w)
    predicted = e2[:-1] - X ** 2 * (2 * w_j + g2) / (w_j + g2) ** 2
    np.testing.assert_allclose(e2[1:], predicted, rtol=1e-10, atol=1e-14 * e2[0])
    assert np.all(e2[1:] <= e2[:-1] * (1 + 1e-14))  # the decrease the closed form promises (X != 0)
    rho = g2 / (w_j + g2)  # the step against w -> 0, recorded by the runner
    np.testing.assert_allclose(res.table["penalty_rho"].to_numpy()[1:], rho, rtol=1e-12)


def test_error_scaled_keeps_rho_where_the_constant_w_lets_it_fall():
    """The point of the option: with a constant w, rho = ||g||^2 / (w + ||g||^2) falls as ||e|| does;
    with w_j = w_0 ||e_j||^2 it stays as large as at trial 0 when e keeps its direction (H = I here)."""
    plant = LiftedPlant.from_dense(np.eye(4), l=1)
    prob = ILCProblem(plant, r=np.ones(4), d=np.zeros(4), l=1)
    const = run_trials(ClassicalPOILC(w=1.0), prob, 30).table["penalty_rho"].to_numpy()[1:]
    # error-scaled: e_{j+1} = 0.2 e_j; 15 trials keep ||e|| (3e-11) far above rounding of e = r - u
    scaled = run_trials(ClassicalPOILC(w=0.25, penalty="error_scaled"), prob, 15).table["penalty_rho"].to_numpy()[1:]
    # constant: ||e_{j+1}|| = ||e_j|| / (1 + ||e_j||^2), so rho_j = ||e_j||^2 / (1 + ||e_j||^2) ~ 1 / (2 j)
    assert const[0] == pytest.approx(0.8) and const[-1] < 0.02 and np.all(np.diff(const) < 0)
    np.testing.assert_allclose(scaled, 0.8, rtol=1e-12)  # ||g||^2 / (0.25 ||e||^2 + ||g||^2) with g = e


# ---------------------------------------------------------------------------
# the study (supercav.studies.penalty)
# ---------------------------------------------------------------------------
def test_w_grid_spans_six_decades_around_the_default_with_two_points_each():
    grid = pen.w_grid(2.5e-7)
    logs = np.log10(grid)
    assert np.any(grid == 2.5e-7)
    assert logs[-1] - logs[0] >= 6 and np.all(np.diff(logs) <= 0.5 + 1e-12) and np.all(np.diff(logs) > 0)
    assert grid[0] <= 2.5e-9 and grid[-1] >= 2.5e-6  # w / 100 and 10 w are on it
    for bad in (0.0, -1.0, np.inf):
        with pytest.raises(ValueError, match="w_default"):
            pen.w_grid(bad)
    with pytest.raises(ValueError, match="per_decade"):
        pen.w_grid(1.0, per_decade=0)


def _setup(plant=None, w=1e-3):
    plant = toeplitz_plant() if plant is None else plant
    prob = problem(plant=plant)
    return SimpleNamespace(H=plant, problem=prob, dt=0.01), {"w": w, "qd": -1.0, "mu_fraction": 0.9}


def _first_trial(en, fraction=1e-3):
    hit = np.nonzero(en <= fraction * en[0])[0]
    return float(hit[0]) if hit.size else np.nan


def test_w_sensitivity_table_against_independent_runs():
    s, ilc = _setup()
    grid = [1e-6, 1e-3, 1e-1]
    table = pen.w_sensitivity({"toy": s}, ilc, 60, w_values=grid)
    assert list(table.columns[:5]) == ["variant", "method", "w", "trials_to_1e-3", "final_ratio"]
    assert list(table.columns) == list(pen.W_SENSITIVITY_COLUMNS)
    assert list(dict.fromkeys(table["method"])) == list(pen.METHODS)
    assert len(table) == 3 * len(grid) and table["default_w"].sum() == 3
    he0 = he0_squared()
    mu = 0.9 * gi_lyapunov_bound(s.H.dense())
    for _, row in table.iterrows():
        if row.method == "classical POILC":
            alg = ClassicalPOILC(w=row.w, implementation="literal")
        else:
            alg = AdaptivePOILC(w=row.w, Qd=-1.0, mu=mu, P0="zero" if "P0 = 0" in row.method else "identity",
                                implementation="literal")
        en = run_trials(alg, s.problem, 60).error_norms
        t = row["trials_to_1e-3"]
        assert (np.isnan(t) and np.isnan(_first_trial(en))) or t == _first_trial(en)
        final = en[-1] / en[0]
        if final < pen.FINAL_RATIO_FLOOR:
            assert np.isnan(row.final_ratio) and row.final_ratio_below == pen.FINAL_RATIO_FLOOR
        else:
            assert row.final_ratio == pytest.approx(final, rel=1e-8) and np.isnan(row.final_ratio_below)
        assert row.w_rel == pytest.approx(row.w / he0, rel=1e-12)


def test_one_trial_on_the_identity_plant_matches_its_closed_form():
    """H = I: e_1 = w / (w + ||e_0||^2) e_0 for classical POILC, so the ratio grows with w."""
    plant = LiftedPlant.from_dense(np.eye(6), l=1)
    s = SimpleNamespace(H=plant, problem=ILCProblem(plant, r=np.ones(6), d=np.zeros(6), l=1), dt=1.0)
    grid = [0.1, 1.0, 10.0]
    table = pen.w_sensitivity({"I": s}, {"w": 1.0, "qd": -1.0, "mu_fraction": 0.9}, 1, w_values=grid)
    cl = table[table.method == "classical POILC"]
    np.testing.assert_allclose(cl["final_ratio"], [w / (w + 6.0) for w in grid], rtol=1e-12)
    assert (cl["trials_run"] == 1).all() and cl["trials_to_1e-3"].isna().all()


def test_penalty_comparison_finds_a_slowdown_from_w_and_its_removal():
    """A constant w far above ||H e||^2 late in the run throttles the step; w_0 ||e_j||^2 does not."""
    plant = LiftedPlant.from_dense(np.diag([1.0, 0.8, 0.6, 0.5]), l=1)
    s = SimpleNamespace(H=plant, problem=ILCProblem(plant, r=np.ones(4), d=np.zeros(4), l=1), dt=1.0)
    table = pen.penalty_comparison({"diag": (s, {"w": 0.5, "qd": -1.0, "mu_fraction": 0.9})}, 60, w0_factors=(1.0,),
                                   kind="plant")
    assert list(table.columns[:3]) == ["plant", "method", "penalty"]
    const = table[table.penalty == "constant"].set_index("method")
    scaled = table[table.penalty == "error_scaled"].set_index("method")
    np.testing.assert_allclose(scaled["w_rel"], const["w_rel"], rtol=1e-12)  # f = 1: the same penalty at trial 0
    row_c, row_s = const.loc["classical POILC"], scaled.loc["classical POILC"]
    assert row_c["slowdown_from_w"] and row_c["final_rho"] < pen.RHO_SLOW and np.isnan(row_c["trials_to_1e-3"])
    assert row_s["removes_slowdown"] == "yes" and row_s["trials_to_1e-3"] <= 20
    assert set(table["removes_slowdown"]) <= {"", "yes", "no", "no slowdown from w"}
    assert (table.loc[table.penalty == "constant", "removes_slowdown"] == "").all()
    no_slow = table[(table.penalty == "error_scaled") & ~table["slowdown_from_w"].astype(bool)]
    assert (no_slow["removes_slowdown"] == "no slowdown from w").all()


def test_w_sensitivity_figure_draws_never_reached_points_above_the_trials():
    from supercav.report.plots import w_sensitivity_figure

    table = pd.DataFrame({"variant": ["paper"] * 3 + ["consistent"] * 3, "method": ["classical POILC"] * 6,
                          "w": [1e-9, 1e-8, 1e-7] * 2, "trials_to_1e-3": [10, 20, np.nan, 5, 6, 7]})
    fig = w_sensitivity_figure(table, 1e-8, 50, "test")
    ax = fig.axes[0]
    hollow = [ln for ln in ax.lines if ln.get_markerfacecolor() == "none"]
    assert len(hollow) == 1 and np.all(hollow[0].get_ydata() > 50) and list(hollow[0].get_xdata()) == [1e-7]
    assert ax.get_xscale() == "log" and ax.get_ylim()[1] > hollow[0].get_ydata()[0]
    assert any(ln.get_label().startswith("scenario's w") for ln in ax.lines)
