"""The kernel PDEM density against exact densities on two single-DOF cases (issue 13, items 1–2, 6)."""

from types import SimpleNamespace

import numpy as np
import pytest
from scipy import special

from tbtss_core.probability import RandomParameters, sample_points, solve_gdee
from tbtss_core.probability import verification_cases as cases
from tbtss_core.probability.kernel_density import design_neighbours

TIMES = np.arange(0.5, 10.0 + 1e-9, 0.5)  # the reported times: every 0.5 s over 0–10 s (t = 0 is a δ)


def _unit(n):
    return (np.arange(n) + 0.5) / n  # the centred grid (= the 1-D GLP set)


def _histories(case, n):
    t = cases.time_axis()
    u = _unit(n)
    if case == "oscillator":
        return u, cases.oscillator_histories(u, t)
    return u, cases.step_histories(cases.step_stiffness(u), t)


@pytest.fixture(scope="module")
def references():
    return {"oscillator": [cases.oscillator_reference(t) for t in TIMES],
            "step": [cases.step_reference(t, n_fine=200_000) for t in TIMES]}


def _kernel(case, n, **kwargs):
    u, z = _histories(case, n)
    return solve_gdee(z, None, np.full(n, 1.0 / n), cases.TIME_STEP, density="kernel", coordinates=u[:, None],
                      pdf_times=TIMES, **kwargs), z


@pytest.fixture(scope="module")
def l1_by_n(references):
    """L1 at each reported time of the kernel density, per case and number of points (one solve per
    case and number of points: the solve inside the list over the times made 200 solves of 10, 100 s
    of the suite's time)."""
    out = {}
    for case in ("oscillator", "step"):
        out[case] = {}
        for n in (50, 100, 200, 400, 800):
            density = _kernel(case, n)[0]
            out[case][n] = [cases.l1_distance(density, reference) for reference in references[case]]
    return out


@pytest.fixture(scope="module")
def gdee_400():
    out = {}
    for case in ("oscillator", "step"):
        _, z = _histories(case, 400)
        out[case] = solve_gdee(z, None, np.full(400, 1 / 400), cases.TIME_STEP, pdf_times=TIMES)
    return out


def test_references_are_distributions_with_the_quadrature_moments(references):
    t = cases.time_axis()
    for case, moments in (("oscillator", cases.oscillator_moments), ("step", cases.step_moments)):
        mean, std = moments(t)
        for reference in references[case]:
            assert reference.mass.min() >= -1e-15 and reference.mass.sum() == pytest.approx(1.0, abs=1e-12)
            centres = 0.5 * (reference.edges[1:] + reference.edges[:-1])
            k = int(round(reference.time / cases.TIME_STEP))
            width = reference.edges[1] - reference.edges[0]
            # binned moments agree with the independent closed form / quadrature to the bin resolution
            assert reference.mass @ centres == pytest.approx(mean[k], abs=0.3 * width)
            binned_std = np.sqrt(reference.mass @ (centres - reference.mass @ centres) ** 2)
            assert binned_std == pytest.approx(std[k], abs=0.3 * width)
    # the push-forward used for the step load reproduces the oscillator's change-of-variables CDF
    u = np.linspace(0.0, 1.0, 200_001)
    values = cases.oscillator_histories(u, np.array([7.3]))[:, 0]
    edges = np.linspace(-cases.OSCILLATOR_AMPLITUDE, cases.OSCILLATOR_AMPLITUDE, 401)
    np.testing.assert_allclose(cases._pushforward_cdf(values, np.diff(u), edges), cases.oscillator_cdf(edges, 7.3),
                               atol=1e-6)


@pytest.mark.parametrize("case", ["oscillator", "step"])
def test_kernel_density_meets_the_l1_targets_at_every_reported_time(case, references, l1_by_n, gdee_400,
                                                                    record_property):
    distances = l1_by_n[case]
    record_property("l1_max", {n: round(max(v), 4) for n, v in distances.items()})
    for n, target in ((100, 0.10), (400, 0.05)):
        assert max(distances[n]) <= target, (n, max(distances[n]), TIMES[int(np.argmax(distances[n]))])
    # and the plain GDEE solution does not (the comb the issue describes)
    gdee_l1 = [cases.l1_distance(gdee_400[case], reference) for reference in references[case]]
    assert max(gdee_l1) > 2 * max(distances[400])


@pytest.mark.parametrize("case", ["oscillator", "step"])
def test_kernel_l1_converges_with_the_number_of_points(case, l1_by_n):
    worst = [max(l1_by_n[case][n]) for n in (50, 100, 200, 400, 800)]
    assert all(b < 0.8 * a for a, b in zip(worst, worst[1:], strict=False)), worst
    assert worst[-1] < 0.25 * worst[1], worst  # 8× the points: at least 4× smaller


@pytest.mark.parametrize("case", ["oscillator", "step"])
def test_kernel_mean_and_std_are_no_worse_than_the_gdee_solution(case, gdee_400):
    n = 400
    u, z = _histories(case, n)
    p = np.full(n, 1.0 / n)
    t = cases.time_axis()
    mean, std = (cases.oscillator_moments if case == "oscillator" else cases.step_moments)(t)
    kernel = solve_gdee(z, None, p, cases.TIME_STEP, density="kernel", coordinates=u[:, None])
    gdee = gdee_400[case]

    def errors(result):
        return (np.abs(result.mean - mean).max() / np.abs(mean).max(), np.abs(result.std - std).max() / std.max())

    design = SimpleNamespace(mean=p @ z, std=np.sqrt(p @ (z - p @ z) ** 2))
    kernel_errors, gdee_errors, design_errors = errors(kernel), errors(gdee), errors(design)
    # The kernel density's moments are the point set's exactly (the floor any density of these
    # points has); the GDEE solution's differ from them by its numerical spread, which may land on
    # either side of the exact value: no more than 1 % above it.
    np.testing.assert_allclose(kernel.mean, design.mean, rtol=0, atol=1e-12 * np.abs(z).max())
    np.testing.assert_allclose(kernel.std, design.std, rtol=1e-9, atol=1e-15)
    assert np.allclose(kernel_errors, design_errors, rtol=1e-6)
    assert kernel_errors[0] <= 1.01 * gdee_errors[0] and kernel_errors[1] <= 1.01 * gdee_errors[1], (
        kernel_errors, gdee_errors)
    if case == "oscillator":  # here the GDEE's spread is the larger error: the kernel is far better
        assert kernel_errors[1] < 0.1 * gdee_errors[1]


def test_kernel_density_conserves_probability_is_non_negative_and_keeps_the_mean():
    result, z = _kernel("step", 200)
    p = result.probability
    assert result.pdf.min() >= 0.0
    np.testing.assert_allclose(result.pdf.sum(axis=1) * result.pdf_dz, 1.0, atol=1e-12)
    scale = np.abs(p @ z).max()
    for slot, k in enumerate(result.pdf_index):
        # the mixture's own mean (its centres) is Σ P_q z_q(t) to 1e-6 relative ...
        assert abs(p @ result.kernel_centres[slot] - p @ z[:, k]) <= 1e-6 * scale
        # ... and so is the mean of the stored bins, to the bins' resolution
        binned = (result.pdf[slot] * result.pdf_dz) @ result.pdf_z
        assert abs(binned - p @ z[:, k]) <= 1e-6 * scale + 0.05 * result.pdf_dz
    # the CDF at the bin edges runs from 0 to 1 and is monotone
    cdf = result.cdf
    assert cdf.shape == (TIMES.size, result.pdf_z.size + 1)
    assert np.all(np.diff(cdf, axis=1) >= -1e-15) and np.allclose(cdf[:, -1], 1.0, atol=1e-9)


def test_unequal_probabilities_and_several_dimensions():
    spec = RandomParameters(random=["k_pc", "k_s"], n_sections=2)
    points = sample_points(spec, 64, seed=3, method="sobol", probabilities="voronoi", voronoi_samples=20_000)
    t = np.arange(0.0, 1.0, 1e-3)
    stiffness = points.theta.sum(axis=1) / points.theta.sum(axis=1).mean()
    z = np.cos(np.outer(10.0 * np.sqrt(stiffness), t))
    p = points.probability
    result = solve_gdee(z, None, p, 1e-3, density="kernel", coordinates=special.ndtr(points.standard_normal),
                        pdf_every=100)
    assert design_neighbours(special.ndtr(points.standard_normal)).shape == (64, 8)
    np.testing.assert_allclose(result.mean, p @ z, atol=1e-12)
    np.testing.assert_allclose(result.pdf.sum(axis=1) * result.pdf_dz, 1.0, atol=1e-12)
    assert np.all(result.lower <= result.mean + 1e-12) and np.all(result.mean <= result.upper + 1e-12)


@pytest.mark.parametrize("density", ["gdee", "kernel"])
def test_result_api_cdf_bins_quantiles_and_time_errors(density):
    n = 101
    u, z = _histories("step", n)
    result = solve_gdee(z, None, np.full(n, 1.0 / n), cases.TIME_STEP, density=density, coordinates=u[:, None],
                        pdf_every=500)
    t = 2.5
    edges = result.pdf_edges
    assert edges.size == result.pdf_z.size + 1 and np.allclose(np.diff(edges), result.pdf_dz)
    # the density on a user's bins: coarser bins carry the stored bins' mass
    coarse = edges[::4]
    on_coarse = result.density_on(coarse, t) * np.diff(coarse)
    stored = result.pdf_at(t) * result.pdf_dz
    np.testing.assert_allclose(on_coarse, stored[: 4 * on_coarse.size].reshape(-1, 4).sum(axis=1), atol=1e-9)
    # quantiles invert the CDF, and the interval bounds are the quantiles at (1 ∓ p_target)/2
    levels = np.array([0.01, 0.25, 0.5, 0.75, 0.99])
    values = result.quantile(levels, t)
    assert np.all(np.diff(values) > 0)
    np.testing.assert_allclose(result.cdf_on(values, t), levels, atol=1e-6 if density == "kernel" else 1e-9)
    k = int(round(t / cases.TIME_STEP))
    bounds = result.quantile([0.5 - 0.5 * result.p_target, 0.5 + 0.5 * result.p_target], t)
    tolerance = 1e-9 if density == "kernel" else 2 * result.pdf_dz
    assert abs(bounds[0] - result.lower[k]) <= tolerance and abs(bounds[1] - result.upper[k]) <= tolerance
    # a time outside the solved range is an error, not the nearest time; so is one between stored times
    for bad, words in ((10.5, "outside the solved range"), (-0.1, "outside the solved range"),
                       (2.7, "no PDF is stored")):
        with pytest.raises(ValueError, match=words):
            result.pdf_at(bad)
        with pytest.raises(ValueError, match=words):
            result.quantile([0.5], bad)
    with pytest.raises(ValueError, match="levels"):
        result.quantile([1.5], t)


def test_kernel_needs_coordinates_and_names_bad_arguments():
    _, z = _histories("step", 20)
    with pytest.raises(ValueError, match="coordinates"):
        solve_gdee(z, None, np.full(20, 0.05), cases.TIME_STEP, density="kernel")
    with pytest.raises(ValueError, match="coordinates"):
        solve_gdee(z, None, np.full(20, 0.05), cases.TIME_STEP, density="kernel", coordinates=np.zeros((19, 1)))
    with pytest.raises(ValueError, match="density"):
        solve_gdee(z, None, np.full(20, 0.05), cases.TIME_STEP, density="histogram")
