"""The 3D track window (``solver.track_window``): only the track near the train integrated.

Issue 14: against the whole track to 1e-3 of each response's peak; the window really integrates
fewer rows; the spec refuses bad window values with located errors.
"""

import numpy as np
import pytest
from pydantic import ValidationError

from tbtss_core import SimulationSpec, build_model, simulate
from tbtss_core.dynamics import newmark3d
from tbtss_core.dynamics.loop import integrate
from tbtss_core.dynamics.model3d import window_rows
from tbtss_core.dynamics.simulate import start_output

#: One motor car over a 10 m zone whose record (the pad at 4.92 m) is beyond the window's reach at
#: t = 0: the front jumps to cover it on the way (100 m of run-in; ~4 s a run on the whole track).
LONG_RUN_IN = {"zone_sections": 1, "section_length": 10.0, "start_before_zone": 100.0, "end_after_zone": 0.0}


def spec3(**solver):
    return SimulationSpec.model_validate({"model": "3d", "train": "1M", "speed_kmh": 250.0, "track": dict(LONG_RUN_IN),
                                          "irregularity": {"spectrum": "german-high", "seed": 3}, "solver": solver})


def spec_hht(**solver):
    """The same run with the paper's integrator, HHT-α = −0.1."""
    return spec3(scheme="hht", hht_alpha=-0.1, **solver)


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


NEWMARK_ELEMENT_MODES = (
    "with the average-acceleration rule (Newmark) the whole track's rail carries undamped element modes folded to "
    "just below the Nyquist frequency (4.5 kHz at dt = 1e-4 s, 8.3 kHz at 5e-5 s) at ~1e-1 of the passage peak all "
    "along the track, which no window holds (docs/model.md §13.9): measured 4.9e-2 of the peak here (before the train "
    "arrives), and on the verification train the whole track's precursor is still 6e-2 of the peak 80 m ahead of the "
    "train; with HHT-alpha it passes (below)")


@pytest.mark.xfail(strict=True, reason=NEWMARK_ELEMENT_MODES)
def test_rail_acceleration_at_a_pad_agrees_to_1e_3(runs):
    full, windowed = runs
    for name in full.dof_names:
        if name.startswith("rail."):
            k = full.dof_names.index(name)
            assert _error(full.acceleration[:, k], windowed.acceleration[:, k]) < 1e-3, name


@pytest.fixture(scope="module")
def hht_runs():
    return simulate(build_model(spec_hht(track_window=False))), simulate(build_model(spec_hht(track_window=True)))


def test_with_hht_every_recorded_response_agrees_to_1e_3_rail_accelerations_too(hht_runs):
    """Issue 14's criterion on the paper's integrator: wheel forces, car bodies, rail and block
    displacements and accelerations at the pad, all within 1e-3 of their peaks."""
    full, windowed = hht_runs
    assert windowed.metadata["track_window"]["on"]
    assert _error(full.wheel_rail_force, windowed.wheel_rail_force) < 1e-3
    assert _error(full.lateral_force, windowed.lateral_force) < 1e-3
    assert any(name.startswith("rail.left.y") for name in full.dof_names)
    for k, name in enumerate(full.dof_names):
        assert _error(full.displacement[:, k], windowed.displacement[:, k]) < 1e-3, name
        assert _error(full.acceleration[:, k], windowed.acceleration[:, k]) < 1e-3, name
    assert _error(full.wheel_rail_force, windowed.wheel_rail_force) > 0.0


def test_the_front_covers_a_record_from_the_time_the_train_is_within_the_reach():
    model = build_model(spec_hht(track_window=True))
    run = model.start(None)
    track, wheels = run.arguments[2], run.arguments[5]
    solver, speed, dt = model.spec.solver, model.spec.speed, model.spec.solver.dt
    x_record = float(track.record_xs[0])  # the rearmost record: the first the train comes within reach of
    assert track.record_xs.size and x_record - model.wheel_x0.max() > solver.track_window_reach  # beyond it at t = 0
    bay_of = lambda x: int(np.floor((x - track.x_start) / track.bay_length))  # noqa: E731
    # the step at which the first wheelset comes within the reach
    n_reach = int(np.ceil((x_record - solver.track_window_reach - model.wheelset_x0.max()) / (speed * dt)))
    before = newmark3d._bays_at(n_reach - 1, dt, speed, track, wheels)
    after = newmark3d._bays_at(n_reach, dt, speed, track, wheels)
    x_front = model.wheelset_x0.max() + speed * dt * (n_reach - 1)
    assert before[1] == bay_of(x_front + solver.track_window_ahead) + 1
    n_bays = track.bay_rows.shape[1] - 1
    assert after[1] == min(bay_of(x_record + solver.track_window_record_margin) + 1, n_bays) > before[1]
    # and until the run ends the window holds the margin on both sides of the record
    for n in (n_reach, model.n_steps // 2, model.n_steps):
        lo, hi = newmark3d._bays_at(n, dt, speed, track, wheels)
        assert lo <= bay_of(x_record - solver.track_window_record_margin) and hi > bay_of(x_record + 10.0)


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
    model, run = _integrated(spec_hht(track_window=True))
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
    whole_model, whole = _integrated(spec_hht(track_window=False))
    assert whole.arguments[2].active_rows[0] == whole_model.n_steps * nt


@pytest.mark.parametrize("solver, where", [
    ({"track_window": True, "track_window_ahead": 12.0}, ("solver", "track_window_ahead")),
    ({"track_window": True, "track_window_behind": 1.0}, ("solver", "track_window_behind")),
    ({"track_window_damping": -1.0}, ("solver", "track_window_damping")),
    ({"track_window": True, "track_window_record_margin": 15.0}, ("solver", "track_window_record_margin")),
    ({"track_window_reach": -1.0}, ("solver", "track_window_reach")),
])
def test_bad_window_values_are_refused_where_they_are(solver, where):
    with pytest.raises(ValidationError) as info:
        spec3(**solver)
    assert any(tuple(e["loc"])[-2:] == where for e in info.value.errors()), info.value.errors()


def test_the_vertical_model_refuses_the_window_by_name():
    with pytest.raises(ValidationError, match="track_window.*3d model"):
        SimulationSpec.model_validate({"train": "1M", "speed_kmh": 250.0, "solver": {"track_window": True}})


def _verification_train(scheme: str, **extra):
    return SimulationSpec.model_validate({"model": "3d", "train": "1M1T", "speed_kmh": 250.0,
                                          "irregularity": {"spectrum": "german-low"},
                                          "solver": {"scheme": scheme, **extra.pop("solver", {})}, **extra})


@pytest.mark.slow
def test_the_rail_precursor_ahead_of_the_train_is_below_1e_3_beyond_the_reach_with_hht_only():
    """What sets track_window_reach: the whole track's rail acceleration at a pad while the first
    wheelset is still farther than the reach from it, against the pad's passage peak."""
    pads = (60.0, 72.0, 90.0)  # the pads more than the reach ahead of the train at t = 0
    names = [f"rail.left.{d}@x={x}" for x in pads for d in ("z", "y")]
    worst = {}
    for scheme in ("hht", "newmark"):
        model = build_model(_verification_train(scheme, output={"record": names}))
        result = simulate(model)
        x_front = model.wheel_x0.max() + model.spec.speed * result.time
        reach = model.spec.solver.track_window_reach
        worst[scheme] = 0.0
        for name in names:
            a = result.response(f"acceleration:{name}")
            far = float(name.split("=")[1]) - x_front >= reach
            assert far.any()
            worst[scheme] = max(worst[scheme], np.abs(a[far]).max() / np.abs(a).max())
    assert worst["hht"] < 1e-3  # measured 3e-4 (the lateral waves near the pinned–pinned frequency)
    assert worst["newmark"] > 1e-2  # measured 3e-2: the undamped element modes fill the track


@pytest.mark.slow
def test_verification_train_window_agrees_with_the_whole_track_on_every_record_with_hht():
    full = simulate(build_model(_verification_train("hht", solver={"track_window": False})))
    windowed = simulate(build_model(_verification_train("hht", solver={"track_window": True})))
    assert _error(full.wheel_rail_force, windowed.wheel_rail_force) < 1e-3
    assert _error(full.lateral_force, windowed.lateral_force) < 1e-3
    for k, name in enumerate(full.dof_names):
        assert _error(full.displacement[:, k], windowed.displacement[:, k]) < 1e-3, name
        assert _error(full.acceleration[:, k], windowed.acceleration[:, k]) < 1e-3, name
