"""The fused vertical step computes what the step before the fusion computed.

Issue 14 (the vertical step's non-solve work) made the track's correctors and the next step's
predictor rows one pass after the backward substitution (``newmark._finish_track``) instead of a
corrector pass at the end of a step and a predictor pass at the start of the next; the
arithmetic is the same, so a run must agree with the previous kernel to rounding (here: to 1e-12
of each recorded series' peak; it is bit-identical on this machine).
``data/vertical_step_reference.npz`` holds short runs of the kernel before the change (main at
418efaa), made by :func:`reference_runs` (``python tests/test_core_vertical_step.py OUT.npz``):
a motor and a trailer car at 250 km/h over a 10 m zone, the German low-interference
irregularity, Newmark-β, HHT-α and generalised-α, with two rail elements per bay (bandwidth 7:
the width-8 substitutions) and six (bandwidth 15, Δt = 5e-5 s: the width-16 ones), every 10th
of 300 or 600 steps recorded.
"""

import sys
from pathlib import Path

import numpy as np
import pytest

from tbtss_core import SimulationSpec, build_model, simulate

REFERENCE = Path(__file__).parent / "data" / "vertical_step_reference.npz"
SHORT = {"zone_sections": 1, "section_length": 10.0, "start_before_zone": 5.0, "end_after_zone": 0.0}
TRACKS = {"two": ({**SHORT}, 1e-4), "six": ({**SHORT, "rail_elements_per_bay": 6}, 5e-5)}
SCHEMES = ("newmark", "hht", "generalised-alpha")
SERIES = ("displacement", "velocity", "acceleration", "force")


def _spec(track: str, scheme: str) -> SimulationSpec:
    geometry, dt = TRACKS[track]
    return SimulationSpec.model_validate({
        "train": "1M1T", "speed_kmh": 250.0, "track": geometry, "irregularity": {"spectrum": "german-low"},
        "solver": {"scheme": scheme, "duration": 0.03, "dt": dt}, "output": {"decimation": 10}})


def _series(result) -> dict[str, np.ndarray]:
    return {"displacement": result.displacement, "velocity": result.velocity,
            "acceleration": result.acceleration, "force": result.wheel_rail_force}


def reference_runs() -> dict[str, np.ndarray]:
    """The runs of the reference file, keyed ``'{track}-{scheme}.{series}'``."""
    out = {}
    for track in TRACKS:
        for scheme in SCHEMES:
            for name, values in _series(simulate(build_model(_spec(track, scheme)))).items():
                out[f"{track}-{scheme}.{name}"] = values
    return out


@pytest.mark.parametrize("scheme", SCHEMES)
@pytest.mark.parametrize("track", list(TRACKS))
def test_fused_step_equals_the_previous_step(track, scheme):
    reference = np.load(REFERENCE)
    result = simulate(build_model(_spec(track, scheme)))
    expected_bandwidth = {"two": 7, "six": 15}[track]
    assert result.metadata["track_bandwidth"] == expected_bandwidth  # the width-8 or the width-16 path
    for name, values in _series(result).items():
        old = reference[f"{track}-{scheme}.{name}"]
        assert values.shape == old.shape, name
        scale = np.abs(old).max(axis=0)
        assert (scale > 0).all(), name  # every recorded series moved: the comparison is not trivial
        assert (np.abs(values - old).max(axis=0) <= 1e-12 * scale).all(), name


if __name__ == "__main__":
    np.savez_compressed(sys.argv[1], **reference_runs())
