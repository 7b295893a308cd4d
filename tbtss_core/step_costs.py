"""Where a time step's cost goes: the compiled loop's pieces timed alone, on the model's own data.

The kernels (``dynamics/newmark.py``, ``dynamics/newmark3d.py``) are not instrumented: each piece
below is a small compiled loop that calls the kernel's own helpers (the banded substitutions, the
element-by-element force pass) or repeats its few lines (predictors, updates, the wheel windows
and the influence matrix) ``reps`` times on the arrays of a real model, and the cost per step is
its CPU time divided by ``reps``. What the pieces leave of a measured step (Newton on the contact
forces, the vehicle, recording, the divergence checks, and whatever the fused kernel does better
or worse than the pieces alone) is reported as the remainder. A piece alone runs with warm caches
and no neighbours, so the split is an estimate of where the time goes, not an exact account.

``floor_solve`` is the floor of a benchmark figure: one banded solve (forward and backward
substitution of the factor the kernel uses) per step.
"""

from __future__ import annotations

import time

import numpy as np
from numba import njit

from tbtss_core.dynamics.banded import backward, backward_rows_any, forward, forward_any
from tbtss_core.dynamics.newmark import _contact_influence, _finish_track, internal_forces
from tbtss_core.dynamics.newmark3d import internal_forces_3d


def _cpu_per_rep(run, reps: int) -> float:
    """CPU seconds per repetition of ``run(reps)`` (run once first: compilation and caches)."""
    run(1)
    cpu0 = time.process_time()
    run(reps)
    return (time.process_time() - cpu0) / reps


@njit(cache=True)
def _repeat_solve(rows, cols, inv_d, rhs, reps):
    y = np.empty_like(rhs)
    x = np.empty_like(rhs)
    counter = np.zeros(1, dtype=np.int64)
    for _ in range(reps):
        forward(rows, rhs, y, counter)
        backward(cols, inv_d, y, x, counter)
    return x[0]


@njit(cache=True)
def _repeat_solve_rows(rows, inv_d, rhs, reps):
    y = np.empty_like(rhs)
    x = np.empty_like(rhs)
    counter = np.zeros(1, dtype=np.int64)
    for _ in range(reps):
        forward_any(rows, rhs, y, counter)
        backward_rows_any(rows, inv_d, y, x, counter)
    return x[0]


def floor_solve(factors, rhs: list[np.ndarray], reps: int = 2000, by_rows: bool = False) -> float:
    """CPU seconds of one banded solve per step: each factor's forward and backward substitution.

    Parameters
    ----------
    factors : list of BandedFactor
        The vertical track's factor, or the 3D track's three systems (row storage).
    rhs : list of ndarray
        A right-hand side for each factor (the vertical loop's K ũ + C ṽ is a realistic one).
    reps : int
    by_rows : bool
        The backward substitution reads the factor by rows (the 3D kernel) instead of by columns
        (the vertical kernel).

    Returns
    -------
    float
        CPU seconds per step (all factors).
    """
    total = 0.0
    for factor, b in zip(factors, rhs, strict=True):
        b = np.ascontiguousarray(b, dtype=float)
        if by_rows:
            total += _cpu_per_rep(lambda n, f=factor, b=b: _repeat_solve_rows(f.rows, f.inv_d, b, n), reps)
        else:
            total += _cpu_per_rep(lambda n, f=factor, b=b: _repeat_solve(f.rows, f.cols, f.inv_d, b, n), reps)
    return total


@njit(cache=True)
def _repeat_force_pass(node_w, ke, ce, damped, spr_a, spr_b, spr_k, spr_c, gnd_a, gnd_k, gnd_c, u, v, out, reps):
    for _ in range(reps):
        for k in range(out.shape[0]):
            out[k] = 0.0
        internal_forces(node_w, ke, ce, damped, spr_a, spr_b, spr_k, spr_c, gnd_a, gnd_k, gnd_c, u, v, out, -1.0)
    return out[0]


@njit(cache=True)
def _repeat_predict_update(u, v, a, up, vp, dt, c1, c2, bdt2, gdt, reps):
    """The kernel's predictor loop and its update loop (track; the vehicle's are tens of DOFs);
    the updates go to fresh arrays so that the state does not grow over the repetitions."""
    n = u.shape[0]
    u_new = np.empty(n)
    v_new = np.empty(n)
    for _ in range(reps):
        for k in range(n):
            up[k] = u[k] + dt * v[k] + c1 * a[k]
            vp[k] = v[k] + c2 * a[k]
        for k in range(n):
            u_new[k] = up[k] + bdt2 * a[k]
            v_new[k] = vp[k] + gdt * a[k]
    return u_new[0] + v_new[0]


@njit(cache=True)
def _repeat_contact_influence(scheme, speed, track, wheels, w, stats, reps):
    """The kernel's step 4 (``newmark._contact_influence``: each wheel's window from its cached
    unit responses, a truncated substitution when it enters a rail element, the predicted rail,
    the influence matrix) over the steps 0 … reps − 1, the wheels moving as in the run."""
    total = 0.0
    for n in range(reps):
        _contact_influence(n, scheme, speed, track, wheels, w, stats)
        total += w.influence[0, 0]
    return total


@njit(cache=True)
def _repeat_vertical_predict_update(scheme, state, w, reps):
    """The kernel's track correctors with the next step's predictor rows (``newmark._finish_track``:
    one pass over the DOFs after the backward substitution), on a spare state that the repetitions
    move."""
    for _ in range(reps):
        _finish_track(scheme, state, w, True)
    return state.ut[0]


def vertical_pieces(model, metadata: dict, reps: int | None = None) -> dict:
    """CPU seconds per step of the vertical loop's pieces, on ``model`` with its spec's fields.

    Parameters
    ----------
    model : Model
        A vertical model.
    metadata : dict
        ``SimulationResult.metadata`` of a run of it (not read any more: the pieces take the
        kernel's own bundles from ``start_run``; kept for the callers).
    reps : int, optional
        Repetitions per piece (default: the run's steps less one, at most 5000).

    Returns
    -------
    dict
        ``solve``, ``force_pass``, ``wheel_windows_and_influence``, ``predictors_and_updates``:
        CPU seconds per step.
    """
    from tbtss_core.dynamics.kernel import State
    from tbtss_core.dynamics.newmark import allocate
    from tbtss_core.dynamics.vertical import initial_state, start_run

    track = model.track
    reps = min(model.n_steps - 1, 5000) if reps is None else min(reps, model.n_steps - 1)
    run = start_run(model)
    scheme, controls, kt, _, _, wheels = run.arguments
    state = run.state
    start = initial_state(model)
    operator = (kt.node_w, kt.rail_k, kt.rail_c, kt.rail_damped, kt.spr_a, kt.spr_b, kt.spr_k, kt.spr_c, kt.gnd_a,
                kt.gnd_k, kt.gnd_c)
    up = state.ut + scheme.dt * state.vt
    vp = state.vt.copy()
    rhs = np.zeros(track.n_dof)
    force_pass = _cpu_per_rep(lambda n: _repeat_force_pass(*operator, up, vp, rhs, n), reps)
    solve = floor_solve([start.factor], [rhs], reps)
    w = allocate(kt, wheels, track.n_dof, state.uv.shape[0])
    _repeat_solve(start.factor.rows, start.factor.cols, start.factor.inv_d, rhs, 1)
    w.y[:] = rhs
    w.up[:] = up
    w.uvp[:] = state.uv
    w.av_new[:] = state.av
    stats = np.zeros(5, dtype=np.int64)
    windows = _cpu_per_rep(lambda n: _repeat_contact_influence(scheme, controls.speed, kt, wheels, w, stats, n), reps)
    w.up[:] = up
    w.vp[:] = vp
    spare = State(*(np.array(x, copy=True) for x in state))
    predict = _cpu_per_rep(lambda n: _repeat_vertical_predict_update(scheme, spare, w, n), reps)
    return {"solve": solve, "force_pass": force_pass, "wheel_windows_and_influence": windows,
            "predictors_and_updates": predict, "reps": reps}


@njit(cache=True)
def _repeat_force_pass_3d(beam_dof0, beam_k, beam_c, tors_dof, tors_k, tors_c, damped, s1_i, s1_k, s1_c, s2_a, s2_b,
                          s2_ca, s2_cb, s2_k, s2_c, s4_i, s4_coef, s4_k, s4_c, u, v, out, reps):
    for _ in range(reps):
        for k in range(out.shape[0]):
            out[k] = 0.0
        internal_forces_3d(beam_dof0, beam_k, beam_c, tors_dof, tors_k, tors_c, damped, s1_i, s1_k, s1_c, s2_a, s2_b,
                           s2_ca, s2_cb, s2_k, s2_c, s4_i, s4_coef, s4_k, s4_c, u, v, out, -1.0)
    return out[0]


def solves_3d(model, start=None, rhs: np.ndarray | None = None, reps: int = 2000) -> dict:
    """CPU seconds per step of the 3D track's three systems' solves (forward and backward
    substitution each, by rows as the 3D kernel does), by system: {S_vert, S_lat, A}."""
    from tbtss_core.dynamics.model3d import initial_state_3d

    start = initial_state_3d(model) if start is None else start
    offsets = model.track.offsets
    if rhs is None:
        rhs = np.random.default_rng(0).standard_normal(model.track.n_dof)
    return {name: floor_solve([start.factors[s]], [rhs[offsets[s]:offsets[s + 1]]], reps, by_rows=True)
            for s, name in enumerate(("S_vert", "S_lat", "A"))}


def pieces_3d(model, reps: int | None = None) -> dict:
    """CPU seconds per step of the 3D loop's pieces: the three track systems' solves (each
    system's forward and backward substitution), the force pass, the predictors and updates.

    Returns
    -------
    dict
        ``solve`` (all three), ``solve_by_system`` ({S_vert, S_lat, A}), ``force_pass``,
        ``predictors_and_updates`` (CPU seconds per step), ``reps``.
    """
    from tbtss_core.dynamics.model3d import initial_state_3d

    spec, track = model.spec, model.track
    reps = min(model.n_steps, 3000) if reps is None else reps
    start = initial_state_3d(model)
    beta, gamma, _, _ = model.coefficients
    dt = spec.solver.dt
    nt = track.n_dof
    u32 = np.uint32
    springs = track.spring_groups(start.fields)
    ut, vt, at = start.u[:nt].copy(), start.v[:nt].copy(), start.a[:nt].copy()
    up = ut + dt * vt
    rhs = np.zeros(nt)
    force_pass = _cpu_per_rep(lambda n: _repeat_force_pass_3d(
        track.beam_dof0.astype(u32), track.beam_stiffness, track.beam_damping, track.torsion_dof.astype(u32),
        track.torsion_stiffness, track.torsion_damping, spec.track.rail_damping > 0, *springs, up, vt, rhs, n), reps)
    by_system = solves_3d(model, start, rhs, reps)
    work_u, work_v = np.empty_like(ut), np.empty_like(vt)
    predict = _cpu_per_rep(lambda n: _repeat_predict_update(
        ut, vt, at, work_u, work_v, dt, dt * dt * (0.5 - beta), dt * (1 - gamma), beta * dt * dt, gamma * dt, n), reps)
    return {"solve": sum(by_system.values()), "solve_by_system": by_system, "force_pass": force_pass,
            "predictors_and_updates": predict, "reps": reps}
