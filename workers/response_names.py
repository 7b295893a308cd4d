"""The stored name of every requested response, resolved from the track alone (no vehicle, no kernels).

A requested track DOF (``rail.z@x=37.5``) selects the nearest pad or mid-bay of the model's track
(``rail.z@x=37.515``); the track's own ``locate`` decides. Building only the track (numpy) keeps
``tbtss validate`` fast and numba-free; the full model (``context.layout_for``) resolves the same
names, which ``tests/test_pipeline_cli.py`` checks on every bundled example.
"""

from __future__ import annotations

from tbtss_core.model.track import TrackLayout
from workers.study_spec import WHEEL_VARIABLES, Problem, StudySpec, parse_response


def track_of(spec: StudySpec):
    """The study's track model (``TrackModel`` or ``Track3DModel``) over the run's whole length."""
    simulation = spec.simulation_spec()
    track = simulation.track
    layout = TrackLayout.spanning(-simulation.run_in(), track.zone_length + simulation.run_out(),
                                  track.sleeper_spacing, track.rail_elements_per_bay, track.section_length,
                                  track.zone_sections)
    if simulation.model == "3d":
        from tbtss_core.model.track3d import Track3DModel

        return Track3DModel(layout, track.model_dump())
    from tbtss_core.model.track import TrackModel

    return TrackModel(layout, track.model_dump())


def resolve(spec: StudySpec, requested_dofs: dict[str, str] | None = None) -> dict[str, str]:
    """Requested response name → stored name (``VARIABLE:DOF`` with the DOF's actual x).

    ``requested_dofs`` maps requested DOF names to the model's (a built model's ``requested_names``);
    without it the track is built and asked. Raises ``ValueError`` as the model would.
    """
    track = None
    mapping = {}
    for name in spec.responses:
        variable, target = parse_response(name)
        if variable in WHEEL_VARIABLES or "@" not in target:
            resolved = target                     # wheels and vehicle DOFs are stored as named
        elif requested_dofs is not None:
            resolved = requested_dofs[target]
        else:
            track = track or track_of(spec)
            resolved = track.locate(target)[0]
        mapping[name] = f"{variable}:{resolved}"
    clash = [name for name in mapping if list(mapping.values()).count(mapping[name]) > 1]
    if clash:
        raise ValueError(f"responses {clash} select the same DOF of the model ({mapping[clash[0]]})")
    return mapping


def problems(spec: StudySpec) -> list[Problem]:
    """What resolving the responses on the track finds (two requests that select the same pad)."""
    try:
        resolve(spec)
    except ValueError as error:
        return [Problem("responses", str(error))]
    return []
