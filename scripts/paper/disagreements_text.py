"""§7 of the report: where our model disagrees with a finding of the paper, and why."""

from __future__ import annotations

import math

from scripts.paper.analyses import (
    find_response,
    sensitivity_figures,
    sensitivity_findings,
    spectrum_near_peak,
    three_levels,
    track_bounce_mode,
)
from scripts.paper.figures import MM
from scripts.paper.paper_values import PAPER_CPC_RANK_RAIL_ACCELERATION, PAPER_DAMPING_DELTA_LIMIT, PAPER_KS_DELTA
from scripts.paper.studies import Stores


def disagreements_section(stores: Stores, context: dict) -> list[str]:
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
            f"**Δ of k_s on the rail displacement (paper {PAPER_KS_DELTA[1]:+.0f} % / {PAPER_KS_DELTA[13]:+.0f} %; ours {ks1:+.1f} % / {ks13:+.1f} %).** On smooth "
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
            f"**c_s (paper: < {PAPER_DAMPING_DELTA_LIMIT:g} % on the rail displacement; ours {cs:.2f} %, {cs_smooth:.2f} % on smooth track), and "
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
            f"track (the paper: {ordinal[PAPER_CPC_RANK_RAIL_ACCELERATION]}, after the three stiffnesses). The paper does not say what frequency content "
            "its rail acceleration has.")
    for text in context.get("case_items", []):
        items.append(text)
    for i, text in enumerate(items, start=1):
        lines += [f"{i}. {text}", ""]
    return lines
