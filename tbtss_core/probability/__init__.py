"""Probability layer: random track parameters, point designs, PDEM, Monte Carlo, sensitivity.

The layer knows nothing of the simulation: designs produce parameter values (and the per-section
``fields`` a simulation takes), the analyses take plain arrays of response histories.

```python
from tbtss_core.probability import RandomParameters, sample_points, solve_gdee
spec = RandomParameters(random=["k_pc", "k_s"])
points = sample_points(spec, n=401, seed=1, method="glp", probabilities="equal")
result = solve_gdee(z, zdot, points.probability, dt)      # z, zdot: (n_points, nt)
```

Names are loaded on first use (PEP 562): validating a study spec imports the numba-free modules
(``options``, ``random_parameters``, ``random_fields``) only, never the compiled solvers.
"""

from importlib import import_module

#: submodule -> the public names it defines (imported when a name is first used)
_SUBMODULES = {
    "options": ("DEFAULT_P_TARGET", "DESIGN_METHODS"),
    "design": ("PointSet", "glp_generator", "good_point_set", "korobov_lattice", "sample_points", "unit_points"),
    "discrepancy": ("expected_random_squared_centered_discrepancy", "gf_discrepancy", "squared_centered_discrepancy"),
    "mcs": ("McsResult", "compare_pdem_mcs", "mcs_statistics"),
    "pdem": ("ExtremeValueResult", "PdemResult", "extreme_value_distribution", "solve_gdee", "time_derivative"),
    "probabilities": ("gf_rearrange", "voronoi_probabilities"),
    "random_parameters": ("PARAMETER_TYPES", "PARAMETER_UNITS", "TABLE1_RANGES", "ParameterType", "RandomParameters",
                          "nataf_gaussian_correlation", "nataf_physical_correlation"),
    "sensitivity": ("SensitivityCase", "SensitivityDesign", "delta_percent", "one_at_a_time_design", "peak_abs"),
}
_LAZY = {name: module for module, names in _SUBMODULES.items() for name in names}

__all__ = [
    "DEFAULT_P_TARGET",
    "DESIGN_METHODS",
    "PARAMETER_TYPES",
    "PARAMETER_UNITS",
    "TABLE1_RANGES",
    "ExtremeValueResult",
    "McsResult",
    "ParameterType",
    "PdemResult",
    "PointSet",
    "RandomParameters",
    "SensitivityCase",
    "SensitivityDesign",
    "compare_pdem_mcs",
    "delta_percent",
    "expected_random_squared_centered_discrepancy",
    "extreme_value_distribution",
    "gf_discrepancy",
    "gf_rearrange",
    "glp_generator",
    "good_point_set",
    "korobov_lattice",
    "mcs_statistics",
    "nataf_gaussian_correlation",
    "nataf_physical_correlation",
    "one_at_a_time_design",
    "peak_abs",
    "sample_points",
    "solve_gdee",
    "squared_centered_discrepancy",
    "time_derivative",
    "unit_points",
    "voronoi_probabilities",
]


def __getattr__(name: str):
    if name in _LAZY:
        value = getattr(import_module(f"{__name__}.{_LAZY[name]}"), name)
        globals()[name] = value
        return value
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


def __dir__() -> list[str]:
    return sorted(set(globals()) | set(_LAZY))
