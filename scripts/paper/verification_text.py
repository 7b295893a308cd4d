"""§2 of the report: PDEM against Monte Carlo (the paper's Section 3.1, Fig. 9)."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np

from scripts.paper.analyses import points_needed
from scripts.paper.figures import display_label, figure_deviation, figure_pdem_mcs, service_plot
from scripts.paper.markdown import markdown_table, percent_text
from scripts.paper.paper_values import PAPER_DEVIATION_LIMIT, PAPER_VERIFICATION_POINTS
from scripts.paper.studies import Study
from scripts.paper.verdicts import Row


def verification_section(study: Study, ver: dict, figures: Path, img) -> list[str]:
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
             f"{train_text(study)} at {study.spec.speed_kmh:g} km/h, {random_input_text(study)} for the whole "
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
                         f"{100 * e['std_deviation']:.3f}", percent_text(100 * design_error[n], 2)])
        v = entry["voronoi"]
        rows.append([f"`{requested}`", f"PDEM, n = {n_design}, Voronoi-cell probabilities",
                     f"{100 * v['comparison']['mean_deviation']:.3f}", "", f"{100 * v['comparison']['std_deviation']:.3f}",
                     "", f"{100 * v['against_exact']['mean_deviation']:.3f}",
                     f"{100 * v['against_exact']['std_deviation']:.3f}", ""])
        m = entry["mcs_against_exact"]
        rows.append([f"`{requested}`", f"MCS, {entry['mcs'].n_samples} samples", "", "", "", "",
                     f"{100 * m['mean_deviation']:.3f}", f"{100 * m['std_deviation']:.3f}", ""])
    lines += markdown_table(["response", "estimate", "mean deviation from MCS [%]", "MCS s.e. of the mean [%]",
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
                                                            f"against {percent_text(100 * design_error[n], 2)})" for n in off)
                 + " it is not: the response is not exactly linear in k_pc") + ". The column "
              f"is {percent_text(100 * design_error[n_design], 2)} at n = {n_design}"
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
    lines += std_basis_paragraph(ver, n_design)
    return lines


def std_basis_paragraph(ver: dict, n_design: int) -> list[str]:
    """The std's deviation relative to the std and relative to the response, and which the paper's
    "< 1 %" most likely meant (decided from the numbers, not assumed)."""
    limit = 100 * PAPER_DEVIATION_LIMIT
    of_std = {r: 100 * e["stored"]["std_deviation"] for r, e in ver["responses"].items()}
    of_response = {r: 100 * e["std_of_response"] for r, e in ver["responses"].items()}
    design = 100 * ver["design_std_error"][n_design]
    text = ("**Relative to what.** The tables give the std's PDEM−MCS deviation relative to the largest std over the "
            "zone passage: " + ", ".join(f"{of_std[r]:.2f} % (`{r}`)" for r in of_std) + "; relative to the largest "
            "|mean| (the size of the response) the same deviations are "
            + ", ".join(f"{of_response[r]:.3f} % (`{r}`)" for r in of_response) + ". ")
    own_design_fails = abs(design) >= limit
    if own_design_fails and all(v < limit for v in of_response.values()):
        text += (f"The {n_design}-point design alone puts the std {percent_text(design, 2)} off, so relative to the std "
                 f"a deviation below {limit:g} % is out of this design's reach, while relative to the response it holds "
                 "with room to spare: the paper's \"< 1 %\" most likely meant the deviation relative to the response.")
    elif all(v < limit for v in of_std.values()):
        text += f"Both are below {limit:g} %: the numbers do not tell which basis the paper's \"< 1 %\" used."
    else:
        text += ("The numbers do not tell which basis the paper's \"< 1 %\" used; relative to the std ours exceeds "
                 "it.")
    return [text, ""]


def train_text(study: Study) -> str:
    """'1 motor + 1 trailer car' / '8 cars (4 motor, 4 trailer)' from a study's train."""
    presets = [car.preset for car in study.spec.train.car_list()]
    motors, trailers = presets.count("crh3-motor"), presets.count("crh3-trailer")
    if motors == trailers == 1 and len(presets) == 2:
        return "1 motor + 1 trailer car"
    return f"{len(presets)} cars ({motors} motor, {trailers} trailer)"


def random_input_text(study: Study) -> str:
    """'k_pc ~ N(79, 8.5) MN/m' for each random type of a study (the stored spec's values)."""
    rp = study.spec.random_parameters
    parts = []
    for name in rp.random:
        ts = rp.type_spec(name)
        unit, scale = ("MN/m", 1e-6) if name.startswith("k_") else ("kN·s/m", 1e-3)
        marginal = {"normal": "N", "lognormal": "LN", "uniform": "U"}.get(ts.distribution, ts.distribution)
        parts.append(f"{name} ~ {marginal}(μ = {ts.mean * scale:.3g}, σ = {ts.std * scale:.3g}) {unit}")
    return ", ".join(parts)


def verification_rows(ver: dict) -> list[Row]:
    rows = []
    design_error = ver["design_std_error"]
    for requested, entry in ver["responses"].items():
        c = entry["stored"]
        n_mcs = entry["mcs"].n_samples
        largest = max(entry["sizes"])
        exact = entry["sizes"][largest]["against_exact"]
        what = display_label(requested).split(" [")[0]
        for name in ("mean", "std"):
            deviation, se = 100 * c[f"{name}_deviation"], 100 * c[f"{name}_standard_error"]
            to_exact = 100 * exact[f"{name}_deviation"]
            explanation = ""
            if deviation >= 100 * PAPER_DEVIATION_LIMIT or to_exact >= 100 * PAPER_DEVIATION_LIMIT:
                explanation = (f"against MCS {'within' if deviation <= 2 * se else 'beyond'} 2 standard errors "
                               f"({2 * se:.2f} %); against the exact reference {to_exact:.2f} %"
                               + (f", the {largest}-point design's own std error ({percent_text(100 * design_error[largest], 2)}"
                                  " for z, §2)" if name == "std" else "")
                               + f"; Monte Carlo itself is {100 * entry['mcs_against_exact'][f'{name}_deviation']:.2f} % "
                               "from the exact reference")
            rows.append(Row("3.1", f"PDEM−MCS max deviation, {name} of the {what}", 100 * PAPER_DEVIATION_LIMIT,
                            deviation, "%",
                            note=f"MCS: {n_mcs} samples" + (" (run incomplete)" if ver["partial"] else "")
                            + f", s.e. {se:.2f} %; PDEM − exact: {to_exact:.3f} %", limit=True,
                            key=f"deviation-{name}", explanation=explanation))
        of_response = 100 * entry["std_of_response"]
        rows.append(Row("3.1", f"PDEM−MCS max deviation, std of the {what}, relative to the response (max \\|mean\\|)",
                        100 * PAPER_DEVIATION_LIMIT, of_response, "%", limit=True, key="deviation-std-of-response",
                        note="the same deviation as the row above, divided by the largest \\|mean\\| over the zone "
                        "passage instead of the largest std"))
        needed = points_needed(entry["sizes"], against="against_exact")
        from_n = next((n for n in sorted(design_error) if all(abs(design_error[m]) < 0.01 for m in design_error
                                                            if m >= n)), None)
        estimated = needed is None and from_n is not None
        rows.append(Row("3.1", f"PDEM points for < 1 % on mean and std ({what})", PAPER_VERIFICATION_POINTS,
                        float(needed or from_n or np.nan), "points",
                        note="against the exact reference; n tried: " + ", ".join(str(n) for n in sorted(entry["sizes"]))
                        + (f"; none of them, so ours is the design's estimate: its std of z is within 1 % from n = "
                           f"{from_n} (not simulated)" if estimated else
                           f"; the design's std of z is within 1 % from n = {from_n}" if from_n else ""),
                        explanation=f"The paper used {PAPER_VERIFICATION_POINTS} points and does not say how many were needed"
                        + ("" if needed else f"; at n = {largest} the std is {100 * exact['std_deviation']:.2f} % off, "
                           f"the point set's own error ({percent_text(100 * design_error[largest], 2)}), so about "
                           f"{from_n or 'more'} equal-weight points are needed (§2)") + ".", key="points"))
    return rows
