"""The study lifecycle as a small pure state machine: the one writer of a study's status.

A study moves ``queued → running → completed | failed | cancelled`` (and back to ``queued`` when a
failed or cancelled study is resumed). The machine only decides: :func:`transition` takes the
current :class:`StudyState` and one event and returns the next state and the *instructions* that a
driver carries out. Two drivers exist, and only they write a status: the REST service's
(:mod:`service.adapter`, against the registry and the store) and the blocking one of the CLI and
the notebook API (:class:`workers.runner.Driver`, against the store, and the registry if the store
has one). Both write the same :class:`Status` vocabulary into the store's root attributes
(:func:`store_attrs`) and the registry, so they cannot disagree. Nothing here does I/O, reads a
clock or knows about Dask, so every transition is tested without a network
(``tests/test_service_lifecycle.py``), in the manner of distributed's ``WorkerState.handle_stimulus``.

The graph's ``summary`` task does not decide the outcome either: it returns what it counted
(points pending and failed, whether a cancellation was seen, the allowed failures), and
:func:`outcome_of` — called by the machine on :class:`Summarised` — turns that into the status.

It lives in ``workers`` (the layer both the CLI and the service use); ``service.lifecycle``
re-exports it.

States
------
``queued``
    registered; its graph is submitted (or about to be) but no task of it has started.
``running``
    its design stage has started on the cluster.
``completed`` / ``failed`` / ``cancelled``
    terminal: the graph's summary said so, or the submission failed, or it was cancelled before
    any graph of it was on the cluster.

Besides the status the state carries ``graph`` (whether this API process has no graph of the
study, is submitting one, or has one on the cluster; never persisted: after a restart it has none)
and ``cancel_requested`` (a cancellation was asked and the graph has not yet confirmed it).
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, field, replace
from enum import StrEnum
from typing import Any


class Status(StrEnum):
    """Where a study is in its life (the ``status`` field of the REST answers)."""

    QUEUED = "queued"
    RUNNING = "running"
    COMPLETED = "completed"
    FAILED = "failed"
    CANCELLED = "cancelled"


class Graph(StrEnum):
    """Whether this API process has a graph of the study on the cluster."""

    NONE = "none"
    SUBMITTING = "submitting"
    ON_CLUSTER = "on-cluster"


ACTIVE = frozenset({Status.QUEUED, Status.RUNNING})
TERMINAL = frozenset({Status.COMPLETED, Status.FAILED, Status.CANCELLED})


@dataclass(frozen=True)
class StudyState:
    """What the machine knows of one study. Times are ISO 8601 strings handed in by events."""

    study_id: str
    status: Status = Status.QUEUED
    graph: Graph = Graph.NONE
    cancel_requested: bool = False
    done: int = 0
    total: int = 0
    created_at: str = ""
    started_at: str | None = None
    finished_at: str | None = None
    error: str | None = None

    @property
    def active(self) -> bool:
        return self.status in ACTIVE


# --------------------------------------------------------------------------- events
@dataclass(frozen=True)
class Event:
    """Base class of the stimuli the adapter feeds in."""


@dataclass(frozen=True)
class Submitted(Event):
    """The study's graph has been handed to the cluster."""


@dataclass(frozen=True)
class SubmitFailed(Event):
    """The graph could not be submitted (cluster unreachable, store unreadable...)."""

    error: str
    at: str


@dataclass(frozen=True)
class Progressed(Event):
    """Progress read from the store: points done of total; ``started_at`` once the design started."""

    done: int
    total: int
    started_at: str | None = None


@dataclass(frozen=True)
class Finished(Event):
    """The graph ended; ``outcome`` is what its summary (or the failure) says."""

    outcome: Status
    at: str
    error: str | None = None


@dataclass(frozen=True)
class Summarised(Event):
    """The graph's ``summary`` task returned: ``summary`` is its dict (the counts that
    :func:`outcome_of` turns into the outcome)."""

    summary: Mapping[str, Any] = field(hash=False, compare=False)
    at: str = ""


@dataclass(frozen=True)
class ResumeRequested(Event):
    """Someone asked to run what an ended study still lacks (its pending points and unfinished
    stages; for a completed study only its summary, which changes nothing: the CLI and the REST
    service say "nothing to resume" before asking)."""

    at: str


@dataclass(frozen=True)
class CancelRequested(Event):
    """A client asked to cancel."""

    at: str


@dataclass(frozen=True)
class Recovered(Event):
    """The API restarted and found the study active in the registry.

    ``stored_outcome`` is the terminal status the store records if the study's graph ran to its
    summary while no API watched (None otherwise); ``stored_error`` its error, ``at`` its finished time.
    ``graph_alive``: the graph of the study's last submission is still on the cluster (it outlives
    the API that submitted it).
    """

    at: str
    stored_outcome: Status | None = None
    stored_error: str | None = None
    graph_alive: bool = False


@dataclass(frozen=True)
class PurgeRequested(Event):
    """A client asked to remove the study's data and registry entry."""


# --------------------------------------------------------------------------- instructions
@dataclass(frozen=True)
class Instruction:
    """Base class of what the adapter must do after a transition."""


@dataclass(frozen=True)
class Persist(Instruction):
    """Write the state to the registry."""

    state: StudyState


@dataclass(frozen=True)
class StudyInstruction(Instruction):
    """An instruction about one study (the kinds below differ in what is done, not in what they carry)."""

    study_id: str


@dataclass(frozen=True)
class Submit(StudyInstruction):
    """Submit the study's graph: only its pending points and unfinished stages (``resume``) or all."""

    resume: bool = False


@dataclass(frozen=True)
class Attach(StudyInstruction):
    """Follow the graph of the study's last submission, still on the cluster (reports Submitted)."""


@dataclass(frozen=True)
class SignalCancel(StudyInstruction):
    """Set the cancellation Event of the study's submission."""


@dataclass(frozen=True)
class Release(StudyInstruction):
    """Forget the study's futures and stop watching it."""


@dataclass(frozen=True)
class DeleteData(StudyInstruction):
    """Remove the study's folder from the store."""


@dataclass(frozen=True)
class DeleteRecord(StudyInstruction):
    """Remove the study's registry row."""


class InvalidTransition(ValueError):
    """The event is not allowed in the study's state (the REST layer answers 409)."""

    def __init__(self, state: StudyState, event: Event, reason: str):
        self.state, self.event = state, event
        super().__init__(reason)


# --------------------------------------------------------------------------- the machine
#: For each event type, the statuses in which it is accepted. Any other pair raises
#: :class:`InvalidTransition`, except the late reports of a graph about a study already terminal
#: (``Progressed``, ``Finished``), which are ignored (they can race a cancellation), and a graph
#: that reached the cluster after its study ended (``Submitted``), which is told to stop.
ALLOWED: dict[type[Event], frozenset[Status]] = {
    Submitted: ACTIVE,
    SubmitFailed: ACTIVE,
    Progressed: ACTIVE,
    Finished: ACTIVE,
    Summarised: ACTIVE,
    ResumeRequested: TERMINAL,
    CancelRequested: ACTIVE,
    Recovered: ACTIVE,
    PurgeRequested: TERMINAL,
}
_IGNORED_WHEN_TERMINAL = (Progressed, Finished, Summarised)


def new_study(study_id: str, at: str, total: int = 0) -> tuple[StudyState, list[Instruction]]:
    """The state of a study just registered (``total`` points to simulate), and its first
    instructions (persist, submit)."""
    state = StudyState(study_id, Status.QUEUED, Graph.SUBMITTING, total=total, created_at=at)
    return state, [Persist(state), Submit(study_id)]


def transition(state: StudyState, event: Event) -> tuple[StudyState, list[Instruction]]:
    """Apply one event; return the next state and the instructions to carry out, in order.

    Raises
    ------
    InvalidTransition
        If the event is not allowed in the state (e.g. cancelling a completed study, purging a
        running one).
    """
    allowed = ALLOWED[type(event)]
    if state.status not in allowed:
        if state.status in TERMINAL and isinstance(event, _IGNORED_WHEN_TERMINAL):
            return state, []
        if state.status in TERMINAL and isinstance(event, Submitted):
            return state, [SignalCancel(state.study_id), Release(state.study_id)]
        if isinstance(event, CancelRequested):
            raise InvalidTransition(state, event, f"study {state.study_id} is already {state.status}")
        if isinstance(event, ResumeRequested):
            raise InvalidTransition(state, event, f"study {state.study_id} is {state.status}: it is still active")
        if isinstance(event, PurgeRequested):
            raise InvalidTransition(state, event, f"study {state.study_id} is {state.status}: cancel it first "
                                                  "(only finished or cancelled studies can be purged)")
        raise InvalidTransition(state, event, f"{type(event).__name__} is not allowed when {state.status}")
    handler = _HANDLERS[type(event)]
    return handler(state, event)


def _persisted(state: StudyState, *more: Instruction) -> tuple[StudyState, list[Instruction]]:
    return state, [Persist(state), *more]


def _terminal(state: StudyState, outcome: Status, at: str, error: str | None) -> StudyState:
    return replace(state, status=outcome, graph=Graph.NONE, cancel_requested=False, finished_at=at,
                   error=error if outcome != Status.COMPLETED else None)


def _submitted(state: StudyState, event: Submitted):
    if state.graph == Graph.ON_CLUSTER:
        return state, []
    state = replace(state, graph=Graph.ON_CLUSTER)
    # a cancellation that arrived while the graph was being submitted is passed on now
    return state, [SignalCancel(state.study_id)] if state.cancel_requested else []


def _submit_failed(state: StudyState, event: SubmitFailed):
    if state.cancel_requested:
        return _persisted(_terminal(state, Status.CANCELLED, event.at, None), Release(state.study_id))
    return _persisted(_terminal(state, Status.FAILED, event.at, event.error), Release(state.study_id))


def _progressed(state: StudyState, event: Progressed):
    started = state.started_at or event.started_at
    status = Status.RUNNING if started else state.status
    new = replace(state, done=event.done, total=event.total, started_at=started, status=status)
    return (new, []) if new == state else _persisted(new)


def _finished(state: StudyState, event: Finished):
    if event.outcome not in TERMINAL:
        raise InvalidTransition(state, event, f"a graph cannot end as {event.outcome}")
    # A study that completed before the cancellation reached it stays completed: its data are whole.
    return _persisted(_terminal(state, event.outcome, event.at, event.error), Release(state.study_id))


def _summarised(state: StudyState, event: Summarised):
    outcome, error = outcome_of(event.summary)
    return _finished(state, Finished(outcome, event.at, error))


def _resume_requested(state: StudyState, event: ResumeRequested):
    state = replace(state, status=Status.QUEUED, graph=Graph.SUBMITTING, cancel_requested=False, error=None,
                    finished_at=None)
    return _persisted(state, Submit(state.study_id, resume=True))


def _cancel_requested(state: StudyState, event: CancelRequested):
    if state.cancel_requested:
        return state, []
    if state.graph == Graph.NONE:
        # Nothing of this process is on the cluster: the study stops here (points already stored
        # stay stored).
        return _persisted(_terminal(state, Status.CANCELLED, event.at, "cancelled"), Release(state.study_id))
    if state.graph == Graph.SUBMITTING:
        # the Event is named by the submission: it is set once the graph is on the cluster (Submitted)
        return _persisted(replace(state, cancel_requested=True))
    return _persisted(replace(state, cancel_requested=True), SignalCancel(state.study_id))


def _recovered(state: StudyState, event: Recovered):
    state = replace(state, graph=Graph.NONE)
    if event.stored_outcome is not None:
        return _persisted(_terminal(state, event.stored_outcome, event.at, event.stored_error))
    if event.graph_alive:
        # a pending cancellation is passed on once attached (Submitted)
        return replace(state, graph=Graph.SUBMITTING), [Attach(state.study_id)]
    if state.cancel_requested:
        return _persisted(_terminal(state, Status.CANCELLED, event.at, "cancelled"))
    return replace(state, graph=Graph.SUBMITTING), [Submit(state.study_id, resume=True)]


def _purge(state: StudyState, event: PurgeRequested):
    return state, [DeleteData(state.study_id), DeleteRecord(state.study_id)]


_HANDLERS = {
    Submitted: _submitted,
    SubmitFailed: _submit_failed,
    Progressed: _progressed,
    Finished: _finished,
    Summarised: _summarised,
    ResumeRequested: _resume_requested,
    CancelRequested: _cancel_requested,
    Recovered: _recovered,
    PurgeRequested: _purge,
}


# --------------------------------------------------------------------------- the summary's outcome
def outcome_of(summary: Mapping[str, Any]) -> tuple[Status, str | None]:
    """The outcome of a study from what its ``summary`` task counted (pure; the one rule).

    Parameters
    ----------
    summary : mapping
        ``points``: per point group ``{"pending": int, "failed": int, ...}``; ``cancel_requested``
        (bool): the run's cancellation was set before the summary ran; ``max_failed_points``.

    Returns
    -------
    (Status, str or None)
        ``cancelled`` if a point is still pending or a cancellation was seen, else ``failed`` if more
        points diverged than allowed, else ``completed``; with the error message (None if completed).
    """
    counts = summary.get("points") or {}
    pending = sum(int(c.get("pending", 0)) for c in counts.values())
    failed = sum(int(c.get("failed", 0)) for c in counts.values())
    if pending:
        return Status.CANCELLED, "cancelled before every point ran"
    if summary.get("cancel_requested"):
        return Status.CANCELLED, "cancelled"
    allowed = int(summary.get("max_failed_points", 0))
    if failed > allowed:
        return Status.FAILED, f"{failed} point(s) diverged, more than max_failed_points = {allowed}"
    return Status.COMPLETED, None


# --------------------------------------------------------------------------- the store's copy
#: The root attributes of a study's store that hold its lifecycle state (written only by a driver,
#: from a :class:`Persist` instruction). ``done``/``total`` are not among them: the store's point
#: statuses are their truth.
STATE_ATTRS = ("status", "error", "started_at", "finished_at")


def store_attrs(state: StudyState) -> dict[str, str]:
    """The root attributes that record ``state`` in a study's store (empty strings for None)."""
    return {"status": str(state.status), "error": state.error or "", "started_at": state.started_at or "",
            "finished_at": state.finished_at or ""}


def state_from_attrs(study_id: str, attrs: Mapping[str, Any], done: int = 0, total: int = 0) -> StudyState:
    """The lifecycle state a store's root attributes record (no graph of this process).

    A store written before the shared vocabulary says ``created`` for ``queued``.
    """
    raw = str(attrs.get("status") or Status.QUEUED)
    status = Status.QUEUED if raw == "created" else Status(raw)
    return StudyState(study_id, status, Graph.NONE, done=done, total=total, created_at=str(attrs.get("created_at", "")),
                      started_at=attrs.get("started_at") or None, finished_at=attrs.get("finished_at") or None,
                      error=attrs.get("error") or None)
