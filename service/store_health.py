"""Whether the store can take writes: a small probe file written and removed, and the free space,
checked at most every ``store_check_interval`` seconds (or at once after a write failed).

A full or read-only store does not stop the service: it answers 503 with the reason on the routes
that write (submit, cancel, resume, purge), ``/health`` says ``degraded``, and everything that only
reads goes on.
"""

from __future__ import annotations

import os
import shutil
import threading
import time
from pathlib import Path

from service.registry import store_failure
from workers.location import RemotePath, store_location

PROBE_BYTES = 4096


class StoreHealth:
    """The store's writability, cached.

    Parameters
    ----------
    store : Path
        The store folder.
    min_free_bytes : int
        Free space below which the store counts as full.
    interval : float
        Seconds a result is reused.
    """

    def __init__(self, store: Path, min_free_bytes: int, interval: float):
        self.store, self.min_free_bytes, self.interval = store_location(store), min_free_bytes, interval
        self._lock = threading.Lock()
        self._checked = -float("inf")
        self._reason: str | None = None
        self.free_bytes: int | None = None

    def report(self, reason: str) -> None:
        """A write failed elsewhere for this reason: degraded until a probe succeeds again."""
        with self._lock:
            self._reason, self._checked = reason, time.monotonic()

    def problem(self, force: bool = False) -> str | None:
        """Why the store cannot take writes now (None if it can). Blocking: call from a thread."""
        with self._lock:
            if not force and time.monotonic() - self._checked < self.interval:
                return self._reason
            self._reason = self._probe()
            self._checked = time.monotonic()
            return self._reason

    def _probe(self) -> str | None:
        if isinstance(self.store, RemotePath):
            return self._probe_object_store()
        probe = self.store / f".tbtss-write-probe-{os.getpid()}"
        try:
            self.store.mkdir(parents=True, exist_ok=True)
            with open(probe, "wb") as handle:
                handle.write(b"\0" * PROBE_BYTES)
                handle.flush()
                os.fsync(handle.fileno())
        except OSError as error:
            return store_failure(error) or f"the store cannot be written: {error.strerror or error}"
        finally:
            try:
                probe.unlink()
            except OSError:
                pass
        try:
            self.free_bytes = shutil.disk_usage(self.store).free
        except OSError:
            self.free_bytes = None
        if self.free_bytes is not None and self.free_bytes < self.min_free_bytes:
            return (f"the store's disk has {self.free_bytes / 2**20:.0f} MiB free, less than min_free_bytes = "
                    f"{self.min_free_bytes / 2**20:.0f} MiB")
        return None

    def _probe_object_store(self) -> str | None:
        """Write, read back and delete one small object (an object store has no free space to read)."""
        probe = self.store / f".tbtss-write-probe-{os.getpid()}"
        try:
            probe.write_bytes(b"\0" * PROBE_BYTES)
            if len(probe.read_bytes()) != PROBE_BYTES:
                return "the object store did not return what was written"
        except Exception as error:  # noqa: BLE001 - any failure of the store (auth, bucket gone, network)
            return store_failure(error) or f"the object store cannot be written: {type(error).__name__}: {error}"
        finally:
            try:
                probe.unlink(missing_ok=True)
            except Exception:  # noqa: BLE001, S110 - the probe object is left; the next probe rewrites it
                pass
        self.free_bytes = None
        return None
