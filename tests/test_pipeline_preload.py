"""The one worker environment (``workers.preload``) on hand-started workers: ``dask worker
--preload workers.preload`` against a local ``dask scheduler``, started from a bare environment
(no NUMBA_CACHE_DIR, no thread settings), gets the kernel cache outside the source tree, one
thread everywhere and glibc's thresholds, and runs a study without writing into ``__pycache__``."""

import os
import subprocess
import sys
import time
from pathlib import Path

import cloudpickle
import pytest

from workers import preload, runner

# the helpers below run on the workers, which cannot import this test module by name
cloudpickle.register_pickle_by_value(sys.modules[__name__])

ROOT = Path(__file__).resolve().parent.parent
DASK = str(Path(sys.executable).parent / "dask")
BARE = ("NUMBA_CACHE_DIR", "TBTSS_NUMBA_CACHE_DIR", "NUMBA_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS",
        "OPENBLAS_NUM_THREADS", "MALLOC_MMAP_THRESHOLD_", "MALLOC_TRIM_THRESHOLD_")


def initial_environment(dask_worker=None):
    """The environment this worker process was started with (``/proc/self/environ``: set at exec)."""
    raw = Path("/proc/self/environ").read_bytes().split(b"\0")
    return dict(item.decode().split("=", 1) for item in raw if b"=" in item)


def cached_kernel_paths(dask_worker=None):
    """Where this worker's numba keeps the compiled kernels of the time loop and the contact law."""
    from tbtss_core.model import contact

    return sorted({str(Path(f._cache._cache_path)) for f in (contact.hertz_force_and_slope,)
                   if hasattr(f, "_cache")})


def bare_python(code: str, home: Path, *args: str, **env: str) -> str:
    """The output of ``python -c code args`` started in ``home`` with no cache folder or thread
    settings (``HOME=home``, this checkout on the path), ``env`` added."""
    bare = {k: v for k, v in os.environ.items() if k not in BARE}
    done = subprocess.run([sys.executable, "-c", code, *args], env={**bare, "PYTHONPATH": str(ROOT), "HOME": str(home),
                                                                    **env},
                          cwd=home, capture_output=True, text=True, timeout=600)
    assert done.returncode == 0, done.stderr
    return done.stdout


def pycache_kernels():
    return {p: p.stat().st_mtime_ns for p in (ROOT / "tbtss_core").rglob("__pycache__/*.nb[ic]")}


@pytest.fixture(scope="module")
def bare_workers(tmp_path_factory):
    """A scheduler and two hand-started workers: one with ``--preload`` only, one with the nanny
    preload too (as docker-compose runs them)."""
    from distributed import Client

    from tests.test_pipeline_topology import free_port, stop_processes

    logs = tmp_path_factory.mktemp("bare-logs")
    home = tmp_path_factory.mktemp("home")
    # the kernels already compiled by this test session, so the workers need not compile again
    from tbtss_core.numba_cache import stamped

    given = os.environ.get("NUMBA_CACHE_DIR") or str(ROOT / ".numba_cache")
    cache = stamped(given)
    env = {k: v for k, v in os.environ.items() if k not in BARE}
    env.update(PYTHONPATH=str(ROOT), HOME=str(home), TBTSS_NUMBA_CACHE_DIR=given)
    address = f"tcp://127.0.0.1:{free_port()}"
    commands = [
        [DASK, "scheduler", "--host", "127.0.0.1", "--port", address.rsplit(":", 1)[1], "--no-dashboard"],
        [DASK, "worker", address, "--nthreads", "1", "--name", "worker-preload", "--preload", "workers.preload",
         "--local-directory", str(logs / "w0")],
        [DASK, "worker", address, "--nthreads", "1", "--name", "nanny-preload", "--preload-nanny",
         "workers.preload", "--preload", "workers.preload", "--local-directory", str(logs / "w1")],
    ]
    processes = [subprocess.Popen(c, env=env, cwd=logs, stdout=subprocess.DEVNULL,
                                  stderr=open(logs / f"{k}.log", "w")) for k, c in enumerate(commands)]
    client = Client(address, timeout="30s")
    try:
        client.wait_for_workers(2, timeout=120)
        yield client, cache
    finally:
        client.close()
        stop_processes(processes)


def test_hand_started_workers_get_the_worker_environment(bare_workers):
    client, cache = bare_workers
    reports = client.run(preload.report)
    initial = client.run(initial_environment)
    names = {w["name"]: a for a, w in client.scheduler_info(n_workers=-1)["workers"].items()}
    assert set(names) == {"worker-preload", "nanny-preload"}
    for info in reports.values():
        assert info["environment"]["NUMBA_CACHE_DIR"] == info["numba_cache_dir"] == cache
        assert not info["numba_cache_dir"].startswith(str(ROOT / "tbtss_core"))
        assert info["numba_threads"] == 1 and info["nthreads"] == 1
        assert all(info["environment"][v] == "1" for v in preload.THREAD_VARIABLES)
        assert info["environment"]["MALLOC_MMAP_THRESHOLD_"] == str(preload.MMAP_THRESHOLD_BYTES)
        assert info["applied"]["mallopt"] is True                 # glibc's thresholds set in the running process
        assert info["thread_pools"] and set(info["thread_pools"]) == {1}
    # with the nanny preload the worker process starts with the environment (glibc reads MALLOC_* at
    # exec); with the worker preload alone it is set later, and mallopt makes up for it
    assert initial[names["nanny-preload"]]["MALLOC_MMAP_THRESHOLD_"] == str(preload.MMAP_THRESHOLD_BYTES)
    assert initial[names["nanny-preload"]]["NUMBA_CACHE_DIR"] == cache
    assert "NUMBA_CACHE_DIR" not in initial[names["worker-preload"]]


def test_a_study_on_bare_workers_never_writes_kernels_into_the_source_tree(bare_workers, small_study, tmp_path):
    client, cache = bare_workers
    before = pycache_kernels()
    started = time.time_ns()
    study_id = runner.create_study(small_study(), tmp_path)
    summary = runner.wait(runner.submit(client, tmp_path, study_id))
    assert summary["status"] == "completed"
    for paths in client.run(cached_kernel_paths).values():
        assert paths and all(p.startswith(cache) for p in paths)
    after = pycache_kernels()
    touched = [str(p) for p, mtime in after.items() if before.get(p) != mtime or mtime >= started]
    assert touched == []


def test_a_process_that_imports_the_core_with_no_cache_folder_set_caches_outside_the_source_tree(tmp_path):
    """The defect found on fresh clones: the scheduler unpickles the task graph, importing
    ``tbtss_core`` with no ``NUMBA_CACHE_DIR``, and the contact law's eagerly compiled ufunc was cached
    into ``tbtss_core/model/__pycache__``. Importing ``tbtss_core`` now sets the folder first
    (``tbtss_core.numba_cache``): ``TBTSS_NUMBA_CACHE_DIR``, else ``~/.cache/tbtss/numba/<stamp>``."""
    before = pycache_kernels()
    started = time.time_ns()
    printed = bare_python("import os, sys\n"
                          "import tbtss_core.model.contact as contact\n"
                          "print(os.environ['NUMBA_CACHE_DIR'])\n", tmp_path)
    from tbtss_core.numba_cache import source_stamp

    folder = tmp_path / ".cache" / "tbtss" / "numba" / source_stamp()
    assert printed.split() == [str(folder)]
    assert any(folder.rglob("contact.hertz_force-*.nbi"))
    after = pycache_kernels()
    assert [str(p) for p, mtime in after.items() if before.get(p) != mtime or mtime >= started] == []


@pytest.mark.parametrize("environment", [{}, {"NUMBA_CACHE_DIR": "/tmp/a"}, {"TBTSS_NUMBA_CACHE_DIR": "/tmp/b"},
                                         {"NUMBA_CACHE_DIR": "/tmp/a", "TBTSS_NUMBA_CACHE_DIR": "/tmp/b"},
                                         {"NUMBA_CACHE_DIR": "/tmp/a/<stamp>"}])
def test_the_preload_and_the_core_choose_the_same_cache_folder(environment, monkeypatch):
    from tbtss_core import numba_cache

    for name in ("NUMBA_CACHE_DIR", "TBTSS_NUMBA_CACHE_DIR"):
        monkeypatch.delenv(name, raising=False)
    for name, value in environment.items():
        monkeypatch.setenv(name, value.replace("<stamp>", numba_cache.source_stamp()))
    assert preload.default_numba_cache_dir() == numba_cache.default_numba_cache_dir()
    assert preload.worker_environment()["NUMBA_CACHE_DIR"] == numba_cache.default_numba_cache_dir()


#: Prints the kernel folder the rule of the ``numba_cache.py`` given as argv[1] chooses in this environment.
_RULE = ("import importlib.util, sys\n"
         "spec = importlib.util.spec_from_file_location('rule', sys.argv[1])\n"
         "m = importlib.util.module_from_spec(spec); spec.loader.exec_module(m)\n"
         "print(m.default_numba_cache_dir())\n")


def test_a_given_cache_folder_gets_a_folder_per_source_state(tmp_path):
    """numba invalidates a cached caller only when its own file changes, not when a callee's does: the
    kernel folder carries a hash of every core source, under the folder the operator gave as under
    the default one, so an edited callee compiles everything again whoever chose the folder. A folder
    this rule chose (inherited by a child process) is taken as it is: not stamped twice."""
    import shutil

    from tbtss_core import numba_cache

    core = tmp_path / "tbtss_core"
    shutil.copytree(Path(numba_cache.__file__).parent, core, ignore=shutil.ignore_patterns("__pycache__"))
    given, numba_own, default = tmp_path / "given", tmp_path / "numba-own", tmp_path / ".cache" / "tbtss" / "numba"
    roots = {default: {}, given: {"TBTSS_NUMBA_CACHE_DIR": str(given)}, numba_own: {"NUMBA_CACHE_DIR": str(numba_own)},
             given / "both": {"TBTSS_NUMBA_CACHE_DIR": str(given / "both"), "NUMBA_CACHE_DIR": str(numba_own)}}

    def folder(**env: str) -> Path:
        return Path(bare_python(_RULE, tmp_path, str(core / "numba_cache.py"), **env).strip())

    first = {root: folder(**env) for root, env in roots.items()}
    for root, chosen in first.items():
        assert chosen.parent == root and len(chosen.name) == 12, (root, chosen)
        assert folder(NUMBA_CACHE_DIR=str(chosen)) == chosen            # a child of a process that chose it
        assert folder(**{**roots[root], "NUMBA_CACHE_DIR": str(chosen)}) == chosen   # its environment as given
    assert len({chosen.name for chosen in first.values()}) == 1            # one stamp: the sources'
    callee = core / "dynamics" / "banded.py"
    callee.write_text(callee.read_text() + "\n# an edit\n")
    for root, env in roots.items():
        edited = folder(**env)
        assert edited.parent == root and edited != first[root], (root, edited)
        # a child that inherited the old version's folder but runs the edited core: a folder of its own
        assert folder(NUMBA_CACHE_DIR=str(first[root])) == first[root] / edited.name


def test_numba_imported_before_the_core_caches_into_the_stamped_folder(tmp_path):
    """A process that imported numba (which read ``NUMBA_CACHE_DIR`` then) before the core: importing
    ``tbtss_core`` moves numba to the stamped folder, where the core's kernels compiled at import are
    cached, and a process it starts with its environment chooses the same folder."""
    from tbtss_core.numba_cache import source_stamp

    given = tmp_path / "given"
    code = ("import os, subprocess, sys\n"
            "import numba\n"
            "before = numba.config.CACHE_DIR\n"
            "import tbtss_core.model.contact as contact\n"
            "child = subprocess.run([sys.executable, '-c', 'import os, tbtss_core, numba; '\n"
            "                        'print(os.environ[\"NUMBA_CACHE_DIR\"], numba.config.CACHE_DIR)'],\n"
            "                       capture_output=True, text=True, check=True).stdout.split()\n"
            "print(before, os.environ['NUMBA_CACHE_DIR'], numba.config.CACHE_DIR,\n"
            "      contact.hertz_force_and_slope._cache._cache_path, *child)\n")
    printed = bare_python(code, tmp_path, NUMBA_CACHE_DIR=str(given))
    before, environment, config, kernel, child_environment, child_config = printed.split()
    folder = str(given / source_stamp())
    assert before == str(given)
    assert environment == config == child_environment == child_config == folder
    assert kernel.startswith(folder + os.sep)
    assert any((given / source_stamp()).rglob("contact.hertz_force*.nbi"))
