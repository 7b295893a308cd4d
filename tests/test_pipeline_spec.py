"""The study spec: validation with field paths, identity (hash, seeds), bundled examples."""

import json

import pytest
import yaml

from workers import response_names
from workers.examples import example_data, example_names, example_spec
from workers.runner import check_spec
from workers.study_spec import SpecError, load_spec, response_units, validate_spec


def problems(data):
    with pytest.raises(SpecError) as caught:
        validate_spec(data)
    return {p.path: p.message for p in caught.value.problems}


def test_every_field_problem_is_listed_with_its_path(small_study):
    found = problems(small_study(analysis="pdem-ish", speed_kmh=-5, train="1X", unknown_field=1,
                                 track={"zone_sections": 0}, solver={"dt": 0.5}))
    assert set(found) == {"analysis", "speed_kmh", "train.formation", "unknown_field", "track.zone_sections",
                          "solver.dt"}
    assert "outside the physical range [1, 1000] km/h" in found["speed_kmh"]
    assert "Extra inputs" in found["unknown_field"]


def test_response_problems_are_located_by_index(small_study):
    found = problems(small_study(responses=[
        "displacement:rail.z@x=10",           # fine
        "displacement:rail.z@x=900",          # beyond the modelled track
        "acceleration:car3.body.z",           # the train has 2 cars
        "wheel_rail_force:car1.wheelset7",    # no such wheelset
        "strain:rail.z@x=10",                 # no such variable
        "rail.z@x=10",                        # no variable at all
    ], max_failed_points=2))
    assert set(found) == {"responses[1]", "responses[2]", "responses[3]", "responses[4]", "responses[5]",
                          "max_failed_points"}
    assert "outside the modelled track" in found["responses[1]"]
    assert "2 cars" in found["responses[2]"]
    assert "VARIABLE:DOF" in found["responses[5]"]


def test_duplicate_responses_and_output_record_are_refused(small_study):
    found = problems(small_study(responses=["acceleration:car1.body.z", "acceleration:car1.body.z"]))
    assert "twice" in found["responses"]
    found = problems(small_study(output={"record": ["car1.body.z"]}))
    assert "responses" in found["output"]


@pytest.mark.parametrize("second", ["displacement:rail.z@x=10.1", "velocity:rail.z@x=10.1"])
def test_two_names_of_one_dof_are_refused_naming_both_fields(small_study, small_rail, second):
    # 10.0 and 10.1 m both select the mid-bay nearest to them (sleeper spacing 0.65 m): one column
    # cannot carry both labels, so the spec is refused at both fields (the same variable or not)
    spec = validate_spec(small_study(responses=["displacement:rail.z@x=10", "acceleration:car1.body.z", second]))
    found = check_spec(spec)
    assert len(found) == 1 and found[0].path == "responses[2]", found
    assert small_rail in found[0].message and "responses[0]" in found[0].message
    assert "'rail.z@x=10'" in found[0].message and repr(second) in found[0].message
    assert response_names.problems(spec) == found          # tbtss validate finds it on the track alone
    # one name in every response of that DOF is fine, whatever the variables
    assert check_spec(validate_spec(small_study(responses=["displacement:rail.z@x=10", "velocity:rail.z@x=10"]))) == []


def test_hash_is_of_the_content_not_the_spelling(small_study, tmp_path):
    data = small_study()
    as_json, as_yaml = tmp_path / "s.json", tmp_path / "s.yaml"
    as_json.write_text(json.dumps(data))
    as_yaml.write_text(yaml.safe_dump(data))
    explicit = dict(data, max_failed_points=0, points_per_task=1)   # the defaults, spelt out
    hashes = {load_spec(as_json).spec_hash(), load_spec(as_yaml).spec_hash(), validate_spec(explicit).spec_hash()}
    assert len(hashes) == 1
    other = validate_spec(small_study(irregularity={"spectrum": "german-low", "seed": 8}))
    assert other.spec_hash() not in hashes
    assert other.seeds()["irregularity_seed"] == 8


def test_response_units():
    assert response_units("displacement:rail.z@x=37.515") == "m"
    assert response_units("acceleration:car1.body.z") == "m/s^2"
    assert response_units("velocity:car1.bogie1.pitch") == "rad/s"
    assert response_units("wheel_rail_force:car1.wheelset1") == "N"


def test_unreadable_and_unparsable_files(tmp_path):
    with pytest.raises(SpecError, match="cannot read"):
        load_spec(tmp_path / "absent.yaml")
    bad = tmp_path / "bad.yaml"
    bad.write_text("analysis: [unclosed\n")
    with pytest.raises(SpecError, match="not valid JSON or YAML"):
        load_spec(bad)


@pytest.mark.parametrize("name", example_names())
def test_bundled_examples_validate(name):
    spec = example_spec(name)
    assert spec.name == name
    assert example_data(name)["analysis"] == spec.analysis
    assert check_spec(spec) == []


def test_the_paper_studies_can_be_written():
    """Section 3.1-3.3 of the paper as specs (the bundled paper examples belong to a later issue)."""
    responses = ["displacement:rail.z@x=37.5", "acceleration:car1.body.z", "wheel_rail_force:car1.wheelset1"]
    verification = validate_spec({
        "name": "paper-verification", "analysis": "verification", "train": "1M1T", "speed_kmh": 250,
        "random_parameters": {"random": ["k_pc"], "k_pc": {"mean": 79e6, "std": 8.5e6, "shared": True}},
        "design": {"method": "gp", "n": 400}, "mcs": {"n_samples": 9999}, "responses": responses})
    assert (verification.n_points, verification.n_simulations) == (400, 10399)
    assert verification.random_parameters.parameter_names == ["k_pc"]
    assert verification.seeds() == {"irregularity_seed": 2021, "design_seed": 1, "mcs_seed": 2}
    sensitivity = validate_spec({
        "name": "paper-sensitivity", "analysis": "sensitivity", "train": "MTTMMTTM", "speed_kmh": 250,
        "responses": responses})
    assert sensitivity.n_points == 78 and sensitivity.sensitivity_settings().n_levels == 13
    case_study = validate_spec({
        "name": "paper-case-study", "analysis": "pdem", "train": "MTTMMTTM", "speed_kmh": 250,
        "random_parameters": {"random": ["k_pc", "c_pc", "k_b", "k_s"],
                              **{t: {"r_max": 0.6, "r_min": 0.0} for t in ("k_pc", "c_pc", "k_b", "k_s")}},
        "design": {"method": "glp", "n": 401}, "pdem": {"p_target": 0.9974}, "responses": responses})
    rp = case_study.random_parameters
    assert rp.dimension == 16 and rp.n_sections == 4 and len(case_study.train.car_list()) == 8
    assert [round(v, 2) for v in rp.target_correlation()[0, 1:4]] == [0.45, 0.30, 0.15]    # Eq. 11 literally


def test_analysis_sections_are_required_and_refused(small_study):
    found = problems(small_study(analysis="pdem"))
    assert set(found) == {"random_parameters", "design"}
    found = problems(small_study(analysis="deterministic", mcs={"n_samples": 10}))
    assert "takes no mcs" in found["mcs"]
    found = problems(small_study(analysis="pdem", design={"n": 8}, random_parameters={"random": ["k_pc"],
                                                                                     "n_sections": 4}))
    assert "track.zone_sections = 2" in found["random_parameters.n_sections"]
    found = problems(small_study(analysis="pdem", design={"n": 8}, random_parameters={"random": ["k_pc"]},
                                 pdem={"exceedance_limits": {"acceleration:car9.body.z": [1.0]},
                                       "pdf_times": [99.0], "window": [0.5, 0.2]}))
    assert set(found) == {"pdem.exceedance_limits.acceleration:car9.body.z", "pdem.pdf_times[0]", "pdem.window"}
    spec = validate_spec(small_study(analysis="pdem", design={"n": 8}, random_parameters={"random": ["k_pc"]}))
    assert spec.random_parameters.n_sections == 2          # N follows the track's zone sections


@pytest.mark.parametrize("entry", [{"a": 1}, ["k_s"], 3])
def test_a_random_entry_that_is_not_a_type_name_is_located_not_a_crash(entry):
    """(found by the OpenAPI check: a dict in random_parameters.random was a TypeError inside validation)"""
    data = example_data("quick-pdem")
    data["random_parameters"] = {**data["random_parameters"], "random": ["k_pc", entry]}
    with pytest.raises(SpecError, match=r"random_parameters\.random\[1\]"):
        validate_spec(data)
