"""Benchmark cases of the core (``python -m tbtss_core.bench [--json] [--repeats N] [CASE ...]``).

Each case is a function returning a dict with at least ``seconds`` (median wall seconds of one
run on one core). Simulation cases add ``dof``, ``steps``, ``steps_per_second`` and
``baseline_seconds``: the same model run by the plain Python loop that calls scipy's banded
Cholesky solve on a matrix factorised once (``dynamics.baseline``, ``dynamics.baseline3d`` for the
3D model), on a shortened run, scaled to the full number of steps.

Adding a case is one line::

    CASES["my-case"] = lambda repeats: simulation_case({"train": "2M", "speed_kmh": 300}, repeats)
"""

from __future__ import annotations

import argparse
import json
import statistics
import sys
import time
from collections.abc import Callable

from tbtss_core.dynamics.baseline import plain_loop
from tbtss_core.dynamics.baseline3d import plain_loop_3d
from tbtss_core.dynamics.simulate import build_model, simulate
from tbtss_core.spec import SimulationSpec

#: Steps of the shortened plain-loop run (scaled to the full run).
BASELINE_STEPS = 400
#: The 3D plain loop solves for 4·n_wheel force columns each step: a shorter sample suffices.
BASELINE_STEPS_3D = 40


def simulation_case(spec: dict, repeats: int = 3, baseline_steps: int = BASELINE_STEPS) -> dict:
    """Time ``simulate`` on a spec (median of ``repeats`` after one warm-up run) and its baseline.

    Parameters
    ----------
    spec : dict
        A ``SimulationSpec`` as a dict.
    repeats : int
    baseline_steps : int
        Steps of the plain-loop run; 0 skips the baseline.

    Returns
    -------
    dict
        ``seconds`` (median wall time of ``simulate`` on a built model), ``build_seconds``,
        ``dof``, ``steps``, ``steps_per_second``, ``baseline_seconds`` (plain loop, exact contact
        as in the compiled loop), ``baseline_frozen_influence_seconds`` (plain loop with the
        cheaper approximate contact solution), the speed-ups against both, ``repeats``.
    """
    spec_obj = SimulationSpec.model_validate(spec)
    t0 = time.perf_counter()
    model = build_model(spec_obj)
    build_seconds = time.perf_counter() - t0
    simulate(model)  # compile / warm the caches
    times = []
    for _ in range(max(1, repeats)):
        t0 = time.perf_counter()
        result = simulate(model)
        times.append(time.perf_counter() - t0)
    seconds = statistics.median(times)
    out = {"seconds": seconds, "build_seconds": build_seconds, "dof": result.metadata["dof"],
           "steps": result.metadata["steps"], "steps_per_second": result.metadata["steps"] / seconds,
           "repeats": len(times), "irregularity": spec_obj.irregularity.spectrum}
    out["model"] = spec_obj.model
    if spec_obj.model == "3d":
        out["track_system_dofs"] = result.metadata["track_system_dofs"]
        out["contact_iterations_mean"] = result.metadata["contact_iterations_mean"]
    if baseline_steps > 0:
        if spec_obj.model == "3d":
            base = plain_loop_3d(model, n_steps=min(baseline_steps, BASELINE_STEPS_3D))
        else:
            base = plain_loop(model, n_steps=baseline_steps)
        out["baseline_seconds"] = base["seconds"] * model.n_steps / base["steps"]
        out["baseline_steps_measured"] = base["steps"]
        out["speedup"] = out["baseline_seconds"] / seconds
        if spec_obj.model == "vertical":
            frozen = plain_loop(model, n_steps=baseline_steps, contact_solution="frozen-influence")
            out["baseline_frozen_influence_seconds"] = frozen["seconds"] * model.n_steps / frozen["steps"]
            out["speedup_vs_frozen_influence"] = out["baseline_frozen_influence_seconds"] / seconds
    return out


def _paper_run(formation: str, model: str = "vertical") -> dict:
    """The paper's run: a formation at 250 km/h over the zone, German low-interference irregularity."""
    return {"model": model, "train": formation, "speed_kmh": 250.0, "irregularity": {"spectrum": "german-low"}}


CASES: dict[str, Callable[[int], dict]] = {
    "verification-train": lambda repeats: simulation_case(_paper_run("1M1T"), repeats),
    "eight-car-train": lambda repeats: simulation_case(_paper_run("4M4T"), repeats),
    "verification-train-3d": lambda repeats: simulation_case(_paper_run("1M1T", "3d"), repeats),
    "eight-car-train-3d": lambda repeats: simulation_case(_paper_run("4M4T", "3d"), repeats),
}


def run(names: list[str] | None = None, repeats: int = 3) -> dict[str, dict]:
    """Run the named cases (all by default) and return their figures."""
    names = list(CASES) if not names else names
    unknown = [name for name in names if name not in CASES]
    if unknown:
        raise KeyError(f"unknown case(s) {unknown}; known: {list(CASES)}")
    return {name: CASES[name](repeats) for name in names}


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m tbtss_core.bench", description=__doc__.splitlines()[0])
    parser.add_argument("cases", nargs="*", help=f"cases to run (default: all of {', '.join(CASES)})")
    parser.add_argument("--json", action="store_true", help="print one JSON object")
    parser.add_argument("--repeats", type=int, default=3, help="timed repeats per case (median reported)")
    args = parser.parse_args(argv)
    figures = run(args.cases, args.repeats)
    if args.json:
        print(json.dumps(figures, indent=2))
        return 0
    for name, fig in figures.items():
        line = f"{name:22s} {fig['seconds']:8.3f} s"
        if "steps" in fig:
            line += f"  dof {fig['dof']:6d}  steps {fig['steps']:6d}  {fig['steps_per_second']:9.0f} steps/s"
        if "baseline_seconds" in fig:
            line += f"  baseline {fig['baseline_seconds']:7.2f} s ({fig['speedup']:4.1f}x)"
        if "baseline_frozen_influence_seconds" in fig:
            line += (f"  frozen-influence baseline {fig['baseline_frozen_influence_seconds']:7.2f} s "
                     f"({fig['speedup_vs_frozen_influence']:4.1f}x)")
        print(line)
    return 0


if __name__ == "__main__":
    sys.exit(main())
