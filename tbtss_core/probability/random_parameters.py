"""Random track parameters: marginals, correlation within a type (Eq. 11–14), transforms (Eq. 17–18).

Six parameter *types* (the paper's symbols): rail pad stiffness and damping ``k_pc``, ``c_pc``,
ballast ``k_b``, ``c_b``, subgrade ``k_s``, ``c_s``. Each random type has N sub-variables along
the random zone (default N = 4, one per section), correlated within the type by Eq. 11 and
independent between types (Eq. 12–14). Values are SI: stiffness in N/m, damping in N*s/m.

Defaults are the reconstructed Table 1 / Table 2 of parameters.md §1.7: the Table-1 range
``[range_min, range_max]`` is kept (the sensitivity design uses it) and the distribution defaults
to μ = mid-range, σ = range/6.

The transform from the unit hypercube to physical values (parameters.md §6.4):

1. ``y = Φ⁻¹(u)``: independent standard normals (Eq. 17, the Rosenblatt transform of independent
   variables);
2. ``z = y · C``: correlated standard normals, ``C`` the block-diagonal upper Cholesky factor of the
   Gaussian-space correlation, ``R = Cᵀ C`` (Eq. 14);
3. ``x = F⁻¹(Φ(z))``: physical values; for a normal marginal this is ``μ + σ z`` (Eq. 18).

For a normal marginal the Gaussian-space correlation is Eq. 11 itself. For lognormal and truncated
normal marginals, Eq. 11 is read as the correlation of the *physical* values and the Gaussian-space
correlation is obtained by the Nataf transformation (closed form for the lognormal, two-dimensional
Gauss–Hermite quadrature and root finding for the truncated normal).

Beyond the six types, ``inputs`` makes any numeric field of the simulation spec a random input
(``train.cars[*].body_mass``, ``speed_kmh``, ``contact.hertz_constant``, …; the paths and their
units are in :mod:`tbtss_core.probability.spec_inputs`), each with a named marginal (normal,
lognormal, uniform, truncated normal) and correlations between inputs (``correlations``, of the
physical values, mapped to the Gaussian space by Nataf). The inputs are design dimensions after
the six types' ones, named by their path.
"""

from __future__ import annotations

import math
from functools import lru_cache
from typing import Any, Literal

import numpy as np
from pydantic import BaseModel, ConfigDict, Field, ValidationInfo, field_validator, model_validator
from scipy import special  # scipy.stats and scipy.optimize are imported where used: validating a spec stays light

from .random_fields import KarhunenLoeve, RandomFieldSpec, karhunen_loeve

ParameterTypeName = Literal["k_pc", "c_pc", "k_b", "c_b", "k_s", "c_s"]

PARAMETER_TYPES: tuple[str, ...] = ("k_pc", "c_pc", "k_b", "c_b", "k_s", "c_s")
"""The six parameter types in their canonical order (the order of the design dimensions)."""

PARAMETER_UNITS: dict[str, str] = {
    "k_pc": "N/m",
    "c_pc": "N*s/m",
    "k_b": "N/m",
    "c_b": "N*s/m",
    "k_s": "N/m",
    "c_s": "N*s/m",
}

TABLE1_RANGES: dict[str, tuple[float, float]] = {
    # parameters.md §1.7 (reconstructed Table 1). k_pc, k_b, k_s ranges are quoted by the paper
    # [S]; the damping ranges are the constant loss-ratio proposal [Prop].
    "k_pc": (53.0e6, 104.0e6),
    "c_pc": (34.0e3, 67.0e3),
    "k_b": (165.0e6, 220.0e6),
    "c_b": (70.0e3, 94.0e3),
    "k_s": (40.0e6, 133.0e6),
    "c_s": (16.0e3, 53.0e3),
}

DEFAULT_RANDOM_TYPES: tuple[str, ...] = ("k_pc", "c_pc", "k_b", "k_s")
"""The random types of the paper's case study (Eq. 26)."""

Distribution = Literal["normal", "lognormal", "truncated-normal"]


class ParameterType(BaseModel):
    """Marginal distribution and within-type correlation of one parameter type.

    All values SI (N/m for stiffness, N*s/m for damping). ``mean`` and ``std`` default to the
    mid-range and a sixth of the range (parameters.md §1.7). For ``truncated-normal``, ``mean`` and
    ``std`` are those of the parent normal before truncation to
    ``[truncation_min, truncation_max]``; for ``lognormal`` they are the mean and standard
    deviation of the lognormal variable itself.
    """

    model_config = ConfigDict(extra="forbid")

    distribution: Distribution = Field("normal", description="Marginal distribution of every sub-variable.")
    range_min: float = Field(..., gt=0, description="Lower end of the Table-1 range (SI); sensitivity level S1.")
    range_max: float = Field(..., gt=0, description="Upper end of the Table-1 range (SI); sensitivity level S13.")
    mean: float | None = Field(None, description="Mean (SI); default (range_min + range_max)/2.")
    std: float | None = Field(
        None, gt=0, description="Standard deviation (SI), > 0; default (range_max − range_min)/6."
    )
    r_max: float = Field(0.6, ge=-1.0, le=1.0, description="R_max of Eq. 11 (correlation scale of neighbours).")
    r_min: float = Field(0.0, ge=-1.0, le=1.0, description="R_min of Eq. 11.")
    shared: bool = Field(
        False,
        description="One random variable for all N sections (full correlation; Eq. 11 does not apply). "
        "The design dimension is then named by the type alone, e.g. 'k_pc'.",
    )
    field: RandomFieldSpec | None = Field(
        None, description="Vary the type sleeper by sleeper over the zone as a random field (kernel, correlation "
        "length; Karhunen–Loève terms are the design dimensions) instead of the N sections of Eq. 11.")
    truncation_min: float = Field(0.0, description="Lower truncation bound (SI) of a truncated-normal marginal.")
    truncation_max: float | None = Field(
        None, description="Upper truncation bound (SI) of a truncated-normal marginal; None for none."
    )

    @model_validator(mode="after")
    def _fill_and_check(self) -> ParameterType:
        if not self.range_max > self.range_min:
            raise ValueError(f"range_max ({self.range_max}) must exceed range_min ({self.range_min})")
        if self.mean is None:
            self.mean = 0.5 * (self.range_min + self.range_max)
        if self.std is None:
            self.std = (self.range_max - self.range_min) / 6.0
        if not (math.isfinite(self.mean) and math.isfinite(self.std)):
            raise ValueError("mean and std must be finite")
        if not self.std > 0:
            raise ValueError(f"std must be > 0 (the range gives {self.std})")
        if self.field is not None and self.shared:
            raise ValueError("a random field varies along the zone; it cannot also be shared")
        if self.r_min > self.r_max:
            raise ValueError(f"r_min ({self.r_min}) must not exceed r_max ({self.r_max})")
        if self.distribution == "lognormal" and not self.mean > 0:
            raise ValueError(f"a lognormal marginal needs mean > 0 (got {self.mean})")
        if self.distribution == "truncated-normal":
            if not self.upper_bound > self.truncation_min:
                raise ValueError("truncation_max must exceed truncation_min")
            mass = special.ndtr((self.upper_bound - self.mean) / self.std) - special.ndtr(
                (self.truncation_min - self.mean) / self.std
            )
            if not mass > 1e-6:
                raise ValueError(
                    f"the truncation interval [{self.truncation_min}, {self.truncation_max}] keeps only "
                    f"{mass:.3g} of the parent normal's probability"
                )
        return self

    # --- marginal -----------------------------------------------------------------------------
    @property
    def upper_bound(self) -> float:
        """``truncation_max``, or +∞ when it is not set."""
        return math.inf if self.truncation_max is None else self.truncation_max

    def marginal(self) -> Any:
        """The marginal as a frozen ``scipy.stats`` distribution (SI values)."""
        return _frozen_marginal(self.distribution, self.mean, self.std, self.truncation_min, self.upper_bound)

    def from_standard_normal(self, z: np.ndarray) -> np.ndarray:
        """Physical values ``F⁻¹(Φ(z))`` of (correlated) standard-normal values ``z`` (any shape), SI."""
        return _inverse_marginal(self.distribution, self.mean, self.std, self.truncation_min, self.upper_bound, z)

    def correlation_matrix(self, n_sections: int) -> np.ndarray:
        """Eq. 11 literally: ρ_ij = R_max − (|i − j|/N)(R_max − R_min), diagonal 1.

        With N = 4 and (R_max, R_min) = (0.6, 0) the off-diagonals are 0.45, 0.30, 0.15: the
        formula never reaches R_max (|i − j| ≥ 1) nor R_min (|i − j| ≤ N − 1).

        Returns
        -------
        ndarray, shape (N, N)
            Target correlation of the physical values.
        """
        lag = np.abs(np.subtract.outer(np.arange(n_sections), np.arange(n_sections)))
        rho = self.r_max - lag / n_sections * (self.r_max - self.r_min)
        np.fill_diagonal(rho, 1.0)
        return rho

    def gaussian_correlation(self, n_sections: int) -> np.ndarray:
        """Correlation of the underlying standard normals that gives Eq. 11 for the physical values.

        The identity map for a normal marginal; the Nataf transformation otherwise.

        Returns
        -------
        ndarray, shape (N, N)
        """
        target = self.correlation_matrix(n_sections)
        if self.distribution == "normal":
            return target
        lags = np.abs(np.subtract.outer(np.arange(n_sections), np.arange(n_sections)))
        out = np.eye(n_sections)
        for lag in range(1, n_sections):
            rho_z = nataf_gaussian_correlation(
                float(target[0, lag]), self.distribution, self.mean, self.std, self.truncation_min, self.upper_bound
            )
            out[lags == lag] = rho_z
        return out


def _lognormal_parameters(mean: float, std: float) -> tuple[float, float]:
    """σ and μ of ln X for a lognormal X with the given mean and standard deviation."""
    sigma_ln = math.sqrt(math.log1p((std / mean) ** 2))
    return sigma_ln, math.log(mean) - 0.5 * sigma_ln**2


def _inverse_marginal(distribution: str, mean: float, std: float, lower: float, upper: float, z: Any) -> np.ndarray:
    z = np.asarray(z, dtype=float)
    if distribution == "normal":
        return mean + std * z
    if distribution == "uniform":
        # lower + (upper − lower)·Φ(z); the upper half from the top so that Φ(z) ≈ 1 keeps its precision
        width = upper - lower
        return np.where(z > 0, upper - width * special.ndtr(-z), lower + width * special.ndtr(z))
    if distribution == "lognormal":
        sigma_ln, mu_ln = _lognormal_parameters(mean, std)
        return np.exp(mu_ln + sigma_ln * z)
    # The upper half goes through the survival functions so that Φ(z) ≈ 1 keeps its precision.
    dist = _frozen_marginal(distribution, mean, std, lower, upper)
    out = np.empty_like(z)
    upper_half = z > 0
    out[~upper_half] = dist.ppf(special.ndtr(z[~upper_half]))
    out[upper_half] = dist.isf(special.ndtr(-z[upper_half]))
    return out


@lru_cache(maxsize=256)
def _frozen_marginal(distribution: str, mean: float, std: float, lower: float, upper: float) -> Any:
    from scipy import stats

    if distribution == "normal":
        return stats.norm(loc=mean, scale=std)
    if distribution == "lognormal":
        sigma_ln, mu_ln = _lognormal_parameters(mean, std)
        return stats.lognorm(s=sigma_ln, scale=math.exp(mu_ln))
    if distribution == "uniform":
        return stats.uniform(loc=lower, scale=upper - lower)
    return stats.truncnorm(a=(lower - mean) / std, b=(upper - mean) / std, loc=mean, scale=std)


def nataf_physical_correlation(
    rho_z: float,
    distribution: str,
    mean: float,
    std: float,
    lower: float = 0.0,
    upper: float = math.inf,
    n_nodes: int = 64,
) -> float:
    """Correlation of ``F⁻¹(Φ(Z₁))`` and ``F⁻¹(Φ(Z₂))`` for standard normals of correlation ``rho_z``.

    Both variables have the same marginal. Two-dimensional Gauss–Hermite quadrature with
    ``n_nodes`` nodes per axis.
    """
    dist = _frozen_marginal(distribution, mean, std, lower, upper)
    nodes, weights = special.roots_hermitenorm(n_nodes)
    weights = weights / weights.sum()
    z1 = nodes[:, None]
    z2 = rho_z * nodes[:, None] + math.sqrt(max(1.0 - rho_z**2, 0.0)) * nodes[None, :]
    x1 = _inverse_marginal(distribution, mean, std, lower, upper, np.broadcast_to(z1, z2.shape))
    x2 = _inverse_marginal(distribution, mean, std, lower, upper, z2)
    w = weights[:, None] * weights[None, :]
    m, v = dist.mean(), dist.var()
    return float(((x1 - m) * (x2 - m) * w).sum() / v)


def nataf_gaussian_correlation(
    rho: float, distribution: str, mean: float, std: float, lower: float = 0.0, upper: float = math.inf
) -> float:
    """Gaussian-space correlation ρ_z that gives the physical correlation ``rho`` (Nataf).

    Closed form for the lognormal, ρ_z = ln(1 + ρ δ²)/ln(1 + δ²) with δ the coefficient of
    variation; quadrature and a root search for the truncated normal.

    Raises
    ------
    ValueError
        If no ρ_z in (−1, 1) gives ``rho`` (the marginals cannot be that correlated).
    """
    if distribution == "normal" or rho == 0.0:
        return rho
    if distribution == "lognormal":
        delta2 = (std / mean) ** 2
        arg = 1.0 + rho * delta2
        if arg <= 0:
            raise ValueError(
                f"a lognormal pair with coefficient of variation {math.sqrt(delta2):.3g} "
                f"cannot reach correlation {rho}"
            )
        rho_z = math.log(arg) / math.log1p(delta2)
        if abs(rho_z) >= 1.0:
            raise ValueError(f"correlation {rho} is out of reach of this lognormal marginal (Nataf gives {rho_z:.4f})")
        return rho_z
    limit = 1.0 - 1e-9

    def residual(r: float) -> float:
        return nataf_physical_correlation(r, distribution, mean, std, lower, upper) - rho

    lo, hi = residual(-limit), residual(limit)
    if lo * hi > 0:
        raise ValueError(f"correlation {rho} is out of reach of this {distribution} marginal")
    from scipy import optimize

    return float(optimize.brentq(residual, -limit, limit, xtol=1e-12))



# ---------------------------------------------------------------------------------------------
# Random inputs beyond the six track types (any numeric field of the simulation spec)
# ---------------------------------------------------------------------------------------------

InputDistribution = Literal["normal", "lognormal", "uniform", "truncated-normal"]

#: The unit-hypercube clip of every design (``design.unit_points``): u ∈ [2⁻⁵³, 1 − 2⁻⁵³].
UNIT_EPS = 2.0**-53
#: The largest |Φ⁻¹(u)| any design can produce (the clip above), ≈ 8.2.
DESIGN_Z_LIMIT = float(max(-special.ndtri(UNIT_EPS), special.ndtri(1.0 - UNIT_EPS)))


class RandomInput(BaseModel):
    """The marginal of one random input (a numeric field of the simulation spec), in the field's units.

    - ``normal``: ``mean``, ``std``;
    - ``lognormal``: ``mean``, ``std`` of the variable itself (mean > 0);
    - ``uniform``: ``lower``, ``upper``;
    - ``truncated-normal``: ``mean``, ``std`` of the parent normal, truncated to
      ``[lower, upper]`` (either may be left out: −∞ / +∞).
    """

    model_config = ConfigDict(extra="forbid")

    distribution: InputDistribution = Field(..., description="Marginal: normal, lognormal, uniform, truncated-normal.")
    mean: float | None = Field(None, description="Mean (normal, lognormal) or parent-normal mean (truncated-normal).")
    std: float | None = Field(None, gt=0, description="Standard deviation, > 0 (as for mean).")
    lower: float | None = Field(None, description="Lower bound (uniform; truncated-normal, default −∞).")
    upper: float | None = Field(None, description="Upper bound (uniform; truncated-normal, default +∞).")

    @model_validator(mode="after")
    def _complete(self) -> RandomInput:
        d = self.distribution
        if d == "uniform":
            if self.lower is None or self.upper is None:
                raise ValueError("a uniform marginal needs lower and upper")
            if self.mean is not None or self.std is not None:
                raise ValueError("a uniform marginal is given by lower and upper, not mean and std")
        else:
            if self.mean is None or self.std is None:
                raise ValueError(f"a {d} marginal needs mean and std")
            if d in ("normal", "lognormal") and (self.lower is not None or self.upper is not None):
                raise ValueError(f"a {d} marginal has no bounds; use truncated-normal to bound it")
        for name in ("mean", "std", "lower", "upper"):
            value = getattr(self, name)
            if value is not None and not math.isfinite(value):
                raise ValueError(f"{name} must be finite")
        if self.lower is not None and self.upper is not None and not self.upper > self.lower:
            raise ValueError(f"upper ({self.upper}) must exceed lower ({self.lower})")
        if d == "lognormal" and not (self.mean is not None and self.mean > 0):
            raise ValueError(f"a lognormal marginal needs mean > 0 (got {self.mean})")
        if d == "truncated-normal" and self.mean is not None and self.std is not None:
            lo, hi = self.bounds()
            mass = special.ndtr((hi - self.mean) / self.std) - special.ndtr((lo - self.mean) / self.std)
            if not mass > 1e-6:
                raise ValueError(f"the truncation interval [{lo}, {hi}] keeps only {mass:.3g} of the parent normal")
        return self

    def bounds(self) -> tuple[float, float]:
        """(lower, upper) of the support's bounds as given (−∞/+∞ where open)."""
        lo = -math.inf if self.lower is None else self.lower
        hi = math.inf if self.upper is None else self.upper
        if self.distribution == "lognormal":
            lo = 0.0
        return lo, hi

    def _args(self) -> tuple[str, float, float, float, float]:
        lo, hi = self.bounds()
        mean = 0.0 if self.mean is None else self.mean
        std = 1.0 if self.std is None else self.std
        return self.distribution, mean, std, lo, hi

    def marginal(self) -> Any:
        """The marginal as a frozen ``scipy.stats`` distribution."""
        return _frozen_marginal(*self._args())

    def from_standard_normal(self, z: np.ndarray) -> np.ndarray:
        """``F⁻¹(Φ(z))`` of standard-normal values ``z`` (any shape), in the field's units."""
        return _inverse_marginal(*self._args(), z)


class InputCorrelation(BaseModel):
    """Correlation of the physical values of two random inputs (Nataf-mapped to the Gaussian space)."""

    model_config = ConfigDict(extra="forbid")

    between: tuple[str, str] = Field(..., description="The two inputs' paths, e.g. ['train.cars[0].body_mass', "
                                     "'train.cars[1].body_mass'].")
    rho: float = Field(..., gt=-1.0, lt=1.0, description="Correlation coefficient of the physical values, in (−1, 1).")


def nataf_pair_gaussian_correlation(rho: float, first: RandomInput, second: RandomInput, n_nodes: int = 64) -> float:
    """Gaussian-space correlation that gives the physical correlation ``rho`` between two inputs.

    The identity for two normals; a root search on two-dimensional Gauss–Hermite quadrature
    otherwise (the marginals may differ).

    Raises
    ------
    ValueError
        If the two marginals cannot reach ``rho``.
    """
    if rho == 0.0 or (first.distribution == "normal" and second.distribution == "normal"):
        return rho
    nodes, weights = special.roots_hermitenorm(n_nodes)
    weights = weights / weights.sum()
    w = weights[:, None] * weights[None, :]
    d1, d2 = first.marginal(), second.marginal()
    m1, s1, m2, s2 = d1.mean(), d1.std(), d2.mean(), d2.std()
    x1 = first.from_standard_normal(np.broadcast_to(nodes[:, None], w.shape))

    def residual(r: float) -> float:
        z2 = r * nodes[:, None] + math.sqrt(max(1.0 - r * r, 0.0)) * nodes[None, :]
        x2 = second.from_standard_normal(z2)
        return float(((x1 - m1) * (x2 - m2) * w).sum() / (s1 * s2)) - rho

    limit = 1.0 - 1e-9
    lo, hi = residual(-limit), residual(limit)
    if lo * hi > 0:
        raise ValueError(f"correlation {rho} is out of reach of a {first.distribution} and a {second.distribution} "
                         f"marginal (reachable: {lo + rho:.4f} … {hi + rho:.4f})")
    from scipy import optimize

    return float(optimize.brentq(residual, -limit, limit, xtol=1e-12))


def _default_type(name: str) -> ParameterType:
    lo, hi = TABLE1_RANGES[name]
    return ParameterType(range_min=lo, range_max=hi)


class RandomParameters(BaseModel):
    """Which track parameter types are random, their marginals and their correlation.

    The design dimensions are, in the canonical type order ``k_pc, c_pc, k_b, c_b, k_s, c_s``
    restricted to ``random``, the N sections of each type (named ``TYPE[i]``, i = 1…N), or a single
    dimension named ``TYPE`` for a ``shared`` type.

    A type given as a dict is merged over its defaults, so ``{"k_pc": {"mean": 79e6, "std": 8.5e6}}``
    keeps the Table-1 range of k_pc.
    """

    model_config = ConfigDict(extra="forbid")

    n_sections: int = Field(4, ge=1, le=64, description="N, the number of random sections (sub-variables per type).")
    random: list[ParameterTypeName] = Field(
        default_factory=lambda: list(DEFAULT_RANDOM_TYPES),
        description="The random types; the others are deterministic (their values are the simulation's own). "
        "May be empty when ``inputs`` (or the study's random irregularity) give the random variables.",
    )
    k_pc: ParameterType = Field(
        default_factory=lambda: _default_type("k_pc"), validate_default=True, description="Rail pad stiffness, N/m."
    )
    c_pc: ParameterType = Field(
        default_factory=lambda: _default_type("c_pc"), validate_default=True, description="Rail pad damping, N*s/m."
    )
    k_b: ParameterType = Field(
        default_factory=lambda: _default_type("k_b"), validate_default=True, description="Ballast stiffness, N/m."
    )
    c_b: ParameterType = Field(
        default_factory=lambda: _default_type("c_b"), validate_default=True, description="Ballast damping, N*s/m."
    )
    k_s: ParameterType = Field(
        default_factory=lambda: _default_type("k_s"), validate_default=True, description="Subgrade stiffness, N/m."
    )
    c_s: ParameterType = Field(
        default_factory=lambda: _default_type("c_s"), validate_default=True, description="Subgrade damping, N*s/m."
    )

    sleeper_spacing: float | None = Field(
        None, gt=0, description="Sleeper spacing, m, for the random fields (a study fills it from track).")
    section_length: float | None = Field(
        None, gt=0, description="Section length, m, for the random fields (a study fills it from track).")
    inputs: dict[str, RandomInput] = Field(
        default_factory=dict,
        description="Random inputs beyond the six types: path of a numeric simulation-spec field (e.g. "
        "'train.cars[0].body_mass', 'train.cars[*].secondary_stiffness', 'speed_kmh', 'contact.hertz_constant', "
        "'irregularity.amplitude_factor') → its marginal, in the field's units (km/h for the speed, SI otherwise).",
    )
    correlations: list[InputCorrelation] = Field(
        default_factory=list,
        description="Correlations of the physical values between pairs of inputs (the six types stay independent "
        "of the inputs; Eq. 11 within a type).",
    )

    @model_validator(mode="before")
    @classmethod
    def _merge_type_defaults(cls, data: Any) -> Any:
        if not isinstance(data, dict):
            return data
        data = dict(data)
        for name in PARAMETER_TYPES:
            given = data.get(name)
            if isinstance(given, dict):
                lo, hi = TABLE1_RANGES[name]
                data[name] = {"range_min": lo, "range_max": hi, **given}
        return data

    @field_validator("random")
    @classmethod
    def _unique_types(cls, value: list[str]) -> list[str]:
        if len(set(value)) != len(value):
            raise ValueError(f"each type may be listed once (got {value})")
        return [name for name in PARAMETER_TYPES if name in value]

    @field_validator(*PARAMETER_TYPES)
    @classmethod
    def _correlation_is_positive_definite(cls, value: ParameterType, info: ValidationInfo) -> ParameterType:
        n_sections = info.data.get("n_sections")
        random_types = info.data.get("random")
        if n_sections is None or random_types is None or info.field_name not in random_types:
            return value
        if value.shared or n_sections == 1 or value.field is not None:
            return value
        gaussian = value.gaussian_correlation(n_sections)
        smallest = float(np.linalg.eigvalsh(gaussian).min())
        if not smallest > 1e-10:
            raise ValueError(
                f"the correlation matrix (Eq. 11, N={n_sections}, r_max={value.r_max}, r_min={value.r_min}"
                f"{', Nataf-adjusted' if value.distribution != 'normal' else ''}) is not positive definite "
                f"(smallest eigenvalue {smallest:.3g}); for a fully correlated type use shared=true"
            )
        return value

    @field_validator("inputs")
    @classmethod
    def _input_paths(cls, value: dict[str, RandomInput]) -> dict[str, RandomInput]:
        from .spec_inputs import input_units

        for path in value:
            input_units(path)  # raises with the reason for a field that cannot be random
        # one order whatever the spec's key order (a stored spec comes back with sorted keys)
        return dict(sorted(value.items()))

    @model_validator(mode="after")
    def _input_correlations(self) -> RandomParameters:
        for name in self.random:
            if self.type_spec(name).field is not None and (self.sleeper_spacing is None or self.section_length is None):
                raise ValueError(f"{name}.field: a random field needs the zone geometry, sleeper_spacing and "
                                 "section_length (a study fills them from track)")
        if not self.random and not self.inputs:
            raise ValueError("nothing is random: list at least 1 type in random, or give inputs")
        seen = set()
        for index, item in enumerate(self.correlations):
            a, b = item.between
            for name in (a, b):
                if name not in self.inputs:
                    raise ValueError(f"correlations[{index}]: {name!r} is not one of the inputs")
            if a == b:
                raise ValueError(f"correlations[{index}]: an input's correlation with itself is 1")
            pair = frozenset((a, b))
            if pair in seen:
                raise ValueError(f"correlations[{index}]: the pair ({a}, {b}) is given twice")
            seen.add(pair)
        if self.inputs:
            try:
                gaussian = self.input_gaussian_correlation()
            except ValueError as error:
                raise ValueError(f"correlations: {error}") from None
            smallest = float(np.linalg.eigvalsh(gaussian).min())
            if not smallest > 1e-10:
                raise ValueError(f"correlations: the inputs' correlation matrix (Nataf-adjusted) is not positive "
                                 f"definite (smallest eigenvalue {smallest:.3g})")
        return self

    def input_correlation(self) -> np.ndarray:
        """Target correlation of the inputs' physical values, shape (m, m), in ``inputs`` order."""
        names = list(self.inputs)
        out = np.eye(len(names))
        for item in self.correlations:
            i, j = names.index(item.between[0]), names.index(item.between[1])
            out[i, j] = out[j, i] = item.rho
        return out

    def input_gaussian_correlation(self) -> np.ndarray:
        """Gaussian-space correlation of the inputs (Nataf, pair by pair), shape (m, m)."""
        names = list(self.inputs)
        out = np.eye(len(names))
        for item in self.correlations:
            i, j = names.index(item.between[0]), names.index(item.between[1])
            out[i, j] = out[j, i] = nataf_pair_gaussian_correlation(item.rho, self.inputs[names[i]],
                                                                    self.inputs[names[j]])
        return out

    # --- dimensions ---------------------------------------------------------------------------
    def type_spec(self, name: str) -> ParameterType:
        """The :class:`ParameterType` of a type name."""
        if name not in PARAMETER_TYPES:
            raise KeyError(f"unknown parameter type {name!r}; expected one of {PARAMETER_TYPES}")
        return getattr(self, name)

    def type_dimensions(self, name: str) -> int:
        """Number of design dimensions of a random type (1 if shared, the KL terms of a field, else N)."""
        if self.type_spec(name).field is not None:
            return self.field_basis(name).terms
        return 1 if self.type_spec(name).shared else self.n_sections

    def zone_sleeper_positions(self) -> np.ndarray:
        """x of the sleepers inside the zone, m (x = k·spacing, 0 ≤ x < N·section_length, as the track lays them)."""
        if self.sleeper_spacing is None or self.section_length is None:
            raise ValueError("sleeper_spacing and section_length are needed for the zone's sleepers")
        zone = self.n_sections * self.section_length
        count = int(math.ceil((zone - 1e-9) / self.sleeper_spacing))
        return np.arange(count) * self.sleeper_spacing

    def field_basis(self, name: str) -> KarhunenLoeve:
        """The truncated Karhunen–Loève basis of a field type over the zone's sleepers."""
        spec = self.type_spec(name).field
        if spec is None:
            raise ValueError(f"{name} is not a random field")
        return karhunen_loeve(self.zone_sleeper_positions(), spec)

    @property
    def dimension(self) -> int:
        """s, the number of random variables (the types' dimensions, then one per input)."""
        return sum(self.type_dimensions(name) for name in self.random) + len(self.inputs)

    @property
    def parameter_names(self) -> list[str]:
        """Names of the s design dimensions: ``TYPE[i]`` (i = 1…N), or ``TYPE`` for a shared type."""
        names: list[str] = []
        for name in self.random:
            if self.type_spec(name).field is not None:
                names.extend(f"{name}.kl[{k}]" for k in range(1, self.type_dimensions(name) + 1))
            elif self.type_spec(name).shared:
                names.append(name)
            else:
                names.extend(f"{name}[{i}]" for i in range(1, self.n_sections + 1))
        return names + list(self.inputs)

    @property
    def parameter_units(self) -> list[str]:
        """Unit of each design dimension ("N/m" or "N*s/m" for the types; the field's unit for an input)."""
        from .spec_inputs import input_units

        return [("1" if self.type_spec(name).field is not None else PARAMETER_UNITS[name])
                for name in self.random for _ in range(self.type_dimensions(name))] + [
            input_units(path) for path in self.inputs]

    def _slices(self) -> list[tuple[str, slice]]:
        out, start = [], 0
        for name in self.random:
            width = self.type_dimensions(name)
            out.append((name, slice(start, start + width)))
            start += width
        return out

    def _input_block(self) -> slice:
        start = self.dimension - len(self.inputs)
        return slice(start, self.dimension)

    # --- correlation and transforms -----------------------------------------------------------
    def cholesky_factor(self) -> np.ndarray:
        """Block-diagonal upper Cholesky factor C of the Gaussian-space correlation (Eq. 14).

        Returns
        -------
        ndarray, shape (s, s)
            ``R = Cᵀ C``; row vectors of independent standard normals ``y`` map to correlated ones
            by ``z = y @ C``.
        """
        s = self.dimension
        factor = np.zeros((s, s))
        for name, block in self._slices():
            width = block.stop - block.start
            if width == 1 or self.type_spec(name).field is not None:
                factor[block, block] = np.eye(width)  # KL terms are independent standard normals
            else:
                gaussian = self.type_spec(name).gaussian_correlation(width)
                factor[block, block] = np.linalg.cholesky(gaussian).T
        if self.inputs:
            block = self._input_block()
            factor[block, block] = np.linalg.cholesky(self.input_gaussian_correlation()).T
        return factor

    def target_correlation(self) -> np.ndarray:
        """Target correlation of the physical values: block-diagonal Eq. 11 (Eq. 12), shape (s, s)."""
        s = self.dimension
        out = np.eye(s)
        for name, block in self._slices():
            width = block.stop - block.start
            if width > 1 and self.type_spec(name).field is None:
                out[block, block] = self.type_spec(name).correlation_matrix(width)
        if self.inputs:
            block = self._input_block()
            out[block, block] = self.input_correlation()
        return out

    def correlate(self, standard_normal: np.ndarray) -> np.ndarray:
        """Correlated standard normals ``z = y @ C`` from independent ones ``y`` (shape (n, s))."""
        return np.asarray(standard_normal, dtype=float) @ self.cholesky_factor()

    def to_physical(self, correlated_normal: np.ndarray) -> np.ndarray:
        """Physical values ``F⁻¹(Φ(z))`` per dimension; shape (n, s) in, (n, s) out, SI."""
        z = np.asarray(correlated_normal, dtype=float)
        theta = np.empty_like(z)
        for name, block in self._slices():
            if self.type_spec(name).field is not None:
                theta[:, block] = z[:, block]  # a field's dimensions are its KL terms ξ (standard normal)
            else:
                theta[:, block] = self.type_spec(name).from_standard_normal(z[:, block])
        start = self._input_block().start
        for k, marginal in enumerate(self.inputs.values()):
            theta[:, start + k] = marginal.from_standard_normal(z[:, start + k])
        return theta

    def transform(self, unit_points: np.ndarray) -> np.ndarray:
        """Unit-hypercube points to physical values (Eq. 17–18).

        Parameters
        ----------
        unit_points : ndarray, shape (n, s)
            Values in (0, 1).

        Returns
        -------
        ndarray, shape (n, s)
            Physical values, SI.
        """
        u = np.asarray(unit_points, dtype=float)
        if u.ndim != 2 or u.shape[1] != self.dimension:
            raise ValueError(f"unit_points: expected shape (n, {self.dimension}), got {u.shape}")
        return self.to_physical(self.correlate(special.ndtri(u)))

    def fields(self, theta_row: np.ndarray) -> dict[str, np.ndarray]:
        """Per-section values of each random type for one point.

        Parameters
        ----------
        theta_row : ndarray, shape (s,)
            One point's physical values.

        Returns
        -------
        dict
            ``{type: ndarray of shape (N,)}`` in SI for the random types only (a shared type's value
            is repeated N times; a random-field type has one value per zone sleeper, shape
            (n_zone_sleepers,)); the deterministic types are left to the simulation's own values.
        """
        row = np.asarray(theta_row, dtype=float)
        if row.shape != (self.dimension,):
            raise ValueError(f"theta_row: expected shape ({self.dimension},), got {row.shape}")
        out: dict[str, np.ndarray] = {}
        for name, block in self._slices():
            values = row[block]
            kind = self.type_spec(name)
            if kind.field is not None:
                # one value per zone sleeper: the marginal of the Karhunen–Loève field
                out[name] = kind.from_standard_normal(self.field_basis(name).field(values))
            else:
                out[name] = np.full(self.n_sections, values[0]) if values.size == 1 else values.copy()
        return out

    def input_values(self, theta_row: np.ndarray) -> dict[str, float]:
        """The random inputs' values of one point: ``{path: value}`` in the fields' units (empty without inputs).

        Parameters
        ----------
        theta_row : ndarray, shape (s,)
        """
        row = np.asarray(theta_row, dtype=float)
        if row.shape != (self.dimension,):
            raise ValueError(f"theta_row: expected shape ({self.dimension},), got {row.shape}")
        start = self._input_block().start
        return {path: float(row[start + k]) for k, path in enumerate(self.inputs)}

    def input_support(self) -> dict[str, tuple[float, float]]:
        """The range of values any design can give each input: ``{path: (lowest, highest)}``.

        Every design clips its unit points to [2⁻⁵³, 1 − 2⁻⁵³], so each independent normal lies
        within ±:data:`DESIGN_Z_LIMIT`; a correlated one ``z_j = Σ_i y_i C_ij`` within
        ±DESIGN_Z_LIMIT·Σ_i |C_ij|. The physical range is the marginal's inverse at those z
        (its own bounds where it has them). These are the values validated before any simulation.
        """
        if not self.inputs:
            return {}
        factor = np.linalg.cholesky(self.input_gaussian_correlation()).T
        reach = DESIGN_Z_LIMIT * np.abs(factor).sum(axis=0)
        out = {}
        for k, (path, marginal) in enumerate(self.inputs.items()):
            low, high = marginal.from_standard_normal(np.array([-reach[k], reach[k]]))
            out[path] = (float(low), float(high))
        return out
