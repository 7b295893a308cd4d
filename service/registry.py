"""The study registry: one SQLite file inside the store (``<store>/registry.sqlite3``).

The registry is what the API lists and what survives its restarts: a row per study with its
lifecycle status, progress, times and error. The study's data (and the spec) stay in the study's
Zarr folder; the registry never duplicates them. Every call opens its own connection, so the
methods are safe to call from worker threads (the async layer calls them with
``asyncio.to_thread``); one API process writes a store's registry at a time.
"""

from __future__ import annotations

import sqlite3
from collections.abc import Iterator
from contextlib import contextmanager
from dataclasses import asdict, dataclass, fields
from pathlib import Path

from service.lifecycle import ACTIVE, Status, StudyState

SCHEMA_VERSION = 1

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
    origin TEXT NOT NULL DEFAULT 'api'
);
CREATE INDEX IF NOT EXISTS studies_status ON studies (status);
"""


@dataclass(frozen=True)
class StudyRecord:
    """One registry row.

    ``origin`` is ``api`` for studies submitted over REST, ``store`` for studies found in the store
    (run with ``tbtss run``) and listed by the API.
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

    def state(self) -> StudyState:
        """The lifecycle state of the row (no graph of this process: the caller knows better)."""
        return StudyState(self.id, self.status, cancel_requested=self.cancel_requested, done=self.done,
                          total=self.total, created_at=self.created_at, started_at=self.started_at,
                          finished_at=self.finished_at, error=self.error)


_COLUMNS = tuple(f.name for f in fields(StudyRecord))


class Registry:
    """The registry of one store.

    Parameters
    ----------
    path : Path
        The SQLite file (created with its folder if missing).
    """

    def __init__(self, path: Path):
        self.path = Path(path)
        self.path.parent.mkdir(parents=True, exist_ok=True)
        with self._connect() as db:
            db.executescript(_SCHEMA)
            db.execute(f"PRAGMA user_version = {SCHEMA_VERSION}")

    @contextmanager
    def _connect(self) -> Iterator[sqlite3.Connection]:
        db = sqlite3.connect(self.path, timeout=30, isolation_level=None)
        try:
            db.execute("PRAGMA journal_mode = WAL")
            db.execute("PRAGMA synchronous = NORMAL")
            db.row_factory = sqlite3.Row
            yield db
        finally:
            db.close()

    @staticmethod
    def _record(row: sqlite3.Row) -> StudyRecord:
        values = {name: row[name] for name in _COLUMNS}
        values["status"] = Status(values["status"])
        values["cancel_requested"] = bool(values["cancel_requested"])
        return StudyRecord(**values)

    # ------------------------------------------------------------------ queries
    def get(self, study_id: str) -> StudyRecord | None:
        with self._connect() as db:
            row = db.execute(f"SELECT {', '.join(_COLUMNS)} FROM studies WHERE id = ?", (study_id,)).fetchone()
        return None if row is None else self._record(row)

    def list(self, status: Status | None = None, limit: int | None = None) -> list[StudyRecord]:
        """Rows newest first (by registration order), optionally of one status."""
        query = f"SELECT {', '.join(_COLUMNS)} FROM studies"
        args: tuple = ()
        if status is not None:
            query, args = query + " WHERE status = ?", (str(status),)
        query += " ORDER BY seq DESC"
        if limit is not None:
            query, args = query + " LIMIT ?", (*args, int(limit))
        with self._connect() as db:
            return [self._record(row) for row in db.execute(query, args)]

    def active(self) -> list[StudyRecord]:
        """Rows queued or running, oldest first (the order to resume them)."""
        with self._connect() as db:
            rows = db.execute(f"SELECT {', '.join(_COLUMNS)} FROM studies WHERE status IN (?, ?) ORDER BY seq",
                              tuple(str(s) for s in sorted(ACTIVE))).fetchall()
        return [self._record(row) for row in rows]

    def count_active(self) -> int:
        with self._connect() as db:
            return int(db.execute("SELECT COUNT(*) FROM studies WHERE status IN (?, ?)",
                                  tuple(str(s) for s in sorted(ACTIVE))).fetchone()[0])

    def ids(self) -> set[str]:
        with self._connect() as db:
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

    def delete(self, study_id: str) -> bool:
        """Remove a row; True if there was one."""
        with self._connect() as db:
            return db.execute("DELETE FROM studies WHERE id = ?", (study_id,)).rowcount > 0
