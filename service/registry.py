"""The study registry: one SQLite file inside the store (``<store>/registry.sqlite3``).

The registry is what the API lists and what survives its restarts: a row per study with its
lifecycle status, progress, times and error. The study's data (and the spec) stay in the study's
Zarr folder; the registry never duplicates them. Every call opens its own connection, so the
methods are safe to call from worker threads (the async layer calls them with
``asyncio.to_thread``); one API process writes a store's registry at a time.
"""

from __future__ import annotations

import errno
import os
import sqlite3
from collections.abc import Iterator
from contextlib import contextmanager
from dataclasses import asdict, dataclass, fields
from pathlib import Path

from service.lifecycle import ACTIVE, Status, StudyState

SCHEMA_VERSION = 2

_SCHEMA = """
CREATE TABLE IF NOT EXISTS studies (
    seq INTEGER PRIMARY KEY AUTOINCREMENT,
    id TEXT NOT NULL UNIQUE,
    name TEXT NOT NULL,
    analysis TEXT NOT NULL,
    status TEXT NOT NULL CHECK (status IN ('queued', 'running', 'completed', 'failed', 'cancelled')),
    cancel_requested INTEGER NOT NULL DEFAULT 0,
    done INTEGER NOT NULL DEFAULT 0,
    total INTEGER NOT NULL DEFAULT 0,
    created_at TEXT NOT NULL,
    started_at TEXT,
    finished_at TEXT,
    error TEXT,
    origin TEXT NOT NULL DEFAULT 'api',
    stage TEXT,
    message TEXT
);
CREATE INDEX IF NOT EXISTS studies_status ON studies (status);
"""


@dataclass(frozen=True)
class StudyRecord:
    """One registry row.

    ``origin`` is ``api`` for studies submitted over REST, ``store`` for studies found in the store
    (run with ``tbtss run``) and listed by the API. ``stage`` and ``message`` say what the study is
    doing now, in words (``queued``: "waiting for a worker"; ``simulate``: "12 of 50 points"), or
    why it waits.
    """

    id: str
    name: str
    analysis: str
    status: Status
    cancel_requested: bool
    done: int
    total: int
    created_at: str
    started_at: str | None
    finished_at: str | None
    error: str | None
    origin: str = "api"
    stage: str | None = None
    message: str | None = None

    def state(self) -> StudyState:
        """The lifecycle state of the row (no graph of this process: the caller knows better)."""
        return StudyState(self.id, self.status, cancel_requested=self.cancel_requested, done=self.done,
                          total=self.total, created_at=self.created_at, started_at=self.started_at,
                          finished_at=self.finished_at, error=self.error)


_COLUMNS = tuple(f.name for f in fields(StudyRecord))
#: Columns added after schema version 1 (added to an older file when it is opened).
_ADDED = {"stage": "TEXT", "message": "TEXT"}


class StoreUnavailable(OSError):
    """The store cannot be written (read-only, full, or gone): answered 503 with the reason."""

    def __init__(self, reason: str):
        super().__init__(reason)
        self.reason = reason


#: errno values that mean the store, not the request, is at fault.
STORE_ERRNOS = frozenset({errno.ENOSPC, errno.EROFS, errno.EDQUOT, errno.EIO, errno.EACCES, errno.EPERM})


def store_failure(error: BaseException) -> str | None:
    """The reason, if ``error`` says the store cannot be written (disk full, read-only...), else None."""
    if isinstance(error, StoreUnavailable):
        return error.reason
    if isinstance(error, OSError) and error.errno in STORE_ERRNOS:
        what = {errno.EROFS: "the store is read-only", errno.ENOSPC: "the store's disk is full",
                errno.EDQUOT: "the store's disk quota is used up"}.get(error.errno, "the store cannot be written")
        return f"{what} ({error.strerror or error})"
    if isinstance(error, sqlite3.OperationalError):
        text = str(error).lower()
        for needle, reason in (("readonly", "the store is read-only"), ("read-only", "the store is read-only"),
                               ("disk is full", "the store's disk is full"), ("disk i/o", "the store's disk failed"),
                               ("unable to open", "the registry cannot be opened")):
            if needle in text:
                return f"{reason} ({error})"
    return None


def _mounted_read_only(folder: Path) -> bool:
    """Whether ``folder``'s file system is mounted read-only (False if that cannot be told)."""
    try:
        return bool(os.statvfs(folder).f_flag & os.ST_RDONLY)
    except OSError:
        return False


@contextmanager
def _store_errors(db: sqlite3.Connection) -> Iterator[sqlite3.Connection]:
    """Use ``db`` (rows by name) and close it; a failure of the store itself (full, read-only)
    becomes ``StoreUnavailable`` with its reason."""
    try:
        db.row_factory = sqlite3.Row
        yield db
    except sqlite3.OperationalError as error:
        reason = store_failure(error)
        if reason is not None:
            raise StoreUnavailable(reason) from error
        raise
    finally:
        db.close()


class Registry:
    """The registry of one store.

    Parameters
    ----------
    path : Path
        The SQLite file (created with its folder if missing).
    """

    def __init__(self, path: Path):
        self.path = Path(path)
        #: Why the registry cannot be written (None while it can): it is then read as it is.
        self.read_only: str | None = None
        try:
            self.path.parent.mkdir(parents=True, exist_ok=True)
            with self._connect() as db:
                db.executescript(_SCHEMA)
                present = {row[1] for row in db.execute("PRAGMA table_info(studies)")}
                for column, kind in _ADDED.items():
                    if column not in present:
                        db.execute(f"ALTER TABLE studies ADD COLUMN {column} {kind}")
                db.execute(f"PRAGMA user_version = {SCHEMA_VERSION}")
        except (OSError, sqlite3.OperationalError) as error:
            reason = store_failure(error)
            if reason is None:
                raise
            if _mounted_read_only(self.path.parent):
                # sqlite says only "unable to open" when no WAL files were left to open read-only
                reason = f"the store is read-only (its file system is mounted read-only: {error})"
            self.read_only = reason    # started on a read-only or full store: serve what is there

    @contextmanager
    def _connect(self, write: bool = True) -> Iterator[sqlite3.Connection]:
        if self.read_only is not None:
            raise StoreUnavailable(self.read_only)
        try:
            db = sqlite3.connect(self.path, timeout=30, isolation_level=None)
        except sqlite3.OperationalError as error:
            raise StoreUnavailable(store_failure(error) or str(error)) from error
        with _store_errors(db) as open_db:
            open_db.execute("PRAGMA journal_mode = WAL")
            open_db.execute("PRAGMA synchronous = NORMAL")
            yield open_db

    def _connect_read_only(self) -> sqlite3.Connection:
        """A connection that writes nothing: read-only (WAL's files, if left, are read), else immutable
        (on a read-only store nobody else writes either)."""
        if not self.path.is_file():
            db = sqlite3.connect(":memory:", isolation_level=None)   # no registry yet: an empty one
            db.executescript(_SCHEMA)
            return db
        uri = self.path.resolve().as_uri()
        try:
            db = sqlite3.connect(f"{uri}?mode=ro", uri=True, isolation_level=None)
            db.execute("SELECT COUNT(*) FROM studies").fetchone()
            return db
        except sqlite3.OperationalError:
            return sqlite3.connect(f"{uri}?mode=ro&immutable=1", uri=True, isolation_level=None)

    @contextmanager
    def _read(self) -> Iterator[sqlite3.Connection]:
        """A connection for queries: the usual one, or a read-only one when the store cannot be written."""
        db = None
        if self.read_only is None:
            try:
                db = sqlite3.connect(self.path, timeout=30, isolation_level=None)
                db.execute("SELECT 1 FROM studies LIMIT 1").fetchall()   # fails here on a read-only store
            except sqlite3.OperationalError as error:
                if db is not None:
                    db.close()
                if store_failure(error) is None:
                    raise
                db = None
        if db is None:
            db = self._connect_read_only()
        with _store_errors(db) as open_db:
            yield open_db

    @staticmethod
    def _record(row: sqlite3.Row) -> StudyRecord:
        present = row.keys()
        values = {name: row[name] if name in present else None for name in _COLUMNS}   # an older file
        values["status"] = Status(values["status"])
        values["cancel_requested"] = bool(values["cancel_requested"])
        return StudyRecord(**values)

    # ------------------------------------------------------------------ queries
    def get(self, study_id: str) -> StudyRecord | None:
        with self._read() as db:
            row = db.execute("SELECT * FROM studies WHERE id = ?", (study_id,)).fetchone()
        return None if row is None else self._record(row)

    def list(self, status: Status | list[Status] | None = None, limit: int | None = None,
             offset: int = 0) -> list[StudyRecord]:
        """Rows newest first (by registration order), optionally of some statuses, ``limit`` of them
        from the ``offset``-th."""
        where, args = self._where(status)
        query = f"SELECT * FROM studies{where} ORDER BY seq DESC LIMIT ? OFFSET ?"
        args = (*args, -1 if limit is None else int(limit), int(offset))
        with self._read() as db:
            return [self._record(row) for row in db.execute(query, args)]

    def count(self, status: Status | list[Status] | None = None) -> int:
        """Rows of some statuses (all without)."""
        where, args = self._where(status)
        with self._read() as db:
            return int(db.execute(f"SELECT COUNT(*) FROM studies{where}", args).fetchone()[0])

    @staticmethod
    def _where(status) -> tuple[str, tuple]:
        if status is None:
            return "", ()
        statuses = [status] if isinstance(status, (str, Status)) else list(status)
        return f" WHERE status IN ({', '.join('?' * len(statuses))})", tuple(str(s) for s in statuses)

    def active(self) -> list[StudyRecord]:
        """Rows queued or running, oldest first (the order to resume them)."""
        with self._read() as db:
            rows = db.execute("SELECT * FROM studies WHERE status IN (?, ?) ORDER BY seq",
                              tuple(str(s) for s in sorted(ACTIVE))).fetchall()
        return [self._record(row) for row in rows]

    def count_active(self) -> int:
        with self._read() as db:
            return int(db.execute("SELECT COUNT(*) FROM studies WHERE status IN (?, ?)",
                                  tuple(str(s) for s in sorted(ACTIVE))).fetchone()[0])

    def ids(self) -> set[str]:
        with self._read() as db:
            return {row[0] for row in db.execute("SELECT id FROM studies")}

    # ------------------------------------------------------------------ changes
    def insert(self, record: StudyRecord) -> None:
        """Add a row (the id must be new)."""
        values = asdict(record)
        values["status"] = str(record.status)
        values["cancel_requested"] = int(record.cancel_requested)
        with self._connect() as db:
            db.execute(f"INSERT INTO studies ({', '.join(_COLUMNS)}) VALUES ({', '.join('?' * len(_COLUMNS))})",
                       tuple(values[name] for name in _COLUMNS))

    def save_state(self, state: StudyState) -> None:
        """Write a lifecycle state into its row."""
        with self._connect() as db:
            db.execute("UPDATE studies SET status = ?, cancel_requested = ?, done = ?, total = ?, started_at = ?, "
                       "finished_at = ?, error = ? WHERE id = ?",
                       (str(state.status), int(state.cancel_requested), state.done, state.total, state.started_at,
                        state.finished_at, state.error, state.study_id))

    def set_stage(self, study_id: str, stage: str | None, message: str | None) -> None:
        """What the study is doing now (or why it waits), in words."""
        with self._connect() as db:
            db.execute("UPDATE studies SET stage = ?, message = ? WHERE id = ?", (stage, message, study_id))

    def delete(self, study_id: str) -> bool:
        """Remove a row; True if there was one."""
        with self._connect() as db:
            return db.execute("DELETE FROM studies WHERE id = ?", (study_id,)).rowcount > 0
