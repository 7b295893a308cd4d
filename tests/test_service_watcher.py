"""The REST service's watcher of an ordinary study and the study's design task both write its root
attributes: the watcher (``StudyService._watch``) persists ``running`` once the store says the design
is complete, and the design task's last write, the re-consolidation of ``store.update_attrs``,
writes back the root attributes it read before. A watcher's write in that window was lost (the
store kept ``queued`` while the registry said ``running``). The interleaving is forced here with
a hook inside the design's consolidation (no sleep), on a real store, a real registry and the
real watcher loop; only the Dask futures are stand-ins.
"""

import asyncio
import threading
from concurrent.futures import ThreadPoolExecutor

import pytest
from zarr.core.group import AsyncGroup

from service.adapter import StudyService
from service.lifecycle import Graph, Status, StudyState
from service.registry import Registry, StudyRecord
from service.settings import Settings
from workers import graph, runner, store

HOOK_TIMEOUT = 120   # seconds: a wait that ends early on every correct run; only a broken one waits this long


class TaskFuture:
    """What a :class:`~workers.graph.StudyRun` needs of a Dask future (``done``, ``release``)."""

    def __init__(self, future):
        self.future = future

    def done(self) -> bool:
        return self.future.done()

    def release(self) -> None:
        pass


@pytest.fixture
def paused_design(monkeypatch):
    """Pause the design task's consolidation after it read the root attributes and the templates,
    before it writes them back: ``paused`` is set then; it goes on when ``resume`` is set."""
    paused, resume, fired = threading.Event(), threading.Event(), []
    original = AsyncGroup._save_metadata

    async def save_metadata(self, ensure_parents=False):
        consolidated = self.metadata.consolidated_metadata
        if not fired and self.attrs.get("design_complete") and consolidated is not None and \
                "points" in consolidated.metadata:   # the consolidation that carries the design's templates
            fired.append(True)
            paused.set()
            # zarr's I/O loop stays free meanwhile: the watcher reads and writes the store
            await asyncio.to_thread(resume.wait, HOOK_TIMEOUT)
        await original(self, ensure_parents=ensure_parents)

    monkeypatch.setattr(AsyncGroup, "_save_metadata", save_metadata)
    return paused, resume


def test_the_watcher_does_not_write_the_root_attributes_while_the_design_task_still_writes_them(
        tmp_path, small_study, paused_design):
    paused, resume = paused_design
    study_id = runner.create_study(small_study(), tmp_path)
    path = store.study_path(tmp_path, study_id)
    registry = Registry(tmp_path / "registry.sqlite3")
    created = store.read_attrs(path)["created_at"]
    registry.insert(StudyRecord(study_id, "small", "deterministic", Status.QUEUED, False, 0, 1, created, None, None,
                                None))
    ctx, _ = graph.plan_study(path, "token")

    async def scenario():
        service = StudyService(Settings(store=tmp_path, progress_interval=0.01), None, registry)
        service._states[study_id] = StudyState(study_id, Status.QUEUED, Graph.SUBMITTING, total=1, created_at=created)
        polls: asyncio.Queue = asyncio.Queue()
        report_progress = service._report_progress

        async def watched(study_id, designed):
            status = await report_progress(study_id, designed)
            await polls.put((designed, status.design_complete))
            return status

        service._report_progress = watched
        with ThreadPoolExecutor(1) as pool:
            design = pool.submit(graph.design_task, ctx)
            assert await asyncio.to_thread(paused.wait, HOOK_TIMEOUT), "the design's consolidation was not reached"
            final = asyncio.get_running_loop().create_future()
            run = graph.StudyRun(study_id, path, "token", {"design": [TaskFuture(design)]}, final, None)
            await service._follow(study_id, run)
            # a poll in the window: the store already says the design is complete, its task has not ended
            assert await polls.get() == (False, True)
            resume.set()
            await asyncio.to_thread(design.result, HOOK_TIMEOUT)
        while (await polls.get())[0] is not True:     # a poll that began once the design had ended
            pass
        row = registry.get(study_id)
        await service.stop()
        return row

    row = asyncio.run(scenario())
    attrs = store.read_attrs(path)
    assert row.status == Status.RUNNING and row.started_at
    # one status in the registry and in the store: the watcher's write was not lost to the design's
    assert (attrs["status"], attrs["started_at"]) == ("running", row.started_at)
    assert attrs["design_complete"] is True and attrs["stage"] == "simulate"
