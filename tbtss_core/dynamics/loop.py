"""The one compiled stepping loop of both models.

``integrate`` runs a chunk of steps of either model: each step is the model's ``step`` (predict,
contact influence, Newton, correct), the displacement check, the model's ``energy_rates`` and,
every ``decimation`` steps, the recorded DOFs and the model's ``record_forces``. Which model's pieces run is decided at compile time from the type of
the ``track`` bundle (``newmark.VerticalTrack`` or ``newmark3d.Track3D``), so the loop is
compiled once per model and costs nothing at run time.
"""

from __future__ import annotations

from numba import njit
from numba.extending import overload

from tbtss_core.dynamics import newmark, newmark3d
from tbtss_core.dynamics.compiled import step_piece
from tbtss_core.dynamics.kernel import OK, check_displacements, record


def _module_of(track_type):
    """The kernel module of a track bundle's numba type."""
    cls = getattr(track_type, "instance_class", None)
    if cls is newmark.VerticalTrack:
        return newmark
    if cls is newmark3d.Track3D:
        return newmark3d
    return None


def allocate(track, wheels, nt, nv):
    """The model's work arrays (compiled through the overload below)."""
    raise NotImplementedError


def step(n, scheme, controls, track, vehicle, solve, wheels, state, w, stats):
    """The model's step n → n + 1 (compiled through the overload below)."""
    raise NotImplementedError


def energy_rates(scheme, speed, n, track, vehicle, wheels, state, w, out):
    """The model's energy rates at step n + 1 (compiled through the overload below)."""
    raise NotImplementedError


def record_forces(row, energy, track, vehicle, wheels, state, w, out):
    """The model's forces and energies of an output row (compiled through the overload below)."""
    raise NotImplementedError


@overload(allocate, inline="always")
def _allocate(track, wheels, nt, nv):
    kernel = _module_of(track)
    if kernel is not None:
        implementation = kernel.allocate
        return lambda track, wheels, nt, nv: implementation(track, wheels, nt, nv)
    return None


@overload(step, inline="always")
def _step(n, scheme, controls, track, vehicle, solve, wheels, state, w, stats):
    kernel = _module_of(track)
    if kernel is not None:
        implementation = kernel.step
        return lambda n, scheme, controls, track, vehicle, solve, wheels, state, w, stats: implementation(
            n, scheme, controls, track, vehicle, solve, wheels, state, w, stats)
    return None


@overload(energy_rates, inline="always")
def _energy_rates(scheme, speed, n, track, vehicle, wheels, state, w, out):
    kernel = _module_of(track)
    if kernel is not None:
        implementation = kernel.energy_rates
        return lambda scheme, speed, n, track, vehicle, wheels, state, w, out: implementation(
            scheme, speed, n, track, vehicle, wheels, state, w, out)
    return None


@overload(record_forces, inline="always")
def _record_forces(row, energy, track, vehicle, wheels, state, w, out):
    kernel = _module_of(track)
    if kernel is not None:
        implementation = kernel.record_forces
        return lambda row, energy, track, vehicle, wheels, state, w, out: implementation(
            row, energy, track, vehicle, wheels, state, w, out)
    return None


@njit(cache=True)
def integrate(step_begin, step_end, scheme, controls, track, vehicle, solve, wheels, state, out):
    """Advance the coupled system from step ``step_begin`` to ``step_end`` (t = step·Δt).

    Parameters
    ----------
    scheme : Scheme
    controls : Controls
    track : VerticalTrack or Track3D
    vehicle : VehicleMatrices
    solve : VerticalVehicleSolve or CarSolve
    wheels : VerticalWheels or Wheels3D
    state : State
        Updated in place.
    out : Output
        Rows ``(n + 1) / decimation`` written; ``stats`` updated.

    Returns
    -------
    int
        Status code (``kernel.OK``, ``NON_FINITE``, ``RUNAWAY_CONTACT``, …).
    """
    w = allocate(track, wheels, state.ut.shape[0], state.uv.shape[0])
    status = _run(step_begin, step_end, scheme, controls, track, vehicle, solve, wheels, state, out, w)
    out.stats[4] += w.counter[0]
    return status


@step_piece
def _run(step_begin, step_end, scheme, controls, track, vehicle, solve, wheels, state, out, w):
    """The steps of :func:`integrate` on the work arrays ``w`` (no reference counting: see ``compiled``)."""
    for n in range(step_begin, step_end):
        status = step(n, scheme, controls, track, vehicle, solve, wheels, state, w, out.stats)
        if status == OK:
            status = check_displacements(n + 1, state, state.force.shape[0], out.stats)
        if status != OK:
            return status
        if controls.energy:
            energy_rates(scheme, controls.speed, n, track, vehicle, wheels, state, w, out)
        if (n + 1) % controls.decimation == 0:
            row = (n + 1) // controls.decimation
            record(row, out, state)
            record_forces(row, controls.energy, track, vehicle, wheels, state, w, out)
    return OK
