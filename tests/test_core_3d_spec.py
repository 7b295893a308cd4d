"""3D specs: bad input named by field, responses, fields along the track, failures and cancellation."""

import numpy as np
import pytest
from pydantic import ValidationError

from tbtss_core import SimulationDiverged, SimulationSpec, build_model, simulate
from tbtss_core.dynamics import SimulationCancelled

SHORT = {"zone_sections": 1, "section_length": 10.0, "start_before_zone": 5.0, "end_after_zone": 0.0}


def spec3(**overrides):
    base = {"model": "3d", "train": "1M", "speed_kmh": 250.0, "track": dict(SHORT),
            "irregularity": {"spectrum": "german-low", "seed": 4}}
    base.update(overrides)
    return SimulationSpec.model_validate(base)


def error_text(exc: ValidationError) -> str:
    return " ".join(f"{'.'.join(map(str, e['loc']))}: {e['msg']}" for e in exc.errors())


@pytest.mark.parametrize("bad, words", [
    ({"model": "2d"}, ["model"]),
    ({"track": dict(SHORT, rail_model="lumped")}, ["track.rail_model", "3d"]),
    ({"train": {"moving_loads": [{"force": 7e4}]}}, ["train.moving_loads"]),
    ({"output": {"record": ["rail.z@x=3"]}}, ["record", "name the side"]),
    ({"output": {"record": ["car1.wheelset2.pitch"]}}, ["record", "no pitch"]),
    ({"output": {"record": ["ballast.left.x@x=3"]}}, ["record", "not integrated"]),
    ({"output": {"record": ["sleeper.left.z@x=3"]}}, ["record", "rigid body"]),
    ({"track": dict(SHORT, pad_lateral_stiffness=-1.0)}, ["pad_lateral_stiffness"]),
    ({"train": {"cars": [{"preset": "crh3-motor", "anti_yaw_damping": -5.0}]}}, ["anti_yaw_damping"]),
    ({"contact": {"wheel_transverse_radius": -0.2}}, ["wheel_transverse_radius"]),
    ({"contact": {"irregularity_components": ["vertical", "twist"]}}, ["irregularity_components"]),
    ({"contact": {"creep_saturation": "polach"}}, ["creep_saturation"]),
])
def test_invalid_3d_input_names_its_field(bad, words):
    with pytest.raises(ValidationError) as info:
        spec3(**bad)
    text = error_text(info.value)
    for word in words:
        assert word in text, text


def test_3d_names_in_a_vertical_spec_are_rejected():
    with pytest.raises(ValidationError) as info:
        SimulationSpec.model_validate({"train": "1M", "speed_kmh": 100.0, "output": {"record": ["rail.left.y@x=0"]}})
    assert "model: '3d'" in error_text(info.value)


def test_vertical_specs_do_not_change_with_the_3d_fields():
    spec = SimulationSpec.model_validate({"train": "1M1T", "speed_kmh": 250.0})
    assert spec.model == "vertical"
    assert type(build_model(spec)).__name__ == "VerticalModel"


def test_responses_per_wheel_and_contract_names():
    result = simulate(spec3(output={"record": ["rail.left.z@x=5.0", "rail.right.y@x=5.2", "sleeper.rx@x=5",
                                               "ballast.right.y@x=5", "car1.bogie2.rz", "car1.wheelset4.x"]}))
    assert result.dof_names == ["rail.left.z@x=4.920", "rail.right.y@x=5.228", "sleeper.rx@x=4.920",
                                "ballast.right.y@x=4.920", "car1.bogie2.rz", "car1.wheelset4.x"]
    assert result.wheel_names[:2] == ["car1.wheelset1.left", "car1.wheelset1.right"] and len(result.wheel_names) == 8
    name = "car1.wheelset2.right"
    k = result.wheel_names.index(name)
    normal = result.response(f"wheel_rail_force:{name}")
    lateral = result.response(f"lateral_force:{name}")
    assert np.array_equal(normal, result.wheel_rail_force[:, k])
    assert np.array_equal(lateral, result.lateral_force[:, k])
    q_over_p = result.response(f"derailment_coefficient:{name}")
    assert np.allclose(q_over_p * normal, lateral)
    static = result.metadata["static_wheel_loads"][name]
    assert np.allclose(result.response(f"unloading_ratio:{name}"), (static - normal) / static)
    # the paper's sign: the rail goes down under the train; the contact angle spreads the rails
    assert result.response("displacement:rail.left.z@x=5.0").min() < -5e-4
    assert np.median(lateral) > 0
    with pytest.raises(KeyError):
        result.response("lateral_force:car1.wheelset1")
    vertical = simulate(SimulationSpec.model_validate({"train": "1M", "speed_kmh": 250.0, "track": dict(SHORT),
                                                       "solver": {"duration": 0.01}}))
    with pytest.raises(KeyError, match="3D"):
        vertical.response("lateral_force:car1.wheelset1")


def test_default_records_in_3d():
    result = simulate(SimulationSpec.model_validate({"model": "3d", "train": "1M1T", "speed_kmh": 250.0,
                                                     "irregularity": {"spectrum": "none"},
                                                     "solver": {"duration": 0.01}}))
    assert result.dof_names[:4] == ["car1.body.z", "car1.body.y", "car2.body.z", "car2.body.y"]
    assert "rail.left.z@x=37.515" in result.dof_names and "rail.right.y@x=37.515" in result.dof_names
    assert result.metadata["vehicle_dof"] == 2 * 38


def test_fields_act_in_3d_per_section_and_per_sleeper():
    model = build_model(spec3(track=dict(SHORT, zone_sections=2, section_length=5.0),
                              output={"record": ["rail.left.z@x=2.5", "rail.left.y@x=2.5", "ballast.left.y@x=2.5"]}))
    per_section = {"k_pc": np.array([50e6, 100e6]), "k_b": np.array([160e6, 220e6])}
    sections = model.track.layout.section_of_sleeper()
    per_sleeper = {}
    for name, values in per_section.items():
        full = model.track.default_fields()[name]
        full[sections >= 0] = values[sections[sections >= 0]]
        per_sleeper[name] = full
    a, b, c = simulate(model, per_section), simulate(model, per_sleeper), simulate(model)
    assert np.array_equal(a.displacement, b.displacement)
    change = np.abs(a.displacement - c.displacement).max(axis=0) / np.abs(c.displacement).max(axis=0)
    assert np.all(change > 1e-3)  # vertical and lateral responses both follow the fields
    # the lateral pad and ballast springs follow the vertical fields in proportion
    k_default, _ = model.track.spring_values(model.track.default_fields())
    doubled = {name: 2 * value for name, value in model.track.default_fields().items()}
    k_double, _ = model.track.spring_values(doubled)
    field_springs = model.track._k_field >= 0
    assert np.allclose(k_double[field_springs], 2 * k_default[field_springs])


def test_runaway_contact_reports_when_and_where():
    x = np.linspace(-100.0, 100.0, 4001)
    step = np.where(x > 10.0, 0.03, 0.0)  # a 30 mm step in both rail tops at x = 10 m
    spec = spec3(irregularity={"spectrum": "measured", "measured_x": x.tolist(), "measured_z": step.tolist()})
    with pytest.raises(SimulationDiverged) as info:
        simulate(spec)
    err = info.value
    assert err.location.startswith("car1.wheelset1.")
    arrival = (10.0 + spec.track.start_before_zone) / spec.speed
    assert arrival <= err.time < arrival + 0.01
    assert "runaway contact" in err.reason


def test_non_finite_values_stop_the_run_at_once():
    model = build_model(spec3())
    model.irregularity_y[1234, 5] = np.nan
    with pytest.raises(SimulationDiverged) as info:
        simulate(model)
    assert info.value.time == pytest.approx(1234 * 1e-4)
    assert info.value.location.startswith("car1.wheelset3.right")
    assert "non-finite" in info.value.reason


def test_should_stop_cancels_and_decimation_keeps_every_nth_step():
    calls = []

    def stop():
        calls.append(1)
        return len(calls) > 2

    with pytest.raises(SimulationCancelled) as info:
        simulate(spec3(), should_stop=stop)
    assert info.value.time == pytest.approx(2000 * 1e-4)
    full, tenth = simulate(spec3()), simulate(spec3(output={"decimation": 10}))
    for name in ("displacement", "acceleration", "wheel_rail_force", "lateral_force"):
        assert np.array_equal(getattr(tenth, name), getattr(full, name)[::10])
