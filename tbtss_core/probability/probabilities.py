"""Assigned probabilities P_q of representative points (paper Eq. 19; parameters.md §6.2).

``P_q`` is the probability of the Voronoi cell of point q. It is estimated by drawing a large
auxiliary sample of the random vector and counting, for each point, the samples nearest to it.
The auxiliary sample is drawn i.i.d. N(0, 1) in the *independent standard-normal space* (the
``y = Φ⁻¹(u)`` of the design, before the Cholesky step). The cells are taken there, or (what
``sample_points`` does) in the space of each coordinate's own marginal, standardised
(:func:`marginal_space`): identical for normal marginals, and the physical cells for a lognormal,
truncated-normal or uniform one, whose points would otherwise not sit at their cells' centres.

Nearest-point search: chunks of the auxiliary sample against all points with one matrix product
(``|a − b|² = |a|² − 2 a·b + |b|²``, the ``|a|²`` term dropped since it does not change the
argmin), then an argmin per row. The cost is M·n·s multiply-adds (M auxiliary samples, n points,
s dimensions): 6.4e9 for M = 1e6, n = 400, s = 16. A KD-tree does not help at s = 16 with
n = 400: its depth is about log2(n / leaf) ≈ 5, so most dimensions are never split and the query
visits most leaves (measured in docs/probability.md).
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import numpy as np
from scipy import special, stats


def dimension_marginals(random_parameters) -> list[Any]:
    """The marginal of each design dimension as a frozen ``scipy.stats`` distribution, length s.

    A random type's dimensions carry its marginal; a random field's Karhunen–Loève terms are
    standard normals; a random input (``RandomParameters.inputs``) its own marginal.
    """
    out: list[Any] = []
    for name, block in random_parameters._slices():
        spec = random_parameters.type_spec(name)
        marginal = stats.norm() if spec.field is not None else spec.marginal()
        out.extend([marginal] * (block.stop - block.start))
    out.extend(spec.marginal() for spec in random_parameters.inputs.values())
    return out


def marginal_space(random_parameters) -> Callable[[np.ndarray], np.ndarray]:
    """The map from independent standard normals y (m, s) to each coordinate's own marginal space.

    Coordinate i goes to (F_i⁻¹(Φ(y_i)) − μ_i)/σ_i with F_i, μ_i, σ_i the marginal of its dimension
    (:func:`dimension_marginals`: a type's, a random input's; a random field's KL term is a standard
    normal): for a normal marginal this is y_i itself; for a lognormal, truncated-normal or uniform
    one the cells are those of the physical values, each dimension on its own standard-deviation scale.
    """
    columns = []
    sources = [(random_parameters.type_spec(name), block) for name, block in random_parameters._slices()]
    start = random_parameters.dimension - len(random_parameters.inputs)
    sources += [(spec, slice(start + k, start + k + 1)) for k, spec in enumerate(random_parameters.inputs.values())]
    for spec, block in sources:
        if getattr(spec, "field", None) is None and spec.distribution != "normal":
            marginal = spec.marginal()
            columns.append((block, spec.from_standard_normal, float(marginal.mean()), float(marginal.std())))

    def to_space(y: np.ndarray) -> np.ndarray:
        out = np.array(y, dtype=float, copy=True)
        for block, from_standard_normal, mean, std in columns:
            out[:, block] = (from_standard_normal(out[:, block]) - mean) / std
        return out

    return to_space


def exact_cell_probabilities_1d(values: np.ndarray, marginal) -> np.ndarray:
    """Voronoi-cell probabilities of points on a line, exactly: the marginal's mass between midpoints.

    In one dimension the cells in the marginal space (standardised or not) are the intervals between
    the midpoints of neighbouring physical values, so P_q = F(m_{q+½}) − F(m_{q−½}).

    Parameters
    ----------
    values : ndarray, shape (n,)
        Physical values of the points (any order; equal values share their cell equally).
    marginal : frozen scipy.stats distribution

    Returns
    -------
    ndarray, shape (n,), summing to 1
    """
    x = np.asarray(values, dtype=float)
    order = np.argsort(x, kind="stable")
    sorted_x = x[order]
    edges = np.concatenate([[0.0], marginal.cdf(0.5 * (sorted_x[1:] + sorted_x[:-1])), [1.0]])
    cells = np.diff(edges)
    out = np.empty_like(x)
    out[order] = cells
    return out / out.sum()


def voronoi_probabilities(
    standard_normal_points: np.ndarray,
    n_samples: int = 1_000_000,
    seed: int | np.random.SeedSequence | list[int] = 0,
    chunk_size: int | None = None,
    to_space: Callable[[np.ndarray], np.ndarray] | None = None,
) -> np.ndarray:
    """Voronoi-cell probabilities by nearest-point counting of an i.i.d. standard-normal sample.

    Parameters
    ----------
    standard_normal_points : ndarray, shape (n, s)
        The representative points in the independent standard-normal space.
    to_space : callable, optional
        Maps values of that space, shape (m, s), to the space in which the cells are taken (e.g.
        each coordinate through its own marginal, standardised: :func:`marginal_space`); applied
        to the points and to every auxiliary sample. Default: the standard-normal space itself.
    n_samples : int
        Size M of the auxiliary sample; the standard error of each P_q is about
        sqrt(P_q (1 − P_q) / M).
    seed : int or SeedSequence entropy
        Seed of the auxiliary sample.
    chunk_size : int, optional
        Auxiliary samples per matrix product (memory ~ 8 · chunk_size · n bytes); default about
        2²¹ / n (16 MB of scores).

    Returns
    -------
    ndarray, shape (n,)
        Cell probabilities, summing to 1 exactly (counts / M).
    """
    points = np.ascontiguousarray(standard_normal_points, dtype=float)
    if points.ndim != 2 or points.shape[0] < 1:
        raise ValueError(f"standard_normal_points: expected shape (n, s), got {points.shape}")
    if to_space is not None:
        points = np.ascontiguousarray(to_space(points), dtype=float)
    if not isinstance(n_samples, (int, np.integer)) or n_samples < 1:
        raise ValueError(f"n_samples: must be a positive integer (got {n_samples!r})")
    n, s = points.shape
    if chunk_size is None:
        chunk_size = max(1024, 2**21 // n)
    if chunk_size < 1:
        raise ValueError(f"chunk_size: must be positive (got {chunk_size})")
    rng = np.random.default_rng(seed)
    squared_norms = np.einsum("ij,ij->i", points, points)
    counts = np.zeros(n, dtype=np.int64)
    remaining = int(n_samples)
    while remaining > 0:
        m = min(chunk_size, remaining)
        sample = rng.standard_normal((m, s))
        if to_space is not None:
            sample = to_space(sample)
        # argmin_q |a − b_q|² = argmin_q (|b_q|² − 2 a·b_q)
        scores = sample @ points.T
        scores *= -2.0
        scores += squared_norms
        counts += np.bincount(np.argmin(scores, axis=1), minlength=n)
        remaining -= m
    return counts / float(n_samples)


def gf_rearrange(correlated_normal: np.ndarray, probability: np.ndarray) -> np.ndarray:
    """GF-discrepancy rearrangement of the marginals (parameters.md §6.2, SelectPoint_GF version).

    Each coordinate is moved to the target quantile of its P-weighted empirical rank,
    ``x_new = F⁻¹(Σ_{q'} P_{q'} 1(x_{q'} ≤ x_q) − ½ P_q)``; in the standard-normal marginal space
    ``F⁻¹ = Φ⁻¹``. The ranks, and so the dependence structure, are kept; afterwards each marginal's
    GF-discrepancy is max_q P_q / 2, its smallest possible value.

    Parameters
    ----------
    correlated_normal : ndarray, shape (n, s)
        Points in the correlated standard-normal space (standard-normal marginals).
    probability : ndarray, shape (n,)

    Returns
    -------
    ndarray, shape (n, s)
    """
    z = np.asarray(correlated_normal, dtype=float)
    p = np.asarray(probability, dtype=float)
    order = np.argsort(z, axis=0, kind="stable")
    weights = p[order]
    target = np.cumsum(weights, axis=0) - 0.5 * weights
    out = np.empty_like(z)
    np.put_along_axis(out, order, special.ndtri(np.clip(target, 1e-300, 1.0 - 1e-16)), axis=0)
    return out
