"""Tangential wheel–rail contact: Hertz ellipse, Kalker's linear creep coefficients, saturation.

Paper Eq. 2 (Kalker's linear theory) in the contact frame of one wheel:

    Fx = −f11·ξx,   Fy = −f22·ξy − f23·ξsp,   Mz = f23·ξy − f33·ξsp

with the creepages ξx (longitudinal), ξy (lateral), ξsp (spin, 1/m) and the coefficients of
parameters.md §3.2 computed from the Hertz contact ellipse of semi-axes a (rolling direction) and
b (lateral): f11 = G·ab·C11, f22 = G·ab·C22, f23 = G·(ab)^{3/2}·C23, f33 = G·(ab)²·C33, with
G = E/(2(1+ν)) and Kalker's C_ij(a/b, ν) from the §3.2 table.

The ellipse's shape (a/b) depends on the curvatures only and its size grows as N^{1/3}, so
ab ∝ N^{2/3}. With the Hertz law N = (δ/G_H)^{3/2} this is exactly ab ∝ δ: at a compression δ,
f11 and f22 are their values at the static load P times δ/δ₀ (δ₀ the static compression), f23
times (δ/δ₀)^{3/2} and f33 times (δ/δ₀)². The coefficients therefore follow the normal force,
vanish on loss of contact and stay differentiable in δ, which the implicit contact solution needs.

Optional saturation (Shen, Hedrick & Elkins 1983; parameters.md §3.2): with β = |(Fx, Fy)|/(μN),
the linear forces are scaled by ε = 1 − β/3 + β²/27 for β ≤ 3 and by 1/β above, so that the
resultant never exceeds μN.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import scipy.optimize
import scipy.special
from numba import njit

# parameters.md §3.2: Kalker's coefficients; 19 columns: a/b = 0.1 … 1.0, then b/a = 0.9 … 0.1;
# rows ν = 0, 0.25, 0.5 (C22 at ν = 0 equals C11; C33 is marked [M] there, not verified).
_KALKER = {
    "C11": ((2.51, 2.59, 2.68, 2.78, 2.88, 2.98, 3.09, 3.19, 3.29, 3.40, 3.51, 3.65, 3.82, 4.06, 4.37, 4.84, 5.57,
             6.96, 10.7),
            (3.31, 3.37, 3.44, 3.53, 3.62, 3.72, 3.81, 3.91, 4.01, 4.12, 4.22, 4.36, 4.54, 4.78, 5.10, 5.57, 6.34,
             7.78, 11.7),
            (4.85, 4.81, 4.80, 4.82, 4.83, 4.91, 4.97, 5.05, 5.12, 5.20, 5.30, 5.42, 5.58, 5.80, 6.11, 6.57, 7.34,
             8.82, 12.9)),
    "C22": ((2.51, 2.59, 2.68, 2.78, 2.88, 2.98, 3.09, 3.19, 3.29, 3.40, 3.51, 3.65, 3.82, 4.06, 4.37, 4.84, 5.57,
             6.96, 10.7),
            (2.52, 2.63, 2.75, 2.88, 3.01, 3.14, 3.28, 3.41, 3.54, 3.67, 3.81, 3.99, 4.21, 4.50, 4.90, 5.48, 6.40,
             8.14, 12.8),
            (2.53, 2.66, 2.81, 2.98, 3.14, 3.31, 3.48, 3.65, 3.82, 3.98, 4.16, 4.39, 4.67, 5.04, 5.56, 6.31, 7.51,
             9.79, 16.0)),
    "C23": ((0.334, 0.483, 0.607, 0.720, 0.827, 0.930, 1.03, 1.13, 1.23, 1.33, 1.44, 1.58, 1.76, 2.01, 2.35, 2.88,
             3.79, 5.72, 12.2),
            (0.473, 0.603, 0.715, 0.823, 0.929, 1.03, 1.14, 1.25, 1.36, 1.47, 1.59, 1.75, 1.95, 2.23, 2.62, 3.24, 4.32,
             6.63, 14.6),
            (0.731, 0.809, 0.889, 0.977, 1.07, 1.18, 1.29, 1.40, 1.51, 1.63, 1.77, 1.94, 2.18, 2.50, 2.96, 3.70, 5.01,
             7.89, 18.0)),
    "C33": ((6.42, 3.46, 2.49, 2.02, 1.74, 1.56, 1.43, 1.34, 1.27, 1.21, 1.16, 1.10, 1.05, 1.01, 0.958, 0.912, 0.868,
             0.828, 0.795),
            (8.28, 4.27, 2.96, 2.32, 1.93, 1.68, 1.50, 1.37, 1.27, 1.19, 1.11, 1.04, 0.965, 0.892, 0.819, 0.747, 0.674,
             0.601, 0.526),
            (11.7, 5.66, 3.72, 2.77, 2.22, 1.86, 1.60, 1.42, 1.27, 1.16, 1.06, 0.954, 0.852, 0.751, 0.650, 0.549,
             0.446, 0.341, 0.228)),
}
_NU_NODES = (0.0, 0.25, 0.5)
_RATIO_NODES = np.round(np.arange(1, 11) * 0.1, 10)  # a/b for the first 10 columns, b/a for the rest (reversed)


def kalker_coefficients(a_over_b: float, poisson_ratio: float) -> dict[str, float]:
    """Kalker's C11, C22, C23, C33 at an ellipse ratio a/b (a in the rolling direction) and ν.

    Linear interpolation along the table's own abscissa (a/b for a/b ≤ 1, b/a above) and
    quadratic (Lagrange) interpolation in ν through ν = 0, 0.25, 0.5.

    Raises
    ------
    ValueError
        If a/b is outside the table (0.1 … 10) or ν outside [0, 0.5].
    """
    g = float(a_over_b)
    if not 0.1 - 1e-12 <= g <= 10.0 + 1e-12:
        raise ValueError(f"contact ellipse a/b = {g:.4g} is outside Kalker's table (0.1 … 10)")
    if not 0.0 <= poisson_ratio <= 0.5:
        raise ValueError(f"poisson_ratio = {poisson_ratio} outside [0, 0.5]")
    if g <= 1.0:
        columns, abscissa = slice(0, 10), _RATIO_NODES
        x = g
    else:
        columns, abscissa = slice(9, 19), _RATIO_NODES[::-1]  # b/a = 1.0, 0.9, …, 0.1
        x = 1.0 / g
    nu = poisson_ratio
    n0, n1, n2 = _NU_NODES
    weights = ((nu - n1) * (nu - n2) / ((n0 - n1) * (n0 - n2)), (nu - n0) * (nu - n2) / ((n1 - n0) * (n1 - n2)),
               (nu - n0) * (nu - n1) / ((n2 - n0) * (n2 - n1)))
    out = {}
    for name, rows in _KALKER.items():
        column = sum(w * np.asarray(row)[columns] for w, row in zip(weights, rows, strict=True))
        if g <= 1.0:
            out[name] = float(np.interp(x, abscissa, column))
        else:
            out[name] = float(np.interp(x, abscissa[::-1], column[::-1]))
    return out


@dataclass(frozen=True)
class ContactEllipse:
    """Hertz contact ellipse: semi-axes a (rolling direction) and b (lateral), m."""

    a: float
    b: float
    eccentricity: float


def hertz_ellipse(normal_force: float, rolling_radius: float, rail_crown_radius: float,
                  wheel_transverse_radius: float | None, youngs_modulus: float, poisson_ratio: float) -> ContactEllipse:
    """The Hertz ellipse of a wheel on a rail (same material), parameters.md §3.2.

    Principal relative curvatures: rolling direction A_x = 1/(2 r0) (the rail is straight along x),
    lateral B_y = ½(1/R_w + 1/R_r) (R_w < 0 for a concave tread, None for a straight one). With A
    the smaller and B the larger of the two, e solves B/A = [E(e)/(1−e²) − K(e)]/[K(e) − E(e)],
    m = [2E(e)/(π(1−e²))]^{1/3}, n = m·√(1−e²), and the semi-axis along the smaller curvature is
    m·[3N(1−ν²)/(2E(A+B))]^{1/3}, the other n·[…]^{1/3}.

    Parameters
    ----------
    normal_force : float
        N, > 0.
    rolling_radius, rail_crown_radius : float
        m.
    wheel_transverse_radius : float or None
        m (negative: concave).
    youngs_modulus, poisson_ratio : float

    Returns
    -------
    ContactEllipse
    """
    curvature_x = 0.5 / rolling_radius
    curvature_y = 0.5 * (1.0 / rail_crown_radius + (0.0 if wheel_transverse_radius is None
                                                    else 1.0 / wheel_transverse_radius))
    if curvature_y <= 0:
        raise ValueError("the wheel tread is more conformal than the rail crown: no contact ellipse")
    small, large = min(curvature_x, curvature_y), max(curvature_x, curvature_y)
    ratio = large / small
    if ratio - 1.0 < 1e-6:
        e = 0.0  # (a circle to 1e-6: B/A − 1 = O(e²))
    else:
        def mismatch(e: float) -> float:
            m = e * e
            k, ee = scipy.special.ellipk(m), scipy.special.ellipe(m)
            return (ee / (1 - m) - k) / (k - ee) - ratio

        e = scipy.optimize.brentq(mismatch, 1e-3, 1 - 1e-12, xtol=1e-15, rtol=1e-14)
    m_param = e * e
    elliptic_e = scipy.special.ellipe(m_param)
    m_c = (2 * elliptic_e / (np.pi * (1 - m_param))) ** (1 / 3)
    n_c = m_c * np.sqrt(1 - m_param)
    scale = (3 * normal_force * (1 - poisson_ratio**2) / (2 * youngs_modulus * (small + large))) ** (1 / 3)
    along_small, along_large = m_c * scale, n_c * scale
    if curvature_x <= curvature_y:
        a, b = along_small, along_large  # the longer semi-axis lies along the rolling direction
    else:
        a, b = along_large, along_small
    return ContactEllipse(float(a), float(b), float(e))


@dataclass(frozen=True)
class CreepCoefficients:
    """Kalker's f11, f22 (N), f23 (N·m), f33 (N·m²) of one wheel at its static load, and the ellipse."""

    f11: float
    f22: float
    f23: float
    f33: float
    ellipse: ContactEllipse

    def as_array(self) -> np.ndarray:
        return np.array([self.f11, self.f22, self.f23, self.f33])


def creep_coefficients(normal_force: float, rolling_radius: float, rail_crown_radius: float,
                       wheel_transverse_radius: float | None, youngs_modulus: float,
                       poisson_ratio: float) -> CreepCoefficients:
    """f11 = G·ab·C11, f22 = G·ab·C22, f23 = G·(ab)^{3/2}·C23, f33 = G·(ab)²·C33 (parameters.md §3.2)."""
    ellipse = hertz_ellipse(normal_force, rolling_radius, rail_crown_radius, wheel_transverse_radius,
                            youngs_modulus, poisson_ratio)
    c = kalker_coefficients(ellipse.a / ellipse.b, poisson_ratio)
    shear = youngs_modulus / (2 * (1 + poisson_ratio))
    ab = ellipse.a * ellipse.b
    return CreepCoefficients(shear * ab * c["C11"], shear * ab * c["C22"], shear * ab**1.5 * c["C23"],
                             shear * ab**2 * c["C33"], ellipse)


@njit(cache=True)
def wheel_forces(o, side_slope, kappa, hertz_g, delta0, f, mu, saturate, out, jac):
    """Contact forces of one wheel from its kinematics, and their derivatives.

    Parameters
    ----------
    o : ndarray, shape (5,)
        (δ_lin, Δy, ξx, ξy, ξsp): the linear part of the normal compression (m), the lateral
        offset of the wheel's contact point from its rail head (m), the creepages (–, –, 1/m).
    side_slope : float
        s·tan δ₀ (s = +1 left, −1 right): the slope of the contact constraint at Δy = 0.
    kappa : float
        ε/b₀ (1/m): the curvature of the constraint; the compression is δ = δ_lin + ½κΔy².
    hertz_g, delta0 : float
        Hertz constant G (m/N^{2/3}) and static compression δ₀ = G·P^{2/3} (m).
    f : ndarray, shape (4,)
        f11, f22, f23, f33 at the static load.
    mu : float
        Friction coefficient (saturation only).
    saturate : bool
        Shen–Hedrick–Elkins saturation.
    out : ndarray, shape (4,)
        Written: (N, Fx, H, Mz): the normal force (N, compression > 0), the longitudinal creep force
        on the wheel (N), the lateral force of the wheel on its rail H = N·(s·tanδ₀ + κΔy) − Fy (N,
        +y), and the spin creep moment on the wheel (N·m).
    jac : ndarray, shape (4, 5)
        Written: d out / d o.
    """
    for i in range(4):
        out[i] = 0.0
        for k in range(5):
            jac[i, k] = 0.0
    dy = o[1]
    delta = o[0] + 0.5 * kappa * dy * dy
    if delta <= 0.0:
        return
    ratio = delta / hertz_g
    root = np.sqrt(ratio)
    n = ratio * root
    dn = 1.5 * root / hertz_g
    r = delta / delta0
    rr = np.sqrt(r)
    f11 = f[0] * r
    f22 = f[1] * r
    f23 = f[2] * r * rr
    f33 = f[3] * r * r
    d11 = f[0] / delta0
    d22 = f[1] / delta0
    d23 = 1.5 * f[2] * rr / delta0
    d33 = 2.0 * f[3] * r / delta0
    xx, xy, xs = o[2], o[3], o[4]
    fx = -f11 * xx
    fy = -f22 * xy - f23 * xs
    mz = f23 * xy - f33 * xs
    # derivatives w.r.t. (δ, ξx, ξy, ξsp)
    fx_d, fx_x, fx_y, fx_s = -d11 * xx, -f11, 0.0, 0.0
    fy_d, fy_x, fy_y, fy_s = -d22 * xy - d23 * xs, 0.0, -f22, -f23
    mz_d, mz_x, mz_y, mz_s = d23 * xy - d33 * xs, 0.0, f23, -f33
    if saturate:
        res = np.sqrt(fx * fx + fy * fy)
        cap = mu * n
        beta = res / cap
        if beta <= 3.0:
            eps = 1.0 - beta / 3.0 + beta * beta / 27.0
            deps = -1.0 / 3.0 + 2.0 * beta / 27.0
        else:
            eps = 1.0 / beta
            deps = -1.0 / (beta * beta)
        if res > 1e-300:
            # β = |F|/(μN): dβ = (Fx dFx + Fy dFy)/(|F| μN) − β dN/N
            bx = fx / (res * cap)
            by = fy / (res * cap)
            b_d = bx * fx_d + by * fy_d - beta * dn / n
            b_x = bx * fx_x + by * fy_x
            b_y = bx * fx_y + by * fy_y
            b_s = bx * fx_s + by * fy_s
        else:
            b_d = b_x = b_y = b_s = 0.0
        fx_d, fx_x, fx_y, fx_s = (eps * fx_d + fx * deps * b_d, eps * fx_x + fx * deps * b_x,
                                  eps * fx_y + fx * deps * b_y, eps * fx_s + fx * deps * b_s)
        fy_d, fy_x, fy_y, fy_s = (eps * fy_d + fy * deps * b_d, eps * fy_x + fy * deps * b_x,
                                  eps * fy_y + fy * deps * b_y, eps * fy_s + fy * deps * b_s)
        mz_d, mz_x, mz_y, mz_s = (eps * mz_d + mz * deps * b_d, eps * mz_x + mz * deps * b_x,
                                  eps * mz_y + mz * deps * b_y, eps * mz_s + mz * deps * b_s)
        fx *= eps
        fy *= eps
        mz *= eps
    lever = side_slope + kappa * dy
    h = n * lever - fy
    out[0] = n
    out[1] = fx
    out[2] = h
    out[3] = mz
    # chain rule: dδ/dδ_lin = 1, dδ/dΔy = κΔy
    kd = kappa * dy
    jac[0, 0] = dn
    jac[0, 1] = dn * kd
    jac[1, 0] = fx_d
    jac[1, 1] = fx_d * kd
    jac[1, 2] = fx_x
    jac[1, 3] = fx_y
    jac[1, 4] = fx_s
    h_d = dn * lever - fy_d
    jac[2, 0] = h_d
    jac[2, 1] = h_d * kd + n * kappa
    jac[2, 2] = -fy_x
    jac[2, 3] = -fy_y
    jac[2, 4] = -fy_s
    jac[3, 0] = mz_d
    jac[3, 1] = mz_d * kd
    jac[3, 2] = mz_x
    jac[3, 3] = mz_y
    jac[3, 4] = mz_s
