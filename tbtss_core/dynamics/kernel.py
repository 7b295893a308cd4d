"""Compiled pieces of a time step that the vertical and the 3D kernels share, and their typed bundles.

A kernel (``newmark.integrate``, ``newmark3d.integrate_3d``) advances the coupled system over a
chunk of steps; its arguments are typed bundles (named tuples, which numba compiles to plain
structs — each field is read by name, none by position):

- :class:`~tbtss_core.dynamics.scheme.Scheme` — the generalised-α coefficients;
- :class:`Controls` — speed, Newton tolerance and limits, decimation, energy flag;
- the model's track operator, vehicle solve and wheel table (``newmark.py``, ``newmark3d.py``);
- :class:`VehicleMatrices` — the vehicle's CSR M, C, K, gravity and constant preload;
- :class:`State` — the state at the current step (updated in place);
- :class:`Output` — the recorded DOFs, forces, energies and the kernel's statistics.

A step of either model runs, by name: the predictors (:func:`predict_track`,
:func:`predict_vehicle`), the model's contact influence and Newton, the corrections
(:func:`add_window`, :func:`finish_vehicle`), :func:`check_displacements`, and the recording
(:func:`record`, :func:`accumulate_energy`).
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np

from tbtss_core.dynamics.banded import forward_window_any
from tbtss_core.dynamics.compiled import step_piece, step_piece_fastmath
from tbtss_core.dynamics.scheme import add_history, carry_balance, correct, history_rhs, predict

#: Kernel status codes.
OK, CANCELLED, NON_FINITE, RUNAWAY_CONTACT, NO_CONTACT_CONVERGENCE, RUNAWAY_DISPLACEMENT = 0, 1, 2, 3, 4, 5

#: A displacement beyond this (m) anywhere means the run has diverged.
MAX_DISPLACEMENT = 1.0

#: Steps between two checks of every displacement against :data:`MAX_DISPLACEMENT`.
CHECK_EVERY = 64


class Controls(NamedTuple):
    """Run controls of a kernel.

    Attributes
    ----------
    speed : float
        Train speed, m/s.
    tolerance : float
        Newton stops when the force update is below this fraction of the static wheel load.
    force_factor : float
        A contact force above this multiple of its static load is a runaway.
    max_iterations : int
        Newton iterations allowed per step.
    decimation : int
        Output every this many steps.
    energy : bool
        Compute the energy balance.
    """

    speed: float
    tolerance: float
    force_factor: float
    max_iterations: int
    decimation: int
    energy: bool


class VehicleMatrices(NamedTuple):
    """The vehicle's constant matrices (CSR: indptr, indices, data of M, C, K) and loads.

    ``gravity`` (n_v,) are the generalised gravity forces (energy only), ``preload`` (n_v,) the
    constant contact loads of the rigid-track equilibrium that the vehicle's equations subtract
    (−gravity, carried at the wheels), N.
    """

    m_ptr: np.ndarray
    m_idx: np.ndarray
    m_val: np.ndarray
    c_ptr: np.ndarray
    c_idx: np.ndarray
    c_val: np.ndarray
    k_ptr: np.ndarray
    k_idx: np.ndarray
    k_val: np.ndarray
    gravity: np.ndarray
    preload: np.ndarray


class State(NamedTuple):
    """The state at the current step (SI; updated in place by the kernel).

    ``ut, vt, at`` (n_t,) track and ``uv, vv, av`` (n_v,) vehicle displacements, velocities and
    accelerations; ``et, ev`` the out-of-balance forces e_n and ``mat, mav`` the products M a_n
    (generalised-α only); ``force`` the contact forces, (n_w,) vertical or (n_w, 4) 3D.
    """

    ut: np.ndarray
    vt: np.ndarray
    at: np.ndarray
    et: np.ndarray
    mat: np.ndarray
    uv: np.ndarray
    vv: np.ndarray
    av: np.ndarray
    ev: np.ndarray
    mav: np.ndarray
    force: np.ndarray


class Output(NamedTuple):
    """What a run records (each ``decimation``-th step) and the kernel's statistics.

    Attributes
    ----------
    kind, dofs, weights : ndarray, shapes (n_rec,), (n_rec, 4), (n_rec, 4)
        Recorded value r = Σ weights·state[dofs] of the track (kind 0) or vehicle (kind 1).
    u, v, a : ndarray, shape (n_out, n_rec)
    force : ndarray, shape (n_out, n_w, n_force)
        Normal force (and in 3D the outward lateral force), N.
    energy : ndarray, shape (n_out, n_terms) or (1, n_terms) without the energy balance
    energy_state : ndarray
        Running integrals and the last rates (the model's kernel documents its entries).
    stats : ndarray of int, shape (5,)
        Newton iterations in total, max per step, failing step, failing index (wheel j < n_w,
        track DOF n_w + k, vehicle DOF n_w + n_t + k), values flushed to zero.
    """

    kind: np.ndarray
    dofs: np.ndarray
    weights: np.ndarray
    u: np.ndarray
    v: np.ndarray
    a: np.ndarray
    force: np.ndarray
    energy: np.ndarray
    energy_state: np.ndarray
    stats: np.ndarray


@step_piece
def beam_forces(node_dofs, ke, ce, damped, u, v, out, scale):
    """out += scale·(K_e u + C_e v) over a chain of equal two-node beam elements.

    ``node_dofs`` (uint32, (n_nodes,)) is the deflection DOF of each node (the slope is the next
    DOF; unsigned indices spare numba's negative-index wrap-around); ``ke``, ``ce`` (4, 4) the
    element stiffness and damping (the damping read only if ``damped``).
    """
    k00 = ke[0, 0]
    k01 = ke[0, 1]
    k02 = ke[0, 2]
    k03 = ke[0, 3]
    k11 = ke[1, 1]
    k12 = ke[1, 2]
    k13 = ke[1, 3]
    k22 = ke[2, 2]
    k23 = ke[2, 3]
    k33 = ke[3, 3]
    # The damping too is read once: ``out`` may alias ``ce`` as far as the compiler knows, so
    # ce[i, j] inside the loop would be reloaded after every store.
    c00 = ce[0, 0]
    c01 = ce[0, 1]
    c02 = ce[0, 2]
    c03 = ce[0, 3]
    c10 = ce[1, 0]
    c11 = ce[1, 1]
    c12 = ce[1, 2]
    c13 = ce[1, 3]
    c20 = ce[2, 0]
    c21 = ce[2, 1]
    c22 = ce[2, 2]
    c23 = ce[2, 3]
    c30 = ce[3, 0]
    c31 = ce[3, 1]
    c32 = ce[3, 2]
    c33 = ce[3, 3]
    for e in range(node_dofs.shape[0] - 1):
        a = node_dofs[e]
        b = node_dofs[e + 1]
        u0 = u[a]
        u1 = u[a + 1]
        u2 = u[b]
        u3 = u[b + 1]
        f0 = k00 * u0 + k01 * u1 + k02 * u2 + k03 * u3
        f1 = k01 * u0 + k11 * u1 + k12 * u2 + k13 * u3
        f2 = k02 * u0 + k12 * u1 + k22 * u2 + k23 * u3
        f3 = k03 * u0 + k13 * u1 + k23 * u2 + k33 * u3
        if damped:
            v0 = v[a]
            v1 = v[a + 1]
            v2 = v[b]
            v3 = v[b + 1]
            f0 += c00 * v0 + c01 * v1 + c02 * v2 + c03 * v3
            f1 += c10 * v0 + c11 * v1 + c12 * v2 + c13 * v3
            f2 += c20 * v0 + c21 * v1 + c22 * v2 + c23 * v3
            f3 += c30 * v0 + c31 * v1 + c32 * v2 + c33 * v3
        out[a] += scale * f0
        out[a + 1] += scale * f1
        out[b] += scale * f2
        out[b + 1] += scale * f3


@step_piece
def beam_mass_times(node_dofs, me, x, out):
    """out += M_e x over a chain of equal two-node beam elements (consistent mass ``me`` (4, 4))."""
    for e in range(node_dofs.shape[0] - 1):
        a = node_dofs[e]
        b = node_dofs[e + 1]
        x0 = x[a]
        x1 = x[a + 1]
        x2 = x[b]
        x3 = x[b + 1]
        out[a] += me[0, 0] * x0 + me[0, 1] * x1 + me[0, 2] * x2 + me[0, 3] * x3
        out[a + 1] += me[1, 0] * x0 + me[1, 1] * x1 + me[1, 2] * x2 + me[1, 3] * x3
        out[b] += me[2, 0] * x0 + me[2, 1] * x1 + me[2, 2] * x2 + me[2, 3] * x3
        out[b + 1] += me[3, 0] * x0 + me[3, 1] * x1 + me[3, 2] * x2 + me[3, 3] * x3


@step_piece
def rail_element(x, x_start, element_length, n_nodes):
    """The rail element under x and the local coordinate ξ ∈ [0, 1] in it (clamped to the rail)."""
    s = (x - x_start) / element_length
    e = int(np.floor(s))
    if e < 0:
        e = 0
    if e > n_nodes - 2:
        e = n_nodes - 2
    return e, s - e


@step_piece
def hermite(xi, le, h, hs):
    """Hermite values h and slopes hs (d/dx) of (w_a, θ_a, w_b, θ_b) at ξ of an element of length le."""
    xi2 = xi * xi
    xi3 = xi2 * xi
    h[0] = 1.0 - 3.0 * xi2 + 2.0 * xi3
    h[1] = le * (xi - 2.0 * xi2 + xi3)
    h[2] = 3.0 * xi2 - 2.0 * xi3
    h[3] = le * (xi3 - xi2)
    hs[0] = (6.0 * xi2 - 6.0 * xi) / le
    hs[1] = 1.0 - 4.0 * xi + 3.0 * xi2
    hs[2] = (6.0 * xi - 6.0 * xi2) / le
    hs[3] = 3.0 * xi2 - 2.0 * xi


@step_piece_fastmath
def dot(x, x0, y, y0, m):
    """Σ_k x[x0 + k]·y[y0 + k] for k < m (reassociated so that it vectorises)."""
    s = 0.0
    for k in range(m):
        s += x[x0 + k] * y[y0 + k]
    return s


@step_piece
def matvec_add(indptr, indices, data, x, out, scale):
    """out += scale · A x (CSR; the small vehicle matrices)."""
    n = indptr.shape[0] - 1
    for i in range(n):
        s = 0.0
        for k in range(indptr[i], indptr[i + 1]):
            s += data[k] * x[indices[k]]
        out[i] += scale * s


@step_piece
def quadratic(indptr, indices, data, x):
    """xᵀ A x (CSR)."""
    n = indptr.shape[0] - 1
    total = 0.0
    for i in range(n):
        s = 0.0
        for k in range(indptr[i], indptr[i + 1]):
            s += data[k] * x[indices[k]]
        total += x[i] * s
    return total


@step_piece
def window_dot(za, sa, la, zb, sb, lb):
    """Σ za[k]·zb[k + sa − sb] over the overlap of two windows starting at DOFs sa and sb."""
    off = sa - sb
    if off >= 0:
        lim = la if la < lb - off else lb - off
        return dot(za, 0, zb, off, lim) if lim > 0 else 0.0
    lim = lb if lb < la + off else la + off
    return dot(za, -off, zb, 0, lim) if lim > 0 else 0.0


@step_piece
def window_response(rows, inv_d, start, dofs, weights, window, size, z, zd, y, y0):
    """The truncated substitution z = (L̃⁻¹ b)[start:] of a rail load b and its product with y.

    Writes z (``window`` entries, :func:`~tbtss_core.dynamics.banded.forward_window_any`) and
    zd = D⁻¹ z; returns (m, zdᵀ y[y0 + start :]) with m the window's length inside the system of
    ``size`` DOFs. With y = L̃⁻¹ R, zdᵀ y is bᵀ S⁻¹ R: the rail's predicted response at the load.
    """
    m = window if start + window <= size else size - start
    forward_window_any(rows, start, dofs, weights, z[:window])
    for k in range(m):
        zd[k] = z[k] * inv_d[start + k]
    return m, dot(zd, 0, y, y0 + start, m)


@step_piece
def add_window(y, y0, start, m, z, coefficient):
    """y[y0 + start + k] += coefficient·z[k] for k < m (a contact load's part of L̃⁻¹ R)."""
    if coefficient != 0.0:
        for k in range(m):
            y[y0 + start + k] += coefficient * z[k]


@step_piece
def predict_track(scheme, state, up, vp, rhs):
    """Track predictors ũ, ṽ and the history part of its right-hand side (the model adds −(K ũ + C ṽ))."""
    predict(scheme, state.ut, state.vt, state.at, up, vp)
    history_rhs(scheme, state.et, state.mat, rhs)


@step_piece
def predict_vehicle(scheme, vehicle, state, uvp, vvp, rhs_v):
    """Vehicle predictors and right-hand side (1 − α_f)(−preload − K ũ − C ṽ) + α_f e_n − α_m M a_n."""
    predict(scheme, state.uv, state.vv, state.av, uvp, vvp)
    oaf = scheme.oaf
    for k in range(rhs_v.shape[0]):
        rhs_v[k] = -oaf * vehicle.preload[k]
    matvec_add(vehicle.k_ptr, vehicle.k_idx, vehicle.k_val, uvp, rhs_v, -oaf)
    matvec_add(vehicle.c_ptr, vehicle.c_idx, vehicle.c_val, vvp, rhs_v, -oaf)
    add_history(scheme, state.ev, state.mav, rhs_v)


@step_piece
def finish_vehicle(scheme, vehicle, state, uvp, vvp, av_new, work_v):
    """The vehicle's correctors, its recursion of e_n if generalised, and a_{n+1} stored (both models'
    track parts are their own: they run over their own rows)."""
    correct(scheme, uvp, vvp, av_new, state.uv, state.vv)
    if scheme.generalised:  # the vehicle keeps the recursion of e_n (tens of DOFs)
        for k in range(work_v.shape[0]):
            work_v[k] = 0.0
        matvec_add(vehicle.m_ptr, vehicle.m_idx, vehicle.m_val, av_new, work_v, 1.0)
        carry_balance(scheme, work_v, state.ev, state.mav)
    for k in range(av_new.shape[0]):
        state.av[k] = av_new[k]


@step_piece
def _beyond(x, first, step, stats):
    for k in range(x.shape[0]):
        if not abs(x[k]) < MAX_DISPLACEMENT:
            stats[2] = step
            stats[3] = first + k
            return NON_FINITE if not np.isfinite(x[k]) else RUNAWAY_DISPLACEMENT
    return OK


@step_piece
def check_displacements(step, state, n_wheels, stats):
    """Every :data:`CHECK_EVERY` steps: a non-finite or runaway displacement stops the run."""
    if step % CHECK_EVERY != 0:
        return OK
    status = _beyond(state.ut, n_wheels, step, stats)
    if status != OK:
        return status
    return _beyond(state.uv, n_wheels + state.ut.shape[0], step, stats)


@step_piece
def check_runaway(step, normal_force, static_load, force_factor, stats):
    """A normal force above ``force_factor`` × its static load is a runaway contact."""
    for j in range(static_load.shape[0]):
        if normal_force[j] > force_factor * static_load[j]:
            stats[2] = step
            stats[3] = j
            return RUNAWAY_CONTACT
    return OK


@step_piece
def count_iterations(stats, iterations):
    stats[0] += iterations
    if iterations > stats[1]:
        stats[1] = iterations


@step_piece
def keep_largest(step_max, worst, change, load, index):
    """(step_max, worst) updated with a Newton force change relative to its static load (NaN wins)."""
    rel = abs(change) / load
    if rel > step_max or not np.isfinite(rel):
        return rel, index
    return step_max, worst


@step_piece
def newton_verdict(step, iterations, step_max, worst, controls, normal_force, static_load, stats):
    """After a Newton update of step ``step``: (stop, status) — stop on a non-finite update or on convergence.

    ``step_max`` is the largest |Δf|/P of the update and ``worst`` its wheel; a converged step is
    checked for a runaway contact.
    """
    if not np.isfinite(step_max):
        stats[2] = step
        stats[3] = worst
        return True, NON_FINITE
    if step_max <= controls.tolerance:
        count_iterations(stats, iterations)
        return True, check_runaway(step, normal_force, static_load, controls.force_factor, stats)
    return False, OK


@step_piece
def newton_failed(step, iterations, worst, stats):
    """The status of a Newton iteration that ran out of iterations at step ``step``."""
    count_iterations(stats, iterations)
    stats[2] = step
    stats[3] = worst
    return NO_CONTACT_CONVERGENCE


@step_piece
def record(row, out, state):
    """Write the recorded DOFs (linear combinations of the state) into output row ``row``."""
    for r in range(out.kind.shape[0]):
        su = 0.0
        sv = 0.0
        sa = 0.0
        for q in range(out.dofs.shape[1]):
            w = out.weights[r, q]
            if w != 0.0:
                d = out.dofs[r, q]
                if out.kind[r] == 0:
                    su += w * state.ut[d]
                    sv += w * state.vt[d]
                    sa += w * state.at[d]
                else:
                    su += w * state.uv[d]
                    sv += w * state.vv[d]
                    sa += w * state.av[d]
        out.u[row, r] = su
        out.v[row, r] = sv
        out.a[row, r] = sa


@step_piece
def accumulate_energy(energy_state, dt, dissipation, power, creep_power):
    """Trapezoidal integrals of the dissipation, the contact power and (3D) the creep power.

    energy_state = (dissipated, contact work, vᵀCv, contact power[, creep work, creep power]).
    """
    energy_state[0] += 0.5 * dt * (energy_state[2] + dissipation)
    energy_state[1] += 0.5 * dt * (energy_state[3] + power)
    energy_state[2] = dissipation
    energy_state[3] = power
    if energy_state.shape[0] > 4:
        energy_state[4] += 0.5 * dt * (energy_state[5] + creep_power)
        energy_state[5] = creep_power


@step_piece
def vehicle_energies(vehicle, state):
    """The vehicle's kinetic energy ½vᵀMv, its strain energy and the gravity work g·u_v (J).

    The strain energy includes the potential (preload + g)·u_v of the constant loads: the vehicle
    is loaded by Q(F) − preload, the constant −preload (gravity and the suspension preloads of the
    rigid-track equilibrium) has the potential preload·u, gravity its own.
    """
    kinetic = 0.5 * quadratic(vehicle.m_ptr, vehicle.m_idx, vehicle.m_val, state.vv)
    strain = 0.5 * quadratic(vehicle.k_ptr, vehicle.k_idx, vehicle.k_val, state.uv)
    wg = 0.0
    pre = 0.0
    for k in range(state.uv.shape[0]):
        wg += vehicle.gravity[k] * state.uv[k]
        pre += (vehicle.preload[k] + vehicle.gravity[k]) * state.uv[k]
    return kinetic, strain + pre, wg


@step_piece
def hertz_potential(compression, hertz_g):
    """Energy stored in a Hertz contact, (2/5)·δ^{5/2}/G^{3/2} for δ > 0 (J)."""
    if compression > 0.0:
        return 0.4 * compression * compression * np.sqrt(compression) / hertz_g ** 1.5
    return 0.0


@step_piece
def store_energy(row, out, vehicle, state, track_kinetic, track_strain, contact_potential):
    """One recorded row of the energy balance: the track's and the vehicle's energies, the integrals."""
    kin_v, strain_v, gravity_work = vehicle_energies(vehicle, state)
    e = out.energy
    e[row, 0] = track_kinetic + kin_v
    e[row, 1] = track_strain + strain_v
    e[row, 2] = contact_potential
    e[row, 3] = out.energy_state[0]
    e[row, 4] = gravity_work
    e[row, 5] = out.energy_state[1]
    if e.shape[1] > 6:
        e[row, 6] = out.energy_state[4]
