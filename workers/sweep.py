"""Sweeps: one study run once per value of one scalar field of the simulation spec (a number, or a
string such as the irregularity class).

Layout (``docs/pipeline.md`` §14, sweeps): the study's own root ``<id>.zarr`` holds the spec (with
its ``sweep``) and the lifecycle of the whole sweep; each value ``k`` is an ordinary study root
``<id>.zarr/sweep_values/value<k>-<stamp>-<hex>.zarr`` (the folder has no ``zarr.json``, so zarr
and xarray never walk into the children from the parent), so every store function, the graph, resume
and every stage work on it unchanged. The children run one after another, each by the ordinary
runner; a resumed sweep skips the completed children and resumes the partial one. Once every child
ended, the ``sweep`` group gathers each value's key figures along the ``sweep`` dimension.

Two runners share the children and their lifecycle (:class:`runner.Driver` per child): :func:`run`,
blocking (the CLI, the notebook API, on a synchronous client or in this process), and
:func:`run_async`, on the REST service's asynchronous client from its event loop. Once the values
ran, the ``sweep`` group and, for zone selectors, the ``sweep/zones/<n>`` groups (each value's
envelope along x) are written.

Cancellation: :func:`request_cancel` leaves a ``cancel`` file in the children's folder (seen between
children, by any process) and sets the running child's Dask cancel event (seen inside it).
"""

from __future__ import annotations

import asyncio
import dataclasses
import json
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np
import xarray as xr

from workers import graph, labels, lifecycle, runner, store
from workers.location import store_location
from workers.study_spec import StudySpec, response_units, sweep_field_units, validate_spec

#: The folder of a sweep's child studies, inside the parent's root.
CHILDREN = "sweep_values"
_CANCEL_FILE = "cancel"


def children_dir(path: Path) -> Path:
    """``<id>.zarr/sweep_values``: the store folder of a sweep's child studies."""
    return store_location(path) / CHILDREN


def child_id(study_id: str, k: int) -> str:
    """The id of value ``k``'s child study (``value<k>-`` and the parent's stamp and suffix)."""
    return f"value{k}-" + "-".join(study_id.rsplit("-", 3)[-3:])


def sweep_responses(spec: StudySpec) -> list[str]:
    """The responses of the ``sweep`` group (and of the ``sweep-K`` plots): as written, without the
    zone selectors (each zone's envelope is its own group ``sweep/zones/<n>``)."""
    return [r for r in spec.written_responses if spec.zone_of(r) is None]


def sweep_of(spec: StudySpec) -> tuple[str, list[Any]]:
    """(field path, values) of a sweep spec (numbers, or strings for a string field)."""
    (field, values), = spec.sweep.items()
    return field, list(values)


def create_children(store_dir: str | Path, study_id: str) -> list[str]:
    """Create the child study of every value not created yet (idempotent); their ids in value order."""
    path = store.existing_study_path(store_dir, study_id)
    spec = runner.read_spec(store_dir, study_id)
    ids = []
    for k, child in enumerate(spec.sweep_children()):
        ids.append(child_id(study_id, k))
        if not (children_dir(path) / f"{ids[-1]}.zarr" / "zarr.json").is_file():
            runner.create_study(child, children_dir(path), study_id=ids[-1])
    return ids


def children(store_dir: str | Path, study_id: str) -> list[dict[str, Any]]:
    """Each value of a sweep: ``k``, ``value``, ``id``, ``status`` (``queued`` before it exists) and,
    once created, its progress (:meth:`runner.StudyStatus.as_dict` without the store path)."""
    path = store.existing_study_path(store_dir, study_id)
    spec = runner.read_spec(store_dir, study_id)
    field, values = sweep_of(spec)
    out = []
    for k, value in enumerate(values):
        entry: dict[str, Any] = {"k": k, "value": value, "field": field, "id": child_id(study_id, k),
                                 "status": "queued"}
        try:
            status = runner.study_status(children_dir(path), entry["id"])
        except store.StudyNotFound:
            out.append(entry)
            continue
        entry.update(status=status.status, complete=status.complete, progress={"done": status.done,
                                                                              "total": status.total},
                     error=status.error, stage=status.stage)
        out.append(entry)
    return out


def request_cancel(store_dir: str | Path, study_id: str, client=None) -> None:
    """Ask a running sweep to stop: no further value starts; the running one's graph is told to stop
    (``client``: a synchronous Dask client, for the cancel event of the child that runs on it)."""
    path = store.existing_study_path(store_dir, study_id)
    children_dir(path).mkdir(exist_ok=True)
    (children_dir(path) / _CANCEL_FILE).write_text(store.utc_now())
    if client is None:
        return
    for entry in children(store_dir, study_id):
        if entry["status"] in ("queued", "running") and "complete" in entry:
            runner.cancel(client, children_dir(path), entry["id"])


def _cancel_requested(path: Path) -> bool:
    return (children_dir(path) / _CANCEL_FILE).is_file()


def _run_child_locally(children_store: Path, study_id: str) -> dict[str, Any]:
    """Run (or resume) one child study in this process, without Dask."""
    driver = runner.Driver(children_store, study_id)
    driver.begin()
    driver.apply(lifecycle.Submitted())
    path = store.existing_study_path(children_store, study_id)
    return driver.finish(graph.run_locally(path))


def value_label(field: str, value: float | str, k: int, n: int) -> str:
    """``value 2 of 4 (speed_kmh = 300 km/h)``: how the progress names a sweep value."""
    units = sweep_field_units(field, [value])
    shown = value if isinstance(value, str) else f"{value:g}"
    return f"value {k + 1} of {n} ({field} = {shown}" + (f" {units})" if units not in ("1", "") else ")")


def _prefixed(progress: Callable[[runner.Progress], None], label: str) -> Callable[[runner.Progress], None]:
    """The CLI's progress of one value: its stages named with the value (``finished`` says the value
    ended, not the sweep)."""

    def report(p: runner.Progress) -> None:
        stage = "value" if p.stage == "finished" else p.stage
        progress(dataclasses.replace(p, stage=stage, message=f"{label}: {p.message}"))

    return report


def _write_summary(store_dir: str | Path, study_id: str) -> dict[str, Any]:
    """Gather the ``sweep`` group and write the sweep's summary attribute; return the summary."""
    gathered = gather(store_dir, study_id)
    summary = {"sweep": gathered, "points": {}, "run_token": ""}
    store.update_attrs(store.existing_study_path(store_dir, study_id),
                       summary=json.dumps(summary, allow_nan=False, default=str))
    return summary


def run(store_dir: str | Path, study_id: str, *, client=None,
        progress: Callable[[dict[str, Any]], None] | None = None,
        on_persist: Callable[[lifecycle.StudyState], None] | None = None,
        point_progress: Callable[[runner.Progress], None] | None = None) -> dict[str, Any]:
    """Run (or resume) a stored sweep to the end; return its summary (with ``status`` and ``error``).

    ``client``: a synchronous Dask client to run each child on (None: each child in this process,
    task by task). ``progress(entry)`` is called after each value ended (the :func:`children` entry);
    ``point_progress`` is passed to each value's :func:`runner.wait` (its messages name the value).
    A completed child is not run again; the first child that ends cancelled or failed (or a
    :func:`request_cancel`) stops the sweep with that outcome; the ``sweep`` group is written from the
    children there are. The sweep's own state says ``running`` from here to its end (``started_at``:
    now, or its first value's start in an earlier run), and counts the points of every value
    (:func:`stored_progress`).
    """
    path = store.existing_study_path(store_dir, study_id)
    (children_dir(path) / _CANCEL_FILE).unlink(missing_ok=True)
    driver = runner.Driver(store_dir, study_id, on_persist, points=lambda: stored_progress(store_dir, study_id))
    driver.begin()
    driver.apply(lifecycle.Submitted(), stage="simulate", message="running the sweep's values one after another")
    ids = create_children(store_dir, study_id)
    done, total, started_at = stored_progress(store_dir, study_id)
    driver.apply(lifecycle.Progressed(done, total, started_at or store.utc_now()))     # running from here
    outcome, error = lifecycle.Status.COMPLETED, None
    try:
        for k, child in enumerate(ids):
            status = runner.study_status(children_dir(path), child)
            if not (status.status == "completed" and status.complete):
                if _cancel_requested(path):
                    outcome, error = lifecycle.Status.CANCELLED, "cancelled"
                    break
                if client is None:
                    summary = _run_child_locally(children_dir(path), child)
                else:
                    field, values = sweep_of(runner.read_spec(store_dir, study_id))
                    label = value_label(field, values[k], k, len(values))
                    summary = runner.resume(child, children_dir(path), client=client, progress=None if
                                            point_progress is None else _prefixed(point_progress, label)).summary
                driver.catch_up()
                if summary["status"] != "completed":
                    outcome = lifecycle.Status(summary["status"])
                    error = f"sweep value {k}: {summary.get('error') or summary['status']}"
                    break
            if progress is not None:
                progress(children(store_dir, study_id)[k])
    except KeyboardInterrupt:
        runner._record_end(driver, lifecycle.Status.CANCELLED, "interrupted")
        raise
    except Exception as failure:
        runner._record_end(driver, lifecycle.Status.FAILED, runner.describe_error(failure))
        raise
    summary = _write_summary(store_dir, study_id)
    if outcome != lifecycle.Status.COMPLETED:
        driver.fail(outcome, error or str(outcome))
        return {**summary, "status": str(driver.state.status), "error": driver.state.error}
    return driver.finish(summary)


# --------------------------------------------------------------------------- on an event loop (the REST service)
@dataclasses.dataclass
class SweepProgress:
    """Where a sweep driven by :func:`run_async` is: the value running (``k``, None between values),
    values completed of ``n``, points done of ``total`` over every value, and the stage in words."""

    k: int | None
    n: int
    completed: int
    done: int
    total: int
    started_at: str | None
    stage: str
    message: str


class AsyncSweepRun:
    """The handle of a sweep driven by :func:`run_async`: what a cancellation signals and a release
    drops (the running value's :class:`~workers.graph.StudyRun`)."""

    def __init__(self, client, store_dir: str | Path, study_id: str):
        self.client, self.store_dir, self.study_id = client, store_dir, study_id
        self.child: graph.StudyRun | None = None

    async def cancel(self) -> None:
        """No further value starts (the ``cancel`` file), the running value's tasks are told to stop."""
        await asyncio.to_thread(request_cancel, self.store_dir, self.study_id)
        if self.child is not None:
            await self.child.cancel()

    def release(self) -> None:
        if self.child is not None:
            self.child.release()


def _value_totals(spec: StudySpec) -> list[int]:
    """Simulations of each value (its child spec's), the total before its design has run."""
    return [validate_spec(child).n_simulations for child in spec.sweep_children()]


def clear_cancel(store_dir: str | Path, study_id: str) -> None:
    """Forget a cancellation of an earlier run (before a run starts: a cancellation asked after this
    is seen)."""
    (children_dir(store.existing_study_path(store_dir, study_id)) / _CANCEL_FILE).unlink(missing_ok=True)


def _start(store_dir: str | Path, study_id: str) -> tuple[Path, list[str], list[int], str, list]:
    path = store.existing_study_path(store_dir, study_id)
    spec = runner.read_spec(store_dir, study_id)
    field, values = sweep_of(spec)
    return path, create_children(store_dir, study_id), _value_totals(spec), field, values


def _points(status: runner.StudyStatus, planned: int) -> tuple[int, int]:
    return status.done, status.total or planned


async def run_async(client, store_dir: str | Path, study_id: str, handle: AsyncSweepRun, *,
                    report: Callable[[SweepProgress], Any], interval: float = 1.0
                    ) -> tuple[lifecycle.Status, str | None, dict[str, Any]]:
    """Run (or resume) a stored sweep on an *asynchronous* Dask client, from an event loop.

    The REST service's counterpart of :func:`run`: the values run one after another, each as an
    ordinary submission of its child study (:func:`runner.submit`, only its pending points and
    unfinished stages); a completed value is skipped. Each child's lifecycle is driven by a
    :class:`runner.Driver` (the same machine as the CLI's, in the child's root attributes); the
    sweep's own state is the caller's to drive from what this returns and from ``report``
    (awaited with a :class:`SweepProgress` every ``interval`` seconds and at each value's start and
    end). Store I/O runs in threads; nothing here blocks the loop. ``handle.child`` is the running
    value's run, for :meth:`AsyncSweepRun.cancel`. A cancellation of an earlier run is the caller's
    to forget first (:func:`clear_cancel`).

    Returns
    -------
    (outcome, error, summary)
        ``completed`` when every value completed; else the first value's that did not (or
        ``cancelled`` when a cancellation was asked between values). The ``sweep`` group and the
        summary are written from the values there are.
    """
    path, ids, totals, field, values = await asyncio.to_thread(_start, store_dir, study_id)
    where = children_dir(path)
    n = len(ids)
    statuses = [await asyncio.to_thread(runner.study_status, where, child) for child in ids]
    points = [_points(s, totals[k]) for k, s in enumerate(statuses)]
    completed = {k for k, s in enumerate(statuses) if s.status == "completed" and s.complete}
    started_at = next((s.started_at for s in statuses if s.started_at and s.design_complete), None)

    async def tell(k: int | None, stage: str, message: str) -> None:
        done, total = sum(p[0] for p in points), sum(p[1] for p in points)
        await report(SweepProgress(k, n, len(completed), done, total, started_at, stage, message))

    outcome, error = lifecycle.Status.COMPLETED, None
    for k, child in enumerate(ids):
        if k in completed:
            continue
        if await asyncio.to_thread(_cancel_requested, path):
            outcome, error = lifecycle.Status.CANCELLED, "cancelled"
            break
        label = value_label(field, values[k], k, n)
        driver = await asyncio.to_thread(runner.Driver, where, child)
        await asyncio.to_thread(driver.begin, stage="design",
                                message="submitted: building the point set and the store's templates")
        await tell(k, "design", f"{label}: building the point set and the store's templates")
        run = await asyncio.to_thread(runner.submit, client, where, child)
        handle.child = run
        await asyncio.to_thread(driver.apply, lifecycle.Submitted())
        if await asyncio.to_thread(_cancel_requested, path):    # asked while it was being submitted
            await run.cancel()
        final = asyncio.ensure_future(_result(run.final))
        try:
            while True:
                finished, _ = await asyncio.wait({final}, timeout=interval)
                # the design task writes the root attributes until it ends: the driver writes them only after
                status = await asyncio.to_thread(_follow_child, driver, where, child, run.design_ended)
                points[k] = _points(status, totals[k])
                if started_at is None and status.design_complete and status.started_at:
                    started_at = status.started_at
                stage, message = _child_stage(status)
                await tell(k, stage, f"{label}: {message}")
                if finished:
                    break
            try:
                summary = final.result()
            except Exception as failure:  # noqa: BLE001 - a task's error fails the value (and the sweep)
                await asyncio.to_thread(driver.fail, lifecycle.Status.FAILED, runner.describe_error(failure))
                summary = {"status": "failed", "error": runner.describe_error(failure)}
            else:
                summary = await asyncio.to_thread(driver.finish, summary)
        finally:
            final.cancel()
            handle.child = None
            run.release()
        status = await asyncio.to_thread(runner.study_status, where, child)
        points[k] = _points(status, totals[k])
        if summary["status"] != "completed":
            outcome = lifecycle.Status(summary["status"])
            error = f"sweep value {k}: {summary.get('error') or summary['status']}"
            break
        completed.add(k)
        await tell(None, "simulate", f"{label}: completed")
    await tell(None, "summary", "gathering the values into the sweep group")
    summary = await asyncio.to_thread(_write_summary, store_dir, study_id)
    return outcome, error, summary


async def _result(future):
    return await future


def _follow_child(driver: runner.Driver, where: Path, child: str, designed: bool) -> runner.StudyStatus:
    """The running child's status; once its design task has ended (``designed``:
    :attr:`graph.StudyRun.design_ended`), its progress fed to its driver and its stage recorded (as
    the REST service's watcher does for an ordinary study)."""
    status = runner.study_status(where, child)
    if designed and status.design_complete:
        driver.catch_up()
        runner.record_stage(where, child, status)
    return status


def _child_stage(status: runner.StudyStatus) -> tuple[str, str]:
    """(stage, message) of a running child, from its store."""
    if not status.design_complete:
        return "design", "building the point set and the store's templates"
    if status.done < status.total:
        return "simulate", f"{status.done} of {status.total} points simulated"
    open_stages = {name: (d, n) for name, (d, n) in status.stages.items() if d < n}
    if open_stages:
        return "analysis", f"analysis: {runner.stage_names(open_stages)} " + ", ".join(
            f"{d}/{n}" for d, n in open_stages.values())
    return "summary", "writing its summary"


def stored_progress(store_dir: str | Path, study_id: str) -> tuple[int, int, str | None]:
    """(points simulated over every value, their total, when the first value's design started), read
    from the children's stores as :func:`run_async` counts them (a value's planned points until its
    design has run): the progress of a sweep the REST service did not run (its registry import)."""
    path = store.existing_study_path(store_dir, study_id)
    done = total = 0
    started_at = None
    for k, planned in enumerate(_value_totals(runner.read_spec(store_dir, study_id))):
        try:
            status = runner.study_status(children_dir(path), child_id(study_id, k))
        except store.StudyNotFound:
            total += planned
            continue
        value_done, value_total = _points(status, planned)
        done, total = done + value_done, total + value_total
        if started_at is None and status.design_complete and status.started_at:
            started_at = status.started_at
    return done, total, started_at


def value_statuses(store_dir: str | Path, study_id: str, spec: StudySpec | None = None) -> dict[str, Any]:
    """A sweep's progress per value read from the children's root attributes only (cheap: for every
    answer of ``GET /studies/{id}``): ``field``, ``units``, ``n``, ``completed``, ``running`` (the
    index of the value running, None if none) and ``statuses`` in value order. ``spec``: the sweep's,
    if the caller has read it already."""
    path = store.existing_study_path(store_dir, study_id)
    spec = spec if spec is not None else runner.read_spec(store_dir, study_id)
    field, values = sweep_of(spec)
    statuses, running = [], None
    for k in range(len(values)):
        child = children_dir(path) / f"{child_id(study_id, k)}.zarr"
        attrs = store.read_attrs(child) if (child / "zarr.json").is_file() else {}
        state = lifecycle.state_from_attrs(child_id(study_id, k), attrs)
        statuses.append(str(state.status))
        # the value a driver took up: active, and its stage moved on from "queued" (created, untouched)
        if running is None and state.active and str(attrs.get("stage") or "queued") != "queued":
            running = k
    return {"field": field, "units": sweep_field_units(field, values), "values": values, "n": len(values),
            "completed": statuses.count("completed"), "running": running, "statuses": statuses}


# --------------------------------------------------------------------------- the sweep group
def _peak_figures(children_store: Path, child: str, responses: list[str]) -> np.ndarray:
    """(n_responses, 5): peak mean (largest |mean|), its time, std, lower and upper there."""
    out = np.full((len(responses), 5), np.nan)
    for r, response in enumerate(responses):
        try:
            series = runner.read_response(children_store, child, response)
        except (runner.NotComputed, runner.UnknownResponse, KeyError):
            continue
        mean = np.asarray(series["mean"], dtype=float)
        if not np.isfinite(mean).any():
            continue
        i = int(np.argmax(np.where(np.isfinite(mean), np.abs(mean), -np.inf)))
        out[r] = (mean[i], series["time"][i], series["std"][i], series["lower"][i], series["upper"][i])
    return out


def gather(store_dir: str | Path, study_id: str) -> dict[str, Any]:
    """Write the ``sweep`` group from the children as they are; return its figures for the summary.

    Variables (``sweep``, ``response``): ``peak_mean``, ``peak_time``, ``std_at_peak``,
    ``lower_at_peak``, ``upper_at_peak``; (``sweep``, ``limit``) when the study has limits:
    ``exceedance_probability`` and its ``standard_error``. A value whose child has not completed
    reads NaN.
    """
    path = store.existing_study_path(store_dir, study_id)
    spec = runner.read_spec(store_dir, study_id)
    field, values = sweep_of(spec)
    units = sweep_field_units(field, values)
    entries = children(store_dir, study_id)
    responses = sweep_responses(spec)
    limit_names = sorted(spec.limit_settings()) if spec.limits else []
    peaks = np.full((len(values), len(responses), 5), np.nan)
    limits = np.full((len(values), len(limit_names), 2), np.nan)
    for k, entry in enumerate(entries):
        if entry["status"] != "completed":
            continue
        peaks[k] = _peak_figures(children_dir(path), entry["id"], responses)
        child_path = children_dir(path) / f"{entry['id']}.zarr"
        if limit_names and store.has_group(child_path, "limits"):
            stored = store.open_group(child_path, "limits")
            names = [str(v) for v in stored["limit"].values]
            for j, name in enumerate(limit_names):
                if name in names:
                    i = names.index(name)
                    limits[k, j] = (float(stored["exceedance_probability"].values[i]),
                                    float(stored["standard_error"].values[i]))
    response_units_list = [response_units(r) if ":" in r else "" for r in responses]
    dims = ("sweep", "response")
    per_response = {"units": "as the response's (response_units)"}
    data = {
        "peak_mean": (dims, peaks[..., 0], {**per_response, "long_name": "mean at the time of its largest |mean|"}),
        "peak_time": (dims, peaks[..., 1], {"units": "s", "long_name": "time of the largest |mean|"}),
        "std_at_peak": (dims, peaks[..., 2], {**per_response, "long_name": "standard deviation at the peak time"}),
        "lower_at_peak": (dims, peaks[..., 3], {**per_response, "long_name": "lower bound at the peak time"}),
        "upper_at_peak": (dims, peaks[..., 4], {**per_response, "long_name": "upper bound at the peak time"}),
    }
    coords: dict[str, Any] = {
        "sweep": ("sweep", _sweep_coordinate(values), {"units": units, "long_name": field}),
        "response": ("response", np.array(responses, dtype=object), {"units": "1", "long_name": "response as requested"}),
        "response_units": ("response", np.array(response_units_list, dtype=object),
                           {"units": "1", "long_name": "unit of the response"}),
        **_snapped_coordinates(children_dir(path), entries, responses),
    }
    if limit_names:
        data["exceedance_probability"] = (("sweep", "limit"), limits[..., 0], {
            "units": "1", "long_name": "probability that the passage maximum exceeds the limit"})
        data["standard_error"] = (("sweep", "limit"), limits[..., 1], {
            "units": "1", "long_name": "error estimate of the exceedance probability"})
        coords["limit"] = ("limit", np.array(limit_names, dtype=object), {"units": "1", "long_name": "limit as named"})
    dataset = xr.Dataset(data, coords=coords)
    dataset.attrs.update(field=field, field_units=units, children=json.dumps([e["id"] for e in entries]),
                         statuses=json.dumps([e["status"] for e in entries]),
                         long_name=f"the sweep's key figures against {field}")
    dataset.to_zarr(str(path), group="sweep", mode="w", zarr_format=3, consolidated=False)
    zones = _gather_zones(path, spec, entries, values, units, field)
    store.consolidate(path)

    def number(value: float) -> float | None:
        return float(value) if np.isfinite(value) else None

    return {"field": field, "units": units, "values": values, **({"zones": zones} if zones else {}),
            "children": [{"k": e["k"], "value": e["value"], "id": e["id"], "status": e["status"],
                          "peaks": {r: {"peak_mean": number(peaks[e["k"], i, 0]),
                                        "std_at_peak": number(peaks[e["k"], i, 2]),
                                        "lower_at_peak": number(peaks[e["k"], i, 3]),
                                        "upper_at_peak": number(peaks[e["k"], i, 4])}
                                    for i, r in enumerate(responses)},
                          "limits": {name: {"exceedance_probability": number(limits[e["k"], j, 0]),
                                            "standard_error": number(limits[e["k"], j, 1])}
                                     for j, name in enumerate(limit_names)}}
                         for e in entries]}


def _snapped_coordinates(children_store: Path, entries: list[dict[str, Any]], responses: list[str]) -> dict[str, tuple]:
    """``snapped_response`` and ``x`` along (``sweep``, ``response``): the pad or mid-bay each value's
    model selected for each requested response and its x [m] (:func:`labels.name_coordinates` of each
    value's names; a sweep of the track's geometry, e.g. ``track.sleeper_spacing``, selects other
    pads per value). A value whose design has not run has ``""`` and NaN."""
    snapped = np.full((len(entries), len(responses)), "", dtype=object)
    x = np.full((len(entries), len(responses)), np.nan)
    attrs = labels.name_coordinates("response", [], [])      # the coordinates' attributes (the same for any names)
    for k, entry in enumerate(entries):
        names = runner.response_names(children_store, entry["id"]) if "complete" in entry else {}
        if all(r in names for r in responses):
            coords = labels.name_coordinates("response", responses, [names[r] for r in responses])
            snapped[k], x[k] = coords["snapped_response"][1], coords["x"][1]
    dims = ("sweep", "response")
    return {"snapped_response": (dims, snapped, attrs["snapped_response"][2]), "x": (dims, x, attrs["x"][2])}


def _sweep_coordinate(values: list) -> np.ndarray:
    """The ``sweep`` coordinate: the swept values, numbers as float64, strings as strings."""
    return np.array(values, dtype=object) if values and isinstance(values[0], str) else np.asarray(values, dtype=float)


#: The envelope variables of a child's ``zones/<n>`` group gathered along ``sweep`` (those it has).
ZONE_ENVELOPE = ("mean_max", "mean_min", "upper_max", "lower_min", "maximum_mean", "maximum_std", "maximum_lower",
                 "maximum_upper", "exceedance_probability", "standard_error", "upper_95", "pdem_exceedance")


def zone_group_name(index: int) -> str:
    """The sweep's group of the zone written ``index``-th (0-based): ``sweep/zones/<index + 1>``."""
    from workers.zones import group_name

    return f"sweep/{group_name(index)}"


def _gather_zones(path: Path, spec: StudySpec, entries: list[dict[str, Any]], values: list, units: str,
                  field: str) -> dict[str, Any]:
    """Write ``sweep/zones/<n>``: each zone's envelope along x (``sweep``, ``position``) from the
    children's ``zones/<n>`` groups (NaN for a value not completed); return the summary's entry.

    Every value has the same positions (checked when the spec is validated).
    """
    from workers.zones import group_name, needed

    if not needed(spec):
        return {}
    out = {}
    for index, zone in enumerate(spec.zones):
        found: dict[int, xr.Dataset] = {}
        for k, entry in enumerate(entries):
            child_path = children_dir(path) / f"{entry['id']}.zarr"
            if entry["status"] == "completed" and store.has_group(child_path, group_name(index)):
                data = store.open_group(child_path, group_name(index))
                found[k] = data[[v for v in ZONE_ENVELOPE if v in data] + ["response"]].load()
        if not found:
            continue
        template = next(iter(found.values()))
        npos = template.sizes["position"]
        data_vars = {}
        for name in ZONE_ENVELOPE:
            if name not in template:
                continue
            array = np.full((len(values), npos), np.nan)
            for k, child in found.items():
                array[k] = child[name].values
            data_vars[name] = (("sweep", "position"), array, dict(template[name].attrs))
        coords = {"sweep": ("sweep", _sweep_coordinate(values), {"units": units, "long_name": field}),
                  "position": ("position", template.position.values, dict(template.position.attrs)),
                  "response": ("position", template.response.values.astype(object),
                               {"units": "1", "long_name": "response requested at the position"})}
        dataset = xr.Dataset(data_vars, coords=coords)
        dataset.attrs.update(long_name=f"zone {zone.selector}: envelope along x against {field}",
                             selector=zone.selector, units=template.attrs.get("units", ""),
                             side=template.attrs.get("side", ""), limit=template.attrs.get("limit", "none"),
                             p_target=template.attrs.get("p_target", spec.pdem.p_target))
        name = zone_group_name(index)
        dataset.to_zarr(str(path), group=name, mode="w", zarr_format=3, consolidated=False)
        worst = {}
        for k in found:
            upper = dataset.maximum_upper.values[k]
            if np.isfinite(upper).any():
                j = int(np.nanargmax(upper))
                worst[str(k)] = {"position": float(dataset.position.values[j]), "maximum_upper": float(upper[j])}
                if "exceedance_probability" in dataset:
                    p = dataset.exceedance_probability.values[k]
                    if np.isfinite(p).any():
                        worst[str(k)]["largest_exceedance_probability"] = float(np.nanmax(p))
        out[zone.selector] = {"group": name, "positions": int(npos), "worst_per_value": worst}
    return out


def is_sweep(store_dir: str | Path, study_id: str) -> bool:
    """Whether a stored study is a sweep (its spec has ``sweep``)."""
    attrs = store.read_attrs(store.existing_study_path(store_dir, study_id))
    return bool(json.loads(attrs.get("spec", "{}")).get("sweep"))


def child_store(store_dir: str | Path, study_id: str, k: int) -> tuple[Path, str]:
    """(store folder, id) of value ``k``'s child study, to pass to any function of :mod:`workers.runner`.

    Raises
    ------
    store.StudyNotFound
        If the study is not a sweep, ``k`` is not one of its values, or the child is not created yet.
    """
    path = store.existing_study_path(store_dir, study_id)
    spec = validate_spec(json.loads(store.read_attrs(path)["spec"]), stored=True)
    if not spec.sweep:
        raise store.StudyNotFound(f"study {study_id} is not a sweep")
    n = len(sweep_of(spec)[1])
    if not 0 <= k < n:
        raise store.StudyNotFound(f"study {study_id} has sweep values 0…{n - 1}, not {k}")
    child = child_id(study_id, k)
    store.existing_study_path(children_dir(path), child)
    return children_dir(path), child
