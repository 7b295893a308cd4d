"""The paper studies in a store: the bundled examples, the supplementary runs the report needs, and
``Study`` / ``Stores``, which open them for reading."""

from __future__ import annotations

import copy
import datetime as _dt
import json
import sys
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from workers import store
from workers.context import layout_for
from workers.examples import example_data
from workers.study_spec import StudySpec, validate_spec

#: The bundled paper examples, by role.
EXAMPLES = {"verification": "paper-verification", "sensitivity": "paper-sensitivity", "case": "paper-case-study"}


#: Irregularity seeds of the spread runs (2021, the sample of the paper studies, is the main sensitivity study).
SPREAD_SEEDS = (1, 2, 3, 4, 5, 6, 7, 8)


#: PDEM sizes evaluated from the nested GP sets.
VERIFICATION_SIZES = (25, 50, 100, 200, 400)


CASE_SIZES = (50, 100, 200, 400, 800)


#: Points of the alternative-reading case studies (nested GP: compared with the base at this n).
ALTERNATIVE_POINTS = 50


#: Points of the case study on the 3D model and of its vertical twin (§10; a 3D run of the 8-car train
#: is ~2 CPU minutes here, so the 800 points would be ~26 CPU hours).
CASE_BY_MODEL_POINTS = 25


def _alternative_track(data: dict) -> dict:
    """k_b, c_b, k_s, c_s read as acting per rail seat (parameters.md §1.6): per sleeper, twice the value."""
    track = data.setdefault("track", {})
    from tbtss_core.presets import TRACK_DEFAULTS

    for name in ("ballast_stiffness", "ballast_damping", "subgrade_stiffness", "subgrade_damping"):
        track[name] = 2.0 * TRACK_DEFAULTS[name]
    from tbtss_core.probability import RandomParameters

    # a sensitivity study takes its ranges from random_parameters (Table 1 when it has none)
    rp = data.setdefault("random_parameters", {})
    defaults = RandomParameters(n_sections=4)
    for name in ("k_b", "c_b", "k_s", "c_s"):
        base = defaults.type_spec(name)
        entry = dict(rp.get(name, {}))
        entry.update(range_min=2 * base.range_min, range_max=2 * base.range_max)
        entry.pop("mean", None)
        entry.pop("std", None)
        rp[name] = entry
    return data


#: parameters.md §2.2 (the ICE-type set of Chinese train-bridge codes), motor-car suspension on every
#: car (the coach's suspension values in that source look swapped), as overrides of the CRH3 presets.
_ALTERNATIVE_CARS = {
    "M": {"preset": "crh3-motor", "body_mass": 48000.0, "body_pitch_inertia": 2.7e6, "bogie_mass": 3200.0,
          "bogie_pitch_inertia": 7200.0, "wheelset_mass": 2400.0, "primary_stiffness": 1.04e6,
          "primary_damping": 5.0e4, "secondary_stiffness": 4.0e5, "secondary_damping": 6.0e4},
    "T": {"preset": "crh3-trailer", "body_mass": 44000.0, "body_pitch_inertia": 2.7e6, "bogie_mass": 2400.0,
          "bogie_pitch_inertia": 5400.0, "wheelset_mass": 2400.0, "primary_stiffness": 1.04e6,
          "primary_damping": 5.0e4, "secondary_stiffness": 4.0e5, "secondary_damping": 6.0e4},
}


def _alternative_vehicle(data: dict) -> dict:
    formation = data["train"]
    data["train"] = {"cars": [dict(_ALTERNATIVE_CARS[letter]) for letter in formation]}
    return data


def _without_ballast_shear(data: dict) -> dict:
    """The ballast shear springs k_w, c_w between neighbouring blocks off (their value is no table's)."""
    data.setdefault("track", {})["ballast_shear"] = False
    return data


ALTERNATIVES = {
    "track": ("k_b, c_b, k_s, c_s per rail seat instead of per sleeper (parameters.md §1.6)", _alternative_track),
    "vehicle": ("the ICE-type vehicle set of parameters.md §2.2 instead of §2.5", _alternative_vehicle),
    "shear": ("without the ballast shear springs k_w, c_w between neighbouring blocks (their value is not from a "
              "table: parameters.md §1.7)", _without_ballast_shear),
}


def _on_left_line(requested: str) -> str:
    """A vertical model's track response on the 3D model's left rail line (``rail.z@x`` → ``rail.left.z@x``)."""
    variable, target = requested.split(":")
    part, rest = target.split(".", 1)
    return requested if part.startswith("car") else f"{variable}:{part}.left.{rest}"


def supplementary_specs() -> dict[str, dict]:
    """The studies the report needs beside the three examples: name → spec (dict).

    - ``paper-seed-N``: k_s and c_s at S1, S7, S13 over another irregularity sample (seed N); its S7
      case is the deterministic run at the Table-2 means;
    - ``paper-smooth``: the six factors at S1, S7, S13 without irregularity (the quasi-static part);
    - ``paper-sensitivity-3d``: the six factors at S1, S7, S13 on the 3D model (the paper's), for §9
      (``model_comparison``; 18 runs of ~2 CPU minutes: the 78 would take ~2.5 CPU hours here);
    - ``paper-case-3d`` / ``paper-case-vertical``: the case study's first ``CASE_BY_MODEL_POINTS``
      GP points on either model (§10);
    - ``paper-alt-KEY-case`` / ``paper-alt-KEY-ks``: the case study with its first
      ``ALTERNATIVE_POINTS`` GP points, and k_s, c_s at S1, S7, S13, under an alternative reading
      of the missing tables (``ALTERNATIVES``); ``paper-alt-KEY-smooth``: k_s, c_s under it on smooth track.
    """
    case = example_data(EXAMPLES["case"])
    sensitivity = example_data(EXAMPLES["sensitivity"])
    specs: dict[str, dict] = {}

    def three_levels(data: dict, name: str, description: str, factors: list[str]) -> None:
        data.update(name=name, description=description)
        data["sensitivity"] = {"factors": factors, "n_levels": 3}
        specs[name] = data

    for seed in SPREAD_SEEDS:
        data = copy.deepcopy(sensitivity)
        data["irregularity"] = {**data["irregularity"], "seed": seed}
        three_levels(data, f"paper-seed-{seed}", f"k_s and c_s at S1, S7, S13 over irregularity seed {seed}",
                     ["k_s", "c_s"])
    data = copy.deepcopy(sensitivity)
    data["irregularity"] = {"spectrum": "none"}
    three_levels(data, "paper-smooth", "the six factors at S1, S7, S13 on smooth track", list(sensitivity["sensitivity"]
                                                                                             ["factors"]))
    data = copy.deepcopy(sensitivity)
    data.update(name="paper-sensitivity-3d", model="3d",
                description="Paper Section 3.2 on the paper's 3D model: the six factors of paper-sensitivity at S1, S7, "
                            "S13, the track responses on the left rail's line and the right rail's beside them")
    data["sensitivity"] = {**data["sensitivity"], "n_levels": 3}
    data["responses"] = [_on_left_line(r) for r in data["responses"]] + [
        r.replace(".left.", ".right.") for r in map(_on_left_line, data["responses"]) if ":rail." in r]
    specs[data["name"]] = data
    for model in ("3d", "vertical"):
        data = copy.deepcopy(case)
        data.update(name=f"paper-case-{model}", model=model,
                    description=f"Case study on the {model} model, its first {CASE_BY_MODEL_POINTS} GP points (§10)")
        data["design"] = {**data["design"], "n": CASE_BY_MODEL_POINTS}
        if model == "3d":
            data["responses"] = [_on_left_line(r) for r in data["responses"]]
        specs[data["name"]] = data
    for key, (text, change) in ALTERNATIVES.items():
        data = change(copy.deepcopy(case))
        data.update(name=f"paper-alt-{key}-case", description=f"Case study, {ALTERNATIVE_POINTS} GP points, {text}")
        data["design"] = {**data["design"], "n": ALTERNATIVE_POINTS}
        specs[data["name"]] = data
        three_levels(change(copy.deepcopy(sensitivity)), f"paper-alt-{key}-ks", f"k_s and c_s at S1, S7, S13, {text}",
                     ["k_s", "c_s"])
        smooth = change(copy.deepcopy(sensitivity))
        smooth["irregularity"] = {"spectrum": "none"}
        three_levels(smooth, f"paper-alt-{key}-smooth", f"k_s and c_s at S1, S7, S13 on smooth track, {text}",
                     ["k_s", "c_s"])
    return {name: validate_spec(data).model_dump(mode="json") for name, data in specs.items()}


def run_missing(store_dir: Path, names: list[str] | None = None) -> None:
    """Run, on one local cluster, the supplementary studies not yet completed in the store."""
    from workers import runner
    from workers.cluster import connect

    specs = supplementary_specs()
    todo = [name for name in (names or specs) if find_study(store_dir, name) is None]
    if not todo:
        print("every supplementary study is in the store", file=sys.stderr)
        return
    with connect(None, None) as client:
        for name in todo:
            study_id = runner.create_study(specs[name], store_dir)
            print(f"running {study_id}", file=sys.stderr)
            summary = runner.wait(runner.submit(client, store_dir, study_id), None, store_dir)
            print(f"  {summary['status']}", file=sys.stderr)


def find_study(store_dir: Path, name: str, completed: bool = True) -> str | None:
    """Id of the newest completed study of that name (of any status with ``completed=False``), or None."""
    for study_id in store.list_studies(store_dir):
        attrs = store.read_attrs(store.study_path(store_dir, study_id))
        if attrs.get("name") == name and (attrs.get("status") == "completed" or not completed):
            return study_id
    return None


@dataclass
class Study:
    """A stored study opened for the report."""

    study_id: str
    path: Path
    spec: StudySpec
    attrs: dict[str, Any]
    _layout: Any = field(default=None, repr=False)
    _status: dict[str, np.ndarray] = field(default_factory=dict, repr=False)

    @classmethod
    def open(cls, store_dir: Path, study_id: str) -> Study:
        path = store.existing_study_path(store_dir, study_id)
        attrs = store.read_attrs(path)
        return cls(study_id, path, validate_spec(json.loads(attrs["spec"])), attrs)

    @property
    def complete(self) -> bool:
        """Whether the run finished (every point and every analysis stage)."""
        return self.attrs.get("status") == "completed"

    def point_status(self, group: str) -> np.ndarray:
        """Status of the group's points, read once: every number of a running study is of one snapshot."""
        if group not in self._status:
            self._status[group] = store.point_status(self.path, group)
        return self._status[group]

    def progress(self) -> dict[str, tuple[int, int]]:
        """Completed and total simulations of each point group (``points``, ``mcs_points``)."""
        out = {}
        for group in ("points", "mcs_points"):
            status = self.point_status(group)
            if status.size:
                out[group] = (int((status == store.STATUS_OK).sum()), int(status.size))
        return out

    def progress_text(self) -> str:
        """'status running: 312 of 800 points, …' for a study that is not complete."""
        names = {"points": "points", "mcs_points": "MCS samples"}
        parts = [f"{done} of {total} {names[group]}" for group, (done, total) in self.progress().items()]
        return f"status {self.attrs.get('status', '?')}: " + ", ".join(parts) + " done"

    @property
    def layout(self):
        if self._layout is None:
            self._layout = layout_for(self.spec)
        return self._layout

    @property
    def responses(self) -> list[str]:
        """Snapped response names (the DOF the model recorded, with its actual x), in the spec's order;
        the store labels the responses with the spec's own names (``self.spec.responses``)."""
        return list(json.loads(self.attrs["responses"]).values())

    def index(self, requested: str) -> int:
        return self.spec.responses.index(requested)

    def array(self, group: str, name: str, selection: Any = slice(None)) -> np.ndarray:
        return store.read_array(self.path, group, name, selection)

    def time(self, group: str = "points") -> np.ndarray:
        return self.array(group, "time")

    def history(self, requested: str, points: Any = slice(None), group: str = "points") -> np.ndarray:
        """Display-rate histories (n, nt) of a response."""
        variable, column = self.layout.response_index(self.layout.requested_to_resolved[requested])
        return self.array(group, variable, (points, slice(None), column))

    def statistics(self, group: str, requested: str) -> dict[str, np.ndarray]:
        k = self.index(requested)
        names = ["mean", "std", "lower", "upper"]
        if group == "mcs":
            names += ["mean_standard_error", "std_standard_error"]
        return {name: self.array(group, name, k) for name in names}

    def run_times(self) -> dict[str, float]:
        """Wall time of the run (created → finished) and the points' simulation seconds."""
        out: dict[str, float] = {}
        start, end = self.attrs.get("started_at"), self.attrs.get("finished_at")
        if start and end:
            out["wall_hours"] = (_parse_time(end) - _parse_time(start)).total_seconds() / 3600
        seconds = []
        for group in ("points", "mcs_points"):
            if store.has_array(self.path, group, "wall_seconds"):
                done = self.point_status(group) == store.STATUS_OK
                seconds.append(self.array(group, "wall_seconds")[done])
        if seconds:
            values = np.concatenate(seconds)
            # the first point of each worker compiles the kernels: the median is the honest figure
            out.update(simulations=int(values.size), median_seconds=float(np.median(values)),
                       simulation_hours=float(values.sum() / 3600))
        return out


def _parse_time(text: str) -> _dt.datetime:
    return _dt.datetime.fromisoformat(text.replace("Z", "+00:00"))


@dataclass
class Stores:
    """The studies found in the store, by role (None where missing)."""

    verification: Study | None
    sensitivity: Study | None
    case: Study | None
    seeds: dict[int, Study]
    smooth: Study | None
    alternatives: dict[str, dict[str, Study | None]]
    #: role ("verification", "sensitivity", "case") → the newest study of that example whose run has
    #: not finished, where the store holds no completed one
    unfinished: dict[str, Study] = field(default_factory=dict)
    #: the sensitivity study on the 3D model (``paper-sensitivity-3d``, the report's §9)
    sensitivity_3d: Study | None = None

    @classmethod
    def find(cls, store_dir: Path) -> Stores:
        def opened(name: str, completed: bool = True) -> Study | None:
            study_id = find_study(store_dir, name, completed)
            return None if study_id is None else Study.open(store_dir, study_id)

        seeds = {seed: s for seed in SPREAD_SEEDS if (s := opened(f"paper-seed-{seed}")) is not None}
        alternatives = {key: {kind: opened(f"paper-alt-{key}-{kind}") for kind in ("case", "ks", "smooth")}
                        for key in ALTERNATIVES}
        main = {role: opened(name) for role, name in EXAMPLES.items()}
        unfinished = {role: s for role, name in EXAMPLES.items()
                      if main[role] is None and (s := opened(name, completed=False)) is not None}
        return cls(main["verification"], main["sensitivity"], main["case"], seeds, opened("paper-smooth"),
                   alternatives, unfinished, opened("paper-sensitivity-3d"))

    def any_study(self) -> Study | None:
        """A paper study of the main irregularity sample (for Fig. 8: every paper study shares it)."""
        return next((s for s in (self.case, self.sensitivity, self.verification, *self.unfinished.values())
                     if s is not None), None)

    def sample_studies(self) -> dict[int, Study]:
        """Sensitivity studies by irregularity seed: the main one (its seed) and the spread runs."""
        out = {} if self.sensitivity is None else {self.sensitivity.spec.irregularity.seed: self.sensitivity}
        return {**out, **self.seeds}
