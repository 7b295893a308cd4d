"""Where numba keeps the compiled kernels: one writable folder outside the source tree.

numba writes a ``cache=True`` kernel next to its source (``tbtss_core/**/__pycache__``) unless
``NUMBA_CACHE_DIR`` is set; an installation may be read-only or shared, and a kernel cached there
by one process (a scheduler unpickling a task graph, a client, a notebook) is invisible to workers
that use another folder. The folder is ``TBTSS_NUMBA_CACHE_DIR``, else an already set
``NUMBA_CACHE_DIR``, else ``~/.cache/tbtss/numba``. :func:`apply_default` (run when
``tbtss_core`` is imported) sets ``NUMBA_CACHE_DIR`` to it when nobody has; the worker preload
(``workers/preload.py``) sets the same folder for every worker. This module imports nothing but
the standard library.
"""

from __future__ import annotations

import os
import sys
from pathlib import Path


def default_numba_cache_dir() -> str:
    """``TBTSS_NUMBA_CACHE_DIR``, else an already set ``NUMBA_CACHE_DIR``, else ``~/.cache/tbtss/numba``."""
    for name in ("TBTSS_NUMBA_CACHE_DIR", "NUMBA_CACHE_DIR"):
        if os.environ.get(name):
            return os.environ[name]
    return str(Path.home() / ".cache" / "tbtss" / "numba")


def apply_default() -> str | None:
    """Set ``NUMBA_CACHE_DIR`` to :func:`default_numba_cache_dir` if it is unset; return the folder.

    Nothing changes when ``NUMBA_CACHE_DIR`` is already set, or when the folder cannot be created
    (numba then falls back to its own choice). An already imported numba re-reads its configuration.
    """
    if os.environ.get("NUMBA_CACHE_DIR"):
        return os.environ["NUMBA_CACHE_DIR"]
    cache = default_numba_cache_dir()
    try:
        Path(cache).mkdir(parents=True, exist_ok=True)
    except OSError:
        return None
    os.environ["NUMBA_CACHE_DIR"] = cache
    if "numba" in sys.modules:           # numba reads its environment once, at import
        from numba.core import config

        try:
            config.reload_config()
        except (RuntimeError, ValueError):  # its threads already launched: the cache folder is still read
            pass
    return cache
