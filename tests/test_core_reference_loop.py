"""The careful scipy loop (the bench's baseline) computes what the compiled loop computes."""

import numpy as np
import pytest

from tbtss_core import SimulationSpec, build_model, simulate
from tbtss_core.dynamics.reference_loop import careful_loop

SHORT = {"zone_sections": 1, "section_length": 10.0, "start_before_zone": 5.0, "end_after_zone": 0.0}
MOVING_LOADS = {"moving_loads": [{"force": 7e4}, {"force": 6e4, "offset": 2.5}]}


@pytest.mark.parametrize("scheme", ["newmark", "hht", "generalised-alpha"])
@pytest.mark.parametrize("train", ["1M1T", MOVING_LOADS], ids=["train", "moving-loads"])
def test_careful_loop_equals_the_compiled_loop(train, scheme):
    spec = SimulationSpec.model_validate({
        "train": train, "speed_kmh": 250.0, "track": SHORT, "irregularity": {"spectrum": "german-low"},
        "solver": {"scheme": scheme, "duration": 0.04}})
    model = build_model(spec)
    compiled = simulate(model)
    careful = careful_loop(model)
    assert careful["steps"] == model.n_steps == 400
    assert np.abs(careful["force"] - compiled.wheel_rail_force).max() < 1e-9 * model.static_load.max()
    for key, series in (("displacement", compiled.displacement), ("velocity", compiled.velocity),
                        ("acceleration", compiled.acceleration)):
        scale = np.abs(series).max(axis=0)
        assert (np.abs(careful[key] - series).max(axis=0) <= 1e-8 * scale).all(), key
    # the comparison is not trivial: the track moved, and the Hertz forces of a train changed
    assert np.ptp(compiled.displacement, axis=0).min() > 0.0
    if train == "1M1T":
        assert np.ptp(compiled.wheel_rail_force, axis=0).min() > 1e-6 * model.static_load.min()


def test_careful_loop_times_its_parts_and_keeps_a_narrow_rail_block():
    spec = SimulationSpec.model_validate({"train": "1M", "speed_kmh": 250.0, "track": SHORT,
                                          "solver": {"duration": 0.002}})
    model = build_model(spec)
    out = careful_loop(model, n_steps=10)
    assert out["steps"] == 10 and out["force"].shape == (11, len(model.wheel_names))
    assert 0 < out["loop_cpu_seconds"] <= out["cpu_seconds"] and 0 < out["loop_seconds"] <= out["seconds"]
    n_rail = 2 * model.track.layout.n_rail_nodes
    assert 1 <= out["rail_band"] < n_rail // 2


@pytest.mark.parametrize("scheme", ["newmark", "hht", "generalised-alpha"])
def test_chunk_boundaries_do_not_change_a_run(monkeypatch, scheme):
    """The kernel folds α_f F_n in through the previous step's wheel windows, keeps each wheel's
    unit responses and makes the next step's predictor rows inside the backward substitution; a
    chunk starts without them and rebuilds them: the run is bit-identical."""
    import importlib

    driver = importlib.import_module("tbtss_core.dynamics.simulate")  # the module, not the function

    spec = SimulationSpec.model_validate({
        "train": "1M1T", "speed_kmh": 250.0, "track": SHORT, "irregularity": {"spectrum": "german-low"},
        "solver": {"scheme": scheme, "duration": 0.03}})
    model = build_model(spec)
    whole = simulate(model)
    monkeypatch.setattr(driver, "CHUNK_STEPS", 7)
    chunked = simulate(model)
    assert np.array_equal(whole.wheel_rail_force, chunked.wheel_rail_force)
    assert np.array_equal(whole.acceleration, chunked.acceleration)
    assert np.ptp(whole.wheel_rail_force, axis=0).min() > 0.0
