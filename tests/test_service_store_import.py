"""Studies run outside the REST service (``tbtss run``, the notebook API) are listed by the API
once it starts on their store: finished ones are imported into its registry. A sweep's own root runs
no design (its values do), so it needs its own rule: it is imported once its driver recorded its end,
with the points of every value, and each value's status read from its child as for any sweep.

The service is the real one (``tbtss serve`` on the store, an httpx client to it, as the other
service tests run it) on a scheduler without workers: listing runs nothing on the cluster.
"""

import contextlib

import pytest

from workers import runner, sweep


@contextlib.contextmanager
def served(store_dir, scheduler: str, name: str):
    """``tbtss serve`` on ``store_dir`` (its registry is made or opened at the start), an httpx client
    to it; the service stopped gracefully at the end."""
    from tests.test_service_api import Api

    server = Api(store_dir, store_dir.parent / f"{name}-api.log", scheduler)
    try:
        yield server.http
    finally:
        assert server.stop(), server.log()


@pytest.fixture
def scheduler():
    """An in-process Dask scheduler on loopback, without workers."""
    from distributed import LocalCluster

    cluster = LocalCluster(n_workers=0, processes=False, protocol="tcp://", host="127.0.0.1", scheduler_port=0,
                           dashboard_address=":0")
    yield cluster.scheduler_address
    cluster.close()


def test_a_sweep_run_by_the_cli_is_listed_with_each_values_status_after_the_api_starts(
        small_study, tmp_path, scheduler):
    # the CLI's runner: the first value runs, then the sweep is cancelled (the second never starts)
    data = small_study(name="swept", sweep={"speed_kmh": [200.0, 300.0]})
    study_id = runner.create_study(data, tmp_path)
    summary = sweep.run(tmp_path, study_id, progress=lambda entry: sweep.request_cancel(tmp_path, study_id))
    assert summary["status"] == "cancelled"
    ended = sweep.children(tmp_path, study_id)
    assert [e["status"] for e in ended] == ["completed", "queued"]
    first_value = runner.study_status(*sweep.child_store(tmp_path, study_id, 0))
    # and one run to its end
    completed = runner.create_study(small_study(name="done", sweep={"speed_kmh": [250.0, 300.0]}), tmp_path)
    assert sweep.run(tmp_path, completed)["status"] == "completed"
    # a sweep created and not run (possibly running elsewhere) is not taken
    waiting = runner.create_study(small_study(name="waiting", sweep={"speed_kmh": [200.0, 250.0]}), tmp_path)

    with served(tmp_path, scheduler, "first") as http:
        listed = http.get("/studies")
        assert listed.status_code == 200, listed.text
        rows = {row["id"]: row for row in listed.json()["studies"]}
        # the parents only: their values are not studies of their own in the list
        assert set(rows) == {study_id, completed} and waiting not in rows, rows
        assert rows[completed]["status"] == "completed" and rows[completed]["progress"] == {"done": 2, "total": 2}
        assert http.get(f"/studies/{completed}").json()["sweep"]["statuses"] == ["completed", "completed"]
        row = rows[study_id]
        assert row["status"] == "cancelled" and row["name"] == "swept"
        # the points of every value: the first value's one point simulated, the second's one planned
        assert row["progress"] == {"done": 1, "total": 2}, row
        # the sweep's start as its CLI run recorded it: when it took up its first value
        assert row["started_at"] == runner.study_status(tmp_path, study_id).started_at <= first_value.started_at
        study = http.get(f"/studies/{study_id}").json()
        assert study["sweep"]["statuses"] == ["completed", "queued"], study
        assert (study["sweep"]["n"], study["sweep"]["completed"], study["sweep"]["field"]) == (2, 1, "speed_kmh")
        values = http.get(f"/studies/{study_id}/sweep").json()["values"]
        assert [(v["value"], v["status"]) for v in values] == [(200.0, "completed"), (300.0, "queued")]
        assert http.get(f"/studies/{study_id}/sweep/0").json()["status"] == "completed"
        assert http.get(f"/studies/{study_id}/summary").json()["status"] == "cancelled"
    # imported once: a second start finds it in the registry
    with served(tmp_path, scheduler, "second") as http:
        assert sorted(row["id"] for row in http.get("/studies").json()["studies"]) == sorted([study_id, completed])
