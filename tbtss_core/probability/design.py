"""Point designs: representative points of the random parameters and their probabilities.

``sample_points(random_parameters, n, seed, method, probabilities)`` is the one design function
(SALib's ``sample(problem, n, seed)`` shape): it knows nothing of the simulation. Unit-hypercube
sets (parameters.md §6.3):

- ``gp``: Hua–Wang good points, the paper's Eq. 16 as reconstructed in §6.3,
  χ_{i,q} = {q · Y^{i/(s+1)}}, q = 1…n, i = 1…s, Y a prime (default 2);
- ``glp``: Korobov rank-1 lattice, centred, x_{k,j} = {(2k h_j − 1)/(2n)}, h = (1, a, a², …) mod n,
  with the generator a searched to minimise the centred L2 discrepancy for this n and s;
- ``sobol``: scrambled Sobol (scipy.stats.qmc), n must be a power of 2;
- ``halton``: scrambled Halton (scipy.stats.qmc);
- ``random``: i.i.d. uniform (plain Monte Carlo);
- ``grid``: the centred 1-D grid χ_q = (q − ½)/n, for a single random variable;
- ``gf``: a GF-discrepancy-minimising set (Chen, Yang & Li 2016): a base set (``gf_base``, default
  the GLP lattice) relocated through the marginals' P-weighted empirical CDFs
  (:func:`gf_point_set`).

The unit points are mapped to physical values by :meth:`RandomParameters.transform` (Eq. 17–18).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from functools import cached_property, lru_cache
from typing import Any, Literal

import numpy as np
from scipy import special
from scipy.stats import qmc

from .discrepancy import _squared_centered_discrepancy, gf_discrepancy, squared_centered_discrepancy
from .options import DESIGN_METHODS, GF_BASES, DesignMethod  # noqa: F401  (re-exported)
from .probabilities import (
    dimension_marginals,
    exact_cell_probabilities_1d,
    gf_rearrange,
    marginal_space,
    voronoi_probabilities,
)
from .random_parameters import RandomParameters

ProbabilityMethod = Literal["equal", "voronoi"]

# Machine-epsilon clip so that Φ⁻¹ stays finite for any generator's output.
_UNIT_EPS = 2.0**-53

# Multiply-adds allowed for an exhaustive CD2 search of the Korobov generator (a few seconds).
_GLP_SEARCH_BUDGET = 3.0e9


def good_point_set(n: int, s: int, prime: int = 2) -> np.ndarray:
    """Good-point (gp) set of Eq. 16 as reconstructed in parameters.md §6.3.

    χ_{i,q} = q·Y^{i/(s+1)} − int(q·Y^{i/(s+1)}), q = 1…n, i = 1…s.

    Parameters
    ----------
    n, s : int
        Number of points and dimension.
    prime : int
        Y, a prime number.

    Returns
    -------
    ndarray, shape (n, s)
        Points in (0, 1).
    """
    _check_count(n, s)
    if prime < 2 or any(prime % d == 0 for d in range(2, int(math.isqrt(prime)) + 1)):
        raise ValueError(f"gp_prime: must be a prime number (got {prime})")
    gamma = float(prime) ** (np.arange(1, s + 1) / (s + 1.0))
    q = np.arange(1, n + 1, dtype=float)[:, None]
    product = q * gamma[None, :]
    return product - np.floor(product)


def korobov_lattice(n: int, s: int, generator: int) -> np.ndarray:
    """Centred Korobov rank-1 lattice: x_{k,j} = {(2k h_j − 1)/(2n)}, h_j = a^(j−1) mod n.

    Returns
    -------
    ndarray, shape (n, s)
        Points in (0, 1).
    """
    _check_count(n, s)
    h = _korobov_vector(n, s, generator)
    k = np.arange(1, n + 1, dtype=np.int64)[:, None]
    return ((2 * k * h[None, :] - 1) % (2 * n)) / (2.0 * n)


def _korobov_vector(n: int, s: int, generator: int) -> np.ndarray:
    h = np.empty(s, dtype=np.int64)
    value = 1
    for j in range(s):
        h[j] = value
        value = (value * generator) % n
    return h


def _wraparound_discrepancy_of_lattice(n: int, s: int, generator: int) -> float:
    # A rank-1 lattice is closed under differences, so the O(n² s) wrap-around L2 discrepancy
    # reduces to O(n s); it ranks generators when the exact CD2 search would be too long.
    h = _korobov_vector(n, s, generator)
    x = (np.arange(n, dtype=np.int64)[:, None] * h[None, :] % n) / float(n)
    return float(np.prod(1.5 - x * (1.0 - x), axis=1).mean() - (4.0 / 3.0) ** s)


@lru_cache(maxsize=128)
def glp_generator(n: int, s: int) -> int:
    """Korobov generator a minimising the centred L2 discrepancy of the centred lattice (n, s).

    Every a in [2, n − 1] coprime to n is tried (ties go to the smaller a) as long as the cost
    (candidates · n² · s / 2 multiply-adds) stays within a few seconds; beyond that the candidates
    are first ranked by the wrap-around discrepancy (exact in O(n s) for a lattice) and the CD2 is
    evaluated on the best of them. Deterministic, so the in-memory cache is the only cache needed.

    Returns
    -------
    int
        The generator (1 when s = 1 or n ≤ 2, where there is no choice).
    """
    _check_count(n, s)
    if s == 1 or n <= 3:
        return 1
    candidates = [a for a in range(2, n) if math.gcd(a, n) == 1]
    cost_each = 0.5 * n * n * s
    if len(candidates) * cost_each > _GLP_SEARCH_BUDGET:
        keep = max(8, int(_GLP_SEARCH_BUDGET // cost_each))
        ranked = sorted(candidates, key=lambda a: (_wraparound_discrepancy_of_lattice(n, s, a), a))
        candidates = sorted(ranked[:keep])
    best_a, best_value = candidates[0], math.inf
    for a in candidates:
        value = _squared_centered_discrepancy(korobov_lattice(n, s, a))
        if value < best_value - 1e-15:
            best_a, best_value = a, value
    return best_a


def unit_points(
    method: str, n: int, s: int, seed: int, *, gp_prime: int = 2
) -> tuple[np.ndarray, dict[str, Any]]:
    """A point set in the unit hypercube.

    Parameters
    ----------
    method : {'gp', 'glp', 'sobol', 'halton', 'random', 'grid'}
    n, s : int
        Number of points and dimension.
    seed : int
        Seed of the scrambled and random sets (recorded; unused by gp, glp and grid).
    gp_prime : int
        Y of the gp set.

    Returns
    -------
    points : ndarray, shape (n, s)
        Values in (0, 1).
    details : dict
        What defines the set beyond (method, n, s, seed), e.g. the GLP generator.
    """
    _check_count(n, s)
    details: dict[str, Any] = {}
    if method == "gp":
        u = good_point_set(n, s, gp_prime)
        details["gp_prime"] = gp_prime
    elif method == "glp":
        a = glp_generator(n, s)
        u = korobov_lattice(n, s, a)
        details["glp_generator"] = a
    elif method == "sobol":
        m = int(round(math.log2(n))) if n >= 1 else 0
        if 2**m != n:
            raise ValueError(f"n: the Sobol design needs a power of 2 (got {n}; nearest {2 ** max(m, 0)})")
        u = qmc.Sobol(d=s, scramble=True, rng=seed).random_base2(m)
        details["scrambled"] = True
    elif method == "halton":
        u = qmc.Halton(d=s, scramble=True, rng=seed).random(n)
        details["scrambled"] = True
    elif method == "random":
        u = np.random.default_rng(seed).random((n, s))
    elif method == "grid":
        if s != 1:
            raise ValueError(f"method: the centred grid is for a single random variable (s = {s})")
        u = ((np.arange(1, n + 1) - 0.5) / n)[:, None]
    elif method == "gf":
        raise ValueError("method: 'gf' relocates a base set and has no unit points of its own; use "
                         "sample_points(..., method='gf', gf_base=...)")
    else:
        raise ValueError(f"method: unknown design {method!r}; expected one of {DESIGN_METHODS}")
    return np.clip(u, _UNIT_EPS, 1.0 - _UNIT_EPS), details


def _check_count(n: Any, s: Any) -> None:
    if not isinstance(n, (int, np.integer)) or isinstance(n, bool) or n < 1:
        raise ValueError(f"n: the number of points must be a positive integer (got {n!r})")
    if not isinstance(s, (int, np.integer)) or isinstance(s, bool) or s < 1:
        raise ValueError(f"s: the dimension must be a positive integer (got {s!r})")


@dataclass(frozen=True)
class PointSet:
    """Representative points of the random parameters with their assigned probabilities.

    Attributes
    ----------
    theta : ndarray, shape (n, s)
        Physical values, SI (N/m or N*s/m per ``parameter_units``).
    probability : ndarray, shape (n,)
        Assigned probabilities P_q, summing to 1.
    parameter_names, parameter_units : list of str, length s
        ``TYPE[i]`` (or ``TYPE`` for a shared type) and "N/m" or "N*s/m".
    method : str
        Design method.
    seed : int
        Seed of the design (and, through ``details['voronoi_seed']``, of the Voronoi sample).
    gf_discrepancy : float
        GF-discrepancy of the weighted set (max over dimensions of the weighted marginal KS distance).
    unit_points : ndarray, shape (n, s)
        The unit-hypercube set the points came from.
    standard_normal : ndarray, shape (n, s)
        The points in the independent standard-normal space (before Cholesky).
    random_parameters : RandomParameters
    probabilities : str
        'equal' or 'voronoi'.
    details : dict
        GLP generator, gp prime, Voronoi sample size and seed, whether rearranged.
    """

    theta: np.ndarray
    probability: np.ndarray
    parameter_names: list[str]
    parameter_units: list[str]
    method: str
    seed: int
    gf_discrepancy: float
    unit_points: np.ndarray
    standard_normal: np.ndarray
    random_parameters: RandomParameters
    probabilities: str
    details: dict[str, Any] = field(default_factory=dict)

    @property
    def n_points(self) -> int:
        """n."""
        return int(self.theta.shape[0])

    @cached_property
    def squared_centered_discrepancy(self) -> float:
        """CD2² of the unit-hypercube set (before any rearrangement)."""
        return squared_centered_discrepancy(self.unit_points)

    def fields(self, q: int) -> dict[str, np.ndarray]:
        """Per-section values of point ``q`` for ``simulate(fields=...)``: ``{type: array (N,)}``, SI."""
        if not 0 <= q < self.n_points:
            raise IndexError(f"q: point index {q} is out of range [0, {self.n_points})")
        return self.random_parameters.fields(self.theta[q])


def sample_points(
    random_parameters: RandomParameters,
    n: int,
    seed: int,
    method: DesignMethod = "glp",
    probabilities: ProbabilityMethod = "equal",
    *,
    gp_prime: int = 2,
    voronoi_samples: int = 1_000_000,
    gf_rearrangement: bool = False,
    gf_base: str = "glp",
    gf_rounds: int = 2,
    gf_match_moments: bool = True,
) -> PointSet:
    """Representative points of the random parameters and their assigned probabilities.

    Parameters
    ----------
    random_parameters : RandomParameters
        Which types are random, their marginals and correlation.
    n : int
        Number of points (a power of 2 for 'sobol').
    seed : int
        Seed of the scrambled/random designs and of the Voronoi auxiliary sample (recorded).
    method : {'gp', 'glp', 'sobol', 'halton', 'random', 'grid', 'gf'}
        Unit-hypercube design; 'grid' only for a single random variable; 'gf' the
        GF-discrepancy-minimising relocation of ``gf_base`` (:func:`gf_point_set`).
    probabilities : {'equal', 'voronoi'}
        P_q = 1/n, or Voronoi-cell probabilities, the cells taken in each coordinate's own
        marginal space (standardised; for normal marginals the independent standard-normal space).
    gp_prime : int
        Y of the gp set (Eq. 16).
    voronoi_samples : int
        Auxiliary sample size M for 'voronoi'.
    gf_rearrangement : bool
        Rearrange the marginals with the P-weighted empirical CDF (parameters.md §6.2) after the
        probabilities are assigned; the probabilities are kept.
    gf_base : {'glp', 'gp', 'sobol', 'halton', 'random'}
        The set a 'gf' design starts from.
    gf_rounds : int
        Relocation rounds of a 'gf' design with Voronoi probabilities (each: cell probabilities, then
        the P-weighted relocation); with equal probabilities one relocation is the minimum.
    gf_match_moments : bool
        Standardise each coordinate of a 'gf' set in the standard-normal space after the relocation, so
        that its P-weighted mean and variance are exactly 0 and 1 (:func:`gf_point_set`).

    Returns
    -------
    PointSet
    """
    if not isinstance(random_parameters, RandomParameters):
        raise TypeError("random_parameters: expected a RandomParameters (validate the spec first)")
    if not isinstance(seed, (int, np.integer)) or isinstance(seed, bool) or seed < 0:
        raise ValueError(f"seed: must be a non-negative integer (got {seed!r})")
    if probabilities not in ("equal", "voronoi"):
        raise ValueError(f"probabilities: expected 'equal' or 'voronoi' (got {probabilities!r})")
    s = random_parameters.dimension
    factor = random_parameters.cholesky_factor()
    if method == "gf":
        if gf_base not in GF_BASES:
            raise ValueError(f"gf_base: expected one of {GF_BASES} (got {gf_base!r})")
        u, details = unit_points(gf_base, n, s, int(seed), gp_prime=gp_prime)
        details["gf_base"] = gf_base
    else:
        u, details = unit_points(method, n, s, int(seed), gp_prime=gp_prime)
    y = special.ndtri(u)
    z = y @ factor
    assign = _probability_assignment(random_parameters, probabilities, int(seed), voronoi_samples, details)
    if method == "gf":
        z, probability = gf_point_set(z, factor, assign, probabilities, gf_rounds, details,
                                      match_moments=gf_match_moments)
        y = np.linalg.solve(factor.T, z.T).T
    else:
        probability = assign(y, z)
    if gf_rearrangement:
        z = gf_rearrange(z, probability)
        y = np.linalg.solve(factor.T, z.T).T
        details["gf_rearranged"] = True
    theta = random_parameters.to_physical(z)
    return PointSet(
        theta=theta,
        probability=probability,
        parameter_names=random_parameters.parameter_names,
        parameter_units=random_parameters.parameter_units,
        method=method,
        seed=int(seed),
        gf_discrepancy=float(gf_discrepancy(special.ndtr(z), probability)),
        unit_points=u,
        standard_normal=y,
        random_parameters=random_parameters,
        probabilities=probabilities,
        details=details,
    )


def _probability_assignment(random_parameters: RandomParameters, probabilities: str, seed: int,
                            voronoi_samples: int, details: dict[str, Any]):
    """The function (y, z) → P_q of a design: equal, or Voronoi cells in each marginal's space.

    In one dimension the cells are computed exactly (the marginal's mass between the midpoints of
    neighbouring physical values); otherwise by nearest-point counting of ``voronoi_samples``
    auxiliary standard normals. ``details`` records which.
    """
    if probabilities == "equal":
        return lambda y, z: np.full(y.shape[0], 1.0 / y.shape[0])
    voronoi_seed = [seed, 1]
    if random_parameters.dimension == 1:
        marginal = dimension_marginals(random_parameters)[0]
        details.update(voronoi_samples=0, voronoi_space="marginal", voronoi_exact=True)
        return lambda y, z: exact_cell_probabilities_1d(random_parameters.to_physical(z)[:, 0], marginal)
    details.update(voronoi_samples=int(voronoi_samples), voronoi_seed=voronoi_seed, voronoi_space="marginal")
    to_space = marginal_space(random_parameters)
    return lambda y, z: voronoi_probabilities(y, voronoi_samples, seed=voronoi_seed, to_space=to_space)


def gf_point_set(correlated_normal: np.ndarray, factor: np.ndarray, assign, probabilities: str, rounds: int,
                 details: dict[str, Any], *, match_moments: bool = True) -> tuple[np.ndarray, np.ndarray]:
    """GF-discrepancy-minimising relocation of a point set (Chen, Yang & Li 2016, Struct. Safety 59).

    The GF-discrepancy D_GF = max_j sup_x |F̃_j(x) − F_j(x)| (F̃_j the P-weighted empirical marginal
    CDF) bounds the error of every marginal's integrals. For probabilities P held fixed it is smallest,
    max_q P_q / 2, when each coordinate sits at x_new = F⁻¹(Σ_{q'} P_{q'} 1(x_{q'} ≤ x_q) − ½P_q)
    (:func:`gf_rearrange`; the ranks, so the dependence structure, are kept); over P it is smallest
    with equal P, 1/(2n). So:

    1. every coordinate is moved to its centred rank, (r_q − ½)/n in probability (for a GLP lattice of
       independent variables, whose every coordinate is already a permutation of the centred grid,
       this changes nothing; correlated coordinates z = y C are mixtures and do move);
    2. with Voronoi probabilities, ``rounds`` times: P_q of the cells of the current points, then
       the P-weighted relocation; the final P_q are the cells of the final points (the point's
       probability is that of the region it represents, as in the authors' GFDiscr_RPS.m);
    3. with ``match_moments``, each coordinate is standardised in the standard-normal space,
       z_j ← (z_j − Σ P z_j)/√(Σ P (z_j − Σ P z_j)²) (ranks and P kept). The centred ranks lose the
       tails' variance — Φ⁻¹((q − ½)/n) has a std 0.32 % low at n = 200, 0.16 % at 400, an error any
       response nearly linear in the variable inherits — and the scale restores it exactly, for a
       GF-discrepancy only slightly above the minimum (``gf_discrepancy_before_moments``).

    Parameters
    ----------
    correlated_normal : ndarray, shape (n, s)
        The base set in the correlated standard-normal space (standard-normal marginals).
    factor : ndarray, shape (s, s)
        The upper Cholesky factor C (z = y @ C), to recover the independent normals y.
    assign : callable
        (y, z) → P (the design's assignment).
    probabilities : {'equal', 'voronoi'}
    rounds : int
        Relocation rounds with Voronoi probabilities (≥ 1).
    details : dict
        Updated with ``gf_discrepancy_base`` (the base set with its own P), ``gf_rounds`` and the
        GF-discrepancy after each round (``gf_discrepancy_rounds``).

    Returns
    -------
    z : ndarray, shape (n, s)
        Relocated points, correlated standard-normal space.
    probability : ndarray, shape (n,)
    """
    if not isinstance(rounds, (int, np.integer)) or isinstance(rounds, bool) or rounds < 1:
        raise ValueError(f"gf_rounds: must be a positive integer (got {rounds!r})")
    z = np.asarray(correlated_normal, dtype=float)
    n = z.shape[0]

    def independent(points: np.ndarray) -> np.ndarray:
        return np.linalg.solve(factor.T, points.T).T

    equal = np.full(n, 1.0 / n)
    base_p = assign(independent(z), z)
    details["gf_discrepancy_base"] = float(gf_discrepancy(special.ndtr(z), base_p))
    z = gf_rearrange(z, equal)
    history = [float(gf_discrepancy(special.ndtr(z), equal))]
    probability = equal
    if probabilities == "voronoi":
        for _ in range(int(rounds)):
            probability = assign(independent(z), z)
            z = gf_rearrange(z, probability)
            probability = assign(independent(z), z)
            history.append(float(gf_discrepancy(special.ndtr(z), probability)))
    details.update(gf_rounds=int(rounds) if probabilities == "voronoi" else 0, gf_discrepancy_rounds=history,
                   gf_match_moments=bool(match_moments))
    if match_moments:
        details["gf_discrepancy_before_moments"] = history[-1]
        mean = probability @ z
        z = (z - mean) / np.sqrt(probability @ (z - mean) ** 2)
    return z, probability

