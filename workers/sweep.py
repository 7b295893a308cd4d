"""Sweeps: one study run once per value of one scalar field of the simulation spec.

Layout (``docs/pipeline.md`` §14, sweeps): the study's own root ``<id>.zarr`` holds the spec (with
its ``sweep``) and the lifecycle of the whole sweep; each value ``k`` is an ordinary study root
``<id>.zarr/sweep_values/value<k>-<stamp>-<hex>.zarr`` (the folder has no ``zarr.json``, so zarr
and xarray never walk into the children from the parent), so every store function, the graph, resume
and every stage work on it unchanged. The children run one after another, each by the ordinary
runner; a resumed sweep skips the completed children and resumes the partial one. Once every child
ended, the ``sweep`` group gathers each value's key figures along the ``sweep`` dimension.

Cancellation: :func:`request_cancel` leaves a ``cancel`` file in the children's folder (seen between
children, by any process) and sets the running child's Dask cancel event (seen inside it).
"""

from __future__ import annotations

import json
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np
import xarray as xr

from workers import graph, lifecycle, runner, store
from workers.study_spec import StudySpec, response_units, sweep_field_units, validate_spec

#: The folder of a sweep's child studies, inside the parent's root.
CHILDREN = "sweep_values"
_CANCEL_FILE = "cancel"


def children_dir(path: Path) -> Path:
    """``<id>.zarr/sweep_values``: the store folder of a sweep's child studies."""
    return Path(path) / CHILDREN


def child_id(study_id: str, k: int) -> str:
    """The id of value ``k``'s child study (``value<k>-`` and the parent's stamp and suffix)."""
    return f"value{k}-" + "-".join(study_id.rsplit("-", 3)[-3:])


def sweep_of(spec: StudySpec) -> tuple[str, list[float]]:
    """(field path, values) of a sweep spec."""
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


def run(store_dir: str | Path, study_id: str, *, client=None,
        progress: Callable[[dict[str, Any]], None] | None = None,
        on_persist: Callable[[lifecycle.StudyState], None] | None = None) -> dict[str, Any]:
    """Run (or resume) a stored sweep to the end; return its summary (with ``status`` and ``error``).

    ``client``: a synchronous Dask client to run each child on (None: each child in this process,
    task by task). ``progress(entry)`` is called after each value ended (the :func:`children` entry).
    A completed child is not run again; the first child that ends cancelled or failed (or a
    :func:`request_cancel`) stops the sweep with that outcome; the ``sweep`` group is written from the
    children there are.
    """
    path = store.existing_study_path(store_dir, study_id)
    (children_dir(path) / _CANCEL_FILE).unlink(missing_ok=True)
    driver = runner.Driver(store_dir, study_id, on_persist)
    driver.begin()
    driver.apply(lifecycle.Submitted(), stage="simulate", message="running the sweep's values one after another")
    ids = create_children(store_dir, study_id)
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
                    summary = runner.resume(child, children_dir(path), client=client).summary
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
    gathered = gather(store_dir, study_id)
    summary = {"sweep": gathered, "points": {}, "run_token": ""}
    store.update_attrs(path, summary=json.dumps(summary, allow_nan=False, default=str))
    if outcome != lifecycle.Status.COMPLETED:
        driver.fail(outcome, error or str(outcome))
        return {**summary, "status": str(driver.state.status), "error": driver.state.error}
    return driver.finish(summary)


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
    units = sweep_field_units(field)
    entries = children(store_dir, study_id)
    responses = list(spec.written_responses)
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
        "sweep": ("sweep", np.asarray(values, dtype=float), {"units": units, "long_name": field}),
        "response": ("response", np.array(responses, dtype=object), {"units": "1", "long_name": "response as requested"}),
        "response_units": ("response", np.array(response_units_list, dtype=object),
                           {"units": "1", "long_name": "unit of the response"}),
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
    store.consolidate(path)

    def number(value: float) -> float | None:
        return float(value) if np.isfinite(value) else None

    return {"field": field, "units": units, "values": values,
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
