"""Maximum likelihood in the robot-only setting (swarm.core.estimators.ml)."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from helpers.scenes import (
    POSE,
    TRIANGLE,
    coord,
    heading_error,
    measurement_from,
    noiseless_readings,
    scenes,
    true_distances,
    true_global_pose,
)

from swarm.core.scenario import load_scenario
from swarm.core.crlb import crlb
from swarm.core.estimators import REASONS, BeaconObservation, Measurement, get_estimator, ml
from swarm.core.geometry import Layout, basic_layout, beacon_frame, enhanced_layout, rotation_z
from swarm.core.radio import LogDistanceModel, WebotsModel
from swarm.core.sim import run_batch

ESTIMATE = ml.estimate
#: The enhanced layout plus a receiver on a 0.2 m mast: not coplanar.
MAST = Layout(("C", "F", "L", "B", "R", "T"), [*enhanced_layout().positions, (0.0, 0.0, 0.2)])


def assert_exact(fix, pose, beacons, tol=1e-9):
    assert fix.ok, fix
    position, heading = true_global_pose(pose, beacons)
    np.testing.assert_allclose(fix.position, position, rtol=0, atol=tol)
    assert heading_error(fix.heading, heading) < tol


def noisy_measurement(rng, layout, pose, beacons, sigma, packets=100):
    model = WebotsModel(sigma=sigma)
    mean = noiseless_readings(layout, pose, beacons, model)
    mean = mean * (1.0 + sigma / np.sqrt(packets) * rng.standard_normal(mean.shape))
    return measurement_from(layout, mean, model, packets=packets)


# --- noiseless exactness -------------------------------------------------------------------


@settings(max_examples=150)
@given(scenes(above=False), st.sampled_from([0.1, 0.2, 0.35]), st.sampled_from([0.0, 0.1, 0.5]))
def test_noiseless_planar_fix_is_exact(scene, radius, sigma):
    # sigma is the model's calibration (weights); the readings themselves are noise-free.
    pose, beacons = scene
    layout = enhanced_layout(radius)
    model = WebotsModel(sigma=sigma)
    fix = ESTIMATE(measurement_from(layout, noiseless_readings(layout, pose, beacons, model), model))
    assert_exact(fix, pose, beacons)
    assert fix.method == "ml" and fix.covariance.shape == (4, 4)


@settings(max_examples=60)
@given(scenes(above=False))
def test_noiseless_planar_fix_is_exact_for_other_layouts_and_in_dbm(scene):
    pose, beacons = scene
    ring = Layout(("F", "L", "B", "R"), enhanced_layout().positions[1:])  # no centre receiver
    for layout in (basic_layout(), enhanced_layout(), ring):
        for sigma_db in (0.0, 4.0):
            model = LogDistanceModel(p0_dbm=-35.0, exponent=2.7, sigma_db=sigma_db)
            fix = ESTIMATE(measurement_from(layout, noiseless_readings(layout, pose, beacons, model), model))
            assert_exact(fix, pose, beacons, tol=1e-8)


@settings(max_examples=80)
@given(scenes(above=True))
def test_noiseless_planar_fix_with_known_beacon_heights(scene):
    pose, beacons = scene
    layout = enhanced_layout()
    heights = beacons[:, 2] - pose[2]  # robot frame: the robot only turns about z
    fix = ESTIMATE(measurement_from(layout, noiseless_readings(layout, pose, beacons)), heights=heights)
    assert_exact(fix, pose, beacons)


@settings(max_examples=80)
@given(scenes(above=True))
def test_noiseless_3d_fix_with_beacons_on_or_above_the_receiver_plane(scene):
    # Coplanar receivers: +z is the right sign for beacons at or above the plane.
    pose, beacons = scene
    layout = enhanced_layout()
    fix = ESTIMATE(measurement_from(layout, noiseless_readings(layout, pose, beacons)), planar=False)
    assert_exact(fix, pose, beacons, tol=1e-8)
    assert "z-sign" in fix.detail


@settings(max_examples=60)
@given(scenes(above=True), st.lists(st.booleans(), min_size=3, max_size=3))
def test_noiseless_3d_fix_with_an_off_plane_receiver_any_side(scene, below):
    pose, beacons = scene
    beacons = beacons.copy()
    for j, flip in enumerate(below):
        if flip:
            beacons[j, 2] = 2 * pose[2] - beacons[j, 2]  # mirror below the robot's plane
    fix = ESTIMATE(measurement_from(MAST, noiseless_readings(MAST, pose, beacons)), planar=False)
    assert_exact(fix, pose, beacons, tol=1e-8)
    assert fix.detail == ""


def test_coplanar_receivers_mirror_a_beacon_below_the_plane_and_a_mast_resolves_it():
    # C one metre below the robot: every range of a coplanar layout is the same as for its
    # mirror image one metre above, so the ML (taking +z, as the paper does) returns the pose
    # in the mirrored scene, which is a different pose; a receiver off the plane tells them apart.
    below = TRIANGLE.copy()
    below[2, 2] = -1.0
    mirrored = below.copy()
    mirrored[2, 2] = +1.0
    layout = enhanced_layout()
    np.testing.assert_allclose(true_distances(layout, POSE, below), true_distances(layout, POSE, mirrored), atol=1e-12)
    wrong = ESTIMATE(measurement_from(layout, noiseless_readings(layout, POSE, below)), planar=False)
    assert_exact(wrong, POSE, mirrored)
    truth, _ = true_global_pose(POSE, below)
    assert np.linalg.norm(wrong.position - truth) > 0.2
    assert "took +z" in wrong.detail
    right = ESTIMATE(measurement_from(MAST, noiseless_readings(MAST, POSE, below)), planar=False)
    assert_exact(right, POSE, below)


# --- the solver --------------------------------------------------------------------------------


def _robocentric(pose, beacons):
    return (np.asarray(beacons) - pose[:3]) @ rotation_z(pose[3])  # R^T (b - p)


@pytest.mark.parametrize("sigma", [0.0, 0.1, 0.3])
def test_solver_converges_to_the_same_minimum_from_bad_starts(sigma):
    rng = np.random.default_rng(4)
    layout = enhanced_layout()
    pose = np.array([-0.6, 3.9, 0.0, 2.4])
    model = WebotsModel(sigma=max(sigma, 0.1))
    d = true_distances(layout, pose, TRIANGLE).T  # (3 beacons, 5 receivers)
    ranges = d * (1.0 + sigma / 20.0 * rng.standard_normal(d.shape))
    counts = np.full(ranges.shape, 100.0)
    reference = ml.fit_sources(layout.positions, ranges, counts, model, "planar", ml.start_positions(layout, ranges))
    assert np.all(reference.converged)
    if sigma == 0.0:
        np.testing.assert_allclose(reference.position, _robocentric(pose, TRIANGLE), atol=1e-10)
    good = reference.position
    starts = {
        "antipode": -good,
        "quarter turn": good @ rotation_z(np.pi / 2).T,
        "three times as far": 3.0 * good,
        "a third as far": good / 3.0,
        "origin": np.zeros((3, 3)),
        "not a number": np.full((3, 3), np.nan),
    }
    for offset in rng.uniform(-3.0, 3.0, size=(4, 3, 3)):
        starts[f"offset {offset[0, 0]:+.2f}"] = good + offset * [1, 1, 0]
    for name, start in starts.items():
        fit = ml.fit_sources(layout.positions, ranges, counts, model, "planar", start)
        assert np.all(fit.converged), name
        np.testing.assert_allclose(fit.position, good, atol=1e-7, err_msg=name)
        np.testing.assert_allclose(fit.cost, reference.cost, rtol=1e-9, atol=1e-12, err_msg=name)


def test_estimate_survives_a_bad_closed_form_start(monkeypatch):
    rng = np.random.default_rng(9)
    measurement = noisy_measurement(rng, enhanced_layout(), POSE, TRIANGLE, 0.2)
    reference = ESTIMATE(measurement)
    monkeypatch.setattr(ml, "start_positions", lambda layout, ranges: -np.ones((3, 3)) * 7.0)
    fix = ESTIMATE(measurement)
    np.testing.assert_allclose(fix.position, reference.position, atol=1e-7)
    assert heading_error(fix.heading, reference.heading) < 1e-7


# --- the heavy tail: a fold of the frame map, not a search failure ---------------------------

#: One of the benchmark's worst fixes at sigma = 0.2 (tools/bench_accuracy.py, arena region, seed
#: 0; 12 x its bound): a robot 6.3 m from A and 4.4 m from B, and the standard normal draws of
#: its mean readings (receivers C, F, L, B, R x beacons A, B, C), rounded.
FOLD_POSE = np.array([4.563, 4.344, 0.0, 0.483])
FOLD_NORMALS = np.array(
    [[0.266, 0.205, 0.931], [-1.153, -1.247, 0.162], [0.052, 0.164, 1.590], [-0.579, 0.751, 0.384], [2.367, -1.402, -0.546]]
)


def _exact_nll(model, mean, s, layout, packets=100):
    """Negative log-likelihood of one beacon's mean readings, N(S, sigma^2 S^2 / K), at ``s``."""
    power = model.mean_power(np.linalg.norm(s[None, :] - layout.positions, axis=1))
    variance = np.square(model.sigma * power) / packets
    return 0.5 * np.sum(np.square(mean - power) / variance + np.log(variance))


def test_a_benchmark_outlier_is_the_maximum_likelihood_fix_of_a_folded_frame():
    layout, sigma = enhanced_layout(), 0.2
    model = WebotsModel(sigma=sigma)
    mean = model.mean_power(true_distances(layout, FOLD_POSE, TRIANGLE)) * (1.0 + sigma / 10.0 * FOLD_NORMALS)
    fix = ESTIMATE(measurement_from(layout, mean, model))
    truth, _ = true_global_pose(FOLD_POSE, TRIANGLE)
    error = np.linalg.norm(fix.position - truth)
    assert error > 10.0 * crlb(TRIANGLE, FOLD_POSE, layout, model, 100).position_rms_m  # 3.1 m vs 0.25 m
    assert np.sqrt(np.trace(fix.covariance[:2, :2])) > error  # its own covariance says so (4.2 m)

    ranges = model.range_from_reading(mean).T
    counts = np.full(ranges.shape, 100.0)
    fit = ml.fit_sources(layout.positions, ranges, counts, model, "planar", ml.start_positions(layout, ranges))
    # Each beacon's fit is the global minimum: 108 further starts find nothing lower.
    bearings = np.linspace(0.0, 2.0 * np.pi, 36, endpoint=False)
    rows = np.repeat(np.arange(3), 108)
    scale = np.tile(np.repeat([0.5, 1.0, 1.5], 36), 3) * ranges[rows, 0]
    angle = np.tile(bearings, 9)
    starts = np.column_stack([scale * np.cos(angle), scale * np.sin(angle), np.zeros(len(rows))])
    others = ml.fit_sources(layout.positions, ranges[rows], counts[rows], model, "planar", starts)
    for j in range(3):
        assert np.min(others.cost[rows == j]) >= fit.cost[j] - 1e-9
    # A genuine maximum-likelihood fix: the truth explains the readings worse, by an ordinary
    # margin for the likelihood ratio of six coordinates (chi2(6) 95 % quantile 12.59).
    robocentric = _robocentric(FOLD_POSE, TRIANGLE)
    ratio = 2.0 * sum(_exact_nll(model, mean[:, j], robocentric[j], layout) - _exact_nll(model, mean[:, j], fit.position[j], layout) for j in range(3))
    assert 0.0 < ratio < 12.59
    # The fold: A and B seem to subtend 0.12 rad instead of 0.68, so |AB| shrinks from 4 to 2 m.
    assert np.linalg.norm(fit.position[0] - fit.position[1]) < 0.6 * np.linalg.norm(TRIANGLE[1] - TRIANGLE[0])


# --- covariance ----------------------------------------------------------------------------


def test_covariance_is_symmetric_psd_with_fixed_z_and_zero_without_noise():
    rng = np.random.default_rng(2)
    fix = ESTIMATE(noisy_measurement(rng, enhanced_layout(), POSE, TRIANGLE, 0.1))
    cov = fix.covariance
    np.testing.assert_array_equal(cov, cov.T)
    assert np.all(np.linalg.eigvalsh(cov) >= -1e-15)
    assert np.all(cov[2, :] == 0.0) and np.all(cov[:, 2] == 0.0)  # z known in the plane
    assert cov[0, 0] > 0 and cov[1, 1] > 0 and cov[3, 3] > 0
    exact = ESTIMATE(measurement_from(enhanced_layout(), noiseless_readings(enhanced_layout(), POSE, TRIANGLE), WebotsModel(sigma=0.0)))
    np.testing.assert_array_equal(exact.covariance, np.zeros((4, 4)))
    spatial = ESTIMATE(noisy_measurement(rng, MAST, POSE, TRIANGLE, 0.1), planar=False)
    assert spatial.ok and spatial.covariance[2, 2] > 0


def test_first_order_covariance_is_second_order_without_curvature():
    # pose_covariance's second-order terms vanish for a vanishing covariance faster than the
    # first-order one: at sigma -> 0 both agree, at sigma = 0.2 the second order adds variance.
    rng = np.random.default_rng(5)
    beacons = _robocentric(POSE, TRIANGLE)
    base = np.zeros((3, 3, 3))
    for j in range(3):
        a = rng.standard_normal((2, 2))
        base[j, :2, :2] = a @ a.T + np.eye(2)
    for scale, close in ((1e-10, True), (4e-3, False)):
        first = ml.pose_covariance(beacons, scale * base, (0, 1), second_order=False)
        second = ml.pose_covariance(beacons, scale * base, (0, 1))
        assert np.allclose(first, second, rtol=1e-6, atol=0) is close
        assert np.trace(second) >= np.trace(first)


@settings(max_examples=100)
@given(st.lists(coord(-10, 10), min_size=9, max_size=9))
def test_vectorized_frame_map_matches_beacon_frame(values):
    a, b, c = np.reshape(values, (3, 3))
    try:
        frame = beacon_frame(a, b, c)
    except ValueError:
        return
    n = np.linalg.norm(np.cross(b - a, c - a))
    if n < 1e-6 * np.linalg.norm(b - a) * np.linalg.norm(c - a):
        return  # nearly collinear: both are ill-conditioned
    forward = frame.rotation[:, 0]  # R e_x: the robot's forward axis in the global frame
    if np.hypot(forward[0], forward[1]) < 1e-3:
        return  # forward axis (nearly) vertical in the beacons' frame: heading undefined
    pose = ml.frame_pose(a, b, c)
    np.testing.assert_allclose(pose[:3], frame.to_global(np.zeros(3)), atol=1e-9 * (1 + np.max(np.abs(values))))
    assert heading_error(pose[3], float(frame.heading_to_global(0.0))) < 1e-9


# --- failures --------------------------------------------------------------------------------


@pytest.mark.parametrize(
    ("beacons", "reason"),
    [
        ([[0, 0, 0], [2, 0, 0], [5, 0, 0]], "collinear-beacons"),
        ([[0, 0, 0], [0, 0, 0], [2, 3, 0]], "coincident-beacons"),
        ([[1, 1, 0], [3, 2, 0], [1, 1, 0]], "coincident-beacons"),
        ([[-2, -1, 0], [1, 0.5, 0], [3, 1.5, 0]], "collinear-beacons"),
    ],
)
@pytest.mark.parametrize("planar", [True, False])
def test_degenerate_beacons_give_no_fix(beacons, reason, planar):
    layout = enhanced_layout()
    fix = ESTIMATE(measurement_from(layout, noiseless_readings(layout, np.array([0.7, 2.2, 0.0, 0.3]), beacons)), planar=planar)
    assert not fix.ok and fix.reason == reason and fix.position is None and fix.covariance is None


def _observations(layout, mean, count=100):
    return {role: BeaconObservation(mean=np.full(layout.size, mean, dtype=float), count=np.full(layout.size, count)) for role in "ABC"}


def test_receivers_in_one_tilted_plane_give_no_3d_fix():
    # C, F, T span the robot's xz plane: every beacon has a mirror image across it with the
    # same ranges, and no convention picks one (the planar option still works: heights known).
    layout = Layout(("C", "F", "T"), [(0, 0, 0), (0.2, 0, 0), (0, 0, 0.2)])
    beacons = TRIANGLE + [[0, 0, 0.3], [0, 0, -0.2], [0, 0, 0.5]]
    model = WebotsModel(sigma=0.1)
    measurement = measurement_from(layout, noiseless_readings(layout, POSE, beacons, model), model, 100)
    fix = ESTIMATE(measurement, planar=False)
    assert not fix.ok and fix.reason == "layout-unsupported" and "mirror" in fix.detail


def test_input_failures_have_their_reasons():
    layout = enhanced_layout()
    model = WebotsModel()
    good = noiseless_readings(layout, POSE, TRIANGLE)
    obs = measurement_from(layout, good).observations
    cases = {
        "missing-beacon": Measurement(layout, model, {k: v for k, v in obs.items() if k != "B"}),
        "too-few-packets": measurement_from(layout, good, packets=3, min_packets=10),
        "reading-not-finite": Measurement(layout, model, {**obs, "C": BeaconObservation(np.full(5, np.nan), np.full(5, 100))}),
        "reading-not-positive": Measurement(layout, model, {**obs, "A": BeaconObservation(-good[:, 0], np.full(5, 100))}),
        "range-overflow": Measurement(layout, model, _observations(layout, 1e-310)),
        "layout-unsupported": Measurement(
            Layout(("C", "F", "B"), [(0, 0, 0), (0.2, 0, 0), (-0.2, 0, 0)]), model, _observations(Layout(("C", "F", "B"), np.zeros((3, 3))), 0.1)
        ),
    }
    for reason, measurement in cases.items():
        for planar in (True, False):
            fix = ESTIMATE(measurement, planar=planar)
            assert fix.reason == reason, (reason, planar, fix)
            assert fix.detail and reason in REASONS


any_reading = st.one_of(
    st.floats(allow_nan=True, allow_infinity=True),
    st.floats(1e-320, 1e-250),
    st.floats(1e-4, 10.0),
)


@settings(max_examples=150)
@given(st.lists(any_reading, min_size=15, max_size=15), st.booleans(), st.sampled_from(["webots", "dbm"]))
def test_no_nan_escapes_for_any_readings(values, planar, kind):
    layout = enhanced_layout()
    model = WebotsModel() if kind == "webots" else LogDistanceModel()
    readings = np.reshape(values, (5, 3))
    if kind == "dbm":
        readings = np.where(np.isfinite(readings), -40.0 - 20 * np.log10(np.abs(readings) + 1e-300), readings)
    fix = ESTIMATE(measurement_from(layout, readings, model), planar=planar)
    if fix.ok:
        assert np.all(np.isfinite(fix.position)) and np.isfinite(fix.heading)
        assert np.all(np.isfinite(fix.covariance))
    else:
        assert fix.reason in REASONS and fix.position is None


@settings(max_examples=60)
@given(scenes(above=False), st.sampled_from([0.1, 0.5, 2.0]), st.integers(0, 2**32 - 1), st.booleans())
def test_noisy_fixes_are_finite_even_at_absurd_noise(scene, sigma, seed, planar):
    pose, beacons = scene
    fix = ESTIMATE(noisy_measurement(np.random.default_rng(seed), enhanced_layout(), pose, beacons, sigma, packets=4), planar=planar)
    if fix.ok:
        assert np.all(np.isfinite(fix.position)) and np.isfinite(fix.heading) and np.all(np.isfinite(fix.covariance))
    else:
        assert fix.reason in REASONS


# --- wiring -------------------------------------------------------------------------------------


def test_ml_is_registered_and_configurable():
    assert get_estimator("ml") is ml.estimate
    scenario = load_scenario(overrides=["agent.localizer=ml", "agent.fixes=2", "radio.sigma=0"])
    assert scenario.agent.localizer == "ml"
    result = run_batch(scenario)
    assert result.completed and len(result.fixes) == 4
    for record in result.fixes:
        assert record.method == "ml" and record.reason is None
        assert record.error_m < 1e-9 and abs(record.heading_error_rad) < 1e-9
