"""The study lifecycle on top of the graph: create, inspect, submit, wait, cancel, resume.

This is the interface the CLI and the REST service use (``docs/pipeline.md``). Nothing here keeps
state in memory that the store does not also hold: the status of a study is read from its folder,
and written only by a lifecycle driver (:class:`Driver` here, for the blocking calls; the REST
service's adapter) from the instructions of :mod:`workers.lifecycle`.
"""

from __future__ import annotations

import contextlib
import json
import platform
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from importlib import metadata
from pathlib import Path
from typing import Any

import numpy as np

from workers import graph, lifecycle, refinement, store
from workers import response_names as name_resolution  # (this module has its own response_names)
from workers.study_spec import WHEEL_VARIABLES, Problem, StudySpec, parse_response, validate_spec

DEFAULT_STORE = "tbtss-studies"
_PACKAGES = ("tbtss", "numpy", "scipy", "numba", "pydantic", "dask", "distributed", "zarr", "xarray")


def package_versions() -> dict[str, str]:
    """Versions of Python and of the packages a result depends on."""
    versions = {"python": platform.python_version()}
    for name in _PACKAGES:
        try:
            versions[name] = metadata.version(name)
        except metadata.PackageNotFoundError:
            versions[name] = "not installed"
    if versions["tbtss"] == "not installed":
        from tbtss_core import __version__

        versions["tbtss"] = __version__
    return versions


@dataclass
class StudyStatus:
    """What the store says about a study.

    ``points``: per point group, counts of ``total``, ``completed``, ``failed``, ``pending``;
    ``stages``: per analysis stage, (tasks done, tasks); ``status``: the lifecycle status
    (:class:`workers.lifecycle.Status`: ``queued``, ``running``, ``completed``, ``failed``,
    ``cancelled``); ``stage``/``message``: what the study is doing now, in words
    (:data:`STAGES`; empty until a driver has written one); ``summarised``: the summary of the last
    submission is stored (its outcome may not be persisted yet if its driver died).
    """

    study_id: str
    path: Path
    name: str
    analysis: str
    status: str
    design_complete: bool
    points: dict[str, dict[str, int]]
    stages: dict[str, tuple[int, int]]
    created_at: str
    started_at: str | None
    finished_at: str | None
    error: str | None
    stage: str = ""
    message: str = ""
    summarised: bool = False

    @property
    def total(self) -> int:
        """Points to simulate (every point group, less those a refinement stopped before); 0 until the
        design has run."""
        return sum(c["total"] - c.get("not_needed", 0) for c in self.points.values())

    @property
    def done(self) -> int:
        """Points simulated (completed or failed)."""
        return sum(c["completed"] + c["failed"] for c in self.points.values())

    @property
    def complete(self) -> bool:
        """Every point ran and every stage finished (the summary is written)."""
        return self.status in ("completed", "failed") and bool(self.finished_at) and self.design_complete and \
            self.done == self.total and all(d == n for d, n in self.stages.values())

    def as_dict(self) -> dict[str, Any]:
        return {"id": self.study_id, "name": self.name, "analysis": self.analysis, "status": self.status,
                "progress": {"done": self.done, "total": self.total}, "points": self.points,
                "stages": {k: {"done": d, "total": n} for k, (d, n) in self.stages.items()},
                "created_at": self.created_at, "started_at": self.started_at, "finished_at": self.finished_at,
                "error": self.error, "stage": self.stage, "message": self.message, "store": str(self.path)}


@dataclass
class StudyOutcome:
    """The end of a blocking run: where the study is and what its summary says."""

    study_id: str
    path: Path
    status: str
    summary: dict[str, Any]
    elapsed: float
    dashboard: str | None = None
    workers: int = 0
    extra: dict[str, Any] = field(default_factory=dict)


# --------------------------------------------------------------------------- create and inspect
def check_spec(spec: StudySpec | dict) -> list[Problem]:
    """Problems only the model can find (e.g. two responses that select the same pad), in this process.

    Builds the model (a fraction of a second to a few seconds); ``validate_spec`` problems are
    raised as :class:`~workers.study_spec.SpecError` first.
    """
    spec = validate_spec(spec)
    try:
        name_resolution.resolve(spec)           # on the track alone: a clash names both responses' fields
    except name_resolution.ClashingNames as error:
        return error.problems
    except ValueError:
        pass                                    # the model says it below, as it always has
    try:
        graph.layout_for(spec)
    except ValueError as error:
        message = str(error)
        if message.startswith("output.record: "):    # the core's name for what the responses record
            return [Problem("responses", message[len("output.record: "):])]
        return [Problem("responses" if message.startswith("responses") else "", message)]
    return []


def create_study(spec: StudySpec | dict, store_dir: str | Path = DEFAULT_STORE, *,
                 study_id: str | None = None) -> str:
    """Create ``<store>/<id>.zarr`` for a spec (validated here if given as a dict) and return the id.

    Writes the root group and its attributes only (fast, no numerics; the ``design`` stage writes
    the templates on a worker). Raises :class:`~workers.study_spec.SpecError` for a bad spec.
    """
    spec = validate_spec(spec)
    study_id = study_id or store.new_study_id(spec.name)
    path = store.study_path(store_dir, study_id)
    path.parent.mkdir(parents=True, exist_ok=True)
    attrs = {
        "study_id": study_id, "name": spec.name, "description": spec.description, "analysis": spec.analysis,
        "spec": spec.canonical_json(), "spec_hash": spec.spec_hash(),
        "package_versions": store.json_attr(package_versions()), "format_version": store.FORMAT_VERSION,
        **spec.seeds(), "point_set_method": point_set_method(spec), "design_complete": False,
    }
    state, _ = lifecycle.new_study(study_id, store.utc_now(), total=spec.n_simulations)
    attrs.update(created_at=state.created_at, **lifecycle.store_attrs(state),
                 **stage_attrs("queued", "created; waiting for a cluster to run it"))
    store.create_root(path, attrs)
    return study_id


def point_set_method(spec: StudySpec) -> str:
    """How the main point set (group ``points``) is made, for the root attributes."""
    return {"deterministic": "none", "mcs": "random", "sensitivity": "one-at-a-time"}.get(
        spec.analysis, spec.design.method if spec.design else "none")


def read_spec(store_dir: str | Path, study_id: str) -> StudySpec:
    """The validated spec of a stored study."""
    path = store.existing_study_path(store_dir, study_id)
    return validate_spec(json.loads(store.read_attrs(path)["spec"]), stored=True)


def study_status(store_dir: str | Path, study_id: str) -> StudyStatus:
    """Which points and stages of a study are complete, read from its folder."""
    path = store.existing_study_path(store_dir, study_id)
    attrs = store.read_attrs(path)
    points = {}
    # the templates are trusted once the design stage has finished writing them
    for group in ("points", "mcs_points") if attrs.get("design_complete") else ():
        status = store.point_status(path, group)
        if status.size:
            points[group] = store.status_counts(status)
    stages = {name: (int(flags.sum()), int(flags.size)) for name, flags in store.stage_flags(path).items()}
    state = lifecycle.state_from_attrs(study_id, attrs)
    return StudyStatus(study_id, path, attrs.get("name", ""), attrs.get("analysis", ""), str(state.status),
                       bool(attrs.get("design_complete")), points, stages, state.created_at, state.started_at,
                       state.finished_at, state.error, str(attrs.get("stage", "")), str(attrs.get("message", "")),
                       _summarised(attrs))


def _summarised(attrs: dict[str, Any]) -> bool:
    if not attrs.get("summary") or not attrs.get("run_token"):
        return False
    return json.loads(attrs["summary"]).get("run_token") == attrs["run_token"]


def read_summary(store_dir: str | Path, study_id: str) -> dict[str, Any] | None:
    """The summary the ``summary`` stage wrote (None before it ran), with the study's ``status`` and
    ``error`` as its lifecycle recorded them."""
    attrs = store.read_attrs(store.existing_study_path(store_dir, study_id))
    if not attrs.get("summary"):
        return None
    state = lifecycle.state_from_attrs(study_id, attrs)
    return {**json.loads(attrs["summary"]), "status": str(state.status), "error": state.error}


def response_names(store_dir: str | Path, study_id: str) -> dict[str, str]:
    """Requested response name (the store's label) → snapped name (its DOF with the actual x), once designed."""
    attrs = store.read_attrs(store.existing_study_path(store_dir, study_id))
    return json.loads(attrs["responses"]) if attrs.get("responses") else {}


#: Where the statistics over time of each analysis live (the first is the default source).
STATISTICS_SOURCES = {"deterministic": ("points",), "pdem": ("pdem",), "verification": ("pdem", "mcs"),
                      "mcs": ("mcs",), "sensitivity": ()}


class UnknownResponse(KeyError):
    """The study has no such response."""


class NotComputed(KeyError):
    """The study has the response, but not (yet, or ever) the statistics asked for."""


def time_window(time_axis: np.ndarray, t0: float | None, t1: float | None, stride: int = 1) -> np.ndarray:
    """Indices of the times in [t0, t1] (inclusive; None: open), every ``stride``-th."""
    keep = np.ones(time_axis.size, dtype=bool)
    if t0 is not None:
        keep &= time_axis >= t0
    if t1 is not None:
        keep &= time_axis <= t1
    return np.flatnonzero(keep)[::max(1, int(stride))]


def read_response(store_dir: str | Path, study_id: str, response: str, *, t0: float | None = None,
                  t1: float | None = None, stride: int = 1, source: str | None = None) -> dict[str, Any]:
    """Time series of one response's statistics: ``time``, ``mean``, ``std``, ``lower``, ``upper``.

    ``response`` may be the requested name (the store's label) or the snapped one. ``source`` is the group the statistics
    come from (:data:`STATISTICS_SOURCES`; default the analysis's first: ``pdem`` for pdem and
    verification studies, ``mcs`` for Monte Carlo); for a deterministic study (``points``) the one
    history, with std 0 and bounds equal to it. Times in s, values in ``units``; ``t0``/``t1``
    bound the times, ``stride`` thins them.

    Raises
    ------
    UnknownResponse
        The study has no such response.
    NotComputed
        No such statistics for this study, or not stored yet.
    """
    path = store.existing_study_path(store_dir, study_id)
    attrs = store.read_attrs(path)
    names = json.loads(attrs["responses"]) if attrs.get("responses") else {}
    label = response_label(names, response)
    if label is None:
        raise UnknownResponse(f"{response!r} is not a response of study {study_id}; "
                              f"responses: {', '.join(names)}")
    snapped = names[label]
    analysis = attrs.get("analysis")
    if analysis not in STATISTICS_SOURCES:
        raise NotComputed(f"study {study_id} has no analysis recorded")
    sources = STATISTICS_SOURCES[analysis]
    if not sources:
        raise NotComputed(f"a {analysis} study has no statistics over time; see its summary (Δ table)")
    group = source or sources[0]
    if group not in sources:
        raise NotComputed(f"a {analysis} study has no {group!r} statistics (it has {', '.join(sources)})")
    if group == "points":
        variable, target = parse_response(label)
        dims = "wheel" if variable in WHEEL_VARIABLES else "dof"
        labels = [str(v) for v in store.read_array(path, "points", dims)]
        if store.point_status(path, "points")[0] != store.STATUS_OK:
            raise NotComputed(f"{label!r}: the simulation has not completed")
        time_axis = store.read_array(path, "points", "time")
        column = _label_position(labels, target, parse_response(snapped)[1])
        history = store.read_array(path, "points", variable, (0, slice(None), column))
        series = {"mean": history, "std": np.zeros_like(history), "lower": history, "upper": history}
    else:
        index = _label_position([str(v) for v in store.read_array(path, group, "response")], label, snapped)
        if not store.stage_flags(path).get(group, np.zeros(index + 1))[index]:
            raise NotComputed(f"the {group} statistics of {label!r} are not computed yet")
        time_axis = store.read_array(path, group, "time")
        series = {name: store.read_array(path, group, name, index) for name in ("mean", "std", "lower", "upper")}
    chosen = time_window(time_axis, t0, t1, stride)
    from workers.study_spec import response_units

    return {"response": label, "snapped_response": snapped, "units": response_units(label), "source": group,
            "time": time_axis[chosen], **{name: values[chosen] for name, values in series.items()}}


def _label_position(labels: list[str], label: str, snapped: str) -> int:
    """Where a label stands along its dimension; a store of format 1 was labelled with the snapped names."""
    return labels.index(label if label in labels else snapped)


def response_label(names: dict[str, str], response: str) -> str | None:
    """The stored label (the requested name) of a response given by its requested or its snapped
    name, from a study's ``responses`` attribute (requested → snapped); None if it has no such response."""
    if response in names:
        return response
    return next((label for label, snapped in names.items() if snapped == response), None)


# --------------------------------------------------------------------------- stages and the lifecycle
#: The ``stage`` root attribute of a study (what it is doing now; ``message`` says it in words):
#: ``queued`` (created, not submitted), ``design`` (the point set and the store's templates),
#: ``simulate`` (points; the first ones also compile the numba kernels unless cached), ``analysis``
#: (PDEM, Monte Carlo statistics, comparison, sensitivity), ``summary``, ``finished``.
STAGES = ("queued", "design", "simulate", "analysis", "summary", "finished")


def stage_attrs(stage: str, message: str) -> dict[str, str]:
    """The root attributes that say what a study is doing: ``stage``, ``message``, ``stage_at`` (UTC)."""
    if stage not in STAGES:
        raise ValueError(f"unknown stage {stage!r}; stages: {', '.join(STAGES)}")
    return {"stage": stage, "message": message, "stage_at": store.utc_now()}


class Driver:
    """Carries out the lifecycle machine's instructions for one study in this process.

    The blocking driver of the CLI and the notebook API (the REST service's is
    :class:`service.adapter.StudyService`): it holds the study's :class:`~workers.lifecycle.StudyState`,
    feeds it events and writes every persisted state into the store's root attributes (and passes it
    to ``on_persist``, e.g. to update the registry of a store the REST service also serves). The
    root attributes are written only while no ``design`` or ``summary`` task runs (before the
    submission, between the design and the summary, after the end): those tasks write them too.

    Parameters
    ----------
    store_dir, study_id : the study.
    on_persist : callable, optional
        Called with each persisted state.
    points : callable, optional
        ``points() -> (done, total, started_at)``: where the study's progress is read (default: its
        own store's points, :func:`study_status`); a sweep's are its values'
        (:func:`workers.sweep.stored_progress`).
    """

    def __init__(self, store_dir: str | Path, study_id: str,
                 on_persist: Callable[[lifecycle.StudyState], None] | None = None, *,
                 points: Callable[[], tuple[int, int, str | None]] | None = None):
        self.path = store.existing_study_path(store_dir, study_id)
        attrs = store.read_attrs(self.path)
        self.state = lifecycle.state_from_attrs(study_id, attrs)
        self.on_persist = on_persist
        self.points = points
        self.run: graph.StudyRun | None = None
        self._written = {k: str(attrs.get(k) or "") for k in lifecycle.STATE_ATTRS}

    def apply(self, event: lifecycle.Event, **stage: str) -> list[lifecycle.Instruction]:
        """Feed one event; carry out what is this process's to do; return the rest (``Submit``,
        ``Attach``: the caller submits). ``stage``: ``stage=..., message=...`` to record with it."""
        self.state, instructions = lifecycle.transition(self.state, event)
        rest = []
        extra = stage_attrs(stage["stage"], stage.get("message", "")) if stage else {}
        for instruction in instructions:
            if isinstance(instruction, lifecycle.Persist):
                self._persist(instruction.state, extra)
                extra = {}
            elif isinstance(instruction, lifecycle.SignalCancel):
                if self.run is not None:
                    self.run.cancel()
            elif isinstance(instruction, lifecycle.Release):
                if self.run is not None:
                    self.run.release()
            else:
                rest.append(instruction)
        if extra:
            store.update_attrs(self.path, **extra)
        return rest

    def _persist(self, state: lifecycle.StudyState, extra: dict[str, str]) -> None:
        attrs = lifecycle.store_attrs(state)
        if attrs != self._written or extra:
            store.update_attrs(self.path, **attrs, **extra)
            self._written = attrs
        if self.on_persist is not None:
            self.on_persist(state)

    def begin(self, **stage: str) -> None:
        """Make the state ready for a submission: a failed or cancelled study is resumed
        (``ResumeRequested``), an active one left over by a driver that died is taken over."""
        at = store.utc_now()
        if self.state.status in lifecycle.TERMINAL:
            self.apply(lifecycle.ResumeRequested(at), **stage)
        elif self.state.graph == lifecycle.Graph.NONE:
            self.apply(lifecycle.Recovered(at), **stage)
        elif stage:
            store.update_attrs(self.path, **stage_attrs(**stage))

    def catch_up(self) -> None:
        """Feed the store's progress (points, the design's start time) to the machine."""
        if not self.state.active:
            return
        if self.points is not None:
            done, total, started_at = self.points()
        else:
            status = study_status(self.path.parent, self.state.study_id)
            done, total = status.done, status.total or self.state.total
            started_at = status.started_at if status.design_complete else None
        self.apply(lifecycle.Progressed(done, total, started_at))

    def finish(self, summary: dict[str, Any]) -> dict[str, Any]:
        """The summary task returned: the machine decides the outcome; the summary with it."""
        self.catch_up()
        self.apply(lifecycle.Summarised(summary, store.utc_now()), stage="finished",
                   message="finished: see the summary")
        return {**summary, "status": str(self.state.status), "error": self.state.error}

    def fail(self, status: lifecycle.Status, message: str) -> None:
        """The run ended without a summary (a task error, a lost scheduler, an interrupt)."""
        self.catch_up()
        self.apply(lifecycle.Finished(status, store.utc_now(), message), stage="finished", message=message)


def persist_state(store_dir: str | Path, state: lifecycle.StudyState) -> None:
    """Write a persisted lifecycle state into the study's root attributes if they differ (for a driver
    that keeps no copy of them, such as the REST service's)."""
    path = store.existing_study_path(store_dir, state.study_id)
    attrs = lifecycle.store_attrs(state)
    stored = store.read_attrs(path)
    if any(str(stored.get(k) or "") != v for k, v in attrs.items()):
        if state.status in lifecycle.TERMINAL:
            attrs.update(stage_attrs("finished", str(state.status) + (f": {state.error}" if state.error else "")))
        store.update_attrs(path, **attrs)


def current_stage(status: StudyStatus) -> tuple[str, str] | None:
    """The stage an active study is in, read from its store, where a driver may write it.

    None where the root attributes must not be written (the ``design`` or the ``summary`` task may
    be writing them: before the design is complete, and once every point and stage is done).
    """
    if not status.design_complete or status.status not in ("queued", "running"):
        return None
    if status.done < status.total:
        state = refinement.read_state(status.path)
        if state is not None:
            return "simulate", (f"refinement round {state['round']}: simulating its {state['n_points']} nested "
                                f"point(s), {status.done} done (at most {status.total})")
        return "simulate", (f"simulating {status.total} point(s) (the first ones also compile the numba kernels "
                            "unless cached: minutes on a busy machine)")
    if any(d < n for d, n in status.stages.values()):
        return "analysis", f"analysis: {stage_names(status.stages)}"
    return None


#: What each analysis stage does, in words (the progress line names the stages a study has).
STAGE_WORDS = {"pdem": "PDEM", "intervals": "extreme-value intervals", "mcs": "Monte Carlo statistics",
               "comparison": "PDEM-MCS comparison", "sensitivity": "sensitivity", "limits": "limits",
               "zones": "zones"}


def stage_names(stages) -> str:
    """The analysis stages named in words, in their order (``PDEM / limits / zones``)."""
    return " / ".join(STAGE_WORDS.get(name, name) for name in stages)


def record_stage(store_dir: str | Path, study_id: str, status: StudyStatus) -> None:
    """Write the stage :func:`current_stage` finds, if it changed (for the REST service's watcher)."""
    found = current_stage(status)
    if found is not None and (found[0], found[1]) != (status.stage, status.message):
        store.update_attrs(store.existing_study_path(store_dir, study_id), **stage_attrs(*found))


def record_error(store_dir: str | Path, study_id: str, message: str, status: str = "failed") -> bool:
    """Record, through the lifecycle machine, that a run ended in error (by the caller: no task is
    writing the root attributes then). A study already ended keeps its outcome.

    Returns False, rather than raising, when the store cannot be written (a full disk or a
    read-only store, often the error being recorded): the caller still has the error to report,
    and the study, left ``running``, resumes once the store is writable again.
    """
    try:
        driver = Driver(store_dir, study_id)
        if driver.state.active:
            driver.fail(lifecycle.Status(status), message)
    except OSError:
        return False
    return True


# --------------------------------------------------------------------------- submit and cancel
def submit(client, store_dir: str | Path, study_id: str) -> graph.StudyRun:
    """Submit a stored study's graph (only its pending points and unfinished stages) to a client.

    Works with synchronous and asynchronous clients: returns at once; ``run.final`` is the summary
    future (``await run.final`` with an asynchronous client).
    """
    # absolute: the workers' working directory is not the caller's (a relative --store would not resolve)
    return graph.submit_study(client, store.existing_study_path(store_dir, study_id).resolve())


def cancel(client, store_dir: str | Path, study_id: str):
    """Ask the study's current submission to stop (cooperatively, between and inside points).

    Returns what ``distributed.Event.set`` returns: await it with an asynchronous client.
    """
    from distributed import Event

    attrs = store.read_attrs(store.existing_study_path(store_dir, study_id))
    return Event(graph.cancel_event_name(study_id, attrs.get("run_token", "")), client=client).set()


#: Seconds between two reads of the store while waiting (the completions themselves are counted
#: from the task results as they arrive; a read of every status chunk costs ~0.5 s on a big study).
REFRESH_SECONDS = 5.0


@dataclass
class Progress:
    """What :func:`wait` reports: the stage (:data:`STAGES`), a message, points done of total, and
    the store's status as last read (refreshed at most every :data:`REFRESH_SECONDS`)."""

    stage: str
    message: str
    done: int
    total: int
    status: StudyStatus
    analysis_done: int = 0
    analysis_total: int = 0


def wait(run: graph.StudyRun, progress: Callable[[Progress], None] | None = None,
         store_dir: str | Path | None = None, *,
         on_persist: Callable[[lifecycle.StudyState], None] | None = None) -> dict[str, Any]:
    """Block until a submitted run ends; call ``progress`` as tasks finish; return its summary
    (with ``status`` and ``error`` as the lifecycle machine decided them).

    Completions are counted from the simulate tasks' results; the store is read at the start, when
    the design has finished and at most every :data:`REFRESH_SECONDS` after. Futures are released as
    their results arrive. Task errors are re-raised (the caller turns them into a message); the
    study is then recorded ``failed`` (``cancelled`` on KeyboardInterrupt, after asking the running
    tasks to stop).
    """
    from distributed import as_completed

    store_dir = store_dir if store_dir is not None else run.path.parent
    driver = Driver(store_dir, run.study_id, on_persist)
    driver.run = run
    driver.begin()
    driver.apply(lifecycle.Submitted())
    status = study_status(store_dir, run.study_id)
    done, total, read_at = status.done, status.total, time.monotonic()
    design = run.stages.get("design", [])
    simulate = run.simulate_futures
    analysis_stages = [name for name, futures in run.stages.items() if futures and name not in (
        "design", "simulate", "simulate-mcs", "summary", "refine")]
    analyses = [f for name in analysis_stages for f in run.stages[name]]
    rounds = run.stages.get("refine", [])
    decided: list[dict] = []    # what the refine tasks decided, for the messages
    stage, message = "design", "building the point set and the store's templates"

    def report() -> None:
        if progress is not None:
            progress(Progress(stage, message, done, total, status, len(analyses) - remaining_analyses,
                              len(analyses)))

    def simulating() -> str:
        first = " (the first points also compile the numba kernels unless cached: minutes on a busy machine)"
        if rounds:   # a refining study: total is the largest round's until the refinement stops
            if not decided:
                return f"refinement rounds 0 and 1: simulating, {done} point(s) done (at most {total})" + \
                    (first if done == 0 else "")
            last = decided[-1]
            return (f"refinement round {last['round'] + 1}: simulating its {last['next_points']} nested points, "
                    f"{done} done (at most {total}; round {last['round']}: {last['n_points']} points, std estimate "
                    f"{last['std_estimate']:.3g}, PDF L1 estimate {last['pdf_estimate']:.3g}, {last['decision']})")
        return f"simulating {total} point(s)" + (first if done == 0 else "")
        return f"simulating {total} point(s)" + (first if done == 0 else "")

    def analysing() -> str:
        finished = len(analyses) - remaining_analyses
        return f"analysis: {finished} of {len(analyses)} task(s) done ({stage_names(analysis_stages)})"

    remaining_simulate, remaining_analyses = len(simulate), len(analyses)
    try:
        report()
        for future in as_completed(design + simulate + rounds + analyses):
            if future.status == "error":
                future.result()
            result = future.result() if future.status == "finished" else None
            if isinstance(result, dict) and result.get("stage") == "design":
                status = study_status(store_dir, run.study_id)
                done, total, read_at = status.done, status.total, time.monotonic()
                if remaining_simulate:
                    stage, message = "simulate", simulating()
                else:
                    stage, message = ("analysis", analysing()) if analyses else ("summary", "summarising")
                driver.apply(lifecycle.Progressed(done, total, status.started_at),
                             **({"stage": stage, "message": message} if stage != "summary" else {}))
            elif isinstance(result, dict) and result.get("stage") == "simulate":
                remaining_simulate -= 1
                if not result.get("cancelled"):
                    done += len(result.get("completed", ())) + len(result.get("failed", ()))
                if time.monotonic() - read_at >= REFRESH_SECONDS:
                    status = study_status(store_dir, run.study_id)
                    done, total, read_at = status.done, status.total or total, time.monotonic()
                driver.apply(lifecycle.Progressed(done, total, status.started_at))
                if remaining_simulate == 0 and rounds:
                    pass   # a refining study: the refine task decides what comes next
                elif remaining_simulate == 0 and analyses:
                    stage, message = "analysis", analysing()
                    store.update_attrs(driver.path, **stage_attrs(stage, message))
                elif remaining_simulate == 0:
                    stage, message = "summary", "summarising"
                elif stage == "simulate":
                    message = simulating()
            elif isinstance(result, dict) and result.get("stage") == "refine":
                if "decision" in result:
                    decided.append(result)
                    status = study_status(store_dir, run.study_id)
                    done, total, read_at = status.done, status.total or total, time.monotonic()
                    stopped = (f"refinement stopped at round {result['round']} ({result['n_points']} points): "
                               f"{result['decision']}; ")
                    stage, message = ("simulate", simulating()) if result.get("next_points") else \
                        (("analysis", stopped + analysing()) if analyses else ("summary", stopped + "summarising"))
                    store.update_attrs(driver.path, **stage_attrs(stage, message))
                    driver.apply(lifecycle.Progressed(done, total, status.started_at))
            elif isinstance(result, dict):          # an analysis task: the CLI says so; the store keeps its stage
                remaining_analyses -= 1
                stage, message = ("analysis", analysing()) if remaining_analyses else ("summary", "summarising")
            report()
            future.release()
        stage, message = "summary", "summarising (counts, peaks, bounds, extreme values)"
        report()
        summary = driver.finish(run.final.result())
    except KeyboardInterrupt:
        # on an external cluster the running tasks would go on: ask them to stop
        try:
            run.cancel()
        except Exception:  # noqa: BLE001 - best effort while interrupted
            pass
        _record_end(driver, lifecycle.Status.CANCELLED, "interrupted")
        raise
    except Exception as error:
        _record_end(driver, lifecycle.Status.FAILED, describe_error(error))
        raise
    finally:
        run.release()
    status = study_status(store_dir, run.study_id)
    stage, message, done, total = "finished", f"{summary['status']}", status.done, status.total
    report()
    return summary


#: What the errors of a wait that lost its Dask scheduler say (a task's own error says none of it).
_SCHEDULER_LOST = ("scheduler-connection-lost", "CommClosedError", "StreamClosedError", "ClosedClientError",
                   "Timed out trying to connect", "not running")


def _record_end(driver: Driver, status: lifecycle.Status, message: str) -> None:
    """Record how a run ended without masking why (the store itself may be what failed)."""
    try:
        driver.fail(status, message)
    except Exception:  # noqa: BLE001 - the caller re-raises the first error
        pass


def scheduler_lost(error: BaseException) -> bool:
    """Whether a failed wait means the Dask scheduler (or the connection to it) went away."""
    text = f"{type(error).__name__}: {error}"
    return isinstance(error, ConnectionError) or any(mark in text for mark in _SCHEDULER_LOST)


def describe_error(error: BaseException) -> str:
    """One line for an error: its message, with its type unless it is a ValueError or RuntimeError."""
    text = str(error).strip() or type(error).__name__
    return f"{type(error).__name__}: {text}" if not isinstance(error, (ValueError, RuntimeError)) else text


# --------------------------------------------------------------------------- blocking conveniences
def run(spec: StudySpec | dict, store_dir: str | Path = DEFAULT_STORE, *, scheduler: str | None = None,
        n_workers: int | None = None, progress: Callable[[Progress], None] | None = None,
        on_start: Callable[[str, Path, Any], None] | None = None,
        on_persist: Callable[[lifecycle.StudyState], None] | None = None) -> StudyOutcome:
    """Create a study and run it to the end on a cluster (started here unless ``scheduler`` is given)."""
    study_id = create_study(spec, store_dir)
    return resume(study_id, store_dir, scheduler=scheduler, n_workers=n_workers, progress=progress,
                  on_start=on_start, on_persist=on_persist)


def resume(study_id: str, store_dir: str | Path = DEFAULT_STORE, *, scheduler: str | None = None,
           n_workers: int | None = None, progress: Callable[[Progress], None] | None = None,
           on_start: Callable[[str, Path, Any], None] | None = None,
           on_persist: Callable[[lifecycle.StudyState], None] | None = None,
           client: Any = None) -> StudyOutcome:
    """Run what a stored study still lacks (all of it for a new study) and wait for the end.

    ``client``: a synchronous ``distributed.Client`` to use (else one is made: to ``scheduler``, or
    to a local cluster started and stopped here). ``on_start(id, path, client)`` is called once
    connected; ``progress`` and ``on_persist`` as in :func:`wait`.
    """
    from workers.cluster import connect

    path = store.existing_study_path(store_dir, study_id)
    started = time.perf_counter()
    with (contextlib.nullcontext(client) if client is not None else connect(scheduler, n_workers)) as client:
        if on_start is not None:
            on_start(study_id, path, client)
        workers = len(client.scheduler_info(n_workers=-1).get("workers", {}))
        from workers import sweep

        if sweep.is_sweep(store_dir, study_id):      # each value a child study, run here one after another
            summary = sweep.run(store_dir, study_id, client=client, on_persist=on_persist,
                                point_progress=progress)
            return StudyOutcome(study_id, path, summary["status"], summary, time.perf_counter() - started,
                                client.dashboard_link, workers)
        driver = Driver(store_dir, study_id, on_persist)
        driver.begin(stage="design", message="submitted: building the point set and the store's templates")
        summary = wait(submit(client, store_dir, study_id), progress, store_dir, on_persist=on_persist)
        link = client.dashboard_link
    return StudyOutcome(study_id, path, summary["status"], summary, time.perf_counter() - started, link, workers)


def run_in_process(spec: StudySpec | dict, store_dir: str | Path = DEFAULT_STORE) -> StudyOutcome:
    """Run a study without Dask, in this process, task by task in graph order (tests and debugging)."""
    study_id = create_study(spec, store_dir)
    path = store.study_path(store_dir, study_id)
    started = time.perf_counter()
    if validate_spec(spec).sweep:
        from workers import sweep

        summary = sweep.run(store_dir, study_id)
        return StudyOutcome(study_id, path, summary["status"], summary, time.perf_counter() - started)
    driver = Driver(store_dir, study_id)
    driver.apply(lifecycle.Submitted())
    summary = driver.finish(graph.run_locally(path))
    return StudyOutcome(study_id, path, summary["status"], summary, time.perf_counter() - started)


def points_per_minute(outcome: StudyOutcome) -> float:
    """Simulated points per minute of wall time of a finished run."""
    total = sum(c["total"] for c in outcome.summary["points"].values())
    return float(total / max(outcome.elapsed, 1e-9) * 60.0)


