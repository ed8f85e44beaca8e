"""The seed paper's closed-form estimator (swarm.core.estimators.paper) and the shared input checks."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import example, given, settings
from hypothesis import strategies as st
from helpers.scenes import (
    POSE,
    TRIANGLE,
    coord,
    heading_error,
    measurement_from,
    noiseless_readings,
    scenes,
    true_global_pose,
)

from swarm.core.estimators import REASONS, BeaconObservation, Measurement, get_estimator, paper
from swarm.core.geometry import Layout, basic_layout, enhanced_layout
from swarm.core.radio import LogDistanceModel, WebotsModel

ESTIMATE = paper.estimate


def assert_exact(fix, pose, beacons, tol=1e-9):
    assert fix.ok, fix
    position, heading = true_global_pose(pose, beacons)
    np.testing.assert_allclose(fix.position, position, rtol=0, atol=tol)
    assert heading_error(fix.heading, heading) < tol


# --- noiseless exactness -------------------------------------------------------------------


@settings(max_examples=250)
@given(scenes(), st.sampled_from([0.1, 0.2, 0.35]))
def test_noiseless_enhanced_layout_recovers_the_global_pose(scene, radius):
    pose, beacons = scene
    layout = enhanced_layout(radius)
    fix = ESTIMATE(measurement_from(layout, noiseless_readings(layout, pose, beacons)))
    assert_exact(fix, pose, beacons)


@settings(max_examples=200)
@given(scenes())
def test_noiseless_basic_layout_recovers_the_global_pose(scene):
    pose, beacons = scene
    layout = basic_layout()
    fix = ESTIMATE(measurement_from(layout, noiseless_readings(layout, pose, beacons)))
    assert_exact(fix, pose, beacons)


@given(scenes(above=False), coord(0.5, 3.0))
def test_noiseless_readings_at_any_emitter_power_and_in_dbm(scene, power):
    pose, beacons = scene
    layout = enhanced_layout()
    for model in (WebotsModel(power=power, sigma=0.0), LogDistanceModel(p0_dbm=-35.0, exponent=2.7, sigma_db=0.0)):
        readings = noiseless_readings(layout, pose, beacons, model)
        assert_exact(ESTIMATE(measurement_from(layout, readings, model)), pose, beacons, tol=1e-8)


@given(scenes(above=False, span=100.0, min_side=20.0), st.sampled_from(["webots", "dbm"]))
def test_far_in_plane_beacons_stay_in_plane(scene, kind):
    # The z radicand of an in-plane beacon is rounding noise that grows like d^3 / r; it must
    # still count as zero at 100 m, or the frame tilts by sqrt(noise) / |AB|.
    pose, beacons = scene
    layout = enhanced_layout()
    model = WebotsModel() if kind == "webots" else LogDistanceModel(sigma_db=0.0)
    readings = noiseless_readings(layout, pose, beacons, model)
    assert_exact(ESTIMATE(measurement_from(layout, readings, model)), pose, beacons, tol=1e-6)


def test_paper_geometry_equations_with_fixed_numbers():
    # The closed form by hand (F, L, B, R at r along +x, +y, -x, -y): a source at (x, y, z) = (1.0, -0.5, 0.3) seen from r = 0.2.
    layout, r = enhanced_layout(0.2), 0.2
    source = np.array([1.0, -0.5, 0.3])
    d = np.linalg.norm(layout.positions - source, axis=1)
    dc, df, dl, db, dr = d
    x_f = (dc**2 - df**2 + r**2) / (2 * r)
    x_b = -(dc**2 - db**2 + r**2) / (2 * r)
    y_l = (dc**2 - dl**2 + r**2) / (2 * r)
    y_r = -(dc**2 - dr**2 + r**2) / (2 * r)
    for value, truth in ((x_f, 1.0), (x_b, 1.0), (y_l, -0.5), (y_r, -0.5)):
        assert value == pytest.approx(truth, abs=1e-12)
    np.testing.assert_allclose(paper.robocentric_position(layout, d), source, atol=1e-12)


def test_groups_are_consecutive_receivers_around_the_ring():
    enhanced = enhanced_layout()
    _, groups = paper.receiver_groups(enhanced)
    names = {tuple(sorted(enhanced.names[i] for i in g)) for g in groups}
    assert names == {("F", "L"), ("B", "L"), ("B", "R"), ("F", "R")}
    basic = basic_layout()
    _, groups = paper.receiver_groups(basic)
    assert {tuple(sorted(basic.names[i] for i in g)) for g in groups} == {("F", "L"), ("F", "R")}


def test_in_plane_beacon_gets_z_exactly_zero():
    layout = enhanced_layout()
    source = np.array([3.7, -2.1, 0.0])
    d = np.linalg.norm(layout.positions - source, axis=1)
    assert paper.robocentric_position(layout, d)[2] == 0.0


TOWER = Layout(("C", "F", "L", "B", "R", "T"), [(0, 0, 0), (0.2, 0, 0), (0, 0.2, 0), (-0.2, 0, 0), (0, -0.2, 0), (0, 0, 0.15)])


def test_off_plane_layout_resolves_a_beacon_below_the_robot():
    # A receiver above the plane removes the sign ambiguity (least squares over all receivers).
    layout = TOWER
    beacons = TRIANGLE + [[0, 0, -0.5], [0, 0, 0.3], [0, 0, -1.0]]
    fix = ESTIMATE(measurement_from(layout, noiseless_readings(layout, POSE, beacons)))
    assert_exact(fix, POSE, beacons)


# --- beacons below the plane: the paper's z >= 0 choice ------------------------------------


@given(scenes(above=False), st.lists(coord(0.05, 2.0), min_size=3, max_size=3))
def test_all_beacons_below_the_plane_mirror_the_fix(scene, depths):
    """Coplanar receivers cannot tell z from -z; the paper takes +, so beacons *below* the
    robot's plane are mirrored above it. Mirroring every beacon mirrors the global frame too:
    the fix keeps (x, y) and heading but the sign of the robot's global z is wrong."""
    pose, beacons = scene
    below = beacons - np.c_[np.zeros((3, 2)), depths]
    layout = enhanced_layout()
    fix = ESTIMATE(measurement_from(layout, noiseless_readings(layout, pose, below)))
    position, heading = true_global_pose(pose, below)
    assert fix.ok
    np.testing.assert_allclose(fix.position, position * [1, 1, -1], atol=1e-9)
    assert heading_error(fix.heading, heading) < 1e-9
    if abs(position[2]) > 1e-3:
        assert np.linalg.norm(fix.position - position) > 1e-3


def test_one_beacon_below_the_plane_gives_the_wrong_fix():
    layout = enhanced_layout()
    below = TRIANGLE + [[0, 0, 0.5], [0, 0, 0.0], [0, 0, -0.8]]
    mirrored = below * [1, 1, 1]
    mirrored[2, 2] = +0.8  # what the estimator reconstructs: C mirrored above the plane
    fix = ESTIMATE(measurement_from(layout, noiseless_readings(layout, POSE, below)))
    assert fix.ok
    seen_as, _ = true_global_pose(POSE, mirrored)
    truth, truth_heading = true_global_pose(POSE, below)
    np.testing.assert_allclose(fix.position, seen_as, atol=1e-9)
    assert np.linalg.norm(fix.position - truth) > 0.1
    assert heading_error(fix.heading, truth_heading) > 1e-3


# --- rejections ------------------------------------------------------------------------------


def good_readings(layout=None):
    layout = enhanced_layout() if layout is None else layout
    return layout, noiseless_readings(layout, POSE, TRIANGLE)


def assert_rejected(fix, reason):
    assert not fix.ok
    assert fix.reason == reason, fix
    assert fix.position is None and fix.heading is None
    assert fix.detail


def test_missing_beacon():
    layout, readings = good_readings()
    m = measurement_from(layout, readings)
    obs = dict(m.observations)
    del obs["B"]
    fix = ESTIMATE(Measurement(layout, m.model, obs))
    assert_rejected(fix, "missing-beacon")
    assert "B" in fix.detail


def test_too_few_packets():
    layout, readings = good_readings()
    assert ESTIMATE(measurement_from(layout, readings, packets=100, min_packets=100)).ok
    m = measurement_from(layout, readings, packets=100, min_packets=100)
    obs = dict(m.observations)
    count = obs["C"].count.copy()
    count[3] = 99
    obs["C"] = BeaconObservation(obs["C"].mean, count)
    assert_rejected(ESTIMATE(Measurement(layout, m.model, obs, min_packets=100)), "too-few-packets")


@pytest.mark.parametrize("bad", [np.nan, np.inf, -np.inf])
def test_non_finite_reading(bad):
    layout, readings = good_readings()
    readings[2, 1] = bad
    assert_rejected(ESTIMATE(measurement_from(layout, readings)), "reading-not-finite")


@pytest.mark.parametrize("bad", [0.0, -0.0, -1e-3, -5.0])
def test_non_positive_reading(bad):
    layout, readings = good_readings()
    readings[4, 0] = bad
    assert_rejected(ESTIMATE(measurement_from(layout, readings)), "reading-not-positive")


def test_negative_dbm_is_a_valid_reading_for_the_log_distance_model():
    model = LogDistanceModel(sigma_db=0.0)
    layout = enhanced_layout()
    readings = noiseless_readings(layout, POSE, TRIANGLE, model)
    assert np.all(readings < 0)
    assert_exact(ESTIMATE(measurement_from(layout, readings, model)), POSE, TRIANGLE)


@pytest.mark.parametrize(
    "beacons, reason",
    [
        (np.array([[0.0, 0, 0], [4.0, 0, 0], [2.0, 0, 0]]), "collinear-beacons"),
        (np.array([[0.0, 3, 0], [4.0, 3, 0], [-2.0, 3, 0]]), "collinear-beacons"),
        (np.array([[0.0, 0, 0], [0.0, 0, 0], [2.0, 3, 0]]), "coincident-beacons"),
        (np.array([[0.0, 0, 0], [2.0, 3, 0], [2.0, 3, 0]]), "coincident-beacons"),
        (np.array([[2.0, 3, 0], [2.0, 3, 0], [2.0, 3, 0]]), "coincident-beacons"),
    ],
)
def test_degenerate_beacons(beacons, reason):
    layout = enhanced_layout()
    fix = ESTIMATE(measurement_from(layout, noiseless_readings(layout, POSE, beacons)))
    assert_rejected(fix, reason)


@pytest.mark.parametrize(
    "layout",
    [
        Layout(("F", "L", "B", "R"), [(0.2, 0, 0), (0, 0.2, 0), (-0.2, 0, 0), (0, -0.2, 0)]),  # no centre
        Layout(("C", "F", "B"), [(0, 0, 0), (0.2, 0, 0), (-0.2, 0, 0)]),  # perimeter collinear with C
        Layout(("C",), [(0, 0, 0)]),
        # Off the z = 0 plane but all in the xz plane: a least-squares solve would drop y.
        Layout(("C", "F", "T"), [(0, 0, 0), (0.2, 0, 0), (0, 0, 0.2)]),
        Layout(("C", "F", "B", "T"), [(0, 0, 0), (0.2, 0, 0), (-0.2, 0, 0.1), (0, 0, 0.2)]),
    ],
)
def test_unsupported_layout(layout):
    readings = np.full((layout.size, 3), 0.1)
    assert_rejected(ESTIMATE(measurement_from(layout, readings)), "layout-unsupported")


def test_readings_that_do_not_match_the_layout():
    layout, readings = good_readings()
    m = measurement_from(layout, readings)
    obs = dict(m.observations)
    obs["A"] = BeaconObservation(obs["A"].mean[:4], obs["A"].count[:4])
    assert_rejected(ESTIMATE(Measurement(layout, m.model, obs)), "layout-unsupported")


def test_estimators_are_looked_up_by_name():
    assert get_estimator("paper") is paper.estimate
    with pytest.raises(ValueError, match="unknown localizer"):
        get_estimator("nope")


# --- no NaN ever leaves the core -----------------------------------------------------------

any_reading = st.one_of(
    st.floats(allow_nan=True, allow_infinity=True),
    st.floats(1e-320, 1e-250),
    st.floats(1e-160, 1e-70),
    st.floats(1e-4, 10.0),
)


def assert_clean(fix):
    if fix.ok:
        assert fix.position.shape == (3,) and np.all(np.isfinite(fix.position)), fix
        assert fix.heading is not None and np.isfinite(fix.heading), fix
    else:
        assert fix.reason in REASONS
        assert fix.position is None and fix.heading is None


@settings(max_examples=200)
@given(
    st.lists(any_reading, min_size=18, max_size=18),
    st.lists(st.integers(0, 200), min_size=18, max_size=18),
    st.integers(0, 120),
    st.sampled_from(["enhanced", "basic", "tower"]),
)
def test_no_nan_escapes_for_any_readings(values, counts, min_packets, name):
    layout = {"enhanced": enhanced_layout(), "basic": basic_layout(), "tower": TOWER}[name]
    m = layout.size
    values, counts = np.array(values[: 3 * m]).reshape(m, 3), np.array(counts[: 3 * m]).reshape(m, 3)
    obs = {role: BeaconObservation(values[:, j], counts[:, j]) for j, role in enumerate("ABC")}
    with np.errstate(all="ignore"):
        fix = ESTIMATE(Measurement(layout, WebotsModel(), obs, min_packets=min_packets))
    assert_clean(fix)


@settings(max_examples=300)
@given(st.floats(-323.0, 307.0), st.lists(st.floats(0.5, 2.0), min_size=15, max_size=15))
@example(-100.0, list(np.linspace(0.5, 2.0, 15)))
@example(-320.0, list(np.linspace(0.5, 2.0, 15)))
def test_no_nan_escapes_for_any_positive_readings(exponent, jitter):
    # Tiny readings mean enormous ranges: their products used to overflow into a NaN frame.
    layout = enhanced_layout()
    with np.errstate(all="ignore"):
        readings = np.clip(10.0**exponent * np.array(jitter).reshape(5, 3), 5e-324, 1.7e308)
        assert_clean(ESTIMATE(measurement_from(layout, readings)))


@settings(max_examples=200)
@given(scenes(), st.floats(0.0, 0.5), st.integers(0, 2**32))
def test_no_nan_escapes_for_noisy_readings(scene, sigma, seed):
    pose, beacons = scene
    layout = enhanced_layout()
    rng = np.random.default_rng(seed)
    readings = noiseless_readings(layout, pose, beacons) * (1 + sigma * rng.standard_normal((5, 3)))
    with np.errstate(all="ignore"):
        assert_clean(ESTIMATE(measurement_from(layout, readings)))
