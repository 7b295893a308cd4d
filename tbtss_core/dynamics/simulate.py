"""``build_model(spec)`` and ``simulate(model_or_spec, fields=None)``: the one run driver of both models.

``build_model`` builds the model a spec names (:class:`~tbtss_core.dynamics.vertical.VerticalModel`
or :class:`~tbtss_core.dynamics.model3d.Model3D`; both implement the
:class:`~tbtss_core.dynamics.protocol.Model` protocol). ``simulate`` starts it for the fields, runs
its compiled loop in chunks of :data:`CHUNK_STEPS` (polling ``should_stop`` between them), and
turns the recorded output, the energy balance and a failure into a ``SimulationResult`` or a
``SimulationDiverged`` — the same code for both models.

Its two steps are public for code that times or inspects the compiled loop apart from the set-up
(``tbtss_core.bench``, ``tbtss_core.step_costs_3d``): :func:`start_output` (the output arrays of a
started run, t = 0 recorded) and :func:`run_steps` (the chunked loop to the end)::

    run = model.start(fields)           # assembly, factorisation, static equilibrium
    out = start_output(model, run)
    run_steps(model, run, out)          # what simulate times as its loop
"""

from __future__ import annotations

import time as _time
from collections.abc import Callable, Mapping

import numpy as np

from tbtss_core.dynamics.kernel import (
    MAX_DISPLACEMENT,
    NO_CONTACT_CONVERGENCE,
    NON_FINITE,
    OK,
    RUNAWAY_CONTACT,
    Output,
    record,
)
from tbtss_core.dynamics.model3d import Model3D, build_model_3d
from tbtss_core.dynamics.protocol import Model, RunStart
from tbtss_core.dynamics.result import SimulationCancelled, SimulationDiverged, SimulationResult
from tbtss_core.dynamics.vertical import VerticalModel, build_vertical_model
from tbtss_core.spec import SimulationSpec

#: Steps per call of the compiled loop (``should_stop`` is polled between calls).
CHUNK_STEPS = 1000


def build_model(spec: SimulationSpec | Mapping) -> Model:
    """Build everything that does not depend on the random fields (pure; reusable across points).

    Parameters
    ----------
    spec : SimulationSpec or dict

    Returns
    -------
    VerticalModel or Model3D
        By ``spec.model``.
    """
    validated: SimulationSpec = spec if isinstance(spec, SimulationSpec) else SimulationSpec.model_validate(spec)
    return build_model_3d(validated) if validated.model == "3d" else build_vertical_model(validated)


def simulate(model_or_spec, fields: Mapping[str, np.ndarray] | None = None, *,
             should_stop: Callable[[], bool] | None = None) -> SimulationResult:
    """Run one deterministic simulation.

    Parameters
    ----------
    model_or_spec : Model, SimulationSpec or dict
        A model from :func:`build_model` (reuse it across points) or a spec.
    fields : mapping, optional
        Parameter type (``k_pc, c_pc, k_b, c_b, k_s, c_s``) → SI values, one per zone section
        (length N) or one per sleeper. k_pc, c_pc per rail seat; the others per sleeper, shared by
        both rails (Table 1). Outside the zone the spec's values apply.
    should_stop : callable, optional
        Polled every ``CHUNK_STEPS`` steps; returning True raises :class:`SimulationCancelled`.

    Returns
    -------
    SimulationResult

    Raises
    ------
    SimulationDiverged
        On non-finite values, runaway contact force or displacement, or a contact solution that
        does not converge; says when and where.
    SimulationCancelled
    ValueError
        Bad fields.
    """
    wall0 = _time.perf_counter()
    model = model_or_spec if isinstance(model_or_spec, (VerticalModel, Model3D)) else build_model(model_or_spec)
    run = model.start(fields)
    out = start_output(model, run)
    loop0 = _time.perf_counter()
    run_steps(model, run, out, should_stop=should_stop)
    loop_seconds = _time.perf_counter() - loop0
    return _result(model, run, out, {"wall_seconds": _time.perf_counter() - wall0, "loop_seconds": loop_seconds})


def run_steps(model: Model, run: RunStart, out: Output, *, should_stop: Callable[[], bool] | None = None) -> None:
    """Step a started run from t = 0 to its end: the compiled loop (``model.advance``) in chunks of
    :data:`CHUNK_STEPS` steps, ``should_stop`` polled before each chunk.

    Parameters
    ----------
    model : Model
    run : RunStart
        From ``model.start(fields)``; its state is advanced in place.
    out : Output
        From :func:`start_output`; every recorded row is written.
    should_stop : callable, optional
        Returning True raises :class:`SimulationCancelled`.

    Raises
    ------
    SimulationDiverged
        As :func:`simulate`.
    SimulationCancelled
    """
    dt = model.spec.solver.dt
    step = 0
    while step < model.n_steps:
        if should_stop is not None and should_stop():
            raise SimulationCancelled(step * dt)
        end = min(step + CHUNK_STEPS, model.n_steps)
        status = model.advance(step, end, run, out)
        if status != OK:
            raise _diverged(model, status, int(out.stats[2]), int(out.stats[3]))
        step = end


def start_output(model: Model, run: RunStart) -> Output:
    """The output arrays of a started run, with row 0 (t = 0) recorded: what the compiled loop writes into.

    Parameters
    ----------
    model : Model
    run : RunStart
        From ``model.start(fields)``.

    Returns
    -------
    Output
        ``u``, ``v``, ``a`` (n_out, n_records), ``force`` (n_out, n_wheels, force columns), ``energy``
        (n_out, n_terms; one row if the run keeps no energy balance), ``stats`` (5,) int64; n_out =
        n_steps // decimation + 1.
    """
    n_out = model.n_steps // model.spec.decimation + 1
    n_rec, n_w = len(model.record_names), len(model.wheel_names)
    n_terms = len(model.energy_terms)
    energy = np.zeros((n_out, n_terms) if run.energy is not None else (1, n_terms))
    out = Output(model.record_kind, model.record_dofs, model.record_weights, np.zeros((n_out, n_rec)),
                 np.zeros((n_out, n_rec)), np.zeros((n_out, n_rec)), np.zeros((n_out, n_w, model.force_columns)),
                 energy, run.energy_state, np.zeros(5, dtype=np.int64))
    record(0, out, run.state)
    out.force[0] = run.force
    if run.energy is not None:
        energy[0] = run.energy
    return out


def _result(model: Model, run: RunStart, out: Output, timing: dict) -> SimulationResult:
    spec, track = model.spec, model.track
    solver, lay = spec.solver, track.layout
    beta, gamma, am, af = solver.coefficients()
    stats = out.stats
    metadata = {
        "model": spec.model, "dof": model.n_dof, "track_dof": track.n_dof, "vehicle_dof": model.vehicle.n_dof,
        "steps": model.n_steps, "dt": solver.dt, "decimation": spec.decimation, "scheme": solver.scheme,
        "coefficients": {"beta": beta, "gamma": gamma, "alpha_m": am, "alpha_f": af}, **timing,
        "static_wheel_loads": dict(zip(model.wheel_names, model.static_load.tolist(), strict=True)),
        "contact_iterations_mean": float(stats[0]) / max(model.n_steps, 1),
        "contact_iterations_max": int(stats[1]), "contact_tolerance": solver.contact_tolerance,
        "flushed_values": int(stats[4]), "n_sleepers": lay.n_sleepers, "track_x": [lay.x_start, lay.x_end],
        "absorbing_lengths": list(track.absorbing_lengths), "recorded_x": dict(model.record_x),
        "requested_dof_names": dict(model.requested_names),
        "wheel_x0": dict(zip(model.wheel_names, model.wheel_x0.tolist(), strict=True)),
        **run.metadata,
    }
    energy = None
    if run.energy is not None:
        energy = {key: out.energy[:, k].copy() for k, key in enumerate(model.energy_terms)}
        energy["gravity_work"] -= energy["gravity_work"][0]
    lateral = np.ascontiguousarray(out.force[:, :, 1]) if model.force_columns > 1 else None
    time_axis = np.arange(out.u.shape[0]) * spec.decimation * solver.dt
    return SimulationResult(time=time_axis, dof_names=list(model.record_names), displacement=out.u,
                            velocity=out.v, acceleration=out.a, wheel_names=list(model.wheel_names),
                            wheel_rail_force=np.ascontiguousarray(out.force[:, :, 0]), metadata=metadata,
                            energy=energy, lateral_force=lateral)


def _diverged(model: Model, status: int, step: int, index: int) -> SimulationDiverged:
    """The error of a failed step: when, where (wheel, track DOF or vehicle DOF) and why."""
    t = step * model.spec.solver.dt
    n_w, n_t = len(model.wheel_names), model.track.n_dof
    at_wheel = 0 <= index < n_w
    if at_wheel:
        x = model.wheel_x0[index] + model.spec.speed * t
        where = f"{model.wheel_names[index]} (x = {x:.3f} m)"
    elif index < n_w + n_t:
        k = index - n_w
        where = f"track DOF {k} ({model.track.dof_kind[k]} at x = {model.track.dof_x[k]:.3f} m)"
    else:
        where = f"vehicle DOF {model.vehicle.dof_names[index - n_w - n_t]}"
    reasons = {RUNAWAY_CONTACT: f"contact force above {model.spec.solver.max_force_factor:g}× the static wheel load "
                                "(runaway contact)",
               NO_CONTACT_CONVERGENCE: f"the {model.contact_law} iteration did not converge",
               NON_FINITE: "non-finite contact compression or force" if at_wheel else "non-finite displacement"}
    return SimulationDiverged(t, where, reasons.get(status, f"displacement beyond {MAX_DISPLACEMENT:g} m"))
