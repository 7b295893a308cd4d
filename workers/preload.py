"""The worker environment, in one place: a Dask preload module every tbtss worker runs.

Used by the local cluster of ``tbtss run`` / ``tbtss serve`` (``workers.cluster``), by
``docker-compose.yml``, by the HPC and Kubernetes recipes (``docs/pipeline.md`` §6), and by hand::

    dask worker tcp://scheduler:8786 --nthreads 1 --preload-nanny workers.preload --preload workers.preload

What it sets, and why:

- ``NUMBA_CACHE_DIR``: one writable directory outside the source tree, the core's rule
  (:mod:`tbtss_core.numba_cache`): ``<root>/<hash of the core's sources>`` under the root given by
  ``TBTSS_NUMBA_CACHE_DIR``, else by an already set ``NUMBA_CACHE_DIR``, else ``~/.cache/tbtss/numba``,
  so an edited or upgraded core never runs old kernels, kernels compile once per machine and source
  state, and never into the package's ``__pycache__`` (which may be read-only, or shared by every
  user of an installation);
- ``NUMBA_NUM_THREADS``, ``OMP_NUM_THREADS``, ``MKL_NUM_THREADS``, ``OPENBLAS_NUM_THREADS`` = 1:
  one single-threaded worker per core; threads would oversubscribe the cores;
- ``MALLOC_MMAP_THRESHOLD_`` = 16 MiB: Dask sets ``MALLOC_TRIM_THRESHOLD_`` (to hand freed
  memory back), which also freezes glibc's mmap threshold at 128 KiB, so every larger numpy
  temporary would be a fresh mmap with its page faults.

As a *nanny* preload (``--preload-nanny``) it sets these in the nanny's environment, which the
worker process it spawns inherits from its first instruction (glibc reads ``MALLOC_*`` at start,
OpenBLAS when numpy loads). As a *worker* preload (``--preload``) it makes them hold even when
the nanny did not run it: the environment again, numba's configuration re-read (``NUMBA_CACHE_DIR``
and the thread count, if numba is already imported and has not started its threads), the
BLAS/OpenMP pools limited to one thread (threadpoolctl) and glibc's thresholds set by ``mallopt``.
Subnormal numbers need no process setting: the compiled kernels flush them themselves
(``tbtss_core.dynamics.banded.FLUSH``). The worker records what it applied as
``worker.tbtss_environment`` (and :func:`report` returns it from a task), which the tests check.

This module imports nothing heavy (no numba, no tbtss_core).
"""

from __future__ import annotations

import ctypes
import ctypes.util
import importlib.util
import os
import sys
from functools import lru_cache
from pathlib import Path
from types import ModuleType
from typing import Any

MMAP_THRESHOLD_BYTES = 16 * 1024 * 1024
TRIM_THRESHOLD_BYTES = 65536
THREAD_VARIABLES = ("NUMBA_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS", "OPENBLAS_NUM_THREADS")
# glibc mallopt parameters (malloc.h)
_M_TRIM_THRESHOLD, _M_MMAP_THRESHOLD = -1, -3


def default_numba_cache_dir() -> str:
    """The core's folder rule (:func:`tbtss_core.numba_cache.default_numba_cache_dir`).

    Its module is loaded from its file, not imported: importing any ``tbtss_core`` module runs the
    package's ``__init__`` (numba) in the nanny.
    """
    return _core_cache_rule().default_numba_cache_dir()


@lru_cache(maxsize=1)
def _core_cache_rule() -> ModuleType:
    package = importlib.util.find_spec("tbtss_core")  # a top-level package: found, not imported
    if package is None or not package.submodule_search_locations:
        raise ImportError("tbtss_core is not installed")
    path = Path(next(iter(package.submodule_search_locations))) / "numba_cache.py"
    spec = importlib.util.spec_from_file_location("_tbtss_numba_cache_rule", path)
    assert spec is not None and spec.loader is not None
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def worker_environment() -> dict[str, str]:
    """Environment variables of a worker process (the cache directory is created)."""
    cache = default_numba_cache_dir()
    Path(cache).mkdir(parents=True, exist_ok=True)
    return {
        "NUMBA_CACHE_DIR": cache,
        **dict.fromkeys(THREAD_VARIABLES, "1"),
        "MALLOC_TRIM_THRESHOLD_": str(TRIM_THRESHOLD_BYTES),
        "MALLOC_MMAP_THRESHOLD_": str(MMAP_THRESHOLD_BYTES),
    }


def apply_environment() -> dict[str, str]:
    """Set :func:`worker_environment` in this process's environment; return it."""
    env = worker_environment()
    os.environ.update(env)
    return env


def _mallopt() -> bool:
    """Set glibc's trim and mmap thresholds in this running process (False where there is no glibc)."""
    name = ctypes.util.find_library("c")
    if not name or not sys.platform.startswith("linux"):
        return False
    try:
        libc = ctypes.CDLL(name)
        return bool(libc.mallopt(_M_TRIM_THRESHOLD, TRIM_THRESHOLD_BYTES)) and \
            bool(libc.mallopt(_M_MMAP_THRESHOLD, MMAP_THRESHOLD_BYTES))
    except (OSError, AttributeError):
        return False


def _numba_settings() -> dict[str, Any]:
    """Make an already imported numba read the new environment (it reads it once, at import): the
    core's :func:`~tbtss_core.numba_cache.point_numba_at` (the thread count cannot change once numba's
    threads launched; the cache folder always does)."""
    if "numba" not in sys.modules:
        return {"numba_imported_before": False}
    from numba.core import config

    _core_cache_rule().point_numba_at(os.environ["NUMBA_CACHE_DIR"])
    return {"numba_imported_before": True, "numba_cache_dir": config.CACHE_DIR}


def _limit_thread_pools() -> list[dict[str, Any]]:
    try:
        from threadpoolctl import threadpool_info, threadpool_limits
    except ImportError:
        return []
    threadpool_limits(1)
    return [{"api": p.get("internal_api"), "threads": p.get("num_threads")} for p in threadpool_info()]


def configure_process() -> dict[str, Any]:
    """Apply the whole worker environment to this (already running) process; return what was applied."""
    env = apply_environment()
    applied: dict[str, Any] = {"environment": env, "mallopt": _mallopt(), "pid": os.getpid()}
    applied.update(_numba_settings())
    applied["thread_pools"] = _limit_thread_pools()
    return applied


def dask_setup(server) -> None:
    """Dask's preload hook: run by a nanny (``--preload-nanny``) or a worker (``--preload``)."""
    from distributed import Nanny

    if isinstance(server, Nanny):
        # the worker process is spawned after this and inherits the environment from its start
        server.tbtss_environment = {"environment": apply_environment(), "pid": os.getpid()}
        return
    server.tbtss_environment = configure_process()


def report(dask_worker=None) -> dict[str, Any]:
    """What this worker process runs with (for ``client.run(report)``): environment, numba, pools."""
    import numba
    from numba.core import config

    info: dict[str, Any] = {
        "pid": os.getpid(),
        "environment": {k: os.environ.get(k) for k in ("NUMBA_CACHE_DIR", *THREAD_VARIABLES,
                                                      "MALLOC_TRIM_THRESHOLD_", "MALLOC_MMAP_THRESHOLD_")},
        "numba_cache_dir": config.CACHE_DIR, "numba_threads": numba.config.NUMBA_NUM_THREADS,
        "applied": getattr(dask_worker, "tbtss_environment", None),
        "nthreads": getattr(dask_worker, "state", None) and dask_worker.state.nthreads,
    }
    try:
        from threadpoolctl import threadpool_info

        info["thread_pools"] = [p.get("num_threads") for p in threadpool_info()]
    except ImportError:
        info["thread_pools"] = None
    return info
