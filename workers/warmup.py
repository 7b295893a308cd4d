"""Compile (and cache) the numba kernels once: ``python -m workers.warmup``.

Used when building the Docker image, so that containers start with a filled ``NUMBA_CACHE_DIR``,
and by the benchmark to separate the cold start from the warm runs.
"""

from __future__ import annotations

import sys
import time


def warm_up() -> float:
    """Run a tiny simulation (and the probability kernels, when present); return the seconds taken."""
    started = time.perf_counter()
    from tbtss_core import simulate

    spec = {"train": "1M1T", "speed_kmh": 300.0, "solver": {"dt": 5e-4},
            "track": {"zone_sections": 1, "section_length": 5.0, "start_before_zone": 1.0, "end_after_zone": 1.0,
                      "end_buffer": 5.0}}
    simulate(spec)
    try:
        import numpy as np

        from tbtss_core.probability import solve_gdee
    except ImportError:
        pass
    else:
        t = np.arange(64) * 1e-3
        z = np.array([np.sin(10 * t), 1.1 * np.sin(10 * t)])
        solve_gdee(z, np.gradient(z, 1e-3, axis=1), np.array([0.5, 0.5]), 1e-3)
    return time.perf_counter() - started


def main() -> int:
    seconds = warm_up()
    print(f"kernels compiled and cached in {seconds:.1f} s")
    return 0


if __name__ == "__main__":
    sys.exit(main())
