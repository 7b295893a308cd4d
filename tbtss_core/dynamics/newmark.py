"""The compiled time loop: generalised-α (Newmark-β, HHT-α) with exact implicit Hertz coupling.

Each subsystem (track, vehicle) is linear with constant matrices; they interact only through the
wheel–rail forces f (N, compression positive). A step in acceleration form:

1. predictors ũ = u + Δt v + Δt²(½ − β) a, ṽ = v + Δt(1 − γ) a;
2. right-hand side R = (1 − α_f)(F_ext − C ṽ − K ũ) + α_f e_n − α_m M a_n with e_n = F_n − C v_n − K u_n;
   for Newmark α_m = α_f = 0. The track's two force terms are one pass over the elements:
   (1 − α_f)(K ũ + C ṽ) + α_f(K u_n + C v_n) = K ū + C v̄ with ū = (1 − α_f)ũ + α_f u_n (and v̄ alike),
   formed in the predictor pass; the contact loads of F_n enter in step 3 through the windows of the
   previous step, so HHT-α needs no e_n recursion and no mass pass (only α_m ≠ 0 keeps M a_n);
   the vehicle (tens of DOFs) carries e_n by the recursion of ``scheme.carry_balance``;
3. track: y* = L⁻¹ R (one forward substitution of S = (1 − α_m)M + (1 − α_f)(γΔt C + βΔt² K) = L Lᵀ),
   then y* −= α_f Σ_j f_j(n) z_j(n); vehicle: a_v* = S_v⁻¹ R_v;
4. for each wheel j, z_j = L⁻¹ b_j, truncated (b_j: Hermite weights of the rail under the wheel),
   formed as the weights' combination of the four unit responses L⁻¹ e_q of the wheel's rail
   element, which are substituted only when the wheel enters an element (it stays ~40 steps);
   then the rail under wheel i is r_i = r*_i − Σ_j H_ij f_j with
   H_ij = βΔt²(1 − α_f) z_i·z_j, and the wheel w_i = w*_i + Σ_j W_ij f_j with the constant
   W = βΔt²(1 − α_f) S_v⁻¹ restricted to the wheel DOFs — exact, because both subsystems are linear;
5. Newton on the small system f = p(δ₀ + r(f) + z_irr − w(f)) (Hertz), to ``tol``·P;
6. y = y* − (1 − α_f) Σ_j f_j z_j (inside the windows), a = L⁻ᵀ y (one backward substitution),
   the vehicle solve with the final forces, and the Newmark updates.

So a step costs one banded solve, one element-by-element pass for K ũ + C ṽ (the rail's beam
elements share one element matrix; everything under the rail is a two-node spring-damper), a
short vectorised pass per wheel (a truncated substitution when it enters an element) and a few Newton iterations on n_wheel unknowns.
The track's per-DOF work after the backward substitution is one pass (:func:`_finish_track`): the
correctors of step n + 1 and, from the values just formed, the predictor rows of step n + 2
(:func:`_predict_row`: ũ, ṽ, ū, v̄ and the start of rhs) — the arithmetic of a separate
predictor pass, without reading u, v, a back (only a chunk's first step and α_m ≠ 0, whose rhs
needs M a_{n+1}, run the predictor pass of their own).
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np
from numba import njit

from tbtss_core.dynamics.banded import backward, forward, forward_window_any
from tbtss_core.dynamics.compiled import step_piece
from tbtss_core.dynamics.kernel import (
    NON_FINITE,
    OK,
    accumulate_energy,
    add_window,
    beam_forces,
    beam_mass_times,
    dot,
    finish_vehicle,
    hermite,
    hertz_potential,
    keep_largest,
    newton_failed,
    newton_verdict,
    predict_vehicle,
    quadratic,
    rail_element,
    store_energy,
    window_dot,
)
from tbtss_core.dynamics.scheme import correct
from tbtss_core.model.contact import hertz_force_and_slope


@step_piece
def internal_forces(node_w, ke, ce, rail_damped, spr_a, spr_b, spr_k, spr_c, gnd_a, gnd_k, gnd_c, u, v, out, scale):
    """out += scale·(K u + C v) of the track, element by element.

    Parameters
    ----------
    node_w : ndarray of uint32, shape (n_nodes,)
        Deflection DOF of each rail node (the rotation is the next DOF). Unsigned indices spare
        numba's negative-index wrap-around.
    ke, ce : ndarray, shape (4, 4)
        Stiffness and damping of one rail element (all elements are equal).
    rail_damped : bool
    spr_a, spr_b : ndarray of uint32, shape (n_springs,)
        End DOFs of the springs between two DOFs.
    spr_k, spr_c : ndarray, shape (n_springs,)
    gnd_a, gnd_k, gnd_c : ndarray, shape (n_grounded,)
        DOF, stiffness and damping of the springs to the ground.
    u, v, out : ndarray, shape (n_dof,)
    scale : float
    """
    beam_forces(node_w, ke, ce, rail_damped, u, v, out, scale)
    for q in range(spr_a.shape[0]):
        a = spr_a[q]
        b = spr_b[q]
        f = scale * (spr_k[q] * (u[a] - u[b]) + spr_c[q] * (v[a] - v[b]))
        out[a] += f
        out[b] -= f
    for q in range(gnd_a.shape[0]):
        a = gnd_a[q]
        out[a] += scale * (gnd_k[q] * u[a] + gnd_c[q] * v[a])


@step_piece
def mass_times(node_w, me, lm_dofs, lm_values, x, out):
    """out = M x of the track (consistent rail mass, lumped sleeper/ballast/subgrade masses)."""
    for k in range(out.shape[0]):
        out[k] = 0.0
    beam_mass_times(node_w, me, x, out)
    for q in range(lm_dofs.shape[0]):
        out[lm_dofs[q]] += lm_values[q] * x[lm_dofs[q]]


@step_piece
def _rail_geometry(x, x_start, element_length, n_nodes, node_w, dofs, values, slopes):
    """Hermite weights of the rail deflection (and slope) at x; returns the first DOF."""
    e, xi = rail_element(x, x_start, element_length, n_nodes)
    hermite(xi, element_length, values, slopes)
    a = np.int64(node_w[e])
    b = np.int64(node_w[e + 1])
    dofs[0] = a
    dofs[1] = a + 1
    dofs[2] = b
    dofs[3] = b + 1
    return a



class VerticalTrack(NamedTuple):
    """The vertical track for the kernel (``track`` bundle).

    Attributes
    ----------
    node_w : ndarray of uint32, shape (n_nodes,)
        Deflection DOF of each rail node (the rotation is the next DOF).
    rail_k, rail_c, rail_m : ndarray, shape (4, 4)
        Stiffness, damping and mass of one rail element (all elements are equal).
    rail_damped : bool
    spr_a, spr_b, spr_k, spr_c
        Two-DOF spring-dampers: end DOFs (uint32), stiffness, damping.
    gnd_a, gnd_k, gnd_c
        Springs to the ground: DOF (uint32), stiffness, damping.
    lm_dofs, lm_values
        Lumped masses (sleepers, blocks): DOF (uint32) and mass.
    x_start, element_length : float
        x of the first rail node and the rail element length, m.
    rows, cols, inv_d
        Banded LDLᵀ factor of S (``banded.BandedFactor``).
    window : int
        Length of the truncated substitutions of the wheel loads, DOFs.
    """

    node_w: np.ndarray
    rail_k: np.ndarray
    rail_c: np.ndarray
    rail_m: np.ndarray
    rail_damped: bool
    spr_a: np.ndarray
    spr_b: np.ndarray
    spr_k: np.ndarray
    spr_c: np.ndarray
    gnd_a: np.ndarray
    gnd_k: np.ndarray
    gnd_c: np.ndarray
    lm_dofs: np.ndarray
    lm_values: np.ndarray
    x_start: float
    element_length: float
    rows: np.ndarray
    cols: np.ndarray
    inv_d: np.ndarray
    window: int


class VerticalVehicleSolve(NamedTuple):
    """The vehicle's S_v factor (rows, cols, inv_d) and the CSC columns of S_v⁻¹ at the wheel DOFs."""

    rows: np.ndarray
    cols: np.ndarray
    inv_d: np.ndarray
    g_ptr: np.ndarray
    g_idx: np.ndarray
    g_val: np.ndarray


class VerticalWheels(NamedTuple):
    """The wheels (or prescribed loads) for the kernel (``wheels`` bundle), arrays over wheels j.

    Attributes
    ----------
    dof, x0, static_load, delta0, hertz_g, prescribed : shape (n_w,)
        Vehicle DOF of each wheel, x at t = 0 (m), static load P (N), static compression (m),
        Hertz constant G, 1 for a prescribed load (no contact law).
    irregularity, slope, rate : shape (n_steps + 1, n_w)
        Irregularity under each wheel (m) and (energy only) its slope and growth rate; for a
        prescribed load ``irregularity`` holds its force (N).
    compliance : shape (n_w, n_w)
        W = βΔt²(1 − α_f)·S_v⁻¹ on the wheel DOFs.
    band : int
        |i − j| beyond which wheels do not interact within a step.
    """

    dof: np.ndarray
    x0: np.ndarray
    static_load: np.ndarray
    delta0: np.ndarray
    hertz_g: np.ndarray
    prescribed: np.ndarray
    irregularity: np.ndarray
    slope: np.ndarray
    rate: np.ndarray
    compliance: np.ndarray
    band: int


class _Work(NamedTuple):
    """Work arrays of one chunk of steps."""

    up: np.ndarray
    vp: np.ndarray
    ub: np.ndarray  # generalised schemes: the blend (1 − α_f) ũ + α_f u_n of the one force pass
    vb: np.ndarray  # and (1 − α_f) ṽ + α_f v_n
    rhs: np.ndarray
    y: np.ndarray
    yv: np.ndarray  # the vehicle's L̃⁻¹ R_v
    uvp: np.ndarray
    vvp: np.ndarray
    rhs_v: np.ndarray
    av_new: np.ndarray
    z: np.ndarray  # (n_w, window): L̃⁻¹ b_j
    zd: np.ndarray  # D⁻¹ z
    zstart: np.ndarray
    zlen: np.ndarray
    dofs: np.ndarray  # (n_w, 4) rail DOFs under each wheel
    vals: np.ndarray  # their Hermite weights
    slps: np.ndarray  # and slopes
    d0: np.ndarray  # compression without the new forces
    influence: np.ndarray  # A = βΔt²(1 − α_f) H + W
    jac: np.ndarray
    g: np.ndarray
    work_t: np.ndarray
    work_v: np.ndarray
    counter: np.ndarray
    zero_element: np.ndarray  # (4, 4) zeros: a rail element without stiffness or damping (energy terms)
    zero_springs: np.ndarray  # (n_springs,) zeros
    zero_ground: np.ndarray  # (n_grounded,) zeros
    unit: np.ndarray  # (n_w, 4, window): L̃⁻¹ e_q of the four rail DOFs of each wheel's element
    unit_start: np.ndarray  # (n_w,): the element's first DOF those responses are for (−1: none yet)
    one: np.ndarray  # (1,) the weight of a unit load
    fresh: np.ndarray  # (1,) 1 until the chunk's first step has run (the windows of step n are not known)
    predicted: np.ndarray  # (1,) 1 when up, vp, ub, vb, rhs already hold the next step's predictor rows


@njit(cache=True)
def allocate(track, wheels, nt, nv):
    """The work arrays of a chunk of steps."""
    nw = wheels.dof.shape[0]
    win = track.window
    return _Work(np.empty(nt), np.empty(nt), np.empty(nt), np.empty(nt), np.empty(nt), np.empty(nt), np.empty(nv), np.empty(nv), np.empty(nv),
                 np.empty(nv), np.empty(nv), np.zeros((nw, win)), np.zeros((nw, win)), np.zeros(nw, dtype=np.int64),
                 np.zeros(nw, dtype=np.int64), np.empty((nw, 4), dtype=np.int64), np.empty((nw, 4)),
                 np.empty((nw, 4)), np.empty(nw), np.zeros((nw, nw)), np.zeros((nw, nw)), np.empty(nw),
                 np.empty(nt), np.empty(nv), np.zeros(1, dtype=np.int64), np.zeros((4, 4)),
                 np.zeros(track.spr_k.shape[0]), np.zeros(track.gnd_k.shape[0]), np.zeros((nw, 4, win)),
                 np.full(nw, -1, dtype=np.int64), np.ones(1), np.ones(1, dtype=np.int64), np.zeros(1, dtype=np.int64))


@step_piece
def _predict_row(k, u, v, a, scheme, state, w):
    """Row k of the track's predictors from u_n, v_n, a_n of that row (``u``, ``v``, ``a``).

    Newmark: ũ, ṽ, and rhs starts at 0 (the force pass adds −(K ũ + C ṽ)). Generalised schemes:
    the history term α_f e_n = α_f(F_n − C v_n − K u_n) of the right-hand side is folded into
    the one force pass, (1 − α_f)(K ũ + C ṽ) + α_f(K u_n + C v_n) = K ū + C v̄ with
    ū = (1 − α_f) ũ + α_f u_n, v̄ = (1 − α_f) ṽ + α_f v_n (α_f F_n is added in the windows,
    :func:`_previous_loads`), and rhs starts at −α_m M a_n. No e_n recursion and no extra mass
    pass for HHT-α.
    """
    upk = u + scheme.dt * v + scheme.c1 * a
    vpk = v + scheme.c2 * a
    w.up[k] = upk
    w.vp[k] = vpk
    if scheme.generalised:
        w.ub[k] = scheme.oaf * upk + scheme.alpha_f * u
        w.vb[k] = scheme.oaf * vpk + scheme.alpha_f * v
    if scheme.alpha_m != 0.0:
        w.rhs[k] = -scheme.alpha_m * state.mat[k]
    else:  # HHT-α too: M a_n is not read (0·(M a_n) added nothing but a signed zero)
        w.rhs[k] = 0.0


@step_piece
def _predict_track(scheme, state, w):
    """Track predictors ũ, ṽ, what the one force pass multiplies and rhs's start (one pass over the
    DOFs, :func:`_predict_row`), unless the previous step's :func:`_finish_track` made them."""
    if w.predicted[0] == 0:
        u = state.ut
        v = state.vt
        a = state.at
        for k in range(u.shape[0]):
            _predict_row(k, u[k], v[k], a[k], scheme, state, w)
    w.predicted[0] = 0


@step_piece
def _finish_track(scheme, state, w, predict):
    """The track's correctors u = ũ + βΔt² a, v = ṽ + γΔt a and, if ``predict``, the next step's
    predictor rows from the values just formed (:func:`_predict_row`): one pass instead of two."""
    bdt2 = scheme.bdt2
    gdt = scheme.gdt
    at = state.at
    ut = state.ut
    vt = state.vt
    if predict:
        for k in range(ut.shape[0]):
            ak = at[k]
            uk = w.up[k] + bdt2 * ak
            vk = w.vp[k] + gdt * ak
            ut[k] = uk
            vt[k] = vk
            _predict_row(k, uk, vk, ak, scheme, state, w)
        w.predicted[0] = 1
    else:
        correct(scheme, w.up, w.vp, at, ut, vt)


@step_piece
def _predict(scheme, track, vehicle, vsolve, state, w):
    """Predictors, right-hand sides and the solves without the new contact forces (steps 1–3)."""
    _predict_track(scheme, state, w)
    if scheme.generalised:
        internal_forces(track.node_w, track.rail_k, track.rail_c, track.rail_damped, track.spr_a, track.spr_b,
                        track.spr_k, track.spr_c, track.gnd_a, track.gnd_k, track.gnd_c, w.ub, w.vb, w.rhs, -1.0)
    else:
        internal_forces(track.node_w, track.rail_k, track.rail_c, track.rail_damped, track.spr_a, track.spr_b,
                        track.spr_k, track.spr_c, track.gnd_a, track.gnd_k, track.gnd_c, w.up, w.vp, w.rhs,
                        -scheme.oaf)
    predict_vehicle(scheme, vehicle, state, w.uvp, w.vvp, w.rhs_v)
    forward(track.rows, w.rhs, w.y, w.counter)
    forward(vsolve.rows, w.rhs_v, w.yv, w.counter)
    backward(vsolve.cols, vsolve.inv_d, w.yv, w.av_new, w.counter)


@step_piece
def _window(j, x, track, w):
    """Wheel j's rail weights at x and its window z_j = (L̃⁻¹ b_j)[start:], zd_j = D⁻¹ z_j.

    b_j = Σ_q h_q e_{d_q} over the four DOFs d_q of the rail element under the wheel, so z_j is
    the same combination of the four unit responses L̃⁻¹ e_{d_q} (truncated at the same length:
    the truncated substitution is exact up to its end). They are substituted once when the wheel
    enters an element — it stays on one for ~40 steps — and kept in ``w.unit``; a step then costs
    one vectorised pass over the window instead of a truncated substitution. Sets ``w.zstart[j]``,
    ``w.zlen[j]``, ``w.dofs[j]``, ``w.vals[j]``, ``w.slps[j]``.
    """
    nt = w.up.shape[0]
    win = track.window
    start = _rail_geometry(x, track.x_start, track.element_length, track.node_w.shape[0], track.node_w,
                           w.dofs[j], w.vals[j], w.slps[j])
    m = win if start + win <= nt else nt - start
    unit = w.unit[j]
    if w.unit_start[j] != start:
        for q in range(4):
            forward_window_any(track.rows, start, w.dofs[j, q:q + 1], w.one, unit[q])
        w.unit_start[j] = start
    w.zstart[j] = start
    w.zlen[j] = m
    h0 = w.vals[j, 0]
    h1 = w.vals[j, 1]
    h2 = w.vals[j, 2]
    h3 = w.vals[j, 3]
    _combine(unit[0], unit[1], unit[2], unit[3], h0, h1, h2, h3, track.inv_d, start, m, w.z[j], w.zd[j])
    return start


@step_piece
def _combine(u0, u1, u2, u3, h0, h1, h2, h3, inv_d, start, m, z, zd):
    """z = h0 u0 + h1 u1 + h2 u2 + h3 u3 and zd = D⁻¹ z over the first m entries (vectorises)."""
    for k in range(m):
        zk = ((h0 * u0[k] + h1 * u1[k]) + (h2 * u2[k] + h3 * u3[k]))
        z[k] = zk
        zd[k] = zk * inv_d[start + k]


@step_piece
def _previous_loads(n, scheme, speed, track, wheels, state, w):
    """Generalised schemes: y += −α_f Σ_j f_j(n) z_j(n), the contact part of α_f F_n in L̃⁻¹ R.

    The windows of step n are the previous step's (``w.z``); at a chunk's first step they are
    rebuilt at the wheels' positions of step n.
    """
    nw = wheels.dof.shape[0]
    if w.fresh[0] != 0:
        t = n * scheme.dt
        for j in range(nw):
            _window(j, wheels.x0[j] + speed * t, track, w)
    af = scheme.alpha_f
    for j in range(nw):
        add_window(w.y, 0, w.zstart[j], w.zlen[j], w.z[j], -af * state.force[j])


@step_piece
def _contact_influence(n, scheme, speed, track, wheels, w, stats):
    """Each wheel's rail window z_j, compression δ*_j without the new forces, and A (step 4)."""
    nw = wheels.dof.shape[0]
    wb = wheels.band
    bdt2 = scheme.bdt2
    t1 = (n + 1) * scheme.dt
    for j in range(nw):
        start = _window(j, wheels.x0[j] + speed * t1, track, w)
        s = dot(w.zd[j], 0, w.y, start, w.zlen[j])
        r = 0.0
        for q in range(4):
            r += w.vals[j, q] * w.up[w.dofs[j, q]]
        r += bdt2 * s
        if wheels.prescribed[j] == 0:
            wd = wheels.dof[j]
            w.d0[j] = wheels.delta0[j] + r + wheels.irregularity[n + 1, j] - (w.uvp[wd] + bdt2 * w.av_new[wd])
        else:
            w.d0[j] = 0.0
        if not np.isfinite(w.d0[j]):
            stats[2] = n + 1
            stats[3] = j
            return NON_FINITE
    a = w.influence
    for i in range(nw):
        hi = i + wb if i + wb < nw - 1 else nw - 1
        for j in range(i, hi + 1):
            h = window_dot(w.z[i], w.zstart[i], w.zlen[i], w.zd[j], w.zstart[j], w.zlen[j])
            a[i, j] = bdt2 * scheme.oaf * h + wheels.compliance[i, j]
            a[j, i] = a[i, j]
    return OK


@step_piece
def _hertz_residual(n, wheels, force, w):
    """Residual g = f − p(δ) and Jacobian J = I + p′ A of the Hertz forces (banded by wheels.band)."""
    nw = force.shape[0]
    wb = wheels.band
    a = w.influence
    for i in range(nw):
        lo = i - wb if i - wb > 0 else 0
        hi = i + wb if i + wb < nw - 1 else nw - 1
        if wheels.prescribed[i] != 0:
            w.g[i] = force[i] - wheels.irregularity[n + 1, i]
            for j in range(lo, hi + 1):
                w.jac[i, j] = 0.0
            w.jac[i, i] = 1.0
            continue
        dl = w.d0[i]
        for j in range(lo, hi + 1):
            dl -= a[i, j] * force[j]
        p, sl = hertz_force_and_slope(dl, wheels.hertz_g[i])
        w.g[i] = force[i] - p
        for j in range(lo, hi + 1):
            w.jac[i, j] = sl * a[i, j]
        w.jac[i, i] += 1.0


@step_piece
def _newton_update(wheels, force, w):
    """Solve J Δf = −g (banded, no pivoting: the leading minors of I + D A are positive); f += Δf.

    Returns the largest |Δf|/P and its wheel.
    """
    nw = force.shape[0]
    wb = wheels.band
    jac = w.jac
    g = w.g
    for k in range(nw):
        hi = k + wb if k + wb < nw - 1 else nw - 1
        piv = jac[k, k]
        for i in range(k + 1, hi + 1):
            fac = jac[i, k] / piv
            if fac != 0.0:
                for j in range(k, hi + 1):
                    jac[i, j] -= fac * jac[k, j]
                g[i] -= fac * g[k]
    step_max = 0.0
    worst = 0
    for k in range(nw - 1, -1, -1):
        hi = k + wb if k + wb < nw - 1 else nw - 1
        s = -g[k]
        for j in range(k + 1, hi + 1):
            s -= jac[k, j] * g[j]
        g[k] = s / jac[k, k]
        force[k] += g[k]
        step_max, worst = keep_largest(step_max, worst, g[k], wheels.static_load[k], k)
    return step_max, worst


@step_piece
def _newton(n, controls, wheels, force, w, stats):
    """Newton on the Hertz forces of step n + 1 to ``controls.tolerance``·P (step 5)."""
    it = 0
    worst = 0
    while it < controls.max_iterations:
        it += 1
        _hertz_residual(n, wheels, force, w)
        step_max, worst = _newton_update(wheels, force, w)
        stop, status = newton_verdict(n + 1, it, step_max, worst, controls, force, wheels.static_load, stats)
        if stop:
            return status
    return newton_failed(n + 1, it, worst, stats)


@step_piece
def _correct(scheme, track, vehicle, vsolve, wheels, state, w):
    """The contact forces' part of the solves, the backward substitution and the updates (step 6)."""
    oaf = scheme.oaf
    for j in range(wheels.dof.shape[0]):
        add_window(w.y, 0, w.zstart[j], w.zlen[j], w.z[j], -oaf * state.force[j])
    backward(track.cols, track.inv_d, w.y, state.at, w.counter)
    # α_m ≠ 0: the next predictor rows need M a_{n+1}, which the mass pass below forms
    _finish_track(scheme, state, w, scheme.alpha_m == 0.0)
    for j in range(wheels.dof.shape[0]):
        if wheels.prescribed[j] == 0:
            fj = oaf * state.force[j]
            for q in range(vsolve.g_ptr[j], vsolve.g_ptr[j + 1]):
                w.av_new[vsolve.g_idx[q]] += fj * vsolve.g_val[q]
    if scheme.alpha_m != 0.0:
        mass_times(track.node_w, track.rail_m, track.lm_dofs, track.lm_values, state.at, state.mat)
    finish_vehicle(scheme, vehicle, state, w.uvp, w.vvp, w.av_new, w.work_v)


@step_piece
def _energy_rates(scheme, speed, n, track, vehicle, wheels, state, w, out):
    """Dissipation vᵀCv and the contact power at step n + 1, integrated in ``energy_state``."""
    nt = state.ut.shape[0]
    for k in range(nt):
        w.work_t[k] = 0.0
    internal_forces(track.node_w, w.zero_element, track.rail_c, track.rail_damped, track.spr_a,
                    track.spr_b, w.zero_springs, track.spr_c, track.gnd_a, w.zero_ground,
                    track.gnd_c, state.vt, state.vt, w.work_t, 1.0)
    dis = dot(state.vt, 0, w.work_t, 0, nt) + quadratic(vehicle.c_ptr, vehicle.c_idx, vehicle.c_val, state.vv)
    power = 0.0
    for j in range(wheels.dof.shape[0]):
        if wheels.prescribed[j] == 0:
            slope = wheels.slope[n + 1, j]
            for q in range(4):
                slope += w.slps[j, q] * state.ut[w.dofs[j, q]]
            power += state.force[j] * (speed * slope + wheels.rate[n + 1, j])
        else:
            rate = 0.0
            for q in range(4):
                rate += w.vals[j, q] * state.vt[w.dofs[j, q]]
            power -= state.force[j] * rate
    accumulate_energy(out.energy_state, scheme.dt, dis, power, 0.0)


@step_piece
def _record_energy(row, track, vehicle, wheels, state, w, out):
    """Kinetic, strain (with the vehicle's preloads) and Hertz energy into output row ``row``."""
    nt = state.ut.shape[0]
    mass_times(track.node_w, track.rail_m, track.lm_dofs, track.lm_values, state.vt, w.work_t)
    kinetic = 0.5 * dot(state.vt, 0, w.work_t, 0, nt)
    for k in range(nt):
        w.work_t[k] = 0.0
    internal_forces(track.node_w, track.rail_k, w.zero_element, False, track.spr_a, track.spr_b,
                    track.spr_k, w.zero_springs, track.gnd_a, track.gnd_k, w.zero_ground,
                    state.ut, state.ut, w.work_t, 1.0)
    strain = 0.5 * dot(state.ut, 0, w.work_t, 0, nt)
    hertz = 0.0
    for j in range(wheels.dof.shape[0]):
        if wheels.prescribed[j] == 0:
            dl = w.d0[j]
            for i in range(wheels.dof.shape[0]):
                dl -= w.influence[j, i] * state.force[i]
            hertz += hertz_potential(dl, wheels.hertz_g[j])
    store_energy(row, out, vehicle, state, kinetic, strain, hertz)


@step_piece
def step(n, scheme, controls, track, vehicle, vsolve, wheels, state, w, stats):
    """Advance the coupled vertical system from step n to n + 1; returns the status code.

    Bundles: ``Scheme``, ``Controls``, :class:`VerticalTrack`, ``VehicleMatrices``,
    :class:`VerticalVehicleSolve`, :class:`VerticalWheels`, ``State`` (``force`` shape (n_w,);
    updated in place), the work arrays of :func:`allocate`. ``loop.integrate`` checks the
    displacements and records.
    """
    _predict(scheme, track, vehicle, vsolve, state, w)
    if scheme.generalised:
        _previous_loads(n, scheme, controls.speed, track, wheels, state, w)
    w.fresh[0] = 0
    status = _contact_influence(n, scheme, controls.speed, track, wheels, w, stats)
    if status == OK:
        status = _newton(n, controls, wheels, state.force, w, stats)
    if status == OK:
        _correct(scheme, track, vehicle, vsolve, wheels, state, w)
    return status


@step_piece
def record_forces(row, energy, track, vehicle, wheels, state, w, out):
    """Output row ``row``: the forces (``out.force`` (n_out, n_w, 1)) and the energies.

    ``out.energy`` (n_out, 6): kinetic, strain (suspension preloads included), Hertz, dissipated,
    gravity work, contact work (J) since t = 0; ``out.energy_state`` (4,): dissipated and contact
    work so far, the last vᵀCv and contact power.
    """
    for j in range(wheels.dof.shape[0]):
        out.force[row, j, 0] = state.force[j]
    if energy:
        _record_energy(row, track, vehicle, wheels, state, w, out)


energy_rates = _energy_rates
