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


#: Largest |Δ| of the peak rail displacement the paper finds for c_b and c_s (Section 3.2), percent.
PAPER_DAMPING_DELTA_LIMIT = 0.05
#: PDEM against MCS (Section 3.1): the largest deviation of the mean and of the std the paper reports, fraction.
PAPER_DEVIATION_LIMIT = 0.01
#: Points of the paper's PDEM verification (Section 3.1).
PAPER_VERIFICATION_POINTS = 400
#: Spread (upper − lower bound) at the peak, m: car body and rail displacement (Figs. 13–14), whose ratio
#: the paper points out.
PAPER_SPREAD = {"displacement:car1.body.z": 7.35e-3 - 6.62e-3, "displacement:rail.z": 2.01e-3 - 1.29e-3}
#: The rank the paper gives c_pc among the six factors for the rail acceleration (Section 3.2).
PAPER_CPC_RANK_RAIL_ACCELERATION = 4
#: The paper's model (Section 2): its kind, DOFs per car, contact and integrator.
PAPER_MODEL = {"model": "3d", "dof_per_car": 38, "contact": "Hertz normal and Kalker linear creep contact",
               "integrator": "Newmark-β"}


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
