"""EN 12299 mean comfort, standard (simplified) method N_MV, from car-body floor accelerations.

    N_MV = 6 · sqrt( (a_XP95^Wd)² + (a_YP95^Wd)² + (a_ZP95^Wb)² )

a_{·P95}^{W} is the 95th percentile of the rms values over consecutive 5 s blocks of the
acceleration (m/s²) weighted by W: Wd for the longitudinal X and lateral Y directions, Wb for the
vertical Z. The standard takes 60 blocks (5 min); a shorter record gives the percentile of the
blocks it holds (at least one). Scale: N < 1 very comfortable, 1–2 comfortable, 2–4 medium,
4–5 uncomfortable, > 5 very uncomfortable.

The weightings are ISO 8041's (those of ISO 2631-1 and -4 that EN 12299 uses), each the product
of a band limit, an acceleration–velocity transition and an upward step, s = j·2πf:

    H_h = s² / (s² + ω1 s/Q1 + ω1²)                 (high pass, f1 = 0.4 Hz, Q1 = 1/√2)
    H_l = ω2² / (s² + ω2 s/Q2 + ω2²)                (low pass, f2 = 100 Hz, Q2 = 1/√2)
    H_t = (1 + s/ω3) / (1 + s/(Q4 ω4) + s²/ω4²)     (transition)
    H_s = K · (1 + s/(Q5 ω5) + s²/ω5²) / (1 + s/(Q6 ω6) + s²/ω6²) · (ω5/ω6)²   (upward step)

Wb: f3 = f4 = 16 Hz, Q4 = 0.55, f5 = 2.5 Hz, Q5 = 0.9, f6 = 4 Hz, Q6 = 0.95, K = 1.024;
Wd: f3 = f4 = 2 Hz, Q4 = 0.63, no step, K = 1.

The weighting is applied in the frequency domain (the record's Fourier lines, mean removed, times
H(f)): the index depends on the weighted rms only, which this gives exactly for the record's
lines (a causal recursive filter would add its start transient and, through the bilinear map, a
frequency warp).
"""

from __future__ import annotations

from typing import Literal

import numpy as np

Weighting = Literal["Wb", "Wd"]

#: (f3, f4, Q4, f5, Q5, f6, Q6, K) of each weighting (ISO 8041 Table; f5 = f6 = None: no step).
WEIGHTINGS: dict[str, tuple[float, float, float, float | None, float, float | None, float, float]] = {
    "Wb": (16.0, 16.0, 0.55, 2.5, 0.9, 4.0, 0.95, 1.024),
    "Wd": (2.0, 2.0, 0.63, None, 1.0, None, 1.0, 1.0),
}
#: Band limits (f1, Q1, f2, Q2) of every weighting.
BAND = (0.4, 1.0 / np.sqrt(2.0), 100.0, 1.0 / np.sqrt(2.0))
#: Block length of the rms values, s.
BLOCK_SECONDS = 5.0
#: The weighting of each direction in N_MV.
DIRECTION_WEIGHTING = {"x": "Wd", "y": "Wd", "z": "Wb"}


def weighting_response(frequency: np.ndarray, weighting: Weighting) -> np.ndarray:
    """H(j·2πf) of an EN 12299 / ISO 8041 weighting (complex, dimensionless), any shape.

    Parameters
    ----------
    frequency : ndarray
        f, Hz (≥ 0).
    weighting : {'Wb', 'Wd'}
    """
    if weighting not in WEIGHTINGS:
        raise ValueError(f"weighting: expected one of {sorted(WEIGHTINGS)} (got {weighting!r})")
    f3, f4, q4, f5, q5, f6, q6, gain = WEIGHTINGS[weighting]
    f1, q1, f2, q2 = BAND
    s = 2j * np.pi * np.asarray(frequency, dtype=float)
    w1, w2, w3, w4 = (2 * np.pi * f for f in (f1, f2, f3, f4))
    response = s**2 / (s**2 + w1 * s / q1 + w1**2) * w2**2 / (s**2 + w2 * s / q2 + w2**2)
    response = response * (1 + s / w3) / (1 + s / (q4 * w4) + s**2 / w4**2)
    if f5 is not None and f6 is not None:
        w5, w6 = 2 * np.pi * f5, 2 * np.pi * f6
        response = response * (1 + s / (q5 * w5) + s**2 / w5**2) / (1 + s / (q6 * w6) + s**2 / w6**2) * (w5 / w6) ** 2
    return gain * response


def weighted(acceleration: np.ndarray, dt: float, weighting: Weighting) -> np.ndarray:
    """The weighted acceleration (m/s²) of histories along the last axis (mean removed)."""
    a = np.asarray(acceleration, dtype=float)
    if not dt > 0:
        raise ValueError(f"dt: must be > 0 (got {dt})")
    n = a.shape[-1]
    lines = np.fft.rfft(a - a.mean(axis=-1, keepdims=True), axis=-1)
    frequency = np.fft.rfftfreq(n, dt)
    return np.fft.irfft(lines * weighting_response(frequency, weighting), n=n, axis=-1)


def block_rms_p95(acceleration: np.ndarray, dt: float, weighting: Weighting,
                  block_seconds: float = BLOCK_SECONDS) -> np.ndarray:
    """a_P95^W: the 95th percentile (linear interpolation) of the weighted rms over whole blocks.

    Parameters
    ----------
    acceleration : ndarray, shape (..., nt)
        m/s², sampled every ``dt`` s.

    Returns
    -------
    ndarray, shape (...)
        m/s².

    Raises
    ------
    ValueError
        If the record is shorter than one block.
    """
    a = weighted(acceleration, dt, weighting)
    per_block = int(round(block_seconds / dt))
    blocks = a.shape[-1] // per_block
    if blocks < 1:
        raise ValueError(f"the record ({a.shape[-1] * dt:.3g} s) is shorter than one {block_seconds:g} s block")
    cut = a[..., :blocks * per_block].reshape(*a.shape[:-1], blocks, per_block)
    rms = np.sqrt(np.mean(cut**2, axis=-1))
    return np.percentile(rms, 95.0, axis=-1)


def comfort_index_nmv(accelerations: dict[str, np.ndarray], dt: float,
                      block_seconds: float = BLOCK_SECONDS) -> np.ndarray:
    """N_MV = 6 · sqrt(Σ_direction (a_P95^W)²) of floor accelerations by direction.

    Parameters
    ----------
    accelerations : mapping
        Direction ('x', 'y', 'z') → histories (..., nt) in m/s², every one of the same shape; a
        direction left out counts as no vibration (the vertical model has z only).
    dt : float
        Sampling interval, s.

    Returns
    -------
    ndarray, shape (...)
        N_MV (dimensionless).
    """
    if not accelerations or any(d not in DIRECTION_WEIGHTING for d in accelerations):
        raise ValueError(f"accelerations: give some of the directions {sorted(DIRECTION_WEIGHTING)}")
    total = sum(block_rms_p95(a, dt, DIRECTION_WEIGHTING[d], block_seconds) ** 2  # type: ignore[arg-type]
                for d, a in accelerations.items())
    return 6.0 * np.sqrt(total)
