"""Adaptive refinement (issue 13, item 5, the core): nested point sets, the error estimate against the
exact error on the two single-DOF cases, the round logic and the reuse of every simulated point."""

import numpy as np
import pytest

from tbtss_core.probability import design, solve_gdee
from tbtss_core.probability import refinement as rf
from tbtss_core.probability import verification_cases as cases

TIMES = np.arange(0.5, 10.0 + 1e-9, 0.5)
SIZES = [16, 48, 144, 432, 1296]


def _histories(case, u):
    t = cases.time_axis()
    return cases.oscillator_histories(u, t) if case == "oscillator" else cases.step_histories(
        cases.step_stiffness(u), t)


def _solve(z, u):
    return solve_gdee(z, None, np.full(z.shape[0], 1.0 / z.shape[0]), cases.TIME_STEP, density="kernel",
                      coordinates=u, pdf_times=TIMES)


def test_round_sizes_and_nested_sets():
    assert rf.refinement_sizes("grid", 16, 1300, 1) == SIZES
    assert rf.refinement_sizes("sobol", 64, 600, 4) == [64, 128, 256, 512]
    assert rf.refinement_sizes("halton", 50, 300, 4) == [50, 100, 200, 300]
    for method, dimension in (("glp", 4), ("gf", 1)):
        with pytest.raises(ValueError, match="method"):
            rf.refinement_sizes(method, 16, 100, dimension)
    with pytest.raises(ValueError, match="max_points"):
        rf.refinement_sizes("grid", 16, 10, 1)
    with pytest.raises(ValueError, match="power of 2"):
        rf.refinement_sizes("sobol", 48, 100, 2)
    # every round's points are the first n_r of the largest round's, and are that round's own set
    u = rf.nested_unit_points("grid", SIZES, 1, 0)
    for n in SIZES:
        np.testing.assert_allclose(np.sort(u[:n, 0]), (np.arange(n) + 0.5) / n, rtol=0, atol=1e-15)
    sizes = [64, 128, 256]
    for method in ("sobol", "halton", "random", "gp"):
        full = rf.nested_unit_points(method, sizes, 3, 5)
        for n in sizes:
            own, _ = design.unit_points(method, n, 3, 5)
            np.testing.assert_allclose(full[:n], own, rtol=0, atol=1e-12)


@pytest.fixture(scope="module")
def rounds():
    """Per case: the kernel results of every round on the nested centred grids, and the histories."""
    u = rf.nested_unit_points("grid", SIZES, 1, 0)
    out = {}
    for case in ("oscillator", "step"):
        z = _histories(case, u[:, 0])
        out[case] = (z, u, [_solve(z[:n], u[:n]) for n in SIZES])
    return out


@pytest.mark.parametrize("case", ["oscillator", "step"])
def test_the_estimate_bounds_the_true_error_at_90_percent_of_the_reported_times(case, rounds, record_property):
    z, _, results = rounds[case]
    t = cases.time_axis()
    steps = np.rint(TIMES / cases.TIME_STEP).astype(int)
    _, exact_std = (cases.oscillator_moments if case == "oscillator" else cases.step_moments)(t)
    references = [cases.oscillator_reference(x) if case == "oscillator" else cases.step_reference(x, n_fine=200_000)
                  for x in TIMES]
    coverage = {}
    for r in range(1, len(SIZES)):
        n = SIZES[r]
        estimate = rf.error_estimate(results[r], results[r - 1], z[:n])
        np.testing.assert_allclose(estimate.pdf_time, TIMES)
        true_std = np.abs(results[r].std[steps] - exact_std[steps])
        true_pdf = np.array([cases.l1_distance(results[r], reference) for reference in references])
        coverage[n] = (float(np.mean(estimate.std[steps] >= true_std)), float(np.mean(estimate.pdf >= true_pdf)))
        assert min(coverage[n]) >= 0.9, (n, coverage[n])
        # and it is an estimate, not a blanket: within 30× of the largest true error
        assert estimate.pdf.max() < 30 * true_pdf.max() and estimate.std.max() < 30 * max(true_std.max(), 1e-9)
    record_property("coverage_std_pdf", coverage)


def test_round_logic():
    sizes = [16, 48, 144]
    first = rf.next_round(16, sizes, None, {"std": 0.01})
    assert first.next_n == 48 and "no estimate" in first.reason
    low = rf.ErrorEstimate(np.zeros(3), np.zeros(3), np.zeros(1), np.zeros(1), 0.004, 0.02)
    assert rf.next_round(48, sizes, low, {"std": 0.005, "pdf": 0.05}).next_n is None
    assert rf.next_round(48, sizes, low, {"std": 0.005, "pdf": 0.01}).next_n == 144
    last = rf.next_round(144, sizes, low, {"pdf": 0.01})
    assert last.next_n is None and "max_points" in last.reason
    with pytest.raises(ValueError, match="n_done"):
        rf.next_round(20, sizes, None, {"std": 0.01})
    with pytest.raises(ValueError, match="target"):
        rf.next_round(16, sizes, None, {})


def test_refine_simulates_each_point_once_and_a_resumed_run_none_again(rounds):
    _, u, _ = rounds["step"]
    calls = []

    def simulate(points):
        calls.append(points.shape[0])
        return _histories("step", points[:, 0])

    target = {"std": 0.01, "pdf": 0.05}
    done = rf.refine(simulate, _solve, u, SIZES, target)
    assert sum(calls) == done.n_points == done.histories.shape[0]  # every point simulated once
    assert [r["simulated"] for r in done.rounds] == [SIZES[0]] + [b - a for a, b in zip(SIZES[:-1], SIZES[1:], strict=True)][
        :len(done.rounds) - 1]
    assert done.n_points < SIZES[-1] and done.estimate.std_relative <= 0.01 and done.estimate.pdf_max <= 0.05
    # resumed with the histories of the first two rounds: only the later rounds' new points are simulated
    calls.clear()
    resumed = rf.refine(simulate, _solve, u, SIZES, target, simulated=done.histories[:48])
    assert sum(calls) == done.n_points - 48
    assert resumed.n_points == done.n_points
    np.testing.assert_array_equal(resumed.result.std, done.result.std)
