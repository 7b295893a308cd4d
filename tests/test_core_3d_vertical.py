"""The 3D model against the validated vertical half-track model (issue 6, validation 1).

Same vertical irregularity on both rails (``contact.irregularity_components = ['vertical']``),
symmetric cars and track: the symmetric part S_vert of the 3D track is the vertical model, so the
two differ only through what the vertical model does not have — the contact angle (the normal
forces' lateral components spread the rails, and the spreading enters the compression) and the
suspension heights (longitudinal springs at a height couple pitch and x). With those switched off
the two models must agree to round-off; with the presets' values the vertical responses within
0.5 %.
"""

import numpy as np
import pytest
from scipy.signal import butter, sosfiltfilt

from tbtss_core import SimulationSpec, simulate

FLAT = {"body_cg_above_secondary": 0.0, "secondary_above_bogie_cg": 0.0, "bogie_cg_above_axle": 0.0}
SHORT = {"zone_sections": 2, "section_length": 10.0, "start_before_zone": 5.0, "end_after_zone": 0.0}


def runs(train, track=None, variants=(), pads=(12.5,)):
    """The vertical half-track run and 3D runs (one per variant: contact and car overrides)."""
    base = {"train": train, "speed_kmh": 250.0, "irregularity": {"spectrum": "german-low", "seed": 2021}}
    if track:
        base["track"] = track
    cars_in_train = SimulationSpec.model_validate(base).train.car_list()
    body = [f"car{k}.body.z" for k in range(1, len(cars_in_train) + 1)]
    vertical = body + ["car1.bogie1.z", "car1.body.pitch"] + [f"rail.z@x={x}" for x in pads] + [
        f"sleeper.z@x={pads[0]}", f"ballast.z@x={pads[0]}", f"subgrade.z@x={pads[0]}"]
    three_d = body + ["car1.bogie1.z", "car1.body.pitch"] + [f"rail.left.z@x={x}" for x in pads] + [
        f"sleeper.z@x={pads[0]}", f"ballast.left.z@x={pads[0]}", f"subgrade.left.z@x={pads[0]}"]
    rv = simulate(SimulationSpec.model_validate(dict(base, output={"record": vertical})))
    out = []
    for contact, cars in variants:
        spec3 = dict(base, model="3d", contact=dict({"irregularity_components": ["vertical"]}, **(contact or {})),
                     output={"record": three_d})
        if cars is not None:
            spec3["train"] = {"cars": [dict({"preset": car.preset}, **cars) for car in cars_in_train]}
        out.append(simulate(SimulationSpec.model_validate(spec3)))
    return rv, out


def test_without_the_lateral_couplings_the_3d_model_is_the_vertical_model():
    rv, (r3,) = runs("1M", SHORT, [({"contact_angle": 0.0, "contact_angle_parameter": 0.0}, FLAT)])
    for name in ("displacement", "velocity", "acceleration"):
        a, b = getattr(rv, name), getattr(r3, name)
        assert np.abs(a - b).max(axis=0) / np.abs(a).max(axis=0) == pytest.approx(0, abs=1e-9), name
    # both rails carry the half-track wheel force
    for side in (0, 1):
        assert np.abs(r3.wheel_rail_force[:, side::2] - rv.wheel_rail_force).max() < 1e-9 * rv.wheel_rail_force.max()
    # and nothing moves laterally
    assert np.abs(r3.lateral_force).max() < 1e-12 * rv.wheel_rail_force.max()


def peaks(result, car_x0, zone, speed, n_cars, pads):
    """Peak |response| while the car (or the train) is over the zone: the paper's quantities."""
    t = result.time
    out = {}
    for car in range(1, n_cars + 1):
        x = car_x0[car - 1] + speed * t
        over = (x >= 0) & (x <= zone)
        out[f"car{car} body z"] = np.abs(result.displacement[over, car - 1]).max()
        out[f"car{car} body z acceleration"] = np.abs(result.acceleration[over, car - 1]).max()
    sos = butter(4, 150.0, fs=1 / (t[1] - t[0]), output="sos")
    for k, x in enumerate(pads):
        column = n_cars + 2 + k
        out[f"rail z at {x}"] = np.abs(result.displacement[:, column]).max()
        out[f"rail z acceleration (<150 Hz) at {x}"] = np.abs(sosfiltfilt(sos, result.acceleration[:, column])).max()
    for k, name in enumerate(("sleeper", "ballast", "subgrade")):
        out[f"{name} z"] = np.abs(result.displacement[:, n_cars + 2 + len(pads) + k]).max()
    out["wheel-rail force"] = np.abs(result.wheel_rail_force).max()
    return out


def test_paper_run_vertical_responses_agree_within_half_a_percent():
    pads = (7.5, 22.5, 37.5, 52.5)
    rv, (r3, r3_flat) = runs("1M1T", variants=[(None, None), (None, FLAT)], pads=pads)
    speed = 250.0 / 3.6
    x0 = [-30.0 - 1.25 - 8.6875, -30.0 - 24.775 - 1.25 - 8.6875]  # body centres at t = 0
    ref = peaks(rv, x0, 60.0, speed, 2, pads)
    # presets: the paper's responses (car body displacement and acceleration, rail displacement at
    # the pads), the other track displacements and the wheel force within 0.5 %
    got = peaks(r3, x0, 60.0, speed, 2, pads)
    change = {key: got[key] / ref[key] - 1 for key in ref if "rail z acceleration" not in key}
    worst = max(change, key=lambda key: abs(change[key]))
    assert abs(change[worst]) < 0.005, f"{worst}: {100 * change[worst]:+.3f} %"
    # the low-passed rail acceleration differs by up to 0.8 % through the bogie pitch: in 3D the
    # longitudinal primary springs act at the axle height (H_tw), which the vertical model lacks.
    # Without the suspension heights every response, the rail acceleration too, is within 0.5 %.
    flat = peaks(r3_flat, x0, 60.0, speed, 2, pads)
    change = {key: flat[key] / ref[key] - 1 for key in ref}
    worst = max(change, key=lambda key: abs(change[key]))
    assert abs(change[worst]) < 0.005, f"{worst}: {100 * change[worst]:+.3f} %"
    # the two rails of the 3D track carry the same vertical load (symmetric excitation)
    assert np.abs(r3.wheel_rail_force[:, 0::2] - r3.wheel_rail_force[:, 1::2]).max() < 1e-6 * ref["wheel-rail force"]
