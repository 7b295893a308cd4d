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

from tbtss_core.dynamics.banded import backward, backward_rows_any, forward, forward_any, forward_window
from tbtss_core.dynamics.kernel import dot as _dot
from tbtss_core.dynamics.newmark import _rail_geometry, internal_forces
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
def _repeat_windows(rows, inv_d, node_w, x_start, element_length, wheel_x0, speed, dt, nwin, wb, y, up, reps):
    """Per step: each wheel's rail weights, truncated substitution L̃⁻¹b, its D⁻¹-scaled copy and
    the predicted rail; then the influence matrix entries z_iᵀ D⁻¹ z_j within the wheel band
    (the kernel's step 4, same loops)."""
    nt = up.shape[0]
    nw = wheel_x0.shape[0]
    n_nodes = node_w.shape[0]
    Z = np.zeros((nw, nwin))
    ZD = np.zeros((nw, nwin))
    zstart = np.zeros(nw, dtype=np.int64)
    zlen = np.zeros(nw, dtype=np.int64)
    dofs = np.empty((nw, 4), dtype=np.int64)
    vals = np.empty((nw, 4))
    slps = np.empty((nw, 4))
    A = np.zeros((nw, nw))
    total = 0.0
    for n in range(reps):
        t1 = (n + 1) * dt
        for j in range(nw):
            start = _rail_geometry(wheel_x0[j] + speed * t1, x_start, element_length, n_nodes, node_w, dofs[j],
                                   vals[j], slps[j])
            zstart[j] = start
            m = nwin if start + nwin <= nt else nt - start
            zlen[j] = m
            forward_window(rows, start, dofs[j], vals[j], Z[j])
            r = 0.0
            for q in range(4):
                r += vals[j, q] * up[dofs[j, q]]
            for k in range(m):
                ZD[j, k] = Z[j, k] * inv_d[start + k]
            total += r + _dot(ZD[j], 0, y, start, m)
        for i in range(nw):
            hi = i + wb if i + wb < nw - 1 else nw - 1
            for j in range(i, hi + 1):
                off = zstart[i] - zstart[j]
                if off >= 0:
                    lim = zlen[i] if zlen[i] < zlen[j] - off else zlen[j] - off
                    h = _dot(Z[i], 0, ZD[j], off, lim) if lim > 0 else 0.0
                else:
                    lim = zlen[j] if zlen[j] < zlen[i] + off else zlen[i] + off
                    h = _dot(ZD[i], -off, Z[j], 0, lim) if lim > 0 else 0.0
                A[i, j] = h
                A[j, i] = h
    return total + A[0, 0]


def vertical_pieces(model, metadata: dict, reps: int | None = None) -> dict:
    """CPU seconds per step of the vertical loop's pieces, on ``model`` with its spec's fields.

    Parameters
    ----------
    model : Model
        A vertical model.
    metadata : dict
        ``SimulationResult.metadata`` of a run of it (window length and wheel band).
    reps : int, optional
        Repetitions per piece (default: the run's steps, at most 5000).

    Returns
    -------
    dict
        ``solve``, ``force_pass``, ``wheel_windows_and_influence``, ``predictors_and_updates``:
        CPU seconds per step.
    """
    from tbtss_core.dynamics.vertical import initial_state

    spec, track = model.spec, model.track
    reps = min(model.n_steps, 5000) if reps is None else reps
    start = initial_state(model)
    beta, gamma, _, _ = model.coefficients
    dt = spec.solver.dt
    spring_k, spring_c = track.spring_values(start.fields)
    two = track.spring_b >= 0
    u32 = np.uint32
    operator = (track.rail_w.astype(u32), track.rail_element_stiffness, track.rail_element_damping,
                spec.track.rail_damping > 0, track.spring_a[two].astype(u32), track.spring_b[two].astype(u32),
                spring_k[two], spring_c[two], track.spring_a[~two].astype(u32), spring_k[~two], spring_c[~two])
    up = start.ut + dt * start.vt
    vp = start.vt.copy()
    rhs = np.zeros(track.n_dof)
    force_pass = _cpu_per_rep(lambda n: _repeat_force_pass(*operator, up, vp, rhs, n), reps)
    solve = floor_solve([start.factor], [rhs], reps)
    y = np.empty(track.n_dof)
    _repeat_solve(start.factor.rows, start.factor.cols, start.factor.inv_d, rhs, 1)
    y[:] = rhs
    lay = track.layout
    windows = _cpu_per_rep(lambda n: _repeat_windows(
        start.factor.rows, start.factor.inv_d, track.rail_w.astype(u32), lay.x_start, lay.element_length,
        model.wheel_x0, spec.speed, dt, int(metadata["window_dofs"]), int(metadata["wheel_band"]), y, up, n), reps)
    u, v, a = start.ut.copy(), start.vt.copy(), start.at.copy()
    work_u, work_v = np.empty_like(u), np.empty_like(v)
    predict = _cpu_per_rep(lambda n: _repeat_predict_update(
        u, v, a, work_u, work_v, dt, dt * dt * (0.5 - beta), dt * (1 - gamma), beta * dt * dt, gamma * dt, n), reps)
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
