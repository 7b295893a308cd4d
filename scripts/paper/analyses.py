"""The numbers the report shows, computed from the stored arrays with the probability layer's own
functions: PDEM at fewer points, the noise-free quadrature reference, Δ tables, bounds at the peaks,
the irregularity sample, the track's bounce and the car body's bounce."""

from __future__ import annotations

import math
from types import SimpleNamespace
from typing import Any

import numpy as np

from scripts.paper.studies import CASE_SIZES, VERIFICATION_SIZES, Study
from tbtss_core.model.irregularity import band_variance, generate_irregularity
from tbtss_core.probability import compare_pdem_mcs, delta_percent, peak_abs, solve_gdee
from workers import store
from workers.study_spec import StudySpec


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
    return car_zone_window(study.layout.model, study.spec.track.zone_length, study.spec.speed, car)


def car_zone_window(model, zone_length: float, speed: float, car: int) -> tuple[float, float]:
    """(t_in, t_out), s, of a built model's car ``car`` on a zone of ``zone_length`` m at ``speed`` m/s."""
    x0 = np.array([x for name, x in zip(model.wheel_names, model.wheel_x0, strict=True)
                   if name.startswith(f"car{car}.")])
    return float(-x0.max() / speed), float((zone_length - x0.min()) / speed)


def peak_index(values: np.ndarray, time: np.ndarray, window: tuple[float, float] | None) -> int:
    """Index of the largest |value| inside the window."""
    inside = np.ones(time.size, dtype=bool) if window is None else (time >= window[0]) & (time <= window[1])
    return int(np.flatnonzero(inside)[np.argmax(np.abs(values[inside]))])


def find_response(responses, kind: str) -> str | None:
    """The first response that is ``kind`` or ``kind`` at some position (``displacement:rail.z`` →
    ``displacement:rail.z@x=37.5``)."""
    return next((r for r in responses if r == kind or r.startswith(kind + "@")), None)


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


def relative_max_deviation(a: SimpleNamespace, b: SimpleNamespace, window: tuple[float, float]) -> dict[str, float]:
    """max_W |a − b| / max_W |b| of the mean and the std (the comparison's normalisation, b the reference)."""
    inside = (b.time >= window[0]) & (b.time <= window[1])
    return {f"{name}_deviation": float(np.abs(getattr(a, name) - getattr(b, name))[inside].max()
                                       / np.abs(getattr(b, name)[inside]).max()) for name in ("mean", "std")}


def std_deviation_of_response(a: SimpleNamespace, b: SimpleNamespace, window: tuple[float, float]) -> float:
    """max_W |std_a − std_b| / max_W |mean_b|: the std's deviation relative to the response, not to the std.

    ``compare_pdem_mcs`` (and the report's tables) normalise the std's deviation by the largest std
    over the window; a reader may also mean it relative to the size of the response itself.
    """
    inside = (b.time >= window[0]) & (b.time <= window[1])
    return float(np.abs(a.std - b.std)[inside].max() / np.abs(b.mean[inside]).max())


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
        entry["std_of_response"] = std_deviation_of_response(full["pdem"], mcs, window)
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
        exact_error = {name: max(relative_max_deviation(other, exact, window)[f"{name}_deviation"] for other in others)
                       for name in ("mean", "std")}
        entry.update(exact=exact, exact_error=exact_error,
                     mcs_against_exact=relative_max_deviation(mcs, exact, window))
        for row in entry["sizes"].values():
            row["against_exact"] = relative_max_deviation(row["pdem"], exact, window)
        n = study.spec.design.n
        voronoi = pdem_of_first_points(study, requested, n, voronoi_probabilities_1d(study, n))
        points = study.history(requested, slice(0, n)).astype(float)
        direct = SimpleNamespace(time=full["pdem"].time, mean=points.mean(axis=0), std=points.std(axis=0))
        entry["gdee_against_points"] = relative_max_deviation(full["pdem"], direct, window)
        entry["voronoi"] = {"pdem": voronoi, "comparison": compare_pdem_mcs(voronoi, mcs, window=window),
                            "against_exact": relative_max_deviation(voronoi, exact, window)}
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
        window = case_window(study, requested)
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


def case_window(study: Study, requested: str) -> tuple[float, float]:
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


def factor_ranking(delta: np.ndarray, factors: list[str]) -> list[str]:
    spread = np.nanmax(np.abs(delta), axis=1)
    return [factors[i] for i in np.argsort(-spread)]


def sensitivity_findings(sens: dict) -> list[tuple[str, str, str]]:
    """The paper's statements of Section 3.2 beside what our Δ table says: (statement, ours, agree?).

    A statement about factors the study does not vary is left out."""
    factors = sens["factors"]

    def varies(*names: str) -> bool:
        return all(name in factors for name in names)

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
    if rail is not None and varies("k_pc", "k_b", "k_s"):
        ranking = factor_ranking(rail, factors)
        out.append(("rail displacement: k_s matters most, then k_pc, then k_b", " > ".join(ranking),
                    "yes" if ranking[:3] == ["k_s", "k_pc", "k_b"] else "no"))
        falls = {f: bool(np.all(np.diff(rail[factors.index(f)]) <= 0.05)) for f in ("k_pc", "k_b", "k_s")}
        out.append(("rail displacement: the peak falls as a stiffness rises",
                    ", ".join(f"{f}: {'falls' if v else 'not monotone'}" for f, v in falls.items()),
                    "yes" if all(falls.values()) else "partly"))
    for kind, what in (("acceleration:rail.z", "rail"), ("acceleration:ballast.z", "ballast"),
                       ("acceleration:subgrade.z", "subgrade")):
        _, delta = table(kind)
        if delta is None or not varies("k_pc", "k_b", "k_s", "c_b", "c_s"):
            continue
        ranking = factor_ranking(delta, factors)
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
    if rail_acc is not None and varies("c_pc"):
        change = trend(rail_acc, "c_pc")
        rank = factor_ranking(rail_acc, factors).index("c_pc") + 1
        out.append(("rail acceleration: c_pc is a great important factor; more c_pc, smaller rail acceleration",
                    f"Δ(S13) − Δ(S1) = {change:+.2f} %, c_pc ranks {rank} of {len(factors)}",
                    "yes" if change < 0 and rank <= 3 else ("direction only" if change < 0 else "no")))
    for kind, what in (("acceleration:ballast.z", "ballast"), ("acceleration:subgrade.z", "subgrade")):
        _, delta = table(kind)
        if delta is None or not varies("k_pc", "k_b"):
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


def car_body_bounce(study: Study) -> dict[str, Any]:
    """The car bodies' bounce on their suspensions (wheelsets held), per distinct car of the train.

    For each car, the generalised eigenproblem K φ = ω² M φ of its body and bogies with the wheelsets
    fixed (rigid, smooth track); the bounce is the mode with the largest share of its kinetic energy
    in the body's vertical DOF. Returns ``frequencies`` (Hz, one per car), their ``range`` and the
    ``wavelengths`` V/f (m) a car body follows at the run's speed (``speed``, m/s).
    """
    from scipy import linalg

    vehicle = study.layout.model.vehicle
    names = vehicle.dof_names
    frequencies = []
    for car in sorted({name.split(".")[0] for name in names if name.startswith("car")}):
        free = [i for i, name in enumerate(names) if name.startswith(car + ".") and ".wheelset" not in name]
        mass = vehicle.mass[np.ix_(free, free)]
        stiffness = vehicle.stiffness[np.ix_(free, free)]
        omega2, modes = linalg.eigh(stiffness, mass)
        body = free.index(names.index(f"{car}.body.z"))
        share = modes[body] ** 2 * mass[body, body] / np.einsum("ij,ij->j", modes, mass @ modes)
        frequencies.append(math.sqrt(omega2[int(np.argmax(share))]) / (2 * math.pi))
    speed = study.spec.speed
    low, high = min(frequencies), max(frequencies)
    return {"frequencies": frequencies, "range": (low, high), "speed": speed,
            "wavelengths": (speed / high, speed / low)}
