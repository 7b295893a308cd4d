"""Packaging and development habits: the core installs alone, the extras add the rest, every
installed version is pinned, and CI lints and type-checks before it tests."""

import re
import tomllib
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
PROJECT = tomllib.loads((ROOT / "pyproject.toml").read_text())


def _name(requirement: str) -> str:
    return re.split(r"[<>=!~\[; ]", requirement, maxsplit=1)[0].lower().replace("_", "-")


def _pins() -> dict[str, str]:
    pins = {}
    for line in (ROOT / "constraints.txt").read_text().splitlines():
        if line and not line.startswith("#"):
            name, _, version = line.partition("==")
            assert version, f"constraints.txt: {line!r} is not NAME==VERSION"
            pins[name.lower().replace("_", "-")] = version
    return pins


def test_the_core_installs_with_its_numerics_only():
    assert {_name(r) for r in PROJECT["project"]["dependencies"]} == {"numpy", "scipy", "numba", "pydantic", "pyyaml"}


def test_the_extras_add_the_pipeline_the_service_and_the_tests():
    extras = {key: {_name(r) for r in value} for key, value in PROJECT["project"]["optional-dependencies"].items()}
    assert {"dask", "distributed", "zarr", "xarray", "bokeh", "rich"} <= extras["pipeline"]
    assert {"tbtss", "fastapi", "uvicorn", "pydantic-settings", "matplotlib"} <= extras["service"]
    assert {"tbtss", "pytest", "ruff", "mypy"} <= extras["test"]
    # [service] includes the pipeline and [test] everything: the README's `.[test]` installs it all
    assert "tbtss[pipeline]" in PROJECT["project"]["optional-dependencies"]["service"]
    assert "tbtss[service]" in PROJECT["project"]["optional-dependencies"]["test"]
    assert 'pip install -e ".[test]"' in (ROOT / "README.md").read_text()


def test_every_requirement_is_pinned_by_the_constraints():
    pins = _pins()
    requirements = list(PROJECT["project"]["dependencies"])
    for extra in PROJECT["project"]["optional-dependencies"].values():
        requirements += [r for r in extra if not r.startswith("tbtss[")]
    missing = sorted({_name(r) for r in requirements} - set(pins))
    assert not missing, f"constraints.txt pins no version of {missing}"
    assert "tbtss" not in pins


def test_ci_and_the_image_install_with_the_constraints_and_ci_lints_first():
    ci = (ROOT / ".ci" / "run").read_text()
    assert 'pip install -c constraints.txt -e ".[test]"' in ci
    lint, types, tests = (ci.index(step) for step in ("-m ruff check .", "-m mypy", '-m pytest -m "not slow"\n'))
    assert lint < types < tests
    assert "set -euo pipefail" in ci  # a finding stops the run
    docker = (ROOT / "Dockerfile").read_text()
    assert re.search(r"pip install -c constraints\.txt \"\.\[service\]\"", docker)
    assert "constraints.txt" in re.search(r"^COPY .*pyproject.*$", docker, flags=re.M).group(0)


def test_lint_type_check_and_pytest_habits_are_configured():
    ruff = PROJECT["tool"]["ruff"]["lint"]
    assert set(ruff["select"]) == {"F", "B", "UP", "I"}
    assert PROJECT["tool"]["mypy"]["files"] == ["tbtss_core"]
    pytest_options = PROJECT["tool"]["pytest"]["ini_options"]
    assert pytest_options["xfail_strict"] is True
    assert set(pytest_options["filterwarnings"]) == {"error::Warning:tbtss_core", "error::Warning:workers",
                                                     "error::Warning:service",
                                                     "error:Using `httpx` with `starlette.testclient` is deprecated"}


def test_a_warning_in_the_projects_code_fails_a_test():
    """The filter is by module: a warning issued from tbtss_core is an error, one from elsewhere is not."""
    import warnings

    import pytest

    namespace = {"__name__": "tbtss_core.fake_module", "warnings": warnings}
    exec(compile("def warn():\n    warnings.warn('from the core', UserWarning)\n", "fake.py", "exec"), namespace)
    with pytest.raises(UserWarning):
        namespace["warn"]()
    outside = {"__name__": "somelibrary.module", "warnings": warnings}
    exec(compile("def warn():\n    warnings.warn('from a library', UserWarning)\n", "lib.py", "exec"), outside)
    with pytest.warns(UserWarning):
        outside["warn"]()
