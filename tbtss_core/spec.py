"""Specification of one deterministic simulation (pydantic v2, validated once at the edge).

Everything is SI except ``speed_kmh``. The track coordinate ``x`` is measured from the start of
the random zone, in the direction of travel. Track values are per rail seat for the rail and the
pad, and per sleeper (shared by both rails) for the sleeper and everything under it; the
half-track model halves the per-sleeper values internally (``docs/model.md``).

A spec is a *discriminated union* on ``model``: :class:`VerticalSimulationSpec` (``model:
'vertical'``, the default) or :class:`Simulation3DSpec` (``model: '3d'``). ``SimulationSpec(...)``
and ``SimulationSpec.model_validate(...)`` return the variant the data names. Each variant has
only the fields its model reads: a 3D-only field in a vertical spec (``contact.conicity``,
``track.pad_lateral_stiffness``, a car's ``body_roll_inertia``…) and a vertical-only one in a 3D
spec (``train.moving_loads``, ``track.rail_model: lumped``) are validation errors at that field.

Every number is finite and inside a physical range stated on its field (:class:`Range`;
``docs/pipeline.md`` lists them): a stiffness of 1 N/m or 1e15 N/m is refused at the edge instead
of failing the static equilibrium later.
"""

from __future__ import annotations

import json
import math
import re
import typing
from dataclasses import dataclass
from typing import Annotated, Any, ClassVar, Literal

from pydantic import (
    BaseModel,
    ConfigDict,
    Field,
    GetCoreSchemaHandler,
    TypeAdapter,
    ValidationError,
    field_validator,
    model_validator,
)
from pydantic_core import InitErrorDetails, PydanticCustomError, core_schema

from tbtss_core.model.irregularity import COMPONENTS, Component, IrregularitySpec
from tbtss_core.model.vehicle import wheel_span
from tbtss_core.names import (  # noqa: F401  (re-exported: the core's DOF grammar, tbtss_core.names)
    TRACK_DOF_PATTERN,
    TRACK_DOF_PATTERN_3D,
    VEHICLE_DOF_PATTERN,
    VEHICLE_DOF_PATTERN_3D,
    ModelName,
    check_any_dof_name,
    check_dof_name,
    dof_car,
    track_dof_parts,
)
from tbtss_core.presets import CONTACT_3D_DEFAULTS, FORMATION_LETTERS, TRACK_DEFAULTS, VEHICLE_PRESETS

#: Every spec model: unknown fields refused, every float finite.
STRICT_CONFIG = ConfigDict(extra="forbid", allow_inf_nan=False)
_STRICT = STRICT_CONFIG

FORMATION_PATTERN = re.compile(r"^(?:\d{0,3}[MT])+\Z")
#: Cars a formation may hold (the longest trains in service have 16–20 cars).
MAX_CARS = 32
#: Bounds of every seed (numpy's SeedSequence takes any int, but a seed is a 32-bit value everywhere else).
MAX_SEED = 2**32 - 1


# --------------------------------------------------------------------------- physical ranges
@dataclass(frozen=True)
class Range:
    """A float field's physical range ``[lo, hi]`` in ``unit`` (SI): finite and inside it, or a
    validation error that states the range. Used as ``Annotated[float, Range(1e6, 1e10, "N/m")]``;
    the JSON schema carries the bounds as ``minimum``/``maximum``."""

    lo: float
    hi: float
    unit: str

    def __get_pydantic_core_schema__(self, source: Any, handler: GetCoreSchemaHandler) -> core_schema.CoreSchema:
        inner = core_schema.float_schema(ge=self.lo, le=self.hi, allow_inf_nan=False)
        return core_schema.no_info_wrap_validator_function(self._check, inner)

    def _check(self, value: Any, handler: core_schema.ValidatorFunctionWrapHandler) -> float:
        try:
            return handler(value)
        except ValidationError as error:
            if error.errors()[0]["type"] not in ("greater_than_equal", "less_than_equal"):
                raise
            raise PydanticCustomError("out_of_range", "{message}", {"message": self.message(float(value))}) from None

    def message(self, value: float) -> str:
        """Why ``value`` is refused."""
        unit = "" if self.unit == "1" else f" {self.unit}"
        return f"{value:g}{unit} is outside the physical range [{self.lo:g}, {self.hi:g}]{unit}"

    def __str__(self) -> str:
        unit = "" if self.unit == "1" else f" {self.unit}"
        return f"[{self.lo:g}, {self.hi:g}]{unit}"


def field_range(model: type[BaseModel], name: str) -> Range | None:
    """The physical range stated on a field of a spec model (None if it states none)."""
    field = model.model_fields.get(name)
    if field is None:
        return None
    candidates: list[Any] = list(field.metadata)
    for arg in typing.get_args(field.annotation):  # ``Annotated[float, Range(...)] | None``
        candidates += list(getattr(arg, "__metadata__", ()))
    return next((item for item in candidates if isinstance(item, Range)), None)


# Ranges shared by many fields (SI; docs/pipeline.md §ranges gives the reasons).
_MASS_CAR = Range(1e3, 2e5, "kg")
_INERTIA_BODY = Range(1e3, 1e8, "kg·m²")
_INERTIA_SMALL = Range(10.0, 1e5, "kg·m²")
_K_PRIMARY = Range(1e4, 1e9, "N/m")
_K_SECONDARY = Range(1e3, 1e8, "N/m")
_C_SUSPENSION = Range(0.0, 1e7, "N·s/m")
_HALF_SPAN = Range(0.1, 3.0, "m")
_HEIGHT = Range(-3.0, 3.0, "m")
_C_TRACK = Range(0.0, 1e8, "N·s/m")
_K_SUPPORT = Range(1e5, 1e15, "N/m")  # subgrade, ground: 1e12–1e15 N/m stands for a rigid support
#: Ballast: at 1e14 (3D) and 1e15 N/m (vertical) the static equilibrium stalls at a residual of 2e-10–8e-10 of
#: the wheel load (measured); 1e13 N/m converges in both models.
_K_BALLAST = Range(1e5, 1e13, "N/m")
_MASS_BLOCK = Range(1.0, 1e5, "kg")
_HEIGHT_SECTION = Range(0.0, 0.5, "m")
_LENGTH_RUN = Range(0.0, 1e4, "m")
_LENGTH_TRACK = Range(1.0, 2e5, "m")

PadStiffness = Annotated[float, Range(1e6, 1e10, "N/m")]


class _SectionOfOneModel(BaseModel):
    """A spec section with a vertical and a 3D variant: the vertical variant refuses the 3D-only
    fields by name (instead of pydantic's bare 'extra inputs are not permitted')."""

    model_config = _STRICT
    #: Fields of the section's 3D variant the vertical model does not read (set below the classes).
    _three_d_only: ClassVar[frozenset[str]] = frozenset()

    @model_validator(mode="before")
    @classmethod
    def _no_fields_of_the_other_model(cls, data: Any) -> Any:
        three_d_only = cls._three_d_only
        if isinstance(data, dict) and three_d_only:
            unused = [name for name in data if name in three_d_only]
            if unused:
                raise located_errors(cls.__name__, [((name,), f"{name!r} is a field of the 3d model; the vertical "
                                                              "model does not use it (set model: '3d' or remove it)")
                                                    for name in unused], data)
        return data


def located_errors(title: str, problems: list[tuple[tuple[str | int, ...], str]], data: Any = None) -> ValidationError:
    """A ValidationError with one error per (field path, message): raised inside a validator, its
    paths nest under the field being validated (so a cross-field check names the field it faults)."""
    return ValidationError.from_exception_data(title, [
        InitErrorDetails(type=PydanticCustomError("spec_conflict", "{message}", {"message": message}), loc=loc,
                         input=data) for loc, message in problems])


# --------------------------------------------------------------------------- train
class CarSpec(_SectionOfOneModel):
    """One car of the vertical model: a preset and optional overrides of any of its values (SI, whole car)."""

    preset: Literal["crh3-motor", "crh3-trailer"] = Field(..., description="Vehicle preset (parameters.md §2.5).")
    body_mass: Annotated[float, _MASS_CAR] | None = Field(None, description="Car body mass, kg.")
    body_pitch_inertia: Annotated[float, _INERTIA_BODY] | None = Field(None, description="Car body pitch inertia, kg·m².")
    bogie_mass: Annotated[float, Range(100.0, 3e4, "kg")] | None = Field(None, description="Bogie frame mass, kg.")
    bogie_pitch_inertia: Annotated[float, _INERTIA_SMALL] | None = Field(None, description="Bogie pitch inertia, kg·m².")
    wheelset_mass: Annotated[float, Range(100.0, 1e4, "kg")] | None = Field(None, description="Wheelset mass, kg.")
    primary_stiffness: Annotated[float, _K_PRIMARY] | None = Field(
        None, description="Primary vertical stiffness per axle box, N/m.")
    primary_damping: Annotated[float, _C_SUSPENSION] | None = Field(
        None, description="Primary vertical damping per axle box, N·s/m.")
    secondary_stiffness: Annotated[float, _K_SECONDARY] | None = Field(
        None, description="Secondary vertical stiffness per air spring, N/m.")
    secondary_damping: Annotated[float, _C_SUSPENSION] | None = Field(
        None, description="Secondary vertical damping per air spring, N·s/m.")
    bogie_half_distance: Annotated[float, Range(0.5, 50.0, "m")] | None = Field(
        None, description="Half the bogie centre distance l_c, m.")
    wheelbase_half: Annotated[float, Range(0.3, 5.0, "m")] | None = Field(None, description="Half the bogie wheelbase l_t, m.")
    car_length: Annotated[float, Range(2.0, 100.0, "m")] | None = Field(
        None, description="Distance from this car's first axle to the next car's first axle, m.")
    wheel_radius: Annotated[float, Range(0.2, 1.0, "m")] | None = Field(
        None, description="Wheel rolling radius, m (sets the Hertz constant).")

    def values(self) -> dict[str, float]:
        """The preset's values (both models') with the overrides applied."""
        values = dict(VEHICLE_PRESETS[self.preset])
        fields = type(self).model_fields
        for name in values:
            # (a name the variant lacks is not looked up: pydantic's attribute miss path is slow)
            override = getattr(self, name) if name in fields else None
            if override is not None:
                values[name] = float(override)
        return values

    @model_validator(mode="after")
    def _geometry(self) -> CarSpec:
        v = self.values()
        if v["wheelbase_half"] >= v["bogie_half_distance"]:
            raise located_errors("CarSpec", [(("wheelbase_half",), "must be smaller than bogie_half_distance")])
        if v["car_length"] < 2 * (v["bogie_half_distance"] + v["wheelbase_half"]):
            raise located_errors("CarSpec", [(("car_length",), "is shorter than the car's own wheel span "
                                                               "2·(l_c + l_t)")])
        return self


class Car3DSpec(CarSpec):
    """One car of the 3D model: the vertical values and the lateral, roll and yaw ones."""

    body_roll_inertia: Annotated[float, _INERTIA_BODY] | None = Field(None, description="3D: car body roll inertia, kg·m².")
    body_yaw_inertia: Annotated[float, _INERTIA_BODY] | None = Field(None, description="3D: car body yaw inertia, kg·m².")
    bogie_roll_inertia: Annotated[float, _INERTIA_SMALL] | None = Field(None, description="3D: bogie roll inertia, kg·m².")
    bogie_yaw_inertia: Annotated[float, _INERTIA_SMALL] | None = Field(None, description="3D: bogie yaw inertia, kg·m².")
    wheelset_roll_inertia: Annotated[float, _INERTIA_SMALL] | None = Field(
        None, description="3D: wheelset roll inertia, kg·m².")
    wheelset_yaw_inertia: Annotated[float, _INERTIA_SMALL] | None = Field(
        None, description="3D: wheelset yaw inertia, kg·m².")
    primary_lateral_stiffness: Annotated[float, _K_PRIMARY] | None = Field(
        None, description="3D: primary lateral stiffness per axle box, N/m.")
    primary_longitudinal_stiffness: Annotated[float, _K_PRIMARY] | None = Field(
        None, description="3D: primary longitudinal stiffness per axle box, N/m.")
    primary_lateral_damping: Annotated[float, _C_SUSPENSION] | None = Field(
        None, description="3D: primary lateral damping per axle box, N·s/m.")
    primary_longitudinal_damping: Annotated[float, _C_SUSPENSION] | None = Field(
        None, description="3D: primary longitudinal damping per axle box, N·s/m.")
    secondary_lateral_stiffness: Annotated[float, _K_SECONDARY] | None = Field(
        None, description="3D: secondary lateral stiffness per air spring, N/m.")
    secondary_longitudinal_stiffness: Annotated[float, _K_SECONDARY] | None = Field(
        None, description="3D: secondary longitudinal stiffness per air spring, N/m.")
    secondary_lateral_damping: Annotated[float, _C_SUSPENSION] | None = Field(
        None, description="3D: secondary lateral damper per bogie side, N·s/m.")
    anti_yaw_damping: Annotated[float, Range(0.0, 1e8, "N·s/m")] | None = Field(
        None, description="3D: anti-yaw (longitudinal) damper, one each side of a bogie, N·s/m.")
    primary_half_span: Annotated[float, _HALF_SPAN] | None = Field(
        None, description="3D: half the lateral span of the axle boxes b1, m.")
    secondary_half_span: Annotated[float, _HALF_SPAN] | None = Field(
        None, description="3D: half the lateral span of the air springs b2, m.")
    anti_yaw_half_span: Annotated[float, _HALF_SPAN] | None = Field(
        None, description="3D: half the lateral span of the anti-yaw dampers, m.")
    contact_half_span: Annotated[float, _HALF_SPAN] | None = Field(
        None, description="3D: half the distance between the wheels' rolling circles b0, m.")
    body_cg_above_secondary: Annotated[float, _HEIGHT] | None = Field(
        None, description="3D: height of the car body CG above the secondary suspension H_cb, m.")
    secondary_above_bogie_cg: Annotated[float, _HEIGHT] | None = Field(
        None, description="3D: height of the secondary suspension above the bogie CG H_bt, m.")
    bogie_cg_above_axle: Annotated[float, _HEIGHT] | None = Field(
        None, description="3D: height of the bogie CG above the axle H_tw, m (negative: below).")


class MovingLoadSpec(BaseModel):
    """A constant vertical force moving with the train (no vehicle, no contact law)."""

    model_config = _STRICT

    force: Annotated[float, Range(1.0, 1e7, "N")] = Field(..., description="Downward force on the rail, N.")
    offset: Annotated[float, Range(0.0, 1e3, "m")] = Field(0.0, description="Distance behind the first load, m.")
    ramp_length: Annotated[float, _LENGTH_RUN] = Field(
        0.0, description="The force grows from zero (cosine taper) over this distance travelled, m; 0 applies it "
        "at once (the run starts from its static equilibrium).")


class TrainSpec(_SectionOfOneModel):
    """The train of the vertical model: a formation shorthand, an explicit list of cars, or constant moving loads."""

    _car_type: ClassVar[type[CarSpec]] = CarSpec

    formation: str | None = Field(
        None, max_length=200, description="Shorthand, e.g. '1M1T' (1 motor + 1 trailer), '4M4T', 'MTTMMTTM' "
        f"(M = crh3-motor, T = crh3-trailer), cars in running order; at most {MAX_CARS} cars.")
    cars: list[CarSpec] | None = Field(None, min_length=1, max_length=MAX_CARS,
                                       description="Cars in running order (first = front).")
    moving_loads: list[MovingLoadSpec] | None = Field(
        None, min_length=1, max_length=64, description="Constant moving forces instead of a train (validation runs).")

    @model_validator(mode="before")
    @classmethod
    def _shorthand(cls, data: Any) -> Any:
        if isinstance(data, str):
            return {"formation": data}
        return data

    @field_validator("formation")
    @classmethod
    def _formation(cls, value: str | None) -> str | None:
        if value is None:
            return None
        if not FORMATION_PATTERN.match(value):
            raise ValueError(f"formation {value!r} is not a sequence of counts and letters M/T such as '1M1T'")
        n_cars = sum(int(count or 1) for count, _ in re.findall(r"(\d*)([MT])", value))
        if not 1 <= n_cars <= MAX_CARS:
            raise ValueError(f"formation {value!r} has {n_cars} cars; give 1 to {MAX_CARS}")
        return value

    @model_validator(mode="after")
    def _one_kind(self) -> TrainSpec:
        given = [name for name in ("formation", "cars", "moving_loads") if getattr(self, name) is not None]
        if len(given) != 1:
            raise ValueError(f"give exactly one of formation, cars, moving_loads (got {given or 'none'})")
        return self

    def car_list(self) -> list[CarSpec]:
        """The cars in running order (empty for moving loads)."""
        if self.cars is not None:
            return list(self.cars)
        if self.formation is not None:
            cars: list[CarSpec] = []
            for count, letter in re.findall(r"(\d*)([MT])", self.formation):
                cars.extend(self._car_type(preset=FORMATION_LETTERS[letter]) for _ in range(int(count or 1)))
            return cars
        return []

    def wheel_span(self) -> float:
        """Distance from the first to the last wheel (or load), m."""
        if self.moving_loads is not None:
            return max(load.offset for load in self.moving_loads)
        return wheel_span([car.values() for car in self.car_list()])


class Train3DSpec(TrainSpec):
    """The train of the 3D model: a formation or a list of cars (no moving loads)."""

    _car_type: ClassVar[type[CarSpec]] = Car3DSpec

    cars: list[Car3DSpec] | None = Field(None, min_length=1, max_length=MAX_CARS,  # type: ignore[assignment]
                                         description="Cars in running order (first = front).")

    @field_validator("moving_loads")
    @classmethod
    def _no_moving_loads(cls, value: list[MovingLoadSpec] | None) -> None:
        if value is not None:
            raise ValueError("the 3d model runs a train of cars; constant moving loads are a check of the vertical "
                             "model (set model: 'vertical')")
        return None


# --------------------------------------------------------------------------- track
def _default(name: str) -> float:
    return TRACK_DEFAULTS[name]


class TrackSpec(_SectionOfOneModel):
    """Track and subgrade of the vertical model. Per rail seat: rail and pad. Per sleeper (both rails): the rest."""

    rail_model: Literal["half-track", "lumped"] = Field(
        "half-track", description="'half-track': one rail of a symmetric track, half of each car; "
        "'lumped': both rails in one beam, the whole car (vertical model only).")
    sleeper_spacing: Annotated[float, Range(0.05, 2.0, "m")] = Field(
        _default("sleeper_spacing"), description="Sleeper spacing = block length L_x, m.")
    rail_elements_per_bay: int = Field(2, ge=2, le=16, description="Euler–Bernoulli rail elements per sleeper bay.")
    rail_youngs_modulus: Annotated[float, Range(1e9, 1e12, "Pa")] = Field(
        _default("rail_youngs_modulus"), description="Rail E, Pa.")
    rail_second_moment: Annotated[float, Range(1e-8, 1e-2, "m⁴")] = Field(
        _default("rail_second_moment"), description="Rail I (vertical bending), m⁴.")
    rail_mass_per_length: Annotated[float, Range(1.0, 2e3, "kg/m")] = Field(
        _default("rail_mass_per_length"), description="Rail mass, kg/m.")
    rail_damping: Annotated[float, Range(0.0, 1e-2, "s")] = Field(
        0.0, description="Stiffness-proportional (Rayleigh) damping of the rail beam, s.")
    pad_stiffness: PadStiffness = Field(_default("pad_stiffness"), description="k_pc per rail seat, N/m.")
    pad_damping: Annotated[float, Range(0.0, 1e7, "N·s/m")] = Field(
        _default("pad_damping"), description="c_pc per rail seat, N·s/m.")
    sleeper_mass: Annotated[float, Range(1.0, 1e4, "kg")] = Field(
        _default("sleeper_mass"), description="Mass of a whole sleeper, kg.")
    ballast_stiffness: Annotated[float, _K_BALLAST] = Field(
        _default("ballast_stiffness"), description="k_b per sleeper, N/m.")
    ballast_damping: Annotated[float, _C_TRACK] = Field(_default("ballast_damping"), description="c_b per sleeper, N·s/m.")
    ballast_mass: Annotated[float, _MASS_BLOCK] = Field(
        _default("ballast_mass"), description="Ballast block mass per sleeper, kg.")
    ballast_shear: bool = Field(True, description="Shear spring-dampers between neighbouring ballast blocks.")
    ballast_shear_stiffness: Annotated[float, Range(0.0, 1e12, "N/m")] = Field(
        _default("ballast_shear_stiffness"), description="k_w per sleeper, N/m.")
    ballast_shear_damping: Annotated[float, _C_TRACK] = Field(
        _default("ballast_shear_damping"), description="c_w per sleeper, N·s/m.")
    subgrade_block: bool = Field(
        True, description="Subgrade mass block under the ballast on the foundation (k_g, c_g); off gives Zhai's "
        "classic model (ballast block on k_s, c_s to the ground).")
    subgrade_stiffness: Annotated[float, _K_SUPPORT] = Field(
        _default("subgrade_stiffness"), description="k_s per sleeper, N/m.")
    subgrade_damping: Annotated[float, _C_TRACK] = Field(
        _default("subgrade_damping"), description="c_s per sleeper, N·s/m.")
    subgrade_mass: Annotated[float, _MASS_BLOCK] = Field(
        _default("subgrade_mass"), description="Subgrade block mass per sleeper, kg.")
    foundation_stiffness: Annotated[float, _K_SUPPORT] = Field(
        _default("foundation_stiffness"), description="k_g per sleeper, N/m.")
    foundation_damping: Annotated[float, Range(0.0, 1e10, "N·s/m")] = Field(
        _default("foundation_damping"), description="c_g per sleeper, N·s/m.")
    zone_sections: int = Field(4, ge=1, le=1000, description="Number of random sections N.")
    section_length: Annotated[float, Range(0.5, 1e3, "m")] = Field(15.0, description="Length of a random section, m.")
    start_before_zone: Annotated[float, _LENGTH_RUN] = Field(
        30.0, description="Front wheel's distance before the zone at t = 0, m.")
    end_after_zone: Annotated[float, _LENGTH_RUN] = Field(
        10.0, description="The run ends when the last wheel is this far past the zone, m.")
    end_buffer: Annotated[float, Range(0.0, 1e3, "m")] = Field(
        30.0, description="Track beyond the outermost wheel positions of the run, at each end, m; it holds the "
        "absorbing layer.")
    absorbing_damping: Annotated[float, Range(0.0, 1e8, "N·s/m²")] = Field(
        4.0e5, description="Dashpot to ground per metre of rail (and per ballast block, scaled) at the very "
        "ends, N·s/m²; it grows quadratically from zero over end_buffer.")
    run_in: Annotated[float, _LENGTH_TRACK] | None = Field(
        None, description="Modelled track before the zone, m (default: start_before_zone + wheel span + end_buffer).")
    run_out: Annotated[float, _LENGTH_TRACK] | None = Field(
        None, description="Modelled track after the zone, m (default: end_after_zone + wheel span + end_buffer).")
    length: Annotated[float, _LENGTH_TRACK] | None = Field(
        None, description="Total modelled length, m; if given, run_out is what is left after run_in and the zone.")
    irregularity_taper_length: Annotated[float, _LENGTH_RUN] = Field(
        20.0, description="Irregularity is tapered in over this travel, m.")

    @property
    def zone_length(self) -> float:
        return self.zone_sections * self.section_length


class Track3DSpec(TrackSpec):
    """Track and subgrade of the 3D model: the vertical values and the lateral and torsional ones
    (docs/model.md §13). Both rails are modelled, so ``rail_model`` is 'half-track' only."""

    rail_model: Literal["half-track", "lumped"] = Field(
        "half-track", description="The 3d model has both rails: 'half-track' only ('lumped' is a vertical-model "
        "option).")
    rail_lateral_second_moment: Annotated[float, Range(1e-8, 1e-2, "m⁴")] = Field(
        _default("rail_lateral_second_moment"), description="3D: rail I for lateral bending, m⁴.")
    rail_torsion_stiffness: Annotated[float, Range(1e2, 1e8, "N·m²/rad")] = Field(
        _default("rail_torsion_stiffness"), description="3D: rail St Venant torsional stiffness GK, N·m²/rad.")
    rail_polar_mass_moment: Annotated[float, Range(1e-3, 100.0, "kg·m²/m")] = Field(
        _default("rail_polar_mass_moment"), description="3D: rail roll inertia per length ρ·I0, kg·m²/m.")
    rail_head_above_axis: Annotated[float, _HEIGHT_SECTION] = Field(
        _default("rail_head_above_axis"), description="3D: height of the rail top above the rail's torsion axis, m.")
    rail_foot_below_axis: Annotated[float, _HEIGHT_SECTION] = Field(
        _default("rail_foot_below_axis"), description="3D: depth of the rail foot below the torsion axis, m.")
    rail_foot_width: Annotated[float, Range(0.01, 1.0, "m")] = Field(
        _default("rail_foot_width"), description="3D: rail foot width, m (the pad's roll stiffness is k_pc·w²/12).")
    rail_seat_half_distance: Annotated[float, Range(0.3, 1.5, "m")] = Field(
        _default("rail_seat_half_distance"), description="3D: lateral distance of each rail axis from the track centre, m.")
    pad_lateral_stiffness: Annotated[float, Range(1e5, 1e10, "N/m")] = Field(
        _default("pad_lateral_stiffness"), description="3D: fastener lateral stiffness per rail seat at the mean k_pc, "
        "N/m; it scales with the k_pc field.")
    pad_lateral_damping: Annotated[float, Range(0.0, 1e7, "N·s/m")] = Field(
        _default("pad_lateral_damping"), description="3D: fastener lateral damping per rail seat at the mean "
        "c_pc, N·s/m; it scales with the c_pc field.")
    sleeper_roll_inertia: Annotated[float, Range(1.0, 1e5, "kg·m²")] = Field(
        _default("sleeper_roll_inertia"), description="3D: sleeper roll inertia, kg·m².")
    sleeper_top_above_cg: Annotated[float, _HEIGHT_SECTION] = Field(
        _default("sleeper_top_above_cg"), description="3D: height of the rail seats above the sleeper CG, m.")
    sleeper_bottom_below_cg: Annotated[float, _HEIGHT_SECTION] = Field(
        _default("sleeper_bottom_below_cg"), description="3D: depth of the sleeper bottom below its CG, m.")
    lateral_stiffness_ratio: Annotated[float, Range(1e-3, 10.0, "1")] = Field(
        _default("lateral_stiffness_ratio"), description="3D: lateral/vertical ratio of the stiffness and damping of "
        "the ballast, subgrade and foundation layers (and of the lateral shear between neighbouring blocks: equal to "
        "the vertical shear).")

    @field_validator("rail_model")
    @classmethod
    def _both_rails(cls, value: str) -> str:
        if value != "half-track":
            raise ValueError("the 3d model has both rails; 'lumped' is a vertical-model option")
        return value


# --------------------------------------------------------------------------- solver
class SolverSpec(_SectionOfOneModel):
    """Time integration and wheel–rail contact solution."""

    dt: Annotated[float, Range(1e-7, 1e-3, "s")] = Field(1e-4, description="Time step, s.")
    scheme: Literal["newmark", "hht", "generalised-alpha"] = Field("newmark", description="Integration scheme.")
    newmark_beta: float = Field(0.25, gt=0, le=0.5, description="Newmark β (scheme 'newmark').")
    newmark_gamma: float = Field(0.5, ge=0.5, le=1.0, description="Newmark γ (scheme 'newmark').")
    hht_alpha: float = Field(-0.1, ge=-1 / 3, le=0, description="HHT α (scheme 'hht'), in [-1/3, 0].")
    rho_infinity: float = Field(0.8, ge=0, le=1, description="High-frequency spectral radius (scheme 'generalised-alpha').")
    contact_tolerance: Annotated[float, Range(1e-15, 1e-4, "1")] = Field(
        1e-10, description="Newton stops when the force update is below this fraction of the static wheel load.")
    max_contact_iterations: int = Field(30, ge=2, le=200, description="Newton iterations allowed per step.")
    duration: Annotated[float, Range(1e-6, 3600.0, "s")] | None = Field(
        None, description="Simulated time, s; default (and maximum): until the last wheel is track.end_after_zone "
        "past the zone.")
    max_force_factor: float = Field(
        10.0, gt=1, le=1000, description="Runaway contact: a wheel force above this multiple of its static load stops "
        "the run.")
    start: Literal["rest", "quasi-static"] = Field(
        "quasi-static", description="State at t = 0: the coupled static equilibrium at rest ('rest'), or with the "
        "track's static deflection moving with the train ('quasi-static', the vehicle at rest).")
    @model_validator(mode="after")
    def _stable(self) -> SolverSpec:
        if self.scheme == "newmark" and self.newmark_beta < 0.25 * (self.newmark_gamma + 0.5) ** 2 - 1e-12:
            raise located_errors("SolverSpec", [(("newmark_beta",), "must be ≥ (newmark_gamma + 1/2)²/4 for "
                                                                    "unconditional stability")])
        return self

    def coefficients(self) -> tuple[float, float, float, float]:
        """(β, γ, α_m, α_f) of the generalised-α family (Chung & Hulbert 1993).

        The balance is written at t_{n+1−α}: (1−α_m) M a_{n+1} + α_m M a_n + (1−α_f)(C v + K u)_{n+1}
        + α_f (C v + K u)_n = (1−α_f) F_{n+1} + α_f F_n. Newmark: α_m = α_f = 0; HHT with α ∈ [−1/3, 0]:
        α_m = 0, α_f = −α.
        """
        if self.scheme == "newmark":
            return self.newmark_beta, self.newmark_gamma, 0.0, 0.0
        if self.scheme == "hht":
            alpha_f = -self.hht_alpha
            return (1 + alpha_f) ** 2 / 4, 0.5 + alpha_f, 0.0, alpha_f
        rho = self.rho_infinity
        alpha_m = (2 * rho - 1) / (rho + 1)
        alpha_f = rho / (rho + 1)
        gamma = 0.5 - alpha_m + alpha_f
        return 0.25 * (1 - alpha_m + alpha_f) ** 2, gamma, alpha_m, alpha_f


class Solver3DSpec(SolverSpec):
    """The 3D model's solver: the vertical model's and the track window (``docs/model.md`` §13)."""

    track_window: bool = Field(
        False, description="3d model: integrate only the track near the train (from track_window_behind behind the last "
        "wheelset to track_window_ahead ahead of the first, and track_window_record_margin on either side of every "
        "recorded track point from the time the first wheelset is within track_window_reach of it); the rest of the "
        "track is at rest. false: the whole track every step.")
    track_window_ahead: Annotated[float, Range(2.0, 1000.0, "m")] = Field(
        30.0, description="3d track window: its reach ahead of the first wheelset, m.")
    track_window_behind: Annotated[float, Range(2.0, 1000.0, "m")] = Field(
        30.0, description="3d track window: its reach behind the last wheelset, m.")
    track_window_reach: Annotated[float, Range(0.0, 1e4, "m")] = Field(
        80.0, description="3d track window: from the time the first wheelset is this close to a recorded track point, "
        "the window holds track_window_record_margin on either side of it until the run ends (the rail waves that run "
        "ahead of the train reach it from this far), m.")
    track_window_record_margin: Annotated[float, Range(2.0, 1000.0, "m")] = Field(
        70.0, description="3d track window: track held on either side of a recorded track point it covers, m.")
    track_window_layer: Annotated[float, Range(0.0, 100.0, "m")] = Field(
        10.0, description="3d track window: length of the absorbing layer inside each of its ends, m.")
    track_window_damping: Annotated[float, Range(0.0, 1e6, "1/s")] = Field(
        2.0e4, description="3d track window: mass-proportional damping at its very ends, 1/s (growing "
        "quadratically over track_window_layer).")

    @model_validator(mode="after")
    def _window_holds_its_layers(self) -> Solver3DSpec:
        problems: list[tuple[tuple[str | int, ...], str]] = [((name,), f"must exceed track_window_layer + 6 m = {self.track_window_layer + 6:g} m (the "
                              "window's absorbing layer and its fixed end must stay clear of the wheels)")
                    for name in ("track_window_ahead", "track_window_behind", "track_window_record_margin")
                    if self.track_window and getattr(self, name) < self.track_window_layer + 6.0]
        if problems:
            raise located_errors("Solver3DSpec", problems)
        return self


# --------------------------------------------------------------------------- contact
def _contact(name: str) -> float:
    return CONTACT_3D_DEFAULTS[name]


class ContactSpec(_SectionOfOneModel):
    """Hertz normal contact (parameters.md §3.1), the vertical model's whole contact law."""

    tread: Literal["worn", "conical"] = Field("worn", description="Tread for Zhai's G: 'worn' (LM/LMA) or 'conical'.")
    hertz_constant: Annotated[float, Range(1e-9, 1e-6, "m/N^(2/3)")] | None = Field(
        None, description="G of p = (δ/G)^{3/2}, m/N^(2/3) (overrides tread).")


class Contact3DSpec(ContactSpec):
    """Hertz normal contact, the linearised wheel–rail geometry and Kalker creep (parameters.md §3.2)."""

    conicity: float = Field(_contact("conicity"), ge=0, le=1, description="3D: effective conicity λe (rolling radius "
                            "difference r_L − r_R = 2λe·y).")
    contact_angle: float = Field(_contact("contact_angle"), ge=0, le=0.5,
                                 description="3D: contact angle δ0 of a centred wheelset, rad.")
    contact_angle_parameter: float = Field(
        _contact("contact_angle_parameter"), ge=0, le=100,
        description="3D: ε of the contact angle difference δL − δR = 2ε·y/b0 (gravitational stiffness W·ε/b0).")
    rail_crown_radius: Annotated[float, Range(0.01, 10.0, "m")] = Field(
        _contact("rail_crown_radius"), description="3D: transverse radius of the rail head, m (contact ellipse).")
    wheel_transverse_radius: Annotated[float, Range(-100.0, 100.0, "m")] | None = Field(
        None, description="3D: transverse radius of the wheel tread at the contact, m, negative for a concave (worn) "
        "tread; None: a straight (conical) tread. Sets the contact ellipse with the rail crown and rolling radius.")
    youngs_modulus: Annotated[float, Range(1e10, 1e12, "Pa")] = Field(
        _contact("youngs_modulus"), description="3D: E of wheel and rail steel, Pa.")
    poisson_ratio: float = Field(_contact("poisson_ratio"), ge=0, le=0.5, description="3D: ν of wheel and rail steel.")
    creep_saturation: Literal["none", "shen-hedrick-elkins"] = Field(
        "none", description="3D: 'none' is Kalker's linear theory (Eq. 2); 'shen-hedrick-elkins' saturates the creep "
        "forces at μ·N.")
    friction_coefficient: Annotated[float, Range(1e-3, 2.0, "1")] = Field(
        _contact("friction_coefficient"), description="3D: wheel–rail friction μ (creep saturation).")
    irregularity_components: list[Component] = Field(
        list(COMPONENTS), max_length=len(COMPONENTS), description="3D: irregularity components that excite the "
        "wheels (vertical, alignment, cross_level, gauge); the vertical model always uses the vertical profile.")

    @field_validator("irregularity_components")
    @classmethod
    def _unique_components(cls, value: list[str]) -> list[str]:
        if len(set(value)) != len(value):
            raise ValueError("a component is listed twice")
        return value

    @model_validator(mode="after")
    def _ellipse(self) -> Contact3DSpec:
        radius = self.wheel_transverse_radius
        if radius is not None and radius < 0 and -radius <= self.rail_crown_radius:
            raise located_errors("Contact3DSpec", [(("wheel_transverse_radius",), (
                f"a concave tread must be flatter than the rail crown (|R_w| = {-radius:g} m ≤ rail_crown_radius = "
                f"{self.rail_crown_radius:g} m gives no contact ellipse)"))])
        if radius == 0:
            raise located_errors("Contact3DSpec", [(("wheel_transverse_radius",),
                                                    "give a non-zero radius, or None for a straight tread")])
        return self


# The 3D-only fields each vertical section refuses by name.
for _vertical, _three_d in ((CarSpec, Car3DSpec), (TrackSpec, Track3DSpec), (ContactSpec, Contact3DSpec),
                           (SolverSpec, Solver3DSpec)):
    _vertical._three_d_only = frozenset(_three_d.model_fields) - frozenset(_vertical.model_fields)
    _three_d._three_d_only = frozenset()


# --------------------------------------------------------------------------- output
class OutputSpec(BaseModel):
    """What is recorded and how often."""

    model_config = _STRICT

    record: list[Annotated[str, Field(max_length=200)]] | None = Field(
        None, max_length=1000,
        description="DOFs to record, e.g. 'rail.z@x=37.5', 'ballast.z@x=20', 'car1.body.z', 'car2.bogie1.pitch' "
        "(tbtss_core.names). A track x (m, from the zone start) selects the nearest pad or mid-bay. Default: every car "
        "body's z, the rail at the pad nearest x = 37.5 m and at the mid-bay after it, and the sleeper, ballast and "
        "subgrade under that pad.")
    decimation: int = Field(1, ge=1, le=1_000_000, description="Keep every n-th time step.")
    interval: Annotated[float, Range(1e-7, 10.0, "s")] | None = Field(
        None, description="Output interval, s (sets decimation = interval/dt).")
    energy: bool = Field(False, description="Also return the energy balance (kinetic, strain, dissipated, work).")

    @field_validator("record")
    @classmethod
    def _names(cls, names: list[str] | None) -> list[str] | None:
        if names is None:
            return None
        for name in names:
            problem = check_any_dof_name(name)
            if problem:
                raise ValueError(problem)
        if len(set(names)) != len(names):
            raise ValueError("a DOF is requested twice")
        return names


# --------------------------------------------------------------------------- the union
class _ByModel(BaseModel):
    """Base of a discriminated union on ``model``: constructing or validating the base class gives
    the variant the data names (``_variants``, filled in by the module below the classes)."""

    _variants: ClassVar[dict[str, type[BaseModel]]] = {}

    @classmethod
    def _variant(cls, data: Any) -> type:
        if "_variants" not in cls.__dict__ or not cls._variants:
            return cls
        if isinstance(data, BaseModel):
            tag = getattr(data, "model", None)
        elif isinstance(data, dict):
            tag = data.get("model", "vertical")
        else:
            return cls
        return cls._variants.get(tag, cls) if isinstance(tag, str) else cls

    def __new__(cls, *args: Any, **data: Any) -> Any:
        return super().__new__(cls._variant(data))

    @classmethod
    def model_validate(cls, obj: Any, **kwargs: Any) -> Any:  # type: ignore[override]
        target = cls._variant(obj)
        if isinstance(obj, BaseModel) and not isinstance(obj, target):
            obj = obj.model_dump(exclude_unset=True)
        return BaseModel.model_validate.__func__(target, obj, **kwargs)  # type: ignore[attr-defined]

    @classmethod
    def model_validate_json(cls, json_data: str | bytes | bytearray, **kwargs: Any) -> Any:  # type: ignore[override]
        if "_variants" not in cls.__dict__ or not cls._variants:
            return BaseModel.model_validate_json.__func__(cls, json_data, **kwargs)  # type: ignore[attr-defined]
        return cls.model_validate(json.loads(json_data), **kwargs)

    @classmethod
    def union_adapter(cls) -> TypeAdapter:
        """A pydantic TypeAdapter of the union (JSON schema with the discriminator)."""
        variants = tuple(cls._variants.values())
        union: Any = variants[0] if len(variants) == 1 else Annotated[variants[0] | variants[1],  # type: ignore[valid-type]
                                                                      Field(discriminator="model")]
        return TypeAdapter(union)

    @classmethod
    def model_json_schema(cls, *args: Any, **kwargs: Any) -> dict[str, Any]:  # type: ignore[override]
        if "_variants" not in cls.__dict__ or not cls._variants:
            return super().model_json_schema(*args, **kwargs)
        kwargs.pop("by_alias", None)
        return cls.union_adapter().json_schema(*args, **kwargs)


class SimulationSpec(_ByModel):
    """One deterministic train–track–subgrade simulation: ``VerticalSimulationSpec`` or ``Simulation3DSpec``.

    The fields here are those of the vertical model; the 3D variant narrows ``model`` and widens
    ``train``, ``track`` and ``contact`` to their 3D sections.
    """

    model_config = _STRICT

    model: Literal["vertical", "3d"] = Field(
        "vertical", description="'vertical': the vertical-plane model (one rail of a symmetric half-track, or both "
        "lumped); '3d': both rails in vertical and lateral bending and torsion, 38-DOF cars, Kalker creep.")
    train: TrainSpec = Field(..., description="The train (or moving loads).")
    speed_kmh: Annotated[float, Range(1.0, 1000.0, "km/h")] = Field(
        ..., description="Constant speed, km/h; at least 1 km/h (a slower run is a static problem, and its duration, "
        "track length / speed, grows without bound).")
    track: TrackSpec = Field(default_factory=TrackSpec)
    irregularity: IrregularitySpec = Field(default_factory=IrregularitySpec)
    contact: ContactSpec = Field(default_factory=ContactSpec)
    solver: SolverSpec = Field(default_factory=SolverSpec)
    output: OutputSpec = Field(default_factory=OutputSpec)

    @property
    def speed(self) -> float:
        """Speed, m/s."""
        return self.speed_kmh / 3.6

    @property
    def decimation(self) -> int:
        """Output decimation (from ``output.interval`` if given)."""
        return output_decimation(self.output, self.solver)

    def run_in(self) -> float:
        """Modelled track before the zone start, m."""
        if self.track.run_in is not None:
            return self.track.run_in
        return self.track.start_before_zone + self.train.wheel_span() + self.track.end_buffer

    def run_out(self) -> float:
        """Modelled track after the zone end, m."""
        if self.track.length is not None:
            return self.track.length - self.run_in() - self.track.zone_length
        if self.track.run_out is not None:
            return self.track.run_out
        return self.track.end_after_zone + self.train.wheel_span() + self.track.end_buffer

    def travel(self) -> float:
        """Distance the train runs until its last wheel is ``track.end_after_zone`` past the zone, m."""
        track = self.track
        return track.start_before_zone + track.zone_length + track.end_after_zone + self.train.wheel_span()

    @property
    def n_steps(self) -> int:
        """Time steps of the run: until the last wheel is ``end_after_zone`` past the zone, or ``solver.duration``."""
        dt = self.solver.dt
        n_steps = int(math.ceil(self.travel() / (self.speed * dt) - 1e-9))
        if self.solver.duration is not None:
            n_steps = min(n_steps, int(round(self.solver.duration / dt)))
        return n_steps

    @property
    def duration(self) -> float:
        """Simulated time of the run, s (``n_steps · dt``)."""
        return self.n_steps * self.solver.dt

    def zone_passage(self) -> tuple[float, float]:
        """(t_in, t_out), s: the first wheel enters the random zone, the last wheel leaves it."""
        track = self.track
        t_in = track.start_before_zone / self.speed
        t_out = (track.start_before_zone + track.zone_length + self.train.wheel_span()) / self.speed
        return t_in, t_out

    def wheel_count(self) -> int:
        """Wheels (or moving loads) the run resolves contact for: 4 per car, ×2 in the 3D model."""
        if self.train.moving_loads is not None:
            return len(self.train.moving_loads)
        return 4 * len(self.train.car_list()) * (2 if self.model == "3d" else 1)

    @model_validator(mode="after")
    def _consistent(self) -> SimulationSpec:
        problems = self._layout_problems() + self._record_problems() + self._irregularity_problems()
        if problems:
            raise located_errors(type(self).__name__, problems)
        return self

    def _layout_problems(self) -> list[tuple[tuple[str | int, ...], str]]:
        track, solver, output = self.track, self.solver, self.output
        problems: list[tuple[tuple[str | int, ...], str]] = []
        if output.interval is not None:
            ratio = output.interval / solver.dt
            if output.interval < solver.dt * (1 - 1e-9):
                problems.append((("solver", "dt"), f"{solver.dt:g} s is too large for the output rate: output.interval "
                                                   f"= {output.interval:g} s must be at least one time step"))
            elif abs(ratio - round(ratio)) > 1e-6 * ratio:
                problems.append((("output", "interval"), f"{output.interval:g} s is not a whole number of time steps "
                                                         f"(solver.dt = {solver.dt:g} s)"))
            if output.decimation != 1:
                problems.append((("output", "decimation"), "give output.interval or output.decimation, not both"))
        if track.length is not None and track.run_out is not None:
            problems.append((("track", "run_out"), "give track.length or track.run_out, not both"))
            return problems
        if track.length is not None and track.zone_length > track.length:
            problems.append((("track", "length"), f"the zone (track.zone_sections × track.section_length = "
                                                  f"{track.zone_length:g} m) is longer than the track (track.length "
                                                  f"= {track.length:g} m)"))
            return problems
        span = self.train.wheel_span()
        margin = 2 * track.sleeper_spacing
        need_in = track.start_before_zone + span + margin
        if self.run_in() < need_in:
            problems.append((("track", "run_in"), f"track.run_in = {self.run_in():g} m is too short: the train starts "
                                                  f"{track.start_before_zone:g} m before the zone and spans {span:g} "
                                                  f"m, so at least {need_in:g} m are needed for no wheel to leave the "
                                                  "track"))
        need_out = track.end_after_zone + span + margin
        if self.run_out() < need_out:
            where = "length" if track.length is not None else "run_out"
            problems.append((("track", where), f"track.{where}: the track after the zone is {self.run_out():g} m but "
                                               f"the train runs until its last wheel is {track.end_after_zone:g} m "
                                               f"past the zone, so at least {need_out:g} m are needed"))
        if solver.duration is not None:
            run_time = self.travel() / self.speed
            if solver.duration > run_time * (1 + 1e-9):
                problems.append((("solver", "duration"), f"solver.duration = {solver.duration:g} s is longer than the "
                                                         f"run the track is laid out for ({run_time:g} s: until the "
                                                         "last wheel is track.end_after_zone past the zone)"))
        return problems

    def _record_problems(self) -> list[tuple[tuple[str | int, ...], str]]:
        model: ModelName = self.model
        n_cars = len(self.train.car_list())
        problems: list[tuple[tuple[str | int, ...], str]] = []
        for index, name in enumerate(self.output.record or []):
            where = ("output", "record", index)
            problem = check_dof_name(name, model)
            if problem:
                problems.append((where, f"output.record: {problem}"))
                continue
            car = dof_car(name, model)
            if car is not None:
                if self.train.moving_loads is not None:
                    problems.append((where, f"output.record: {name!r} asks for a vehicle DOF but the train is moving "
                                            "loads"))
                elif not 1 <= car <= n_cars:
                    problems.append((where, f"output.record: {name!r} names a car the train does not have "
                                            f"({n_cars} cars)"))
                continue
            kind, x = track_dof_parts(name, model) or ("", math.nan)
            if kind == "subgrade" and not self.track.subgrade_block:
                problems.append((where, f"output.record: {name!r} but track.subgrade_block is off"))
            elif not -self.run_in() <= x <= self.track.zone_length + self.run_out():
                problems.append((where, f"output.record: {name!r} lies outside the modelled track "
                                        f"[{-self.run_in():g}, {self.track.zone_length + self.run_out():g}] m"))
        return problems

    def _irregularity_problems(self) -> list[tuple[tuple[str | int, ...], str]]:
        if self.model == "3d":
            return []
        # The vertical model reads the vertical profile only: the measured lateral components would be ignored.
        return [(("irregularity", name), f"{name!r} is an irregularity component of the 3d model; the vertical model "
                                         "does not use it (set model: '3d' or remove it)")
                for name in ("measured_cross_level", "measured_alignment", "measured_gauge")
                if getattr(self.irregularity, name, None) is not None]


class VerticalSimulationSpec(SimulationSpec):
    """A simulation of the vertical model (``model: 'vertical'``, the default)."""

    model: Literal["vertical"] = Field(  # type: ignore[assignment]
        "vertical", description="'vertical': the vertical-plane model (one rail of a symmetric half-track, or both "
        "lumped).")


class Simulation3DSpec(SimulationSpec):
    """A simulation of the 3D model (``model: '3d'``)."""

    model: Literal["3d"] = Field(  # type: ignore[assignment]
        ..., description="'3d': both rails in vertical and lateral bending and torsion, 38-DOF cars, Kalker creep.")
    train: Train3DSpec = Field(..., description="The train (cars; no moving loads).")  # type: ignore[assignment]
    track: Track3DSpec = Field(default_factory=Track3DSpec)  # type: ignore[assignment]
    contact: Contact3DSpec = Field(default_factory=Contact3DSpec)  # type: ignore[assignment]
    solver: Solver3DSpec = Field(default_factory=Solver3DSpec)  # type: ignore[assignment]


SimulationSpec._variants = {"vertical": VerticalSimulationSpec, "3d": Simulation3DSpec}

#: The sections whose type depends on the model: (vertical class, 3D class) by field name.
SECTIONS_BY_MODEL: dict[str, tuple[type[BaseModel], type[BaseModel]]] = {
    "train": (TrainSpec, Train3DSpec), "track": (TrackSpec, Track3DSpec), "contact": (ContactSpec, Contact3DSpec),
    "solver": (SolverSpec, Solver3DSpec)}


def output_decimation(output: OutputSpec, solver: SolverSpec) -> int:
    """Steps between recorded samples: ``output.interval / solver.dt`` if an interval is given, else
    ``output.decimation``."""
    if output.interval is not None:
        return max(1, round(output.interval / solver.dt))
    return output.decimation
