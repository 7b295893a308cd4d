"""The plots of a stored study, as PNG bytes (matplotlib, Agg, object-oriented API: thread-safe per figure).

Which plots a study has depends on its analysis and on what its store holds (a cancelled study
keeps the plots of its finished points). Names are ``KIND-K`` with ``K`` the response's index
in the store (0-based, the order of the spec's ``responses``):

======================  ==========================================================  ==================
name                    what                                                        analyses
======================  ==========================================================  ==================
``histories-K``         time histories of every completed point (Fig 10a)           all
``statistics-K``        deterministic: history, peak, RMS and value distribution;   deterministic, mcs
                        mcs: mean, bounds, std over time and the PDF estimates
``pdf-contour-K``       contours of p(z, t) with mean and bounds, and an enlarged   pdem, verification
                        view around the peak (Figs 13, 14)
``pdf-surface-K``       p(z, t) as a surface over a window around the peak (Fig 12) pdem, verification
``pdem-vs-mcs-K``       PDEM against Monte Carlo: mean, std, PDFs (Fig 9)           verification
``extreme-K``           PDF of max|response| (max response if one-sided) and its    where computed
                        exceedance
``sensitivity-K``       max|response| and Δ (Eq. 25) per level and factor           sensitivity
                        (Figs 10c, 11)
``envelope-N``          a zone's envelope along x: the mean and bounds over the     zone selectors
                        window, the running maximum's mean and bounds, and with a   (all but
                        limit its exceedance probability at each position           sensitivity)
                        (N: the zone's index among the zones, group zones/<N + 1>)
``refinement-K``        adaptive refinement: the std with its estimated error band, pdem, verification
                        the PDF's estimated L1 error over time, and every round's   (design.target_error)
                        estimates against its number of points with the targets
``sweep-K``             a sweep: the peak mean, the std and the bounds there, and   sweeps
                        each limit's exceedance probability (± its error) against
                        the swept value (group ``sweep``; a categorical axis for
                        string values; the response's snapped name, or each
                        value's x when their pads differ)
``sweep-envelope-N``    a sweep with zone responses: each value's envelope along x  sweeps with zone
                        (the running maximum's mean and upper bound, and with a     selectors
                        limit the exceedance probability per position), group
                        ``sweep/zones/<N + 1>``
======================  ==========================================================  ==================

A sweep's own study offers only the ``sweep-K`` and ``sweep-envelope-N`` plots; each value's child
study offers its own.

Displayed units: displacements in mm and forces in kN (axis labels say so); everything else SI.
Labels are the human names of ``workers/labels.py`` ("vertical displacement of the rail at x =
37.515 m [mm]"), densities carry their unit ("PDF [1/mm]", on the colour bars too), and every
figure's foot states the response's sign convention beside its stored name.
"""

from __future__ import annotations

import io
from collections.abc import Callable
from dataclasses import dataclass

import matplotlib

matplotlib.use("Agg")

import numpy as np  # noqa: E402
from matplotlib.figure import Figure  # noqa: E402

from service.results import NotAvailable, StoredStudy  # noqa: E402
from workers import labels, store  # noqa: E402
from workers.analysis import exceedance_side  # noqa: E402

#: At most this many histories are drawn in a ``histories`` plot (a random subset beyond it).
MAX_HISTORIES = 200
PNG_SIGNATURE = b"\x89PNG\r\n\x1a\n"


@dataclass(frozen=True)
class PlotInfo:
    """One plot a study offers."""

    name: str
    title: str
    response: str | None
    figure: str


def _scale(units: str) -> tuple[float, str]:
    """Factor and label for showing values of an SI unit."""
    return {"m": (1e3, "mm"), "N": (1e-3, "kN")}.get(units, (1.0, units))


# --------------------------------------------------------------------------- catalogue
def catalog(study: StoredStudy) -> dict[str, PlotInfo]:
    """The plots the study's store can draw now, by name."""
    plots: dict[str, PlotInfo] = {}
    if study.spec.sweep:
        from workers.sweep import sweep_responses, zone_group_name

        if store.has_group(study.path, "sweep"):
            group = store.open_group(study.path, "sweep")[["snapped_response", "x"]].load()
            for k, requested in enumerate(sweep_responses(study.spec)):
                plots[f"sweep-{k}"] = PlotInfo(f"sweep-{k}", f"Against {next(iter(study.spec.sweep))}: "
                                               f"{_sweep_response_name(group, requested)}", requested, "")
        for n, zone in enumerate(study.spec.zones):
            if store.has_group(study.path, zone_group_name(n)):
                plots[f"sweep-envelope-{n}"] = PlotInfo(
                    f"sweep-envelope-{n}", f"Zone {zone.selector}: envelope along x per value of "
                    f"{next(iter(study.spec.sweep))}", zone.selector, "")
        return plots
    analysis = study.analysis
    completed = study.completed_points().size

    def add(kind: str, k: int, title: str, figure: str) -> None:
        name = f"{kind}-{k}"
        plots[name] = PlotInfo(name, f"{title}: {labels.response_long_name(study.snapped[k])}", study.requested[k],
                               figure)

    extreme = set(study.spec.extreme_responses())
    for k, requested in enumerate(study.requested):
        if completed:
            add("histories", k, "Time histories of the simulated points", "Fig 10a")
        if analysis == "deterministic" and completed:
            add("statistics", k, "History, peak and value distribution", "")
        if analysis == "mcs" and study.stage_done("mcs", k):
            add("statistics", k, "Monte Carlo mean, bounds and PDF estimates", "")
        if analysis in ("pdem", "verification") and study.stage_done("pdem", k):
            add("pdf-contour", k, "PDF contours with mean and bounds", "Figs 13-14")
            add("pdf-surface", k, "PDF surface over time", "Fig 12")
            if store.has_array(study.path, "pdem", "std_error_estimate"):
                add("refinement", k, "Adaptive refinement: the error estimates", "")
        if analysis == "verification" and study.stage_done("pdem", k) and study.stage_done("mcs", k):
            add("pdem-vs-mcs", k, "PDEM against Monte Carlo", "Fig 9")
        if requested in extreme:
            index = study.spec.extreme_responses().index(requested)
            if study.stage_done("intervals", index):
                add("extreme", k, "Extreme value distribution and exceedance", "")
        if analysis == "sensitivity" and study.stage_done("sensitivity", 0):
            add("sensitivity", k, "Sensitivity of the peak per level", "Figs 10c, 11")
    for n, zone in enumerate(study.spec.zones):
        if study.stage_done("zones", n):
            name = f"envelope-{n}"
            plots[name] = PlotInfo(name, f"Envelope along x: {labels.response_long_name(zone.selector)}",
                                   zone.selector, "")
    return plots


def render_stored(store_dir: str, study_id: str, name: str) -> bytes:
    """:func:`render` of a study given by its store and id (what the API's plot processes run)."""
    from service.results import open_study

    return render(open_study(store_dir, study_id), name)


def plot_process_init(parent_pid: int) -> None:
    """Initializer of a plot process: exit when the API process that started it is gone (a killed
    API would otherwise leave it behind)."""
    import os
    import threading
    import time

    def watch() -> None:
        while os.getppid() == parent_pid:
            time.sleep(1.0)
        os._exit(0)

    threading.Thread(target=watch, name="tbtss-parent-watch", daemon=True).start()


def warm_up() -> bool:
    """Import what rendering needs (run once in a fresh plot process)."""
    Figure(figsize=(1, 1)).savefig(io.BytesIO(), format="png")
    return True


def render(study: StoredStudy, name: str) -> bytes:
    """The PNG of one of the study's plots.

    Raises
    ------
    NotAvailable
        If the study offers no plot of that name (now).
    """
    buffer = io.BytesIO()
    figure(study, name).savefig(buffer, format="png", dpi=100)
    return buffer.getvalue()


def figure(study: StoredStudy, name: str) -> Figure:
    """The matplotlib figure of one of the study's plots (what :func:`render` draws).

    Raises
    ------
    NotAvailable
        If the study offers no plot of that name (now).
    """
    info = catalog(study).get(name)
    if info is None:
        raise NotAvailable(f"study {study.study_id} has no plot {name!r}")
    kind, k = name.rsplit("-", 1)
    drawn = _DRAW[kind](study, int(k), info)
    response = info.response          # a response, or a zone selector (envelope-N: N counts the zones)
    # the foot of every figure: how the values are signed, and the stored name to select them by
    drawn.supxlabel(f"signs: {labels.sign_convention(response)}    (stored as {response})", fontsize=7,
                    color="0.35", x=0.01, ha="left")
    return drawn


# --------------------------------------------------------------------------- helpers
def _figure(width: float = 9.0, height: float = 5.0) -> Figure:
    return Figure(figsize=(width, height), layout="constrained")


def _zone(ax, study: StoredStudy) -> None:
    t_in, t_out = study.zone_passage
    ax.axvspan(t_in, t_out, color="0.92", zorder=0, label="zone passage")


def _peak_window(time: np.ndarray, values: np.ndarray, half_width: float) -> slice:
    """Indices of a window of ±half_width seconds around the largest |value|."""
    finite = np.where(np.isfinite(values), np.abs(values), -np.inf)
    centre = time[int(np.argmax(finite))]
    k0 = int(np.searchsorted(time, centre - half_width))
    k1 = int(np.searchsorted(time, centre + half_width, side="right"))
    return slice(k0, max(k1, k0 + 2))


def _support(pdf: np.ndarray, fraction: float = 1e-3) -> slice:
    """Bins along the last axis where the density ever exceeds ``fraction`` of its maximum."""
    level = np.nanmax(pdf, axis=tuple(range(pdf.ndim - 1))) if pdf.ndim > 1 else pdf
    keep = np.flatnonzero(level > fraction * np.nanmax(level)) if np.nanmax(level) > 0 else np.arange(level.size)
    if keep.size == 0:
        return slice(0, level.size)
    return slice(max(keep[0] - 2, 0), min(keep[-1] + 3, level.size))


def _block_mean(values: np.ndarray, axis: int, at_most: int) -> np.ndarray:
    """Means over consecutive blocks along an axis, leaving at most ``at_most`` values."""
    n = values.shape[axis]
    size = -(-n // at_most)
    if size <= 1:
        return values
    cut = (n // size) * size
    kept = np.take(values, np.arange(cut), axis=axis)
    shape = list(kept.shape)
    shape[axis:axis + 1] = [cut // size, size]
    return kept.reshape(shape).mean(axis=axis + 1)


def exceedance_curve(z: np.ndarray, pdf: np.ndarray) -> np.ndarray:
    """P(Z > z) at the bin centres ``z`` of a binned density (half of each bin's own mass lies above
    its centre)."""
    dz = float(z[1] - z[0]) if z.size > 1 else 1.0
    mass = np.nan_to_num(pdf) * dz
    return np.clip(1.0 - (np.cumsum(mass) - 0.5 * mass), 0.0, 1.0)


def _label(study: StoredStudy, k: int) -> tuple[float, str]:
    """The display factor and the axis label of response ``k``: its human name and displayed unit."""
    factor, units = _scale(study.units(k))
    return factor, f"{labels.response_long_name(study.snapped[k])} [{units}]"


def _density_label(study: StoredStudy, k: int, what: str = "PDF") -> str:
    """``'PDF [1/mm]'``: a density of response ``k``'s displayed values is per its displayed unit."""
    units = _scale(study.units(k))[1]
    if units == "1":
        return f"{what} [1]"
    return f"{what} [1/{units}]" if units.isalpha() else f"{what} [1/({units})]"


# --------------------------------------------------------------------------- drawings
def _histories(study: StoredStudy, k: int, info: PlotInfo) -> Figure:
    factor, label = _label(study, k)
    time = study.display_time()
    points = study.completed_points()
    if points.size > MAX_HISTORIES:
        points = np.sort(np.random.default_rng(0).choice(points, MAX_HISTORIES, replace=False))
    values = study.histories(k, points=points) * factor
    fig = _figure()
    ax = fig.add_subplot()
    _zone(ax, study)
    if values.shape[0] == 1:
        ax.plot(time, values[0], color="C0", lw=1.0)
    else:
        ax.plot(time, values.T, color="C0", lw=0.5, alpha=max(0.08, min(0.8, 8.0 / values.shape[0])))
    ax.set(xlabel="time [s]", ylabel=label,
           title=f"{info.title} ({values.shape[0]} of {study.point_status().size} points)")
    ax.grid(alpha=0.3)
    return fig


def _statistics(study: StoredStudy, k: int, info: PlotInfo) -> Figure:
    if study.analysis == "deterministic":
        return _deterministic_statistics(study, k, info)
    return _mcs_statistics(study, k, info)


def _deterministic_statistics(study: StoredStudy, k: int, info: PlotInfo) -> Figure:
    factor, label = _label(study, k)
    time = study.display_time()
    values = study.histories(k)[0] * factor
    t_in, t_out = study.zone_passage
    inside = (time >= t_in) & (time <= t_out) & np.isfinite(values)
    window = values[inside] if inside.any() else values[np.isfinite(values)]
    peak = int(np.nanargmax(np.abs(values)))
    mean, rms = float(np.mean(window)), float(np.sqrt(np.mean(window ** 2)))
    fig = _figure(11, 4.5)
    ax, hist = fig.subplots(1, 2, width_ratios=(2.2, 1))
    _zone(ax, study)
    ax.plot(time, values, lw=1.0, color="C0")
    ax.plot(time[peak], values[peak], "o", color="C3", label=f"peak {values[peak]:.4g} at {time[peak]:.3f} s")
    ax.axhline(mean, color="k", lw=0.8, ls="--", label=f"mean over the zone {mean:.4g}")
    ax.set(xlabel="time [s]", ylabel=label, title=info.title)
    ax.legend(loc="best", fontsize=8)
    ax.grid(alpha=0.3)
    hist.hist(window, bins=40, density=True, orientation="horizontal", color="C0", alpha=0.7)
    hist.axhline(mean, color="k", lw=0.8, ls="--")
    hist.axhline(rms, color="C2", lw=0.8, ls=":", label=f"RMS {rms:.4g}")
    hist.set(xlabel="density over the zone passage", title="value distribution in time")
    hist.legend(loc="best", fontsize=8)
    hist.sharey(ax)
    return fig


def _read_stats(study: StoredStudy, group: str, k: int) -> dict[str, np.ndarray]:
    return {name: store.read_array(study.path, group, name, k) for name in ("mean", "std", "lower", "upper")}


def _mcs_statistics(study: StoredStudy, k: int, info: PlotInfo) -> Figure:
    factor, label = _label(study, k)
    time = study.display_time("mcs")
    stats = _read_stats(study, "mcs", k)
    histogram = store.read_array(study.path, "mcs", "histogram", k)
    z = store.read_array(study.path, "mcs", "histogram_z", k)
    pdf_times = store.read_array(study.path, "mcs", "pdf_time")
    fig = _figure(11, 7)
    grid = fig.add_gridspec(2, max(len(pdf_times), 1))
    ax = fig.add_subplot(grid[0, :])
    _zone(ax, study)
    p = study.spec.pdem.p_target
    ax.fill_between(time, stats["lower"] * factor, stats["upper"] * factor, color="C0", alpha=0.25,
                    label=f"[lower, upper] at p = {p:g}")
    ax.plot(time, stats["mean"] * factor, color="C0", lw=1.0, label="mean")
    twin = ax.twinx()
    twin.plot(time, stats["std"] * factor, color="C1", lw=0.8, label="std")
    twin.set_ylabel(f"std [{_scale(study.units(k))[1]}]", color="C1")
    for t in pdf_times:
        ax.axvline(t, color="0.5", lw=0.6, ls=":")
    ax.set(xlabel="time [s]", ylabel=label, title=info.title)
    ax.legend(loc="upper left", fontsize=8)
    ax.grid(alpha=0.3)
    for j, t in enumerate(pdf_times):
        sub = fig.add_subplot(grid[1, j])
        width = (z[1] - z[0]) * factor if z.size > 1 else 1.0
        sub.bar(z * factor, histogram[j] / factor, width=width, color="C0", alpha=0.6)
        sub.set(xlabel=label, ylabel=_density_label(study, k), title=f"t = {t:.3f} s")
    return fig


def _pdem(study: StoredStudy, k: int) -> tuple[np.ndarray, np.ndarray, np.ndarray, dict[str, np.ndarray]]:
    time = study.display_time("pdem")
    pdf = store.read_array(study.path, "pdem", "pdf", k)
    z = store.read_array(study.path, "pdem", "z", k)
    return time, z, pdf, _read_stats(study, "pdem", k)


def _contour_panel(ax, time, z, pdf, stats, factor, window: slice, p_target: float, zoom: bool,
                   density_label: str) -> None:
    band = _support(pdf[window])
    if zoom:
        # the enlarged view spans the bounds, with half their largest width on either side
        low, high = np.nanmin(stats["lower"][window]), np.nanmax(stats["upper"][window])
        width = np.nanmax(stats["upper"][window] - stats["lower"][window])
        inside = np.flatnonzero((z >= low - width) & (z <= high + width))
        if inside.size >= 2:
            band = slice(max(band.start, inside[0]), min(band.stop, inside[-1] + 1))
    t, zz, density = time[window], z[band] * factor, pdf[window][:, band] / factor
    # the start from rest is a point mass whose density dwarfs the rest: colour up to a high quantile
    top = float(np.nanquantile(density[density > 0], 0.995)) if (density > 0).any() else 1.0
    levels = np.linspace(0.0, top, 16)
    filled = ax.contourf(t, zz, np.clip(density, 0, top).T, levels=levels, cmap="viridis", extend="max")
    ax.plot(t, stats["mean"][window] * factor, color="w", lw=1.0, label="mean")
    ax.plot(t, stats["lower"][window] * factor, color="C3", lw=0.9, ls="--", label=f"bounds, p = {p_target:g}")
    ax.plot(t, stats["upper"][window] * factor, color="C3", lw=0.9, ls="--")
    ax.set_xlabel("time [s]")
    ax.figure.colorbar(filled, ax=ax, label=density_label)


def _pdf_contour(study: StoredStudy, k: int, info: PlotInfo) -> Figure:
    factor, label = _label(study, k)
    time, z, pdf, stats = _pdem(study, k)
    p = study.spec.pdem.p_target
    fig = _figure(12, 5)
    full, zoom = fig.subplots(1, 2, width_ratios=(1.6, 1))
    _contour_panel(full, time, z, pdf, stats, factor, slice(None), p, zoom=False, density_label=_density_label(study, k))
    full.set(ylabel=label, title=f"{info.title} (density: {study.spec.pdem.density})")
    full.legend(loc="lower right", fontsize=8)
    estimate = _estimate_note(study, k)
    if estimate:
        full.text(0.01, 0.01, estimate, transform=full.transAxes, va="bottom", fontsize=8, color="w")
    window = _peak_window(time, stats["mean"], 0.01 * (time[-1] - time[0]))
    _contour_panel(zoom, time, z, pdf, stats, factor, window, p, zoom=True, density_label=_density_label(study, k))
    zoom.set(title="enlarged around the peak of the mean")
    return fig


def _estimate_note(study: StoredStudy, k: int) -> str:
    """'n = 27 points (refined): std error ≤ 5.7 % of its peak, PDF L1 ≤ 0.60' (empty: not refined)."""
    if not store.has_array(study.path, "pdem", "std_error_estimate"):
        return ""
    std = store.read_array(study.path, "pdem", "std", k)
    error = store.read_array(study.path, "pdem", "std_error_estimate", k)
    pdf = store.read_array(study.path, "pdem", "pdf_error_estimate", k)
    n = int(store.read_array(study.path, "pdem", "points_used", k))
    if not np.isfinite(error).any():
        return f"n = {n} points (refined; one round: no estimate)"
    return (f"n = {n} points (refined): std error ≤ {100 * np.nanmax(error) / np.nanmax(std):.2g} % of its peak, "
            f"PDF L1 ≤ {np.nanmax(pdf):.2g} (estimates)")


def _refinement(study: StoredStudy, k: int, info: PlotInfo) -> Figure:
    """The std ± its estimated error, the PDF's estimated L1 error over time, and the rounds."""
    factor, label = _label(study, k)
    time = study.display_time("pdem")
    std = store.read_array(study.path, "pdem", "std", k) * factor
    error = store.read_array(study.path, "pdem", "std_error_estimate", k) * factor
    pdf_error = store.read_array(study.path, "pdem", "pdf_error_estimate", k)
    group = store.open_group(study.path, "refinement").load()
    target = study.spec.design.target_error
    fig = _figure(12, 7)
    grid = fig.add_gridspec(2, 2)
    top = fig.add_subplot(grid[0, :])
    _zone(top, study)
    top.fill_between(time, std - error, std + error, color="C1", alpha=0.3, label="std ± estimated error")
    top.plot(time, std, color="C1", lw=0.9, label="std")
    top.set(xlabel="time [s]", ylabel=f"std [{_scale(study.units(k))[1]}]", title=f"{info.title}\n{label}")
    top.legend(loc="upper left", fontsize=8, title=_estimate_note(study, k), title_fontsize=8)
    top.grid(alpha=0.3)
    left = fig.add_subplot(grid[1, 0])
    left.plot(time, pdf_error, color="C0", lw=0.9, label="estimated L1 error of p(z, t)")
    if target.pdf_l1 is not None:
        left.axhline(target.pdf_l1, color="C3", ls="--", lw=0.8, label=f"target {target.pdf_l1:g}")
    left.set(xlabel="time [s]", ylabel="L1 [-]", title="PDF error estimate")
    left.legend(fontsize=8)
    left.grid(alpha=0.3)
    right = fig.add_subplot(grid[1, 1])
    n = group.n_points.values
    for name, what, goal in (("std_estimate", "std (relative)", target.std),
                             ("pdf_estimate", "PDF L1", target.pdf_l1)):
        values = group[name].values[:, k]
        line, = right.loglog(n, values, "o-", label=what)
        if goal is not None:
            right.axhline(goal, color=line.get_color(), ls="--", lw=0.8)
    right.set(xlabel="points of the round", ylabel="estimate (dashed: target)", title="rounds")
    right.legend(fontsize=8)
    right.grid(alpha=0.3, which="both")
    return fig


def _pdf_surface(study: StoredStudy, k: int, info: PlotInfo) -> Figure:
    from mpl_toolkits.mplot3d import Axes3D  # noqa: F401 - registers the 3d projection

    factor, label = _label(study, k)
    time, z, pdf, stats = _pdem(study, k)
    window = _peak_window(time, stats["mean"], 0.06 * (time[-1] - time[0]))
    band = _support(pdf[window])
    # block averages (not a stride) so that a narrow density keeps its mass on the coarser grid
    t = _block_mean(time[window], 0, 80)
    zz = _block_mean(z[band], 0, 100) * factor
    density = _block_mean(_block_mean(pdf[window][:, band], 0, 80), 1, 100) / factor
    fig = _figure(9, 7)
    ax = fig.add_subplot(projection="3d")
    grid_t, grid_z = np.meshgrid(t, zz, indexing="ij")
    ax.plot_surface(grid_t, grid_z, density, cmap="viridis", rstride=1, cstride=1, linewidth=0, antialiased=False)
    ax.set(xlabel="time [s]", ylabel=label, zlabel=_density_label(study, k), title=info.title)
    ax.view_init(elev=30, azim=-60)
    return fig


def _pdem_vs_mcs(study: StoredStudy, k: int, info: PlotInfo) -> Figure:
    factor, label = _label(study, k)
    time, z, pdf, pdem = _pdem(study, k)
    mcs = _read_stats(study, "mcs", k)
    mcs_time = study.display_time("mcs")
    pdf_times = store.read_array(study.path, "mcs", "pdf_time")
    histogram = store.read_array(study.path, "mcs", "histogram", k)
    hz = store.read_array(study.path, "mcs", "histogram_z", k)
    n_mcs = int(store.read_array(study.path, "mcs", "samples_used", k))
    n_pdem = int(store.read_array(study.path, "pdem", "points_used", k))
    deviation = {name: float(store.read_array(study.path, "comparison", name, k))
                 for name in ("mean_deviation", "std_deviation")} if study.stage_done("comparison", k) else {}
    fig = _figure(12, 8)
    grid = fig.add_gridspec(2, max(2, len(pdf_times)))
    mean_ax = fig.add_subplot(grid[0, : grid.ncols // 2])
    std_ax = fig.add_subplot(grid[0, grid.ncols // 2:])
    for ax, name in ((mean_ax, "mean"), (std_ax, "std")):
        _zone(ax, study)
        ax.plot(time, pdem[name] * factor, color="C0", lw=1.0, label=f"PDEM ({n_pdem} points)")
        ax.plot(mcs_time, mcs[name] * factor, color="C3", lw=0.9, ls="--", label=f"MCS ({n_mcs} samples)")
        text = f", max deviation {100 * deviation[name + '_deviation']:.2f} %" if deviation else ""
        ax.set(xlabel="time [s]", ylabel=f"{name} of {label}", title=f"{name}{text}")
        ax.legend(loc="best", fontsize=8)
        ax.grid(alpha=0.3)
    for j, t in enumerate(pdf_times):
        ax = fig.add_subplot(grid[1, j])
        i = int(np.argmin(np.abs(time - t)))
        width = (hz[1] - hz[0]) * factor if hz.size > 1 else 1.0
        ax.bar(hz * factor, histogram[j] / factor, width=width, color="C3", alpha=0.35, label="MCS")
        band = _support(pdf[i])
        ax.plot(z[band] * factor, pdf[i][band] / factor, color="C0", lw=1.0, label="PDEM")
        ax.set(xlabel=label, ylabel=_density_label(study, k), title=f"t = {time[i]:.3f} s")
        ax.legend(loc="best", fontsize=8)
    fig.suptitle(info.title)
    return fig


def _extreme(study: StoredStudy, k: int, info: PlotInfo) -> Figure:
    factor, label = _label(study, k)
    pdf = store.read_array(study.path, "pdem", "extreme_pdf", k)
    z = store.read_array(study.path, "pdem", "extreme_z", k)
    limits = store.read_array(study.path, "pdem", "limit_value", k)
    exceedance = store.read_array(study.path, "pdem", "exceedance", k)
    survival = exceedance_curve(z, pdf)
    floor = 1e-6
    window = study.spec.analysis_window()
    shown = np.isfinite(limits) & np.isfinite(exceedance)
    band = _support(pdf)
    # the exceedance panel spans the density's support and every computed limit
    span = np.flatnonzero((z >= min(z[band.start], *limits[shown])) & (z <= max(z[band.stop - 1], *limits[shown]))) \
        if shown.any() else np.arange(band.start, band.stop)
    fig = _figure(11, 4.5)
    left, right = fig.subplots(1, 2)
    left.plot(z[band] * factor, pdf[band] / factor, color="C0")
    # a one-sided limit (ΔP/P, Q/P) is on the signed response's maximum
    extreme = "max response" if exceedance_side(study.responses[k]) == "upper" else "max |response|"
    left.set(xlabel=f"{extreme} over {window[0]:.3f}-{window[1]:.3f} s [{_scale(study.units(k))[1]}]",
             ylabel=_density_label(study, k), title="distribution of the extreme value")
    left.grid(alpha=0.3)
    right.semilogy(z[span] * factor, np.maximum(survival[span], floor), color="C0", label="1 - CDF")
    if shown.any():
        right.semilogy(limits[shown] * factor, np.maximum(exceedance[shown], floor), "o", color="C3",
                       label="computed limits")
        for limit, value in zip(limits[shown], exceedance[shown], strict=True):
            right.annotate(f"{value:.3g}", (limit * factor, max(value, floor)), fontsize=8,
                           textcoords="offset points", xytext=(4, 4))
    right.set_ylim(floor * 0.5, 2.0)
    right.set(xlabel=f"limit [{_scale(study.units(k))[1]}]", ylabel=f"P({extreme} > limit)",
              title="exceedance probability")
    right.legend(loc="best", fontsize=8)
    right.grid(alpha=0.3, which="both")
    fig.suptitle(info.title)
    return fig


def _sensitivity(study: StoredStudy, k: int, info: PlotInfo) -> Figure:
    factor, label = _label(study, k)
    peak = store.read_array(study.path, "sensitivity", "peak")[:, :, k]
    delta = store.read_array(study.path, "sensitivity", "delta_percent")[:, :, k]
    factors = [str(f) for f in store.read_array(study.path, "sensitivity", "factor")]
    levels = store.read_array(study.path, "sensitivity", "level")
    fig = _figure(12, 4.8)
    left, right = fig.subplots(1, 2)
    for f, name in enumerate(factors):
        left.plot(levels, peak[f] * factor, "o-", ms=3, label=name)
        right.plot(levels, delta[f], "o-", ms=3, label=name)
    ticks = [f"S{int(level)}" for level in levels]
    for ax in (left, right):
        ax.set_xticks(levels, ticks, fontsize=8)
        ax.set_xlabel("level")
        ax.grid(alpha=0.3)
        ax.legend(loc="best", fontsize=8)
    reference = int(study.spec.sensitivity_settings().n_levels + 1) // 2
    name, units = label.rsplit(" [", 1)
    left.set(ylabel=f"max |{name}| [{units}", title=info.title)
    right.set(ylabel=f"Δ [%] against S{reference} (Eq. 25)", title="change of the peak per level")
    right.axhline(0.0, color="k", lw=0.6)
    return fig


def _envelope(study: StoredStudy, n: int, info: PlotInfo) -> Figure:
    from workers.zones import group_name

    zone = store.open_group(study.path, group_name(n)).drop_vars(["mean", "std", "lower", "upper"]).load()
    factor, unit = _scale(str(zone.attrs["units"]))
    x = zone.position.values
    scale = {"both": "|z|", "upper": "z", "lower": "-z"}[str(zone.attrs["side"])]
    limited = "exceedance_probability" in zone
    fig = _figure(10, 8.5 if limited else 6.0)
    axes = fig.subplots(3 if limited else 2, 1, sharex=True)
    top, middle = axes[0], axes[1]
    top.fill_between(x, zone.lower_min.values * factor, zone.upper_max.values * factor, color="C0", alpha=0.2,
                     label=f"bounds over the window (p_target = {zone.attrs['p_target']:g})")
    top.plot(x, zone.mean_max.values * factor, color="C0", label="largest mean")
    top.plot(x, zone.mean_min.values * factor, color="C0", ls="--", label="smallest mean")
    top.set(ylabel=f"{zone.attrs['variable']} [{unit}]", title="envelope of the statistics over the window")
    middle.fill_between(x, zone.maximum_lower.values * factor, zone.maximum_upper.values * factor, color="C1",
                        alpha=0.25, label="bounds of W")
    middle.plot(x, zone.maximum_mean.values * factor, color="C1", label="mean of W")
    limit = zone.attrs.get("limit")
    if limited and limit != "none":
        value = float(limit) * factor * (-1.0 if zone.attrs["side"] == "lower" else 1.0)
        middle.axhline(value, color="C3", lw=1.0, label=f"limit on {scale}")
    middle.set(ylabel=f"W = max {scale} [{unit}]", title="running maximum over the window at each position")
    if limited:
        bottom = axes[2]
        floor = 1e-4
        p = zone.exceedance_probability.values
        bottom.errorbar(x, np.maximum(p, floor), yerr=zone.standard_error.values, fmt="o", ms=3, color="C3",
                        label="points (± binomial error)")
        if np.isfinite(zone.pdem_exceedance.values).any():
            bottom.plot(x, np.maximum(zone.pdem_exceedance.values, floor), color="C2", label="GDEE of W")
        bottom.set_yscale("log")
        bottom.set_ylim(floor * 0.5, 2.0)
        bottom.set(ylabel="P(W beyond the limit)", title="exceedance probability at each position")
    axes[-1].set_xlabel("x from the start of the random zone [m]")
    for ax in axes:
        ax.grid(alpha=0.3)
        ax.legend(loc="best", fontsize=8)
    fig.suptitle(info.title)
    return fig


def _sweep_response_name(group, response: str) -> str:
    """The human name of a requested ``response`` in a sweep's plot (title and axis). As the other plots
    name theirs: by its snapped name (the pad or mid-bay selected, ``at x = 10.148 m``) when every value
    that was designed selected the same one; else (a sweep of the track's geometry) by the requested
    name with each value's x. ``group``: the ``sweep`` group (``snapped_response``, ``x``)."""
    snapped = [str(v) for v in group.snapped_response.sel(response=response).values]
    distinct = list(dict.fromkeys(name for name in snapped if name))
    if len(distinct) == 1:
        return labels.response_long_name(distinct[0])
    requested = labels.response_long_name(response)
    if not distinct:                    # no value designed yet
        return requested
    xs = ", ".join(f"{float(x):.3f}" for x in group.x.sel(response=response).values if np.isfinite(x))
    return f"{requested} (per value at x = {xs} m)"


def _sweep_axis(group) -> tuple[np.ndarray, list[str] | None]:
    """x positions of the sweep's values and, for string values, their labels (a categorical axis)."""
    values = group.sweep.values
    if values.dtype.kind not in "iuf":      # strings (object, numpy's StringDType "T", fixed "U")
        return np.arange(values.size, dtype=float), [str(v) for v in values]
    return values.astype(float), None


def _label_sweep_axis(ax, group, categories: list[str] | None) -> None:
    if categories is not None:
        ax.set_xticks(np.arange(len(categories)), categories)
        ax.set_xlim(-0.5, len(categories) - 0.5)
        ax.set_xlabel(str(group.sweep.attrs["long_name"]))
    else:
        ax.set_xlabel(f"{group.sweep.attrs['long_name']} [{group.sweep.attrs['units']}]")


def _sweep(study: StoredStudy, k: int, info: PlotInfo) -> Figure:
    from workers.sweep import sweep_responses

    group = store.open_group(study.path, "sweep").load()
    response = sweep_responses(study.spec)[k]
    figures = group.sel(response=response)
    factor, unit = _scale(str(figures.response_units.values))
    x, categories = _sweep_axis(group)
    limited = "exceedance_probability" in group
    fig = _figure(9, 8.0 if limited else 5.0)
    axes = np.atleast_1d(fig.subplots(2 if limited else 1, 1, sharex=True))
    top = axes[0]
    mean = figures.peak_mean.values * factor
    top.fill_between(x, figures.lower_at_peak.values * factor, figures.upper_at_peak.values * factor, color="C0",
                     alpha=0.2, label="bounds at the peak")
    top.errorbar(x, mean, yerr=figures.std_at_peak.values * factor, fmt="o" if categories else "o-", color="C0",
                 capsize=3,
                 label="peak mean ± std")
    top.set(ylabel=f"{_sweep_response_name(group, response)} [{unit}]", title="largest |mean| of each value")
    if limited:
        bottom = axes[1]
        floor = 1e-4
        for j, name in enumerate(group.limit.values):
            p = group.exceedance_probability.values[:, j]
            bottom.errorbar(x, np.maximum(p, floor), yerr=group.standard_error.values[:, j],
                            fmt="o" if categories else "o-", ms=4,
                            capsize=3, color=f"C{j + 1}", label=f"P({name} exceeded) ± error")
        bottom.set_yscale("log")
        bottom.set_ylim(floor * 0.5, 2.0)
        bottom.set(ylabel="exceedance probability", title="limits over the passage")
    _label_sweep_axis(axes[-1], group, categories)
    for ax in axes:
        ax.grid(alpha=0.3)
        ax.legend(loc="best", fontsize=8)
    fig.suptitle(info.title)
    return fig


def _sweep_envelope(study: StoredStudy, n: int, info: PlotInfo) -> Figure:
    from workers.sweep import zone_group_name

    zone = store.open_group(study.path, zone_group_name(n)).load()
    factor, unit = _scale(str(zone.attrs["units"]))
    x = zone.position.values
    scale = {"both": "|z|", "upper": "z", "lower": "-z"}.get(str(zone.attrs["side"]), "z")
    limited = "exceedance_probability" in zone
    fig = _figure(10, 7.5 if limited else 4.5)
    axes = np.atleast_1d(fig.subplots(2 if limited else 1, 1, sharex=True))
    top = axes[0]
    for k, value in enumerate(zone.sweep.values):
        shown = str(value) if zone.sweep.values.dtype.kind not in "iuf" else \
            f"{float(value):g} {zone.sweep.attrs['units']}"
        top.plot(x, zone.maximum_mean.values[k] * factor, color=f"C{k}", label=f"{shown}: mean of W")
        top.plot(x, zone.maximum_upper.values[k] * factor, color=f"C{k}", ls="--", label=f"{shown}: upper bound")
        if limited:
            floor = 1e-4
            axes[1].errorbar(x, np.maximum(zone.exceedance_probability.values[k], floor),
                             yerr=zone.standard_error.values[k], fmt="o-", ms=3, color=f"C{k}", label=shown)
    top.set(ylabel=f"W = max {scale} [{unit}]", title=f"running maximum at each position, per value of "
                                                      f"{zone.sweep.attrs['long_name']}")
    limit = zone.attrs.get("limit")
    if limited and limit != "none":
        top.axhline(float(limit) * factor * (-1.0 if zone.attrs["side"] == "lower" else 1.0), color="k", lw=1.0,
                    label=f"limit on {scale}")
        axes[1].set_yscale("log")
        axes[1].set_ylim(1e-4 * 0.5, 2.0)
        axes[1].set(ylabel="P(W beyond the limit)", title="exceedance probability at each position")
    axes[-1].set_xlabel("x from the start of the random zone [m]")
    for ax in axes:
        ax.grid(alpha=0.3)
        ax.legend(loc="best", fontsize=7, ncol=2)
    fig.suptitle(info.title)
    return fig


_DRAW: dict[str, Callable[[StoredStudy, int, PlotInfo], Figure]] = {
    "histories": _histories,
    "statistics": _statistics,
    "pdf-contour": _pdf_contour,
    "pdf-surface": _pdf_surface,
    "refinement": _refinement,
    "pdem-vs-mcs": _pdem_vs_mcs,
    "extreme": _extreme,
    "sensitivity": _sensitivity,
    "envelope": _envelope,
    "sweep": _sweep,
    "sweep-envelope": _sweep_envelope,
}
