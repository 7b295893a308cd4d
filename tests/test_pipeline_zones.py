"""The whole zone at once: zone selectors, their expansion, the ``zones/<n>`` groups and the envelope plot.

Every stored figure is recomputed here from what the store holds independently of the zone stage
(the full-rate histories of the points group, the per-response pdem group).
"""

import json

import numpy as np
import pint
import pytest
import xarray as xr
import zarr

from tbtss_core import build_model
from tbtss_core.names import expand_zone, track_dof_name, zone_parts, zone_positions
from workers import runner, store
from workers.study_spec import SpecError, validate_spec

PAD = {"random": ["k_pc"], "k_pc": {"mean": 79e6, "std": 20e6, "shared": True}}
ZONE = "displacement:rail.z@x=2..6"


def open_group(path, group):
    return xr.open_zarr(path, group=group, consolidated=False).load()


# --------------------------------------------------------------------------- names and the spec
def test_a_zone_selector_expands_to_every_pad_named_as_the_model_resolves_it(small_study):
    assert zone_parts("displacement:rail.left.z@x=-1.5..60") == ("displacement", "rail.left.z", -1.5, 60.0)
    assert zone_parts("displacement:rail.z@x=10") is None and zone_parts("rail.z@x=0..1") is None
    assert zone_positions(0.0, 1.3, 0.65) == [0.0, 0.65, 1.3]
    assert expand_zone("velocity:sleeper.z@x=0.1..1.3", 0.65) == ["velocity:sleeper.z@x=0.650",
                                                                  "velocity:sleeper.z@x=1.300"]
    with pytest.raises(ValueError, match="ends before it starts"):
        expand_zone("displacement:rail.z@x=5..1", 0.6)
    spec = validate_spec(small_study(responses=["displacement:rail.z@x=0..20", "acceleration:car1.body.z"]))
    names = spec.zones[0].responses
    spacing = spec.track.sleeper_spacing
    assert len(names) == int(20 / spacing + 1e-9) + 1 and spec.responses == [*names, "acceleration:car1.body.z"]
    # every expanded name is the name the model itself gives the DOF it selects (one grammar)
    model = build_model(spec.simulation_spec())
    targets = [n.split(":", 1)[1] for n in names]
    assert [model.requested_names[t] for t in targets] == targets
    assert targets[3] == track_dof_name("rail.z", 3 * spacing)
    # the canonical JSON (identity) keeps the selector; the stored spec expands to the same study
    assert json.loads(spec.canonical_json())["responses"] == ["displacement:rail.z@x=0..20", "acceleration:car1.body.z"]
    again = validate_spec(json.loads(spec.canonical_json()), stored=True)
    assert again.spec_hash() == spec.spec_hash() and again.responses == spec.responses
    three = validate_spec(small_study(model="3d", responses=["displacement:rail.left.y@x=0..2", "acceleration:car1.body.y"]))
    assert three.zones[0].responses[-1] == f"displacement:rail.left.y@x={3 * spacing:.3f}"


def test_zone_selectors_are_validated_with_their_field_paths(small_study):
    cases = {
        "wheel_rail_force:rail.z@x=0..3": "names a DOF variable",
        "displacement:rail.z@x=0.1..0.2": "holds no pad",
        "displacement:rail.z@x=0..500": "outside the modelled track",
        "displacement:rail.left.z@x=0..5": "3D model",
    }
    for selector, reason in cases.items():
        with pytest.raises(SpecError) as info:
            validate_spec(small_study(responses=["acceleration:car1.body.z", selector]))
        found = {p.path: p.message for p in info.value.problems}
        assert reason in found["responses[1]"], (selector, found)
    with pytest.raises(SpecError) as info:   # a single name on a pad the zone covers (one DOF, two names)
        validate_spec(small_study(responses=["displacement:rail.z@x=0..5", "displacement:rail.z@x=0.6"]))
    assert "a position of the zone responses[0]" in {p.path: p.message for p in info.value.problems}["responses[1]"]
    with pytest.raises(SpecError) as info:
        validate_spec(small_study(responses=["acceleration:car1.body.z"], limits={ZONE: 1e-3}))
    assert "neither one of the responses" in {p.path: p.message for p in info.value.problems}[f"limits.{ZONE}"]


# --------------------------------------------------------------------------- the stage
@pytest.fixture(scope="module")
def zone_study(tmp_path_factory):
    from conftest import SMALL_STUDY

    data = {**SMALL_STUDY, "analysis": "pdem", "random_parameters": PAD, "design": {"method": "gp", "n": 8},
            "points_per_task": 8, "responses": [ZONE, "acceleration:car1.body.z"],
            "limits": {ZONE: {"value": -1.2e-3, "side": "lower"}}}
    outcome = runner.run_in_process(data, tmp_path_factory.mktemp("zones"))
    assert outcome.status == "completed", outcome.summary
    return outcome, validate_spec(data)


def test_the_zone_group_holds_every_position_s_statistics_and_envelope(zone_study):
    outcome, spec = zone_study
    zone = open_group(outcome.path, "zones/1")
    pdem = open_group(outcome.path, "pdem")
    full = open_group(outcome.path, "full_rate")
    probability = open_group(outcome.path, "points").probability.values
    names = list(spec.zones[0].responses)
    assert list(zone.response.values) == names and zone.sizes["position"] == len(names) == 6
    np.testing.assert_allclose(zone.position.values, [float(n.rpartition("=")[2]) for n in names])
    # the statistics along position are the per-response PDEM's
    for j, name in enumerate(names):
        row = list(pdem.response.values).index(name)
        for stat in ("mean", "std", "lower", "upper"):
            np.testing.assert_array_equal(zone[stat].values[j], pdem[stat].values[row])
    # the envelope: the extremes over the window of those statistics
    t0, t1 = spec.analysis_window()
    shown = (zone.time.values >= t0 - 1e-12) & (zone.time.values <= t1 + 1e-12)
    np.testing.assert_allclose(zone.upper_max.values, zone.upper.values[:, shown].max(axis=1))
    np.testing.assert_allclose(zone.mean_min.values, zone["mean"].values[:, shown].min(axis=1))
    # each point's running maximum of -z (a lower limit) from the full-rate histories
    inside = (full.time.values >= t0 - 1e-12) & (full.time.values <= t1 + 1e-12)
    z = np.stack([full.displacement.sel(dof=n.split(":", 1)[1]).values for n in names], axis=-1)
    maxima = (-z[:, inside]).max(axis=1)
    np.testing.assert_allclose(zone.passage_maximum.values, maxima, rtol=1e-12)
    beyond = maxima > 1.2e-3
    np.testing.assert_allclose(zone.exceedance_probability.values, probability @ beyond)
    p = zone.exceedance_probability.values
    np.testing.assert_allclose(zone.standard_error.values, np.sqrt(p * (1 - p) / 8), atol=1e-15)
    assert ((p > 0) & (p < 1)).any() and (p < 1).any(), p        # the limit lies inside the spread somewhere
    # the GDEE of W: within one point's probability of the count, its mean within the points' spread
    assert np.all(np.abs(zone.pdem_exceedance.values - p) < 1 / 8 + 1e-9)
    spread = maxima.max(axis=0) - maxima.min(axis=0)
    assert np.all(np.abs(zone.maximum_mean.values - probability @ maxima) < 0.1 * spread)
    assert np.all(zone.maximum_lower.values <= zone.maximum_mean.values)
    assert np.all(zone.maximum_mean.values <= zone.maximum_upper.values)
    # the limit over the zone in the limits group: the maximum anywhere along it
    limits = open_group(outcome.path, "limits")
    np.testing.assert_allclose(limits.passage_maximum.sel(limit=ZONE).values, maxima.max(axis=1), rtol=1e-12)
    assert float(limits.exceedance_probability.sel(limit=ZONE)) == pytest.approx(probability @ beyond.any(axis=1))
    summary = json.loads(store.read_attrs(outcome.path)["summary"])["zones"][ZONE]
    assert summary["group"] == "zones/1" and summary["positions"] == 6
    assert summary["largest_exceedance_probability"] == pytest.approx(p.max())


def test_the_zone_group_is_chunked_for_profiles_and_described_with_units(zone_study):
    outcome, _ = zone_study
    from workers.zones import zone_chunks

    array = zarr.open_array(str(outcome.path / "zones" / "1" / "mean"), mode="r")
    assert array.chunks == zone_chunks(*array.shape) == (6, array.shape[1])   # a small zone: one chunk
    assert zone_chunks(98, 20_001) == (32, 4096)                # 4 chunks a profile, 5 a history
    registry = pint.UnitRegistry()
    with xr.set_options(keep_attrs=True):
        zone = xr.open_zarr(outcome.path, group="zones/1", consolidated=False)
    for name, variable in {**zone.data_vars, **{k: zone[k] for k in ("position", "time", "point")}}.items():
        assert variable.attrs.get("long_name"), name
        registry.parse_units(variable.attrs["units"])
    assert zone["mean"].attrs["units"] == "m" and zone.exceedance_probability.attrs["units"] == "1"
    tree = xr.open_datatree(outcome.path, engine="zarr")
    assert "/zones/1" in tree.groups


def test_a_deterministic_zone_is_the_profile_of_its_one_run(small_study, tmp_path):
    data = small_study(responses=["displacement:sleeper.z@x=0..3"])
    outcome = runner.run_in_process(data, tmp_path)
    assert outcome.status == "completed", outcome.summary
    zone = open_group(outcome.path, "zones/1")
    points = open_group(outcome.path, "points")
    for j, name in enumerate(zone.response.values):
        history = points.displacement.sel(dof=str(name).split(":", 1)[1]).values[0]
        np.testing.assert_array_equal(zone["mean"].values[j], history)
        assert not zone["std"].values[j].any()


def test_the_envelope_plot_is_offered_and_drawn(zone_study):
    from service import plots
    from service.results import open_study

    outcome, spec = zone_study
    study = open_study(str(outcome.path.parent), outcome.path.name[:-5])
    catalogue = plots.catalog(study)
    assert catalogue["envelope-0"].response == ZONE
    image = plots.render(study, "envelope-0")
    assert image[:8] == plots.PNG_SIGNATURE and len(image) > 20_000


def test_the_zone_group_is_offered_for_download(zone_study, tmp_path):
    from service import results

    outcome, _ = zone_study
    study = results.open_study(str(outcome.path.parent), outcome.path.name[:-5])
    assert "zones-1" in results.groups(study) and "zones" not in results.groups(study)
    netcdf = results.group_netcdf(study, "zones-1", tmp_path / "zone.nc")
    with xr.open_dataset(netcdf, engine="scipy") as loaded:
        assert loaded.sizes["position"] == 6 and loaded.attrs["group"] == "zones/1"
    archive = results.group_zip(study, "zones-1", tmp_path / "zone.zarr.zip")
    with xr.open_zarr(zarr.storage.ZipStore(archive, mode="r"), group="zones/1", consolidated=False) as loaded:
        np.testing.assert_array_equal(loaded["mean"].values, open_group(outcome.path, "zones/1")["mean"].values)


def test_a_resumed_study_rewrites_a_missing_zone_identically(zone_study):
    from workers import graph

    outcome, _ = zone_study
    before = open_group(outcome.path, "zones/1")
    store.write_region(outcome.path, "stages", {"zones": (("zones_task",), np.zeros(1, dtype=np.int8))},
                       {"zones_task": slice(0, 1)})
    import shutil

    shutil.rmtree(outcome.path / "zones" / "1")
    graph.run_locally(outcome.path)                    # nothing else to do: only the zone runs again
    after = open_group(outcome.path, "zones/1")
    xr.testing.assert_identical(before, after)
    assert bool(store.stage_flags(outcome.path)["zones"][0])


def test_a_monte_carlo_zone_takes_the_sample_statistics(small_study, tmp_path):
    data = small_study(analysis="mcs", random_parameters=PAD, mcs={"n_samples": 4, "seed": 3},
                       responses=["acceleration:car1.body.z", "velocity:ballast.z@x=8..9.9"])
    outcome = runner.run_in_process(data, tmp_path)
    assert outcome.status == "completed", outcome.summary
    zone = open_group(outcome.path, "zones/1")
    mcs = open_group(outcome.path, "mcs")
    assert zone.attrs["statistics_from"].startswith("mcs") and zone.sizes["position"] == 3
    for j, name in enumerate(zone.response.values):
        np.testing.assert_array_equal(zone["upper"].values[j], mcs["upper"].sel(response=name).values)
    assert zone["mean"].attrs["units"] == "m/s" and "exceedance_probability" not in zone
    # without a limit, W is |z|: its mean is the equal-weight mean of the points' maxima
    np.testing.assert_allclose(zone.maximum_mean.values, zone.passage_maximum.values.mean(axis=0))


def test_the_envelope_of_a_moving_load_is_the_closed_form_at_every_pad(tmp_path):
    """Independent check of the envelope along x: a constant load at half the critical speed over a
    uniform Winkler-supported rail (no irregularity) deflects every pad of the zone by
    P·λ/(2k)/sqrt(1 − α²) as it passes (Timoshenko; tests/test_core_moving_load.py)."""
    ei, mass, modulus, spacing, load, alpha, ramp = 2.059e11 * 3.217e-5, 600.0, 5e6, 0.4, 70_000.0, 0.5, 60.0
    v_cr = (4 * modulus * ei / mass**2) ** 0.25
    data = {"name": "winkler", "analysis": "deterministic", "speed_kmh": alpha * v_cr * 3.6,
            "train": {"moving_loads": [{"force": load, "ramp_length": ramp}]},
            "irregularity": {"spectrum": "none"},
            "track": {"sleeper_spacing": spacing, "rail_mass_per_length": mass, "pad_stiffness": modulus * spacing,
                      "pad_damping": 0.0, "sleeper_mass": 1.0, "ballast_mass": 1.0, "ballast_stiffness": 1e12,
                      "ballast_damping": 0.0, "subgrade_block": False, "subgrade_stiffness": 1e12,
                      "subgrade_damping": 0.0, "ballast_shear": False, "zone_sections": 1, "section_length": 20.0,
                      "start_before_zone": ramp + 10.0, "end_after_zone": 5.0},
            "responses": ["displacement:rail.z@x=0..20"]}
    outcome = runner.run_in_process(data, tmp_path)
    assert outcome.status == "completed", outcome.summary
    zone = open_group(outcome.path, "zones/1")
    lam = (modulus / (4 * ei)) ** 0.25
    closed = load * lam / (2 * modulus) / np.sqrt(1 - alpha**2)
    assert zone.sizes["position"] == 51 and zone.attrs["side"] == "both"
    # the running maximum of |z| at each pad, and the smallest mean over the window (the deflection)
    # (measured: within 5.5e-4 of the closed form, spread 1.0e-3 along the 51 pads)
    np.testing.assert_allclose(zone.maximum_mean.values / closed, 1.0, atol=5e-3)
    np.testing.assert_allclose(-zone.mean_min.values / closed, 1.0, atol=5e-3)
    assert np.ptp(zone.maximum_mean.values) / closed < 5e-3        # uniform along x (translation invariance)
