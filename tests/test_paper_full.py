"""The paper studies at full size (hours on 2 cores): the runs behind docs/paper-reproduction.md.

Each test runs its bundled example on a local cluster, or, with ``TBTSS_PAPER_STORE=DIR``, uses the
newest completed study of that example in DIR whose spec is the bundled one (``tbtss run
paper-verification --store DIR`` and so on), and checks what the report states about it.
"""

from __future__ import annotations

import json
import os
from pathlib import Path

import numpy as np
import pytest

from scripts.paper import analyses, studies
from workers import runner, store
from workers.examples import example_spec
from workers.study_spec import validate_spec

pytestmark = pytest.mark.slow


def _same_study(stored_spec: str, spec) -> bool:
    """Whether a stored spec (JSON) is the bundled example's, compared after re-validation by the current
    StudySpec: a stored ``spec_hash`` changes whenever StudySpec gains a field with a default, this does not."""
    try:
        return validate_spec(json.loads(stored_spec), stored=True).spec_hash() == spec.spec_hash()
    except ValueError:                       # no longer a valid spec: not the example's
        return False


def _study(name: str, tmp_path_factory):
    """(store folder, study id) of a completed full-size run of the example.

    With ``TBTSS_PAPER_STORE`` the newest completed study in that store whose spec is the example's;
    none there fails the test (it never falls back to hours of computing).
    """
    spec = example_spec(name)
    given = os.environ.get("TBTSS_PAPER_STORE")
    if given:
        for study_id in store.list_studies(given):
            attrs = store.read_attrs(store.study_path(given, study_id))
            if attrs.get("status") == "completed" and attrs.get("name") == spec.name and "spec" in attrs \
                    and _same_study(attrs["spec"], spec):
                return Path(given), study_id
        pytest.fail(f"{given}: no completed study with the spec of the bundled {name} example")
    store_dir = tmp_path_factory.mktemp(name)
    outcome = runner.run(spec, store_dir)
    assert outcome.status == "completed", outcome.summary
    return store_dir, outcome.study_id


def test_verification_pdem_mean_agrees_with_monte_carlo_to_one_percent(tmp_path_factory):
    """Section 3.1: 400 GP points against 9 999 MCS samples, < 1 % on the mean of the rail
    displacement and acceleration at the pad."""
    store_dir, study_id = _study("paper-verification", tmp_path_factory)
    comparison = runner.read_summary(store_dir, study_id)["comparison"]
    assert len(comparison) == 2
    for response, c in comparison.items():
        assert c["mean_deviation"] < 0.01, (response, c)


@pytest.mark.xfail(strict=True, reason=(
    "disagrees with the paper: the std is 2.4 % off MCS (1.2 % off the exact quadrature reference) because "
    "the 400 equal-weight GP points have a std of z 1.08 % low; ~800 points or Voronoi-cell probabilities "
    "are needed (docs/paper-reproduction.md §2)"))
def test_verification_pdem_std_agrees_with_monte_carlo_to_one_percent(tmp_path_factory):
    """Section 3.1's claim for the std: within 1 % or 2 MCS standard errors, whichever is larger
    (se(std) is 0.71 % of it at this n)."""
    store_dir, study_id = _study("paper-verification", tmp_path_factory)
    comparison = runner.read_summary(store_dir, study_id)["comparison"]
    for response, c in comparison.items():
        assert c["std_deviation"] < max(0.01, 2 * c["std_standard_error"]), (response, c)


def test_sensitivity_ranks_the_parameters_as_the_paper(tmp_path_factory):
    """Section 3.2: k_s moves the peak rail displacement most, then k_pc, then k_b; every stiffness
    lowers it; ballast and subgrade damping move it far less than any stiffness."""
    store_dir, study_id = _study("paper-sensitivity", tmp_path_factory)
    summary = runner.read_summary(store_dir, study_id)
    rail = next(r for r in summary["responses"] if r.startswith("displacement:rail"))
    assert summary["responses"][rail]["ranking"][:3] == ["k_s", "k_pc", "k_b"]
    delta = {f: np.array(v) for f, v in summary["sensitivity"]["delta_percent"][rail].items()}
    spread = {f: np.abs(v).max() for f, v in delta.items()}
    for f in ("k_pc", "k_b", "k_s"):
        assert np.all(np.diff(-delta[f]) >= -0.05), (f, delta[f])         # monotone within 0.05 % noise
    for f in ("c_b", "c_s"):
        assert spread[f] < 0.5 * min(spread[g] for g in ("k_pc", "k_b", "k_s")), spread


def test_case_study_bounds_converge(tmp_path_factory):
    """Section 3.3: the 99.74 % bounds of the rail displacement and the car body at n = 400 and 800
    (nested GP sets) differ by less than a tenth of the interval's width, and the report is built."""
    store_dir, study_id = _study("paper-case-study", tmp_path_factory)
    study = studies.Study.open(store_dir, study_id)
    kinds = ("displacement:rail.z", "displacement:car1.body.z")
    case = analyses.case_figures(study, [analyses.find_response(study.spec.responses, k) for k in kinds])
    for requested, entry in case["responses"].items():
        assert entry["sizes"][800]["change_from_previous"] < 0.1, (requested, entry["sizes"][800])
