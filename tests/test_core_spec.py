"""Simulation specs: defaults, shorthands and bad input rejected with the field named."""

import numpy as np
import pytest
from pydantic import ValidationError

from tbtss_core import SimulationSpec, build_model
from tbtss_core.presets import VEHICLE_PRESETS


def spec(**overrides):
    base = {"train": "1M1T", "speed_kmh": 250.0, "irregularity": {"spectrum": "none"}}
    base.update(overrides)
    return SimulationSpec.model_validate(base)


def error_text(exc: ValidationError) -> str:
    return " ".join(f"{'.'.join(map(str, e['loc']))}: {e['msg']}" for e in exc.errors())


def test_formation_shorthand_expands_in_running_order():
    s = spec(train="2M1T")
    assert [car.preset for car in s.train.car_list()] == ["crh3-motor", "crh3-motor", "crh3-trailer"]
    s = spec(train={"formation": "MTTM"})
    assert [car.preset[5] for car in s.train.car_list()] == ["m", "t", "t", "m"]


def test_car_overrides_replace_only_the_named_value():
    s = spec(train={"cars": [{"preset": "crh3-motor", "body_mass": 50_000.0}]})
    values = s.train.car_list()[0].values()
    assert values["body_mass"] == 50_000.0
    assert values["bogie_mass"] == VEHICLE_PRESETS["crh3-motor"]["bogie_mass"]


@pytest.mark.parametrize("bad, field", [
    ({"train": {"cars": [{"preset": "crh3-motor", "body_mass": -1.0}]}}, "body_mass"),
    ({"track": {"sleeper_mass": -340.0}}, "sleeper_mass"),
    ({"train": {"cars": [{"preset": "ice-99"}]}}, "preset"),
    ({"train": "3X"}, "formation"),
    ({"speed_kmh": 0.0}, "speed_kmh"),
    ({"speed_kmh": 5e-324}, "speed_kmh"),  # positive, but speed_kmh / 3.6 underflows to 0
    ({"speed_kmh": 0.5}, "speed_kmh"),
    ({"solver": {"dt": 5e-3}}, "dt"),
    ({"solver": {"scheme": "euler"}}, "scheme"),
    ({"output": {"record": ["rail.q@x=3"]}}, "record"),
    ({"track": {"rail_elements_per_bay": 1}}, "rail_elements_per_bay"),
    ({"track": {"pad_stiffnes": 1e8}}, "pad_stiffnes"),
])
def test_invalid_values_name_their_field(bad, field):
    with pytest.raises(ValidationError) as info:
        spec(**bad)
    assert field in error_text(info.value)


def test_dt_too_large_for_the_output_rate():
    with pytest.raises(ValidationError) as info:
        spec(solver={"dt": 1e-4}, output={"interval": 5e-5})
    text = error_text(info.value)
    assert "solver.dt" in text and "output rate" in text
    assert spec(solver={"dt": 1e-4}, output={"interval": 1e-3}).decimation == 10


def test_zone_longer_than_the_track():
    with pytest.raises(ValidationError) as info:
        spec(track={"length": 50.0})
    assert "longer than the track" in error_text(info.value) and "track.length" in error_text(info.value)


def test_run_in_too_short_for_the_train():
    with pytest.raises(ValidationError) as info:
        spec(track={"run_in": 40.0})
    assert "track.run_in" in error_text(info.value)


def test_record_outside_track_or_unknown_car():
    with pytest.raises(ValidationError) as info:
        spec(output={"record": ["rail.z@x=5000"]})
    assert "outside the modelled track" in error_text(info.value)
    with pytest.raises(ValidationError) as info:
        spec(output={"record": ["car3.body.z"]})
    assert "car the train does not have" in error_text(info.value)


def test_duration_longer_than_the_laid_out_run():
    with pytest.raises(ValidationError) as info:
        spec(solver={"duration": 10.0})
    assert "solver.duration" in error_text(info.value)


def test_unstable_newmark_parameters_rejected():
    with pytest.raises(ValidationError) as info:
        spec(solver={"newmark_beta": 0.2, "newmark_gamma": 0.6})
    assert "newmark_beta" in error_text(info.value)


def test_generalised_alpha_coefficients_reduce_to_known_schemes():
    beta, gamma, am, af = spec(solver={"scheme": "hht", "hht_alpha": -0.1}).solver.coefficients()
    assert (beta, gamma, am, af) == pytest.approx((1.1**2 / 4, 0.6, 0.0, 0.1))
    # ρ∞ = 1 is the trapezoidal rule shifted to the mid-point: γ = 1/2, β = 1/4
    beta, gamma, am, af = spec(solver={"scheme": "generalised-alpha", "rho_infinity": 1.0}).solver.coefficients()
    assert (beta, gamma, am, af) == pytest.approx((0.25, 0.5, 0.5, 0.5))


def test_default_layout_follows_the_issue_rules():
    s = spec()
    model = build_model(s)
    span = s.train.wheel_span()
    assert span == pytest.approx(24.775 + 2 * (8.6875 + 1.25))
    front0 = model.wheel_x0.max()
    assert front0 == pytest.approx(-30.0)
    last_final = model.wheel_x0.min() + s.speed * model.n_steps * s.solver.dt
    assert last_final == pytest.approx(60.0 + 10.0, abs=s.speed * s.solver.dt)
    assert model.track.layout.x_start <= model.wheel_x0.min() - s.track.end_buffer + s.track.sleeper_spacing
    sections = model.track.layout.section_of_sleeper()
    assert set(np.unique(sections)) == {-1, 0, 1, 2, 3}
    x = model.sleeper_x
    inside = sections >= 0
    assert np.all(sections[inside] == np.floor(x[inside] / 15.0))


def test_bad_fields_are_rejected_with_the_type_named():
    from tbtss_core import simulate
    model = build_model(spec(solver={"duration": 1e-3}))
    with pytest.raises(ValueError, match="k_pc"):
        simulate(model, fields={"k_pc": np.array([1.0, 2.0, 3.0])})
    with pytest.raises(ValueError, match="stiffness must be positive"):
        simulate(model, fields={"k_s": np.array([8e7, -1.0, 8e7, 8e7])})
    with pytest.raises(ValueError, match="unknown parameter type"):
        simulate(model, fields={"k_x": np.ones(4)})
