"""The service's layers without a server: settings, limits, registry, results, plots and report.

Small studies of every analysis are run in process (no Dask) once for the module; their stores are
read back here with xarray, independently of :mod:`service.results`.
"""

import io
import json
import re

import numpy as np
import pytest
import xarray as xr

from service import plots, results
from service.lifecycle import Graph, Status, StudyState
from service.limits import check_limits
from service.registry import Registry, StudyRecord
from service.report import write_report
from service.settings import Settings
from workers import runner
from workers.study_spec import validate_spec

PAD = {"random": ["k_pc"], "k_pc": {"mean": 79e6, "std": 8.5e6, "shared": True}}


# --------------------------------------------------------------------------- settings and limits
def test_settings_come_from_the_tbtss_environment(monkeypatch, tmp_path):
    monkeypatch.setenv("TBTSS_STORE", str(tmp_path / "s"))
    monkeypatch.setenv("TBTSS_SCHEDULER", "")
    monkeypatch.setenv("TBTSS_API_TOKEN", "abc")
    monkeypatch.setenv("TBTSS_MAX_POINTS", "12")
    settings = Settings()
    assert settings.store == tmp_path / "s" and settings.scheduler is None and settings.token == "abc"
    assert settings.max_points == 12 and settings.registry_path == tmp_path / "s" / "registry.sqlite3"
    assert "abc" not in repr(settings)                       # the token is a secret
    assert Settings(scheduler="tcp://h:8786").scheduler == "tcp://h:8786"   # options override the environment
    monkeypatch.setenv("TBTSS_MAX_POINTS", "-1")
    with pytest.raises(ValueError, match="max_points"):
        Settings()


def test_limits_measure_the_spec_as_the_spec_defines_it(small_study):
    spec = validate_spec(small_study(analysis="verification", random_parameters=PAD, design={"method": "gp", "n": 7},
                                     mcs={"n_samples": 9}))
    # the core's duration: until the last wheel is end_after_zone past the zone, in whole time steps
    track, speed = spec.track, spec.speed_kmh / 3.6
    travel = track.start_before_zone + track.zone_length + track.end_after_zone + spec.train.wheel_span()
    steps = int(np.ceil(travel / (speed * spec.solver.dt) - 1e-9))
    duration = steps * spec.solver.dt
    assert (spec.n_steps, spec.run_duration()) == (steps, duration)
    exact = Settings(max_points=16, max_duration=duration, max_time_steps=steps)
    assert check_limits(spec, exact) == []                    # 7 + 9 simulations
    over = check_limits(spec, Settings(max_points=15, max_duration=duration * 0.99, max_time_steps=steps - 1))
    assert [(o.limit, o.path) for o in over] == [("max_points", "design.n"), ("max_duration", "track"),
                                                 ("max_time_steps", "solver.dt")]
    assert "16 simulations" in over[0].message


def test_a_zone_is_refused_by_its_estimated_store_size_not_by_a_count_of_responses(small_study):
    """No cap of 64 responses: a 98-pad zone passes unless its estimate is over a byte limit, and the
    refusal carries the estimate; the zone's part of the estimate is its positions' arrays."""
    from service.limits import VALUE_BYTES, estimate_cost

    def spec_of(x_end: float):
        return validate_spec(small_study(analysis="pdem", random_parameters=PAD, design={"method": "gp", "n": 7},
                                         track={**small_study()["track"], "zone_sections": 6},
                                         responses=[f"displacement:rail.z@x=0..{x_end}", "acceleration:car1.body.z"]))

    big = spec_of(59.6)                                       # 0, 0.615 … 59.655 m: 98 pads
    assert len(big.zones[0].responses) == 97 and len(big.responses) == 98
    cost = estimate_cost(big)
    assert cost.responses == 98
    assert check_limits(big, Settings(max_store_bytes=cost.store_bytes, max_worker_bytes=cost.point_bytes
                                      + cost.analysis_bytes)) == []
    (over,) = check_limits(big, Settings(max_store_bytes=cost.store_bytes - 1))
    assert (over.limit, over.path) == ("max_store_bytes", "responses") and over.estimate == cost.as_dict()
    assert "98 responses" in over.message
    # one pad more: its full-rate histories (3 variables), PDF grid and zone arrays, nothing else
    small, one_more = estimate_cost(spec_of(59.0)), estimate_cost(spec_of(59.6))
    display = big.n_steps // big.display_decimation + 1
    # (the display arrays of both stored variables, displacement and acceleration, span every DOF)
    per_position = (7 * (big.n_steps + 1) * 3 + display * big.pdem.pdf_bins + 7 * display * 2
                    + 4 * display + 7) * VALUE_BYTES
    assert one_more.store_bytes - small.store_bytes == per_position
    over = check_limits(big, Settings(max_worker_bytes=cost.analysis_bytes - 1, max_store_bytes=cost.store_bytes))
    (memory,) = [o for o in over if "analysis task" in o.message]
    assert memory.limit == "max_worker_bytes" and memory.path == "design.n" and memory.estimate == cost.as_dict()
    assert {o.limit for o in over} == {"max_worker_bytes"}


# --------------------------------------------------------------------------- registry
def record(study_id: str, status=Status.QUEUED) -> StudyRecord:
    return StudyRecord(study_id, "s", "pdem", status, False, 0, 10, "2026-01-01T00:00:00+00:00", None, None, None)


def test_the_registry_keeps_studies_across_instances_newest_first(tmp_path):
    path = tmp_path / "store" / "registry.sqlite3"
    first = Registry(path)
    for k, status in enumerate((Status.COMPLETED, Status.RUNNING, Status.QUEUED)):
        first.insert(record(f"s-{k}", status))
    first.save_state(StudyState("s-1", Status.RUNNING, Graph.ON_CLUSTER, cancel_requested=True, done=4, total=10,
                                started_at="2026-01-01T00:01:00+00:00"))
    again = Registry(path)                                   # a restarted API opens the same file
    assert [r.id for r in again.list()] == ["s-2", "s-1", "s-0"]
    assert [r.id for r in again.active()] == ["s-1", "s-2"]  # oldest first: the order to resume them
    assert again.count_active() == 2 and again.ids() == {"s-0", "s-1", "s-2"}
    row = again.get("s-1")
    assert (row.done, row.cancel_requested, row.started_at) == (4, True, "2026-01-01T00:01:00+00:00")
    assert row.state().graph == Graph.NONE                   # no graph survives a restart
    assert again.delete("s-0") and not again.delete("s-0") and again.get("s-0") is None
    with pytest.raises(Exception, match="UNIQUE"):
        again.insert(record("s-1"))


# --------------------------------------------------------------------------- stores of every analysis
@pytest.fixture(scope="module")
def stores(tmp_path_factory):
    from conftest import SMALL_STUDY

    root = tmp_path_factory.mktemp("stores")
    base = json.loads(json.dumps(SMALL_STUDY))
    rail = base["responses"][0]
    specs = {
        "deterministic": base,
        "verification": {**base, "name": "ver", "analysis": "verification", "random_parameters": PAD,
                         "design": {"method": "gp", "n": 6}, "mcs": {"n_samples": 8, "bins": 12},
                         "pdem": {"exceedance_limits": {rail: [9.0e-4, 1.0e-3]}}},
        "mcs": {**base, "name": "mcs", "analysis": "mcs", "random_parameters": PAD, "mcs": {"n_samples": 6}},
        "sensitivity": {**base, "name": "sens", "analysis": "sensitivity",
                        "sensitivity": {"factors": ["k_pc", "k_s"], "n_levels": 3}},
    }
    out = {}
    for kind, spec in specs.items():
        outcome = runner.run_in_process(spec, root)
        assert outcome.status == "completed", outcome.summary
        out[kind] = results.open_study(root, outcome.study_id)
    return root, out


EXPECTED_PLOTS = {
    "deterministic": {"histories", "statistics"},
    "verification": {"histories", "pdf-contour", "pdf-surface", "pdem-vs-mcs"},
    "mcs": {"histories", "statistics"},
    "sensitivity": {"histories", "sensitivity"},
}


def decode(png: bytes) -> np.ndarray:
    from matplotlib import image
    from PIL import Image

    assert png[:8] == plots.PNG_SIGNATURE
    Image.open(io.BytesIO(png)).verify()
    pixels = image.imread(io.BytesIO(png), format="png")
    assert pixels.shape[0] > 200 and pixels.shape[1] > 200 and pixels.std() > 0.01
    return pixels


@pytest.mark.parametrize("kind", list(EXPECTED_PLOTS))
def test_every_analysis_offers_its_plots_and_each_renders(stores, kind):
    _, studies = stores
    study = studies[kind]
    catalogue = plots.catalog(study)
    n = len(study.responses)
    expected = {f"{name}-{k}" for name in EXPECTED_PLOTS[kind] for k in range(n)}
    if kind == "verification":
        expected.add("extreme-0")                            # exceedance asked for the rail only
    assert set(catalogue) == expected
    for name, info in catalogue.items():
        assert info.response == study.responses[int(name.rsplit("-", 1)[1])]
        decode(plots.render(study, name))
    with pytest.raises(results.NotAvailable):
        plots.render(study, f"histories-{n}")


@pytest.mark.parametrize("kind", list(EXPECTED_PLOTS))
def test_plot_labels_are_human_names_with_units_and_signs(stores, kind):
    """No axis is labelled with a machine name (``displacement:rail.z@x=...``); the response's long name
    and displayed unit label it, every density (colour bars included) carries its unit, and the figure's
    foot gives the sign convention."""
    from workers import labels

    _, studies = stores
    study = studies[kind]
    for name, info in plots.catalog(study).items():
        response = study.responses[int(name.rsplit("-", 1)[1])]
        figure = plots.figure(study, name)
        axes_labels = [text for ax in figure.axes for text in (ax.get_xlabel(), ax.get_ylabel(), ax.get_title())
                       + ((ax.get_zlabel(),) if hasattr(ax, "get_zlabel") else ()) if text]
        assert not [text for text in axes_labels + [info.title] if response in text], (name, axes_labels)
        # the title describes the snapped name: the actual x of the pad or mid-bay
        assert labels.response_long_name(study.snapped[int(name.rsplit("-", 1)[1])]) in info.title
        units = plots._scale(study.units(int(name.rsplit("-", 1)[1])))[1]
        assert any(f"[{units}]" in text for text in axes_labels), axes_labels         # the displayed unit
        densities = [text for text in axes_labels if text == "PDF" or text.startswith("PDF [")]
        assert all(re.fullmatch(r"PDF \[1(/.+)?\]", text) for text in densities), densities
        foot = figure.get_supxlabel()
        assert labels.sign_convention(response) in foot and response in foot
        if name.startswith("pdf-contour"):                       # the colour bars: one per panel
            bars = [ax.get_ylabel() for ax in figure.axes if ax.get_label() == "<colorbar>"]
            per = units if units.isalpha() else f"({units})"           # 1/mm, 1/(m/s^2)
            assert bars == [f"PDF [1/{per}]"] * 2, bars


def test_block_means_keep_the_mass_of_a_density():
    rng = np.random.default_rng(3)
    density = rng.random((37, 250))
    coarse = plots._block_mean(plots._block_mean(density, 0, 10), 1, 40)
    size_t, size_z = -(-37 // 10), -(-250 // 40)
    kept = density[: (37 // size_t) * size_t, : (250 // size_z) * size_z]
    assert coarse.shape == (37 // size_t, 250 // size_z)
    np.testing.assert_allclose(coarse.sum() * size_t * size_z, kept.sum())


def test_the_exceedance_curve_drawn_agrees_with_the_exceedance_computed(stores):
    _, studies = stores
    pdem = xr.open_zarr(studies["verification"].path, group="pdem", consolidated=False).isel(response=0)
    z, pdf = pdem.extreme_z.values, pdem.extreme_pdf.values
    curve = plots.exceedance_curve(z, pdf)
    assert curve[0] == pytest.approx(1.0, abs=pdf[0] * (z[1] - z[0])) and np.all(np.diff(curve) <= 1e-15)
    bin_mass = float(np.max(pdf) * (z[1] - z[0]))
    for limit, computed in zip(pdem.limit_value.values, pdem.exceedance.values, strict=True):
        # the pipeline integrates the density beyond the limit; the curve is read between bin centres
        assert abs(np.interp(limit, z, curve, left=1.0, right=0.0) - computed) <= bin_mass


def test_series_are_the_stored_statistics_in_the_window(stores):
    _, studies = stores
    study = studies["verification"]
    name = study.responses[0]
    for source in ("pdem", "mcs"):
        group = xr.open_zarr(study.path, group=source, consolidated=False).sel(response=name)
        window = group.sel(time=slice(0.3, 0.6)).isel(time=slice(None, None, 3))
        got = results.series(study, study.requested[0], t0=0.3, t1=0.6, stride=3, source=source)
        assert got["response"] == name and got["source"] == source and got["value"] is None
        np.testing.assert_array_equal(got["time"], window.time.values)
        for statistic in ("mean", "std", "lower", "upper"):
            np.testing.assert_array_equal(got[statistic], window[statistic].values)
    assert results.series(study, name)["source"] == "pdem"       # the default of a verification
    with pytest.raises(results.NotAvailable) as missing:
        results.series(studies["sensitivity"], name)
    assert missing.value.code == 409
    with pytest.raises(results.NotAvailable) as unknown:
        results.series(study, "displacement:rail.z@x=99")
    assert unknown.value.code == 404
    # one case of a sensitivity study, and its parameter values
    case = results.series(studies["sensitivity"], name, point=4)
    points = xr.open_zarr(studies["sensitivity"].path, group="points", consolidated=False)
    variable, target = name.split(":", 1)
    np.testing.assert_array_equal(case["value"], points[variable].isel(point=4).sel(dof=target).values)
    table = results.points_table(studies["sensitivity"])
    assert table["parameters"] == ["k_pc", "c_pc", "k_b", "c_b", "k_s", "c_s"]
    np.testing.assert_array_equal([row["theta"] for row in table["points"]], points.theta.values)


def test_the_report_writes_every_plot_and_the_figures_of_the_summary(stores, tmp_path):
    root, studies = stores
    study = studies["verification"]
    report = write_report(root, study.study_id, tmp_path / "out")
    assert set(report.plots) == set(plots.catalog(study))
    for path in report.plots.values():
        decode(path.read_bytes())
    document = json.loads(report.summary_json.read_text())
    assert document["summary"] == study.summary and document["status"] == "completed"
    text = report.summary_markdown.read_text()
    comparison = xr.open_zarr(study.path, group="comparison", consolidated=False)
    for name in study.responses:
        deviation = float(comparison.mean_deviation.sel(response=name))
        assert f"| `{name}` | {100 * deviation:.3g} %" in text
    pdem = xr.open_zarr(study.path, group="pdem", consolidated=False).sel(response=study.responses[0])
    exceedance = ", ".join(f"{limit:.4g}: {p:.4g}" for limit, p in zip(pdem.limit_value.values,
                                                                        pdem.exceedance.values, strict=True))
    assert f"| {exceedance} |" in text
    sensitivity = write_report(root, studies["sensitivity"].study_id, tmp_path / "sens")
    delta = xr.open_zarr(studies["sensitivity"].path, group="sensitivity", consolidated=False).delta_percent
    row = delta.sel(factor="k_s", response=studies["sensitivity"].responses[0]).values
    assert "| k_s | " + " | ".join(f"{v:.4g}" for v in row) + " |" in sensitivity.summary_markdown.read_text()


def test_the_loop_watch_reports_callbacks_that_hold_the_loop(caplog):
    import asyncio
    import time

    from service.app import WALL_FACTOR, watch_event_loop

    def burn(seconds):
        end = time.thread_time() + seconds
        while time.thread_time() < end:
            pass

    async def scenario():
        watch_event_loop(asyncio.get_running_loop(), 0.05)
        await asyncio.sleep(0)           # the watch times the callbacks from the next one on
        burn(0.15)                       # work on the loop: reported
        await asyncio.sleep(0)
        time.sleep(0.2)                  # a short blocking wait: below WALL_FACTOR x budget, not reported
        await asyncio.sleep(0)
        time.sleep(WALL_FACTOR * 0.05 + 0.2)   # a long blocking wait: reported
        await asyncio.sleep(0)
        await asyncio.to_thread(burn, 0.2)     # work in a thread: not the loop's

    original = asyncio.events.Handle._run
    try:
        with caplog.at_level("WARNING", logger="tbtss.service"):
            asyncio.run(scenario())
    finally:
        asyncio.events.Handle._run = original
    held = [r.getMessage() for r in caplog.records if "event loop held" in r.getMessage()]
    assert len(held) == 2, held
    cpu = [float(m.split("(")[1].split(" s of CPU")[0]) for m in held]
    assert cpu[0] >= 0.15 and cpu[1] < 0.05
    assert all("a step of task" in m and m.endswith(".scenario)") for m in held), held   # its coroutine, by name


# --------------------------------------------------------------------------- the study pages
def test_the_study_pages_are_one_frame_around_each_pages_content():
    import asyncio
    from pathlib import Path

    import httpx

    from service.app import create_app

    app = create_app()

    async def pages(*urls: str) -> list[httpx.Response]:
        # the app in this process, without its lifespan (the pages need no service): httpx's own ASGI transport
        async with httpx.AsyncClient(transport=httpx.ASGITransport(app=app), base_url="http://127.0.0.1") as http:
            return [await http.get(url) for url in urls]

    script = (Path(__file__).resolve().parent.parent / "service" / "static" / "ui.js").read_text()
    looked_up = set(re.findall(r'getElementById\("([^"]+)"\)', script)) | {"studies"}   # "#studies tbody"
    found = set()
    *frames, docs = asyncio.run(pages("/ui", "/ui/studies/small-20260101-000000-abcdef", "/docs"))
    for answer, name, title in zip(frames, ("studies", "study"), ("tbtss studies", "tbtss study"), strict=True):
        assert answer.status_code == 200 and answer.headers["cache-control"] == "no-cache", answer.text
        html = answer.text
        assert html.startswith("<!doctype html>\n") and html.endswith("</html>\n") and "$" not in html
        assert f"<title>{title}</title>" in html and f'<body data-page="{name}">' in html
        # the frame's parts once each, the page's own content between the notice and the script
        for part in ('<link rel="stylesheet" href="/static/ui.css">', '<form id="token-form" hidden>',
                     '<p id="notice" role="status"></p>', '<script src="/static/ui.js"></script>'):
            assert html.count(part) == 1, part
        own = html.split('<p id="notice" role="status"></p>\n')[1].split('\n<script src=')[0]
        assert own and own.lstrip().startswith("<") and "<body" not in own and "<head" not in own
        found |= set(re.findall(r'id="([^"]+)"', html))
    assert looked_up <= found, looked_up - found       # every element the script looks up is on a page
    assert docs.text.count("<html") == 1  # the documentation pages are served whole
