"""§9 and §10 of the report: the sensitivity study and the case study on the paper's 3D model beside
the vertical one, from the figures of ``scripts/paper/model_comparison.py`` (their JSON)."""

from __future__ import annotations

from typing import Any

import numpy as np

from scripts.paper.analyses import factor_ranking
from scripts.paper.case_text import CASE_QUANTITIES
from scripts.paper.markdown import markdown_table, percent_text
from scripts.paper.paper_values import PAPER_CASE, PAPER_DAMPING_DELTA_LIMIT, PAPER_KS_DELTA, PAPER_MODEL, paper_at_peak
from scripts.paper.verdicts import Row

TITLE = "## 9. The sensitivity study on the paper's 3D model"


def _by_vertical_name(model: dict[str, Any]) -> dict[str, dict[str, Any]]:
    return {entry["vertical_name"]: entry for entry in model["responses"].values() if entry["vertical_name"]}


def _model_verdict(paper: float, three_d: float, vertical: float) -> str:
    """Whether the 3D model explains the vertical model's gap to the paper (the report's rule)."""
    if Row("3.3", "", paper, vertical, "").moves_to_paper({"3d": three_d}):
        return "explains the vertical model's gap"
    share = abs(three_d - vertical) / abs(paper - vertical) if paper != vertical else float("inf")
    if share < 0.01:
        return "as the vertical model (< 1 % of the gap apart)"
    if (three_d - vertical) * (paper - vertical) > 0:
        return f"toward the paper by {share:.0%} of the gap"
    return "away from the paper"


def model_rows(figures: dict[str, Any]) -> list[Row]:
    """The paper's sensitivity numbers (Section 3.2) with ours on the 3D model; the vertical model's as a
    reading: the model explains a gap only if the 3D model moves ours toward the paper's by the gap."""
    vertical, three_d = figures["models"]["vertical"], figures["models"]["3d"]
    factors = three_d["factors"]
    rail = next(name for name in _by_vertical_name(three_d) if name.startswith("displacement:rail.z"))
    v, d = _by_vertical_name(vertical)[rail], _by_vertical_name(three_d)[rail]
    rows = []
    for level, paper in PAPER_KS_DELTA.items() if "k_s" in factors else ():
        which = 0 if level == 1 else -1
        k_s = three_d["values"][factors.index("k_s")][which]
        rows.append(Row("3.2", f"Δ of the peak rail displacement, k_s at S{level} ({k_s * 1e-6:.0f} MN/m)", paper,
                        d["delta_percent"][factors.index("k_s")][which], "%",
                        readings={"vertical model": v["delta_percent"][factors.index("k_s")][which]}))
    for name in (f for f in ("c_b", "c_s") if f in factors):
        i = factors.index(name)
        rows.append(Row("3.2", f"max \\|Δ\\| of the peak rail displacement, {name}", PAPER_DAMPING_DELTA_LIMIT,
                        float(np.nanmax(np.abs(d["delta_percent"][i]))), "%", limit=True,
                        readings={"vertical model": float(np.nanmax(np.abs(v["delta_percent"][i])))}))
    return rows


def model_comparison_section(figures: dict[str, Any]) -> list[str]:
    """The section's lines: the runs, Δ at the lowest and highest level per model, the paper's numbers,
    the paper's findings under both models."""
    models = figures["models"]
    vertical, three_d = models["vertical"], models["3d"]
    factors = three_d["factors"]
    levels = figures.get("levels") or [f"S{k + 1}" for k in range(len(three_d["values"][0]))]
    low, reference, high = levels[0], levels[three_d["reference_level"] - 1], levels[-1]
    lines = [TITLE, "",
             f"§3's study, run again on the 3D model (`{three_d['study_id']}`; the paper's model is 3D too, "
             f"{PAPER_MODEL['dof_per_car']} DOF per car, {PAPER_MODEL['contact']}) beside a fresh run of the vertical "
             f"one (`{vertical['study_id']}`): {len(factors)} factors at {', '.join(levels)}, the "
             f"{three_d['cars']}-car train ({three_d['train']}) at {three_d['speed_kmh']:g} km/h, irregularity seed "
             f"{three_d['irregularity_seed']}, {three_d['integrator']}, both with the same start and run-in. "
             "The 3D model's track responses are on the left rail's line, whose vertical irregularity is the "
             "vertical profile plus half the cross-level (the 3D model also has alignment and gauge); the vertical "
             "model's half track has the vertical profile only. So a difference below is the 3D model *and* the "
             "lateral and cross-level irregularity it takes, which is what the paper's model has. The right rail's "
             "line (its profile minus half the cross-level) is a second sample of the same kind.", "",
             f"Run times: median {three_d['median_seconds']:.0f} s per simulation in 3D, {vertical['median_seconds']:.0f} s "
             "in vertical (wall seconds per point on the 2-worker local cluster). The two ran under different loads "
             "(the vertical study beside four developers' work, the 3D one with priority), so their ratio is not the "
             "models' cost ratio: that is measured by `tbtss bench` (docs/performance.md).", ""]

    header = ["response", "model", *[f"{f}: {low} / {high}" for f in factors], "ranking (max \\|Δ\\|)",
              f"peak at {reference}"]
    rows = []
    by_name = {"vertical": _by_vertical_name(vertical), "3d": _by_vertical_name(three_d)}
    for name, entry3 in by_name["3d"].items():
        for label, entry in (("3D", entry3), ("vertical", by_name["vertical"].get(name))):
            if entry is None:
                continue
            delta = np.asarray(entry["delta_percent"], dtype=float)
            where = f", over {entry['window_s'][0]:.2f}–{entry['window_s'][1]:.2f} s" if entry["window_s"] else ""
            rows.append([f"`{name}`{where}", label, *[f"{delta[f, 0]:+.3g} / {delta[f, -1]:+.3g}"
                                                      for f in range(len(factors))],
                         " > ".join(factor_ranking(delta, factors)), f"{entry['reference_peak']:.4g}"])
    for requested, entry in three_d["responses"].items():
        if entry["vertical_name"] is None:
            delta = np.asarray(entry["delta_percent"], dtype=float)
            rows.append([f"`{requested}`", "3D", *[f"{delta[f, 0]:+.3g} / {delta[f, -1]:+.3g}"
                                                   for f in range(len(factors))],
                         " > ".join(factor_ranking(delta, factors)), f"{entry['reference_peak']:.4g}"])
    lines += [f"Δ [%] (Eq. 25) at the lowest and highest level against {reference}; the car body "
              "over car 1's own passage of the zone, the track over the whole run; peaks in SI units (m, m/s²):",
              ""] + markdown_table(header, rows)

    right = next((entry for requested, entry in three_d["responses"].items()
                  if requested.startswith("displacement:rail.right.z")), None)
    table = []
    for row in model_rows(figures):
        vertical_value = row.readings["vertical model"]
        i = factors.index("k_s" if "k_s" in row.quantity else row.quantity.rsplit(", ", 1)[1])
        if row.limit:
            right_value = "–" if right is None else f"{np.nanmax(np.abs(right['delta_percent'][i])):.3g} %"
            table.append([row.quantity, f"< {row.paper:g} %", f"{row.ours:.3g} %", right_value,
                          f"{vertical_value:.3g} %",
                          f"3D {row.verdict()}; vertical {'meets it' if abs(vertical_value) < row.paper else 'exceeds it'}"])
            continue
        right_value = "–" if right is None else percent_text(right["delta_percent"][i][0 if "S1 " in row.quantity
                                                                                        else -1], 1)
        table.append([row.quantity, f"{row.paper:+.0f} %", percent_text(row.ours, 1), right_value,
                      percent_text(vertical_value, 1), "3D " + _model_verdict(row.paper, row.ours, vertical_value)])
    lines += ["The paper's numbers of Section 3.2 on both models (the rail displacement at the pad; the verdict "
              "compares the left line, the vertical model's counterpart):", ""]
    lines += markdown_table(["quantity", "paper", "ours, 3D, left rail", "ours, 3D, right rail", "ours, vertical",
                             "the model"], table)

    findings3 = {f[0]: f for f in three_d["findings"]}
    findings_v = {f[0]: f for f in vertical["findings"]}
    rows = [[statement, findings3[statement][1], findings3[statement][2],
             *(findings_v[statement][1:] if statement in findings_v else ("–", "–"))] for statement in findings3]
    lines += ["The paper's findings of Section 3.2 on both models:", ""]
    lines += markdown_table(["the paper", "ours, 3D", "agree", "ours, vertical", "agree"], rows)
    return lines


CASE_TITLE = "## 10. The case study on the paper's 3D model"

#: (key of ``bounds_at_peak``, label, in percent of |mean|) of the case-study table.
_CASE_QUANTITIES = (*((key, label, False) for key, label in CASE_QUANTITIES),
                    ("up_percent", "outer bound beyond \\|mean\\| [% of \\|mean\\|]", True),
                    ("down_percent", "inner bound short of \\|mean\\| [% of \\|mean\\|]", True))


def case_by_model_section(figures: dict[str, Any]) -> list[str]:
    """The case study's bounds at the peaks on both models over the same first GP points, with the paper's."""
    models, n = figures["models"], figures["n"]
    three_d, vertical = models["3d"], models["vertical"]
    p = three_d["p_target"]
    lines = [CASE_TITLE, "",
             f"The case study (§4) on the 3D model over its first {n} GP points (`{three_d['study_id']}`), beside the "
             f"vertical model over the same {n} points (`{vertical['study_id']}`"
             + (f", the first {n} of its {vertical['design_n']}" if vertical["design_n"] != n else "")
             + f"); {100 * p:.2f} % bounds at the peak of |mean| (car 1's body over its own passage of the zone, the "
             "track over the train's). The GP set is nested, so these are the first points of the paper-size "
             f"study; at {n} points the bounds are coarse (§4 shows how they move from 50 to 800 points on the "
             "vertical model), so the table compares the two models at equal n, not either with its converged value. "
             "The 3D model's track responses are on the left rail's line (§9). A 3D run of the 8-car train costs "
             f"{three_d['median_seconds']:.0f} s against {vertical['median_seconds']:.0f} s (median wall seconds per "
             "point on the 2-worker local cluster, other work beside it), which is why the 800 points were not run "
             "on it.", ""]
    rows = []
    for name, entry3 in three_d["responses"].items():
        entry_v = vertical["responses"].get(name)
        if entry_v is None:
            continue
        key = name.split("@")[0]
        paper = paper_at_peak(key) if key in PAPER_CASE else None
        for quantity, label, percent in _CASE_QUANTITIES:
            a, b = entry3["at_peak"][quantity], entry_v["at_peak"][quantity]
            shown = (lambda v: f"{v:+.1f} %") if percent else (lambda v: f"{v:.4g}")
            paper_value = paper[quantity] if paper is not None else None
            rows.append([f"`{name}`", label, "–" if paper_value is None else shown(paper_value), shown(a), shown(b),
                         "–" if paper_value is None else _model_verdict(paper_value, a, b)])
    lines += markdown_table(["response", "at the peak (SI units)", "paper", f"ours, 3D, n = {n}",
                             f"ours, vertical, n = {n}", "the 3D model"], rows)
    return lines
