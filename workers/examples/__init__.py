"""Bundled example study specs (YAML package data): ``tbtss examples`` lists them."""

from __future__ import annotations

from importlib import resources

from workers.study_spec import StudySpec, parse_spec_text, validate_spec

_SUFFIX = ".yaml"


def _files():
    return resources.files(__name__)


def example_names() -> list[str]:
    """Names of the bundled examples, sorted."""
    return sorted(entry.name[: -len(_SUFFIX)] for entry in _files().iterdir() if entry.name.endswith(_SUFFIX))


def example_text(name: str) -> str:
    """The example's YAML text.

    Raises
    ------
    KeyError
        If there is no such example.
    """
    if name not in example_names():
        raise KeyError(f"no bundled example {name!r}; examples: {', '.join(example_names())}")
    return (_files() / f"{name}{_SUFFIX}").read_text(encoding="utf-8")


def example_data(name: str) -> dict:
    """The example as a dict (only the fields it sets; defaults are filled in by validation)."""
    return parse_spec_text(example_text(name), source=f"example {name}")


def example_spec(name: str) -> StudySpec:
    """The example, validated."""
    return validate_spec(example_data(name))


def example_descriptions() -> dict[str, str]:
    """Name → first line of the example's description."""
    out = {}
    for name in example_names():
        description = str(example_data(name).get("description", "")).strip()
        out[name] = description.splitlines()[0] if description else ""
    return out
