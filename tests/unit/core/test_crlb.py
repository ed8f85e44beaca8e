"""Cramer-Rao lower bounds (swarm.core.crlb), checked against Monte-Carlo estimators."""

from __future__ import annotations

import json

import numpy as np
import pytest
from hypothesis import given, settings
from helpers.scenes import (
    TRIANGLE,
    coord,
    heading_error,
    headings,
    measurement_from,
    noiseless_readings,
    true_global_pose,
)
from helpers.tools import load_tool

from swarm.core.crlb import crlb
from swarm.core.estimators import paper, surveyed
from swarm.core.geometry import enhanced_layout, rotation_z
from swarm.core.radio import LogDistanceModel, WebotsModel

tool = load_tool("bench_accuracy")

POSES = [np.array([2.0, 1.0, 0.0, 0.4]), np.array([1.0, -1.5, 0.0, 2.0]), np.array([5.5, 3.0, 0.0, -2.5])]
K = 100


def averaged_readings(rng, mean, sigma, packets, trials):
    """Means of ``packets`` Webots readings: N(S, sigma^2 S^2 / K), ``trials`` of them."""
    return mean * (1.0 + sigma / np.sqrt(packets) * rng.standard_normal((trials, *mean.shape)))


@pytest.mark.parametrize("sigma, seed", [(0.1, 11), (0.3, 12)])
def test_surveyed_monte_carlo_rmse_meets_the_known_beacons_bound(sigma, seed):
    layout, model, pose = enhanced_layout(), WebotsModel(sigma=sigma), POSES[0]
    bound = crlb(TRIANGLE, pose, layout, model, K, setting="known-beacons", planar=True)
    readings = averaged_readings(np.random.default_rng(seed), noiseless_readings(layout, pose, TRIANGLE), sigma, K, 400)
    position_sq, heading_sq = [], []
    for r in readings:
        fix = surveyed.estimate(measurement_from(layout, r, model, K, coordinates=TRIANGLE), planar=True)
        assert fix.ok
        position_sq.append(np.sum((fix.position[:2] - pose[:2]) ** 2))
        heading_sq.append(heading_error(fix.heading, pose[3]) ** 2)
    # 400 trials: the RMSE has a relative standard error of about 1/sqrt(800) = 3.5 %.
    assert np.sqrt(np.mean(position_sq)) == pytest.approx(bound.position_rms_m, rel=0.15)
    assert np.sqrt(np.mean(heading_sq)) == pytest.approx(bound.heading_rms_rad, rel=0.15)


@pytest.mark.parametrize("setting", ["robot-only", "known-beacons"])
def test_the_bound_is_continuous_across_the_heading_cut(setting):
    # A heading at +-pi (or a hair inside) must not put the numerical Jacobian across the wrap.
    bounds = [
        crlb(TRIANGLE, [1.5, 1.0, 0.0, h], enhanced_layout(), WebotsModel(sigma=0.1), K, setting=setting, planar=True)
        for h in (np.pi - 0.01, np.pi - 1e-9, np.pi, -np.pi, -np.pi + 0.01)
    ]
    for bound in bounds[1:]:
        assert bound.heading_rms_rad == pytest.approx(bounds[0].heading_rms_rad, rel=0.01)
        assert bound.position_rms_m == pytest.approx(bounds[0].position_rms_m, rel=0.01)


def test_paper_method_does_not_beat_the_robot_only_bound():
    layout, sigma, pose = enhanced_layout(), 0.1, POSES[0]
    model = WebotsModel(sigma=sigma)
    bound = crlb(TRIANGLE, pose, layout, model, K, setting="robot-only", planar=True)
    truth, _ = true_global_pose(pose, TRIANGLE)
    readings = averaged_readings(np.random.default_rng(3), noiseless_readings(layout, pose, TRIANGLE), sigma, K, 300)
    errors = [np.sum((paper.estimate(measurement_from(layout, r, model, K)).position[:2] - truth[:2]) ** 2) for r in readings]
    assert np.sqrt(np.mean(errors)) > 0.85 * bound.position_rms_m


@pytest.mark.parametrize("setting", ["robot-only", "known-beacons"])
@pytest.mark.parametrize("model", [WebotsModel(sigma=0.0), LogDistanceModel(sigma_db=0.0)])
@pytest.mark.parametrize("planar", [True, False])
def test_zero_noise_gives_a_zero_bound(setting, model, planar):
    bound = crlb(TRIANGLE, POSES[1], enhanced_layout(), model, K, setting=setting, planar=planar)
    n = 3 if planar else 4
    np.testing.assert_array_equal(bound.covariance, np.zeros((n, n)))
    assert bound.position_rms_m == 0.0 and bound.heading_rms_rad == 0.0


@pytest.mark.parametrize("pose", POSES)
@pytest.mark.parametrize("model", [WebotsModel(sigma=0.1), LogDistanceModel(sigma_db=4.0)])
def test_robot_only_bound_is_larger_than_the_known_beacons_bound(pose, model):
    args = (TRIANGLE, pose, enhanced_layout(), model, K)
    robot_only = crlb(*args, setting="robot-only", planar=True)
    known = crlb(*args, setting="known-beacons", planar=True)
    assert robot_only.position_rms_m > 2.0 * known.position_rms_m
    assert robot_only.heading_rms_rad > known.heading_rms_rad
    # As matrices too: robot-only - known is positive semi-definite.
    assert np.min(np.linalg.eigvalsh(robot_only.covariance - known.covariance)) > -1e-12


@pytest.mark.parametrize("setting", ["robot-only", "known-beacons"])
def test_bound_depends_on_k_and_sigma_through_k_over_sigma_squared_plus_2(setting):
    layout, pose = enhanced_layout(), POSES[0]
    a = crlb(TRIANGLE, pose, layout, WebotsModel(sigma=0.2), 100, setting=setting)
    b = crlb(TRIANGLE, pose, layout, WebotsModel(sigma=0.1), 25, setting=setting)  # same K / sigma^2
    np.testing.assert_allclose(a.covariance, b.covariance, rtol=1e-9)
    c = crlb(TRIANGLE, pose, layout, WebotsModel(sigma=0.1), 100, setting=setting)
    np.testing.assert_allclose(c.covariance * (100 / 0.01 + 2), a.covariance * (100 / 0.04 + 2), rtol=1e-6)


def test_raw_packet_bound_is_slightly_lower_for_webots_and_equal_for_log_distance():
    layout, pose = enhanced_layout(), POSES[0]
    webots = WebotsModel(sigma=0.1)
    averaged = crlb(TRIANGLE, pose, layout, webots, K, data="averaged")
    packets = crlb(TRIANGLE, pose, layout, webots, K, data="packets")
    assert 0.97 < packets.position_rms_m / averaged.position_rms_m < 1.0
    log = LogDistanceModel()
    np.testing.assert_allclose(
        crlb(TRIANGLE, pose, layout, log, K, data="packets").covariance,
        crlb(TRIANGLE, pose, layout, log, K, data="averaged").covariance,
    )


@settings(max_examples=40)
@given(headings, coord(-20, 20), coord(-20, 20), headings)
def test_known_beacons_bound_does_not_depend_on_the_world_frame(phi, tx, ty, h):
    layout, model = enhanced_layout(), WebotsModel(sigma=0.1)
    pose = np.array([1.5, 2.5, 0.0, h])
    rot, shift = rotation_z(phi), np.array([tx, ty, 0.0])
    moved_beacons = TRIANGLE @ rot.T + shift
    moved_pose = np.array([*(rot @ pose[:3] + shift), h + phi])
    for setting in ("known-beacons", "robot-only"):
        before = crlb(TRIANGLE, pose, layout, model, K, setting=setting)
        after = crlb(moved_beacons, moved_pose, layout, model, K, setting=setting)
        np.testing.assert_allclose(after.covariance, before.covariance, rtol=1e-5, atol=1e-12)


def test_bad_arguments_raise():
    args = (TRIANGLE, POSES[0], enhanced_layout(), WebotsModel(), K)
    with pytest.raises(ValueError, match="unknown setting"):
        crlb(*args, setting="psychic")
    with pytest.raises(ValueError, match="data must be"):
        crlb(*args, data="raw")
    with pytest.raises(np.linalg.LinAlgError):  # z of a coplanar scene carries no information
        crlb(*args, setting="known-beacons", planar=False)
    for setting in ("robot-only", "known-beacons"):  # the centre on beacon A: was a NaN bound
        with pytest.raises(ValueError, match="a receiver sits on a beacon"):
            crlb(TRIANGLE, np.array([*TRIANGLE[0], 0.3]), enhanced_layout(), WebotsModel(), K, setting=setting)
    with pytest.raises(ValueError, match="the pose must be finite"):
        crlb(TRIANGLE, np.array([1.0, np.nan, 0.0, 0.3]), enhanced_layout(), WebotsModel(), K)


# --- the issue's reference figures (tools/bench_accuracy.py --references) ---------------------

#: Webots range information (2/d)^2 (K / sigma^2 + 2) over the distance-noise K / (sigma d)^2:
#: the bound ratio of the two noise hypotheses, sqrt(4 (1 + 2 sigma^2 / K)).
DISTANCE_NOISE_RATIO = 2.0 * np.sqrt(1.0 + 2.0 * 0.1**2 / K)


@pytest.mark.parametrize("setting", ["robot-only", "known-beacons"])
def test_noise_on_the_distance_doubles_every_bound(setting):
    for pose in POSES:
        webots = crlb(TRIANGLE, pose, enhanced_layout(), WebotsModel(sigma=0.1), K, setting=setting)
        distance = crlb(TRIANGLE, pose, enhanced_layout(), tool.DistanceNoiseModel(sigma=0.1), K, setting=setting)
        assert distance.position_rms_m / webots.position_rms_m == pytest.approx(DISTANCE_NOISE_RATIO, rel=1e-6)


def test_centre_receiver_bound_at_the_centroid_and_against_all_five_receivers():
    model, layout = WebotsModel(sigma=0.1), enhanced_layout()
    centroid = np.array([*tool.TRIANGLE.mean(axis=0)[:2], 0.0, 0.3])
    d = np.linalg.norm(tool.TRIANGLE[:, :2] - centroid[:2], axis=1)
    w = 4.0 / np.square(d) * (K / 0.1**2 + 2.0)
    # Unit vectors 120 degrees apart: sum u u^T = 3/2 I, so trace I^-1 = 4 / (3 w).
    assert tool.centre_receiver_bound(centroid, model) == pytest.approx(np.sqrt(4.0 / (3.0 * w.mean())), rel=1e-3)
    # All five receivers see almost the same ranges: about five times the information.
    for pose in (*POSES, centroid):
        known = crlb(tool.TRIANGLE, pose, layout, model, K, setting="known-beacons", planar=True)
        assert tool.centre_receiver_bound(pose, model) / known.position_rms_m == pytest.approx(np.sqrt(5.0), rel=0.05)


def test_reference_rows_share_poses_across_the_noise_hypotheses():
    rows = tool.reference_rows(trials=20, seed=3)
    assert [(r["region"], r["noise"]) for r in rows] == [(g, n) for g in tool.REGIONS for n in tool.REFERENCE_NOISE]
    by = {(r["region"], r["noise"]): r for r in rows}
    for region in tool.REGIONS:
        signal, distance = by[(region, "signal")], by[(region, "distance")]
        for key in ("robot_only_rms_m", "robot_only_mean_m", "known_rms_m", "known_centre_rms_m"):
            assert distance[key] / signal[key] == pytest.approx(DISTANCE_NOISE_RATIO, rel=1e-6), key
        assert distance["paper_mean_m"] > signal["paper_mean_m"]
        assert signal["robot_only_mean_m"] <= signal["robot_only_rms_m"]  # mean <= RMS
        assert signal["known_rms_m"] < signal["known_centre_rms_m"]
    assert by[("triangle", "signal")]["robot_only_rms_m"] < by[("arena", "signal")]["robot_only_rms_m"]


def test_triangle_poses_lie_inside_the_triangle_and_off_the_beacons():
    box, triangle = tool.REGIONS["triangle"]
    poses = tool.sample_poses(np.random.default_rng(2), 500, box, tool.MARGIN_M, triangle=triangle)
    assert poses.shape == (500, 4) and np.all(tool.inside_triangle(poses[:, :2]))
    assert np.min(np.linalg.norm(poses[:, None, :2] - tool.TRIANGLE[None, :, :2], axis=-1)) >= tool.MARGIN_M
    assert not np.any(tool.inside_triangle(np.array([[-0.1, 0.5], [2.0, 3.6], [4.1, 0.1], [2.0, -0.01]])))


def test_references_command_prints_and_writes_json(tmp_path, capsys):
    path = tmp_path / "references.json"
    assert tool.main(["--references", "--trials", "4", "--json", str(path)]) == 0
    assert "known, C only" in capsys.readouterr().out
    document = json.loads(path.read_text())
    assert document["trials"] == 4 and len(document["rows"]) == len(tool.REGIONS) * len(tool.REFERENCE_NOISE)
    assert document["issue"] == tool.ISSUE_REFERENCES
