"""Vehicles as rigid bodies joined by spring-damper connections: bodies and connections → M, C, K.

The train is described by data, not by hand-written matrices: a list of :class:`Body` (each with
named DOFs and a mass or inertia per DOF) and a list of :class:`Connection` (a linear
spring-damper between points on two bodies, with lever arms). :func:`assemble_vehicle` turns them
into the matrices. The 3D model adds DOFs (``x``, ``y``, roll ``rx``, yaw ``rz``) and connection
directions (``x``, ``y``) through :func:`point_jacobian` without touching the assembly.

Conventions: ``x`` forward (direction of travel), ``y`` to the left, ``z`` up (right-handed).
Rotations are right-handed about the body axes: roll ``rx`` about x (a positive roll lifts the
left side), ``pitch`` about y (a positive pitch lowers the front), yaw ``rz`` about z (a positive
yaw turns the front to the left). A point at (ℓ, b, h) from the reference point (ahead, to the
left, above) moves by

    dx = x + h·pitch − b·rz,   dy = y + ℓ·rz − h·rx,   dz = z + b·rx − ℓ·pitch

(small rotations; the vertical model has z and pitch only, dz = z − ℓ·pitch). Displacements are
measured from the static equilibrium on rigid smooth track.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field

import numpy as np

from tbtss_core.presets import GRAVITY


@dataclass(frozen=True)
class Body:
    """A rigid body.

    Attributes
    ----------
    name : str
        Contract name, e.g. ``'car1.body'``, ``'car1.bogie2'``, ``'car1.wheelset3'``.
    dofs : tuple of str
        DOF names in the body's order, e.g. ``('z', 'pitch')``.
    inertia : tuple of float
        Mass (kg) for translations, moment of inertia (kg·m²) for rotations, one per DOF.
    x : float
        Longitudinal position of the reference point (centre of gravity) at t = 0, m, relative
        to the train's front wheelset (so ≤ 0).
    """

    name: str
    dofs: tuple[str, ...]
    inertia: tuple[float, ...]
    x: float

    @property
    def mass(self) -> float:
        """Translational mass, kg (the inertia of ``z``)."""
        return self.inertia[self.dofs.index("z")]


@dataclass(frozen=True)
class Point:
    """A point on a body: lever arms ``offset`` (forward), ``lateral`` (to the left), ``height`` (up), m."""

    body: str
    offset: float = 0.0
    lateral: float = 0.0
    height: float = 0.0


@dataclass(frozen=True)
class Connection:
    """A linear spring-damper acting along ``direction`` between two body points.

    Its elongation is (motion of ``lower``) − (motion of ``upper``) along ``direction``; the
    force it exerts is ``stiffness·elongation + damping·rate`` (N).
    """

    name: str
    upper: Point
    lower: Point
    stiffness: float
    damping: float
    direction: str = "z"


@dataclass(frozen=True)
class WheelContact:
    """A wheel–rail contact: the wheel point, its x at t = 0 (m, relative to the front wheel)."""

    name: str
    point: Point
    x: float


#: Motion of a point (ℓ, b, h) along each direction per unit of each body DOF (module docstring).
_LEVER = {
    "x": {"x": lambda l, b, h: 1.0, "pitch": lambda l, b, h: h, "rz": lambda l, b, h: -b},
    "y": {"y": lambda l, b, h: 1.0, "rz": lambda l, b, h: l, "rx": lambda l, b, h: -h},
    "z": {"z": lambda l, b, h: 1.0, "rx": lambda l, b, h: b, "pitch": lambda l, b, h: -l},
}


def point_jacobian(body: Body, offset: float, direction: str, lateral: float = 0.0, height: float = 0.0) -> np.ndarray:
    """Motion of a body point along ``direction`` per unit of each body DOF.

    Parameters
    ----------
    body : Body
    offset, lateral, height : float
        Lever arms of the point from the reference point: ahead, to the left, above, m.
    direction : {'x', 'y', 'z'}

    Returns
    -------
    ndarray, shape (len(body.dofs),)
    """
    if direction not in _LEVER:
        raise ValueError(f"unknown connection direction {direction!r} (use 'x', 'y' or 'z')")
    jac = np.zeros(len(body.dofs))
    levers = _LEVER[direction]
    for k, dof in enumerate(body.dofs):
        lever = levers.get(dof)
        if lever is not None:
            jac[k] = lever(offset, lateral, height)
    return jac


@dataclass
class VehicleModel:
    """Assembled train: DOF names, matrices, wheel contacts and static wheel loads.

    Attributes
    ----------
    dof_names : list of str, length n
        ``'car1.body.z'``, ``'car1.body.pitch'``, …
    mass, damping, stiffness : ndarray, shape (n, n)
        Constant M (kg, kg·m²), C (N·s/m), K (N/m).
    wheel_names : list of str, length n_w
        ``'car1.wheelset1'``, … front to back.
    wheel_dof : ndarray of int, shape (n_w,)
        Index of the DOF whose motion is the wheel's vertical displacement.
    wheel_x0 : ndarray, shape (n_w,)
        Wheel positions at t = 0 relative to the front wheel, m (≤ 0).
    static_wheel_load : ndarray, shape (n_w,)
        Contact force of each wheel in equilibrium on rigid smooth track, N (compression > 0).
    gravity_load : ndarray, shape (n,)
        Generalised gravity forces, N (downward, so negative on ``z`` DOFs).
    bodies, connections : lists
        The description the matrices were built from.
    """

    dof_names: list[str]
    mass: np.ndarray
    damping: np.ndarray
    stiffness: np.ndarray
    wheel_names: list[str]
    wheel_dof: np.ndarray
    wheel_x0: np.ndarray
    static_wheel_load: np.ndarray
    gravity_load: np.ndarray
    bodies: list[Body] = field(repr=False)
    connections: list[Connection] = field(repr=False)

    @property
    def n_dof(self) -> int:
        return len(self.dof_names)

    def body_x0(self) -> dict[str, float]:
        """Longitudinal position of each body's reference point at t = 0, m (front wheel = 0)."""
        return {body.name: body.x for body in self.bodies}


def assemble_vehicle(bodies: Sequence[Body], connections: Sequence[Connection],
                     contacts: Sequence[WheelContact]) -> VehicleModel:
    """Build M, C, K from bodies and connections and find the static wheel loads.

    The static wheel loads are the support reactions of the vehicle standing on rigid supports at
    its wheels under gravity (exact for the statically determinate vertical car; for an
    indeterminate 3D train it is the rigid-track distribution, which the stiff Hertz springs
    reproduce closely).

    Parameters
    ----------
    bodies : sequence of Body
    connections : sequence of Connection
    contacts : sequence of WheelContact

    Returns
    -------
    VehicleModel
    """
    start: dict[str, int] = {}
    dof_names: list[str] = []
    inertia: list[float] = []
    for body in bodies:
        if body.name in start:
            raise ValueError(f"duplicate body name {body.name!r}")
        start[body.name] = len(dof_names)
        dof_names.extend(f"{body.name}.{dof}" for dof in body.dofs)
        inertia.extend(body.inertia)
    by_name = {body.name: body for body in bodies}
    n = len(dof_names)

    def global_jacobian(point: Point, direction: str) -> np.ndarray:
        body = by_name[point.body]
        jac = np.zeros(n)
        k0 = start[body.name]
        jac[k0:k0 + len(body.dofs)] = point_jacobian(body, point.offset, direction, point.lateral, point.height)
        return jac

    stiffness = np.zeros((n, n))
    damping = np.zeros((n, n))
    for conn in connections:
        d = global_jacobian(conn.lower, conn.direction) - global_jacobian(conn.upper, conn.direction)
        outer = np.outer(d, d)
        stiffness += conn.stiffness * outer
        damping += conn.damping * outer
    mass = np.diag(np.asarray(inertia, dtype=float))

    gravity = np.zeros(n)
    for body in bodies:
        gravity -= body.mass * GRAVITY * global_jacobian(Point(body.name), "z")

    wheel_names = [c.name for c in contacts]
    support = np.column_stack([global_jacobian(c.point, "z") for c in contacts])  # (n, n_w)
    wheel_dof = np.array([int(np.flatnonzero(support[:, j])[0]) for j in range(len(contacts))])
    # Rigid supports at the wheels: [K  B; Bᵀ 0] [u; -P] = [g; 0] gives the reactions P. In 3D the
    # rigid rails also hold the wheelsets in x, y and yaw (no load acts there on a symmetric car;
    # without these supports the car's longitudinal and lateral rigid-body modes are free).
    held = sorted({start[c.point.body] + by_name[c.point.body].dofs.index(dof) for c in contacts
                   for dof in ("x", "y", "rz") if dof in by_name[c.point.body].dofs})
    if held:
        holds = np.zeros((n, len(held)))
        holds[held, np.arange(len(held))] = 1.0
        support_all = np.column_stack([support, holds])
    else:
        support_all = support
    n_w = len(contacts)
    n_s = support_all.shape[1]
    saddle = np.zeros((n + n_s, n + n_s))
    saddle[:n, :n] = stiffness
    saddle[:n, n:] = support_all
    saddle[n:, :n] = support_all.T
    rhs = np.concatenate([gravity, np.zeros(n_s)])
    solution = np.linalg.solve(saddle, rhs)
    static_load = -solution[n:n + n_w]  # reaction pushing the wheels up = compression
    if np.any(static_load <= 0):
        raise ValueError("a wheel carries no static load; check the vehicle geometry")
    return VehicleModel(
        dof_names=dof_names, mass=mass, damping=damping, stiffness=stiffness,
        wheel_names=wheel_names, wheel_dof=wheel_dof,
        wheel_x0=np.array([c.x for c in contacts]), static_wheel_load=static_load,
        gravity_load=gravity, bodies=list(bodies), connections=list(connections),
    )


def car_description(index: int, values: Mapping[str, float], x_front_axle: float, side_factor: float,
                    units_per_side: int) -> tuple[list[Body], list[Connection], list[WheelContact]]:
    """Bodies, connections and wheel contacts of one 10-DOF car (vertical plane).

    Parameters
    ----------
    index : int
        1-based car number (names ``car{index}.…``).
    values : mapping
        Resolved vehicle values (keys of ``presets.VEHICLE_PRESETS``), SI.
    x_front_axle : float
        Position of the car's first wheelset relative to the train's front wheel, m (≤ 0).
    side_factor : float
        Fraction of the car's masses and inertias carried: 0.5 for the half-track (one side),
        1.0 for the lumped model.
    units_per_side : int
        Suspension units per location in the model: 1 for the half-track (the springs of one
        side), 2 for the lumped model (both sides).

    Returns
    -------
    bodies, connections, contacts
    """
    lc = values["bogie_half_distance"]
    lt = values["wheelbase_half"]
    car = f"car{index}"
    body_x = x_front_axle - lt - lc
    bodies = [Body(f"{car}.body", ("z", "pitch"),
                   (side_factor * values["body_mass"], side_factor * values["body_pitch_inertia"]), body_x)]
    connections: list[Connection] = []
    contacts: list[WheelContact] = []
    k2 = units_per_side * values["secondary_stiffness"]
    c2 = units_per_side * values["secondary_damping"]
    k1 = units_per_side * values["primary_stiffness"]
    c1 = units_per_side * values["primary_damping"]
    for j, bogie_offset in enumerate((+lc, -lc), start=1):
        bogie = f"{car}.bogie{j}"
        bogie_x = body_x + bogie_offset
        bodies.append(Body(bogie, ("z", "pitch"),
                           (side_factor * values["bogie_mass"], side_factor * values["bogie_pitch_inertia"]),
                           bogie_x))
        connections.append(Connection(f"{bogie}.secondary", Point(f"{car}.body", bogie_offset),
                                      Point(bogie, 0.0), k2, c2))
        for k, axle_offset in enumerate((+lt, -lt), start=1):
            number = 2 * (j - 1) + k
            wheelset = f"{car}.wheelset{number}"
            bodies.append(Body(wheelset, ("z",), (side_factor * values["wheelset_mass"],), bogie_x + axle_offset))
            connections.append(Connection(f"{wheelset}.primary", Point(bogie, axle_offset),
                                          Point(wheelset, 0.0), k1, c1))
            contacts.append(WheelContact(wheelset, Point(wheelset, 0.0), bogie_x + axle_offset))
    # Order the bodies so that each car's DOFs are contiguous (small bandwidth): body, bogie 1,
    # bogie 2, wheelsets 1–4.
    order = [0, 1, 4] + [2, 3, 5, 6]
    bodies = [bodies[i] for i in order]
    return bodies, connections, contacts


def car_description_3d(index: int, values: Mapping[str, float], x_front_axle: float
                       ) -> tuple[list[Body], list[Connection], list[WheelContact]]:
    """Bodies, connections and wheel contacts of one 38-DOF car (the whole car, both sides).

    Car body and bogies have x, y, z, rx (roll), pitch, rz (yaw); wheelsets x, y, z, rx, rz (no
    spin). Per side of each axle box a primary spring-damper in x, y, z at the axle height, at
    lateral ±b1; per side of each bogie an air spring in x, y, z at ±b2, a lateral damper and an
    anti-yaw (longitudinal) damper at ±b_yaw, all at the height of the secondary suspension
    (H_cb below the body CG, H_bt above the bogie CG). The wheel contacts are the points of the
    rolling circles, ±b0 from the wheelset centre and r0 below it; ``.left`` is the +y wheel.

    Parameters
    ----------
    index : int
        1-based car number.
    values : mapping
        Resolved vehicle values (keys of ``presets.VEHICLE_PRESETS``), SI.
    x_front_axle : float
        Position of the car's first wheelset relative to the train's front wheel, m (≤ 0).

    Returns
    -------
    bodies, connections, contacts
    """
    v = values
    lc, lt = v["bogie_half_distance"], v["wheelbase_half"]
    b1, b2, byaw, b0 = v["primary_half_span"], v["secondary_half_span"], v["anti_yaw_half_span"], v["contact_half_span"]
    h_cb, h_bt, h_tw = v["body_cg_above_secondary"], v["secondary_above_bogie_cg"], v["bogie_cg_above_axle"]
    r0 = v["wheel_radius"]
    car = f"{car_prefix(index)}"
    body_x = x_front_axle - lt - lc
    six = ("x", "y", "z", "rx", "pitch", "rz")
    five = ("x", "y", "z", "rx", "rz")
    bodies = [Body(f"{car}.body", six, (v["body_mass"], v["body_mass"], v["body_mass"], v["body_roll_inertia"],
                                        v["body_pitch_inertia"], v["body_yaw_inertia"]), body_x)]
    bogies, wheelsets = [], []
    connections: list[Connection] = []
    contacts: list[WheelContact] = []
    sides = ((+1.0, "left"), (-1.0, "right"))
    for j, bogie_offset in enumerate((+lc, -lc), start=1):
        bogie = f"{car}.bogie{j}"
        bogie_x = body_x + bogie_offset
        bogies.append(Body(bogie, six, (v["bogie_mass"], v["bogie_mass"], v["bogie_mass"], v["bogie_roll_inertia"],
                                        v["bogie_pitch_inertia"], v["bogie_yaw_inertia"]), bogie_x))
        for s, side in sides:
            upper = Point(f"{car}.body", bogie_offset, s * b2, -h_cb)
            lower = Point(bogie, 0.0, s * b2, h_bt)
            name = f"{bogie}.secondary.{side}"
            connections += [
                Connection(f"{name}.z", upper, lower, v["secondary_stiffness"], v["secondary_damping"], "z"),
                Connection(f"{name}.y", upper, lower, v["secondary_lateral_stiffness"], 0.0, "y"),
                Connection(f"{name}.x", upper, lower, v["secondary_longitudinal_stiffness"], 0.0, "x"),
                Connection(f"{name}.lateral_damper", upper, lower, 0.0, v["secondary_lateral_damping"], "y"),
                Connection(f"{bogie}.anti_yaw.{side}", Point(f"{car}.body", bogie_offset, s * byaw, -h_cb),
                           Point(bogie, 0.0, s * byaw, h_bt), 0.0, v["anti_yaw_damping"], "x"),
            ]
        for k, axle_offset in enumerate((+lt, -lt), start=1):
            number = 2 * (j - 1) + k
            wheelset = f"{car}.wheelset{number}"
            x_axle = bogie_x + axle_offset
            wheelsets.append(Body(wheelset, five, (v["wheelset_mass"], v["wheelset_mass"], v["wheelset_mass"],
                                                   v["wheelset_roll_inertia"], v["wheelset_yaw_inertia"]), x_axle))
            for s, side in sides:
                upper = Point(bogie, axle_offset, s * b1, -h_tw)
                lower = Point(wheelset, 0.0, s * b1, 0.0)
                name = f"{wheelset}.primary.{side}"
                connections += [
                    Connection(f"{name}.z", upper, lower, v["primary_stiffness"], v["primary_damping"], "z"),
                    Connection(f"{name}.y", upper, lower, v["primary_lateral_stiffness"],
                               v["primary_lateral_damping"], "y"),
                    Connection(f"{name}.x", upper, lower, v["primary_longitudinal_stiffness"],
                               v["primary_longitudinal_damping"], "x"),
                ]
                contacts.append(WheelContact(f"{wheelset}.{side}", Point(wheelset, 0.0, s * b0, -r0), x_axle))
    # body, bogie 1, bogie 2, wheelsets 1–4: each car's 38 DOFs contiguous
    return bodies + bogies + wheelsets, connections, contacts


def car_prefix(index: int) -> str:
    """Contract name of car ``index`` (1-based): ``car1``, ``car2``, …"""
    return f"car{index}"


def wheel_span(values_per_car: Sequence[Mapping[str, float]]) -> float:
    """Distance from the train's front wheelset to its last wheelset, m."""
    span = 0.0
    for k, values in enumerate(values_per_car):
        last_axle_of_car = 2 * values["bogie_half_distance"] + 2 * values["wheelbase_half"]
        if k == len(values_per_car) - 1:
            span += last_axle_of_car
        else:
            span += values["car_length"]
    return span
