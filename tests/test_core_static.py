"""Static start: BOEF closed form (validation 1), equilibrium residual and no start transient (4)."""

import importlib

import numpy as np
import pytest
import scipy.sparse as sp

from tbtss_core import SimulationSpec, build_model, simulate
from tbtss_core.model.contact import hertz_force

core = importlib.import_module("tbtss_core.dynamics.vertical")

LOAD = 76_000.0


def boef_deflection(track: dict, load: float) -> float:
    """Pλ/(2k) of parameters.md §1.6/§8.1 with k_eq the series of all support springs (half-track)."""
    t = SimulationSpec.model_validate({"train": "1M", "speed_kmh": 1.0, "track": track}).track
    rails = 2 if t.rail_model == "lumped" else 1
    side = 1.0 if rails == 2 else 0.5
    springs = [rails * t.pad_stiffness, side * t.ballast_stiffness, side * t.subgrade_stiffness]
    if t.subgrade_block:
        springs.append(side * t.foundation_stiffness)
    k_eq = 1 / sum(1 / k for k in springs)
    modulus = k_eq / t.sleeper_spacing
    ei = rails * t.rail_youngs_modulus * t.rail_second_moment
    lam = (modulus / (4 * ei)) ** 0.25
    return load * lam / (2 * modulus)


def static_rail_deflection(track: dict, x_load: float, load: float) -> float:
    """Rail deflection under a single static load at x_load (downward positive), from the model."""
    spec = SimulationSpec.model_validate({
        "train": {"moving_loads": [{"force": load}]}, "speed_kmh": 1.0, "irregularity": {"spectrum": "none"},
        "track": dict(track, start_before_zone=-x_load), "solver": {"duration": 1e-4},
        "output": {"record": [f"rail.z@x={x_load}"]}})
    result = simulate(spec)
    assert result.metadata["recorded_x"][result.dof_names[0]] == pytest.approx(x_load, abs=1e-9)
    return -result.displacement[0, 0]


@pytest.mark.parametrize("rail_model", ["half-track", "lumped"])
@pytest.mark.parametrize("where", ["pad", "mid-bay"])
def test_static_deflection_matches_beam_on_elastic_foundation(rail_model, where):
    track = {"ballast_shear": False, "rail_model": rail_model}
    spacing = 0.615
    x_load = -49 * spacing - (0.5 * spacing if where == "mid-bay" else 0.0)
    load = LOAD * (2 if rail_model == "lumped" else 1)
    model = static_rail_deflection(track, x_load, load)
    closed = boef_deflection(track, load)
    assert model == pytest.approx(closed, rel=0.01)


def test_shear_springs_and_foundation_effects():
    x_load = -49 * 0.615
    no_shear = static_rail_deflection({"ballast_shear": False}, x_load, LOAD)
    with_shear = static_rail_deflection({}, x_load, LOAD)
    rigid_ground = static_rail_deflection({"ballast_shear": False, "foundation_stiffness": 1e15}, x_load, LOAD)
    # shear coupling of the ballast blocks stiffens the track (issue: by 6–10 %)
    assert 0.05 < 1 - with_shear / no_shear < 0.15
    # the default k_g = 5e9 N/m per sleeper adds less than 1 % to the static deflection
    assert 0 < no_shear / rigid_ground - 1 < 0.01


def static_residual(model, start) -> float:
    """max |R| / P of the coupled static equations, recomputed here from the state at t = 0."""
    track, vehicle = model.track, model.vehicle
    n_w = len(model.wheel_names)
    rows = np.repeat(np.arange(n_w), 4)
    B = sp.csr_matrix((start.rail_values.ravel(), (rows, start.rail_dofs.ravel())), shape=(n_w, track.n_dof))
    compression = model.delta0 + B @ start.ut + model.irregularity[0] - start.uv[vehicle.wheel_dof]
    force = hertz_force(compression, model.hertz_g)
    r_track = start.stiffness @ start.ut + B.T @ force
    r_vehicle = vehicle.stiffness @ start.uv
    np.add.at(r_vehicle, vehicle.wheel_dof, -(force - model.static_load))
    return max(np.abs(r_track).max(), np.abs(r_vehicle).max()) / model.static_load.max()


@pytest.mark.parametrize("formation", ["1M1T", "4M4T"])
def test_static_equilibrium_residual_below_1e_8_of_the_wheel_load(formation):
    spec = SimulationSpec.model_validate({"train": formation, "speed_kmh": 250.0})
    model = build_model(spec)
    start = core.initial_state(model)
    assert static_residual(model, start) < 1e-8
    # vehicle displacements are from the rigid-track equilibrium: the wheels sit on the deflected
    # rail with their static Hertz compression, i.e. wheel z = rail z under the wheel
    rail_under = (start.rail_values * start.ut[start.rail_dofs]).sum(axis=1)
    assert np.allclose(start.uv[model.vehicle.wheel_dof], rail_under, atol=1e-12)
    assert np.all(rail_under < -5e-4)  # the rail deflects about 1 mm under each wheel
    assert np.allclose(start.force, model.static_load, rtol=1e-10)


def test_no_start_transient_at_low_speed():
    # A densely supported track (0.1 m sleepers) so that the wheels' passage over discrete
    # supports (a steady excitation growing with v²) does not mask the start.
    spec = SimulationSpec.model_validate({
        "train": "1M", "speed_kmh": 3.0, "irregularity": {"spectrum": "none"},
        "track": {"sleeper_spacing": 0.1, "zone_sections": 1, "section_length": 2.0, "start_before_zone": 0.0,
                  "end_after_zone": 0.0, "end_buffer": 15.0},
        "solver": {"duration": 1.0},
        "output": {"record": ["car1.body.z", "car1.body.pitch"], "decimation": 10}})
    result = simulate(spec)
    assert result.metadata["static_residual"] < 1e-8
    body = np.abs(result.response("acceleration:car1.body.z")).max()
    assert body < 1e-5
    # a start 0.1 mm off the equilibrium would be seen: the body bounce (0.8 Hz) amplitude
    # 1e-4 m gives (2π·0.8)²·1e-4 ≈ 2.5e-3 m/s²
