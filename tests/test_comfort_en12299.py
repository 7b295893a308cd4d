"""EN 12299's mean comfort N_MV against closed forms and the weighting's published values."""

import numpy as np
import pytest

from tbtss_core.analysis.en12299 import block_rms_p95, comfort_index_nmv, weighting_response

DT = 1 / 200


def sine(amplitude: float, frequency: float, seconds: float) -> np.ndarray:
    t = np.arange(int(round(seconds / DT))) * DT
    return amplitude * np.sin(2 * np.pi * frequency * t + 0.3)


def test_the_weightings_match_iso_8041_s_values_at_100_rad_per_s():
    # ISO 8041 gives |W| at its reference 100 rad/s (15.915 Hz): Wb 0.8126, Wd 0.1261
    f = 100 / (2 * np.pi)
    assert abs(weighting_response(f, "Wb")) == pytest.approx(0.8126, abs=6e-5)
    assert abs(weighting_response(f, "Wd")) == pytest.approx(0.1261, abs=6e-5)
    # the pass band: Wb's step lifts 4-8 Hz above 1, Wd falls as 2 Hz/f above its 2 Hz corner
    assert 1.0 < abs(weighting_response(6.0, "Wb")) < 1.1 and abs(weighting_response(0.05, "Wb")) < 0.02
    assert abs(weighting_response(20.0, "Wd")) == pytest.approx(0.1, rel=0.05)


@pytest.mark.parametrize("frequency", [0.6, 1.0, 2.0, 4.0, 8.0, 16.0, 40.0])
def test_a_sinusoid_gives_six_times_its_weighted_rms(frequency):
    # whole periods in every 5 s block (f·5 an integer multiple of ... 0.6 Hz: 3 periods): every
    # block's weighted rms is A·|W(f)|/√2, so is its 95th percentile, and N_MV = 6 of it
    amplitude = 0.35
    z = sine(amplitude, frequency, 60.0)
    expected = 6 * amplitude * abs(weighting_response(frequency, "Wb")) / np.sqrt(2)
    assert comfort_index_nmv({"z": z}, DT) == pytest.approx(expected, rel=1e-9)
    lateral = 6 * amplitude * abs(weighting_response(frequency, "Wd")) / np.sqrt(2)
    assert comfort_index_nmv({"y": z}, DT) == pytest.approx(lateral, rel=1e-9)
    both = comfort_index_nmv({"y": z, "z": z}, DT)
    assert both == pytest.approx(np.hypot(expected, lateral), rel=1e-9)


def test_the_95th_percentile_is_over_the_blocks():
    # 20 blocks of 5 s, block k at amplitude a_k: P95 of a_k·|W|/√2 (numpy's linear interpolation)
    rng = np.random.default_rng(3)
    amplitudes = rng.uniform(0.1, 1.0, 20)
    z = np.concatenate([sine(a, 2.0, 5.0) for a in amplitudes])
    gain = abs(weighting_response(2.0, "Wb")) / np.sqrt(2)
    # the block edges break the sine's amplitude: the weighting smears each step over ~1/f1 s,
    # so compare to a few per cent, and the exact value from a stationary record above
    assert block_rms_p95(z, DT, "Wb") == pytest.approx(np.percentile(amplitudes * gain, 95), rel=0.03)
    with pytest.raises(ValueError, match="shorter than one 5 s block"):
        block_rms_p95(z[:900], DT, "Wb")


# --------------------------------------------------------------------------- as a ride index of a study
def long_run(small_study, **overrides):
    """The small study at 100 km/h over a track long enough for one 5 s block (5.3 s of run)."""
    track = {**small_study()["track"], "end_after_zone": 100.0}
    return small_study(speed_kmh=100.0, track=track, **overrides)


def test_n_mv_is_validated_with_its_field_paths(small_study):
    from workers.study_spec import SpecError, validate_spec

    with pytest.raises(SpecError) as info:
        validate_spec(small_study(ride_indices=["en12299:car1.body", "en12299:car1.bogie1"],
                                  output={"decimation": 30}))
    found = {p.path: p.message for p in info.value.problems}
    assert "holds no 5 s block" in found["ride_indices[0]"]
    assert "not a ride index" in found["ride_indices[1]"] and "en12299:car1.body" in found["ride_indices[1]"]
    assert "100 Hz" in found["output"]
    with pytest.raises(SpecError) as info:
        validate_spec(long_run(small_study, model="3d", responses=["acceleration:car1.body.z"],
                               ride_indices=["en12299:car1.body"]))
    assert "add 'acceleration:car1.body.y'" in {p.path: p.message for p in info.value.problems}["ride_indices[0]"]
    spec = validate_spec(long_run(small_study, ride_indices=["en12299:car1.body"], limits={"en12299:car1.body": 1.0}))
    assert spec.limit_settings()["en12299:car1.body"] == (1.0, "upper")


def test_a_study_stores_n_mv_and_its_exceedance(small_study, tmp_path):
    import xarray as xr

    from workers import runner

    data = long_run(small_study, ride_indices=["en12299:car1.body"], limits={"en12299:car1.body": 0.05})
    outcome = runner.run_in_process(data, tmp_path)
    assert outcome.status == "completed", outcome.summary
    points = xr.open_zarr(outcome.path, group="points", consolidated=False).load()
    rides = xr.open_zarr(outcome.path, group="ride_indices", consolidated=False).load()
    limits = xr.open_zarr(outcome.path, group="limits", consolidated=False).load()
    a = points.acceleration.sel(dof="car1.body.z").values
    dt = float(points.time.values[1] - points.time.values[0])
    expected = comfort_index_nmv({"z": a}, dt)
    value = float(rides.value.sel(index="en12299:car1.body").values[0])
    assert value == pytest.approx(float(expected[0]), rel=1e-12) and 0 < value < 5
    assert float(limits.exceedance_probability.sel(limit="en12299:car1.body")) == float(value > 0.05)


@pytest.mark.slow
def test_n_mv_of_a_pdem_design_has_its_gdee_density_and_exceedance(small_study, tmp_path):
    import xarray as xr

    from workers import runner

    pad = {"random": ["k_pc"], "k_pc": {"mean": 79e6, "std": 20e6, "shared": True}}
    data = long_run(small_study, analysis="pdem", random_parameters=pad, design={"method": "gp", "n": 6},
                    points_per_task=6, ride_indices=["en12299:car1.body"])
    outcome = runner.run_in_process(data, tmp_path)
    assert outcome.status == "completed", outcome.summary
    rides = xr.open_zarr(outcome.path, group="ride_indices", consolidated=False).load()
    values = rides.value.values[0]
    probability = xr.open_zarr(outcome.path, group="points", consolidated=False).probability.values
    middle = float(np.median(values))
    data["limits"] = {"en12299:car1.body": middle}
    again = runner.run_in_process(data, tmp_path)
    limits = xr.open_zarr(again.path, group="limits", consolidated=False).load()
    plain = float(limits.exceedance_probability.values[0])
    assert plain == pytest.approx(probability @ (values > middle))
    assert abs(float(limits.pdem_exceedance.values[0]) - plain) < 1 / 6 + 1e-9
    assert abs(float(rides.pdem_mean.values[0]) - probability @ values) < 0.1 * np.ptp(values)
    print(f"N_MV of 6 points: {values.min():.4f}-{values.max():.4f}, GDEE mean {float(rides.pdem_mean.values[0]):.4f}")
