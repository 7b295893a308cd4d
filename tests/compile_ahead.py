"""Compile the kernels the suite needs later while it runs the tests before them:
``python -m tests.compile_ahead`` (started by ``tests/conftest.py`` for a run of the whole suite).

A clean clone compiles every numba kernel from nothing, and each compile runs on one core inside
the test that first calls the kernel (the 3D step: 722 s of ``test_core_3d_simulate``'s 734 s at
load ~14, ~80 s on an idle machine), while the other core of a 2-core machine mostly waits. This
process compiles them into the session's ``NUMBA_CACHE_DIR`` meanwhile (niced, so that it yields to the tests on a busy machine): a test that
comes later loads them. Nothing here is checked; a kernel that is not ready in time is compiled
by the test as before (numba writes each cache file whole, so two processes compiling one kernel
do no harm). The vertical kernels are not compiled here: the second test module needs them. The
probability kernels (GDEE, kernel density) are left to their tests for now: with them compiled here
(2026-12-17), ``test_probability_density``'s ``l1_by_n`` fixture once ran past the 900 s timeout at
load 20-27 and a 400-point kernel density took 43 s against 17 s minutes later, not yet explained
(load, most likely; one cached signature in both).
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


def main() -> int:
    started = time.perf_counter()
    compile_3d()
    print(f"compile_3d: {time.perf_counter() - started:.1f} s", flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
