"""Keep the REST service's registry in step with a study run outside it (``tbtss run``/``resume``,
``tbtss.run`` in a notebook).

The store is the study's truth and the lifecycle machine its only status writer; a store the REST
service also serves has a registry (``<store>/registry.sqlite3``) whose row of the study must not
keep saying ``cancelled`` once the CLI has resumed and completed it. Only *ended* states are
copied, and only into an existing row: a row made active by a process that is not the API would be
taken over (resubmitted) by the next API start while the CLI still runs it.
"""

from __future__ import annotations

import os
import re
from collections.abc import Callable
from pathlib import Path

from workers.lifecycle import TERMINAL, StudyState
from workers.location import RemotePath, store_location

REGISTRY_FILE = "registry.sqlite3"
#: Where the registries of object stores live (SQLite needs a local disk), relative to the working directory.
REMOTE_REGISTRY_FOLDER = "tbtss-registry"


def default_registry_path(store_dir, registry: str | Path | None = None) -> Path:
    """The registry's SQLite file of a store: ``registry`` if given (else ``TBTSS_REGISTRY``), else
    ``<store>/registry.sqlite3`` for a local store, else ``tbtss-registry/<URL as a file name>.sqlite3``
    for an object store: the registry stays on a local disk, its rows point to the studies' prefixes."""
    registry = registry or os.environ.get("TBTSS_REGISTRY") or None
    if registry:
        return Path(registry)
    location = store_location(store_dir)
    if isinstance(location, RemotePath):
        return Path(REMOTE_REGISTRY_FOLDER) / (re.sub(r"[^A-Za-z0-9._-]+", "-", location.url) + ".sqlite3")
    return location / REGISTRY_FILE


def registry_follower(store_dir: str | Path) -> Callable[[StudyState], None]:
    """A ``on_persist`` callback for :func:`workers.runner.wait`: each ended state is written into the
    study's registry row, if the store has a registry and the registry has the study."""
    path = default_registry_path(store_dir)

    def follow(state: StudyState) -> None:
        if state.status not in TERMINAL or not path.is_file():
            return
        from service.registry import Registry

        registry = Registry(path)
        if registry.get(state.study_id) is not None:
            registry.save_state(state)

    return follow
