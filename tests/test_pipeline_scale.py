"""Scale on this machine (slow; run once, figures in docs/performance-scale.md): a loopback cluster of
8 single-threaded worker processes (``dask scheduler`` + ``dask worker --nworkers 8 --preload
workers.preload``) over a Monte Carlo study of 2,000 tiny points, one task each. Measured: the
scheduler's CPU per task (its process's own CPU time: the one central cost that grows with the
cluster; its idle rate, from the 8 workers' heartbeats, measured over a quiet interval first and
reported apart), the store's write time per point (reported by every simulate task), the
simulation time per point, and every point stored exactly once.

The kernels are compiled (or loaded from ``NUMBA_CACHE_DIR``) in the test process before the
workers start, so that 8 workers load them from the cache instead of compiling them at once."""

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from workers import lifecycle, runner

ROOT = Path(__file__).resolve().parent.parent
DASK = str(Path(sys.executable).parent / "dask")
N_WORKERS, N_POINTS = 8, 2000
#: Seconds the scheduler's CPU is sampled with every worker connected and no study running.
IDLE_SECONDS = 10.0
#: 1M1T at 300 km/h over a 5 m zone, Δt = 1 ms: ~620 steps a point (the pipeline's costs, not the physics).
TINY = {
    "name": "scale", "analysis": "mcs", "train": "1M1T", "speed_kmh": 300.0, "solver": {"dt": 1e-3},
    "track": {"zone_sections": 1, "section_length": 5.0, "start_before_zone": 1.0, "end_after_zone": 1.0,
              "end_buffer": 5.0},
    "random_parameters": {"k_pc": {"distribution": "normal", "mean": 7.9e7, "std": 8.5e6, "shared": True}},
    "mcs": {"n_samples": N_POINTS, "seed": 1},
    "responses": ["displacement:rail.z@x=2.5", "wheel_rail_force:car1.wheelset1"],
}


def cpu_seconds(pid: int) -> float:
    """User + system CPU seconds of a process (Linux /proc)."""
    fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
    return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")


@pytest.mark.slow
@pytest.mark.timeout(3000)      # ~3 min on 2 idle cores; a machine at load 25 takes 10x that
def test_eight_workers_over_two_thousand_tiny_points(tmp_path):
    import dask
    from distributed import Client

    from tests.test_pipeline_topology import free_port
    from workers.warmup import warm_up

    warm_up()                      # fills NUMBA_CACHE_DIR once; the workers load from it

    # a loaded machine can starve the scheduler for longer than Dask's 30 s TCP timeout
    env = dict(os.environ, PYTHONPATH=str(ROOT), DASK_DISTRIBUTED__COMM__TIMEOUTS__TCP="300s",
               DASK_DISTRIBUTED__COMM__TIMEOUTS__CONNECT="120s")
    address = f"tcp://127.0.0.1:{free_port()}"
    scheduler = subprocess.Popen([DASK, "scheduler", "--host", "127.0.0.1", "--port", address.rsplit(":", 1)[1],
                                  "--no-dashboard"], env=env, cwd=tmp_path, stdout=subprocess.DEVNULL,
                                 stderr=subprocess.DEVNULL)
    workers = subprocess.Popen([DASK, "worker", address, "--nworkers", str(N_WORKERS), "--nthreads", "1",
                                "--memory-limit", "1GiB", "--preload-nanny", "workers.preload", "--preload",
                                "workers.preload", "--local-directory", str(tmp_path / "w")], env=env, cwd=tmp_path,
                               stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    try:
        with dask.config.set({"distributed.comm.timeouts.tcp": "300s"}), Client(address, timeout="120s") as client:
            client.wait_for_workers(N_WORKERS, timeout=300)
            client.run(lambda: __import__("workers.warmup").warmup.warm_up())      # kernels loaded everywhere
            study_id = runner.create_study(TINY, tmp_path / "studies")
            idle_cpu0, idle0 = cpu_seconds(scheduler.pid), time.perf_counter()
            time.sleep(IDLE_SECONDS)        # a measurement interval, not a wait for a state
            idle_rate = (cpu_seconds(scheduler.pid) - idle_cpu0) / (time.perf_counter() - idle0)
            load_before = os.getloadavg()[0]
            scheduler_cpu0, wall0 = cpu_seconds(scheduler.pid), time.perf_counter()
            run = runner.submit(client, tmp_path / "studies", study_id)
            results = client.gather(run.stages["simulate"])
            simulate_wall = time.perf_counter() - wall0
            summary = run.final.result()
            wall = time.perf_counter() - wall0
            scheduler_cpu = cpu_seconds(scheduler.pid) - scheduler_cpu0
            run.release()
    finally:
        for process in (workers, scheduler):
            process.send_signal(signal.SIGINT)
        for process in (workers, scheduler):
            try:
                process.wait(timeout=60)
            except subprocess.TimeoutExpired:
                process.kill()
    n_tasks = len(results) + sum(len(v) for k, v in run_stage_counts(summary).items())
    write = np.array([r["write_seconds"] for r in results])
    write_cpu = np.array([r["write_cpu_seconds"] for r in results])
    simulation = np.array([r["simulate_seconds"] for r in results])
    figures = {
        "workers": N_WORKERS, "points": N_POINTS, "tasks": n_tasks, "load_average_before": load_before,
        "load_average_after": os.getloadavg()[0], "wall_seconds": wall, "simulate_stage_wall_seconds": simulate_wall,
        "scheduler_cpu_seconds": scheduler_cpu, "scheduler_cpu_ms_per_task": 1e3 * scheduler_cpu / n_tasks,
        "scheduler_idle_cpu_fraction": idle_rate, "scheduler_cpu_ms_per_task_net_of_idle":
            1e3 * max(scheduler_cpu - idle_rate * wall, 0.0) / n_tasks,
        "write_ms_per_point_median": 1e3 * float(np.median(write)), "write_cpu_ms_per_point_median":
            1e3 * float(np.median(write_cpu)), "simulation_ms_per_point_median": 1e3 * float(np.median(simulation)),
        "points_per_second": N_POINTS / simulate_wall,
    }
    print(json.dumps(figures, indent=1))
    (ROOT / ".scale-figures.json").write_text(json.dumps(figures, indent=1))
    assert lifecycle.outcome_of(summary)[0] == "completed", summary
    assert summary["points"]["points"] == {"total": N_POINTS, "completed": N_POINTS, "failed": 0, "pending": 0}
    completed = sorted(q for r in results for q in r["completed"])
    assert completed == list(range(N_POINTS))                              # every point once
    # the scheduler's own cost per task stays far below a simulation of the paper's sizes (>= 1 s)
    assert figures["scheduler_cpu_ms_per_task"] < 50


def run_stage_counts(summary):
    """The analysis and summary tasks besides the simulations (one mcs task per response, the summary)."""
    return {"mcs": [None] * len(TINY["responses"]), "summary": [None], "design": [None]}
