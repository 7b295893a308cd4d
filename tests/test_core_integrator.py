"""The time-stepping algebra of the kernels on a one-DOF oscillator, against Chung & Hulbert (1993).

The kernels' compiled step pieces (``dynamics/scheme.py``: predictors, history terms, correctors,
the recursion of the out-of-balance force) are run for one step of m ü + k u = 0 from the three
unit states; the eigenvalues of that amplification matrix must be the roots of the scheme's
characteristic polynomial (Chung & Hulbert 1993, from the Newmark relations and the balance at
t_{n+1−α}; written out here, not taken from the code)

    ((1 − α_m)λ + α_m)(λ − 1)² + Ω²((1 − α_f)λ + α_f)[(1 − γ) + γλ + (λ − 1)((½ − β) + βλ)] = 0,

and the spectral radius and period error must follow the closed forms: the trapezoidal rule's
ρ = 1 and Ω̄ = 2 arctan(Ω/2); the high-frequency limits ρ∞ = (1 + α)/(1 − α) of HHT-α and the
chosen ρ∞ of generalised-α; second-order accuracy (period error ∝ Ω²).
"""

import numpy as np
import pytest

from tbtss_core.dynamics.scheme import carry_balance, correct, history_rhs, make_scheme, predict
from tbtss_core.spec import SolverSpec

SCHEMES = {
    "newmark": {"scheme": "newmark"},
    "hht-0.1": {"scheme": "hht", "hht_alpha": -0.1},
    "hht-0.3": {"scheme": "hht", "hht_alpha": -0.3},
    "galpha-0": {"scheme": "generalised-alpha", "rho_infinity": 0.0},
    "galpha-0.5": {"scheme": "generalised-alpha", "rho_infinity": 0.5},
    "galpha-0.8": {"scheme": "generalised-alpha", "rho_infinity": 0.8},
}


def rho_infinity(solver: dict) -> float:
    """Closed-form high-frequency spectral radius (Hilber et al. 1977; Chung & Hulbert 1993)."""
    if solver["scheme"] == "newmark":
        return 1.0
    if solver["scheme"] == "hht":
        alpha = solver["hht_alpha"]
        return (1 + alpha) / (1 - alpha)
    return solver["rho_infinity"]


def amplification(scheme, omega):
    """(u, v, a) after one kernel step from each unit state, m = 1, k = Ω²/Δt² (consistent e, M a)."""
    k = (omega / scheme.dt) ** 2
    s = (1 - scheme.alpha_m) + scheme.oaf * scheme.bdt2 * k
    out = np.empty((3, 3))
    for j in range(3):
        u, v, a = (np.eye(3)[j, i:i + 1].copy() for i in range(3))
        e, ma = -k * u, a.copy()
        up, vp, rhs = np.empty(1), np.empty(1), np.empty(1)
        predict(scheme, u, v, a, up, vp)
        history_rhs(scheme, e, ma, rhs)
        rhs -= scheme.oaf * k * up
        a_new = rhs / s
        correct(scheme, up, vp, a_new, u, v)
        carry_balance(scheme, a_new.copy(), e, ma)
        assert e[0] == pytest.approx(-k * u[0], rel=1e-9, abs=1e-9 * k)  # the recursion stays consistent
        out[:, j] = u[0], v[0], a_new[0]
    return out


def characteristic_roots(scheme, omega):
    beta, gamma, am, af = scheme.beta, scheme.gamma, scheme.alpha_m, scheme.alpha_f
    lam = np.polynomial.Polynomial([0, 1])
    poly = (((1 - am) * lam + am) * (lam - 1) ** 2
            + omega**2 * ((1 - af) * lam + af) * ((1 - gamma) + gamma * lam + (lam - 1) * ((0.5 - beta) + beta * lam)))
    return poly.roots()


def principal_frequency(roots):
    """Ω̄ = arg λ of the complex pair (the oscillating mode; the spurious root is real)."""
    pair = roots[np.abs(roots.imag) > 1e-9 * np.abs(roots)]
    assert pair.size == 2
    return float(np.abs(np.angle(pair[0])))


OMEGAS = np.logspace(-2, 3, 26)


@pytest.mark.parametrize("name", SCHEMES)
def test_kernel_step_has_the_closed_form_eigenvalues(name):
    scheme = make_scheme(SolverSpec.model_validate(SCHEMES[name]).coefficients(), 1e-4)
    for omega in OMEGAS:
        kernel = np.sort_complex(np.linalg.eigvals(amplification(scheme, omega)))
        exact = np.sort_complex(characteristic_roots(scheme, omega))
        # radii, and the principal frequency while the pair is complex (Ω ≤ 1 here)
        assert np.abs(kernel).max() == pytest.approx(np.abs(exact).max(), rel=1e-7, abs=1e-9)
        if omega <= 1.0:
            assert principal_frequency(kernel) == pytest.approx(principal_frequency(exact), rel=1e-6)


@pytest.mark.parametrize("name", SCHEMES)
def test_spectral_radius_tends_to_rho_infinity(name):
    scheme = make_scheme(SolverSpec.model_validate(SCHEMES[name]).coefficients(), 1e-4)
    radius = np.abs(np.linalg.eigvals(amplification(scheme, 1e6))).max()
    assert radius == pytest.approx(rho_infinity(SCHEMES[name]), abs=1e-3)
    # unconditionally stable: ρ ≤ 1 at every Ω
    radii = [np.abs(np.linalg.eigvals(amplification(scheme, om))).max() for om in OMEGAS]
    assert max(radii) <= 1 + 1e-9


def test_trapezoidal_rule_is_undamped_with_the_arctan_period():
    scheme = make_scheme(SolverSpec.model_validate({"scheme": "newmark"}).coefficients(), 1e-4)
    for omega in OMEGAS[OMEGAS < 100]:
        lam = np.linalg.eigvals(amplification(scheme, omega))
        oscillating = lam[np.abs(lam) > 1e-6]  # the third root is 0
        assert np.abs(oscillating) == pytest.approx(1.0, abs=1e-9)
        assert principal_frequency(lam) == pytest.approx(2 * np.arctan(omega / 2), rel=1e-9)


@pytest.mark.parametrize("name", SCHEMES)
def test_second_order_period_error(name):
    scheme = make_scheme(SolverSpec.model_validate(SCHEMES[name]).coefficients(), 1e-4)
    errors = []
    for omega in (0.02, 0.04):
        lam = np.linalg.eigvals(amplification(scheme, omega))
        errors.append(omega / principal_frequency(lam) - 1.0)  # (T̄ − T)/T
    assert errors[0] > 0
    assert errors[1] / errors[0] == pytest.approx(4.0, rel=0.02)
    # and small where the models run (Ω = ωΔt ≤ 0.1: a 160 Hz mode at Δt = 0.1 ms): < 0.5 %
    lam = np.linalg.eigvals(amplification(scheme, 0.1))
    assert 0.1 / principal_frequency(lam) - 1.0 < 5e-3
    if name == "newmark":  # the trapezoidal rule's leading term Ω²/12
        assert errors[0] == pytest.approx(0.02**2 / 12, rel=1e-3)
