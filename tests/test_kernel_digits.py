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
