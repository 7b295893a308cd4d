"""Benchmark cases of the probability layer (``gdee-400``, ``kernel-400``, ``pdem-density-l1``,
``design-400x16``).

Each ``benchmark_*`` function returns a dict with at least ``seconds`` (median wall time of one run
over ``repeats`` runs, after one warm-up run that also compiles the kernels) and, for the PDEM
cases, ``cpu_seconds`` (median ``time.process_time``, one core), and what the case is.

``gdee-400`` uses synthetic series until real simulation series exist: 400 rail-displacement-like
histories of the verification run's length (21 000 steps at Δt = 1e-4 s). Each is the deflection
of a Winkler beam under the 8 axles of a motor and a trailer car passing at 250 km/h, with a
point-dependent amplitude and decay (as a random pad stiffness would give) and a small wheel–rail
vibration on top.
"""

from __future__ import annotations

import os
import statistics
import time
from collections.abc import Callable
from typing import Any

import numpy as np

from .design import glp_generator, sample_points
from .pdem import solve_gdee, time_derivative
from .random_parameters import RandomParameters

# Axle positions behind the leading axle of a two-car train (m): 25 m cars, 17.5 m bogie centres,
# 2.5 m wheelbase (parameters.md §2.5 magnitudes).
_AXLE_OFFSETS = np.array([0.0, 2.5, 17.5, 20.0, 25.0, 27.5, 42.5, 45.0])


def synthetic_rail_displacement(
    n_points: int = 400, n_steps: int = 21_000, dt: float = 1.0e-4, seed: int = 7
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Rail-displacement-like histories for benchmarking and examples.

    Returns
    -------
    z, zdot : ndarray, shape (n_points, n_steps)
        Displacement (m, positive up, about −1.6 mm at an axle) and its time derivative (m/s).
    probability : ndarray, shape (n_points,)
        Equal weights.
    """
    rng = np.random.default_rng(seed)
    speed = 250.0 / 3.6
    t = np.arange(n_steps) * dt
    y = rng.standard_normal(n_points)
    amplitude = 1.56e-3 * (1.0 - 0.08 * y)
    decay = 1.2 * (1.0 + 0.03 * y)
    phase = rng.uniform(0.0, 2.0 * np.pi, n_points)
    # The leading axle reaches the observation point 0.35 s into the run.
    x_rel = speed * (t - 0.35)
    z = np.zeros((n_points, n_steps))
    for offset in _AXLE_OFFSETS:
        r = np.abs(x_rel[None, :] - offset) * decay[:, None]
        z -= amplitude[:, None] * np.exp(-r) * (np.cos(r) + np.sin(r))
    z *= 1.0 + 0.05 * np.sin(2.0 * np.pi * 40.0 * t[None, :] + phase[:, None])
    return z, time_derivative(z, dt), np.full(n_points, 1.0 / n_points)


def _median_seconds(run: Callable[[], Any], repeats: int) -> tuple[float, list[float], Any]:
    seconds, times, _, result = _median_wall_and_cpu(run, repeats)
    return seconds, times, result


def _median_wall_and_cpu(run: Callable[[], Any], repeats: int) -> tuple[float, list[float], float, Any]:
    """(median wall s, all wall s, median CPU s of this process, last result) after a warm-up run."""
    result = run()
    times, cpu = [], []
    for _ in range(max(int(repeats), 1)):
        start, start_cpu = time.perf_counter(), time.process_time()
        result = run()
        times.append(time.perf_counter() - start)
        cpu.append(time.process_time() - start_cpu)
    return statistics.median(times), times, statistics.median(cpu), result


def benchmark_gdee_400(repeats: int = 3) -> dict[str, Any]:
    """GDEE for 400 points × 21 000 steps × one response (synthetic rail displacement)."""
    z, zdot, probability = synthetic_rail_displacement()
    seconds, times, cpu, result = _median_wall_and_cpu(lambda: solve_gdee(z, zdot, probability, 1.0e-4), repeats)
    return {
        "seconds": seconds,
        "cpu_seconds": cpu,
        "target_cpu_seconds": 5.0,
        "load_average": list(os.getloadavg()),
        "all_seconds": times,
        "points": z.shape[0],
        "steps": z.shape[1],
        "cells": int(result.z.size),
        "dz": result.dz,
        "max_band_cells": result.max_band,
        "series": "synthetic rail displacement (Winkler beam, 8 axles, 250 km/h); switch to real series",
    }


def benchmark_gdee_400_responses(repeats: int = 3, n_responses: int = 3) -> dict[str, Any]:
    """GDEE of several responses of the same 400 points (21 000 steps each), CPU seconds per response.

    The responses are the synthetic rail displacement, its velocity and a second displacement with the
    ripple's phase moved (as a second observation point would give). Each response's packets are its
    own — nothing of the advection is shared between responses — so one pass over the points for all
    of them would do the same work; the figure shows that the cost per response stays that of one.
    """
    z, zdot, probability = synthetic_rail_displacement()
    other, other_dot, _ = synthetic_rail_displacement(seed=11)
    series = [(z, zdot), (zdot, None), (other, other_dot)][:n_responses]

    def run():
        return [solve_gdee(values, rate, probability, 1.0e-4) for values, rate in series]

    seconds, times, cpu, _ = _median_wall_and_cpu(run, repeats)
    return {"seconds": seconds, "cpu_seconds": cpu, "cpu_seconds_per_response": cpu / len(series),
            "responses": len(series), "target_cpu_seconds_per_response": 5.0, "load_average": list(os.getloadavg()),
            "all_seconds": times, "points": z.shape[0], "steps": z.shape[1],
            "series": "synthetic rail displacement, its velocity, a second displacement (gdee-400's series)"}


def benchmark_kernel_400(repeats: int = 3) -> dict[str, Any]:
    """The kernel density for the series of ``gdee-400`` (400 points × 21 000 steps, one response).

    The synthetic points have no design coordinates; their rank by amplitude is used as a 1-D
    coordinate, which is what a one-parameter design would give.
    """
    z, _, probability = synthetic_rail_displacement()
    amplitude = -z.min(axis=1)
    coordinates = (np.argsort(np.argsort(amplitude)) + 0.5)[:, None] / amplitude.size
    seconds, times, cpu, result = _median_wall_and_cpu(
        lambda: solve_gdee(z, None, probability, 1.0e-4, density="kernel", coordinates=coordinates, pdf_every=10),
        repeats)
    return {
        "seconds": seconds,
        "cpu_seconds": cpu,
        "all_seconds": times,
        "points": z.shape[0],
        "steps": z.shape[1],
        "stored_pdfs": int(result.pdf_index.size),
        "bins": int(result.pdf_z.size),
        "series": "synthetic rail displacement, as gdee-400; statistics at every step, PDF every 10 steps",
    }


def benchmark_pdem_density_l1(repeats: int = 1, sizes=(50, 100, 200, 400, 800, 1600)) -> dict[str, Any]:
    """PDF L1 distance from the exact density against the number of points, GDEE and kernel.

    The two single-DOF cases of :mod:`.verification_cases` (10 s, Δt = 1 ms, centred 1-D point
    sets, equal weights); L1 over 400 bins across the support, worst over the reported times
    0.5, 1.0, …, 10 s. Targets (issue 13): ≤ 0.05 at 400 points and ≤ 0.10 at 100. ``repeats`` is
    not used (the figures are deterministic); ``seconds`` is the wall time of the whole case.
    """
    from . import verification_cases as cases

    started = time.perf_counter()
    times = np.arange(0.5, 10.0 + 1e-9, 0.5)
    t = cases.time_axis()
    references = {"oscillator": [cases.oscillator_reference(x) for x in times],
                  "step": [cases.step_reference(x, n_fine=200_000) for x in times]}
    table: dict[str, dict[str, dict[int, float]]] = {}
    cpu: dict[str, dict[str, dict[int, float]]] = {}
    for case in ("oscillator", "step"):
        table[case] = {"gdee": {}, "kernel": {}}
        cpu[case] = {"gdee": {}, "kernel": {}}
        for n in sizes:
            u = (np.arange(n) + 0.5) / n
            z = cases.oscillator_histories(u, t) if case == "oscillator" else cases.step_histories(
                cases.step_stiffness(u), t)
            p = np.full(n, 1.0 / n)
            for density in ("gdee", "kernel"):
                start = time.process_time()
                result = solve_gdee(z, None, p, cases.TIME_STEP, density=density, coordinates=u[:, None],
                                    pdf_times=times)
                cpu[case][density][n] = time.process_time() - start
                table[case][density][n] = max(cases.l1_distance(result, reference) for reference in references[case])
    return {
        "seconds": time.perf_counter() - started,
        "worst_l1": table,
        "cpu_seconds_per_solve": cpu,
        "reported_times": "0.5, 1.0, ..., 10 s",
        "targets": {"400 points": 0.05, "100 points": 0.10},
        "cases": "free oscillator x0 cos(ωt), ω uniform; step load, k normal (cv 0.1); 10 s at 1 ms",
    }


def benchmark_design_400x16(repeats: int = 3, voronoi_samples: int = 1_000_000) -> dict[str, Any]:
    """GLP design (generator search included) + Voronoi probabilities, n = 400 (prime 401), s = 16."""
    spec = RandomParameters(random=["k_pc", "c_pc", "k_b", "k_s"])

    def run():
        glp_generator.cache_clear()
        return sample_points(spec, 401, seed=1, method="glp", probabilities="voronoi", voronoi_samples=voronoi_samples)

    seconds, times, points = _median_seconds(run, repeats)
    start = time.perf_counter()
    glp_generator.cache_clear()
    glp_generator(401, 16)
    search = time.perf_counter() - start
    return {
        "seconds": seconds,
        "all_seconds": times,
        "points": points.n_points,
        "dimension": spec.dimension,
        "voronoi_samples": voronoi_samples,
        "glp_search_seconds": search,
        "method": "glp + voronoi",
    }


BENCHMARKS: dict[str, Callable[..., dict[str, Any]]] = {
    "gdee-400": benchmark_gdee_400,
    "gdee-400-responses": benchmark_gdee_400_responses,
    "kernel-400": benchmark_kernel_400,
    "pdem-density-l1": benchmark_pdem_density_l1,
    "design-400x16": benchmark_design_400x16,
}
"""Case name → benchmark function (the names of contract.md)."""
