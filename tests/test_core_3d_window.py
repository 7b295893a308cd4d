"""The 3D track window (``solver.track_window``): only the track near the train integrated.

Issue 14: against the whole track to 1e-3 of each response's peak; the window really integrates
fewer rows; the spec refuses bad window values with located errors.
"""

import numpy as np
import pytest
from pydantic import ValidationError

from tbtss_core import SimulationSpec, build_model, simulate
from tbtss_core.dynamics.loop import integrate
from tbtss_core.dynamics.model3d import window_rows
from tbtss_core.dynamics.simulate import start_output

SHORT = {"zone_sections": 1, "section_length": 10.0, "start_before_zone": 5.0, "end_after_zone": 0.0}


def spec3(**solver):
    return SimulationSpec.model_validate({"model": "3d", "train": "1M", "speed_kmh": 250.0, "track": dict(SHORT),
                                          "irregularity": {"spectrum": "german-high", "seed": 3}, "solver": solver})


@pytest.fixture(scope="module")
def runs():
    return simulate(build_model(spec3(track_window=False))), simulate(build_model(spec3(track_window=True)))


def _error(full, windowed):
    return np.abs(full - windowed).max() / np.abs(full).max()


def test_window_agrees_with_the_whole_track_in_forces_car_bodies_and_track_displacements(runs):
    full, windowed = runs
    assert windowed.metadata["track_window"]["on"] and not full.metadata["track_window"]["on"]
    assert _error(full.wheel_rail_force, windowed.wheel_rail_force) < 1e-3
    for name in ("car1.body.z", "car1.body.y"):
        k = full.dof_names.index(name)
        assert _error(full.displacement[:, k], windowed.displacement[:, k]) < 1e-3, name
        assert _error(full.acceleration[:, k], windowed.acceleration[:, k]) < 1e-3, name
    for name in full.dof_names:
        if name.startswith(("rail.left.z", "rail.right.z", "sleeper.z", "ballast.left.z", "subgrade.left.z")):
            k = full.dof_names.index(name)
            assert _error(full.displacement[:, k], windowed.displacement[:, k]) < 1e-3, name
    # and the window changed something: it is not the whole track in disguise
    assert _error(full.wheel_rail_force, windowed.wheel_rail_force) > 0.0


@pytest.mark.xfail(strict=True, reason="the rail's acceleration at a pad carries waves that run far ahead of the "
                   "train and the window's ends (docs/performance.md §3a): measured 2e-2 of the peak here, 6-11e-2 "
                   "on the verification train")
def test_rail_acceleration_at_a_pad_agrees_to_1e_3(runs):
    full, windowed = runs
    for name in full.dof_names:
        if name.startswith("rail."):
            k = full.dof_names.index(name)
            assert _error(full.acceleration[:, k], windowed.acceleration[:, k]) < 1e-3, name


def test_a_window_over_the_whole_track_is_the_whole_track(runs):
    full, _ = runs
    everything = simulate(build_model(spec3(track_window=True, track_window_ahead=1000.0,
                                            track_window_behind=1000.0)))
    assert np.array_equal(full.wheel_rail_force, everything.wheel_rail_force)
    assert np.array_equal(full.acceleration, everything.acceleration)


def _integrated(spec):
    model = build_model(spec)
    run = model.start(None)
    out = start_output(model, run)
    assert integrate(0, model.n_steps, *run.arguments, run.state, out) == 0
    return model, run


def test_the_window_integrates_fewer_rows_and_leaves_the_rest_at_rest():
    model, run = _integrated(spec3(track_window=True))
    track, wheels = run.arguments[2], run.arguments[5]
    dt, speed, nt = model.spec.solver.dt, model.spec.speed, model.track.n_dof
    expected = sum(b - a for n in range(1, model.n_steps + 1) for a, b in window_rows(track, wheels, n, dt, speed))
    assert track.active_rows[0] == expected
    assert track.active_rows[0] < 0.7 * model.n_steps * nt
    # ahead of the window's end the track has never moved (it holds its static deflection); behind its
    # rear it is held still
    last = window_rows(track, wheels, model.n_steps, dt, speed)
    offsets = model.track.offsets
    for s, (a, b) in enumerate(last):
        assert np.all(run.state.vt[b:offsets[s + 1]] == 0.0) and np.all(run.state.at[b:offsets[s + 1]] == 0.0)
        assert np.all(run.state.vt[offsets[s]:a] == 0.0) and np.all(run.state.at[offsets[s]:a] == 0.0)
        assert a > offsets[s]  # the rear has moved
    whole_model, whole = _integrated(spec3(track_window=False))
    assert whole.arguments[2].active_rows[0] == whole_model.n_steps * nt


@pytest.mark.parametrize("solver, where", [
    ({"track_window": True, "track_window_ahead": 12.0}, ("solver", "track_window_ahead")),
    ({"track_window": True, "track_window_behind": 1.0}, ("solver", "track_window_behind")),
    ({"track_window_damping": -1.0}, ("solver", "track_window_damping")),
])
def test_bad_window_values_are_refused_where_they_are(solver, where):
    with pytest.raises(ValidationError) as info:
        spec3(**solver)
    assert any(tuple(e["loc"])[-2:] == where for e in info.value.errors()), info.value.errors()


def test_the_vertical_model_refuses_the_window_by_name():
    with pytest.raises(ValidationError, match="track_window.*3d model"):
        SimulationSpec.model_validate({"train": "1M", "speed_kmh": 250.0, "solver": {"track_window": True}})
