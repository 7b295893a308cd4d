"""The generalised-α time-stepping algebra that the vertical and the 3D kernels share.

The family of Chung & Hulbert (1993) in acceleration form; Newmark-β (α_m = α_f = 0) and HHT-α
(α_m = 0) are members. With the predictors

    ũ = u_n + Δt v_n + Δt²(½ − β) a_n,    ṽ = v_n + Δt(1 − γ) a_n,

the balance at t_{n+1−α} is solved for a_{n+1}:

    S a_{n+1} = (1 − α_f)(F_{n+1} − C ṽ − K ũ) + α_f e_n − α_m M a_n,
    S = (1 − α_m) M + (1 − α_f)(γΔt C + βΔt² K),

where e_n = F_n − C v_n − K u_n is carried by a recursion instead of a mat-vec
(:func:`carry_balance`), and the step ends with the correctors
u_{n+1} = ũ + βΔt² a_{n+1}, v_{n+1} = ṽ + γΔt a_{n+1}.

:class:`Scheme` is the kernels' typed bundle of these coefficients; :func:`predict`,
:func:`history_rhs`, :func:`correct` and :func:`carry_balance` are the compiled pieces of a step
that do not depend on the model (``tests/test_core_integrator.py`` runs them on a one-DOF
oscillator against the closed-form spectral radius and period).
"""

from __future__ import annotations

from typing import NamedTuple

from tbtss_core.dynamics.compiled import step_piece


class Scheme(NamedTuple):
    """Coefficients of one generalised-α scheme at one time step (the kernels' ``scheme`` bundle).

    Attributes
    ----------
    dt : float
        Time step, s.
    beta, gamma, alpha_m, alpha_f : float
        Chung & Hulbert's parameters (Newmark: α_m = α_f = 0).
    c1, c2 : float
        Δt²(½ − β) and Δt(1 − γ): the predictors' weights of a_n.
    bdt2, gdt : float
        βΔt² and γΔt: the correctors' weights of a_{n+1}.
    oaf : float
        1 − α_f.
    generalised : bool
        α_m ≠ 0 or α_f ≠ 0 (the history terms and the recursion of e_n are needed).
    """

    dt: float
    beta: float
    gamma: float
    alpha_m: float
    alpha_f: float
    c1: float
    c2: float
    bdt2: float
    gdt: float
    oaf: float
    generalised: bool


def make_scheme(coefficients: tuple[float, float, float, float], dt: float) -> Scheme:
    """The :class:`Scheme` bundle of (β, γ, α_m, α_f) (``SolverSpec.coefficients()``) at step ``dt``."""
    beta, gamma, am, af = (float(c) for c in coefficients)
    return Scheme(float(dt), beta, gamma, am, af, dt * dt * (0.5 - beta), dt * (1.0 - gamma), beta * dt * dt,
                  gamma * dt, 1.0 - af, am != 0.0 or af != 0.0)


def effective_matrix(scheme: Scheme, mass, damping, stiffness):
    """S = (1 − α_m) M + (1 − α_f)(γΔt C + βΔt² K) (dense or sparse; set-up work)."""
    return (1 - scheme.alpha_m) * mass + scheme.oaf * (scheme.gdt * damping + scheme.bdt2 * stiffness)


@step_piece
def predict(scheme, u, v, a, up, vp):
    """The predictors ũ = u + Δt v + Δt²(½ − β) a and ṽ = v + Δt(1 − γ) a (written to up, vp)."""
    dt = scheme.dt
    c1 = scheme.c1
    c2 = scheme.c2
    for k in range(u.shape[0]):
        up[k] = u[k] + dt * v[k] + c1 * a[k]
        vp[k] = v[k] + c2 * a[k]


@step_piece
def history_rhs(scheme, e, ma, rhs):
    """rhs = α_f e_n − α_m M a_n (zero for Newmark): the history part of the right-hand side."""
    if scheme.generalised:
        af = scheme.alpha_f
        am = scheme.alpha_m
        for k in range(rhs.shape[0]):
            rhs[k] = af * e[k] - am * ma[k]
    else:
        for k in range(rhs.shape[0]):
            rhs[k] = 0.0


@step_piece
def add_history(scheme, e, ma, rhs):
    """rhs += α_f e_n − α_m M a_n (generalised schemes only)."""
    if scheme.generalised:
        af = scheme.alpha_f
        am = scheme.alpha_m
        for k in range(rhs.shape[0]):
            rhs[k] += af * e[k] - am * ma[k]


@step_piece
def correct(scheme, up, vp, a, u, v):
    """The correctors u = ũ + βΔt² a_{n+1}, v = ṽ + γΔt a_{n+1}."""
    bdt2 = scheme.bdt2
    gdt = scheme.gdt
    for k in range(u.shape[0]):
        u[k] = up[k] + bdt2 * a[k]
        v[k] = vp[k] + gdt * a[k]


@step_piece
def carry_balance(scheme, ma_new, e, ma):
    """Advance e and M a: (1 − α_m) M a_{n+1} + α_m M a_n = (1 − α_f) e_{n+1} + α_f e_n.

    ``ma_new`` holds M a_{n+1}; on return ``e`` holds e_{n+1} and ``ma`` holds M a_{n+1}.
    """
    am = scheme.alpha_m
    af = scheme.alpha_f
    oaf = scheme.oaf
    for k in range(e.shape[0]):
        e[k] = ((1.0 - am) * ma_new[k] + am * ma[k] - af * e[k]) / oaf
        ma[k] = ma_new[k]

