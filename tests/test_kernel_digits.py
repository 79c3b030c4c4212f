"""The digits a table or data product keeps so that it does not depend on the CPU's vector kernels
(issue 32, item 2: ``supercav.report.tables.digits_fixed``, ``significant``, ``quantized``)."""

import numpy as np
import pytest

from supercav.report.tables import NPZ_DIGITS_KEY, digits_fixed, quantized, significant, write_npz


def test_digits_fixed_keeps_a_margin_of_100_over_the_kernel_difference():
    assert [digits_fixed(d) for d in (4.4e-9, 1e-11, 2.5e-10, 5.9e-15, 1e-20, 0.5)] == [6, 9, 7, 12, 12, 1]
    for d in (3e-12, 7e-9, 1e-5):  # the rounding step 10^-digits (relative) is at least 100 d
        assert 10.0 ** -digits_fixed(d) >= 100 * d > 10.0 ** -(digits_fixed(d) + 1)
    with pytest.raises(ValueError, match="kernel_difference"):
        digits_fixed(0.0)


def test_values_a_kernel_difference_apart_round_alike():
    rng = np.random.default_rng(32)
    x = rng.lognormal(size=2000) * 10.0 ** rng.integers(-12, 3, size=2000)
    y = x * (1 + 4.4e-9 * rng.uniform(-1, 1, size=x.size))  # the measured GI residual difference
    same = significant(x, digits_fixed(4.4e-9)) == significant(y, digits_fixed(4.4e-9))
    assert same.mean() > 0.98  # a flip needs a value within 4.4e-9 of a rounding boundary: ~1 in 100
    assert np.all(np.abs(significant(x, 6) - x) <= 5e-6 * np.abs(x))


def test_quantized_is_a_grid_of_the_largest_magnitude():
    a = np.array([[6.4, -1.234567891234567e-3], [3e-17, np.nan]])
    q = quantized(a, 12)
    step = 1e-11  # 12 digits of 6.4
    finite = np.isfinite(a)
    assert np.all(np.abs(q[finite] - a[finite]) <= step / 2 * (1 + 1e-9))
    assert q[1, 0] == 0.0 and not np.signbit(q[1, 0]) and np.isnan(q[1, 1])
    np.testing.assert_array_equal(quantized(q, 12), q)  # idempotent
    assert quantized(np.arange(3), 2).dtype.kind == "i"


def test_write_npz_states_its_precision(tmp_path):
    H = np.array([[1.0, 2.0 / 3.0], [1e-18, 0.0]])
    with np.load(write_npz(tmp_path / "a.npz", significant_digits=12, H=H, n=np.int64(5))) as z:
        assert int(z[NPZ_DIGITS_KEY]) == 12 and int(z["n"]) == 5
        np.testing.assert_array_equal(z["H"], quantized(H, 12))
        assert z["H"][0, 1] != H[0, 1] and abs(z["H"][0, 1] - H[0, 1]) <= 5e-12
    with np.load(write_npz(tmp_path / "b.npz", H=H)) as z:
        assert NPZ_DIGITS_KEY not in z.files and np.array_equal(z["H"], H)
    assert NPZ_DIGITS_KEY == "significant_digits"  # the parameter's name: no array can take it


# --------------------------------------------------------------------------------------
# notebooks 02 and 05 (issue 32, items 1 and 2)
# --------------------------------------------------------------------------------------
def _noisy_geometric(rate, n, rng, noise=1e-16):
    """||e_j|| of a run contracting by ``rate`` per trial down to rounding level, with noise of
    ``noise`` ||e_0|| (absolute) as another CPU's kernels would give."""
    en = np.maximum(rate ** np.arange(n), 1e-15)
    return np.abs(en + noise * rng.standard_normal(n))


def test_resolved_worst_ratio_is_the_same_under_rounding_noise():
    from supercav.studies import section3 as s3
    rng = np.random.default_rng(2)
    for rate in (0.665, 0.3, 0.95):
        a, b = _noisy_geometric(rate, 200, rng), _noisy_geometric(rate, 200, rng)
        # the full-precision ratio over the noise floor differs between the two "CPUs" ...
        assert s3.worst_ratio_above_floor(a, 1e-13) != s3.worst_ratio_above_floor(b, 1e-13)
        # ... the resolved one does not, and it is the contraction to its digits
        ra, rb = s3.resolved_worst_ratio(a), s3.resolved_worst_ratio(b)
        assert ra == rb and abs(ra - rate) <= 10.0 ** -(s3.ratio_digits(2e-3) - 1) * rate
    # a pair with one norm at the floor does not count; a rise above the floor does
    assert s3.resolved_worst_ratio([1.0, 0.5, 1e-14, 0.9e-14]) == 0.5
    assert s3.resolved_worst_ratio([1.0, 1.06, 0.5]) == 1.06
    assert np.isnan(s3.resolved_worst_ratio([1.0, 1e-12]))
    # a ratio keeps the digits that noise of ROUNDING_BOUND ||e_0|| in its norms leaves it
    assert s3.resolved_worst_ratio([1.0, 2e-9, 1.2345678e-9]) == 0.617
    assert s3.resolved_worst_ratio([1.0, 0.61234567891234]) == 0.612345678912


def test_comparison_columns_of_a_run_at_the_noise_floor_do_not_depend_on_the_noise():
    from types import SimpleNamespace
    import pandas as pd
    from supercav.studies import section3 as s3
    rng = np.random.default_rng(3)
    tables = []
    for _ in range(2):
        en = _noisy_geometric(0.665, 60, rng)
        n = en.size
        res = SimpleNamespace(error_norms=en, method="m", u=np.zeros((n, 3)),
                              table=pd.DataFrame({"trial": np.arange(n)}), diverged_at=None)
        tables.append(s3.comparison_table({"m": res}, 0.01))
    cols = ["worst_ratio", "worst_ratio_above_floor", "monotone"]
    pd.testing.assert_frame_equal(tables[0][cols], tables[1][cols])
    # every pair contracts alike, so the pairs near the floor (2 digits) are rivals of the maximum
    assert tables[0]["worst_ratio"].iloc[0] == 0.67 and bool(tables[0]["monotone"].iloc[0])


def test_figures_draw_the_unresolved_values_at_their_floor():
    from supercav.studies import section3 as s3
    rng = np.random.default_rng(4)
    a, b = (_noisy_geometric(0.665, 80, rng) for _ in range(2))
    floor = s3.FIGURE_FLOOR * a[0]
    np.testing.assert_array_equal(s3.at_floor(a, floor)[a > 1e3 * floor], a[a > 1e3 * floor])
    assert s3.at_floor(a, floor).min() == floor
    # below the floor both "CPUs" draw the same points; above it they differ by < 1e-6 relative
    low = (a < floor) | (b < floor)
    assert np.array_equal(s3.at_floor(a, floor)[low & (a < floor) & (b < floor)],
                          s3.at_floor(b, floor)[low & (a < floor) & (b < floor)])
    hi = (a > floor) & (b > floor)
    assert np.max(np.abs(a[hi] - b[hi]) / a[hi]) < 1e-5


def test_first_near_max_is_a_stable_argmax_over_near_ties():
    from supercav.studies import case2
    rng = np.random.default_rng(5)
    # a radius that saturates at 1 (as prop1_radius's unstructured radius does from trial ~47)
    r = 1.0 - np.exp(-np.linspace(0.0, 60.0, 100))
    firsts = {case2.first_near_max(r * (1 + 1e-12 * rng.standard_normal(r.size))) for _ in range(20)}
    argmaxes = {int(np.argmax(r * (1 + 1e-12 * rng.standard_normal(r.size)))) for _ in range(20)}
    assert len(firsts) == 1 and len(argmaxes) > 1
    (i,) = firsts
    assert r[i] >= 1 - case2.MAX_TIE_RTOL and r[i - 1] < 1 - case2.MAX_TIE_RTOL  # the first within the tolerance
    assert case2.first_near_max([0.5, 0.9, 0.7]) == 1


def test_digits_of_notebooks_02_and_05_are_those_of_the_measured_differences():
    from supercav.studies import case2, section3 as s3
    assert (s3.SLOWEST_MODE_DIGITS, s3.GRADIENT_FINAL_RATIO_DIGITS) == (5, 7)
    assert (case2.CONVERGENCE_DIGITS, case2.EQ60_DIGITS, case2.RADIUS_DIGITS, case2.STEP_COST_DIGITS) == (9, 9, 10, 9)
    t = case2.convergence_table([{"case": "a", "e_1": 0.0642812148719, "final_ratio": 4.34294389986e-4, "delta_norm": 0.2}])
    assert t["e_1"].iloc[0] == 0.0642812149 and t["final_ratio"].iloc[0] == 4.34294390e-4 and t["delta_norm"].iloc[0] == 0.2
