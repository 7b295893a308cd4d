"""The paper's three studies as bundled examples, and reduced runs of them that check the paper's
findings that do not depend on the reconstructed tables (Mao et al. 2021, Section 3).

The reduced studies keep the examples' physics and analyses and shrink their size: a 2 × 10 m
random zone, a 0.2 ms step, fewer points, and a 2-car train for the studies of the 8-car train.
"""

from __future__ import annotations

import copy
import math
import shutil
from pathlib import Path
from types import SimpleNamespace

import numpy as np
import pytest

from scripts.paper import analyses, report, studies
from workers import runner
from workers.examples import example_data, example_names, example_spec
from workers.study_spec import validate_spec

REPO = Path(__file__).resolve().parent.parent
RAIL = "rail.z@x=10"

#: The size of the reduced studies.
REDUCED_TRACK = {"zone_sections": 2, "section_length": 10.0, "start_before_zone": 5.0, "end_after_zone": 2.0,
                 "end_buffer": 10.0}
#: Points and Monte Carlo samples of the reduced studies: the default suite's size (the whole module
#: within ~2-3 min of 2 idle cores) and the size the verification was first checked at (``slow``).
SIZES = {"default": (16, 80), "slow": (32, 240)}
REDUCED_POINTS, REDUCED_SAMPLES = SIZES["default"]


def reduced(name: str, size: str = "default") -> dict:
    """A bundled paper example at test size (same name, so the report script finds it)."""
    n_points, n_samples = SIZES[size]
    data = copy.deepcopy(example_data(name))
    data["track"] = {**data.get("track", {}), **REDUCED_TRACK}
    data["solver"] = {**data["solver"], "dt": 2.0e-4}
    data["responses"] = [r.replace("rail.z@x=37.5", RAIL).replace("ballast.z@x=37.5", "ballast.z@x=10")
                         .replace("subgrade.z@x=37.5", "subgrade.z@x=10") for r in data["responses"]]
    if data["train"] != "1M1T":
        data["train"] = "1M1T"
    if "design" in data:
        data["design"]["n"] = n_points
    if "mcs" in data:
        data["mcs"]["n_samples"] = n_samples
    if name == "paper-sensitivity":
        data["sensitivity"] = {**data.get("sensitivity", {}), "n_levels": 3}
    return data


# --------------------------------------------------------------------------- the examples
def test_the_paper_examples_are_bundled_and_valid():
    assert {"paper-verification", "paper-sensitivity", "paper-case-study"} <= set(example_names())
    for name in ("paper-verification", "paper-sensitivity", "paper-case-study"):
        assert runner.check_spec(example_spec(name)) == [], name


def test_the_examples_are_the_papers_studies():
    """Section 3.1-3.3 as stated by the paper (parameters.md §0), field by field."""
    ver = example_spec("paper-verification")
    assert (ver.analysis, ver.train.formation, ver.speed_kmh) == ("verification", "1M1T", 250)
    kpc = ver.random_parameters.type_spec("k_pc")
    assert ver.random_parameters.random == ["k_pc"] and kpc.shared
    assert (kpc.mean, kpc.std) == (79e6, 8.5e6)
    assert (ver.design.method, ver.design.n, ver.mcs.n_samples) == ("gp", 400, 9999)
    assert {r.split(":")[0] for r in ver.responses} == {"displacement", "acceleration"}
    assert all(r.endswith("rail.z@x=37.5") for r in ver.responses)

    sens = example_spec("paper-sensitivity")
    cars = sens.train.car_list()
    assert sens.analysis == "sensitivity" and sens.n_points == 78 and len(cars) == 8
    assert [c.preset for c in cars].count("crh3-motor") == 4 and cars[0].preset == cars[-1].preset == "crh3-motor"
    ranges = {t: (sens.sensitivity_parameters().type_spec(t).range_min, sens.sensitivity_parameters().type_spec(t).range_max)
              for t in ("k_pc", "k_b", "k_s")}
    assert ranges == {"k_pc": (53e6, 104e6), "k_b": (165e6, 220e6), "k_s": (40e6, 133e6)}     # the paper's [S]

    case = example_spec("paper-case-study")
    rp = case.random_parameters
    assert case.analysis == "pdem" and len(case.train.car_list()) == 8 and case.pdem.p_target == 0.9974
    assert rp.random == ["k_pc", "c_pc", "k_b", "k_s"] and rp.dimension == 16 and case.design.method == "gp"
    assert [round(v, 2) for v in rp.target_correlation()[0, :4]] == [1.0, 0.45, 0.30, 0.15]      # Eq. 11, N = 4
    for name, (low, high) in {"k_pc": (53e6, 104e6), "k_b": (165e6, 220e6), "k_s": (40e6, 133e6)}.items():
        t = rp.type_spec(name)
        assert t.mean == pytest.approx((low + high) / 2) and t.std == pytest.approx((high - low) / 6, rel=1e-7)
    assert {"displacement:car1.body.z", "acceleration:car1.body.z", "displacement:rail.z@x=37.5",
            "acceleration:rail.z@x=37.5"} <= set(case.responses)
    assert any("ballast" in r for r in case.responses) and any("subgrade" in r for r in case.responses)


def test_the_gp_set_is_nested_so_smaller_studies_are_its_first_points():
    """The report evaluates PDEM at n = 100, 200, 400 from the 800 stored case-study points."""
    from tbtss_core.probability import sample_points

    rp = example_spec("paper-case-study").random_parameters
    large, small = sample_points(rp, 800, 1, "gp"), sample_points(rp, 200, 1, "gp")
    np.testing.assert_array_equal(large.theta[:200], small.theta)


def test_the_supplementary_studies_validate():
    specs = studies.supplementary_specs()
    assert {f"paper-seed-{s}" for s in studies.SPREAD_SEEDS} <= set(specs)
    track = validate_spec(specs["paper-alt-track-ks"])
    assert track.sensitivity_parameters().type_spec("k_s").range_min == 80e6       # Table 1 per rail seat
    assert validate_spec(specs["paper-alt-vehicle-case"]).train.car_list()[0].body_mass == 48000.0


# --------------------------------------------------------------------------- reduced runs
def _run_reduced(client, store_dir, names, size):
    ids = {}
    for name in names:
        study_id = runner.create_study(reduced(name, size), store_dir)
        summary = runner.wait(runner.submit(client, store_dir, study_id), None, store_dir)
        assert summary["status"] == "completed", summary
        ids[name] = study_id
    return store_dir, ids


@pytest.fixture(scope="module")
def reduced_store(tmp_path_factory, dask_client):
    """The three reduced paper studies at the default size, run on the session's 2-worker local cluster."""
    return _run_reduced(dask_client, tmp_path_factory.mktemp("paper-studies"),
                        ("paper-verification", "paper-sensitivity", "paper-case-study"), "default")


@pytest.fixture(scope="module")
def larger_verification(tmp_path_factory, dask_client):
    """The reduced verification at 32 points and 240 samples (≈ 3 × the default's simulations)."""
    return _run_reduced(dask_client, tmp_path_factory.mktemp("paper-verification-32"), ("paper-verification",),
                        "slow")


def _study(store_dir, ids, name):
    return studies.Study.open(store_dir, ids[name])


def check_verification(store_dir, ids, n_points, n_samples):
    """Section 3.1: PDEM and MCS of the same input agree on mean and std over the zone passage.

    Tolerance: 4 Monte Carlo standard errors (the pipeline's comparison: the largest deviation over
    the window and the largest standard error, both normalised by the largest MCS value). With PDEM
    exact, the deviation is MCS noise; the noise of a one-parameter study is nearly one random
    variable at all times (every time is a smooth function of the same k_pc samples), so its
    maximum over time is about one standard error and 4 leaves room for the design's own error.
    The test has power: the standard errors are what n samples give, se(std) ≈ 1/√(2n) of the std
    (checked to 1.3/√(2n): 8 % at the default 80 samples, 6 % at 240), se(mean) ≈ 0.2-0.4 % of the mean.
    """
    summary = runner.read_summary(store_dir, ids["paper-verification"])
    assert len(summary["comparison"]) == 2
    for response, c in summary["comparison"].items():
        assert c["mean_deviation"] <= 4 * c["mean_standard_error"], (response, c)
        assert c["std_deviation"] <= 4 * c["std_standard_error"], (response, c)
        assert c["mean_standard_error"] < 0.01 and c["std_standard_error"] < 1.3 / math.sqrt(2 * n_samples), c
    # the report's PDEM at fewer points is the GDEE of the first n stored points: at n = all it is the stored one
    study = _study(store_dir, ids, "paper-verification")
    again = analyses.pdem_of_first_points(study, study.spec.responses[0], n_points)
    stored = study.statistics("pdem", study.spec.responses[0])
    for name in ("mean", "std", "lower", "upper"):
        np.testing.assert_allclose(getattr(again, name), stored[name], rtol=0, atol=1e-12 * np.abs(stored["mean"]).max())
    # the report's noise-free reference (quadrature over every simulation) agrees with Monte Carlo to within
    # 4 of Monte Carlo's standard errors, and with itself on half the simulations far more closely
    window = study.spec.analysis_window()
    for requested in study.spec.responses:
        exact = analyses.quadrature_reference(study, requested)
        assert exact.n == n_points + n_samples
        mcs = SimpleNamespace(time=study.time("mcs"), **study.statistics("mcs", requested))
        inside = (exact.time >= window[0]) & (exact.time <= window[1])
        for name in ("mean", "std"):
            gap = np.abs(getattr(mcs, name) - getattr(exact, name))[inside].max()
            assert gap <= 4 * getattr(mcs, f"{name}_standard_error")[inside].max(), (requested, name)
        halved = analyses.relative_max_deviation(analyses.quadrature_reference(study, requested, every=2), exact, window)
        assert halved["mean_deviation"] < 1e-3 and halved["std_deviation"] < 0.02, (requested, halved)


def test_reduced_verification_pdem_agrees_with_monte_carlo(reduced_store):
    check_verification(*reduced_store, *SIZES["default"])


@pytest.mark.slow
def test_reduced_verification_at_32_points_and_240_samples(larger_verification):
    check_verification(*larger_verification, *SIZES["slow"])


def test_reduced_sensitivity_damping_matters_far_less_than_stiffness(reduced_store):
    """Section 3.2 (Fig. 10c): the peak rail displacement falls as each stiffness rises; k_s moves it
    most; ballast and subgrade damping move it far less than any stiffness (each by less than half
    of the smallest stiffness effect and a tenth of the largest)."""
    store_dir, ids = reduced_store
    summary = runner.read_summary(store_dir, ids["paper-sensitivity"])
    rail = next(r for r in summary["sensitivity"]["delta_percent"] if r.startswith("displacement:rail"))
    delta = {f: np.array(v) for f, v in summary["sensitivity"]["delta_percent"][rail].items()}
    spread = {f: np.abs(v).max() for f, v in delta.items()}
    stiffness = [spread[f] for f in ("k_pc", "k_b", "k_s")]
    for f in ("k_pc", "k_b", "k_s"):
        assert delta[f][0] > 0 > delta[f][-1], (f, delta[f])                # stiffer: less deflection
    assert max(spread, key=spread.get) == "k_s", spread
    for f in ("c_b", "c_s"):
        assert spread[f] < 0.5 * min(stiffness) and spread[f] < 0.1 * max(stiffness), spread
    assert all(abs(delta[f][1]) < 1e-9 for f in delta)                      # S2 is the reference


def test_reduced_case_study_bounds_are_the_outermost_points(reduced_store):
    """Section 3.3, Eq. 31 with n equal-weight points: for n < 1/(0.5 (1 - p_target)) = 770 the 0.13 %
    quantile lies inside the lowest point's density packet, so z_l(t) and z_u(t) are the smallest and
    largest point values to within the packet's width (a δ spreads to 1.4-3.7 cells under superbee,
    docs/probability.md §4); and the design is Eq. 11's correlated GP set."""
    from tbtss_core.probability import sample_points

    store_dir, ids = reduced_store
    study = _study(store_dir, ids, "paper-case-study")
    rp = study.spec.random_parameters
    np.testing.assert_array_equal(study.array("points", "theta")[:8], sample_points(rp, 8, 1, "gp").theta)
    dec = study.layout.decimation
    for k, requested in enumerate(study.spec.responses):
        variable, column = study.layout.response_index(study.layout.requested_to_resolved[requested])
        values = study.array("full_rate", variable, (slice(None), slice(None), column))[:, ::dec]
        stats = study.statistics("pdem", requested)
        dz = float(study.array("pdem", "dz", k))
        assert np.all(stats["lower"] <= stats["mean"]) and np.all(stats["mean"] <= stats["upper"]), requested
        below = (stats["lower"] - values.min(axis=0)) / dz
        above = (stats["upper"] - values.max(axis=0)) / dz
        assert below.min() > -10 and below.max() < 2 and above.min() > -2 and above.max() < 10, \
            (requested, below.min(), below.max(), above.min(), above.max())


def test_the_report_is_generated_from_the_stored_studies(reduced_store, tmp_path):
    store_dir, ids = reduced_store
    out = report.build_report(store_dir, tmp_path / "report.md", tmp_path / "figures")
    text = out.read_text(encoding="utf-8")
    for id_ in ids.values():
        assert id_ in text
    assert "The paper's numbers beside ours" in text and "+48 %" in text and "6.99 mm" in text
    assert "Incomplete" not in text and "not computed" not in text
    figures = sorted(p.name for p in (tmp_path / "figures").glob("*.png"))
    assert {"fig08-irregularity.png", "fig09-mean-std.png", "fig09-pdem-vs-mcs-0.png", "fig09-deviation-over-time.png",
            "fig10a-histories-0.png", "fig10c-sensitivity-0.png", "fig12-pdf-surface-1.png", "fig13-pdf-contour-0.png",
            "fig14-pdf-contour-2.png", "fig-case-bounds-convergence.png"} <= set(figures)
    for name in figures:
        assert name in text and (tmp_path / "figures" / name).read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_the_report_says_which_studies_are_incomplete(reduced_store, tmp_path):
    """A verification whose Monte Carlo run stopped half-way is compared over its completed samples and
    flagged; the missing studies' paper numbers are still listed, as not computed."""
    import zarr

    from workers import store

    store_dir, ids = reduced_store
    copy_dir = tmp_path / "store"
    copy_dir.mkdir()
    study_id = ids["paper-verification"]
    path = store.study_path(store_dir, study_id)
    shutil.copytree(path, copy_dir / path.name)
    copied = store.study_path(copy_dir, study_id)
    store.update_attrs(copied, status="running")
    status = zarr.open_array(str(copied / "mcs_points" / "status"), mode="r+")
    status[REDUCED_SAMPLES // 2:] = store.STATUS_PENDING
    text = report.build_report(copy_dir, tmp_path / "report.md", tmp_path / "figures").read_text("utf-8")
    assert "**Incomplete.**" in text and f"{REDUCED_SAMPLES // 2} of {REDUCED_SAMPLES} MCS samples" in text
    assert f"Monte Carlo with {REDUCED_SAMPLES // 2} samples" in text
    assert "not computed: `paper-case-study` not in the store" in text and "+48 %" in text and "6.99 mm" in text
