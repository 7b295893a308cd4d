"""The adapter that drives the study lifecycle: it feeds events to :mod:`service.lifecycle` and
carries out the instructions that come back, against the Dask cluster and the registry.

Everything here runs on the API's event loop and never blocks it: store and registry access go
to worker threads (``asyncio.to_thread``), the graph is submitted from a thread (the Dask client
is thread-safe for submission) and its futures are awaited. The API process runs no simulation;
the cluster does.

One :class:`StudyService` per API process. It keeps, for the studies this process is driving,
their lifecycle state, their :class:`~workers.graph.StudyRun` and a watcher task that reads
progress from the store until the graph's ``summary`` task resolves.
"""

from __future__ import annotations

import asyncio
import logging
import multiprocessing
from collections import defaultdict
from concurrent.futures import ProcessPoolExecutor
from concurrent.futures.process import BrokenProcessPool
from dataclasses import dataclass, replace
from typing import Any

from service import lifecycle
from service.lifecycle import (
    Attach,
    CancelRequested,
    DeleteData,
    DeleteRecord,
    Finished,
    Instruction,
    Persist,
    Progressed,
    PurgeRequested,
    Recovered,
    Release,
    SignalCancel,
    Status,
    StudyState,
    Submit,
    SubmitFailed,
    Submitted,
)
from service.limits import check_limits, estimate_cost, sweep_simulations
from service.registry import Registry, StoreUnavailable, StudyRecord, store_failure
from service.results import inside_store, symlinks_in
from service.settings import Settings
from service.store_health import StoreHealth
from workers import graph, runner, store, sweep
from workers.location import remove_tree
from workers.study_spec import SpecError, StudySpec, validate_spec

log = logging.getLogger("tbtss.service")


@dataclass(frozen=True)
class Problem:
    """One reason a spec is refused: its field path, a message, and the limit it exceeds (if any)."""

    path: str
    message: str
    limit: str | None = None
    estimate: dict | None = None


class SpecRejected(Exception):
    """The spec is invalid or over a limit (answered 422); nothing was created."""

    def __init__(self, problems: list[Problem], detail: str = "the spec is not valid"):
        self.problems, self.detail = problems, detail
        super().__init__(detail)


class StudyUnknown(LookupError):
    """No study of that id (or the id is malformed): answered 404."""


class ServiceUnavailable(Exception):
    """The service cannot take the request now (no scheduler, a full or read-only store): answered
    503 with the reason and ``Retry-After``."""

    def __init__(self, reason: str):
        super().__init__(reason)
        self.reason = reason


class TooManyStudies(SpecRejected):
    """As many studies are active as ``max_active_studies`` allows: answered 429 with ``Retry-After``."""


def close_pool(pool: ProcessPoolExecutor) -> None:
    """Stop a process pool without waiting for the task in hand (a plot, a warm-up still importing
    on a loaded machine): its processes are killed."""
    processes = list((getattr(pool, "_processes", None) or {}).values())
    pool.shutdown(wait=False, cancel_futures=True)
    for process in processes:
        process.kill()
        process.join(timeout=10)


def _warm_check() -> bool:
    """Import what a model check needs (the first check then answers without the import's wait)."""
    import workers.runner  # noqa: F401

    return True


def _limit_memory(limit: int) -> None:
    """Initializer of the check process: its address space is bounded, so a model larger than the
    estimate said fails there with MemoryError instead of taking the machine."""
    import resource

    resource.setrlimit(resource.RLIMIT_AS, (limit, limit))


#: Polls in a row in which the store says the study ended while its summary future has not
#: resolved, after which the store's word is taken (the future of a re-attached graph can be lost
#: if the graph finished just before this process attached to it).
STORE_ENDED_POLLS = 3
#: Store statuses written by a graph's summary task (``running`` is set at submission).
TERMINAL_STORE = frozenset({"completed", "failed", "cancelled"})


def describe_stage(status) -> tuple[str, str]:
    """(stage, message) of a study from what its store says (``runner.study_status``)."""
    explicit = getattr(status, "stage", None)       # the pipeline's own word, where it writes one
    if explicit:
        return explicit, getattr(status, "message", None) or explicit
    if status.status in TERMINAL_STORE:
        return status.status, status.error or status.status
    if not status.design_complete:
        return "design", ("designing the points and writing the store's templates (a worker's first task also "
                          "compiles its kernels: up to a few minutes)")
    if status.done < status.total:
        note = "; the workers compile their kernels on their first point" if status.done == 0 else ""
        return "simulate", f"{status.done} of {status.total} points simulated{note}"
    open_stages = [f"{name} {done}/{n}" for name, (done, n) in status.stages.items() if done < n]
    if open_stages:
        return "analysis", "every point simulated; analysis tasks done: " + ", ".join(open_stages)
    return "summary", "writing the summary"


def _dashboard_link(client) -> str | None:
    try:
        return client.dashboard_link
    except (KeyError, AttributeError, TypeError):  # the scheduler serves no dashboard
        return None


def _describe(error: BaseException) -> str:
    text = str(error).strip()
    return f"{type(error).__name__}: {text}" if text else type(error).__name__


class StudyService:
    """Studies over a Dask client and a registry.

    Parameters
    ----------
    settings : Settings
        Store folder, limits, progress interval.
    client : distributed.Client
        An *asynchronous* client.
    registry : Registry
        The store's registry.
    """

    def __init__(self, settings: Settings, client, registry: Registry, dashboard: str | None = None,
                 plot_pool=None):
        self.settings = settings
        self.client = client
        self.registry = registry
        self.dashboard = dashboard if dashboard is not None else _dashboard_link(client)
        self.plot_pool = plot_pool
        self._states: dict[str, StudyState] = {}
        self._runs: dict[str, Any] = {}
        self._watchers: dict[str, asyncio.Task] = {}
        self._tasks: set[asyncio.Task] = set()
        self._locks: defaultdict[str, asyncio.Lock] = defaultdict(asyncio.Lock)
        self._admission = asyncio.Lock()
        self._checks = asyncio.Semaphore(1)
        self._check_pool: ProcessPoolExecutor | None = None
        self._closing = False
        self.store_health = StoreHealth(settings.store, settings.min_free_bytes, settings.store_check_interval)
        #: States the registry could not take (full or read-only store), written once it can.
        self._unsaved: dict[str, StudyState] = {}
        #: What each study is doing now, in words: (stage, message).
        self._stages: dict[str, tuple[str | None, str | None]] = {}
        #: Studies whose graph went with a lost scheduler, resubmitted when one answers again.
        self._interrupted: set[str] = set()
        self._reconnecting: asyncio.Task | None = None
        self._old_clients: list = []
        try:
            self._scheduler_address = str(client.scheduler.address)
        except AttributeError:
            self._scheduler_address = None

    @property
    def store_dir(self):
        return self.settings.store

    # ------------------------------------------------------------------ start and stop
    async def start(self) -> None:
        """List the store's finished studies that the registry lacks, and take over the active ones:
        each is reported from its store if its graph finished, else resubmitted (missing points only).

        On a store that cannot be written the service starts degraded: it lists and serves what the
        store holds, and takes no study until the store can be written again."""
        if self.registry.read_only is not None:
            self.store_health.report(self.registry.read_only)
            log.warning("the store cannot be written (%s): serving it read-only", self.registry.read_only)
        else:
            await asyncio.to_thread(self._import_store_studies)
        for record in await asyncio.to_thread(self.registry.active):
            await self._recover(record)
        self._spawn(self._flush_unsaved())
        self._start_check_pool()     # warmed up now: the first spec does not wait for its imports

    async def stop(self) -> None:
        """Stop watching (the studies stay active in the registry and resume at the next start)."""
        self._closing = True
        for old in self._old_clients:
            try:
                await old.close()
            except Exception:  # noqa: BLE001 - a client of a dead scheduler
                pass
        for task in list(self._watchers.values()) + list(self._tasks):
            task.cancel()
        await asyncio.gather(*self._watchers.values(), *self._tasks, return_exceptions=True)
        for run in self._runs.values():
            run.release()
        self._runs.clear()
        if self._check_pool is not None:
            self._stop_check_pool()

    async def _flush_unsaved(self) -> None:
        """Write the states the registry could not take, once the store can be written again."""
        while not self._closing:
            await asyncio.sleep(self.settings.store_check_interval)
            for study_id, state in list(self._unsaved.items()):
                try:
                    await asyncio.to_thread(self.registry.save_state, state)
                except StoreUnavailable:
                    break
                if self._unsaved.get(study_id) is state:
                    del self._unsaved[study_id]

    def _import_store_studies(self) -> None:
        known = self.registry.ids()
        for study_id in reversed(store.list_studies(self.store_dir)):  # oldest first: registry order
            if study_id in known:
                continue
            path = store.study_path(self.store_dir, study_id)
            if not inside_store(self.store_dir, path) or symlinks_in(path, depth=3):
                log.warning("study folder %s is a link or lies outside the store; not listed", study_id)
                continue
            try:
                status = runner.study_status(self.store_dir, study_id)
            except Exception:  # noqa: BLE001 - a damaged folder is not listed, the others are
                log.warning("study folder %s is unreadable; not listed", study_id, exc_info=True)
                continue
            done, total, started_at = status.done, status.total, status.started_at
            if sweep.is_sweep(self.store_dir, study_id):
                # a sweep's own root runs no design: it has ended once its driver recorded the end, its
                # points are its values' (each value's status is read from its child, as for any sweep)
                finished = status.status in TERMINAL_STORE and bool(status.finished_at)
                if finished:
                    done, total, first_start = sweep.stored_progress(self.store_dir, study_id)
                    started_at = started_at or first_start
            else:
                finished = status.complete or (status.status == "cancelled" and status.finished_at)
            if not finished:
                continue  # possibly running elsewhere (tbtss run); listed once it has finished and the API restarts
            self.registry.insert(StudyRecord(
                study_id, status.name, status.analysis, Status(status.status), False, done, total,
                status.created_at, started_at, status.finished_at, status.error, origin="store"))

    async def _recover(self, record: StudyRecord) -> None:
        outcome, error, at, alive, status = None, None, store.utc_now(), False, None
        try:
            status = await asyncio.to_thread(runner.study_status, self.store_dir, record.id)
        except store.StudyNotFound:
            outcome, error = Status.FAILED, "the study's data are missing from the store"
        else:
            if status.complete:
                outcome, error, at = Status(status.status), status.error, status.finished_at or at
            elif status.summarised:  # its summary ran, its outcome was never persisted (the API died)
                summary = await asyncio.to_thread(runner.read_summary, self.store_dir, record.id)
                outcome, error = lifecycle.outcome_of(summary)
            else:
                alive = await self._graph_alive(record.id)
        self._states[record.id] = record.state()
        if status is not None:  # what the store holds now, before the study is resumed or reported
            started = status.started_at if status.design_complete else None
            await self._apply(record.id, Progressed(status.done, status.total or record.total, started))
        await self._apply(record.id, Recovered(at, outcome, error, graph_alive=alive))

    async def _graph_alive(self, study_id: str) -> bool:
        """Whether the summary task of the study's last submission is still on the cluster."""
        attrs = await asyncio.to_thread(store.read_attrs, store.study_path(self.store_dir, study_id))
        token = attrs.get("run_token")
        if not token:
            return False
        key = graph.summary_key(token)
        try:
            states = await asyncio.wait_for(self.client.scheduler.get_task_status(keys=[key]), 10)
        except (OSError, TimeoutError):
            return False
        return states.get(key) not in (None, "released", "forgotten", "erred")

    # ------------------------------------------------------------------ the machine
    async def _apply(self, study_id: str, event: lifecycle.Event) -> StudyState:
        """Feed one event to the study's state machine and carry out its instructions (serialised
        per study)."""
        async with self._locks[study_id]:
            state = self._states.get(study_id)
            if state is None:
                record = await asyncio.to_thread(self.registry.get, study_id)
                if record is None:
                    raise StudyUnknown(study_id)
                state = record.state()
            new, instructions = lifecycle.transition(state, event)
            if new.active:
                self._states[study_id] = new
            else:
                self._states.pop(study_id, None)
            for instruction in instructions:
                await self._execute(instruction)
        return new

    async def _execute(self, instruction: Instruction) -> None:
        if isinstance(instruction, Persist):
            try:
                await asyncio.to_thread(self.registry.save_state, instruction.state)
                self._unsaved.pop(instruction.state.study_id, None)
            except StoreUnavailable as error:
                # the study goes on; its state is answered from memory and written when the store allows
                self._unsaved[instruction.state.study_id] = instruction.state
                self.store_health.report(error.reason)
                log.warning("study %s: state not written (%s); kept in memory", instruction.state.study_id,
                            error.reason)
            try:  # the store's root attributes carry the same state, for the CLI and xarray readers
                await asyncio.to_thread(self._persist_in_store, instruction.state)
            except OSError as error:
                self.store_health.report(str(error))
                log.warning("study %s: state not written to its store (%s)", instruction.state.study_id, error)
        elif isinstance(instruction, Submit):
            self._spawn(self._submit(instruction.study_id))
        elif isinstance(instruction, Attach):
            self._spawn(self._attach(instruction.study_id))
        elif isinstance(instruction, SignalCancel):
            run = self._runs.get(instruction.study_id)
            if run is not None:
                await run.cancel()
        elif isinstance(instruction, Release):
            run = self._runs.pop(instruction.study_id, None)
            if run is not None:
                run.release()
            watcher = self._watchers.pop(instruction.study_id, None)
            if watcher is not None and watcher is not asyncio.current_task():
                watcher.cancel()
        elif isinstance(instruction, DeleteData):
            path = store.study_path(self.store_dir, instruction.study_id)
            await asyncio.to_thread(remove_tree, path)
        elif isinstance(instruction, DeleteRecord):
            await asyncio.to_thread(self.registry.delete, instruction.study_id)
            self._locks.pop(instruction.study_id, None)
            self._unsaved.pop(instruction.study_id, None)
            self._stages.pop(instruction.study_id, None)
        else:  # pragma: no cover - a new instruction type without its executor
            raise TypeError(f"no executor for {instruction!r}")

    def _persist_in_store(self, state: StudyState) -> None:
        """The same state in the study's root attributes (one status for the registry and the store)."""
        try:
            runner.persist_state(self.store_dir, state)
        except store.StudyNotFound:
            pass  # a row whose folder was never created (or was purged): the registry alone records it

    def _spawn(self, coroutine) -> None:
        task = asyncio.get_running_loop().create_task(coroutine)
        self._tasks.add(task)
        task.add_done_callback(self._tasks.discard)

    async def _submit(self, study_id: str) -> None:
        from distributed import fire_and_forget

        try:
            if await asyncio.to_thread(sweep.is_sweep, self.store_dir, study_id):
                await self._run_sweep(study_id)
                return
        except store.StudyNotFound as error:
            await self._apply(study_id, SubmitFailed(_describe(error), store.utc_now()))
            return
        try:
            run = await asyncio.to_thread(runner.submit, self.client, self.store_dir, study_id)
        except Exception as error:  # noqa: BLE001 - any failure to submit is the study's failure
            log.exception("study %s could not be submitted", study_id)
            await self._apply(study_id, SubmitFailed(_describe(error), store.utc_now()))
            return
        # the graph runs to its end even if this process dies; a restarted API attaches to it
        fire_and_forget(run.final)
        await self._follow(study_id, run)

    async def _run_sweep(self, study_id: str) -> None:
        """Run (or resume) a sweep's values one after another on this process's client
        (:func:`workers.sweep.run_async`), its progress and outcome fed to the sweep's machine."""
        handle = sweep.AsyncSweepRun(self.client, self.store_dir, study_id)
        try:
            await asyncio.to_thread(sweep.clear_cancel, self.store_dir, study_id)
        except Exception as error:  # noqa: BLE001 - a store that cannot be written: the sweep cannot start
            await self._apply(study_id, SubmitFailed(_describe(error), store.utc_now()))
            return
        self._runs[study_id] = handle
        state = await self._apply(study_id, Submitted())   # a cancellation asked meanwhile is signalled now
        if not state.active or study_id not in self._runs or self._closing:
            return

        written: list = [None]

        async def report(progress: sweep.SweepProgress) -> None:
            await self._apply(study_id, Progressed(progress.done, progress.total, progress.started_at))
            await self._set_stage(study_id, progress.stage, progress.message)
            if (progress.stage, progress.k) != written[0]:   # the sweep's root attributes too (CLI, xarray readers)
                written[0] = (progress.stage, progress.k)
                path = store.study_path(self.store_dir, study_id)
                await asyncio.to_thread(store.update_attrs, path, **runner.stage_attrs(progress.stage, progress.message))

        try:
            outcome, error, _ = await sweep.run_async(self.client, self.store_dir, study_id, handle, report=report,
                                                      interval=self.settings.progress_interval)
        except asyncio.CancelledError:
            raise
        except Exception as failure:  # noqa: BLE001 - a failure of the sweep's own work fails it; a lost scheduler does not
            if self._scheduler_lost(failure):
                await self._interrupt(study_id, failure)
                return
            log.exception("sweep %s failed", study_id)
            outcome, error = Status.FAILED, _describe(failure)
        await self._apply(study_id, Finished(outcome, store.utc_now(), error))
        await self._set_stage(study_id, "finished", str(outcome) + (f": {error}" if error else ""))

    async def _attach(self, study_id: str) -> None:
        """Follow a graph submitted by an earlier API process (found alive on the cluster)."""
        from distributed import Future

        try:
            path = store.study_path(self.store_dir, study_id)
            token = (await asyncio.to_thread(store.read_attrs, path))["run_token"]
            final = Future(graph.summary_key(token), self.client)
        except Exception as error:  # noqa: BLE001 - cannot follow it: resubmit the missing points
            log.warning("study %s: cannot attach to its graph (%s); resubmitting", study_id, _describe(error))
            await self._submit(study_id)
            return
        log.info("study %s: following the graph %s submitted before this process started", study_id, token)
        # the design's future too: until it ends the design task writes the root attributes (StudyRun.design_ended)
        design = Future(graph.design_key(token), self.client)
        await self._follow(study_id, graph.StudyRun(study_id, path, token, {"design": [design], "summary": [final]},
                                                    final, self.client))

    async def _follow(self, study_id: str, run) -> None:
        self._runs[study_id] = run
        await self._apply(study_id, Submitted())
        if study_id in self._runs and not self._closing:
            self._watchers[study_id] = asyncio.get_running_loop().create_task(self._watch(study_id, run))

    async def _watch(self, study_id: str, run) -> None:
        """Read progress from the store until the run's summary resolves, then report its outcome."""

        async def final():
            return await run.final

        outcome = asyncio.ensure_future(final())
        ended_polls = 0
        try:
            while True:
                done, _ = await asyncio.wait({outcome}, timeout=self.settings.progress_interval)
                # the summary waits for the design: once it resolved, the design has ended
                status = await self._report_progress(study_id, designed=run.design_ended or bool(done))
                if done:
                    break
                ended = status is not None and (status.summarised or status.status in TERMINAL_STORE)
                ended_polls = ended_polls + 1 if ended else 0
                if ended_polls >= STORE_ENDED_POLLS:
                    log.info("study %s: its store says %s; its summary future never resolved", study_id,
                             "summarised" if status.summarised else status.status)
                    outcome.cancel()
                    if status.summarised:
                        stored = await asyncio.to_thread(runner.read_summary, self.store_dir, study_id)
                        await self._apply(study_id, lifecycle.Summarised(stored, store.utc_now()))
                    else:
                        await self._apply(study_id, Finished(Status(status.status), store.utc_now(), status.error))
                    return
            try:
                summary = outcome.result()
            except Exception as error:  # noqa: BLE001 - a task error fails the study; a lost scheduler does not
                if self._scheduler_lost(error):
                    await self._interrupt(study_id, error)
                    return
                message = _describe(error)
                await self._apply(study_id, Finished(Status.FAILED, store.utc_now(), message))
                return
            await self._apply(study_id, lifecycle.Summarised(summary, store.utc_now()))
        except asyncio.CancelledError:
            outcome.cancel()
            raise
        finally:
            if self._watchers.get(study_id) is asyncio.current_task():
                self._watchers.pop(study_id, None)

    # ------------------------------------------------------------------ a lost scheduler
    def _scheduler_lost(self, error: BaseException) -> bool:
        """Whether a run ended because the connection to the scheduler went, not because of its tasks."""
        text = str(error).lower()
        if "scheduler-connection-lost" in text or "lost the connection to the scheduler" in text:
            return True
        if getattr(self.client, "status", "running") != "running":
            return True
        return type(error).__name__ in ("CommClosedError", "ClosedClientError", "StreamClosedError")

    async def _interrupt(self, study_id: str, error: BaseException) -> None:
        """The study's graph went with the scheduler: keep the study active, say so, and resubmit its
        missing points once a scheduler answers again (``_reconnect``)."""
        log.warning("study %s interrupted: the scheduler connection was lost (%s); it resumes when a scheduler "
                    "answers", study_id, type(error).__name__)
        run = self._runs.pop(study_id, None)
        if run is not None:
            try:
                run.release()
            except Exception:  # noqa: BLE001 - the client is gone with its futures
                pass
        self._interrupted.add(study_id)
        await self._set_stage(study_id, "interrupted", f"the connection to the Dask scheduler was lost at "
                              f"{store.utc_now()}; the study resumes by itself when a scheduler answers")
        if self._reconnecting is None or self._reconnecting.done():
            self._reconnecting = asyncio.get_running_loop().create_task(self._reconnect())
            self._tasks.add(self._reconnecting)
            self._reconnecting.add_done_callback(self._tasks.discard)

    async def _scheduler_answers(self) -> bool:
        """Whether a scheduler answers now: the client's own reconnection, or a new client to the address."""
        status = getattr(self.client, "status", "running")
        if status == "running":
            try:
                await self.cluster_info(timeout=5)
                return True
            except Exception:  # noqa: BLE001
                return False
        if status == "connecting":
            return False
        from distributed import Client

        address = self.settings.scheduler or self._scheduler_address
        if not address:
            return False
        try:
            client = await Client(address, asynchronous=True, timeout="5s", set_as_default=False)
        except Exception:  # noqa: BLE001 - not yet
            return False
        old, self.client = self.client, client
        self._old_clients.append(old)
        log.info("connected to the Dask scheduler again (%s)", address)
        return True

    async def _reconnect(self) -> None:
        """Wait for a scheduler, then take up every interrupted study (missing points only)."""
        while self._interrupted and not self._closing:
            await asyncio.sleep(1.0)
            if not await self._scheduler_answers():
                continue
            for study_id in sorted(self._interrupted):
                self._interrupted.discard(study_id)
                record = await asyncio.to_thread(self.registry.get, study_id)
                if record is None or record.status not in lifecycle.ACTIVE:
                    continue
                await self._set_stage(study_id, "resuming", "a scheduler answers again; its missing points are "
                                                            "submitted")
                await self._recover(self._current(record))

    async def _report_progress(self, study_id: str, designed: bool):
        """Feed the store's progress to the machine; return the store's status (None if unreadable).

        ``designed``: the run's design task has ended (:attr:`workers.graph.StudyRun.design_ended`).
        Until then its start is not fed (no ``running`` is persisted) and no stage is recorded: the
        design task writes the root attributes itself, and its last write (the re-consolidation)
        would put back what it read before ours, so the store would keep ``queued`` while the
        registry says ``running``."""
        try:
            status = await asyncio.to_thread(runner.study_status, self.store_dir, study_id)
        except Exception:  # noqa: BLE001 - progress is best effort; the outcome is not
            log.warning("progress of %s unreadable", study_id, exc_info=True)
            return None
        state = self._states.get(study_id)
        total = status.total or (state.total if state else 0)
        started = status.started_at if status.design_complete and designed else None
        await self._apply(study_id, Progressed(status.done, total, started))
        await self._set_stage(study_id, *describe_stage(status))
        if not designed:
            return status
        try:  # the stage and its message in the root attributes, for every reader of the store
            await asyncio.to_thread(runner.record_stage, self.store_dir, study_id, status)
        except Exception:  # noqa: BLE001 - best effort, like the progress itself
            log.warning("stage of %s not recorded", study_id, exc_info=True)
        return status

    async def _set_stage(self, study_id: str, stage: str | None, message: str | None) -> None:
        """Remember (and write, best effort) what a study is doing now."""
        if self._stages.get(study_id) == (stage, message):
            return
        self._stages[study_id] = (stage, message)
        try:
            await asyncio.to_thread(self.registry.set_stage, study_id, stage, message)
        except StoreUnavailable:
            pass   # answered from memory meanwhile

    async def explain_queue(self, record: StudyRecord) -> StudyRecord:
        """A queued study's record with the reason it waits (workers, studies ahead of it)."""
        if record.status != Status.QUEUED:
            return record
        try:
            _, workers = await self.cluster_info(timeout=2)
        except Exception:  # noqa: BLE001 - no scheduler: that is the reason
            return replace(record, stage="queued", message="waiting for a Dask scheduler to be reachable")
        if workers == 0:
            return replace(record, stage="queued", message="waiting: no worker is connected to the scheduler")
        ahead = [r for r in (await asyncio.to_thread(self.registry.active)) if r.id != record.id and
                 r.created_at <= record.created_at]
        if ahead:
            return replace(record, stage="queued", message=f"waiting for {len(ahead)} earlier "
                           f"{'study' if len(ahead) == 1 else 'studies'} on {workers} "
                           f"{'worker' if workers == 1 else 'workers'}")
        return record

    async def render_plot(self, study_id: str, name: str) -> bytes:
        """A plot's PNG, drawn in the plot processes (or a thread without them)."""
        from service.plots import render_stored

        if self.plot_pool is None:
            return await asyncio.to_thread(render_stored, str(self.store_dir), study_id, name)
        return await asyncio.get_running_loop().run_in_executor(self.plot_pool, render_stored, str(self.store_dir),
                                                                study_id, name)

    async def cluster_info(self, timeout: float = 5.0) -> tuple[str, int]:
        """(scheduler address, workers connected); raises ``OSError`` or ``TimeoutError`` if it does not answer."""
        identity = await asyncio.wait_for(self.client.scheduler.identity(n_workers=0), timeout)
        return identity.get("address", str(self.client.scheduler.address)), int(identity.get("n_workers", 0))

    async def count_active(self) -> int:
        return await asyncio.to_thread(self.registry.count_active)

    # ------------------------------------------------------------------ requests
    async def create(self, data: Any) -> StudyRecord:
        """Validate a spec, check the limits and the cost estimate, register and submit the study.

        Cheap checks first: the store and the scheduler can take a study, the spec validates, its
        limits and its estimated cost (no model built), the number of active studies; then the model
        check in a process of its own (bounded memory), never in the API process.

        Raises
        ------
        SpecRejected
            The spec is invalid or over a limit; nothing is created.
        TooManyStudies
            ``max_active_studies`` are active (429).
        ServiceUnavailable
            The store cannot be written or no scheduler answers (503); nothing is created.
        """
        problem = await asyncio.to_thread(self.store_health.problem)
        if problem is not None:
            raise ServiceUnavailable(f"{problem}; no study can be submitted until it is fixed")
        try:
            spec = await asyncio.to_thread(validate_spec, data)
        except SpecError as error:
            raise SpecRejected([Problem(p.path, p.message) for p in error.problems]) from None
        except Exception as error:  # noqa: BLE001 - a validator that crashes still means a spec we cannot take
            log.exception("spec validation crashed")
            raise SpecRejected([Problem("", f"the spec could not be checked: {_describe(error)}")]) from None
        try:
            over = await asyncio.to_thread(check_limits, spec, self.settings)   # a sweep validates each value
        except (ArithmeticError, ValueError) as error:   # sizes no limit can state (never a 500)
            raise SpecRejected([Problem("", f"the spec's sizes cannot be checked against the limits: "
                                            f"{_describe(error)}")], "the spec is over a limit") from None
        if over:
            raise SpecRejected([Problem(p.path, p.message, p.limit, p.estimate) for p in over],
                               "the spec is over a limit")
        free = self.store_health.free_bytes
        needed = (await asyncio.to_thread(estimate_cost, spec)).store_bytes
        if free is not None and needed > free - self.settings.min_free_bytes:
            raise ServiceUnavailable(f"the study would store about {needed / 2**20:,.0f} MiB and the store's disk "
                                     f"has {free / 2**20:,.0f} MiB free (min_free_bytes = "
                                     f"{self.settings.min_free_bytes / 2**20:,.0f} MiB are kept)")
        self._refuse_if_full(await asyncio.to_thread(self.registry.count_active))  # before the costlier check
        await self.require_scheduler()
        async with self._checks:  # builds the model once (no simulation) to find clashing responses
            problems = await self._model_check(spec)
        if problems:
            raise SpecRejected([Problem(p.path, p.message) for p in problems])
        async with self._admission:
            self._refuse_if_full(await asyncio.to_thread(self.registry.count_active))
            return await self._register(spec)

    async def require_scheduler(self) -> None:
        """Raise :class:`ServiceUnavailable` unless the scheduler answers (a study accepted now would fail)."""
        if getattr(self.client, "status", "running") not in ("running", "connecting", "newly-created"):
            raise ServiceUnavailable("no Dask scheduler is connected; studies are taken again once one is")
        try:
            await self.cluster_info(timeout=5)
        except (OSError, TimeoutError) as error:
            raise ServiceUnavailable(f"the Dask scheduler does not answer ({type(error).__name__}); studies are "
                                     "taken again once it does") from None
        except Exception as error:  # noqa: BLE001 - a closed client, a lost connection
            raise ServiceUnavailable(f"the Dask scheduler is not reachable ({_describe(error)})") from None

    def _start_check_pool(self) -> None:
        """The process that checks specs against the model, started (and warmed up) ahead of the first spec."""
        self._check_pool = ProcessPoolExecutor(1, mp_context=multiprocessing.get_context("spawn"),
                                               initializer=_limit_memory, initargs=(self.settings.check_memory,))
        self._check_pool.submit(_warm_check)

    def _stop_check_pool(self) -> None:
        pool, self._check_pool = self._check_pool, None
        close_pool(pool)

    async def _model_check(self, spec: StudySpec) -> list:
        """Problems only the built model can find, from a process of its own with bounded memory."""
        loop = asyncio.get_running_loop()
        try:
            if self._check_pool is None:
                self._start_check_pool()
            return await asyncio.wait_for(loop.run_in_executor(self._check_pool, runner.check_spec, spec),
                                          self.settings.check_timeout)
        except TimeoutError:
            raise ServiceUnavailable(f"the model check did not finish within check_timeout = "
                                     f"{self.settings.check_timeout:g} s (the machine is busy); retry") from None
        except SpecError as error:
            return error.problems
        except (MemoryError, BrokenProcessPool) as error:
            if isinstance(error, BrokenProcessPool):
                self._check_pool = None    # the process died: a new one for the next check
            return [Problem("track", f"the model does not fit in check_memory = {self.settings.check_memory / 2**20:,.0f}"
                                     " MiB; make the track shorter")]
        except Exception as error:  # noqa: BLE001 - the model cannot be built from this spec
            log.warning("model check failed: %s", _describe(error))
            return [Problem("", f"the model cannot be built from the spec: {_describe(error)}")]

    def _refuse_if_full(self, active: int) -> None:
        if active >= self.settings.max_active_studies:
            raise TooManyStudies([Problem("", f"{active} studies are queued or running, the limit max_active_studies = "
                                              f"{self.settings.max_active_studies}; retry when one has finished",
                                          "max_active_studies")], "too many active studies")

    async def _register(self, spec: StudySpec) -> StudyRecord:
        study_id = store.new_study_id(spec.name)
        total = await asyncio.to_thread(sweep_simulations, spec)
        state, instructions = lifecycle.new_study(study_id, store.utc_now(), total=total)
        record = StudyRecord(study_id, spec.name, spec.analysis, state.status, False, 0, state.total,
                             state.created_at, None, None, None, stage="queued",
                             message="submitted; waiting for the scheduler to start its first task")
        # the row first: a crash before the folder exists leaves a row that the restart reports failed
        await asyncio.to_thread(self.registry.insert, record)
        try:
            await asyncio.to_thread(runner.create_study, spec, self.store_dir, study_id=study_id)
        except Exception as error:  # noqa: BLE001 - nothing is created: row and folder go
            log.warning("study %s could not be created: %s", study_id, _describe(error))
            await asyncio.to_thread(remove_tree, store.study_path(self.store_dir, study_id))
            try:
                await asyncio.to_thread(self.registry.delete, study_id)
            except StoreUnavailable:
                pass   # the registry cannot be written either: the restart reports the row failed
            reason = store_failure(error)
            if reason is not None:
                self.store_health.report(reason)
                raise ServiceUnavailable(f"{reason}; the study was not created") from None
            raise SpecRejected([Problem("", f"the study could not be created from this spec: {_describe(error)}")]) \
                from None
        self._states[study_id] = state
        self._stages[study_id] = (record.stage, record.message)
        async with self._locks[study_id]:
            for instruction in instructions:
                await self._execute(instruction)
        return record

    def _current(self, record: StudyRecord) -> StudyRecord:
        """The row with what this process knows better: a state the store could not take, the stage."""
        state = self._unsaved.get(record.id)
        if state is not None:
            record = replace(record, status=state.status, cancel_requested=state.cancel_requested, done=state.done,
                             total=state.total, started_at=state.started_at, finished_at=state.finished_at,
                             error=state.error)
        stage = self._stages.get(record.id)
        if stage is not None:
            record = replace(record, stage=stage[0], message=stage[1])
        return record

    async def get(self, study_id: str) -> StudyRecord:
        """The registry row of a study (raises :class:`StudyUnknown`)."""
        try:
            store.study_path(self.store_dir, study_id)
        except store.StudyNotFound:
            raise StudyUnknown(study_id) from None
        record = await asyncio.to_thread(self.registry.get, study_id)
        if record is None:
            raise StudyUnknown(study_id)
        return self._current(record)

    async def list(self, status: list[Status] | None = None, limit: int | None = None,
                   offset: int = 0) -> tuple[list[StudyRecord], int]:
        """A page of rows newest first, and how many rows the filter selects in all."""
        records, total = await asyncio.gather(asyncio.to_thread(self.registry.list, status, limit, offset),
                                              asyncio.to_thread(self.registry.count, status))
        return [self._current(r) for r in records], total

    async def resume(self, study_id: str) -> StudyRecord:
        """Run the missing points and stages of a failed or cancelled study again (its stored points
        are kept); 409 (``InvalidTransition``) for an active or completed study."""
        record = await self.get(study_id)
        if record.status in lifecycle.ACTIVE:
            raise lifecycle.InvalidTransition(record.state(), lifecycle.Event(),
                                              f"study {study_id} is {record.status}: nothing to resume")
        if record.status == Status.COMPLETED:
            raise lifecycle.InvalidTransition(record.state(), lifecycle.Event(),
                                              f"study {study_id} is completed: nothing to resume")
        problem = await asyncio.to_thread(self.store_health.problem)
        if problem is not None:
            raise ServiceUnavailable(f"{problem}; the study cannot be resumed until it is fixed")
        try:
            await asyncio.to_thread(store.existing_study_path, self.store_dir, study_id)
        except store.StudyNotFound:
            raise lifecycle.InvalidTransition(record.state(), lifecycle.Event(),
                                              f"study {study_id} has no data in the store: it cannot be resumed") \
                from None
        self._refuse_if_full(await asyncio.to_thread(self.registry.count_active))
        await self.require_scheduler()
        async with self._locks[study_id]:
            # a study taken up again starts as a new one does (queued, submitting), keeping its points
            state, instructions = lifecycle.new_study(study_id, record.created_at, total=record.total)
            state = replace(state, done=record.done, started_at=record.started_at)
            self._states[study_id] = state
            self._stages[study_id] = ("queued", "resumed; waiting for the scheduler to start its missing points")
            for instruction in instructions:
                if isinstance(instruction, Persist):
                    instruction = Persist(state)
                elif isinstance(instruction, Submit):
                    instruction = Submit(study_id, resume=True)
                await self._execute(instruction)
        return await self.get(study_id)

    async def cancel(self, study_id: str) -> StudyRecord:
        """Ask a queued or running study to stop (raises ``InvalidTransition`` if it has ended)."""
        await self.get(study_id)
        await self._apply(study_id, CancelRequested(store.utc_now()))
        return await self.get(study_id)

    async def purge(self, study_id: str) -> None:
        """Remove a finished or cancelled study's data and its row (``InvalidTransition`` if active)."""
        await self.get(study_id)
        await self._apply(study_id, PurgeRequested())
