"""Joint maximum likelihood with known beacon coordinates (swarm.core.estimators.surveyed)."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from helpers.scenes import (
    POSE,
    TRIANGLE,
    coord,
    heading_error,
    headings,
    measurement_from,
    noiseless_readings,
    scenes,
)
from helpers.tools import load_tool

from swarm.core.crlb import crlb
from swarm.core.estimators import REASONS, BeaconObservation, Measurement, get_estimator, surveyed
from swarm.core.geometry import Layout, basic_layout, beacon_frame, enhanced_layout
from swarm.core.radio import LogDistanceModel, WebotsModel

ESTIMATE = surveyed.estimate
TOWER = Layout(("C", "F", "L", "B", "R", "T"), [(0, 0, 0), (0.2, 0, 0), (0, 0.2, 0), (-0.2, 0, 0), (0, -0.2, 0), (0, 0, 0.15)])


def surveyed_measurement(layout, pose, beacons, model=None, packets=100):
    model = WebotsModel(sigma=0.1) if model is None else model
    return measurement_from(layout, noiseless_readings(layout, pose, beacons, model), model, packets, coordinates=beacons)


def assert_pose(fix, pose, tol=1e-9):
    assert fix.ok, fix
    np.testing.assert_allclose(fix.position, pose[:3], rtol=0, atol=tol)
    assert heading_error(fix.heading, pose[3]) < tol


# --- noiseless exactness, from the closed-form start ---------------------------------------


@settings(max_examples=200)
@given(scenes(above=False), st.sampled_from(["enhanced", "basic"]))
def test_noiseless_planar_fix_is_exact_at_any_heading(scene, name):
    # The coordinates the beacons announce are the frame of the answer; the robot stands in
    # their plane at height 0 (planar option). Any heading: the start must find the right basin.
    pose, beacons = scene
    pose = pose.copy()
    pose[2] = 0.0
    beacons = beacons * [1, 1, 0]
    layout = enhanced_layout() if name == "enhanced" else basic_layout()
    assert_pose(ESTIMATE(surveyed_measurement(layout, pose, beacons)), pose)


@pytest.mark.parametrize("heading", np.linspace(-np.pi, np.pi, 37)[:-1] + 0.013)
def test_noiseless_heading_sweep_from_the_closed_form_start(heading):
    pose = np.array([2.5, -1.0, 0.0, heading])
    assert_pose(ESTIMATE(surveyed_measurement(enhanced_layout(), pose, TRIANGLE)), pose)


@given(headings, coord(-3, 3), coord(-3, 3), st.sampled_from([-0.4, 0.25, 0.8]))
def test_noiseless_3d_fix_with_an_off_plane_receiver(h, x, y, z):
    # planar=False estimates z as well; a receiver above the plane makes it observable.
    pose = np.array([x, y, z, h])
    assert_pose(ESTIMATE(surveyed_measurement(TOWER, pose, TRIANGLE), planar=False), pose, tol=1e-8)


def test_planar_height_option():
    pose = np.array([1.0, 2.0, 0.35, -2.0])
    fix = ESTIMATE(surveyed_measurement(enhanced_layout(), pose, TRIANGLE), planar=True, height=0.35)
    assert_pose(fix, pose)


def test_noise_free_model_gives_the_exact_fix_and_zero_covariance():
    # sigma = 0 means infinite information per range; the estimator must still solve.
    for model in (WebotsModel(sigma=0.0), LogDistanceModel(sigma_db=0.0)):
        fix = ESTIMATE(surveyed_measurement(enhanced_layout(), POSE, TRIANGLE, model))
        assert_pose(fix, POSE, tol=1e-8)
        np.testing.assert_array_equal(fix.covariance, np.zeros((4, 4)))


def test_log_distance_readings():
    model = LogDistanceModel(sigma_db=3.0)
    assert_pose(ESTIMATE(surveyed_measurement(enhanced_layout(), POSE, TRIANGLE, model)), POSE, tol=1e-8)


def test_covariance_is_the_known_beacons_bound_at_the_truth():
    model = WebotsModel(sigma=0.2)
    fix = ESTIMATE(surveyed_measurement(enhanced_layout(), POSE, TRIANGLE, model, packets=50))
    assert fix.ok
    bound = crlb(TRIANGLE, POSE, enhanced_layout(), model, 50, setting="known-beacons", planar=True)
    keep = [0, 1, 3]
    np.testing.assert_allclose(fix.covariance[np.ix_(keep, keep)], bound.covariance, rtol=1e-5)
    assert np.all(fix.covariance[2] == 0) and np.all(fix.covariance[:, 2] == 0)  # z held fixed
    assert np.all(np.linalg.eigvalsh(fix.covariance[np.ix_(keep, keep)]) > 0)


# --- rejections ------------------------------------------------------------------------------


def assert_rejected(fix, reason):
    assert not fix.ok and fix.reason == reason, fix
    assert fix.position is None and fix.heading is None and fix.covariance is None


def test_a_solve_that_runs_out_of_iterations_is_no_fix(monkeypatch):
    # From a start 2 m and 1.3 rad off, no iteration at all: that is not a fix, whatever the
    # start's information looks like.
    pose, beacons = np.array([1.2, 0.9, 0.0, 0.7]), TRIANGLE
    measurement = surveyed_measurement(enhanced_layout(), pose, beacons)
    monkeypatch.setattr(surveyed, "MAX_ITERATIONS", 0)
    fix = ESTIMATE(measurement, initial=np.array([3.0, 3.0, 0.0, 2.0]))
    assert not fix.ok and fix.reason == "not-converged"
    monkeypatch.undo()
    assert_pose(ESTIMATE(measurement, initial=np.array([3.0, 3.0, 0.0, 2.0])), pose, tol=1e-6)


def test_readings_that_fit_no_pose_with_the_announced_coordinates_give_no_fix():
    # Beacon C announces a place 3 m from where it is: the fit ended 0.6 m off with a
    # covariance of 8 mm; the readings' chi-square (hundreds of sd out) now says it.
    pose, model = np.array([1.5, 1.0, 0.0, 0.4]), WebotsModel(sigma=0.1)
    exact = noiseless_readings(enhanced_layout(), pose, TRIANGLE, model)
    readings = exact * (1.0 + 0.01 * np.random.default_rng(3).standard_normal(exact.shape))  # sigma / sqrt(K)
    m = measurement_from(enhanced_layout(), readings, model, 100, coordinates=TRIANGLE)
    assert ESTIMATE(m).ok
    lied = dict(m.observations)
    lied["C"] = dataclasses.replace(lied["C"], coordinates=TRIANGLE[2] + [0.0, 3.0, 0.0])
    fix = ESTIMATE(Measurement(m.layout, m.model, lied))
    assert not fix.ok and fix.reason == "readings-inconsistent" and "chi-square" in fix.detail



@pytest.mark.parametrize("model", [WebotsModel(sigma=0.0), LogDistanceModel(sigma_db=0.0)], ids=["webots", "log-distance"])
@pytest.mark.parametrize("error_m", [1.0, 1e-3])
def test_noise_free_readings_that_fit_no_pose_give_no_fix(model, error_m):
    # With no noise there is no chi-square: C announced 1 m off gave a fix 0.17 m off with a
    # zero covariance. Noise-free ranges must be fitted exactly.
    pose = np.array([1.5, 1.0, 0.0, 0.4])
    exact = surveyed_measurement(enhanced_layout(), pose, TRIANGLE, model)
    assert_pose(ESTIMATE(exact), pose)
    lied = dict(exact.observations)
    lied["C"] = dataclasses.replace(lied["C"], coordinates=TRIANGLE[2] + [error_m, 0.0, 0.0])
    fix = ESTIMATE(Measurement(exact.layout, model, lied))
    assert not fix.ok and fix.reason == "readings-inconsistent" and "noise-free ranges missed" in fix.detail

def test_a_start_in_a_wrong_basin_is_started_again_around_the_heading_circle(monkeypatch):
    # One of the bench's fixes at 6 dB (arena, seed 0, chunk 1, trial 12). From the closed-form
    # start the Gauss-Newton solver once settled 0.7 m off there (chi-square 2550 for 12
    # degrees of freedom); Newton steps reach the right minimum from it, but from a
    # dead-reckoned start 5 m off with the heading reversed the solver settles in a wrong
    # basin (chi-square 94 for 12).
    tool = load_tool("bench_accuracy")
    layout, model = enhanced_layout(tool.RADIUS_M), tool.make_model("log-distance", 6.0)
    rng = tool._chunk_rng(0, 1)
    poses = tool.sample_poses(rng, 100, *tool.REGIONS["arena"][:1], tool.MARGIN_M)
    readings = tool.mean_readings(model, tool.true_distances(poses, layout), rng.standard_normal((100, layout.size, 3)))
    observations = {r: BeaconObservation(readings[12, :, j], np.full(layout.size, 100), tool.TRIANGLE[j]) for j, r in enumerate("ABC")}
    measurement = Measurement(layout, model, observations)
    frame = beacon_frame(*tool.TRIANGLE)
    truth = frame.to_global(poses[12, :3])
    assert ESTIMATE(measurement).ok
    start = np.array([7.0, 3.0, 0.0, float(frame.heading_to_global(poses[12, 3:4])[0]) + np.pi])
    monkeypatch.setattr(surveyed, "HEADING_STARTS", 1)  # no second start
    assert ESTIMATE(measurement, initial=start).reason == "readings-inconsistent"
    monkeypatch.undo()
    fix = ESTIMATE(measurement, initial=start)
    assert fix.ok and np.linalg.norm(fix.position - truth) < 0.3


def test_coordinates_unknown():
    layout = enhanced_layout()
    m = measurement_from(layout, noiseless_readings(layout, POSE, TRIANGLE))  # no coordinates
    assert_rejected(ESTIMATE(m), "beacon-coordinates-unknown")
    obs = dict(surveyed_measurement(layout, POSE, TRIANGLE).observations)
    obs["C"] = BeaconObservation(obs["C"].mean, obs["C"].count, None)
    assert_rejected(ESTIMATE(Measurement(layout, m.model, obs)), "beacon-coordinates-unknown")


@pytest.mark.parametrize("bad", [np.nan, np.inf])
def test_non_finite_coordinates(bad):
    beacons = TRIANGLE.copy()
    m = surveyed_measurement(enhanced_layout(), POSE, beacons)
    obs = dict(m.observations)
    obs["B"] = BeaconObservation(obs["B"].mean, obs["B"].count, np.array([4.0, bad, 0.0]))
    assert_rejected(ESTIMATE(Measurement(m.layout, m.model, obs)), "reading-not-finite")


def test_all_beacons_at_one_point():
    beacons = np.array([[2.0, 3.0, 0.0]] * 3)
    assert_rejected(ESTIMATE(surveyed_measurement(enhanced_layout(), POSE, beacons)), "coincident-beacons")


def test_two_coincident_or_collinear_known_beacons_still_fix_the_robot():
    # Known coordinates plus the perimeter receivers still observe (x, y, heading).
    for beacons in (TRIANGLE * [1, 1, 1] + [[0, 0, 0], [-4, 0, 0], [0, 0, 0]], TRIANGLE * [1, 0, 1]):
        fix = ESTIMATE(surveyed_measurement(enhanced_layout(), POSE, beacons))
        assert_pose(fix, POSE, tol=1e-8)


def test_unobservable_z_is_refused_not_raised():
    # Coplanar receivers, beacons in the robot's plane, z free: z carries no information.
    assert_rejected(ESTIMATE(surveyed_measurement(enhanced_layout(), POSE, TRIANGLE), planar=False), "layout-unsupported")


@pytest.mark.parametrize(
    "change, reason",
    [
        (lambda obs: obs.pop("A"), "missing-beacon"),
        (lambda obs: obs.update(B=BeaconObservation(obs["B"].mean, obs["B"].count - 90, obs["B"].coordinates)), "too-few-packets"),
        (lambda obs: obs["C"].mean.__setitem__(1, np.nan), "reading-not-finite"),
        (lambda obs: obs["C"].mean.__setitem__(1, -0.5), "reading-not-positive"),
        (lambda obs: obs.update(A=BeaconObservation(obs["A"].mean[:3], obs["A"].count[:3], obs["A"].coordinates)), "layout-unsupported"),
    ],
)
def test_shared_input_checks(change, reason):
    m = surveyed_measurement(enhanced_layout(), POSE, TRIANGLE)
    obs = {k: BeaconObservation(v.mean.copy(), v.count.copy(), v.coordinates) for k, v in m.observations.items()}
    change(obs)
    assert_rejected(ESTIMATE(Measurement(m.layout, m.model, obs, min_packets=50)), reason)


def test_registered_by_name():
    assert get_estimator("surveyed") is surveyed.estimate


# --- no NaN ever leaves ----------------------------------------------------------------------

points = st.tuples(coord(-20, 20), coord(-20, 20), st.sampled_from([0.0, 1.0])).map(list)


@settings(max_examples=150)
@given(
    st.lists(st.one_of(st.floats(1e-6, 10.0), st.floats(1e-320, 1e300), st.floats()), min_size=15, max_size=15),
    st.lists(points, min_size=3, max_size=3),
    st.booleans(),
    st.sampled_from([0.0, 0.1, 0.5]),
)
def test_no_nan_escapes(values, coordinates, planar, sigma):
    layout = enhanced_layout()
    readings = np.array(values).reshape(5, 3)
    with np.errstate(all="ignore"):
        fix = ESTIMATE(measurement_from(layout, readings, WebotsModel(sigma=sigma), coordinates=np.array(coordinates)), planar=planar)
    if fix.ok:
        assert np.all(np.isfinite(fix.position)) and np.isfinite(fix.heading)
        assert np.all(np.isfinite(fix.covariance))
        assert np.all(np.diag(fix.covariance) >= 0)
    else:
        assert fix.reason in REASONS and fix.position is None and fix.heading is None
