"""Markdown formatting of numbers, tables and spec facts."""

from __future__ import annotations

import numpy as np


def percent_text(value: float | None, digits: int = 2) -> str:
    return "–" if value is None or not np.isfinite(value) else f"{value:+.{digits}f} %"


def number_text(value: float | None, digits: int = 3) -> str:
    return "–" if value is None or not np.isfinite(value) else f"{value:.{digits}g}"


def markdown_table(header: list[str], rows: list[list[str]]) -> list[str]:
    return ["| " + " | ".join(header) + " |", "|" + "|".join("---" for _ in header) + "|",
            *["| " + " | ".join(row) + " |" for row in rows], ""]


def integrator_text(solver) -> str:
    """The integration scheme of a solver spec, with its parameters."""
    if solver.scheme == "hht":
        return f"HHT-α (α = {solver.hht_alpha:g})"
    if solver.scheme == "generalised-alpha":
        return f"generalised-α (ρ∞ = {solver.rho_infinity:g})"
    return f"Newmark-β (β = {solver.newmark_beta:g}, γ = {solver.newmark_gamma:g})"
