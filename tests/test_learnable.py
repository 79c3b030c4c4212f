"""The learnable part of a reference (supercav.ilc.learnable): the split and the extended-precision sigma_min."""

import numpy as np
import pytest
import scipy.linalg

from supercav.ilc.learnable import (learnable_split, needed_digits, relative_to_learnable, smallest_singular,
                                    toeplitz_markov, trials_to_target)
from supercav.ilc.stall import reachable_floor
from supercav.studies import nmp_family as nf


def _null_plant(N=12, seed=3):
    """H = A (I - n n^T) + ... with a known left null direction m: H = (I - m m^T) B for an invertible B."""
    rng = np.random.default_rng(seed)
    B = rng.standard_normal((N, N)) + N * np.eye(N)
    m = rng.standard_normal(N)
    m /= np.linalg.norm(m)
    return (np.eye(N) - np.outer(m, m)) @ B, m


def test_split_against_a_plant_with_a_known_null_direction():
    H, m = _null_plant()
    e0 = np.random.default_rng(4).standard_normal(H.shape[0])
    sp = learnable_split(H, e0)
    assert sp.rank == H.shape[0] - 1
    np.testing.assert_allclose(sp.e_star, (m @ e0) * m, atol=1e-12)  # the floor: the projection on m
    np.testing.assert_allclose(sp.e_learnable + sp.e_star, e0, atol=1e-14)  # e = e_learnable + e*
    assert abs(sp.e_learnable @ sp.e_star) < 1e-12
    u = np.linalg.lstsq(H, sp.e_learnable, rcond=None)[0]  # e_learnable is reached by an input
    assert np.linalg.norm(H @ u - sp.e_learnable) < 1e-10
    assert sp.unlearnable_norm == pytest.approx(reachable_floor(H, e0), rel=1e-10)
    assert sp.learnable_fraction == pytest.approx(np.sqrt(1 - (m @ e0) ** 2 / (e0 @ e0)), rel=1e-12)


def test_relative_to_learnable_and_trials():
    e_star = np.array([0.0, 1.0])
    E = np.array([[2.0, 1.0], [0.2, 1.0], [1e-4, 1.0]])
    np.testing.assert_allclose(relative_to_learnable(E, e_star), [1.0, 0.1, 5e-5])
    assert trials_to_target(relative_to_learnable(E, e_star), 1e-3) == 2
    assert np.isnan(trials_to_target([1.0, 0.5], 1e-3))


def test_mpmath_against_double_precision_where_both_resolve_sigma_min():
    s = nf.member_setup("discrete", 1.1, 120)  # sigma_min / sigma_max ~ 1.1^-120 ~ 1e-5: resolved in double
    H = s.H.dense()
    sv = scipy.linalg.svdvals(H)
    mp = smallest_singular(H, k=1, digits=40)
    assert mp.sigma_ratio[0] == pytest.approx(sv[-1] / sv[0], rel=1e-8)
    U = np.linalg.svd(H)[0]
    assert abs(abs(U[:, -1] @ mp.directions[:, 0]) - 1.0) < 1e-8


def test_mpmath_below_the_double_floor_follows_rho_to_the_minus_N():
    # the discrete member's zero at rho: sigma_min / sigma_max ~ C rho^-N, so the decades per sample tend to log10 rho
    logs = {N: smallest_singular(nf.member_setup("discrete", 2.0, N).H, k=1,
                                 digits=needed_digits([2.0], N, 1)).sigma_ratio_log10[0] for N in (60, 90)}
    assert logs[60] < -16 and logs[90] < logs[60]  # below double precision's floor
    assert (logs[60] - logs[90]) / 30 == pytest.approx(np.log10(2.0), rel=5e-3)  # sigma_max moves a little with N


def test_two_directions_and_bad_input():
    s = nf.member_setup("continuous_rd3", 10.0, 60)  # zeros near -2.95 and 1.87: two tiny singular values
    z = np.asarray(s.system.zeros())
    mp = smallest_singular(s.H, k=2, digits=needed_digits(z, 60, 2))
    assert mp.sigma_ratio_log10[0] < mp.sigma_ratio_log10[1] < -10
    assert abs(mp.directions[:, 0] @ mp.directions[:, 1]) < 1e-10
    H = s.H.dense()  # the smallest direction is a near-null left vector: ||H^T u|| = sigma_min
    assert np.linalg.norm(H.T @ mp.directions[:, 0]) / np.linalg.norm(H, 2) < 1e-12
    with pytest.raises(ValueError, match="lower-triangular Toeplitz"):
        toeplitz_markov(np.ones((3, 3)))
    with pytest.raises(ValueError, match="digits"):
        smallest_singular(H, digits=5)


def test_rounding_level_values_become_bounds():
    import pandas as pd

    from supercav.studies.fair_comparison import ROUNDING_RTOL, rounding_bounds

    df = pd.DataFrame({"N": [100, 100], "extended_precision": [True, False], "sigma_ratio_double": [3e-18, 1e-3],
                       "e0_norm": [2.0, 2.0], "unlearnable_norm": [1e-15, 0.5], "plateau_vs_unlearnable": [1e9, 0.1]})
    out = rounding_bounds(df)
    assert np.isnan(out.loc[0, "sigma_ratio_double"]) and out.loc[0, "sigma_ratio_double_below"] == 100 * np.finfo(float).eps
    assert out.loc[1, "sigma_ratio_double"] == 1e-3 and np.isnan(out.loc[1, "sigma_ratio_double_below"])
    assert np.isnan(out.loc[0, "unlearnable_norm"]) and out.loc[0, "unlearnable_norm_below"] == ROUNDING_RTOL * 2.0
    assert np.isnan(out.loc[0, "plateau_vs_unlearnable"]) and out.loc[1, "plateau_vs_unlearnable"] == 0.1
