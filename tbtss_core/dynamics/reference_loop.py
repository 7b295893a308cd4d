"""The careful plain-Python loop of the vertical model: the fair baseline of ``tbtss bench``.

What a careful user writes with numpy and scipy and no compiler, for the same model and the same
algebra as the compiled loop (``newmark.py``: generalised-α in acceleration form, exact implicit
Hertz coupling):

- S = (1 − α_m) M + (1 − α_f)(γΔt C + βΔt² K) is factorised once (``scipy.linalg.cholesky_banded``);
- the rail block of S⁻¹ is computed once, before the loop, and kept as a band (its entries decay
  with the distance along the rail; the band ends where they fall below ``DECAY`` of the diagonal,
  the same truncation the compiled loop's wheel windows make), so the wheels' influence matrix
  H = B S⁻¹ Bᵀ is read from it each step, exactly, without extra solves;
- each step makes the predictors, K ũ + C ṽ with two scipy sparse mat-vecs, solves one column
  (LAPACK's ``dpbtrs`` on the banded Cholesky factor: what ``scipy.linalg.cho_solve_banded`` calls,
  without its per-call checks) for the acceleration without the new contact forces, runs Newton on
  the n_wheel Hertz forces, and solves one more column with the contact loads — two single-column
  banded solves per step;
- the vehicle (tens of DOFs) uses a dense inverse of its effective matrix.

It serves as the benchmark's baseline (``tbtss_core.bench``, paired with the compiled loop in the
same process) and the tests compare it with the compiled loop step by step. It is not the older
``dynamics.baseline.plain_loop``, which solves 1 + n_wheel right-hand sides per step and rebuilds
a sparse matrix each step.
"""

from __future__ import annotations

import time
from collections.abc import Mapping

import numpy as np
import scipy.linalg as sla
import scipy.sparse as sp
from scipy.linalg.lapack import dpbtrs

from tbtss_core.dynamics.vertical import VerticalModel as Model
from tbtss_core.dynamics.vertical import initial_state
from tbtss_core.model.sparse import lower_banded
from tbtss_core.model.track import hermite_shape

#: The rail block of S⁻¹ is kept where |S⁻¹[i, j]| ≥ DECAY·S⁻¹[i, i] (the compiled loop truncates
#: its wheel windows at 1e-17 of their peak too).
DECAY = 1e-17
#: Columns per call when the rail block is computed.
BLOCK_COLUMNS = 256


def rail_inverse_band(cb: np.ndarray, n: int, rail_dofs: np.ndarray) -> tuple[np.ndarray, int]:
    """The rail block of S⁻¹ as a band: ``band[r, h + k] = S⁻¹[rail_dofs[r], rail_dofs[r + k]]``.

    Parameters
    ----------
    cb : ndarray, shape (p + 1, n)
        Lower banded Cholesky factor of S (``scipy.linalg.cholesky_banded(..., lower=True)``).
    n : int
        Size of S.
    rail_dofs : ndarray of int, shape (n_rail,)
        The rail DOFs, in increasing order (so in order along the track).

    Returns
    -------
    band : ndarray, shape (n_rail, 2h + 1)
        Zero outside the matrix.
    h : int
        Half-width in rail DOFs: beyond it the entries are below ``DECAY`` of the diagonal.
    """
    n_rail = rail_dofs.size
    # half-width from probe columns a quarter, half and three quarters along the track
    h = 1
    for r in (n_rail // 4, n_rail // 2, (3 * n_rail) // 4):
        e = np.zeros(n)
        e[rail_dofs[r]] = 1.0
        column = sla.cho_solve_banded((cb, True), e, check_finite=False)[rail_dofs]
        keep = np.flatnonzero(np.abs(column) >= DECAY * abs(column[r]))
        h = max(h, int(np.abs(keep - r).max()) + 1)
    h = min(h, n_rail - 1)
    band = np.zeros((n_rail, 2 * h + 1))
    offsets = np.arange(-h, h + 1)
    for r0 in range(0, n_rail, BLOCK_COLUMNS):
        r1 = min(r0 + BLOCK_COLUMNS, n_rail)
        unit = np.zeros((n, r1 - r0))
        unit[rail_dofs[r0:r1], np.arange(r1 - r0)] = 1.0
        block = sla.cho_solve_banded((cb, True), unit, check_finite=False)[rail_dofs]  # (n_rail, r1 - r0)
        rows = np.arange(r0, r1)[:, None] + offsets[None, :]
        inside = (rows >= 0) & (rows < n_rail)
        cols = np.broadcast_to(np.arange(r1 - r0)[:, None], rows.shape)
        band[r0:r1] = np.where(inside, block[np.clip(rows, 0, n_rail - 1), cols], 0.0)
    return band, h


def _rail_under_wheels(model: Model, n_steps: int, rail_index: np.ndarray) -> tuple[np.ndarray, ...]:
    """The rail under each wheel at steps 1 … n_steps: Hermite weights (n_steps, n_w, 4), the loaded
    DOFs (n_steps, n_w, 4) and their rows in the rail block (n_steps, 4 n_w)."""
    track, spec = model.track, model.spec
    lay = track.layout
    x = model.wheel_x0[None, :] + spec.speed * spec.solver.dt * np.arange(1, n_steps + 1)[:, None]
    s = (x - lay.x_start) / lay.element_length
    element = np.clip(np.floor(s).astype(np.int64), 0, lay.n_rail_nodes - 2)
    weights = np.moveaxis(hermite_shape(s - element, lay.element_length)[0], 0, -1)
    a_node, b_node = track.rail_w[element], track.rail_w[element + 1]
    load_dofs = np.stack([a_node, a_node + 1, b_node, b_node + 1], axis=-1)
    return weights, load_dofs, rail_index[load_dofs].reshape(n_steps, -1)


def _record_matrices(model: Model) -> tuple[sp.csr_matrix, sp.csr_matrix]:
    """R_t (n_rec, n_track) and R_v (n_rec, n_vehicle): recorded values r = R_t x_track + R_v x_vehicle."""
    n_rec = len(model.record_names)
    rec_rows = np.repeat(np.arange(n_rec), model.record_dofs.shape[1])
    on_track = (model.record_kind == 0)[rec_rows]
    rec_dofs, rec_w = model.record_dofs.ravel(), model.record_weights.ravel()
    R_t = sp.csr_matrix((rec_w[on_track], (rec_rows[on_track], rec_dofs[on_track])), shape=(n_rec, model.track.n_dof))
    R_v = sp.csr_matrix((rec_w[~on_track], (rec_rows[~on_track], rec_dofs[~on_track])),
                        shape=(n_rec, model.vehicle.n_dof))
    return R_t, R_v


def careful_loop(model: Model, fields: Mapping[str, np.ndarray] | None = None, n_steps: int | None = None) -> dict:
    """Run the first ``n_steps`` steps of a vertical model with the careful scipy loop.

    Parameters
    ----------
    model : Model
        A vertical model (``build_model``); any scheme (Newmark-β, HHT-α, generalised-α).
    fields : mapping, optional
        As for ``simulate``.
    n_steps : int, optional
        Steps to run (default: the whole run).

    Returns
    -------
    dict
        ``seconds`` / ``cpu_seconds`` (wall and CPU time of everything: assembly, factor, rail
        block, loop), ``loop_seconds`` / ``loop_cpu_seconds`` (the time loop alone), ``steps``,
        ``rail_band`` (half-width of the kept rail block of S⁻¹, rail DOFs), ``force``
        (n_steps + 1, n_w) in N, the recorded ``displacement``, ``velocity``, ``acceleration``
        (n_steps + 1, n_rec) (every step, the model's recorded DOFs), and the final
        ``track_displacement`` and ``vehicle_displacement``.
    """
    wall0, cpu0 = time.perf_counter(), time.process_time()
    spec, track, vehicle = model.spec, model.track, model.vehicle
    beta, gamma, am, af = model.coefficients
    dt = spec.solver.dt
    n_steps = model.n_steps if n_steps is None else min(n_steps, model.n_steps)
    start = initial_state(model, fields)
    M, C, K = start.mass, start.damping, start.stiffness
    oaf = 1.0 - af
    S = (1 - am) * M + oaf * (gamma * dt * C + beta * dt * dt * K)
    cb = sla.cholesky_banded(lower_banded(S, start.bandwidth), lower=True)
    n = track.n_dof
    rail_dofs = np.sort(np.concatenate([track.rail_w, track.rail_w + 1]))
    rail_index = np.full(n, -1, dtype=np.int64)
    rail_index[rail_dofs] = np.arange(rail_dofs.size)
    g_band, h = rail_inverse_band(cb, n, rail_dofs)

    s_v = (1 - am) * vehicle.mass + oaf * (gamma * dt * vehicle.damping + beta * dt * dt * vehicle.stiffness)
    sv_inv = np.linalg.inv(s_v)
    # the vehicle has tens of DOFs: dense products beat sparse ones there
    Kv, Cv, Mv = (np.asarray(matrix, dtype=float) for matrix in (vehicle.stiffness, vehicle.damping, vehicle.mass))
    wd = vehicle.wheel_dof
    contact = ~model.prescribed
    n_w = len(model.wheel_names)
    W = model.wheel_compliance  # βΔt²(1 − α_f) S_v⁻¹ on the wheel DOFs, zero for prescribed loads
    response = sv_inv[:, wd] * contact[None, :]
    static_v = np.zeros(vehicle.n_dof)
    np.add.at(static_v, wd[contact], model.static_load[contact])
    eye = np.eye(n_w)
    inv_g, inv_load = 1.0 / model.hertz_g, 1.0 / model.static_load
    slope_factor = np.where(contact, 1.5 * inv_g, 0.0)

    weights, load_dofs, load_rail = _rail_under_wheels(model, n_steps, rail_index)
    wheel_of = np.repeat(np.arange(n_w), 4)
    g_flat, width = g_band.ravel(), 2 * h + 1

    ut, vt, at = start.ut.copy(), start.vt.copy(), start.at.copy()
    uv, vv, av = start.uv.copy(), start.vv.copy(), start.av.copy()
    f = start.force.copy()
    tMa, vMa = M @ at, Mv @ av
    et, ev = tMa.copy(), vMa.copy()
    generalised = am != 0.0 or af != 0.0
    c1, c2, bdt2, gdt = dt * dt * (0.5 - beta), dt * (1 - gamma), beta * dt * dt, gamma * dt
    tol, max_iter = spec.solver.contact_tolerance, spec.solver.max_contact_iterations
    R_t, R_v = _record_matrices(model)
    n_rec = R_t.shape[0]
    history = {key: np.zeros((n_steps + 1, n_rec)) for key in ("u", "v", "a")}
    forces = np.zeros((n_steps + 1, n_w))

    def record(row: int) -> None:
        history["u"][row] = R_t @ ut + R_v @ uv
        history["v"][row] = R_t @ vt + R_v @ vv
        history["a"][row] = R_t @ at + R_v @ av
        forces[row] = f

    record(0)
    loop_wall0, loop_cpu0 = time.perf_counter(), time.process_time()
    for step in range(n_steps):
        up = ut + dt * vt + c1 * at
        vp = vt + c2 * at
        rhs = K @ up
        rhs += C @ vp
        rhs *= -oaf
        uvp = uv + dt * vv + c1 * av
        vvp = vv + c2 * av
        rhs_v = -oaf * (Kv @ uvp + Cv @ vvp + static_v)
        if generalised:
            rhs += af * et - am * tMa
            rhs_v += af * ev - am * vMa
        a_star = dpbtrs(cb, rhs, lower=1)[0]  # solve 1 of 2
        av_star = sv_inv @ rhs_v
        # influence matrix H = B S⁻¹ Bᵀ from the rail block (zero beyond its band)
        w, dofs, r = weights[step], load_dofs[step], load_rail[step]
        offset = r[None, :] - r[:, None]
        block = np.where(np.abs(offset) <= h, g_flat[r[:, None] * width + np.clip(offset + h, 0, 2 * h)], 0.0)
        # (elementwise, not a matrix product: OpenBLAS would spread a 4n_w-square product over
        # threads, and on a busy machine their spinning costs more CPU than the product)
        wf = w.ravel()
        H = (block * (wf[:, None] * wf[None, :])).reshape(n_w, 4, n_w, 4).sum(axis=(1, 3))
        A = bdt2 * oaf * H + W
        rail_star = (w * (up[dofs] + bdt2 * a_star[dofs])).sum(axis=1)
        d0 = np.where(contact, model.delta0 + rail_star + model.irregularity[step + 1] - (uvp[wd] + bdt2 * av_star[wd]),
                      0.0)
        for _ in range(max_iter):
            delta = d0 - A @ f
            ratio = np.maximum(delta, 0.0) * inv_g
            root = np.sqrt(ratio)
            p = np.where(contact, ratio * root, model.irregularity[step + 1])  # a prescribed load: its force
            slope = root * slope_factor  # dp/dδ, zero without contact (root = 0) and for prescribed loads
            change = np.linalg.solve(eye + slope[:, None] * A, p - f)
            f = f + change
            if np.abs(change * inv_load).max() <= tol:
                break
        contact_load = np.bincount(dofs.ravel(), w.ravel() * f[wheel_of], minlength=n)
        rhs -= oaf * contact_load
        at = dpbtrs(cb, rhs, lower=1)[0]  # solve 2 of 2
        av = av_star + oaf * (response @ f)
        ut, vt = up + bdt2 * at, vp + gdt * at
        uv, vv = uvp + bdt2 * av, vvp + gdt * av
        if generalised:
            tMa_new, vMa_new = M @ at, Mv @ av
            et = ((1 - am) * tMa_new + am * tMa - af * et) / oaf
            ev = ((1 - am) * vMa_new + am * vMa - af * ev) / oaf
            tMa, vMa = tMa_new, vMa_new
        record(step + 1)
    loop_seconds, loop_cpu = time.perf_counter() - loop_wall0, time.process_time() - loop_cpu0
    return {"seconds": time.perf_counter() - wall0, "cpu_seconds": time.process_time() - cpu0,
            "loop_seconds": loop_seconds, "loop_cpu_seconds": loop_cpu, "steps": n_steps, "rail_band": h,
            "force": forces, "displacement": history["u"], "velocity": history["v"], "acceleration": history["a"],
            "track_displacement": ut, "vehicle_displacement": uv}
