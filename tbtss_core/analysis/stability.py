"""Linear stability (hunting) of the 3D vehicle on rigid track.

The vehicle of a 3D spec (38 DOF a car) on rigid, straight, perfect rails, with the contact of
``model/wheel_rail_geometry.py`` linearised about the centred rolling state: Hertz springs
dp/dδ at the static load, Kalker's linear creep forces (saturation has zero slope there), the
gravitational stiffness W·ε/b₀ and the normal forces' lateral components. With o = U·q + V·q̇
the kinematics and Φ′ their force derivatives, the contact adds K_c = −load·Φ′·U and
C_c = −load·Φ′·V, and

    M q̈ + (C + C_c) q̇ + (K + K_c) q = 0.

The eigenvalues of the first-order system decide stability; the critical speed is the lowest speed
at which one of them (other than the zero eigenvalue of each car's free longitudinal position)
has a positive real part. Everything comes from the same functions the time integration uses, so
the comparison of the two (tests) checks the compiled loop's contact, creep and suspension against
an independent solution method: the eigenvalues of the linear system.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import scipy.linalg as sla
import scipy.optimize

from tbtss_core.dynamics.model3d import WHEELSET_DOFS, _build_train
from tbtss_core.model.wheel_rail_geometry import contact_rows, forces_and_jacobian
from tbtss_core.spec import SimulationSpec


@dataclass
class Eigen:
    """Eigenvalues (1/s) of the linearised vehicle and the DOF names of the state they act on."""

    values: np.ndarray
    vectors: np.ndarray
    dof_names: list[str]

    def least_damped(self, exclude_below: float = 1e-6) -> tuple[complex, int]:
        """The eigenvalue of largest real part among those with |λ| > ``exclude_below``, and its index."""
        keep = np.flatnonzero(np.abs(self.values) > exclude_below)
        k = keep[np.argmax(self.values[keep].real)]
        return self.values[k], int(k)


def linear_matrices(spec: SimulationSpec, speed: float, creep_scale: tuple[float, float, float, float] = (1, 1, 1, 1)
                    ) -> tuple[np.ndarray, np.ndarray, np.ndarray, list[str]]:
    """M, C + C_c, K + K_c of the vehicle of ``spec`` on rigid track at ``speed`` (m/s).

    ``creep_scale`` multiplies Kalker's f11, f22, f23, f33 (e.g. a reduction factor for real
    surfaces, or the kinematic limit of very large coefficients).
    """
    vehicle, wheels, _ = _build_train(spec)
    wheels.creep = wheels.creep * np.asarray(creep_scale, dtype=float)[None, :]
    names = [name.rsplit(".", 1)[0] for name in vehicle.dof_names]
    wheelsets = list(dict.fromkeys(n for n in names if ".wheelset" in n))
    ws_dof = np.array([[vehicle.dof_names.index(f"{ws}.{d}") for d in WHEELSET_DOFS] for ws in wheelsets])
    n = vehicle.n_dof
    rows = contact_rows(wheels, speed, n, ws_dof, None, None)
    o = rows.offset.reshape(-1, 5)  # the centred state: δ_lin = δ₀, everything else zero
    _, jac = forces_and_jacobian(o, wheels)
    blocks = np.zeros((4 * wheels.n_wheels, 5 * wheels.n_wheels))
    for j in range(wheels.n_wheels):
        blocks[4 * j:4 * j + 4, 5 * j:5 * j + 5] = jac[j]
    load = rows.load.toarray()
    k_c = -load @ blocks @ rows.u_rows.toarray()
    c_c = -load @ blocks @ rows.v_rows.toarray()
    return vehicle.mass, vehicle.damping + c_c, vehicle.stiffness + k_c, vehicle.dof_names


def eigenvalues(spec: SimulationSpec, speed: float, creep_scale: tuple[float, float, float, float] = (1, 1, 1, 1)
                ) -> Eigen:
    """Eigenvalues of the linearised vehicle on rigid track at ``speed`` (m/s)."""
    M, C, K, names = linear_matrices(spec, speed, creep_scale)
    n = M.shape[0]
    minv = np.diag(1.0 / np.diag(M))
    A = np.block([[np.zeros((n, n)), np.eye(n)], [-minv @ K, -minv @ C]])
    values, vectors = sla.eig(A)
    return Eigen(values, vectors, names)


def growth_rate(spec: SimulationSpec, speed: float) -> float:
    """Largest real part (1/s) of the eigenvalues at ``speed`` (m/s), the free longitudinal modes excluded."""
    value, _ = eigenvalues(spec, speed).least_damped()
    return float(value.real)


@dataclass
class CriticalSpeed:
    """The critical (hunting) speed and the mode that becomes unstable there."""

    speed_kmh: float
    frequency_hz: float
    dominant_dofs: list[str]


def critical_speed(spec: SimulationSpec, speeds_kmh: np.ndarray | None = None, tolerance_kmh: float = 0.05
                   ) -> CriticalSpeed | None:
    """Lowest speed at which the linearised vehicle on rigid track is unstable.

    Parameters
    ----------
    spec : SimulationSpec
        A 3D spec (its train and contact values are used).
    speeds_kmh : ndarray, optional
        Grid scanned for the first sign change of the growth rate (default 20–1000 km/h every
        10 km/h); the crossing is then located by Brent's method.
    tolerance_kmh : float

    Returns
    -------
    CriticalSpeed or None
        None if stable over the whole grid.
    """
    grid = np.arange(20.0, 1000.1, 10.0) if speeds_kmh is None else np.asarray(speeds_kmh, dtype=float)
    rates = [growth_rate(spec, v / 3.6) for v in grid]
    for k in range(1, grid.size):
        if rates[k - 1] < 0 <= rates[k]:
            v = scipy.optimize.brentq(lambda s: growth_rate(spec, s / 3.6), grid[k - 1], grid[k], xtol=tolerance_kmh)
            eig = eigenvalues(spec, v / 3.6)
            value, index = eig.least_damped()
            shape = np.abs(eig.vectors[: len(eig.dof_names), index])
            order = np.argsort(shape)[::-1][:4]
            return CriticalSpeed(float(v), float(abs(value.imag) / (2 * np.pi)), [eig.dof_names[i] for i in order])
    if rates[0] >= 0:
        raise ValueError(f"the vehicle is unstable already at {grid[0]:g} km/h")
    return None
