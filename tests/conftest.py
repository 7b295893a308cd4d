"""Test-session settings shared by every test module."""

import os
import signal
from pathlib import Path

# Compiled kernels are cached beside the checkout so that a second test run does not rebuild them.
os.environ.setdefault("NUMBA_CACHE_DIR", str(Path(__file__).resolve().parent.parent / ".numba_cache"))

# A suite started as a background job of a non-interactive shell (`.ci/run > log &`, nohup, cron)
# inherits SIGINT ignored, Python keeps it ignored, and so does every process the tests start: the
# CLI tests' Ctrl-C would do nothing (the study ran on to completion once its held workers were let
# go: the Ctrl-C test's failure in the clean-clone runs of 2026-12-17). The tests act as a user at a
# terminal, whose Ctrl-C interrupts.
if signal.getsignal(signal.SIGINT) == signal.SIG_IGN:
    signal.signal(signal.SIGINT, signal.default_int_handler)

import copy  # noqa: E402
import subprocess  # noqa: E402
import sys  # noqa: E402

import pytest  # noqa: E402

#: A run of at least this many tests (the default suite is ~870) compiles the later modules' kernels
#: ahead in a second process (``tests/compile_ahead.py``); ``TBTSS_TEST_COMPILE_AHEAD=0`` turns it off,
#: ``=1`` on for a run of any size.
COMPILE_AHEAD_MIN_TESTS = 300
_compile_ahead: list[subprocess.Popen] = []


def _compile_ahead_wanted(config, n_tests: int) -> bool:
    wanted = os.environ.get("TBTSS_TEST_COMPILE_AHEAD")
    if wanted == "0" or config.option.collectonly:
        return False
    return n_tests >= COMPILE_AHEAD_MIN_TESTS or wanted == "1"


#: Tests that run the 3D model early in the suite (``test_core_*`` with "3d" in the node id) wait for
#: the compile-ahead to end instead of compiling the same kernels beside it: a clean-clone run of
#: 2026-12-17 (load 2-3) compiled the 3D step twice at once, 181 s inside ``test_core_3d_simulate``
#: and 291 s in the compile-ahead.
COMPILE_AHEAD_USERS = "test_core_"
#: The longest wait (s), well inside the tests' 900 s timeout: past it the test compiles for itself.
COMPILE_AHEAD_WAIT = 700.0
#: With the compile-ahead on, the ``test_core_3d_*`` modules run just before this module instead of
#: after ``test_comfort_*``: the vertical core modules (~1 min) run meanwhile, instead of a wait.
THREE_D_BEFORE = "test_layering.py"


def pytest_collection_modifyitems(session, config, items):
    if not _compile_ahead_wanted(config, len(items)):
        return
    three_d = [item for item in items if item.path.name.startswith("test_core_3d_")]
    rest = [item for item in items if not item.path.name.startswith("test_core_3d_")]
    at = next((k for k, item in enumerate(rest) if item.path.name >= THREE_D_BEFORE), len(rest))
    items[:] = rest[:at] + three_d + rest[at:]


def pytest_collection_finish(session):
    if not _compile_ahead_wanted(session.config, len(session.items)):
        return
    root = Path(__file__).resolve().parent.parent
    log = Path(os.environ["NUMBA_CACHE_DIR"]) / "compile-ahead.log"
    log.parent.mkdir(parents=True, exist_ok=True)
    with open(log, "w") as out:
        _compile_ahead.append(subprocess.Popen(
            [sys.executable, "-m", "tests.compile_ahead"], cwd=root, stdout=out, stderr=subprocess.STDOUT,
            env={**os.environ, "PYTHONPATH": str(root)}, preexec_fn=lambda: os.nice(10)))


def pytest_runtest_setup(item):
    if not _compile_ahead or not item.path.name.startswith(COMPILE_AHEAD_USERS) or "3d" not in item.nodeid.lower():
        return
    process = _compile_ahead[0]
    if process.poll() is None:
        try:   # nothing else of this session runs meanwhile: the niced process has the session's share
            process.wait(timeout=COMPILE_AHEAD_WAIT)
        except subprocess.TimeoutExpired:
            pass


def pytest_unconfigure(config):
    for process in _compile_ahead:
        if process.poll() is None:
            process.terminate()
            process.wait(timeout=60)
    _compile_ahead.clear()

#: A short, coarse version of the verification run for the pipeline tests: 1M1T at 250 km/h over
#: 2 × 10 m of random zone, Δt = 0.2 ms (about 0.1–0.2 s per simulation once compiled).
SMALL_STUDY = {
    "name": "small",
    "analysis": "deterministic",
    "train": "1M1T",
    "speed_kmh": 250.0,
    "track": {"zone_sections": 2, "section_length": 10.0, "start_before_zone": 5.0, "end_after_zone": 2.0,
              "end_buffer": 10.0},
    "irregularity": {"spectrum": "german-low", "seed": 7},
    "solver": {"dt": 2.0e-4},
    "output": {"decimation": 5},
    "responses": ["displacement:rail.z@x=10", "acceleration:car1.body.z", "wheel_rail_force:car1.wheelset1"],
}


@pytest.fixture
def small_study():
    """A factory of small study specs (dicts): ``small_study(analysis="pdem", ...)`` overrides fields."""

    def make(**overrides):
        spec = copy.deepcopy(SMALL_STUDY)
        spec.update(copy.deepcopy(overrides))
        return spec

    return make


@pytest.fixture(scope="session")
def dask_client():
    """A real local Dask cluster of 2 single-threaded worker processes (spawned), shared by the session."""
    from distributed import Client

    from workers.cluster import start_local_cluster

    cluster = start_local_cluster(2, dashboard_port=0)
    client = Client(cluster)
    yield client
    client.close()
    cluster.close()


@pytest.fixture(scope="session")
def cluster(tmp_path_factory):
    """A ``dask scheduler`` and two single-threaded ``dask worker`` processes on loopback (as
    docker-compose runs them), shared by the service tests (``test_service_api``,
    ``test_service_hardening``); yields the scheduler's address. Tests that restart its workers
    wait for both to be back."""
    from tests.test_service_api import compose_cluster

    with compose_cluster(tmp_path_factory.mktemp("dask-logs")) as address:
        yield address


@pytest.fixture(scope="session")
def small_rail():
    """The stored name of the small study's rail DOF (the pad the core selects for x = 10 m)."""
    from tbtss_core import build_model
    from workers.study_spec import validate_spec

    spec = validate_spec(SMALL_STUDY)
    name = build_model(spec.simulation_spec()).requested_names["rail.z@x=10"]
    x = float(name.split("=")[1])
    half_bay = spec.track.sleeper_spacing / 2
    assert abs(x - 10) <= half_bay / 2 + 1e-3 and abs(x / half_bay - round(x / half_bay)) < 1e-2, name
    return name
