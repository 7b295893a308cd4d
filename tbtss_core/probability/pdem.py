"""PDEM: the generalised density evolution equation (GDEE) and what follows from its solution.

For each representative point θ_q the GDEE (paper Eq. 22–23; parameters.md §6.1)

    ∂p_q/∂t + Ż(θ_q, t) ∂p_q/∂z = 0,    p_q(z, t0) = δ(z − z_q(t0)) P_q

is a linear advection with a velocity that depends on time only. It is solved with the modified
Lax–Wendroff TVD scheme in flux (finite-volume) form with a flux limiter (superbee by default,
minmod or van Leer), and p_Z(z, t) = Σ_q p_q(z, t) (Eq. 24). From p_Z: the mean and standard
deviation (Eq. 28), the CDF (Eq. 27) and the interval bounds z_l, z_u = F⁻¹(0.5 ∓ 0.5 p_target)
(Eq. 31).

How it is computed (``_gdee_kernel``):

- time-major: at each time step every point's density is advanced, then the weighted sum over the
  points is formed once on the grid, and the statistics of that step are taken from it. Per-point
  densities are never held over time;
- each point's density is a narrow packet moving with z_q(t): a point keeps only its packet, in a
  small buffer row with a global cell offset, and the scheme works only on the band of cells that
  carries it (edge cells whose mass falls below ``band_tolerance`` are cut to exactly 0, which also
  keeps subnormal numbers out of the tails), so the cost and memory are n_points × band width
  (about 40 cells) per step instead of n_points × n_cells;
- the velocity over step k is the trapezoidal mean ½(Ż_k + Ż_{k+1}) (exactly the displacement
  increment of the average-acceleration Newmark scheme), or without Ż the exact step mean
  (z_{k+1} − z_k)/Δt;
- a step moves a packet by the whole cells of its travel exactly (what the scheme does at Courant
  number 1) and takes one TVD step for the remaining fraction, |C| ≤ ½ ('shift', the default);
  or, plainly, ``ceil(|v| Δt / (courant_max Δz))`` sub-steps with |C| ≤ ``courant_max`` = 0.95
  ('substep'). The travel, not the number of scheme applications, fixes the exact solution
  (the velocity does not depend on z), and each application spreads a packet a little: the
  shifts make fine grids cheap and keep the spread at about 3.5 Δz after 2·10⁴ steps;
- the δ initial condition is split linearly between the two nodes around z_q(t0), so that the
  packet starts with the exact mean z_q(t0).

Densities are stored as cell masses (probability per cell); the PDF is mass / Δz.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Literal

import numpy as np
from numba import njit

from .kernel_density import DEFAULT_WIDTH_FACTOR, _kernel_kernel, design_neighbours, mixture_cdf, mixture_quantile
from .options import DEFAULT_CELLS_PER_STD, DEFAULT_P_TARGET, DENSITIES, Density, Limiter, Stepping  # noqa: F401

_LIMITER_CODES = {"superbee": 0, "minmod": 1, "van-leer": 2}
Sided = Literal["two", "upper"]
SIDES: tuple[str, ...] = ("two", "upper")
_STEPPING_CODES = {"shift": 0, "substep": 1}


@njit(cache=True, inline="always")
def _psi(r: float, limiter: int) -> float:
    if limiter == 0:
        return max(0.0, min(2.0 * r, 1.0), min(r, 2.0))
    if limiter == 1:
        return max(0.0, min(1.0, r))
    return (r + abs(r)) / (1.0 + abs(r))


@njit(cache=True, inline="always")
def _limited(behind: float, jump: float, limiter: int) -> float:
    """ψ(behind/jump)·jump, the limited anti-diffusive difference (0 where jump = 0)."""
    if jump == 0.0:
        return 0.0
    if limiter == 0:
        if jump > 0.0:
            return max(0.0, min(2.0 * behind, jump), min(behind, 2.0 * jump))
        return min(0.0, max(2.0 * behind, jump), max(behind, 2.0 * jump))
    return _psi(behind / jump, limiter) * jump


@njit(cache=True)
def _advance(row, a, b, courant, limiter, band_tolerance):
    """One TVD step (Courant number ``courant``, |courant| ≤ 1) of the packet in row[a..b].

    The flux through the interface between cells i and i + 1 is the mass crossing it (λ·F in units
    of cell mass). Returns the new (a, b) after cutting edge cells below ``band_tolerance``.
    """
    c = courant
    abs_c = abs(c)
    anti = 0.5 * abs_c * (1.0 - abs_c)
    # The caller keeps a ≥ 3 and b ≤ row.size − 4, so every cell read below is inside the row (no
    # bounds test per cell), and the upwind side is chosen once per step, not per cell. The flux
    # through each interface is computed and applied in the same sweep (the old values of the cells
    # it needs are carried in registers), one pass over the packet instead of two. For superbee
    # ψ(r)·Δ is written without the division r = behind/Δ (:func:`_limited`).
    new_a = a - 1
    new_b = b + 1
    if c > 0.0:
        # flux through interface (i, i + 1) = c·row[i] + anti·ψ·(row[i+1] − row[i]), behind = row[i] − row[i−1]
        old_m1 = row[a - 3]
        old_0 = row[a - 2]
        old_p1 = row[a - 1]
        previous = c * old_0 + anti * _limited(old_0 - old_m1, old_p1 - old_0, limiter)
        old_m1 = old_0
        old_0 = old_p1
        for j in range(new_a, new_b + 1):
            old_p1 = row[j + 1]
            current = c * old_0 + anti * _limited(old_0 - old_m1, old_p1 - old_0, limiter)
            row[j] = old_0 - (current - previous)
            previous = current
            old_m1 = old_0
            old_0 = old_p1
    else:
        # flux through interface (i, i + 1) = c·row[i+1] + anti·ψ·(row[i+1] − row[i]), behind = row[i+2] − row[i+1]
        old_0 = row[a - 2]
        old_p1 = row[a - 1]
        old_p2 = row[a]
        previous = c * old_p1 + anti * _limited(old_p2 - old_p1, old_p1 - old_0, limiter)
        for j in range(new_a, new_b + 1):
            old_0 = old_p1
            old_p1 = old_p2
            old_p2 = row[j + 2]
            current = c * old_p1 + anti * _limited(old_p2 - old_p1, old_p1 - old_0, limiter)
            row[j] = old_0 - (current - previous)
            previous = current
    while new_a <= new_b and row[new_a] < band_tolerance:
        row[new_a] = 0.0
        new_a += 1
    while new_b >= new_a and row[new_b] < band_tolerance:
        row[new_b] = 0.0
        new_b -= 1
    return new_a, new_b


@njit(cache=True)
def _recentre(row, a, b):
    """Move the packet row[a..b] to the middle of its buffer; returns the local offset applied."""
    width = b - a + 1
    new_a = (row.size - width) // 2
    offset = new_a - a
    if offset > 0:
        for j in range(b, a - 1, -1):
            row[j + offset] = row[j]
            row[j] = 0.0
    elif offset < 0:
        for j in range(a, b + 1):
            row[j + offset] = row[j]
            row[j] = 0.0
    return offset


@njit(cache=True)
def _grow(buffers, origin, band_a, band_b):
    """Double the per-point buffer capacity, each packet re-centred in its new row."""
    n_points, capacity = buffers.shape
    grown = np.zeros((n_points, 2 * capacity))
    for q in range(n_points):
        a = band_a[q]
        b = band_b[q]
        if a > b:
            continue
        new_a = (2 * capacity - (b - a + 1)) // 2
        for j in range(a, b + 1):
            grown[q, new_a + j - a] = buffers[q, j]
        origin[q] -= new_a - a
        band_b[q] = new_a + b - a
        band_a[q] = new_a
    return grown


@njit(cache=True)
def _gdee_kernel(
    z_start,
    velocity_by_step,
    probability,
    dt,
    z_first,
    dz,
    n_cells,
    limiter,
    stepping,
    courant_max,
    band_tolerance,
    cdf_lower,
    cdf_upper,
    store_slot,
    n_store,
    n_bins,
):
    """Advance every point's packet through all steps; statistics of the summed density per step.

    Each point q keeps its packet in a small buffer row: ``buffers[q, j]`` is the mass of global
    cell ``origin[q] + j``, non-zero only for j in [band_a[q], band_b[q]].

    Parameters
    ----------
    z_start : (n_points,) initial values z_q(t0).
    velocity_by_step : (n_steps, n_points) mean velocity of each point over each step.
    probability : (n_points,) P_q.
    stepping : 0 = whole-cell shift plus one TVD step of the remaining fraction (|C| ≤ ½);
        1 = plain sub-stepping with |C| ≤ courant_max.
    store_slot : (n_steps + 1,) row of the stored PDF for each time, −1 if not stored.
    n_bins : number of equal bins of the stored PDF across the grid.
    """
    n_steps, n_points = velocity_by_step.shape
    nt = n_steps + 1
    capacity = 64
    buffers = np.zeros((n_points, capacity))
    origin = np.zeros(n_points, dtype=np.int64)
    band_a = np.empty(n_points, dtype=np.int64)
    band_b = np.empty(n_points, dtype=np.int64)
    for q in range(n_points):
        position = (z_start[q] - z_first) / dz
        j = int(math.floor(position))
        w = position - j
        if j == n_cells - 1 and w == 0.0:
            j = n_cells - 2
            w = 1.0
        if j < 0 or j + 1 >= n_cells:
            band_a[q] = 1
            band_b[q] = 0
            continue
        local = capacity // 2
        origin[q] = j - local
        buffers[q, local] = 1.0 - w
        buffers[q, local + 1] = w
        band_a[q] = local
        band_b[q] = local + 1
    mean = np.empty(nt)
    std = np.empty(nt)
    lower = np.empty(nt)
    upper = np.empty(nt)
    total = np.empty(nt)
    pdf = np.zeros((n_store, n_bins))
    summed = np.zeros(n_cells)
    prefix = np.zeros(n_cells + 1)
    max_courant = 0.0
    max_band = 0
    cells_per_bin = n_cells / n_bins
    for k in range(nt):
        if k > 0:
            for q in range(n_points):
                if band_a[q] > band_b[q]:
                    continue
                travel = velocity_by_step[k - 1, q] * dt / dz
                if travel == 0.0:
                    continue
                if stepping == 0:
                    whole = math.floor(travel + 0.5)
                    origin[q] += int(whole)
                    remainder = travel - whole
                    n_sub = 1 if remainder != 0.0 else 0
                else:
                    n_sub = int(math.ceil(abs(travel) / courant_max))
                    remainder = travel / n_sub
                if n_sub > 0 and abs(remainder) > max_courant:
                    max_courant = abs(remainder)
                for _ in range(n_sub):
                    a = band_a[q]
                    b = band_b[q]
                    if a < 3 or b > buffers.shape[1] - 4:
                        if b - a + 1 > buffers.shape[1] - 16:
                            buffers = _grow(buffers, origin, band_a, band_b)
                        else:
                            offset = _recentre(buffers[q], a, b)
                            origin[q] -= offset
                            band_a[q] = a + offset
                            band_b[q] = b + offset
                    a, b = _advance(buffers[q], band_a[q], band_b[q], remainder, limiter, band_tolerance)
                    band_a[q] = a
                    band_b[q] = b
                    if a > b:
                        break
                # Absorbing grid ends: mass carried beyond them is dropped.
                a = band_a[q]
                b = band_b[q]
                if a <= b and (origin[q] + a < 0 or origin[q] + b > n_cells - 1):
                    row = buffers[q]
                    for j in range(a, b + 1):
                        g = origin[q] + j
                        if g < 0 or g > n_cells - 1:
                            row[j] = 0.0
                    while a <= b and row[a] < band_tolerance:
                        row[a] = 0.0
                        a += 1
                    while b >= a and row[b] < band_tolerance:
                        row[b] = 0.0
                        b -= 1
                    band_a[q] = a
                    band_b[q] = b
        first = n_cells
        last = -1
        for q in range(n_points):
            a = band_a[q]
            b = band_b[q]
            if a > b:
                continue
            if b - a + 1 > max_band:
                max_band = b - a + 1
            p = probability[q]
            shift = origin[q]
            row = buffers[q]
            for j in range(a, b + 1):
                summed[shift + j] += p * row[j]
            first = min(first, shift + a)
            last = max(last, shift + b)
        mass_sum = 0.0
        moment = 0.0
        for j in range(first, last + 1):
            mass_sum += summed[j]
            moment += summed[j] * (z_first + j * dz)
        total[k] = mass_sum
        if mass_sum <= 0.0:
            mean[k] = np.nan
            std[k] = np.nan
            lower[k] = np.nan
            upper[k] = np.nan
            continue
        mu = moment / mass_sum
        spread = 0.0
        for j in range(first, last + 1):
            d = z_first + j * dz - mu
            spread += summed[j] * d * d
        mean[k] = mu
        std[k] = math.sqrt(spread / mass_sum)
        # CDF of the piecewise-constant density on cells [z_j − Δz/2, z_j + Δz/2], normalised by
        # the mass present; quantiles by linear interpolation inside the crossing cell.
        target_lower = cdf_lower * mass_sum
        target_upper = cdf_upper * mass_sum
        running = 0.0
        found_lower = False
        lower[k] = z_first + (last + 0.5) * dz
        upper[k] = lower[k]
        for j in range(first, last + 1):
            m = summed[j]
            if m <= 0.0:
                continue
            edge = z_first + (j - 0.5) * dz
            if not found_lower and running + m >= target_lower:
                lower[k] = edge + dz * (target_lower - running) / m
                found_lower = True
            if running + m >= target_upper:
                upper[k] = edge + dz * (target_upper - running) / m
                break
            running += m
        slot = store_slot[k]
        if slot >= 0:
            # Bin b covers [b, b + 1)·cells_per_bin in cell units from the first cell's left edge.
            prefix[first] = 0.0
            for j in range(first, last + 1):
                prefix[j + 1] = prefix[j] + summed[j]
            for bin_index in range(n_bins):
                x0 = bin_index * cells_per_bin
                x1 = x0 + cells_per_bin
                if x1 <= first or x0 >= last + 1:
                    continue
                c0 = 0.0
                if x0 > first:
                    i0 = int(x0)
                    c0 = prefix[i0] + (x0 - i0) * summed[i0]
                c1 = prefix[last + 1]
                if x1 < last + 1:
                    i1 = int(x1)
                    c1 = prefix[i1] + (x1 - i1) * summed[i1]
                pdf[slot, bin_index] = (c1 - c0) / (cells_per_bin * dz)
        for j in range(first, last + 1):
            summed[j] = 0.0
    return mean, std, lower, upper, total, pdf, max_courant, max_band


@dataclass(frozen=True)
class PdemResult:
    """Solution of the GDEE for one response.

    Attributes
    ----------
    time : ndarray, shape (nt,)
        s.
    z : ndarray, shape (n_cells,)
        Computational grid nodes (cell centres), in the response's unit.
    dz : float
        Grid spacing.
    mean, std : ndarray, shape (nt,)
        Mean and standard deviation of p(z, t) (Eq. 28), from the summed density itself.
    lower, upper : ndarray, shape (nt,)
        z_l, z_u = F⁻¹(0.5 ∓ 0.5 p_target) of the CDF of p(z, t) (Eq. 27, 31).
    total_probability : ndarray, shape (nt,)
        ∫ p dz (1 up to mass absorbed at the grid ends and cut below band_tolerance).
    p_target : float
    pdf_z : ndarray, shape (n_bins,)
        Bin centres of the stored PDF (equal bins across the computational grid).
    pdf : ndarray, shape (n_stored, n_bins)
        p(z, t) averaged over each bin, at the stored times, in 1/(response unit).
    pdf_index, pdf_time : ndarray, shape (n_stored,)
        Step index and time (s) of each stored PDF.
    limiter, stepping : str
        Of the GDEE solution ('' for the kernel density).
    max_courant : float
        Largest Courant number of any TVD step taken (0 for the kernel density).
    max_band : int
        Widest packet (cells) any point had (0 for the kernel density).
    density : str
        'gdee' (the TVD solution) or 'kernel' (:mod:`.kernel_density`).
    probability : ndarray, shape (n_points,), or None
        P_q the density was built from (kept by the kernel density for its exact CDF).
    kernel_centres, kernel_widths : ndarray, shape (n_stored, n_points), or None
        The kernel density's mixture Σ P_q N(centre_q, width_q²) at each stored time.
    """

    time: np.ndarray
    z: np.ndarray
    dz: float
    mean: np.ndarray
    std: np.ndarray
    lower: np.ndarray
    upper: np.ndarray
    total_probability: np.ndarray
    p_target: float
    pdf_z: np.ndarray
    pdf: np.ndarray
    pdf_index: np.ndarray
    pdf_time: np.ndarray
    limiter: str
    stepping: str
    max_courant: float
    max_band: int
    density: str = "gdee"
    probability: np.ndarray | None = None
    kernel_centres: np.ndarray | None = None
    kernel_widths: np.ndarray | None = None

    @property
    def pdf_dz(self) -> float:
        """Bin width of the stored PDF."""
        return float(self.pdf_z[1] - self.pdf_z[0]) if self.pdf_z.size > 1 else self.dz

    @property
    def pdf_edges(self) -> np.ndarray:
        """Edges of the stored PDF's bins, shape (n_bins + 1,), in the response's unit."""
        width = self.pdf_dz
        return np.concatenate([self.pdf_z - 0.5 * width, [self.pdf_z[-1] + 0.5 * width]])

    @property
    def cdf(self) -> np.ndarray:
        """CDF at ``pdf_edges`` at every stored time, shape (n_stored, n_bins + 1), from 0 to 1.

        The stored bins' cumulative mass, normalised by the mass present (as the statistics are).
        For the kernel density the bins are the mixture's exact integrals, so this is its exact CDF
        at the inner edges; its end bins also hold the (negligible) tails beyond the grid.
        """
        mass = self.pdf * self.pdf_dz
        running = np.concatenate([np.zeros((mass.shape[0], 1)), np.cumsum(mass, axis=1)], axis=1)
        total = running[:, -1:]
        return np.divide(running, total, out=running.copy(), where=total > 0)

    def _slot(self, t: float) -> int:
        """Row of the stored PDF at time ``t``: an error outside the solved range or between stored times."""
        if self.pdf_index.size == 0:
            raise ValueError("no PDF was stored (pass pdf_times or pdf_every to solve_gdee)")
        t = float(t)
        step = float(self.time[1] - self.time[0]) if self.time.size > 1 else 0.0
        if not self.time[0] - 0.5 * step <= t <= self.time[-1] + 0.5 * step:
            raise ValueError(f"t: {t} s is outside the solved range [{self.time[0]:.6g}, {self.time[-1]:.6g}] s")
        slot = int(np.argmin(np.abs(self.pdf_time - t)))
        if abs(self.pdf_time[slot] - t) > 0.5 * step + 1e-12 * max(1.0, abs(t)):
            raise ValueError(f"t: no PDF is stored at {t} s (nearest {self.pdf_time[slot]:.6g} s); "
                             "pass it in pdf_times or use a finer pdf_every")
        return slot

    def pdf_at(self, t: float) -> np.ndarray:
        """The stored PDF at time ``t`` (s; within half a step of a stored time), shape (n_bins,)."""
        return self.pdf[self._slot(t)]

    def cdf_at(self, t: float) -> np.ndarray:
        """CDF at ``pdf_edges`` at the stored time ``t``, shape (n_bins + 1,)."""
        slot = self._slot(t)
        if self.kernel_centres is not None:
            return mixture_cdf(self.pdf_edges, self.kernel_centres[slot], self.kernel_widths[slot], self.probability)
        mass = self.pdf[slot] * self.pdf_dz
        total = mass.sum()
        running = np.concatenate([[0.0], np.cumsum(mass)])
        return running / total if total > 0 else running

    def cdf_on(self, z: np.ndarray, t: float) -> np.ndarray:
        """CDF at any values ``z`` (any shape) at the stored time ``t``.

        Kernel density: the mixture's exact CDF. GDEE: the CDF of the piecewise-constant stored
        PDF (linear between bin edges; 0 below the grid, 1 above).
        """
        slot = self._slot(t)
        z = np.asarray(z, dtype=float)
        if self.kernel_centres is not None:
            return mixture_cdf(z, self.kernel_centres[slot], self.kernel_widths[slot], self.probability)
        return np.interp(z, self.pdf_edges, self.cdf_at(t), left=0.0, right=1.0)

    def density_on(self, edges: np.ndarray, t: float) -> np.ndarray:
        """The density averaged over bins a user names, at the stored time ``t``.

        Parameters
        ----------
        edges : array_like, shape (m + 1,)
            Increasing bin edges (response unit).

        Returns
        -------
        ndarray, shape (m,)
            (F(e_{i+1}) − F(e_i)) / (e_{i+1} − e_i), 1/(response unit).
        """
        edges = np.asarray(edges, dtype=float)
        if edges.ndim != 1 or edges.size < 2 or not np.all(np.diff(edges) > 0):
            raise ValueError("edges: need at least two strictly increasing bin edges")
        return np.diff(self.cdf_on(edges, t)) / np.diff(edges)

    def quantile(self, levels, t: float) -> np.ndarray:
        """F⁻¹(level) at the stored time ``t`` for CDF levels in [0, 1] (any shape).

        Kernel density: solved on the mixture exactly. GDEE: inverse of the piecewise-linear CDF
        of the stored bins (the solver's own ``lower``/``upper`` use its finer grid).
        """
        levels = np.asarray(levels, dtype=float)
        if not np.all((levels >= 0.0) & (levels <= 1.0)):
            raise ValueError("levels: CDF levels must lie in [0, 1]")
        slot = self._slot(t)
        if self.kernel_centres is not None:
            return mixture_quantile(levels, self.kernel_centres[slot], self.kernel_widths[slot], self.probability)
        cdf = self.cdf_at(t)
        edges = self.pdf_edges
        # The first edge where the CDF reaches the level, interpolated inside the crossing bin.
        index = np.clip(np.searchsorted(cdf, levels, side="left"), 1, cdf.size - 1)
        below, above = cdf[index - 1], cdf[index]
        fraction = np.where(above > below, (levels - below) / np.where(above > below, above - below, 1.0), 0.0)
        return edges[index - 1] + np.clip(fraction, 0.0, 1.0) * (edges[index] - edges[index - 1])


@dataclass(frozen=True)
class ExtremeValueResult:
    """Distribution of the extreme value W = max over a window of |Z(t)| (or of Z(t), one-sided).

    Attributes
    ----------
    z : ndarray, shape (n_bins,)
        Bin centres of W (response unit; ≥ 0 for the two-sided W).
    pdf : ndarray, shape (n_bins,)
        PDF of W at the end of the window, 1/(response unit).
    cdf_edges, cdf : ndarray, shape (n_bins + 1,)
        CDF of W at the bin edges.
    mean, std : float
        Mean and standard deviation of W from its PDEM density.
    limits, exceedance : ndarray, shape (n_limits,)
        P(W > limit) for each limit.
    point_extremes : ndarray, shape (n_points,)
        W of each representative point.
    window : tuple of float
        (t_start, t_end), s.
    running : PdemResult
        The PDEM solution of the running maximum M(t) = max_{t_start ≤ τ ≤ t} |Z(τ)| (or Z(τ)).
    sided : str
        'two': W = max |Z|; 'upper': W = max Z (a one-sided limit).
    """

    z: np.ndarray
    pdf: np.ndarray
    cdf_edges: np.ndarray
    cdf: np.ndarray
    mean: float
    std: float
    limits: np.ndarray
    exceedance: np.ndarray
    point_extremes: np.ndarray
    window: tuple[float, float]
    running: PdemResult
    sided: str = "two"


def time_derivative(series: np.ndarray, dt: float) -> np.ndarray:
    """Time derivative of full-rate series, e.g. Ż for an acceleration response.

    Second-order central differences inside, second-order one-sided at the ends.

    Parameters
    ----------
    series : ndarray, shape (..., nt)
    dt : float
        Time step, s.

    Returns
    -------
    ndarray, shape (..., nt)
        In (series unit)/s.
    """
    values = np.asarray(series, dtype=float)
    if values.shape[-1] < 3:
        raise ValueError(f"series: need at least 3 time steps (got {values.shape[-1]})")
    _check_dt(dt)
    return np.gradient(values, dt, axis=-1, edge_order=2)


def _check_dt(dt: float) -> None:
    if not (isinstance(dt, (int, float, np.floating)) and math.isfinite(dt) and dt > 0):
        raise ValueError(f"dt: the time step must be a positive number of seconds (got {dt!r})")


# Empty cells kept beyond the margin on each side, so that a packet's own width (a few cells, tails
# included) does not reach the absorbing ends even when the margin is a few cells only.
_PAD_CELLS = 8
# The automatic grid: at least this many cells across the response's range ...
_MIN_CELLS_ACROSS_RANGE = 250
# ... and never more than this many cells in all.
_MAX_CELLS = 400_000


def _grid(
    span: tuple[float, float],
    margin: float,
    spread: float,
    n_cells: int | None,
    dz: float | None,
    cells_per_std: float,
) -> tuple[float, float, int]:
    """(z of node 0, Δz, number of cells) of the grid covering ``span`` widened by ``margin``."""
    width = span[1] - span[0]
    z_min = span[0] - margin * width
    z_max = span[1] + margin * width
    if n_cells is not None and dz is not None:
        raise ValueError("n_cells, dz: give one of them, not both")
    if n_cells is not None:
        if not isinstance(n_cells, (int, np.integer)) or n_cells < 4 * _PAD_CELLS:
            raise ValueError(f"n_cells: need an integer of at least {4 * _PAD_CELLS} (got {n_cells!r})")
        spacing = (z_max - z_min) / (n_cells - 1 - 2 * _PAD_CELLS)
        return z_min - _PAD_CELLS * spacing, spacing, int(n_cells)
    if dz is None:
        if not cells_per_std > 0:
            raise ValueError(f"cells_per_std: must be positive (got {cells_per_std})")
        dz = width / _MIN_CELLS_ACROSS_RANGE
        if spread > 0.0:
            dz = min(dz, spread / cells_per_std)
        dz = max(dz, (z_max - z_min) / (_MAX_CELLS - 1 - 2 * _PAD_CELLS))
    if not (math.isfinite(dz) and dz > 0):
        raise ValueError(f"dz: must be positive (got {dz})")
    # The relative slack keeps a Δz raised to exactly the cap from counting one cell beyond it
    # through rounding of the ratio.
    cells = int(math.ceil((z_max - z_min) / dz * (1.0 - 1e-12))) + 1 + 2 * _PAD_CELLS
    if cells > _MAX_CELLS:
        raise ValueError(f"dz: {dz} gives {cells} cells, more than {_MAX_CELLS}")
    centre = 0.5 * (z_min + z_max)
    return centre - 0.5 * (cells - 1) * dz, dz, cells


def _largest_spread(values: np.ndarray, probability: np.ndarray) -> float:
    """max over time of the P-weighted standard deviation of the points' values, shape (n, nt) in."""
    mean = probability @ values
    variance = probability @ (values - mean) ** 2
    return float(np.sqrt(max(variance.max(), 0.0)))


def _solve(
    z_start: np.ndarray,
    step_velocity: np.ndarray,
    probability: np.ndarray,
    dt: float,
    t0: float,
    span: tuple[float, float],
    spread: float,
    *,
    n_cells: int | None,
    dz: float | None,
    cells_per_std: float,
    margin: float,
    limiter: str,
    stepping: str,
    courant_max: float,
    p_target: float,
    pdf_times,
    pdf_every: int | None,
    pdf_bins: int | None,
    band_tolerance: float,
) -> PdemResult:
    if limiter not in _LIMITER_CODES:
        raise ValueError(f"limiter: expected one of {tuple(_LIMITER_CODES)} (got {limiter!r})")
    if stepping not in _STEPPING_CODES:
        raise ValueError(f"stepping: expected one of {tuple(_STEPPING_CODES)} (got {stepping!r})")
    if not 0.0 < courant_max <= 1.0:
        raise ValueError(f"courant_max: must be in (0, 1] (got {courant_max})")
    if not 0.0 < p_target < 1.0:
        raise ValueError(f"p_target: must be in (0, 1) (got {p_target})")
    if not margin >= 0.0:
        raise ValueError(f"margin: must be >= 0 (got {margin})")
    if not 0.0 <= band_tolerance < 1e-6:
        raise ValueError(f"band_tolerance: must be in [0, 1e-6) (got {band_tolerance})")
    if not span[1] > span[0]:
        raise ValueError("z: the response takes a single value; give z_range to place the grid")
    n_points, n_steps = step_velocity.shape
    nt = n_steps + 1
    z_first, spacing, cells = _grid(span, margin, spread, n_cells, dz, cells_per_std)
    if pdf_bins is None:
        pdf_bins = cells
    if not isinstance(pdf_bins, (int, np.integer)) or pdf_bins < 2:
        raise ValueError(f"pdf_bins: must be an integer >= 2 (got {pdf_bins!r})")
    store, pdf_index = _stored_steps(nt, dt, t0, pdf_times, pdf_every)
    mean, std, lower, upper, total, pdf, max_courant, max_band = _gdee_kernel(
        np.ascontiguousarray(z_start, dtype=float),
        np.ascontiguousarray(step_velocity.T, dtype=float),
        np.ascontiguousarray(probability, dtype=float),
        float(dt),
        float(z_first),
        float(spacing),
        int(cells),
        _LIMITER_CODES[limiter],
        _STEPPING_CODES[stepping],
        float(courant_max),
        float(band_tolerance),
        0.5 - 0.5 * p_target,
        0.5 + 0.5 * p_target,
        store,
        int(pdf_index.size),
        int(pdf_bins),
    )
    time = t0 + dt * np.arange(nt)
    bin_width = cells * spacing / pdf_bins
    return PdemResult(
        time=time,
        z=z_first + spacing * np.arange(cells),
        dz=float(spacing),
        mean=mean,
        std=std,
        lower=lower,
        upper=upper,
        total_probability=total,
        p_target=float(p_target),
        pdf_z=z_first - 0.5 * spacing + bin_width * (np.arange(pdf_bins) + 0.5),
        pdf=pdf,
        pdf_index=pdf_index,
        pdf_time=time[pdf_index],
        limiter=limiter,
        stepping=stepping,
        max_courant=float(max_courant),
        max_band=int(max_band),
    )


def _stored_steps(nt: int, dt: float, t0: float, pdf_times, pdf_every) -> tuple[np.ndarray, np.ndarray]:
    """(slot of each step, −1 if not stored; the stored step indices) for pdf_times / pdf_every."""
    store = np.full(nt, -1, dtype=np.int64)
    indices: set[int] = set()
    if pdf_every is not None:
        if not isinstance(pdf_every, (int, np.integer)) or pdf_every < 1:
            raise ValueError(f"pdf_every: must be a positive integer (got {pdf_every!r})")
        indices.update(range(0, nt, int(pdf_every)))
    if pdf_times is not None:
        for t in np.atleast_1d(np.asarray(pdf_times, dtype=float)):
            k = int(round((t - t0) / dt))
            if not 0 <= k < nt:
                raise ValueError(f"pdf_times: {t} s is outside the series [{t0}, {t0 + (nt - 1) * dt}] s")
            indices.add(k)
    pdf_index = np.array(sorted(indices), dtype=np.int64)
    store[pdf_index] = np.arange(pdf_index.size)
    return store, pdf_index


def _solve_kernel(
    z: np.ndarray,
    probability: np.ndarray,
    dt: float,
    t0: float,
    span: tuple[float, float],
    neighbours: np.ndarray,
    *,
    width_factor: float,
    correct_variance: bool,
    margin: float,
    p_target: float,
    pdf_times,
    pdf_every: int | None,
    pdf_bins: int | None,
) -> PdemResult:
    """The kernel density (:mod:`.kernel_density`) as a :class:`PdemResult`."""
    if not 0.0 < p_target < 1.0:
        raise ValueError(f"p_target: must be in (0, 1) (got {p_target})")
    if not margin >= 0.0:
        raise ValueError(f"margin: must be >= 0 (got {margin})")
    if not (math.isfinite(width_factor) and width_factor > 0.0):
        raise ValueError(f"width_factor: must be positive (got {width_factor})")
    if not span[1] > span[0]:
        raise ValueError("z: the response takes a single value; give z_range to place the grid")
    bins = 400 if pdf_bins is None else pdf_bins
    if not isinstance(bins, (int, np.integer)) or bins < 2:
        raise ValueError(f"pdf_bins: must be an integer >= 2 (got {pdf_bins!r})")
    nt = z.shape[1]
    store, pdf_index = _stored_steps(nt, dt, t0, pdf_times, pdf_every)
    width = span[1] - span[0]
    first_edge = span[0] - margin * width
    bin_width = (1.0 + 2.0 * margin) * width / bins
    mean, std, lower, upper, pdf, centres, widths = _kernel_kernel(
        np.ascontiguousarray(z, dtype=float),
        np.ascontiguousarray(probability, dtype=float),
        np.ascontiguousarray(neighbours, dtype=np.int64),
        float(width_factor),
        0.0 if correct_variance else 1.0,
        0.5 - 0.5 * p_target,
        0.5 + 0.5 * p_target,
        store,
        int(pdf_index.size),
        float(first_edge),
        float(bin_width),
        int(bins),
    )
    time = t0 + dt * np.arange(nt)
    centre = first_edge + bin_width * (np.arange(bins) + 0.5)
    return PdemResult(
        time=time, z=centre, dz=float(bin_width), mean=mean, std=std, lower=lower, upper=upper,
        total_probability=np.ones(nt), p_target=float(p_target), pdf_z=centre, pdf=pdf, pdf_index=pdf_index,
        pdf_time=time[pdf_index], limiter="", stepping="", max_courant=0.0, max_band=0, density="kernel",
        probability=np.asarray(probability, dtype=float).copy(), kernel_centres=centres, kernel_widths=widths,
    )


def _check_series(z: np.ndarray, probability: np.ndarray, name: str = "z") -> tuple[np.ndarray, np.ndarray]:
    z = np.asarray(z, dtype=float)
    p = np.asarray(probability, dtype=float)
    if z.ndim != 2 or z.shape[1] < 2:
        raise ValueError(f"{name}: expected shape (n_points, nt) with nt >= 2, got {z.shape}")
    if p.shape != (z.shape[0],):
        raise ValueError(f"probability: expected shape ({z.shape[0]},), got {p.shape}")
    if not np.all(np.isfinite(z)):
        raise ValueError(f"{name}: contains NaN or infinite values")
    if np.any(p < 0) or not abs(p.sum() - 1.0) < 1e-6:
        raise ValueError(f"probability: must be non-negative and sum to 1 (sum {p.sum():.9g})")
    return z, p


def solve_gdee(
    z: np.ndarray,
    zdot: np.ndarray | None,
    probability: np.ndarray,
    dt: float,
    *,
    n_cells: int | None = None,
    dz: float | None = None,
    cells_per_std: float = DEFAULT_CELLS_PER_STD,
    z_range: tuple[float, float] | None = None,
    margin: float = 0.1,
    limiter: Limiter = "superbee",
    stepping: Stepping = "shift",
    courant_max: float = 0.95,
    p_target: float = DEFAULT_P_TARGET,
    pdf_times=None,
    pdf_every: int | None = None,
    pdf_bins: int | None = 400,
    t0: float = 0.0,
    band_tolerance: float = 1e-14,
    density: Density = "gdee",
    coordinates: np.ndarray | None = None,
    width_factor: float = DEFAULT_WIDTH_FACTOR,
    n_neighbours: int | None = None,
    correct_variance: bool = True,
) -> PdemResult:
    """Solve the GDEE for every point and sum into p(z, t) (Eq. 22–24), with its statistics.

    ``density='gdee'`` solves each point's GDEE with the TVD scheme (the paper's method);
    ``density='kernel'`` uses each point's exact solution P_q δ(z − z_q(t)) with δ smoothed by a
    Gaussian whose width follows the spread of the responses of the point's design-space
    neighbours (:mod:`.kernel_density`; needs ``coordinates``). The kernel density converges with
    the number of points where the TVD solution becomes a comb of spikes (docs/probability.md §4b);
    its mean and standard deviation are exactly the point set's Σ P_q z_q and Σ P_q (z_q − μ)².

    Parameters
    ----------
    z : ndarray, shape (n_points, nt)
        Full-rate response history of each point (any unit). Used for the δ position ``z[:, 0]``
        and to place the grid (its range and spread).
    zdot : ndarray, shape (n_points, nt), or None
        Its time derivative Ż, (unit)/s; the velocity of step k is ½(Ż_k + Ż_{k+1}). With None,
        the exact mean velocity of each step, (z_{k+1} − z_k)/Δt, is used: the two agree for
        displacements from an average-acceleration Newmark run, but for a response whose Ż must
        be differentiated numerically (an acceleration) None is better, since a central
        difference averaged over the step low-passes the history (gain cos²(π f Δt): 0.905 at
        1 kHz with Δt = 1e-4 s).
    probability : ndarray, shape (n_points,)
        Assigned probabilities P_q (sum 1).
    dt : float
        Time step of the series, s.
    n_cells, dz : optional
        The grid size or spacing; by default Δz = min(range / 250, σ_max / cells_per_std), σ_max
        the largest standard deviation over time of the points' values (see docs/probability.md:
        each packet spreads to about 3.5 Δz over 2·10⁴ steps, which biases the standard deviation).
    cells_per_std : float
        Cells per σ_max of the automatic grid.
    z_range : (float, float), optional
        Range the grid must cover before the margin (default: min and max of ``z``).
    margin : float
        Extra grid on each side, as a fraction of the range.
    limiter : {'superbee', 'minmod', 'van-leer'}
    stepping : {'shift', 'substep'}
        'shift': each step moves a packet by the whole cells of its travel exactly (the TVD step
        at Courant number 1) and takes one TVD step for the remaining fraction (|C| ≤ ½);
        'substep': plain sub-stepping with |C| ≤ ``courant_max``.
    courant_max : float
        Largest Courant number of a 'substep' sub-step (≤ 1 for the TVD property).
    p_target : float
        Probability of the interval [lower, upper] (Eq. 31).
    pdf_times : array_like of float, optional
        Times (s) at which to keep p(z, t) (nearest step).
    pdf_every : int, optional
        Also keep p(z, t) every ``pdf_every`` steps (for display).
    pdf_bins : int or None
        Number of equal bins of the stored PDF across the grid (None: the grid's own cells).
    t0 : float
        Time of the first sample, s.
    band_tolerance : float
        Cell mass (of a unit packet) below which a packet's edge cells are cut to exactly 0.
    density : {'gdee', 'kernel'}
        The density estimate (above). For 'kernel' the grid arguments, ``zdot``, ``limiter``,
        ``stepping``, ``courant_max`` and ``band_tolerance`` do not apply: the stored PDF has
        ``pdf_bins`` equal bins over the range widened by ``margin``.
    coordinates : ndarray, shape (n_points, s), optional
        For 'kernel': the points in independent unit-cube coordinates (``Φ(PointSet.standard_normal)``),
        where each point's nearest neighbours are found.
    width_factor : float
        For 'kernel': c of the kernel width c · std of the neighbours' response differences.
    n_neighbours : int, optional
        For 'kernel': neighbours per point (default 2s).
    correct_variance : bool
        For 'kernel': shrink the kernel centres toward the mean so that the density's variance
        is the point set's Σ P_q (z_q − μ)² (default); False keeps the centres at z_q(t), and the
        density's variance (reported as ``std``) exceeds it by Σ P_q h_q².

    Returns
    -------
    PdemResult
    """
    z, p = _check_series(z, probability)
    _check_dt(dt)
    if density not in DENSITIES:
        raise ValueError(f"density: expected one of {DENSITIES} (got {density!r})")
    if density == "kernel":
        if coordinates is None:
            raise ValueError("coordinates: the kernel density needs the points' design coordinates (n_points, s)")
        coordinates = np.asarray(coordinates, dtype=float)
        if coordinates.shape[0] != z.shape[0]:
            raise ValueError(f"coordinates: expected {z.shape[0]} rows (one per point), got {coordinates.shape[0]}")
        span = (float(z.min()), float(z.max())) if z_range is None else (float(z_range[0]), float(z_range[1]))
        return _solve_kernel(z, p, dt, t0, span, design_neighbours(coordinates, n_neighbours),
                             width_factor=width_factor, correct_variance=correct_variance, margin=margin, p_target=p_target, pdf_times=pdf_times,
                             pdf_every=pdf_every, pdf_bins=pdf_bins)
    if zdot is None:
        step_velocity = np.diff(z, axis=1) / dt
    else:
        zdot = np.asarray(zdot, dtype=float)
        if zdot.shape != z.shape:
            raise ValueError(f"zdot: expected the shape of z {z.shape}, got {zdot.shape}")
        if not np.all(np.isfinite(zdot)):
            raise ValueError("zdot: contains NaN or infinite values")
        step_velocity = 0.5 * (zdot[:, :-1] + zdot[:, 1:])
    span = (float(z.min()), float(z.max())) if z_range is None else (float(z_range[0]), float(z_range[1]))
    return _solve(
        z[:, 0],
        step_velocity,
        p,
        dt,
        t0,
        span,
        _largest_spread(z, p),
        n_cells=n_cells,
        dz=dz,
        cells_per_std=cells_per_std,
        margin=margin,
        limiter=limiter,
        stepping=stepping,
        courant_max=courant_max,
        p_target=p_target,
        pdf_times=pdf_times,
        pdf_every=pdf_every,
        pdf_bins=pdf_bins,
        band_tolerance=band_tolerance,
    )


def extreme_value_distribution(
    z: np.ndarray,
    probability: np.ndarray,
    dt: float,
    *,
    window: tuple[float, float] | None = None,
    limits=(),
    n_cells: int | None = None,
    cells_per_std: float = DEFAULT_CELLS_PER_STD,
    margin: float = 0.1,
    limiter: Limiter = "superbee",
    pdf_bins: int | None = 400,
    t0: float = 0.0,
    band_tolerance: float = 1e-14,
    sided: Sided = "two",
) -> ExtremeValueResult:
    """Distribution of W = max over a window of |Z| (or of Z) by PDEM of the running maximum.

    The equivalent extreme-value process M(t) = max_{t_start ≤ τ ≤ t} |Z(θ_q, τ)| is, for each
    point, a non-decreasing history starting at |Z(t_start)|; its GDEE (velocity: the increments of
    M over each step) is solved like any response, and the PDF at t_end is the PDF of W. Then
    P(W > limit) = 1 − F_W(limit).

    ``sided='upper'`` is for a limit that is one-sided, Z > limit (the unloading ratio ΔP/P > 0.6
    counts unloading, the derailment coefficient Q/P > 0.8 its signed value): then M is the running
    maximum of the signed Z, and a response that only crosses −limit never exceeds.

    Parameters
    ----------
    z : ndarray, shape (n_points, nt)
        Full-rate response histories.
    probability : ndarray, shape (n_points,)
    dt : float
        s.
    window : (float, float), optional
        (t_start, t_end) in s (default the whole series), e.g. the passage of the random zone.
    limits : array_like of float
        Limits for the exceedance probabilities (response unit; compared with |Z|, or with Z when
        ``sided='upper'``).
    n_cells, cells_per_std, margin, limiter, pdf_bins, band_tolerance
        As for :func:`solve_gdee`.
    t0 : float
        Time of the first sample, s.

    Returns
    -------
    ExtremeValueResult
    """
    z, p = _check_series(z, probability)
    _check_dt(dt)
    nt = z.shape[1]
    if window is None:
        k0, k1 = 0, nt - 1
    else:
        k0 = int(round((window[0] - t0) / dt))
        k1 = int(round((window[1] - t0) / dt))
        if not 0 <= k0 < k1 < nt:
            raise ValueError(
                f"window: {tuple(window)} s must lie inside the series [{t0}, {t0 + (nt - 1) * dt}] s "
                "with t_end > t_start"
            )
    if sided not in SIDES:
        raise ValueError(f"sided: expected one of {SIDES} (got {sided!r})")
    window_values = z[:, k0 : k1 + 1]
    running_max = np.maximum.accumulate(np.abs(window_values) if sided == "two" else window_values, axis=1)
    extremes = running_max[:, -1]
    span = (float(running_max.min()), float(extremes.max()))
    if not span[1] > span[0]:
        # Every point's running maximum is one value (e.g. a one-sided limit of a response that
        # never rises above its start): W is that value; the grid only needs to hold it.
        half = 1e-6 * max(float(np.abs(window_values).max()), 1e-300) or 1e-300
        span = (span[0] - half, span[1] + half)
    running = _solve(
        running_max[:, 0],
        np.diff(running_max, axis=1) / dt,
        p,
        dt,
        t0 + k0 * dt,
        span,
        _largest_spread(running_max, p),
        n_cells=n_cells,
        dz=None,
        cells_per_std=cells_per_std,
        margin=margin,
        limiter=limiter,
        stepping="shift",
        courant_max=0.95,
        p_target=DEFAULT_P_TARGET,
        pdf_times=[t0 + k1 * dt],
        pdf_every=None,
        pdf_bins=pdf_bins,
        band_tolerance=band_tolerance,
    )
    pdf = running.pdf[-1]
    width = running.pdf_dz
    bin_mass = pdf * width
    edges = np.concatenate([running.pdf_z - 0.5 * width, [running.pdf_z[-1] + 0.5 * width]])
    cdf = np.concatenate([[0.0], np.cumsum(bin_mass)]) / bin_mass.sum()
    limits_array = np.atleast_1d(np.asarray(limits, dtype=float))
    exceedance = 1.0 - np.interp(limits_array, edges, cdf, left=0.0, right=1.0)
    return ExtremeValueResult(
        z=running.pdf_z,
        pdf=pdf,
        cdf_edges=edges,
        cdf=cdf,
        mean=float(running.mean[-1]),
        std=float(running.std[-1]),
        limits=limits_array,
        exceedance=exceedance,
        point_extremes=extremes,
        window=(t0 + k0 * dt, t0 + k1 * dt),
        running=running,
        sided=sided,
    )
