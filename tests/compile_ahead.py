"""Compile the kernels the suite needs later while it runs the tests before them:
``python -m tests.compile_ahead`` (started by ``tests/conftest.py`` for a run of the whole suite).

A clean clone compiles every numba kernel from nothing, and each compile runs on one core inside
the test that first calls the kernel (the 3D step: ~80 s of ``test_core_3d_simulate``; the GDEE
solver and the kernel density: most of ``test_probability_density``'s fixtures), while the other
core of a 2-core machine mostly waits. This process compiles them into the session's
``NUMBA_CACHE_DIR`` meanwhile (niced, so that it yields to the tests on a busy machine): a test that
comes later loads them. Nothing here is checked; a kernel that is not ready in time is compiled
by the test as before (numba writes each cache file whole, so two processes compiling one kernel
do no harm). The vertical kernels are not compiled here: the second test module needs them.
"""

from __future__ import annotations

import sys
import time


def compile_3d() -> None:
    """A 3D run as short as ``tests/test_core_3d_simulate.py``'s (the 3D step and its loop)."""
    from tbtss_core import simulate

    simulate({"model": "3d", "train": "1M", "speed_kmh": 250.0,
              "track": {"zone_sections": 1, "section_length": 5.0, "start_before_zone": 2.0, "end_after_zone": 0.0},
              "irregularity": {"spectrum": "german-high", "seed": 3}})


def compile_probability() -> None:
    """The verification cases' histories, the GDEE solver, the kernel density and its L1 distance, on a
    few points."""
    import numpy as np

    from tbtss_core.probability import solve_gdee
    from tbtss_core.probability import verification_cases as cases

    t = cases.time_axis()[:2001]
    u = (np.arange(20) + 0.5) / 20
    times = np.array([0.5, 1.0])
    reference = cases.oscillator_reference(0.5)
    for z in (cases.oscillator_histories(u, t), cases.step_histories(cases.step_stiffness(u), t)):
        p = np.full(u.size, 1.0 / u.size)
        solve_gdee(z, None, p, cases.TIME_STEP, pdf_times=times)
        kernel = solve_gdee(z, None, p, cases.TIME_STEP, density="kernel", coordinates=u[:, None], pdf_times=times)
        cases.l1_distance(kernel, reference)      # the mixture's CDF at many points


def main() -> int:
    for part in (compile_3d, compile_probability):
        started = time.perf_counter()
        part()
        print(f"{part.__name__}: {time.perf_counter() - started:.1f} s", flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
