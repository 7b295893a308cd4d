"""§3 of the report: the one-at-a-time sensitivity (the paper's Section 3.2, Figs. 10–11)."""

from __future__ import annotations

from pathlib import Path

from scripts.paper.analyses import (
    factor_ranking,
    find_response,
    sensitivity_figures,
    sensitivity_findings,
    three_levels,
)
from scripts.paper.figures import figure_histories_zoom, service_plot
from scripts.paper.markdown import markdown_table
from scripts.paper.paper_values import PAPER_DAMPING_DELTA_LIMIT, PAPER_KS_DELTA
from scripts.paper.studies import Stores, Study
from scripts.paper.verdicts import Row


def sensitivity_section(study: Study, sens: dict, figures: Path, img, smooth_study: Study | None = None) -> list[str]:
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
                     " > ".join(factor_ranking(delta, factors))])
        windowed = sens["windowed"].get(requested)
        if windowed is not None:
            w0, w1 = windowed["window"]
            delta = windowed["delta"]
            rows.append([f"`{requested}`, over {w0:.2f}–{w1:.2f} s (car 1 on the zone)",
                         *[f"{delta[f, 0]:+.3g} / {delta[f, -1]:+.3g}" for f in range(len(factors))],
                         " > ".join(factor_ranking(delta, factors))])
    lines += ["Δ [%] at the lowest and highest level:", ""] + markdown_table(header, rows)
    seed = study.spec.irregularity.seed
    ours = sensitivity_findings(sens)
    smooth = {row[0]: row for row in sensitivity_findings(sensitivity_figures(smooth_study))} \
        if smooth_study is not None else {}
    rows = [[statement, text, agree, *(smooth[statement][1:] if statement in smooth else ("–", "–"))]
            for statement, text, agree in ours]
    lines += [f"The paper's findings of Section 3.2 beside ours, with the irregularity sample (seed {seed}) and on "
              "smooth track (`paper-smooth`: the six factors at S1, S7, S13 without irregularity):", ""]
    lines += markdown_table(["the paper", f"ours, seed {seed}", "agree", "ours, smooth track", "agree"], rows)
    return lines


def sensitivity_rows(sens: dict, stores: Stores) -> list[Row]:
    rail = find_response(sens["responses"], "displacement:rail.z")
    main = three_levels(stores.sensitivity)
    alternatives = {key: three_levels(s["ks"]) for key, s in stores.alternatives.items() if s["ks"] is not None}
    samples = {seed: three_levels(s) for seed, s in stores.seeds.items()}
    smooth = three_levels(stores.smooth) if stores.smooth is not None else None
    smooth_readings = {key: three_levels(s["smooth"]) for key, s in stores.alternatives.items()
                       if s.get("smooth") is not None}
    ks_values = sens["values"][sens["factors"].index("k_s")]
    rows = []
    for level, paper in PAPER_KS_DELTA.items():
        which = 0 if level == 1 else 1
        ours = main["delta"][rail]["k_s"][which]
        alt = {k: v["delta"][rail]["k_s"][which] for k, v in alternatives.items()}
        seeds = {f"seed {k}": v["delta"][rail]["k_s"][which] for k, v in samples.items()}
        note = f"smooth track {smooth['delta'][rail]['k_s'][which]:+.1f} %" if smooth is not None else ""
        if smooth_readings:
            note += (" (under the readings: " + ", ".join(f"{k}: {v['delta'][rail]['k_s'][which]:+.1f} %"
                                                          for k, v in smooth_readings.items()) + ")")
        k_s = float(ks_values[0 if level == 1 else -1])
        row = Row("3.2", f"Δ of the peak rail displacement, k_s at S{level} ({k_s * 1e-6:.0f} MN/m)", paper, ours,
                  "%", readings=alt, samples=seeds, note=note, key=f"ks-S{level}")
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
