"""The ``tbtss`` command line: examples, validate, run, resume; messages and exit codes, never tracebacks."""

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest
import yaml

from service.cli import main
from workers.examples import example_data, example_names
from workers.study_spec import validate_spec

ROOT = Path(__file__).resolve().parent.parent


def tbtss(*args, cwd, **extra_env):
    env = dict(os.environ, PYTHONPATH=str(ROOT), **extra_env)
    return subprocess.run([sys.executable, "-m", "service.cli", *args], cwd=cwd, env=env, capture_output=True,
                          text=True, timeout=300)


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


def test_run_quick_then_resume_it(tmp_path):
    # a fresh kernel cache: the worker must compile into it (the worker re-imports this CLI's main
    # module, and with it numba, before the nanny's environment applies; the cache dir must hold)
    cache = tmp_path / "numba-cache"
    done = tbtss("run", "quick", "--store", "studies", "--workers", "1", cwd=tmp_path,
                 TBTSS_NUMBA_CACHE_DIR=str(cache))
    assert done.returncode == 0, done.stderr
    assert list(cache.rglob("newmark.*.nbi")), "the worker did not cache its kernels in TBTSS_NUMBA_CACHE_DIR"
    study_id = next(line.split()[1] for line in done.stdout.splitlines() if line.startswith("study "))
    assert (tmp_path / "studies" / f"{study_id}.zarr" / "zarr.json").is_file()
    assert "displacement:rail.z@x=37.515" in done.stdout and "completed in" in done.stdout
    assert "1/1" in done.stderr and "dashboard" in done.stderr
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
