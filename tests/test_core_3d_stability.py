"""Hunting stability of the 3D vehicle (issue 6, validation 2).

The critical speed from the eigenvalues of the linearised vehicle on rigid track
(``tbtss_core.analysis.stability``) against the onset seen in time simulations with the compiled
loop: a short lateral kink of one rail excites the wheelsets, and the lateral motion that follows
grows above the critical speed and decays below it. The eigenvalue analysis and the time loop
share only the model description (the contact law and the vehicle matrices), not the solution
method; the eigen-analysis itself is checked against Klingel's kinematic wavelength.

The eigenvalues are those of a rigid track; the time simulations use the 3D track with every
stiffness ×1000 (pads, blocks, and the rails' lateral bending and torsion) so that it is rigid
for the hunting mode: near the critical speed the growth rate changes by 0.05 1/s per km/h, and
with ×100 the rails' remaining lateral compliance (in series with the creep forces) still lowers
the onset by ≈ 3 %. On the default (flexible) track it is lower still (docs/model.md §13).
"""

import numpy as np
import pytest
from scipy.signal import butter, find_peaks, sosfiltfilt

from tbtss_core import SimulationSpec, simulate
from tbtss_core.analysis.stability import critical_speed, eigenvalues
from tbtss_core.presets import TRACK_DEFAULTS

STIFF = 1000.0
RIGID = {name: STIFF * TRACK_DEFAULTS[name] for name in (
    "pad_stiffness", "pad_lateral_stiffness", "ballast_stiffness", "subgrade_stiffness", "foundation_stiffness",
    "rail_lateral_second_moment", "rail_torsion_stiffness")}
RIGID.update(lateral_stiffness_ratio=1.0, ballast_shear=False)
NO_YAW_DAMPERS = {"preset": "crh3-motor", "anti_yaw_damping": 0.0}


def kink(amplitude: float = 1e-5) -> dict:
    """A measured profile: one half-sine alignment bump (4 m long) at x = 0, nothing else."""
    x = np.linspace(-300.0, 1200.0, 150001)
    y = np.where((x > 0) & (x < 4), amplitude * np.sin(np.pi * x / 4) ** 2, 0.0)
    return {"spectrum": "measured", "measured_x": x.tolist(), "measured_z": np.zeros_like(x).tolist(),
            "measured_alignment": y.tolist()}


def hunting_run(car: dict, speed_kmh: float, duration: float, track: dict | None = None):
    zone = speed_kmh / 3.6 * duration + 10.0
    spec = SimulationSpec.model_validate({
        "model": "3d", "train": {"cars": [car]}, "speed_kmh": speed_kmh, "irregularity": kink(),
        "track": dict({"zone_sections": 1, "section_length": zone, "start_before_zone": 5.0, "end_after_zone": 0.0,
                       "irregularity_taper_length": 0.0}, **(track or {})),
        "output": {"record": ["car1.wheelset1.y"], "decimation": 10}})
    return spec, simulate(spec)


def lateral_growth_rate(result, after: float = 0.4) -> float:
    """Exponential growth rate (1/s) of the wheelset's lateral oscillation band-passed 2–20 Hz."""
    y = result.response("displacement:car1.wheelset1.y")
    sos = butter(4, [2.0, 20.0], btype="band", fs=1 / (result.time[1] - result.time[0]), output="sos")
    band = sosfiltfilt(sos, y)
    keep = result.time > after
    peaks, _ = find_peaks(np.abs(band[keep]))
    t, amplitude = result.time[keep][peaks][1:-1], np.abs(band[keep][peaks])[1:-1]
    return float(np.polyfit(t, np.log(amplitude), 1)[0])


def test_eigenvalues_reproduce_klingels_kinematic_wavelength():
    # a wheelset held by (almost) nothing and very large longitudinal/lateral creep coefficients
    # rolls kinematically: the lateral motion is a sine of wavelength 2π·√(r0·b0/λ) (Klingel 1883)
    car = {"preset": "crh3-motor", "primary_lateral_stiffness": 1e-3, "primary_longitudinal_stiffness": 1e-3}
    spec = SimulationSpec.model_validate({"model": "3d", "train": {"cars": [car]}, "speed_kmh": 100.0,
                                          "contact": {"contact_angle_parameter": 0.0}})
    speed = 30.0
    eig = eigenvalues(spec, speed, creep_scale=(1e4, 1e4, 0.0, 0.0))
    n = len(eig.dof_names)
    lateral = eig.dof_names.index("car1.wheelset1.y")
    modes = [lam for k, lam in enumerate(eig.values)
             if lam.imag > 0 and np.argmax(np.abs(eig.vectors[:n, k])) == lateral]
    kinematic = min(modes, key=lambda lam: abs(lam.real))
    r0, b0, conicity = 0.46, 0.7465, spec.contact.conicity
    wavelength = 2 * np.pi * speed / kinematic.imag
    assert wavelength == pytest.approx(2 * np.pi * np.sqrt(r0 * b0 / conicity), rel=1e-6)
    assert abs(kinematic.real) < 1e-3 * kinematic.imag


@pytest.fixture(scope="module")
def variant_critical_speed():
    spec = SimulationSpec.model_validate({"model": "3d", "train": {"cars": [NO_YAW_DAMPERS]}, "speed_kmh": 250.0})
    return critical_speed(spec)


def test_time_simulation_onset_agrees_with_the_eigenvalues_within_five_percent(variant_critical_speed):
    # without anti-yaw dampers the motor car hunts at ≈ 300 km/h: a speed the tests can afford
    v_eig = variant_critical_speed.speed_kmh
    rates = {}
    for factor in (0.95, 1.05):
        spec, result = hunting_run(NO_YAW_DAMPERS, factor * v_eig, 1.5, RIGID)
        rates[factor] = lateral_growth_rate(result)
        eig = eigenvalues(spec, spec.speed)
        frequency = np.abs(eig.values.imag) / (2 * np.pi)
        hunting = eig.values[(frequency > 3) & (frequency < 12)]
        rates[f"eig {factor}"] = hunting.real.max()
    assert rates[0.95] < 0 < rates[1.05], rates
    # the onset by linear interpolation of the simulated growth rates
    onset = v_eig * (0.95 + 0.1 * (-rates[0.95]) / (rates[1.05] - rates[0.95]))
    assert onset == pytest.approx(v_eig, rel=0.05)
    # and the growth rates themselves are the eigenvalues' real parts (within 0.15 1/s)
    assert rates[0.95] == pytest.approx(rates["eig 0.95"], abs=0.15)
    assert rates[1.05] == pytest.approx(rates["eig 1.05"], abs=0.15)


@pytest.mark.parametrize("preset", ["crh3-motor", "crh3-trailer"])
def test_presets_are_stable_well_above_250_kmh(preset):
    spec = SimulationSpec.model_validate({"model": "3d", "train": {"cars": [{"preset": preset}]}, "speed_kmh": 250.0})
    found = critical_speed(spec)
    assert found is not None and found.speed_kmh > 1.5 * 250.0
    assert any(".bogie" in name or ".wheelset" in name for name in found.dominant_dofs)
    # without the anti-yaw dampers the same car hunts far lower
    damperless = SimulationSpec.model_validate({"model": "3d", "train": {"cars": [{"preset": preset,
                                                                                     "anti_yaw_damping": 0.0}]},
                                                "speed_kmh": 250.0})
    assert critical_speed(damperless).speed_kmh < 0.6 * found.speed_kmh


def test_preset_lateral_motion_decays_at_300_kmh_on_the_default_track():
    _, result = hunting_run({"preset": "crh3-motor"}, 300.0, 1.2)
    assert lateral_growth_rate(result) < -1.0


def envelope_ratio(result, early=(1.0, 1.5), late=(3.0, 3.5)) -> float:
    """Late over early peak of the band-passed lateral motion: > 1 grows, < 1 decays."""
    y = result.response("displacement:car1.wheelset1.y")
    sos = butter(4, [2.0, 20.0], btype="band", fs=1 / (result.time[1] - result.time[0]), output="sos")
    band = np.abs(sosfiltfilt(sos, y))
    window = lambda a, b: band[(result.time >= a) & (result.time < b)].max()  # noqa: E731
    return window(*late) / window(*early)


@pytest.mark.slow
@pytest.mark.parametrize("preset", ["crh3-motor", "crh3-trailer"])
def test_preset_onset_in_time_agrees_with_the_eigenvalues(preset):
    # with anti-yaw dampers the two bogies' hunting modes lie 0.1 Hz apart: over a second or two
    # their beating hides which one grows, so the motion is compared 2 s apart on a longer run
    spec = SimulationSpec.model_validate({"model": "3d", "train": {"cars": [{"preset": preset}]}, "speed_kmh": 250.0})
    v_eig = critical_speed(spec).speed_kmh
    below = envelope_ratio(hunting_run({"preset": preset}, 0.95 * v_eig, 3.6, RIGID)[1])
    above = envelope_ratio(hunting_run({"preset": preset}, 1.05 * v_eig, 3.6, RIGID)[1])
    assert below < 1 < above, (below, above)
