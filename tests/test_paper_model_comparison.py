"""The report's §9: the paper's sensitivity study on the 3D model beside the vertical one
(``scripts/paper/model_comparison.py`` and its text), on a reduced pair of real studies."""

from __future__ import annotations

import copy
import json

import numpy as np
import pytest

from scripts.paper import model_comparison, model_comparison_text
from scripts.paper.paper_values import PAPER_KS_DELTA
from scripts.paper.studies import Study, supplementary_specs
from tests.test_paper_examples import REDUCED_TRACK
from workers import runner
from workers.examples import example_data
from workers.study_spec import validate_spec


def test_a_3d_response_is_named_by_its_vertical_equivalent():
    assert model_comparison.vertical_equivalent("displacement:rail.left.z@x=37.5") == "displacement:rail.z@x=37.5"
    assert model_comparison.vertical_equivalent("acceleration:subgrade.left.z@x=10") == "acceleration:subgrade.z@x=10"
    assert model_comparison.vertical_equivalent("acceleration:rail.right.z@x=37.5") is None
    assert model_comparison.vertical_equivalent("acceleration:car1.body.z") == "acceleration:car1.body.z"


def test_the_3d_study_is_the_sensitivity_example_on_the_3d_model():
    """Same runs as paper-sensitivity but for the model and the names of the track responses."""
    spec3 = validate_spec(supplementary_specs()[model_comparison.SENSITIVITY_3D])
    spec = validate_spec(example_data("paper-sensitivity"))
    assert (spec3.model, spec.model) == ("3d", "vertical")
    assert spec3.sensitivity_settings().factors == spec.sensitivity_settings().factors
    assert (spec3.n_points, spec.n_points) == (18, 78)
    for part in ("train", "track", "solver", "irregularity"):        # the 3D model's specs add fields, keep these
        mine, theirs = getattr(spec3, part).model_dump(), getattr(spec, part).model_dump()
        assert {k: v for k, v in mine.items() if k in theirs} == theirs, part
    names = [model_comparison.vertical_equivalent(r) for r in spec3.responses]
    assert [n for n in names if n is not None] == list(spec.responses)
    assert spec3.sensitivity_settings().n_levels == 3 and spec.sensitivity_settings().n_levels == 13
    assert sorted(r for r, n in zip(spec3.responses, names, strict=True) if n is None) == [
        "acceleration:rail.right.z@x=37.5", "displacement:rail.right.z@x=37.5"]


def _reduced_pair() -> tuple[dict, dict]:
    data = copy.deepcopy(example_data("paper-sensitivity"))
    data.update(train="1M1T", track={**data["track"], **REDUCED_TRACK}, solver={**data["solver"], "dt": 2.0e-4},
                sensitivity={"factors": ["k_s", "c_s"], "n_levels": 5},
                responses=["displacement:rail.z@x=10", "acceleration:rail.z@x=10", "acceleration:car1.body.z"])
    three_d = copy.deepcopy(data)
    three_d.update(name=model_comparison.SENSITIVITY_3D, model="3d", sensitivity={"factors": ["k_s", "c_s"], "n_levels": 3},
                   responses=["displacement:rail.left.z@x=10", "acceleration:rail.left.z@x=10",
                              "acceleration:car1.body.z", "displacement:rail.right.z@x=10"])
    return data, three_d


def _run(specs, store_dir, client) -> list[Study]:
    opened = []
    for data in specs:
        study_id = runner.create_study(data, store_dir)
        summary = runner.wait(runner.submit(client, store_dir, study_id), None, store_dir)
        assert summary["status"] == "completed", summary
        opened.append(Study.open(store_dir, study_id))
    return opened


@pytest.fixture(scope="module")
def pair(tmp_path_factory, dask_client):
    return _run(_reduced_pair(), tmp_path_factory.mktemp("model-comparison"), dask_client)


def test_the_figures_are_the_stored_deltas_under_vertical_names_and_survive_json(pair):
    vertical, three_d = pair
    figures = json.loads(json.dumps(model_comparison.sensitivity_by_model(vertical, three_d)))
    models = figures["models"]
    assert (models["vertical"]["model"], models["3d"]["model"]) == ("vertical", "3d")
    stored = three_d.array("sensitivity", "delta_percent")
    # the vertical study's S1, S3, S5 of 5 are the 3D study's three levels
    assert model_comparison.common_levels(three_d.array("sensitivity", "value"),
                                          vertical.array("sensitivity", "value")) == [0, 2, 4]
    np.testing.assert_allclose(models["vertical"]["values"], models["3d"]["values"], rtol=1e-12)
    vertical_stored = vertical.array("sensitivity", "delta_percent")
    np.testing.assert_allclose(models["vertical"]["responses"]["displacement:rail.z@x=10"]["delta_percent"],
                               vertical_stored[:, [0, 2, 4], 0], rtol=1e-12)
    for r, requested in enumerate(three_d.spec.responses):
        entry = models["3d"]["responses"][requested]
        assert entry["vertical_name"] == model_comparison.vertical_equivalent(requested)
        if not requested.startswith("acceleration:car"):           # the car body's is over its own zone passage
            np.testing.assert_allclose(entry["delta_percent"], stored[:, :, r], rtol=1e-12)
    # a softer subgrade lets the rail go down further, a stiffer one less, on either model
    for model in models.values():
        rail = next(e for e in model["responses"].values() if e["vertical_name"] == "displacement:rail.z@x=10")
        k_s = rail["delta_percent"][model["factors"].index("k_s")]
        assert k_s[0] > 0 > k_s[-1], (model["model"], k_s)
    assert models["3d"]["median_seconds"] > models["vertical"]["median_seconds"] > 0
    with pytest.raises(ValueError, match="both studies"):
        model_comparison.sensitivity_by_model(vertical, vertical)
    # the 3D study's levels where the vertical one has none: refused, not compared at other values
    with pytest.raises(ValueError, match="not a level"):
        model_comparison.common_levels(vertical.array("sensitivity", "value"), three_d.array("sensitivity", "value"))


def test_the_section_shows_both_models_the_papers_numbers_and_the_right_rail(pair):
    figures = json.loads(json.dumps(model_comparison.sensitivity_by_model(*pair)))
    text = "\n".join(model_comparison_text.model_comparison_section(figures))
    assert model_comparison_text.TITLE in text
    for study in pair:
        assert study.study_id in text
    assert f"{PAPER_KS_DELTA[1]:+.0f} %" in text and "`displacement:rail.right.z@x=10`" in text
    rows = model_comparison_text.model_rows(figures)
    ks = [row for row in rows if "k_s at S1" in row.quantity][0]
    models = figures["models"]
    i = models["3d"]["factors"].index("k_s")
    assert ks.ours == models["3d"]["responses"]["displacement:rail.left.z@x=10"]["delta_percent"][i][0]
    assert ks.readings["vertical model"] == models["vertical"]["responses"]["displacement:rail.z@x=10"][
        "delta_percent"][i][0]


def _reduced_case_pair() -> tuple[dict, dict]:
    """The case study at test size on both models: 3D over the first 4 GP points, vertical over 6."""
    data = copy.deepcopy(example_data("paper-case-study"))
    data.update(train="1M1T", track={**data["track"], **REDUCED_TRACK}, solver={**data["solver"], "dt": 2.0e-4},
                name=model_comparison.CASE_VERTICAL, design={**data["design"], "n": 6},
                responses=["displacement:car1.body.z", "acceleration:car1.body.z", "displacement:rail.z@x=10"])
    three_d = copy.deepcopy(data)
    three_d.update(name=model_comparison.CASE_3D, model="3d", design={**data["design"], "n": 4},
                   responses=["displacement:car1.body.z", "acceleration:car1.body.z", "displacement:rail.left.z@x=10",
                              "displacement:rail.right.z@x=10"])
    return data, three_d


@pytest.fixture(scope="module")
def case_pair(tmp_path_factory, dask_client):
    store_dir = tmp_path_factory.mktemp("case-by-model")
    return store_dir, _run(_reduced_case_pair(), store_dir, dask_client)


def test_the_case_study_on_both_models_over_the_same_first_points(case_pair, tmp_path):
    from scripts.paper.analyses import bounds_at_peak, case_window, pdem_of_first_points

    store_dir, (vertical, three_d) = case_pair
    figures = model_comparison.case_by_model(vertical, three_d)
    assert figures["n"] == 4 and set(figures["models"]["3d"]["responses"]) == {
        "displacement:car1.body.z", "acceleration:car1.body.z", "displacement:rail.z@x=10"}
    # the 3D study's own stored PDEM; the vertical one re-solved over its first 4 of 6 points
    requested = "displacement:rail.left.z@x=10"
    stored = three_d.statistics("pdem", requested)
    assert figures["models"]["3d"]["responses"]["displacement:rail.z@x=10"]["at_peak"] == \
        bounds_at_peak(stored, three_d.time("pdem"), case_window(three_d, requested))
    first = pdem_of_first_points(vertical, "displacement:rail.z@x=10", 4)
    vertical_peak = figures["models"]["vertical"]["responses"]["displacement:rail.z@x=10"]["at_peak"]
    assert vertical_peak == bounds_at_peak({b: getattr(first, b) for b in ("mean", "std", "lower", "upper")},
                                           vertical.time("pdem"), case_window(vertical, "displacement:rail.z@x=10"))
    assert vertical_peak != bounds_at_peak(vertical.statistics("pdem", "displacement:rail.z@x=10"), vertical.time("pdem"),
                                           case_window(vertical, "displacement:rail.z@x=10"))
    # the rail goes down under the train on either model, within the bounds
    for model in figures["models"].values():
        rail = model["responses"]["displacement:rail.z@x=10"]["at_peak"]
        assert rail["lower"] <= rail["mean"] < 0 and rail["mean"] <= rail["upper"], rail
    text = "\n".join(model_comparison_text.case_by_model_section(json.loads(json.dumps(figures))))
    assert model_comparison_text.CASE_TITLE in text and three_d.study_id in text and "first 4 of its 6" in text
    assert "6.99 mm" not in text and "0.00699" in text          # the paper's 6.99 mm car body, in SI units
    with pytest.raises(ValueError, match="share"):
        model_comparison.case_by_model(three_d, vertical)    # 6 points of the 3D study are not there
    # the command line writes both pairs' figures a store holds, and keeps a pair the store has not
    out = tmp_path / "by_model.json"
    out.write_text(json.dumps({"sensitivity": {"kept": True}}))
    assert model_comparison.main(["--store", str(store_dir), "--out", str(out)]) == 0
    written = json.loads(out.read_text())
    assert written["sensitivity"] == {"kept": True} and written["case"]["n"] == 4
