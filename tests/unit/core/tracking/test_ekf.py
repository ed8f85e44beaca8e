"""The pose EKF (swarm.core.tracking.ekf), against independent formulas and the PCRLB."""

from __future__ import annotations

import math

import numpy as np
import pytest

from swarm.core.geometry import Layout, enhanced_layout, receiver_positions, wrap_angle
from swarm.core.radio import LogDistanceModel, WebotsModel
from swarm.core.tracking import ekf
from swarm.core.tracking.ekf import TrackState, predict, update
from swarm.core.tracking.odometry import OdometryNoise, propagate
from swarm.core.tracking.pcrlb import position_rms_bound, trajectory_pcrlb

BEACONS = np.array([[0.0, 0.0], [4.0, 0.0], [2.0, 3.5]])
LAYOUT = enhanced_layout()
#: Odometry noisy enough that the process noise matters: at 10 % the readings dominate so much
#: that a Q ten times too small would go unnoticed.
NOISE = OdometryNoise(0.3, 0.3, 0.1)


def mean_readings(model, layout, pose, transmitter):
    """Noise-free mean readings from the project's own geometry (not the tracker's)."""
    world = receiver_positions(np.array([pose[0], pose[1], 0.0, pose[2]]), layout)[0]
    distance = np.linalg.norm(world - np.array([transmitter[0], transmitter[1], 0.0]), axis=1)
    return model.reading_moments(distance, np.ones(len(distance)))[0]


def batch_ekf(state, z, packets, transmitter, layout, model):
    """The textbook batch EKF update, Jacobian by finite differences, inverse of S, Joseph form."""
    def h(s):
        return mean_readings(model, layout, s, transmitter)

    step = 1e-7
    jac = np.stack([(h(state.mean + e) - h(state.mean - e)) / (2 * step) for e in np.eye(3) * step], axis=1)
    world = receiver_positions(np.array([*state.mean[:2], 0.0, state.mean[2]]), layout)[0]
    distance = np.linalg.norm(world - np.array([*transmitter, 0.0]), axis=1)
    r = np.diag(model.reading_moments(distance, packets)[1] ** 2)
    s = jac @ state.covariance @ jac.T + r
    gain = state.covariance @ jac.T @ np.linalg.inv(s)
    innovation = z - h(state.mean)
    a = np.eye(3) - gain @ jac
    covariance = a @ state.covariance @ a.T + gain @ r @ gain.T
    return state.mean + gain @ innovation, covariance, innovation @ np.linalg.solve(s, innovation)


STATE = TrackState(np.array([1.4, 1.1, 0.5]), np.array([[4e-4, 1e-4, 2e-4], [1e-4, 3e-4, -1e-4], [2e-4, -1e-4, 5e-3]]))


@pytest.mark.parametrize("model", [WebotsModel(power=1.0, sigma=0.2), LogDistanceModel(sigma_db=4.0)])
def test_one_linearization_is_the_textbook_batch_update(model):
    rng = np.random.default_rng(1)
    truth = STATE.mean + np.array([0.02, -0.01, 0.05])
    packets = np.array([1, 3, 2, 5, 1])
    z = mean_readings(model, LAYOUT, truth, BEACONS[1]) + 0.01 * rng.standard_normal(5)
    out = update(STATE, z, packets, BEACONS[1], LAYOUT, model, max_iterations=1)
    mean, covariance, nis = batch_ekf(STATE, z, packets, BEACONS[1], LAYOUT, model)
    assert out.accepted and out.reason is None and out.dof == 5
    np.testing.assert_allclose(out.state.mean, mean, rtol=1e-7)
    np.testing.assert_allclose(out.state.covariance, covariance, rtol=1e-6, atol=1e-14)
    assert out.nis == pytest.approx(nis, rel=1e-6)


def test_a_receiver_without_packets_is_left_out():
    model = WebotsModel(sigma=0.1)
    z = mean_readings(model, LAYOUT, STATE.mean + [0.01, 0.0, 0.02], BEACONS[0]) * 1.01
    packets = np.array([2, 0, 2, 2, 0])
    z_with_junk = z.copy()
    z_with_junk[[1, 4]] = np.nan  # nothing was heard there: whatever the slot holds is not read
    out = update(STATE, z_with_junk, packets, BEACONS[0], LAYOUT, model)
    kept = [0, 2, 3]
    smaller = Layout(tuple(LAYOUT.names[i] for i in kept), LAYOUT.positions[kept])
    reference = update(STATE, z[kept], packets[kept], BEACONS[0], smaller, model)
    assert out.accepted and out.dof == 3
    np.testing.assert_array_equal(out.state.mean, reference.state.mean)
    np.testing.assert_array_equal(out.state.covariance, reference.state.covariance)


@pytest.mark.parametrize("reading, packets, reason", [
    (np.nan, 1, "not-finite"),
    (np.inf, 1, "not-finite"),
    (0.1, 0, "no-readings"),
])
def test_unusable_readings_leave_the_state_unchanged(reading, packets, reason):
    z = np.full(LAYOUT.size, 0.1)
    z[2] = reading
    k = np.full(LAYOUT.size, packets)
    out = update(STATE, z, k, BEACONS[0], LAYOUT, WebotsModel())
    assert not out.accepted and out.reason == reason and out.state is STATE


def test_a_receiver_predicted_on_the_transmitter_is_rejected():
    on_beacon = TrackState(np.array([0.0, 0.0, 0.0]), STATE.covariance)
    out = update(on_beacon, np.ones(LAYOUT.size), np.ones(LAYOUT.size), BEACONS[0], LAYOUT, WebotsModel())
    assert out.reason == "not-finite" and out.state is on_beacon


def test_the_gate_rejects_an_outlier_and_only_when_asked():
    model = WebotsModel(sigma=0.1)
    z = mean_readings(model, LAYOUT, STATE.mean, BEACONS[2])
    k = np.full(LAYOUT.size, 10)
    assert update(STATE, z, k, BEACONS[2], LAYOUT, model, gate_z=3.0).accepted
    outlier = z * 3.0  # a reflection: three times the power at every receiver
    gated = update(STATE, outlier, k, BEACONS[2], LAYOUT, model, gate_z=3.0)
    assert gated.reason == "gated" and gated.state is STATE and gated.nis > 100
    assert update(STATE, outlier, k, BEACONS[2], LAYOUT, model).accepted


def test_the_heading_stays_wrapped():
    model = WebotsModel(sigma=0.1)
    near_pi = TrackState(np.array([1.4, 1.1, math.pi - 0.001]), np.diag([1e-4, 1e-4, 0.01]))
    truth = np.array([1.4, 1.1, math.pi + 0.03])  # across the cut
    state = near_pi
    for k in range(30):
        state = update(state, mean_readings(model, LAYOUT, truth, BEACONS[k % 3]), np.full(5, 100), BEACONS[k % 3],
                       LAYOUT, model).state
    assert -math.pi <= state.mean[2] < math.pi
    assert state.mean[2] == pytest.approx(wrap_angle(truth[2]), abs=3e-3)


def test_the_iterated_update_reaches_the_maximum_a_posteriori(monkeypatch):
    # With relinearization to convergence, the result s* is stationary for the MAP cost
    # (s - s0)^T P^-1 (s - s0) + (z - mu(s))^T R^-1 (z - mu(s)), R at s*: the iterated EKF is
    # Gauss-Newton on it (Bell & Cathey 1993).
    monkeypatch.setattr(ekf, "RELINEARIZE_FRACTION", 1e-12)
    model = WebotsModel(sigma=0.1)
    wide = TrackState(np.array([1.6, 1.3, 0.2]), np.diag([0.3**2, 0.3**2, 0.5**2]))
    truth = np.array([1.4, 1.1, 0.5])
    k = np.full(LAYOUT.size, 20)
    z = mean_readings(model, LAYOUT, truth, BEACONS[1])
    out = update(wide, z, k, BEACONS[1], LAYOUT, model, max_iterations=50)
    star = out.state.mean

    def h(s):
        return mean_readings(model, LAYOUT, s, BEACONS[1])

    step = 1e-7
    jac = np.stack([(h(star + e) - h(star - e)) / (2 * step) for e in np.eye(3) * step], axis=1)
    world = receiver_positions(np.array([*star[:2], 0.0, star[2]]), LAYOUT)[0]
    r = model.reading_moments(np.linalg.norm(world - np.array([*BEACONS[1], 0.0]), axis=1), k)[1] ** 2
    prior_term = np.linalg.solve(wide.covariance, star - wide.mean)
    data_term = jac.T @ ((z - h(star)) / r)
    np.testing.assert_allclose(prior_term, data_term, rtol=1e-5, atol=1e-6 * np.max(np.abs(data_term)))
    plain = update(wide, z, k, BEACONS[1], LAYOUT, model, max_iterations=1).state.mean
    assert not np.allclose(plain, star, atol=1e-3)  # one linearization from so wide a prior is not there


def test_predict_is_the_linearized_propagation_of_the_uncertainty():
    rng = np.random.default_rng(2)
    state = TrackState(np.array([1.0, 2.0, 0.4]), np.diag([1e-6, 2e-6, 1e-5]))
    odometry = np.array([0.05, 0.03])
    out = predict(state, odometry, NOISE)
    np.testing.assert_array_equal(out.mean, propagate(state.mean, odometry))
    # Monte Carlo: true pose from the estimate's covariance, true increment from the odometry's.
    samples = rng.multivariate_normal(state.mean, state.covariance, 20000)
    increments = rng.multivariate_normal(odometry, NOISE.increment_covariance(odometry), 20000)
    moved = np.array([propagate(s, u) for s, u in zip(samples, increments)])
    # Whitened by the predicted covariance the sample covariance is I, to its sampling error
    # (sqrt(2 / N) = 1 % on the diagonal); F P F^T alone, without Q, leaves 0.05 and 0.5 there.
    white = np.linalg.inv(np.linalg.cholesky(out.covariance))
    np.testing.assert_allclose(white @ np.cov(moved.T) @ white.T, np.eye(3), atol=0.04)


# --- Monte Carlo: a robot driving a circle inside three beacons --------------------------------

DT, SPEED, RADIUS, CENTRE = 0.01, 0.5, 0.6, np.array([2.0, 1.2])
TICKS, RUNS = 300, 30
PRIOR = np.diag([0.05**2, 0.05**2, 0.05**2])


def circle():
    """True poses (T, 3) and increments (T - 1, 2): 0.5 m/s on a 0.6 m circle, counter-clockwise."""
    d, dh = SPEED * DT, SPEED * DT / RADIUS
    poses = np.empty((TICKS, 3))
    poses[0] = (CENTRE[0], CENTRE[1] - RADIUS, 0.0)
    for k in range(1, TICKS):
        poses[k] = propagate(poses[k - 1], (d, dh))
    return poses, np.tile([d, dh], (TICKS - 1, 1))


def track(sigma: float, seed: int):
    """EKF position errors^2 and NEES per run and tick, and the PCRLB per tick. One packet per
    receiver per 10 ms tick, the beacons taking turns (each beacon's 100 packets/s on its own
    channel, the robot's radio tuned to one channel per tick); the true increments are the
    commanded circle, the odometry reports them with NOISE."""
    model = WebotsModel(power=1.0, sigma=sigma)
    poses, increments = circle()
    packets = np.ones(LAYOUT.size, dtype=int)
    heard = [[(BEACONS[k % 3], packets)] for k in range(TICKS)]
    bound = trajectory_pcrlb(poses, increments, heard, LAYOUT, model, NOISE, np.linalg.inv(PRIOR))
    rng = np.random.default_rng(seed)
    squared, nees = np.empty((RUNS, TICKS)), np.empty((RUNS, TICKS))
    for run in range(RUNS):
        state = TrackState(rng.multivariate_normal(poses[0], PRIOR), PRIOR)
        for k in range(TICKS):
            if k:
                state = predict(state, NOISE.measure(increments[k - 1], rng.standard_normal(3)), NOISE)
            clean = mean_readings(model, LAYOUT, poses[k], BEACONS[k % 3])
            z = model.measure(clean, rng.standard_normal(LAYOUT.size))
            state = update(state, z, packets, BEACONS[k % 3], LAYOUT, model).state
            error = state.mean - poses[k]
            error[2] = wrap_angle(error[2])
            squared[run, k] = error[0] ** 2 + error[1] ** 2
            nees[run, k] = error @ np.linalg.solve(state.covariance, error)
    return squared, nees, bound


@pytest.mark.parametrize("sigma, seed", [(0.1, 21), (0.3, 22)])
def test_the_ekf_tracks_at_the_pcrlb_and_is_consistent(sigma, seed):
    squared, nees, bound = track(sigma, seed)
    floor = position_rms_bound(bound)
    # Over the whole run, and over its second half, where the balance of odometry and readings,
    # not the prior, sets the error. Seeds 1-4, 21, 22 measured RMSE / PCRLB 0.89-1.21 and
    # NEES / dof 0.84-1.18. An unbiased estimator cannot beat the bound by more than the Monte
    # Carlo's spread (0.8); a Q ten times too small gives NEES / dof 2.1-3.5 at sigma 0.1, an R
    # four times too small 2.3-2.9.
    for ticks in (slice(None), slice(TICKS // 2, None)):
        rmse = np.sqrt(np.mean(squared[:, ticks]))  # over runs and ticks
        rms_floor = np.sqrt(np.mean(floor[ticks] ** 2))
        assert 0.8 * rms_floor <= rmse <= 1.5 * rms_floor
        assert 0.7 <= np.mean(nees[:, ticks]) / 3 <= 1.5
