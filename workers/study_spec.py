"""The study spec: one pydantic v2 model of a whole study (JSON or YAML), validated once at the edge.

A study is a set of deterministic simulations of one train over one track (the *points*) and the
analysis that turns their histories into answers. The simulation part reuses the core's models
(``tbtss_core.spec``: train, track, irregularity, contact, solver, output decimation) field for
field; the study adds the analysis kind, the requested responses and the failure budget.

Every point of a study shares the irregularity sample (``irregularity.seed``), so that points
differ only by their track parameters, unless ``irregularity.random`` makes the irregularity a
design variable too; ``random_parameters.inputs`` makes other numeric simulation fields random
(``workers/random_inputs.py``).

Validation errors are collected as :class:`Problem` objects (a field path and a message);
:func:`validate_spec` raises :class:`SpecError` with all of them.
"""

from __future__ import annotations

import hashlib
import json
import math
import re
from dataclasses import dataclass
from pathlib import Path
from typing import Annotated, Any, Literal

import numpy as np
import yaml
from pydantic import (
    BaseModel,
    Field,
    PrivateAttr,
    ValidationError,
    ValidationInfo,
    field_validator,
    model_validator,
)

from tbtss_core.model.track import FIELD_TYPES
from tbtss_core.names import (  # noqa: F401  (re-exported: the workers' and the service's names)
    DOF_VARIABLES,
    ROTATION_DIRECTIONS,
    ROTATION_UNITS,
    VARIABLE_UNITS,
    VARIABLES,
    WHEEL_VARIABLES,
    WHEEL_VARIABLES_3D,
    check_wheel_name,
    expand_zone,
    parse_response,
    response_units,
    track_dof_name,
    zone_parts,
)
from tbtss_core.probability.options import (  # numba-free: validating a spec never loads the solvers
    DEFAULT_CELLS_PER_STD,
    DEFAULT_P_TARGET,
    DEFAULT_WIDTH_FACTOR,
    NESTED_METHODS,
    Density,
    DesignMethod,
    GfBase,
    Limiter,
    Stepping,
    refinement_sizes,
)
from tbtss_core.probability.random_parameters import (
    DEFAULT_RANDOM_TYPES,
    PARAMETER_TYPES,
    ParameterTypeName,
    RandomParameters,
)
from tbtss_core.spec import (
    MAX_SEED,
    SECTIONS_BY_MODEL,
    STRICT_CONFIG,
    Contact3DSpec,
    ContactSpec,
    IrregularitySpec,
    OutputSpec,
    Range,
    Simulation3DSpec,
    SimulationSpec,
    SolverSpec,
    Track3DSpec,
    TrackSpec,
    Train3DSpec,
    TrainSpec,
    VerticalSimulationSpec,
    _ByModel,
    field_range,
    output_decimation,
)
from workers import random_inputs

_STRICT = STRICT_CONFIG

NAME_PATTERN = re.compile(r"^[a-z0-9][a-z0-9-]{0,39}\Z")
#: A time in a run, s.
_Time = Annotated[float, Range(0.0, 3600.0, "s")]

#: Entries of ``responses`` as written (a zone selector is one entry).
MAX_WRITTEN_RESPONSES = 1000
#: Responses of a study once its zone selectors are expanded: a bound against hostile input only;
#: what a cluster can take is the service's memory and store-size estimate (``service/limits.py``).
MAX_EXPANDED_RESPONSES = 20_000


@dataclass(frozen=True)
class Zone:
    """A zone selector of ``responses`` and what it expands to.

    ``selector`` as written (``displacement:rail.z@x=0..60``), its index in the written list,
    ``responses`` the requested names of its positions (west to east, the names the model resolves
    to) and ``positions`` their x in m from the zone start.
    """

    selector: str
    index: int
    responses: tuple[str, ...]
    positions: tuple[float, ...]

    @property
    def variable(self) -> str:
        return parse_response(self.selector)[0]


AnalysisKind = Literal["deterministic", "pdem", "mcs", "sensitivity", "verification"]


@dataclass(frozen=True)
class Problem:
    """One thing wrong with a spec: where (a field path such as ``track.zone_sections`` or
    ``responses[1]``; empty for the document as a whole) and why."""

    path: str
    message: str

    def __str__(self) -> str:
        return f"{self.path or '(spec)'}: {self.message}"


class SpecError(ValueError):
    """A spec failed validation; ``problems`` lists every problem found."""

    def __init__(self, problems: list[Problem]):
        self.problems = list(problems)
        super().__init__("\n".join(str(p) for p in self.problems))


class _CrossFieldProblems(ValueError):
    """Raised inside the model validator to carry several located problems out of pydantic."""

    def __init__(self, problems: list[Problem]):
        self.problems = problems
        super().__init__("; ".join(str(p) for p in problems))


def _reused(name: str, variant: type[SimulationSpec] = SimulationSpec):
    """The core's own field definition (type, default, description) of a SimulationSpec field."""
    return variant.model_fields[name]


class StudyOutputSpec(OutputSpec):
    """Output decimation of the stored display histories (the core's ``output`` fields).

    The study records the DOFs its responses name, so ``record`` and ``energy`` are not used
    here. Analyses that need full-rate series (PDEM) get them regardless of the decimation.
    """

    @model_validator(mode="after")
    def _study_output(self) -> StudyOutputSpec:
        if self.record is not None:
            raise ValueError("record: a study records the DOFs its responses name; list them in responses")
        if self.energy:
            raise ValueError("energy: the energy balance is not stored by studies (use tbtss_core.simulate)")
        return self


class RefinementTargetSpec(BaseModel):
    """The error an adaptive refinement stops at (``design.target_error``; docs/probability.md §6).

    Each is compared with the round-to-round error estimate of ``tbtss_core.probability.refinement``,
    the largest over the responses: ``std`` with max_t |std_r − std_(r−1)| (moving maximum) / max_t std_r,
    ``pdf_l1`` with the largest L1 distance of the two rounds' densities over the stored PDF times.
    """

    model_config = _STRICT

    std: float | None = Field(None, gt=0, lt=1, description="Target of the std's estimated error, relative to its "
                              "largest value over the run (0.005: 0.5 %).")
    pdf_l1: float | None = Field(None, gt=0, le=2, description="Target of the PDF's estimated L1 error (0…2) at every "
                                 "stored PDF time; needs pdem.density: kernel (the GDEE's PDF does not converge).")

    @model_validator(mode="after")
    def _one_target(self) -> RefinementTargetSpec:
        if self.std is None and self.pdf_l1 is None:
            raise ValueError("give std, pdf_l1 or both")
        return self

    def as_target(self) -> dict[str, float | None]:
        """The target as ``refinement.next_round`` takes it."""
        return {"std": self.std, "pdf": self.pdf_l1}


class PointDesignSpec(BaseModel):
    """The representative point set of a PDEM study (``tbtss_core.probability.sample_points``).

    With ``target_error`` (and ``max_points``) the set is refined in rounds of nested points, ``n`` the
    first round's (docs/probability.md §6).
    """

    model_config = _STRICT

    method: DesignMethod = Field("glp", description="Point set: gp, glp, sobol, halton, random, grid, or gf (the "
                                 "GF-discrepancy-minimising relocation of gf_base; docs/probability.md §2).")
    n: int = Field(..., ge=2, le=100_000, description="Number of points (a power of 2 for sobol; a prime for glp is best).")
    seed: int = Field(1, ge=0, le=MAX_SEED, description="Seed of the design (and of the Voronoi auxiliary sample).")
    probabilities: Literal["equal", "voronoi"] = Field("equal", description="Assigned probabilities P_q.")
    voronoi_samples: int = Field(1_000_000, ge=1_000, le=100_000_000,
                                 description="Auxiliary sample size of the Voronoi probabilities.")
    gp_prime: int = Field(2, ge=2, le=100_000, description="Prime Y of the gp set (Eq. 16).")
    gf_rearrangement: bool = Field(False, description="GF-discrepancy rearrangement of the marginals (parameters.md §6.2).")
    gf_base: GfBase = Field(
        "glp", description="Base set of the gf method (relocated through the marginals' weighted CDFs).")
    gf_rounds: int = Field(2, ge=1, le=10, description="Relocation rounds of the gf method with Voronoi probabilities.")
    gf_match_moments: bool = Field(True, description="gf method: each marginal's weighted mean and variance made "
                                   "exact in the standard-normal space after the relocation.")
    target_error: RefinementTargetSpec | None = Field(
        None, description="Adaptive refinement: nested points are added in rounds (n the first round's; grid and "
        "one-dimensional glp triple, sobol, halton, gp and random double) until the error estimate of the std "
        "and/or the PDF is below these, or max_points is reached.")
    max_points: int | None = Field(None, ge=3, le=100_000,
                                   description="Most points an adaptive refinement may simulate (with target_error).")

    @property
    def refining(self) -> bool:
        """Whether the design is refined in rounds (``target_error`` given)."""
        return self.target_error is not None

    def round_sizes(self) -> list[int]:
        """The number of points of every round of a refining design (a valid spec; else ``[n]``)."""
        if not self.refining or self.max_points is None:
            return [self.n]
        # the dimension only decides whether grid/glp nest; a valid spec has checked it
        return refinement_sizes(self.method, self.n, self.max_points, 1 if self.method in ("grid", "glp") else 2)

    def refinement_problems(self, dimension: int, density: str) -> list[tuple[str, str]]:
        """(field path, message) of every reason this refining design cannot run."""
        if not self.refining:
            return [("design.max_points", "bounds an adaptive refinement; give design.target_error too")] \
                if self.max_points is not None else []
        if self.max_points is None:
            return [("design.max_points", "adaptive refinement (design.target_error) needs max_points")]
        problems = []
        try:
            sizes = refinement_sizes(self.method, self.n, self.max_points, dimension)
        except ValueError as error:
            field, _, message = str(error).partition(": ")
            return [(f"design.{field}", message)]
        if len(sizes) < 2:
            problems.append(("design.max_points", f"{self.max_points} leaves no second round; the next nested set "
                                                  f"has {self.n * NESTED_METHODS[self.method]} points"))
        if self.probabilities != "equal":
            problems.append(("design.probabilities", "adaptive refinement weighs each round's nested points "
                                                     "equally; use 'equal'"))
        if self.gf_rearrangement:
            problems.append(("design.gf_rearrangement", "a rearranged set does not nest; adaptive refinement "
                                                        "needs it off"))
        if self.target_error.pdf_l1 is not None and density != "kernel":
            problems.append(("design.target_error.pdf_l1", "the GDEE's PDF does not converge with the number of "
                                                           "points, so its estimate bounds nothing; set "
                                                           "pdem.density: kernel (or give a std target only)"))
        return problems

    def point_set(self, random_parameters: RandomParameters):
        """The design's ``PointSet`` (``tbtss_core.probability.sample_points`` with these settings); a
        refining design's is the largest round's nested set (``refinement.nested_point_set``)."""
        if self.refining:
            from tbtss_core.probability.refinement import nested_point_set

            return nested_point_set(random_parameters, self.method, self.round_sizes(), self.seed)
        from tbtss_core.probability.design import sample_points  # the compiled layer, only when sampling

        return sample_points(random_parameters, self.n, self.seed, self.method, self.probabilities,
                             gp_prime=self.gp_prime, voronoi_samples=self.voronoi_samples,
                             gf_rearrangement=self.gf_rearrangement, gf_base=self.gf_base, gf_rounds=self.gf_rounds,
                             gf_match_moments=self.gf_match_moments)


class MonteCarloSpec(BaseModel):
    """Monte Carlo samples of the same random parameters (plain random sampling, equal weights)."""

    model_config = _STRICT

    n_samples: int = Field(..., ge=4, le=1_000_000, description="Number of samples.")
    seed: int = Field(2, ge=0, le=MAX_SEED, description="Seed of the samples (independent of the design seed).")
    pdf_method: Literal["histogram", "kde"] = Field("histogram", description="PDF estimate at pdem.pdf_times.")
    bins: int = Field(60, ge=2, le=10_000, description="Bins of the PDF estimate.")


class SensitivitySpec(BaseModel):
    """One-at-a-time sensitivity (paper Section 3.2): each factor's Table-1 range in n_levels levels."""

    model_config = _STRICT

    factors: list[ParameterTypeName] = Field(default_factory=lambda: list(PARAMETER_TYPES), min_length=1,
                                             description="Parameter types to vary (the others held at the middle level).")
    n_levels: int = Field(13, ge=3, le=101, description="Levels S1…S_n = linspace(range_min, range_max, n); odd.")
    window: tuple[_Time, _Time] | None = Field(
        None, description="(t_start, t_end) in s over which max|response| is taken; default the whole run.")

    @field_validator("n_levels")
    @classmethod
    def _odd(cls, value: int) -> int:
        if value % 2 == 0:
            raise ValueError("must be odd so that the middle level is the mid-range (13 in the paper)")
        return value

    @field_validator("factors")
    @classmethod
    def _distinct(cls, value: list[str]) -> list[str]:
        if len(set(value)) != len(value):
            raise ValueError("each factor may be listed once")
        return value


class PdemSpec(BaseModel):
    """Settings of the probabilistic analyses (PDEM; p_target and pdf_times also serve Monte Carlo)."""

    model_config = _STRICT

    p_target: float = Field(DEFAULT_P_TARGET, gt=0, lt=1,
                            description="Probability of the interval [lower, upper] (Eq. 31).")
    density: Density = Field(
        "gdee", description="Density estimate: 'gdee' (the TVD solution of each point's GDEE, the paper's) or "
        "'kernel' (each point's exact δ smoothed by a Gaussian as wide as its design neighbours' response spread; "
        "converges with the number of points: docs/probability.md §4b).")
    kernel_width_factor: float = Field(DEFAULT_WIDTH_FACTOR, gt=0, le=10,
                                       description="c of the kernel width c · std of the neighbours' responses.")
    quantiles: list[float] = Field(
        default_factory=list, max_length=32,
        description="CDF levels in (0, 1) whose quantiles of p(z, t) are stored (pdem group 'quantile_value').")
    limiter: Limiter = Field("superbee", description="Flux limiter of the TVD scheme.")
    stepping: Stepping = Field("shift", description="'shift' (whole-cell shifts + one TVD step) or 'substep'.")
    cells_per_std: float = Field(DEFAULT_CELLS_PER_STD, gt=0, le=10_000,
                                 description="Grid cells per largest standard deviation of the points' values.")
    n_cells: int | None = Field(None, ge=32, le=400_000, description="Grid size (overrides cells_per_std).")
    margin: float = Field(0.1, ge=0, le=10, description="Grid margin beyond the response's range, fraction of it.")
    pdf_bins: int = Field(400, ge=2, le=10_000, description="Bins of the stored PDF (z_bin), every response alike.")
    pdf_times: list[_Time] = Field(
        default_factory=list, max_length=100,
        description="Times (s) of the Monte Carlo PDF estimates (mcs group); default three times inside the zone "
        "passage.")
    extreme_value: bool = Field(False, description="Also the distribution of max|response| over the window.")
    exceedance_limits: dict[Annotated[str, Field(max_length=300)],
                            list[Annotated[float, Range(0.0, 1e12, "SI")]]] = Field(
        default_factory=dict, max_length=64,
        description="Response (as requested) → limits whose exceedance probability over the window is wanted "
        "(implies the extreme value of that response), e.g. {'acceleration:car1.body.z': [1.0, 2.5]}: of |response|, "
        "except one-sided for the unloading ratio ΔP/P and the derailment coefficient Q/P (their signed value).")
    window: tuple[_Time, _Time] | None = Field(
        None, description="(t_start, t_end) in s for extreme values and the PDEM-MCS comparison; default the "
        "passage of the random zone (first wheel in to last wheel out).")


# ---------------------------------------------------------------------- ride indices and limits
#: Ride indices a study can compute, ``INDEX:DOF`` (Sperling's Wz of the DOF's acceleration).
RIDE_INDEX_PATTERN = re.compile(r"^sperling:(car\d+\.(?:body|bogie[12])\.(z|y))$")
#: EN 12299's mean comfort N_MV of a car body's floor accelerations (z; and y in 3D).
EN12299_PATTERN = re.compile(r"^en12299:(car\d+\.body)\Z")
#: The display interval N_MV needs (its weightings' band ends at 100 Hz), s.
EN12299_MAX_INTERVAL = 1 / 200
#: Per-wheel variables a limit may name alone: it then covers every response of that variable.
LIMIT_VARIABLES = WHEEL_VARIABLES
#: The side a limit is on by default: magnitudes for motions, upwards for forces, ratios, indices.
DEFAULT_LIMIT_SIDE = {"displacement": "both", "velocity": "both", "acceleration": "both",
                      **dict.fromkeys(WHEEL_VARIABLES, "upper"), "sperling": "upper", "en12299": "upper"}


class LimitSpec(BaseModel):
    """A limit with its side: ``upper`` (exceeded when the value rises above it), ``lower`` (falls below
    it) or ``both`` (|value| above it). The default side follows the quantity (``DEFAULT_LIMIT_SIDE``)."""

    model_config = _STRICT

    value: float = Field(..., description="The limit, in the quantity's unit.")
    side: Literal["upper", "lower", "both"] | None = Field(None, description="Side of the limit (default: by "
                                                                             "quantity).")


class StudySpec(_ByModel):
    """A study: the simulation every point shares, the analysis and what to keep.

    Units are SI except ``speed_kmh``. ``analysis``:

    - ``deterministic``: one simulation with the spec's own track values;
    - ``pdem``: the points of ``design`` over ``random_parameters``, then PDEM per response;
    - ``mcs``: ``mcs.n_samples`` random samples and their statistics;
    - ``verification``: ``pdem`` and ``mcs`` on the same random input, compared;
    - ``sensitivity``: the one-at-a-time design of ``sensitivity`` (ranges from
      ``random_parameters``, default Table 1) and Δ (Eq. 25).

    Like the core's SimulationSpec, a discriminated union on ``model``: ``StudySpec(...)`` and
    ``StudySpec.model_validate(...)`` give :class:`VerticalStudySpec` or :class:`Study3DSpec`,
    whose ``train``, ``track`` and ``contact`` are that model's sections.
    """

    model_config = _STRICT

    name: str = Field("study", description="Short name (lower-case letters, digits, '-'; ≤ 40), the study id's prefix.")
    description: str = Field("", max_length=2000, description="Free text kept with the study.")
    analysis: AnalysisKind = Field(..., description="What the study computes.")
    model: Literal["vertical", "3d"] = _reused("model")
    train: TrainSpec = _reused("train")
    speed_kmh: float = _reused("speed_kmh")
    track: TrackSpec = _reused("track")
    irregularity: IrregularitySpec = _reused("irregularity")
    contact: ContactSpec = _reused("contact")
    solver: SolverSpec = _reused("solver")
    output: StudyOutputSpec = Field(default_factory=StudyOutputSpec,
                                    description="Decimation of the stored display histories.")
    responses: list[Annotated[str, Field(max_length=300)]] = Field(
        ..., min_length=1, max_length=MAX_WRITTEN_RESPONSES,
        description="Responses to keep and analyse, VARIABLE:DOF (contract.md), e.g. 'displacement:rail.z@x=37.5', "
        "'acceleration:car1.body.z', 'wheel_rail_force:car1.wheelset1'; in 3D also "
        "'displacement:rail.left.y@x=37.5', 'derailment_coefficient:car1.wheelset1.left'. A zone selector "
        "'displacement:rail.z@x=0..60' stands for the DOF at every pad (sleeper position) in the range: after "
        "validation `responses` lists them one by one (the canonical JSON keeps the selector) and the zone's "
        "statistics and envelope are stored along `position` (group zones/<n>).")
    random_parameters: RandomParameters | None = Field(
        None, description="The random track parameters (pdem, mcs, verification; the ranges and N of sensitivity). "
        "n_sections defaults to track.zone_sections. The mean of a random type and the track's value of it "
        "(k_pc: track.pad_stiffness, c_pc: pad_damping, k_b: ballast_stiffness, c_b: ballast_damping, k_s: "
        "subgrade_stiffness, c_s: subgrade_damping; the track outside the zone carries it) are one value: give "
        "either, the other follows; both and different is an error.")
    design: PointDesignSpec | None = Field(None, description="Point set (pdem, verification).")
    mcs: MonteCarloSpec | None = Field(None, description="Monte Carlo samples (mcs, verification).")
    sensitivity: SensitivitySpec | None = Field(None, description="One-at-a-time design (sensitivity).")
    pdem: PdemSpec = Field(default_factory=PdemSpec, description="PDEM settings, interval probability, PDF times.")
    ride_indices: list[str] = Field(
        default_factory=list, max_length=16,
        description="Ride indices per point over ride_window, e.g. 'sperling:car1.body.z' (Sperling's Wz, vertical; "
        "'.y' lateral, 3D); the DOF's acceleration must be one of the responses.")
    ride_window: tuple[float, float] | None = Field(
        None, description="(t_start, t_end) in s of the ride indices; default the whole run (Sperling needs ≥ 2 s "
        "to resolve 0.5 Hz).")
    limits: dict[str, float | LimitSpec] = Field(
        default_factory=dict,
        description="Limits whose exceedance probability over the passage (pdem.window) is wanted: a response as "
        "requested ('acceleration:car1.body.z': 2.5, |a| by default), a per-wheel variable alone covering every "
        "response of it ('derailment_coefficient': 0.8, 'unloading_ratio': 0.6; upwards), or a ride index "
        "('sperling:car1.body.z': 2.5). A value or {value, side}.")
    sweep: dict[Annotated[str, Field(max_length=200)],
                Annotated[list[float | Annotated[str, Field(min_length=1, max_length=200)]],
                          Field(min_length=1, max_length=100)]] | None = Field(
        None, description="One scalar field of the simulation spec and its values: a numeric field ({speed_kmh: "
        "[200, 250, 300]}, {'track.pad_stiffness': [6e7, 8e7]}; units as the field's) or a string/enum field "
        "({'irregularity.spectrum': ['german-low', 'german-high']}; each value checked against the field's type). "
        "The study runs once per value, each value a child study in the study's folder (docs/pipeline.md §14, "
        "sweeps).")
    points_per_task: int = Field(
        1, ge=1, le=1000, description="Points simulated by one task (and chunk length along point in the store).")
    max_failed_points: int = Field(
        0, ge=0, le=1_000_000, description="Points whose simulation may diverge before the study fails; their "
        "probability mass is reported missing, never renormalised away.")

    _simulation: SimulationSpec | None = PrivateAttr(None)
    _written_responses: list[str] | None = PrivateAttr(None)
    _zones: tuple[Zone, ...] = PrivateAttr(())

    def model_copy(self, *, update: dict[str, Any] | None = None, deep: bool = False) -> StudySpec:
        """A copy (the cached simulation is dropped when fields change)."""
        copy = super().model_copy(update=update, deep=deep)
        if update:
            copy._simulation = None
        if update and "responses" in update:   # the given names are the responses (no zone)
            copy._written_responses, copy._zones = None, ()
        return copy

    @model_validator(mode="before")
    @classmethod
    def _sections_follow_the_track(cls, data: Any) -> Any:
        # N of the random parameters is the number of zone sections unless the spec says otherwise
        if isinstance(data, dict) and isinstance(data.get("random_parameters"), dict) \
                and "n_sections" not in data["random_parameters"]:
            sections = data.get("track", {}).get("zone_sections") if isinstance(data.get("track"), dict) else None
            data = {**data, "random_parameters": {**data["random_parameters"],
                                                  "n_sections": sections or TrackSpec().zone_sections}}
        # the zone geometry of random fields along the track (random_fields.py) follows the track too
        if isinstance(data, dict) and isinstance(data.get("random_parameters"), dict) and any(
                isinstance(v, dict) and v.get("field") for v in data["random_parameters"].values()):
            track = data.get("track") if isinstance(data.get("track"), dict) else {}
            given = data["random_parameters"]
            data = {**data, "random_parameters": {
                **given, "sleeper_spacing": given.get("sleeper_spacing", track.get("sleeper_spacing",
                                                                                   TrackSpec().sleeper_spacing)),
                "section_length": given.get("section_length", track.get("section_length",
                                                                        TrackSpec().section_length))}}
        return data

    @model_validator(mode="before")
    @classmethod
    def _one_value_for_mean_and_track(cls, data: Any, info: ValidationInfo) -> Any:
        # A random type's mean and the track's value of it are one value: the one given sets the
        # other (a clash of both given is reported by _one_source). Stored specs hold both as run.
        if not isinstance(data, dict) or (info.context and info.context.get("stored")) \
                or data.get("analysis") not in ("pdem", "mcs", "verification") \
                or not isinstance(data.get("random_parameters"), dict):
            return data
        rp = dict(data["random_parameters"])
        track = dict(data["track"]) if isinstance(data.get("track"), dict) else {}
        random = rp.get("random", DEFAULT_RANDOM_TYPES)
        for name in random if isinstance(random, list | tuple) else []:
            if not isinstance(name, str):
                continue  # (not a type name: the field's own validation reports it, with its place)
            key = FIELD_TYPES.get(name)
            kind = rp.get(name) if isinstance(rp.get(name), dict) else {}
            mean, value = kind.get("mean"), track.get(key)
            if key is None or (mean is None) == (value is None):
                continue
            bounds = field_range(TrackSpec, key)
            if value is None and _is_number(mean) and (bounds is None or bounds.lo <= mean <= bounds.hi):
                track[key] = mean  # (a mean outside the track's range is reported at the mean)
            elif mean is None and _is_number(value):
                rp[name] = {**kind, "mean": value}
        if track:
            data = {**data, "track": track}
        return {**data, "random_parameters": rp}

    @field_validator("name")
    @classmethod
    def _name(cls, value: str) -> str:
        if not NAME_PATTERN.match(value):
            raise ValueError("use 1–40 lower-case letters, digits and '-', starting with a letter or digit")
        return value

    @field_validator("responses")
    @classmethod
    def _responses_unique(cls, names: list[str]) -> list[str]:
        seen = set()
        for name in names:
            if name in seen:
                raise ValueError(f"{name!r} is requested twice")
            seen.add(name)
        return names

    # ------------------------------------------------------------------ cross-field checks
    @model_validator(mode="after")
    def _consistent(self, info: ValidationInfo) -> StudySpec:
        stored = bool(info.context and info.context.get("stored"))
        problems: list[Problem] = [] if stored else self._one_source()
        checks, zone_problems = self._expand_zones()
        problems += zone_problems
        base = self._simulation_dict(record=None, decimation=1)
        try:
            self._simulation = self._variant_of_simulation().model_validate(base)
        except ValidationError as error:
            problems += [Problem(_path(e["loc"]), _message(e)) for e in error.errors()]
            self._simulation = None
        else:
            for where, name in checks:
                problems += [p for p in self._check_response(where, name, base) if p not in problems]
            if random_inputs.common_duration(self) is not None:
                # a random speed: the base simulation runs the common duration (random_inputs.py)
                self._simulation = None
                self.base_simulation()
        if self._simulation is not None:
            sections = self._check_analysis()
            problems += sections
            if not sections and self.max_failed_points > self.n_points:
                problems.append(Problem("max_failed_points", f"{self.max_failed_points} is more than the study's "
                                                             f"{self.n_points} points"))
        if problems:
            raise _CrossFieldProblems(problems)
        return self

    @model_validator(mode="after")
    def _sweep_values(self, info: ValidationInfo) -> StudySpec:
        if self.sweep is None:
            return self
        problems = [Problem(where, message) for where, message in self._sweep_problems(info.context)]
        if problems:
            raise _CrossFieldProblems(problems)
        return self

    def _sweep_problems(self, context: dict | None) -> list[tuple[str, str]]:
        if len(self.sweep) != 1:
            return [("sweep", f"sweeps one field, not {len(self.sweep)}: give one field path and its values")]
        (field, values), = self.sweep.items()
        where = f"sweep.{field}"
        try:
            parts = sweep_field_parts(field)
        except ValueError as error:
            return [(where, str(error))]
        current = json.loads(self.canonical_json())
        for part in parts:
            try:
                current = current[part]
            except (KeyError, IndexError, TypeError):
                current = None
                break
        strings = bool(values) and isinstance(values[0], str)
        mixed = [i for i, v in enumerate(values) if isinstance(v, str) != strings]
        if mixed:
            return [(f"{where}[{mixed[0]}]", f"{values[mixed[0]]!r}: the values are all numbers or all strings, "
                                              f"as value 0 ({values[0]!r}) is")]
        if strings and not isinstance(current, str):
            kind = "a numeric field: give its values as numbers" if _is_number(current) else \
                "not a string (or enum) scalar of this study's simulation spec"
            return [(where, f"{field!r} is {kind} (string values sweep e.g. 'irregularity.spectrum')")]
        if not strings and not _is_number(current):
            kind = "a string (or enum) field: give its values as strings" if isinstance(current, str) else \
                "not a numeric scalar of this study's simulation spec"
            return [(where, f"{field!r} is {kind} (e.g. 'speed_kmh', 'track.pad_stiffness', "
                            "'train.cars[0].body_mass' with the train given by its cars)")]
        if len(set(values)) != len(values):
            return [(where, "the values must be distinct")]
        problems, zones = [], {}
        for i, child in enumerate(self.sweep_children()):
            shown = values[i] if strings else f"{values[i]:g}"
            try:
                zones[i] = StudySpec.model_validate(child, context=context).zones
            except ValidationError as error:
                problems += [(f"{where}[{i}]", f"{shown} gives {p}") for p in problems_of(error)]
        # the sweep's zone envelopes lie along one position axis: every value keeps the zones' pads in place
        first = next(iter(zones.values()), ())
        for i, found in zones.items():
            for zone, other in zip(first, found, strict=True):
                if not np.allclose(zone.positions, other.positions, rtol=0, atol=1e-9) \
                        if len(zone.positions) == len(other.positions) else True:
                    problems.append((f"{where}[{i}]", f"{values[i] if strings else format(values[i], 'g')} moves the "
                                                      f"pads of the zone {zone.selector!r}: a sweep with zone "
                                                      "responses must keep their positions"))
        return problems

    def sweep_children(self) -> list[dict[str, Any]]:
        """The spec (as a dict) of each value of the sweep: this spec without ``sweep``, the field set."""
        if not self.sweep:
            return []
        (field, values), = self.sweep.items()
        parts = sweep_field_parts(field)
        base = json.loads(self.canonical_json())
        base.pop("sweep", None)
        children = []
        for value in values:
            child = json.loads(json.dumps(base))
            target = child
            for part in parts[:-1]:
                target = target[part]
            if isinstance(value, str):
                target[parts[-1]] = value
            else:
                target[parts[-1]] = int(value) if isinstance(target[parts[-1]], int) and float(value).is_integer() \
                    else float(value)
            children.append(child)
        return children

    def _variant_of_simulation(self) -> type[SimulationSpec]:
        return Simulation3DSpec if self.model == "3d" else VerticalSimulationSpec

    def _one_source(self) -> list[Problem]:
        """The mean of each random type and the track's value of it are one value (the track outside
        the zone carries the mean, and the 3D fastener's lateral stiffness scales from it): the one
        given sets the other; both given and different is a problem. Every mean, range and standard
        deviation of a random type (or a sensitivity factor's range) lies in the physical range of
        its track field."""
        rp = self.random_parameters
        if self.analysis == "sensitivity":
            settings = self.sensitivity_settings()
            return self._random_type_problems(self.sensitivity_parameters(), list(settings.factors),
                                              ("range_min", "range_max"))
        if rp is None or self.analysis not in ("pdem", "mcs", "verification"):
            return []
        problems = self._random_type_problems(rp, list(rp.random), ("mean", "range_min", "range_max"))
        faulty = {p.path for p in problems}
        for name in rp.random:
            if f"random_parameters.{name}.mean" in faulty:
                continue
            # _one_value_for_mean_and_track has made them equal unless both were given
            key = FIELD_TYPES[name]
            mean, track_value = float(rp.type_spec(name).mean), float(getattr(self.track, key))
            if not math.isclose(mean, track_value, rel_tol=1e-12):
                problems.append(Problem(f"random_parameters.{name}.mean",
                                        f"{mean:g} differs from track.{key} = {track_value:g}: they are one value "
                                        "(the track outside the random zone carries the mean); give one of them"))
        return problems

    def _random_type_problems(self, rp: RandomParameters, names: list[str], values: tuple[str, ...]) -> list[Problem]:
        problems = []
        for name in names:
            key = FIELD_TYPES[name]
            kind = rp.type_spec(name)
            bounds = field_range(type(self.track), key)
            if bounds is None:
                continue
            for value_name in values:
                value = float(getattr(kind, value_name))
                if not bounds.lo <= value <= bounds.hi:
                    problems.append(Problem(f"random_parameters.{name}.{value_name}",
                                            f"{bounds.message(value)} of track.{key}"))
            if "mean" in values and not float(kind.std) <= bounds.hi - bounds.lo:
                problems.append(Problem(f"random_parameters.{name}.std",
                                        f"{float(kind.std):g} is wider than the physical range {bounds} of track.{key}"))
        return problems

    def _expand_zones(self) -> tuple[list[tuple[str, str]], list[Problem]]:
        """Expand the zone selectors of ``responses`` in place (the written list is kept for the
        canonical JSON); return the (path, name) pairs to check as responses, and the problems.

        A zone's two end positions are checked as responses (every position between them lies on
        the same modelled track), which keeps a 98-pad zone's validation as cheap as two names.
        """
        written = list(self._written_responses if self._written_responses is not None else self.responses)
        self._written_responses = written
        expanded: list[str] = []
        checks: list[tuple[str, str]] = []
        problems: list[Problem] = []
        zones: list[Zone] = []
        origin: dict[str, str] = {}
        for index, name in enumerate(written):
            where = f"responses[{index}]"
            parts = zone_parts(name)
            if parts is None:
                names = [name]
                checks.append((where, name))
            else:
                variable = parts[0]
                if variable not in DOF_VARIABLES:
                    problems.append(Problem(where, f"a zone selector names a DOF variable ({', '.join(DOF_VARIABLES)}), "
                                                   f"not {variable!r}"))
                    continue
                try:
                    names = expand_zone(name, self.track.sleeper_spacing)
                except ValueError as error:
                    problems.append(Problem(where, str(error)))
                    continue
                if not names:
                    problems.append(Problem(where, f"{name!r} holds no pad: the range is shorter than the sleeper "
                                                   f"spacing {self.track.sleeper_spacing:g} m between two pads"))
                    continue
                checks += [(where, names[0]), (where, names[-1])] if len(names) > 1 else [(where, names[0])]
                zones.append(Zone(name, index, tuple(names),
                                  tuple(float(n.rpartition("=")[2]) for n in names)))
            for one in names:
                if one in origin:
                    problems.append(Problem(where, f"{one!r} is requested twice (also by responses[{origin[one]}])"))
                    continue
                origin[one] = str(index)
                expanded.append(one)
        problems += self._explicit_in_zones(written, zones)
        if len(expanded) > MAX_EXPANDED_RESPONSES:
            problems.append(Problem("responses", f"{len(expanded)} responses once the zones are expanded, more than "
                                                 f"{MAX_EXPANDED_RESPONSES}"))
        self.responses = expanded
        self._zones = tuple(zones)
        return checks, problems

    def _explicit_in_zones(self, written: list[str], zones: list[Zone]) -> list[Problem]:
        """A single track response that selects a pad a zone covers (the model would record one DOF
        for two names). The nearest pad or mid-bay is the model's rule (``TrackModel.locate``)."""
        problems = []
        spacing = self.track.sleeper_spacing
        for index, name in enumerate(written):
            variable, _, target = name.partition(":")
            prefix, at, x_text = target.partition("@x=")
            if not at or zone_parts(name) is not None:
                continue
            try:
                x = float(x_text)
            except ValueError:
                continue
            step = spacing / 2 if prefix.startswith("rail") else spacing
            resolved = f"{variable}:{track_dof_name(prefix, round(x / step) * step)}"
            for zone in zones:
                if resolved in zone.responses:
                    problems.append(Problem(f"responses[{index}]", f"{name!r} selects {resolved!r}, a position of "
                                                                   f"the zone responses[{zone.index}]; remove one"))
        return problems

    @property
    def zones(self) -> tuple[Zone, ...]:
        """The zone selectors of ``responses`` with their expansion, in written order."""
        return self._zones

    def zone_of(self, selector: str) -> Zone | None:
        """The zone written as ``selector``, or None."""
        return next((z for z in self._zones if z.selector == selector), None)

    @property
    def written_responses(self) -> list[str]:
        """``responses`` as written (zone selectors unexpanded)."""
        return list(self._written_responses if self._written_responses is not None else self.responses)

    def _check_response(self, where: str, name: str, base: dict) -> list[Problem]:
        try:
            variable, target = parse_response(name)
        except ValueError as error:
            return [Problem(where, str(error))]
        if variable not in VARIABLES:
            return [Problem(where, f"unknown variable {variable!r}; use one of {', '.join(VARIABLES)}")]
        if variable in WHEEL_VARIABLES_3D and self.model != "3d":
            return [Problem(where, f"{variable!r} is a response of the 3D model; set model: '3d'")]
        if variable in WHEEL_VARIABLES:
            moving_loads = self.train.moving_loads
            problem = check_wheel_name(target, self.model, n_cars=len(self.train.car_list()),
                                       n_loads=None if moving_loads is None else len(moving_loads))
            return [Problem(where, problem)] if problem else []
        try:
            self._variant_of_simulation().model_validate({**base, "output": {"record": [target]}})
        except ValidationError as error:
            return [Problem(where, _message(e).replace("output.record: ", "")) for e in error.errors()]
        return []

    #: Sections each analysis needs (True), refuses (False) or may take (None).
    _SECTIONS = {
        "deterministic": {"random_parameters": False, "design": False, "mcs": False, "sensitivity": False},
        "pdem": {"random_parameters": True, "design": True, "mcs": False, "sensitivity": False},
        "mcs": {"random_parameters": True, "design": False, "mcs": True, "sensitivity": False},
        "verification": {"random_parameters": True, "design": True, "mcs": True, "sensitivity": False},
        "sensitivity": {"random_parameters": None, "design": False, "mcs": False, "sensitivity": None},
    }

    def _check_analysis(self) -> list[Problem]:
        problems = []
        for section, need in self._SECTIONS[self.analysis].items():
            given = getattr(self, section) is not None
            if section == "random_parameters" and self.irregularity.random:
                given = True  # the random irregularity's variables are the design's (random_inputs.py)
            if need is True and not given:
                problems.append(Problem(section, f"a {self.analysis} study needs {section}"))
            elif need is False and given:
                problems.append(Problem(section, f"a {self.analysis} study takes no {section}"))
        rp = self.random_parameters
        for name in ("sleeper_spacing", "section_length"):
            if rp is not None and getattr(rp, name) is not None and getattr(rp, name) != getattr(self.track, name):
                problems.append(Problem(f"random_parameters.{name}", f"{getattr(rp, name)} m but track.{name} is "
                                                                     f"{getattr(self.track, name)} m"))
        if rp is not None and rp.n_sections != self.track.zone_sections:
            problems.append(Problem("random_parameters.n_sections",
                                    f"N = {rp.n_sections} sections but the track has track.zone_sections = "
                                    f"{self.track.zone_sections}"))
        problems += random_inputs.check_random_inputs(self)
        design_rp = random_inputs.design_parameters(self) if not problems else rp
        if self.design is not None and design_rp is not None and self.design.method == "grid" \
                and design_rp.dimension != 1:
            problems.append(Problem("design.method", f"the grid design is for one random variable; there are "
                                                     f"{design_rp.dimension} "
                                                     f"({', '.join(design_rp.parameter_names[:8])}"
                                                     f"{', …' if design_rp.dimension > 8 else ''})"))
        if self.design is not None and design_rp is not None:
            problems += [Problem(where, message) for where, message in
                         self.design.refinement_problems(design_rp.dimension, self.pdem.density)]
        duration = self.run_duration()
        for index, t in enumerate(self.pdem.pdf_times):
            if not 0 <= t <= duration:
                problems.append(Problem(f"pdem.pdf_times[{index}]", f"{t} s is outside the run [0, {duration:.4g}] s"))
        for where, window in (("pdem.window", self.pdem.window),
                              ("sensitivity.window", self.sensitivity.window if self.sensitivity else None)):
            if window is not None and not 0 <= window[0] < window[1] <= duration:
                problems.append(Problem(where, f"({window[0]}, {window[1]}) s must satisfy 0 ≤ t_start < t_end ≤ "
                                               f"{duration:.4g} s (the run)"))
        for index, level in enumerate(self.pdem.quantiles):
            if not 0.0 < level < 1.0:
                problems.append(Problem(f"pdem.quantiles[{index}]", f"{level} is not a CDF level in (0, 1)"))
        for name, limits in self.pdem.exceedance_limits.items():
            if name not in self.responses:
                problems.append(Problem(f"pdem.exceedance_limits.{name}", "is not one of the responses"))
            if not limits or any(not limit > 0 for limit in limits):
                problems.append(Problem(f"pdem.exceedance_limits.{name}",
                                        "give one or more positive limits (of |response|; of the signed response "
                                        "for ΔP/P and Q/P)"))
        problems += self._check_limits(duration)
        if self.analysis in ("deterministic", "sensitivity") and (self.pdem.extreme_value or self.pdem.exceedance_limits):
            problems.append(Problem("pdem", f"extreme values and exceedance need a probabilistic analysis, not "
                                            f"{self.analysis}"))
        return problems

    def _check_en12299(self, where: str, body: str, duration: float) -> list[Problem]:
        """N_MV needs the body's floor accelerations (z; y too in 3D), one 5 s block in the window and
        a display rate that holds the weightings' band (to 100 Hz)."""
        problems = []
        for direction in ("z", "y") if self.model == "3d" else ("z",):
            if f"acceleration:{body}.{direction}" not in self.responses:
                problems.append(Problem(where, f"add 'acceleration:{body}.{direction}' to responses (N_MV is "
                                               "computed from its stored history)"))
        window = self.ride_window or (0.0, duration)
        if window[1] - window[0] < 5.0 - 1e-9:
            problems.append(Problem(where, f"N_MV takes the 95th percentile of 5 s rms values; the ride window "
                                           f"({window[1] - window[0]:.3g} s) holds no 5 s block (lengthen "
                                           "track.end_after_zone or ride_window; the standard uses 5 min)"))
        interval = self.solver.dt * self.display_decimation
        if interval > EN12299_MAX_INTERVAL + 1e-12:
            problems.append(Problem("output", f"the display interval {interval:g} s does not resolve EN 12299's "
                                              f"weightings up to 100 Hz; use at most {EN12299_MAX_INTERVAL:g} s"))
        return problems

    def _check_limits(self, duration: float) -> list[Problem]:
        problems = []
        for index, name in enumerate(self.ride_indices):
            where = f"ride_indices[{index}]"
            comfort = EN12299_PATTERN.match(name)
            if comfort:
                problems += self._check_en12299(where, comfort.group(1), duration)
                continue
            match = RIDE_INDEX_PATTERN.match(name)
            if not match:
                problems.append(Problem(where, f"{name!r} is not a ride index such as 'sperling:car1.body.z' (vertical), "
                                               "'sperling:car1.body.y' (lateral, 3D) or 'en12299:car1.body' "
                                               "(EN 12299 mean comfort N_MV)"))
                continue
            if match.group(2) == "y" and self.model != "3d":
                problems.append(Problem(where, "the lateral index needs model: '3d'"))
                continue
            if f"acceleration:{match.group(1)}" not in self.responses:
                problems.append(Problem(where, f"add 'acceleration:{match.group(1)}' to responses (the index is "
                                               "computed from its stored history)"))
        if len(set(self.ride_indices)) != len(self.ride_indices):
            problems.append(Problem("ride_indices", "an index is listed twice"))
        if self.ride_indices:
            interval = self.solver.dt * self.display_decimation
            if interval > 1 / 80 + 1e-12:
                problems.append(Problem("output", f"the display interval {interval:g} s does not resolve Sperling's "
                                                  "band up to 40 Hz; use an interval of at most 0.0125 s"))
            window = self.ride_window
            if window is not None and not 0 <= window[0] < window[1] <= duration:
                problems.append(Problem("ride_window", f"({window[0]}, {window[1]}) s must satisfy 0 ≤ t_start < t_end "
                                                       f"≤ {duration:.4g} s (the run)"))
        elif self.ride_window is not None:
            problems.append(Problem("ride_window", "is only used with ride_indices"))
        for name, given in self.limits.items():
            where = f"limits.{name}"
            limit = given if isinstance(given, LimitSpec) else LimitSpec(value=given)
            if name.startswith(("sperling:", "en12299:")):
                if name not in self.ride_indices:
                    problems.append(Problem(where, f"list {name!r} in ride_indices"))
                kind = name.partition(":")[0]
            elif name in LIMIT_VARIABLES:
                if not any(parse_response(r)[0] == name for r in self.responses):
                    problems.append(Problem(where, f"no response is a {name}; add one, e.g. '{name}:car1.wheelset1"
                                                   f"{'.left' if self.model == '3d' else ''}'"))
                kind = name
            elif name in self.responses or self.zone_of(name) is not None:
                kind = parse_response(name)[0]
            else:
                problems.append(Problem(where, "is neither one of the responses (or zone selectors), a per-wheel variable "
                                               f"({', '.join(LIMIT_VARIABLES)}) nor a ride index"))
                continue
            side = limit.side or DEFAULT_LIMIT_SIDE[kind]
            if not np.isfinite(limit.value):
                problems.append(Problem(where, "the limit must be finite"))
            elif side == "both" and not limit.value > 0:
                problems.append(Problem(where, f"a limit of |value| must be > 0 (got {limit.value})"))
        if self.limits and self.analysis == "sensitivity":
            problems.append(Problem("limits", "exceedance needs a probabilistic (or deterministic) study, not "
                                              "sensitivity"))
        return problems

    def limit_settings(self) -> dict[str, tuple[float, str]]:
        """Each limit's (value, side), sides filled in, in name order."""
        out = {}
        for name, given in sorted(self.limits.items()):
            limit = given if isinstance(given, LimitSpec) else LimitSpec(value=given)
            kind = name.partition(":")[0] if name.startswith(("sperling:", "en12299:")) \
                else name if name in LIMIT_VARIABLES \
                else parse_response(name)[0]
            out[name] = (float(limit.value), limit.side or DEFAULT_LIMIT_SIDE[kind])
        return out

    # ------------------------------------------------------------------ derived values
    def sensitivity_settings(self) -> SensitivitySpec:
        """The sensitivity section (its defaults when a sensitivity study leaves it out)."""
        return self.sensitivity or SensitivitySpec()

    def sensitivity_parameters(self) -> RandomParameters:
        """Source of the sensitivity ranges and of N (Table 1 over the track's sections by default)."""
        return self.random_parameters or RandomParameters(n_sections=self.track.zone_sections)

    @property
    def n_points(self) -> int:
        """Number of simulations of the main point set (``points`` group)."""
        if self.analysis == "deterministic":
            return 1
        if self.analysis in ("pdem", "verification"):
            return self.design.round_sizes()[-1]   # a refining design's store holds its largest round
        if self.analysis == "mcs":
            return self.mcs.n_samples
        settings = self.sensitivity_settings()
        return len(settings.factors) * settings.n_levels

    @property
    def n_simulations(self) -> int:
        """Simulations of the whole study: its points, and for a verification also its Monte Carlo
        samples (12 points and 24 samples run 36 simulations)."""
        return self.n_points + (self.mcs.n_samples if self.analysis == "verification" and self.mcs else 0)

    @property
    def needs_full_rate(self) -> bool:
        """Whether the analysis needs full-rate series (PDEM does)."""
        return self.analysis in ("pdem", "verification")

    def extreme_responses(self) -> list[str]:
        """Requested responses whose extreme-value distribution is computed."""
        if self.pdem.extreme_value:
            return list(self.responses)
        return [name for name in self.responses if name in self.pdem.exceedance_limits]

    def pdf_times(self) -> list[float]:
        """Times of the Monte Carlo PDF estimates (s)."""
        if self.pdem.pdf_times:
            return sorted(set(self.pdem.pdf_times))
        t_in, t_out = self.zone_passage()
        return [t_in + f * (t_out - t_in) for f in (0.25, 0.5, 0.75)]

    def analysis_window(self) -> tuple[float, float]:
        """Window of the extreme values and of the comparison, s."""
        if self.pdem.window is not None:
            return tuple(self.pdem.window)
        t_in, t_out = self.zone_passage()
        return t_in, min(t_out, self.run_duration())

    @property
    def speed(self) -> float:
        """Speed, m/s."""
        return self.speed_kmh / 3.6

    def _simulation_dict(self, record: list[str] | None, decimation: int) -> dict[str, Any]:
        output: dict[str, Any] = {"decimation": decimation}
        if record is not None:
            output["record"] = record
        return {
            "model": self.model,
            "train": self.train.model_dump(exclude_none=True),
            "speed_kmh": self.speed_kmh,
            "track": self.track.model_dump(exclude_none=True),
            "irregularity": self.irregularity.model_dump(exclude_none=True),
            "contact": self.contact.model_dump(exclude_none=True),
            "solver": self.solver.model_dump(exclude_none=True),
            "output": output,
        }

    @property
    def display_decimation(self) -> int:
        """Steps between stored display samples (the core's rule, :func:`tbtss_core.spec.output_decimation`)."""
        return output_decimation(self.output, self.solver)

    def recorded_dofs(self) -> list[str]:
        """The DOFs (as requested) named by the responses, in first-mention order."""
        dofs: list[str] = []
        for name in self.responses:
            variable, target = parse_response(name)
            if variable not in WHEEL_VARIABLES and target not in dofs:
                dofs.append(target)
        return dofs

    def recorded_wheels(self) -> list[str]:
        """The wheels named by per-wheel responses (:data:`WHEEL_VARIABLES`), in first-mention order."""
        wheels: list[str] = []
        for name in self.responses:
            variable, target = parse_response(name)
            if variable in WHEEL_VARIABLES and target not in wheels:
                wheels.append(target)
        return wheels

    def variables(self) -> list[str]:
        """The variables the responses name, in the contract's order."""
        named = {parse_response(name)[0] for name in self.responses}
        return [v for v in VARIABLES if v in named]

    def simulation_spec(self, *, full_rate: bool | None = None) -> SimulationSpec:
        """The SimulationSpec every point runs (fields aside).

        Parameters
        ----------
        full_rate : bool, optional
            Record every step (decimation 1); default: when the analysis needs it.
        """
        full = self.needs_full_rate if full_rate is None else full_rate
        record = self.recorded_dofs()
        decimation = 1 if full else self.display_decimation
        spec = random_inputs.with_common_duration(self, self._simulation_dict(record=record or None,
                                                                             decimation=decimation))
        if not record:
            # Nothing but wheel forces asked for: record one cheap DOF rather than the default set.
            spec["output"]["record"] = ["car1.body.z"] if self.train.moving_loads is None else ["rail.z@x=0"]
        return SimulationSpec.model_validate(spec)

    def base_simulation(self) -> SimulationSpec:
        """The simulation every point shares (the responses' DOFs aside), validated once."""
        if self._simulation is None:
            self._simulation = self._variant_of_simulation().model_validate(
                random_inputs.with_common_duration(self, self._simulation_dict(record=None, decimation=1)))
        return self._simulation

    def zone_passage(self) -> tuple[float, float]:
        """(t_in, t_out), s: the first wheel enters the random zone, the last wheel leaves it (the core's)."""
        return self.base_simulation().zone_passage()

    def run_duration(self) -> float:
        """Simulated time of one point, s: the core's ``SimulationSpec.duration`` (n_steps · dt)."""
        return self.base_simulation().duration

    @property
    def n_steps(self) -> int:
        """Time steps of one point (the core's ``SimulationSpec.n_steps``)."""
        return self.base_simulation().n_steps

    # ------------------------------------------------------------------ identity
    def canonical_json(self) -> str:
        """The spec with every default filled in, as compact JSON with sorted keys (``responses``
        as written: a zone selector stays one entry)."""
        data = self.model_dump(mode="json")
        data["responses"] = self.written_responses
        return json.dumps(data, sort_keys=True, separators=(",", ":"), allow_nan=False)

    def spec_hash(self) -> str:
        """SHA-256 of :meth:`canonical_json` (hex)."""
        return hashlib.sha256(self.canonical_json().encode()).hexdigest()

    def seeds(self) -> dict[str, int]:
        """Every seed of the study by role."""
        seeds = {"irregularity_seed": self.irregularity.seed}
        if self.design is not None:
            seeds["design_seed"] = self.design.seed
        if self.mcs is not None:
            seeds["mcs_seed"] = self.mcs.seed
        return seeds


class VerticalStudySpec(StudySpec):
    """A study of the vertical model (``model: 'vertical'``, the default)."""

    model: Literal["vertical"] = _reused("model", VerticalSimulationSpec)  # type: ignore[assignment]


class Study3DSpec(StudySpec):
    """A study of the 3D model (``model: '3d'``)."""

    model: Literal["3d"] = _reused("model", Simulation3DSpec)  # type: ignore[assignment]
    train: Train3DSpec = _reused("train", Simulation3DSpec)  # type: ignore[assignment]
    track: Track3DSpec = _reused("track", Simulation3DSpec)  # type: ignore[assignment]
    contact: Contact3DSpec = _reused("contact", Simulation3DSpec)  # type: ignore[assignment]


StudySpec._variants = {"vertical": VerticalStudySpec, "3d": Study3DSpec}


#: The sections of a study spec that are the simulation's (a sweep's field is in one of them).
SIMULATION_SECTIONS = ("speed_kmh", "train", "track", "irregularity", "contact", "solver")


def sweep_field_parts(field: str) -> list[str | int]:
    """The parts of a sweep's field path (``track.pad_stiffness`` → ``['track', 'pad_stiffness']``).

    Raises
    ------
    ValueError
        If the path is malformed or not in a section of the simulation spec.
    """
    from tbtss_core.probability.spec_inputs import parse_path

    parts = parse_path(field)
    if "*" in parts:
        raise ValueError(f"{field!r}: a sweep sets one field, not [*]")
    if parts[0] not in SIMULATION_SECTIONS:
        raise ValueError(f"{field!r} is not a field of the simulation spec (it starts with one of "
                         f"{', '.join(SIMULATION_SECTIONS)})")
    return parts


def sweep_field_units(field: str, values: list | None = None) -> str:
    """Unit of a swept field: as the field's name or documentation says (``speed_kmh``: km/h; SI otherwise);
    ``1`` for a string-valued field (``values`` of strings)."""
    if values and isinstance(values[0], str):
        return "1"
    from tbtss_core.probability.spec_inputs import input_units

    try:
        return input_units(field)
    except ValueError:
        return "1" if field.split(".")[-1] in ("zone_sections", "n_components", "seed") else "SI"


def _is_number(value: Any) -> bool:
    return isinstance(value, int | float) and not isinstance(value, bool)


def _without_fields_of_the_other_model(data: dict) -> dict:
    """A stored spec written before the sections were split by model: the fields its model never
    read (e.g. a vertical study's 3D contact defaults) dropped, as the run ignored them."""
    model = data.get("model", "vertical")
    if model not in ("vertical", "3d"):
        return data
    data = dict(data)
    for section, classes in SECTIONS_BY_MODEL.items():
        known = classes[1 if model == "3d" else 0].model_fields
        value = data.get(section)
        if isinstance(value, dict):
            value = {key: item for key, item in value.items() if key in known}
            if section == "train" and isinstance(value.get("cars"), list):
                car_fields = (Train3DSpec if model == "3d" else TrainSpec)._car_type.model_fields
                value["cars"] = [{key: item for key, item in car.items() if key in car_fields}
                                 if isinstance(car, dict) else car for car in value["cars"]]
            data[section] = value
    return data


def _path(loc: tuple) -> str:
    out = ""
    for part in loc:
        if isinstance(part, int):
            out += f"[{part}]"
        else:
            out += ("." if out else "") + str(part)
    return out


def _message(error: dict) -> str:
    message = error["msg"]
    for prefix in ("Value error, ", "Assertion failed, "):
        if message.startswith(prefix):
            message = message[len(prefix):]
    return message


def problems_of(error: ValidationError) -> list[Problem]:
    """Every located problem of a pydantic ValidationError of a StudySpec."""
    problems: list[Problem] = []
    for item in error.errors():
        nested = item.get("ctx", {}).get("error")
        if isinstance(nested, _CrossFieldProblems):
            problems += nested.problems
        else:
            problems.append(Problem(_path(item["loc"]), _message(item)))
    return problems


def validate_spec(data: Any, *, stored: bool = False) -> StudySpec:
    """Validate a spec given as a dict (or a StudySpec).

    Parameters
    ----------
    stored : bool
        The spec is one a study folder holds (its canonical JSON, maybe written by an older
        version): fields its model never read are dropped instead of refused, and the mean of a
        random type is not checked against the track's value (the study ran with both as stored).

    Raises
    ------
    SpecError
        With every problem found and its field path.
    """
    if isinstance(data, StudySpec):
        return data
    if not isinstance(data, dict):
        raise SpecError([Problem("", f"a spec is a mapping of fields, not {type(data).__name__}")])
    if stored:
        data = _without_fields_of_the_other_model(data)
    try:
        return StudySpec.model_validate(data, context={"stored": stored})
    except ValidationError as error:
        raise SpecError(problems_of(error)) from None


def parse_spec_text(text: str, *, source: str = "spec") -> dict:
    """Parse JSON or YAML text into a dict (JSON is YAML, but JSON errors read better as JSON)."""
    stripped = text.lstrip()
    try:
        if stripped.startswith("{"):
            data = json.loads(text)
        else:
            data = yaml.safe_load(text)
    except (json.JSONDecodeError, yaml.YAMLError) as error:
        raise SpecError([Problem("", f"{source} is not valid JSON or YAML: {error}")]) from None
    except RecursionError:
        raise SpecError([Problem("", f"{source} is nested too deeply")]) from None
    except ValueError as error:  # e.g. an integer of more than 4,300 digits (sys.get_int_max_str_digits)
        raise SpecError([Problem("", f"{source} holds a value that cannot be read: {str(error)[:200]}")]) from None
    if not isinstance(data, dict):
        raise SpecError([Problem("", f"{source} does not hold a mapping of fields")])
    return data


def load_spec(source: str | Path) -> StudySpec:
    """Read and validate a spec file (JSON or YAML).

    Raises
    ------
    SpecError
        If the file cannot be read or parsed, or does not validate.
    """
    path = Path(source)
    try:
        text = path.read_text(encoding="utf-8")
    except OSError as error:
        raise SpecError([Problem("", f"cannot read {path}: {error.strerror or error}")]) from None
    return validate_spec(parse_spec_text(text, source=str(path)))
