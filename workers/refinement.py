"""Adaptive refinement in the pipeline: the rounds of a study with ``design.target_error``.

The store is pre-sized to the largest round (``design.round_sizes()[-1]`` points, theta of every
nested point written by the ``design`` stage); its point chunks divide every round's size and
``points_per_task`` (:func:`point_chunk`), so each simulate task owns whole chunks of one round.
The graph (``workers/graph.py``) runs the simulate tasks of rounds 0 and 1 at once (round 0 has no
estimate: it always goes on), then for r = 1, 2, …: the ``refine`` task of round r, which solves PDEM with
round r's and round r − 1's points, takes the error estimate of ``tbtss_core.probability.refinement``
(the largest over the responses) and decides: continue, or stop — the target met or the last round
run — marking the points no round will use ``not_needed`` (status 3); the simulate tasks of round
r + 1's new points (``sizes[r]:sizes[r+1]``) wait for it and run only if it went on. The ``pdem`` stage then
solves the last round and stores the estimate beside every statistic.

The group ``refinement`` holds one row per round (``n_points``, ``new_points``, ``std_estimate``,
``pdf_estimate`` per response) and, in its attribute ``state`` (JSON), the round being run, the
decisions and whether it stopped. Only the ``design`` task and the ``refine`` tasks write it, one
after the other (each round task depends on the previous one), so the read-modify-write of the
attribute is safe. A resumed study plans only the rounds not yet decided and the chunks still
pending: a stored point is never simulated again.
"""

from __future__ import annotations

import json
import math
import time
from pathlib import Path
from types import SimpleNamespace
from typing import Any

import numpy as np
import xarray as xr

from workers import labels, store
from workers.context import Layout, StudyContext, layout_for
from workers.study_spec import StudySpec

GROUP = "refinement"


def refining(spec: StudySpec) -> bool:
    """Whether the study refines its point set in rounds."""
    return spec.analysis in ("pdem", "verification") and spec.design is not None and spec.design.refining


def sizes_of(spec: StudySpec) -> list[int]:
    """The number of points of every round."""
    return spec.design.round_sizes()


def point_chunk(spec: StudySpec, n: int) -> int:
    """Points per chunk of the ``points`` group: ``points_per_task`` (at most n), or for a refining
    study the largest divisor of it and of every round's size (a task never shares a chunk)."""
    if not refining(spec):
        return min(spec.points_per_task, n)
    return math.gcd(spec.points_per_task, *sizes_of(spec))


def round_batches(spec: StudySpec) -> list[list[tuple[int, int]]]:
    """Per round, the (start, stop) ranges of its simulate tasks (its new points, ``points_per_task`` each)."""
    sizes, size = sizes_of(spec), spec.points_per_task
    starts = [0, *sizes[:-1]]
    return [[(a, min(a + size, stop)) for a in range(start, stop, size)] for start, stop in zip(starts, sizes,
                                                                                               strict=True)]


# --------------------------------------------------------------------------- the group
def write_template(path: Path, layout: Layout) -> None:
    """The ``refinement`` group (written by the ``design`` stage) and its first round's state."""
    import dask.array as da

    spec = layout.spec
    sizes = sizes_of(spec)
    nr, rounds = len(layout.responses), len(sizes)
    new = np.diff([0, *sizes])
    data = {
        "n_points": (("round",), np.array(sizes), {"units": "1", "long_name": "points of the round's nested set"}),
        "new_points": (("round",), new, {"units": "1", "long_name": "points the round adds (simulated once each)"}),
        "std_estimate": (("round", "response"), da.full((rounds, nr), np.nan, chunks=(1, nr)),
                         {"units": "1", "long_name": "estimated error of the std: max_t of its moving-maximum "
                                                     "round-to-round difference / max_t std (NaN: round 0, or not run)"}),
        "pdf_estimate": (("round", "response"), da.full((rounds, nr), np.nan, chunks=(1, nr)),
                         {"units": "1", "long_name": "estimated L1 error of the PDF: max over the PDF times of the "
                                                     "round-to-round L1 distance (NaN: round 0, or not run)"}),
    }
    coords = {"round": ("round", np.arange(rounds), {"units": "1", "long_name": "refinement round"}),
              **labels.name_coordinates("response", layout.responses, layout.snapped_responses)}
    dataset = xr.Dataset(data, coords=coords)
    target = spec.design.target_error
    dataset.attrs.update({"long_name": "adaptive refinement: the rounds and their error estimates",
                          "target_std": target.std if target.std is not None else "none",
                          "target_pdf_l1": target.pdf_l1 if target.pdf_l1 is not None else "none",
                          "max_points": spec.design.max_points, "method": spec.design.method,
                          "state": store.json_attr(_first_state(sizes))})
    store.write_template(path, GROUP, dataset)


def _first_state(sizes: list[int]) -> dict[str, Any]:
    """Round 0 has no estimate and always goes on (``next_round``): rounds 0 and 1 are simulated at once."""
    return {"round": 1, "n_points": sizes[1], "stopped": False, "reason": "",
            "rounds": [{"round": 0, "n_points": sizes[0], "new_points": sizes[0], "std_estimate": None,
                        "pdf_estimate": None, "decision": "first round: no estimate yet"}]}


def read_state(path: Path) -> dict[str, Any] | None:
    """The refinement's state (None: the study does not refine, or its design has not run)."""
    if not store.has_group(path, GROUP):
        return None
    return json.loads(store.open_group(path, GROUP).attrs["state"])


def current_round(path: Path) -> int:
    """The round the refinement has reached (-1 before the design)."""
    state = read_state(path)
    return -1 if state is None else int(state["round"])


# --------------------------------------------------------------------------- the round task
def _worst(estimates: list) -> SimpleNamespace:
    """The largest estimate over the responses (what ``next_round`` compares with the target)."""
    return SimpleNamespace(std_relative=max(e.std_relative for e in estimates),
                           pdf_max=max(e.pdf_max for e in estimates))


def round_task(ctx: StudyContext, index: int, *_after: Any, skip_done: bool = True) -> dict[str, Any]:
    """Stage ``refine`` of round ``index`` ≥ 1: the error estimate against round ``index - 1`` and the decision.

    Returns
    -------
    dict
        ``round``, ``n_points``, ``std_estimate`` / ``pdf_estimate`` (largest over the responses),
        ``decision``, ``next_points`` (None: stopped); or ``skipped`` with the reason.
    """
    from tbtss_core.probability.refinement import error_estimate, next_round
    from workers import analysis

    path, spec, started = ctx.location, ctx.spec, time.perf_counter()
    out = {"stage": "refine", "round": index}
    state = read_state(path)
    if state is None:
        return {**out, "skipped": "no refinement state"}
    if skip_done and (state["round"] > index or (state["round"] == index and state["stopped"])):
        return {**out, "skipped": "done"}
    if state["stopped"] or state["round"] < index:
        return {**out, "skipped": f"the refinement is at round {state['round']}"
                                  f"{' (stopped)' if state['stopped'] else ''}"}
    sizes = sizes_of(spec)
    n, n_previous = sizes[index], sizes[index - 1]
    reason = analysis._gate(ctx, path, ("points",), n)    # the analysis tasks' gate, on the round's points
    if reason:
        return {**out, "skipped": reason}
    status = store.point_status(path, "points")
    layout = layout_for(spec)
    estimates = []
    for response in layout.responses:
        current, z = analysis.solve_response(path, spec, layout, response, n)
        previous, _ = analysis.solve_response(path, spec, layout, response, n_previous)
        estimates.append(error_estimate(current, previous, z))
    decision = next_round(n, sizes, _worst(estimates), spec.design.target_error.as_target())
    row = {"round": slice(index, index + 1)}
    store.write_region(path, GROUP, {
        "std_estimate": (("round", "response"), np.array([[e.std_relative for e in estimates]])),
        "pdf_estimate": (("round", "response"), np.array([[e.pdf_max for e in estimates]]))}, row)
    worst = _worst(estimates)
    record = {"round": index, "n_points": n, "new_points": n - n_previous, "std_estimate": worst.std_relative,
              "pdf_estimate": worst.pdf_max, "decision": decision.reason}
    rounds = [r for r in state["rounds"] if r["round"] < index] + [record]
    used = decision.next_n or n
    # the assigned probabilities of the round now in force: 1/n for its points, 0 for the others
    probability = np.where(np.arange(status.size) < used, 1.0 / used, 0.0)
    store.write_region(path, "points", {"probability": (("point",), probability)}, {"point": slice(None)})
    if decision.next_n is None:
        if n < status.size:   # whole chunks: every round's size is a multiple of the chunk (point_chunk)
            rest = np.full(status.size - n, store.STATUS_NOT_NEEDED, dtype=np.int8)
            store.write_region(path, "points", {"status": (("point",), rest)}, {"point": slice(n, status.size)})
        new_state = {**state, "round": index, "n_points": n, "stopped": True, "reason": decision.reason,
                     "rounds": rounds}
    else:
        new_state = {**state, "round": index + 1, "n_points": decision.next_n, "stopped": False, "reason": "",
                     "rounds": rounds}
    store.update_group_attrs(path, GROUP, state=store.json_attr(new_state))
    return {**out, "n_points": n, "std_estimate": worst.std_relative, "pdf_estimate": worst.pdf_max,
            "decision": decision.reason, "next_points": decision.next_n, "seconds": time.perf_counter() - started}


def summarise(path: Path) -> dict[str, Any]:
    """The refinement's rounds and outcome for the summary (empty when the study does not refine)."""
    state = read_state(path)
    if state is None:
        return {}
    attrs = store.open_group(path, GROUP).attrs
    target = {k: (None if attrs[f"target_{k}"] == "none" else float(attrs[f"target_{k}"])) for k in ("std", "pdf_l1")}
    return {"refinement": {"target_error": target, "max_points": int(attrs["max_points"]),
                           "rounds": state["rounds"], "n_points": state["n_points"], "stopped": state["stopped"],
                           "reason": state["reason"]}}
