"""The paper's numbers (Mao et al. 2021, Section 3 and its figures), in one place, in SI units and
as signed where plotted. Nothing else in the report states a number of the paper."""

from __future__ import annotations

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


def paper_at_peak(kind: str) -> dict[str, float]:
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


def paper_percentages(kind: str) -> list[tuple[str, str, str]]:
    """(key of bounds_at_peak, label, note on the paper's stated number) of the two case-study percentages."""
    paper = paper_at_peak(kind)
    out = []
    for name, label, stated in (("up_percent", "outer bound beyond \\|mean\\| [% of \\|mean\\|]",
                                 PAPER_CASE_PERCENT_TEXT[kind][0]),
                                ("down_percent", "inner bound short of \\|mean\\| [% of \\|mean\\|]",
                                 PAPER_CASE_PERCENT_TEXT[kind][1])):
        note = f"the text states {stated:.2f} %" + ("" if abs(stated - paper[name]) < 0.05 else
                                                   f"; its own bounds give {paper[name]:.2f} %, used here")
        out.append((name, label, note))
    return out
