"""Linearised wheel–rail geometry of the 3D model: kinematics and force map of each wheel.

Wheel j (side s = +1 left, −1 right) of a wheelset with DOFs (x, y, z, rx, rz), rolling-circle
half span b₀ and radius r₀, on its rail at the contact's x. The wheel's contact point moves by
z_wc = z + s·b₀·rx vertically and y_wc = y + r₀·rx laterally (it lies r₀ below the axle); the
rail by w_rc (deflection under the wheel) and y_rc (lateral displacement of the rail head,
v − h·φ); the rail carries the irregularity (z_irr, y_irr). Then (``docs/model.md`` §13):

    Δy    = y_wc − y_rc − y_irr                                       lateral offset on the rail
    δ_lin = δ₀ + w_rc + z_irr − z_wc + s·tanδ₀·Δy                     normal compression (linear part)
    δ     = δ_lin + ½κ·Δy²,   κ = ε/b₀                               (contact constraint to 2nd order)
    ξx    = (ẋ − s·b₀·ṙz)/V − s·λ·(Δy_L + Δy_R)/(2r₀)                 rolling radius difference 2λy
    ξy    = (ẏ_wc − ẏ_rc)/V − rz                                      lateral creepage
    ξsp   = ṙz/V − κ·Δy/r₀                                            spin from the contact angle change

The wheel's forces F = (N, Fx, H, Mz) — normal force, longitudinal creep force on the wheel,
lateral force on the rail H = N·(s·tanδ₀ + κΔy) − Fy (the normal force's lateral component
minus the lateral creep force), spin moment — act on the wheelset as (x, y, z, rx, rz)
= (Fx, −H, N, s·b₀·N − r₀·H, −s·b₀·Fx + Mz) and on the rail as −N down and H sideways. In terms
of the observation rows this is Q = N·(Z_wc − R_w) + H·(R_y − Y_wc) + Fx·LV + Mz·Ψ: the
normal part is the gradient of the Hertz potential of δ(u) (energy-consistent contact
constraint; its curvature is the gravitational stiffness W·ε/b₀), the creep part the power
F·V·∂ξ/∂q̇ of the creep forces.

Everything here builds sparse matrices over the full state [track (S/A); vehicle] for the static
solution, the plain reference loop and the stability analysis; the compiled kernel
(``dynamics/newmark3d.py``) evaluates the same expressions wheelset by wheelset.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import scipy.sparse as sp

from tbtss_core.model.creep import wheel_forces


@dataclass
class WheelParameters:
    """Per-wheel contact parameters (arrays of shape (n_w,) unless said), SI.

    Wheel 2k is the left and 2k + 1 the right wheel of wheelset k.
    """

    side: np.ndarray
    b0: np.ndarray
    r0: np.ndarray
    kappa: np.ndarray
    tan_angle: float
    conicity: float
    static_load: np.ndarray
    delta0: np.ndarray
    hertz_g: np.ndarray
    creep: np.ndarray  # (n_w, 4): f11, f22, f23, f33 at the static load
    friction: float
    saturate: bool

    @property
    def n_wheels(self) -> int:
        return self.side.size

    def kernel_array(self) -> np.ndarray:
        """``wp`` of the kernel: (n_w, 13) = side, b0, r0, κ, tanδ₀, λ, P, δ₀, G, f11, f22, f23, f33."""
        n = self.n_wheels
        return np.ascontiguousarray(np.column_stack([
            self.side, self.b0, self.r0, self.kappa, np.full(n, self.tan_angle), np.full(n, self.conicity),
            self.static_load, self.delta0, self.hertz_g, self.creep]))

    def static_forces(self) -> np.ndarray:
        """F = (N, Fx, H, Mz) of the rigid-track equilibrium: (P, 0, s·tanδ₀·P, 0), shape (n_w, 4)."""
        out = np.zeros((self.n_wheels, 4))
        out[:, 0] = self.static_load
        out[:, 2] = self.side * self.tan_angle * self.static_load
        return out


def forces_and_jacobian(o: np.ndarray, wheels: WheelParameters) -> tuple[np.ndarray, np.ndarray]:
    """Contact forces (n_w, 4) and d F / d o (n_w, 4, 5) for kinematics o (n_w, 5)."""
    n = wheels.n_wheels
    forces = np.zeros((n, 4))
    jac = np.zeros((n, 4, 5))
    for j in range(n):
        wheel_forces(np.ascontiguousarray(o[j], dtype=float), wheels.side[j] * wheels.tan_angle, wheels.kappa[j],
                     wheels.hertz_g[j], wheels.delta0[j], np.ascontiguousarray(wheels.creep[j]), wheels.friction,
                     wheels.saturate, forces[j], jac[j])
    return forces, jac


@dataclass
class ContactRows:
    """Observation rows and offsets of every wheel over a state of size n (sparse, CSR).

    ``u_rows`` (5 n_w × n) and ``v_rows`` (5 n_w × n) give o = u_rows·u + v_rows·v + offset for
    the linear kinematics (δ_lin, Δy, ξx, ξy, ξsp) of each wheel (rows 5j … 5j + 4), ``load``
    (n × 4 n_w) the generalised forces Q = load·F of F = (N, Fx, H, Mz) of each wheel.
    """

    u_rows: sp.csr_matrix
    v_rows: sp.csr_matrix
    offset: np.ndarray
    load: sp.csr_matrix


SparseVector = tuple[np.ndarray, np.ndarray]  # (indices, values) over the state


def _combine(*terms: tuple[float, SparseVector]) -> SparseVector:
    """Σ factor·vector of sparse vectors (duplicates summed later by the sparse matrix)."""
    idx = [np.asarray(v[0], dtype=np.int64) for _, v in terms]
    val = [factor * np.asarray(v[1], dtype=float) for factor, v in terms]
    return (np.concatenate(idx) if idx else np.zeros(0, dtype=np.int64),
            np.concatenate(val) if val else np.zeros(0))


def contact_rows(wheels: WheelParameters, speed: float, n: int, wheelset_dofs: np.ndarray,
                 rail_w: list[SparseVector] | None, rail_y: list[SparseVector] | None,
                 z_irr: np.ndarray | None = None, y_irr: np.ndarray | None = None) -> ContactRows:
    """Build the observation rows of every wheel.

    Parameters
    ----------
    wheels : WheelParameters
    speed : float
        m/s.
    n : int
        Size of the state vector.
    wheelset_dofs : ndarray of int, shape (n_ws, 5)
        State indices of each wheelset's (x, y, z, rx, rz).
    rail_w, rail_y : list of (indices, values), one per wheel, or None
        Sparse b_w (deflection) and b_y (head lateral) vectors of each wheel's rail at its x; None
        for a rigid track.
    z_irr, y_irr : ndarray, shape (n_w,), optional
        Irregularity of each wheel's rail at this time.

    Returns
    -------
    ContactRows
    """
    nw = wheels.n_wheels
    offset = np.zeros(5 * nw)
    z_irr = np.zeros(nw) if z_irr is None else z_irr
    y_irr = np.zeros(nw) if y_irr is None else y_irr
    t0, lam = wheels.tan_angle, wheels.conicity
    empty: SparseVector = (np.zeros(0, dtype=np.int64), np.zeros(0))
    u_rows: list[SparseVector] = [empty] * (5 * nw)
    v_rows: list[SparseVector] = [empty] * (5 * nw)
    loads: list[SparseVector] = [empty] * (4 * nw)
    relative = []
    for j in range(nw):
        dx, dy, dz, drx, drz = wheelset_dofs[j // 2]
        s, b0, r0 = wheels.side[j], wheels.b0[j], wheels.r0[j]
        z_wc = (np.array([dz, drx]), np.array([1.0, s * b0]))
        y_wc = (np.array([dy, drx]), np.array([1.0, r0]))
        lv = (np.array([dx, drz]), np.array([1.0, -s * b0]))
        psi = (np.array([drz]), np.array([1.0]))
        r_w = rail_w[j] if rail_w is not None else empty
        r_y = rail_y[j] if rail_y is not None else empty
        dy_row = _combine((1.0, y_wc), (-1.0, r_y))
        relative.append(dy_row)
        u_rows[5 * j] = _combine((1.0, r_w), (-1.0, z_wc), (s * t0, dy_row))
        offset[5 * j] = wheels.delta0[j] + z_irr[j] - s * t0 * y_irr[j]
        u_rows[5 * j + 1] = dy_row
        offset[5 * j + 1] = -y_irr[j]
        v_rows[5 * j + 2] = _combine((1.0 / speed, lv))
        v_rows[5 * j + 3] = _combine((1.0 / speed, dy_row))
        u_rows[5 * j + 3] = _combine((-1.0, psi))
        v_rows[5 * j + 4] = _combine((1.0 / speed, psi))
        u_rows[5 * j + 4] = _combine((-wheels.kappa[j] / r0, dy_row))
        offset[5 * j + 4] = wheels.kappa[j] / r0 * y_irr[j]
        loads[4 * j] = _combine((1.0, z_wc), (-1.0, r_w))
        loads[4 * j + 1] = lv
        loads[4 * j + 2] = _combine((1.0, r_y), (-1.0, y_wc))
        loads[4 * j + 3] = psi
    for j in range(nw):
        partner = j + 1 if j % 2 == 0 else j - 1
        s, r0 = wheels.side[j], wheels.r0[j]
        factor = -s * lam / (2 * r0)
        u_rows[5 * j + 2] = _combine((factor, relative[j]), (factor, relative[partner]))
        offset[5 * j + 2] = s * lam / (2 * r0) * (y_irr[j] + y_irr[partner])

    def matrix(rows: list[SparseVector], shape: tuple[int, int], transpose: bool = False) -> sp.csr_matrix:
        r = np.concatenate([np.full(v[0].size, k) for k, v in enumerate(rows)])
        c = np.concatenate([v[0] for v in rows])
        d = np.concatenate([v[1] for v in rows])
        if transpose:
            r, c = c, r
        return sp.csr_matrix((d, (r, c)), shape=shape)

    return ContactRows(matrix(u_rows, (5 * nw, n)), matrix(v_rows, (5 * nw, n)), offset,
                       matrix(loads, (n, 4 * nw), transpose=True))
