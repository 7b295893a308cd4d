"""The compiled time loop of the 3D model: generalised-α with an exact implicit wheel–rail coupling.

The integrator is the vertical model's (``newmark.py``): acceleration form, the track and the
vehicle linear with constant matrices, coupled only through the contact forces. What changes is
the contact: each wheel j has four force unknowns F_j = (N, Fx, H, Mz) — normal force, longitudinal
creep force on the wheel, lateral force of the wheel on its rail, spin creep moment — and five
kinematic quantities o_j = (δ_lin, Δy, ξx, ξy, ξsp) that are linear in the state
(``docs/model.md`` §13, ``model/wheel_rail_geometry.py``).

Within a step every state quantity at t_{n+1} is the prediction without the new contact forces
plus an exactly known linear response to them (the subsystems are linear): on the vehicle side
βΔt²(1 − α_f)·S_v⁻¹ and γΔt(1 − α_f)·S_v⁻¹ restricted to the wheelset DOFs, on the track side the
influence H = z_iᵀD⁻¹z_k of the loads' truncated substitutions z = L̃⁻¹b in each of the three
systems (S_vert, S_lat, A). The contact forces of step n+1 are then the root of

    F = Φ(o* + D·F)

(Φ: Hertz with the contact constraint, Kalker creep with coefficients that follow the normal
force, optional saturation; ``model.creep.wheel_forces``), solved by Newton with, as Jacobian,
I − Φ′·D restricted to each wheelset's own 8 unknowns: the coupling between different wheelsets
within one step is ≤ 1e-6 of the self terms (through the rail S ≈ M; through the suspension
βΔt²k/m ≈ 1e-5), so the iteration converges as fast as full Newton, while the residual is always
evaluated with the complete D. The creep forces are therefore implicit in both the wheelset and
the rail velocities — an explicit creep coupling would be unstable on the light rail head (its
creep damping f22/V over its ≈ 5 kg within-step mass exceeds 2/Δt below ≈ 400 km/h).
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np
from numba import njit

from tbtss_core.dynamics.banded import backward_rows_any, forward_any, forward_window_any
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
from tbtss_core.dynamics.scheme import carry_balance, correct, history_rhs, predict
from tbtss_core.model.creep import wheel_forces

SQRT_HALF = 0.7071067811865476


@step_piece
def internal_forces_3d(beam_dof0, beam_k, beam_c, tors_dof, tors_k, tors_c, damped, s1_i, s1_k, s1_c,
                       s2_a, s2_b, s2_ca, s2_cb, s2_k, s2_c, s4_i, s4_coef, s4_k, s4_c, u, v, out, scale):
    """out += scale·(K u + C v) of the whole 3D track (:func:`internal_forces_part` over every element)."""
    internal_forces_part(beam_dof0, beam_k, beam_c, tors_dof, tors_k, tors_c, damped, s1_i, s1_k, s1_c, s2_a, s2_b,
                         s2_ca, s2_cb, s2_k, s2_c, s4_i, s4_coef, s4_k, s4_c, u, v, out, scale,
                         0, beam_dof0.shape[1] - 1, 0, s1_i.shape[0], 0, s2_a.shape[0], 0, s4_i.shape[0])


@step_piece
def internal_forces_part(beam_dof0, beam_k, beam_c, tors_dof, tors_k, tors_c, damped, s1_i, s1_k, s1_c,
                         s2_a, s2_b, s2_ca, s2_cb, s2_k, s2_c, s4_i, s4_coef, s4_k, s4_c, u, v, out, scale,
                         e0, e1, q1a, q1b, q2a, q2b, q4a, q4b):
    """out += scale·(K u + C v) of the rail elements e0 ≤ e < e1 and the springs q1a ≤ q < q1b (one DOF),
    q2a ≤ q < q2b (two), q4a ≤ q < q4b (three or four), element by element.

    Parameters
    ----------
    beam_dof0 : ndarray of uint32, shape (n_groups, n_nodes)
        First DOF of the (deflection, slope) pair of each rail node in each bending group.
    beam_k, beam_c : ndarray, shape (n_groups, 4, 4)
    tors_dof : ndarray of uint32, shape (n_tgroups, n_nodes)
        Roll DOF of each rail node in each torsion group.
    tors_k, tors_c : ndarray, shape (n_tgroups, 2, 2)
    damped : bool
        Rail (Rayleigh) damping present.
    s1_i, s1_k, s1_c
        Springs to the ground on one DOF: index, stiffness and damping (coefficient folded in).
    s2_a, s2_b, s2_ca, s2_cb, s2_k, s2_c
        Springs on two DOFs: elongation ca·u[a] + cb·u[b].
    s4_i, s4_coef, s4_k, s4_c : shapes (n, 4), (n, 4), (n,), (n,)
        Springs on three or four DOFs: elongation Σ coef[m]·u[i[m]] (unused entries zero).
    u, v, out : ndarray, shape (n_dof,)
    scale : float
    e0, e1, q1a, q1b, q2a, q2b, q4a, q4b : int
        The elements and springs to apply (the track window, or all of them).
    """
    for g in range(beam_dof0.shape[0]):
        beam_forces(beam_dof0[g, e0:e1 + 1], beam_k[g], beam_c[g], damped, u, v, out, scale)
    for g in range(tors_dof.shape[0]):
        kt = tors_k[g, 0, 0]
        ct = tors_c[g, 0, 0]
        for e in range(e0, e1):
            a = tors_dof[g, e]
            b = tors_dof[g, e + 1]
            f = kt * (u[a] - u[b])
            if damped:
                f += ct * (v[a] - v[b])
            out[a] += scale * f
            out[b] -= scale * f
    for q in range(q1a, q1b):
        i0 = s1_i[q]
        out[i0] += scale * (s1_k[q] * u[i0] + s1_c[q] * v[i0])
    for q in range(q2a, q2b):
        i0 = s2_a[q]
        i1 = s2_b[q]
        c0 = s2_ca[q]
        c1 = s2_cb[q]
        f = scale * (s2_k[q] * (c0 * u[i0] + c1 * u[i1]) + s2_c[q] * (c0 * v[i0] + c1 * v[i1]))
        out[i0] += f * c0
        out[i1] += f * c1
    for q in range(q4a, q4b):
        i0 = s4_i[q, 0]
        i1 = s4_i[q, 1]
        i2 = s4_i[q, 2]
        i3 = s4_i[q, 3]
        c0 = s4_coef[q, 0]
        c1 = s4_coef[q, 1]
        c2 = s4_coef[q, 2]
        c3 = s4_coef[q, 3]
        e = c0 * u[i0] + c1 * u[i1] + c2 * u[i2] + c3 * u[i3]
        r = c0 * v[i0] + c1 * v[i1] + c2 * v[i2] + c3 * v[i3]
        f = scale * (s4_k[q] * e + s4_c[q] * r)
        out[i0] += f * c0
        out[i1] += f * c1
        out[i2] += f * c2
        out[i3] += f * c3


@step_piece
def mass_times_3d(beam_dof0, beam_m, tors_dof, tors_m, lm_dofs, lm_values, x, out):
    """out = M x of the 3D track (consistent rail masses, lumped sleepers and blocks)."""
    for k in range(out.shape[0]):
        out[k] = 0.0
    _mass_times_part(beam_dof0, beam_m, tors_dof, tors_m, lm_dofs, lm_values, x, out, 0, beam_dof0.shape[1] - 1, 0,
                     lm_dofs.shape[0])


@step_piece
def _mass_times_part(beam_dof0, beam_m, tors_dof, tors_m, lm_dofs, lm_values, x, out, e0, e1, l0, l1):
    """out += M x of the rail elements e0 ≤ e < e1 and the lumped masses l0 ≤ q < l1."""
    for g in range(beam_dof0.shape[0]):
        beam_mass_times(beam_dof0[g, e0:e1 + 1], beam_m[g], x, out)
    for g in range(tors_dof.shape[0]):
        m0 = tors_m[g, 0, 0]
        m1 = tors_m[g, 0, 1]
        for e in range(e0, e1):
            a = tors_dof[g, e]
            b = tors_dof[g, e + 1]
            out[a] += m0 * x[a] + m1 * x[b]
            out[b] += m1 * x[a] + m0 * x[b]
    for q in range(l0, l1):
        out[lm_dofs[q]] += lm_values[q] * x[lm_dofs[q]]


@step_piece
def active_bays(x_rear, x_front, x_start, bay_length, n_bays):
    """The sleeper bays [lo, hi) that hold the track from x_rear to x_front (clipped to the track)."""
    lo = int(np.floor((x_rear - x_start) / bay_length))
    hi = int(np.floor((x_front - x_start) / bay_length)) + 1
    lo = min(max(lo, 0), n_bays)
    hi = min(max(hi, lo), n_bays)
    return lo, hi


@step_piece
def _bays_at(step, dt, speed, track, wheels):
    """The track window's bays [lo, hi) at t = step·Δt (every bay without the window).

    It holds the track from ``window_behind`` behind the last wheelset to ``window_ahead`` ahead of
    the first, and ``record_margin`` on either side of every recorded track point
    (``track.record_xs``) from the time the first wheelset is within ``window_reach`` of it until
    the run ends: the records see the rail waves that run ahead of the train over the whole reach,
    and the track's slowly decaying lateral ringing behind it (docs/model.md §13.9).
    """
    n_bays = track.bay_rows.shape[1] - 1
    if not track.window:
        return 0, n_bays
    x0 = wheels.ws_x0
    rear = x0[0]
    front = x0[0]
    for k in range(1, x0.shape[0]):
        rear = min(rear, x0[k])
        front = max(front, x0[k])
    shift = speed * step * dt
    rear += shift - track.window_behind
    if track.record_xs.shape[0] > 0:
        rear = min(rear, track.record_xs[0] - track.record_margin)
    front += shift
    cover = front + track.window_ahead
    for q in range(track.record_xs.shape[0]):
        x_record = track.record_xs[q]
        if x_record - front <= track.window_reach:
            cover = max(cover, x_record + track.record_margin)
    return active_bays(rear, cover, track.x_start, track.bay_length, n_bays)


#: Bays over which the factor of the window's matrix differs from the whole track's beyond its rear's
#: absorbing layer (measured: rows beyond ≈ 5 bays from a fixed end agree to 1e-15, Newmark and
#: HHT-α, every system).
BOUNDARY_BAYS = 8


@step_piece
def _layer_eta(track, b, lo, hi):
    """Mass-proportional damping η (1/s) of bay b in the window [lo, hi)'s absorbing layers.

    η grows quadratically to ``track.layer_eta`` over the ``track.layer_bays`` outermost bays of
    each end of the window (none at an end of the track itself, which has its own layer).
    """
    n_layer = track.layer_bays
    eta = 0.0
    if n_layer <= 0:
        return eta
    if lo > 0 and b < lo + n_layer:
        xi = (lo + n_layer - b - 0.5) / n_layer
        eta += track.layer_eta * xi * xi
    if hi < track.bay_rows.shape[1] - 1 and b >= hi - n_layer:
        xi = (b - (hi - n_layer) + 0.5) / n_layer
        eta += track.layer_eta * xi * xi
    return eta


@step_piece
def _refactor(srows, wrows, winv, mdiag, cdiag, a, e, fresh, track, s, b0, lo, hi):
    """Rows [a, e) of ``wrows``/``winv`` ← the LDLᵀ factor of the window's matrix.

    The window's matrix is S with the rows before ``a`` removed when ``fresh`` (its rear is held at
    rest: a fixed end, whose factor differs from the whole track's only in a boundary layer of a few
    bays) and ``cdiag``·η·M_ii added on the diagonal of its absorbing layers' rows
    (:func:`_layer_eta`, cdiag = (1 − α_f)γΔt); without ``fresh`` the rows before ``a`` are taken as
    they are (the factor continued). ``srows[i, d] = S[i, i − d]``, ``mdiag`` the system's diag(M);
    row a is in bay b0.
    """
    w = wrows.shape[1] - 1
    off = track.bay_rows[s]
    b = b0
    for i in range(a, e):
        while off[b + 1] <= i:
            b += 1
        first = i - w if i - w > 0 else 0
        if fresh and first < a:
            first = a
        for d in range(w, 0, -1):  # columns j = i − d in ascending order
            j = i - d
            if j < first:
                wrows[i, d] = 0.0
                continue
            t = srows[i, d]
            for k in range(first, j):
                t -= wrows[i, i - k] * wrows[j, j - k] / winv[k]
            wrows[i, d] = t * winv[j]
        t = srows[i, 0] + cdiag * _layer_eta(track, b, lo, hi) * mdiag[i]
        for k in range(first, i):
            t -= wrows[i, i - k] * wrows[i, i - k] / winv[k]
        winv[i] = 1.0 / t


@step_piece
def _restore(rows, inv_d, wrows, winv, a, e):
    """Rows [a, e) of the window's factor ← the whole track's."""
    for i in range(a, e):
        for d in range(rows.shape[1]):
            wrows[i, d] = rows[i, d]
        winv[i] = inv_d[i]


@step_piece
def _refactor_system(track, s, srows, rows, inv_d, wrows, winv, cdiag, lo_old, hi_old, lo, hi):
    """:func:`_move_ends` for system s."""
    br = track.bay_rows[s]
    n_bays = br.shape[0] - 1
    span = track.layer_bays + BOUNDARY_BAYS
    mdiag = track.mass_diag[track.offsets[s]:track.offsets[s + 1]]
    _restore(rows, inv_d, wrows, winv, br[lo_old], br[min(lo_old + span, n_bays)])
    _restore(rows, inv_d, wrows, winv, br[max(hi_old - track.layer_bays, 0)], br[hi_old])
    if lo > 0:
        _refactor(srows, wrows, winv, mdiag, cdiag, br[lo], br[min(lo + span, hi)], True, track, s, lo, lo, hi)
    if hi < n_bays and track.layer_bays > 0:
        b0 = max(hi - track.layer_bays, lo)
        _refactor(srows, wrows, winv, mdiag, cdiag, br[b0], br[hi], False, track, s, b0, lo, hi)


@step_piece
def _move_ends(scheme, track, lo, hi):
    """Re-factorise the window's ends (the rear's fixed end, both absorbing layers) when the window moved."""
    lo_old, hi_old = track.ends[0], track.ends[1]
    if lo_old == lo and hi_old == hi:
        return
    cdiag = scheme.oaf * scheme.gdt
    _refactor_system(track, 0, track.srows0, track.rows0, track.inv0, track.wrows0, track.winv0, cdiag, lo_old, hi_old,
                     lo, hi)
    _refactor_system(track, 1, track.srows1, track.rows1, track.inv1, track.wrows1, track.winv1, cdiag, lo_old, hi_old,
                     lo, hi)
    _refactor_system(track, 2, track.srows2, track.rows2, track.inv2, track.wrows2, track.winv2, cdiag, lo_old, hi_old,
                     lo, hi)
    track.ends[0] = lo
    track.ends[1] = hi


@step_piece
def _layer_forces(scheme, track, lo, hi, vp, rhs):
    """rhs −= (1 − α_f)·η·M_ii·ṽ_i on the rows of the window's absorbing layers."""
    n_layer = track.layer_bays
    if n_layer <= 0:
        return
    n_bays = track.bay_rows.shape[1] - 1
    for b in range(lo, hi):
        if b >= lo + n_layer and b < hi - n_layer:
            continue
        c = scheme.oaf * _layer_eta(track, b, lo, hi)
        if c == 0.0 or b >= n_bays:
            continue
        for s in range(3):
            a, e = _rows_of(track, s, b, b + 1)
            for i in range(a, e):
                rhs[i] -= c * track.mass_diag[i] * vp[i]


@step_piece
def _rows_of(track, s, lo, hi):
    """Rows [a, b) of system s in the combined track vector for the bays [lo, hi)."""
    off = track.offsets[s]
    return off + track.bay_rows[s, lo], off + track.bay_rows[s, hi]


@step_piece
def _parts(track, lo, hi):
    """Rail elements and springs that touch a DOF of the bays [lo, hi): (e0, e1, q1a, q1b, q2a, q2b, q4a, q4b)."""
    ne = track.elements_per_bay
    n_elements = track.beam_dof0.shape[1] - 1
    e0 = lo * ne - 1 if lo > 0 else 0
    e1 = hi * ne if hi * ne < n_elements else n_elements
    first = lo - track.spring_reach if lo > track.spring_reach else 0
    p1, p2, p4 = track.spring_ptr1, track.spring_ptr2, track.spring_ptr4
    return e0, e1, p1[first], p1[hi], p2[first], p2[hi], p4[first], p4[hi]


@step_piece
def _rest(track, state, lo0, lo):
    """Hold the rows of the bays [lo0, lo) (just left behind by the window) at rest where they are.

    Their velocities and accelerations become zero, their displacements stay: the window's rear end
    is then a fixed end at the wake's last position, and the spring forces across it do not jump (a
    jump of the displacements to zero sends a pulse into the rails that reaches the records tens of
    metres ahead).
    """
    for s in range(3):
        a, b = _rows_of(track, s, lo0, lo)
        for k in range(a, b):
            state.vt[k] = 0.0
            state.at[k] = 0.0


@step_piece
def _shape(xi, le, h, hs, lin, dlin):
    """Hermite values h and slopes hs of (w_a, θ_a, w_b, θ_b); linear lin, dlin for the roll."""
    hermite(xi, le, h, hs)
    lin[0] = 1.0 - xi
    lin[1] = xi
    dlin[0] = -1.0 / le
    dlin[1] = 1.0 / le


@step_piece
def _load_vectors(k, e, sv_w, sl_v, a_w, offsets, h, lin, head, dofs, wts):
    """System-local DOFs and weights of the four rail load vectors of wheelset k on element e.

    Vectors: 0 = S_vert deflection, 1 = S_lat head, 2 = A deflection, 3 = A head. dofs/wts
    shape (n_ws, 4, 6); unused entries have weight 0 and repeat the first DOF.
    """
    a = e
    b = e + 1
    first = sv_w[a] - offsets[0]
    second = sv_w[b] - offsets[0]
    dofs[k, 0, 0] = first
    dofs[k, 0, 1] = first + 1
    dofs[k, 0, 2] = second
    dofs[k, 0, 3] = second + 1
    dofs[k, 0, 4] = first
    dofs[k, 0, 5] = first
    first = a_w[a] - offsets[2]
    second = a_w[b] - offsets[2]
    dofs[k, 2, 0] = first
    dofs[k, 2, 1] = first + 1
    dofs[k, 2, 2] = second
    dofs[k, 2, 3] = second + 1
    dofs[k, 2, 4] = first
    dofs[k, 2, 5] = first
    for m in range(4):
        wts[k, 0, m] = h[m]
        wts[k, 2, m] = h[m]
    wts[k, 0, 4] = 0.0
    wts[k, 0, 5] = 0.0
    wts[k, 2, 4] = 0.0
    wts[k, 2, 5] = 0.0
    first = sl_v[a] - offsets[1]
    second = sl_v[b] - offsets[1]
    dofs[k, 1, 0] = first
    dofs[k, 1, 1] = first + 1
    dofs[k, 1, 2] = second
    dofs[k, 1, 3] = second + 1
    dofs[k, 1, 4] = first + 2
    dofs[k, 1, 5] = second + 2
    first = a_w[a] + 2 - offsets[2]
    second = a_w[b] + 2 - offsets[2]
    dofs[k, 3, 0] = first
    dofs[k, 3, 1] = first + 1
    dofs[k, 3, 2] = second
    dofs[k, 3, 3] = second + 1
    dofs[k, 3, 4] = first + 2
    dofs[k, 3, 5] = second + 2
    for m in range(4):
        wts[k, 1, m] = h[m]
        wts[k, 3, m] = h[m]
    wts[k, 1, 4] = -head * lin[0]
    wts[k, 1, 5] = -head * lin[1]
    wts[k, 3, 4] = -head * lin[0]
    wts[k, 3, 5] = -head * lin[1]


@step_piece
def _apply(dofs, wts, x, off):
    s = 0.0
    for m in range(6):
        w = wts[m]
        if w != 0.0:
            s += w * x[off + dofs[m]]
    return s


@step_piece
def _observe(j, side, b0, r0, kap, t0, lam, speed, zi, yi, uw, vw, rail, o):
    """The five kinematic quantities of wheel j from its wheelset's DOFs and its rail.

    uw, vw: (x, y, z, rx, rz) displacement and velocity of the wheelset; rail = (w_rc, y_rc,
    ẏ_rc) of wheel j and of its partner (6 values: own first). zi, yi: irregularity of wheel j
    and of the partner (2 each).
    """
    z_wc = uw[2] + side * b0 * uw[3]
    y_wc = uw[1] + r0 * uw[3]
    dy = y_wc - rail[1] - yi[0]
    dy_partner = y_wc - rail[4] - yi[1]  # the partner's y_wc equals this one's (same wheelset)
    o[0] = rail[0] + zi[0] - z_wc + side * t0 * dy
    o[1] = dy
    o[2] = (vw[0] - side * b0 * vw[4]) / speed - side * lam / (2.0 * r0) * (dy + dy_partner)
    o[3] = (vw[1] + r0 * vw[3] - rail[2]) / speed - uw[4]
    o[4] = vw[4] / speed - kap / r0 * dy


@step_piece
def _generalised(side, b0, r0, f, q):
    """Add the generalised forces on (x, y, z, rx, rz) of one wheel's F = (N, Fx, H, Mz) to q."""
    q[0] += f[1]
    q[1] -= f[2]
    q[2] += f[0]
    q[3] += side * b0 * f[0] - r0 * f[2]
    q[4] += -side * b0 * f[1] + f[3]


@step_piece
def _lu_factor(a, piv, n):
    """LU with partial pivoting in place (a ← L\\U, unit L below the diagonal; piv the row swaps)."""
    for k in range(n):
        p = k
        big = abs(a[k, k])
        for i in range(k + 1, n):
            if abs(a[i, k]) > big:
                big = abs(a[i, k])
                p = i
        piv[k] = p
        if p != k:
            for j in range(n):
                tmp = a[k, j]
                a[k, j] = a[p, j]
                a[p, j] = tmp
        for i in range(k + 1, n):
            a[i, k] /= a[k, k]
            fac = a[i, k]
            if fac != 0.0:
                for j in range(k + 1, n):
                    a[i, j] -= fac * a[k, j]


@step_piece
def _lu_solve(a, piv, b, n):
    """Solve with the factors of :func:`_lu_factor` (b ← x)."""
    for k in range(n):
        p = piv[k]
        if p != k:
            tmp = b[k]
            b[k] = b[p]
            b[p] = tmp
    for k in range(n):
        s = b[k]
        for j in range(k):
            s -= a[k, j] * b[j]
        b[k] = s
    for k in range(n - 1, -1, -1):
        s = b[k]
        for j in range(k + 1, n):
            s -= a[k, j] * b[j]
        b[k] = s / a[k, k]


class Track3D(NamedTuple):
    """The 3D track for the kernel (``track`` bundle).

    Attributes
    ----------
    beam_dof0, beam_k, beam_c, beam_m, tors_dof, tors_k, tors_c, tors_m
        Rail bending groups and torsion groups (:func:`internal_forces_3d`).
    s1_i, s1_k, s1_c, s2_a, s2_b, s2_ca, s2_cb, s2_k, s2_c, s4_i, s4_coef, s4_k, s4_c
        Springs on one, two and three or four DOFs (``Track3DModel.spring_groups``).
    lm_dofs, lm_values
        Lumped masses.
    sv_w, sl_v, a_w : ndarray of int, shape (n_nodes,)
        First DOF of each rail node in S_vert (w), S_lat (v) and A (w) (combined vector).
    offsets : ndarray of int, shape (4,)
        Start of each system in the combined vector, and its end.
    rows0, inv0, rows1, inv1, rows2, inv2
        Banded LDLᵀ factors (row storage) of each system's S.
    rail_damped : bool
    x_start, element_length, head : float
        x of the first rail node, rail element length, rail head height above the roll axis, m.
    windows : ndarray of int, shape (4,)
        Substitution length of each rail load vector (S_vert w, S_lat head, A w, A head), DOFs.
    window : bool
        Integrate only the track window (:func:`_bays_at`), else the whole track.
    window_ahead, window_behind : float
        The window's reach ahead of the first wheelset and behind the last one, m.
    record_xs : ndarray, shape (n_x,)
        x of the recorded track DOFs, ascending (none: empty), m; the window's rear never passes
        ``record_margin`` behind the first of them.
    window_reach : float
        The window's front reaches ``record_margin`` beyond a recorded track point from the time the
        first wheelset is within this distance of it, m.
    record_margin : float
        Track the window holds on either side of a recorded track point it covers, m.
    bay_length : float
        Sleeper spacing, m (bay b starts at ``x_start + b·bay_length``).
    elements_per_bay : int
    bay_rows : ndarray of int, shape (3, n_bays + 1)
        First system-local row of each bay in each system (the systems are numbered bay by bay).
    spring_ptr1, spring_ptr2, spring_ptr4 : ndarray of int, shape (n_bays + 1,)
        First spring of each group whose rearmost DOF is in bay b or later (springs sorted so).
    spring_reach : int
        Bays a spring spans beyond its rearmost one.
    lm_ptr : ndarray of int, shape (3, n_bays + 1)
        First lumped mass (sorted by DOF) of each system's bay b.
    active_rows : ndarray of int, shape (1,)
        Track rows integrated so far, summed over the steps (the window's work; updated by the loop).
    srows0, srows1, srows2
        Each system's S in row form (``srows[i, d] = S[i, i − d]``, the factor's width).
    wrows0, winv0, wrows1, winv1, wrows2, winv2
        The factors the window's substitutions use: the whole track's with the rows of the window's
        ends re-factorised (:func:`_move_ends`; without the window, the whole track's factors).
    layer_bays : int
        Bays of the absorbing layer at each end of the window (0: none).
    layer_eta : float
        Its mass-proportional damping at the window's very ends, 1/s.
    mass_diag : ndarray, shape (n_dof,)
        diag(M) of the track.
    ends : ndarray of int, shape (2,)
        The window [lo, hi) the ends of ``wrows`` were factorised for (updated by the loop).
    """

    beam_dof0: np.ndarray
    beam_k: np.ndarray
    beam_c: np.ndarray
    beam_m: np.ndarray
    tors_dof: np.ndarray
    tors_k: np.ndarray
    tors_c: np.ndarray
    tors_m: np.ndarray
    s1_i: np.ndarray
    s1_k: np.ndarray
    s1_c: np.ndarray
    s2_a: np.ndarray
    s2_b: np.ndarray
    s2_ca: np.ndarray
    s2_cb: np.ndarray
    s2_k: np.ndarray
    s2_c: np.ndarray
    s4_i: np.ndarray
    s4_coef: np.ndarray
    s4_k: np.ndarray
    s4_c: np.ndarray
    lm_dofs: np.ndarray
    lm_values: np.ndarray
    sv_w: np.ndarray
    sl_v: np.ndarray
    a_w: np.ndarray
    offsets: np.ndarray
    rows0: np.ndarray
    inv0: np.ndarray
    rows1: np.ndarray
    inv1: np.ndarray
    rows2: np.ndarray
    inv2: np.ndarray
    rail_damped: bool
    x_start: float
    element_length: float
    head: float
    windows: np.ndarray
    window: bool
    window_ahead: float
    window_behind: float
    bay_length: float
    elements_per_bay: int
    bay_rows: np.ndarray
    spring_ptr1: np.ndarray
    spring_ptr2: np.ndarray
    spring_ptr4: np.ndarray
    spring_reach: int
    lm_ptr: np.ndarray
    active_rows: np.ndarray
    srows0: np.ndarray
    srows1: np.ndarray
    srows2: np.ndarray
    wrows0: np.ndarray
    winv0: np.ndarray
    wrows1: np.ndarray
    winv1: np.ndarray
    wrows2: np.ndarray
    winv2: np.ndarray
    layer_bays: int
    layer_eta: float
    mass_diag: np.ndarray
    ends: np.ndarray
    record_xs: np.ndarray
    window_reach: float
    record_margin: float


class CarSolve(NamedTuple):
    """S_v⁻¹ per car (``inverse`` (n_cars, m, m), first DOF ``dof0``, m = ``per_car``) and
    ``compliance`` (n_ws, 4, 5, 5): S_v⁻¹ between wheelset i's DOFs and those of its car's four."""

    inverse: np.ndarray
    dof0: np.ndarray
    per_car: int
    compliance: np.ndarray


class Wheels3D(NamedTuple):
    """Wheels and wheelsets for the kernel (wheel 2k: left, 2k + 1: right of wheelset k).

    Attributes
    ----------
    side, b0, r0, kappa, static_load, delta0, hertz_g : ndarray, shape (n_w,)
        ±1, contact half-span (m), rolling radius (m), contact-constraint curvature κ (1/m), static
        load P (N), static Hertz compression (m), Hertz constant G.
    creep : ndarray, shape (n_w, 4)
        Kalker f11, f22, f23, f33 at the static load.
    tan_angle, conicity, friction : float
    saturate : bool
    ws_dof : ndarray of int, shape (n_ws, 5)
        Vehicle DOFs (x, y, z, rx, rz) of each wheelset; ``ws_car`` its car; ``ws_x0`` its x at t = 0.
    irr_z, irr_y : ndarray, shape (n_steps + 1, n_w)
        Irregularity of each wheel's rail (height, lateral position), tapered, m.
    rate_z, rate_y : ndarray, shape (n_steps + 1, n_w) (energy) or (1, n_w)
        Their rates at the moving contact.
    band : int
        |i − k| of wheelsets beyond which they do not interact within a step.
    """

    side: np.ndarray
    b0: np.ndarray
    r0: np.ndarray
    kappa: np.ndarray
    static_load: np.ndarray
    delta0: np.ndarray
    hertz_g: np.ndarray
    creep: np.ndarray
    tan_angle: float
    conicity: float
    friction: float
    saturate: bool
    ws_dof: np.ndarray
    ws_car: np.ndarray
    ws_x0: np.ndarray
    irr_z: np.ndarray
    irr_y: np.ndarray
    rate_z: np.ndarray
    rate_y: np.ndarray
    band: int


class _Work3D(NamedTuple):
    """Work arrays of one chunk of steps (shapes in :func:`_allocate_3d`)."""

    up: np.ndarray
    vp: np.ndarray
    rhs: np.ndarray
    y: np.ndarray
    uvp: np.ndarray
    vvp: np.ndarray
    rhs_v: np.ndarray
    av_new: np.ndarray
    work_t: np.ndarray
    work_v: np.ndarray
    counter: np.ndarray
    z: np.ndarray  # (n_ws, 4, window) L̃⁻¹ b of each rail load vector
    zd: np.ndarray  # D⁻¹ z
    zstart: np.ndarray
    zlen: np.ndarray
    unit: np.ndarray  # (n_ws, 4, 6, window) L̃⁻¹ of each DOF of each load vector (while on ``element``)
    element: np.ndarray  # (n_ws,) the rail element the unit responses were computed on (-1: none yet)
    dofs: np.ndarray  # (n_ws, 4, 6) system-local DOFs of the load vectors
    wts: np.ndarray  # their weights
    slp: np.ndarray  # their x-derivatives (energy)
    rail0: np.ndarray  # (n_ws, 4, 2) predicted rail value and rate per vector
    infl: np.ndarray  # (n_ws, 2 band + 1, 6) rail influence between wheelsets
    uws: np.ndarray  # (n_ws, 5) predicted wheelset displacements
    vws: np.ndarray  # and velocities
    dq: np.ndarray
    qg: np.ndarray  # (n_ws, 5) generalised contact forces
    loads: np.ndarray  # (n_ws, 4) rail loads per system vector
    dsys: np.ndarray
    obs: np.ndarray  # (n_w, 5) kinematics o_j
    fj: np.ndarray  # (n_w, 4, 5) ∂Φ/∂o
    ftrial: np.ndarray  # Φ(o)
    res: np.ndarray
    sens: np.ndarray  # (n_ws, 10, 8) self-block sensitivities do/dF
    lu: np.ndarray
    piv: np.ndarray
    tmp: tuple  # small scratch vectors (_scratch)
    zeros: tuple  # zeros shaped as beam_k, beam_c, tors_k, tors_c, s1_k, s1_c, s2_k, s2_c, s4_k, s4_c (energy terms)
    bays: np.ndarray  # (2,) the track window [lo, hi) of the step (bays)


@njit(cache=True)
def _scratch():
    """h, hs (4), lin, dlin (2), rail (6), zi, yi (2), uw, vw (5), rb, f8 (8), unit (2, 4), q5, dq5 (5),
    dl, ds (4), o10 (10), unit (6)."""
    return (np.empty(4), np.empty(4), np.empty(2), np.empty(2), np.zeros(6), np.zeros(2), np.zeros(2), np.zeros(5),
            np.zeros(5), np.zeros(8), np.zeros(8), np.zeros((2, 4)), np.zeros(5), np.zeros(5), np.zeros(4),
            np.zeros(4), np.zeros(10), np.zeros(6))


@njit(cache=True)
def _allocate_3d(track, wheels, nt, nv):
    nws = wheels.ws_dof.shape[0]
    nw = 2 * nws
    win = track.windows.max()
    wb = wheels.band
    return _Work3D(np.empty(nt), np.empty(nt), np.empty(nt), np.empty(nt), np.empty(nv), np.empty(nv), np.empty(nv),
                   np.empty(nv), np.empty(nt), np.empty(nv), np.zeros(1, dtype=np.int64), np.zeros((nws, 4, win)),
                   np.zeros((nws, 4, win)), np.zeros((nws, 4), dtype=np.int64), np.zeros((nws, 4), dtype=np.int64),
                   np.zeros((nws, 4, 6, win)), np.full(nws, -1, dtype=np.int64),
                   np.zeros((nws, 4, 6), dtype=np.int64), np.zeros((nws, 4, 6)), np.zeros((nws, 4, 6)),
                   np.zeros((nws, 4, 2)), np.zeros((nws, 2 * wb + 1, 6)), np.zeros((nws, 5)), np.zeros((nws, 5)),
                   np.zeros((nws, 5)), np.zeros((nws, 5)), np.zeros((nws, 4)), np.zeros((nws, 4)), np.zeros((nw, 5)),
                   np.zeros((nw, 4, 5)), np.zeros((nw, 4)), np.zeros(nw * 4), np.zeros((nws, 10, 8)),
                   np.zeros((nws, 8, 8)), np.zeros((nws, 8), dtype=np.int64), _scratch(),
                   (np.zeros_like(track.beam_k), np.zeros_like(track.beam_c), np.zeros_like(track.tors_k),
                    np.zeros_like(track.tors_c), np.zeros_like(track.s1_k), np.zeros_like(track.s1_c),
                    np.zeros_like(track.s2_k), np.zeros_like(track.s2_c), np.zeros_like(track.s4_k),
                    np.zeros_like(track.s4_c)), np.zeros(2, dtype=np.int64))


@step_piece
def _system(track, vec):
    """(rows, inv_d, offset, size) of the system that rail load vector ``vec`` acts in."""
    o = track.offsets
    if vec == 0:
        return track.rows0, track.inv0, o[0], o[1] - o[0]
    if vec == 1:
        return track.rows1, track.inv1, o[1], o[2] - o[1]
    return track.rows2, track.inv2, o[2], o[3] - o[2]


@step_piece
def _predict_3d(scheme, track, vehicle, cars, state, w):
    """Predictors, right-hand sides and the solves without the new contact forces (steps 1–3)."""
    t = track
    lo, hi = w.bays[0], w.bays[1]
    # the predictors also on the bays next to the window (at rest: zero), which the force pass reads
    pad = t.spring_reach if t.spring_reach > 1 else 1
    n_bays = t.bay_rows.shape[1] - 1
    plo = lo - pad if lo > pad else 0
    phi = hi + pad if hi + pad < n_bays else n_bays
    for s in range(3):
        a, b = _rows_of(t, s, plo, phi)
        predict(scheme, state.ut[a:b], state.vt[a:b], state.at[a:b], w.up[a:b], w.vp[a:b])
        a, b = _rows_of(t, s, lo, hi)
        history_rhs(scheme, state.et[a:b], state.mat[a:b], w.rhs[a:b])
    e0, e1, q1a, q1b, q2a, q2b, q4a, q4b = _parts(t, lo, hi)
    internal_forces_part(t.beam_dof0, t.beam_k, t.beam_c, t.tors_dof, t.tors_k, t.tors_c, t.rail_damped, t.s1_i,
                         t.s1_k, t.s1_c, t.s2_a, t.s2_b, t.s2_ca, t.s2_cb, t.s2_k, t.s2_c, t.s4_i, t.s4_coef, t.s4_k,
                         t.s4_c, w.up, w.vp, w.rhs, -scheme.oaf, e0, e1, q1a, q1b, q2a, q2b, q4a, q4b)
    if t.window:
        _layer_forces(scheme, t, lo, hi, w.vp, w.rhs)
    predict_vehicle(scheme, vehicle, state, w.uvp, w.vvp, w.rhs_v)
    # the substitutions of the window's rows alone: the rows behind it are at rest (a zero right-hand
    # side), those ahead of it are never read
    l0, h0 = t.bay_rows[0, lo], t.bay_rows[0, hi]
    l1, h1 = t.bay_rows[1, lo], t.bay_rows[1, hi]
    l2, h2 = t.bay_rows[2, lo], t.bay_rows[2, hi]
    o0, o1, o2 = t.offsets[0], t.offsets[1], t.offsets[2]
    forward_any(t.wrows0[l0:h0], w.rhs[o0 + l0:o0 + h0], w.y[o0 + l0:o0 + h0], w.counter)
    forward_any(t.wrows1[l1:h1], w.rhs[o1 + l1:o1 + h1], w.y[o1 + l1:o1 + h1], w.counter)
    forward_any(t.wrows2[l2:h2], w.rhs[o2 + l2:o2 + h2], w.y[o2 + l2:o2 + h2], w.counter)
    t.active_rows[0] += (h0 - l0) + (h1 - l1) + (h2 - l2)
    m = cars.per_car
    for c in range(cars.dof0.shape[0]):
        d0 = cars.dof0[c]
        for i in range(m):
            s = 0.0
            for j in range(m):
                s += cars.inverse[c, i, j] * w.rhs_v[d0 + j]
            w.av_new[d0 + i] = s


@step_piece
def _rail_slopes(k, hs, dlin, head, slp):
    """x-derivatives of wheelset k's four load vectors (energy only)."""
    for vec in range(4):
        for m in range(4):
            slp[k, vec, m] = hs[m]
        slp[k, vec, 4] = 0.0
        slp[k, vec, 5] = 0.0
    slp[k, 1, 4] = -head * dlin[0]
    slp[k, 1, 5] = -head * dlin[1]
    slp[k, 3, 4] = -head * dlin[0]
    slp[k, 3, 5] = -head * dlin[1]


#: Load-vector entries that carry a DOF (the vertical vectors 0 and 2 have four; the lateral ones six).
_UNITS = (4, 6, 4, 6)


@step_piece
def _unit_responses(k, track, w):
    """Truncated substitutions L̃⁻¹e_d of each DOF d of wheelset k's four load vectors (w.dofs) and their starts.

    The DOFs of a load vector depend only on the rail element the wheelset is on (a wheelset stays
    on one for ~40 steps at 250 km/h, Δt = 1e-4 s), its weights (the shape functions) change every
    step: L̃⁻¹b = Σ weight·L̃⁻¹e_d is then a few axpys (:func:`_combine_units`) instead of a banded
    substitution per vector.
    """
    unit = w.tmp[17]
    for vec in range(4):
        rows = _system(track, vec)[0]
        window = track.windows[vec]
        start = w.dofs[k, vec, 0]
        for m in range(6):
            if w.dofs[k, vec, m] < start:
                start = w.dofs[k, vec, m]
        w.zstart[k, vec] = start
        for m in range(_UNITS[vec]):
            for q in range(6):
                unit[q] = 0.0
            unit[m] = 1.0
            forward_window_any(rows, start, w.dofs[k, vec], unit, w.unit[k, vec, m, :window])


@step_piece
def _combine_units(k, vec, inv_d, start, window, size, w, y0):
    """z = Σ weight·L̃⁻¹e_d of load vector ``vec`` of wheelset k, zd = D⁻¹z; returns (m, zdᵀ y[y0 + start:]).

    The same quantities as ``kernel.window_response`` (equal to rounding), from the unit responses.
    """
    m = window if start + window <= size else size - start
    z = w.z[k, vec]
    zd = w.zd[k, vec]
    wt = w.wts[k, vec]
    u = w.unit[k, vec]
    if _UNITS[vec] == 4:
        w0, w1, w2, w3 = wt[0], wt[1], wt[2], wt[3]
        for q in range(m):
            z[q] = ((w0 * u[0, q] + w1 * u[1, q]) + (w2 * u[2, q] + w3 * u[3, q]))
    else:
        w0, w1, w2, w3, w4, w5 = wt[0], wt[1], wt[2], wt[3], wt[4], wt[5]
        for q in range(m):
            z[q] = ((w0 * u[0, q] + w1 * u[1, q]) + (w2 * u[2, q] + w3 * u[3, q])) + (w4 * u[4, q] + w5 * u[5, q])
    for q in range(m, window):
        z[q] = 0.0
    for q in range(m):
        zd[q] = z[q] * inv_d[start + q]
    return m, dot(zd, 0, w.y, y0 + start, m)


@step_piece
def _rail_windows(n, scheme, speed, energy, track, wheels, w):
    """Each wheelset's rail load vectors, their truncated substitutions and the predicted rail (step 4)."""
    h, hs, lin, dlin = w.tmp[0], w.tmp[1], w.tmp[2], w.tmp[3]
    t1 = (n + 1) * scheme.dt
    n_nodes = track.beam_dof0.shape[1]
    for k in range(wheels.ws_dof.shape[0]):
        e, xi = rail_element(wheels.ws_x0[k] + speed * t1, track.x_start, track.element_length, n_nodes)
        _shape(xi, track.element_length, h, hs, lin, dlin)
        _load_vectors(k, e, track.sv_w, track.sl_v, track.a_w, track.offsets, h, lin, track.head, w.dofs, w.wts)
        if energy:
            _rail_slopes(k, hs, dlin, track.head, w.slp)
        if w.element[k] != e:
            _unit_responses(k, track, w)
            w.element[k] = e
        for vec in range(4):
            rows, inv, off, size = _system(track, vec)
            end = track.bay_rows[vec if vec < 2 else 2, w.bays[1]]  # the window's end (= size without it)
            start = w.zstart[k, vec]
            m_len, yd = _combine_units(k, vec, inv, start, track.windows[vec], end, w, off)
            w.zlen[k, vec] = m_len
            w.rail0[k, vec, 0] = _apply(w.dofs[k, vec], w.wts[k, vec], w.up, off) + scheme.bdt2 * yd
            w.rail0[k, vec, 1] = _apply(w.dofs[k, vec], w.wts[k, vec], w.vp, off) + scheme.gdt * yd
        for m in range(5):
            d = wheels.ws_dof[k, m]
            w.uws[k, m] = w.uvp[d] + scheme.bdt2 * w.av_new[d]
            w.vws[k, m] = w.vvp[d] + scheme.gdt * w.av_new[d]


@step_piece
def _influence(wheels, w):
    """Influence of the wheelsets' rail loads on each other, bᵢᵀS⁻¹bₖ in each system (symmetric)."""
    nws = wheels.ws_dof.shape[0]
    wb = wheels.band
    z, zd, zs, zl = w.z, w.zd, w.zstart, w.zlen
    for i in range(nws):
        hi = i + wb if i + wb < nws - 1 else nws - 1
        for k in range(i, hi + 1):
            g = w.infl[i, k - i + wb]
            g[0] = window_dot(z[i, 0], zs[i, 0], zl[i, 0], zd[k, 0], zs[k, 0], zl[k, 0])
            g[1] = window_dot(z[i, 1], zs[i, 1], zl[i, 1], zd[k, 1], zs[k, 1], zl[k, 1])
            g[2] = window_dot(z[i, 2], zs[i, 2], zl[i, 2], zd[k, 2], zs[k, 2], zl[k, 2])
            g[3] = window_dot(z[i, 2], zs[i, 2], zl[i, 2], zd[k, 3], zs[k, 3], zl[k, 3])
            g[4] = window_dot(z[i, 3], zs[i, 3], zl[i, 3], zd[k, 2], zs[k, 2], zl[k, 2])
            g[5] = window_dot(z[i, 3], zs[i, 3], zl[i, 3], zd[k, 3], zs[k, 3], zl[k, 3])
            # the (k, i) entry swaps the A cross terms
            mirror = w.infl[k, i - k + wb]
            mirror[0] = g[0]
            mirror[1] = g[1]
            mirror[2] = g[2]
            mirror[3] = g[4]
            mirror[4] = g[3]
            mirror[5] = g[5]


@step_piece
def _system_loads(vl, vr, hl, hr, out):
    """Loads on the symmetric/antisymmetric systems from the vertical (V = −N) and lateral loads of two wheels."""
    out[0] = SQRT_HALF * (vl + vr)
    out[1] = SQRT_HALF * (hl - hr)
    out[2] = SQRT_HALF * (vl - vr)
    out[3] = SQRT_HALF * (hl + hr)


@step_piece
def _wheelset_forces(wheels, force, k, q):
    """Generalised forces on wheelset k's (x, y, z, rx, rz) of its two wheels' F (q zeroed first)."""
    for m in range(5):
        q[m] = 0.0
    for w in range(2):
        j = 2 * k + w
        _generalised(wheels.side[j], wheels.b0[j], wheels.r0[j], force[j], q)


@step_piece
def _rail_of_wheels(side, sv_u, sl_u, sl_r, aw_u, ay_u, ay_v, rail):
    """(w, y, ẏ) of a wheel's rail and of its partner's from the system quantities."""
    rail[0] = SQRT_HALF * (sv_u + side * aw_u)
    rail[1] = SQRT_HALF * (side * sl_u + ay_u)
    rail[2] = SQRT_HALF * (side * sl_r + ay_v)
    rail[3] = SQRT_HALF * (sv_u - side * aw_u)
    rail[4] = SQRT_HALF * (-side * sl_u + ay_u)
    rail[5] = SQRT_HALF * (-side * sl_r + ay_v)


@step_piece
def _self_sensitivity(scheme, speed, wheels, cars, w):
    """do/dF (10 × 8) of each wheelset from its own forces, through its car and its rail."""
    cu = scheme.bdt2 * scheme.oaf
    cv = scheme.gdt * scheme.oaf
    wb = wheels.band
    rail, zero2, uw, vw = w.tmp[4], w.tmp[5], w.tmp[7], w.tmp[8]
    f8, unit, q5, dq5, dl, ds, o10 = w.tmp[10], w.tmp[11], w.tmp[12], w.tmp[13], w.tmp[14], w.tmp[15], w.tmp[16]
    zero2[0] = 0.0
    zero2[1] = 0.0
    for k in range(wheels.ws_dof.shape[0]):
        local = k - (k // 4) * 4
        for col in range(8):
            for m in range(8):
                f8[m] = 0.0
            f8[col] = 1.0
            for m in range(8):
                unit[m // 4, m % 4] = f8[m]
            for m in range(5):
                q5[m] = 0.0
            for side_w in range(2):
                j = 2 * k + side_w
                _generalised(wheels.side[j], wheels.b0[j], wheels.r0[j], unit[side_w], q5)
            for m in range(5):
                s = 0.0
                for p in range(5):
                    s += cars.compliance[k, local, m, p] * q5[p]
                dq5[m] = s
            _system_loads(-f8[0], -f8[4], f8[2], f8[6], dl)
            g = w.infl[k, wb]
            ds[0] = g[0] * dl[0]
            ds[1] = g[1] * dl[1]
            ds[2] = g[2] * dl[2] + g[3] * dl[3]
            ds[3] = g[4] * dl[2] + g[5] * dl[3]
            for side_w in range(2):
                j = 2 * k + side_w
                for m in range(5):
                    uw[m] = cu * dq5[m]
                    vw[m] = cv * dq5[m]
                _rail_of_wheels(wheels.side[j], cu * ds[0], cu * ds[1], cv * ds[1], cu * ds[2], cu * ds[3],
                                cv * ds[3], rail)
                _observe(j, wheels.side[j], wheels.b0[j], wheels.r0[j], wheels.kappa[j], wheels.tan_angle,
                         wheels.conicity, speed, zero2, zero2, uw, vw, rail, o10[5 * side_w:5 * side_w + 5])
            for m in range(10):  # the constant δ₀ is not part of the linear response
                w.sens[k, m, col] = o10[m]


@step_piece
def _responses(cars, wheels, force, w):
    """The wheelsets' and the rails' linear response to the forces F: dq (vehicle), dsys (rail systems)."""
    nws = wheels.ws_dof.shape[0]
    wb = wheels.band
    for k in range(nws):
        _wheelset_forces(wheels, force, k, w.qg[k])
        _system_loads(-force[2 * k, 0], -force[2 * k + 1, 0], force[2 * k, 2], force[2 * k + 1, 2], w.loads[k])
    for i in range(nws):
        c = wheels.ws_car[i]
        base = (i // 4) * 4
        for m in range(5):
            s = 0.0
            for kk in range(4):
                k = base + kk
                if k < nws and wheels.ws_car[k] == c:
                    for p in range(5):
                        s += cars.compliance[i, kk, m, p] * w.qg[k, p]
            w.dq[i, m] = s
        hi = i + wb if i + wb < nws - 1 else nws - 1
        lo = i - wb if i - wb > 0 else 0
        s0 = 0.0
        s1 = 0.0
        s2 = 0.0
        s3 = 0.0
        for k in range(lo, hi + 1):
            g = w.infl[i, k - i + wb]
            s0 += g[0] * w.loads[k, 0]
            s1 += g[1] * w.loads[k, 1]
            s2 += g[2] * w.loads[k, 2] + g[3] * w.loads[k, 3]
            s3 += g[4] * w.loads[k, 2] + g[5] * w.loads[k, 3]
        w.dsys[i, 0] = s0
        w.dsys[i, 1] = s1
        w.dsys[i, 2] = s2
        w.dsys[i, 3] = s3


@step_piece
def _contact_residual(n, scheme, speed, cars, wheels, force, w, stats):
    """o(F) of every wheel with the complete influence, Φ(o), Φ′(o) and the residual F − Φ(o)."""
    cu = scheme.bdt2 * scheme.oaf
    cv = scheme.gdt * scheme.oaf
    rail, zi, yi, uw, vw = w.tmp[4], w.tmp[5], w.tmp[6], w.tmp[7], w.tmp[8]
    _responses(cars, wheels, force, w)
    for k in range(wheels.ws_dof.shape[0]):
        for m in range(5):
            uw[m] = w.uws[k, m] + cu * w.dq[k, m]
            vw[m] = w.vws[k, m] + cv * w.dq[k, m]
        r0 = w.rail0[k]
        d = w.dsys[k]
        for side_w in range(2):
            j = 2 * k + side_w
            jp = 2 * k + 1 - side_w
            side = wheels.side[j]
            _rail_of_wheels(side, r0[0, 0] + cu * d[0], r0[1, 0] + cu * d[1], r0[1, 1] + cv * d[1],
                            r0[2, 0] + cu * d[2], r0[3, 0] + cu * d[3], r0[3, 1] + cv * d[3], rail)
            zi[0] = wheels.irr_z[n + 1, j]
            zi[1] = wheels.irr_z[n + 1, jp]
            yi[0] = wheels.irr_y[n + 1, j]
            yi[1] = wheels.irr_y[n + 1, jp]
            _observe(j, side, wheels.b0[j], wheels.r0[j], wheels.kappa[j], wheels.tan_angle, wheels.conicity, speed,
                     zi, yi, uw, vw, rail, w.obs[j])
            w.obs[j, 0] += wheels.delta0[j]
            if not np.isfinite(w.obs[j, 0]) or not np.isfinite(w.obs[j, 1]):
                stats[2] = n + 1
                stats[3] = j
                return NON_FINITE
            wheel_forces(w.obs[j], side * wheels.tan_angle, wheels.kappa[j], wheels.hertz_g[j], wheels.delta0[j],
                         wheels.creep[j], wheels.friction, wheels.saturate, w.ftrial[j], w.fj[j])
            for m in range(4):
                w.res[4 * j + m] = force[j, m] - w.ftrial[j, m]
    return OK


@step_piece
def _block_update(refresh, wheels, force, w):
    """One Newton update per wheelset with J = I − Φ′·D on its own 8 unknowns.

    J is factorised when ``refresh`` (the first iteration, or when the iteration slows down:
    simplified Newton, Φ′ hardly changes within a step). Returns the largest |ΔF|/P and its wheel.
    """
    rb = w.tmp[9]
    step_max = 0.0
    worst = 0
    for k in range(wheels.ws_dof.shape[0]):
        if refresh:
            jb = w.lu[k]
            for a in range(8):
                side_w = a // 4
                j = 2 * k + side_w
                ra = a - 4 * side_w
                for b in range(8):
                    s = 0.0
                    for m in range(5):
                        s += w.fj[j, ra, m] * w.sens[k, 5 * side_w + m, b]
                    jb[a, b] = -s
                jb[a, a] += 1.0
            _lu_factor(jb, w.piv[k], 8)
        for a in range(8):
            side_w = a // 4
            rb[a] = -w.res[4 * (2 * k + side_w) + a - 4 * side_w]
        _lu_solve(w.lu[k], w.piv[k], rb, 8)
        for a in range(8):
            side_w = a // 4
            j = 2 * k + side_w
            ra = a - 4 * side_w
            force[j, ra] += rb[a]
            step_max, worst = keep_largest(step_max, worst, rb[a], wheels.static_load[j], j)
    return step_max, worst


@step_piece
def _newton_3d(n, scheme, controls, cars, wheels, force, w, stats):
    """Newton on the contact forces of step n + 1 to ``controls.tolerance``·P (step 5)."""
    it = 0
    worst = 0
    refresh = True
    previous_step = np.inf
    while it < controls.max_iterations:
        it += 1
        status = _contact_residual(n, scheme, controls.speed, cars, wheels, force, w, stats)
        if status != OK:
            return status
        step_max, worst = _block_update(refresh, wheels, force, w)
        stop, status = newton_verdict(n + 1, it, step_max, worst, controls, force[:, 0], wheels.static_load, stats)
        if stop:
            return status
        refresh = step_max > 1e-3 * previous_step
        previous_step = step_max
    return newton_failed(n + 1, it, worst, stats)


@step_piece
def _correct_3d(scheme, track, vehicle, cars, wheels, state, w):
    """The contact forces' part of the solves, the backward substitutions and the updates (step 6)."""
    oaf = scheme.oaf
    force = state.force
    for k in range(wheels.ws_dof.shape[0]):
        _system_loads(-force[2 * k, 0], -force[2 * k + 1, 0], force[2 * k, 2], force[2 * k + 1, 2], w.loads[k])
        for vec in range(4):
            off = _system(track, vec)[2]
            add_window(w.y, off, w.zstart[k, vec], w.zlen[k, vec], w.z[k, vec], oaf * w.loads[k, vec])
    t = track
    lo, hi = w.bays[0], w.bays[1]
    l0, h0 = t.bay_rows[0, lo], t.bay_rows[0, hi]
    l1, h1 = t.bay_rows[1, lo], t.bay_rows[1, hi]
    l2, h2 = t.bay_rows[2, lo], t.bay_rows[2, hi]
    o0, o1, o2 = t.offsets[0], t.offsets[1], t.offsets[2]
    backward_rows_any(t.wrows0[l0:h0], t.winv0[l0:h0], w.y[o0 + l0:o0 + h0], state.at[o0 + l0:o0 + h0], w.counter)
    backward_rows_any(t.wrows1[l1:h1], t.winv1[l1:h1], w.y[o1 + l1:o1 + h1], state.at[o1 + l1:o1 + h1], w.counter)
    backward_rows_any(t.wrows2[l2:h2], t.winv2[l2:h2], w.y[o2 + l2:o2 + h2], state.at[o2 + l2:o2 + h2], w.counter)
    for k in range(wheels.ws_dof.shape[0]):
        _wheelset_forces(wheels, force, k, w.qg[k])
        c = wheels.ws_car[k]
        d0 = cars.dof0[c]
        for m in range(5):
            fq = oaf * w.qg[k, m]
            if fq != 0.0:
                col = wheels.ws_dof[k, m] - d0
                for i in range(cars.per_car):
                    w.av_new[d0 + i] += cars.inverse[c, i, col] * fq
    _finish_3d(scheme, track, vehicle, state, lo, hi, w)


@step_piece
def _finish_3d(scheme, track, vehicle, state, lo, hi, w):
    """The correctors and the recursion of e_n on the window's rows; the vehicle's by ``kernel.finish_vehicle``."""
    t = track
    if scheme.generalised:
        for s in range(3):
            a, b = _rows_of(t, s, lo, hi)
            for k in range(a, b):
                w.work_t[k] = 0.0
        e0, e1, _, _, _, _, _, _ = _parts(t, lo, hi)
        _mass_times_part(t.beam_dof0, t.beam_m, t.tors_dof, t.tors_m, t.lm_dofs, t.lm_values, state.at, w.work_t,
                         e0, e1, t.lm_ptr[0, lo], t.lm_ptr[0, hi])
        _mass_times_part(t.beam_dof0, t.beam_m, t.tors_dof, t.tors_m, t.lm_dofs, t.lm_values, state.at, w.work_t,
                         e0, e0, t.lm_ptr[1, lo], t.lm_ptr[1, hi])
        _mass_times_part(t.beam_dof0, t.beam_m, t.tors_dof, t.tors_m, t.lm_dofs, t.lm_values, state.at, w.work_t,
                         e0, e0, t.lm_ptr[2, lo], t.lm_ptr[2, hi])
    for s in range(3):
        a, b = _rows_of(t, s, lo, hi)
        correct(scheme, w.up[a:b], w.vp[a:b], state.at[a:b], state.ut[a:b], state.vt[a:b])
        if scheme.generalised:
            carry_balance(scheme, w.work_t[a:b], state.et[a:b], state.mat[a:b])
    finish_vehicle(scheme, vehicle, state, w.uvp, w.vvp, w.av_new, w.work_v)


@step_piece
def _energy_rates_3d(scheme, speed, n, track, vehicle, wheels, state, w, out):
    """Dissipation vᵀCv, the contact power (traction and creep) and the creep power at step n + 1."""
    t = track
    nt = state.ut.shape[0]
    for k in range(nt):
        w.work_t[k] = 0.0
    z = w.zeros
    internal_forces_3d(t.beam_dof0, z[0], t.beam_c, t.tors_dof, z[2], t.tors_c,
                       t.rail_damped, t.s1_i, z[4], t.s1_c, t.s2_a, t.s2_b, t.s2_ca, t.s2_cb,
                       z[6], t.s2_c, t.s4_i, t.s4_coef, z[8], t.s4_c, state.vt,
                       state.vt, w.work_t, 1.0)
    dis = dot(state.vt, 0, w.work_t, 0, nt) + quadratic(vehicle.c_ptr, vehicle.c_idx, vehicle.c_val, state.vv)
    ds, dl = w.tmp[15], w.tmp[14]
    rz = n + 1 if wheels.rate_z.shape[0] > 1 else 0
    ry = n + 1 if wheels.rate_y.shape[0] > 1 else 0
    vv, force = state.vv, state.force
    power = 0.0
    creep_power = 0.0
    for k in range(wheels.ws_dof.shape[0]):
        for vec in range(4):
            off = _system(track, vec)[2]
            ds[vec] = _apply(w.dofs[k, vec], w.slp[k, vec], state.ut, off)  # d/dx of the rail quantities
            dl[vec] = _apply(w.dofs[k, vec], w.wts[k, vec], state.vt, off)  # their rates at the material point
        dofk = wheels.ws_dof[k]
        for side_w in range(2):
            j = 2 * k + side_w
            side = wheels.side[j]
            w_slope = SQRT_HALF * (ds[0] + side * ds[2])
            y_slope = SQRT_HALF * (side * ds[1] + ds[3])
            y_rate = SQRT_HALF * (side * dl[1] + dl[3])
            lever = side * wheels.tan_angle + wheels.kappa[j] * w.obs[j, 1]
            ddelta = speed * w_slope + wheels.rate_z[rz, j] - lever * (speed * y_slope + wheels.rate_y[ry, j])
            nn = force[j, 0]
            fy = nn * lever - force[j, 2]
            lv = vv[dofk[0]] - side * wheels.b0[j] * vv[dofk[4]]
            ywc_rate = vv[dofk[1]] + wheels.r0[j] * vv[dofk[3]]
            creep = force[j, 1] * lv + fy * (ywc_rate - y_rate) + force[j, 3] * vv[dofk[4]]
            power += nn * ddelta + creep
            creep_power += creep
    accumulate_energy(out.energy_state, scheme.dt, dis, power, creep_power)


@step_piece
def _record_energy_3d(row, track, vehicle, wheels, state, w, out):
    """Kinetic, strain (with the vehicle's preloads) and contact potential into output row ``row``."""
    t = track
    nt = state.ut.shape[0]
    mass_times_3d(t.beam_dof0, t.beam_m, t.tors_dof, t.tors_m, t.lm_dofs, t.lm_values, state.vt, w.work_t)
    kinetic = 0.5 * dot(state.vt, 0, w.work_t, 0, nt)
    for k in range(nt):
        w.work_t[k] = 0.0
    z = w.zeros
    internal_forces_3d(t.beam_dof0, t.beam_k, z[1], t.tors_dof, t.tors_k, z[3],
                       False, t.s1_i, t.s1_k, z[5], t.s2_a, t.s2_b, t.s2_ca, t.s2_cb, t.s2_k,
                       z[7], t.s4_i, t.s4_coef, t.s4_k, z[9], state.ut, state.ut,
                       w.work_t, 1.0)
    strain = 0.5 * dot(state.ut, 0, w.work_t, 0, nt)
    hertz = 0.0
    for j in range(w.obs.shape[0]):
        dlt = w.obs[j, 0] + 0.5 * wheels.kappa[j] * w.obs[j, 1] * w.obs[j, 1]
        hertz += hertz_potential(dlt, wheels.hertz_g[j])
    store_energy(row, out, vehicle, state, kinetic, strain, hertz)


@step_piece
def step(n, scheme, controls, track, vehicle, cars, wheels, state, w, stats):
    """Advance the coupled 3D system from step n to n + 1; returns the status code.

    Bundles: ``Scheme``, ``Controls``, :class:`Track3D`, ``VehicleMatrices`` (``preload``: the
    generalised contact forces of the rigid-track equilibrium), :class:`CarSolve`,
    :class:`Wheels3D`, ``State`` (``force`` (n_w, 4) = (N, Fx, H, Mz); updated in place), the work
    arrays of :func:`allocate`. ``loop.integrate`` checks the displacements and records.
    """
    lo0 = _bays_at(n, scheme.dt, controls.speed, track, wheels)[0]
    lo, hi = _bays_at(n + 1, scheme.dt, controls.speed, track, wheels)
    if lo > lo0:
        _rest(track, state, lo0, lo)
    if track.window:
        _move_ends(scheme, track, lo, hi)
    w.bays[0] = lo
    w.bays[1] = hi
    _predict_3d(scheme, track, vehicle, cars, state, w)
    _rail_windows(n, scheme, controls.speed, controls.energy, track, wheels, w)
    _influence(wheels, w)
    _self_sensitivity(scheme, controls.speed, wheels, cars, w)
    status = _newton_3d(n, scheme, controls, cars, wheels, state.force, w, stats)
    if status == OK:
        _correct_3d(scheme, track, vehicle, cars, wheels, state, w)
    return status


@step_piece
def record_forces(row, energy, track, vehicle, wheels, state, w, out):
    """Output row ``row``: N and the outward lateral force s·H (``out.force``
    (n_out, n_w, 2)), and the energies.

    ``out.energy`` (n_out, 7): kinetic, strain (with the potential of the constant loads), contact
    potential (Hertz with the constraint), dissipated, gravity work, contact work (traction +
    creep power on the bodies) and its creep part (J); ``out.energy_state`` (6,): dissipated,
    contact and creep work so far, the last vᵀCv, contact and creep power.
    """
    for j in range(wheels.side.shape[0]):
        out.force[row, j, 0] = state.force[j, 0]
        out.force[row, j, 1] = wheels.side[j] * state.force[j, 2]
    if energy:
        _record_energy_3d(row, track, vehicle, wheels, state, w, out)


allocate = _allocate_3d
energy_rates = _energy_rates_3d
