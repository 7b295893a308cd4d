"""Benchmark cases of the core (``python -m tbtss_core.bench [--json] [--repeats N] [CASE ...]``).

Every figure is measured, in this process, as CPU seconds (``time.process_time``) and wall
seconds (``time.perf_counter``) separately — a loaded machine stretches the wall time and hides a
regression, the CPU time much less — with the load average (``os.getloadavg``) before and after.
Each simulation case reports, beside the compiled run (median of ``repeats`` after a warm-up run):

- what it is compared against (``compared_with``), timed in pairs with the compiled runs: for the
  vertical model the careful scipy loop (``dynamics/reference_loop.py``: factor once, the rail
  block of S⁻¹ precomputed, two single-column banded solves per step), run over
  ``careful_steps`` steps and scaled to the full run when shorter (``baseline`` says which); for
  the 3D model the plain 3D loop (``dynamics/baseline3d.py``, 4·n_wheel influence columns per
  step: not a careful loop) and the vertical model on the same train and track;
- its floor (``floor``): one compiled banded solve per step (forward and backward substitution of
  the track factor the kernel uses; the 3D track's three systems) × steps, and the run's cost in
  such solves (``solve_costs_per_step``).

``step-breakdown`` and ``step-breakdown-3d`` split a step's CPU time into its pieces
(``tbtss_core.step_costs``). ``vertical-step`` and ``vertical-step-one-car`` give the vertical
step in solve costs and HHT-α's extra over Newmark-β from interleaved pairs of loop-only runs,
each beside its floor solve (:func:`vertical_step`). ``compare(new, old)`` gives the ratios new/old of every figure two
runs share (``tbtss bench --compare OLD.json``).

Adding a case is one line::

    CASES["my-case"] = lambda repeats: simulation_case({"train": "2M", "speed_kmh": 300}, repeats)
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import sys
import time
from collections.abc import Callable

import numpy as np

from tbtss_core.dynamics.baseline3d import plain_loop_3d
from tbtss_core.dynamics.reference_loop import careful_loop
from tbtss_core.dynamics.simulate import build_model, simulate
from tbtss_core.spec import SimulationSpec

#: Steps of the careful loop per paired run (the whole run if shorter): ~4 s of Python per run.
CAREFUL_STEPS = 4000
#: The 3D plain loop solves for 4·n_wheel force columns each step: a short sample.
BASELINE_STEPS_3D = 40
#: Cases left out of a run that names no case (they take many minutes); name them to run them.
HEAVY_CASES = ("eight-car-train-3d", "cost-growth", "pdem-density-l1")

CAREFUL_LOOP = ("careful scipy loop (tbtss_core.dynamics.reference_loop.careful_loop): banded Cholesky factor "
                "once, rail block of S^-1 precomputed, two single-column LAPACK banded solves per step, same "
                "algebra; paired with each compiled run in this process")
#: What the vertical figures stand for against a peer code (the issue's "plain Python peer").
PEER_BASELINE = ("the peer measured in issue 14 (ROSE, a public Python code) cannot be run here; the plain Python peer "
                 "is taken to be what such a code does per step - a factor-once banded solve and sparse mat-vecs, "
                 "i.e. the careful loop above (two single-column LAPACK solves per step, no matrix rebuilt) - so "
                 "speedup_cpu is the figure against a plain Python peer; no weaker loop is used")
PLAIN_LOOP_3D = ("plain 3D scipy loop (tbtss_core.dynamics.baseline3d.plain_loop_3d): 1 + 4 n_wheel columns per "
                 "solve each step (not a careful loop)")


def load_average() -> list[float]:
    """The 1, 5 and 15 minute load averages (what ``uptime`` shows)."""
    return [round(x, 2) for x in os.getloadavg()]


def timed(run: Callable[[], object]) -> tuple[object, float, float]:
    """``run()``, its wall seconds and its CPU seconds."""
    wall0, cpu0 = time.perf_counter(), time.process_time()
    out = run()
    return out, time.perf_counter() - wall0, time.process_time() - cpu0


def _median(values: list[float]) -> float:
    return float(statistics.median(values))


def _careful_figures(model, steps: int) -> dict:
    """One careful-loop run over ``steps`` steps, scaled to the model's full run."""
    run = careful_loop(model, n_steps=steps)
    scale = model.n_steps / run["steps"]
    setup_cpu, setup_wall = run["cpu_seconds"] - run["loop_cpu_seconds"], run["seconds"] - run["loop_seconds"]
    return {"cpu_seconds": setup_cpu + scale * run["loop_cpu_seconds"],
            "seconds": setup_wall + scale * run["loop_seconds"],
            "setup_cpu_seconds": setup_cpu, "cpu_seconds_per_step": run["loop_cpu_seconds"] / run["steps"],
            "steps_measured": run["steps"]}


def _floor(model, metadata: dict) -> dict:
    """One compiled banded solve per step (the kernel's own substitutions and factor) × steps."""
    from tbtss_core import step_costs

    if metadata.get("model") == "3d":
        per_step = sum(step_costs.solves_3d(model, reps=min(model.n_steps, 2000)).values())
        what = "the 3D track's three systems (S_vert, S_lat, A): one forward + backward substitution each per step"
    else:
        from tbtss_core.dynamics.vertical import initial_state

        start = initial_state(model)
        rhs = np.random.default_rng(0).standard_normal(model.track.n_dof)
        per_step = step_costs.floor_solve([start.factor], [rhs], reps=min(model.n_steps, 5000))
        what = (f"one banded LDL^T solve (forward + backward substitution) of the track matrix per step "
                f"(n = {model.track.n_dof}, bandwidth {metadata['track_bandwidth']})")
    return {"what": what, "cpu_seconds_per_step": per_step, "cpu_seconds": per_step * model.n_steps}


def setup_cpu_seconds(spec: dict, steps: int = 10) -> float:
    """CPU seconds of a simulation's set-up (assembly, factor, static equilibrium, windows): the
    CPU time of a run of ``steps`` steps less ``steps`` × its cost per step measured between it
    and a run of 20 × ``steps``."""
    dt = SimulationSpec.model_validate(spec).solver.dt
    short, longer = (build_model(SimulationSpec.model_validate(
        {**spec, "solver": {**spec.get("solver", {}), "duration": n * dt}})) for n in (steps, 20 * steps))
    simulate(short)
    cpu_short = _median([timed(lambda: simulate(short))[2] for _ in range(3)])
    cpu_long = _median([timed(lambda: simulate(longer))[2] for _ in range(3)])
    per_step = (cpu_long - cpu_short) / (19 * steps)
    return max(cpu_short - steps * per_step, 0.0)


def simulation_case(spec: dict, repeats: int = 3, careful_steps: int | None = CAREFUL_STEPS,
                    baseline_steps: int = BASELINE_STEPS_3D, floor: bool = True, vertical_twin: bool = True) -> dict:
    """Time ``simulate`` on a spec and what it is compared against, in pairs.

    Parameters
    ----------
    spec : dict
        A ``SimulationSpec`` as a dict.
    repeats : int
        Timed compiled runs (after one warm-up run); each is paired with one baseline run.
    careful_steps : int or None
        Vertical model: steps of each careful-loop run (the whole run if larger; 0 or None: no
        careful loop).
    baseline_steps : int
        3D model: steps of each plain-3D-loop run (0: none).
    floor : bool
        Measure the floor (one banded solve per step).
    vertical_twin : bool
        3D model: also time the vertical model on the same spec, paired.

    Returns
    -------
    dict
        ``seconds`` (median wall seconds of ``simulate`` on a built model), ``cpu_seconds``,
        ``runs_seconds``, ``runs_cpu_seconds``, ``build_seconds``, ``dof``, ``steps``,
        ``steps_per_second``, ``dt``, ``scheme``, ``track_length``, ``rail_elements_per_bay``,
        ``load`` ({before, after}); with a baseline ``compared_with``, ``baseline`` (its figures),
        ``baseline_seconds`` / ``baseline_cpu_seconds`` (scaled to the full run), ``speedup``
        (wall) and ``speedup_cpu`` (median of the paired CPU ratios); with the floor ``floor``,
        ``setup_cpu_seconds`` (:func:`setup_cpu_seconds`), ``loop_cpu_seconds`` (the run less its
        set-up) and ``solve_costs_per_step`` (the loop in floor solves); 3D: ``track_system_dofs``, ``contact_iterations_mean`` and
        ``vertical`` (the twin's figures) with ``cost_vs_vertical_cpu``.
    """
    load_before = load_average()
    spec_obj = SimulationSpec.model_validate(spec)
    model, build_seconds, _ = timed(lambda: build_model(spec_obj))
    result = simulate(model)  # compile / warm the caches
    is_3d = spec_obj.model == "3d"
    twin = None
    if is_3d and vertical_twin:
        twin = build_model(SimulationSpec.model_validate({**spec, "model": "vertical"}))
        simulate(twin)
    walls, cpus, base_walls, base_cpus, ratios, twin_walls, twin_cpus = [], [], [], [], [], [], []
    careful_per_step, careful_setup, careful_measured = [], [], 0
    for _ in range(max(1, repeats)):
        result, wall, cpu = timed(lambda: simulate(model))
        walls.append(wall)
        cpus.append(cpu)
        if not is_3d and careful_steps:
            fig = _careful_figures(model, min(careful_steps, model.n_steps))
            base_walls.append(fig["seconds"])
            base_cpus.append(fig["cpu_seconds"])
            careful_per_step.append(fig["cpu_seconds_per_step"])
            careful_setup.append(fig["setup_cpu_seconds"])
            careful_measured = fig["steps_measured"]
            ratios.append(fig["cpu_seconds"] / cpu)
        if is_3d and baseline_steps:
            run = plain_loop_3d(model, n_steps=baseline_steps)
            base_walls.append(run["seconds"] * model.n_steps / run["steps"])
            careful_measured = run["steps"]
        if twin is not None:
            _, wall_v, cpu_v = timed(lambda: simulate(twin))
            twin_walls.append(wall_v)
            twin_cpus.append(cpu_v)
    seconds = _median(walls)
    meta = result.metadata
    out = {"seconds": seconds, "cpu_seconds": _median(cpus), "runs_seconds": walls, "runs_cpu_seconds": cpus,
           "build_seconds": build_seconds, "dof": meta["dof"], "steps": meta["steps"],
           "steps_per_second": meta["steps"] / seconds, "repeats": len(walls), "model": spec_obj.model,
           "irregularity": spec_obj.irregularity.spectrum, "scheme": spec_obj.solver.scheme, "dt": spec_obj.solver.dt,
           "train": spec.get("train"), "speed_kmh": spec_obj.speed_kmh,
           "track_length": meta["track_x"][1] - meta["track_x"][0],
           "rail_elements_per_bay": spec_obj.track.rail_elements_per_bay,
           "contact_iterations_mean": meta["contact_iterations_mean"]}
    if is_3d:
        out["track_system_dofs"] = meta["track_system_dofs"]
    if base_walls:
        out["baseline_seconds"] = _median(base_walls)
        out["speedup"] = out["baseline_seconds"] / seconds
        if is_3d:
            out["compared_with"] = PLAIN_LOOP_3D
            out["baseline"] = {"what": PLAIN_LOOP_3D, "steps_measured": careful_measured, "runs_seconds": base_walls,
                               "scaled": careful_measured < model.n_steps}
        else:
            out["compared_with"] = CAREFUL_LOOP
            out["peer_baseline"] = PEER_BASELINE
            out["baseline_cpu_seconds"] = _median(base_cpus)
            out["speedup_cpu"] = _median(ratios)
            out["baseline"] = {"what": CAREFUL_LOOP, "steps_measured": careful_measured,
                               "scaled": careful_measured < model.n_steps, "runs_seconds": base_walls,
                               "runs_cpu_seconds": base_cpus, "setup_cpu_seconds": _median(careful_setup),
                               "cpu_seconds_per_step": _median(careful_per_step)}
        out["baseline_steps_measured"] = careful_measured
    if twin is not None:
        out["vertical"] = {"cpu_seconds": _median(twin_cpus), "seconds": _median(twin_walls), "dof": twin.n_dof,
                           "runs_cpu_seconds": twin_cpus}
        out["cost_vs_vertical_cpu"] = _median([c3 / cv for c3, cv in zip(cpus, twin_cpus, strict=True)])
    if floor:
        out["setup_cpu_seconds"] = setup_cpu_seconds(spec)
        out["loop_cpu_seconds"] = out["cpu_seconds"] - out["setup_cpu_seconds"]
        out["floor"] = _floor(model, {**meta, "model": spec_obj.model})
        out["solve_costs_per_step"] = out["loop_cpu_seconds"] / out["floor"]["cpu_seconds"]
    out["load"] = {"before": load_before, "after": load_average()}
    return out


def step_breakdown(spec: dict, repeats: int = 3) -> dict:
    """Where a step's CPU time goes (``tbtss_core.step_costs``), for the spec's model.

    The measured step is the median CPU time of ``simulate`` (Newmark-β as given, and the same run
    with HHT-α, α = −0.1, for its extra cost) less its set-up (:func:`setup_cpu_seconds`), divided
    by the steps; the pieces are timed alone.

    Returns
    -------
    dict
        ``seconds`` (median wall of the Newmark run), ``cpu_seconds_per_step``,
        ``hht_cpu_seconds_per_step``, ``hht_extra`` (fraction: the median of the paired HHT/Newmark
        loop ratios), ``pieces`` (CPU seconds per step
        by piece, and ``remainder``), ``shares`` (fractions of the measured step),
        ``solve_costs_per_step`` (the step in solve costs), ``load``.
    """
    from tbtss_core import step_costs

    load_before = load_average()
    base = SimulationSpec.model_validate(spec)
    newmark_model = build_model(base)
    hht_model = build_model(SimulationSpec.model_validate(
        {**spec, "solver": {**spec.get("solver", {}), "scheme": "hht"}}))
    result = simulate(newmark_model)
    simulate(hht_model)
    walls, cpus, hht_cpus = [], [], []
    for _ in range(max(1, repeats)):
        result, wall, cpu = timed(lambda: simulate(newmark_model))
        walls.append(wall)
        cpus.append(cpu)
        hht_cpus.append(timed(lambda: simulate(hht_model))[2])
    steps = newmark_model.n_steps
    setup = setup_cpu_seconds(spec)
    per_step = (_median(cpus) - setup) / steps
    if base.model == "3d":
        pieces = step_costs.pieces_3d(newmark_model)
        pieces.pop("solve_by_system")
        remainder_name = "contact_windows_newton_creep_vehicle_and_rest"
    else:
        pieces = step_costs.vertical_pieces(newmark_model, result.metadata)
        remainder_name = "newton_vehicle_record_and_rest"
    reps = pieces.pop("reps")
    pieces[remainder_name] = per_step - sum(pieces.values())
    hht_per_step = (_median(hht_cpus) - setup) / steps
    # HHT-α's extra as the median of the paired runs' ratios (each HHT run right after its
    # Newmark run), which a changing load disturbs less than a ratio of two medians
    hht_extra = _median([(h - setup) / (c - setup) for h, c in zip(hht_cpus, cpus, strict=True)]) - 1.0
    return {"seconds": _median(walls), "model": base.model, "dof": result.metadata["dof"], "steps": steps,
            "cpu_seconds_per_step": per_step, "runs_cpu_seconds": cpus, "setup_cpu_seconds": setup, "hht_cpu_seconds_per_step": hht_per_step,
            "hht_runs_cpu_seconds": hht_cpus, "hht_extra": hht_extra,
            "pieces": pieces, "shares": {k: v / per_step for k, v in pieces.items()},
            "solve_costs_per_step": per_step / pieces["solve"], "piece_reps": reps,
            "what": "CPU seconds per step: the compiled run's median less its set-up, over the steps; each piece timed alone on the "
                    "model's data (tbtss_core.step_costs); the remainder is what the pieces leave",
            "load": {"before": load_before, "after": load_average()}}


def loop_per_step(model) -> tuple[float, float]:
    """CPU and wall seconds per step of the compiled loop alone (``simulate.run_steps``): a run's chunks
    after its start (assembly, factor, static equilibrium), so that no set-up estimate is
    subtracted."""
    from tbtss_core.dynamics.simulate import run_steps, start_output

    run = model.start(None)
    out = start_output(model, run)
    wall0, cpu0 = time.perf_counter(), time.process_time()
    run_steps(model, run, out)          # SimulationDiverged if the benchmark run diverges
    return (time.process_time() - cpu0) / model.n_steps, (time.perf_counter() - wall0) / model.n_steps


def vertical_step(spec: dict, pairs: int = 9) -> dict:
    """The vertical step in solve costs and HHT-α's extra over Newmark-β, from interleaved pairs.

    Each pair times the compiled loop alone (:func:`loop_per_step`) of the spec with Newmark-β
    and with HHT-α (α = −0.1; the order alternates between pairs) and the floor solve before and
    after the pair (``step_costs.floor_solve``); the figures are the medians of the pairs' ratios,
    each made of CPU times measured seconds apart in this process, so that a changing load moves
    them little.

    Returns
    -------
    dict
        ``solve_costs_per_step`` (Newmark), ``hht_solve_costs_per_step``, ``hht_extra`` (fraction),
        ``cpu_seconds_per_step``, ``hht_cpu_seconds_per_step``, ``floor_cpu_seconds_per_step``
        (medians), ``wall_seconds_per_step``, ``hht_wall_seconds_per_step`` (medians of the wall
        times: stretched by the load, for reading beside the CPU figures), ``seconds`` and
        ``cpu_seconds`` (wall and CPU of the whole case), ``pairs`` (every pair's figures), ``what``, ``load``.
    """
    from tbtss_core import step_costs
    from tbtss_core.dynamics.vertical import initial_state

    load_before = load_average()
    wall0, cpu0 = time.perf_counter(), time.process_time()
    models = [build_model(SimulationSpec.model_validate(
        {**spec, "solver": {**spec.get("solver", {}), "scheme": scheme}})) for scheme in ("newmark", "hht")]
    for model in models:
        simulate(model)  # compile / warm the caches
    factor = initial_state(models[0]).factor
    rhs: np.ndarray = np.random.default_rng(0).standard_normal(size=(int(models[0].track.n_dof),))
    reps = min(models[0].n_steps, 2000)

    def floor() -> float:
        return step_costs.floor_solve([factor], [rhs], reps)

    floor()
    rows = []
    for k in range(max(1, pairs)):
        before = floor()
        first, second = (0, 1) if k % 2 == 0 else (1, 0)
        timing = {first: loop_per_step(models[first])}
        timing[second] = loop_per_step(models[second])
        solve = 0.5 * (before + floor())
        rows.append({"newmark": timing[0][0], "hht": timing[1][0], "floor": solve,
                     "newmark_wall": timing[0][1], "hht_wall": timing[1][1]})
    return {"solve_costs_per_step": _median([r["newmark"] / r["floor"] for r in rows]),
            "hht_solve_costs_per_step": _median([r["hht"] / r["floor"] for r in rows]),
            "hht_extra": _median([r["hht"] / r["newmark"] for r in rows]) - 1.0,
            "cpu_seconds_per_step": _median([r["newmark"] for r in rows]),
            "hht_cpu_seconds_per_step": _median([r["hht"] for r in rows]),
            "floor_cpu_seconds_per_step": _median([r["floor"] for r in rows]),
            "wall_seconds_per_step": _median([r["newmark_wall"] for r in rows]),
            "hht_wall_seconds_per_step": _median([r["hht_wall"] for r in rows]),
            "seconds": time.perf_counter() - wall0, "cpu_seconds": time.process_time() - cpu0,
            "steps": models[0].n_steps, "dof": models[0].n_dof, "pairs": rows,
            "what": "medians over interleaved pairs of the compiled loop alone (CPU, no set-up) with Newmark-beta and "
                    "HHT-alpha (alpha = -0.1), each pair beside the floor solve (one banded forward + backward "
                    "substitution of the track factor, timed before and after the pair) in this process",
            "load": {"before": load_before, "after": load_average()}}


def _run_cost(spec: dict, repeats: int) -> dict:
    """Median CPU seconds of ``simulate`` on a built model (after a warm-up) and the run's size."""
    model = build_model(SimulationSpec.model_validate(spec))
    result = simulate(model)
    cpus = [timed(lambda: simulate(model))[2] for _ in range(max(1, repeats))]
    cpu = _median(cpus)
    meta = result.metadata
    return {"cpu_seconds": cpu, "runs_cpu_seconds": cpus, "dof": meta["dof"], "steps": meta["steps"],
            "wheels": len(model.wheel_names), "recorded": len(model.record_names),
            "track_length": meta["track_x"][1] - meta["track_x"][0],
            "ns_per_dof_step": 1e9 * cpu / (meta["dof"] * meta["steps"]), "us_per_step": 1e6 * cpu / meta["steps"]}


def cost_growth(repeats: int = 3, model: str = "vertical") -> dict:
    """How a simulation's CPU time grows with the cars, the track length, the time step and the
    recorded DOFs: small sweeps around the verification run (1 motor + 1 trailer car, 250 km/h,
    4 sections of 15 m, Δt = 1e-4 s, the default records), each point the median of ``repeats``.

    Returns
    -------
    dict
        ``cars``, ``track_length``, ``time_step``, ``recorded_dofs``: label → the figures of
        :func:`_run_cost`; ``seconds`` (wall of the whole sweep), ``load``.
    """
    load_before = load_average()
    wall0 = time.perf_counter()
    base = _paper_run("1M1T", model)
    sweeps: dict[str, dict] = {"cars": {}, "track_length": {}, "time_step": {}, "recorded_dofs": {}}
    for formation in ("1M", "1M1T", "2M2T", "4M4T"):
        sweeps["cars"][formation] = _run_cost({**base, "train": formation}, repeats)
    for sections in (2, 4, 8, 16):
        sweeps["track_length"][f"{sections}x15m"] = _run_cost({**base, "track": {"zone_sections": sections}}, repeats)
    for dt in (2e-4, 1e-4, 5e-5):
        sweeps["time_step"][f"{dt:g}"] = _run_cost({**base, "solver": {"dt": dt}}, repeats)
    half_bay = 0.5 * SimulationSpec.model_validate(base).track.sleeper_spacing
    for count in (5, 50, 200):
        names = [f"rail.z@x={half_bay * k:.4f}" for k in range(count)]  # pads and mid-bays along the zone
        sweeps["recorded_dofs"][str(count)] = _run_cost({**base, "output": {"record": names}}, repeats)
    return {**sweeps, "seconds": time.perf_counter() - wall0, "model": model,
            "what": "CPU seconds of simulate (set-up included), median of the repeats, varying one thing at a time "
                    "from the verification run", "load": {"before": load_before, "after": load_average()}}


def _paper_run(formation: str, model: str = "vertical") -> dict:
    """The paper's run: a formation at 250 km/h over the zone, German low-interference irregularity."""
    return {"model": model, "train": formation, "speed_kmh": 250.0, "irregularity": {"spectrum": "german-low"}}


#: The one-car benchmark of a plain Python peer code: one motor car at 250 km/h on a 148.8 m track
#: (248 bays of 0.6 m), 6 rail elements per bay, Δt = 5e-5 s, the random zone 4 × 15 m.
ONE_CAR_BENCHMARK = {
    "train": "1M", "speed_kmh": 250.0, "irregularity": {"spectrum": "german-low"}, "solver": {"dt": 5e-5},
    "track": {"sleeper_spacing": 0.6, "rail_elements_per_bay": 6, "length": 148.8, "run_in": 48.0,
              "start_before_zone": 10.0, "end_after_zone": 0.0, "end_buffer": 20.0}}


CASES: dict[str, Callable[[int], dict]] = {
    "verification-train": lambda repeats: simulation_case(_paper_run("1M1T"), repeats),
    "eight-car-train": lambda repeats: simulation_case(_paper_run("4M4T"), repeats),
    "one-car-benchmark": lambda repeats: simulation_case(ONE_CAR_BENCHMARK, repeats),
    "verification-train-3d": lambda repeats: simulation_case(_paper_run("1M1T", "3d"), repeats),
    "eight-car-train-3d": lambda repeats: simulation_case(_paper_run("4M4T", "3d"), repeats),
    "step-breakdown": lambda repeats: step_breakdown(_paper_run("1M1T"), repeats),
    "vertical-step": lambda repeats: vertical_step(_paper_run("1M1T"), 3 * repeats),
    "vertical-step-one-car": lambda repeats: vertical_step(ONE_CAR_BENCHMARK, 3 * repeats),
    "step-breakdown-3d": lambda repeats: step_breakdown(_paper_run("1M1T", "3d"), repeats),
    "cost-growth": cost_growth,
}


def default_cases(names: list[str]) -> list[str]:
    """The cases a run that names none runs: all but ``HEAVY_CASES``."""
    return [name for name in names if name not in HEAVY_CASES]


def run(names: list[str] | None = None, repeats: int = 3) -> dict[str, dict]:
    """Run the named cases (by default all but the heavy ones) and return their figures."""
    names = default_cases(list(CASES)) if not names else names
    unknown = [name for name in names if name not in CASES]
    if unknown:
        raise KeyError(f"unknown case(s) {unknown}; known: {list(CASES)}")
    return {name: CASES[name](repeats) for name in names}


# ---------------------------------------------------------------------------------------- compare
def _numeric_leaves(figures: dict, prefix: str = "") -> dict[str, float]:
    """Dotted names of every number in nested dicts (booleans and lists left out)."""
    out = {}
    for key, value in figures.items():
        name = f"{prefix}{key}"
        if isinstance(value, dict):
            out.update(_numeric_leaves(value, name + "."))
        elif isinstance(value, (int, float)) and not isinstance(value, bool):
            out[name] = float(value)
    return out


def compare(new: dict[str, dict], old: dict[str, dict]) -> dict[str, dict[str, float]]:
    """Ratios new/old of every numeric figure of the cases both runs have.

    Parameters
    ----------
    new, old : dict
        Case name → figures (the ``--json`` output of two runs).

    Returns
    -------
    dict
        Case → {dotted figure name → new/old}; figures whose old value is zero are left out.
    """
    out = {}
    for case in new:
        if case not in old:
            continue
        a, b = _numeric_leaves(new[case]), _numeric_leaves(old[case])
        out[case] = {name: a[name] / b[name] for name in a if name in b and b[name] != 0.0}
    return out


#: The figures a comparison prints first (when present), in this order.
KEY_FIGURES = ("cpu_seconds", "seconds", "baseline_cpu_seconds", "speedup_cpu", "floor.cpu_seconds",
               "solve_costs_per_step", "cost_vs_vertical_cpu", "cpu_seconds_per_step", "hht_extra")


def format_comparison(ratios: dict[str, dict[str, float]], everything: bool = False) -> str:
    """The ratios as text, one line per case and figure (the key figures, or all of them)."""
    lines = ["case / figure: new/old"]
    for case, figures in ratios.items():
        lines.append(case)
        names = [n for n in KEY_FIGURES if n in figures]
        if everything:
            names += sorted(n for n in figures if n not in names)
        for name in names:
            lines.append(f"  {name:<40s} {figures[name]:8.3f}")
    return "\n".join(lines)


def _summary_line(name: str, fig: dict) -> str:
    line = f"{name:22s} cpu {fig.get('cpu_seconds', float('nan')):8.3f} s  wall {fig['seconds']:8.3f} s"
    if "steps" in fig and "dof" in fig:
        line += f"  dof {fig['dof']:6d}  steps {fig['steps']:6d}"
    if "baseline_cpu_seconds" in fig:
        line += f"  careful loop cpu {fig['baseline_cpu_seconds']:7.2f} s ({fig['speedup_cpu']:4.1f}x)"
    if "floor" in fig:
        line += f"  floor {fig['floor']['cpu_seconds']:6.3f} s ({fig['solve_costs_per_step']:.2f} solves/step)"
    if "hht_solve_costs_per_step" in fig:
        line += (f"  {fig['solve_costs_per_step']:.2f} solves/step (HHT {fig['hht_solve_costs_per_step']:.2f}),"
                 f" HHT {fig['hht_extra']:+.1%} (paired)")
    if "cost_vs_vertical_cpu" in fig:
        line += f"  {fig['cost_vs_vertical_cpu']:.2f}x the vertical model"
    if "shares" in fig:
        line += "  " + ", ".join(f"{k} {v:.0%}" for k, v in fig["shares"].items()) + f", HHT +{fig['hht_extra']:.0%}"
    if "load" in fig:
        line += f"  load {fig['load']['before'][0]:.1f}"
    return line


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m tbtss_core.bench", description=__doc__.splitlines()[0])
    parser.add_argument("cases", nargs="*", help=f"cases to run (default: all of {', '.join(default_cases(list(CASES)))})")
    parser.add_argument("--json", action="store_true", help="print one JSON object")
    parser.add_argument("--repeats", type=int, default=3, help="timed repeats per case (median reported)")
    parser.add_argument("--compare", metavar="OLD.json", help="print the ratios new/old against an earlier --json run")
    args = parser.parse_args(argv)
    figures = run(args.cases, args.repeats)
    if args.json:
        print(json.dumps(figures, indent=2))
    else:
        for name, fig in figures.items():
            print(_summary_line(name, fig))
    if args.compare:
        with open(args.compare) as handle:
            print(format_comparison(compare(figures, json.load(handle))), file=sys.stderr if args.json else sys.stdout)
    return 0


if __name__ == "__main__":
    sys.exit(main())
