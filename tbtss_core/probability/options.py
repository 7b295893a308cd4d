"""The probability layer's choices and defaults that a spec names, in a module without numba.

The study spec (``workers/study_spec.py``) is validated without importing the compiled solvers;
``pdem``, ``kernel_density`` and ``design`` re-export these names.
"""

from __future__ import annotations

from typing import Literal

Limiter = Literal["superbee", "minmod", "van-leer"]
Stepping = Literal["shift", "substep"]
Density = Literal["gdee", "kernel"]
DENSITIES: tuple[str, ...] = ("gdee", "kernel")
DesignMethod = Literal["gp", "glp", "sobol", "halton", "random", "grid", "gf"]
DESIGN_METHODS: tuple[str, ...] = ("gp", "glp", "sobol", "halton", "random", "grid", "gf")
GfBase = Literal["glp", "gp", "sobol", "halton", "random"]
GF_BASES: tuple[str, ...] = ("glp", "gp", "sobol", "halton", "random")
"""Base sets a GF-discrepancy set (method ``gf``) may start from."""

DEFAULT_CELLS_PER_STD = 1000.0
"""Cells per σ_max of the automatic grid (docs/probability.md, "grid")."""

DEFAULT_P_TARGET = 0.9974
"""p_target of the paper's interval estimate (Section 3.3)."""

DEFAULT_WIDTH_FACTOR = 0.6
"""c of h_q = c · std of the neighbours' response differences (docs/probability.md §4b)."""
