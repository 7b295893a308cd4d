"""The REST service under hostile input and faults, and its REST additions, for real: ``tbtss
serve`` processes over a real Dask cluster (the fixtures of ``test_service_api``), httpx, a real
tmpfs for the full and read-only store, and a real headless chromium for the study pages.

Hostile input (issue 17): every case the issue lists is refused with 422 and a reason, nothing is
created, and the next request still works; only JSON and YAML bodies are taken (415); security
headers on every answer; a host check; no address or path in unauthenticated answers; ids anchored;
symbolic links never followed; a damaged chunk is an error of the views that read it only; a full
or read-only store gives 503 with the reason and ``/health`` says degraded; the cost of a study is
estimated before anything is built. REST (issue 16): pages and filters, resume, downloads, PDF and
extreme values as JSON, Retry-After, local Swagger UI / ReDoc, the study pages in a browser.
"""

import json
import os
import re
import shutil
import signal
import subprocess
import tempfile
import time
from pathlib import Path

import httpx
import numpy as np
import psutil
import pytest
import xarray as xr

from tests import test_service_api as base
from tests.test_service_api import PAD, Api, environment

#: The module's fixture from the API tests: every server stopped at the end (the real cluster,
#: ``cluster``, is the session's: tests/conftest.py).
no_server_left_behind = base.no_server_left_behind
from workers import runner, store

SECURITY = {"x-content-type-options": "nosniff", "x-frame-options": "DENY", "referrer-policy": "no-referrer"}


@pytest.fixture(scope="module")
def server(cluster, tmp_path_factory):
    store_dir = tmp_path_factory.mktemp("hardening") / "studies"
    api = Api(store_dir, store_dir.parent / "api.log", cluster, TBTSS_MAX_ACTIVE_STUDIES="1")
    yield api
    assert api.stop(), api.log()


@pytest.fixture(scope="module")
def finished(server, small_study_module):
    """A deterministic study and a PDEM study with extreme values, both run to completion."""
    deterministic = server.http.post("/studies", json=small_study_module(name="hard-det"))
    assert deterministic.status_code == 202, deterministic.text
    det = server.wait_for(deterministic.json()["id"], timeout=600)
    spec = small_study_module(name="hard-pdem", analysis="pdem", random_parameters=PAD,
                              design={"method": "gp", "n": 8},
                              pdem={"extreme_value": True,
                                    "exceedance_limits": {"displacement:rail.z@x=10": [0.5e-3, 1e-3]}})
    created = server.http.post("/studies", json=spec)
    assert created.status_code == 202, created.text
    pdem = server.wait_for(created.json()["id"], timeout=600)
    assert det["status"] == pdem["status"] == "completed", (det, pdem)
    return det, pdem


@pytest.fixture(scope="module")
def small_study_module():
    from tests.conftest import SMALL_STUDY

    def make(**overrides):
        spec = json.loads(json.dumps(SMALL_STUDY))
        spec.update(json.loads(json.dumps(overrides)))
        return spec

    return make


def counts(api: Api) -> tuple[int, int]:
    """(registry rows, study folders)."""
    return api.http.get("/studies").json()["total"], len(list(api.store.glob("*.zarr")))


def assert_up(api: Api) -> None:
    """The API still answers (the process did not die, the loop is not stuck)."""
    assert api.process.poll() is None, api.log()
    assert api.http.get("/health").status_code == 200


# --------------------------------------------------------------------------- hostile input
def _nested_json(levels: int) -> bytes:
    return b'{"name": "deep", "responses": ' + b"[" * levels + b"]" * levels + b"}"


def _nested_yaml(levels: int) -> bytes:
    return b"name: deep\nresponses: " + b"[" * levels + b"]" * levels + b"\n"


def hostile_cases(spec: dict) -> list[tuple[str, bytes, str]]:
    """The inputs issue 17 found answered 500 (or killing the API), as (label, body, content type)."""

    def with_value(path: str, literal: str) -> bytes:
        section, field = path.split(".") if "." in path else ("", path)
        marker = "__HOSTILE__"
        data = json.loads(json.dumps(spec))
        (data.setdefault(section, {}) if section else data)[field] = marker
        return json.dumps(data).replace(f'"{marker}"', literal).encode()

    cases = []
    for path in ("track.section_length", "track.start_before_zone", "track.pad_stiffness"):
        for literal in ("Infinity", "1e308", "1e309"):
            cases.append((f"{path}={literal}", with_value(path, literal), "application/json"))
    cases += [
        ("contact.hertz_constant=Infinity", with_value("contact.hertz_constant", "Infinity"), "application/json"),
        ("speed_kmh=NaN", with_value("speed_kmh", "NaN"), "application/json"),
        ("solver.dt=5e-324", with_value("solver.dt", "5e-324"), "application/json"),
        ("speed_kmh=5000 digits", with_value("speed_kmh", "9" * 5000), "application/json"),
        ("irregularity.seed=5000 digits", with_value("irregularity.seed", "7" * 5000), "application/json"),
        ("JSON 1,000 levels", _nested_json(1_000), "application/json"),
        ("JSON 50,000 levels", _nested_json(50_000), "application/json"),
        ("YAML 1,000 levels", _nested_yaml(1_000), "application/yaml"),
        ("YAML 50,000 levels", _nested_yaml(50_000), "application/yaml"),
    ]
    return cases


SPEC_RANGE = pytest.mark.xfail(strict=True, reason="finite but unphysical: refused by the spec's physical range "
                                                   "(the 'spec' helper's part of issue 17), not by the HTTP edge")


def _hostile_params():
    from tests.conftest import SMALL_STUDY
    from workers.study_spec import SpecError, validate_spec

    cases = hostile_cases(dict(SMALL_STUDY, name="hostile"))
    assert len(cases) == 18

    def ranged(body: bytes) -> bool:
        """Whether the spec itself refuses this finite value (its physical range is in place)."""
        try:
            validate_spec(json.loads(body))
        except SpecError:
            return True
        return False

    return [pytest.param(body, content_type, id=label,
                         marks=[SPEC_RANGE] if label == "track.pad_stiffness=1e308" and not ranged(body) else [])
            for label, body, content_type in cases]


@pytest.mark.parametrize(("body", "content_type"), _hostile_params())
def test_every_hostile_input_is_422_with_a_reason_nothing_is_created_and_the_api_stays_up(server, body,
                                                                                          content_type, request):
    label = request.node.callspec.id
    before = counts(server)
    started = time.monotonic()
    answer = server.http.post("/studies", content=body, headers={"content-type": content_type})
    seconds = time.monotonic() - started
    if answer.status_code == 202:        # taken (the expected failure below): cancelled and purged first
        sid = answer.json()["id"]
        server.http.delete(f"/studies/{sid}")
        server.wait_for(sid, timeout=300)
        server.http.delete(f"/studies/{sid}", params={"purge": "true"})
    assert_up(server)                                       # the next request works
    assert counts(server) == before                         # no row, no folder ("nothing is created")
    assert "Traceback" not in server.log(), server.log()
    assert answer.status_code == 422, (label, answer.status_code, answer.text[:500])
    problems = answer.json()["problems"]
    assert problems and all(p["message"] for p in problems), (label, problems)
    if "=" in label and "digits" not in label:              # a field's value: its path (or its section) is named
        field = label.split("=")[0]
        assert any(p["path"] in (field, field.split(".")[0]) for p in problems), (label, problems)
    assert seconds < 30, f"{label}: {seconds:.1f} s"


def test_nesting_and_number_bounds_are_checked_before_parsing():
    """The body module refuses deep or long input from a flat scan, before any parser recurses."""
    from service.body import BodyLimits, BodyRejected, parse_body

    limits = BodyLimits(max_depth=8, max_number_length=40)
    for body, kind in ((b"[" * 9 + b"]" * 9, "application/json"), (b"a: " + b"[" * 9 + b"]" * 9, "application/yaml"),
                       (b"a:\n" + b"".join(b"  " * i + b"b:\n" for i in range(1, 10)) + b"  " * 10 + b"1\n",
                        "application/yaml")):
        with pytest.raises(BodyRejected, match="nests deeper than 8"):
            parse_body(body, kind, limits)
    assert parse_body(b'{"a": [[[[1]]]]}', "application/json", limits) == {"a": [[[[1]]]]}
    with pytest.raises(BodyRejected, match="number of 41 characters"):
        parse_body(b'{"a": ' + b"1" * 41 + b"}", "application/json", limits)
    assert parse_body(b'{"a": ' + b"1" * 40 + b"}", "application/json", limits) == {"a": int("1" * 40)}
    with pytest.raises(BodyRejected, match="number of 41 characters"):
        parse_body(b"a: 1:2:3:4:5:6:7:8:9:1:2:3:4:5:6:7:8:9:1:2:3", "application/yaml", limits)   # sexagesimal
    # a 'billion laughs' of aliases is refused by its expanded size, without being expanded
    laughs = "a: &a [x,x,x,x,x,x,x,x,x]\n" + "".join(
        f"{chr(98 + i)}: &{chr(98 + i)} [{','.join([f'*{chr(97 + i)}'] * 9)}]\n" for i in range(8))
    with pytest.raises(BodyRejected, match="more than 200000 values"):
        parse_body(laughs.encode(), "application/yaml")
    with pytest.raises(BodyRejected) as refused:
        parse_body(b'{"track": {"pad_stiffness": Infinity}, "x": [1, NaN]}', "application/json")
    assert [path for path, _ in refused.value.problems] == ["track.pad_stiffness", "x[1]"]


def test_only_json_and_yaml_bodies_are_taken_and_yaml_without_its_type_gets_a_hint(server, small_study_module):
    spec = small_study_module(name="types")
    before = counts(server)
    text = json.dumps(spec).encode()
    # the three types a cross-site form or a no-preflight fetch may send: refused, nothing created
    for content_type in ("text/plain", "application/x-www-form-urlencoded", "multipart/form-data; boundary=x"):
        answer = server.http.post("/studies", content=text, headers={"content-type": content_type})
        assert answer.status_code == 415, (content_type, answer.text)
        assert "application/json" in answer.json()["detail"]
    yaml_text = b"name: types\nanalysis: deterministic\nspeed_kmh: 250\n"
    for headers in ({"content-type": "application/x-www-form-urlencoded"}, {}):   # curl --data-binary, and none
        answer = server.http.post("/studies", content=yaml_text, headers=headers)
        assert answer.status_code == 415 and "looks like YAML" in answer.json()["detail"] and \
            "Content-Type: application/yaml" in answer.json()["detail"], answer.text
    # JSON and YAML types (with parameters) are read, and an invalid spec in them is a 422
    for content_type in ("application/json; charset=utf-8", "application/yaml", "application/x-yaml", "text/yaml"):
        answer = server.http.post("/studies", content=b"speed_kmh: fast" if "yaml" in content_type else
                                  b'{"speed_kmh": "fast"}', headers={"content-type": content_type})
        assert answer.status_code == 422 and any(p["path"] == "speed_kmh" for p in answer.json()["problems"]), \
            (content_type, answer.text)
    assert counts(server) == before


def test_every_answer_carries_the_security_headers(server):
    answers = [server.http.get("/health"), server.http.get("/studies"), server.http.get("/studies/nope"),
               server.http.post("/studies", content=b"x", headers={"content-type": "text/plain"}),
               server.http.post("/studies", json={"speed_kmh": -1}), server.http.get("/docs"),
               server.http.get("/ui"), server.http.get("/static/ui.js"), server.http.get("/openapi.json"),
               server.http.get("/health", headers={"host": "evil.example"})]
    for answer in answers:
        for name, value in SECURITY.items():
            assert answer.headers.get(name) == value, (answer.request.url, answer.status_code, name)
        policy = answer.headers["content-security-policy"]
        assert "frame-ancestors 'none'" in policy and "script-src 'self'" in policy and "default-src 'none'" in policy


def test_a_foreign_host_header_is_refused(server):
    """DNS rebinding: a page on evil.example resolving to 127.0.0.1 sends Host: evil.example."""
    for host in ("evil.example", "evil.example:80", f"attacker.test:{server.port}"):
        answer = server.http.get("/studies", headers={"host": host})
        assert answer.status_code == 400, (host, answer.text)
    for host in (f"127.0.0.1:{server.port}", f"localhost:{server.port}", "localhost"):
        assert server.http.get("/studies", headers={"host": host}).status_code == 200, host


def test_unauthenticated_answers_name_no_address_and_no_path(server, cluster, finished):
    det, _ = finished
    health = server.http.get("/health").json()
    assert health["status"] == "ok" and health["scheduler"] == "connected" and health["workers"] == 2
    text = json.dumps(health)
    assert "tcp://" not in text and "127.0.0.1" not in text and str(server.store) not in text
    assert server.http.get("/cluster").json()["scheduler"] == cluster          # behind the token, when one is set
    for answer in (server.http.get(f"/studies/{det['id']}"), server.http.get("/studies")):
        assert str(server.store.resolve()) not in answer.text and str(server.store.parent) not in answer.text
    assert det["store"] == f"{det['id']}.zarr" and (server.store / det["store"]).is_dir()


def test_ids_ending_in_a_newline_never_reach_the_store(server, finished):
    det, _ = finished
    with pytest.raises(store.StudyNotFound):
        store.study_path(server.store, det["id"] + "\n")
    for route in ("/studies/{}", "/studies/{}/summary", "/studies/{}/points", "/studies/{}/data"):
        assert server.http.get(route.format(det["id"] + "%0A")).status_code == 404
    from tests.conftest import SMALL_STUDY

    answer = server.http.post("/studies", json={**SMALL_STUDY, "responses": ["acceleration:car1.body.z\n"]})
    assert answer.status_code == 422 and any(p["path"].startswith("responses") for p in answer.json()["problems"])


# --------------------------------------------------------------------------- bounded cost
def test_a_study_too_big_to_build_is_refused_from_its_estimate_without_building_anything(server, small_study_module):
    spec = small_study_module(name="huge", track={**small_study_module()["track"], "end_buffer": 150000.0})
    memory = psutil.Process(server.process.pid).memory_info().rss
    started = time.monotonic()
    answer = server.http.post("/studies", json=spec)
    seconds = time.monotonic() - started
    assert answer.status_code == 422, answer.text
    # refused by the spec's own range of end_buffer, or by the cost estimate: either way before building
    paths = {p["path"] for p in answer.json()["problems"]}
    limits = {p["limit"] for p in answer.json()["problems"]}
    assert "track.end_buffer" in paths or {"max_model_dofs", "max_worker_bytes"} <= limits, answer.text
    grown = psutil.Process(server.process.pid).memory_info().rss - memory
    assert grown < 100 * 2**20, f"the API grew by {grown / 2**20:.0f} MiB"
    assert seconds < 10, seconds
    print(f"end_buffer = 150 km refused in {seconds:.2f} s (API memory +{grown / 2**20:.1f} MiB)")


def test_the_limits_refuse_a_model_over_its_estimated_size_with_the_estimate(small_study_module):
    from service.limits import check_limits, estimate_cost
    from service.settings import Settings
    from workers.study_spec import validate_spec

    spec = validate_spec(small_study_module(track={**small_study_module()["track"], "end_buffer": 1000.0}))
    cost = estimate_cost(spec)
    over = {o.limit: o for o in check_limits(spec, Settings(max_model_dofs=cost.n_dof - 1,
                                                            max_worker_bytes=cost.point_bytes - 1,
                                                            max_store_bytes=cost.store_bytes - 1))}
    assert set(over) == {"max_model_dofs", "max_worker_bytes", "max_store_bytes"}
    assert f"{cost.n_dof:,} DOFs" in over["max_model_dofs"].message and over["max_model_dofs"].path == "track"
    assert check_limits(spec, Settings(max_model_dofs=cost.n_dof, max_worker_bytes=cost.point_bytes,
                                       max_store_bytes=cost.store_bytes)) == []


def test_the_estimate_counts_the_dofs_of_the_model_the_core_builds(small_study_module):
    """The DOF count from the spec alone against the built models (2D and 3D)."""
    from service.limits import estimate_cost
    from tbtss_core import build_model
    from workers.study_spec import validate_spec

    for overrides in ({}, {"model": "3d", "responses": ["displacement:rail.left.y@x=10", "acceleration:car1.body.y"]}):
        spec = validate_spec(small_study_module(**overrides))
        built = build_model(spec.simulation_spec()).n_dof
        estimated = estimate_cost(spec).n_dof
        assert abs(estimated - built) <= 0.01 * built + 40, (overrides, estimated, built)


# --------------------------------------------------------------------------- store: links, damage
def _fake_finished_study(store_dir: Path, spec: dict) -> str:
    """A study folder whose root says it completed (no points): enough to be listed by the API."""
    study_id = runner.create_study(spec, store_dir)
    store.update_attrs(store.study_path(store_dir, study_id), status="completed", design_complete=True,
                       finished_at=store.utc_now(), started_at=store.utc_now())
    return study_id


def test_symlinks_are_never_followed_out_of_the_store(cluster, tmp_path, small_study_module):
    outside = tmp_path / "outside"
    studies = tmp_path / "studies"
    studies.mkdir()
    foreign = _fake_finished_study(outside, small_study_module(name="foreign"))
    linked_id = foreign.replace("foreign", "linked")
    os.symlink(outside / f"{foreign}.zarr", studies / f"{linked_id}.zarr")          # a study folder that is a link
    own = _fake_finished_study(studies, small_study_module(name="own"))
    inner = _fake_finished_study(studies, small_study_module(name="inner"))
    inner_path = store.study_path(studies, inner)
    shutil.copy(inner_path / "zarr.json", outside / "zarr.json")
    (inner_path / "zarr.json").unlink()
    os.symlink(outside / "zarr.json", inner_path / "zarr.json")                       # a link inside a study
    api = Api(studies, tmp_path / "links.log", cluster)
    try:
        listed = {s["id"] for s in api.http.get("/studies").json()["studies"]}
        assert own in listed and linked_id not in listed
        for route in ("/studies/{}", "/studies/{}/summary", "/studies/{}/data"):
            assert api.http.get(route.format(linked_id)).status_code == 404
        # a study with a link inside when the API started is not listed either
        assert inner not in listed and api.http.get(f"/studies/{inner}").status_code == 404
        # a listed study that gets a link inside: its status still answers, with the reason; its data views 403
        assert api.http.get(f"/studies/{own}/summary").status_code == 409       # (a fake study: no summary)
        own_path = store.study_path(studies, own)
        shutil.copy(own_path / "zarr.json", outside / "own-zarr.json")
        (own_path / "zarr.json").unlink()
        os.symlink(outside / "own-zarr.json", own_path / "zarr.json")
        status = api.http.get(f"/studies/{own}")
        assert status.status_code == 200 and "symbolic links (zarr.json)" in status.json()["store_error"], status.text
        for route in ("/studies/{}/summary", "/studies/{}/points", "/studies/{}/data", "/studies/{}/data/points"):
            answer = api.http.get(route.format(own))
            assert answer.status_code == 403 and "not followed" in answer.json()["detail"], (route, answer.text)
        assert "Traceback" not in api.log(), api.log()
    finally:
        assert api.stop(), api.log()


def test_a_damaged_chunk_fails_the_views_that_read_it_and_nothing_else(server, finished):
    det, pdem = finished
    path = server.store / pdem["store"]
    chunk = next(p for p in sorted((path / "points" / "displacement" / "c").rglob("*")) if p.is_file())
    original = chunk.read_bytes()
    chunk.write_bytes(b"\x00garbage" * 10)
    try:
        study = server.http.get(f"/studies/{pdem['id']}")
        assert study.status_code == 200 and study.json()["status"] == "completed"
        rail = next(n for n in pdem["links"]["responses"] if n.startswith("displacement:rail"))
        damaged = server.http.get(pdem["links"]["responses"][rail], params={"point": 0})
        assert damaged.status_code == 409 and "cannot be read" in damaged.json()["detail"], damaged.text
        assert str(server.store.resolve()) not in damaged.text
        assert server.http.get(pdem["links"]["plots"]["histories-0"]["url"]).status_code == 409
        # the statistics, the summary, the other studies and the list still answer
        assert server.http.get(pdem["links"]["responses"][rail]).status_code == 200
        assert server.http.get(f"/studies/{pdem['id']}/summary").status_code == 200
        assert server.http.get(f"/studies/{det['id']}").status_code == 200
        assert server.http.get("/studies").status_code == 200
    finally:
        chunk.write_bytes(original)
    assert server.http.get(pdem["links"]["responses"][rail], params={"point": 0}).status_code == 200


# --------------------------------------------------------------------------- full and read-only store
@pytest.fixture
def tmpfs(tmp_path):
    """A 64 MiB tmpfs (root only: skipped elsewhere), unmounted at the end."""
    mount = tmp_path / "tmpfs"
    mount.mkdir()
    done = subprocess.run(["mount", "-t", "tmpfs", "-o", "size=64m", "tmpfs", str(mount)], capture_output=True)
    if done.returncode != 0:
        pytest.skip(f"cannot mount a tmpfs here: {done.stderr.decode().strip()}")
    yield mount
    subprocess.run(["umount", "-l", str(mount)], check=False)


def _remount(mount: Path, mode: str) -> None:
    subprocess.run(["mount", "-o", f"remount,{mode}", str(mount)], check=True)


def _wait_health(api: Api, status: str, timeout: float = 30) -> dict:
    deadline = time.monotonic() + timeout
    while True:
        health = api.http.get("/health").json()
        if health["status"] == status:
            return health
        assert time.monotonic() < deadline, health
        time.sleep(0.1)


def test_a_read_only_or_full_store_is_503_with_the_reason_and_health_says_degraded(cluster, tmpfs,
                                                                                  small_study_module):
    studies = tmpfs / "studies"
    done_id = _fake_finished_study(studies, small_study_module(name="kept"))
    spec = small_study_module(name="blocked")
    env = {"TBTSS_STORE_CHECK_INTERVAL": "0.2", "TBTSS_MIN_FREE_BYTES": str(8 * 2**20)}
    api = Api(studies, tmpfs.parent / "ro.log", cluster, **env)
    try:
        assert _wait_health(api, "ok")["store"] == "writable"
        # read-only
        _remount(tmpfs, "ro")
        health = _wait_health(api, "degraded")
        assert health["store"] == "unavailable" and "read-only" in " ".join(health["reasons"]), health
        refused = api.http.post("/studies", json=spec)
        assert refused.status_code == 503 and "read-only" in refused.json()["detail"], refused.text
        assert int(refused.headers["retry-after"]) > 0
        assert api.http.delete(f"/studies/{done_id}", params={"purge": "true"}).status_code == 503
        assert api.http.get("/studies").json()["studies"][0]["id"] == done_id        # reads go on
        assert api.http.get(f"/studies/{done_id}").status_code == 200
        _remount(tmpfs, "rw")
        _wait_health(api, "ok")
        # full: a file takes the space down to under min_free_bytes
        filler = tmpfs / "filler"
        with open(filler, "wb") as handle:
            handle.write(b"\0" * (60 * 2**20))
        health = _wait_health(api, "degraded")
        assert "MiB free" in " ".join(health["reasons"]), health
        refused = api.http.post("/studies", json=spec)
        assert refused.status_code == 503 and "free" in refused.json()["detail"] and refused.headers["retry-after"]
        filler.unlink()
        _wait_health(api, "ok")
        assert counts(api) == (1, 1)                                                  # nothing was created
    finally:
        _remount(tmpfs, "rw")
        assert api.stop(), api.log()
    # an API started on a read-only store starts, degraded, and serves what is there
    _remount(tmpfs, "ro")
    try:
        api = Api(studies, tmpfs.parent / "ro-start.log", cluster, **env)
        health = api.http.get("/health").json()
        assert health["status"] == "degraded" and "read-only" in " ".join(health["reasons"]), health
        assert [s["id"] for s in api.http.get("/studies").json()["studies"]] == [done_id]
        assert api.http.post("/studies", json=spec).status_code == 503
        assert "Traceback" not in api.log(), api.log()
        assert api.stop(), api.log()
    finally:
        _remount(tmpfs, "rw")


# --------------------------------------------------------------------------- REST additions
def test_the_list_pages_and_filters_and_validates_its_parameters(cluster, tmp_path, small_study_module):
    studies = tmp_path / "studies"
    made = [_fake_finished_study(studies, small_study_module(name=f"page{k}")) for k in range(5)]
    api = Api(studies, tmp_path / "pages.log", cluster)
    try:
        everything = api.http.get("/studies").json()
        assert everything["total"] == 5 and everything["next"] is None
        order = [s["id"] for s in everything["studies"]]
        assert sorted(order) == sorted(made)
        page = api.http.get("/studies", params={"limit": 2, "offset": 1}).json()
        assert [s["id"] for s in page["studies"]] == order[1:3] and page["total"] == 5
        assert page["next"] == "/studies?limit=2&offset=3"
        assert [s["id"] for s in api.http.get(page["next"]).json()["studies"]] == order[3:5]
        assert api.http.get("/studies", params={"status": "completed"}).json()["total"] == 5
        assert api.http.get("/studies", params={"status": "finished"}).json()["total"] == 5
        assert api.http.get("/studies", params={"status": ["running", "failed"]}).json()["total"] == 0
        for bad in ({"limit": 0}, {"limit": 1001}, {"offset": -1}, {"status": "bogus"}, {"limit": "x"}):
            answer = api.http.get("/studies", params=bad)
            assert answer.status_code == 422 and answer.json()["problems"][0]["path"].startswith("query."), bad
    finally:
        assert api.stop(), api.log()


def test_resume_runs_a_cancelled_study_to_completion(server, finished, small_study_module):
    spec = small_study_module(name="resumed", analysis="pdem", random_parameters=PAD, design={"method": "gp", "n": 6})
    created = server.http.post("/studies", json=spec)
    assert created.status_code == 202, created.text
    sid = created.json()["id"]
    # one study at a time here: a second is told to come back later
    busy = server.http.post("/studies", json=small_study_module(name="second"))
    assert busy.status_code == 429 and int(busy.headers["retry-after"]) > 0, busy.text
    assert busy.json()["problems"][0]["limit"] == "max_active_studies"
    polled = server.http.get(f"/studies/{sid}")
    assert polled.json()["status"] in ("queued", "running") and polled.headers["retry-after"] == "2"
    assert polled.json()["stage"] and polled.json()["message"]
    assert server.http.post(f"/studies/{sid}/resume").status_code == 409               # it is active
    assert server.http.delete(f"/studies/{sid}").status_code == 202
    cancelled = server.wait_for(sid, timeout=120)
    assert cancelled["status"] == "cancelled", cancelled
    resumed = server.http.post(f"/studies/{sid}/resume")
    assert resumed.status_code == 202 and resumed.json()["status"] in ("queued", "running"), resumed.text
    study = server.wait_for(sid, timeout=300)
    assert study["status"] == "completed" and study["progress"] == {"done": 6, "total": 6}, study
    assert server.http.post(f"/studies/{sid}/resume").status_code == 409                # completed
    assert server.http.post("/studies/quick-20000101-000000-abcdef/resume").status_code == 404


def test_groups_download_as_netcdf_and_zarr_zip_with_the_stored_values(server, finished, tmp_path):
    det, pdem = finished
    groups = server.http.get(pdem["links"]["data"]).json()["groups"]
    assert {"points", "pdem"} <= set(groups)
    for group in ("points", "pdem"):
        stored = xr.open_zarr(server.store / pdem["store"], group=group, consolidated=False).load()
        netcdf = server.http.get(groups[group]["netcdf"])
        assert netcdf.status_code == 200 and netcdf.headers["content-type"] == "application/x-netcdf"
        (tmp_path / f"{group}.nc").write_bytes(netcdf.content)
        with xr.open_dataset(tmp_path / f"{group}.nc", engine="scipy") as downloaded:
            for name in ("displacement", "theta") if group == "points" else ("pdf", "mean", "upper"):
                np.testing.assert_array_equal(downloaded[name].values, stored[name].values, err_msg=name)
        zipped = server.http.get(groups[group]["zarr"])
        assert zipped.status_code == 200 and zipped.headers["content-type"] == "application/zip"
        (tmp_path / f"{group}.zip").write_bytes(zipped.content)
        import zarr

        with xr.open_zarr(zarr.storage.ZipStore(tmp_path / f"{group}.zip", mode="r"), group=group,
                          consolidated=False) as downloaded:
            for name in stored.data_vars:
                np.testing.assert_array_equal(downloaded[name].values, stored[name].values, err_msg=name)
    assert server.http.get(f"{pdem['links']['data']}/nope").status_code == 404
    assert server.http.get(f"{pdem['links']['data']}/..%2F..%2Fregistry.sqlite3").status_code == 404
    assert server.http.get(f"{pdem['links']['data']}/pdem", params={"format": "csv"}).status_code == 422


def test_the_pdf_and_the_extreme_values_are_served_as_json(server, finished):
    det, pdem = finished
    rail = next(n for n in pdem["links"]["responses"] if n.startswith("displacement:rail"))
    stored = xr.open_zarr(server.store / pdem["store"], group="pdem", consolidated=False)
    k = list(stored.response.values).index(rail)
    answer = server.http.get(f"/studies/{pdem['id']}/pdf/{rail}", params={"t0": 0.1, "t1": 0.2, "stride": 3})
    assert answer.status_code == 200, answer.text
    data = answer.json()
    window = np.flatnonzero((stored.time.values >= 0.1) & (stored.time.values <= 0.2))[::3]
    np.testing.assert_array_equal(data["time"], stored.time.values[window])
    np.testing.assert_array_equal(np.array(data["pdf"], dtype=float), stored.pdf.values[k][window])
    np.testing.assert_array_equal(data["z"], stored.z.values[k])
    assert data["units"] == "m" and data["density_units"] == "1/m"
    extremes = server.http.get(f"/studies/{pdem['id']}/extremes/displacement:rail.z@x=10").json()
    np.testing.assert_array_equal(extremes["pdf"], stored.extreme_pdf.values[k])
    assert [e["limit"] for e in extremes["exceedance"]] == [0.5e-3, 1e-3]
    np.testing.assert_array_equal([e["probability"] for e in extremes["exceedance"]],
                                  stored.exceedance.values[k][:2])
    # the density integrates to one
    dz = np.diff(extremes["z"]).mean()
    assert abs(np.sum(extremes["pdf"]) * dz - 1) < 0.02
    assert server.http.get(f"/studies/{det['id']}/pdf/{next(iter(det['links']['responses']))}").status_code == 409


def test_swagger_ui_and_redoc_load_nothing_from_outside(server):
    for page in ("/docs", "/redoc"):
        html = server.http.get(page).text
        sources = re.findall(r'(?:src|href)="([^"]+)"', html)
        assert sources and all(s.startswith("/") for s in sources), sources
        for source in sources:
            assert server.http.get(source).status_code == 200, source
    bundle = server.http.get("/static/vendor/redoc.standalone.js").text
    assert "https://cdn" not in bundle and len(bundle) > 500_000


def test_the_dashboard_url_is_logged_at_start_up(server):
    assert re.search(r"dashboard: (http://\S+|none)", server.log()), server.log()


# --------------------------------------------------------------------------- the study pages in a browser
CHROMIUM = shutil.which("chromium") or shutil.which("chromium-browser")


class Browser:
    """Headless chromium driven over the DevTools protocol (a websocket), collecting console errors,
    uncaught exceptions and the browser's own error log (CSP violations, failed loads)."""

    def __init__(self):
        import websocket

        self.profile = tempfile.mkdtemp(prefix="tbtss-chromium-")
        self.process = subprocess.Popen(
            [CHROMIUM, "--headless=new", "--no-sandbox", "--disable-gpu", "--no-first-run", "--disable-extensions",
             "--disable-dev-shm-usage", "--remote-debugging-address=127.0.0.1", "--remote-debugging-port=0",
             "--remote-allow-origins=*", f"--user-data-dir={self.profile}", "about:blank"],
            stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
        port = None
        for line in self.process.stderr:
            found = re.search(r"DevTools listening on ws://127\.0\.0\.1:(\d+)/", line)
            if found:
                port = int(found.group(1))
                break
        assert port, "chromium did not start its DevTools server"
        pages = [t for t in httpx.get(f"http://127.0.0.1:{port}/json/list", timeout=30).json() if t["type"] == "page"]
        self.socket = websocket.create_connection(pages[0]["webSocketDebuggerUrl"], timeout=60, suppress_origin=True)
        self.serial = 0
        self.events: list[dict] = []
        for domain in ("Runtime", "Log", "Page"):
            self.call(f"{domain}.enable")

    def call(self, method: str, **params):
        self.serial += 1
        serial = self.serial
        self.socket.send(json.dumps({"id": serial, "method": method, "params": params}))
        while True:
            message = json.loads(self.socket.recv())
            if message.get("id") == serial:
                assert "error" not in message, message
                return message.get("result", {})
            self.events.append(message)

    def evaluate(self, expression: str):
        return self.call("Runtime.evaluate", expression=expression, returnByValue=True,
                         awaitPromise=True).get("result", {}).get("value")

    def open(self, url: str, ready: str, timeout: float = 60) -> None:
        """Navigate and wait until the JavaScript expression ``ready`` is true."""
        self.events.clear()
        self.call("Page.navigate", url=url)
        deadline = time.monotonic() + timeout
        while not self.evaluate(f"document.readyState === 'complete' && Boolean({ready})"):
            assert time.monotonic() < deadline, (url, self.evaluate("document.body && document.body.innerText"))
            time.sleep(0.2)

    def errors(self) -> list[str]:
        found = []
        for event in self.events:
            method, params = event.get("method"), event.get("params", {})
            if method == "Runtime.exceptionThrown":
                details = params["exceptionDetails"]
                found.append(details.get("exception", {}).get("description") or details["text"])
            elif method == "Runtime.consoleAPICalled" and params["type"] in ("error", "assert", "warning"):
                found.append(" ".join(str(a.get("value", a.get("description"))) for a in params["args"]))
            elif method == "Log.entryAdded" and params["entry"]["level"] in ("error", "warning"):
                found.append(f"{params['entry']['text']} {params['entry'].get('url', '')}")
        return found

    def close(self) -> None:
        self.socket.close()
        self.process.kill()
        self.process.wait(timeout=30)
        shutil.rmtree(self.profile, ignore_errors=True)


@pytest.mark.skipif(CHROMIUM is None, reason="chromium is not installed (apt-get install chromium)")
def test_the_study_pages_show_the_studies_in_a_real_browser_with_a_clean_console(server, finished):
    det, pdem = finished
    browser = Browser()
    try:
        browser.open(f"{server.url}/ui", "document.body.dataset.ready")
        rows = browser.evaluate("[...document.querySelectorAll('#studies tbody tr')].map(r => r.innerText)")
        assert any(det["id"] in row and "completed" in row for row in rows), rows
        assert browser.errors() == []
        browser.open(f"{server.url}/ui/studies/{pdem['id']}", "document.body.dataset.ready")
        assert browser.evaluate("document.getElementById('study-status').textContent") == "completed"
        assert browser.evaluate("document.getElementById('study-done').textContent") == "8 of 8 points"
        summary = browser.evaluate("[...document.querySelectorAll('#summary tbody tr')].map(r => r.innerText)")
        assert len(summary) == len(pdem["links"]["responses"]) and all(row.strip() for row in summary), summary
        rail = next(row for row in summary if row.startswith("displacement:rail"))
        assert "recorded as displacement:rail.z@x=" in rail, rail       # the requested name, and the pad's
        # every plot the study offers is drawn (its image decoded by the browser)
        deadline = time.monotonic() + 60
        expression = "[...document.querySelectorAll('#plots img')].map(i => i.complete && i.naturalWidth)"
        while not all(browser.evaluate(expression) or [0]):
            assert time.monotonic() < deadline, browser.evaluate(expression)
            time.sleep(0.2)
        assert len(browser.evaluate(expression)) == len(pdem["links"]["plots"])
        downloads = browser.evaluate("[...document.querySelectorAll('#downloads a')].map(a => a.href)")
        assert any(url.endswith("/data/pdem?format=netcdf") for url in downloads), downloads
        assert browser.errors() == []
        for page, ready in (("/docs", "document.querySelector('.opblock')"),
                            ("/redoc", "document.querySelector('[data-section-id]')")):
            browser.open(f"{server.url}{page}", ready)
            assert browser.errors() == [], page
    finally:
        browser.close()


# --------------------------------------------------------------------------- a scheduler dies
def _start_cluster(address: str, port: int, logs: Path, attempt: int) -> list[subprocess.Popen]:
    from distributed import Client

    from tests.test_pipeline_topology import free_port
    from tests.test_service_api import DASK

    env = environment()
    processes = [subprocess.Popen([DASK, "scheduler", "--host", "127.0.0.1", "--port", str(port),
                                   "--dashboard-address", f"127.0.0.1:{free_port()}"], env=env, start_new_session=True,
                                  stdout=subprocess.DEVNULL, stderr=open(logs / f"scheduler-{attempt}.log", "w")),
                 subprocess.Popen([DASK, "worker", address, "--nthreads", "1", "--nworkers", "1", "--memory-limit",
                                   "2GiB", "--local-directory", str(logs / f"worker-{attempt}")], env=env,
                                  start_new_session=True, stdout=subprocess.DEVNULL,
                                  stderr=open(logs / f"worker-{attempt}.log", "w"))]
    with Client(address, timeout="180s") as client:
        client.wait_for_workers(1, timeout=120)
    return processes


def _kill(processes: list[subprocess.Popen]) -> None:
    for process in processes:
        try:
            os.killpg(process.pid, signal.SIGKILL)
        except ProcessLookupError:
            pass
        process.wait(timeout=30)


def test_after_a_scheduler_death_the_api_says_interrupted_and_resumes_its_study_when_one_returns(tmp_path,
                                                                                                  small_study_module):
    from tests.test_pipeline_topology import free_port

    port = free_port()
    address = f"tcp://127.0.0.1:{port}"
    processes = _start_cluster(address, port, tmp_path, 0)
    api = None
    try:
        api = Api(tmp_path / "studies", tmp_path / "api.log", address)
        spec = small_study_module(name="survivor", analysis="pdem", random_parameters=PAD,
                                  design={"method": "gp", "n": 16}, points_per_task=1)
        sid = api.http.post("/studies", json=spec).json()["id"]
        api.wait_for(sid, until=lambda s: s["progress"]["done"] >= 2, timeout=300)
        _kill(processes)                                                # scheduler and worker: SIGKILL
        study = api.wait_for(sid, ("interrupted",), timeout=120)
        assert "scheduler" in study["message"] and study["error"] is None, study
        health = api.http.get("/health")
        assert health.status_code == 503 and health.json()["status"] == "unavailable", health.text
        assert health.json()["scheduler"] == "unreachable" and int(health.headers["retry-after"]) > 0
        refused = api.http.post("/studies", json=small_study_module(name="meanwhile"))
        assert refused.status_code == 503 and "scheduler" in refused.json()["detail"], refused.text
        assert int(refused.headers["retry-after"]) > 0
        assert api.http.get(f"/studies/{sid}").json()["status"] == "interrupted"    # not failed
        processes = _start_cluster(address, port, tmp_path, 1)           # a scheduler returns at the address
        seen = []
        study = api.wait_for(sid, timeout=600, until=lambda s: seen.append(s["status"]) or
                             s["status"] in ("completed", "failed", "cancelled"))
        assert study["status"] == "completed" and study["progress"] == {"done": 16, "total": 16}, study
        assert "running" in seen[seen.index("interrupted") if "interrupted" in seen else 0:], seen
        assert {p["status"] for p in api.http.get(f"/studies/{sid}/points").json()["points"]} == {"completed"}
        assert api.http.get("/health").json()["status"] == "ok"
        assert "Traceback" not in api.log(), api.log()
    finally:
        if api is not None:
            api.stop()
        _kill(processes)


def test_a_registry_opened_on_a_read_only_mount_without_wal_files_says_read_only(tmpfs):
    # a registry closed cleanly leaves no -wal/-shm files; sqlite then answers a read-only mount with
    # "unable to open database file", which alone would not tell an operator what is wrong
    from service.registry import Registry

    path = tmpfs / "registry.sqlite3"
    Registry(path)
    assert sorted(p.name for p in tmpfs.iterdir()) == ["registry.sqlite3"]
    _remount(tmpfs, "ro")
    try:
        reopened = Registry(path)
        assert reopened.read_only is not None and "read-only" in reopened.read_only, reopened.read_only
        assert reopened.count() == 0                                 # and it still reads
    finally:
        _remount(tmpfs, "rw")
