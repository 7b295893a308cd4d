"""The plain reference loop: the same model and algorithm in Python, calling scipy each step.

This is what a careful user would write without a compiled kernel: the effective matrix is
factorised once (``scipy.linalg.cholesky_banded``), and each step makes the Newmark predictors
with numpy, the right-hand side with scipy sparse mat-vecs, solves with
``scipy.linalg.cho_solve_banded`` (the wheels' influence columns in the same call, so the contact
solution is exact), runs Newton on the Hertz forces and updates. It serves two purposes: the
benchmark's baseline (``tbtss_core.bench``) and an independent check of the compiled loop
(tests compare the two step by step).

Newmark-β only (the paper's scheme and the benchmark's).
"""

from __future__ import annotations

import time

import numpy as np
import scipy.linalg as sla
import scipy.sparse as sp

from tbtss_core.dynamics.vertical import VerticalModel, initial_state
from tbtss_core.model.contact import hertz_force
from tbtss_core.model.sparse import lower_banded


def newmark_run(model, n_steps: int | None) -> tuple[float, float, float, float, int]:
    """β, γ, Δt, speed and the steps of a plain-loop run (which implements Newmark-β only)."""
    beta, gamma, am, af = model.coefficients
    if am != 0 or af != 0:
        raise ValueError("the plain loop implements Newmark-β only")
    n_steps = model.n_steps if n_steps is None else min(n_steps, model.n_steps)
    return beta, gamma, model.spec.solver.dt, model.spec.speed, n_steps


def plain_loop(model: VerticalModel, fields=None, n_steps: int | None = None, contact_solution: str = "exact") -> dict:
    """Run the first ``n_steps`` steps with the plain loop.

    Parameters
    ----------
    model : VerticalModel
    fields : mapping, optional
        As for ``simulate``.
    n_steps : int, optional
        Steps to run (default: the whole run).
    contact_solution : {'exact', 'frozen-influence'}
        'exact': the wheels' influence columns S⁻¹bⱼ are solved each step with the right-hand
        side (one call, 1 + n_wheel columns), as the compiled loop does. 'frozen-influence': the
        cheaper loop a user might settle for, with the rail's influence matrix H computed once at
        t = 0 and two single-column solves per step (an approximation: H changes as the wheels
        move over the sleepers); it bounds from below what a plain loop can cost.

    Returns
    -------
    dict
        ``seconds`` (wall time of the loop), ``steps``, ``force`` (n_steps + 1, n_w) and
        ``track_displacement`` / ``vehicle_displacement`` at the last step.
    """
    spec, track, vehicle = model.spec, model.track, model.vehicle
    beta, gamma, dt, speed, n_steps = newmark_run(model, n_steps)
    start = initial_state(model, fields)
    M, C, K = start.mass, start.damping, start.stiffness
    S = M + gamma * dt * C + beta * dt * dt * K
    cb = sla.cholesky_banded(lower_banded(S, start.bandwidth), lower=True)
    Kv, Cv = sp.csr_matrix(vehicle.stiffness), sp.csr_matrix(vehicle.damping)
    Sv_inv = np.linalg.inv(vehicle.mass + gamma * dt * vehicle.damping + beta * dt * dt * vehicle.stiffness)
    wd = vehicle.wheel_dof
    contact = ~model.prescribed
    W = beta * dt * dt * Sv_inv[np.ix_(wd, wd)] * np.outer(contact, contact)
    ut, vt, at = start.ut.copy(), start.vt.copy(), start.at.copy()
    uv, vv, av = start.uv.copy(), start.vv.copy(), start.av.copy()
    f = start.force.copy()
    c1, c2, bdt2, gdt = dt * dt * (0.5 - beta), dt * (1 - gamma), beta * dt * dt, gamma * dt
    n_w, n = len(model.wheel_names), track.n_dof
    lay = track.layout
    forces = np.zeros((n_steps + 1, n_w))
    forces[0] = f
    tol = spec.solver.contact_tolerance
    frozen = None
    if contact_solution == "frozen-influence":
        rows = np.repeat(np.arange(n_w), 4)
        B0 = sp.csr_matrix((start.rail_values.ravel(), (rows, start.rail_dofs.ravel())), shape=(n_w, n))
        frozen = bdt2 * (B0 @ sla.cho_solve_banded((cb, True), B0.T.toarray()))
    elif contact_solution != "exact":
        raise ValueError(f"unknown contact solution {contact_solution!r}")
    t0 = time.perf_counter()
    for step in range(n_steps):
        up = ut + dt * vt + c1 * at
        vp = vt + c2 * at
        rhs = -(K @ up + C @ vp)
        uvp = uv + dt * vv + c1 * av
        vvp = vv + c2 * av
        rhs_v = -(Kv @ uvp + Cv @ vvp)
        np.subtract.at(rhs_v, wd[contact], model.static_load[contact])
        # rail weights under the wheels at t_{n+1}
        x = model.wheel_x0 + speed * (step + 1) * dt
        s = (x - lay.x_start) / lay.element_length
        e = np.clip(np.floor(s).astype(int), 0, lay.n_rail_nodes - 2)
        xi = s - e
        L = lay.element_length
        weights = np.column_stack([1 - 3 * xi**2 + 2 * xi**3, L * (xi - 2 * xi**2 + xi**3), 3 * xi**2 - 2 * xi**3,
                                   L * (xi**3 - xi**2)])
        a, b = track.rail_w[e], track.rail_w[e + 1]
        cols = np.column_stack([a, a + 1, b, b + 1])
        B = sp.csr_matrix((weights.ravel(), (np.repeat(np.arange(n_w), 4), cols.ravel())), shape=(n_w, n))
        if frozen is None:
            sol = sla.cho_solve_banded((cb, True), np.column_stack([rhs, B.T.toarray()]), check_finite=False)
            a_star, G = sol[:, 0], sol[:, 1:]
            A = bdt2 * (B @ G) + W
        else:
            a_star = sla.cho_solve_banded((cb, True), rhs, check_finite=False)
            A = frozen + W
        av_star = Sv_inv @ rhs_v
        d = np.where(contact, model.delta0 + B @ (up + bdt2 * a_star) + model.irregularity[step + 1]
                     - (uvp[wd] + bdt2 * av_star[wd]), 0.0)
        for _ in range(spec.solver.max_contact_iterations):
            delta = d - A @ f
            p = np.where(contact, hertz_force(delta, model.hertz_g), model.static_load)
            slope = np.where(contact & (delta > 0), 1.5 * np.sqrt(np.maximum(delta, 0) / model.hertz_g)
                             / model.hertz_g, 0.0)
            jac = np.eye(n_w) + slope[:, None] * A * contact[:, None]
            step_f = np.linalg.solve(jac, p - f)
            f = f + step_f
            if np.max(np.abs(step_f) / model.static_load) <= tol:
                break
        if frozen is None:
            at = a_star - G @ f
        else:
            at = sla.cho_solve_banded((cb, True), rhs - B.T @ f, check_finite=False)
        av = av_star + Sv_inv[:, wd] @ np.where(contact, f, 0.0)
        ut, vt = up + bdt2 * at, vp + gdt * at
        uv, vv = uvp + bdt2 * av, vvp + gdt * av
        forces[step + 1] = f
    seconds = time.perf_counter() - t0
    return {"seconds": seconds, "steps": n_steps, "force": forces, "track_displacement": ut, "track_acceleration": at,
            "vehicle_displacement": uv}
