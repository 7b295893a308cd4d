"""tbtss_core — the numerical core of tbtss.

Deterministic train / ballasted-track / subgrade dynamics and the probability layer (point
designs, PDEM, Monte Carlo, sensitivity). Imports only numpy, scipy, numba, pydantic (and pyyaml
for spec files); it knows nothing of Dask, Zarr or HTTP.

The package's names (``build_model``, ``simulate``, ...) are loaded on first use (PEP 562), so
that ``import tbtss_core.spec`` — what validating a spec needs — never imports numba or the
compiled time loop (``tbtss validate`` and ``tbtss examples`` answer in well under 2 s).

Importing the package also points numba's kernel cache at its folder (:mod:`tbtss_core.numba_cache`:
outside the source tree, one per state of the core's sources): a process that compiles a
``cache=True`` kernel before a worker preload set ``NUMBA_CACHE_DIR`` would otherwise write into
``__pycache__``, and a folder shared across edits or upgrades would serve callers compiled with old
callees.
"""

from importlib import import_module
from importlib.metadata import PackageNotFoundError, version

from tbtss_core import numba_cache

numba_cache.apply_default()

try:
    __version__ = version("tbtss")
except PackageNotFoundError:  # running from a source tree that is not installed
    __version__ = "0.0.0+unknown"

#: public name -> the module that defines it (imported when the name is first used)
_LAZY = {
    "Model": "tbtss_core.dynamics", "SimulationCancelled": "tbtss_core.dynamics",
    "SimulationDiverged": "tbtss_core.dynamics", "SimulationResult": "tbtss_core.dynamics",
    "build_model": "tbtss_core.dynamics", "simulate": "tbtss_core.dynamics",
    "SimulationSpec": "tbtss_core.spec",
}

__all__ = ["Model", "SimulationCancelled", "SimulationDiverged", "SimulationResult", "SimulationSpec",
           "__version__", "build_model", "simulate"]


def __getattr__(name: str):
    if name in _LAZY:
        value = getattr(import_module(_LAZY[name]), name)
        globals()[name] = value
        return value
    raise AttributeError(f"module 'tbtss_core' has no attribute {name!r}")


def __dir__() -> list[str]:
    return sorted(set(globals()) | set(_LAZY))
