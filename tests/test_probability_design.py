"""Point designs, discrepancies and assigned probabilities."""

import numpy as np
import pytest
from scipy import special
from scipy.stats import qmc

from tbtss_core.probability import (
    RandomParameters,
    expected_random_squared_centered_discrepancy,
    gf_discrepancy,
    gf_rearrange,
    glp_generator,
    good_point_set,
    korobov_lattice,
    sample_points,
    squared_centered_discrepancy,
    unit_points,
    voronoi_probabilities,
)

S = 16


def test_centred_discrepancy_matches_scipy():
    u = np.random.default_rng(0).random((300, 7))
    assert squared_centered_discrepancy(u) == pytest.approx(qmc.discrepancy(u, method="CD"), rel=1e-10)


def test_gp_set_is_eq16_as_reconstructed():
    u = good_point_set(5, 3, prime=3)
    q, i = 4, 2  # χ_{i,q} = {q · 3^{i/(s+1)}}
    assert u[q - 1, i - 1] == pytest.approx((q * 3 ** (i / 4)) % 1.0)
    with pytest.raises(ValueError, match="gp_prime"):
        good_point_set(5, 3, prime=4)


def test_glp_search_reproduces_reference_generators():
    # parameters.md §6.3 (computed there independently with scipy): CD2 of the best Korobov lattice.
    for n, reference in [(397, 0.0342), (401, 0.0329), (503, 0.0248)]:
        a = glp_generator(n, S)
        assert squared_centered_discrepancy(korobov_lattice(n, S, a)) == pytest.approx(reference, abs=6e-5)
    assert glp_generator(401, S) in (213, 369)  # the two generators §6.3 lists for n = 401
    # Every row of the centred lattice is {(2k h − 1)/(2n)}.
    u = korobov_lattice(7, 3, 3)
    np.testing.assert_allclose(u[1], [(2 * 2 * h - 1) / 14 % 1 for h in (1, 3, 2)])


def _mean_cd2(method, n, seeds=range(5)):
    return float(np.mean([squared_centered_discrepancy(unit_points(method, n, S, seed)[0]) for seed in seeds]))


def test_discrepancy_of_each_design_at_s16(record_property):
    values = {
        "glp-401": squared_centered_discrepancy(unit_points("glp", 401, S, 0)[0]),
        "glp-509": squared_centered_discrepancy(unit_points("glp", 509, S, 0)[0]),
        "glp-400": squared_centered_discrepancy(unit_points("glp", 400, S, 0)[0]),
        "gp-400": squared_centered_discrepancy(unit_points("gp", 400, S, 0)[0]),
        "sobol-256": _mean_cd2("sobol", 256),
        "sobol-512": _mean_cd2("sobol", 512),
        "halton-400": _mean_cd2("halton", 400),
        "random-400": _mean_cd2("random", 400, range(10)),
        "random-512": _mean_cd2("random", 512, range(10)),
    }
    for key, value in values.items():
        record_property(key, round(value, 5))
    # §6.3 reference values: GLP 401 0.0329, GP (Y = 2) 0.051, Sobol ≈ 0.036 at n ≈ 400, random 0.076.
    assert values["glp-401"] == pytest.approx(0.0329, abs=1e-4)
    assert values["gp-400"] == pytest.approx(0.051, abs=1e-3)
    # Random sampling: E[CD2²] = ((5/4)^s − (13/12)^s)/n exactly; 10 draws average within 10 %.
    assert values["random-400"] == pytest.approx(expected_random_squared_centered_discrepancy(400, S), rel=0.1)
    assert values["random-512"] == pytest.approx(expected_random_squared_centered_discrepancy(512, S), rel=0.1)
    # The searched GLP beats random sampling by at least 2x ...
    assert values["random-400"] / values["glp-401"] >= 2.0
    assert values["random-512"] / values["glp-509"] >= 2.0
    # ... and is no worse than 1.2x scrambled Sobol at a comparable n (509 vs 512, 401 vs 256..512).
    assert values["glp-509"] <= 1.2 * values["sobol-512"]
    assert values["glp-401"] <= 1.2 * np.sqrt(values["sobol-256"] * values["sobol-512"])
    # Lattices want a prime n: 400 (many divisors) is clearly worse than 401.
    assert values["glp-400"] > 1.2 * values["glp-401"]


def test_bad_design_input_is_rejected_with_the_argument_named():
    spec = RandomParameters()
    with pytest.raises(ValueError, match="n: the Sobol design needs a power of 2"):
        sample_points(spec, 400, 0, "sobol")
    with pytest.raises(ValueError, match="method: the centred grid"):
        sample_points(spec, 10, 0, "grid")
    with pytest.raises(ValueError, match="method: unknown design"):
        sample_points(spec, 10, 0, "lhs")
    with pytest.raises(ValueError, match="n: the number of points"):
        sample_points(spec, 0, 0, "glp")
    with pytest.raises(ValueError, match="seed"):
        sample_points(spec, 10, -1, "random")
    with pytest.raises(ValueError, match="probabilities"):
        sample_points(spec, 10, 0, "glp", probabilities="kernel")
    with pytest.raises(TypeError, match="RandomParameters"):
        sample_points({"random": ["k_pc"]}, 10, 0, "glp")


def test_seeds_are_recorded_and_reproduce_the_design():
    spec = RandomParameters(random=["k_s"])
    a = sample_points(spec, 64, 5, "sobol", "voronoi", voronoi_samples=20_000)
    b = sample_points(spec, 64, 5, "sobol", "voronoi", voronoi_samples=20_000)
    c = sample_points(spec, 64, 6, "sobol")
    np.testing.assert_array_equal(a.theta, b.theta)
    np.testing.assert_array_equal(a.probability, b.probability)
    assert not np.array_equal(a.theta, c.theta)
    assert a.seed == 5 and a.details["voronoi_seed"] == [5, 1] and a.details["voronoi_samples"] == 20_000
    assert a.details["scrambled"] is True


def test_grid_design_for_a_single_variable():
    spec = RandomParameters(random=["k_pc"], k_pc={"mean": 79e6, "std": 8.5e6, "shared": True})
    points = sample_points(spec, 400, 0, "grid")
    expected = 79e6 + 8.5e6 * special.ndtri((np.arange(1, 401) - 0.5) / 400)
    np.testing.assert_allclose(points.theta[:, 0], expected, rtol=1e-12)
    np.testing.assert_array_equal(points.fields(3)["k_pc"], np.full(4, expected[3]))
    assert points.gf_discrepancy == pytest.approx(0.5 / 400, abs=1e-12)  # centred grid: half a step
    with pytest.raises(IndexError):
        points.fields(400)


def test_voronoi_probabilities_match_exact_cells_in_one_dimension():
    # 1-D cells are the intervals between mid-points: P_q = Φ(m_{q+½}) − Φ(m_{q−½}) exactly.
    y = special.ndtri((np.arange(1, 21) - 0.5) / 20)[:, None]
    mid = np.concatenate([[-np.inf], 0.5 * (y[1:, 0] + y[:-1, 0]), [np.inf]])
    exact = np.diff(special.ndtr(mid))
    m = 2_000_000
    estimate = voronoi_probabilities(y, m, seed=0)
    assert estimate.sum() == pytest.approx(1.0, abs=1e-15)
    assert np.all(np.abs(estimate - exact) < 4.5 * np.sqrt(exact * (1 - exact) / m))


def test_voronoi_probabilities_sum_to_one_and_converge_as_the_auxiliary_sample_grows(record_property):
    spec = RandomParameters(random=["k_pc"])  # s = 4
    points = sample_points(spec, 50, 0, "glp")
    reference = voronoi_probabilities(points.standard_normal, 4_000_000, seed=99)
    rms, theories = [], []
    for m in (5_000, 20_000, 80_000, 320_000):
        p = voronoi_probabilities(points.standard_normal, m, seed=m)
        assert p.sum() == pytest.approx(1.0, abs=1e-15)
        error = np.sqrt(np.mean((p - reference) ** 2))
        rms.append(error)
        # Binomial counting noise √(P(1 − P)/M) (plus the reference's own noise).
        theory = np.sqrt(np.mean(reference * (1 - reference)) * (1 / m + 1 / 4_000_000))
        assert 0.6 * theory < error < 1.5 * theory
        theories.append(theory)
    record_property("voronoi_rms", [float(f"{e:.3g}") for e in rms])
    assert all(b < a for a, b in zip(rms, rms[1:], strict=False))
    assert rms[0] / rms[-1] > 0.7 * theories[0] / theories[-1]  # ≈ 7.7 for 1/√M over 64x


def test_voronoi_design_at_400x16_gives_a_proper_probability_vector():
    points = sample_points(RandomParameters(), 401, 1, "glp", "voronoi", voronoi_samples=200_000)
    assert points.probability.sum() == pytest.approx(1.0, abs=1e-12)
    assert np.all(points.probability >= 0)
    assert points.gf_discrepancy > 0


def test_gf_rearrangement_reaches_the_smallest_gf_discrepancy_and_keeps_ranks():
    spec = RandomParameters()
    base = sample_points(spec, 257, 3, "halton", "voronoi", voronoi_samples=100_000)
    rearranged = sample_points(spec, 257, 3, "halton", "voronoi", voronoi_samples=100_000, gf_rearrangement=True)
    np.testing.assert_array_equal(base.probability, rearranged.probability)
    assert rearranged.gf_discrepancy == pytest.approx(rearranged.probability.max() / 2, rel=1e-9)
    assert rearranged.gf_discrepancy < base.gf_discrepancy
    np.testing.assert_array_equal(np.argsort(base.theta, axis=0), np.argsort(rearranged.theta, axis=0))
    # Direct check of the rule x_new = Φ⁻¹(Σ P 1(x' ≤ x) − P/2) on a small set.
    z = np.array([[0.3], [-1.0], [2.0]])
    p = np.array([0.2, 0.5, 0.3])
    np.testing.assert_allclose(gf_rearrange(z, p)[:, 0], special.ndtri([0.5 + 0.1, 0.25, 1.0 - 0.15]))


def test_gf_discrepancy_is_the_weighted_kolmogorov_distance():
    v = np.array([[0.1], [0.5], [0.9]])
    expected = max(1 / 3 - 0.1, 0.5 - 1 / 3, 2 / 3 - 0.5, 0.9 - 2 / 3, 0.1)
    assert gf_discrepancy(v, np.full(3, 1 / 3)) == pytest.approx(expected)


def test_voronoi_cells_are_taken_in_the_marginal_space():
    """1-D lognormal with a large spread: the estimated P_q are the physical cells' probabilities
    F(m_{q+½}) − F(m_{q−½}) (m the midpoints of the physical values), not the normal-space cells'."""
    from scipy import stats as scipy_stats

    spec = RandomParameters(random=["k_pc"], k_pc={"distribution": "lognormal", "mean": 80e6, "std": 50e6,
                                                   "shared": True})
    m = 1_000_000
    points = sample_points(spec, 12, seed=4, method="grid", probabilities="voronoi", voronoi_samples=m)
    assert points.details["voronoi_space"] == "marginal"
    x = points.theta[:, 0]
    marginal = spec.type_spec("k_pc").marginal()
    mid = 0.5 * (x[1:] + x[:-1])
    exact = np.diff(np.concatenate([[0.0], marginal.cdf(mid), [1.0]]))
    se = np.sqrt(exact * (1 - exact) / m)
    assert np.all(np.abs(points.probability - exact) <= 4.5 * se)
    # in one dimension the cells are computed exactly, not counted
    assert points.details["voronoi_exact"] is True
    np.testing.assert_allclose(points.probability, exact, rtol=0, atol=1e-14)
    # the standard-normal-space cells differ from them by many standard errors
    y = points.standard_normal[:, 0]
    normal_cells = np.diff(np.concatenate([[0.0], scipy_stats.norm.cdf(0.5 * (y[1:] + y[:-1])), [1.0]]))
    assert np.max(np.abs(normal_cells - exact) / se) > 8
    # and for a normal marginal the marginal space is the standard-normal space: the same counts
    normal = RandomParameters(random=["k_pc"], k_pc={"mean": 80e6, "std": 8e6})
    a = sample_points(normal, 12, seed=4, method="halton", probabilities="voronoi", voronoi_samples=20_000)
    b = voronoi_probabilities(a.standard_normal, 20_000, seed=[4, 1])
    np.testing.assert_array_equal(a.probability, b)
