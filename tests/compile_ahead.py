"""Compile the kernels the suite needs later while it runs the tests before them:
``python -m tests.compile_ahead`` (started by ``tests/conftest.py`` for a run of the whole suite).

A clean clone compiles every numba kernel from nothing, and each compile runs on one core inside
the test that first calls the kernel, while the other core of a 2-core machine mostly waits. This
process compiles the 3D step and its loop into the session's ``NUMBA_CACHE_DIR`` (niced, so that it
yields to the tests of its session) while the first module compiles the vertical kernels; the
``test_core_3d_*`` modules wait for it to end (``tests/conftest.py``, ``pytest_runtest_setup``)
instead of compiling the same kernels beside it, which is what they did until 2026-12-17: the 3D
step was compiled twice at once, 181 s inside ``test_core_3d_simulate`` and 291 s here (load 2-3).
Nothing here is checked; a kernel that is not ready (this process failed, or the wait ran out)
is compiled by the test as before (numba writes each cache file whole, so two processes compiling
one kernel do no harm). The vertical kernels are not compiled here: the second test module needs
them. The probability kernels are left to their tests: they compile in ~10-20 s, and
``test_probability_density``'s slow ``l1_by_n`` fixture, once blamed on compiling them here, was
solving each kernel density 20 times over (fixed).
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
