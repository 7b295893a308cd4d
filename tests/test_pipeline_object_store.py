"""Studies in an object store (``--store s3://bucket/prefix``) against a real S3-compatible server started
here: moto's standalone server on 127.0.0.1 (a subprocess, no network beyond the loopback).

Credentials and the endpoint come from the environment (``AWS_ACCESS_KEY_ID``, ``AWS_ENDPOINT_URL``,
...), as a user's would: nothing about them is in a spec or in the URL. The cluster of this module
is started after they are set, so its spawned workers inherit them.

The studies here are ``slow``: every zarr call is a few HTTP requests to a Python server, and on
this shared 2-core machine at a load average of 20-28 a 6-point study took 400 s in one process;
at a load of 4-8 the three took 81 s (quick study), 138 s (killed worker + resume) and 70 s
(REST service). The location and settings checks run in the default suite.
"""

import json
import os
import signal
import socket
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from tests.test_pipeline_topology import free_port
from workers import location, runner, store

ROOT = Path(__file__).resolve().parent.parent
BUCKET = "tbtss-test"
PAD = {"k_pc": {"distribution": "normal", "mean": 7.9e7, "std": 8.5e6}}


@pytest.fixture(scope="module")
def s3_server():
    """moto's S3 server on a free loopback port, the environment pointing at it, and one empty bucket."""
    port = free_port()
    server = subprocess.Popen([sys.executable, "-m", "moto.server", "-H", "127.0.0.1", "-p", str(port)],
                              stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    names = {"AWS_ENDPOINT_URL": f"http://127.0.0.1:{port}", "AWS_ACCESS_KEY_ID": "testing",
             "AWS_SECRET_ACCESS_KEY": "testing", "AWS_DEFAULT_REGION": "us-east-1"}
    saved = {name: os.environ.get(name) for name in names}
    os.environ.update(names)
    try:
        deadline = time.monotonic() + 120
        while True:                                   # wait until it accepts connections
            try:
                socket.create_connection(("127.0.0.1", port), timeout=1).close()
                break
            except OSError:
                assert server.poll() is None and time.monotonic() < deadline, "moto server did not start"
                time.sleep(0.05)
        import boto3

        boto3.client("s3").create_bucket(Bucket=BUCKET)
        yield f"s3://{BUCKET}"
    finally:
        server.terminate()
        server.wait(timeout=30)
        for name, value in saved.items():
            if value is None:
                os.environ.pop(name, None)
            else:
                os.environ[name] = value


@pytest.fixture(scope="module")
def s3_client(s3_server):
    """A local cluster of 2 spawned workers started once the environment names the S3 server."""
    from distributed import Client

    from workers.cluster import start_local_cluster

    cluster = start_local_cluster(2, dashboard_port=0)
    client = Client(cluster)
    yield client
    client.close()
    cluster.close()


def objects(url: str) -> list[str]:
    """Names of every object under a URL (relative to it)."""
    root = location.store_location(url)
    return [path.relative_to(root) for path, _ in root.walk_files()]


def assert_same_data(a_path, b_path, groups=("points", "full_rate", "pdem")):
    for group in groups:
        a, b = store.open_group(a_path, group), store.open_group(b_path, group)
        assert a.sizes == b.sizes, group
        for name in ("theta", "probability", "displacement", "acceleration", "wheel_rail_force", "status", "pdf",
                     "mean", "std", "lower", "upper"):
            if name in a:
                np.testing.assert_array_equal(a[name].values, b[name].values, err_msg=f"{group}/{name}")


def test_store_locations_keep_local_folders_paths_and_refuse_credentials_in_urls(tmp_path):
    assert location.store_location(tmp_path) == tmp_path and isinstance(store.study_path(
        str(tmp_path), "quick-20261212-140701-3fa2b1"), Path)
    remote = store.study_path("s3://bucket/a/b/", "quick-20261212-140701-3fa2b1")
    assert str(remote) == "s3://bucket/a/b/quick-20261212-140701-3fa2b1.zarr"
    assert remote.parent == location.store_location("s3://bucket/a/b") and remote.name.endswith(".zarr")
    with pytest.raises(location.StoreURLError, match="credentials"):
        location.store_location("s3://AKIA:secret@bucket/prefix")
    with pytest.raises(location.StoreURLError, match="no-such-protocol"):
        location.store_location("no-such-protocol://bucket")
    with pytest.raises(store.StudyNotFound):                  # ids still guard the paths
        store.study_path("s3://bucket", "../other")


@pytest.mark.slow
@pytest.mark.timeout(2400)
def test_a_quick_study_runs_lists_and_reads_from_s3_like_a_local_one(s3_client, s3_server, small_study, tmp_path,
                                                                      monkeypatch):
    monkeypatch.chdir(tmp_path)                    # a mistaken local write would land here
    url = f"{s3_server}/quick"
    data = small_study(analysis="pdem", random_parameters=PAD, design={"method": "gp", "n": 6})
    study_id = runner.create_study(data, url)
    outcome = runner.resume(study_id, url, client=s3_client)
    assert outcome.status == "completed", outcome.summary
    assert str(outcome.path) == f"{url}/{study_id}.zarr"
    assert store.list_studies(url) == [study_id]
    status = runner.study_status(url, study_id)
    assert status.complete and status.points["points"]["completed"] == 6
    assert status.as_dict()["store"] == f"{url}/{study_id}.zarr"
    names = objects(url)
    assert f"{study_id}.zarr/zarr.json" in names and any(n.startswith(f"{study_id}.zarr/pdem/") for n in names)
    assert list(tmp_path.iterdir()) == []          # nothing was written locally

    series = runner.read_response(url, study_id, data["responses"][0])
    reference = runner.run_in_process(data, tmp_path / "local")
    assert_same_data(outcome.path, reference.path)
    local = runner.read_response(tmp_path / "local", reference.study_id, data["responses"][0])
    np.testing.assert_array_equal(series["mean"], local["mean"])


def hang_in_the_next_write(marker: str, dask_worker=None):
    """Make this worker's next multi-variable region write store its first variable only, say so in
    ``marker`` (pid, group, region) and then hang: the test kills the process mid-write."""
    import workers.store as worker_store

    original = worker_store.write_region

    def half_then_hang(path, group, variables, region):
        if len(variables) < 2:
            return original(path, group, variables, region)
        first = next(iter(variables))
        original(path, group, {first: variables[first]}, region)
        point = region["point"]
        Path(marker).write_text(json.dumps({"pid": os.getpid(), "group": group, "variable": first,
                                            "start": point.start, "path": str(path)}))
        while True:
            time.sleep(1)

    worker_store.write_region = half_then_hang


@pytest.mark.slow
@pytest.mark.timeout(2400)
def test_a_worker_killed_mid_write_and_a_resume_give_the_same_data_as_a_local_run(s3_client, s3_server,
                                                                                  small_study, tmp_path):
    url = f"{s3_server}/faults"
    data = small_study(analysis="pdem", random_parameters=PAD, design={"method": "gp", "n": 16})
    study_id = runner.create_study(data, url)
    path = store.study_path(url, study_id)
    marker = tmp_path / "writing.json"
    first_worker = sorted(s3_client.scheduler_info(n_workers=-1)["workers"])[0]
    s3_client.run(hang_in_the_next_write, str(marker), workers=[first_worker])
    run = runner.submit(s3_client, url, study_id)
    deadline = time.monotonic() + 300
    while not marker.is_file():
        assert time.monotonic() < deadline, "no write started on the hooked worker"
        time.sleep(0.02)
    writing = json.loads(marker.read_text())
    # half of the point's chunks are in the bucket, its status is not: the point is still pending
    assert (store.study_path(url, study_id) / writing["group"] / writing["variable"] / "c").is_dir()
    assert store.point_status(path, "points")[writing["start"]] == store.STATUS_PENDING
    os.kill(writing["pid"], signal.SIGKILL)              # mid-write; its nanny restarts it
    run.cancel()
    summary = runner.wait(run)
    interrupted = runner.study_status(url, study_id)
    assert summary["status"] == "cancelled" and interrupted.done < 16, interrupted.points

    resumed = runner.resume(study_id, url, client=s3_client)
    assert resumed.status == "completed"
    status = runner.study_status(url, study_id)
    assert status.complete and status.points["points"] == {"total": 16, "completed": 16, "failed": 0, "pending": 0}
    assert store.read_failures(path) == []
    reference = runner.run_in_process(data, tmp_path / "local")
    assert_same_data(path, reference.path)


@pytest.mark.slow
@pytest.mark.timeout(2400)
def test_the_rest_service_serves_an_s3_store_with_its_registry_on_a_local_disk(s3_client, s3_server, tmp_path):
    import httpx

    from tests.test_service_api import environment

    url, port = f"{s3_server}/api", free_port()
    log = tmp_path / "api.log"
    server = subprocess.Popen([sys.executable, "-m", "service.cli", "serve", "--port", str(port), "--store", url,
                               "--scheduler", s3_client.scheduler.address], cwd=tmp_path,
                              env=environment(TBTSS_PROGRESS_INTERVAL="0.2"), stdout=subprocess.DEVNULL,
                              stderr=open(log, "w"))
    http = httpx.Client(base_url=f"http://127.0.0.1:{port}", timeout=300)
    try:
        deadline = time.monotonic() + 300
        while True:
            assert server.poll() is None, log.read_text()
            try:
                health = http.get("/health")
                if health.status_code == 200:
                    break
            except httpx.TransportError:
                pass
            assert time.monotonic() < deadline, log.read_text()
            time.sleep(0.2)
        assert health.json()["store"] == "writable", health.json()
        assert url not in health.text and BUCKET not in health.text     # no store location unauthenticated
        created = http.post("/studies", json=http.get("/examples/quick").json())
        assert created.status_code == 202, created.text
        study_id = created.json()["id"]
        while (study := http.get(f"/studies/{study_id}").json())["status"] not in ("completed", "failed"):
            assert time.monotonic() < deadline + 300, study
            time.sleep(0.2)
        assert study["status"] == "completed", study
        assert BUCKET not in json.dumps(study)
        # the study's data are objects of the bucket; the registry is a local SQLite file that lists it
        assert f"{study_id}.zarr/points/zarr.json" in objects(url)
        registry = list((tmp_path / "tbtss-registry").glob("*.sqlite3"))
        assert [p.name for p in registry] == ["s3-tbtss-test-api.sqlite3"]
        assert sorted(p.name for p in tmp_path.iterdir()) == ["api.log", "tbtss-registry"]
        for plot in study["links"]["plots"].values():
            answer = http.get(plot["url"])
            assert answer.status_code == 200 and answer.content.startswith(b"\x89PNG"), answer.text
        download = http.get(f"/studies/{study_id}/data/points", params={"format": "zarr"})
        assert download.status_code == 200
        archive = tmp_path / "points.zarr.zip"
        archive.write_bytes(download.content)
        import xarray as xr
        import zarr

        with xr.open_zarr(zarr.storage.ZipStore(archive, mode="r"), group="points", consolidated=False) as points:
            np.testing.assert_array_equal(points["displacement"].values,
                                          store.open_group(store.study_path(url, study_id), "points")
                                          ["displacement"].values)
        archive.unlink()
        assert http.delete(f"/studies/{study_id}", params={"purge": "true"}).status_code == 204
        assert http.get(f"/studies/{study_id}").status_code == 404
        assert not any(name.startswith(f"{study_id}.zarr/") for name in objects(url))
    finally:
        http.close()
        server.terminate()
        server.wait(timeout=60)


def test_the_service_settings_take_a_store_url_and_keep_the_registry_on_a_local_disk(monkeypatch):
    from pydantic import ValidationError

    from service.registry_sync import default_registry_path
    from service.settings import Settings

    monkeypatch.delenv("TBTSS_REGISTRY", raising=False)
    monkeypatch.setenv("TBTSS_STORE", "s3://bucket/team-a/")
    settings = Settings()
    assert isinstance(settings.store, location.RemotePath) and str(settings.store) == "s3://bucket/team-a"
    assert settings.registry_path == Path("tbtss-registry/s3-bucket-team-a.sqlite3")
    assert default_registry_path("s3://bucket/team-a") == settings.registry_path      # the CLI's follower: the same
    assert Settings(store="studies").registry_path == Path("studies/registry.sqlite3")   # local: as before
    assert Settings(registry="/var/lib/tbtss/r.sqlite3").registry_path == Path("/var/lib/tbtss/r.sqlite3")
    with pytest.raises(ValidationError, match="credentials"):
        Settings(store="s3://AKIA:secret@bucket/team-a")
