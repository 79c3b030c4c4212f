"""The vehicle model: Jacobian, printed linearisation, trim, zeros, discretisation."""

import numpy as np
import pytest

from supercav.vehicle import model as M


TRIM_POINTS = [M.TrimPoint(), M.TrimPoint(0.02, 0.1, 0.01, -0.005), M.TrimPoint(-0.03, -0.2, 0.02, 0.01)]


@pytest.mark.parametrize("tp", TRIM_POINTS)
def test_consistent_jacobian_against_complex_step(vehicle, tp):
    A, B = M.jacobian_consistent(vehicle, tp)
    A2, B2 = M.jacobian_complex_step(vehicle, tp)
    np.testing.assert_allclose(A, A2, rtol=1e-12, atol=1e-12)
    np.testing.assert_allclose(B, B2, rtol=1e-12, atol=1e-12)


@pytest.mark.parametrize("tp", TRIM_POINTS)
def test_consistent_jacobian_against_central_differences(vehicle, tp):
    z0 = np.r_[tp.x, tp.u]
    J = np.empty((2, 4))
    for k in range(4):
        h = 1e-6
        zp, zm = z0.copy(), z0.copy()
        zp[k] += h
        zm[k] -= h
        J[:, k] = (M.state_derivative(vehicle, zp[:2], zp[2:]) - M.state_derivative(vehicle, zm[:2], zm[2:])) / (2 * h)
    A, B = M.jacobian_consistent(vehicle, tp)
    np.testing.assert_allclose(np.hstack([A, B]), J, rtol=1e-6, atol=1e-6)


def test_paper_variant_against_hand_evaluation(vehicle):
    """eqs. (27)-(28) typed out by hand at the trim alpha = 0.02, q = 0.1, dc = 0.01, df = 0."""
    v = vehicle
    alpha, q, dc = 0.02, 0.1, 0.01
    u, m, I, lc, xf = v.speed, v.mass, v.pitch_inertia, v.cavitator_arm, abs(v.fin_position)
    k1, k2, k3 = v.k1, v.k2, v.k3
    qbar = 0.5 * v.water_density * u ** 2
    Ac = np.pi / 4 * (2 * v.cavitator_radius) ** 2
    rcs = v.fin_effectiveness * k1 * qbar * Ac / u ** 2
    ac = dc + alpha - lc * q / u
    br = ac * dc * 2 * (k3 - k2) + ac ** 2 * 3 * k2 + (k3 - k1)
    bd = ac * dc * 2 * (k3 - k2) + ac ** 2 * (k3 + 2 * k2) + k3
    A = [[(qbar * Ac * br - rcs) / (m * u), (-lc * qbar * Ac / u * br) / (m * u) + 1],
         [(-lc * qbar * Ac * br) / I, (-lc * (-lc * qbar * Ac / u * br)) / I]]
    B = [[qbar * Ac / (m * u) * bd, -rcs * u ** 2 / (m * u)],
         [-qbar * Ac * lc / I * bd, xf / I * rcs * u ** 2]]
    A1, B1 = M.linearize_paper(v, M.TrimPoint(alpha, q, dc, 0.0))
    np.testing.assert_allclose(A1, A, rtol=1e-14)
    np.testing.assert_allclose(B1, B, rtol=1e-14)


def test_all_errata_fixes_give_the_consistent_jacobian(vehicle):
    for tp in TRIM_POINTS:
        A1, B1 = M.linearize_paper(vehicle, tp, fixes=M.PAPER_FIXES)
        A, B = M.jacobian_consistent(vehicle, tp)
        np.testing.assert_allclose(A1, A, rtol=1e-12)
        np.testing.assert_allclose(B1, B, rtol=1e-12)


@pytest.mark.parametrize("given", [dict(delta_c=0.01, delta_f=-0.004), dict(alpha=0.01, q=0.0),
                                   dict(alpha=0.005, q=0.02), dict(delta_c=0.0, q=0.01)])
def test_trim_residual(vehicle, given):
    tp = M.trim(vehicle, **given)
    assert tp.residual < 1e-10
    res = M.state_derivative(vehicle, tp.x, tp.u)
    assert np.max(np.abs(res)) == pytest.approx(tp.residual, abs=1e-15)
    for k, val in given.items():
        assert getattr(tp, k) == val


def test_trim_needs_two_fixed(vehicle):
    with pytest.raises(ValueError, match="exactly two"):
        M.trim(vehicle, alpha=0.1)


@pytest.mark.parametrize("variant", M.VARIANTS)
@pytest.mark.parametrize("channel", M.CHANNELS)
def test_channel_zero_closed_form(vehicle, variant, channel):
    lin = M.linearize(vehicle, variant)
    pz = M.channel_poles_zeros(lin.system(), channel)
    assert len(pz["zeros"]) == 1
    assert pz["zeros"][0].real == pytest.approx(M.two_state_zero(lin.A, lin.B, channel), rel=1e-8, abs=1e-9)
    np.testing.assert_allclose(np.sort(pz["poles"].real), np.sort(np.linalg.eigvals(lin.A).real), rtol=1e-10)


def test_verdicts_as_in_the_notes(vehicle):
    """Printed model: unstable, fin->q non-minimum phase (+0.158); consistent: both minimum phase."""
    tab = M.poles_zeros_table(vehicle, dt=0.01).set_index(["variant", "channel"])
    assert bool(tab.loc[("paper", "fin"), "nonminimum_phase"]) is True
    assert bool(tab.loc[("paper", "fin"), "discrete_nonminimum_phase"]) is True
    assert bool(tab.loc[("consistent", "fin"), "nonminimum_phase"]) is False
    assert bool(tab.loc[("paper", "fin"), "open_loop_stable"]) is False
    assert bool(tab.loc[("consistent", "fin"), "open_loop_stable"]) is True
    z = M.two_state_zero(*M.linearize_paper(vehicle, M.TrimPoint()), "fin")
    assert z == pytest.approx(0.1579, abs=5e-4)
    # with the signed reading of X_fin the printed zero is in the left half-plane (notes §2)
    z_signed = M.two_state_zero(*M.linearize_paper(vehicle, M.TrimPoint(), fin_reading="signed"), "fin")
    assert z_signed < 0


def test_errata_table_confirms_items(vehicle):
    tab = M.errata_table(vehicle)
    assert set(tab["id"]) >= {"E1", "E2", "E3", "E4", "E5", "E6", "E7", "ALL"}
    assert all(s.startswith("confirmed") for s in tab["status"])
    e3 = tab.set_index("id").loc["E3", "effect_on_A_B"]
    assert e3.startswith("A11:")


def test_discretisation_matches_matrix_exponential(vehicle):
    from scipy.linalg import expm
    lin = M.linearize(vehicle, "consistent")
    dt = 0.01
    sysd = M.discretize(lin, dt)
    n = 2
    big = np.zeros((4, 4))
    big[:2, :2], big[:2, 2:] = lin.A, lin.B
    E = expm(big * dt)
    np.testing.assert_allclose(sysd.A, E[:n, :n], rtol=1e-10)
    np.testing.assert_allclose(sysd.B, E[:n, n:], rtol=1e-10)
    with pytest.raises(ValueError, match="dt must be"):
        M.discretize(lin, 0.0)


def test_fin_force_and_moment_signs(vehicle):
    """Positive fin deflection: upward (negative z) tail force and a nose-down moment."""
    assert M.fin_force_z(vehicle, 0.0, 0.0, 0.01) < 0
    assert M.fin_moment_y(vehicle, 0.0, 0.0, 0.01) < 0
    # a downward tail force pitches the nose up
    assert M.fin_moment_y(vehicle, 0.0, 0.0, -0.01) > 0


def test_describe_model_json(vehicle, root):
    import json
    d = M.describe_model(root / "data/vehicles/dzielski_kurdila.toml", "paper")
    json.dumps(d)
    assert d["channels"]["fin"]["nonminimum_phase"] is True
    with pytest.raises(ValueError, match="variant"):
        M.describe_model(root / "data/vehicles/dzielski_kurdila.toml", "nonsense")
