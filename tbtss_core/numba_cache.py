"""Where numba keeps the compiled kernels: one writable folder outside the source tree, per source state.

numba writes a ``cache=True`` kernel next to its source (``tbtss_core/**/__pycache__``) unless
``NUMBA_CACHE_DIR`` is set; an installation may be read-only or shared, and a kernel cached there
by one process (a scheduler unpickling a task graph, a client, a notebook) is invisible to workers
that use another folder.

numba invalidates a cached kernel only when its *own* file changes, but a compiled caller carries
its callees' machine code: after an edit or an upgrade that changes only a callee's file, the
caller's entry would still run the old callee. So the folder is always ``<root>/<stamp>``, with
``<stamp>`` a hash of the core's sources (:func:`source_stamp`), and ``<root>`` the folder the
operator gave: ``TBTSS_NUMBA_CACHE_DIR``, else an already set ``NUMBA_CACHE_DIR``, else
``~/.cache/tbtss/numba``. A given folder whose own name is the stamp is taken as it is: it is the
one a parent process chose and passed on (:func:`apply_default` puts the stamped folder into
``NUMBA_CACHE_DIR``, which spawned workers inherit), so every process of one source state, a
scheduler, its workers and their clients, agrees on one folder and a changed core compiles afresh
into another. Old ``<stamp>`` folders may be deleted once no process of that version runs.

:func:`apply_default` (run when ``tbtss_core`` is imported) sets ``NUMBA_CACHE_DIR`` to the folder
and points an already imported numba at it; the worker preload (``workers/preload.py``) sets the
same folder for every worker. This module imports nothing but the standard library.
"""

from __future__ import annotations

import hashlib
import os
import sys
from functools import lru_cache
from pathlib import Path


@lru_cache(maxsize=1)
def source_stamp() -> str:
    """12 hex digits of a SHA-256 over ``tbtss_core``'s Python sources (their paths and contents).

    numba invalidates a cached kernel only when its *own* file changes, but a compiled caller
    carries its callees' machine code: after an edit or an upgrade that changes a callee's file
    alone, the caller's cache entry would still run the old callee. One folder per source state
    makes every kernel compile again whenever any core source changes.
    """
    root = Path(__file__).resolve().parent
    digest = hashlib.sha256()
    for path in sorted(root.rglob("*.py")):
        digest.update(path.relative_to(root).as_posix().encode())
        digest.update(b"\0")
        digest.update(path.read_bytes())
    return digest.hexdigest()[:12]


def default_numba_cache_dir() -> str:
    """The kernel folder of this source state: :func:`stamped` of ``TBTSS_NUMBA_CACHE_DIR``, else of an
    already set ``NUMBA_CACHE_DIR``, else of ``~/.cache/tbtss/numba``.

    The same environment and the same sources give the same folder in every process.
    """
    for name in ("TBTSS_NUMBA_CACHE_DIR", "NUMBA_CACHE_DIR"):
        if os.environ.get(name):
            return stamped(os.environ[name])
    return stamped(str(Path.home() / ".cache" / "tbtss" / "numba"))


def stamped(folder: str) -> str:
    """``folder/<stamp>`` (:func:`source_stamp`), or ``folder`` itself when its name is the stamp already
    (a folder this rule chose in a parent process and passed on: never nested twice)."""
    stamp = source_stamp()
    return folder if Path(folder).name == stamp else str(Path(folder) / stamp)


def apply_default() -> str | None:
    """Set ``NUMBA_CACHE_DIR`` to :func:`default_numba_cache_dir`; return the folder.

    Nothing changes when the folder cannot be created (None is returned; numba keeps what it had).
    An already imported numba is pointed at the folder too (it reads its environment once, at
    import); kernels it compiled before keep the folder they had.
    """
    cache = default_numba_cache_dir()
    if os.environ.get("NUMBA_CACHE_DIR") != cache:
        try:
            Path(cache).mkdir(parents=True, exist_ok=True)
        except OSError:
            return None
        os.environ["NUMBA_CACHE_DIR"] = cache
    if "numba" in sys.modules:
        point_numba_at(cache)
    return cache


def point_numba_at(cache: str) -> None:
    """Make an already imported numba cache new kernels in ``cache`` (its configuration re-read)."""
    from numba.core import config

    try:
        config.reload_config()
    except (RuntimeError, ValueError):  # its threads already launched (a changed thread count): not applied
        pass
    config.CACHE_DIR = cache            # whatever the re-read did: the folder holds
