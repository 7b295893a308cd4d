"""The ``tbtss`` command line: examples, validate, run, resume; messages and exit codes, never tracebacks."""

import json
import os
import shutil
import subprocess
import sys
from pathlib import Path

import pytest
import yaml

from service.cli import main
from workers.examples import example_data, example_names
from workers.study_spec import validate_spec

ROOT = Path(__file__).resolve().parent.parent


def tbtss(*args, cwd, timeout=900, **extra_env):
    """Run the CLI in a fresh process (generous timeout: a busy 2-core machine takes minutes to import)."""
    env = dict(os.environ, PYTHONPATH=str(ROOT), **extra_env)
    return subprocess.run([sys.executable, "-m", "service.cli", *args], cwd=cwd, env=env, capture_output=True,
                          text=True, timeout=timeout)


def test_examples_and_example(capsys):
    assert main(["examples"]) == 0
    listed = capsys.readouterr().out.splitlines()
    assert [line.split()[0] for line in listed] == example_names()
    assert "quick" in example_names()
    assert main(["example", "quick"]) == 0
    printed = json.loads(capsys.readouterr().out)
    assert printed == example_data("quick")
    assert validate_spec(printed).analysis == "deterministic"
    assert main(["example", "no-such-example"]) == 4
    assert "no bundled example" in capsys.readouterr().err


def test_validate_lists_every_problem_and_writes_nothing(tmp_path, small_study, capsys, monkeypatch):
    monkeypatch.chdir(tmp_path)
    good = tmp_path / "good.yaml"
    good.write_text(yaml.safe_dump(small_study()))
    assert main(["validate", str(good)]) == 0
    assert "valid deterministic study" in capsys.readouterr().out
    bad = tmp_path / "bad.json"
    bad.write_text(json.dumps(small_study(speed_kmh=0, responses=["displacement:rail.z@x=900"],
                                          track={"zone_sections": 0}, colour="red")))
    assert main(["validate", str(bad)]) == 1
    err = capsys.readouterr().err
    for path in ("speed_kmh:", "track.zone_sections:", "colour:"):
        assert path in err
    assert sorted(p.name for p in tmp_path.iterdir()) == ["bad.json", "good.yaml"]
    assert main(["validate", str(tmp_path / "absent.yaml")]) == 4


def test_run_refuses_an_invalid_spec_before_writing(tmp_path, small_study, small_rail):
    bad = tmp_path / "bad.yaml"
    bad.write_text(yaml.safe_dump(small_study(responses=["displacement:rail.z@x=10", "displacement:rail.z@x=10.1"])))
    done = tbtss("run", str(bad), "--store", "studies", cwd=tmp_path)
    assert done.returncode == 1, done.stderr
    assert "responses" in done.stderr and small_rail in done.stderr
    assert "Traceback" not in done.stderr
    assert not (tmp_path / "studies").exists()


#: The kernels :func:`test_run_quick_then_resume_it` leaves out of its copy of the session's cache: the
#: stepping loop (``loop.integrate`` and ``loop._run``), which only a worker runs (the CLI process
#: builds the model but does not simulate) and which loads the step's kernels it calls from the cache.
RECOMPILED = "loop.*"


def test_run_quick_then_resume_it(tmp_path):
    # a kernel cache of its own, without the stepping loop's kernels: the worker must compile them
    # into it (the worker re-imports this CLI's main module, and with it numba, before the nanny's
    # environment applies; the cache dir must hold). The rest is copied from the session's cache
    # (tests/conftest.py) when it has them, so that the run does not compile every kernel a second time.
    from tbtss_core.numba_cache import stamped

    cache = tmp_path / "numba-cache"
    session_cache = Path(stamped(os.environ["NUMBA_CACHE_DIR"]))
    if session_cache.is_dir():
        try:   # (numba writes "<file>.tmp.<id>" and renames it: a file may go while it is copied)
            # into this source state's folder under the one given (tbtss_core/numba_cache.py)
            shutil.copytree(session_cache, Path(stamped(str(cache))),
                            ignore=shutil.ignore_patterns(RECOMPILED, "*.tmp.*"))
        except shutil.Error:
            pass   # what was not copied is compiled
    assert not list(cache.rglob(f"{RECOMPILED}.nbi"))
    done = tbtss("run", "quick", "--store", "studies", "--workers", "1", cwd=tmp_path,
                 TBTSS_NUMBA_CACHE_DIR=str(cache))
    assert done.returncode == 0, done.stderr
    assert list(cache.rglob(f"{RECOMPILED}.nbi")), "the worker did not cache its kernels in TBTSS_NUMBA_CACHE_DIR"
    study_id = next(line.split()[1] for line in done.stdout.splitlines() if line.startswith("study "))
    assert (tmp_path / "studies" / f"{study_id}.zarr" / "zarr.json").is_file()
    assert "displacement:rail.z@x=37.5 recorded as displacement:rail.z@x=37.515" in done.stdout
    assert "completed in" in done.stdout
    assert "1/1" in done.stderr and "dashboard" in done.stderr
    stages = [line.split()[0] for line in done.stderr.splitlines() if line.split()]
    for stage in ("cluster", "design", "simulate", "summary", "finished"):     # a line as each stage begins
        assert stage in stages, done.stderr
    assert "compile the numba kernels" in done.stderr and "stopping the local cluster" in done.stderr
    assert "deterministic, vertical model, 1M1T at 250 km/h" in done.stdout          # the key figures
    again = tbtss("resume", study_id, "--store", "studies", cwd=tmp_path)
    assert again.returncode == 0, again.stderr
    assert "already completed" in again.stdout
    missing = tbtss("resume", "quick-20000101-000000-abcdef", "--store", "studies", cwd=tmp_path)
    assert missing.returncode == 4 and "no study" in missing.stderr
    assert "Traceback" not in missing.stderr + again.stderr + done.stderr


@pytest.mark.parametrize("argv", [["run"], ["validate"], ["no-such-command"]])
def test_usage_errors_exit_2(argv, capsys):
    with pytest.raises(SystemExit) as caught:
        main(argv)
    assert caught.value.code == 2


# --------------------------------------------------------------------------- fast paths, studies, show
def test_help_and_examples_answer_without_importing_numba():
    """``--help``, ``examples`` and ``example`` import nothing numerical (they answered in 25-29 s when
    listing YAML files imported numba and compiled kernels). CPU seconds, not wall: the machine may be busy."""
    code = ("import resource, sys\n"
            "from service.cli import main\n"
            "for argv in (['examples'], ['example', 'quick']):\n"
            "    assert main(argv) == 0\n"
            "try:\n"
            "    main(['--help'])\n"
            "except SystemExit:\n"
            "    pass\n"
            "heavy = sorted(m for m in ('numba', 'scipy', 'xarray', 'zarr', 'dask', 'tbtss_core') if m in sys.modules)\n"
            "usage = resource.getrusage(resource.RUSAGE_SELF)\n"
            "print('HEAVY', heavy, 'CPU', usage.ru_utime + usage.ru_stime)\n")
    done = subprocess.run([sys.executable, "-c", code], cwd=ROOT, env=dict(os.environ, PYTHONPATH=str(ROOT)),
                          capture_output=True, text=True, timeout=120)
    assert done.returncode == 0, done.stderr
    line = next(line for line in done.stdout.splitlines() if line.startswith("HEAVY"))
    assert line.startswith("HEAVY [] CPU"), line
    assert float(line.split()[-1]) < 2.0, line
    assert "quick-pdem" in done.stdout and "usage: tbtss" in done.stdout


def test_validate_answers_without_numba_and_finds_what_the_model_finds(tmp_path, small_study):
    """``tbtss validate`` (every bundled example, then a spec whose two responses select one pad) runs
    in a fresh process that never imports numba, the pipeline or the compiled time loop; the wall and
    CPU seconds of the first validation (imports included) are printed for the record."""
    clash = tmp_path / "clash.yaml"
    clash.write_text(yaml.safe_dump(small_study(responses=["displacement:rail.z@x=10", "displacement:rail.z@x=10.1"])))
    code = ("import resource, sys, time\n"
            "from service.cli import main\n"
            "start = time.perf_counter()\n"
            "codes = [main(['validate', 'quick'])]\n"
            "wall = time.perf_counter() - start\n"
            "usage = resource.getrusage(resource.RUSAGE_SELF)\n"
            "from workers.examples import example_names\n"
            "codes += [main(['validate', name]) for name in example_names()]\n"
            f"codes.append(main(['validate', {str(clash)!r}]))\n"
            "heavy = sorted(m for m in ('numba', 'xarray', 'zarr', 'dask', 'distributed', 'tbtss_core.dynamics')\n"
            "               if m in sys.modules)\n"
            "print('CODES', codes, 'HEAVY', heavy)\n"
            "print('FIRST', round(wall, 2), 'wall', round(usage.ru_utime + usage.ru_stime, 2), 'cpu')\n")
    done = subprocess.run([sys.executable, "-c", code], cwd=ROOT, env=dict(os.environ, PYTHONPATH=str(ROOT)),
                          capture_output=True, text=True, timeout=600)
    assert done.returncode == 0, done.stderr
    lines = {line.split()[0]: line for line in done.stdout.splitlines() if line.split()[:1] in (["CODES"], ["FIRST"])}
    assert lines["CODES"] == f"CODES {[0] * (len(example_names()) + 1) + [1]} HEAVY []", lines
    print(lines["FIRST"])                                   # wall and CPU s of `tbtss validate quick`
    # both names snap to the pad at x = 10.148: refused at the second one, naming the snapped DOF
    assert "responses[1]" in done.stderr and "name that DOF one way" in done.stderr
    assert "'rail.z@x=10.148'" in done.stderr


def test_the_track_alone_resolves_the_names_the_model_resolves(small_study):
    """``tbtss validate`` resolves the responses on the track alone (``workers.response_names``); the
    built model resolves the same stored names (vertical and 3D, rail pads, mid-bays and blocks)."""
    from workers import context, response_names

    vertical = small_study(responses=["displacement:rail.z@x=10", "acceleration:rail.z@x=11.2",
                                      "displacement:sleeper.z@x=9.8", "displacement:ballast.z@x=12.1",
                                      "acceleration:car1.body.z", "wheel_rail_force:car1.wheelset1"])
    for data in (vertical, example_data("quick-3d")):
        spec = validate_spec(data)
        assert response_names.resolve(spec) == context.layout_for(spec).requested_to_resolved
        assert response_names.problems(spec) == []


def test_studies_and_show_list_and_describe_a_store(tmp_path, small_study, small_rail, capsys):
    from workers import runner

    store_dir = tmp_path / "studies"
    ran = runner.run_in_process(small_study(), store_dir)
    waiting = runner.create_study(small_study(name="later"), store_dir)
    assert main(["studies", "--store", str(store_dir), "--json"]) == 0
    listed = {s["id"]: s for s in json.loads(capsys.readouterr().out)["studies"]}
    assert listed[ran.study_id]["status"] == "completed" and listed[ran.study_id]["progress"] == {"done": 1, "total": 1}
    assert listed[waiting]["status"] == "queued" and listed[waiting]["stage"] == "queued"
    assert main(["studies", "--store", str(store_dir)]) == 0
    text = capsys.readouterr().out
    assert ran.study_id in text and waiting in text and "completed" in text

    assert main(["show", ran.study_id, "--store", str(store_dir), "--json"]) == 0
    shown = json.loads(capsys.readouterr().out)
    assert shown["status"] == "completed" and shown["stage"] == "finished" and shown["progress"]["done"] == 1
    assert shown["summary"]["status"] == "completed"
    assert shown["summary"]["responses"]["displacement:rail.z@x=10"]["snapped"] == f"displacement:{small_rail}"
    assert shown["key_figures"].startswith("deterministic, vertical model, 1M1T at 250 km/h")
    assert main(["show", ran.study_id, "--store", str(store_dir)]) == 0
    text = capsys.readouterr().out
    assert "status   completed" in text and "1M1T at 250 km/h" in text and "wheel_rail_force" in text
    assert main(["show", "small-20000101-000000-abcdef", "--store", str(store_dir)]) == 4
    assert "no study" in capsys.readouterr().err


def test_the_headline_is_the_specs_key_figures_not_its_description(small_study):
    """An edited spec keeps its old free text; the headline says what the study actually runs."""
    from service.report import key_figures, markdown

    spec = validate_spec(small_study(
        analysis="pdem", speed_kmh=300.0, description="250 km/h, 50 GP points (the quick-pdem example)",
        random_parameters={"random": ["k_pc"], "k_pc": {"mean": 79e6, "std": 8.5e6, "shared": True}},
        design={"method": "gp", "n": 30}))
    figures = key_figures(spec)
    assert figures == ("pdem, vertical model, 1M1T at 300 km/h, 30 gp points, random k_pc over 2 section(s), "
                       "3 response(s), Δt = 0.2 ms")
    document = {"analysis": "pdem", "id": "x", "key_figures": figures, "description": spec.description,
                "status": "completed", "error": None, "created_at": "", "started_at": "", "finished_at": "",
                "store": "s", "spec_hash": "h", "summary": {}, "plots": {}}
    head = markdown(document).splitlines()
    assert head[2] == figures and "as written" in head[4]   # the free text only quoted, below the figures


@pytest.fixture
def held_cluster(dask_client):
    """The session cluster with every worker held by a task each until the test lets go, so that no
    study can finish while the test acts on it (released at the end). The holds wait on an Event
    only, with no time limit: under any load and however long a compile takes, only the test ends
    them. Yields the scheduler's address, the release Event and the hold futures."""
    from distributed import Event

    def hold(gate, started):  # shipped by value
        from distributed import Event

        Event(started).set()
        Event(gate).wait()

    gate = f"tbtss-cli-hold-{os.getpid()}-{id(dask_client)}"
    holds = []
    workers = list(dask_client.scheduler_info(n_workers=-1)["workers"])
    assert len(workers) == 2, workers
    for k, worker in enumerate(workers):
        started = f"{gate}-started-{k}"
        holds.append(dask_client.submit(hold, gate, started, workers=[worker], allow_other_workers=False,
                                        priority=1000, pure=False))
        assert Event(started, client=dask_client).wait(timeout=300), "the worker was not taken"
    yield dask_client.scheduler.address, Event(gate, client=dask_client), holds
    Event(gate, client=dask_client).set()
    dask_client.gather(holds)


@pytest.mark.timeout(2400)   # run alone with a cold kernel cache, the resume compiles: > 13 min at a load of 35
def test_ctrl_c_says_how_to_resume_and_the_resume_completes(held_cluster, dask_client, tmp_path, small_study):
    import signal

    from workers import runner

    address, release, holds = held_cluster
    # the CLI inherits this process's SIGINT: ignored it would ignore the Ctrl-C (tests/conftest.py)
    assert signal.getsignal(signal.SIGINT) != signal.SIG_IGN
    spec = tmp_path / "study.yaml"
    spec.write_text(yaml.safe_dump(small_study(name="interrupted")))
    env = dict(os.environ, PYTHONPATH=str(ROOT))
    process = subprocess.Popen([sys.executable, "-m", "service.cli", "run", str(spec), "--store", "studies",
                                "--scheduler", address], cwd=tmp_path, env=env, stdout=subprocess.PIPE,
                               stderr=subprocess.PIPE, text=True)
    lines = []
    for line in process.stderr:            # the study waits for the held workers: it cannot end by itself
        lines.append(line)
        if line.startswith("design"):      # printed inside the CLI's wait for the submitted graph
            break
    held = [future.status for future in holds]
    workers = sorted(dask_client.scheduler_info(n_workers=-1)["workers"])
    process.send_signal(signal.SIGINT)
    out, err = process.communicate(timeout=900)
    err = "".join(lines) + err
    # still held when the signal went and after the CLI ended (else the study could run and complete)
    assert held == ["pending", "pending"] and [f.status for f in holds] == held, (held, holds, workers, err)
    assert process.returncode == 130, err
    study_id = next(line.split()[1] for line in lines if line.startswith("study "))
    assert f"resume it with: tbtss resume {study_id} --store studies" in err and "Traceback" not in err
    status = runner.study_status(tmp_path / "studies", study_id)
    assert (status.status, status.error) == ("cancelled", "interrupted")
    release.set()
    resumed = tbtss("resume", study_id, "--store", "studies", "--scheduler", address, "--quiet", cwd=tmp_path,
                    timeout=1800)
    assert resumed.returncode == 0, resumed.stderr
    assert "simulate" not in resumed.stderr and "dashboard" not in resumed.stderr   # --quiet: no progress
    assert "completed in" in resumed.stdout
    assert "deterministic, vertical model, 1M1T at 250 km/h" in resumed.stdout
    assert runner.study_status(tmp_path / "studies", study_id).complete


def test_a_lost_scheduler_ends_tbtss_run_with_a_message_and_the_resume_command(tmp_path, small_study):
    """Issue 17: the scheduler dies mid-study; ``tbtss run --scheduler`` prints no traceback but what
    happened and how to finish the study. The one worker is held, so the study is mid-way for sure."""
    import signal

    from distributed import Client, Event

    from tests.test_pipeline_topology import free_port
    from workers import runner
    from workers.cluster import worker_environment

    dask = str(Path(sys.executable).parent / "dask")
    port = free_port()
    address = f"tcp://127.0.0.1:{port}"
    env = dict(os.environ, **worker_environment(), PYTHONPATH=str(ROOT))
    scheduler = subprocess.Popen([dask, "scheduler", "--host", "127.0.0.1", "--port", str(port),
                                  "--dashboard-address", ":0"], env=env, stdout=subprocess.DEVNULL,
                                 stderr=subprocess.DEVNULL)
    worker = subprocess.Popen([dask, "worker", address, "--nthreads", "1", "--nworkers", "1",
                               "--local-directory", str(tmp_path / "w")], env=env, stdout=subprocess.DEVNULL,
                              stderr=subprocess.DEVNULL)
    process = client = None
    try:
        client = Client(address, timeout="600s")          # retries until the scheduler listens (a busy machine)
        client.wait_for_workers(1, timeout=600)

        def hold(gate, started):
            from distributed import Event

            Event(started).set()
            Event(gate).wait(timeout=1800)   # the test releases it; a safety net only, past any compile

        held = client.submit(hold, "gate", "started", pure=False)
        assert Event("started", client=client).wait(timeout=120)
        spec = tmp_path / "study.yaml"
        spec.write_text(yaml.safe_dump(small_study(name="orphan")))
        process = subprocess.Popen([sys.executable, "-m", "service.cli", "run", str(spec), "--store", "studies",
                                    "--scheduler", address], cwd=tmp_path, env=dict(os.environ, PYTHONPATH=str(ROOT)),
                                   stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
        lines = []
        for line in process.stderr:
            lines.append(line)
            if line.startswith("design"):
                break
        del held
        scheduler.send_signal(signal.SIGKILL)
        scheduler.wait(timeout=30)
        out, err = process.communicate(timeout=900)
        err = "".join(lines) + err
        assert process.returncode == 3, err
        study_id = next(line.split()[1] for line in lines if line.startswith("study "))
        assert "the Dask scheduler went away" in err and f"tbtss resume {study_id} --store studies" in err, err
        assert "Traceback" not in err, err
        status = runner.study_status(tmp_path / "studies", study_id)
        assert status.status == "failed" and status.error, status
    finally:
        if client is not None:
            try:
                client.close(timeout=10)
            except Exception:  # noqa: BLE001 - its scheduler is gone on purpose
                pass
        for child in (process, worker, scheduler):
            if child is not None and child.poll() is None:
                child.kill()
                child.wait(timeout=30)
