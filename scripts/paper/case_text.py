"""§4–§6 of the report: the case study (the paper's Section 3.3, Figs. 12–14), the irregularity
sample, and the alternative readings of the missing tables."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from scripts.paper.analyses import case_figures, find_response, three_levels
from scripts.paper.figures import (
    MM,
    display_label,
    display_scale,
    figure_bounds_convergence,
    figure_seeds,
    service_plot,
)
from scripts.paper.markdown import markdown_table, number_text, percent_text
from scripts.paper.paper_values import (
    PAPER_CASE,
    PAPER_DAMPING_DELTA_LIMIT,
    PAPER_KS_DELTA,
    PAPER_SPREAD,
    paper_at_peak,
    paper_percentages,
)
from scripts.paper.studies import ALTERNATIVE_POINTS, ALTERNATIVES, CASE_SIZES, Stores, Study
from scripts.paper.verdicts import Row, relative_percent


def case_section(study: Study, case: dict, figures: Path, img) -> list[str]:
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
        factor, unit = display_scale(requested)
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
    lines += markdown_table(["response", "time [s]", "lower", "mean", "upper", "upper − lower",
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
        factor, _ = display_scale(requested)
        for size, row in sorted(entry["sizes"].items()):
            at = row["at_peak"]
            rows.append([f"`{requested}`", str(size), f"{at['lower'] * factor:.4g}", f"{at['mean'] * factor:.4g}",
                         f"{at['upper'] * factor:.4g}",
                         f"{row['change_from_previous'] * 100:.2f}" if "change_from_previous" in row else "–",
                         f"{row['change_at_peak'] * 100:.2f}" if "change_at_peak" in row else "–"])
    lines += markdown_table(["response", "n", "lower at the peak", "mean", "upper",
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
CASE_QUANTITIES = (("magnitude", "\\|mean\\|"), ("outer", "\\|outer bound\\|"), ("inner", "\\|inner bound\\|"),
                    ("spread", "upper − lower"))


def case_rows(case: dict, stores: Stores, context: dict | None = None) -> list[Row]:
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
        factor, unit = display_scale(requested)
        paper = paper_at_peak(kinds[requested])
        base = entry["sizes"].get(ALTERNATIVE_POINTS, {}).get("at_peak")
        values[requested] = entry["stored"]
        # the deterministic peak at the means over another irregularity sample scales the values alike
        peaks = {seed: v[requested] for seed, v in samples.items() if requested in v}
        reference = peaks.pop(main_seed, None)
        for name, label in CASE_QUANTITIES:
            if name == "spread" and not requested.startswith("displacement"):
                continue
            ours = entry["stored"][name]
            # our number under a reading: ours scaled by that reading's change at the alternatives' n
            readings = {key: ours * alt["responses"][requested]["stored"][name] / base[name]
                        for key, alt in alternatives.items()} if base is not None and base[name] else {}
            scaled = {f"seed {seed}": ours * peak / reference for seed, peak in peaks.items()} \
                if reference and name != "spread" else {}
            rows.append(Row("3.3", f"{display_label(requested).split(' [')[0]} at the peak, {label}", paper[name] * factor,
                            ours * factor, unit, readings={k: v * factor for k, v in readings.items()},
                            samples={k: v * factor for k, v in scaled.items()}, key=f"case-{kinds[requested]}-{name}"))
        for name, label, note in paper_percentages(kinds[requested]):
            ours = entry["stored"][name]
            # a relative width: under a reading, ours plus that reading's change at the alternatives' n
            readings = {key: ours + alt["responses"][requested]["stored"][name] - base[name]
                        for key, alt in alternatives.items()} if base is not None else {}
            rows.append(Row("3.3", f"{display_label(requested).split(' [')[0]} at the peak, {label}", paper[name], ours, "%",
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
                  PAPER_SPREAD["displacement:car1.body.z"] / PAPER_SPREAD["displacement:rail.z"], ratio, "",
                  readings=readings, key="spread-ratio")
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
    acc = paper_at_peak("acceleration:car1.body.z")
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
                row.explanation = (f"a percentage of a |mean| {percent_text(relative_percent(mag.ours, mag.paper), 0)} from the paper's (the "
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
    if acc_mag is not None and acc_mag.verdict() == "unexplained" and acc_mag.samples:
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


def seeds_section(stores: Stores, figures: Path, img, context: dict) -> list[str]:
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
        rows.append([str(seed), *[number_text(v["reference"][r] * display_scale(r)[0], 4) for r in responses],
                     percent_text(ks[0], 1) if ks else "–", percent_text(ks[1], 1) if ks else "–", f"{cs[2]:.3g} %" if cs else "–"])
    if stores.smooth is not None:
        v = three_levels(stores.smooth)
        ks, cs = v["delta"][rail]["k_s"], v["delta"][rail]["c_s"]
        rows.append(["smooth track", *[number_text(v["reference"][r] * display_scale(r)[0], 4) for r in responses],
                     percent_text(ks[0], 1), percent_text(ks[1], 1), f"{cs[2]:.3g} %"])
    rows.append(["paper", *[number_text(abs(paper[r]) * display_scale(r)[0], 3) if r in paper else "–"
                            for r in responses], percent_text(PAPER_KS_DELTA[1], 0), percent_text(PAPER_KS_DELTA[13], 0),
                 f"< {PAPER_DAMPING_DELTA_LIMIT:g} %"])
    lines += markdown_table(["seed", *[f"max \\|{r.split(':')[1]}\\| {r.split(':')[0]} [{display_scale(r)[1]}]" for r in responses],
                     "Δ rail displ., k_s S1", "Δ rail displ., k_s S13", "max \\|Δ\\| rail displ., c_s"], rows)
    return lines


def alternatives_section(stores: Stores, context: dict) -> list[str]:
    lines = ["## 6. How much the reconstruction moves our numbers", "",
             "The column *reconstruction* of the comparison table gives our number under each of these alternative "
             "readings of the missing tables and its largest change from ours (as % of ours; in points for a "
             "percentage). For the case study, ours is scaled by the relative change the reading makes at "
             f"{ALTERNATIVE_POINTS} points (shifted by it for a percentage). The column *irregularity sample* does "
             "the same over the other samples of §5 (the car body and rail peaks scale with the deterministic peak "
             "at the means). Verdict: *within the reconstruction* when one of the readings moves ours toward the "
             "paper's number by at least the gap (it lies at or beyond the paper's value, seen from ours: a reading "
             "as far away on the other side explains nothing); *within the sample spread* when one of the other "
             "samples does; *unexplained* otherwise, whatever the prose beside it says; for a bound the paper gives "
             "(\"< 1 %\"), *meets it* or *exceeds it*. Each *within the sample spread*, *unexplained* and *exceeds it* "
             "has a note on what we measured.", ""]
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
