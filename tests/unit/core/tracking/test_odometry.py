"""Odometry noise and the unicycle step (swarm.core.tracking.odometry)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from swarm.core.tracking.odometry import OdometryNoise, jacobians, propagate

NOISE = OdometryNoise(distance_fraction=0.1, turn_fraction=0.05, heading_drift_rad_per_m=0.02)


def central_difference(f, x, step=1e-6):
    x = np.asarray(x, dtype=float)
    cols = []
    for k in range(len(x)):
        e = np.zeros_like(x)
        e[k] = step
        cols.append((f(x + e) - f(x - e)) / (2 * step))
    return np.stack(cols, axis=1)


def test_the_step_is_the_worlds_unicycle():
    # swarm.core.world.motion: x += v dt cos h, y += v dt sin h, then h += omega dt.
    state = np.array([1.0, -2.0, 0.7])
    d, dh = 0.3, 0.2
    out = propagate(state, (d, dh))
    assert out == pytest.approx([1.0 + 0.3 * math.cos(0.7), -2.0 + 0.3 * math.sin(0.7), 0.9], abs=1e-15)


def test_the_heading_is_wrapped():
    out = propagate(np.array([0.0, 0.0, 3.1]), (0.0, 0.1))
    assert out[2] == pytest.approx(3.2 - 2 * math.pi)
    assert -math.pi <= out[2] < math.pi


@pytest.mark.parametrize("state, odometry", [
    ([1.0, 2.0, 0.3], (0.05, 0.01)),
    ([-3.0, 0.5, -2.5], (0.4, -0.3)),
    ([0.0, 0.0, 1.5], (0.0, 0.0)),
])
def test_jacobians_match_finite_differences(state, odometry):
    f, g = jacobians(np.array(state), odometry)
    f_num = central_difference(lambda s: propagate(s, odometry), state)
    g_num = central_difference(lambda u: propagate(np.array(state), u), odometry)
    np.testing.assert_allclose(f, f_num, atol=1e-9)
    np.testing.assert_allclose(g, g_num, atol=1e-9)
    assert np.linalg.det(f) == pytest.approx(1.0)
    assert np.linalg.matrix_rank(g) == 2


def test_the_increment_covariance_is_the_measured_spread():
    # The forward model (measure) and the covariance the filter uses must describe one noise:
    # the spread of d_meas - d about a true increment is Sigma_u at that increment.
    rng = np.random.default_rng(3)
    true = np.array([0.2, -0.1])
    measured = np.array([NOISE.measure(true, n) for n in rng.standard_normal((40000, 3))])
    errors = measured - true
    standard_error = np.sqrt(np.diag(NOISE.increment_covariance(true)) / len(errors))
    assert np.all(np.abs(errors.mean(axis=0)) <= 4 * standard_error)
    sample = np.cov(errors.T)
    # Variances to 3 % (their standard error is sqrt(2 / N) = 0.7 %), correlation 0 to 4 / sqrt(N).
    np.testing.assert_allclose(np.diag(sample), np.diag(NOISE.increment_covariance(true)), rtol=0.03)
    assert abs(sample[0, 1]) / np.sqrt(sample[0, 0] * sample[1, 1]) < 4 / np.sqrt(len(errors))


def test_standing_still_is_certain_and_the_drift_grows_with_the_distance():
    assert np.all(NOISE.increment_covariance((0.0, 0.0)) == 0.0)
    straight = NOISE.increment_covariance((0.5, 0.0))
    assert straight[1, 1] == pytest.approx((0.02 * 0.5) ** 2)
    assert straight[0, 0] == pytest.approx((0.1 * 0.5) ** 2)
    assert straight[0, 1] == straight[1, 0] == 0.0


@pytest.mark.parametrize("values", [(-0.1, 0.0, 0.0), (0.0, math.nan, 0.0), (0.0, 0.0, math.inf)])
def test_noise_must_be_finite_and_non_negative(values):
    with pytest.raises(ValueError):
        OdometryNoise(*values)
