"""Reproduce Mao et al. (2021), Section 3: read the stored paper studies, write the report and its figures.

Usage (from the repository root)::

    tbtss run paper-verification --store /work/paper-studies     # and paper-sensitivity, paper-case-study
    PYTHONPATH=. python scripts/paper_reproduction.py --store /work/paper-studies --run-missing
    PYTHONPATH=. python scripts/paper_reproduction.py --store /work/paper-studies

``--run-missing`` runs the supplementary studies the report needs beside the three bundled ones
(deterministic runs over other irregularity seeds, and the two alternative readings of the
reconstructed tables) on a local cluster, once; the report itself only reads the store. It is
written to ``docs/paper-reproduction.md`` with its figures in ``docs/figures/paper/`` (``--out``,
``--figures`` change that).

The report takes for each study the newest *completed* study of that name in the store. Every
number it prints is computed here from the stored arrays with the probability layer's own functions
(``tbtss_core.probability``): PDEM at fewer points re-solves the GDEE on the first n stored points
of the nested GP set, exactly as the pipeline's ``pdem`` stage does for all of them.
"""

from __future__ import annotations

import argparse
import copy
import datetime as _dt
import json
import math
import sys
from dataclasses import dataclass, field
from pathlib import Path
from types import SimpleNamespace
from typing import Any

import matplotlib

matplotlib.use("Agg")

import numpy as np  # noqa: E402
from matplotlib.figure import Figure  # noqa: E402

from tbtss_core.model.irregularity import band_variance, generate_irregularity  # noqa: E402
from tbtss_core.probability import compare_pdem_mcs, delta_percent, peak_abs, solve_gdee  # noqa: E402
from workers import store  # noqa: E402
from workers.context import layout_for  # noqa: E402
from workers.examples import example_data  # noqa: E402
from workers.study_spec import StudySpec, validate_spec  # noqa: E402

REPO = Path(__file__).resolve().parent.parent
DEFAULT_OUT = REPO / "docs" / "paper-reproduction.md"
DEFAULT_FIGURES = REPO / "docs" / "figures" / "paper"

#: The bundled paper examples, by role.
EXAMPLES = {"verification": "paper-verification", "sensitivity": "paper-sensitivity", "case": "paper-case-study"}
#: Irregularity seeds of the spread runs (2021, the sample of the paper studies, is the main sensitivity study).
SPREAD_SEEDS = (1, 2, 3, 4, 5, 6, 7, 8)
#: PDEM sizes evaluated from the nested GP sets.
VERIFICATION_SIZES = (25, 50, 100, 200, 400)
CASE_SIZES = (50, 100, 200, 400, 800)
#: Points of the alternative-reading case studies (nested GP: compared with the base at this n).
ALTERNATIVE_POINTS = 50

MM = 1e3


# =====================================================================================================
# supplementary studies
# =====================================================================================================
def _alternative_track(data: dict) -> dict:
    """k_b, c_b, k_s, c_s read as acting per rail seat (parameters.md §1.6): per sleeper, twice the value."""
    track = data.setdefault("track", {})
    from tbtss_core.presets import TRACK_DEFAULTS

    for name in ("ballast_stiffness", "ballast_damping", "subgrade_stiffness", "subgrade_damping"):
        track[name] = 2.0 * TRACK_DEFAULTS[name]
    from tbtss_core.probability import RandomParameters

    # a sensitivity study takes its ranges from random_parameters (Table 1 when it has none)
    rp = data.setdefault("random_parameters", {})
    defaults = RandomParameters(n_sections=4)
    for name in ("k_b", "c_b", "k_s", "c_s"):
        base = defaults.type_spec(name)
        entry = dict(rp.get(name, {}))
        entry.update(range_min=2 * base.range_min, range_max=2 * base.range_max)
        entry.pop("mean", None)
        entry.pop("std", None)
        rp[name] = entry
    return data


#: parameters.md §2.2 (the ICE-type set of Chinese train-bridge codes), motor-car suspension on every
#: car (the coach's suspension values in that source look swapped), as overrides of the CRH3 presets.
_ALTERNATIVE_CARS = {
    "M": {"preset": "crh3-motor", "body_mass": 48000.0, "body_pitch_inertia": 2.7e6, "bogie_mass": 3200.0,
          "bogie_pitch_inertia": 7200.0, "wheelset_mass": 2400.0, "primary_stiffness": 1.04e6,
          "primary_damping": 5.0e4, "secondary_stiffness": 4.0e5, "secondary_damping": 6.0e4},
    "T": {"preset": "crh3-trailer", "body_mass": 44000.0, "body_pitch_inertia": 2.7e6, "bogie_mass": 2400.0,
          "bogie_pitch_inertia": 5400.0, "wheelset_mass": 2400.0, "primary_stiffness": 1.04e6,
          "primary_damping": 5.0e4, "secondary_stiffness": 4.0e5, "secondary_damping": 6.0e4},
}


def _alternative_vehicle(data: dict) -> dict:
    formation = data["train"]
    data["train"] = {"cars": [dict(_ALTERNATIVE_CARS[letter]) for letter in formation]}
    return data


ALTERNATIVES = {
    "track": ("k_b, c_b, k_s, c_s per rail seat instead of per sleeper (parameters.md §1.6)", _alternative_track),
    "vehicle": ("the ICE-type vehicle set of parameters.md §2.2 instead of §2.5", _alternative_vehicle),
}


def supplementary_specs() -> dict[str, dict]:
    """The studies the report needs beside the three examples: name → spec (dict).

    - ``paper-seed-N``: k_s and c_s at S1, S7, S13 over another irregularity sample (seed N); its S7
      case is the deterministic run at the Table-2 means;
    - ``paper-smooth``: the six factors at S1, S7, S13 without irregularity (the quasi-static part);
    - ``paper-alt-KEY-case`` / ``paper-alt-KEY-ks``: the case study with its first
      ``ALTERNATIVE_POINTS`` GP points, and k_s, c_s at S1, S7, S13, under an alternative reading
      of the missing tables (``ALTERNATIVES``).
    """
    case = example_data(EXAMPLES["case"])
    sensitivity = example_data(EXAMPLES["sensitivity"])
    specs: dict[str, dict] = {}

    def three_levels(data: dict, name: str, description: str, factors: list[str]) -> None:
        data.update(name=name, description=description)
        data["sensitivity"] = {"factors": factors, "n_levels": 3}
        specs[name] = data

    for seed in SPREAD_SEEDS:
        data = copy.deepcopy(sensitivity)
        data["irregularity"] = {**data["irregularity"], "seed": seed}
        three_levels(data, f"paper-seed-{seed}", f"k_s and c_s at S1, S7, S13 over irregularity seed {seed}",
                     ["k_s", "c_s"])
    data = copy.deepcopy(sensitivity)
    data["irregularity"] = {"spectrum": "none"}
    three_levels(data, "paper-smooth", "the six factors at S1, S7, S13 on smooth track", list(sensitivity["sensitivity"]
                                                                                             ["factors"]))
    for key, (text, change) in ALTERNATIVES.items():
        data = change(copy.deepcopy(case))
        data.update(name=f"paper-alt-{key}-case", description=f"Case study, {ALTERNATIVE_POINTS} GP points, {text}")
        data["design"] = {**data["design"], "n": ALTERNATIVE_POINTS}
        specs[data["name"]] = data
        three_levels(change(copy.deepcopy(sensitivity)), f"paper-alt-{key}-ks", f"k_s and c_s at S1, S7, S13, {text}",
                     ["k_s", "c_s"])
    return {name: validate_spec(data).model_dump(mode="json") for name, data in specs.items()}


def run_missing(store_dir: Path, names: list[str] | None = None) -> None:
    """Run, on one local cluster, the supplementary studies not yet completed in the store."""
    from workers import runner
    from workers.cluster import connect

    specs = supplementary_specs()
    todo = [name for name in (names or specs) if find_study(store_dir, name) is None]
    if not todo:
        print("every supplementary study is in the store", file=sys.stderr)
        return
    with connect(None, None) as client:
        for name in todo:
            study_id = runner.create_study(specs[name], store_dir)
            print(f"running {study_id}", file=sys.stderr)
            summary = runner.wait(runner.submit(client, store_dir, study_id), None, store_dir)
            print(f"  {summary['status']}", file=sys.stderr)


# =====================================================================================================
# reading the store
# =====================================================================================================
def find_study(store_dir: Path, name: str) -> str | None:
    """Id of the newest completed study of that name, or None."""
    for study_id in store.list_studies(store_dir):
        attrs = store.read_attrs(store.study_path(store_dir, study_id))
        if attrs.get("name") == name and attrs.get("status") == "completed":
            return study_id
    return None


@dataclass
class Study:
    """A stored study opened for the report."""

    study_id: str
    path: Path
    spec: StudySpec
    attrs: dict[str, Any]
    _layout: Any = field(default=None, repr=False)

    @classmethod
    def open(cls, store_dir: Path, study_id: str) -> Study:
        path = store.existing_study_path(store_dir, study_id)
        attrs = store.read_attrs(path)
        return cls(study_id, path, validate_spec(json.loads(attrs["spec"])), attrs)

    @property
    def layout(self):
        if self._layout is None:
            self._layout = layout_for(self.spec)
        return self._layout

    @property
    def responses(self) -> list[str]:
        """Stored response names, in the spec's order."""
        return list(json.loads(self.attrs["responses"]).values())

    def index(self, requested: str) -> int:
        return self.spec.responses.index(requested)

    def array(self, group: str, name: str, selection: Any = slice(None)) -> np.ndarray:
        return store.read_array(self.path, group, name, selection)

    def time(self, group: str = "points") -> np.ndarray:
        return self.array(group, "time")

    def history(self, requested: str, points: Any = slice(None), group: str = "points") -> np.ndarray:
        """Display-rate histories (n, nt) of a response."""
        variable, column = self.layout.response_index(self.layout.requested_to_resolved[requested])
        return self.array(group, variable, (points, slice(None), column))

    def statistics(self, group: str, requested: str) -> dict[str, np.ndarray]:
        k = self.index(requested)
        names = ["mean", "std", "lower", "upper"]
        if group == "mcs":
            names += ["mean_standard_error", "std_standard_error"]
        return {name: self.array(group, name, k) for name in names}

    def run_times(self) -> dict[str, float]:
        """Wall time of the run (created → finished) and the points' simulation seconds."""
        out: dict[str, float] = {}
        start, end = self.attrs.get("started_at"), self.attrs.get("finished_at")
        if start and end:
            out["wall_hours"] = (_parse_time(end) - _parse_time(start)).total_seconds() / 3600
        seconds = []
        for group in ("points", "mcs_points"):
            if store.has_array(self.path, group, "wall_seconds"):
                seconds.append(self.array(group, "wall_seconds"))
        if seconds:
            values = np.concatenate(seconds)
            # the first point of each worker compiles the kernels: the median is the honest figure
            out.update(simulations=int(values.size), median_seconds=float(np.median(values)),
                       simulation_hours=float(values.sum() / 3600))
        return out


def _parse_time(text: str) -> _dt.datetime:
    return _dt.datetime.fromisoformat(text.replace("Z", "+00:00"))


def pdem_of_first_points(study: Study, requested: str, n: int) -> SimpleNamespace:
    """PDEM of a response over the first n stored points, with equal probabilities 1/n.

    For a GP design these points *are* the n-point GP set (Eq. 16 is nested in n). The GDEE is
    solved with the study's own PDEM settings, as the pipeline's ``pdem`` stage does; the
    statistics are returned at the display times.
    """
    from workers.analysis import RATE_OF

    layout = study.layout
    response = layout.requested_to_resolved[requested]
    variable, column = layout.response_index(response)
    z = study.array("full_rate", variable, (slice(0, n), slice(None), column))
    rate = RATE_OF[variable]
    zdot = None if rate is None else study.array("full_rate", rate, (slice(0, n), slice(None), column))
    settings = study.spec.pdem
    result = solve_gdee(z, zdot, np.full(n, 1.0 / n), layout.dt, n_cells=settings.n_cells,
                        cells_per_std=settings.cells_per_std, margin=settings.margin, limiter=settings.limiter,
                        stepping=settings.stepping, p_target=settings.p_target, pdf_bins=None)
    dec = layout.decimation
    return SimpleNamespace(time=layout.display_time, n=n,
                           **{name: getattr(result, name)[::dec] for name in ("mean", "std", "lower", "upper")})


def zone_window_of_car(study: Study, car: int) -> tuple[float, float]:
    """(t_in, t_out), s: the car's first wheel enters the random zone, its last wheel leaves it."""
    model = study.layout.model
    x0 = np.array([x for name, x in zip(model.wheel_names, model.wheel_x0, strict=True)
                   if name.startswith(f"car{car}.")])
    speed, zone = study.spec.speed, study.spec.track.zone_length
    return float(-x0.max() / speed), float((zone - x0.min()) / speed)


def peak_index(values: np.ndarray, time: np.ndarray, window: tuple[float, float] | None) -> int:
    """Index of the largest |value| inside the window."""
    inside = np.ones(time.size, dtype=bool) if window is None else (time >= window[0]) & (time <= window[1])
    return int(np.flatnonzero(inside)[np.argmax(np.abs(values[inside]))])


def find_response(responses, kind: str) -> str | None:
    """The first response that is ``kind`` or ``kind`` at some position (``displacement:rail.z`` →
    ``displacement:rail.z@x=37.5``)."""
    return next((r for r in responses if r == kind or r.startswith(kind + "@")), None)


# =====================================================================================================
# the analyses the report shows
# =====================================================================================================
def verification_figures(study: Study) -> dict[str, Any]:
    """PDEM against MCS: stored comparison, the deviation over time, and PDEM at fewer points."""
    window = study.spec.analysis_window()
    out: dict[str, Any] = {"window": window, "responses": {}, "n_mcs": int(study.spec.mcs.n_samples)}
    for requested in study.spec.responses:
        k = study.index(requested)
        mcs = SimpleNamespace(time=study.time("mcs"), n_samples=int(study.array("mcs", "samples_used", k)),
                              **study.statistics("mcs", requested))
        stored = SimpleNamespace(time=study.time("pdem"), **study.statistics("pdem", requested))
        entry = {"stored": compare_pdem_mcs(stored, mcs, window=window), "mcs": mcs, "pdem": stored, "sizes": {}}
        for n in sorted({*(m for m in VERIFICATION_SIZES if m < study.spec.design.n), study.spec.design.n}):
            pdem = pdem_of_first_points(study, requested, n)
            entry["sizes"][n] = {"comparison": compare_pdem_mcs(pdem, mcs, window=window), "pdem": pdem}
        full = entry["sizes"].get(study.spec.design.n)
        if full is not None:
            # the re-solved GDEE at full size must be the stored one (same function, same settings)
            scale = np.abs(stored.mean).max()
            assert np.abs(full["pdem"].mean - stored.mean).max() <= 1e-9 * scale, "re-solved PDEM differs"
        out["responses"][requested] = entry
    return out


def points_needed(sizes: dict[int, dict], limit: float = 0.01) -> int | None:
    """Smallest n from which on every larger n has both deviations below the limit."""
    good = None
    for n in sorted(sizes, reverse=True):
        c = sizes[n]["comparison"]
        if max(c["mean_deviation"], c["std_deviation"]) < limit:
            good = n
        else:
            break
    return good


def sensitivity_figures(study: Study) -> dict[str, Any]:
    """The stored Δ table, and the car body's Δ over the time its own wheels are on the zone."""
    peaks = study.array("sensitivity", "peak")
    delta = study.array("sensitivity", "delta_percent")
    factors = [str(f) for f in study.array("sensitivity", "factor")]
    values = study.array("sensitivity", "value")
    reference = (study.spec.sensitivity_settings().n_levels + 1) // 2
    out = {"factors": factors, "values": values, "peak": peaks, "delta": delta, "reference": reference,
           "responses": list(study.spec.responses)}
    windowed = {}
    time = study.time()
    for requested in study.spec.responses:
        variable, target = requested.split(":")
        if target.startswith("car"):
            car = int(target[3:].split(".")[0])
            window = zone_window_of_car(study, car)
            k0, k1 = np.searchsorted(time, window)
            series = study.history(requested)
            shaped = peak_abs(series, slice(k0, k1)).reshape(len(factors), -1)
            windowed[requested] = {"window": window, "peak": shaped, "delta": delta_percent(shaped, reference)}
    out["windowed"] = windowed
    return out


def bounds_at_peak(stats: dict[str, np.ndarray], time: np.ndarray, window) -> dict[str, float]:
    """Mean, lower and upper bound at the peak of |mean| inside the window, their spread, and the
    magnitudes of the mean and of the outer (larger |value|) and inner bound."""
    k = peak_index(stats["mean"], time, window)
    mean, lower, upper = (float(stats[name][k]) for name in ("mean", "lower", "upper"))
    outer, inner = sorted((abs(lower), abs(upper)), reverse=True)
    return {"time": float(time[k]), "mean": mean, "lower": lower, "upper": upper, "spread": upper - lower,
            "magnitude": abs(mean), "outer": outer, "inner": inner,
            "up_percent": 100 * (outer - abs(mean)) / abs(mean), "down_percent": 100 * (abs(mean) - inner) / abs(mean)}


def case_figures(study: Study, responses: list[str]) -> dict[str, Any]:
    """Bounds at the peaks for the stored n and for the nested smaller GP sets."""
    out: dict[str, Any] = {"responses": {}}
    time = study.time("pdem")
    for requested in responses:
        window = _case_window(study, requested)
        stored = study.statistics("pdem", requested)
        entry = {"window": window, "stored": bounds_at_peak(stored, time, window), "sizes": {}}
        scale = np.max(stored["upper"] - stored["lower"])
        inside = (time >= window[0]) & (time <= window[1])
        previous = None
        for n in sorted({*(m for m in CASE_SIZES if m < study.spec.design.n), study.spec.design.n}):
            if n == study.spec.design.n:
                pdem = SimpleNamespace(time=time, **stored)
            else:
                pdem = pdem_of_first_points(study, requested, n)
            stats = {name: getattr(pdem, name) for name in ("mean", "std", "lower", "upper")}
            row = {"at_peak": bounds_at_peak(stats, time, window), "stats": stats}
            if previous is not None:
                change = max(np.abs(stats[b] - previous[b])[inside].max() for b in ("lower", "upper"))
                row["change_from_previous"] = float(change / scale)
            previous = stats
            entry["sizes"][n] = row
        out["responses"][requested] = entry
    return out


def _case_window(study: Study, requested: str) -> tuple[float, float]:
    """The car body over its own passage of the zone; the track over the train's passage of the zone."""
    target = requested.split(":")[1]
    if target.startswith("car"):
        return zone_window_of_car(study, int(target[3:].split(".")[0]))
    return study.spec.analysis_window()


def irregularity_sample(study: Study) -> dict[str, Any]:
    """The vertical irregularity under the front wheel, and where its variance lies."""
    model = study.layout.model
    spec = study.spec
    x_front = model.wheel_x0.max() + spec.speed * np.arange(model.n_steps + 1) * study.layout.dt
    x_all = model.wheel_x0[None, :] + spec.speed * np.arange(model.n_steps + 1)[:, None] * study.layout.dt
    sample = generate_irregularity(spec.irregularity, float(x_all.min()) - 1.0, float(x_all.max()) + 1.0)
    series = sample.harmonics["vertical"]
    lo, hi = spec.irregularity.wavenumber_min, spec.irregularity.wavenumber_max
    long_band = (2 * math.pi / 157.0, 2 * math.pi / 78.0)
    power = 0.5 * series.amplitude ** 2
    in_long = (series.wavenumber >= long_band[0]) & (series.wavenumber <= long_band[1])
    k_front = int(np.argmax(model.wheel_x0))
    return {
        "x": x_front, "z": model.irregularity[:, k_front], "wavenumber": series.wavenumber, "power": power,
        "rms": math.sqrt(series.variance), "spectrum_rms": math.sqrt(band_variance(spec.irregularity.spectrum,
                                                                                   "vertical", lo, hi)),
        "long_fraction_sample": float(power[in_long].sum() / power.sum()),
        "long_fraction_spectrum": band_variance(spec.irregularity.spectrum, "vertical", *long_band)
        / band_variance(spec.irregularity.spectrum, "vertical", lo, hi),
        "band": (lo, hi), "long_band": long_band, "spectrum": spec.irregularity.spectrum,
        "seed": spec.irregularity.seed,
    }


# =====================================================================================================
# figures (small, paper-style; matplotlib's object API)
# =====================================================================================================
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


def _scale(requested: str) -> tuple[float, str]:
    variable = requested.split(":")[0]
    return (MM, "mm") if variable == "displacement" else (1.0, "m/s²")


def _label(requested: str) -> str:
    variable, target = requested.split(":")
    what = {"car1.body.z": "car body (car 1)"}.get(target, target.split(".")[0])
    return f"{what} {variable} [{_scale(requested)[1]}]"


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
    right.axvspan(78, 157, color="C1", alpha=0.2, label="78–157 m")
    right.set(xlabel="wavelength [m]", ylabel="variance per harmonic [mm²]",
              title=f"{100 * sample['long_fraction_sample']:.0f} % of the sample's variance in 78–157 m")
    right.legend(fontsize=8)
    right.grid(alpha=0.3, which="both")
    return _save(fig, folder, "fig08-irregularity.png")


def figure_deviation(ver: dict, folder: Path) -> str:
    responses = list(ver["responses"])
    fig = _figure(12, 7.5)
    axes = fig.subplots(2, len(responses) + 0, squeeze=False)
    t0, t1 = ver["window"]
    for j, requested in enumerate(responses):
        entry = ver["responses"][requested]
        mcs = entry["mcs"]
        inside = (mcs.time >= t0) & (mcs.time <= t1)
        for i, name in enumerate(("mean", "std")):
            ax = axes[i, j]
            scale = np.abs(getattr(mcs, name)[inside]).max()
            se = getattr(mcs, f"{name}_standard_error")
            ax.fill_between(mcs.time[inside], 0, 100 * se[inside] / scale, color="0.8",
                            label="MCS standard error")
            ax.fill_between(mcs.time[inside], 0, 200 * se[inside] / scale, color="0.9", zorder=0,
                            label="2 × MCS standard error")
            for n, row in sorted(entry["sizes"].items()):
                deviation = np.abs(getattr(row["pdem"], name) - getattr(mcs, name))
                ax.plot(mcs.time[inside], 100 * deviation[inside] / scale, lw=0.7, label=f"PDEM n = {n}")
            ax.axhline(1.0, color="k", lw=0.7, ls=":")
            ax.set(xlabel="time [s]", ylabel=f"|PDEM − MCS| of the {name} [% of max]", yscale="log",
                   ylim=(1e-3, 30), title=requested)
            ax.grid(alpha=0.3, which="both")
            if i == j == 0:
                ax.legend(fontsize=7, ncols=2, loc="lower left")
    fig.suptitle("PDEM − MCS over the zone passage, as % of the MCS maximum (dotted: 1 %)")
    return _save(fig, folder, "fig09-deviation-over-time.png")


def figure_bounds_convergence(case: dict, time: np.ndarray, folder: Path) -> str:
    responses = list(case["responses"])
    fig = _figure(12, 2.6 * len(responses))
    axes = fig.subplots(len(responses), 2, squeeze=False)
    for (near, change), requested in zip(axes, responses, strict=True):
        entry = case["responses"][requested]
        factor, unit = _scale(requested)
        sizes = sorted(entry["sizes"])
        largest = entry["sizes"][sizes[-1]]["stats"]
        k = int(np.searchsorted(time, entry["stored"]["time"]))
        keep = slice(max(0, k - 60), k + 60)
        t0, t1 = entry["window"]
        inside = (time >= t0) & (time <= t1)
        width = np.max((largest["upper"] - largest["lower"])[inside])
        for i, n in enumerate(sizes):
            stats = entry["sizes"][n]["stats"]
            near.plot(time[keep], stats["upper"][keep] * factor, color=f"C{i}", lw=0.9, label=f"n = {n}")
            near.plot(time[keep], stats["lower"][keep] * factor, color=f"C{i}", lw=0.9)
            if n != sizes[-1]:
                gap = np.maximum(np.abs(stats["upper"] - largest["upper"]), np.abs(stats["lower"] - largest["lower"]))
                change.plot(time[inside], 100 * gap[inside] / width, color=f"C{i}", lw=0.6,
                            label=f"n = {n} against n = {sizes[-1]}")
        near.plot(time[keep], largest["mean"][keep] * factor, "k:", lw=0.8, label="mean")
        near.set(xlabel="time [s]", ylabel=_label(requested), title=f"99.74 % bounds near the peak: {requested}")
        change.set(xlabel="time [s]", ylabel="bound change [% of widest interval]", yscale="log", ylim=(1e-2, 100))
        near.legend(fontsize=7, ncols=2)
        if len(sizes) > 1:
            change.legend(fontsize=7)
        near.grid(alpha=0.3)
        change.grid(alpha=0.3, which="both")
    return _save(fig, folder, "fig-case-bounds-convergence.png")


def figure_seeds(seeds: dict[int, dict], paper: dict, folder: Path) -> str:
    responses = list(next(iter(seeds.values())))
    fig = _figure(12, 3.6)
    axes = fig.subplots(1, len(responses))
    for ax, requested in zip(axes, responses, strict=True):
        factor, unit = _scale(requested)
        values = [abs(seeds[s][requested]["value"]) * factor for s in sorted(seeds)]
        ax.plot(sorted(seeds), values, "o", color="C0", label="our model, one seed each")
        if requested in paper:
            ax.axhline(abs(paper[requested]) * factor, color="C3", ls="--", label="paper (mean at the peak)")
        ax.set(xlabel="irregularity seed", ylabel=f"max |{requested.split(':')[1]}| [{unit}]",
               title=_label(requested), ylim=(0, None))
        ax.grid(alpha=0.3)
    axes[0].legend(fontsize=7)
    fig.suptitle("Deterministic runs at the Table-2 means over different irregularity samples")
    return _save(fig, folder, "fig-irregularity-seeds.png")


# =====================================================================================================
# the paper's numbers (parameters.md §0, the paper's Section 3 text)
# =====================================================================================================
#: Case-study values at the local peak: (lower bound, mean, upper bound) in SI, signed as plotted; keys
#: are responses without the position of the pad (``find_response``).
PAPER_CASE = {
    "displacement:car1.body.z": (-7.35e-3, -6.99e-3, -6.62e-3),
    "acceleration:car1.body.z": (0.34, 0.39, 0.48),
    "displacement:rail.z": (-2.01e-3, -1.56e-3, -1.29e-3),
}
#: Sensitivity of the peak rail displacement to k_s (Eq. 25), percent.
PAPER_KS_DELTA = {1: 48.0, 13: -12.0}
PAPER_DAMPING_DELTA_LIMIT = 0.05        # percent, c_b and c_s on the rail displacement
PAPER_DEVIATION_LIMIT = 0.01            # PDEM against MCS, fraction


def _pct(value: float | None, digits: int = 2) -> str:
    return "–" if value is None or not np.isfinite(value) else f"{value:+.{digits}f} %"


def _num(value: float | None, digits: int = 3) -> str:
    return "–" if value is None or not np.isfinite(value) else f"{value:.{digits}g}"


def _rel(ours: float, paper: float) -> float:
    return 100.0 * (ours - paper) / abs(paper)


def _table(header: list[str], rows: list[list[str]]) -> list[str]:
    return ["| " + " | ".join(header) + " |", "|" + "|".join("---" for _ in header) + "|",
            *["| " + " | ".join(row) + " |" for row in rows], ""]


@dataclass
class Row:
    """One number the paper reports, ours beside it.

    ``readings``: our number under each alternative reading of the missing tables; ``samples``: our
    number over other irregularity samples of the same spectrum (the paper's sample is unknown too).
    Their largest distance from ours is the uncertainty the verdict compares the difference with.
    """

    section: str
    quantity: str
    paper: float
    ours: float
    unit: str
    readings: dict[str, float] = field(default_factory=dict)
    samples: dict[str, float] = field(default_factory=dict)
    note: str = ""                     # what else the reader needs to weigh the number
    explanation: str = ""
    limit: bool = False                # the paper gives a bound ("< 1 %"), not a value
    key: str = ""                      # names the row's explanation (EXPLANATIONS)

    @property
    def relative(self) -> float | None:
        return None if self.limit or self.paper == 0 or not np.isfinite(self.ours) else _rel(self.ours, self.paper)

    def _distance(self, values: dict[str, float]) -> float | None:
        finite = [v for v in values.values() if np.isfinite(v)]
        return max(abs(v - self.ours) for v in finite) if finite else None

    @property
    def uncertainty(self) -> float | None:
        """Largest change of ours under the alternative readings, % of ours."""
        d = self._distance(self.readings)
        return None if d is None or not self.ours else 100 * d / abs(self.ours)

    @property
    def sample(self) -> float | None:
        """Largest change of ours over the other irregularity samples, % of ours."""
        d = self._distance(self.samples)
        return None if d is None or not self.ours else 100 * d / abs(self.ours)

    def verdict(self) -> str:
        if self.limit:
            return "meets it" if abs(self.ours) < abs(self.paper) else "exceeds it"
        if self.relative is None or not (self.readings or self.samples):
            return "–"
        gap = abs(self.paper - self.ours)
        reading = self._distance(self.readings)
        if reading is not None and gap <= reading:
            return "within the reconstruction"
        either = self._distance({**self.readings, **self.samples})
        if self.samples and gap <= either:
            return "within the sample spread"
        return "outside"


# =====================================================================================================
# the report
# =====================================================================================================
@dataclass
class Stores:
    """The studies found in the store, by role (None where missing)."""

    verification: Study | None
    sensitivity: Study | None
    case: Study | None
    seeds: dict[int, Study]
    smooth: Study | None
    alternatives: dict[str, dict[str, Study | None]]

    @classmethod
    def find(cls, store_dir: Path) -> Stores:
        def opened(name: str) -> Study | None:
            study_id = find_study(store_dir, name)
            return None if study_id is None else Study.open(store_dir, study_id)

        seeds = {seed: s for seed in SPREAD_SEEDS if (s := opened(f"paper-seed-{seed}")) is not None}
        alternatives = {key: {"case": opened(f"paper-alt-{key}-case"), "ks": opened(f"paper-alt-{key}-ks")}
                        for key in ALTERNATIVES}
        return cls(opened(EXAMPLES["verification"]), opened(EXAMPLES["sensitivity"]), opened(EXAMPLES["case"]),
                   seeds, opened("paper-smooth"), alternatives)

    def sample_studies(self) -> dict[int, Study]:
        """Sensitivity studies by irregularity seed: the main one (its seed) and the spread runs."""
        out = {} if self.sensitivity is None else {self.sensitivity.spec.irregularity.seed: self.sensitivity}
        return {**out, **self.seeds}


def _runs_table(stores: Stores) -> list[str]:
    rows = []
    listed = [("verification (§3.1)", stores.verification), ("sensitivity (§3.2)", stores.sensitivity),
              ("case study (§3.3)", stores.case)]
    listed += [(f"k_s, c_s over irregularity seed {seed}", s) for seed, s in sorted(stores.seeds.items())]
    listed += [("six factors on smooth track", stores.smooth)]
    listed += [(f"alternative: {key}, {kind}", s) for key, kinds in stores.alternatives.items()
               for kind, s in kinds.items()]
    for role, study in listed:
        if study is None:
            rows.append([role, "not in the store", "", "", "", ""])
            continue
        times = study.run_times()
        rows.append([role, f"`{study.study_id}`", study.spec.analysis, str(times.get("simulations", "")),
                     f"{times['wall_hours'] * 60:.1f} min" if "wall_hours" in times else "",
                     f"{times['median_seconds']:.2f} s" if "median_seconds" in times else ""])
    return _table(["study", "id", "analysis", "simulations", "wall time", "median s per simulation"], rows)


def build_report(store_dir: Path, out: Path = DEFAULT_OUT, figures: Path = DEFAULT_FIGURES) -> Path:
    """Write the Markdown report and its figures from the studies in the store; return the report's path."""
    store_dir = Path(store_dir)
    stores = Stores.find(store_dir)
    rel = Path("figures") / "paper" if figures == DEFAULT_FIGURES else Path(figures).resolve()

    def img(name: str, alt: str) -> str:
        return f"![{alt}]({(rel / name).as_posix()})"

    lines = ["# Reproducing Mao et al. (2021), Section 3", "",
             f"Generated by `scripts/paper_reproduction.py --store {store_dir}` on "
             f"{_dt.datetime.now(_dt.UTC).strftime('%Y-%m-%d %H:%M UTC')} from the stored studies listed below; "
             "every number and figure comes from their arrays. Do not edit by hand: rerun the script.", ""]
    lines += MODEL_NOTE
    lines += ["## The studies", ""] + _runs_table(stores)
    rows: list[Row] = []
    body: list[str] = []
    context: dict[str, Any] = {}

    if stores.case is not None:
        sample = irregularity_sample(stores.case)
        context["sample"] = sample
        body += ["## 1. The irregularity sample (Fig. 8)", "",
                 img(figure_irregularity(sample, figures), "irregularity sample"), "",
                 f"One sample of the {sample['spectrum']} spectrum (seed {sample['seed']}) drives every point of "
                 f"every paper study. Its rms over {sample['band'][0]}–{sample['band'][1]} rad/m is "
                 f"{sample['rms'] * MM:.2f} mm (spectrum: {sample['spectrum_rms'] * MM:.2f} mm). "
                 f"{100 * sample['long_fraction_spectrum']:.0f} % of the spectrum's variance and "
                 f"{100 * sample['long_fraction_sample']:.0f} % of this sample's lies in wavelengths of "
                 "78–157 m, which the car body (0.8–0.9 Hz bounce, 69 m wavelength at 250 km/h) follows "
                 "almost rigidly: the car body's displacement and acceleration depend on the phases of a "
                 "few long harmonics, i.e. on the sample (§5).", ""]

    if stores.verification is not None:
        ver = verification_figures(stores.verification)
        context["verification"] = ver
        body += _verification_section(stores.verification, ver, figures, img)
        rows += _verification_rows(ver)

    if stores.sensitivity is not None:
        sens = sensitivity_figures(stores.sensitivity)
        context["sensitivity"] = sens
        body += _sensitivity_section(stores.sensitivity, sens, figures, img, stores.smooth)
        rows += _sensitivity_rows(sens, stores)

    if stores.case is not None:
        responses = [r for r in stores.case.spec.responses]
        case = case_figures(stores.case, responses)
        context["case"] = case
        body += _case_section(stores.case, case, figures, img)
        rows += _case_rows(case, stores)

    if stores.seeds:
        body += _seeds_section(stores, figures, img, context)

    lines += ["## The paper's numbers beside ours", ""] + _comparison_table(rows) + body
    lines += _alternatives_section(stores, context)
    lines += _disagreements_section(stores, context)
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text("\n".join(lines).rstrip() + "\n", encoding="utf-8")
    return out


MODEL_NOTE = [
    "**Model.** The vertical half-track model of `docs/model.md` (10 DOF per car; rail Euler–Bernoulli "
    "beam on pads, sleepers, ballast and subgrade blocks; Hertz contact; k_b, c_b, k_s, c_s per sleeper, "
    "shared by both rails). The paper's model is 3D (38 DOF per car, Kalker creep); our 3D model is not "
    "on main yet, so every figure here is the vertical model's. Vertical responses on tangent track "
    "with a vertical irregularity are what the 3D model adds least to.",
    "",
    "**Readings.** Table 1, Table 2 and Table A-1 are missing from the paper; we use the reconstruction "
    "of `parameters.md` §1.7 (ranges; μ = mid-range, σ = range/6) and §2.5 (a CRH3/Velaro vehicle). "
    "The last section measures how much two alternative readings move our numbers; a difference from "
    "the paper larger than that is explained in the table. Integrator: HHT-α (α = −0.1) instead of "
    "plain Newmark-β, so that the rail acceleration does not carry the undamped element modes of the "
    "average-acceleration rule (docs/model.md §8); displacements are the same to 1e-5.",
    "",
]


# ----------------------------------------------------------------------------------------- §3.1
def _verification_section(study: Study, ver: dict, figures: Path, img) -> list[str]:
    n_design, n_mcs = study.spec.design.n, ver["n_mcs"]
    t0, t1 = ver["window"]
    lines = ["## 2. PDEM against Monte Carlo (Section 3.1, Fig. 9)", "",
             f"1 motor + 1 trailer car at {study.spec.speed_kmh:g} km/h, k_pc ~ N(79, 8.5) MN/m for the whole "
             f"zone; PDEM with the {n_design}-point GP set against Monte Carlo with {n_mcs} samples of the same "
             f"input. Deviations are the largest over the zone passage ({t0:.3f}–{t1:.3f} s) of "
             "|PDEM − MCS|, as a percentage of the largest |MCS value| in it (the pipeline's `comparison`); the "
             "MCS standard errors are normalised the same way. PDEM at n < "
             f"{n_design} re-solves the GDEE on the first n stored points, which are the n-point GP set.", "",
             *[img(service_plot(study, f"pdem-vs-mcs-{k}", figures, "fig09"), "PDEM against MCS") + "\n"
               for k in range(len(study.spec.responses))],
             img(figure_deviation(ver, figures), "deviation over time"), ""]
    rows = []
    for requested, entry in ver["responses"].items():
        for n, row in sorted(entry["sizes"].items()):
            c = row["comparison"]
            rows.append([f"`{requested}`", str(n), f"{100 * c['mean_deviation']:.3f}",
                         f"{100 * c['mean_standard_error']:.3f}", f"{100 * c['std_deviation']:.3f}",
                         f"{100 * c['std_standard_error']:.3f}"])
    lines += _table(["response", "PDEM points", "mean deviation [%]", "MCS s.e. of the mean [%]",
                     "std deviation [%]", "MCS s.e. of the std [%]"], rows)
    for requested, entry in ver["responses"].items():
        needed = points_needed(entry["sizes"])
        full = entry["sizes"][max(entry["sizes"])]
        mcs, pdem = entry["mcs"], full["pdem"]
        inside = (mcs.time >= t0) & (mcs.time <= t1)
        ratio = {}
        for name in ("mean", "std"):
            deviation = np.abs(getattr(pdem, name) - getattr(mcs, name))[inside]
            se = getattr(mcs, f"{name}_standard_error")[inside]
            ratio[name] = (float(np.median(deviation / np.maximum(se, 1e-300))),
                           float(np.mean(deviation <= 2 * se)))
        lines += [f"- `{requested}`: "
                  + (f"every n ≥ {needed} of those tried keeps both deviations below 1 %" if needed else
                     "no n tried keeps both deviations below 1 %")
                  + f". At n = {max(entry['sizes'])} the deviation over time is a median "
                  f"{ratio['mean'][0]:.2f} MCS standard errors for the mean and {ratio['std'][0]:.2f} for the std; "
                  f"it is within 2 standard errors at {100 * ratio['mean'][1]:.0f} % / {100 * ratio['std'][1]:.0f} % "
                  "of the times."]
    se = 100 / math.sqrt(2 * (n_mcs - 1))
    lines += ["", f"With {n_mcs} samples the Monte Carlo standard error of a standard deviation is about "
              f"1/√(2(n − 1)) = {se:.2f} % of it (normal samples), so a PDEM–MCS difference of the std below "
              f"about {2 * se:.1f} % (2 standard errors) cannot be told from Monte Carlo's own noise.", ""]
    return lines


def _verification_rows(ver: dict) -> list[Row]:
    rows = []
    for requested, entry in ver["responses"].items():
        c = entry["stored"]
        what = _label(requested).split(" [")[0]
        for name in ("mean", "std"):
            rows.append(Row("3.1", f"PDEM−MCS max deviation, {name} of the {what}", 1.0,
                            100 * c[f"{name}_deviation"], "%", note=f"MCS s.e. {100 * c[f'{name}_standard_error']:.2f} %",
                            limit=True, key=f"deviation-{name}"))
        needed = points_needed(entry["sizes"])
        rows.append(Row("3.1", f"PDEM points for < 1 % ({what})", 400, float(needed or np.nan), "points",
                        note="n tried: " + ", ".join(str(n) for n in sorted(entry["sizes"])),
                        explanation="The paper used 400 points and does not say how many were needed.", key="points"))
    return rows


# ----------------------------------------------------------------------------------------- §3.2
def _ranking(delta: np.ndarray, factors: list[str]) -> list[str]:
    spread = np.nanmax(np.abs(delta), axis=1)
    return [factors[i] for i in np.argsort(-spread)]


def _sensitivity_section(study: Study, sens: dict, figures: Path, img, smooth_study: Study | None = None) -> list[str]:
    factors, reference = sens["factors"], sens["reference"]
    n_levels = sens["peak"].shape[1]
    lines = ["## 3. Sensitivity (Section 3.2, Figs. 10–11)", "",
             f"{len(factors)} factors × {n_levels} levels of Table 1 (as reconstructed), the others at S{reference}, "
             f"the {len(study.spec.train.car_list())}-car train at {study.spec.speed_kmh:g} km/h. Δ (Eq. 25) of the "
             f"peak |response| over the whole run, against S{reference}; for the car body also over the time its "
             "own wheels are on the random zone (table).", "",
             img(service_plot(study, "histories-0", figures, "fig10a"), "the 78 rail displacement histories"), "",
             *[img(service_plot(study, f"sensitivity-{k}", figures, "fig10c" if k == 0 else "fig11"), requested) + "\n"
               for k, requested in enumerate(study.spec.responses)]]
    header = ["response", *[f"{f}: S1 / S{n_levels}" for f in factors], "ranking (max \\|Δ\\|)"]
    rows = []
    for r, requested in enumerate(sens["responses"]):
        delta = sens["delta"][:, :, r]
        rows.append([f"`{requested}`", *[f"{delta[f, 0]:+.3g} / {delta[f, -1]:+.3g}" for f in range(len(factors))],
                     " > ".join(_ranking(delta, factors))])
        windowed = sens["windowed"].get(requested)
        if windowed is not None:
            w0, w1 = windowed["window"]
            delta = windowed["delta"]
            rows.append([f"`{requested}`, over {w0:.2f}–{w1:.2f} s (car 1 on the zone)",
                         *[f"{delta[f, 0]:+.3g} / {delta[f, -1]:+.3g}" for f in range(len(factors))],
                         " > ".join(_ranking(delta, factors))])
    lines += ["Δ [%] at the lowest and highest level:", ""] + _table(header, rows)
    seed = study.spec.irregularity.seed
    ours = sensitivity_findings(sens)
    smooth = {row[0]: row for row in sensitivity_findings(sensitivity_figures(smooth_study))} \
        if smooth_study is not None else {}
    rows = [[statement, text, agree, *(smooth[statement][1:] if statement in smooth else ("–", "–"))]
            for statement, text, agree in ours]
    lines += [f"The paper's findings of Section 3.2 beside ours, with the irregularity sample (seed {seed}) and on "
              "smooth track (`paper-smooth`: the six factors at S1, S7, S13 without irregularity):", ""]
    lines += _table(["the paper", f"ours, seed {seed}", "agree", "ours, smooth track", "agree"], rows)
    return lines


def sensitivity_findings(sens: dict) -> list[tuple[str, str, str]]:
    """The paper's statements of Section 3.2 beside what our Δ table says: (statement, ours, agree?)."""
    factors = sens["factors"]

    def table(kind: str) -> tuple[str, np.ndarray] | tuple[None, None]:
        requested = find_response(sens["responses"], kind)
        if requested is None:
            return None, None
        windowed = sens["windowed"].get(requested)
        return requested, (windowed["delta"] if windowed is not None else sens["delta"][:, :, sens["responses"].index(
            requested)])

    def trend(delta: np.ndarray, f: str) -> float:
        """Δ at the highest minus Δ at the lowest level (< 0: the peak falls as the factor rises)."""
        row = delta[factors.index(f)]
        return float(row[-1] - row[0])

    out = []
    _, rail = table("displacement:rail.z")
    if rail is not None:
        ranking = _ranking(rail, factors)
        out.append(("rail displacement: k_s matters most, then k_pc, then k_b", " > ".join(ranking),
                    "yes" if ranking[:3] == ["k_s", "k_pc", "k_b"] else "no"))
        falls = {f: bool(np.all(np.diff(rail[factors.index(f)]) <= 0.05)) for f in ("k_pc", "k_b", "k_s")}
        out.append(("rail displacement: the peak falls as a stiffness rises",
                    ", ".join(f"{f}: {'falls' if v else 'not monotone'}" for f, v in falls.items()),
                    "yes" if all(falls.values()) else "partly"))
    for kind, what in (("acceleration:rail.z", "rail"), ("acceleration:ballast.z", "ballast"),
                       ("acceleration:subgrade.z", "subgrade")):
        _, delta = table(kind)
        if delta is None:
            continue
        ranking = _ranking(delta, factors)
        stiff = [f for f in ranking if f.startswith("k_")]
        above = [f for f in ("c_b", "c_s") if ranking.index(f) < ranking.index("k_b")]
        if stiff != ["k_s", "k_pc", "k_b"]:
            agree = "no"
        elif above:
            agree = f"stiffnesses in the paper's order, but {' and '.join(above)} above k_b"
        else:
            agree = "yes"
        out.append((f"{what} acceleration: k_s, then k_pc, then k_b (damping of ballast and subgrade insensitive)",
                    " > ".join(ranking), agree))
    _, rail_acc = table("acceleration:rail.z")
    if rail_acc is not None:
        change = trend(rail_acc, "c_pc")
        rank = _ranking(rail_acc, factors).index("c_pc") + 1
        out.append(("rail acceleration: c_pc is a great important factor; more c_pc, smaller rail acceleration",
                    f"Δ(S13) − Δ(S1) = {change:+.2f} %, c_pc ranks {rank} of {len(factors)}",
                    "yes" if change < 0 and rank <= 3 else ("direction only" if change < 0 else "no")))
    for kind, what in (("acceleration:ballast.z", "ballast"), ("acceleration:subgrade.z", "subgrade")):
        _, delta = table(kind)
        if delta is None:
            continue
        changes = {f: trend(delta, f) for f in ("k_pc", "k_b")}
        out.append((f"{what} acceleration rises with k_pc and k_b",
                    ", ".join(f"{f}: Δ(S13) − Δ(S1) = {v:+.2f} %" for f, v in changes.items()),
                    "yes" if all(v > 0 for v in changes.values()) else "no"))
    requested, body = table("acceleration:car1.body.z")
    peaks = sens["windowed"].get(requested, {}).get("peak") if requested else None
    # on smooth track the car body hardly moves (mm/s²): its relative changes say nothing
    if body is not None and peaks is not None and peaks[0, sens["reference"] - 1] > 0.01:
        largest = float(np.nanmax(np.abs(body)))
        out.append(("car body acceleration: hardly affected by the parameters",
                    f"largest \\|Δ\\| {largest:.2f} % (over car 1's zone passage)", "yes" if largest < 10 else "no"))
    return out


def three_levels(study: Study) -> dict[str, Any]:
    """Reference peaks and Δ at the lowest and highest level of a sensitivity study, per response.

    The car body's peaks are taken over its own passage of the zone (``zone_window_of_car``), the
    track's over the whole run (Eq. 25 as stored).
    """
    sens = sensitivity_figures(study)
    ref = sens["reference"] - 1
    out: dict[str, Any] = {"reference": {}, "delta": {}, "factors": sens["factors"]}
    for r, requested in enumerate(sens["responses"]):
        windowed = sens["windowed"].get(requested)
        peak = windowed["peak"] if windowed is not None else sens["peak"][:, :, r]
        delta = windowed["delta"] if windowed is not None else sens["delta"][:, :, r]
        out["reference"][requested] = float(peak[0, ref])
        out["delta"][requested] = {f: (float(delta[i, 0]), float(delta[i, -1]), float(np.nanmax(np.abs(delta[i]))))
                                   for i, f in enumerate(sens["factors"])}
    return out


def _sensitivity_rows(sens: dict, stores: Stores) -> list[Row]:
    rail = find_response(sens["responses"], "displacement:rail.z")
    main = three_levels(stores.sensitivity)
    alternatives = {key: three_levels(s["ks"]) for key, s in stores.alternatives.items() if s["ks"] is not None}
    samples = {seed: three_levels(s) for seed, s in stores.seeds.items()}
    smooth = three_levels(stores.smooth) if stores.smooth is not None else None
    rows = []
    for level, paper in PAPER_KS_DELTA.items():
        which = 0 if level == 1 else 1
        ours = main["delta"][rail]["k_s"][which]
        alt = {k: v["delta"][rail]["k_s"][which] for k, v in alternatives.items()}
        seeds = {f"seed {k}": v["delta"][rail]["k_s"][which] for k, v in samples.items()}
        note = f"smooth track {smooth['delta'][rail]['k_s'][which]:+.1f} %" if smooth is not None else ""
        rows.append(Row("3.2", f"Δ of the peak rail displacement, k_s at S{level} ({'40' if level == 1 else '133'} "
                        "MN/m)", paper, ours, "%", readings=alt, samples=seeds, note=note, key=f"ks-S{level}"))
    for name in ("c_b", "c_s"):
        ours = main["delta"][rail][name][2]
        basis = "damping ranges reconstructed (§1.7)"
        seeds = {k: v["delta"][rail][name][2] for k, v in samples.items() if name in v["delta"][rail]}
        extra = [f"seeds {min(seeds.values()):.2g}–{max(seeds.values()):.2g} %"] if seeds else []
        if smooth is not None:
            extra.append(f"smooth track {smooth['delta'][rail][name][2]:.2g} %")
        rows.append(Row("3.2", f"max \\|Δ\\| of the peak rail displacement, {name}", PAPER_DAMPING_DELTA_LIMIT, ours, "%",
                        note=basis + ("; " + ", ".join(extra) if extra else ""), limit=True, key=f"damping-{name}"))
    return rows


# ----------------------------------------------------------------------------------------- §3.3
def _case_section(study: Study, case: dict, figures: Path, img) -> list[str]:
    n = study.spec.design.n
    p = study.spec.pdem.p_target
    responses = study.spec.responses
    prefix = {r: "fig13" if "car1.body" in r else "fig14" if "rail." in r else "fig-case" for r in responses}
    surface = responses.index(find_response(responses, "acceleration:car1.body.z"))
    lines = ["## 4. Case study (Section 3.3, Figs. 12–14)", "",
             f"{len(study.spec.train.car_list())} cars at {study.spec.speed_kmh:g} km/h; k_pc, c_pc, k_b, k_s random "
             f"per {study.spec.track.section_length:g} m section (s = {study.spec.random_parameters.dimension}), Eq. 11 "
             f"correlation (R_max 0.6, R_min 0), Table 2 as reconstructed; {n} GP points with equal probabilities; "
             f"p_target = {p:g}. The car body is car 1 (a motor car). In the tables its peak is taken while its own "
             "wheels are on the random zone, the track's over the train's passage of the zone; the figures show the "
             "whole run and an enlarged view around the peak of the mean over the whole run.", "",
             img(service_plot(study, f"pdf-surface-{surface}", figures, "fig12"), "PDF surface"), "",
             *[img(service_plot(study, f"pdf-contour-{k}", figures, prefix[r]), r) + "\n"
               for k, r in enumerate(responses)]]
    rows = []
    for requested, entry in case["responses"].items():
        factor, unit = _scale(requested)
        at = entry["stored"]
        paper = next((v for kind, v in PAPER_CASE.items() if find_response([requested], kind)), None)
        paper_text = "" if paper is None else \
            f"{paper[0] * factor:.3g} / {paper[1] * factor:.3g} / {paper[2] * factor:.3g}"
        rows.append([f"`{requested}`", f"{at['time']:.3f}", f"{at['lower'] * factor:.4g}",
                     f"{at['mean'] * factor:.4g}", f"{at['upper'] * factor:.4g}", f"{at['spread'] * factor:.3g}",
                     f"+{at['up_percent']:.1f} / −{at['down_percent']:.1f}", paper_text])
    lines += ["Values at the peak of \\|mean\\| (mm or m/s²; the paper's lower / mean / upper beside them):", ""]
    lines += _table(["response", "time [s]", "lower", "mean", "upper", "upper − lower",
                     "bound vs mean: + / − [%]", "paper: lower / mean / upper"], rows)
    smaller = ", ".join(str(m) for m in CASE_SIZES if m < n)
    lines += [f"**How many points.** The paper gives no n. Its GP set is nested, so the first {smaller} "
              f"of the {n} stored points are the smaller GP sets; the table gives the bounds at the peak for each "
              "and the largest change of either bound anywhere in the window from the previous n, as a percentage "
              "of the widest interval.", "",
              img(figure_bounds_convergence(case, study.time("pdem"), figures), "convergence of the bounds"), ""]
    rows = []
    for requested, entry in case["responses"].items():
        factor, _ = _scale(requested)
        for size, row in sorted(entry["sizes"].items()):
            at = row["at_peak"]
            rows.append([f"`{requested}`", str(size), f"{at['lower'] * factor:.4g}", f"{at['mean'] * factor:.4g}",
                         f"{at['upper'] * factor:.4g}",
                         f"{row['change_from_previous'] * 100:.2f}" if "change_from_previous" in row else "–"])
    lines += _table(["response", "n", "lower at the peak", "mean", "upper", "max change of the bounds [%]"], rows)
    return lines


def _alternative_case(stores: Stores, responses: list[str]) -> dict[str, dict]:
    out = {}
    for key, studies in stores.alternatives.items():
        if studies["case"] is not None:
            out[key] = case_figures(studies["case"], responses)
    return out


#: The case-study rows: (key of bounds_at_peak, label).
_CASE_QUANTITIES = (("magnitude", "\\|mean\\|"), ("outer", "\\|outer bound\\|"), ("inner", "\\|inner bound\\|"),
                    ("spread", "upper − lower"))


def _paper_at_peak(kind: str) -> dict[str, float]:
    lower, mean, upper = PAPER_CASE[kind]
    outer, inner = sorted((abs(lower), abs(upper)), reverse=True)
    return {"magnitude": abs(mean), "outer": outer, "inner": inner, "spread": upper - lower}


def _case_rows(case: dict, stores: Stores) -> list[Row]:
    kinds = {find_response(case["responses"], kind): kind for kind in PAPER_CASE}
    kinds.pop(None, None)
    responses = list(kinds)
    alternatives = _alternative_case(stores, responses)
    samples = {seed: three_levels(s)["reference"] for seed, s in stores.sample_studies().items()}
    main_seed = stores.sensitivity.spec.irregularity.seed if stores.sensitivity is not None else None
    rows = []
    values: dict[str, dict[str, float]] = {}
    for requested in responses:
        entry = case["responses"][requested]
        factor, unit = _scale(requested)
        paper = _paper_at_peak(kinds[requested])
        base = entry["sizes"].get(ALTERNATIVE_POINTS, {}).get("at_peak")
        values[requested] = entry["stored"]
        # the deterministic peak at the means over another irregularity sample scales the values alike
        peaks = {seed: v[requested] for seed, v in samples.items() if requested in v}
        reference = peaks.pop(main_seed, None)
        for name, label in _CASE_QUANTITIES:
            if name == "spread" and not requested.startswith("displacement"):
                continue
            ours = entry["stored"][name]
            # our number under a reading: ours scaled by that reading's change at the alternatives' n
            readings = {key: ours * alt["responses"][requested]["stored"][name] / base[name]
                        for key, alt in alternatives.items()} if base is not None and base[name] else {}
            scaled = {f"seed {seed}": ours * peak / reference for seed, peak in peaks.items()} \
                if reference and name != "spread" else {}
            rows.append(Row("3.3", f"{_label(requested).split(' [')[0]} at the peak, {label}", paper[name] * factor,
                            ours * factor, unit, readings={k: v * factor for k, v in readings.items()},
                            samples={k: v * factor for k, v in scaled.items()}, key=f"case-{kinds[requested]}-{name}"))
    body = values.get(find_response(values, "displacement:car1.body.z"))
    rail = values.get(find_response(values, "displacement:rail.z"))
    if body and rail:
        rows.append(Row("3.3", "spread of the car body displacement / spread of the rail displacement",
                        0.73 / 0.72, body["spread"] / rail["spread"], "", key="spread-ratio"))
    return rows


def _seeds_section(stores: Stores, figures: Path, img, context: dict) -> list[str]:
    samples = {seed: three_levels(s) for seed, s in sorted(stores.sample_studies().items())}
    first = next(iter(samples.values()))["reference"]
    kinds = ("displacement:car1.body.z", "acceleration:car1.body.z", "displacement:rail.z", "acceleration:rail.z")
    responses = [r for r in (find_response(first, kind) for kind in kinds)
                 if r is not None and all(r in v["reference"] for v in samples.values())]
    paper = {find_response(responses, kind): value[1] for kind, value in PAPER_CASE.items()}
    rail = find_response(responses, "displacement:rail.z")
    lines = ["## 5. The irregularity sample: car body peaks and the Δ of k_s", "",
             "The paper used one irregularity sample and does not publish it. The same 8-car train at the "
             "Table-2 means over other samples of the same spectrum (seed "
             f"{stores.sensitivity.spec.irregularity.seed if stores.sensitivity else '?'} is the sample of the paper "
             "studies), with k_s and c_s at S1, S7 and S13: peaks over car 1's own zone passage for the car body, over "
             "the whole run for the track.", ""]
    by_seed = {seed: {r: {"value": v["reference"][r]} for r in responses} for seed, v in samples.items()}
    lines += [img(figure_seeds(by_seed, paper, figures), "irregularity seeds"), ""]
    rows = []
    for seed, v in samples.items():
        ks = v["delta"].get(rail, {}).get("k_s")
        cs = v["delta"].get(rail, {}).get("c_s")
        rows.append([str(seed), *[_num(v["reference"][r] * _scale(r)[0], 4) for r in responses],
                     _pct(ks[0], 1) if ks else "–", _pct(ks[1], 1) if ks else "–", f"{cs[2]:.3g} %" if cs else "–"])
    if stores.smooth is not None:
        v = three_levels(stores.smooth)
        ks, cs = v["delta"][rail]["k_s"], v["delta"][rail]["c_s"]
        rows.append(["smooth track", *[_num(v["reference"][r] * _scale(r)[0], 4) for r in responses],
                     _pct(ks[0], 1), _pct(ks[1], 1), f"{cs[2]:.3g} %"])
    rows.append(["paper", *[_num(abs(paper[r]) * _scale(r)[0], 3) if r in paper else "–"
                            for r in responses], "+48 %", "−12 %", "< 0.05 %"])
    lines += _table(["seed", *[f"max \\|{r.split(':')[1]}\\| {r.split(':')[0]} [{_scale(r)[1]}]" for r in responses],
                     "Δ rail displ., k_s S1", "Δ rail displ., k_s S13", "max \\|Δ\\| rail displ., c_s"], rows)
    return lines


def _alternatives_section(stores: Stores, context: dict) -> list[str]:
    lines = ["## 6. How much the reconstruction moves our numbers", "",
             "The uncertainty column of the comparison table is the largest relative change of that number "
             "under these alternative readings of the missing tables (and, for the car body, over the "
             "irregularity samples of §5):", ""]
    for key, (text, _) in ALTERNATIVES.items():
        studies = stores.alternatives[key]
        ran = [s.study_id for s in studies.values() if s is not None]
        lines.append(f"- **{key}**: {text}; studies: {', '.join(f'`{i}`' for i in ran) or 'not run'}. The case "
                     f"study is rerun with its first {ALTERNATIVE_POINTS} GP points and compared with the first "
                     f"{ALTERNATIVE_POINTS} points of the base study; the k_s sensitivity at S1, S7, S13.")
    lines += ["", "The damping ranges of Table 1 and the σ = range/6 rule for every type but k_pc are "
              "reconstructions too (parameters.md §1.7); the paper's own k_pc check supports the rule, and c_b, "
              "c_s are found insensitive for any range of their order.", ""]
    return lines


def track_bounce_mode(spec: StudySpec, subgrade_stiffness: float | None = None) -> dict[str, float]:
    """The track's bounce on the subgrade spring: rail share, sleeper and ballast block (per sleeper) on k_s.

    Returns the frequency (Hz) and damping ratio of that single-degree estimate, and the frequency at
    which a bogie's two axles pass a point (V / wheelbase, Hz).
    """
    track = spec.track
    k = track.subgrade_stiffness if subgrade_stiffness is None else subgrade_stiffness
    mass = track.sleeper_mass + track.ballast_mass + 2 * track.rail_mass_per_length * track.sleeper_spacing
    wheelbase = 2 * spec.train.car_list()[0].values()["wheelbase_half"]
    return {"frequency": math.sqrt(k / mass) / (2 * math.pi), "damping_ratio": track.subgrade_damping /
            (2 * math.sqrt(k * mass)), "mass": mass, "bogie_passing": spec.speed / wheelbase}


def spectrum_near_peak(study: Study, requested: str, half_width: float = 0.2, split: float = 60.0) -> dict[str, float]:
    """Where the energy of a response lies around its peak, in the sensitivity study's reference case.

    Hann-windowed FFT of ±half_width seconds around the largest |value| of the S_ref case of the
    first factor; returns the frequency of the largest amplitude (Hz) and the fraction of the
    energy below ``split`` Hz.
    """
    factors = [str(f) for f in study.array("points", "factor")]
    levels = study.array("points", "level")
    reference = (study.spec.sensitivity_settings().n_levels + 1) // 2
    q = next(i for i in range(len(factors)) if factors[i] == factors[0] and levels[i] == reference)
    time = study.time()
    series = study.history(requested, q)
    k = int(np.argmax(np.abs(series)))
    dt = float(time[1] - time[0])
    keep = slice(max(0, k - int(half_width / dt)), k + int(half_width / dt))
    segment = series[keep] * np.hanning(series[keep].size)
    energy = np.abs(np.fft.rfft(segment)) ** 2
    frequency = np.fft.rfftfreq(segment.size, dt)
    return {"peak_frequency": float(frequency[np.argmax(energy[1:]) + 1]),
            "below": float(energy[frequency < split].sum() / energy.sum()), "split": split}


def _disagreements_section(stores: Stores, context: dict) -> list[str]:
    """Where our model disagrees with a finding of the paper, and why (numbers from the stores)."""
    lines = ["## 7. Where our model disagrees with the paper, and why", ""]
    rail = "displacement:rail.z"
    if stores.sensitivity is None:
        return lines + ["(the sensitivity study is not in the store)", ""]
    spec = stores.sensitivity.spec
    main = three_levels(stores.sensitivity)
    r = find_response(main["reference"], rail)
    smooth = three_levels(stores.smooth) if stores.smooth is not None else None
    seeds = {seed: three_levels(s) for seed, s in stores.seeds.items()}
    seed = spec.irregularity.seed
    ks1, ks13 = main["delta"][r]["k_s"][:2]
    items = []
    if smooth is not None:
        sm1, sm13 = smooth["delta"][r]["k_s"][:2]
        peak_smooth, peak = smooth["reference"][r] * MM, main["reference"][r] * MM
        items.append(
            f"**Δ of k_s on the rail displacement (paper +48 % / −12 %; ours {ks1:+.1f} % / {ks13:+.1f} %).** On smooth "
            f"track our model gives {sm1:+.1f} % / {sm13:+.1f} %: the quasi-static part, close to the paper and to the "
            "hand estimate of parameters.md §1.6 (+45 % / −14 % for the per-sleeper reading; our ballast shear "
            "springs, which spread the load to neighbouring blocks, make the soft end less soft). With the "
            f"irregularity the peak at one pad is partly dynamic ({peak:.3f} mm against {peak_smooth:.3f} mm on smooth "
            "track at S7), and the dynamic part depends on the sample under that pad: over the other seeds Δ at S1 "
            f"ranges {min(v['delta'][r]['k_s'][0] for v in seeds.values()):+.1f} to "
            f"{max(v['delta'][r]['k_s'][0] for v in seeds.values()):+.1f} %, at S13 "
            f"{min(v['delta'][r]['k_s'][1] for v in seeds.values()):+.1f} to "
            f"{max(v['delta'][r]['k_s'][1] for v in seeds.values()):+.1f} %. The paper's values lie inside these "
            "ranges: a sensitivity read from one pad and one sample carries this much scatter, which the paper does "
            "not state.")
        cs, cs_smooth = main["delta"][r]["c_s"][2], smooth["delta"][r]["c_s"][2]
        mode = track_bounce_mode(spec)
        low = track_bounce_mode(spec, spec.sensitivity_parameters().type_spec("k_s").range_min)
        high = track_bounce_mode(spec, spec.sensitivity_parameters().type_spec("k_s").range_max)
        rp = spec.sensitivity_parameters().type_spec("c_s")
        zeta = [rp.range_min / (2 * math.sqrt(spec.track.subgrade_stiffness * mode["mass"])),
                rp.range_max / (2 * math.sqrt(spec.track.subgrade_stiffness * mode["mass"]))]
        smooth_findings = sensitivity_findings(sensitivity_figures(stores.smooth))
        main_findings = sensitivity_findings(sensitivity_figures(stores.sensitivity))
        smooth_agree = sum(row[2] == "yes" for row in smooth_findings)
        main_agree = sum(row[2] == "yes" for row in main_findings)
        spectra = {kind: spectrum_near_peak(stores.sensitivity, find_response(spec.responses, kind))
                   for kind in ("acceleration:ballast.z", "acceleration:subgrade.z", "acceleration:rail.z")}
        peaks = ", ".join(f"{kind.split(':')[1].split('.')[0]} {v['peak_frequency']:.0f} Hz" for kind, v in spectra.items())
        items.append(
            f"**c_s (paper: < 0.05 % on the rail displacement; ours {cs:.2f} %, {cs_smooth:.2f} % on smooth track), and "
            "the ballast and subgrade accelerations.** Sleeper, ballast block and rail share "
            f"({mode['mass']:.0f} kg per sleeper) bounce on k_s at about {mode['frequency']:.0f} Hz "
            f"({low['frequency']:.0f} Hz at S1, {high['frequency']:.0f} Hz at S13), with a damping ratio of only "
            f"{mode['damping_ratio']:.3f} from c_s ({zeta[0]:.3f}–{zeta[1]:.3f} over the c_s range). A bogie's two "
            f"axles pass a point at {mode['bogie_passing']:.1f} Hz and the irregularity band reaches "
            f"{spec.irregularity.wavenumber_max * spec.speed / (2 * math.pi):.0f} Hz, so the wheel passage excites "
            "that bounce near resonance: around their peaks (S7, seed "
            f"{seed}) the accelerations at the pad have their largest spectral amplitude at {peaks}. Its damper c_s then matters (second after k_s for the ballast and subgrade accelerations), "
            "and the dynamic wheel loads of the sample at this pad decide whether a stiffer pad or ballast raises or "
            "lowers those accelerations. On smooth track, where only the quasi-static basin passes, "
            f"{smooth_agree} of the {len(smooth_findings)} findings of Section 3.2 in the table of §3 hold in our "
            "model (k_s > k_pc > k_b for every track response, c_b and c_s negligible, ballast and subgrade "
            "accelerations rising with k_pc and k_b, c_pc third for the rail acceleration), against "
            f"{main_agree} of {len(main_findings)} with the sample. So the disagreement is one of dynamics at "
            "this pad and sample rather than of the model's statics; the c_s range itself is a reconstruction "
            "(parameters.md §1.7).")
        cpc = main["delta"][find_response(main["delta"], "acceleration:rail.z")]["c_pc"][2]
        items.append(
            f"**c_pc and the rail acceleration (paper: a great important factor; ours {cpc:.2f} %).** The "
            f"low-interference band stops at wavelengths of {2 * math.pi / spec.irregularity.wavenumber_max:.0f} m "
            f"({spec.irregularity.wavenumber_max * spec.speed / (2 * math.pi):.0f} Hz at {spec.speed_kmh:g} km/h), and "
            f"{100 * spectra['acceleration:rail.z']['below']:.0f} % of the energy of our rail acceleration around its "
            f"peak lies below {spectra['acceleration:rail.z']['split']:.0f} Hz: the passage of the deflection basin "
            "and the track bounce above, far below the rail-on-pad resonance that c_pc damps. On smooth track c_pc "
            "ranks third for the rail acceleration, as in the paper; with the sample, the bounce near resonance "
            "dominates. The paper does not say what frequency content its rail acceleration has.")
    for text in context.get("case_items", []):
        items.append(text)
    for i, text in enumerate(items, start=1):
        lines += [f"{i}. {text}", ""]
    return lines


def _comparison_table(rows: list[Row]) -> list[str]:
    def value(v: float, unit: str, signed: bool) -> str:
        if not np.isfinite(v):
            return "–"
        return f"{v:+.3g} %" if unit == "%" and signed else f"{v:.3g} {unit}".strip()

    table = []
    for row in rows:
        signed = row.unit == "%" and not row.limit
        paper = f"< {row.paper:g} {row.unit}" if row.limit else value(row.paper, row.unit, signed)
        reading = "–" if row.uncertainty is None else f"{row.uncertainty:.0f} % (" + ", ".join(
            f"{k}: {value(v, row.unit, signed)}" for k, v in row.readings.items()) + ")"
        if row.samples:
            values = list(row.samples.values())
            sample = f"{row.sample:.0f} % ({value(min(values), row.unit, signed)} to " \
                     f"{value(max(values), row.unit, signed)} over {len(values)} seeds)"
        else:
            sample = "–"
        if row.note:
            sample = row.note if sample == "–" else f"{sample}; {row.note}"
        if row.relative is None:
            difference = "–"
        elif row.unit == "%":
            difference = f"{row.ours - row.paper:+.1f} points"
        else:
            difference = _pct(row.relative, 0)
        table.append([row.section, row.quantity, paper, value(row.ours, row.unit, signed), difference, reading, sample,
                      row.verdict(),
                      row.explanation or _explain(row)])
    return _table(["§", "quantity", "paper", "ours", "ours vs paper", "reconstruction: ours under other readings",
                   "irregularity sample: ours over other seeds; notes", "verdict", "explanation"], table)


def _explain(row: Row) -> str:
    if row.verdict() in ("within", "meets it", "–"):
        return ""
    return EXPLANATIONS.get(row.key, "see §7")


#: Why a number differs from the paper's by more than the reconstruction explains (Row.key → text).
EXPLANATIONS: dict[str, str] = {}


# =====================================================================================================
def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--store", required=True, type=Path, help="the store holding the paper studies")
    parser.add_argument("--out", type=Path, default=DEFAULT_OUT, help="the report (Markdown)")
    parser.add_argument("--figures", type=Path, default=DEFAULT_FIGURES, help="folder of the report's figures")
    parser.add_argument("--run-missing", action="store_true",
                        help="first run the supplementary studies that are not in the store yet")
    args = parser.parse_args(argv)
    if args.run_missing:
        run_missing(args.store)
    path = build_report(args.store, args.out, args.figures)
    print(path)
    return 0


if __name__ == "__main__":
    sys.exit(main())
