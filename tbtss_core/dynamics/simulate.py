"""``build_model(spec)`` and ``simulate(model_or_spec, fields=None)``.

``build_model`` does everything that does not depend on the random fields once (track mesh and
DOF map, vehicle matrices and their factor, the irregularity under every wheel at every step, the
recorded-DOF map); ``simulate`` assembles the track for the given fields, factorises it, finds
the static equilibrium and runs the compiled time loop.
"""

from __future__ import annotations

import math
import re
import time as _time
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field

import numpy as np
import scipy.sparse as sp

from tbtss_core.dynamics import newmark
from tbtss_core.dynamics.banded import FLUSH, BandedFactor, forward_window
from tbtss_core.dynamics.result import SimulationCancelled, SimulationDiverged, SimulationResult
from tbtss_core.dynamics.static import StaticState, static_equilibrium
from tbtss_core.model.contact import hertz_energy, lumped_hertz_constant, static_compression
from tbtss_core.model.irregularity import generate_irregularity
from tbtss_core.model.sparse import lower_banded
from tbtss_core.model.track import TrackLayout, TrackModel
from tbtss_core.model.vehicle import VehicleModel, assemble_vehicle, car_description
from tbtss_core.presets import hertz_constant
from tbtss_core.spec import VEHICLE_DOF_PATTERN, SimulationSpec

#: Steps per call of the compiled loop (``should_stop`` is polled between calls).
CHUNK_STEPS = 1000
#: Truncated substitutions stop where L⁻¹b has decayed below this fraction of its peak.
WINDOW_DECAY = 1e-17


@dataclass
class Model:
    """Everything of a simulation that does not depend on the random fields.

    Attributes
    ----------
    spec : SimulationSpec
    track : TrackModel
    vehicle : VehicleModel
    wheel_names : list of str
    prescribed : ndarray of bool, shape (n_w,)
        True for constant moving loads.
    static_load, delta0, hertz_g : ndarray, shape (n_w,)
        Static wheel load P (N), static Hertz compression δ₀ (m), Hertz constant G.
    wheel_x0 : ndarray, shape (n_w,)
        Wheel positions at t = 0, m from the zone start.
    n_steps : int
    irregularity : ndarray, shape (n_steps + 1, n_w)
        Irregularity (taper applied) under each wheel at each step, m; for a prescribed load its
        force history, N.
    irregularity_slope, irregularity_rate : ndarray, shape (n_steps + 1, n_w)
        Its slope along the rail and its growth rate at a fixed point (energy runs only; else
        shape (1, n_w) of zeros).
    record_names : list of str
    record_kind, record_dofs, record_weights : arrays
        Recorded value r = Σ weights·u[dofs] of the track (kind 0) or vehicle (kind 1) state.
    requested_names : dict
        Requested name → recorded name (e.g. ``'rail.z@x=37.5'`` → ``'rail.z@x=37.515'``).
    record_x : dict
        Recorded track DOF name → its actual x, m.
    vehicle_factor : BandedFactor
        Of S_v = (1 − α_m) M_v + (1 − α_f)(γΔt C_v + βΔt² K_v).
    vehicle_response : tuple of arrays
        CSC columns of S_v⁻¹ at the wheel DOFs (the acceleration response to unit contact forces).
    wheel_compliance : ndarray, shape (n_w, n_w)
        βΔt²(1 − α_f)·S_v⁻¹ on the wheel DOFs.
    """

    spec: SimulationSpec
    track: TrackModel
    vehicle: VehicleModel
    wheel_names: list[str]
    prescribed: np.ndarray
    static_load: np.ndarray
    delta0: np.ndarray
    hertz_g: np.ndarray
    wheel_x0: np.ndarray
    n_steps: int
    irregularity: np.ndarray
    irregularity_slope: np.ndarray
    irregularity_rate: np.ndarray
    record_names: list[str]
    record_kind: np.ndarray
    record_dofs: np.ndarray
    record_weights: np.ndarray
    requested_names: dict
    record_x: dict
    vehicle_factor: BandedFactor
    wheel_compliance: np.ndarray
    coefficients: tuple[float, float, float, float]
    vehicle_csr: dict = field(repr=False)
    vehicle_response: tuple = field(repr=False, default=())

    @property
    def n_dof(self) -> int:
        return self.track.n_dof + (0 if self.spec.train.moving_loads is not None else self.vehicle.n_dof)

    @property
    def sleeper_x(self) -> np.ndarray:
        """Sleeper positions, m from the zone start."""
        return self.track.layout.sleeper_x()


def _csr_arrays(matrix: sp.spmatrix) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    m = sp.csr_matrix(matrix)
    m.eliminate_zeros()
    return m.indptr.astype(np.int64), m.indices.astype(np.int64), m.data.astype(float)


def _build_vehicle(spec: SimulationSpec) -> tuple[VehicleModel, np.ndarray]:
    """Vehicle model and the Hertz constant of each wheel."""
    lumped = spec.track.rail_model == "lumped"
    bodies, connections, contacts, g = [], [], [], []
    x_axle = 0.0
    for index, car in enumerate(spec.train.car_list(), start=1):
        values = car.values()
        b, c, w = car_description(index, values, x_axle, side_factor=1.0 if lumped else 0.5,
                                  units_per_side=2 if lumped else 1)
        bodies += b
        connections += c
        contacts += w
        gk = spec.contact.hertz_constant or hertz_constant(values["wheel_radius"], spec.contact.tread)
        g += [lumped_hertz_constant(gk, 2) if lumped else gk] * len(w)
        x_axle -= values["car_length"]
    return assemble_vehicle(bodies, connections, contacts), np.array(g)


def _dummy_vehicle(n_loads: int) -> VehicleModel:
    """A 1-DOF stand-in for runs with prescribed loads only (keeps the kernel's shapes)."""
    one = np.ones((1, 1))
    return VehicleModel(dof_names=["none"], mass=one, damping=np.zeros((1, 1)), stiffness=one.copy(),
                        wheel_names=[], wheel_dof=np.zeros(n_loads, dtype=np.int64), wheel_x0=np.zeros(n_loads),
                        static_wheel_load=np.zeros(n_loads), gravity_load=np.zeros(1), bodies=[], connections=[])


def _taper(travel: np.ndarray, length: float) -> tuple[np.ndarray, np.ndarray]:
    """Cosine taper ½(1 − cos πs/L) of the distance travelled s, and its derivative d/ds."""
    if length <= 0:
        return np.ones_like(travel), np.zeros_like(travel)
    s = np.clip(travel / length, 0.0, 1.0)
    inside = travel < length
    return 0.5 * (1 - np.cos(np.pi * s)), np.where(inside, 0.5 * np.pi / length * np.sin(np.pi * s), 0.0)


def run_geometry(spec: SimulationSpec, wheel_x0: np.ndarray) -> tuple[int, TrackLayout, tuple[float, float]]:
    """Steps of a run, the track it needs and the lengths of its absorbing end buffers.

    The run ends when the last wheel has left the zone by ``end_after_zone`` (or at
    ``solver.duration``); the track spans the run-in and run-out; each end buffer is as long as
    the spec asks but never reaches the wheels (one sleeper bay clear), at the start or the end.

    Parameters
    ----------
    spec : SimulationSpec
    wheel_x0 : ndarray, shape (n_wheel,)
        Wheel positions at t = 0, m from the start of the random zone.

    Returns
    -------
    n_steps : int
    layout : TrackLayout
    absorbing : (float, float)
        Absorbing lengths at the rear and front ends of the track, m.
    """
    track_spec, solver = spec.track, spec.solver
    speed, dt = spec.speed, solver.dt
    travel = track_spec.start_before_zone + track_spec.zone_length + track_spec.end_after_zone + spec.train.wheel_span()
    n_steps = int(math.ceil(travel / (speed * dt) - 1e-9))
    if solver.duration is not None:
        n_steps = min(n_steps, int(round(solver.duration / dt)))
    x_begin, x_end = -spec.run_in(), track_spec.zone_length + spec.run_out()
    layout = TrackLayout.spanning(x_begin, x_end, track_spec.sleeper_spacing, track_spec.rail_elements_per_bay,
                                  track_spec.section_length, track_spec.zone_sections)
    rear_clear = wheel_x0.min() - layout.x_start
    front_clear = layout.x_end - (wheel_x0.max() + speed * dt * n_steps)
    absorbing = (max(0.0, min(track_spec.end_buffer, rear_clear - track_spec.sleeper_spacing)),
                 max(0.0, min(track_spec.end_buffer, front_clear - track_spec.sleeper_spacing)))
    return n_steps, layout, absorbing


def resolve_records(names: list[str], vehicle_pattern: re.Pattern, vehicle_dofs: list[str], track):
    """The recorded DOFs as linear combinations of state entries (what ``newmark.record`` reads).

    Parameters
    ----------
    names : list of str
        Requested DOF names (vehicle names as they are, track names with a requested x).
    vehicle_pattern : re.Pattern
        Matches the vehicle DOF names of the model.
    vehicle_dofs : list of str
        The vehicle's DOF names in state order.
    track : TrackModel or Track3DModel
        Its ``locate(name)`` gives (resolved name, state rows, weights, actual x).

    Returns
    -------
    record_names : list of str
        Resolved names (track names carry their actual x).
    kinds : ndarray, shape (n_rec,)
        0: a track DOF, 1: a vehicle DOF.
    dofs, weights : ndarray, shape (n_rec, 4)
        State rows and their weights (zero-padded).
    requested : dict
        Requested name → resolved name.
    record_x : dict
        Resolved track name → actual x, m.
    """
    record_names, kinds, dof_rows, weight_rows, requested, record_x = [], [], [], [], {}, {}
    for name in names:
        if vehicle_pattern.match(name):
            resolved, kind = name, 1
            dofs, weights = np.array([vehicle_dofs.index(name)]), np.ones(1)
        else:
            resolved, dofs, weights, record_x[resolved] = track.locate(name)
            kind = 0
        if resolved in record_names:
            raise ValueError(f"output.record: {name!r} and another request select the same DOF {resolved!r}")
        requested[name] = resolved
        record_names.append(resolved)
        kinds.append(kind)
        dof_rows.append(np.pad(dofs, (0, 4 - dofs.size)))
        weight_rows.append(np.pad(weights, (0, 4 - weights.size)))
    n_rec = len(record_names)
    return (record_names, np.array(kinds, dtype=np.int64), np.array(dof_rows, dtype=np.int64).reshape(n_rec, 4),
            np.array(weight_rows, dtype=float).reshape(n_rec, 4), requested, record_x)


def build_model(spec: SimulationSpec) -> Model:
    """Build everything that does not depend on the random fields (pure; reusable across points).

    Parameters
    ----------
    spec : SimulationSpec

    Returns
    -------
    Model or Model3D
        :class:`Model3D` (``dynamics/simulate3d.py``) for ``spec.model == '3d'``.
    """
    if not isinstance(spec, SimulationSpec):
        spec = SimulationSpec.model_validate(spec)
    if spec.model == "3d":
        from tbtss_core.dynamics.simulate3d import build_model_3d
        return build_model_3d(spec)
    track_spec, solver = spec.track, spec.solver
    speed, dt = spec.speed, solver.dt

    # ---------------------------------------------------------------- train
    if spec.train.moving_loads is not None:
        loads = sorted(spec.train.moving_loads, key=lambda load: load.offset)
        n_w = len(loads)
        vehicle = _dummy_vehicle(n_w)
        wheel_names = [f"load{k}" for k in range(1, n_w + 1)]
        prescribed = np.ones(n_w, dtype=bool)
        static_load = np.array([load.force for load in loads])
        hertz_g = np.ones(n_w)
        delta0 = np.zeros(n_w)
        wheel_rel = -np.array([load.offset for load in loads])
    else:
        vehicle, hertz_g = _build_vehicle(spec)
        wheel_names = list(vehicle.wheel_names)
        prescribed = np.zeros(len(wheel_names), dtype=bool)
        static_load = vehicle.static_wheel_load.copy()
        delta0 = static_compression(static_load, hertz_g)
        wheel_rel = vehicle.wheel_x0.copy()
    x_front0 = -track_spec.start_before_zone
    wheel_x0 = x_front0 + wheel_rel
    n_steps, layout, absorbing = run_geometry(spec, wheel_x0)

    # ---------------------------------------------------------------- track
    track = TrackModel(layout, track_spec.model_dump(), absorbing)

    # ---------------------------------------------------------- irregularity
    t = np.arange(n_steps + 1) * dt
    x_wheels = wheel_x0[None, :] + speed * t[:, None]
    want_energy = spec.output.energy
    if spec.irregularity.spectrum == "none":
        irr = np.zeros_like(x_wheels)
        irr_slope = np.zeros_like(x_wheels) if want_energy else np.zeros((1, x_wheels.shape[1]))
        irr_rate = irr_slope.copy()
    else:
        sample = generate_irregularity(spec.irregularity, float(x_wheels.min()) - 1.0, float(x_wheels.max()) + 1.0)
        profile = np.asarray(sample.vertical(x_wheels.ravel()), dtype=float).reshape(x_wheels.shape)
        taper, taper_rate = _taper(speed * t, track_spec.irregularity_taper_length)
        irr = profile * taper[:, None]
        if want_energy:
            slope = np.asarray(sample.vertical_slope(x_wheels.ravel()), dtype=float).reshape(x_wheels.shape)
            irr_slope = slope * taper[:, None]
            irr_rate = profile * (speed * taper_rate)[:, None]
        else:
            irr_slope = irr_rate = np.zeros((1, x_wheels.shape[1]))
    if spec.train.moving_loads is not None:
        # a prescribed load carries its force history in the excitation array
        for j, load in enumerate(loads):
            ramp, _ = _taper(speed * t, load.ramp_length)
            irr[:, j] = load.force * ramp
    irr = np.ascontiguousarray(irr)

    # ------------------------------------------------------------- records
    names = spec.output.record
    if names is None:
        names = [f"car{k}.body.z" for k in range(1, len(spec.train.car_list()) + 1)]
        section = min(3, track_spec.zone_sections)
        x_ref = (section - 0.5) * track_spec.section_length
        x_pad = round(x_ref / track_spec.sleeper_spacing) * track_spec.sleeper_spacing
        names += [f"rail.z@x={x_pad}", f"rail.z@x={x_pad + 0.5 * track_spec.sleeper_spacing}",
                  f"sleeper.z@x={x_pad}", f"ballast.z@x={x_pad}"]
        if track.has_subgrade:
            names.append(f"subgrade.z@x={x_pad}")
    records = resolve_records(names, VEHICLE_DOF_PATTERN, vehicle.dof_names, track)
    record_names, kinds, record_dofs, record_weights, requested, record_x = records

    # ------------------------------------------------------ vehicle factor
    beta, gamma, am, af = solver.coefficients()
    s_v = (1 - am) * vehicle.mass + (1 - af) * (gamma * dt * vehicle.damping + beta * dt * dt * vehicle.stiffness)
    rows_nz, cols_nz = np.nonzero(s_v)
    bandwidth_v = int(np.max(np.abs(rows_nz - cols_nz)))
    vehicle_factor = BandedFactor.factorise(lower_banded(sp.csr_matrix(s_v), bandwidth_v), "vehicle matrix")
    s_v_inv = np.linalg.inv(s_v)
    wd = vehicle.wheel_dof
    compliance = beta * dt * dt * (1 - af) * s_v_inv[np.ix_(wd, wd)]
    compliance[np.ix_(prescribed, prescribed)] = 0.0
    compliance[np.abs(compliance) < 1e-14 * np.abs(compliance).max(initial=1e-300)] = 0.0
    columns = s_v_inv[:, wd].copy()
    columns[:, prescribed] = 0.0
    columns[np.abs(columns) < 1e-14 * np.abs(columns).max(initial=1e-300)] = 0.0
    response_columns = sp.csc_matrix(columns)
    vehicle_csr = {name: _csr_arrays(getattr(vehicle, name)) for name in ("mass", "damping", "stiffness")}

    return Model(spec=spec, track=track, vehicle=vehicle, wheel_names=wheel_names, prescribed=prescribed,
                 static_load=static_load, delta0=delta0, hertz_g=hertz_g, wheel_x0=wheel_x0, n_steps=n_steps,
                 irregularity=irr, irregularity_slope=np.ascontiguousarray(irr_slope),
                 irregularity_rate=np.ascontiguousarray(irr_rate), record_names=record_names,
                 record_kind=kinds, record_dofs=record_dofs,
                 record_weights=record_weights, requested_names=requested, record_x=record_x, vehicle_factor=vehicle_factor,
                 wheel_compliance=np.ascontiguousarray(compliance), coefficients=(beta, gamma, am, af),
                 vehicle_csr=vehicle_csr, vehicle_response=(response_columns.indptr.astype(np.int64),
                                                            response_columns.indices.astype(np.int64),
                                                            response_columns.data.astype(float)))


def _window_length(factor: BandedFactor, track: TrackModel, xs: np.ndarray) -> int:
    """DOFs over which L⁻¹ b (b a wheel load) stays above WINDOW_DECAY of its peak, plus a block."""
    probe = 4000
    block = track.n_dof // max(track.layout.n_sleepers, 1) + 1
    longest = 0
    z = np.zeros(probe)
    for x in xs:
        dofs, values, _ = track.rail_load_vector(float(x))
        forward_window(factor.rows, int(dofs[0]), dofs, values, z)
        mag = np.abs(z)
        keep = np.flatnonzero(mag > WINDOW_DECAY * mag.max())
        longest = max(longest, int(keep[-1]) + 1)
    if longest >= probe - block:
        raise RuntimeError("L⁻¹b does not decay within the probe length; the time step is too large for the "
                           "truncated contact solution")
    return longest + block


def _wheel_band(model: Model, window: int) -> int:
    """Largest |i − j| of wheels that interact within one step (same vehicle block or rail window)."""
    track = model.track
    block = track.n_dof / track.layout.n_sleepers
    reach = (window / block + 2) * track.layout.sleeper_spacing
    n_w = len(model.wheel_names)
    band = 0
    for i in range(n_w):
        for j in range(i + 1, n_w):
            near = abs(model.wheel_x0[i] - model.wheel_x0[j]) <= reach
            if near or model.wheel_compliance[i, j] != 0.0:
                band = max(band, j - i)
    return band


@dataclass
class InitialState:
    """Matrices, factor and the equilibrium state at t = 0 of one simulation (SI).

    ``ut, vt, at`` (track) and ``uv, vv, av`` (vehicle) are the displacements, the quasi-static
    start velocities and the consistent accelerations; ``force`` the contact forces.
    """

    fields: dict
    mass: sp.csr_matrix
    damping: sp.csr_matrix
    stiffness: sp.csr_matrix
    factor: BandedFactor
    bandwidth: int
    static: StaticState
    ut: np.ndarray
    vt: np.ndarray
    at: np.ndarray
    uv: np.ndarray
    vv: np.ndarray
    av: np.ndarray
    force: np.ndarray
    rail_dofs: np.ndarray
    rail_values: np.ndarray
    rail_slopes: np.ndarray


def initial_state(model: Model, fields: Mapping[str, np.ndarray] | None = None) -> InitialState:
    """Assemble the track for ``fields``, factorise S and find the static equilibrium at t = 0."""
    spec, track, vehicle = model.spec, model.track, model.vehicle
    dt, speed = spec.solver.dt, spec.speed
    beta, gamma, am, af = model.coefficients
    per_sleeper = track.expand_fields(fields)
    m_data, c_data, k_data = track.matrices(per_sleeper)
    pat_m, pat_c, pat_k = track.mass_pattern, track.damping_pattern, track.stiffness_pattern
    M = sp.csr_matrix((m_data, pat_m.indices, pat_m.indptr), shape=(track.n_dof,) * 2)
    C = sp.csr_matrix((c_data, pat_c.indices, pat_c.indptr), shape=(track.n_dof,) * 2)
    K = sp.csr_matrix((k_data, pat_k.indices, pat_k.indptr), shape=(track.n_dof,) * 2)
    S = (1 - am) * M + (1 - af) * (gamma * dt * C + beta * dt * dt * K)
    bandwidth = max(pat_m.lower_bandwidth, pat_c.lower_bandwidth, pat_k.lower_bandwidth)
    factor = BandedFactor.factorise(lower_banded(S, bandwidth), "track matrix")

    n_w = len(model.wheel_names)
    rail_dofs = np.empty((n_w, 4), dtype=np.int64)
    rail_values = np.empty((n_w, 4))
    rail_slopes = np.empty((n_w, 4))
    for j, x in enumerate(model.wheel_x0):
        rail_dofs[j], rail_values[j], rail_slopes[j] = track.rail_load_vector(float(x))
    irr_slope0 = model.irregularity_slope[0] if model.irregularity_slope.shape[0] > 1 else np.zeros(n_w)
    static = static_equilibrium(K, vehicle.stiffness, rail_dofs, rail_values, rail_slopes, vehicle.wheel_dof,
                                model.static_load, model.delta0, model.hertz_g, model.prescribed,
                                model.irregularity[0], irr_slope0, speed)
    ut, uv = static.track.copy(), static.vehicle.copy()
    vt, vv = static.track_velocity.copy(), static.vehicle_velocity.copy()
    force = static.force.copy()
    # consistent initial accelerations from the equations of motion
    load_t = -(sp.csr_matrix((rail_values.ravel(), (np.repeat(np.arange(n_w), 4), rail_dofs.ravel())),
                             shape=(n_w, track.n_dof)).T @ force)
    m_factor = BandedFactor.factorise(lower_banded(M, bandwidth), "track mass matrix")
    at = m_factor.solve(load_t - C @ vt - K @ ut)
    load_v = np.zeros(vehicle.n_dof)
    contact = ~model.prescribed
    np.add.at(load_v, vehicle.wheel_dof[contact], (force - model.static_load)[contact])
    av = np.linalg.solve(vehicle.mass, load_v - vehicle.damping @ vv - vehicle.stiffness @ uv)
    for state in (ut, vt, at, uv, vv, av):
        state[np.abs(state) < FLUSH] = 0.0
    return InitialState(per_sleeper, M, C, K, factor, bandwidth, static, ut, vt, at, uv, vv, av, force,
                        rail_dofs, rail_values, rail_slopes)


def simulate(model_or_spec, fields: Mapping[str, np.ndarray] | None = None, *,
             should_stop: Callable[[], bool] | None = None) -> SimulationResult:
    """Run one deterministic simulation.

    Parameters
    ----------
    model_or_spec : Model, SimulationSpec or dict
        A model from :func:`build_model` (reuse it across points) or a spec.
    fields : mapping, optional
        Parameter type (``k_pc, c_pc, k_b, c_b, k_s, c_s``) → SI values, one per zone section
        (length N) or one per sleeper. k_pc, c_pc per rail seat; the others per sleeper, shared by
        both rails (Table 1). Outside the zone the spec's values apply.
    should_stop : callable, optional
        Polled every ``CHUNK_STEPS`` steps; returning True raises :class:`SimulationCancelled`.

    Returns
    -------
    SimulationResult

    Raises
    ------
    SimulationDiverged
        On non-finite values, runaway contact force or displacement, or a contact solution that
        does not converge; says when and where.
    SimulationCancelled
    ValueError
        Bad fields.
    """
    from tbtss_core.dynamics.simulate3d import Model3D, simulate_3d

    wall0 = _time.perf_counter()
    model = model_or_spec if isinstance(model_or_spec, (Model, Model3D)) else build_model(model_or_spec)
    if isinstance(model, Model3D):
        return simulate_3d(model, fields, should_stop=should_stop)
    spec, track, vehicle = model.spec, model.track, model.vehicle
    solver = spec.solver
    dt, speed = solver.dt, spec.speed
    beta, gamma, am, af = model.coefficients
    start = initial_state(model, fields)
    factor, M, C, K = start.factor, start.mass, start.damping, start.stiffness
    ut, vt, at, uv, vv, av = start.ut, start.vt, start.at, start.uv, start.vv, start.av
    force, static = start.force, start.static
    rail_dofs, rail_values, rail_slopes = start.rail_dofs, start.rail_values, start.rail_slopes
    per_sleeper, bandwidth = start.fields, start.bandwidth
    n_w = len(model.wheel_names)
    contact = ~model.prescribed
    irr_slope0 = model.irregularity_slope[0] if model.irregularity_slope.shape[0] > 1 else np.zeros(n_w)
    tMa = M @ at
    vMa = vehicle.mass @ av
    et, ev = tMa.copy(), vMa.copy()

    window = _window_length(factor, track, np.concatenate([model.wheel_x0, [0.5 * track.layout.zone_length]]))
    band = _wheel_band(model, window)

    dec = spec.decimation
    n_out = model.n_steps // dec + 1
    n_rec = len(model.record_names)
    out_u = np.zeros((n_out, n_rec))
    out_v = np.zeros((n_out, n_rec))
    out_a = np.zeros((n_out, n_rec))
    out_f = np.zeros((n_out, n_w))
    newmark.record(0, model.record_kind, model.record_dofs, model.record_weights, ut, vt, at, uv, vv, av,
                    out_u, out_v, out_a)
    out_f[0] = force
    want_energy = spec.output.energy
    energy = np.zeros((n_out, 6) if want_energy else (1, 6))
    energy_state = np.zeros(4)
    if want_energy:
        compression0 = (model.delta0 + (rail_values * ut[rail_dofs]).sum(axis=1) + model.irregularity[0]
                        - uv[vehicle.wheel_dof])
        strain0 = 0.5 * (ut @ (K @ ut) + uv @ (vehicle.stiffness @ uv))
        if not model.prescribed.all():
            strain0 += float(model.static_load[contact] @ uv[vehicle.wheel_dof[contact]])
        gravity0 = float(vehicle.gravity_load @ uv)
        energy[0] = [0.5 * (vt @ (M @ vt) + vv @ (vehicle.mass @ vv)), strain0 + gravity0,
                     float(np.where(contact, hertz_energy(compression0, model.hertz_g), 0.0).sum()), 0.0,
                     gravity0, 0.0]
        energy_state[2] = vt @ (C @ vt) + vv @ (vehicle.damping @ vv)
        power = 0.0
        for j in range(n_w):
            if contact[j]:
                slope = rail_slopes[j] @ ut[rail_dofs[j]] + irr_slope0[j]
                power += force[j] * (speed * slope + model.irregularity_rate[0, j])
            else:
                power -= force[j] * (rail_values[j] @ vt[rail_dofs[j]])
        energy_state[3] = power

    coef = np.array([dt, beta, gamma, am, af, speed, solver.contact_tolerance, solver.max_force_factor,
                     track.layout.x_start, track.layout.element_length])
    iparam = np.array([solver.max_contact_iterations, dec, window, band, int(want_energy),
                       int(spec.track.rail_damping > 0)], dtype=np.int64)
    spring_k, spring_c = track.spring_values(per_sleeper)
    two = track.spring_b >= 0
    u32 = np.uint32
    track_operator = (track.rail_w.astype(u32), track.rail_element_stiffness, track.rail_element_damping,
                      track.rail_element_mass, track.spring_a[two].astype(u32), track.spring_b[two].astype(u32),
                      spring_k[two], spring_c[two], track.spring_a[~two].astype(u32), spring_k[~two], spring_c[~two],
                      track.lumped_mass_dofs.astype(u32), track.lumped_mass)
    v_m, v_c, v_k = (model.vehicle_csr[name] for name in ("mass", "damping", "stiffness"))
    vf = model.vehicle_factor
    stats = np.zeros(5, dtype=np.int64)
    wheel_dof = vehicle.wheel_dof.astype(np.int64)
    prescribed = model.prescribed.astype(np.int64)
    gravity_v = vehicle.gravity_load.astype(float)

    loop0 = _time.perf_counter()
    step = 0
    while step < model.n_steps:
        if should_stop is not None and should_stop():
            raise SimulationCancelled(step * dt)
        end = min(step + CHUNK_STEPS, model.n_steps)
        status = newmark.integrate(step, end, coef, iparam, *track_operator, factor.rows, factor.cols, factor.inv_d,
                                   *v_m, *v_c, *v_k, vf.rows, vf.cols, vf.inv_d, *model.vehicle_response,
                                   ut, vt, at, et, tMa, uv, vv, av, ev, vMa, gravity_v, wheel_dof,
                                   model.wheel_x0, model.static_load, model.delta0, model.hertz_g, prescribed,
                                   model.irregularity, model.irregularity_slope, model.irregularity_rate,
                                   model.wheel_compliance, force, model.record_kind, model.record_dofs,
                                   model.record_weights, out_u, out_v, out_a, out_f, energy, energy_state, stats)
        if status != newmark.OK:
            _raise_diverged(model, status, int(stats[2]), int(stats[3]))
        step = end
    loop_seconds = _time.perf_counter() - loop0

    time_axis = np.arange(n_out) * dec * dt
    metadata = {
        "dof": model.n_dof, "track_dof": track.n_dof, "vehicle_dof": 0 if model.prescribed.all() else vehicle.n_dof,
        "steps": model.n_steps, "dt": dt, "decimation": dec, "scheme": solver.scheme,
        "coefficients": {"beta": beta, "gamma": gamma, "alpha_m": am, "alpha_f": af},
        "wall_seconds": _time.perf_counter() - wall0, "loop_seconds": loop_seconds,
        "static_wheel_loads": dict(zip(model.wheel_names, model.static_load.tolist(), strict=True)),
        "static_residual": static.residual, "static_iterations": static.iterations,
        "contact_iterations_mean": float(stats[0]) / max(model.n_steps, 1),
        "contact_iterations_max": int(stats[1]), "contact_tolerance": solver.contact_tolerance,
        "flushed_values": int(stats[4]), "window_dofs": window, "wheel_band": band, "track_bandwidth": bandwidth,
        "n_sleepers": track.layout.n_sleepers, "track_x": [track.layout.x_start, track.layout.x_end],
        "absorbing_lengths": list(track.absorbing_lengths), "rail_model": spec.track.rail_model,
        "recorded_x": dict(model.record_x),
        "requested_dof_names": dict(model.requested_names),
        "wheel_x0": dict(zip(model.wheel_names, model.wheel_x0.tolist(), strict=True)),
    }
    energy_out = None
    if want_energy:
        energy_out = {key: energy[:, k].copy() for k, key in enumerate(
            ("kinetic", "strain", "hertz", "dissipated", "gravity_work", "contact_work"))}
        energy_out["gravity_work"] -= energy_out["gravity_work"][0]
    return SimulationResult(time=time_axis, dof_names=list(model.record_names), displacement=out_u,
                            velocity=out_v, acceleration=out_a, wheel_names=list(model.wheel_names),
                            wheel_rail_force=out_f, metadata=metadata, energy=energy_out)


def _raise_diverged(model: Model, status: int, step: int, index: int) -> None:
    t = step * model.spec.solver.dt
    if status in (newmark.RUNAWAY_CONTACT, newmark.NO_CONTACT_CONVERGENCE) or (
            status == newmark.NON_FINITE and index < len(model.wheel_names)):
        if 0 <= index < len(model.wheel_names):
            x = model.wheel_x0[index] + model.spec.speed * t
            where = f"{model.wheel_names[index]} (x = {x:.3f} m)"
        else:
            where = "the wheel-rail contact"
        reason = {newmark.RUNAWAY_CONTACT: f"contact force above {model.spec.solver.max_force_factor:g}× the static "
                                           "wheel load (runaway contact)",
                  newmark.NO_CONTACT_CONVERGENCE: "the Hertz contact iteration did not converge",
                  newmark.NON_FINITE: "non-finite contact compression or force"}[status]
    else:
        where = f"track DOF {index}"
        if 0 <= index < model.track.n_dof:
            where += f" ({model.track.dof_kind[index]} at x = {model.track.dof_x[index]:.3f} m)"
        reason = "non-finite displacement" if status == newmark.NON_FINITE else (
            f"displacement beyond {newmark.MAX_DISPLACEMENT:g} m")
    raise SimulationDiverged(t, where, reason)
