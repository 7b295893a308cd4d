"""Track irregularity: spectra, random samples and measured profiles.

Every length is in m, every wavenumber Ω in rad/m; spectra are one-sided, so the variance of a
component is the integral of its spectral density over Ω > 0. Values and sources are in
parameters.md §4 (German §4.1, Chinese TB/T 3352 §4.2, US FRA §4.3, sample generation §4.4);
``docs/irregularity.md`` explains the conventions and the checks.

Sign convention: a vertical profile value is the height of the rail top above its nominal
position (positive up); a lateral value is the rail's displacement towards +y (left). The four
components and the rails:

- ``vertical`` z_v: the mean vertical profile of the two rails;
- ``alignment`` y_a: the mean lateral position of the two rails;
- ``cross_level`` Δh = z_left − z_right (a height, m; for the German spectra Δh = 2b·θ);
- ``gauge`` y_g = y_left − y_right (gauge widening positive);

so that z_left = z_v + Δh/2, z_right = z_v − Δh/2, y_left = y_a + y_g/2, y_right = y_a − y_g/2.

A random sample is the spectral representation (trigonometric series with deterministic
amplitudes and uniformly distributed random phases) on the wavenumbers Ω_k = k·ΔΩ,
ΔΩ = 2π/``repeat_length``; each component has its own independent phases. It is evaluated by an
exact inverse real FFT on a fine grid (values and their first two derivatives) and cubic Hermite
interpolation between the grid points.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping
from dataclasses import dataclass
from functools import lru_cache, partial
from typing import Literal, Protocol

import numpy as np
import scipy.fft
from pydantic import BaseModel, ConfigDict, Field, ValidationInfo, field_validator
from scipy.interpolate import CubicSpline

from tbtss_core.lazy_jit import njit_on_first_call

SpectrumName = Literal[
    "none",
    "german-low",
    "german-high",
    "chinese",
    "fra-1",
    "fra-2",
    "fra-3",
    "fra-4",
    "fra-5",
    "fra-6",
    "measured",
]

Component = Literal["vertical", "alignment", "cross_level", "gauge"]

#: The components in the order their random phases are drawn (part of the reproducibility contract).
COMPONENTS: tuple[Component, ...] = ("vertical", "alignment", "cross_level", "gauge")

#: Keys of :meth:`IrregularitySample.rails`.
RAIL_KEYS: tuple[str, ...] = ("z_left", "z_right", "y_left", "y_right")

# ---------------------------------------------------------------------------------------------
# Spectrum constants (parameters.md §4)
# ---------------------------------------------------------------------------------------------

# §4.1, German high-speed spectra: amplitudes Av, Aa, Ag (m²·rad/m) and the corner wavenumbers.
_GERMAN_AMPLITUDES = {
    "german-low": {"vertical": 4.032e-7, "alignment": 2.119e-7, "gauge": 5.32e-8},
    "german-high": {"vertical": 1.080e-6, "alignment": 6.125e-7, "gauge": 1.032e-7},
}
_GERMAN_OMEGA_C = 0.8246  # rad/m
_GERMAN_OMEGA_R = 0.0206  # rad/m
_GERMAN_OMEGA_S = 0.4380  # rad/m
#: Half the distance between the two rails' running circles used by the German cross-level
#: spectrum (§4.1, b = 0.75 m): the cross-level height is Δh = 2b·θ.
GERMAN_HALF_GAUGE = 0.75

# §4.2, Chinese TB/T 3352-2014: S(f) = A·f^(−n), f in 1/m, S in mm²/(1/m); breakpoints in 1/m.
_CHINESE_SEGMENTS = {
    "vertical": ((0.0187, 0.0474, 0.1533), (1.0544e-5, 3.5588e-3, 1.9784e-2, 3.9488e-4),
                 (3.3891, 1.9271, 1.3643, 3.4516)),
    "alignment": ((0.0450, 0.1234), (3.9513e-3, 1.1047e-2, 7.5633e-4), (1.8670, 1.5354, 2.8171)),
    "cross_level": ((0.0258, 0.1163), (3.6148e-3, 4.3685e-2, 4.5867e-3), (1.7278, 1.0461, 2.0939)),
    "gauge": ((0.1090, 0.2938), (5.4978e-2, 5.0701e-3, 1.8778e-4), (0.8282, 1.9037, 4.5948)),
}
#: Spatial-frequency range (1/m) on which TB/T 3352 defines the spectrum (wavelengths 2–200 m).
CHINESE_FREQUENCY_RANGE = (0.005, 0.5)

# §4.3, US FRA classes 1–6: Av, Aa in cm²·rad/m, Ωs in rad/m, Ωc = 0.8245 rad/m, k = 0.25.
_FRA_AV = (1.2107, 1.0181, 0.6816, 0.5376, 0.2095, 0.0339)
_FRA_AA = (3.3634, 1.2107, 0.4128, 0.3027, 0.0762, 0.0339)
_FRA_OMEGA_S = (0.6046, 0.9308, 0.8520, 1.1312, 0.8209, 0.4380)
_FRA_OMEGA_C = 0.8245
_FRA_K = 0.25
_CM2 = 1e-4  # m² per cm²
_MM2 = 1e-6  # m² per mm²

# Sample generation (parameters.md §4.4): grid points per shortest wavelength of the band, the
# Gauss–Legendre order of each wavenumber cell's variance, and the largest FFT grid accepted.
_POINTS_PER_SHORTEST_WAVELENGTH = 64
_CELL_QUADRATURE_ORDER = 8
_MAX_GRID_POINTS = 2**24
_MIN_WAVENUMBERS_IN_BAND = 200


class IrregularitySpec(BaseModel):
    """How the track irregularity of a simulation is made (reproducible from the spec alone).

    A random sample depends only on ``spectrum``, ``seed``, the band and ``repeat_length``; it is
    a fixed function of the absolute position x, so lengthening the modelled track does not change
    the irregularity where the tracks overlap.
    """

    model_config = ConfigDict(extra="forbid")

    spectrum: SpectrumName = Field(
        "german-low",
        description="Spectrum the sample is drawn from; 'none' is a perfectly smooth track, "
        "'measured' uses measured_x/measured_z.",
    )
    seed: int = Field(2021, ge=0, le=2**32 - 1,
                      description="Seed of the random phases (shared by every point of a study), 0 to 2³² − 1.")
    wavenumber_min: float = Field(0.04, gt=0, description="Lower end of the band, rad/m.")
    wavenumber_max: float = Field(3.14, gt=0, validate_default=True, description="Upper end of the band, rad/m.")
    repeat_length: float = Field(
        8192.0,
        gt=0,
        validate_default=True,
        description="Period of a random sample, m: the wavenumbers are the multiples of "
        "2π/repeat_length, so the sample repeats itself after this length. The modelled track "
        "must be no longer.",
    )
    measured_x: list[float] | None = Field(
        None, validate_default=True, description="Measured profile: positions, m (strictly increasing)."
    )
    measured_z: list[float] | None = Field(
        None, validate_default=True, description="Measured profile: vertical heights, m (positive up)."
    )
    measured_cross_level: list[float] | None = Field(
        None,
        validate_default=True,
        description="Measured cross-level z_left − z_right at measured_x, m (optional; absent → zero).",
    )
    measured_alignment: list[float] | None = Field(
        None,
        validate_default=True,
        description="Measured alignment (mean lateral rail position, +y left) at measured_x, m "
        "(optional; absent → zero).",
    )
    measured_gauge: list[float] | None = Field(
        None,
        validate_default=True,
        description="Measured gauge deviation y_left − y_right at measured_x, m (optional; absent → zero).",
    )
    amplitude_factor: float = Field(
        1.0, ge=0, le=100, description="Factor on every component of the profile (1: the spectrum's own level); a "
        "random input of a study can make it random.")
    # ---- random irregularity: the stochastic harmonic function (docs/irregularity.md §SHF) ----
    random: bool = Field(
        False, description="Represent each component by a stochastic harmonic function (Chen, Sun, Li & Song 2013): "
        "`harmonics` cosines with random wavenumbers (uniform in their cell of the band) and random phases. In a "
        "study these 2·harmonics variables per component are design dimensions; a single simulation draws them from "
        "`seed` unless harmonic_wavenumbers/harmonic_phases give them.")
    harmonics: int = Field(16, ge=1, le=512, description="Number of harmonic components per irregularity component "
                           "(random irregularity).")
    harmonic_partition: Literal["log", "linear"] = Field(
        "log", description="Partition of the band into the harmonics' cells: equal ratios ('log') or equal widths.")
    harmonic_wavenumbers: dict[Component, list[float]] | None = Field(
        None, validate_default=True,
        description="One realisation's wavenumbers Ω_j, rad/m, per component (each inside its cell; random only).")
    harmonic_phases: dict[Component, list[float]] | None = Field(
        None, validate_default=True,
        description="One realisation's phases φ_j, rad, per component, in [0, 2π] (random only).")

    @field_validator("wavenumber_max")
    @classmethod
    def _band_is_ordered(cls, value: float, info: ValidationInfo) -> float:
        low = info.data.get("wavenumber_min")
        if low is not None and not value > low:
            raise ValueError(f"wavenumber_max ({value} rad/m) must be greater than wavenumber_min ({low} rad/m)")
        if info.data.get("spectrum") == "chinese" and low is not None:
            f_low, f_high = CHINESE_FREQUENCY_RANGE
            if low < 2 * np.pi * f_low * (1 - 1e-9) or value > 2 * np.pi * f_high * (1 + 1e-9):
                raise ValueError(
                    f"the Chinese TB/T 3352 spectrum is defined for {2 * np.pi * f_low:.6g}–"
                    f"{2 * np.pi * f_high:.6g} rad/m (wavelengths 2–200 m); the band "
                    f"wavenumber_min–wavenumber_max = {low}–{value} rad/m leaves it"
                )
        return value

    @field_validator("repeat_length")
    @classmethod
    def _band_is_resolved(cls, value: float, info: ValidationInfo) -> float:
        low, high = info.data.get("wavenumber_min"), info.data.get("wavenumber_max")
        if low is None or high is None:
            return value
        if low < 2 * np.pi / value:
            raise ValueError(
                f"repeat_length = {value} m resolves wavenumbers from 2π/repeat_length = "
                f"{2 * np.pi / value:.4g} rad/m up, above wavenumber_min = {low} rad/m (lengthen it)"
            )
        n_wavenumbers = (high - low) * value / (2 * np.pi)
        if n_wavenumbers < _MIN_WAVENUMBERS_IN_BAND:
            raise ValueError(
                f"repeat_length = {value} m gives only {n_wavenumbers:.0f} wavenumbers in the band; "
                f"at least {_MIN_WAVENUMBERS_IN_BAND} are needed (lengthen it)"
            )
        n_grid = value * high * _POINTS_PER_SHORTEST_WAVELENGTH / (2 * np.pi)
        if n_grid > _MAX_GRID_POINTS:
            raise ValueError(
                f"repeat_length = {value} m with wavenumber_max = {high} rad/m needs a grid of "
                f"{n_grid:.3g} points (limit {_MAX_GRID_POINTS}); shorten it or lower wavenumber_max"
            )
        return value

    @field_validator("random")
    @classmethod
    def _random_needs_a_spectrum(cls, value: bool, info: ValidationInfo) -> bool:
        if value and info.data.get("spectrum") in ("none", "measured"):
            raise ValueError(f"a random irregularity is drawn from a spectrum; spectrum is {info.data.get('spectrum')!r}")
        return value

    @field_validator("harmonic_wavenumbers", "harmonic_phases")
    @classmethod
    def _harmonic_values(cls, value: dict | None, info: ValidationInfo) -> dict | None:
        if value is None:
            return value
        name = info.field_name
        if not info.data.get("random"):
            raise ValueError(f"{name} is only allowed with random: true")
        if info.data.get("spectrum") in ("none", "measured"):
            raise ValueError(f"{name}: a random irregularity needs a spectrum (not {info.data.get('spectrum')!r})")
        n = info.data.get("harmonics")
        low, high = info.data.get("wavenumber_min"), info.data.get("wavenumber_max")
        for component, values in value.items():
            where = f"{name}.{component}"
            if n is not None and len(values) != n:
                raise ValueError(f"{where} has {len(values)} values but harmonics = {n}")
            array = np.asarray(values, dtype=float)
            if not np.all(np.isfinite(array)):
                raise ValueError(f"{where}[{int(np.flatnonzero(~np.isfinite(array))[0])}] is not finite")
            if name == "harmonic_phases":
                bad = np.flatnonzero((array < 0) | (array > 2 * np.pi))
                if bad.size:
                    raise ValueError(f"{where}[{int(bad[0])}] = {array[bad[0]]} rad is outside [0, 2π]")
            elif low is not None and high is not None and n is not None:
                edges = harmonic_cell_edges(low, high, n, info.data.get("harmonic_partition", "log"))
                tolerance = 1e-9 * high
                bad = np.flatnonzero((array < edges[:-1] - tolerance) | (array > edges[1:] + tolerance))
                if bad.size:
                    j = int(bad[0])
                    raise ValueError(f"{where}[{j}] = {array[j]} rad/m is outside its cell "
                                     f"[{edges[j]:.6g}, {edges[j + 1]:.6g}] rad/m")
        return value

    @field_validator("measured_x")
    @classmethod
    def _measured_positions(cls, value: list[float] | None, info: ValidationInfo) -> list[float] | None:
        measured = info.data.get("spectrum") == "measured"
        if value is None:
            if measured:
                raise ValueError("measured_x is required when spectrum is 'measured'")
            return value
        if not measured:
            raise ValueError("measured_x is only allowed when spectrum is 'measured'")
        x = np.asarray(value, dtype=float)
        if x.size < 2:
            raise ValueError(f"measured_x needs at least 2 points, got {x.size}")
        if not np.all(np.isfinite(x)):
            raise ValueError(f"measured_x has a non-finite value at index {int(np.flatnonzero(~np.isfinite(x))[0])}")
        steps = np.diff(x)
        if np.any(steps <= 0):
            i = int(np.flatnonzero(steps <= 0)[0])
            raise ValueError(f"measured_x must be strictly increasing; x[{i + 1}] = {x[i + 1]} ≤ x[{i}] = {x[i]}")
        return value

    @field_validator("measured_z", "measured_cross_level", "measured_alignment", "measured_gauge")
    @classmethod
    def _measured_values(cls, value: list[float] | None, info: ValidationInfo) -> list[float] | None:
        name = info.field_name
        measured = info.data.get("spectrum") == "measured"
        if value is None:
            if measured and name == "measured_z":
                raise ValueError("measured_z is required when spectrum is 'measured'")
            return value
        if not measured:
            raise ValueError(f"{name} is only allowed when spectrum is 'measured'")
        values = np.asarray(value, dtype=float)
        if not np.all(np.isfinite(values)):
            raise ValueError(f"{name} has a non-finite value at index {int(np.flatnonzero(~np.isfinite(values))[0])}")
        positions = info.data.get("measured_x")
        if positions is not None and len(positions) != values.size:
            raise ValueError(f"{name} has {values.size} values but measured_x has {len(positions)}")
        return value


# ---------------------------------------------------------------------------------------------
# Spectra
# ---------------------------------------------------------------------------------------------


def _german(spectrum: str, component: Component, omega: np.ndarray) -> np.ndarray:
    oc2, or2, os2 = _GERMAN_OMEGA_C**2, _GERMAN_OMEGA_R**2, _GERMAN_OMEGA_S**2
    w2 = omega * omega
    amplitudes = _GERMAN_AMPLITUDES[spectrum]
    if component in ("vertical", "alignment"):
        return amplitudes[component] * oc2 / ((w2 + or2) * (w2 + oc2))
    shape = oc2 * w2 / ((w2 + or2) * (w2 + oc2) * (w2 + os2))
    if component == "gauge":
        return amplitudes["gauge"] * shape
    # The §4.1 cross-level spectrum is of the angle θ, (Av/b²)·shape in rad²/(rad/m); the height
    # Δh = 2b·θ has 4b² times it.
    return 4.0 * amplitudes["vertical"] * shape


def _chinese(component: Component, omega: np.ndarray) -> np.ndarray:
    breakpoints, amplitude, exponent = _CHINESE_SEGMENTS[component]
    # S_Ω(Ω) dΩ = S_f(f) df with f = Ω/2π, so S_Ω = S_f(Ω/2π)/(2π); mm² → m².
    f = omega / (2 * np.pi)
    segment = np.searchsorted(np.asarray(breakpoints), f, side="right")
    s_f = np.asarray(amplitude)[segment] * f ** (-np.asarray(exponent)[segment])
    return s_f * _MM2 / (2 * np.pi)


def _fra(spectrum: str, component: Component, omega: np.ndarray) -> np.ndarray:
    i = int(spectrum.removeprefix("fra-")) - 1
    oc2, os2 = _FRA_OMEGA_C**2, _FRA_OMEGA_S[i] ** 2
    w2 = omega * omega
    if component in ("vertical", "alignment"):
        amplitude = _FRA_AV[i] if component == "vertical" else _FRA_AA[i]
        return _FRA_K * amplitude * oc2 / (w2 * (w2 + oc2)) * _CM2
    # §4.3: cross-level and gauge share one form with Av (Sc = Sg), both read as heights/widths.
    return 4.0 * _FRA_K * _FRA_AV[i] * oc2 / ((w2 + oc2) * (w2 + os2)) * _CM2


def spectral_density(spectrum: SpectrumName, component: Component, wavenumber: np.ndarray) -> np.ndarray:
    """One-sided spectral density of a component.

    Parameters
    ----------
    spectrum : str
        A spectrum name other than 'none' and 'measured'.
    component : {'vertical', 'alignment', 'cross_level', 'gauge'}
        'cross_level' is the height difference between the rails, m (2b·θ, parameters.md §4.1).
    wavenumber : ndarray, shape (n,)
        Ω, rad/m (> 0).

    Returns
    -------
    ndarray, shape (n,)
        S(Ω) in m²/(rad/m); the variance over a band is ∫ S dΩ.

    Raises
    ------
    ValueError
        For 'none', 'measured' or an unknown name or component.
    """
    omega = np.asarray(wavenumber, dtype=float)
    if component not in COMPONENTS:
        raise ValueError(f"unknown irregularity component {component!r}; expected one of {COMPONENTS}")
    if spectrum in _GERMAN_AMPLITUDES:
        return _german(spectrum, component, omega)
    if spectrum == "chinese":
        return _chinese(component, omega)
    if spectrum.startswith("fra-") and spectrum.removeprefix("fra-") in {"1", "2", "3", "4", "5", "6"}:
        return _fra(spectrum, component, omega)
    raise ValueError(f"spectrum {spectrum!r} has no spectral density (only the German, Chinese and FRA spectra do)")


def band_variance(
    spectrum: SpectrumName, component: Component, wavenumber_min: float, wavenumber_max: float
) -> float:
    """Variance ∫ S dΩ of a component over a band, m² (Gauss–Legendre on 4096 sub-intervals).

    Parameters
    ----------
    spectrum, component : str
        As for :func:`spectral_density`.
    wavenumber_min, wavenumber_max : float
        Band, rad/m.
    """
    edges = np.linspace(wavenumber_min, wavenumber_max, 4097)
    return float(_cell_integrals(spectrum, component, edges[:-1], edges[1:]).sum())


def _cell_integrals(spectrum: str, component: Component, lower: np.ndarray, upper: np.ndarray) -> np.ndarray:
    """∫ S dΩ over each interval [lower_i, upper_i], shape (n,), m²."""
    nodes, weights = np.polynomial.legendre.leggauss(_CELL_QUADRATURE_ORDER)
    half = 0.5 * (upper - lower)
    omega = 0.5 * (upper + lower)[:, None] + half[:, None] * nodes[None, :]
    density = spectral_density(spectrum, component, omega.ravel()).reshape(omega.shape)
    return half * (density @ weights)


# ---------------------------------------------------------------------------------------------
# Profiles along the track (one per component)
# ---------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class HarmonicSeries:
    """The trigonometric series of one component: z(x) = Σ_k a_k·cos(Ω_k·x + φ_k).

    Attributes
    ----------
    wavenumber : ndarray, shape (n,)
        Ω_k = k·ΔΩ, rad/m, ΔΩ = 2π/period.
    amplitude : ndarray, shape (n,)
        a_k = sqrt(2·∫_cell S dΩ), m, the cell being [Ω_k − ΔΩ/2, Ω_k + ΔΩ/2] ∩ band.
    phase : ndarray, shape (n,)
        φ_k, rad, independent and uniform on [0, 2π).
    period : float
        2π/ΔΩ, m.
    """

    wavenumber: np.ndarray
    amplitude: np.ndarray
    phase: np.ndarray
    period: float

    @property
    def variance(self) -> float:
        """Mean square over one period, m² (Σ a_k²/2)."""
        return float(0.5 * np.sum(self.amplitude**2))


class _Profile(Protocol):
    """One component along the track: values (m) and slopes (m/m) at x, any shape."""

    def value(self, x: np.ndarray) -> np.ndarray: ...

    def slope(self, x: np.ndarray) -> np.ndarray: ...


class _ZeroProfile:
    def value(self, x: np.ndarray) -> np.ndarray:
        return np.zeros(np.shape(x))

    slope = value


class _GridProfile:
    """A harmonic series tabulated on a uniform grid, evaluated by cubic Hermite interpolation.

    The grid values, slopes and curvatures are the series' exact values there (an inverse real
    FFT over one period), so z(x) interpolates (z, z') and dz/dx interpolates (z', z'').
    """

    def __init__(self, series: HarmonicSeries, x_start: float, x_end: float, n_grid: int) -> None:
        self.series = series
        self.spacing = series.period / n_grid
        self._n_grid = n_grid
        first = int(np.floor(x_start / self.spacing)) - 2
        last = int(np.ceil(x_end / self.spacing)) + 3
        self.x0 = first * self.spacing
        self._window = np.arange(first, last) % n_grid  # the period wraps round
        self.z = self._tabulate(0)
        self.dz = self._tabulate(1)
        self._d2z: np.ndarray | None = None  # needed only for the slope: tabulated on first use

    def _tabulate(self, order: int) -> np.ndarray:
        """The series' derivative of this order at the grid points of the window (d/dx ↔ iΩ)."""
        series, n_grid = self.series, self._n_grid
        index = np.rint(series.wavenumber * series.period / (2 * np.pi)).astype(np.int64)
        spectrum = np.zeros(n_grid // 2 + 1, dtype=complex)
        # irfft(X)_j = (1/N)·Σ_k c_k·Re(X_k·e^{2πijk/N}) with c_k = 2 off 0 and Nyquist, so
        # X_k = (N/2)·a_k·e^{iφ_k} gives Σ_k a_k·cos(Ω_k·x_j + φ_k).
        spectrum[index] = 0.5 * n_grid * series.amplitude * (1j * series.wavenumber) ** order * np.exp(1j * series.phase)
        return scipy.fft.irfft(spectrum, n_grid)[self._window]

    @property
    def d2z(self) -> np.ndarray:
        if self._d2z is None:
            self._d2z = self._tabulate(2)
        return self._d2z

    def _hermite(self, x: np.ndarray, f: np.ndarray, df: np.ndarray) -> np.ndarray:
        x = np.asarray(x, dtype=float)
        out = np.empty(x.size)
        _hermite_uniform(np.ascontiguousarray(x).ravel(), self.x0, self.spacing, f, df, out)
        return out.reshape(x.shape)

    def value(self, x: np.ndarray) -> np.ndarray:
        return self._hermite(x, self.z, self.dz)

    def slope(self, x: np.ndarray) -> np.ndarray:
        return self._hermite(x, self.dz, self.d2z)


@njit_on_first_call(cache=True, nogil=True)
def _hermite_uniform(x, x0, spacing, f, df, out):  # pragma: no cover - compiled
    """Cubic Hermite interpolation of (f, df) tabulated at x0 + i·spacing, written into out."""
    last = f.size - 2
    for j in range(x.size):
        u = (x[j] - x0) / spacing
        i = min(max(int(np.floor(u)), 0), last)
        t = u - i
        f0 = f[i]
        f1 = f[i + 1]
        m0 = df[i] * spacing
        m1 = df[i + 1] * spacing
        c2 = 3.0 * (f1 - f0) - 2.0 * m0 - m1
        c3 = 2.0 * (f0 - f1) + m0 + m1
        out[j] = f0 + t * (m0 + t * (c2 + t * c3))


class _MeasuredProfile:
    """A measured component, interpolated by a not-a-knot cubic spline through the data."""

    def __init__(self, x: np.ndarray, values: np.ndarray) -> None:
        self._spline = CubicSpline(x, values, bc_type="not-a-knot", extrapolate=False)
        self._derivative = self._spline.derivative()

    def value(self, x: np.ndarray) -> np.ndarray:
        return self._spline(np.asarray(x, dtype=float))

    def slope(self, x: np.ndarray) -> np.ndarray:
        return self._derivative(np.asarray(x, dtype=float))


# ---------------------------------------------------------------------------------------------
# The sample
# ---------------------------------------------------------------------------------------------


class IrregularitySample:
    """One realisation of the irregularity along the track, evaluated at arbitrary positions.

    ``vertical(x)`` and ``rails(x)`` are vectorised over x (shape (n,) in, shape (n,) out) and
    cheap enough to evaluate for every wheel at every time step before a time loop starts. Every
    method accepts x of any shape and returns arrays of that shape; x must lie in
    [x_start, x_end] (the range the sample was generated for), otherwise ``ValueError``.

    Attributes
    ----------
    spec : IrregularitySpec
        The spec it was drawn from.
    x_start, x_end : float
        The modelled range, m.
    harmonics : dict
        Component → :class:`HarmonicSeries` for a random sample (empty for 'none' and 'measured').
    """

    def __init__(
        self,
        spec: IrregularitySpec,
        x_start: float,
        x_end: float,
        profile_factories: Mapping[Component, Callable[[], _Profile]],
        harmonics: Mapping[Component, HarmonicSeries],
    ) -> None:
        self.spec = spec
        self.x_start = float(x_start)
        self.x_end = float(x_end)
        self.harmonics: dict[Component, HarmonicSeries] = dict(harmonics)
        self._factories = dict(profile_factories)
        self._profiles: dict[Component, _Profile] = {}

    def _profile(self, component: Component) -> _Profile:
        profile = self._profiles.get(component)
        if profile is None:  # tabulated on first use
            profile = self._profiles[component] = self._factories[component]()
        return profile

    def _checked(self, x: np.ndarray) -> np.ndarray:
        x = np.asarray(x, dtype=float)
        if x.size:
            low, high = float(x.min()), float(x.max())
            tolerance = 1e-9 * max(1.0, abs(self.x_start), abs(self.x_end))
            if not (low >= self.x_start - tolerance and high <= self.x_end + tolerance):
                raise ValueError(
                    f"irregularity evaluated at x = {low:.6g}…{high:.6g} m, outside the generated "
                    f"range [{self.x_start:.6g}, {self.x_end:.6g}] m"
                )
        return x

    def component(self, name: Component, x: np.ndarray) -> np.ndarray:
        """One component at x, m (see the module docstring for the four components)."""
        return self._profile(name).value(self._checked(x))

    def component_slope(self, name: Component, x: np.ndarray) -> np.ndarray:
        """d/dx of one component at x, m/m."""
        return self._profile(name).slope(self._checked(x))

    def vertical(self, x: np.ndarray) -> np.ndarray:
        """Vertical profile z(x), m, positive up (the mean of the two rails)."""
        return self.component("vertical", x)

    def vertical_slope(self, x: np.ndarray) -> np.ndarray:
        """dz/dx of the vertical profile at x, m/m (the wheel sees the rate V·dz/dx)."""
        return self.component_slope("vertical", x)

    def rails(self, x: np.ndarray) -> dict[str, np.ndarray]:
        """Per-rail values at x: keys 'z_left', 'z_right', 'y_left', 'y_right', m."""
        return self._combine(x, derivative=False)

    def rails_slope(self, x: np.ndarray) -> dict[str, np.ndarray]:
        """d/dx of the per-rail values at x: keys as :meth:`rails`, m/m."""
        return self._combine(x, derivative=True)

    def _combine(self, x: np.ndarray, derivative: bool) -> dict[str, np.ndarray]:
        x = self._checked(x)

        def evaluate(name: Component) -> np.ndarray:
            profile = self._profile(name)
            return profile.slope(x) if derivative else profile.value(x)

        z_left = evaluate("vertical")
        half = 0.5 * evaluate("cross_level")
        z_right = z_left - half
        z_left += half
        y_left = evaluate("alignment")
        half = 0.5 * evaluate("gauge")
        y_right = y_left - half
        y_left += half
        return {"z_left": z_left, "z_right": z_right, "y_left": y_left, "y_right": y_right}


def _grid_points(spec: IrregularitySpec) -> int:
    """Number of points of the FFT grid over one ``repeat_length`` of a random sample.

    At least 64 per shortest wavelength 2π/wavenumber_max (a length scipy's FFT handles fast).
    """
    n = int(np.ceil(spec.repeat_length * spec.wavenumber_max * _POINTS_PER_SHORTEST_WAVELENGTH / (2 * np.pi)))
    return scipy.fft.next_fast_len(n, real=True)


def harmonic_series(spec: IrregularitySpec, component: Component) -> HarmonicSeries:
    """The trigonometric series of one component of a random spec (parameters.md §4.4).

    Wavenumbers Ω_k = k·ΔΩ with ΔΩ = 2π/repeat_length for every cell [Ω_k ± ΔΩ/2] that overlaps
    the band; a_k = sqrt(2·∫ S dΩ) over the overlap (8-point Gauss–Legendre), so Σ a_k²/2 is the
    band variance; φ_k from ``numpy.random.default_rng(SeedSequence(seed, spawn_key=(j,)))``, j the
    component's index in :data:`COMPONENTS`.
    """
    if spec.spectrum in ("none", "measured"):
        raise ValueError(f"spectrum {spec.spectrum!r} has no harmonic series")
    k, amplitude = _harmonic_amplitudes(
        spec.spectrum, component, spec.wavenumber_min, spec.wavenumber_max, spec.repeat_length
    )
    rng = np.random.default_rng(np.random.SeedSequence(spec.seed, spawn_key=(COMPONENTS.index(component),)))
    phase = rng.uniform(0.0, 2 * np.pi, k.size)
    step = 2 * np.pi / spec.repeat_length
    return HarmonicSeries(wavenumber=k * step, amplitude=amplitude, phase=phase, period=spec.repeat_length)


@lru_cache(maxsize=64)
def _harmonic_amplitudes(
    spectrum: str, component: Component, wavenumber_min: float, wavenumber_max: float, repeat_length: float
) -> tuple[np.ndarray, np.ndarray]:
    """Harmonic numbers k (Ω_k = k·2π/repeat_length) and amplitudes a_k, m; read-only, shared by seeds."""
    step = 2 * np.pi / repeat_length
    k = np.arange(int(np.floor(wavenumber_min / step + 0.5)), int(np.ceil(wavenumber_max / step - 0.5)) + 1)
    lower = np.maximum((k - 0.5) * step, wavenumber_min)
    upper = np.minimum((k + 0.5) * step, wavenumber_max)
    keep = upper > lower
    k, lower, upper = k[keep], lower[keep], upper[keep]
    amplitude = np.sqrt(2.0 * _cell_integrals(spectrum, component, lower, upper))
    k.setflags(write=False)
    amplitude.setflags(write=False)
    return k, amplitude


# ---------------------------------------------------------------------------------------------
# Random irregularity: the stochastic harmonic function
# ---------------------------------------------------------------------------------------------


def harmonic_cell_edges(wavenumber_min: float, wavenumber_max: float, n: int, partition: str = "log") -> np.ndarray:
    """Edges of the n cells the band is partitioned into for the stochastic harmonic function, rad/m.

    Returns
    -------
    ndarray, shape (n + 1,)
        Equal ratios (``'log'``) or equal widths (``'linear'``) from wavenumber_min to wavenumber_max.
    """
    if partition == "log":
        return np.geomspace(wavenumber_min, wavenumber_max, n + 1)
    if partition == "linear":
        return np.linspace(wavenumber_min, wavenumber_max, n + 1)
    raise ValueError(f"harmonic_partition: expected 'log' or 'linear' (got {partition!r})")


def stochastic_harmonic_series(spec: IrregularitySpec, component: Component) -> HarmonicSeries:
    """One realisation of the stochastic harmonic function (SHF) of a component.

    z(x) = Σ_j a_j cos(Ω_j x + φ_j), j = 1…N, with the band cut into N cells [Ω_j⁻, Ω_j⁺]
    (:func:`harmonic_cell_edges`), Ω_j uniform in its cell, φ_j uniform in [0, 2π), all independent,
    and a_j = sqrt(2 S(Ω_j) ΔΩ_j) (Chen, Sun, Li & Song, J. Appl. Mech. 80 (2013) 011001, Eq. 12
    with a uniform p_j; S one-sided). Then E[a_j²/2] = ∫_cell S dΩ, so the ensemble has the target
    spectrum exactly on the band, whatever N: the autocovariance is Σ_j E[a_j²/2·cos Ω_j τ] =
    ∫_band S(Ω) cos Ωτ dΩ. Few variables (2N) carry the whole spectrum, which is what makes the
    irregularity a design dimension of PDEM.

    The realisation is ``spec.harmonic_wavenumbers[component]`` and ``spec.harmonic_phases[component]``
    when given (a study's design point), otherwise drawn from
    ``default_rng(SeedSequence(seed, spawn_key=(j, 1)))``, j the component's index in
    :data:`COMPONENTS` (wavenumbers first, then phases).

    Returns
    -------
    HarmonicSeries
        ``period`` is ∞ (the series does not repeat).
    """
    if spec.spectrum in ("none", "measured"):
        raise ValueError(f"spectrum {spec.spectrum!r} has no stochastic harmonic function")
    n = spec.harmonics
    edges = harmonic_cell_edges(spec.wavenumber_min, spec.wavenumber_max, n, spec.harmonic_partition)
    given_k = (spec.harmonic_wavenumbers or {}).get(component)
    given_phi = (spec.harmonic_phases or {}).get(component)
    if given_k is None or given_phi is None:
        rng = np.random.default_rng(np.random.SeedSequence(spec.seed, spawn_key=(COMPONENTS.index(component), 1)))
        drawn_k = edges[:-1] + np.diff(edges) * rng.random(n)
        drawn_phi = 2 * np.pi * rng.random(n)
    wavenumber = np.clip(np.asarray(given_k if given_k is not None else drawn_k, dtype=float), edges[:-1], edges[1:])
    phase = np.asarray(given_phi if given_phi is not None else drawn_phi, dtype=float)
    amplitude = np.sqrt(2.0 * spectral_density(spec.spectrum, component, wavenumber) * np.diff(edges))
    return HarmonicSeries(wavenumber=wavenumber, amplitude=amplitude, phase=phase, period=np.inf)


class _HarmonicSumProfile:
    """A short harmonic series evaluated term by term (the SHF's N cosines; no grid)."""

    def __init__(self, series: HarmonicSeries, factor: float = 1.0) -> None:
        self.series = series
        self._a = np.ascontiguousarray(series.amplitude * factor)
        self._k = np.ascontiguousarray(series.wavenumber)
        self._phi = np.ascontiguousarray(series.phase)

    def _evaluate(self, x: np.ndarray, derivative: bool) -> np.ndarray:
        x = np.asarray(x, dtype=float)
        out = np.empty(x.size)
        _harmonic_sum(np.ascontiguousarray(x).ravel(), self._a, self._k, self._phi, derivative, out)
        return out.reshape(x.shape)

    def value(self, x: np.ndarray) -> np.ndarray:
        return self._evaluate(x, False)

    def slope(self, x: np.ndarray) -> np.ndarray:
        return self._evaluate(x, True)


@njit_on_first_call(cache=True, nogil=True)
def _harmonic_sum(x, a, k, phi, derivative, out):  # pragma: no cover - compiled
    """out = Σ_j a_j cos(k_j x + φ_j), or its x-derivative."""
    for i in range(x.size):
        total = 0.0
        for j in range(a.size):
            if derivative:
                total -= a[j] * k[j] * np.sin(k[j] * x[i] + phi[j])
            else:
                total += a[j] * np.cos(k[j] * x[i] + phi[j])
        out[i] = total


class _ScaledProfile:
    """A profile times a constant (``amplitude_factor``)."""

    def __init__(self, profile: _Profile, factor: float) -> None:
        self._profile, self._factor = profile, factor

    def value(self, x: np.ndarray) -> np.ndarray:
        return self._factor * self._profile.value(x)

    def slope(self, x: np.ndarray) -> np.ndarray:
        return self._factor * self._profile.slope(x)


def _scaled(factory: Callable[[], _Profile], factor: float) -> _Profile:
    return _ScaledProfile(factory(), factor)


def generate_irregularity(spec: IrregularitySpec, x_start: float, x_end: float) -> IrregularitySample:
    """Draw the sample that ``spec`` defines over ``[x_start, x_end]`` (m).

    Parameters
    ----------
    spec : IrregularitySpec
        A validated spec.
    x_start, x_end : float
        The modelled range, m (x_start < x_end). The sample may be evaluated anywhere inside it.

    Returns
    -------
    IrregularitySample
        A random sample is tabulated lazily, component by component, on first evaluation
        (the vertical model never pays for the lateral components).

    Raises
    ------
    ValueError
        If the range is empty, longer than ``repeat_length`` (a random sample would repeat
        itself), or not inside the measured positions of a measured profile.
    """
    x_start, x_end = float(x_start), float(x_end)
    if not (np.isfinite(x_start) and np.isfinite(x_end) and x_end > x_start):
        raise ValueError(f"irregularity range must satisfy x_start < x_end, got [{x_start}, {x_end}] m")
    if spec.spectrum == "none":
        return IrregularitySample(spec, x_start, x_end, dict.fromkeys(COMPONENTS, _ZeroProfile), {})
    factor = float(spec.amplitude_factor)
    if spec.spectrum == "measured":
        x = np.asarray(spec.measured_x, dtype=float)
        if x_start < x[0] or x_end > x[-1]:
            raise ValueError(
                f"measured_x covers [{x[0]:.6g}, {x[-1]:.6g}] m but the modelled track needs "
                f"[{x_start:.6g}, {x_end:.6g}] m; measure a longer profile or shorten the track"
            )
        data = {
            "vertical": spec.measured_z,
            "cross_level": spec.measured_cross_level,
            "alignment": spec.measured_alignment,
            "gauge": spec.measured_gauge,
        }
        factories = {
            name: _ZeroProfile if values is None else partial(_MeasuredProfile, x, np.asarray(values, dtype=float))
            for name, values in data.items()
        }
        if factor != 1.0:
            factories = {name: partial(_scaled, make, factor) for name, make in factories.items()}
        return IrregularitySample(spec, x_start, x_end, factories, {})
    if spec.random:
        harmonics = {name: stochastic_harmonic_series(spec, name) for name in COMPONENTS}
        factories = {name: partial(_HarmonicSumProfile, harmonics[name], factor) for name in COMPONENTS}
        return IrregularitySample(spec, x_start, x_end, factories, harmonics)
    if x_end - x_start > spec.repeat_length:
        raise ValueError(
            f"the modelled track [{x_start:.6g}, {x_end:.6g}] m is longer than repeat_length = "
            f"{spec.repeat_length:.6g} m, after which the sample repeats; raise repeat_length"
        )
    n_grid = _grid_points(spec)
    harmonics = {name: harmonic_series(spec, name) for name in COMPONENTS}

    factories = {name: partial(_GridProfile, harmonics[name], x_start, x_end, n_grid) for name in COMPONENTS}
    if factor != 1.0:
        factories = {name: partial(_scaled, make, factor) for name, make in factories.items()}
    return IrregularitySample(spec, x_start, x_end, factories, harmonics)
