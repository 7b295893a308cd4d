"""The report's rules that need no store: when a reading explains a gap to the paper, and the car
body's bounce the report quotes (against the closed form of a two-stage suspension)."""

from __future__ import annotations

import math
from types import SimpleNamespace

import numpy as np
import pytest

from scripts.paper.analyses import car_body_bounce
from scripts.paper.studies import ALTERNATIVES, supplementary_specs
from scripts.paper.verdicts import Row
from tbtss_core.model.vehicle import assemble_vehicle, car_description
from tbtss_core.presets import VEHICLE_PRESETS


def row(paper: float, ours: float, readings=None, samples=None) -> Row:
    return Row("3.3", "q", paper, ours, "mm", readings=dict(readings or {}), samples=dict(samples or {}))


def test_a_reading_as_far_away_on_the_other_side_explains_nothing():
    # the gap is 2 mm upwards; a reading 2 mm downwards is as far, but away from the paper
    assert row(10.0, 8.0, {"track": 6.0}).verdict() == "unexplained"
    assert row(10.0, 8.0, {"track": 10.0}).verdict() == "within the reconstruction"
    assert row(10.0, 8.0, {"track": 12.5}).verdict() == "within the reconstruction"
    assert row(10.0, 8.0, {"track": 9.9}).verdict() == "unexplained"


def test_the_direction_rule_holds_for_gaps_downwards_and_for_samples():
    assert row(-12.0, -24.0, {"a": -11.0}).verdict() == "within the reconstruction"
    assert row(-12.0, -24.0, {"a": -30.0}, {"seed 1": -12.5}).verdict() == "unexplained"
    assert row(-12.0, -24.0, {"a": -30.0}, {"seed 1": -5.0}).verdict() == "within the sample spread"
    assert row(0.39, 0.205, {"a": 0.237}, {"seed 1": 0.305}).verdict() == "unexplained"


def test_a_bound_the_paper_gives_is_met_or_exceeded():
    bound = Row("3.1", "q", 1.0, 0.4, "%", limit=True)
    assert bound.verdict() == "meets it"
    bound.ours = 2.4
    assert bound.verdict() == "exceeds it"


def test_the_ballast_shear_reading_is_a_supplementary_study():
    assert "shear" in ALTERNATIVES
    specs = supplementary_specs()
    for kind in ("case", "ks"):
        assert specs[f"paper-alt-shear-{kind}"]["track"]["ballast_shear"] is False
    assert specs["paper-alt-track-case"]["track"]["ballast_shear"] is True


@pytest.mark.parametrize("preset", ["crh3-motor", "crh3-trailer"])
def test_the_car_body_bounce_is_the_two_stage_suspension_closed_form(preset):
    values = dict(VEHICLE_PRESETS[preset])
    bodies, connections, contacts = car_description(1, values, 0.0, 1.0, 1)
    vehicle = assemble_vehicle(bodies, connections, contacts)
    speed = 250 / 3.6
    study = SimpleNamespace(layout=SimpleNamespace(model=SimpleNamespace(vehicle=vehicle)),
                            spec=SimpleNamespace(speed=speed))
    bounce = car_body_bounce(study)
    # symmetric motion (bogies together, no pitch): body on 2 secondary units, each bogie on 2 primary units
    mb, mt = values["body_mass"], values["bogie_mass"]
    k2, k1 = values["secondary_stiffness"], values["primary_stiffness"]
    stiffness = np.array([[2 * k2, -2 * k2], [-2 * k2, 2 * k2 + 4 * k1]])
    mass = np.diag([mb, 2 * mt])
    a, b, c = np.linalg.det(mass), -(stiffness[0, 0] * mass[1, 1] + stiffness[1, 1] * mass[0, 0]), np.linalg.det(stiffness)
    omega2 = (-b - math.sqrt(b * b - 4 * a * c)) / (2 * a)
    expected = math.sqrt(omega2) / (2 * math.pi)
    assert bounce["frequencies"] == pytest.approx([expected], rel=1e-9)
    assert bounce["wavelengths"][0] == pytest.approx(speed / expected, rel=1e-12)
    # a car body bounce sits near 1 Hz; at 250 km/h its wavelength is tens of metres, not 69 m by rote
    assert 0.5 < expected < 1.5


def test_the_json_sections_are_rewritten_in_place_and_the_rest_is_kept(tmp_path):
    """§8–§10 come from JSON figures; they can be regenerated when the stores behind the rest are gone."""
    from scripts.paper import report

    out = tmp_path / "report.md"
    out.write_text("# Report\n\nkeep this\n\n## 7. Disagreements\n\nand this\n\n## 8. stale\n\nold text\n", encoding="utf-8")
    report.update_json_sections(out)
    text = out.read_text(encoding="utf-8")
    assert "keep this" in text and "and this" in text and "old text" not in text and "## 8. stale" not in text
    assert text.count("## 8. ") == 1 and "## 8. The car body acceleration" in text      # docs/figures/paper's JSON
    assert report.main(["--json-sections-only", "--out", str(out)]) == 0 and out.read_text(encoding="utf-8") == text
