"""The paper's studies on its own 3D model beside the vertical one (the report's §9 and §10).

- §9: ``paper-sensitivity-3d`` (``studies.supplementary_specs``) is the bundled ``paper-sensitivity``
  with ``model: "3d"`` at S1, S7, S13 of each factor (18 runs of the 8-car train), its track
  responses on the left rail's line (``rail.left.z@x=37.5``, …) and the right rail's displacement
  and acceleration beside them. ``sensitivity_by_model`` computes for both studies what §3 computes
  for the vertical one (``analyses.sensitivity_figures``, ``sensitivity_findings``), at the 3D
  study's levels, the 3D responses named by their vertical equivalent where there is one.
- §10: ``paper-case-3d`` is the case study's first ``studies.CASE_BY_MODEL_POINTS`` GP points on the
  3D model; ``case_by_model`` puts its bounds at the peaks beside the vertical model's over the same
  points (``paper-case-study``'s first n, or ``paper-case-vertical``).

The figures are written as JSON, so the sections (``model_comparison_text``) can be generated
without the stores, which the 3D runs make expensive to keep (~2 CPU minutes per 8-car run here).

``python -m scripts.paper.model_comparison --store DIR [--out FILE]`` reads the newest completed
studies of those names in the store.
"""

from __future__ import annotations

import argparse
import json
import re
from pathlib import Path
from typing import Any

import numpy as np

from scripts.paper.analyses import (
    bounds_at_peak,
    case_window,
    pdem_of_first_points,
    sensitivity_figures,
    sensitivity_findings,
)
from scripts.paper.markdown import integrator_text
from scripts.paper.studies import EXAMPLES, Study, find_study

REPO = Path(__file__).resolve().parent.parent.parent
DEFAULT_OUT = REPO / "docs" / "figures" / "paper" / "by_model.json"

#: The 3D study's name (a supplementary study of ``studies.supplementary_specs``).
SENSITIVITY_3D = "paper-sensitivity-3d"

#: The case study on the 3D model, and its vertical twin over the same points (``studies.supplementary_specs``).
CASE_3D, CASE_VERTICAL = "paper-case-3d", "paper-case-vertical"

#: The side whose line stands for the vertical model's half track.
SIDE = "left"

_SIDED = re.compile(r"^(?P<variable>\w+):(?P<part>rail|sleeper|ballast|subgrade)\.(?P<side>left|right)\.(?P<rest>.+)$")


def vertical_equivalent(requested: str) -> str | None:
    """The vertical model's name of a 3D response: the left line's track DOFs drop their side
    (``displacement:rail.left.z@x=37.5`` → ``displacement:rail.z@x=37.5``), the vehicle's names are
    the same in both models; the right line has none (None)."""
    match = _SIDED.match(requested)
    if match is None:
        return requested
    if match["side"] != SIDE:
        return None
    return f"{match['variable']}:{match['part']}.{match['rest']}"


def _as_vertical(sens: dict[str, Any]) -> dict[str, Any]:
    """``sensitivity_figures`` of a 3D study restricted to the responses with a vertical name, renamed."""
    keep = [(r, name) for r, requested in enumerate(sens["responses"])
            if (name := vertical_equivalent(requested)) is not None]
    index = [r for r, _ in keep]
    renamed = {sens["responses"][r]: name for r, name in keep}
    return {**sens, "responses": [name for _, name in keep], "peak": sens["peak"][:, :, index],
            "delta": sens["delta"][:, :, index],
            "windowed": {renamed[k]: v for k, v in sens["windowed"].items() if k in renamed}}


def _at_levels(sens: dict[str, Any], levels: list[int]) -> dict[str, Any]:
    """``sensitivity_figures`` restricted to some levels (every factor the same), Δ against the same reference."""
    reference = levels.index(sens["reference"] - 1) + 1
    return {**sens, "values": sens["values"][:, levels], "peak": sens["peak"][:, levels],
            "delta": sens["delta"][:, levels], "reference": reference,
            "windowed": {k: {**v, "peak": v["peak"][:, levels], "delta": v["delta"][:, levels]}
                         for k, v in sens["windowed"].items()}}


def common_levels(values: np.ndarray, of: np.ndarray) -> list[int]:
    """Indices of the levels ``values`` (factors × n) among the levels ``of`` (factors × m ≥ n): S1, S7,
    S13 of a 13-level study are the three levels of a 3-level one."""
    found = []
    for k in range(values.shape[1]):
        match = np.flatnonzero(np.all(np.isclose(of, values[:, k:k + 1], rtol=1e-12, atol=0.0), axis=0))
        if match.size == 0:
            raise ValueError(f"level {k + 1} of the 3D study is not a level of the vertical one")
        found.append(int(match[0]))
    return found


def model_figures(study: Study, levels: list[int] | None = None) -> dict[str, Any]:
    """One sensitivity study's figures in JSON terms (at ``levels`` only, if given): Δ at every level, the
    peaks at the reference, the findings of §3, the run's cost; 3D responses under their vertical name
    (the right line's apart)."""
    sens = sensitivity_figures(study)
    if levels is not None:
        sens = _at_levels(sens, levels)
    three_d = study.spec.model == "3d"
    comparable = _as_vertical(sens) if three_d else sens
    responses: dict[str, Any] = {}
    for r, requested in enumerate(sens["responses"]):
        name = vertical_equivalent(requested) if three_d else requested
        windowed = sens["windowed"].get(requested)
        delta = windowed["delta"] if windowed is not None else sens["delta"][:, :, r]
        peak = windowed["peak"] if windowed is not None else sens["peak"][:, :, r]
        responses[requested] = {
            "vertical_name": name,
            "window_s": list(windowed["window"]) if windowed is not None else None,
            "reference_peak": float(peak[0, sens["reference"] - 1]),   # every factor's reference run is one run
            "peak": np.asarray(peak).tolist(),
            "delta_percent": np.asarray(delta).tolist(),
        }
    times = study.run_times()
    return {
        "study_id": study.study_id,
        "model": study.spec.model,
        "train": study.spec.train.formation,
        "cars": len(study.spec.train.car_list()),
        "speed_kmh": study.spec.speed_kmh,
        "integrator": integrator_text(study.spec.solver),
        "irregularity_seed": study.spec.irregularity.seed,
        "factors": sens["factors"],
        "values": np.asarray(sens["values"]).tolist(),
        "reference_level": sens["reference"],
        "responses": responses,
        "findings": [list(f) for f in sensitivity_findings(comparable)],
        "simulations": times.get("simulations"),
        "median_seconds": times.get("median_seconds"),
        "simulation_hours": times.get("simulation_hours"),
        "wall_hours": times.get("wall_hours"),
    }


def sensitivity_by_model(vertical: Study, three_d: Study) -> dict[str, Any]:
    """Both studies' figures at the 3D study's levels (the vertical study may have more: its 13 levels
    hold the 3D study's S1, S7, S13); they must be the same study but for the model and the levels."""
    if vertical.spec.model == three_d.spec.model:
        raise ValueError(f"both studies are of the {vertical.spec.model} model")
    if vertical.spec.sensitivity_settings().factors != three_d.spec.sensitivity_settings().factors:
        raise ValueError("the two sensitivity studies vary different factors")
    levels = common_levels(three_d.array("sensitivity", "value"), vertical.array("sensitivity", "value"))
    # the levels by the vertical study's names (S1, S7, S13 of 13)
    return {"levels": [f"S{k + 1}" for k in levels],
            "models": {"vertical": model_figures(vertical, levels), "3d": model_figures(three_d)}}


def by_model(store_dir: Path) -> dict[str, Any]:
    """The figures of every pair the store holds: ``sensitivity`` (``sensitivity_by_model``) and ``case``
    (``case_by_model``, with ``paper-case-study`` as the vertical study if it is there, else
    ``paper-case-vertical``)."""
    def opened(*names: str) -> Study | None:
        study_id = next((i for name in names if (i := find_study(store_dir, name)) is not None), None)
        return None if study_id is None else Study.open(store_dir, study_id)

    out: dict[str, Any] = {}
    vertical, three_d = opened(EXAMPLES["sensitivity"]), opened(SENSITIVITY_3D)
    if vertical is not None and three_d is not None:
        out["sensitivity"] = sensitivity_by_model(vertical, three_d)
    vertical, three_d = opened(EXAMPLES["case"], CASE_VERTICAL), opened(CASE_3D)
    if vertical is not None and three_d is not None:
        out["case"] = case_by_model(vertical, three_d)
    return out


def case_by_model(vertical: Study, three_d: Study) -> dict[str, Any]:
    """The case study's bounds at the peaks (``analyses.bounds_at_peak``) on both models, over the same
    GP points: the 3D study's n stored points, and the vertical study's first n (the GP set is nested,
    so a larger vertical study gives its first n points' PDEM, ``analyses.pdem_of_first_points``)."""
    if vertical.spec.model == three_d.spec.model:
        raise ValueError(f"both studies are of the {vertical.spec.model} model")
    n = three_d.spec.design.n
    if (vertical.spec.design.method, vertical.spec.design.seed) != (three_d.spec.design.method,
                                                                    three_d.spec.design.seed) \
            or vertical.spec.design.n < n or vertical.spec.random_parameters != three_d.spec.random_parameters:
        raise ValueError("the two case studies do not share their first points")
    out: dict[str, Any] = {"n": n, "models": {}}
    for label, study in (("vertical", vertical), ("3d", three_d)):
        time = study.time("pdem")
        responses = {}
        for requested in study.spec.responses:
            name = vertical_equivalent(requested) if study.spec.model == "3d" else requested
            if name is None:
                continue
            window = case_window(study, requested)
            if study.spec.design.n == n:
                stats = study.statistics("pdem", requested)
            else:
                pdem = pdem_of_first_points(study, requested, n)
                stats = {b: getattr(pdem, b) for b in ("mean", "std", "lower", "upper")}
            responses[name] = {"requested": requested, "window_s": list(window),
                               "at_peak": bounds_at_peak(stats, time, window)}
        times = study.run_times()
        out["models"][label] = {"study_id": study.study_id, "model": study.spec.model, "design_n": study.spec.design.n,
                                "responses": responses, "median_seconds": times.get("median_seconds"),
                                "p_target": study.spec.pdem.p_target}
    return out


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--store", required=True, type=Path)
    parser.add_argument("--out", type=Path, default=DEFAULT_OUT)
    args = parser.parse_args(argv)
    figures = by_model(args.store)
    if "sensitivity" not in figures and "case" not in figures:
        parser.error(f"no completed pair of {EXAMPLES['sensitivity']} and {SENSITIVITY_3D}, or of a vertical case study "
                     f"and {CASE_3D}, in {args.store}")
    # a store holding one pair keeps the other pair's figures as they were written
    written = json.loads(args.out.read_text()) if args.out.exists() else {}
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(json.dumps({**written, **figures}, indent=1, sort_keys=True) + "\n")
    print(args.out)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
