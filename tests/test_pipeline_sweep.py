"""Sweeps: one study per value of a scalar field, child studies in the parent's folder, the ``sweep`` group."""

import json

import numpy as np
import pytest
import xarray as xr

from workers import graph, runner, store, sweep
from workers.study_spec import SpecError, validate_spec

LIMITS = {"acceleration:car1.body.z": 0.1405}


def test_sweep_fields_are_validated_with_their_paths(small_study):
    cases = {
        "sweep.speed_kmh[1]": ({"speed_kmh": [200.0, 3000.0]}, "outside the physical range"),
        "sweep.analysis": ({"analysis": [1.0]}, "not a field of the simulation spec"),
        "sweep.track.no_such_field": ({"track.no_such_field": [1.0]}, "not a numeric scalar"),
        "sweep.track.pad_stiffness[0]": ({"track.pad_stiffness": [-1.0, 6e7]}, "outside the physical range"),
    }
    for where, (value, reason) in cases.items():
        with pytest.raises(SpecError) as info:
            validate_spec(small_study(sweep=value))
        found = {p.path: p.message for p in info.value.problems}
        assert reason in found[where], found
    with pytest.raises(SpecError) as info:
        validate_spec(small_study(sweep={"speed_kmh": [200.0, 200.0]}))
    assert "distinct" in str(info.value)
    children = validate_spec(small_study(sweep={"speed_kmh": [200.0, 300.0]})).sweep_children()
    assert [c["speed_kmh"] for c in children] == [200.0, 300.0] and all("sweep" not in c for c in children)


def test_a_sweep_runs_per_value_cancels_and_resumes(small_study, tmp_path, capsys, monkeypatch):
    data = small_study(sweep={"speed_kmh": [200.0, 300.0]}, limits=LIMITS)
    study_id = runner.create_study(data, tmp_path)
    path = store.study_path(tmp_path, study_id)
    # the sweep's own status (its root, as `tbtss status` and other processes read it) as each value
    # starts and ends: running while its values run, not queued until the end
    seen = []
    run_child = sweep._run_child_locally

    def recorded(children_store, child):
        seen.append(("start", runner.study_status(tmp_path, study_id).status))
        return run_child(children_store, child)

    monkeypatch.setattr(sweep, "_run_child_locally", recorded)

    def ended(entry):
        seen.append(("end", runner.study_status(tmp_path, study_id).status))
        sweep.request_cancel(tmp_path, study_id)

    # cancel once the first value has ended: the second never starts, the sweep is cancelled
    assert runner.study_status(tmp_path, study_id).status == "queued"
    summary = sweep.run(tmp_path, study_id, progress=ended)
    assert summary["status"] == "cancelled"
    assert seen == [("start", "running"), ("end", "running")]
    entries = sweep.children(tmp_path, study_id)
    assert [e["status"] for e in entries] == ["completed", "queued"]
    cancelled = runner.study_status(tmp_path, study_id)
    assert cancelled.status == "cancelled" and cancelled.finished_at and cancelled.error == "cancelled"
    first_start = runner.study_status(*sweep.child_store(tmp_path, study_id, 0)).started_at
    assert cancelled.started_at and cancelled.started_at <= first_start      # from taking up its first value
    first_finished = runner.study_status(*sweep.child_store(tmp_path, study_id, 0)).finished_at
    # gathered at the cancel: the value that never ran has selected no pad yet
    rail = xr.open_zarr(path, group="sweep").sel(response="displacement:rail.z@x=10")
    assert str(rail.snapped_response.values[1]) == "" and np.isnan(rail.x.values[1]) and rail.x.values[0] > 0

    # resume: the completed value is skipped (its finish time unchanged), the other runs
    seen.clear()
    persisted = []
    summary = sweep.run(tmp_path, study_id, progress=lambda entry: seen.append(
        ("end", runner.study_status(tmp_path, study_id).status)), on_persist=persisted.append)
    assert summary["status"] == "completed", summary
    assert seen == [("end", "running"), ("start", "running"), ("end", "running")]   # value 0 skipped, value 1 run
    assert [str(s.status) for s in persisted][-1] == "completed" and "running" in [str(s.status) for s in persisted]
    # the ended state (what `tbtss run` copies into a REST registry) counts every value's points
    assert (persisted[-1].done, persisted[-1].total) == (2, 2), persisted[-1]
    resumed = runner.study_status(tmp_path, study_id)
    assert resumed.status == "completed" and resumed.error is None and resumed.finished_at > cancelled.finished_at
    assert resumed.started_at == cancelled.started_at                         # a resumed sweep keeps its start
    assert [e["status"] for e in sweep.children(tmp_path, study_id)] == ["completed", "completed"]
    assert runner.study_status(*sweep.child_store(tmp_path, study_id, 0)).finished_at == first_finished

    # the sweep group: each value's figures recomputed from that child's own stored history
    group = xr.open_zarr(path, group="sweep", consolidated=False).load()
    assert list(group.sweep.values) == [200.0, 300.0] and group.sweep.attrs["units"] == "km/h"
    for k, speed in enumerate((200.0, 300.0)):
        child_dir, child = sweep.child_store(tmp_path, study_id, k)
        child_path = store.existing_study_path(child_dir, child)
        assert validate_spec(json.loads(store.read_attrs(child_path)["spec"]), stored=True).speed_kmh == speed
        points = xr.open_zarr(child_path, group="points", consolidated=False).load()
        for response in data["responses"]:
            history = store.response_history(points, runner.response_names(child_dir, child)[response])
            values = history.values.reshape(-1)
            i = int(np.argmax(np.abs(values)))
            got = group.sel(sweep=speed, response=response)
            assert float(got.peak_mean) == pytest.approx(values[i], rel=1e-12)
            assert float(got.std_at_peak) == 0.0          # deterministic: one history
        limits = xr.open_zarr(child_path, group="limits", consolidated=False).load()
        expected = float(limits.exceedance_probability.sel(limit="acceleration:car1.body.z"))
        assert float(group.exceedance_probability.sel(sweep=speed, limit="acceleration:car1.body.z")) == expected
    # each value's pad and its x beside the requested names, on a plain open (store format 2)
    plain = xr.open_zarr(path, group="sweep")
    assert plain.snapped_response.dims == plain.x.dims == ("sweep", "response")
    rail = plain.sel(response="displacement:rail.z@x=10")
    pad = _pad_x(10.0, validate_spec(data).track.sleeper_spacing)
    _check_pads(rail, [pad, pad])
    body = plain.sel(response="acceleration:car1.body.z")
    assert [str(v) for v in body.snapped_response.values] == ["acceleration:car1.body.z"] * 2
    assert np.isnan(body.x.values).all()
    # the body's acceleration grows with the speed over the same irregularity
    peaks = np.abs(group.peak_mean.sel(response="acceleration:car1.body.z").values)
    assert peaks[1] > peaks[0], peaks
    assert summary["sweep"]["children"][1]["peaks"]["acceleration:car1.body.z"]["peak_mean"] == \
        pytest.approx(float(group.peak_mean.sel(sweep=300.0, response="acceleration:car1.body.z")))
    _check_service_views(tmp_path, study_id, data)
    # the CLI's summary: one row per value
    from service.commands.run import _print_summary

    capsys.readouterr()
    from service.commands.run import _headline

    _print_summary(runner.read_summary(tmp_path, study_id), _headline(str(tmp_path), study_id))
    printed = capsys.readouterr().out
    assert "1M1T at 200/300 km/h (swept)" in printed and "250 km/h" not in printed, printed
    assert "sweep of speed_kmh [km/h]" in printed and printed.count("completed") == 2, printed
    peak = summary["sweep"]["children"][1]["peaks"]["acceleration:car1.body.z"]["peak_mean"]
    assert f"{peak:.4g}" in printed


def _pad_x(x: float, spacing: float) -> float:
    """The pad nearest to ``x`` (m from the zone start): pads lie at the block centres, (i + 1/2) spacing."""
    return (round(x / spacing - 0.5) + 0.5) * spacing


def _check_pads(rail: xr.Dataset, pads: list[float]) -> None:
    """The rail response's snapped name of each value names the expected pad (3 decimals), and ``x`` is it."""
    names = [str(v) for v in rail.snapped_response.values]
    assert all(name.startswith("displacement:rail.z@x=") for name in names), names
    shown = np.array([float(name.split("=")[1]) for name in names])
    np.testing.assert_allclose(shown, pads, rtol=0, atol=5.001e-4)     # the name's x is rounded to 3 decimals
    np.testing.assert_array_equal(rail.x.values, shown)


def _designed_sweep(data: dict, store_dir) -> tuple[str, object]:
    """A sweep whose values ran only their designs (which resolve the names), gathered: (id, root path)."""
    study_id = runner.create_study(data, store_dir)
    path = store.study_path(store_dir, study_id)
    for child in sweep.create_children(store_dir, study_id):
        ctx, _ = graph.plan_study(store.existing_study_path(sweep.children_dir(path), child), "t0")
        graph.design_task(ctx)
    sweep.gather(store_dir, study_id)
    return study_id, path


def test_a_sweep_of_the_sleeper_spacing_names_each_values_own_pad(small_study, tmp_path):
    """The sweep group's snapped names and x are per value: a sweep of the track's geometry selects
    another pad for the same requested x. Only the values' designs run (they resolve the names)."""
    spacings = [0.6, 0.65]
    _, path = _designed_sweep(small_study(sweep={"track.sleeper_spacing": spacings}), tmp_path)
    rail = xr.open_zarr(path, group="sweep").sel(response="displacement:rail.z@x=10")
    pads = [_pad_x(10.0, s) for s in spacings]
    assert pads[0] != pads[1]
    _check_pads(rail, pads)
    assert np.isnan(rail.peak_mean.values).all()          # nothing was simulated


def test_the_sweep_plot_names_its_response_by_the_snapped_name_as_the_other_plots(small_study, tmp_path):
    """``sweep-K`` (its title and its axis) names the response by the pad its values selected, as every
    other plot names its response by its snapped name; values on different pads each show their x."""
    from service import plots
    from service.results import open_study
    from workers import labels

    rail = "displacement:rail.z@x=10"
    study_id, path = _designed_sweep(small_study(sweep={"speed_kmh": [200.0, 300.0]}), tmp_path / "speed")
    snapped = {str(v) for v in xr.open_zarr(path, group="sweep").snapped_response.sel(response=rail).values}
    assert len(snapped) == 1 and snapped != {rail}                       # one pad, not at x = 10 exactly
    name = labels.response_long_name(snapped.pop())
    parent = open_study(tmp_path / "speed", study_id)
    assert plots.catalog(parent)["sweep-0"].title == f"Against speed_kmh: {name}"
    drawn = plots.figure(parent, "sweep-0")
    assert drawn.axes[0].get_ylabel() == f"{name} [mm]"
    assert plots.figure(parent, "sweep-1").axes[0].get_ylabel().startswith(     # a vehicle DOF: no x to snap
        labels.response_long_name("acceleration:car1.body.z") + " [")

    spacings = [0.6, 0.65]
    study_id, path = _designed_sweep(small_study(sweep={"track.sleeper_spacing": spacings}), tmp_path / "spacing")
    parent = open_study(tmp_path / "spacing", study_id)
    ylabel = plots.figure(parent, "sweep-0").axes[0].get_ylabel()
    assert ylabel.startswith(labels.response_long_name(rail)), ylabel
    pads = [f"{_pad_x(10.0, s):.3f}" for s in spacings]
    assert f"(per value at x = {pads[0]}, {pads[1]} m)" in ylabel, ylabel
    assert plots.catalog(parent)["sweep-0"].title.endswith(ylabel.rsplit(" [", 1)[0])


class _Service:
    """What the sweep routes use of the REST service: the store folder and the registry's lookup."""

    def __init__(self, store_dir):
        self.store_dir = store_dir

    async def get(self, study_id):
        store.existing_study_path(self.store_dir, study_id)
        return study_id


def _check_service_views(store_dir, study_id, data):
    import asyncio

    from service import plots
    from service.adapter import StudyUnknown
    from service.app import create_app
    from service.results import open_study
    from service.routes import sweeps

    service = _Service(store_dir)
    listed = asyncio.run(sweeps.list_values(study_id, service))
    assert listed["field"] == "speed_kmh" and listed["units"] == "km/h"
    assert [(v["value"], v["status"]) for v in listed["values"]] == [(200.0, "completed"), (300.0, "completed")]
    child = asyncio.run(sweeps.get_value(study_id, 1, service))
    assert child["status"] == "completed" and child["id"] == sweep.child_id(study_id, 1)
    summary = asyncio.run(sweeps.get_value_summary(study_id, 1, service))["summary"]
    assert summary["status"] == "completed"
    series = asyncio.run(sweeps.get_value_series(study_id, 1, "acceleration:car1.body.z", service))
    child_dir, child_id = sweep.child_store(store_dir, study_id, 1)
    expected = runner.read_response(child_dir, child_id, "acceleration:car1.body.z")["mean"]
    np.testing.assert_array_equal(np.asarray(series["mean"], dtype=float), expected)
    png = asyncio.run(sweeps.get_value_plot(study_id, 1, "statistics-1", service)).body
    assert png.startswith(plots.PNG_SIGNATURE)
    with pytest.raises(StudyUnknown):
        asyncio.run(sweeps.get_value(study_id, 2, service))
    # the sweep's own plots: one per response, against the swept value
    parent = open_study(store_dir, study_id)
    assert sorted(plots.catalog(parent)) == [f"sweep-{k}" for k in range(len(data["responses"]))]
    assert plots.render(parent, "sweep-1").startswith(plots.PNG_SIGNATURE)
    paths = set(create_app().openapi()["paths"])
    assert {"/studies/{study_id}/sweep", "/studies/{study_id}/sweep/{k}/responses/{response}"} <= paths


def test_a_sweep_runs_on_a_dask_cluster_through_the_ordinary_resume(small_study, dask_client, tmp_path):
    data = small_study(sweep={"track.pad_stiffness": [6.0e7, 1.2e8]}, limits=LIMITS)
    study_id = runner.create_study(data, tmp_path)
    seen = []
    outcome = runner.resume(study_id, tmp_path, client=dask_client, progress=seen.append)
    assert outcome.status == "completed", outcome.summary
    # the CLI's progress names each value, and the analysis tasks the study has (limits, not PDEM)
    messages = [p.message for p in seen]
    for k, label in enumerate(("6e+07 N/m", "1.2e+08 N/m")):
        assert any(m.startswith(f"value {k + 1} of 2 (track.pad_stiffness = {label}): ") for m in messages), messages
    analysis = [p.message for p in seen if p.stage == "analysis"]
    assert analysis and all(m.endswith("(limits)") for m in analysis), analysis
    assert not any("PDEM" in m or "Monte Carlo" in m for m in messages), messages
    assert [p.stage for p in seen].count("value") == 2          # a value's end is not the sweep's "finished"
    from service.commands.run import _headline

    headline = _headline(str(tmp_path), study_id)
    assert "sweep of track.pad_stiffness over 6e+07, 1.2e+08 N/m" in headline, headline
    assert runner.study_status(tmp_path, study_id).status == "completed"
    group = xr.open_zarr(store.study_path(tmp_path, study_id), group="sweep", consolidated=False).load()
    assert group.sweep.attrs["units"] == "N/m" and list(group.sweep.values) == [6.0e7, 1.2e8]
    # a stiffer pad: a smaller rail deflection under the same train
    rail = np.abs(group.peak_mean.sel(response="displacement:rail.z@x=10").values)
    assert rail[1] < rail[0], rail
    child_dir, child = sweep.child_store(tmp_path, study_id, 1)
    assert runner.read_spec(child_dir, child).track.pad_stiffness == 1.2e8


def test_a_pdem_sweep_gathers_each_values_pdem_statistics(small_study, tmp_path):
    pad = {"random": ["k_pc"], "k_pc": {"mean": 79e6, "std": 20e6, "shared": True}}
    data = small_study(analysis="pdem", random_parameters=pad, design={"method": "glp", "n": 3},
                       responses=["acceleration:car1.body.z"], limits={"acceleration:car1.body.z": 0.13},
                       sweep={"speed_kmh": [200.0, 250.0]})
    outcome = runner.run_in_process(data, tmp_path)
    assert outcome.status == "completed", outcome.summary
    group = xr.open_zarr(outcome.path, group="sweep", consolidated=False).load()
    for k, speed in enumerate((200.0, 250.0)):
        child_dir, child = sweep.child_store(tmp_path, outcome.study_id, k)
        pdem = xr.open_zarr(store.existing_study_path(child_dir, child), group="pdem", consolidated=False).load()
        mean, std = pdem["mean"].isel(response=0).values, pdem["std"].isel(response=0).values
        i = int(np.nanargmax(np.abs(mean)))
        got = group.sel(sweep=speed, response="acceleration:car1.body.z")
        assert float(got.peak_mean) == mean[i] and float(got.std_at_peak) == std[i] and std[i] > 0
        assert float(got.lower_at_peak) <= float(got.peak_mean) <= float(got.upper_at_peak)
        limits = xr.open_zarr(store.existing_study_path(child_dir, child), group="limits", consolidated=False).load()
        assert float(group.standard_error.sel(sweep=speed).item()) == \
            float(limits.standard_error.sel(limit="acceleration:car1.body.z"))


def test_a_string_valued_sweep_with_a_zone_gathers_its_envelopes(small_study, tmp_path, capsys):
    zone = "displacement:rail.z@x=0..6"
    data = small_study(responses=[zone, "acceleration:car1.body.z"], limits={zone: 0.5e-3},
                       sweep={"irregularity.spectrum": ["german-low", "german-high"]})
    outcome = runner.run_in_process(data, tmp_path)
    assert outcome.status == "completed", outcome.summary
    group = xr.open_zarr(outcome.path, group="sweep", consolidated=False).load()
    # the swept strings are the coordinate (written once), selectable by value
    assert [str(v) for v in group.sweep.values] == ["german-low", "german-high"]
    assert group.sweep.attrs == {"units": "1", "long_name": "irregularity.spectrum"}
    body = np.abs(group.peak_mean.sel(response="acceleration:car1.body.z").values)
    assert body[1] > body[0], body                       # the rougher class shakes the body more
    envelope = xr.open_zarr(outcome.path, group=sweep.zone_group_name(0), consolidated=False).load()
    assert envelope.maximum_mean.dims == ("sweep", "position")
    assert [str(v) for v in envelope.sweep.values] == ["german-low", "german-high"]
    for name in envelope.data_vars:
        assert envelope[name].attrs["units"] and envelope[name].attrs["long_name"], name
    for k, spectrum in enumerate(("german-low", "german-high")):
        child_dir, child = sweep.child_store(tmp_path, outcome.study_id, k)
        own = xr.open_zarr(store.existing_study_path(child_dir, child), group="zones/1", consolidated=False).load()
        np.testing.assert_array_equal(envelope.position.values, own.position.values)
        for name in ("mean_max", "maximum_mean", "maximum_upper", "exceedance_probability", "standard_error"):
            np.testing.assert_array_equal(envelope[name].sel(sweep=spectrum).values, own[name].values)
        # deterministic: the running maximum is the history's own max |z| at each position
        points = xr.open_zarr(store.existing_study_path(child_dir, child), group="points", consolidated=False)
        names = runner.response_names(child_dir, child)
        first = own.response.values[0]
        history = store.response_history(points, names.get(str(first), str(first))).isel(point=0)
        t0, t1 = runner.read_spec(child_dir, child).analysis_window()
        inside = history.sel(time=slice(t0 - 1e-12, t1 + 1e-12)).values
        assert float(envelope.maximum_mean.sel(sweep=spectrum).values[0]) == pytest.approx(
            np.abs(inside).max(), rel=1e-12)
    assert set(outcome.summary["sweep"]["zones"]) == {zone}
    # plots: the categorical axis names the classes; the envelope per value
    from service import plots
    from service.results import open_study

    parent = open_study(tmp_path, outcome.study_id)
    assert sorted(plots.catalog(parent)) == ["sweep-0", "sweep-envelope-0"]     # the zone: its own group and plot
    assert [str(r) for r in group.response.values] == ["acceleration:car1.body.z"]
    drawn = plots.figure(parent, "sweep-0")
    assert [t.get_text() for t in drawn.axes[-1].get_xticklabels()] == ["german-low", "german-high"]
    assert plots.render(parent, "sweep-envelope-0").startswith(plots.PNG_SIGNATURE)
    from service.commands.run import _headline, _print_summary

    capsys.readouterr()
    _print_summary(runner.read_summary(tmp_path, outcome.study_id), _headline(str(tmp_path), outcome.study_id))
    printed = capsys.readouterr().out
    assert "german-high" in printed and "sweep of irregularity.spectrum over german-low, german-high" in printed
