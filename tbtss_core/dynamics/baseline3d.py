"""The plain reference loop of the 3D model: the same equations in Python, calling scipy each step.

Independent of the compiled kernel's short cuts: the contact rows come from
``model/wheel_rail_geometry.py`` over the full state; the influence of the contact forces is the
exact S⁻¹·load (scipy's banded Cholesky solve on each track system's once-factorised matrix,
with all 4·n_wheel force columns, and the dense vehicle inverse); Newton runs on all contact
forces at once with the full Jacobian. It is the benchmark's baseline and the tests compare the
compiled loop with it step by step. Newmark-β only.
"""

from __future__ import annotations

import time

import numpy as np
import scipy.linalg as sla

from tbtss_core.dynamics.baseline import newmark_run
from tbtss_core.dynamics.model3d import Model3D, initial_state_3d, rows_at
from tbtss_core.model.sparse import lower_banded
from tbtss_core.model.wheel_rail_geometry import forces_and_jacobian


def plain_loop_3d(model: Model3D, fields=None, n_steps: int | None = None) -> dict:
    """Run the first ``n_steps`` steps of a 3D model with the plain loop.

    Returns
    -------
    dict
        ``seconds``, ``steps``, ``forces`` (n_steps + 1, n_w, 4) = (N, Fx, H, Mz), and the state
        ``u``, ``v``, ``a`` (full vectors [track; vehicle]) at the last step.
    """
    spec, track = model.spec, model.track
    beta, gamma, dt, speed, n_steps = newmark_run(model, n_steps)
    start = initial_state_3d(model, fields)
    M, C, K = start.mass, start.damping, start.stiffness
    nt = track.n_dof
    S = (M + gamma * dt * C + beta * dt * dt * K).tocsr()
    factors = []
    for s in range(3):
        lo, hi = track.offsets[s], track.offsets[s + 1]
        block = S[lo:hi, lo:hi]
        bw = max(track.patterns[s]["mass"].lower_bandwidth, track.patterns[s]["stiffness"].lower_bandwidth)
        factors.append((lo, hi, sla.cholesky_banded(lower_banded(block, bw), lower=True)))
    sv_inv = np.linalg.inv(S[nt:, nt:].toarray())

    def solve(rhs: np.ndarray) -> np.ndarray:
        out = np.empty_like(rhs)
        for lo, hi, cb in factors:
            out[lo:hi] = sla.cho_solve_banded((cb, True), rhs[lo:hi], check_finite=False)
        out[nt:] = sv_inv @ rhs[nt:]
        return out

    u, v, a = start.u.copy(), start.v.copy(), start.a.copy()
    f = start.forces.copy()
    q_static = np.concatenate([np.zeros(nt), model.q_static])
    c1, c2, bdt2, gdt = dt * dt * (0.5 - beta), dt * (1 - gamma), beta * dt * dt, gamma * dt
    nw = len(model.wheel_names)
    history = np.zeros((n_steps + 1, nw, 4))
    history[0] = f
    tol = spec.solver.contact_tolerance
    scale = model.wheels.static_load.repeat(4).reshape(nw, 4)
    t0 = time.perf_counter()
    for step in range(n_steps):
        up = u + dt * v + c1 * a
        vp = v + c2 * a
        rhs = -(K @ up + C @ vp) - q_static
        x = model.wheel_x0 + speed * (step + 1) * dt
        rows = rows_at(model, x, model.irregularity_z[step + 1], model.irregularity_y[step + 1])
        load = rows.load.toarray()
        sol = solve(np.column_stack([rhs, load]))
        a_star, influence = sol[:, 0], sol[:, 1:]
        o_star = rows.u_rows @ (up + bdt2 * a_star) + rows.v_rows @ (vp + gdt * a_star) + rows.offset
        A = bdt2 * (rows.u_rows @ influence) + gdt * (rows.v_rows @ influence)
        for _ in range(spec.solver.max_contact_iterations):
            o = (o_star + A @ f.ravel()).reshape(nw, 5)
            phi, jac = forces_and_jacobian(o, model.wheels)
            residual = f.ravel() - phi.ravel()
            blocks = np.zeros((4 * nw, 5 * nw))
            for j in range(nw):
                blocks[4 * j:4 * j + 4, 5 * j:5 * j + 5] = jac[j]
            J = np.eye(4 * nw) - blocks @ A
            df = np.linalg.solve(J, -residual).reshape(nw, 4)
            f = f + df
            if np.max(np.abs(df) / scale) <= tol:
                break
        a = a_star + influence @ f.ravel()
        u, v = up + bdt2 * a, vp + gdt * a
        history[step + 1] = f
    seconds = time.perf_counter() - t0
    return {"seconds": seconds, "steps": n_steps, "forces": history, "u": u, "v": v, "a": a}
