"""Adaptive refinement in the pipeline (issue 13, item 5): ``design.target_error`` and ``design.max_points``.

On the small verification-like study (1M1T over 2 × 10 m of random zone, one random pad stiffness): the
rounds of nested centred grids (3, 9, 27, 81 points) stop at the first round whose estimate meets the
target; the stored estimate is the core's (``tbtss_core.probability.refinement.refine`` run on the same
stored histories); an interruption between rounds resumes at the round it was in and simulates no point
twice; bad refinement settings are spec errors naming the field.
"""

import numpy as np
import pytest
import xarray as xr

from workers import graph, lifecycle, runner, store
from workers.study_spec import SpecError, validate_spec

PAD = {"random": ["k_pc"], "k_pc": {"mean": 79e6, "std": 8.5e6, "shared": True}}
TARGET = {"std": 0.1, "pdf_l1": 0.7}
DESIGN = {"method": "grid", "n": 3, "max_points": 81, "target_error": TARGET}


#: The refining study's response as requested: x = 10 m selects the pad at ``small_rail``'s x.
REQUESTED = "displacement:rail.z@x=10"


def _refining(small_study):
    return small_study(analysis="pdem", random_parameters=PAD, design=DESIGN, pdem={"density": "kernel"},
                       responses=[REQUESTED], points_per_task=3)


@pytest.fixture
def counted(monkeypatch):
    """Every simulation the workers run, by its k_pc (a point simulated twice appears twice)."""
    calls = []
    original = graph.simulate

    def counting(model, fields=None, **kwargs):
        calls.append(float(np.asarray(fields["k_pc"])[0]))
        return original(model, fields, **kwargs)

    monkeypatch.setattr(graph, "simulate", counting)
    return calls


def _run_until(path, stop_after):
    """Run a study's plan in this process up to and including the task ``stop_after`` (an interruption)."""
    import secrets

    token = secrets.token_hex(4)
    store.update_attrs(path, run_token=token)
    _, tasks = graph.plan_study(path, token)
    results = {}
    for task in tasks:
        results[task.key] = task.func(*task.args, *(results[k] for k in task.after), **task.kwargs)
        if task.key == (f"{stop_after}-{token}", 1):
            return results
    raise AssertionError(f"no task {stop_after} in the plan")


def _core_refinement(path, spec, response):
    """The core's ``refine`` on the stored histories: the simulation is a look-up of the stored point."""
    from tbtss_core.probability import solve_gdee
    from tbtss_core.probability.refinement import nested_unit_points, refine
    from workers.context import layout_for

    layout = layout_for(spec)
    variable, column = layout.response_index(response)
    stored = store.read_array(path, "full_rate", variable, (slice(None), slice(None), column))
    sizes = spec.design.round_sizes()
    u = nested_unit_points("grid", sizes, 1, spec.design.seed)
    settings = spec.pdem

    def simulate(unit_points):
        rows = [int(np.flatnonzero(np.isclose(u[:, 0], x, rtol=0, atol=1e-15))[0]) for x in unit_points[:, 0]]
        assert not np.isnan(stored[rows]).any(), "the core asked for a point the pipeline never simulated"
        return stored[rows]

    def solve(z, unit_points):
        return solve_gdee(z, None, np.full(z.shape[0], 1 / z.shape[0]), layout.dt, cells_per_std=settings.cells_per_std,
                          margin=settings.margin, pdf_every=layout.decimation, pdf_bins=settings.pdf_bins,
                          density="kernel", coordinates=unit_points, width_factor=settings.kernel_width_factor)

    return refine(simulate, solve, u, sizes, spec.design.target_error.as_target()), layout


def test_rounds_stop_at_the_target_store_the_core_estimate_and_resume_without_resimulating(
        small_study, small_rail, tmp_path, counted, capsys):
    data = _refining(small_study)
    spec = validate_spec(data)
    assert spec.design.round_sizes() == [3, 9, 27, 81] and spec.n_points == 81
    study_id = runner.create_study(data, tmp_path)
    path = store.study_path(tmp_path, study_id)
    # interrupted right after round 1's decision: rounds 0 and 1 (9 points) simulated, round 2 not
    _run_until(path, "refine")
    status = store.point_status(path)
    assert (status[:9] == store.STATUS_OK).all() and (status[9:] == store.STATUS_PENDING).all()
    assert len(counted) == 9
    # the resumed study starts at round 2 and simulates no stored point again
    driver = runner.Driver(tmp_path, study_id)
    driver.apply(lifecycle.Submitted())
    summary = driver.finish(graph.run_locally(path))
    assert summary["status"] == "completed", summary
    refinement = summary["refinement"]
    n_final = refinement["n_points"]
    rounds = refinement["rounds"]
    assert len(counted) == n_final == len(set(counted)), "every point is simulated exactly once"

    # the rounds stop at the first one whose estimate meets every target, before max_points
    assert n_final < 81 and refinement["stopped"] and refinement["reason"].startswith("target met")
    assert [r["n_points"] for r in rounds] == [3, 9, 27, 81][:len(rounds)]
    met = [r["std_estimate"] <= TARGET["std"] and r["pdf_estimate"] <= TARGET["pdf_l1"] for r in rounds[1:]]
    assert met[-1] and not any(met[:-1]), rounds
    status = store.point_status(path)
    assert (status[:n_final] == store.STATUS_OK).all() and (status[n_final:] == store.STATUS_NOT_NEEDED).all()
    assert summary["points"]["points"]["pending"] == 0
    assert runner.study_status(tmp_path, study_id).total == n_final

    # the same rounds, decisions and estimates as the core's driver on the same histories
    response = REQUESTED
    core, layout = _core_refinement(path, spec, response)
    assert core.n_points == n_final and [r["n"] for r in core.rounds] == [r["n_points"] for r in rounds]
    for ours, theirs in zip(rounds[1:], core.rounds[1:], strict=True):
        assert ours["std_estimate"] == pytest.approx(theirs["std_estimate"], rel=1e-9)
        assert ours["pdf_estimate"] == pytest.approx(theirs["pdf_estimate"], rel=1e-9)
        assert ours["decision"] == theirs["decision"]
    pdem = xr.open_zarr(path, group="pdem", consolidated=False).load()
    dec = layout.decimation
    np.testing.assert_allclose(pdem.std_error_estimate.values[0], core.estimate.std[::dec], rtol=1e-9, atol=1e-18)
    np.testing.assert_allclose(pdem.mean_error_estimate.values[0], core.estimate.mean[::dec], rtol=1e-9, atol=1e-18)
    np.testing.assert_allclose(pdem.pdf_error_estimate.values[0], core.estimate.pdf, rtol=1e-9, atol=1e-12)
    np.testing.assert_allclose(pdem["std"].values[0], core.result.std[::dec], rtol=1e-9, atol=1e-18)
    assert pdem.std_error_estimate.attrs["units"] == "m" and "long_name" in pdem.pdf_error_estimate.attrs
    assert int(pdem.points_used.values[0]) == n_final and float(pdem.probability_used.values[0]) == pytest.approx(1)
    # the summary shows the estimate beside the statistics, and the refinement group holds the rounds
    shown = summary["responses"][response]["error_estimate"]
    assert shown["std_relative"] == pytest.approx(np.nanmax(core.estimate.std[::dec]) / np.nanmax(core.result.std[::dec]))
    assert shown["pdf_l1"] == pytest.approx(core.estimate.pdf_max)
    group = xr.open_zarr(path, group="refinement", consolidated=False).load()
    assert list(group.n_points.values) == [3, 9, 27, 81]
    k = len(rounds) - 1
    assert group.std_estimate.values[k, 0] == pytest.approx(rounds[k]["std_estimate"])
    assert np.isnan(group.std_estimate.values[k + 1:]).all()
    # labelled as every per-response group: the requested name, the pad it selected and its x (store format 2)
    plain = xr.open_zarr(path, group="refinement").sel(response=REQUESTED)
    assert str(plain.snapped_response.values) == f"displacement:{small_rail}" != REQUESTED
    assert float(plain.x) == float(small_rail.split("=")[1]) != 10.0
    assert float(plain.std_estimate[k]) == pytest.approx(rounds[k]["std_estimate"])

    # shown: the REST/CLI summary (the stored one), `tbtss show`'s table, the plots
    from service import plots
    from service.commands.run import _print_summary

    assert runner.read_summary(tmp_path, study_id)["refinement"] == refinement
    _print_summary(runner.read_summary(tmp_path, study_id))
    shown_text = capsys.readouterr().out
    assert "adaptive refinement" in shown_text and rounds[-1]["decision"] in shown_text
    assert f"{response}: estimated error of the std" in shown_text
    for name in ("refinement-0", "pdf-contour-0"):
        assert plots.render_stored(str(tmp_path), study_id, name).startswith(plots.PNG_SIGNATURE)


@pytest.mark.parametrize(("design", "pdem", "where"), [
    ({"method": "grid", "n": 3, "target_error": TARGET}, {"density": "kernel"}, "design.max_points"),
    ({"method": "grid", "n": 3, "max_points": 27}, {}, "design.max_points"),
    ({"method": "grid", "n": 3, "max_points": 8, "target_error": TARGET}, {"density": "kernel"}, "design.max_points"),
    ({"method": "gf", "n": 4, "max_points": 64, "target_error": TARGET}, {"density": "kernel"}, "design.method"),
    ({"method": "sobol", "n": 6, "max_points": 64, "target_error": TARGET}, {"density": "kernel"}, "design.n"),
    ({"method": "grid", "n": 3, "max_points": 27, "target_error": {"std": 0.01}, "probabilities": "voronoi"}, {},
     "design.probabilities"),
    ({"method": "grid", "n": 3, "max_points": 27, "target_error": {"pdf_l1": 0.05}}, {}, "design.target_error.pdf_l1"),
    ({"method": "grid", "n": 3, "max_points": 27, "target_error": {}}, {}, "design.target_error"),
    ({"method": "grid", "n": 3, "max_points": 27, "target_error": {"std": 0}}, {}, "design.target_error.std"),
])
def test_bad_refinement_settings_name_the_field(small_study, design, pdem, where):
    with pytest.raises(SpecError) as raised:
        validate_spec(small_study(analysis="pdem", random_parameters=PAD, design=design, pdem=pdem))
    paths = [p.path for p in raised.value.problems]
    assert where in paths, raised.value.problems


def test_a_verification_study_refines_its_pdem_points_not_its_monte_carlo_samples(small_study, tmp_path):
    """Decision: pdem and verification studies refine (the comparison then takes the last round's PDEM)."""
    data = small_study(analysis="verification", random_parameters=PAD, design=DESIGN, pdem={"density": "kernel"},
                       mcs={"n_samples": 10}, points_per_task=3)
    spec = validate_spec(data)
    assert spec.n_points == 81 and spec.n_simulations == 91
    study_id = runner.create_study(data, tmp_path)
    path = store.study_path(tmp_path, study_id)
    _, tasks = graph.plan_study(path, "t0")
    stages = [t.stage for t in tasks]
    assert stages.count("refine") == 3 and stages.count("simulate-mcs") == 4
    by_key = {t.key: t for t in tasks}
    # the Monte Carlo samples wait for the design only; round 2's points wait for round 1's decision
    assert all(t.after == ("design-t0",) for t in tasks if t.stage == "simulate-mcs")
    round_two = [t for t in tasks if t.stage == "simulate" and t.kwargs.get("refinement_round") == 2]
    assert round_two and all(t.after == (("refine-t0", 1),) for t in round_two)
    assert {t.args[2] for t in round_two} == set(range(9, 27, 3))
    assert by_key[("refine-t0", 1)].after[-1] == ("simulate-t0", 6)
