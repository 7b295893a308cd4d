"""The REST service for real: ``tbtss serve`` processes on loopback ports, a real Dask cluster (a
``dask scheduler`` and two ``dask worker`` processes, as docker-compose runs them), httpx.

One cluster and one main API server are shared by the module; the restart, token and local-cluster
tests start their own API processes. Results are checked against the store read independently
with xarray, PNGs are decoded with PIL and matplotlib, the OpenAPI document is exercised with
schemathesis.
"""

import contextlib
import io
import json
import os
import re
import signal
import subprocess
import sys
import time
from pathlib import Path

import httpx
import numpy as np
import psutil
import pytest
import xarray as xr

from tests.test_pipeline_topology import free_port, stop_processes
from workers import runner
from workers.study_spec import WHEEL_VARIABLES

ROOT = Path(__file__).resolve().parent.parent
DASK = str(Path(sys.executable).parent / "dask")
PAD = {"random": ["k_pc"], "k_pc": {"mean": 79e6, "std": 8.5e6, "shared": True}}
PNG = b"\x89PNG\r\n\x1a\n"
#: Limits of the main server (small, so that the tests can cross each one).
LIMITS = {"TBTSS_MAX_POINTS": "40", "TBTSS_MAX_DURATION": "3", "TBTSS_MAX_TIME_STEPS": "40000",
          "TBTSS_MAX_STORE_BYTES": str(200 * 2**20), "TBTSS_MAX_BODY_BYTES": "20000", "TBTSS_MAX_ACTIVE_STUDIES": "1"}
#: Event-loop callbacks of the API using more CPU than this (or 20 times it in wall time) are logged
#: by the service's loop watch, and fail the test.
LOOP_BUDGET = 0.1


def environment(**extra) -> dict:
    from workers.cluster import worker_environment

    env = {k: v for k, v in os.environ.items() if not k.startswith("TBTSS_")}
    return {**env, **worker_environment(), "PYTHONPATH": str(ROOT), **extra}


@pytest.fixture(scope="module", autouse=True)
def no_server_left_behind():
    yield
    for server in Api.started:
        if server.process.poll() is None:
            server.process.kill()
            server.process.wait(timeout=10)
    Api.started.clear()


@contextlib.contextmanager
def compose_cluster(logs: Path):
    """A scheduler and two single-threaded workers on loopback, as docker-compose runs them; yields the
    scheduler address. Started once for the session by ``tests/conftest.py``'s ``cluster`` fixture
    (this module and ``test_service_hardening`` share it)."""
    env = environment()
    port = free_port()
    address = f"tcp://127.0.0.1:{port}"
    processes = [subprocess.Popen([DASK, "scheduler", "--host", "127.0.0.1", "--port", str(port),
                                   "--dashboard-address", f"127.0.0.1:{free_port()}"], env=env,
                                  stdout=subprocess.DEVNULL, stderr=open(logs / "scheduler.log", "w"))]
    for k in range(2):
        processes.append(subprocess.Popen([DASK, "worker", address, "--nthreads", "1", "--nworkers", "1",
                                           "--memory-limit", "2GiB", "--local-directory", str(logs / f"w{k}")],
                                          env=env, stdout=subprocess.DEVNULL, stderr=open(logs / f"w{k}.log", "w")))
    try:
        from distributed import Client

        with Client(address, timeout="180s") as client:
            client.wait_for_workers(2, timeout=300)
        yield address
    finally:
        stop_processes(processes)


class Api:
    """One ``tbtss serve`` process and an httpx client to it."""

    started: list["Api"] = []   # every server of the module, stopped at its end even if a test failed

    def __init__(self, store: Path, log: Path, scheduler: str | None, token: str | None = None, **env: str):
        self.store, self.log_path, self.port = store, log, free_port()
        self.url = f"http://127.0.0.1:{self.port}"
        args = [sys.executable, "-m", "service.cli", "serve", "--port", str(self.port), "--store", str(store),
                "--log-level", "info"]
        if scheduler:
            args += ["--scheduler", scheduler]
        extra = {"TBTSS_PROGRESS_INTERVAL": "0.2", "TBTSS_DEBUG_LOOP": str(LOOP_BUDGET), **env}
        if token:
            extra["TBTSS_API_TOKEN"] = token
        started = time.monotonic()
        self._log_file = open(log, "w")   # closed by stop() and kill()
        self.process = subprocess.Popen(args, env=environment(**extra), cwd=store.parent,
                                        stdout=subprocess.DEVNULL, stderr=self._log_file)
        Api.started.append(self)
        headers = {"Authorization": f"Bearer {token}"} if token else {}
        self.http = httpx.Client(base_url=self.url, timeout=300, headers=headers)   # a loaded 2-core machine
        self._wait_until_up()
        self.startup_seconds = time.monotonic() - started

    def _wait_until_up(self, timeout: float = 300) -> None:   # a loaded 2-core machine imports slowly
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            if self.process.poll() is not None:
                raise RuntimeError(f"tbtss serve exited ({self.process.returncode}):\n{self.log()}")
            try:
                if httpx.get(f"{self.url}/health", timeout=2).status_code == 200:
                    return
            except httpx.TransportError:
                pass
            time.sleep(0.2)
        raise RuntimeError(f"tbtss serve did not come up:\n{self.log()}")

    def log(self) -> str:
        return self.log_path.read_text(errors="replace")

    def raw_status(self, method: str, path: str) -> int:
        """The status of a request whose path is sent byte for byte: httpx (like a browser) removes dot
        segments, so ``/studies/..`` would reach the server as ``/``, the home page's redirect."""
        import http.client

        connection = http.client.HTTPConnection("127.0.0.1", self.port, timeout=300)
        try:
            connection.putrequest(method, path, skip_accept_encoding=True)
            for name, value in self.http.headers.items():
                if name.lower() == "authorization":
                    connection.putheader(name, value)
            connection.endheaders()
            return connection.getresponse().status
        finally:
            connection.close()

    def stop(self) -> bool:
        """SIGTERM; True if the service shut down gracefully (uvicorn re-raises the signal at the end)."""
        self.http.close()
        if self.process.poll() is None:
            self.process.send_signal(signal.SIGTERM)
            try:
                self.process.wait(timeout=30)
            except subprocess.TimeoutExpired:
                self.process.kill()
                self.process.wait()
        self._log_file.close()
        return self.process.returncode in (0, -signal.SIGTERM) and "tbtss service stopped" in self.log()

    def kill(self) -> None:
        self.http.close()
        self.process.send_signal(signal.SIGKILL)
        self.process.wait(timeout=10)
        self._log_file.close()

    def wait_for(self, study_id: str, statuses: tuple[str, ...] = ("completed", "failed", "cancelled"),
                 timeout: float = 180, until=None) -> dict:
        """Poll the study until its status is one of ``statuses`` (or ``until(study)`` holds)."""
        deadline = time.monotonic() + timeout
        while True:
            study = self.http.get(f"/studies/{study_id}").json()
            if (until(study) if until else study["status"] in statuses):
                return study
            assert time.monotonic() < deadline, f"study stuck: {study}"
            time.sleep(0.1)


@pytest.fixture(scope="module")
def api(cluster, tmp_path_factory):
    store = tmp_path_factory.mktemp("api") / "studies"
    server = Api(store, store.parent / "api.log", cluster, **LIMITS)
    yield server
    assert server.stop(), server.log()


@pytest.fixture(scope="module")
def quick(api):
    """The bundled ``quick`` example, submitted over REST and run to completion."""
    spec = api.http.get("/examples/quick").json()
    created = api.http.post("/studies", json=spec)
    assert created.status_code == 202, created.text
    study = api.wait_for(created.json()["id"], timeout=900)   # a fresh kernel cache compiles for minutes when loaded
    return created, study, spec


def png_image(content: bytes) -> np.ndarray:
    """Decode a PNG twice (PIL and matplotlib) and return the pixels."""
    from matplotlib import image
    from PIL import Image

    assert content[:8] == PNG
    with Image.open(io.BytesIO(content)) as picture:
        picture.verify()
    pixels = image.imread(io.BytesIO(content), format="png")
    assert pixels.ndim == 3 and pixels.shape[0] > 100 and pixels.shape[1] > 100
    assert pixels.std() > 0.01  # not a blank canvas
    return pixels


def study_folder(study: dict, api: "Api") -> Path:
    """The study's folder: ``store`` is its name inside the service's store (absolute with a token)."""
    return api.store / study["store"]


def open_points(study: dict, api: "Api") -> xr.Dataset:
    return xr.open_zarr(study_folder(study, api), group="points", consolidated=False)


def history(points: xr.Dataset, response: str, point: int) -> np.ndarray:
    variable, target = response.split(":", 1)
    dim = "wheel" if variable in WHEEL_VARIABLES else "dof"
    return points[variable].isel(point=point).sel({dim: target}).values


# --------------------------------------------------------------------------- health and a whole study
def test_health_reports_the_scheduler_its_workers_and_the_dashboard(api, cluster):
    health = api.http.get("/health").json()
    assert health["status"] == "ok" and health["scheduler"] == "connected" and health["workers"] == 2
    assert health["store"] == "writable" and health["reasons"] == []
    where = api.http.get("/cluster").json()      # the address is not in /health (it needs no token)
    assert where["scheduler"] == cluster and where["workers"] == 2
    assert where["dashboard"] is None or where["dashboard"].startswith("http://")


def test_a_quick_study_runs_to_completion_with_its_summary_series_and_plots(api, quick):
    created, study, spec = quick
    body = created.json()
    assert set(body) == {"id", "status", "links"} and body["status"] == "queued"
    assert created.headers["location"] == body["links"]["self"] == f"/studies/{body['id']}"
    assert re.fullmatch(r"quick-\d{8}-\d{6}-[0-9a-f]{6}", body["id"])     # server-generated id
    assert study["status"] == "completed" and study["error"] is None, study
    assert study["progress"] == {"done": 1, "total": 1}
    assert study["created_at"] <= study["started_at"] <= study["finished_at"]
    listed = api.http.get("/studies").json()["studies"]
    assert listed[0]["id"] == body["id"]                                   # newest first

    # the summary's peaks are the peaks of the stored histories (read here with xarray)
    points = open_points(study, api)
    summary = api.http.get(f"/studies/{body['id']}/summary").json()
    assert summary["status"] == "completed"
    responses = summary["summary"]["responses"]
    assert sorted(responses) == sorted(study["links"]["responses"])
    for name, entry in responses.items():
        values = history(points, name, 0)
        k = int(np.argmax(np.abs(values)))
        assert entry["peak"] == {"value": float(values[k]), "time": float(points.time[k])}

    # series: a window and a stride, equal to the store's values; a deterministic study is a point mass
    name = next(n for n in study["links"]["responses"] if n.startswith("displacement:rail"))
    series = api.http.get(study["links"]["responses"][name], params={"t0": 0.9, "t1": 1.3, "stride": 7}).json()
    time_axis = points.time.values
    window = np.flatnonzero((time_axis >= 0.9) & (time_axis <= 1.3))[::7]
    np.testing.assert_array_equal(series["time"], time_axis[window])
    np.testing.assert_array_equal(series["mean"], history(points, name, 0)[window])
    assert series["lower"] == series["upper"] == series["mean"] and set(series["std"]) == {0.0}
    # the links and the answer name the response as the spec did; the snapped name stands beside it
    assert name == "displacement:rail.z@x=37.5" and series["response"] == series["requested"] == name
    assert series["units"] == "m" and series["snapped_response"] == "displacement:rail.z@x=37.515"
    assert points.sel(dof="rail.z@x=37.5").snapped_dof.values == "rail.z@x=37.515"
    # the snapped name reaches the same series
    same = api.http.get(f"/studies/{body['id']}/responses/displacement:rail.z@x=37.515",
                        params={"t0": 0.9, "t1": 1.3, "stride": 7}).json()
    assert same["mean"] == series["mean"] and same["response"] == name

    # every plot it lists is a PNG that decodes
    plots = study["links"]["plots"]
    n = len(spec["responses"])
    assert sorted(plots) == sorted([f"histories-{k}" for k in range(n)] + [f"statistics-{k}" for k in range(n)])
    for plot in plots.values():
        answer = api.http.get(plot["url"])
        assert answer.status_code == 200 and answer.headers["content-type"] == "image/png"
        png_image(answer.content)


def test_a_3d_study_runs_over_rest_with_its_3d_responses_and_plots(api, quick, small_study):
    spec = small_study(name="small-3d", model="3d",
                       responses=["displacement:rail.left.y@x=10", "acceleration:car1.body.y",
                                  "lateral_force:car1.wheelset1.left", "derailment_coefficient:car1.wheelset1.left",
                                  "unloading_ratio:car1.wheelset1.right"])
    created = api.http.post("/studies", json=spec)
    assert created.status_code == 202, created.text
    study = api.wait_for(created.json()["id"], timeout=600)
    assert study["status"] == "completed" and study["error"] is None, study
    points = open_points(study, api)
    assert list(points.wheel.values) == ["car1.wheelset1.left", "car1.wheelset1.right"]
    # the series of Q/P over REST is the stored one
    series = api.http.get(study["links"]["responses"]["derailment_coefficient:car1.wheelset1.left"]).json()
    assert series["units"] == "1"
    stored = history(points, "derailment_coefficient:car1.wheelset1.left", 0)
    np.testing.assert_array_equal(series["mean"], stored)
    lateral = history(points, "lateral_force:car1.wheelset1.left", 0)
    assert np.abs(stored).max() > 0.01 and np.abs(lateral).max() > 1e3       # the irregular track steers
    summary = api.http.get(f"/studies/{study['id']}/summary").json()["summary"]["responses"]
    assert set(summary) == set(study["links"]["responses"])
    for plot in study["links"]["plots"].values():
        answer = api.http.get(plot["url"])
        assert answer.status_code == 200
        png_image(answer.content)


def test_tbtss_report_writes_the_same_plots_and_the_summary(api, quick, tmp_path):
    _, study, _ = quick
    out = tmp_path / "report"
    done = subprocess.run([sys.executable, "-m", "service.cli", "report", study["id"], "--store", str(api.store),
                           "--out", str(out)], env=environment(), capture_output=True, text=True, timeout=120)
    assert done.returncode == 0, done.stderr
    assert sorted(p.stem for p in out.glob("*.png")) == sorted(study["links"]["plots"])
    for path in out.glob("*.png"):
        png_image(path.read_bytes())
    written = json.loads((out / "summary.json").read_text())
    assert written["summary"] == api.http.get(f"/studies/{study['id']}/summary").json()["summary"]
    markdown = (out / "summary.md").read_text()
    assert study["id"] in markdown and all(f"({name}.png)" in markdown for name in study["links"]["plots"])


# --------------------------------------------------------------------------- bad input
def stored_studies(api) -> tuple[int, int]:
    return len(api.http.get("/studies").json()["studies"]), len(list(api.store.glob("*.zarr")))


def test_invalid_specs_are_refused_with_every_problem_and_its_path_and_nothing_is_created(api, quick):
    _, _, spec = quick
    before = stored_studies(api)

    def refused(body=None, **kwargs) -> dict:
        answer = api.http.post("/studies", json=body, **kwargs) if body is not None else \
            api.http.post("/studies", **kwargs)
        assert answer.status_code == 422, answer.text
        report = answer.json()
        assert report["problems"] and all(set(p) == {"path", "message", "limit"} for p in report["problems"])
        return {p["path"]: p["message"] for p in report["problems"]}

    assert "responses" in refused({"analysis": "deterministic"})
    assert "track.zone_sections" in refused({**spec, "track": {"zone_sections": 0}})
    assert "responses[0]" in refused({**spec, "responses": ["displacement:rail.q@x=1"]})
    # several problems at once, each with its own path
    paths = refused({**spec, "colour": "red", "speed_kmh": -5})
    assert {"colour", "speed_kmh"} <= set(paths), paths
    # positive but subnormal: speed_kmh / 3.6 underflows to zero (found by schemathesis)
    assert "speed_kmh" in refused({**spec, "speed_kmh": 5e-324})
    assert "design" in refused({**spec, "analysis": "pdem", "random_parameters": PAD})
    # two names of the same pad: refused at the second field, naming the first, before anything is created
    paths = refused({**spec, "responses": ["displacement:rail.z@x=37.5", "velocity:rail.z@x=37.52"]})
    assert set(paths) == {"responses[1]"} and "responses[0]" in paths["responses[1]"], paths
    assert "rail.z@x=37.515" in paths["responses[1]"]
    assert "" in refused(content=b"{not json", headers={"content-type": "application/json"})
    assert "" in refused(content=b"[1, 2]", headers={"content-type": "application/json"})
    assert "" in refused(content=b"", headers={"content-type": "application/json"})
    # YAML is read as YAML and checked the same way
    yaml_paths = refused(content=b"analysis: deterministic\nspeed_kmh: fast\nresponses: [acceleration:car1.body.z]\n",
                         headers={"content-type": "application/yaml"})
    assert "speed_kmh" in yaml_paths
    assert stored_studies(api) == before


def test_specs_over_a_limit_are_refused_naming_the_limit(api, quick, small_study):
    _, _, spec = quick
    before = stored_studies(api)

    def limit_of(body: dict | None = None, content: bytes | None = None) -> dict:
        answer = api.http.post("/studies", json=body) if content is None else \
            api.http.post("/studies", content=content, headers={"content-type": "application/json"})
        assert answer.status_code == 422, answer.text
        (problem,) = answer.json()["problems"]
        assert problem["limit"] and problem["limit"] in problem["message"]
        return problem

    too_many = small_study(analysis="pdem", random_parameters=PAD, design={"method": "gp", "n": 41})
    assert limit_of(too_many) == {"path": "design.n", "limit": "max_points",
                                  "message": "41 simulations, more than the limit max_points = 40"}
    assert limit_of({**spec, "track": {"end_after_zone": 100.0}})["limit"] == "max_duration"
    assert limit_of({**spec, "solver": {"dt": 2e-5}})["limit"] == "max_time_steps"
    # no count of responses: a 98-pad zone is refused for its estimated store (with the estimate)
    zone = small_study(analysis="pdem", random_parameters=PAD, design={"method": "gp", "n": 40},
                       track={**small_study()["track"], "zone_sections": 6},
                       responses=["displacement:rail.z@x=0..59.6", "acceleration:car1.body.z"])
    refused = limit_of(zone)
    assert refused["limit"] == "max_store_bytes" and refused["path"] == "responses", refused
    assert refused["estimate"]["responses"] == 98 and refused["estimate"]["store_bytes"] > 200 * 2**20
    padded = json.dumps(spec).encode() + b" " * 20_001
    assert limit_of(content=padded)["limit"] == "max_body_bytes"
    assert stored_studies(api) == before


def test_unknown_or_malformed_ids_and_names_are_404_and_nothing_outside_the_store_is_touched(api, quick):
    _, study, _ = quick
    sid = study["id"]
    victim = api.store.parent / "victim.zarr"          # a study-like folder beside the store
    victim.mkdir(exist_ok=True)
    (victim / "zarr.json").write_text('{"zarr_format": 3, "node_type": "group"}')
    well_formed_unknown = "quick-20000101-000000-abcdef"
    bad_ids = [well_formed_unknown, "..", "%2E%2E", "..%2Fvictim", "%2E%2E%2Fvictim", "..%252Fvictim",
               "%2Fetc%2Fpasswd", "registry.sqlite3", f"{sid}.zarr", f"{sid}%00", "a" * 300, "QUICK-" + sid[6:]]
    routes = ["/studies/{}", "/studies/{}/summary", "/studies/{}/points", "/studies/{}/responses/acceleration:car1.body.z",
              "/studies/{}/plots/histories-0.png"]
    for bad in bad_ids:
        for route in routes:
            assert api.raw_status("GET", route.format(bad)) == 404, (route, bad)
        for query in ("", "?purge=true"):
            assert api.raw_status("DELETE", f"/studies/{bad}{query}") == 404, (bad, query)
    # what a browser or httpx sends for /studies/.. is the home page: a redirect to the study list
    assert api.http.get("/studies/..").status_code == 307 and api.http.get("/studies/..").headers["location"] == "/ui"
    bad_names = {"plots": ["..%2F..%2Fregistry.sqlite3", "histories-99", "histories-0.png%2F..%2F..%2Fx", "%2E%2E",
                           "pdf-contour-0", "histories--1"],
                 "responses": ["..%2F..%2Fzarr.json", "..%2Fregistry.sqlite3", "displacement:rail.z@x=99",
                               "%2Fetc%2Fpasswd", "points"]}
    for name in bad_names["plots"]:
        assert api.http.get(f"/studies/{sid}/plots/{name}.png").status_code == 404, name
    for name in bad_names["responses"]:
        assert api.http.get(f"/studies/{sid}/responses/{name}").status_code == 404, name
    for name in ["..%2F..%2Fpyproject", "quick.yaml", "__init__", "%2E%2E", "nope"]:
        assert api.http.get(f"/examples/{name}").status_code == 404, name
    assert (victim / "zarr.json").is_file() and api.http.get(f"/studies/{sid}").status_code == 200


# --------------------------------------------------------------------------- cancellation and purge
def test_cancelling_mid_study_stops_it_and_keeps_its_finished_points_readable(api, quick, small_study):
    spec = small_study(name="long", analysis="pdem", random_parameters=PAD, design={"method": "gp", "n": 40})
    created = api.http.post("/studies", json=spec)
    assert created.status_code == 202, created.text
    sid = created.json()["id"]
    seen = []
    running = api.wait_for(sid, until=lambda s: seen.append(s["progress"]["done"]) or
                           (s["status"] == "running" and s["progress"]["done"] >= 2), timeout=120)
    assert running["progress"]["total"] == 40 and seen == sorted(seen)          # progress only grows
    # the service takes one active study at a time here
    other = api.http.post("/studies", json=api.http.get("/examples/quick").json())
    assert other.status_code == 429 and other.json()["problems"][0]["limit"] == "max_active_studies"
    assert int(other.headers["retry-after"]) > 0
    assert api.http.delete(f"/studies/{sid}", params={"purge": "true"}).status_code == 409   # not while running

    started = time.monotonic()
    answer = api.http.delete(f"/studies/{sid}")
    assert answer.status_code == 202 and (answer.json()["cancel_requested"] or answer.json()["status"] == "cancelled")
    study = api.wait_for(sid, timeout=60)
    stop_seconds = time.monotonic() - started
    assert study["status"] == "cancelled" and not study["cancel_requested"], study
    assert 2 <= study["progress"]["done"] < 40, study                               # caught mid-study

    # the finished points stay stored and readable, with the values the store holds
    table = api.http.get(f"/studies/{sid}/points").json()
    completed = [row["point"] for row in table["points"] if row["status"] == "completed"]
    pending = [row["point"] for row in table["points"] if row["status"] == "pending"]
    assert len(completed) >= 2 and pending and table["parameters"] == ["k_pc"]
    points = open_points(study, api)
    np.testing.assert_array_equal(points.status.values[completed], 1)
    for name, url in study["links"]["responses"].items():
        q = completed[-1]
        series = api.http.get(url, params={"point": q}).json()
        assert series["source"] == "points" and series["mean"] is None
        np.testing.assert_array_equal(series["value"], history(points, name, q))
        assert api.http.get(url, params={"point": pending[0]}).status_code == 409
        assert api.http.get(url).status_code == 409                     # no PDEM statistics: it never ran
    assert api.http.get(f"/studies/{sid}/summary").json()["summary"]["status"] == "cancelled"
    plots = study["links"]["plots"]
    assert plots and all(name.startswith("histories-") for name in plots)
    png_image(api.http.get(plots["histories-0"]["url"]).content)
    assert api.http.delete(f"/studies/{sid}").status_code == 409                   # already cancelled

    assert api.http.delete(f"/studies/{sid}", params={"purge": "true"}).status_code == 204
    assert api.http.get(f"/studies/{sid}").status_code == 404
    assert not study_folder(study, api).exists() and sid not in {s["id"] for s in api.http.get("/studies").json()["studies"]}
    print(f"cancelled after {study['progress']['done']}/40 points, stopped {stop_seconds:.2f} s after DELETE")


# --------------------------------------------------------------------------- restart
def test_an_api_killed_mid_study_and_restarted_lists_and_completes_it(cluster, small_study, tmp_path):
    """SIGKILL the API mid-study, twice: once its graph survives on the cluster (the new API follows
    it to the end), once the cluster is restarted too (the new API resubmits the missing points).

    The test occupies one worker from the start and the other once two points are stored, so that
    the study is still unfinished when the new API comes up, however fast its points run."""
    from distributed import Client, Event

    def hold(name, started):  # occupies a worker until the test lets go (defined here: shipped by value)
        from distributed import Event

        Event(started).set()  # runs on the worker's one thread: the task it had in hand has returned
        Event(name).wait(timeout=120)

    def occupy(client, worker, gate):
        """Run ``hold`` on ``worker`` and wait until it *executes* (not merely is assigned to it): a
        worker has one thread, so from then on no point of the study lands from that worker."""
        started = f"{gate}-started-{len(holds)}"
        future = client.submit(hold, gate, started, workers=[worker], allow_other_workers=False, priority=1000,
                               pure=False)
        assert Event(started, client=client).wait(timeout=120), "the worker was not taken"
        return future

    store = tmp_path / "studies"
    spec = small_study(name="restart", analysis="pdem", random_parameters=PAD, design={"method": "gp", "n": 12})
    reference = runner.run_in_process(spec, tmp_path / "reference")
    server = Api(store, tmp_path / "api-0.log", cluster)
    for attempt, wipe_cluster in enumerate((False, True)):
        with Client(cluster, timeout="30s") as client:
            gate = f"tbtss-test-hold-{attempt}"
            first, second = list(client.scheduler_info(n_workers=-1)["workers"])
            holds = []
            holds.append(occupy(client, first, gate))
            sid = server.http.post("/studies", json=spec).json()["id"]
            path = store / f"{sid}.zarr"
            server.wait_for(sid, until=lambda s: s["progress"]["done"] >= 2, timeout=120)
            holds.append(occupy(client, second, gate))                     # both held: the store is still
            server.kill()                                                   # SIGKILL: no shutdown at all
            if wipe_cluster:
                client.restart(wait_for_workers=True)                       # every task of the old graph is gone
            done_before = runner.study_status(store, sid).done   # (no xarray here: it would compute on the held cluster)
            server = Api(store, tmp_path / f"api-{attempt + 1}.log", cluster)
            listed = {s["id"]: s for s in server.http.get("/studies").json()["studies"]}
            assert listed[sid]["status"] in ("queued", "running"), listed[sid]
            assert listed[sid]["progress"]["done"] == done_before < 12
            if not wipe_cluster:
                deadline = time.monotonic() + 30
                while "following the graph" not in server.log() and time.monotonic() < deadline:
                    time.sleep(0.1)
                Event(gate, client=client).set()
                client.gather(holds)
        study = server.wait_for(sid, timeout=180)
        assert study["status"] == "completed" and study["progress"] == {"done": 12, "total": 12}, study
        assert {p["status"] for p in server.http.get(f"/studies/{sid}/points").json()["points"]} == {"completed"}
        assert any(name.startswith("pdf-contour-") for name in study["links"]["plots"])
        assert ("following the graph" in server.log()) is (not wipe_cluster), server.log()
        print(f"{'resubmitted' if wipe_cluster else 'followed'}: {done_before} of 12 points stored at the restart "
              f"(API up in {server.startup_seconds:.1f} s)")
        # the study holds what an uninterrupted in-process run of the same spec holds
        for group, names in (("points", ("displacement", "acceleration", "wheel_rail_force")),
                             ("pdem", ("mean", "std", "lower", "upper"))):
            a = xr.open_zarr(path, group=group, consolidated=False)
            b = xr.open_zarr(reference.path, group=group, consolidated=False)
            for name in names:
                np.testing.assert_array_equal(a[name].values, b[name].values, err_msg=f"{group}/{name}")
    assert server.stop(), server.log()


# --------------------------------------------------------------------------- token and OpenAPI
@pytest.fixture(scope="module")
def guarded(cluster, tmp_path_factory):
    """A server with a token that admits no study (so that fuzzing cannot start simulations)."""
    store = tmp_path_factory.mktemp("guarded") / "studies"
    server = Api(store, store.parent / "guarded.log", cluster, token="s3cret-token", TBTSS_MAX_ACTIVE_STUDIES="0")
    yield server
    assert server.stop(), server.log()


def test_with_a_token_every_endpoint_but_health_answers_401_without_it(guarded, api):
    document = guarded.http.get("/openapi.json").json()
    operations = [(method.upper(), re.sub(r"\{[^}]+\}", "x", path)) for path, item in document["paths"].items()
                  for method in item]
    operations += [("GET", "/openapi.json"), ("GET", "/docs")]
    assert len(operations) >= 12
    for headers in ({}, {"Authorization": "Bearer wrong"}, {"Authorization": "Basic czNjcmV0LXRva2Vu"}):
        for method, path in operations:
            answer = httpx.request(method, guarded.url + path, headers=headers, timeout=30)
            expected = 200 if path == "/health" else 401
            assert answer.status_code == expected, (method, path, headers, answer.text)
            if expected == 401:
                assert answer.headers["www-authenticate"] == "Bearer"
    for method, path in operations:
        assert guarded.http.request(method, path).status_code != 401, (method, path)
    assert guarded.http.post("/studies", json=guarded.http.get("/examples/quick").json()).status_code == 429
    # without a token (the main server) nothing asks for one, and the document declares no security
    assert api.http.get("/studies", headers={"Authorization": ""}).status_code == 200
    assert "securitySchemes" not in api.http.get("/openapi.json").json().get("components", {})
    assert "HTTPBearer" in document["components"]["securitySchemes"]


def test_the_openapi_document_is_valid_and_the_service_keeps_to_it(guarded, tmp_path):
    """schemathesis loads and validates the document, then sends generated requests (bounded) and
    checks every answer against it: no server error, documented status codes, content types and
    bodies, auth enforced, invalid data refused. Not checked: that every schema-valid spec is accepted
    (the spec has cross-field rules JSON Schema cannot state).

    The budget, deterministic (a fixed seed): every phase, every one of the 23 operations; the fuzzing
    phase 5 cases per operation; the coverage phase every case the schema defines except repeats of one
    request-body scenario (``tests/schemathesis_hooks.py``: POST /studies's 12 138 body cases, 96 % of
    a 143 s run, are 3 366 distinct scenarios; about 3 840 coverage cases in all instead of 12 605)."""
    schemathesis = str(Path(sys.executable).parent / "schemathesis")
    command = [schemathesis, "run", f"{guarded.url}/openapi.json", "--checks", "all", "--exclude-checks",
               "positive_data_acceptance", "--max-examples", "5", "--workers", "1", "--seed", "2026",
               "-H", "Authorization: Bearer s3cret-token", "--no-color"]
    # the API grew this stop (downloads, resume, pages, /cluster): about twice the operations to probe
    done = subprocess.run(command, capture_output=True, text=True, timeout=600, cwd=tmp_path,
                          env={**os.environ, "SCHEMATHESIS_HOOKS": str(Path(__file__).parent / "schemathesis_hooks.py")})
    assert done.returncode == 0, done.stdout[-6000:]
    assert "Open API 3.1" in done.stdout


# --------------------------------------------------------------------------- the default local cluster
def test_serve_starts_a_local_cluster_by_default_and_stops_it(tmp_path):
    server = Api(tmp_path / "studies", tmp_path / "local.log", None, TBTSS_WORKERS="1", TBTSS_DASHBOARD_PORT="0")
    children = psutil.Process(server.process.pid).children(recursive=True)
    health = server.http.get("/health").json()
    assert health["status"] == "ok" and health["workers"] == 1 and health["scheduler"] == "connected"
    assert server.http.get("/cluster").json()["scheduler"].startswith("tcp://127.0.0.1:")
    # the local cluster (scheduler, nannies, workers, dashboard) listens on loopback only
    for process in [psutil.Process(server.process.pid), *children]:
        for connection in process.net_connections(kind="inet"):
            if connection.status == psutil.CONN_LISTEN:
                assert connection.laddr.ip in ("127.0.0.1", "::1"), (process.cmdline()[:3], connection)
    assert children, "no worker process beside the service"
    assert server.stop(), server.log()
    gone, alive = psutil.wait_procs(children, timeout=20)
    assert not alive, f"left behind: {alive}"


def test_the_api_event_loop_was_never_blocked(api):
    """The service's loop watch logged every callback that held the main server's loop for more
    than LOOP_BUDGET seconds of CPU (or 20 times that in wall time) while the tests above ran
    studies, plots and bad requests through it."""
    log = api.log()
    assert f"callbacks over {LOOP_BUDGET:g} s of CPU or {20 * LOOP_BUDGET:g} s are logged" in log   # the watch was on
    slow = [line for line in log.splitlines() if "event loop held" in line]
    assert not slow, "\n".join(slow)
    assert "Traceback" not in log, log
