"""The benchmark command runs its cases and reports the figures the contract names (not timed)."""

import json

from tbtss_core import bench


def test_simulation_case_reports_the_contract_figures():
    spec = {"train": "1M", "speed_kmh": 250.0, "irregularity": {"spectrum": "none"},
            "track": {"zone_sections": 1, "section_length": 5.0, "start_before_zone": 2.0, "end_after_zone": 0.0}}
    fig = bench.simulation_case(spec, repeats=1, baseline_steps=20)
    for key in ("seconds", "dof", "steps", "steps_per_second", "baseline_seconds", "speedup"):
        assert key in fig
    assert fig["steps_per_second"] == fig["steps"] / fig["seconds"]
    assert fig["baseline_steps_measured"] == 20
    json.dumps(fig)


def test_cases_are_registered_by_name():
    assert {"verification-train", "eight-car-train", "verification-train-3d", "eight-car-train-3d"} <= set(bench.CASES)


def test_3d_simulation_case_reports_the_contract_figures():
    spec = {"model": "3d", "train": "1M", "speed_kmh": 250.0, "irregularity": {"spectrum": "none"},
            "track": {"zone_sections": 1, "section_length": 5.0, "start_before_zone": 2.0, "end_after_zone": 0.0}}
    fig = bench.simulation_case(spec, repeats=1, baseline_steps=5)
    for key in ("seconds", "dof", "steps", "steps_per_second", "baseline_seconds", "speedup", "track_system_dofs"):
        assert key in fig
    assert fig["model"] == "3d" and fig["baseline_steps_measured"] == 5
    json.dumps(fig)
