"""The paper's sensitivity study on its own 3D model beside the vertical one (the report's §9).

``paper-sensitivity-3d`` (``studies.supplementary_specs``) is the bundled ``paper-sensitivity`` with
``model: "3d"``: the same 78 one-at-a-time runs of the 8-car train, its track responses on the left
rail's line (``rail.left.z@x=37.5``, …) and the right rail's displacement and acceleration beside
them. ``sensitivity_by_model`` computes, for both studies, what the report's §3 computes for the
vertical one (``analyses.sensitivity_figures``, ``three_levels``, ``sensitivity_findings``), with
the 3D responses named by their vertical equivalent where there is one, and writes it as JSON, so
the section (``model_comparison_text``) can be generated without the stores, which a 3D run of the
study makes expensive to keep (~2.5 CPU hours on this machine).

``python -m scripts.paper.model_comparison --store DIR [--out FILE]`` reads the newest completed
``paper-sensitivity`` and ``paper-sensitivity-3d`` in the store.
"""

from __future__ import annotations

import argparse
import json
import re
from pathlib import Path
from typing import Any

import numpy as np

from scripts.paper.analyses import sensitivity_figures, sensitivity_findings
from scripts.paper.studies import EXAMPLES, Study, find_study

REPO = Path(__file__).resolve().parent.parent.parent
DEFAULT_OUT = REPO / "docs" / "figures" / "paper" / "sensitivity_by_model.json"

#: The 3D study's name (a supplementary study of ``studies.supplementary_specs``).
SENSITIVITY_3D = "paper-sensitivity-3d"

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
    reference_peaks = {requested: float(entry[0, sens["reference"] - 1]) for requested, entry in (
        (requested, sens["windowed"][requested]["peak"] if requested in sens["windowed"] else sens["peak"][:, :, r])
        for r, requested in enumerate(sens["responses"]))}
    responses: dict[str, Any] = {}
    for r, requested in enumerate(sens["responses"]):
        name = vertical_equivalent(requested) if three_d else requested
        windowed = sens["windowed"].get(requested)
        delta = windowed["delta"] if windowed is not None else sens["delta"][:, :, r]
        peak = windowed["peak"] if windowed is not None else sens["peak"][:, :, r]
        responses[requested] = {
            "vertical_name": name,
            "window_s": list(windowed["window"]) if windowed is not None else None,
            "reference_peak": reference_peaks[requested],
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
        "integrator": study.spec.solver.scheme,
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
    return {"models": {"vertical": model_figures(vertical, levels), "3d": model_figures(three_d)}}


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--store", required=True, type=Path)
    parser.add_argument("--out", type=Path, default=DEFAULT_OUT)
    args = parser.parse_args(argv)
    found = {name: find_study(args.store, name) for name in (EXAMPLES["sensitivity"], SENSITIVITY_3D)}
    missing = [name for name, study_id in found.items() if study_id is None]
    if missing:
        parser.error(f"no completed {' or '.join(missing)} in {args.store}")
    figures = sensitivity_by_model(*(Study.open(args.store, found[name]) for name in found))
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(json.dumps(figures, indent=1, sort_keys=True) + "\n")
    print(args.out)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
