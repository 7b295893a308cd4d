"""The report's figures: the service's own plots (``service.plots``) as files, and small paper-style
figures drawn with matplotlib's object API."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
from matplotlib.colors import to_rgba
from matplotlib.figure import Figure

from scripts.paper.analyses import find_response
from scripts.paper.studies import Study

MM = 1e3


def _figure(width: float, height: float) -> Figure:
    return Figure(figsize=(width, height), layout="constrained")


def _save(fig: Figure, folder: Path, name: str) -> str:
    folder.mkdir(parents=True, exist_ok=True)
    fig.savefig(folder / name, dpi=110)
    return name


def service_plot(study: Study, name: str, folder: Path, prefix: str) -> str:
    """One of the study's own plots (``service.plots``, the REST service's and ``tbtss report``'s), as a file."""
    from service import plots, results

    folder.mkdir(parents=True, exist_ok=True)
    filename = f"{prefix}-{name}.png"
    (folder / filename).write_bytes(plots.render(results.open_study(study.path.parent, study.study_id), name))
    return filename


def display_scale(requested: str) -> tuple[float, str]:
    variable = requested.split(":")[0]
    return (MM, "mm") if variable == "displacement" else (1.0, "m/s²")


def display_label(requested: str) -> str:
    variable, target = requested.split(":")
    what = {"car1.body.z": "car body (car 1)"}.get(target, target.split(".")[0])
    return f"{what} {variable} [{display_scale(requested)[1]}]"


def figure_irregularity(sample: dict, folder: Path) -> str:
    fig = _figure(11, 3.8)
    left, right = fig.subplots(1, 2, width_ratios=(1.8, 1))
    left.plot(sample["x"], sample["z"] * MM, lw=0.8)
    left.set(xlabel="x of the front wheel from the zone start [m]", ylabel="vertical irregularity [mm]",
             title=f"Fig. 8: the sample ({sample['spectrum']}, seed {sample['seed']}, "
                   f"{sample['band'][0]}–{sample['band'][1]} rad/m)")
    left.axvspan(0, 60, color="0.9", zorder=0, label="random zone")
    left.legend(loc="upper right", fontsize=8)
    left.grid(alpha=0.3)
    wavelength = 2 * math.pi / sample["wavenumber"]
    right.loglog(wavelength, sample["power"] * MM ** 2, ".", ms=2)
    long_wavelengths = sorted(2 * math.pi / k for k in sample["long_band"])
    band = f"{long_wavelengths[0]:.0f}–{long_wavelengths[1]:.0f} m"
    right.axvspan(*long_wavelengths, color="C1", alpha=0.2, label=band)
    right.set(xlabel="wavelength [m]", ylabel="variance per harmonic [mm²]",
              title=f"{100 * sample['long_fraction_sample']:.0f} % of the sample's variance in {band}")
    right.legend(fontsize=8)
    right.grid(alpha=0.3, which="both")
    return _save(fig, folder, "fig08-irregularity.png")


def figure_pdem_mcs(ver: dict, folder: Path) -> str:
    """Fig. 9's layout: mean and std of each response, PDEM at the design's n against MCS."""
    responses = list(ver["responses"])
    fig = _figure(12, 3.4 * len(responses))
    axes = fig.subplots(len(responses), 2, squeeze=False)
    t0, t1 = ver["window"]
    letters = iter("abcdefgh")
    for row, requested in zip(axes, responses, strict=True):
        entry = ver["responses"][requested]
        mcs, pdem = entry["mcs"], entry["pdem"]
        factor, _ = display_scale(requested)
        for ax, name in zip(row, ("mean", "std"), strict=True):
            ax.axvspan(t0, t1, color="0.93", zorder=0)
            ax.plot(pdem.time, getattr(pdem, name) * factor, color="C0", lw=1.0, label=f"PDEM ({pdem.n} points)")
            ax.plot(mcs.time, getattr(mcs, name) * factor, color="C3", lw=0.8, ls="--",
                    label=f"MCS ({mcs.n_samples} samples)")
            c = entry["stored"]
            ax.set(xlabel="time [s]", ylabel=f"{name} of the {display_label(requested)}",
                   title=f"({next(letters)}) {name}: max deviation {100 * c[f'{name}_deviation']:.2f} % "
                         f"(MCS s.e. {100 * c[f'{name}_standard_error']:.2f} %)")
            ax.legend(fontsize=7, loc="lower right")
            ax.grid(alpha=0.3)
    fig.suptitle("Fig. 9: PDEM against Monte Carlo (grey: the random zone's passage, over which the deviation is taken)")
    return _save(fig, folder, "fig09-mean-std.png")


def _envelope(t: np.ndarray, values: np.ndarray, width: float) -> tuple[np.ndarray, np.ndarray]:
    """Block maxima of values over blocks of ``width`` seconds (times: block centres), for legible log plots."""
    size = max(1, int(round(width / (t[1] - t[0]))))
    m = values.size // size * size
    return t[:m].reshape(-1, size).mean(axis=1), values[:m].reshape(-1, size).max(axis=1)


def figure_deviation(ver: dict, folder: Path, envelope: float = 0.01) -> str:
    """|PDEM − exact| at each n, |MCS − exact| and |PDEM − MCS| over the zone passage, % of the exact maximum
    (maxima over ``envelope``-second blocks)."""
    responses = list(ver["responses"])
    fig = _figure(12, 7.5)
    axes = fig.subplots(2, len(responses), squeeze=False)
    t0, t1 = ver["window"]
    for j, requested in enumerate(responses):
        entry = ver["responses"][requested]
        mcs, exact = entry["mcs"], entry["exact"]
        inside = (exact.time >= t0) & (exact.time <= t1)
        t = exact.time[inside]
        for i, name in enumerate(("mean", "std")):
            ax = axes[i, j]
            scale = np.abs(getattr(exact, name)[inside]).max()
            se = getattr(mcs, f"{name}_standard_error")[inside]
            ax.fill_between(*_envelope(t, 100 * se / scale, envelope), color="0.85", label="MCS standard error")
            for k, (n, row) in enumerate(sorted(entry["sizes"].items())):
                deviation = np.abs(getattr(row["pdem"], name) - getattr(exact, name))[inside]
                ax.plot(*_envelope(t, 100 * deviation / scale, envelope), lw=0.8, color=f"C{k}",
                        label=f"PDEM n = {n} − exact")
            ax.plot(*_envelope(t, 100 * np.abs(getattr(mcs, name) - getattr(exact, name))[inside] / scale, envelope),
                    lw=0.8, color="k", label=f"MCS ({mcs.n_samples}) − exact")
            ax.plot(*_envelope(t, 100 * np.abs(getattr(entry["pdem"], name) - getattr(mcs, name))[inside] / scale,
                               envelope), lw=0.8, color="m", ls="--", label=f"PDEM n = {entry['pdem'].n} − MCS")
            ax.axhline(1.0, color="k", lw=0.7, ls=":")
            ax.set(xlabel="time [s]", ylabel=f"|deviation| of the {name} [% of max]", yscale="log",
                   ylim=(1e-3, 30), title=requested)
            ax.grid(alpha=0.3, which="both")
            if i == j == 0:
                ax.legend(fontsize=6.5, ncols=2, loc="lower left")
    fig.suptitle(f"Deviations over the zone passage, as % of the largest exact value; maxima over {1000 * envelope:g} ms "
                 "(dotted: 1 %)")
    return _save(fig, folder, "fig09-deviation-over-time.png")


def figure_histories_zoom(study: Study, sens: dict, folder: Path, half_width: float = 0.06) -> str:
    """Fig. 10(b): the 78 rail displacement histories around the largest |value| of the reference case,
    coloured by the factor varied (darker: higher level)."""
    requested = find_response(study.spec.responses, "displacement:rail.z")
    factors = [str(f) for f in study.array("points", "factor")]
    levels = study.array("points", "level")
    time = study.time()
    series = study.history(requested)
    reference = sens["reference"]
    q = next(i for i in range(len(factors)) if levels[i] == reference)
    k = int(np.argmax(np.abs(series[q])))
    keep = (time >= time[k] - half_width) & (time <= time[k] + half_width)
    fig = _figure(11, 4.6)
    ax = fig.subplots()
    n_levels = int(levels.max())
    for f, name in enumerate(sens["factors"]):
        for i in np.flatnonzero(np.array(factors) == name):
            shade = 0.35 + 0.65 * (levels[i] - 1) / max(1, n_levels - 1)
            ax.plot(time[keep], series[i, keep] * MM, color=to_rgba(f"C{f}", shade), lw=0.8,
                    label=name if levels[i] == n_levels else None)
    ax.set(xlabel="time [s]", ylabel=display_label(requested),
           title=f"Fig. 10(b): the {series.shape[0]} histories near the largest deflection (darker: higher level)")
    ax.legend(fontsize=8, ncols=3)
    ax.grid(alpha=0.3)
    return _save(fig, folder, "fig10b-histories-zoom.png")


def figure_bounds_convergence(case: dict, time: np.ndarray, folder: Path) -> str:
    responses = list(case["responses"])
    fig = _figure(12, 2.6 * len(responses))
    axes = fig.subplots(len(responses), 2, squeeze=False)
    for (near, change), requested in zip(axes, responses, strict=True):
        entry = case["responses"][requested]
        factor, unit = display_scale(requested)
        sizes = sorted(entry["sizes"])
        largest = entry["sizes"][sizes[-1]]["stats"]
        # the car body moves slowly (~1 Hz), the track over a wheel's passage (~30 ms)
        half_width = 0.3 if requested.split(":")[1].startswith("car") else 0.03
        keep = (time >= entry["stored"]["time"] - half_width) & (time <= entry["stored"]["time"] + half_width)
        t0, t1 = entry["window"]
        inside = (time >= t0) & (time <= t1)
        width = np.max((largest["upper"] - largest["lower"])[inside])
        for i, n in enumerate(sizes):
            stats = entry["sizes"][n]["stats"]
            near.plot(time[keep], stats["upper"][keep] * factor, color=f"C{i}", lw=0.9, label=f"n = {n}")
            near.plot(time[keep], stats["lower"][keep] * factor, color=f"C{i}", lw=0.9)
            if n != sizes[-1]:
                gap = np.maximum(np.abs(stats["upper"] - largest["upper"]), np.abs(stats["lower"] - largest["lower"]))
                change.plot(*_envelope(time[inside], 100 * gap[inside] / width, 0.02), color=f"C{i}", lw=0.8,
                            label=f"n = {n} against n = {sizes[-1]}")
        near.plot(time[keep], largest["mean"][keep] * factor, "k:", lw=0.8, label="mean")
        near.set(xlabel="time [s]", ylabel=display_label(requested), title=f"99.74 % bounds near the peak: {requested}")
        change.set(xlabel="time [s]", ylabel="bound change [% of widest interval]", yscale="log", ylim=(1e-2, 100),
                   title="largest change of either bound over 20 ms")
        near.legend(fontsize=7, ncols=2)
        if len(sizes) > 1:
            change.legend(fontsize=7)
        near.grid(alpha=0.3)
        change.grid(alpha=0.3, which="both")
    return _save(fig, folder, "fig-case-bounds-convergence.png")


def figure_seeds(seeds: dict[int, dict], paper: dict, folder: Path, main_seed: int | None = None) -> str:
    responses = list(next(iter(seeds.values())))
    fig = _figure(12, 3.6)
    axes = fig.subplots(1, len(responses))
    order = sorted(seeds)
    for ax, requested in zip(axes, responses, strict=True):
        factor, unit = display_scale(requested)
        values = [abs(seeds[s][requested]["value"]) * factor for s in order]
        ax.plot(range(len(order)), values, "o", color="C0", label="our model, one seed each")
        if main_seed in order:
            ax.plot([order.index(main_seed)], [values[order.index(main_seed)]], "o", color="C1", ms=8,
                    label=f"seed {main_seed} (the paper studies)")
        if requested in paper:
            ax.axhline(abs(paper[requested]) * factor, color="C3", ls="--", label="paper (mean at the peak)")
        ax.set_xticks(range(len(order)), [str(s) for s in order], fontsize=7)
        ax.set(xlabel="irregularity seed", ylabel=f"max |{requested.split(':')[1]}| [{unit}]",
               title=display_label(requested), ylim=(0, None))
        ax.grid(alpha=0.3)
    axes[0].legend(fontsize=7)
    fig.suptitle("Deterministic runs at the Table-2 means over different irregularity samples")
    return _save(fig, folder, "fig-irregularity-seeds.png")
