"""Static equilibrium of a train on the 3D track at t = 0, and the quasi-static start.

Unknowns: the track state (S/A coordinates, from the unloaded track) and the vehicle DOFs (from
the equilibrium on rigid smooth track) except each car body's x: nothing holds a car
longitudinally but the creep damping, so its longitudinal rigid-body position is fixed at zero
(no net longitudinal static force acts on a car: the radius difference makes equal and opposite
creep forces on the two wheels of a wheelset). Residual:

    R = K u − load·F(o(u)) + Q_static,     o = u_rows·u + offset

(``model/wheel_rail_geometry.py``: F the contact forces of the kinematics o at rest — Hertz with
the contact constraint, and the creep forces of the displacement-dependent creepages, which exist
because the train rolls; Q_static the contact forces of the rigid-track equilibrium, acting on the
vehicle). Newton with the exact sparse Jacobian K − load·Φ′·u_rows (not symmetric: creep). The
start velocities are those of the static solution carried along at the train's speed,
v = V·dU/dx, with dU/dx = −J⁻¹ ∂R/∂x (exact).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import scipy.sparse as sp
import scipy.sparse.linalg as spla

from tbtss_core.model.wheel_rail_geometry import ContactRows, WheelParameters, forces_and_jacobian

#: A static solution whose residual stalls above this fraction of the wheel load is an error.
ACCEPTABLE_RESIDUAL = 1e-10


@dataclass
class Static3DState:
    """Equilibrium at t = 0 over the full state [track; vehicle] (SI)."""

    u: np.ndarray
    v: np.ndarray
    forces: np.ndarray  # (n_w, 4) at rest
    residual: float  # max |R| / max P
    iterations: int


def _block_jacobian(jac: np.ndarray) -> sp.csr_matrix:
    """Block-diagonal (4 n_w × 5 n_w) of the per-wheel dF/do."""
    return sp.block_diag([sp.csr_matrix(j) for j in jac], format="csr")


def static_equilibrium_3d(stiffness: sp.csr_matrix, rows: ContactRows, slope_rows: ContactRows, wheels: WheelParameters,
                          q_static: np.ndarray, free: np.ndarray, speed: float, tolerance: float = 1e-14,
                          max_iterations: int = 50) -> Static3DState:
    """Solve the coupled static problem and the quasi-static start velocities.

    Parameters
    ----------
    stiffness : sparse, shape (n, n)
        Block-diagonal K of track and vehicle.
    rows : ContactRows
        Contact rows at t = 0.
    slope_rows : ContactRows
        d/dx of ``rows`` when the whole train moves forward by dx (rail slopes, irregularity slopes).
    wheels : WheelParameters
    q_static : ndarray, shape (n,)
        Generalised contact forces of the rigid-track equilibrium (vehicle part).
    free : ndarray of bool, shape (n,)
        The unknowns (False: held at zero, the car bodies' x).
    speed : float
        m/s.

    Returns
    -------
    Static3DState
    """
    n = stiffness.shape[0]
    scale = float(np.max(wheels.static_load))
    index = np.flatnonzero(free)
    u = np.zeros(n)

    def evaluate(u):
        o = (rows.u_rows @ u + rows.offset).reshape(-1, 5)
        f, jac = forces_and_jacobian(o, wheels)
        r = stiffness @ u - rows.load @ f.ravel() + q_static
        return r, f, jac

    previous = np.inf
    iterations = 0
    for iterations in range(1, max_iterations + 1):
        r, f, jac = evaluate(u)
        res = np.max(np.abs(r[index])) / scale
        converged = res <= tolerance and iterations > 1
        stalled = iterations > 2 and res < ACCEPTABLE_RESIDUAL and res > 0.5 * previous
        if converged or stalled:
            break
        previous = res
        J = (stiffness - rows.load @ _block_jacobian(jac) @ rows.u_rows).tocsc()[index][:, index]
        du = spla.spsolve(J, -r[index])
        u[index] += du
    r, f, jac = evaluate(u)
    res = float(np.max(np.abs(r[index])) / scale)
    if res > ACCEPTABLE_RESIDUAL:
        raise RuntimeError(f"static equilibrium did not converge (residual {res:.3e} of the wheel load)")
    # d/dx of the residual at fixed state when the train moves forward by dx
    o_dx = (slope_rows.u_rows @ u + slope_rows.offset).reshape(-1, 5)
    df = np.einsum("jab,jb->ja", jac, o_dx)
    dr = -(slope_rows.load @ f.ravel()) - rows.load @ df.ravel()
    J = (stiffness - rows.load @ _block_jacobian(jac) @ rows.u_rows).tocsc()[index][:, index]
    dudx = np.zeros(n)
    dudx[index] = spla.spsolve(J, -dr[index])
    return Static3DState(u=u, v=speed * dudx, forces=f, residual=res, iterations=iterations)
