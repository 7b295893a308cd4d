"""Where a 3D time step's CPU time goes: the kernel's own pieces, each timed alone, mid-run.

``step_costs.py`` times re-implemented pieces of a step; this module calls the 3D kernel's own
compiled pieces (``dynamics/newmark3d.py``) on the run's own bundles and work arrays, after the
run has advanced ``start_step`` steps (the train on the zone): each piece repeated ``repeats``
times at that step, and the whole step over ``repeats`` consecutive steps. Newton is timed from
the previous step's forces (its real starting point), so its iteration count is the run's.

Run it with ``python -m tbtss_core.step_costs_3d [formation] [start_step] [repeats]``.
"""

from __future__ import annotations

import os
import sys
import time

import numpy as np
from numba import njit

from tbtss_core.dynamics import newmark3d as k3
from tbtss_core.dynamics.banded import backward_rows_any, forward_any
from tbtss_core.dynamics.kernel import State
from tbtss_core.dynamics.loop import integrate

#: Names of the pieces :func:`_run_piece` times, in its order.
PIECES = ("predict (predictors, force pass, three forward substitutions, vehicle)", "forward S_vert",
          "forward S_lat", "forward A", "backward S_vert", "backward S_lat", "backward A",
          "force pass K u + C v", "rail windows (from the unit responses)", "influence between wheelsets",
          "self sensitivities", "Newton with creep (from the previous step's forces)",
          "unit responses of every wheelset (on entering a rail element)")


@njit(cache=True)
def _run_piece(piece, n, repeats, scheme, controls, track, vehicle, cars, wheels, state, w, stats, force0):
    """Repeat one piece of the step at step n; returns the Newton iterations summed (piece 11)."""
    t = track
    o0, o1, o2, o3 = t.offsets[0], t.offsets[1], t.offsets[2], t.offsets[3]
    iterations = 0
    for _ in range(repeats):
        if piece == 0:
            k3._predict_3d(scheme, track, vehicle, cars, state, w)
        elif piece == 1:
            forward_any(t.rows0, w.rhs[o0:o1], w.y[o0:o1], w.counter)
        elif piece == 2:
            forward_any(t.rows1, w.rhs[o1:o2], w.y[o1:o2], w.counter)
        elif piece == 3:
            forward_any(t.rows2, w.rhs[o2:o3], w.y[o2:o3], w.counter)
        elif piece == 4:
            backward_rows_any(t.rows0, t.inv0, w.y[o0:o1], w.work_t[o0:o1], w.counter)
        elif piece == 5:
            backward_rows_any(t.rows1, t.inv1, w.y[o1:o2], w.work_t[o1:o2], w.counter)
        elif piece == 6:
            backward_rows_any(t.rows2, t.inv2, w.y[o2:o3], w.work_t[o2:o3], w.counter)
        elif piece == 7:
            k3.internal_forces_3d(t.beam_dof0, t.beam_k, t.beam_c, t.tors_dof, t.tors_k, t.tors_c, t.rail_damped,
                                  t.s1_i, t.s1_k, t.s1_c, t.s2_a, t.s2_b, t.s2_ca, t.s2_cb, t.s2_k, t.s2_c, t.s4_i,
                                  t.s4_coef, t.s4_k, t.s4_c, w.up, w.vp, w.work_t, -scheme.oaf)
        elif piece == 8:
            k3._rail_windows(n, scheme, controls.speed, controls.energy, track, wheels, w)
        elif piece == 9:
            k3._influence(wheels, w)
        elif piece == 10:
            k3._self_sensitivity(scheme, controls.speed, wheels, cars, w)
        elif piece == 11:
            for a in range(force0.shape[0]):
                for b in range(force0.shape[1]):
                    state.force[a, b] = force0[a, b]
            before = stats[0]
            k3._newton_3d(n, scheme, controls, cars, wheels, state.force, w, stats)
            iterations += stats[0] - before
        elif piece == 12:
            for k in range(wheels.ws_dof.shape[0]):
                k3._unit_responses(k, track, w)
    return iterations


@njit(cache=True)
def _steps(n0, n1, scheme, controls, track, vehicle, cars, wheels, state, w, stats):
    for n in range(n0, n1):
        k3.step(n, scheme, controls, track, vehicle, cars, wheels, state, w, stats)


def _copy(state: State) -> State:
    return State(*[a.copy() for a in state])


def step_breakdown_3d(spec: dict, start_step: int = 10000, repeats: int = 2000) -> dict:
    """CPU µs per call of each piece of the 3D step and of the whole step (one warm pass each).

    Returns
    -------
    dict
        ``pieces`` {name: µs}, ``step`` (µs per consecutive step), ``newton_iterations`` (per step
        at ``start_step``), ``track_system_dofs``, ``bandwidths``, ``windows``, ``load``.
    """
    from tbtss_core import SimulationSpec, build_model
    from tbtss_core.dynamics.simulate import start_output

    load_before = os.getloadavg()
    model = build_model(SimulationSpec.model_validate(spec))
    run = model.start(None)
    out = start_output(model, run)
    start_step = min(start_step, model.n_steps - repeats - 3)
    integrate(0, start_step, *run.arguments, run.state, out)
    scheme, controls, track, vehicle, cars, wheels = run.arguments
    state = run.state
    force0 = state.force.copy()
    w = k3._allocate_3d(track, wheels, state.ut.shape[0], state.uv.shape[0])
    stats = np.zeros(5, dtype=np.int64)
    _steps(start_step, start_step + 1, scheme, controls, track, vehicle, cars, wheels, _copy(state), w, stats)
    pieces: dict[str, float] = {}
    newton_iterations = 0.0
    for p, name in enumerate(PIECES):
        args = (scheme, controls, track, vehicle, cars, wheels, state, w, stats, force0)
        _run_piece(p, start_step, 2, *args)
        t0 = time.process_time()
        iterations = _run_piece(p, start_step, repeats, *args)
        pieces[name] = (time.process_time() - t0) / repeats * 1e6
        if p == 11:
            newton_iterations = iterations / repeats
        if p == 0:  # the windows, influence and sensitivities of the (re-)predicted state
            k3._rail_windows(start_step, scheme, controls.speed, controls.energy, track, wheels, w)
            k3._influence(wheels, w)
            k3._self_sensitivity(scheme, controls.speed, wheels, cars, w)
    moving = _copy(state)
    w = k3._allocate_3d(track, wheels, state.ut.shape[0], state.uv.shape[0])
    _steps(start_step, start_step + 2, scheme, controls, track, vehicle, cars, wheels, moving, w, stats)
    t0 = time.process_time()
    _steps(start_step + 2, start_step + 2 + repeats, scheme, controls, track, vehicle, cars, wheels, moving, w, stats)
    whole = (time.process_time() - t0) / repeats * 1e6
    lay = model.track.layout
    return {"pieces": pieces, "step": whole, "newton_iterations": newton_iterations,
            "steps_per_element": lay.element_length / (model.spec.speed * model.spec.solver.dt),
            "track_system_dofs": [int(model.track.offsets[s + 1] - model.track.offsets[s]) for s in range(3)],
            "factor_widths": [int(track.rows0.shape[1] - 1), int(track.rows1.shape[1] - 1),
                              int(track.rows2.shape[1] - 1)],
            "windows": [int(x) for x in track.windows], "start_step": start_step, "repeats": repeats,
            "load": {"before": load_before, "after": os.getloadavg()}}


def main(argv: list[str] | None = None) -> int:
    argv = sys.argv[1:] if argv is None else argv
    formation = argv[0] if argv else "1M1T"
    start_step = int(argv[1]) if len(argv) > 1 else 10000
    repeats = int(argv[2]) if len(argv) > 2 else 2000
    spec = {"model": "3d", "train": formation, "speed_kmh": 250.0, "irregularity": {"spectrum": "german-low"}}
    fig = step_breakdown_3d(spec, start_step, repeats)
    for name, us in fig["pieces"].items():
        print(f"{name:75s} {us:8.2f} µs")
    print(f"{'the whole step (consecutive steps)':75s} {fig['step']:8.2f} µs")
    print({k: v for k, v in fig.items() if k not in ("pieces", "step")})
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
