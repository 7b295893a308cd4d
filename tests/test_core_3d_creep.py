"""Contact ellipse, Kalker coefficients and the wheel's force law (parameters.md §3.2)."""

import numpy as np
import pytest

from tbtss_core.model.creep import creep_coefficients, hertz_ellipse, kalker_coefficients, wheel_forces

STEEL = {"youngs_modulus": 2.1e11, "poisson_ratio": 0.3}


def test_ellipse_and_coefficients_reproduce_the_worked_example():
    # parameters.md §3.2: N = 70 kN, wheel 0.43 m, rail crown 0.30 m → a = 6.15 mm, b = 4.84 mm,
    # a/b = 1.27, C11 = 4.57, C22 = 4.09, C23 = 1.81; f11 = 11.0 MN, f22 = 9.8 MN, f23 = 23.8 kN·m
    c = creep_coefficients(70e3, 0.43, 0.30, None, **STEEL)
    assert c.ellipse.a == pytest.approx(6.15e-3, abs=0.005e-3)
    assert c.ellipse.b == pytest.approx(4.84e-3, abs=0.005e-3)
    k = kalker_coefficients(c.ellipse.a / c.ellipse.b, 0.3)
    assert (k["C11"], k["C22"], k["C23"]) == pytest.approx((4.57, 4.09, 1.81), abs=0.01)
    assert c.f11 == pytest.approx(11.0e6, rel=0.005)
    assert c.f22 == pytest.approx(9.8e6, rel=0.01)
    assert c.f23 == pytest.approx(23.8e3, rel=0.005)


def test_equal_curvatures_give_a_circle_of_hertz_radius():
    # a wheel of radius r on a rail crown of the same radius is two cylinders crossed at right
    # angles: a sphere of radius r on a flat, a = (3N·r/(4E*))^{1/3} with E* = E/(2(1 − ν²))
    n, r = 70e3, 0.43
    e = hertz_ellipse(n, r, r, None, **STEEL)
    radius = (3 * n * r / (4 * 2.1e11 / (2 * (1 - 0.3**2)))) ** (1 / 3)
    assert e.a == pytest.approx(e.b, rel=1e-12) and e.a == pytest.approx(radius, rel=1e-12)


def test_table_nodes_and_poisson_rows():
    # at a node of the table and a tabulated ν the interpolation returns the table's value
    assert kalker_coefficients(1.0, 0.25)["C11"] == pytest.approx(4.12)
    assert kalker_coefficients(0.5, 0.5)["C23"] == pytest.approx(1.07)
    assert kalker_coefficients(1 / 0.5, 0.0)["C33"] == pytest.approx(0.958)  # b/a = 0.5
    with pytest.raises(ValueError):
        kalker_coefficients(0.05, 0.3)


def test_coefficients_follow_the_normal_force_as_the_compression():
    # ab ∝ N^{2/3} ∝ δ (Hertz): the law's coefficients at δ equal the ellipse's at N(δ)
    g, p = 4.22e-8, 76e3
    delta0 = g * p ** (2 / 3)
    f_p = creep_coefficients(p, 0.46, 0.30, None, **STEEL).as_array()
    for n in (20e3, 76e3, 150e3):
        delta = g * n ** (2 / 3)
        f_n = creep_coefficients(n, 0.46, 0.30, None, **STEEL).as_array()
        out, jac = np.zeros(4), np.zeros((4, 5))
        # pure longitudinal, lateral and spin creepage in turn: Fx = −f11 ξx, Fy = −f22 ξy, Mz = −f33 ξsp
        wheel_forces(np.array([delta, 0.0, 1e-4, 0.0, 0.0]), 0.0, 0.0, g, delta0, f_p, 0.3, False, out, jac)
        assert out[0] == pytest.approx(n, rel=1e-12)
        assert -out[1] / 1e-4 == pytest.approx(f_n[0], rel=1e-9)
        wheel_forces(np.array([delta, 0.0, 0.0, 1e-4, 0.0]), 0.0, 0.0, g, delta0, f_p, 0.3, False, out, jac)
        assert out[2] / 1e-4 == pytest.approx(f_n[1], rel=1e-9)  # H = −Fy with no contact angle
        assert out[3] / 1e-4 == pytest.approx(f_n[2], rel=1e-9)  # Mz = f23 ξy
        wheel_forces(np.array([delta, 0.0, 0.0, 0.0, 1e-3]), 0.0, 0.0, g, delta0, f_p, 0.3, False, out, jac)
        assert -out[3] / 1e-3 == pytest.approx(f_n[3], rel=1e-9)


@pytest.mark.parametrize("saturate", [False, True])
def test_force_law_jacobian_matches_finite_differences(saturate):
    g, p = 4.22e-8, 76e3
    delta0 = g * p ** (2 / 3)
    f = creep_coefficients(p, 0.46, 0.30, None, **STEEL).as_array()
    args = (0.025, 6.7, g, delta0, f, 0.3, saturate)
    o = np.array([0.9 * delta0, 1e-3, 2e-4, -3e-4, 1e-3])
    out, jac = np.zeros(4), np.zeros((4, 5))
    wheel_forces(o, *args, out, jac)
    numeric = np.zeros((4, 5))
    for k in range(5):
        h = 1e-6 * abs(o[k])
        plus, minus, scratch = np.zeros(4), np.zeros(4), np.zeros((4, 5))
        wheel_forces(o + h * np.eye(5)[k], *args, plus, scratch)
        wheel_forces(o - h * np.eye(5)[k], *args, minus, scratch)
        numeric[:, k] = (plus - minus) / (2 * h)
    assert np.abs(jac - numeric).max() < 1e-6 * np.abs(jac).max()


def test_saturation_caps_the_resultant_at_mu_n_and_vanishes_off_the_rail():
    g, p, mu = 4.22e-8, 76e3, 0.3
    delta0 = g * p ** (2 / 3)
    f = creep_coefficients(p, 0.46, 0.30, None, **STEEL).as_array()
    out, jac = np.zeros(4), np.zeros((4, 5))
    for creep in (1e-4, 1e-3, 1e-2, 1e-1):
        wheel_forces(np.array([delta0, 0.0, creep, creep, 0.0]), 0.0, 0.0, g, delta0, f, mu, True, out, jac)
        assert np.hypot(out[1], out[2]) <= mu * p * (1 + 1e-12)
    # at β = 1 (the linear resultant equals μN) the Shen–Hedrick–Elkins factor is 1 − 1/3 + 1/27
    xi = mu * p / f[0]
    wheel_forces(np.array([delta0, 0.0, xi, 0.0, 0.0]), 0.0, 0.0, g, delta0, f, mu, True, out, jac)
    assert -out[1] == pytest.approx(mu * p * (1 - 1 / 3 + 1 / 27), rel=1e-12)
    wheel_forces(np.array([-1e-6, 0.0, 1e-3, 1e-3, 1e-3]), 0.025, 6.7, g, delta0, f, mu, True, out, jac)
    assert np.all(out == 0.0) and np.all(jac == 0.0)
