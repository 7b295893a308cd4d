"""The 3D model (``spec.model == '3d'``): two rails, sleepers and blocks under a train of 38-DOF cars.

Like the vertical model (``vertical.py``, both implement ``protocol.Model``): ``build_model_3d``
does everything that does not depend on the random fields (track mesh and DOF maps, the cars and
their factors, contact parameters, the irregularity of both rails under every wheel at every
step, the recorded DOFs); :meth:`Model3D.start` assembles the track for the fields, factorises
its three systems, finds the static equilibrium and packs the bundles of the compiled loop
(``newmark3d.py``). The run itself is the driver's (``simulate.py``).
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import ClassVar

import numpy as np
import scipy.sparse as sp

from tbtss_core.dynamics import newmark3d
from tbtss_core.dynamics.assembly import (
    controls_of,
    interaction_band,
    reference_pad,
    resolve_records,
    run_geometry,
    scheme_of,
    start_velocities,
    taper,
    unsprung_dofs,
    vehicle_matrices,
    wheel_positions,
    window_length,
)
from tbtss_core.dynamics.banded import FLUSH, BandedFactor
from tbtss_core.dynamics.kernel import State, VehicleMatrices
from tbtss_core.dynamics.protocol import CompiledModel, RunStart
from tbtss_core.dynamics.scheme import effective_matrix
from tbtss_core.dynamics.static3d import Static3DState, static_equilibrium_3d
from tbtss_core.model.contact import static_compression
from tbtss_core.model.creep import creep_coefficients
from tbtss_core.model.irregularity import generate_irregularity
from tbtss_core.model.sparse import lower_banded
from tbtss_core.model.track3d import Track3DModel
from tbtss_core.model.vehicle import VehicleModel, assemble_vehicle, car_description_3d
from tbtss_core.model.wheel_rail_geometry import ContactRows, WheelParameters, contact_rows, forces_and_jacobian
from tbtss_core.presets import hertz_constant
from tbtss_core.spec import VEHICLE_DOF_PATTERN_3D, Simulation3DSpec

#: Longest truncated substitution tried when the window lengths are measured, DOFs.
WINDOW_PROBE = 6000
#: DOFs of one 3D car (body and two bogies × 6, four wheelsets × 5).
CAR_DOFS = 38
#: Order of a wheelset's DOFs in the kernel.
WHEELSET_DOFS = ("x", "y", "z", "rx", "rz")


@dataclass
class Model3D(CompiledModel):
    """Everything of a 3D simulation that does not depend on the random fields (a ``Model``).

    Attributes
    ----------
    spec : Simulation3DSpec
    track : Track3DModel
    vehicle : VehicleModel
        The whole train (38 DOF a car).
    wheel_names : list of str
        ``car1.wheelset1.left``, ``car1.wheelset1.right``, … (wheel 2k, 2k + 1 of wheelset k).
    wheels : WheelParameters
    wheelset_dofs : ndarray of int, shape (n_ws, 5)
        Vehicle DOFs (x, y, z, rx, rz) of each wheelset.
    wheelset_car : ndarray of int, shape (n_ws,)
    wheelset_x0, wheel_x0 : ndarray
        Positions at t = 0, m from the zone start.
    n_steps : int
    irregularity_z, irregularity_y : ndarray, shape (n_steps + 1, n_w)
        Each wheel's rail irregularity (height, lateral position), tapered, m.
    rate_z, rate_y : ndarray, shape (n_steps + 1, n_w) or (1, n_w)
        Their time derivatives at the moving contact (full with ``output.energy``, else only t = 0).
    record_names, record_kind, record_dofs, record_weights, requested_names, record_x
        As in the vertical :class:`~tbtss_core.dynamics.vertical.VerticalModel`.
    coefficients : (β, γ, α_m, α_f)
    car_inverse : ndarray, shape (n_cars, 38, 38)
        S_v⁻¹ of each car, S_v = (1 − α_m)M + (1 − α_f)(γΔt C + βΔt² K).
    car_dof0 : ndarray of int, shape (n_cars,)
    wheelset_compliance : ndarray, shape (n_ws, 4, 5, 5)
        S_v⁻¹ between wheelset i's DOFs and those of the four wheelsets of its car.
    q_static : ndarray, shape (n_v,)
        Contact forces of the rigid-track equilibrium on the vehicle (= −gravity).
    vehicle_matrices : VehicleMatrices
        The kernel's bundle of the vehicle's M, C, K, gravity and q_static (preload).
    """

    spec: Simulation3DSpec
    track: Track3DModel
    vehicle: VehicleModel
    wheel_names: list[str]
    wheels: WheelParameters
    wheelset_dofs: np.ndarray
    wheelset_car: np.ndarray
    wheelset_x0: np.ndarray
    wheel_x0: np.ndarray
    n_steps: int
    irregularity_z: np.ndarray
    irregularity_y: np.ndarray
    rate_z: np.ndarray
    rate_y: np.ndarray
    record_names: list[str]
    record_kind: np.ndarray
    record_dofs: np.ndarray
    record_weights: np.ndarray
    requested_names: dict
    record_x: dict
    coefficients: tuple[float, float, float, float]
    car_inverse: np.ndarray
    car_dof0: np.ndarray
    wheelset_compliance: np.ndarray
    q_static: np.ndarray
    vehicle_matrices: VehicleMatrices = field(repr=False)

    energy_terms: ClassVar[tuple[str, ...]] = ("kinetic", "strain", "hertz", "dissipated", "gravity_work",
                                               "contact_work", "creep_work")
    force_columns: ClassVar[int] = 2
    contact_law: ClassVar[str] = "wheel–rail contact"

    @property
    def n_dof(self) -> int:
        return self.track.n_dof + self.vehicle.n_dof

    @property
    def static_load(self) -> np.ndarray:
        return self.wheels.static_load

    @property
    def prescribed(self) -> np.ndarray:
        return np.zeros(len(self.wheel_names), dtype=bool)

    def start(self, fields: Mapping[str, np.ndarray] | None = None) -> RunStart:
        """Assemble the track for ``fields``, find the equilibrium at t = 0 and pack the kernel bundles."""
        return start_run_3d(self, fields)


def _build_train(spec: Simulation3DSpec) -> tuple[VehicleModel, WheelParameters, list[str]]:
    contact = spec.contact
    bodies, connections, contacts = [], [], []
    radii: list[float] = []
    hertz_constants: list[float] = []
    half_spans: list[float] = []
    x_axle = 0.0
    for index, car in enumerate(spec.train.car_list(), start=1):
        values = car.values()
        b, c, w = car_description_3d(index, values, x_axle)
        bodies += b
        connections += c
        contacts += w
        g = contact.hertz_constant or hertz_constant(values["wheel_radius"], contact.tread)
        hertz_constants += [g] * len(w)
        radii += [values["wheel_radius"]] * len(w)
        half_spans += [values["contact_half_span"]] * len(w)
        x_axle -= values["car_length"]
    vehicle = assemble_vehicle(bodies, connections, contacts)
    load = vehicle.static_wheel_load.copy()
    hertz, radius, b0 = np.array(hertz_constants), np.array(radii), np.array(half_spans)
    creep = np.array([creep_coefficients(p, r, contact.rail_crown_radius, contact.wheel_transverse_radius,
                                         contact.youngs_modulus, contact.poisson_ratio).as_array()
                      for p, r in zip(load, radius, strict=True)])
    side = np.tile([1.0, -1.0], len(contacts) // 2)
    wheels = WheelParameters(side=side, b0=b0, r0=radius, kappa=contact.contact_angle_parameter / b0,
                             tan_angle=math.tan(contact.contact_angle), conicity=contact.conicity, static_load=load,
                             delta0=static_compression(load, hertz), hertz_g=hertz, creep=creep,
                             friction=contact.friction_coefficient,
                             saturate=contact.creep_saturation == "shen-hedrick-elkins")
    return vehicle, wheels, [c.name for c in contacts]


def wheelset_generalised_forces(wheels: WheelParameters, forces: np.ndarray) -> np.ndarray:
    """(x, y, z, rx, rz) forces on each wheelset from its two wheels' F = (N, Fx, H, Mz), shape (n_ws, 5)."""
    s, b0, r0 = wheels.side, wheels.b0, wheels.r0
    n, fx, h, mz = forces.T
    per_wheel = np.column_stack([fx, -h, n, s * b0 * n - r0 * h, -s * b0 * fx + mz])
    return per_wheel[0::2] + per_wheel[1::2]


def build_model_3d(spec: Simulation3DSpec) -> Model3D:
    """Build everything of a 3D run that does not depend on the random fields (pure; reusable)."""
    track_spec, solver, contact = spec.track, spec.solver, spec.contact
    speed = spec.speed
    vehicle, wheels, wheel_names = _build_train(spec)
    nw = len(wheel_names)
    nws = nw // 2
    wheelset_names = [name.rsplit(".", 1)[0] for name in wheel_names[0::2]]
    ws_dof = np.array([[vehicle.dof_names.index(f"{ws}.{d}") for d in WHEELSET_DOFS] for ws in wheelset_names],
                      dtype=np.int64)
    ws_car = np.array([int(ws.split(".")[0][3:]) - 1 for ws in wheelset_names], dtype=np.int64)
    x_front0 = -track_spec.start_before_zone
    wheel_x0 = x_front0 + vehicle.wheel_x0
    ws_x0 = wheel_x0[0::2].copy()
    n_steps, layout, absorbing = run_geometry(spec, wheel_x0)
    track = Track3DModel(layout, track_spec.model_dump(), absorbing)

    # irregularity of each wheel's rail
    t, x_wheels = wheel_positions(spec, wheel_x0, n_steps)
    want_energy = spec.output.energy
    ramp, ramp_rate = taper(speed * t, track_spec.irregularity_taper_length)
    side = wheels.side[None, :]
    if spec.irregularity.spectrum == "none" or not contact.irregularity_components:
        irr_z = np.zeros_like(x_wheels)
        irr_y = np.zeros_like(x_wheels)
        rate_z = np.zeros((n_steps + 1 if want_energy else 1, nw))
        rate_y = rate_z.copy()
    else:
        sample = generate_irregularity(spec.irregularity, float(x_wheels.min()) - 1.0, float(x_wheels.max()) + 1.0)
        used = set(contact.irregularity_components)
        flat = x_wheels.ravel()

        def profile(slope: bool) -> tuple[np.ndarray, np.ndarray]:
            def comp(name):
                if name not in used:
                    return np.zeros(flat.size)
                values = sample.component_slope(name, flat) if slope else sample.component(name, flat)
                return np.asarray(values, dtype=float)
            z = comp("vertical").reshape(x_wheels.shape) + 0.5 * side * comp("cross_level").reshape(x_wheels.shape)
            yv = comp("alignment").reshape(x_wheels.shape) + 0.5 * side * comp("gauge").reshape(x_wheels.shape)
            return z, yv

        z_raw, y_raw = profile(False)
        irr_z = z_raw * ramp[:, None]
        irr_y = y_raw * ramp[:, None]
        if want_energy:
            zs, ys = profile(True)
            rate_z = speed * (zs * ramp[:, None] + z_raw * ramp_rate[:, None])
            rate_y = speed * (ys * ramp[:, None] + y_raw * ramp_rate[:, None])
        else:
            # the start needs the rates at t = 0 only
            zs = np.asarray([sample.component_slope(c, wheel_x0) if c in used else np.zeros(nw)
                             for c in ("vertical", "cross_level", "alignment", "gauge")])
            z0 = (zs[0] + 0.5 * wheels.side * zs[1]) * ramp[0] + z_raw[0] * ramp_rate[0]
            y0 = (zs[2] + 0.5 * wheels.side * zs[3]) * ramp[0] + y_raw[0] * ramp_rate[0]
            rate_z, rate_y = speed * z0[None, :], speed * y0[None, :]

    # records
    names = spec.output.record
    if names is None:
        n_cars = len(spec.train.car_list())
        names = [f"car{k}.body.{d}" for k in range(1, n_cars + 1) for d in ("z", "y")]
        x_pad = reference_pad(spec)
        x_mid = x_pad + 0.5 * track_spec.sleeper_spacing
        names += [f"rail.left.z@x={x_pad}", f"rail.right.z@x={x_pad}", f"rail.left.z@x={x_mid}",
                  f"rail.left.y@x={x_pad}", f"rail.right.y@x={x_pad}", f"sleeper.z@x={x_pad}",
                  f"ballast.left.z@x={x_pad}"]
        if track.has_subgrade:
            names.append(f"subgrade.left.z@x={x_pad}")
    records = resolve_records(names, VEHICLE_DOF_PATTERN_3D, vehicle.dof_names, track)
    record_names, kinds, record_dofs, record_weights, requested, record_x = records

    # vehicle: per-car inverses of S_v and the rigid-track contact forces
    beta, gamma, am, af = solver.coefficients()
    s_v = effective_matrix(scheme_of(spec), vehicle.mass, vehicle.damping, vehicle.stiffness)
    n_cars = vehicle.n_dof // CAR_DOFS
    car_dof0 = np.arange(n_cars, dtype=np.int64) * CAR_DOFS
    outside = s_v.copy()
    car_inverse = np.empty((n_cars, CAR_DOFS, CAR_DOFS))
    for c, d0 in enumerate(car_dof0):
        block = slice(d0, d0 + CAR_DOFS)
        car_inverse[c] = np.linalg.inv(s_v[block, block])
        outside[block, block] = 0.0
    if np.any(outside != 0.0):
        raise AssertionError("the cars of the 3D train are expected to be uncoupled")
    compliance = np.zeros((nws, 4, 5, 5))
    for i in range(nws):
        c = ws_car[i]
        local_i = ws_dof[i] - car_dof0[c]
        for kk in range(4):
            k = 4 * (i // 4) + kk
            compliance[i, kk] = car_inverse[c][np.ix_(local_i, ws_dof[k] - car_dof0[c])]
    q_static = np.zeros(vehicle.n_dof)
    np.add.at(q_static, ws_dof, wheelset_generalised_forces(wheels, wheels.static_forces()))
    # the rigid-track equilibrium carries the normal forces' lateral components only if they cancel
    # on each wheelset (equal left and right loads: a laterally symmetric car)
    unequal = np.abs(wheels.static_load[0::2] - wheels.static_load[1::2]).max() / wheels.static_load.max()
    if unequal > 1e-9:
        raise ValueError(f"the 3d model needs laterally symmetric cars (left and right static wheel loads differ by "
                         f"{unequal:.2e} of the load)")

    return Model3D(spec=spec, track=track, vehicle=vehicle, wheel_names=wheel_names, wheels=wheels,
                   wheelset_dofs=ws_dof, wheelset_car=ws_car, wheelset_x0=ws_x0, wheel_x0=wheel_x0, n_steps=n_steps,
                   irregularity_z=np.ascontiguousarray(irr_z), irregularity_y=np.ascontiguousarray(irr_y),
                   rate_z=np.ascontiguousarray(rate_z), rate_y=np.ascontiguousarray(rate_y),
                   record_names=record_names, record_kind=kinds, record_dofs=record_dofs,
                   record_weights=record_weights, requested_names=requested,
                   record_x=record_x, coefficients=(beta, gamma, am, af), car_inverse=car_inverse, car_dof0=car_dof0,
                   wheelset_compliance=compliance, q_static=q_static,
                   vehicle_matrices=vehicle_matrices(vehicle, q_static))


@dataclass
class InitialState3D:
    """Matrices, factors and the consistent state at t = 0 of one 3D simulation (SI)."""

    fields: dict
    mass: sp.csr_matrix  # full (track systems and vehicle, block-diagonal)
    damping: sp.csr_matrix
    stiffness: sp.csr_matrix
    factors: list[BandedFactor]
    static: Static3DState
    u: np.ndarray
    v: np.ndarray
    a: np.ndarray
    forces: np.ndarray  # (n_w, 4)
    rows: ContactRows
    effective_rows: list[np.ndarray] = field(default_factory=list)  # each system's S in row form, S[i, i − d]


def rows_at(model: Model3D, x_wheels: np.ndarray, z_irr: np.ndarray, y_irr: np.ndarray, slope: bool = False
            ) -> ContactRows:
    """Contact rows of every wheel at positions x_wheels over the full state [track; vehicle].

    With ``slope``, the rail vectors are their x-derivatives and z_irr, y_irr the irregularity
    slopes, and the vehicle parts and constants cancel: the rows' derivative when the train moves.
    """
    track, wheels = model.track, model.wheels
    n = track.n_dof + model.vehicle.n_dof
    rail_w, rail_y = [], []
    for j, x in enumerate(x_wheels):
        bw, by = track.sparse_rail_vectors(float(x), wheels.side[j], slope)
        rail_w.append(bw)
        rail_y.append(by)
    ws = model.wheelset_dofs + track.n_dof
    rows = contact_rows(wheels, model.spec.speed, n, ws, rail_w, rail_y, z_irr, y_irr)
    if not slope:
        return rows
    base = contact_rows(wheels, model.spec.speed, n, ws, None, None, np.zeros_like(z_irr), np.zeros_like(y_irr))
    return ContactRows(rows.u_rows - base.u_rows, rows.v_rows - base.v_rows, rows.offset - base.offset,
                       rows.load - base.load)


def initial_state_3d(model: Model3D, fields: Mapping[str, np.ndarray] | None = None) -> InitialState3D:
    """Assemble the track for ``fields``, factorise its systems, find the static equilibrium at t = 0."""
    spec, track, vehicle = model.spec, model.track, model.vehicle
    speed = spec.speed
    per_sleeper = track.expand_fields(fields)
    values = track.matrices(per_sleeper)
    blocks = {"mass": [], "damping": [], "stiffness": []}
    factors, mass_factors, effective = [], [], []
    for pat, val in zip(track.patterns, values, strict=True):
        mats = {}
        for name in ("mass", "damping", "stiffness"):
            p = pat[name]
            mats[name] = sp.csr_matrix((val[name], p.indices, p.indptr), shape=(pat["n"],) * 2)
            blocks[name].append(mats[name])
        S = effective_matrix(scheme_of(spec), mats["mass"], mats["damping"], mats["stiffness"])
        bandwidth = max(pat["mass"].lower_bandwidth, pat["stiffness"].lower_bandwidth)
        band = lower_banded(S, bandwidth)
        factors.append(BandedFactor.factorise(band, "track matrix"))
        s_rows = np.zeros_like(factors[-1].rows)
        for d in range(bandwidth + 1):  # S[i, i − d] = band[d, i − d]
            s_rows[d:, d] = band[d, :band.shape[1] - d]
        effective.append(s_rows)
        mass_factors.append(BandedFactor.factorise(lower_banded(mats["mass"], bandwidth), "track mass matrix"))
    M = sp.block_diag(blocks["mass"] + [sp.csr_matrix(vehicle.mass)], format="csr")
    C = sp.block_diag(blocks["damping"] + [sp.csr_matrix(vehicle.damping)], format="csr")
    K = sp.block_diag(blocks["stiffness"] + [sp.csr_matrix(vehicle.stiffness)], format="csr")
    n, nt = K.shape[0], track.n_dof

    rows = rows_at(model, model.wheel_x0, model.irregularity_z[0], model.irregularity_y[0])
    slope = rows_at(model, model.wheel_x0, model.rate_z[0] / speed, model.rate_y[0] / speed, slope=True)
    q_static = np.concatenate([np.zeros(nt), model.q_static])
    free = np.ones(n, dtype=bool)
    for d0 in model.car_dof0:  # each car body's longitudinal position is held (no static stiffness)
        assert vehicle.dof_names[d0].endswith(".body.x")
        free[nt + d0] = False
    static = static_equilibrium_3d(K, rows, slope, model.wheels, q_static, free, speed)
    u = static.u.copy()
    v = np.concatenate(start_velocities(spec.solver.start, static.v[:nt], static.v[nt:],
                                        unsprung_dofs(vehicle.dof_names)))
    o = (rows.u_rows @ u + rows.v_rows @ v + rows.offset).reshape(-1, 5)
    forces, _ = forces_and_jacobian(o, model.wheels)
    rhs = rows.load @ forces.ravel() - q_static - C @ v - K @ u
    a = np.empty(n)
    for s, factor in enumerate(mass_factors):
        lo, hi = track.offsets[s], track.offsets[s + 1]
        a[lo:hi] = factor.solve(rhs[lo:hi])
    a[nt:] = rhs[nt:] / np.diag(vehicle.mass)
    for state in (u, v, a):
        state[np.abs(state) < FLUSH] = 0.0
    return InitialState3D(per_sleeper, M, C, K, factors, static, u, v, a, forces, rows, effective)


def _window_lengths(model: Model3D, factors: list[BandedFactor]) -> tuple[int, int, int]:
    """Substitution length of each system's rail loads (``assembly.window_length``)."""
    track = model.track
    xs = np.concatenate([model.wheelset_x0, [0.5 * track.layout.zone_length]])
    keys = (("Sv_w",), ("Sl_y",), ("A_w", "A_y"))
    lengths = []
    for s, factor in enumerate(factors):
        lo, hi = track.offsets[s], track.offsets[s + 1]
        loads = [(dofs - lo, weights) for x in xs for key in keys[s]
                 for dofs, weights in [track.rail_vectors(float(x))[key]]]
        block = (hi - lo) // max(track.layout.n_sleepers, 1) + 1
        lengths.append(window_length(factor.rows, loads, block, WINDOW_PROBE))
    return tuple(lengths)


def _wheelset_band(model: Model3D, windows: tuple[int, int, int]) -> int:
    """Largest |i − k| of wheelsets that interact within one step (same car or overlapping windows)."""
    track = model.track
    ns = track.layout.n_sleepers
    reach = max((window / ((track.offsets[s + 1] - track.offsets[s]) / ns) + 2) * track.layout.sleeper_spacing
                for s, window in enumerate(windows))
    same_car = model.wheelset_car[:, None] == model.wheelset_car[None, :]
    return interaction_band(model.wheelset_x0, 2 * reach, same_car)


def contact_power(model: Model3D, rows: ContactRows, u: np.ndarray, v: np.ndarray, forces: np.ndarray,
                  x_wheels: np.ndarray, rate_z: np.ndarray, rate_y: np.ndarray) -> tuple[float, float]:
    """Power of the contact on the bodies, Σ N·∂δ/∂t (traction) + the creep forces' power, and the latter (W)."""
    track, wheels = model.track, model.wheels
    speed = model.spec.speed
    power = 0.0
    creep_power = 0.0
    nt = track.n_dof
    o = (rows.u_rows @ u + rows.offset).reshape(-1, 5)
    for j, x in enumerate(x_wheels):
        s = wheels.side[j]
        bw, by = track.physical_rail_vectors(float(x), s, slope=True)
        _, by_value = track.physical_rail_vectors(float(x), s)
        lever = s * wheels.tan_angle + wheels.kappa[j] * o[j, 1]
        ddelta = speed * (bw @ u[:nt]) + rate_z[j] - lever * (speed * (by @ u[:nt]) + rate_y[j])
        n_, fx, h, mz = forces[j]
        fy = n_ * lever - h
        d = model.wheelset_dofs[j // 2] + nt
        lv = v[d[0]] - s * wheels.b0[j] * v[d[4]]
        y_rate = v[d[1]] + wheels.r0[j] * v[d[3]] - by_value @ v[:nt]
        creep = fx * lv + fy * y_rate + mz * v[d[4]]
        power += n_ * ddelta + creep
        creep_power += creep
    return power, creep_power


def bay_rows(track: Track3DModel) -> np.ndarray:
    """First system-local row of each sleeper bay in each system, shape (3, n_sleepers + 1).

    Bay b holds the rail nodes from sleeper b up to (not including) sleeper b + 1 and sleeper b's
    stack; each system is numbered bay by bay (``track3d._number``), so a bay range is a row range.
    """
    ns, ne = track.layout.n_sleepers, track.layout.elements_per_bay
    out = np.empty((3, ns + 1), dtype=np.int64)
    for s, node_dof in enumerate((track.sv_w, track.sl_v, track.a_w)):
        out[s, :ns] = node_dof[np.arange(ns) * ne] - track.offsets[s]
        out[s, ns] = track.offsets[s + 1] - track.offsets[s]
    return out


def _bay_of(track: Track3DModel, rows_of_bays: np.ndarray, dofs: np.ndarray) -> np.ndarray:
    """The bay of each DOF of the combined track vector (any shape)."""
    system = track.system_of_dof[dofs]
    local = dofs - np.asarray(track.offsets)[system]
    bays = np.empty(dofs.shape, dtype=np.int64)
    for s in range(3):
        at = system == s
        bays[at] = np.searchsorted(rows_of_bays[s], local[at], side="right") - 1
    return bays


def _springs_by_bay(track: Track3DModel, groups: tuple, rows_of_bays: np.ndarray
                    ) -> tuple[tuple, tuple[np.ndarray, np.ndarray, np.ndarray], int]:
    """The spring groups sorted by their rearmost bay, each group's first spring per bay, and the
    most bays a spring spans beyond its rearmost one."""
    ns = track.layout.n_sleepers
    s1, s2, s4 = groups[0:3], groups[3:9], groups[9:13]
    dofs = (s1[0][:, None].astype(np.int64), np.column_stack([s2[0], s2[1]]).astype(np.int64),
            s4[0].astype(np.int64))
    sorted_groups, pointers, reach = [], [], 0
    for group, d in zip((s1, s2, s4), dofs, strict=True):
        bays = _bay_of(track, rows_of_bays, d) if d.size else np.zeros((0, 1), dtype=np.int64)
        key = bays.min(axis=1) if d.size else np.zeros(0, dtype=np.int64)
        if d.size:
            reach = max(reach, int((bays.max(axis=1) - key).max()))
        order = np.argsort(key, kind="stable")
        sorted_groups += [np.ascontiguousarray(a[order]) for a in group]
        pointers.append(np.searchsorted(key[order], np.arange(ns + 1), side="left").astype(np.int64))
    return tuple(sorted_groups), (pointers[0], pointers[1], pointers[2]), reach


def _recorded_track_xs(model: Model3D) -> np.ndarray:
    """x of the recorded track DOFs, ascending and unique (empty if no track DOF is recorded), m."""
    track_rows = model.record_kind == 0
    used = model.record_dofs[track_rows][model.record_weights[track_rows] != 0.0]
    return np.unique(model.track.dof_x[used]).astype(float)


def _kernel_track(model: Model3D, start: InitialState3D, windows: tuple[int, int, int]) -> newmark3d.Track3D:
    """The kernel's track bundle for one run (springs of the run's fields, the three factors, windows,
    the track window)."""
    track, lay = model.track, model.track.layout
    solver = model.spec.solver
    # the window re-factorises its rear in copies of the factors; without it they are never written
    copy = np.copy if solver.track_window else np.asarray
    u32 = np.uint32
    f0, f1, f2 = start.factors
    rows_of_bays = bay_rows(track)
    springs, (p1, p2, p4), reach = _springs_by_bay(track, track.spring_groups(start.fields), rows_of_bays)
    record_xs = _recorded_track_xs(model)
    order = np.argsort(track.lumped_mass_dofs, kind="stable")
    lm_dofs = track.lumped_mass_dofs[order]
    lm_ptr = np.stack([np.searchsorted(lm_dofs, track.offsets[s] + rows_of_bays[s]) for s in range(3)]).astype(np.int64)
    return newmark3d.Track3D(
        track.beam_dof0.astype(u32), track.beam_stiffness, track.beam_damping, track.beam_mass,
        track.torsion_dof.astype(u32), track.torsion_stiffness, track.torsion_damping, track.torsion_mass,
        *springs, lm_dofs.astype(u32), np.ascontiguousarray(track.lumped_mass[order]), track.sv_w,
        track.sl_v, track.a_w, np.asarray(track.offsets, dtype=np.int64), f0.rows, f0.inv_d, f1.rows, f1.inv_d,
        f2.rows, f2.inv_d, bool(model.spec.track.rail_damping > 0), float(lay.x_start), float(lay.element_length),
        float(model.spec.track.rail_head_above_axis),
        np.array([windows[0], windows[1], windows[2], windows[2]], dtype=np.int64),
        bool(solver.track_window), float(solver.track_window_ahead), float(solver.track_window_behind),
        float(model.spec.track.sleeper_spacing), int(lay.elements_per_bay), rows_of_bays,
        p1, p2, p4, int(reach), lm_ptr, np.zeros(1, dtype=np.int64), *start.effective_rows,
        *[copy(x) for f in start.factors for x in (f.rows, f.inv_d)],
        int(round(solver.track_window_layer / model.spec.track.sleeper_spacing)), float(solver.track_window_damping),
        np.ascontiguousarray(start.mass.diagonal()[:track.n_dof]), np.array([0, lay.n_sleepers], dtype=np.int64),
        record_xs, float(solver.track_window_reach), float(solver.track_window_record_margin))


def window_rows(track: newmark3d.Track3D, wheels: newmark3d.Wheels3D, step: int, dt: float, speed: float
                ) -> list[tuple[int, int]]:
    """The combined-vector rows [a, b) of each track system the window integrates at step ``step``."""
    lo, hi = newmark3d._bays_at(step, dt, speed, track, wheels)
    return [newmark3d._rows_of(track, s, lo, hi) for s in range(3)]


def _kernel_wheels(model: Model3D, band: int) -> newmark3d.Wheels3D:
    wh = model.wheels
    return newmark3d.Wheels3D(
        wh.side, wh.b0, wh.r0, wh.kappa, wh.static_load, wh.delta0, wh.hertz_g, np.ascontiguousarray(wh.creep),
        float(wh.tan_angle), float(wh.conicity), float(wh.friction), bool(wh.saturate), model.wheelset_dofs,
        model.wheelset_car, model.wheelset_x0, model.irregularity_z, model.irregularity_y, model.rate_z, model.rate_y,
        int(band))


def _start_energy_3d(model: Model3D, start: InitialState3D) -> tuple[np.ndarray, np.ndarray]:
    """The energy row at t = 0 and the kernel's energy state (dissipation, contact and creep power)."""
    M, C, K, rows = start.mass, start.damping, start.stiffness, start.rows
    u, v, uv = start.u, start.v, start.u[model.track.n_dof:]
    o = (rows.u_rows @ u + rows.offset).reshape(-1, 5)
    delta = np.maximum(o[:, 0] + 0.5 * model.wheels.kappa * o[:, 1] ** 2, 0.0)
    hertz0 = float(np.sum(0.4 * delta**2.5 / model.wheels.hertz_g**1.5))
    gravity0 = float(model.vehicle.gravity_load @ uv)
    strain0 = 0.5 * u @ (K @ u) + float((model.q_static + model.vehicle.gravity_load) @ uv)
    energy = np.array([0.5 * v @ (M @ v), strain0, hertz0, 0.0, gravity0, 0.0, 0.0])
    power, creep_power = contact_power(model, rows, u, v, start.forces, model.wheel_x0, model.rate_z[0],
                                       model.rate_y[0])
    return energy, np.array([0.0, 0.0, v @ (C @ v), power, 0.0, creep_power])


def start_run_3d(model: Model3D, fields: Mapping[str, np.ndarray] | None = None) -> RunStart:
    """:meth:`Model3D.start`: the run's kernel bundles and state at t = 0."""
    start = initial_state_3d(model, fields)
    nt = model.track.n_dof
    u, v, a = start.u.copy(), start.v.copy(), start.a.copy()
    windows = _window_lengths(model, start.factors)
    band = _wheelset_band(model, windows)
    cars = newmark3d.CarSolve(model.car_inverse, model.car_dof0, CAR_DOFS, model.wheelset_compliance)
    kernel_track, kernel_wheels = _kernel_track(model, start, windows), _kernel_wheels(model, band)
    dt, speed = model.spec.solver.dt, model.spec.speed
    first = window_rows(kernel_track, kernel_wheels, 0, dt, speed)
    if kernel_track.window:  # the track outside the window at t = 0 is held at rest in its static position
        inside = np.zeros(nt, dtype=bool)
        for a_row, b_row in first:
            inside[a_row:b_row] = True
        for x in (v, a):
            x[:nt][~inside] = 0.0
    at, av = a[:nt].copy(), a[nt:].copy()
    mat, mav = start.mass[:nt, :nt] @ at, model.vehicle.mass @ av
    force = np.ascontiguousarray(start.forces.copy())
    state = State(u[:nt].copy(), v[:nt].copy(), at, mat.copy(), mat, u[nt:].copy(), v[nt:].copy(), av, mav.copy(),
                  mav, force)
    arguments = (scheme_of(model.spec), controls_of(model.spec), kernel_track, model.vehicle_matrices, cars,
                 kernel_wheels)
    energy, energy_state = _start_energy_3d(model, start) if model.spec.output.energy else (None, np.zeros(6))
    recorded = np.column_stack([force[:, 0], model.wheels.side * force[:, 2]])
    track = model.track
    metadata = {
        "start": model.spec.solver.start,
        "track_system_dofs": {name: track.offsets[s + 1] - track.offsets[s]
                              for s, name in enumerate(("S_vert", "S_lat", "A"))},
        "track_bandwidths": [f.bandwidth for f in start.factors],
        "creep_coefficients": {name: dict(zip(("f11", "f22", "f23", "f33"), row.tolist(), strict=True))
                               for name, row in zip(model.wheel_names, model.wheels.creep, strict=True)},
        "static_residual": start.static.residual, "static_iterations": start.static.iterations,
        "window_dofs": list(windows), "wheelset_band": band,
        "track_window": {"on": kernel_track.window, "ahead_m": kernel_track.window_ahead,
                         "behind_m": kernel_track.window_behind, "reach_m": kernel_track.window_reach,
                         "record_margin_m": kernel_track.record_margin,
                         "rear_limit_x": float(kernel_track.record_xs[0]) if kernel_track.record_xs.size else None,
                         "rows_at_start": sum(b - a for a, b in first),
                         "rows_at_end": sum(b - a for a, b in window_rows(kernel_track, kernel_wheels, model.n_steps,
                                                                           dt, speed))}}
    return RunStart(arguments, state, recorded, energy, energy_state, metadata)
