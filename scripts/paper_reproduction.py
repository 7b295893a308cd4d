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
from matplotlib.colors import to_rgba  # noqa: E402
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
def find_study(store_dir: Path, name: str, completed: bool = True) -> str | None:
    """Id of the newest completed study of that name (of any status with ``completed=False``), or None."""
    for study_id in store.list_studies(store_dir):
        attrs = store.read_attrs(store.study_path(store_dir, study_id))
        if attrs.get("name") == name and (attrs.get("status") == "completed" or not completed):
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
    _status: dict[str, np.ndarray] = field(default_factory=dict, repr=False)

    @classmethod
    def open(cls, store_dir: Path, study_id: str) -> Study:
        path = store.existing_study_path(store_dir, study_id)
        attrs = store.read_attrs(path)
        return cls(study_id, path, validate_spec(json.loads(attrs["spec"])), attrs)

    @property
    def complete(self) -> bool:
        """Whether the run finished (every point and every analysis stage)."""
        return self.attrs.get("status") == "completed"

    def point_status(self, group: str) -> np.ndarray:
        """Status of the group's points, read once: every number of a running study is of one snapshot."""
        if group not in self._status:
            self._status[group] = store.point_status(self.path, group)
        return self._status[group]

    def progress(self) -> dict[str, tuple[int, int]]:
        """Completed and total simulations of each point group (``points``, ``mcs_points``)."""
        out = {}
        for group in ("points", "mcs_points"):
            status = self.point_status(group)
            if status.size:
                out[group] = (int((status == store.STATUS_OK).sum()), int(status.size))
        return out

    def progress_text(self) -> str:
        """'status running: 312 of 800 points, …' for a study that is not complete."""
        names = {"points": "points", "mcs_points": "MCS samples"}
        parts = [f"{done} of {total} {names[group]}" for group, (done, total) in self.progress().items()]
        return f"status {self.attrs.get('status', '?')}: " + ", ".join(parts) + " done"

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
                done = self.point_status(group) == store.STATUS_OK
                seconds.append(self.array(group, "wall_seconds")[done])
        if seconds:
            values = np.concatenate(seconds)
            # the first point of each worker compiles the kernels: the median is the honest figure
            out.update(simulations=int(values.size), median_seconds=float(np.median(values)),
                       simulation_hours=float(values.sum() / 3600))
        return out


def _parse_time(text: str) -> _dt.datetime:
    return _dt.datetime.fromisoformat(text.replace("Z", "+00:00"))


def pdem_of_first_points(study: Study, requested: str, n: int, probabilities: np.ndarray | None = None) -> SimpleNamespace:
    """PDEM of a response over the first n stored points, with equal probabilities 1/n (or those given).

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
    weights = np.full(n, 1.0 / n) if probabilities is None else np.asarray(probabilities, dtype=float)
    result = solve_gdee(z, zdot, weights, layout.dt, n_cells=settings.n_cells,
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
def mcs_of_completed_samples(study: Study, requested: str) -> SimpleNamespace:
    """Monte Carlo statistics over the completed samples of a study whose run has not finished.

    The same function and settings as the pipeline's ``mcs`` stage (which runs only once every sample
    is done); the samples are independent draws, so the completed ones are a smaller Monte Carlo run.
    """
    from tbtss_core.probability import mcs_statistics

    ok = study.point_status("mcs_points") == store.STATUS_OK
    samples = study.history(requested, slice(None), group="mcs_points")[ok]
    spec = study.spec
    result = mcs_statistics(samples, time=study.layout.display_time, p_target=spec.pdem.p_target,
                            pdf_times=spec.pdf_times(), bins=spec.mcs.bins, pdf_method=spec.mcs.pdf_method)
    return SimpleNamespace(time=result.time, n_samples=result.n_samples,
                           **{name: getattr(result, name) for name in ("mean", "std", "lower", "upper",
                                                                     "mean_standard_error", "std_standard_error")})


def quadrature_reference(study: Study, requested: str, n_nodes: int = 80, every: int = 1,
                         tail_points: int = 10, trim: int = 0) -> SimpleNamespace:
    """Mean and std of a one-parameter study by Gauss–Hermite quadrature, free of Monte Carlo's noise.

    Every completed simulation (the design's points and the Monte Carlo samples) is a history at one
    value of the single random parameter; mapped to the standard normal z of that value and sorted,
    they sample the response as a function of z densely (spacing ~ 1e-3 near z = 0 for a few thousand).
    At each time the response is interpolated linearly in z at the ``n_nodes`` probabilists'
    Gauss–Hermite nodes, and extended beyond the outermost simulations by a least-squares line through
    the ``tail_points`` outermost ones; ``every`` > 1 uses every so-many simulation only (to measure
    the interpolation error by halving the data), ``trim`` > 0 drops that many outermost simulations on
    each side (to measure the error of the straight-line tails, conservatively).

    Returns ``time``, ``mean``, ``std`` (display rate), ``n`` (simulations used) and ``z_range``.
    """
    from scipy import special, stats

    rp = study.spec.random_parameters
    if rp is None or rp.dimension != 1:
        raise ValueError("quadrature_reference: the study must have exactly one random variable")
    marginal = rp.type_spec(rp.random[0]).marginal()
    thetas, histories = [], []
    for group in ("points", "mcs_points"):
        ok = study.point_status(group) == store.STATUS_OK
        if ok.any():
            thetas.append(study.array(group, "theta")[ok, 0])
            histories.append(study.history(requested, slice(None), group=group)[ok].astype(float))
    z = stats.norm.ppf(marginal.cdf(np.concatenate(thetas)))
    values = np.concatenate(histories)
    order = np.argsort(z, kind="stable")
    order = order[trim:order.size - trim][::every]
    z, values = z[order], values[order]
    keep = np.concatenate([[True], np.diff(z) > 0])
    z, values = z[keep], values[keep]
    nodes, weights = special.roots_hermitenorm(n_nodes)
    weights = weights / weights.sum()
    f = np.empty((n_nodes, values.shape[1]))
    inside = (nodes >= z[0]) & (nodes <= z[-1])
    j = np.clip(np.searchsorted(z, nodes[inside]) - 1, 0, z.size - 2)
    w = ((nodes[inside] - z[j]) / (z[j + 1] - z[j]))[:, None]
    f[inside] = (1 - w) * values[j] + w * values[j + 1]
    for side, ends in ((nodes < z[0], slice(0, tail_points)), (nodes > z[-1], slice(-tail_points, None))):
        if side.any():
            slope, intercept = np.polyfit(z[ends], values[ends], 1)
            f[side] = intercept[None, :] + nodes[side][:, None] * slope[None, :]
    mean = weights @ f
    std = np.sqrt(np.maximum(weights @ (f - mean) ** 2, 0.0))
    return SimpleNamespace(time=study.layout.display_time, mean=mean, std=std, n=int(z.size),
                           z_range=(float(z[0]), float(z[-1])))


def voronoi_probabilities_1d(study: Study, n: int) -> np.ndarray:
    """Exact Voronoi-cell probabilities of the first n points of a one-parameter study: the standard-normal
    mass between the midpoints of neighbouring points in z."""
    from scipy import stats

    rp = study.spec.random_parameters
    z = stats.norm.ppf(rp.type_spec(rp.random[0]).marginal().cdf(study.array("points", "theta")[:n, 0]))
    order = np.argsort(z)
    edges = np.concatenate([[-np.inf], 0.5 * (z[order][1:] + z[order][:-1]), [np.inf]])
    cells = np.diff(stats.norm.cdf(edges))
    out = np.empty(n)
    out[order] = cells
    return out


def design_std_error(study: Study, sizes: tuple[int, ...]) -> dict[int, float]:
    """Relative error of the std of the standard-normal variable over the study's own design at each n
    (design only, no simulation): for a response nearly linear in the parameter, the std error of
    equal-weight statistics of those points."""
    from tbtss_core.probability import sample_points

    rp, design = study.spec.random_parameters, study.spec.design
    out = {}
    for n in sizes:
        theta = sample_points(rp, n, design.seed, design.method).theta[:, 0]
        ts = rp.type_spec(rp.random[0])
        z = (theta - ts.mean) / ts.std
        out[n] = float(math.sqrt(np.mean((z - z.mean()) ** 2)) - 1.0)
    return out


def _relative_max_deviation(a: SimpleNamespace, b: SimpleNamespace, window: tuple[float, float]) -> dict[str, float]:
    """max_W |a − b| / max_W |b| of the mean and the std (the comparison's normalisation, b the reference)."""
    inside = (b.time >= window[0]) & (b.time <= window[1])
    return {f"{name}_deviation": float(np.abs(getattr(a, name) - getattr(b, name))[inside].max()
                                       / np.abs(getattr(b, name)[inside]).max()) for name in ("mean", "std")}


def verification_figures(study: Study) -> dict[str, Any]:
    """PDEM against MCS: the comparison at the design's n, the deviation over time, and PDEM at fewer points.

    A study whose run has not finished is compared over the MCS samples completed so far
    (``partial``: True); its PDEM points must all be done.
    """
    window = study.spec.analysis_window()
    n_design = study.spec.design.n
    sizes = sorted({*(m for m in VERIFICATION_SIZES if m < n_design), n_design})
    # the design alone also at sizes the study did not run (2, 4 and 8 times its n)
    out: dict[str, Any] = {"window": window, "responses": {}, "n_mcs": int(study.spec.mcs.n_samples),
                           "partial": not study.complete,
                           "design_std_error": design_std_error(study, (*sizes, 2 * n_design, 4 * n_design,
                                                                        8 * n_design))}
    for requested in study.spec.responses:
        k = study.index(requested)
        if study.complete:
            mcs = SimpleNamespace(time=study.time("mcs"), n_samples=int(study.array("mcs", "samples_used", k)),
                                  **study.statistics("mcs", requested))
        else:
            mcs = mcs_of_completed_samples(study, requested)
        entry = {"mcs": mcs, "sizes": {}}
        for n in sizes:
            pdem = pdem_of_first_points(study, requested, n)
            entry["sizes"][n] = {"comparison": compare_pdem_mcs(pdem, mcs, window=window), "pdem": pdem}
        full = entry["sizes"][study.spec.design.n]
        entry["stored"], entry["pdem"] = full["comparison"], full["pdem"]
        if study.complete:
            # the re-solved GDEE at full size must be the stored one (same function, same settings)
            stored = study.statistics("pdem", requested)["mean"]
            scale = np.abs(stored).max()
            assert np.abs(full["pdem"].mean - stored).max() <= 1e-9 * scale, "re-solved PDEM differs"
        # convergence in n without Monte Carlo's noise: each n against the largest, normalised as the
        # comparison with MCS is (largest |value| of the reference over the window)
        exact = quadrature_reference(study, requested)
        # the reference's own error: half the simulations, half the nodes, and tails extrapolated from
        # further in (the 0.5 % outermost simulations on each side dropped)
        trim = exact.n // 200
        others = (quadrature_reference(study, requested, every=2), quadrature_reference(study, requested, n_nodes=40),
                  quadrature_reference(study, requested, trim=trim))
        exact_error = {name: max(_relative_max_deviation(other, exact, window)[f"{name}_deviation"] for other in others)
                       for name in ("mean", "std")}
        entry.update(exact=exact, exact_error=exact_error,
                     mcs_against_exact=_relative_max_deviation(mcs, exact, window))
        for row in entry["sizes"].values():
            row["against_exact"] = _relative_max_deviation(row["pdem"], exact, window)
        n = study.spec.design.n
        voronoi = pdem_of_first_points(study, requested, n, voronoi_probabilities_1d(study, n))
        points = study.history(requested, slice(0, n)).astype(float)
        direct = SimpleNamespace(time=full["pdem"].time, mean=points.mean(axis=0), std=points.std(axis=0))
        entry["gdee_against_points"] = _relative_max_deviation(full["pdem"], direct, window)
        entry["voronoi"] = {"pdem": voronoi, "comparison": compare_pdem_mcs(voronoi, mcs, window=window),
                            "against_exact": _relative_max_deviation(voronoi, exact, window)}
        out["responses"][requested] = entry
    return out


def points_needed(sizes: dict[int, dict], limit: float = 0.01, against: str = "comparison") -> int | None:
    """Smallest n from which on every larger n has both deviations below the limit.

    ``against``: ``"comparison"`` (deviation from MCS) or ``"against_exact"`` (from the quadrature
    reference, which has no Monte Carlo noise).
    """
    good = None
    for n in sorted(sizes, reverse=True):
        c = sizes[n][against]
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
                # at the peak of the stored mean (the paper's numbers): the bounds' change, % of the spread there
                k = int(np.searchsorted(time, entry["stored"]["time"]))
                at_peak = max(abs(float(stats[b][k] - previous[b][k])) for b in ("lower", "upper"))
                row["change_at_peak"] = at_peak / float(stored["upper"][k] - stored["lower"][k])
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
        factor, _ = _scale(requested)
        for ax, name in zip(row, ("mean", "std"), strict=True):
            ax.axvspan(t0, t1, color="0.93", zorder=0)
            ax.plot(pdem.time, getattr(pdem, name) * factor, color="C0", lw=1.0, label=f"PDEM ({pdem.n} points)")
            ax.plot(mcs.time, getattr(mcs, name) * factor, color="C3", lw=0.8, ls="--",
                    label=f"MCS ({mcs.n_samples} samples)")
            c = entry["stored"]
            ax.set(xlabel="time [s]", ylabel=f"{name} of the {_label(requested)}",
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
    ax.set(xlabel="time [s]", ylabel=_label(requested),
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
        factor, unit = _scale(requested)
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
        near.set(xlabel="time [s]", ylabel=_label(requested), title=f"99.74 % bounds near the peak: {requested}")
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
        factor, unit = _scale(requested)
        values = [abs(seeds[s][requested]["value"]) * factor for s in order]
        ax.plot(range(len(order)), values, "o", color="C0", label="our model, one seed each")
        if main_seed in order:
            ax.plot([order.index(main_seed)], [values[order.index(main_seed)]], "o", color="C1", ms=8,
                    label=f"seed {main_seed} (the paper studies)")
        if requested in paper:
            ax.axhline(abs(paper[requested]) * factor, color="C3", ls="--", label="paper (mean at the peak)")
        ax.set_xticks(range(len(order)), [str(s) for s in order], fontsize=7)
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
    #: role ("verification", "sensitivity", "case") → the newest study of that example whose run has
    #: not finished, where the store holds no completed one
    unfinished: dict[str, Study] = field(default_factory=dict)

    @classmethod
    def find(cls, store_dir: Path) -> Stores:
        def opened(name: str, completed: bool = True) -> Study | None:
            study_id = find_study(store_dir, name, completed)
            return None if study_id is None else Study.open(store_dir, study_id)

        seeds = {seed: s for seed in SPREAD_SEEDS if (s := opened(f"paper-seed-{seed}")) is not None}
        alternatives = {key: {"case": opened(f"paper-alt-{key}-case"), "ks": opened(f"paper-alt-{key}-ks")}
                        for key in ALTERNATIVES}
        main = {role: opened(name) for role, name in EXAMPLES.items()}
        unfinished = {role: s for role, name in EXAMPLES.items()
                      if main[role] is None and (s := opened(name, completed=False)) is not None}
        return cls(main["verification"], main["sensitivity"], main["case"], seeds, opened("paper-smooth"),
                   alternatives, unfinished)

    def any_study(self) -> Study | None:
        """A paper study of the main irregularity sample (for Fig. 8: every paper study shares it)."""
        return next((s for s in (self.case, self.sensitivity, self.verification, *self.unfinished.values())
                     if s is not None), None)

    def sample_studies(self) -> dict[int, Study]:
        """Sensitivity studies by irregularity seed: the main one (its seed) and the spread runs."""
        out = {} if self.sensitivity is None else {self.sensitivity.spec.irregularity.seed: self.sensitivity}
        return {**out, **self.seeds}


def _runs_table(stores: Stores) -> list[str]:
    rows = []
    listed = [(f"{label} (§{section})", getattr(stores, role) or stores.unfinished.get(role))
              for role, label, section in (("verification", "verification", "3.1"),
                                           ("sensitivity", "sensitivity", "3.2"), ("case", "case study", "3.3"))]
    listed += [(f"k_s, c_s over irregularity seed {seed}", s) for seed, s in sorted(stores.seeds.items())]
    listed += [("six factors on smooth track", stores.smooth)]
    listed += [(f"alternative: {key}, {kind}", s) for key, kinds in stores.alternatives.items()
               for kind, s in kinds.items()]
    for role, study in listed:
        if study is None:
            rows.append([role, "not in the store", "", "", "", ""])
            continue
        times = study.run_times()
        if not study.complete:
            rows.append([role, f"`{study.study_id}` (**incomplete**, {study.progress_text()})", study.spec.analysis,
                         str(times.get("simulations", "")), "", f"{times['median_seconds']:.2f} s"
                         if "median_seconds" in times else ""])
            continue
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

    incomplete = _incomplete_note(stores)
    if incomplete:
        lines += incomplete
    any_study = stores.any_study()
    if any_study is not None:
        sample = irregularity_sample(any_study)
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

    verification = stores.verification or stores.unfinished.get("verification")
    if verification is not None and _points_done(verification) and _mcs_done(verification) >= 4:
        ver = verification_figures(verification)
        context["verification"] = ver
        body += _verification_section(verification, ver, figures, img)
        rows += _verification_rows(ver)
    else:
        body += _missing_section("2. PDEM against Monte Carlo (Section 3.1, Fig. 9)", "verification", verification)
        rows += _missing_rows("verification", verification)

    if stores.sensitivity is not None:
        sens = sensitivity_figures(stores.sensitivity)
        context["sensitivity"] = sens
        body += _sensitivity_section(stores.sensitivity, sens, figures, img, stores.smooth)
        rows += _sensitivity_rows(sens, stores)
    else:
        body += _missing_section("3. Sensitivity (Section 3.2, Figs. 10–11)", "sensitivity",
                                 stores.unfinished.get("sensitivity"))
        rows += _missing_rows("sensitivity", stores.unfinished.get("sensitivity"))

    if stores.case is not None:
        responses = [r for r in stores.case.spec.responses]
        case = case_figures(stores.case, responses)
        context["case"] = case
        body += _case_section(stores.case, case, figures, img)
        rows += _case_rows(case, stores, context)
    else:
        body += _missing_section("4. Case study (Section 3.3, Figs. 12–14)", "case", stores.unfinished.get("case"))
        rows += _missing_rows("case", stores.unfinished.get("case"))

    if stores.seeds:
        body += _seeds_section(stores, figures, img, context)

    lines += ["## The paper's numbers beside ours", ""] + _comparison_table(rows) + body
    lines += _alternatives_section(stores, context)
    lines += _disagreements_section(stores, context)
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text("\n".join(lines).rstrip() + "\n", encoding="utf-8")
    return out


def _points_done(study: Study) -> bool:
    done, total = study.progress().get("points", (0, 0))
    return total > 0 and done == total


def _mcs_done(study: Study) -> int:
    return study.progress().get("mcs_points", (0, 0))[0]


def _incomplete_note(stores: Stores) -> list[str]:
    """A plain statement, at the top of the report, of every paper study whose run has not finished."""
    if not stores.unfinished:
        return []
    items = [f"- `{s.study_id}` ({EXAMPLES[role]}): {s.progress_text()}." for role, s in stores.unfinished.items()]
    use = []
    if "verification" in stores.unfinished:
        v = stores.unfinished["verification"]
        if _points_done(v) and _mcs_done(v) >= 4:
            use.append(f"§2 compares PDEM with the {_mcs_done(v)} Monte Carlo samples completed so far instead of "
                       f"{v.spec.mcs.n_samples}, so its Monte Carlo standard errors are larger than the paper's")
        else:
            use.append("§2 (the verification) is left out")
    if "case" in stores.unfinished:
        use.append("§4 (the case study) is left out: its GP points are not all done, and a part of a GP set is "
                   "not a GP set")
    if "sensitivity" in stores.unfinished:
        use.append("§3 (the sensitivity study) is left out")
    return ["**Incomplete.** These paper studies had not finished when this report was generated:", "", *items, "",
            "So " + "; ".join(use) + ". Their rows in the comparison table say so. Rerun the script once they "
            "have finished.", ""]


def _missing_section(title: str, role: str, study: Study | None) -> list[str]:
    state = "is not in the store" if study is None else f"has not finished (`{study.study_id}`, {study.progress_text()})"
    return [f"## {title}", "", f"Not shown: the `{EXAMPLES[role]}` study {state}.", ""]


def _missing_rows(role: str, study: Study | None) -> list[Row]:
    """The paper's numbers of a study that cannot be computed yet, with ours left empty."""
    reason = ("not computed: " + (f"`{EXAMPLES[role]}` not in the store" if study is None
                                  else f"`{study.study_id}` incomplete ({study.progress_text()})"))
    nan = float("nan")
    rows: list[Row] = []
    if role == "verification":
        for what in ("rail displacement", "rail acceleration"):
            rows += [Row("3.1", f"PDEM−MCS max deviation, {name} of the {what}", 1.0, nan, "%", limit=True,
                         explanation=reason) for name in ("mean", "std")]
            rows.append(Row("3.1", f"PDEM points for < 1 % ({what})", 400, nan, "points", explanation=reason))
    elif role == "sensitivity":
        rows += [Row("3.2", f"Δ of the peak rail displacement, k_s at S{level}", paper, nan, "%", explanation=reason)
                 for level, paper in PAPER_KS_DELTA.items()]
        rows += [Row("3.2", f"max \\|Δ\\| of the peak rail displacement, {name}", PAPER_DAMPING_DELTA_LIMIT, nan, "%",
                     limit=True, explanation=reason) for name in ("c_b", "c_s")]
    else:
        for kind in PAPER_CASE:
            paper = _paper_at_peak(kind)
            factor, unit = _scale(kind)
            what = _label(kind).split(" [")[0]
            for name, label in _CASE_QUANTITIES:
                if name == "spread" and not kind.startswith("displacement"):
                    continue
                rows.append(Row("3.3", f"{what} at the peak, {label}", paper[name] * factor, nan, unit,
                                explanation=reason))
            for name, label, stated in _paper_percentages(kind):
                rows.append(Row("3.3", f"{what} at the peak, {label}", paper[name], nan, "%",
                                note=stated, explanation=reason))
        rows.append(Row("3.3", "spread of the car body displacement / spread of the rail displacement", 0.73 / 0.72,
                        nan, "", explanation=reason))
    return rows


MODEL_NOTE = [
    "**Model.** The vertical half-track model of `docs/model.md` (10 DOF per car; rail Euler–Bernoulli "
    "beam on pads, sleepers, ballast and subgrade blocks; Hertz contact; k_b, c_b, k_s, c_s per sleeper, "
    "shared by both rails). The paper's model is 3D (38 DOF per car, Kalker creep). Every study here was run "
    "with the vertical model, before the repository's 3D model (`model: \"3d\"`, docs/model.md §12–13) was "
    "merged; vertical responses on tangent track with a vertical irregularity only are what the 3D model adds "
    "least to.",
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
    n_design, n_planned = study.spec.design.n, ver["n_mcs"]
    n_mcs = min(entry["mcs"].n_samples for entry in ver["responses"].values())
    t0, t1 = ver["window"]
    partial = [] if not ver["partial"] else [
        f"**Incomplete:** the run had {n_mcs} of its {n_planned} Monte Carlo samples done when this report was "
        f"generated, so Monte Carlo here is over those {n_mcs} (independent draws, so a smaller Monte Carlo run; the "
        "same statistics function as the pipeline's `mcs` stage). Its standard errors are √"
        f"({n_planned}/{n_mcs}) = {math.sqrt(n_planned / n_mcs):.2f} times those of the full run.", ""]
    first = next(iter(ver["responses"].values()))
    exact = first["exact"]
    lines = ["## 2. PDEM against Monte Carlo (Section 3.1, Fig. 9)", "", *partial,
             f"1 motor + 1 trailer car at {study.spec.speed_kmh:g} km/h, k_pc ~ N(79, 8.5) MN/m for the whole "
             f"zone; PDEM with the {n_design}-point {study.spec.design.method.upper()} set (equal probabilities) "
             f"against Monte Carlo with {n_mcs} samples of the same input. Deviations are the largest over the zone "
             f"passage ({t0:.3f}–{t1:.3f} s) of |PDEM − MCS|, as a percentage of the largest |MCS value| in it (the "
             "pipeline's `comparison`); the MCS standard errors are normalised the same way. PDEM at n < "
             f"{n_design} re-solves the GDEE on the first n stored points, which are the n-point GP set.", "",
             "**A reference without Monte Carlo's noise.** With one random parameter, every simulation of the study "
             f"(the {n_design} points and the {n_mcs} samples: {exact.n} values of k_pc, z = "
             f"{exact.z_range[0]:.2f} to {exact.z_range[1]:.2f} in standard-normal units) samples the response as "
             "a function of k_pc. Interpolated linearly between them at each time and integrated by Gauss–Hermite "
             "quadrature (80 nodes; beyond the outermost simulations a straight line through the ten outermost), "
             "it gives the exact mean and std to within "
             + ", ".join(f"{100 * e['exact_error']['mean']:.1g} % (mean) and {100 * e['exact_error']['std']:.1g} % "
                         f"(std) for `{r}`" for r, e in ver["responses"].items())
             + " (the largest change with half the simulations, half the nodes, or the tails drawn from the 99 % "
             "innermost simulations). Deviations from it are normalised "
             "by its own largest |value| in the window.", "",
             img(figure_pdem_mcs(ver, figures), "PDEM against MCS, mean and std"), ""]
    if study.complete:
        lines += [img(service_plot(study, f"pdem-vs-mcs-{k}", figures, "fig09"), "PDEM against MCS") + "\n"
                  for k in range(len(study.spec.responses))]
    lines += [img(figure_deviation(ver, figures), "deviation over time"), ""]
    design_error = ver["design_std_error"]
    rows = []
    for requested, entry in ver["responses"].items():
        for n, row in sorted(entry["sizes"].items()):
            c, e = row["comparison"], row["against_exact"]
            rows.append([f"`{requested}`", f"PDEM, n = {n}", f"{100 * c['mean_deviation']:.3f}",
                         f"{100 * c['mean_standard_error']:.3f}", f"{100 * c['std_deviation']:.3f}",
                         f"{100 * c['std_standard_error']:.3f}", f"{100 * e['mean_deviation']:.3f}",
                         f"{100 * e['std_deviation']:.3f}", _pct(100 * design_error[n], 2)])
        v = entry["voronoi"]
        rows.append([f"`{requested}`", f"PDEM, n = {n_design}, Voronoi-cell probabilities",
                     f"{100 * v['comparison']['mean_deviation']:.3f}", "", f"{100 * v['comparison']['std_deviation']:.3f}",
                     "", f"{100 * v['against_exact']['mean_deviation']:.3f}",
                     f"{100 * v['against_exact']['std_deviation']:.3f}", ""])
        m = entry["mcs_against_exact"]
        rows.append([f"`{requested}`", f"MCS, {entry['mcs'].n_samples} samples", "", "", "", "",
                     f"{100 * m['mean_deviation']:.3f}", f"{100 * m['std_deviation']:.3f}", ""])
    lines += _table(["response", "estimate", "mean deviation from MCS [%]", "MCS s.e. of the mean [%]",
                     "std deviation from MCS [%]", "MCS s.e. of the std [%]", "mean deviation from exact [%]",
                     "std deviation from exact [%]", "std of z over the design's points − 1"], rows)
    for requested, entry in ver["responses"].items():
        needed = points_needed(entry["sizes"])
        exact_needed = points_needed(entry["sizes"], against="against_exact")
        largest = max(entry["sizes"])
        e = entry["sizes"][largest]["against_exact"]
        lines += [f"- `{requested}`: against MCS, "
                  + (f"every n ≥ {needed} of those tried keeps both deviations below 1 %" if needed else
                     "no n tried keeps both deviations below 1 %")
                  + "; against the exact reference, "
                  + (f"every n ≥ {exact_needed} of those tried does" if exact_needed else "no n tried does")
                  + f" (at n = {largest}: mean {100 * e['mean_deviation']:.3f} %, std {100 * e['std_deviation']:.2f} %; "
                  f"with Voronoi-cell probabilities {100 * entry['voronoi']['against_exact']['std_deviation']:.2f} % "
                  "on the std)."]
    from_n = next((n for n in sorted(design_error) if all(abs(design_error[m]) < 0.01 for m in design_error if m >= n)),
                  None)
    gdee = max(entry["gdee_against_points"]["std_deviation"] for entry in ver["responses"].values())
    mean_worst = max(row["against_exact"]["mean_deviation"] for entry in ver["responses"].values()
                     for row in entry["sizes"].values())
    voronoi = max(entry["voronoi"]["against_exact"]["std_deviation"] for entry in ver["responses"].values())
    listed = ", ".join(str(n) for n in sorted(design_error) if n >= (from_n or math.inf))
    # how closely the std's deviation follows the point set's own std error, n by n (worst response)
    ratio = {n: max(entry["sizes"][n]["against_exact"]["std_deviation"] for entry in ver["responses"].values())
             / abs(design_error[n]) for n in first["sizes"] if design_error[n]}
    follow = [n for n, r in ratio.items() if 0.7 <= r <= 1.5]
    off = [n for n in ratio if n not in follow]
    lines += ["", "**Where the std's error comes from.** At n = "
              f"{n_design} PDEM's std differs from the plain equal-weight std of its {n_design} histories by at most "
              f"{100 * gdee:.2g} % (the GDEE's own diffusion), so the std's error is mostly that of the point set. The "
              "last column is the std of the standard-normal variable over the first n points of the design, minus 1 "
              "(from the design alone, so also for n the study did not run); for a response linear in k_pc it would "
              "be the std's error. The deviation from the exact std is within a factor 0.7–1.5 of it at n = "
              + (", ".join(map(str, follow)) or "none")
              + ("" if not off else "; at n = " + ", ".join(f"{n} ({100 * ratio[n] * abs(design_error[n]):.2f} % "
                                                            f"against {_pct(100 * design_error[n], 2)})" for n in off)
                 + " it is not: the response is not exactly linear in k_pc") + ". The column "
              f"is {_pct(100 * design_error[n_design], 2)} at n = {n_design}"
              + (f", and below 1 % in magnitude for every listed n ≥ {from_n} ({listed})" if from_n else "") + ". "
              "So with this design and equal probabilities the std needs about "
              + (f"{from_n} points" if from_n else "more points than listed") + " for < 1 %, while the mean is within "
              f"{100 * mean_worst:.2f} % for every n tried. Voronoi-cell probabilities (here exact: the normal mass "
              f"between midpoints in z) bring the std's deviation at n = {n_design} to {100 * voronoi:.2f} %.", ""]
    se = 100 / math.sqrt(2 * (n_mcs - 1))
    lines += [f"With {n_mcs} samples the Monte Carlo standard error of a standard deviation is about "
              f"1/√(2(n − 1)) = {se:.2f} % of it (normal samples), so against Monte Carlo a PDEM–MCS difference of "
              f"the std below about {2 * se:.1f} % (2 standard errors) cannot be told from Monte Carlo's own noise; "
              "the exact reference has no such floor.", ""]
    return lines


def _verification_rows(ver: dict) -> list[Row]:
    rows = []
    design_error = ver["design_std_error"]
    for requested, entry in ver["responses"].items():
        c = entry["stored"]
        n_mcs = entry["mcs"].n_samples
        largest = max(entry["sizes"])
        exact = entry["sizes"][largest]["against_exact"]
        what = _label(requested).split(" [")[0]
        for name in ("mean", "std"):
            deviation, se = 100 * c[f"{name}_deviation"], 100 * c[f"{name}_standard_error"]
            to_exact = 100 * exact[f"{name}_deviation"]
            explanation = ""
            if deviation >= 1.0 or to_exact >= 1.0:
                explanation = (f"against MCS {'within' if deviation <= 2 * se else 'beyond'} 2 standard errors "
                               f"({2 * se:.2f} %); against the exact reference {to_exact:.2f} %"
                               + (f", the {largest}-point design's own std error ({_pct(100 * design_error[largest], 2)}"
                                  " for z, §2)" if name == "std" else "")
                               + f"; Monte Carlo itself is {100 * entry['mcs_against_exact'][f'{name}_deviation']:.2f} % "
                               "from the exact reference")
            rows.append(Row("3.1", f"PDEM−MCS max deviation, {name} of the {what}", 1.0, deviation, "%",
                            note=f"MCS: {n_mcs} samples" + (" (run incomplete)" if ver["partial"] else "")
                            + f", s.e. {se:.2f} %; PDEM − exact: {to_exact:.3f} %", limit=True,
                            key=f"deviation-{name}", explanation=explanation))
        needed = points_needed(entry["sizes"], against="against_exact")
        from_n = next((n for n in sorted(design_error) if all(abs(design_error[m]) < 0.01 for m in design_error
                                                            if m >= n)), None)
        estimated = needed is None and from_n is not None
        rows.append(Row("3.1", f"PDEM points for < 1 % on mean and std ({what})", 400,
                        float(needed or from_n or np.nan), "points",
                        note="against the exact reference; n tried: " + ", ".join(str(n) for n in sorted(entry["sizes"]))
                        + (f"; none of them, so ours is the design's estimate: its std of z is within 1 % from n = "
                           f"{from_n} (not simulated)" if estimated else
                           f"; the design's std of z is within 1 % from n = {from_n}" if from_n else ""),
                        explanation="The paper used 400 points and does not say how many were needed"
                        + ("" if needed else f"; at n = {largest} the std is {100 * exact['std_deviation']:.2f} % off, "
                           f"the point set's own error ({_pct(100 * design_error[largest], 2)}), so about "
                           f"{from_n or 'more'} equal-weight points are needed (§2)") + ".", key="points"))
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
             img(figure_histories_zoom(study, sens, figures), "the histories near the peak"), "",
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
        row = Row("3.2", f"Δ of the peak rail displacement, k_s at S{level} ({'40' if level == 1 else '133'} "
                  "MN/m)", paper, ours, "%", readings=alt, samples=seeds, note=note, key=f"ks-S{level}")
        if row.verdict() != "within the reconstruction" and seeds:
            low, high = min(seeds.values()), max(seeds.values())
            inside = low <= paper <= high
            row.explanation = (f"one pad and one irregularity sample: over {len(seeds)} other samples ours spans "
                               f"{low:+.1f} to {high:+.1f} %, which {'contains' if inside else 'does not contain'} the "
                               "paper's value" + (f"; on smooth track {smooth['delta'][rail]['k_s'][which]:+.1f} %"
                                                  if smooth is not None else "") + " (§7, item 1)")
        rows.append(row)
    for name in ("c_b", "c_s"):
        ours = main["delta"][rail][name][2]
        basis = "damping ranges reconstructed (§1.7)"
        seeds = {k: v["delta"][rail][name][2] for k, v in samples.items() if name in v["delta"][rail]}
        extra = [f"seeds {min(seeds.values()):.2g}–{max(seeds.values()):.2g} %"] if seeds else []
        if smooth is not None:
            extra.append(f"smooth track {smooth['delta'][rail][name][2]:.2g} %")
        row = Row("3.2", f"max \\|Δ\\| of the peak rail displacement, {name}", PAPER_DAMPING_DELTA_LIMIT, ours, "%",
                  note=basis + ("; " + ", ".join(extra) if extra else ""), limit=True, key=f"damping-{name}")
        if row.verdict() == "exceeds it":
            smooth_text = "" if smooth is None else (
                f"; on smooth track {smooth['delta'][rail][name][2]:.2g} %, "
                + ("within" if smooth["delta"][rail][name][2] < PAPER_DAMPING_DELTA_LIMIT else "still above")
                + " the paper's bound")
            row.explanation = ("the wheel passage excites the track's bounce on k_s near resonance at this pad, which "
                               f"{name} damps" + smooth_text + " (§7, item 2)")
        rows.append(row)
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
    edges = 0
    for requested, entry in case["responses"].items():
        factor, unit = _scale(requested)
        at = entry["stored"]
        paper = next((v for kind, v in PAPER_CASE.items() if find_response([requested], kind)), None)
        paper_text = "" if paper is None else \
            f"{paper[0] * factor:.3g} / {paper[1] * factor:.3g} / {paper[2] * factor:.3g}"
        dt = float(study.time("pdem")[1] - study.time("pdem")[0])
        at_edge = min(abs(at["time"] - w) for w in entry["window"]) <= 1.5 * dt
        edges += at_edge
        rows.append([f"`{requested}`", f"{at['time']:.3f}" + (" †" if at_edge else ""), f"{at['lower'] * factor:.4g}",
                     f"{at['mean'] * factor:.4g}", f"{at['upper'] * factor:.4g}", f"{at['spread'] * factor:.3g}",
                     f"+{at['up_percent']:.1f} / −{at['down_percent']:.1f}", paper_text])
    lines += ["Values at the peak of \\|mean\\| (mm or m/s²; the paper's lower / mean / upper beside them):", ""]
    lines += _table(["response", "time [s]", "lower", "mean", "upper", "upper − lower",
                     "bound vs mean: + / − [%]", "paper: lower / mean / upper"], rows)
    if edges:
        lines += ["† The largest \\|mean\\| in the window lies at its end: the response still grows after the window "
                  "(for the car body: after car 1's last wheel has left the random zone), so this is the value at the "
                  "window's end, not a turning point; the paper's \"local peak\" may be a later one.", ""]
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
                         f"{row['change_from_previous'] * 100:.2f}" if "change_from_previous" in row else "–",
                         f"{row['change_at_peak'] * 100:.2f}" if "change_at_peak" in row else "–"])
    lines += _table(["response", "n", "lower at the peak", "mean", "upper",
                     "max change of the bounds in the window [% of the widest interval]",
                     f"change of the bounds at the n = {n} peak [% of the spread there]"], rows)
    tail = 0.5 * (1 - p)
    changes = {r: e["sizes"][n].get("change_from_previous") for r, e in case["responses"].items()}
    changes = {r: c for r, c in changes.items() if c is not None}
    previous = max((m for m in CASE_SIZES if m < n), default=None)
    if changes and previous is not None:
        worst = max(changes, key=changes.get)
        paper_kinds = [r for r in case["responses"] if any(find_response([r], kind) for kind in PAPER_CASE)]
        at_peak = {r: case["responses"][r]["sizes"][n]["change_at_peak"] for r in paper_kinds}
        worst_peak = max(at_peak, key=at_peak.get) if at_peak else None
        lines += [f"From n = {previous} to n = {n} the bounds move by at most {100 * changes[worst]:.2f} % of the widest "
                  f"interval anywhere in the window (`{worst}`), the median over the {len(changes)} responses "
                  f"{100 * float(np.median(list(changes.values()))):.2f} %"
                  + (f"; at the peaks the paper reports (car body and rail), by at most "
                     f"{100 * at_peak[worst_peak]:.1f} % of the spread there (`{worst_peak}`)" if worst_peak else "")
                  + ". With equal probabilities 1/n, Eq. 31's "
                  f"{100 * tail:.2f} % quantile lies inside the outermost point's density packet until "
                  f"1/n < {tail:.4f}, i.e. n < {1 / tail:.0f}: below that the bounds are the smallest and largest "
                  "of the n responses (spread by the GDEE's diffusion) and widen as n grows, so part of the change "
                  f"with n is this, not noise. n = {n} is the first size tried past {1 / tail:.0f}.", ""]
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
    """The paper's values at the peak, in the terms of ``bounds_at_peak`` (the percentages from its bounds)."""
    lower, mean, upper = PAPER_CASE[kind]
    outer, inner = sorted((abs(lower), abs(upper)), reverse=True)
    return {"magnitude": abs(mean), "outer": outer, "inner": inner, "spread": upper - lower,
            "up_percent": 100 * (outer - abs(mean)) / abs(mean), "down_percent": 100 * (abs(mean) - inner) / abs(mean)}


#: The percentages the paper's text states for the case study ("may be increased by … or decreased by …"), as
#: (increase, decrease) in percent; the comparison uses those its own bounds give (parameters.md §0 on the slips).
PAPER_CASE_PERCENT_TEXT = {
    "displacement:car1.body.z": (4.86, 5.29),
    "acceleration:car1.body.z": (12.82, 23.08),
    "displacement:rail.z": (28.84, 17.31),
}


def _paper_percentages(kind: str) -> list[tuple[str, str, str]]:
    """(key of bounds_at_peak, label, note on the paper's stated number) of the two case-study percentages."""
    paper = _paper_at_peak(kind)
    out = []
    for name, label, stated in (("up_percent", "outer bound beyond \\|mean\\| [% of \\|mean\\|]",
                                 PAPER_CASE_PERCENT_TEXT[kind][0]),
                                ("down_percent", "inner bound short of \\|mean\\| [% of \\|mean\\|]",
                                 PAPER_CASE_PERCENT_TEXT[kind][1])):
        note = f"the text states {stated:.2f} %" + ("" if abs(stated - paper[name]) < 0.05 else
                                                   f"; its own bounds give {paper[name]:.2f} %, used here")
        out.append((name, label, note))
    return out


def _case_rows(case: dict, stores: Stores, context: dict | None = None) -> list[Row]:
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
        for name, label, note in _paper_percentages(kinds[requested]):
            ours = entry["stored"][name]
            # a relative width: under a reading, ours plus that reading's change at the alternatives' n
            readings = {key: ours + alt["responses"][requested]["stored"][name] - base[name]
                        for key, alt in alternatives.items()} if base is not None else {}
            rows.append(Row("3.3", f"{_label(requested).split(' [')[0]} at the peak, {label}", paper[name], ours, "%",
                            readings=readings, note=note, key=f"case-{kinds[requested]}-{name}"))
    body_key, rail_key = find_response(values, "displacement:car1.body.z"), find_response(values, "displacement:rail.z")
    if body_key and rail_key:
        ratio = values[body_key]["spread"] / values[rail_key]["spread"]

        def at(c: dict, r: str) -> float:
            return c["responses"][r]["stored"]["spread"]

        sizes = {r: case["responses"][r]["sizes"].get(ALTERNATIVE_POINTS, {}).get("at_peak") for r in (body_key, rail_key)}
        readings = {key: ratio * (at(alt, body_key) / at(alt, rail_key)) / (sizes[body_key]["spread"] / sizes[rail_key]
                                                                           ["spread"])
                    for key, alt in alternatives.items()} if all(sizes.values()) else {}
        row = Row("3.3", "spread of the car body displacement / spread of the rail displacement",
                  0.73 / 0.72, ratio, "", readings=readings, key="spread-ratio")
        if row.verdict() != "within the reconstruction":
            row.explanation = (f"near 1 in both, the coupling the paper points out (the car body's interval is the "
                               f"track's deflection change carried up); ours is {ratio:.2f}"
                               + (" and " + ", ".join(f"{v:.2f} ({k})" for k, v in readings.items())
                                  + " under the readings" if readings else "")
                               + "; the two peaks are at different times, so the ratio need not be 1")
        rows.append(row)
    _explain_case(rows, stores, context if context is not None else {})
    return rows


def _explain_case(rows: list[Row], stores: Stores, context: dict) -> None:
    """Fill in why each case-study number that differs by more than the reconstruction explains differs.

    Numbers only from the stores: the spread over irregularity samples (car body), the quasi-static
    deflection on smooth track and the k_s sensitivity (rail), and the car body's sensitivity to every
    factor (the widths of the intervals). Adds the longer account to ``context["case_items"]`` (§7).
    """
    main = three_levels(stores.sensitivity) if stores.sensitivity is not None else None
    smooth = three_levels(stores.smooth) if stores.smooth is not None else None
    by_key = {row.key: row for row in rows if row.section == "3.3"}

    def largest_delta(kind: str) -> tuple[float, str] | None:
        if main is None:
            return None
        r = find_response(main["delta"], kind)
        if r is None:
            return None
        f = max(main["delta"][r], key=lambda g: main["delta"][r][g][2])
        return main["delta"][r][f][2], f

    items = []
    acc = _paper_at_peak("acceleration:car1.body.z")
    acc_paper = f"+{acc['up_percent']:.0f} % / −{acc['down_percent']:.0f} %"
    rail_mag = by_key.get("case-displacement:rail.z-magnitude")
    rail_up = by_key.get("case-displacement:rail.z-up_percent")
    ks = None
    if main is not None:
        r = find_response(main["delta"], "displacement:rail.z")
        ks = main["delta"][r]["k_s"] if r else None
    for row in rows:
        if row.section != "3.3" or row.explanation or row.verdict() == "within the reconstruction":
            continue
        key = row.key
        if "car1.body" in key and key.rsplit("-", 1)[1] in ("magnitude", "outer", "inner") and row.samples:
            low, high = min(row.samples.values()), max(row.samples.values())
            inside = low <= row.paper <= high
            row.explanation = (f"the car body follows the sample's long wavelengths: over {len(row.samples)} other "
                               f"samples ours would be {low:.3g}–{high:.3g} {row.unit}, which "
                               + ("contains the paper's value" if inside else "does not reach the paper's value")
                               + " (§5" + ("" if inside else "; §7") + ")")
        elif ("rail.z" in key and key.endswith("-inner") and rail_mag is not None
              and rail_mag.verdict() == "within the reconstruction" and "case-displacement:rail.z-down_percent" in by_key):
            down = by_key["case-displacement:rail.z-down_percent"]
            row.explanation = (f"|mean| is within the reconstruction; our interval reaches {down.ours:.1f} % below it "
                               f"against the paper's {down.paper:.1f} % (that row), a wider lower side")
        elif "rail.z" in key and key.rsplit("-", 1)[1] in ("magnitude", "outer", "inner"):
            parts = []
            if smooth is not None:
                r = find_response(smooth["reference"], "displacement:rail.z")
                parts.append(f"the quasi-static part is {smooth['reference'][r] * MM:.3g} mm (smooth track, Table-2 "
                             "means)")
            if row.samples:
                parts.append(f"other samples give {min(row.samples.values()):.3g}–{max(row.samples.values()):.3g} mm")
            heavier = {k: v for k, v in row.readings.items() if v > row.ours}
            if heavier:
                k, v = max(heavier.items(), key=lambda kv: kv[1])
                parts.append(f"the {k} reading gives {v:.3g} mm")
            row.explanation = ("the rail's deflection under the wheel: " + "; ".join(parts)
                               + f"; the paper's {row.paper:.3g} mm needs a softer track or heavier axle than our "
                               "reconstruction (§7)")
        elif "rail.z" in key:
            if ks is not None and rail_up is not None:
                row.explanation = (f"set by Table 2's σ (reconstructed) through the sensitivity: the paper's upper "
                                   f"bound is {rail_up.paper / PAPER_KS_DELTA[1]:.2f} of its own Δ(k_s at S1) "
                                   f"(+{rail_up.paper:.1f} of +{PAPER_KS_DELTA[1]:.0f} %), ours "
                                   f"{rail_up.ours / ks[0]:.2f} (+{rail_up.ours:.1f} of +{ks[0]:.1f} %): our "
                                   f"track is {'less' if ks[0] < PAPER_KS_DELTA[1] else 'more'} sensitive to k_s, "
                                   + ("the ratio is about the same" if abs((rail_up.ours / ks[0])
                                                                            / (rail_up.paper / PAPER_KS_DELTA[1]) - 1)
                                      < 0.3 else "and the ratio differs too") + " (§7)")
        elif "acceleration:car1.body" in key:
            largest = largest_delta("acceleration:car1.body.z")
            ours_width = max(by_key[k].ours for k in ("case-acceleration:car1.body.z-up_percent",
                                                      "case-acceleration:car1.body.z-down_percent") if k in by_key)
            if largest is not None and ours_width <= 2 * largest[0]:
                row.explanation = (f"ours is consistent with our sensitivity: no single factor over its whole range moves "
                                   f"the car body acceleration by more than {largest[0]:.2g} % ({largest[1]}, §3); "
                                   f"the paper's own §3.2 calls it hardly affected, which its {acc_paper} do not "
                                   "match (§7)")
        elif "displacement:car1.body" in key:
            ratio, mag = by_key.get("spread-ratio"), by_key.get("case-displacement:car1.body.z-magnitude")
            if ratio is not None and mag is not None and np.isfinite(ratio.ours):
                side = "above" if key.endswith("up_percent") else "below"
                row.explanation = (f"a percentage of a |mean| {_pct(_rel(mag.ours, mag.paper), 0)} from the paper's (the "
                                   f"sample, §5): in mm our interval reaches {row.ours / 100 * mag.ours:.2f} mm {side} "
                                   f"the mean against the paper's {row.paper / 100 * mag.paper:.2f} mm; the car body "
                                   f"takes up {ratio.ours:.2f} of the rail's spread (paper {ratio.paper:.2f}), a share set "
                                   "by the vehicle's suspension (Table A-1, reconstructed)")
    if rail_mag is not None and rail_mag.verdict() not in ("within the reconstruction",):
        text = (f"**The rail displacement at the pad in the case study (paper {rail_mag.paper:.3g} mm at the peak of the "
                f"mean; ours {rail_mag.ours:.3g} mm).** ")
        if smooth is not None:
            r = find_response(smooth["reference"], "displacement:rail.z")
            quasi = smooth["reference"][r] * MM
            text += (f"On smooth track at the Table-2 means our peak is {quasi:.3g} mm: the static deflection basin under "
                     f"the heaviest wheels, set by the axle load and the reconstructed k_pc, k_b, k_s. The paper's value is "
                     f"{rail_mag.paper / quasi:.2f} times that. ")
        if rail_mag.readings:
            text += "Under the alternative readings ours becomes " + ", ".join(
                f"{v:.3g} mm ({k})" for k, v in rail_mag.readings.items()) + ". "
        text += ("The paper's Tables 1, 2 and A-1 are missing, so its axle load and its per-sleeper or per-rail-seat "
                 "reading of k_b and k_s are unknown; a 3D model on tangent track carries the same static wheel load on "
                 "each rail, so the 3D model alone does not account for it. The widths of the intervals scale with the sensitivity")
        if ks is not None and rail_up is not None:
            text += (f": the paper's upper bound lies {rail_up.paper:.1f} % beyond its mean, {rail_up.paper / PAPER_KS_DELTA[1]:.2f} "
                     f"of its Δ for k_s at S1 (+{PAPER_KS_DELTA[1]:.0f} %); ours {rail_up.ours:.1f} %, "
                     f"{rail_up.ours / ks[0]:.2f} of our Δ (+{ks[0]:.1f} %)")
        items.append(text + ".")
    acc_mag = by_key.get("case-acceleration:car1.body.z-magnitude")
    if acc_mag is not None and acc_mag.verdict() == "outside" and acc_mag.samples:
        high = max(acc_mag.samples.values())
        best = max(acc_mag.readings.items(), key=lambda kv: kv[1]) if acc_mag.readings else None
        items.append(
            f"**The car body acceleration at its peak (paper {acc_mag.paper:.2g} m/s²; ours {acc_mag.ours:.3g} m/s²).** "
            f"Over the {len(acc_mag.samples)} other irregularity samples our peak at the means would reach at most "
            f"{high:.3g} m/s²" + (f", and the {best[0]} reading gives {best[1]:.3g} m/s²" if best else "")
            + f"; even both together ({acc_mag.ours * (high / acc_mag.ours) * ((best[1] / acc_mag.ours) if best else 1):.3g}"
            " m/s² if their effects multiplied) "
            + ("stay below" if high * ((best[1] / acc_mag.ours) if best else 1) < acc_mag.paper else "reach")
            + " the paper's value. Neither the reconstruction nor the sample accounts for it; what is left is what we "
            "cannot test: the paper's vehicle (Table A-1) and its sample, and what its 3D model adds at the car body's "
            "centre (our vertical model has bounce and pitch only). The order of magnitude agrees, which is as much as "
            "one unpublished sample lets one expect of the car body.")
    body_acc = by_key.get("case-acceleration:car1.body.z-up_percent")
    largest = largest_delta("acceleration:car1.body.z")
    if body_acc is not None and largest is not None and largest[0] < 10:
        items.append(
            f"**The width of the car body acceleration's interval (paper +{body_acc.paper:.1f} % above the mean; ours "
            f"+{body_acc.ours:.2f} %).** In our sensitivity study no factor moves the car body acceleration by more than "
            f"{largest[0]:.2g} % over its whole Table-1 range ({largest[1]}), so four random factors at ±3σ cannot widen "
            "its interval by tens of percent; the paper's Section 3.2 likewise finds it hardly affected. The paper's "
            f"{acc_paper} at the case study sit oddly with its own Fig. 11(a); we cannot tell which holds for its "
            "model.")
    context.setdefault("case_items", []).extend(items)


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
    main_seed = stores.sensitivity.spec.irregularity.seed if stores.sensitivity else None
    lines += [img(figure_seeds(by_seed, paper, figures, main_seed), "irregularity seeds"), ""]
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
             "The column *reconstruction* of the comparison table gives our number under each of these alternative "
             "readings of the missing tables and its largest change from ours (as % of ours; in points for a "
             "percentage). For the case study, ours is scaled by the relative change the reading makes at "
             f"{ALTERNATIVE_POINTS} points (shifted by it for a percentage). The column *irregularity sample* does "
             "the same over the other samples of §5 (the car body and rail peaks scale with the deterministic peak "
             "at the means). Verdict: *within the reconstruction* when |paper − ours| is at most the largest change "
             "under the readings; *within the sample spread* when it is at most the largest change under the "
             "readings or the samples; *outside* otherwise; for a bound the paper gives (\"< 1 %\"), *meets it* or *exceeds "
             "it*. Each *within the sample spread*, *outside* and *exceeds it* has an explanation.", ""]
    for key, (text, _) in ALTERNATIVES.items():
        studies = stores.alternatives[key]
        ran = [s.study_id for s in studies.values() if s is not None]
        lines.append(f"- **{key}**: {text}; studies: {', '.join(f'`{i}`' for i in ran) or 'not run'}. The case "
                     f"study is rerun with its first {ALTERNATIVE_POINTS} GP points and compared with the first "
                     f"{ALTERNATIVE_POINTS} points of the base study; the k_s sensitivity at S1, S7, S13.")
    lines += ["", "The damping ranges of Table 1 and the σ = range/6 rule for every type but k_pc are "
              "reconstructions too (parameters.md §1.7) and are not varied here; the paper's own k_pc check "
              "(μ = 79, σ = 8.5 MN/m for 53–104 MN/m) supports the rule.", ""]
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
            f"{max(v['delta'][r]['k_s'][1] for v in seeds.values()):+.1f} %. "
            + ("The paper's values lie inside these ranges" if all(
                min(v['delta'][r]['k_s'][w] for v in seeds.values()) <= PAPER_KS_DELTA[level]
                <= max(v['delta'][r]['k_s'][w] for v in seeds.values()) for w, level in ((0, 1), (1, 13)))
               else "The paper's values are not both inside these ranges")
            + ": a sensitivity read from one pad and one sample carries this much scatter, which the paper does "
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

        def rank(study_levels: dict, kind: str, factor: str) -> int:
            """1-based rank of a factor by max |Δ| for a response."""
            delta = study_levels["delta"][find_response(study_levels["delta"], kind)]
            return sorted(delta, key=lambda f: -delta[f][2]).index(factor) + 1

        cs_ranks = {kind.split(":")[1].split(".")[0]: rank(main, kind, "c_s")
                    for kind in ("acceleration:ballast.z", "acceleration:subgrade.z")}
        ordinal = {1: "first", 2: "second", 3: "third", 4: "fourth", 5: "fifth", 6: "sixth"}
        cs_text = ", ".join(f"{ordinal[v]} for the {k} acceleration" for k, v in cs_ranks.items())
        cpc_smooth = rank(smooth, "acceleration:rail.z", "c_pc")
        cpc_main = rank(main, "acceleration:rail.z", "c_pc")
        items.append(
            f"**c_s (paper: < 0.05 % on the rail displacement; ours {cs:.2f} %, {cs_smooth:.2f} % on smooth track), and "
            "the ballast and subgrade accelerations.** Sleeper, ballast block and rail share "
            f"({mode['mass']:.0f} kg per sleeper) bounce on k_s at about {mode['frequency']:.0f} Hz "
            f"({low['frequency']:.0f} Hz at S1, {high['frequency']:.0f} Hz at S13), with a damping ratio of only "
            f"{mode['damping_ratio']:.3f} from c_s ({zeta[0]:.3f}–{zeta[1]:.3f} over the c_s range). A bogie's two "
            f"axles pass a point at {mode['bogie_passing']:.1f} Hz and the irregularity band reaches "
            f"{spec.irregularity.wavenumber_max * spec.speed / (2 * math.pi):.0f} Hz, so the wheel passage excites "
            "that bounce near resonance: around their peaks (S7, seed "
            f"{seed}) the accelerations at the pad have their largest spectral amplitude at {peaks}. Its damper c_s then matters (with the sample "
            f"it ranks {cs_text}), "
            "and the dynamic wheel loads of the sample at this pad decide whether a stiffer pad or ballast raises or "
            "lowers those accelerations. On smooth track, where only the quasi-static basin passes, "
            f"{smooth_agree} of the {len(smooth_findings)} findings of Section 3.2 in the table of §3 hold in our "
            "model, against "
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
            "and the track bounce above, far below the rail-on-pad resonance that c_pc damps. c_pc ranks "
            f"{ordinal[cpc_main]} of 6 for the rail acceleration with the sample and {ordinal[cpc_smooth]} on smooth "
            "track (the paper: fourth, after the three stiffnesses). The paper does not say what frequency content "
            "its rail acceleration has.")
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
        listed = ", ".join(f"{k}: {value(v, row.unit, signed)}" for k, v in row.readings.items())
        if row.uncertainty is None:
            reading = "–"
        elif signed:
            # a percentage: its change in points, not a percentage of a percentage
            reading = f"±{row._distance(row.readings):.1f} points ({listed})"
        else:
            reading = f"{row.uncertainty:.0f} % ({listed})"
        if row.samples:
            values = list(row.samples.values())
            change = f"±{row._distance(row.samples):.1f} points" if signed else f"{row.sample:.0f} %"
            sample = f"{change} ({value(min(values), row.unit, signed)} to " \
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
    """The fallback of a row that needs an explanation and has none of its own (every builder sets one)."""
    if row.verdict() in ("within the reconstruction", "meets it", "–"):
        return ""
    return "see §7"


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
