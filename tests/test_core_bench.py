"""The benchmark cases report the contract's figures and the fair-baseline ones (not timed)."""

import json

import numpy as np
import pytest

from tbtss_core import SimulationSpec, bench, build_model

SHORT = {"zone_sections": 1, "section_length": 5.0, "start_before_zone": 2.0, "end_after_zone": 0.0}
#: 1000 steps: enough for the per-step figures to stand above the set-up, short on a busy machine.
BRIEF = {"duration": 0.1}
CONTRACT = ("seconds", "dof", "steps", "steps_per_second", "baseline_seconds", "speedup")


def _positive(*values):
    return all(isinstance(v, float) and v > 0 for v in values)


def test_vertical_case_names_its_baseline_floor_cpu_wall_and_load():
    spec = {"train": "1M", "speed_kmh": 250.0, "irregularity": {"spectrum": "none"}, "track": SHORT,
            "solver": BRIEF}
    fig = bench.simulation_case(spec, repeats=2, careful_steps=20)
    for key in CONTRACT:
        assert key in fig
    assert fig["steps_per_second"] == fig["steps"] / fig["seconds"]
    assert len(fig["runs_seconds"]) == len(fig["runs_cpu_seconds"]) == 2 and _positive(fig["cpu_seconds"])
    assert "careful scipy loop" in fig["compared_with"]
    assert "careful loop" in fig["peer_baseline"] and "ROSE" in fig["peer_baseline"]
    base = fig["baseline"]
    assert base["steps_measured"] == fig["baseline_steps_measured"] == 20 and base["scaled"] is True
    assert len(base["runs_cpu_seconds"]) == 2 and _positive(fig["baseline_cpu_seconds"], fig["speedup_cpu"])
    # scaled from 20 steps to the run: set-up plus steps × the measured cost per step (medians of two
    # runs are means, so the relation holds for them too)
    assert fig["baseline_cpu_seconds"] == pytest.approx(base["setup_cpu_seconds"]
                                                        + base["cpu_seconds_per_step"] * fig["steps"])
    assert fig["baseline_cpu_seconds"] > 10 * base["cpu_seconds_per_step"] * 20
    floor = fig["floor"]
    assert "banded" in floor["what"] and floor["cpu_seconds"] == pytest.approx(floor["cpu_seconds_per_step"] * fig["steps"])
    assert fig["loop_cpu_seconds"] == pytest.approx(fig["cpu_seconds"] - fig["setup_cpu_seconds"])
    # a step costs at least its one banded solve (CPU time is not stretched by the load as wall time is)
    assert fig["solve_costs_per_step"] == pytest.approx(fig["loop_cpu_seconds"] / floor["cpu_seconds"])
    assert fig["solve_costs_per_step"] > 1.0
    assert len(fig["load"]["before"]) == len(fig["load"]["after"]) == 3
    json.dumps(fig)


def test_3d_case_reports_its_baseline_the_vertical_twin_and_the_floor():
    spec = {"model": "3d", "train": "1M", "speed_kmh": 250.0, "irregularity": {"spectrum": "none"}, "track": SHORT,
            "solver": BRIEF}
    fig = bench.simulation_case(spec, repeats=1, baseline_steps=3)
    for key in (*CONTRACT, "track_system_dofs", "cpu_seconds", "cost_vs_vertical_cpu", "floor", "load"):
        assert key in fig
    assert fig["model"] == "3d" and fig["baseline_steps_measured"] == 3
    assert "not a careful loop" in fig["compared_with"]
    assert fig["vertical"]["dof"] < fig["dof"]
    assert fig["cost_vs_vertical_cpu"] == pytest.approx(fig["runs_cpu_seconds"][0] / fig["vertical"]["runs_cpu_seconds"][0])
    assert "three systems" in fig["floor"]["what"] and fig["solve_costs_per_step"] > 1.0
    json.dumps(fig)


@pytest.mark.parametrize("model", ["vertical", "3d"])
def test_step_breakdown_splits_a_step_into_pieces_that_add_up(model):
    spec = {"model": model, "train": "1M", "speed_kmh": 250.0, "irregularity": {"spectrum": "none"}, "track": SHORT,
            "solver": BRIEF}
    fig = bench.step_breakdown(spec, repeats=1)
    pieces = fig["pieces"]
    assert {"solve", "force_pass", "predictors_and_updates"} <= set(pieces)
    if model == "vertical":
        assert "wheel_windows_and_influence" in pieces
    measured = [v for k, v in pieces.items() if "rest" not in k]
    assert all(v > 0 for v in measured)
    assert sum(pieces.values()) == pytest.approx(fig["cpu_seconds_per_step"])
    assert sum(fig["shares"].values()) == pytest.approx(1.0)
    assert fig["solve_costs_per_step"] == pytest.approx(fig["cpu_seconds_per_step"] / pieces["solve"])
    setup = fig["setup_cpu_seconds"]
    paired = [(h - setup) / (c - setup) for h, c in zip(fig["hht_runs_cpu_seconds"], fig["runs_cpu_seconds"], strict=True)]
    assert fig["hht_extra"] == pytest.approx(float(np.median(paired)) - 1)  # paired runs, not two medians
    json.dumps(fig)


def test_vertical_step_pairs_newmark_and_hht_runs_beside_the_floor():
    spec = {"train": "1M", "speed_kmh": 250.0, "irregularity": {"spectrum": "none"}, "track": SHORT, "solver": BRIEF}
    fig = bench.vertical_step(spec, pairs=2)
    rows = fig["pairs"]
    assert len(rows) == 2 and all(r["newmark"] > 0 and r["hht"] > 0 and r["floor"] > 0 for r in rows)
    assert fig["hht_extra"] == pytest.approx(float(np.median([r["hht"] / r["newmark"] for r in rows])) - 1)
    assert fig["solve_costs_per_step"] == pytest.approx(float(np.median([r["newmark"] / r["floor"] for r in rows])))
    assert fig["solve_costs_per_step"] > 1.0  # a step costs more than its one banded solve
    assert fig["cpu_seconds_per_step"] > 0 and fig["wall_seconds_per_step"] > 0 and fig["seconds"] > 0
    assert fig["cpu_seconds"] > 2 * len(rows) * fig["steps"] * fig["cpu_seconds_per_step"] * 0.5
    assert "floor" in fig["what"] and "pairs" in fig["what"]
    assert "HHT" in bench._summary_line("vertical-step", fig)
    json.dumps(fig)


def test_the_loop_is_timed_through_the_run_drivers_public_steps():
    """``loop_per_step`` runs the driver's public steps (``start_output``, ``run_steps``; the benchmark
    imports no other module's private name), and they are ``simulate``'s loop: the same records."""
    import ast
    import inspect

    from tbtss_core import simulate
    from tbtss_core.dynamics.simulate import run_steps, start_output

    imported = [(node.module, alias.name) for node in ast.walk(ast.parse(inspect.getsource(bench)))
                if isinstance(node, ast.ImportFrom) for alias in node.names]
    assert ("tbtss_core.dynamics.simulate", "run_steps") in imported
    assert [(module, name) for module, name in imported if name.startswith("_")] == []
    model = build_model({"train": "1M", "speed_kmh": 250.0, "irregularity": {"spectrum": "german-low", "seed": 3},
                         "track": SHORT, "solver": BRIEF})
    run = model.start(None)
    out = start_output(model, run)
    run_steps(model, run, out)
    result = simulate(model)
    assert np.abs(result.displacement).max() > 0
    for stepped, simulated in ((out.u, result.displacement), (out.a, result.acceleration),
                               (out.force[:, :, 0], result.wheel_rail_force)):
        np.testing.assert_array_equal(stepped, simulated)
    cpu, wall = bench.loop_per_step(model)
    assert cpu > 0 and wall > 0


def test_cases_are_registered_by_name_and_the_heavy_ones_run_only_when_named():
    assert {"verification-train", "eight-car-train", "verification-train-3d", "eight-car-train-3d",
            "one-car-benchmark", "step-breakdown", "step-breakdown-3d", "cost-growth", "vertical-step",
            "vertical-step-one-car"} <= set(bench.CASES)
    default = bench.default_cases(list(bench.CASES))
    assert "eight-car-train-3d" not in default and "cost-growth" not in default and "verification-train" in default
    with pytest.raises(KeyError, match="unknown case"):
        bench.run(["no-such-case"])


def test_one_car_benchmark_is_the_peer_codes_case():
    model = build_model(SimulationSpec.model_validate(bench.ONE_CAR_BENCHMARK))
    lay = model.track.layout
    assert lay.x_end - lay.x_start == pytest.approx(148.8)
    assert lay.elements_per_bay == 6 and model.spec.solver.dt == 5e-5
    assert len(model.spec.train.car_list()) == 1


def test_compare_gives_new_over_old_per_case_and_figure():
    old = {"a": {"seconds": 2.0, "floor": {"cpu_seconds": 1.0}, "zero": 0.0, "flag": True, "runs": [1.0]},
           "gone": {"seconds": 1.0}}
    new = {"a": {"seconds": 1.0, "floor": {"cpu_seconds": 1.5}, "zero": 1.0, "flag": True, "runs": [2.0]},
           "fresh": {"seconds": 3.0}}
    ratios = bench.compare(new, old)
    assert ratios == {"a": {"seconds": 0.5, "floor.cpu_seconds": 1.5}}
    text = bench.format_comparison(ratios)
    assert "floor.cpu_seconds" in text and "0.500" in text and "1.500" in text
