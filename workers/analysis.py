"""The analysis stages of a study: ``pdem``, ``intervals``, ``mcs``, ``comparison``, ``sensitivity``.

Each stage reads the simulated histories from the store (only the chunks of its response), calls
the probability layer (``tbtss_core.probability``: no numerics here) and writes its own chunks of
an analysis group, then its flag in ``stages``. One task per response where the analysis allows.

Failed points: an analysis runs on the points that completed. Their probabilities are divided by
the probability that completed (the statistics are conditional on those points: PDEM needs a
density of unit mass); the stored ``probability`` is never changed, each group records
``probability_used(response)``, and the summary states the missing mass. An analysis does not run
at all when more points failed than ``max_failed_points`` allows, or when the study was cancelled.
"""

from __future__ import annotations

import time
from functools import lru_cache
from pathlib import Path
from types import SimpleNamespace
from typing import Any

import numpy as np
import xarray as xr
from scipy import special

from tbtss_core.probability import (
    PARAMETER_UNITS,
    compare_pdem_mcs,
    delta_percent,
    extreme_value_distribution,
    mcs_statistics,
    peak_abs,
    solve_gdee,
)
from workers import labels, refinement, store
from workers import limits as limit_stage
from workers import zones as zone_stage
from workers.context import Layout, StopCheck, StudyContext, TaskSpec, layout_for
from workers.study_spec import WHEEL_VARIABLES, StudySpec, response_units

#: For a response VARIABLE, the stored variable that is its time derivative Ż (None: PDEM takes the
#: exact step mean (z_{k+1} − z_k)/Δt instead of a numerical derivative).
RATE_OF = {"displacement": "velocity", "velocity": "acceleration", "acceleration": None,
           **dict.fromkeys(WHEEL_VARIABLES)}

#: Response VARIABLEs whose exceedance limit is one-sided (Z > limit, the signed value): the unloading
#: ratio ΔP/P > 0.6 counts unloading (not an overload of −0.6), the derailment coefficient Q/P > 0.8
#: its signed ratio. Every other response is limited in magnitude, |Z| > limit.
ONE_SIDED = frozenset({"unloading_ratio", "derailment_coefficient"})


def exceedance_side(response: str) -> str:
    """'upper' (Z > limit) for a one-sided response VARIABLE:DOF, else 'two' (|Z| > limit)."""
    return "upper" if response.split(":", 1)[0] in ONE_SIDED else "two"


# --------------------------------------------------------------------------- plan
def stage_counts(spec: StudySpec) -> dict[str, int]:
    """Analysis stages of a study → number of tasks (the flags of the ``stages`` group)."""
    n = len(spec.responses)
    counts: dict[str, int] = {}
    if spec.analysis in ("pdem", "verification"):
        counts["pdem"] = n
        if spec.extreme_responses():
            counts["intervals"] = len(spec.extreme_responses())
    if spec.analysis in ("mcs", "verification"):
        counts["mcs"] = n
    if spec.analysis == "verification":
        counts["comparison"] = n
    if spec.analysis == "sensitivity":
        counts["sensitivity"] = 1
    if limit_stage.needed(spec):
        counts["limits"] = 1  # ride indices and limit exceedance (workers/limits.py)
    if zone_stage.needed(spec):
        counts["zones"] = len(spec.zones)  # one per zone, after the per-response stages (workers/zones.py)
    return counts


def plan(ctx: StudyContext, spec: StudySpec, path: Path, design_key: str, simulated: list, *,
         skip_done: bool = True) -> list[TaskSpec]:
    """The analysis tasks still to run (all of them, or those not flagged done when resuming)."""
    flags = store.stage_flags(path) if skip_done else {}

    def todo(stage: str, index: int) -> bool:
        done = flags.get(store.stage_flag_name(stage))
        return done is None or not done[index]

    token = ctx.run_token
    upstream = (design_key, *simulated)
    tasks: list[TaskSpec] = []
    keys: dict[tuple[str, int], Any] = {}
    for stage, count in stage_counts(spec).items():
        if stage in ("comparison", "zones"):
            continue
        function = _TASKS[stage]
        for index in range(count):
            if todo(stage, index):
                key = (f"{stage}-{token}", index)
                keys[stage, index] = key
                tasks.append(TaskSpec(stage, key, function, (ctx, index), upstream, {"skip_done": skip_done}))
    if "comparison" in stage_counts(spec):
        for index in range(len(spec.responses)):
            if todo("comparison", index):
                after = tuple(keys[s, index] for s in ("pdem", "mcs") if (s, index) in keys) or (design_key,)
                tasks.append(TaskSpec("comparison", (f"comparison-{token}", index), comparison_task, (ctx, index),
                                      after, {"skip_done": skip_done}))
    # a zone gathers the per-response statistics of its positions: after every pdem and mcs task
    statistics = tuple(key for (stage, _), key in keys.items() if stage in ("pdem", "mcs"))
    for index in range(stage_counts(spec).get("zones", 0)):
        if todo("zones", index):
            tasks.append(TaskSpec("zones", (f"zones-{token}", index), zone_stage.zone_task, (ctx, index),
                                  (design_key, *simulated, *statistics), {"skip_done": skip_done}))
    return tasks


def _gate(ctx: StudyContext, path: Path, groups: tuple[str, ...], n: int | None = None) -> str | None:
    """Why an analysis task must not run (cancelled, points pending, too many failed), or None;
    ``n``: only the first ``n`` points of each group count (a refinement round's)."""
    if StopCheck(ctx.study_id, ctx.run_token)():
        return "cancelled"
    failed = 0
    for group in groups:
        status = store.point_status(path, group)[:n]
        if (status == store.STATUS_PENDING).any():
            return "points pending"
        failed += int((status == store.STATUS_FAILED).sum())
    if failed > ctx.spec.max_failed_points:
        return "too many failed points"
    return None


def _skip(ctx: StudyContext, stage: str, index: int, groups: tuple[str, ...], skip_done: bool
          ) -> dict[str, Any] | None:
    """The result of an analysis task that must not run (its stage flag already set, or
    :func:`_gate`'s reason), or None when it should run."""
    if skip_done and _done(ctx.location, stage, index):
        return {"stage": stage, "index": index, "skipped": "done"}
    reason = _gate(ctx, ctx.location, groups)
    return {"stage": stage, "index": index, "skipped": reason} if reason else None


def _done(path: Path, stage: str, index: int) -> bool:
    flags = store.stage_flags(path).get(store.stage_flag_name(stage))
    return flags is not None and bool(flags[index])


def _completed(path: Path, group: str, n: int | None = None) -> tuple[np.ndarray, np.ndarray | None]:
    """Mask of the completed points of a group (of its first ``n``: a refinement round's) and their
    probabilities divided by the mass present."""
    ok = store.point_status(path, group) == store.STATUS_OK
    if n is not None:
        ok[n:] = False
    if not store.has_array(path, group, "probability"):
        return ok, None
    probability = store.read_array(path, group, "probability")[ok]
    return ok, probability / probability.sum()


def _full_rate(path: Path, layout: Layout, response: str, ok: np.ndarray) -> tuple[np.ndarray, np.ndarray | None]:
    """Full-rate histories (n_ok, nt) of a response and of its rate (or None), completed points only."""
    variable, index = layout.response_index(response)
    z = store.read_array(path, "full_rate", variable, (slice(None), slice(None), index))[ok]
    rate = RATE_OF[variable]
    zdot = None if rate is None else store.read_array(path, "full_rate", rate, (slice(None), slice(None), index))[ok]
    return z, zdot


def _finish(path: Path, stage: str, index: int, started: float, **extra: Any) -> dict[str, Any]:
    store.set_stage_done(path, stage, index)
    return {"stage": stage, "index": index, "seconds": time.perf_counter() - started, **extra}


@lru_cache(maxsize=4)
def _design_coordinates_of(spec_json: str) -> np.ndarray:
    spec = StudySpec.model_validate_json(spec_json)
    # the design stage's own call (workers/graph.py point_groups), so the points are the same ones
    points = spec.design.point_set(spec.random_parameters)
    return special.ndtr(points.standard_normal)


def design_coordinates(spec: StudySpec) -> np.ndarray:
    """The study's points in their independent unit-cube coordinates, shape (n_points, s) (kernel density)."""
    return _design_coordinates_of(spec.model_dump_json())


def solve_response(path: Path, spec: StudySpec, layout: Layout, response: str, n: int | None = None):
    """PDEM of one response over the completed points (of the first ``n``) with the study's settings.

    Returns
    -------
    (PdemResult, ndarray of shape (n_ok, nt))
        The result and the full-rate histories it summed.
    """
    ok, probability = _completed(path, "points", n)
    z, zdot = _full_rate(path, layout, response, ok)
    settings = spec.pdem
    coordinates = design_coordinates(spec)[ok] if settings.density == "kernel" else None
    try:
        result = solve_gdee(z, zdot, probability, layout.dt, n_cells=settings.n_cells,
                            cells_per_std=settings.cells_per_std, margin=settings.margin,
                            limiter=settings.limiter, stepping=settings.stepping, p_target=settings.p_target,
                            pdf_every=layout.decimation, pdf_bins=settings.pdf_bins, density=settings.density,
                            coordinates=coordinates, width_factor=settings.kernel_width_factor)
    except ValueError as error:
        raise ValueError(f"pdem of {response}: {error}") from None
    return result, z


def _error_estimate_series(path: Path, spec: StudySpec, layout: Layout, response: str, result, z,
                           state: dict) -> dict[str, tuple]:
    """The refinement's error estimate of the last round's statistics, as the pdem group stores it."""
    from tbtss_core.probability.refinement import error_estimate

    sizes = spec.design.round_sizes()
    n = int(state["n_points"])
    nan = np.full(layout.display_time.size, np.nan)
    if sizes.index(n) == 0:
        series = {"mean": nan, "std": nan, "pdf": nan}
    else:
        previous, _ = solve_response(path, spec, layout, response, sizes[sizes.index(n) - 1])
        estimate = error_estimate(result, previous, z)
        dec = layout.decimation
        series = {"mean": estimate.mean[::dec], "std": estimate.std[::dec], "pdf": estimate.pdf}
    return {f"{name}_error_estimate": (("response", "time"), values[None]) for name, values in series.items()}


# --------------------------------------------------------------------------- tasks
def pdem_task(ctx: StudyContext, index: int, *_after: Any, skip_done: bool = True) -> dict[str, Any]:
    """Stage ``pdem``: the GDEE of one response over the completed points, at full rate."""
    path, spec, started = ctx.location, ctx.spec, time.perf_counter()
    skipped = _skip(ctx, "pdem", index, ("points",), skip_done)
    if skipped:
        return skipped
    layout = layout_for(spec)
    response = layout.responses[index]
    state = refinement.read_state(path)
    n = None if state is None else int(state["n_points"])
    result, z = solve_response(path, spec, layout, response, n)
    ok, _ = _completed(path, "points", n)
    settings = spec.pdem
    dec = layout.decimation
    row = {"response": slice(index, index + 1)}
    series = {name: (("response", "time"), getattr(result, name)[::dec][None])
              for name in ("mean", "std", "lower", "upper", "total_probability")}
    used = float(store.read_array(path, "points", "probability")[ok].sum())
    extra = {}
    if settings.quantiles:
        quantiles = np.array([result.quantile(settings.quantiles, t) for t in result.pdf_time])
        extra["quantile_value"] = (("response", "time", "quantile_level"), quantiles[None])
    store.write_region(path, "pdem", {
        "pdf": (("response", "time", "z_bin"), result.pdf[None]),
        "cdf": (("response", "time", "z_edge"), result.cdf[None]),
        "z": (("response", "z_bin"), result.pdf_z[None]),
        "z_edges": (("response", "z_edge"), result.pdf_edges[None]),
        **extra,
        **series,
        "dz": (("response",), np.array([result.dz])),
        "grid_cells": (("response",), np.array([result.z.size])),
        "max_courant": (("response",), np.array([result.max_courant])),
        "points_used": (("response",), np.array([int(ok.sum())])),
        "probability_used": (("response",), np.array([used])),
        **(_error_estimate_series(path, spec, layout, response, result, z, state) if state is not None else {}),
    }, row)
    return _finish(path, "pdem", index, started, response=response, cells=int(result.z.size),
                   max_courant=result.max_courant, max_band=result.max_band)


def intervals_task(ctx: StudyContext, index: int, *_after: Any, skip_done: bool = True) -> dict[str, Any]:
    """Stage ``intervals``: extreme-value distribution of max|response| (max response if one-sided), exceedance."""
    path, spec, started = ctx.location, ctx.spec, time.perf_counter()
    skipped = _skip(ctx, "intervals", index, ("points",), skip_done)
    if skipped:
        return skipped
    layout = layout_for(spec)
    response = requested = spec.extreme_responses()[index]
    row_index = layout.responses.index(response)
    ok, probability = _completed(path, "points")
    z, _ = _full_rate(path, layout, response, ok)
    limits = spec.pdem.exceedance_limits.get(requested, [])
    settings = spec.pdem

    try:
        result = extreme_value_distribution(z, probability, layout.dt, window=spec.analysis_window(),
                                            limits=limits, n_cells=settings.n_cells,
                                            cells_per_std=settings.cells_per_std, margin=settings.margin,
                                            limiter=settings.limiter, pdf_bins=settings.pdf_bins,
                                            sided=exceedance_side(response))
    except ValueError as error:
        raise ValueError(f"extreme value of {response}: {error}") from None
    width = _limit_width(spec)
    exceedance = np.full(width, np.nan)
    exceedance[:len(limits)] = result.exceedance
    store.write_region(path, "pdem", {
        "extreme_pdf": (("response", "z_bin"), result.pdf[None]),
        "extreme_z": (("response", "z_bin"), result.z[None]),
        "extreme_mean": (("response",), np.array([result.mean])),
        "extreme_std": (("response",), np.array([result.std])),
        "exceedance": (("response", "limit"), exceedance[None]),
    }, {"response": slice(row_index, row_index + 1)})
    return _finish(path, "intervals", index, started, response=response,
                   exceedance=dict(zip(map(float, limits), map(float, result.exceedance), strict=True)))


def mcs_task(ctx: StudyContext, index: int, *_after: Any, skip_done: bool = True) -> dict[str, Any]:
    """Stage ``mcs``: Monte Carlo statistics of one response over the completed samples (display rate)."""
    path, spec, started = ctx.location, ctx.spec, time.perf_counter()
    group = mcs_group(spec)
    skipped = _skip(ctx, "mcs", index, (group,), skip_done)
    if skipped:
        return skipped
    layout = layout_for(spec)
    response = layout.responses[index]
    variable, column = layout.response_index(response)
    ok, _ = _completed(path, group)
    samples = store.read_array(path, group, variable, (slice(None), slice(None), column))[ok]
    result = mcs_statistics(samples, time=layout.display_time, p_target=spec.pdem.p_target,
                            pdf_times=spec.pdf_times(), bins=spec.mcs.bins, pdf_method=spec.mcs.pdf_method)
    names = ("mean", "std", "lower", "upper", "mean_standard_error", "std_standard_error", "lower_standard_error",
             "upper_standard_error")
    store.write_region(path, "mcs", {
        **{name: (("response", "time"), getattr(result, name)[None]) for name in names},
        "histogram": (("response", "pdf_time", "z_bin"), result.pdf[None]),
        "histogram_z": (("response", "z_bin"), result.pdf_z[None]),
        "samples_used": (("response",), np.array([int(ok.sum())])),
    }, {"response": slice(index, index + 1)})
    return _finish(path, "mcs", index, started, response=response, samples=int(ok.sum()))


def comparison_task(ctx: StudyContext, index: int, *_after: Any, skip_done: bool = True) -> dict[str, Any]:
    """Stage ``comparison``: max deviation of PDEM's mean and std from Monte Carlo's, beside MCS's noise."""
    path, spec, started = ctx.location, ctx.spec, time.perf_counter()
    skipped = _skip(ctx, "comparison", index, ("points", "mcs_points"), skip_done)
    if skipped:
        return skipped
    layout = layout_for(spec)
    time_axis = layout.display_time
    pdem = SimpleNamespace(time=time_axis, **{name: store.read_array(path, "pdem", name, index)
                                              for name in ("mean", "std")})
    mcs = SimpleNamespace(time=time_axis, n_samples=int(store.read_array(path, "mcs", "samples_used", index)),
                          **{name: store.read_array(path, "mcs", name, index)
                             for name in ("mean", "std", "mean_standard_error", "std_standard_error")})
    result = compare_pdem_mcs(pdem, mcs, window=spec.analysis_window())
    store.write_region(path, "comparison", {name: (("response",), np.array([result[name]])) for name in
                                            ("mean_deviation", "std_deviation", "mean_standard_error",
                                             "std_standard_error")}, {"response": slice(index, index + 1)})
    return _finish(path, "comparison", index, started, response=layout.responses[index],
                   **{k: v for k, v in result.items() if k != "window"})


def sensitivity_task(ctx: StudyContext, index: int, *_after: Any, skip_done: bool = True) -> dict[str, Any]:
    """Stage ``sensitivity``: max|response| of every case and Δ (Eq. 25) per factor, level and response."""
    path, spec, started = ctx.location, ctx.spec, time.perf_counter()
    skipped = _skip(ctx, "sensitivity", 0, ("points",), skip_done)
    if skipped:
        return skipped
    layout = layout_for(spec)
    settings = spec.sensitivity_settings()
    window = _time_slice(layout.display_time, settings.window)
    status = store.point_status(path, "points")
    peaks = np.full((status.size, len(layout.responses)), np.nan)
    for r, response in enumerate(layout.responses):
        variable, column = layout.response_index(response)
        series = store.read_array(path, "points", variable, (slice(None), slice(None), column))
        ok = status == store.STATUS_OK
        peaks[ok, r] = peak_abs(series[ok], window)
    shaped = peaks.reshape(len(settings.factors), settings.n_levels, len(layout.responses))
    reference = (settings.n_levels + 1) // 2
    with np.errstate(invalid="ignore"):
        delta = delta_percent(shaped, reference)
    store.write_region(path, "sensitivity", {"peak": (("factor", "level", "response"), shaped),
                                             "delta_percent": (("factor", "level", "response"), delta)},
                       {"factor": slice(0, len(settings.factors))})
    return _finish(path, "sensitivity", 0, started)


_TASKS = {"pdem": pdem_task, "intervals": intervals_task, "mcs": mcs_task, "sensitivity": sensitivity_task,
          "limits": limit_stage.limits_task}


def mcs_group(spec: StudySpec) -> str:
    """The point group holding the Monte Carlo samples."""
    return "points" if spec.analysis == "mcs" else "mcs_points"


def _time_slice(time_axis: np.ndarray, window: tuple[float, float] | None) -> slice | None:
    if window is None:
        return None
    k0 = int(np.searchsorted(time_axis, window[0] - 1e-12))
    k1 = int(np.searchsorted(time_axis, window[1] + 1e-12))
    return slice(k0, max(k1, k0 + 1))


def _limit_width(spec: StudySpec) -> int:
    return max([len(v) for v in spec.pdem.exceedance_limits.values()] + [1])


# --------------------------------------------------------------------------- templates
def inverse_units(units: str) -> str:
    """The unit of a density over a quantity of ``units`` (``m`` → ``1/m``, ``m/s^2`` → ``1/(m/s^2)``)."""
    if units == "1":
        return "1"
    return f"1/{units}" if units.isalnum() else f"1/({units})"


def _units(names: list[str], density: bool = False) -> dict[str, str]:
    """Unit attributes of an array stacked over the responses (store.units_attrs): one parseable unit
    when the responses share it, else ``units_coordinate`` (and how to derive a density's unit)."""
    units = {response_units(name) for name in names}
    if len(units) == 1:
        unit = units.pop()
        return {"units": inverse_units(unit) if density else unit}
    return {"units_coordinate": "response_units", **({"units_template": "1/({})"} if density else {})}


def _response_coords(layout: Layout) -> dict[str, Any]:
    """The ``response`` labels (the requested names), ``snapped_response``, ``x`` and the per-response
    units and descriptions (of the snapped name: the actual x)."""
    names, snapped = layout.responses, layout.snapped_responses
    return {
        **labels.name_coordinates("response", names, snapped),
        "response_units": ("response", np.array([response_units(n) for n in names], dtype=object),
                           {"long_name": "SI unit of each response"}),
        "response_long_name": ("response", np.array([labels.response_long_name(n) for n in snapped], dtype=object),
                               {"long_name": "description of the response (a plot label)"}),
        "sign_convention": ("response", np.array([labels.sign_convention(n) for n in snapped], dtype=object),
                            {"long_name": "sign of the response's values and what they are measured from"}),
    }


def _common(units: list[str]) -> str | None:
    distinct = set(units)
    return distinct.pop() if len(distinct) == 1 else None


def _lazy(shape: tuple[int, ...], chunks: tuple[int, ...], fill: float = np.nan):
    import dask.array as da

    return da.full(shape, fill, chunks=chunks)


def write_templates(path: Path, layout: Layout) -> None:
    """Templates of the study's analysis groups (written by the ``design`` stage)."""
    spec = layout.spec
    counts = stage_counts(spec)
    names = layout.responses
    nr, nt = len(names), layout.display_time.size
    time_coord = ("time", layout.display_time, {"units": "s", "long_name": "time (display rate)"})
    units, density = _units(names), _units(names, density=True)
    if "pdem" in counts:
        bins = spec.pdem.pdf_bins
        width = _limit_width(spec)
        limits = np.full((nr, width), np.nan)
        for requested, values in spec.pdem.exceedance_limits.items():
            limits[spec.responses.index(requested), :len(values)] = values
        stat = dict(units)
        data = {
            "pdf": (("response", "time", "z_bin"), _lazy((nr, nt, bins), (1, nt, bins)),
                    {**density, "long_name": "PDEM probability density p(z, t), bin averages"}),
            "mean": (("response", "time"), _lazy((nr, nt), (1, nt)), {**stat, "long_name": "mean of p(z, t) (Eq. 28)"}),
            "std": (("response", "time"), _lazy((nr, nt), (1, nt)),
                    {**stat, "long_name": "standard deviation of p(z, t) (Eq. 28)"}),
            "lower": (("response", "time"), _lazy((nr, nt), (1, nt)),
                      {**stat, "long_name": "lower interval bound z_l at p_target (Eq. 31)"}),
            "upper": (("response", "time"), _lazy((nr, nt), (1, nt)),
                      {**stat, "long_name": "upper interval bound z_u at p_target (Eq. 31)"}),
            "total_probability": (("response", "time"), _lazy((nr, nt), (1, nt)),
                                  {"units": "1", "long_name": "integral of p(z, t) over the grid"}),
            "dz": (("response",), _lazy((nr,), (1,)), {**units, "long_name": "PDEM grid spacing"}),
            "grid_cells": (("response",), _lazy((nr,), (1,), 0), {"units": "1", "long_name": "PDEM grid cells"}),
            "max_courant": (("response",), _lazy((nr,), (1,)), {"units": "1", "long_name": "largest Courant number"}),
            "points_used": (("response",), _lazy((nr,), (1,), 0),
                            {"units": "1", "long_name": "completed points the PDEM summed"}),
            "probability_used": (("response",), _lazy((nr,), (1,)),
                                 {"units": "1", "long_name": "assigned probability of those points (1 - missing)"}),
        }
        if refinement.refining(spec):
            data.update({
                "mean_error_estimate": (("response", "time"), _lazy((nr, nt), (1, nt)),
                                        {**stat, "long_name": "estimated |error| of the mean: moving maximum of "
                                                              "|mean - mean of the previous round| (refinement)"}),
                "std_error_estimate": (("response", "time"), _lazy((nr, nt), (1, nt)),
                                       {**stat, "long_name": "estimated |error| of the std: moving maximum of "
                                                             "|std - std of the previous round| (refinement)"}),
                "pdf_error_estimate": (("response", "time"), _lazy((nr, nt), (1, nt)),
                                       {"units": "1", "long_name": "estimated L1 error of p(z, t): L1 distance from "
                                                                   "the previous round's density (refinement)"}),
            })
        data["cdf"] = (("response", "time", "z_edge"), _lazy((nr, nt, bins + 1), (1, nt, bins + 1)),
                       {"units": "1", "long_name": "CDF of p(z, t) at the bin edges z_edges"})
        levels = list(spec.pdem.quantiles)
        if levels:
            data["quantile_value"] = (("response", "time", "quantile_level"),
                                _lazy((nr, nt, len(levels)), (1, nt, len(levels))),
                                {**stat, "long_name": "quantile of p(z, t) at each CDF level"})
        coords = {**_response_coords(layout), "time": time_coord,
                  "z_bin": ("z_bin", np.arange(bins), {"units": "1", "long_name": "PDF bin index"}),
                  "z": (("response", "z_bin"), _lazy((nr, bins), (1, bins)),
                        {**units, "long_name": "bin centre of the PDF"}),
                  "z_edge": ("z_edge", np.arange(bins + 1), {"units": "1", "long_name": "PDF bin edge index"}),
                  "z_edges": (("response", "z_edge"), _lazy((nr, bins + 1), (1, bins + 1)),
                              {**units, "long_name": "bin edges of the PDF"})}
        if levels:
            coords["quantile_level"] = ("quantile_level", np.array(levels, dtype=float),
                                        {"units": "1", "long_name": "CDF level of the quantile"})
        if "intervals" in counts:
            data.update({
                "extreme_pdf": (("response", "z_bin"), _lazy((nr, bins), (1, bins)),
                                {**density, "long_name": "PDF of the extreme W over the window (W: see extreme_of)"}),
                "extreme_mean": (("response",), _lazy((nr,), (1,)), {**stat, "long_name": "mean of the extreme W"}),
                "extreme_std": (("response",), _lazy((nr,), (1,)), {**stat, "long_name": "std of the extreme W"}),
                "exceedance": (("response", "limit"), _lazy((nr, width), (1, width)),
                               {"units": "1", "long_name": "P(W > limit_value) over the window, W = max|response| "
                                                           "or, for a one-sided response (extreme_of), max response"}),
            })
            coords.update({
                "extreme_z": (("response", "z_bin"), _lazy((nr, bins), (1, bins)),
                              {**units, "long_name": "bin centre of the extreme-value PDF"}),
                "limit": ("limit", np.arange(width), {"units": "1", "long_name": "limit index"}),
                "limit_value": (("response", "limit"), limits, {**units, "long_name": "limit of W"}),
                "extreme_of": ("response", np.array(["max z" if exceedance_side(r) == "upper" else "max|z|"
                                                     for r in names], dtype=object),
                               {"long_name": "the extreme W: max|z| (two-sided) or max z (one-sided)"}),
            })
        dataset = xr.Dataset(data, coords=coords)
        dataset.attrs.update({"long_name": "PDEM of each response", "p_target": spec.pdem.p_target,
                              "density": spec.pdem.density, "kernel_width_factor": spec.pdem.kernel_width_factor,
                              "limiter": spec.pdem.limiter, "stepping": spec.pdem.stepping,
                              "window": list(spec.analysis_window())})
        store.write_template(path, "pdem", dataset)
    if "mcs" in counts:
        display = layout.display_time
        pdf_times = sorted({float(display[int(np.argmin(np.abs(display - t)))]) for t in spec.pdf_times()})
        bins, npdf = spec.mcs.bins, len(pdf_times)
        long = {"mean": "sample mean", "std": "sample standard deviation (n - 1)",
                "lower": "sample quantile at (1 - p_target)/2", "upper": "sample quantile at (1 + p_target)/2"}
        data = {}
        for name, text in long.items():
            data[name] = (("response", "time"), _lazy((nr, nt), (1, nt)), {**units, "long_name": text})
            data[f"{name}_standard_error"] = (("response", "time"), _lazy((nr, nt), (1, nt)),
                                              {**units, "long_name": f"standard error of the {text}"})
        data["histogram"] = (("response", "pdf_time", "z_bin"), _lazy((nr, npdf, bins), (1, npdf, bins)),
                             {**density, "long_name": f"Monte Carlo PDF estimate ({spec.mcs.pdf_method})"})
        data["samples_used"] = (("response",), _lazy((nr,), (1,), 0),
                                {"units": "1", "long_name": "completed samples in the statistics"})
        coords = {**_response_coords(layout), "time": time_coord,
                  "pdf_time": ("pdf_time", np.array(pdf_times), {"units": "s", "long_name": "time of the PDF estimate"}),
                  "z_bin": ("z_bin", np.arange(bins), {"units": "1", "long_name": "histogram bin index"}),
                  "histogram_z": (("response", "z_bin"), _lazy((nr, bins), (1, bins)),
                                  {**units, "long_name": "bin centre of the histogram"})}
        dataset = xr.Dataset(data, coords=coords)
        dataset.attrs.update({"long_name": "Monte Carlo statistics of each response", "p_target": spec.pdem.p_target,
                              "n_samples": spec.mcs.n_samples, "pdf_method": spec.mcs.pdf_method,
                              "seed": spec.mcs.seed})
        store.write_template(path, "mcs", dataset)
    if "comparison" in counts:
        text = {"mean_deviation": "max over the window of |mean_PDEM - mean_MCS| / max|mean_MCS|",
                "std_deviation": "max over the window of |std_PDEM - std_MCS| / max std_MCS",
                "mean_standard_error": "max standard error of the MCS mean / max|mean_MCS|",
                "std_standard_error": "max standard error of the MCS std / max std_MCS"}
        data = {name: (("response",), _lazy((nr,), (1,)), {"units": "1", "long_name": value})
                for name, value in text.items()}
        dataset = xr.Dataset(data, coords=_response_coords(layout))
        dataset.attrs.update({"long_name": "PDEM against Monte Carlo (fractions, not percent)",
                              "window": list(spec.analysis_window())})
        store.write_template(path, "comparison", dataset)
    if "sensitivity" in counts:
        settings = spec.sensitivity_settings()
        ranges = spec.sensitivity_parameters()
        nf, nl = len(settings.factors), settings.n_levels
        values = np.array([np.linspace(ranges.type_spec(f).range_min, ranges.type_spec(f).range_max, nl)
                           for f in settings.factors])
        data = {
            "peak": (("factor", "level", "response"), _lazy((nf, nl, nr), (nf, nl, nr)),
                     {**units, "long_name": "max|response| of the case"}),
            "delta_percent": (("factor", "level", "response"), _lazy((nf, nl, nr), (nf, nl, nr)),
                              {"units": "%", "long_name": "max|response(S_i)| / max|response(S_ref)| x 100 - 100 (Eq. 25)"}),
            "value": (("factor", "level"), values,
                      {**store.units_attrs(_common([PARAMETER_UNITS[f] for f in settings.factors]), "factor_units"),
                       "long_name": "value of the factor at the level"}),
        }
        coords = {**_response_coords(layout),
                  "factor": ("factor", np.array(settings.factors, dtype=object), {"long_name": "factor"}),
                  "factor_units": ("factor", np.array([PARAMETER_UNITS[f] for f in settings.factors], dtype=object),
                                   {"long_name": "SI unit of each factor"}),
                  "level": ("level", np.arange(1, nl + 1), {"units": "1", "long_name": "level i of S_i"})}
        dataset = xr.Dataset(data, coords=coords)
        dataset.attrs.update({"long_name": "one-at-a-time sensitivity (Section 3.2)", "reference_level": (nl + 1) // 2,
                              "window": list(settings.window) if settings.window else "whole run"})
        store.write_template(path, "sensitivity", dataset)


# --------------------------------------------------------------------------- summary
def peak(values: np.ndarray, time_axis: np.ndarray) -> dict[str, float] | None:
    """The value of largest magnitude and when, or None if there is no finite value."""
    finite = np.isfinite(values)
    if not finite.any():
        return None
    k = int(np.argmax(np.where(finite, np.abs(values), -np.inf)))
    return {"value": float(values[k]), "time": float(time_axis[k])}


def _statistics(path: Path, group: str, layout: Layout) -> dict[str, dict]:
    out = {}
    estimated = group == "pdem" and store.has_array(path, group, "std_error_estimate")
    for index, (response, snapped) in enumerate(layout.requested_to_resolved.items()):
        entry: dict[str, Any] = {"snapped": snapped, "units": response_units(response)}
        for name in ("mean", "lower", "upper", "std"):
            entry[f"peak_{name}"] = peak(store.read_array(path, group, name, index), layout.display_time)
        if estimated:
            entry["error_estimate"] = _error_estimate_summary(path, index)
        out[response] = entry
    return out


def _error_estimate_summary(path: Path, index: int) -> dict[str, float | None]:
    """The refinement's error estimate of one response: the std's relative to its peak, the PDF's largest L1."""
    std = store.read_array(path, "pdem", "std", index)
    values = {name: store.read_array(path, "pdem", f"{name}_error_estimate", index) for name in ("mean", "std", "pdf")}
    if not np.isfinite(values["std"]).any():
        return {"mean": None, "std": None, "std_relative": None, "pdf_l1": None}
    return {"mean": float(np.nanmax(values["mean"])), "std": float(np.nanmax(values["std"])),
            "std_relative": float(np.nanmax(values["std"]) / np.nanmax(std)),
            "pdf_l1": float(np.nanmax(values["pdf"]))}


def summarise(path: Path, layout: Layout) -> dict[str, Any]:
    """Per-response figures of the analysis groups for the summary (after every stage ran)."""
    spec = layout.spec
    counts = stage_counts(spec)
    out: dict[str, Any] = {}
    if "pdem" in counts:
        responses = _statistics(path, "pdem", layout)
        for response in spec.extreme_responses():
            index = layout.responses.index(response)
            limits = spec.pdem.exceedance_limits.get(response, [])
            exceedance = store.read_array(path, "pdem", "exceedance", index)
            responses[response]["extreme"] = {
                "mean": float(store.read_array(path, "pdem", "extreme_mean", index)),
                "std": float(store.read_array(path, "pdem", "extreme_std", index)),
                "window": list(spec.analysis_window()),
                "extreme_of": "max z" if exceedance_side(response) == "upper" else "max|z|",
                "exceedance": [{"limit": float(limit), "probability": float(p)}
                               for limit, p in zip(limits, exceedance, strict=False)]}
        out["responses"] = responses
        out["p_target"] = spec.pdem.p_target
    if "mcs" in counts:
        key = "responses" if spec.analysis == "mcs" else "mcs"
        out[key] = _statistics(path, "mcs", layout)
        out["p_target"] = spec.pdem.p_target
    if "comparison" in counts:
        out["comparison"] = {
            response: {name: float(store.read_array(path, "comparison", name, index))
                       for name in ("mean_deviation", "std_deviation", "mean_standard_error", "std_standard_error")}
            for index, response in enumerate(layout.responses)}
    if "sensitivity" in counts:
        out.update(_sensitivity_summary(path, layout))
    missing = 1.0 - float(store.read_array(path, "points", "probability")[
        store.point_status(path, "points") == store.STATUS_OK].sum()) if "pdem" in counts else None
    if missing:
        store.update_group_attrs(path, "pdem", missing_probability=missing,
                                 statistics="conditional on the completed points (probabilities / probability_used)")
    return out


def _sensitivity_summary(path: Path, layout: Layout) -> dict[str, Any]:
    settings = layout.spec.sensitivity_settings()
    reference = (settings.n_levels + 1) // 2
    peaks = store.read_array(path, "sensitivity", "peak")
    delta = store.read_array(path, "sensitivity", "delta_percent")
    responses, table = {}, {}
    for r, (response, snapped) in enumerate(layout.requested_to_resolved.items()):
        responses[response] = {"snapped": snapped, "units": response_units(response),
                               "reference_peak": float(peaks[0, reference - 1, r])}
        table[response] = {factor: [None if not np.isfinite(v) else float(v) for v in delta[f, :, r]]
                           for f, factor in enumerate(settings.factors)}
        spread = {factor: float(np.nanmax(np.abs(delta[f, :, r]))) if np.isfinite(delta[f, :, r]).any() else None
                  for f, factor in enumerate(settings.factors)}
        responses[response]["largest_delta_percent"] = spread
        responses[response]["ranking"] = sorted((f for f in spread if spread[f] is not None),
                                                key=lambda f: -spread[f])
    return {"responses": responses, "sensitivity": {"reference_level": reference, "levels": settings.n_levels,
                                                     "delta_percent": table}}
