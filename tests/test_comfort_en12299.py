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
