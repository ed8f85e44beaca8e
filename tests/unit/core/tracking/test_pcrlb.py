"""The posterior Cramer-Rao bound for tracking (swarm.core.tracking.pcrlb)."""

from __future__ import annotations

import numpy as np
import pytest

from swarm.core.crlb import crlb
from swarm.core.geometry import enhanced_layout, receiver_positions
from swarm.core.radio import LogDistanceModel, WebotsModel
from swarm.core.tracking.odometry import OdometryNoise, jacobians
from swarm.core.tracking.pcrlb import (
    information_step,
    measurement_information,
    position_rms_bound,
    tichavsky_step,
    trajectory_pcrlb,
)

BEACONS = np.array([[0.0, 0.0], [4.0, 0.0], [2.0, 3.5]])
NOISE = OdometryNoise(0.1, 0.1, 0.02)
LAYOUT = enhanced_layout()


def random_spd(rng, n=3, scale=1.0):
    a = rng.standard_normal((n, n))
    return scale * (a @ a.T + 0.5 * np.eye(n))


@pytest.mark.parametrize("model, repeats, packets", [
    (WebotsModel(power=1.0, sigma=0.2), 1, 100),
    (LogDistanceModel(sigma_db=4.0), 2, 50),
])
def test_a_static_robot_with_a_flat_prior_meets_the_single_shot_bound(model, repeats, packets):
    # Standing still, the odometry is certain (Q = 0) and the information only adds up: after
    # hearing each beacon `repeats` times, K packets each, the bound is the single-shot CRLB of
    # swarm.core.crlb with the same data (log-distance information is linear in K; Webots' is not,
    # so each beacon is heard once there).
    pose = np.array([1.3, 1.1, 0.6])
    ticks = 3 * repeats
    k = np.full(LAYOUT.size, packets)
    heard = [[(BEACONS[t % 3], k)] for t in range(ticks)]
    poses, still = np.tile(pose, (ticks, 1)), np.zeros((ticks - 1, 2))
    bound = trajectory_pcrlb(poses, still, heard, LAYOUT, model, NOISE, np.zeros((3, 3)))
    beacons3 = np.column_stack([BEACONS, np.zeros(3)])
    single = crlb(beacons3, np.array([pose[0], pose[1], 0.0, pose[2]]), LAYOUT, model, packets * repeats,
                  setting="known-beacons", planar=True)
    np.testing.assert_allclose(bound[-1], single.covariance, rtol=1e-5)
    # One beacon alone cannot fix the pose (turning the robot about it changes no range): the
    # first tick's bound is infinite; the second beacon makes it finite (the receivers' spread).
    assert np.all(np.isinf(bound[0])) and np.all(np.isfinite(bound[1]))


def test_the_information_form_and_tichavskys_agree_for_a_regular_q():
    rng = np.random.default_rng(5)
    for _ in range(5):
        j, q, jz = random_spd(rng), random_spd(rng, scale=0.1), random_spd(rng, scale=3.0)
        f, _ = jacobians(rng.standard_normal(3), rng.standard_normal(2))
        np.testing.assert_allclose(information_step(j, f, q, jz), tichavsky_step(j, f, q, jz), rtol=1e-9)


def test_the_information_form_is_the_limit_of_tichavskys_for_the_unicycles_singular_q():
    rng = np.random.default_rng(6)
    state, odometry = np.array([1.0, 2.0, 0.4]), np.array([0.05, 0.02])
    f, g = jacobians(state, odometry)
    q = g @ NOISE.increment_covariance(odometry) @ g.T
    assert np.linalg.matrix_rank(q) == 2
    j, jz = random_spd(rng, scale=1e4), random_spd(rng, scale=10.0)
    limit = tichavsky_step(j, f, q + 1e-12 * np.eye(3), jz)
    np.testing.assert_allclose(information_step(j, f, q, jz), limit, rtol=1e-5)


def test_without_readings_the_bound_is_dead_reckoning():
    # No readings: J^-1 must follow the covariance recursion P' = F P F^T + Q exactly.
    ticks = 50
    poses = np.empty((ticks, 3))
    poses[0] = (1.0, 1.0, 0.3)
    increments = np.tile([0.01, 0.02], (ticks - 1, 1))
    p = np.diag([1e-4, 2e-4, 1e-3])
    expected = [p]
    for k in range(1, ticks):
        x, y, h = poses[k - 1]
        poses[k] = (x + 0.01 * np.cos(h), y + 0.01 * np.sin(h), h + 0.02)
        f, g = jacobians(poses[k - 1], increments[k - 1])
        p = f @ p @ f.T + g @ NOISE.increment_covariance(increments[k - 1]) @ g.T
        expected.append(p)
    no_readings = [[] for _ in range(ticks)]
    prior = np.linalg.inv(expected[0])
    bound = trajectory_pcrlb(poses, increments, no_readings, LAYOUT, WebotsModel(), NOISE, prior)
    np.testing.assert_allclose(bound, np.array(expected), rtol=1e-8, atol=1e-14)


def test_measurement_information_is_the_fisher_information_of_the_ranges():
    model = WebotsModel(power=1.0, sigma=0.3)
    pose, transmitter = np.array([1.5, 0.8, -0.7]), np.array([4.0, 0.0])
    packets = np.array([3, 0, 5, 1, 2])

    def distances(s):
        world = receiver_positions(np.array([s[0], s[1], 0.0, s[2]]), LAYOUT)[0]
        return np.linalg.norm(world - np.array([*transmitter, 0.0]), axis=1)

    step = 1e-6
    jac = np.stack([(distances(pose + e) - distances(pose - e)) / (2 * step) for e in np.eye(3) * step], axis=1)
    info = np.where(packets > 0, (4.0 / distances(pose) ** 2) * (packets / model.sigma**2 + 2.0), 0.0)
    np.testing.assert_allclose(measurement_information(pose, transmitter, packets, LAYOUT, model),
                               jac.T @ (info[:, None] * jac), rtol=1e-6)


def test_a_receiver_without_packets_adds_no_information():
    model = WebotsModel()
    pose, transmitter = np.array([1.5, 0.8, -0.7]), np.array([4.0, 0.0])
    assert np.all(measurement_information(pose, transmitter, np.zeros(LAYOUT.size, dtype=int), LAYOUT, model) == 0.0)


def test_the_inputs_must_line_up():
    with pytest.raises(ValueError):
        trajectory_pcrlb(np.zeros((3, 3)), np.zeros((1, 2)), [[], [], []], LAYOUT, WebotsModel(), NOISE,
                         np.eye(3))


def test_position_rms_bound_is_the_root_of_the_position_trace():
    bound = np.array([np.diag([1.0, 3.0, 100.0]), np.diag([4.0, 5.0, 0.0])])
    np.testing.assert_allclose(position_rms_bound(bound), [2.0, 3.0])
    assert position_rms_bound(bound[0]) == pytest.approx(2.0)
