"""The study graph: named stages as Dask tasks that ship specs, never matrices.

Stages (each a task-name prefix on the dashboard):

``design``
    one task: the point set(s), the model's resolved DOF names, every group's template;
``simulate`` / ``simulate-mcs``
    one task per chunk of points (``points_per_task``): build the model from the spec (cached per
    worker process by the spec's hash), run the points, write the task's own chunks;
``pdem``, ``intervals``, ``mcs``, ``comparison``, ``sensitivity``
    the analyses (per response where they can be), reading the store chunk by chunk;
``summary``
    one task: outcome, peaks and bounds per response, failure report, finished time.

Every task is idempotent and keyed by (study, point) in what it writes: it writes whole chunks of
its own region, its flag last, so a task run twice (Dask runs a task at least once) or a resumed
study rewrites identical data. Cancellation is cooperative: a Dask ``Event`` named after the study
and the submission, polled between points and inside ``simulate`` (``should_stop``).
"""

from __future__ import annotations

import json
import secrets
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import xarray as xr

from tbtss_core import SimulationCancelled, SimulationDiverged, simulate
from tbtss_core.probability import PARAMETER_TYPES, PARAMETER_UNITS, one_at_a_time_design, sample_points
from workers import analysis, faults, labels, lifecycle, random_inputs, refinement, store
from workers import limits as limit_stage
from workers import zones as zone_stage
from workers.context import (  # noqa: F401 - re-exported: the graph's public names
    Layout,
    StopCheck,
    StudyContext,
    TaskSpec,
    cached_model,
    cancel_event_name,
    layout_for,
)
from workers.location import store_location
from workers.study_spec import VARIABLE_UNITS, WHEEL_VARIABLES, StudySpec, response_units, validate_spec


# --------------------------------------------------------------------------- point sets
@dataclass
class PointGroup:
    """A set of points to simulate: the ``points`` group, or ``mcs_points`` (a verification's samples).

    ``probability`` is None for a sensitivity design (its cases carry no probability).
    """

    name: str
    n: int
    method: str
    full_rate: bool
    probability: np.ndarray | None = None
    theta: np.ndarray | None = None
    parameter_names: list[str] = field(default_factory=list)
    parameter_units: list[str] = field(default_factory=list)
    extra_coords: dict[str, tuple[tuple[str, ...], np.ndarray, dict]] = field(default_factory=dict)
    attrs: dict[str, Any] = field(default_factory=dict)


def _from_point_set(name: str, points, full_rate: bool) -> PointGroup:
    attrs = {"seed": points.seed, "probabilities": points.probabilities, "gf_discrepancy": points.gf_discrepancy,
             "details": store.json_attr(points.details)}
    return PointGroup(name, points.n_points, points.method, full_rate, points.probability, points.theta,
                      list(points.parameter_names), list(points.parameter_units), attrs=attrs)


def point_groups(spec: StudySpec) -> list[PointGroup]:
    """The point sets of a study, in simulation order (computed by the ``design`` stage)."""
    if spec.analysis == "deterministic":
        return [PointGroup("points", 1, "none", False, probability=np.ones(1))]
    groups = []
    rp = random_inputs.design_parameters(spec)
    if spec.analysis in ("pdem", "verification"):
        d = spec.design
        points = d.point_set(rp)
        groups.append(_from_point_set("points", points, full_rate=True))
    if spec.analysis in ("mcs", "verification"):
        samples = sample_points(rp, spec.mcs.n_samples, spec.mcs.seed, "random", "equal")
        groups.append(_from_point_set("points" if spec.analysis == "mcs" else "mcs_points", samples, full_rate=False))
    fields_report = _random_fields_report(rp) if rp is not None and spec.analysis != "sensitivity" else None
    if fields_report:
        for group in groups:
            group.attrs["random_fields"] = store.json_attr(fields_report)
    if spec.analysis == "sensitivity":
        settings = spec.sensitivity_settings()
        design = one_at_a_time_design(spec.sensitivity_parameters(), factors=settings.factors,
                                      n_levels=settings.n_levels)
        theta = np.array([[case.fields[name][0] for name in PARAMETER_TYPES] for case in design.cases])
        coords = {
            "factor": (("point",), np.array([case.factor for case in design.cases], dtype=object),
                       {"long_name": "parameter type varied in the case"}),
            "level": (("point",), np.array([case.level for case in design.cases]),
                      {"units": "1", "long_name": "level i of S_i of the varied factor"}),
        }
        groups.append(PointGroup("points", len(design.cases), "one-at-a-time", False, None, theta,
                                 list(PARAMETER_TYPES), [PARAMETER_UNITS[n] for n in PARAMETER_TYPES], coords,
                                 {"reference_level": design.reference_level}))
    return groups


def _random_fields_report(rp) -> dict:
    """Per random-field type: kernel, correlation length, KL terms and the captured variance."""
    out = {}
    for name in rp.random:
        field_spec = rp.type_spec(name).field
        if field_spec is not None:
            basis = rp.field_basis(name)
            out[name] = {"kernel": field_spec.kernel, "correlation_length_m": field_spec.correlation_length,
                         "terms": basis.terms, "captured_variance": basis.captured_variance,
                         "zone_sleepers": int(basis.positions.size)}
    return out


def point_fields(spec: StudySpec, group: str, theta_row: np.ndarray | None) -> dict | None:
    """``simulate(fields=...)`` of one point from its stored theta row (None: the spec's own values)."""
    if theta_row is None:
        return None
    if spec.analysis == "sensitivity":
        n_sections = spec.sensitivity_parameters().n_sections
        return {name: np.full(n_sections, value) for name, value in zip(PARAMETER_TYPES, theta_row, strict=True)}
    return random_inputs.design_parameters(spec).fields(theta_row)


def point_input_values(spec: StudySpec, group: str, theta_row: np.ndarray | None) -> dict[str, float]:
    """The random inputs' values of one point (``workers/random_inputs.py``): path → value; empty when the
    point differs from the others by its track fields alone."""
    if theta_row is None or spec.analysis == "sensitivity" or not random_inputs.has_point_inputs(spec):
        return {}
    return random_inputs.design_parameters(spec).input_values(theta_row)


# --------------------------------------------------------------------------- templates
_VARIABLE_LONG_NAMES = {
    "displacement": "displacement of the recorded DOF (vehicle from static equilibrium, track from unloaded), positive up",
    "velocity": "velocity of the recorded DOF, positive up",
    "acceleration": "acceleration of the recorded DOF, positive up",
    "wheel_rail_force": "wheel-rail contact force, compression positive",
    "lateral_force": "lateral wheel-rail force on the rail, positive outwards (spreading the gauge)",
    "derailment_coefficient": "derailment coefficient Q/P (lateral over normal force; 0 while the wheel is off the rail)",
    "unloading_ratio": "wheel unloading ratio (P_static - P)/P_static",
}


def common_units(units: list[str]) -> str | None:
    """The one unit of a stacked array's entries, or None when they differ (store.units_attrs)."""
    distinct = set(units)
    return distinct.pop() if len(distinct) == 1 else None


def _history_template(layout: Layout, group: PointGroup, time: np.ndarray, variables: list[str],
                      chunk_points: int, dof_chunk: int | None) -> dict[str, Any]:
    import dask.array as da

    n = group.n
    data: dict[str, Any] = {}
    for variable in variables:
        if variable in WHEEL_VARIABLES:
            if not layout.wheels:
                continue
            shape, dims, units = (n, time.size, len(layout.wheels)), ("point", "time", "wheel"), VARIABLE_UNITS[variable]
            chunks = (chunk_points, time.size, dof_chunk or len(layout.wheels))
            per_entry = "wheel"
        else:
            shape, dims = (n, time.size, len(layout.dofs)), ("point", "time", "dof")
            units = common_units([response_units(f"{variable}:{d}") for d in layout.dofs])
            chunks = (chunk_points, time.size, dof_chunk or len(layout.dofs))
            per_entry = f"{variable}_units"
        attrs = {**store.units_attrs(units, per_entry), "long_name": _VARIABLE_LONG_NAMES[variable],
                 "sign_convention": labels.variable_sign_convention(variable)}
        data[variable] = (dims, da.full(shape, np.nan, chunks=chunks), attrs)
    return data


def _uncompressed(dataset: xr.Dataset, variables: list[str]) -> xr.Dataset:
    """Store the histories uncompressed: zstd saves ~4 % on float64 physics signals (measured on
    the pipeline tests' studies) for a CPU cost on every write and every PDEM read."""
    for name in variables:
        if name in dataset:
            dataset[name].encoding["compressors"] = None
    return dataset


def _coords(layout: Layout, group: PointGroup, time: np.ndarray, time_long_name: str) -> dict[str, Any]:
    coords: dict[str, Any] = {
        "point": ("point", np.arange(group.n), {"units": "1", "long_name": "point index"}),
        "time": ("time", time, {"units": "s", "long_name": time_long_name, "standard_name": "time",
                                "comment": "step number x dt, rounded to the decimals of dt"}),
    }
    if layout.dofs:
        coords.update(labels.name_coordinates("dof", layout.dofs, layout.snapped_dofs))
        coords["dof_long_name"] = ("dof", np.array([labels.dof_long_name(d) for d in layout.snapped_dofs],
                                                   dtype=object),
                                   {"long_name": "description of the DOF (x from the start of the random zone)"})
        for variable in ("displacement", "velocity", "acceleration"):
            coords[f"{variable}_units"] = ("dof", np.array([response_units(f"{variable}:{d}") for d in layout.dofs],
                                                          dtype=object),
                                           {"long_name": f"unit of the {variable} of each DOF"})
        coords["dof_units"] = ("dof", coords["displacement_units"][1],
                               {"long_name": "unit of the displacement of each DOF (as displacement_units)"})
    if layout.wheels:
        coords["wheel"] = ("wheel", np.array(layout.wheels, dtype=object), {"long_name": "wheel"})
        coords["wheel_long_name"] = ("wheel", np.array([labels.wheel_long_name(w) for w in layout.wheels],
                                                       dtype=object), {"long_name": "description of the wheel"})
    if group.parameter_names:
        coords["parameter"] = ("parameter", np.array(group.parameter_names, dtype=object),
                               {"long_name": "random parameter (TYPE[section], or the path of a random simulation-spec input)"})
        coords["parameter_units"] = ("parameter", np.array(group.parameter_units, dtype=object),
                                     {"long_name": "unit of each parameter (SI; km/h for speed_kmh)"})
        units = np.array(group.parameter_units)
        for unit, quantity in PARAMETER_QUANTITIES.items():
            if (units == unit).any():
                coords[f"{quantity}_parameter"] = (f"{quantity}_parameter", np.array(
                    [n for n, u in zip(group.parameter_names, units, strict=True) if u == unit], dtype=object),
                    {"long_name": f"{quantity} parameter (TYPE[section])"})
    for name, (dims, values, attrs) in group.extra_coords.items():
        coords[name] = (dims, values, attrs)
    return coords


#: The quantity of each parameter unit: theta split into one variable per quantity, each with one unit.
PARAMETER_QUANTITIES = {"N/m": "stiffness", "N*s/m": "damping"}


def _theta_by_quantity(group: PointGroup) -> dict[str, Any]:
    """``stiffness(point, stiffness_parameter)`` [N/m] and ``damping(point, damping_parameter)``
    [N*s/m]: the columns of theta of each quantity (the same values, one unit per variable)."""
    out: dict[str, Any] = {}
    units = np.array(group.parameter_units)
    for unit, quantity in PARAMETER_QUANTITIES.items():
        columns = np.flatnonzero(units == unit)
        if columns.size:
            out[quantity] = (("point", f"{quantity}_parameter"), group.theta[:, columns],
                             {"units": unit, "long_name": f"{quantity} parameters of the point (columns of theta)"})
    return out


def write_point_templates(path: Path, layout: Layout, group: PointGroup) -> None:
    """Templates of a point group (and its full-rate twin), with theta and probability filled in."""
    import dask.array as da

    spec = layout.spec
    chunk = refinement.point_chunk(spec, group.n) if group.name == "points" else min(spec.points_per_task, group.n)
    variables = _history_template(layout, group, layout.display_time, spec.variables(), chunk, None)
    if group.probability is not None:
        variables["probability"] = (("point",), group.probability,
                                    {"units": "1", "long_name": "assigned probability P_q of the point"})
    if group.theta is not None:
        variables["theta"] = (("point", "parameter"), group.theta,
                              {**store.units_attrs(common_units(group.parameter_units), "parameter_units"),
                               "long_name": "parameter values of the point"})
        variables.update(_theta_by_quantity(group))
    variables["status"] = (("point",), da.zeros(group.n, dtype=np.int8, chunks=chunk), dict(store.STATUS_ATTRS))
    variables["failure_time"] = (("point",), da.full(group.n, np.nan, chunks=chunk),
                                 {"units": "s", "long_name": "simulated time at which the point diverged"})
    variables["wall_seconds"] = (("point",), da.full(group.n, np.nan, chunks=chunk),
                                 {"units": "s", "long_name": "wall time of the point's simulation"})
    dataset = xr.Dataset(variables, coords=_coords(layout, group, layout.display_time, "time (display rate)"))
    dataset.attrs.update({"long_name": "simulated points", "decimation": layout.decimation,
                          "dt": layout.dt, "method": group.method, "points_per_task": chunk, **group.attrs})
    store.write_template(path, group.name, _uncompressed(dataset, list(VARIABLE_UNITS)))
    if group.full_rate:
        full = _history_template(layout, group, layout.full_time, layout.full_rate_variables(), chunk, 1)
        coords = {k: v for k, v in _coords(layout, group, layout.full_time, "time (every step)").items()
                  if k not in ("parameter", "parameter_units", "stiffness_parameter", "damping_parameter")}
        dataset = xr.Dataset(full, coords=coords)
        dataset.attrs.update({"long_name": "full-rate histories (PDEM input)", "dt": layout.dt, "decimation": 1})
        store.write_template(path, full_rate_group(group.name), _uncompressed(dataset, list(VARIABLE_UNITS)))


def full_rate_group(group: str) -> str:
    return "full_rate" if group == "points" else f"full_rate_{group}"


# --------------------------------------------------------------------------- tasks
def design_task(ctx: StudyContext) -> dict[str, Any]:
    """Stage ``design``: point sets, resolved names and every template (skipped once done)."""
    path = ctx.location
    attrs = store.read_attrs(path)
    if attrs.get("design_complete"):
        return {"stage": "design", "skipped": True}
    groups = point_groups(ctx.spec)
    layout = layout_for(ctx.spec)
    for group in groups:
        write_point_templates(path, layout, group)
    stage_counts = analysis.stage_counts(ctx.spec)
    if stage_counts:
        store.write_stage_template(path, stage_counts)
    analysis.write_templates(path, layout)
    if refinement.refining(ctx.spec):
        refinement.write_template(path, layout)
    store.update_attrs(
        path, design_complete=True, started_at=attrs.get("started_at") or store.utc_now(),
        responses=store.json_attr(layout.requested_to_resolved),
        n_points=int(sum(g.n for g in groups)), dt=layout.dt, decimation=layout.decimation,
        n_steps=int(layout.n_steps), zone_passage=list(ctx.spec.zone_passage()))
    return {"stage": "design", "groups": {g.name: g.n for g in groups}}


def simulate_task(ctx: StudyContext, group: str, start: int, stop: int, *_after: Any,
                  skip_done: bool = True, refinement_round: int | None = None) -> dict[str, Any]:
    """Stage ``simulate``: points ``start:stop`` of a point group, written as whole chunks.

    ``refinement_round``: the round of a refining study whose new points these are; the task runs only
    once the refinement has decided to run that round (``workers/refinement.py``).

    Returns
    -------
    dict
        ``completed``, ``failed`` (point indices), ``cancelled`` (bool), ``skipped`` (bool), and once
        written ``write_seconds`` / ``write_cpu_seconds`` (the store writes, wall and CPU) and
        ``simulate_seconds`` (the simulations, wall).

    Notes
    -----
    Writes every history chunk of the range, then the failure records, then ``status`` (with
    ``failure_time`` and ``wall_seconds``, a measurement that differs between runs) last, so a
    range is complete exactly when its status says so.
    """
    path = ctx.location
    spec = ctx.spec
    status = store.read_array(path, group, "status", slice(start, stop))
    out = {"stage": "simulate", "group": group, "start": start, "stop": stop, "completed": [], "failed": [],
           "cancelled": False, "skipped": False}
    if refinement_round is not None:
        out["round"] = refinement_round
    if skip_done and np.all(status != store.STATUS_PENDING):
        out["skipped"] = True
        return out
    if refinement_round is not None and refinement.current_round(path) < refinement_round:
        out["skipped"] = True   # the round before did not decide to go on (cancelled, gated)
        return out
    full_rate = group == "points" and spec.needs_full_rate
    layout = layout_for(spec, full_rate=full_rate)
    theta = None
    if (path / group / "theta" / "zarr.json").is_file():
        theta = store.read_array(path, group, "theta", slice(start, stop))
    should_stop = StopCheck(ctx.study_id, ctx.run_token)
    count = stop - start
    n_disp, n_full = layout.display_time.size, layout.full_time.size
    variables = spec.variables()
    display = {v: np.full((count, n_disp, len(layout.wheels) if v in WHEEL_VARIABLES else len(layout.dofs)),
                          np.nan) for v in variables}
    full = {v: np.full((count, n_full, len(layout.wheels) if v in WHEEL_VARIABLES else len(layout.dofs)), np.nan)
            for v in layout.full_rate_variables()} if full_rate else {}
    new_status = np.zeros(count, dtype=np.int8)
    failure_time = np.full(count, np.nan)
    wall = np.full(count, np.nan)
    failures: dict[int, dict] = {}
    for k in range(count):
        q = start + k
        if should_stop():
            out["cancelled"] = True
            return out
        fields = point_fields(spec, group, None if theta is None else theta[k])
        inputs = point_input_values(spec, group, None if theta is None else theta[k])
        wall0 = time.perf_counter()
        try:
            # a point with random inputs beyond the track fields has its own model (same layout)
            model = cached_model(random_inputs.point_simulation_spec(spec, inputs, full_rate=full_rate)) \
                if inputs else layout.model
            dof_index = [model.record_names.index(d) for d in layout.snapped_dofs]
            result = simulate(model, fields, should_stop=should_stop)
        except SimulationCancelled:
            out["cancelled"] = True
            return out
        except SimulationDiverged as error:
            new_status[k] = store.STATUS_FAILED
            failure_time[k] = error.time
            failures[q] = {"time": error.time, "location": error.location, "reason": error.reason,
                           "message": str(error), "fields": {t: np.asarray(v).tolist() for t, v in (fields or {}).items()},
                           "inputs": inputs}
            out["failed"].append(q)
            wall[k] = time.perf_counter() - wall0
            continue
        wall[k] = time.perf_counter() - wall0
        # a full-rate run (every step recorded) gives the display series by taking every
        # decimation-th sample: the steps the core itself would have recorded
        stride = layout.decimation if full_rate else 1
        for variable in display:
            display[variable][k] = _select(result, variable, dof_index, layout.wheels)[::stride]
        for variable in full:
            full[variable][k] = _select(result, variable, dof_index, layout.wheels)
        new_status[k] = store.STATUS_OK
        out["completed"].append(q)
    region = {"point": slice(start, stop)}
    written = time.perf_counter(), time.process_time()
    _write_histories(path, group, display, layout, region)
    if full:
        _write_histories(path, full_rate_group(group), full, layout, region)
    for q, info in failures.items():
        store.record_failure(path, group, q, info)
    for k in range(count):
        if new_status[k] == store.STATUS_OK:
            store.clear_failure(path, group, start + k)
    store.write_region(path, group, {"failure_time": (("point",), failure_time), "wall_seconds": (("point",), wall),
                                     "status": (("point",), new_status)}, region)
    # what the store cost this task (the scale test and docs/performance-scale.md use it)
    out["write_seconds"] = time.perf_counter() - written[0]
    out["write_cpu_seconds"] = time.process_time() - written[1]
    out["simulate_seconds"] = float(np.nansum(wall))
    return out


def _select(result, variable: str, dof_index: list[int], wheels: list[str]) -> np.ndarray:
    if variable in WHEEL_VARIABLES:
        # the core derives Q/P and ΔP/P from the forces; one way to compute them
        return np.stack([result.response(f"{variable}:{wheel}") for wheel in wheels], axis=1)
    return getattr(result, variable)[:, dof_index]


def _write_histories(path: Path, group: str, arrays: dict[str, np.ndarray], layout: Layout, region: dict) -> None:
    variables = {}
    for variable, values in arrays.items():
        if variable in WHEEL_VARIABLES:
            if not layout.wheels:
                continue
            variables[variable] = (("point", "time", "wheel"), values)
        else:
            variables[variable] = (("point", "time", "dof"), values)
    if variables:
        store.write_region(path, group, variables, region)


# --------------------------------------------------------------------------- summary
def _history_summary(path: Path, layout: Layout) -> dict[str, dict]:
    """Per response of a deterministic study: peak, min and max of its one history."""
    out = {}
    for response, snapped in layout.requested_to_resolved.items():
        variable, index = layout.response_index(response)
        series = store.read_array(path, "points", variable, (0, slice(None), index))
        entry = {"snapped": snapped, "units": response_units(response),
                 "peak": analysis.peak(series, layout.display_time)}
        if np.isfinite(series).any():
            entry.update(min=float(np.nanmin(series)), max=float(np.nanmax(series)))
        out[response] = entry
    return out


def summary_task(ctx: StudyContext, *_after: Any) -> dict[str, Any]:
    """Stage ``summary``: the study's outcome from what the store holds, written to the root attributes."""
    path = ctx.location
    spec = ctx.spec
    layout = layout_for(spec)
    groups = [g for g in ("points", "mcs_points") if store.has_group(path, g)]
    counts, missing, notes = {}, {}, []
    for group in groups:
        status = store.point_status(path, group)
        probability = store.read_array(path, group, "probability") if store.has_array(path, group, "probability") \
            else np.zeros(status.size)
        counts[group] = store.status_counts(status)
        missing[group] = float(probability[status == store.STATUS_FAILED].sum())
    # what was counted, not an outcome: lifecycle.outcome_of (the state machine's rule) decides it
    facts = {"points": counts, "cancel_requested": bool(StopCheck(ctx.study_id, ctx.run_token)()),
             "max_failed_points": spec.max_failed_points}
    for group, mass in missing.items():
        if counts[group]["failed"]:
            notes.append(f"{counts[group]['failed']} failed point(s) in {group}: their probability mass "
                         f"{mass:.6g} is missing (statistics are conditional on the points that ran; "
                         "stored probabilities are unchanged)")
    summary: dict[str, Any] = {
        "study_id": ctx.study_id, "name": spec.name, "analysis": spec.analysis, "run_token": ctx.run_token,
        **facts, "missing_probability": missing, "notes": notes, **_design_summary(path),
        "failed_points": store.read_failures(path), "zone_passage": list(spec.zone_passage()),
        **refinement.summarise(path),
    }
    if lifecycle.outcome_of(facts)[0] == lifecycle.Status.COMPLETED:   # the statistics are due
        if spec.analysis == "deterministic":
            summary["responses"] = _history_summary(path, layout)
        else:
            summary.update(analysis.summarise(path, layout))
        summary.update(limit_stage.summarise(path, spec))
        summary.update(zone_stage.summarise(path, spec))
    store.update_attrs(path, summary=store.json_attr(summary), failed_points=store.json_attr(summary["failed_points"]))
    return summary


def _design_summary(path: Path) -> dict[str, Any]:
    """The point design's method and discrepancies (the ``points`` group's attributes), for the summary."""
    if not store.has_group(path, "points"):
        return {}
    attrs = store.open_group(path, "points").attrs
    if "gf_discrepancy" not in attrs:
        return {}
    details = json.loads(attrs["details"]) if isinstance(attrs.get("details"), str) else {}
    return {"design": {"method": attrs.get("method"), "probabilities": attrs.get("probabilities"),
                       "gf_discrepancy": float(attrs["gf_discrepancy"]),
                       **{k: v for k, v in details.items() if k.startswith("gf_")}}}


# --------------------------------------------------------------------------- submission
@dataclass
class StudyRun:
    """The futures of one submission of a study's graph.

    ``final`` (the ``summary`` task) resolves to the summary dict; with an asynchronous client
    await it (``await run.final``). ``stages`` maps each stage name to its futures.
    """

    study_id: str
    path: Path
    run_token: str
    stages: dict[str, list[Any]]
    final: Any
    client: Any

    @property
    def simulate_futures(self) -> list[Any]:
        return self.stages.get("simulate", []) + self.stages.get("simulate-mcs", [])

    @property
    def design_ended(self) -> bool:
        """Whether this submission's ``design`` task has ended (True for a run without one).

        Until then the design task writes the study's root attributes, and its last write (the
        re-consolidation of :func:`workers.store.update_attrs`) puts back the attributes it read
        before: a driver's write in between (the status ``running``, a stage) would be lost. So a
        driver that watches the store writes them only once this is True (the REST service's
        watcher, a sweep's value; the CLI's :func:`workers.runner.wait` waits for the design's
        result).
        """
        return all(future.done() for future in self.stages.get("design", []))

    @property
    def cancel_event(self) -> str:
        return cancel_event_name(self.study_id, self.run_token)

    def cancel(self):
        """Ask the running tasks to stop (returns an awaitable with an asynchronous client)."""
        from distributed import Event

        return Event(self.cancel_event, client=self.client).set()

    def release(self) -> None:
        """Drop every future this run holds (the scheduler forgets finished results)."""
        for futures in self.stages.values():
            for future in futures:
                future.release()
        self.stages = {}


def _batches(n: int, size: int) -> list[tuple[int, int]]:
    return [(a, min(a + size, n)) for a in range(0, n, size)]


def plan_study(path: Path, run_token: str, *, skip_done: bool = True) -> tuple[StudyContext, list[TaskSpec]]:
    """The tasks of one submission, in an order that respects their dependencies.

    Once the design is complete, only the chunks with pending points are planned (resume).
    """
    attrs = store.read_attrs(path)
    spec = validate_spec(json.loads(attrs["spec"]), stored=True)
    ctx = StudyContext(str(path), attrs["study_id"], spec.canonical_json(), spec.spec_hash(), run_token)
    design = design_key(run_token)
    tasks = [TaskSpec("design", design, design_task, (ctx,))]
    designed = bool(attrs.get("design_complete"))
    simulated: list[Any] = []
    for group, stage in (("points", "simulate"), ("mcs_points", "simulate-mcs")):
        n = group_size(spec, group)
        if n == 0:
            continue
        if group == "points" and refinement.refining(spec):
            rounds = _refinement_tasks(ctx, path, designed and skip_done, design)
            tasks += rounds
            simulated += [t.key for t in rounds]
            continue
        batches = _batches(n, spec.points_per_task)
        if designed and skip_done:
            status = store.point_status(path, group)
            batches = [(a, b) for a, b in batches if np.any(status[a:b] == store.STATUS_PENDING)]
        for a, b in batches:
            key = (f"{stage}-{run_token}", a)
            tasks.append(TaskSpec(stage, key, simulate_task, (ctx, group, a, b), (design,),
                                  {"skip_done": skip_done}))
            simulated.append(key)
    stages = analysis.plan(ctx, spec, path, design, simulated, skip_done=skip_done)
    tasks += stages
    last = [t.key for t in stages] or simulated or [design]
    tasks.append(TaskSpec("summary", summary_key(run_token), summary_task, (ctx,), (design, *last)))
    return ctx, tasks


def _refinement_tasks(ctx: StudyContext, path: Path, resuming: bool, design: str) -> list[TaskSpec]:
    """A refining study's rounds: round r's simulate tasks after round r − 1's ``refine`` task, its ``refine``
    task after them. Resuming, the rounds already decided and the chunks already simulated are left out."""
    spec, token = ctx.spec, ctx.run_token
    state = refinement.read_state(path) if resuming else None
    status = store.point_status(path, "points") if resuming else None
    if state is not None and state["stopped"]:
        return []
    first = 1 if state is None else int(state["round"])   # rounds 0 and 1 run at once (workers/refinement.py)
    tasks: list[TaskSpec] = []
    before: tuple = (design,)     # what a round's simulate tasks wait for: the previous round's decision
    simulated: list = []              # every simulate task so far: a round's decision waits for them all
    for r, batches in enumerate(refinement.round_batches(spec)):
        if r < first and r != 0:
            continue
        for a, b in batches:
            if status is not None and not np.any(status[a:b] == store.STATUS_PENDING):
                continue
            key = (f"simulate-{token}", a)
            tasks.append(TaskSpec("simulate", key, simulate_task, (ctx, "points", a, b), before,
                                  {"skip_done": True, "refinement_round": r}))
            simulated.append(key)
        if r >= 1:
            key = (f"refine-{token}", r)
            tasks.append(TaskSpec("refine", key, refinement.round_task, (ctx, r), (*before, *simulated)))
            before = (key,)
    return tasks


def design_key(run_token: str) -> str:
    """Dask key of the ``design`` task of the submission ``run_token``."""
    return f"design-{run_token}"


def summary_key(run_token: str) -> str:
    """Dask key of the ``summary`` task of the submission ``run_token`` (its final future)."""
    return f"summary-{run_token}"


def group_size(spec: StudySpec, group: str) -> int:
    """Number of points of a point group of the study (0: the study has no such group)."""
    if group == "points":
        return spec.n_points
    if group == "mcs_points" and spec.analysis == "verification":
        return spec.mcs.n_samples
    return 0


def submit_study(client, path: Path | str, *, skip_done: bool = True) -> StudyRun:
    """Submit a stored study's graph to a Dask client (sync or asynchronous); returns at once."""
    path = store_location(path)
    run_token = secrets.token_hex(4)
    store.update_attrs(path, run_token=run_token)     # the status is the lifecycle driver's to write
    ctx, tasks = plan_study(path, run_token, skip_done=skip_done)
    futures: dict[Any, Any] = {}
    stages: dict[str, list[Any]] = {}
    for task in tasks:
        # transient errors (OSError) are retried by Dask, permanent ones returned and raised by the summary
        future = client.submit(faults.Guarded(task.func, final=task.stage == "summary"), *task.args,
                               *(futures[k] for k in task.after), key=task.key, pure=False,
                               retries=faults.TASK_RETRIES, **task.kwargs)
        futures[task.key] = future
        stages.setdefault(task.stage, []).append(future)
    return StudyRun(ctx.study_id, path, run_token, stages, stages["summary"][0], client)


def run_locally(path: Path | str, *, skip_done: bool = True) -> dict[str, Any]:
    """Run a study's plan in this process, task by task (no Dask; no cancellation); return the summary."""
    path = store_location(path)
    run_token = secrets.token_hex(4)
    store.update_attrs(path, run_token=run_token)
    _, tasks = plan_study(path, run_token, skip_done=skip_done)
    results: dict[Any, Any] = {}
    for task in tasks:
        guarded = faults.Guarded(task.func, final=task.stage == "summary")
        results[task.key] = guarded(*task.args, *(results[k] for k in task.after), **task.kwargs)
    return results[tasks[-1].key]
