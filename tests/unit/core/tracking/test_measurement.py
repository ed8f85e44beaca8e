"""The shared measurement model (swarm.core.tracking.measurement)."""

from __future__ import annotations

import numpy as np
import pytest

from swarm.core.geometry import Layout, enhanced_layout, receiver_positions
from swarm.core.radio import LogDistanceModel, WebotsModel
from swarm.core.tracking.measurement import reading_model, receiver_ranges

#: A layout with heights, so the 3-D distance matters.
TALL = Layout(("C", "F", "L"), [(0.0, 0.0, 0.1), (0.2, 0.0, 0.3), (0.05, 0.15, -0.2)])


@pytest.mark.parametrize("layout", [enhanced_layout(), TALL])
@pytest.mark.parametrize("pose", [(1.0, 2.0, 0.3), (-0.5, 0.7, -2.9)])
def test_ranges_are_those_of_the_projects_geometry(layout, pose):
    transmitter = np.array([3.0, -1.0])
    distance, _ = receiver_ranges(np.array(pose), layout.positions, transmitter)
    world = receiver_positions(np.array([pose[0], pose[1], 0.0, pose[2]]), layout)[0]
    expected = np.linalg.norm(world - np.array([3.0, -1.0, 0.0]), axis=1)
    np.testing.assert_allclose(distance, expected, rtol=1e-14)


@pytest.mark.parametrize("layout", [enhanced_layout(), TALL])
def test_the_gradient_matches_finite_differences(layout):
    pose, transmitter = np.array([1.0, 2.0, 0.8]), np.array([3.0, -1.0])
    _, gradient = receiver_ranges(pose, layout.positions, transmitter)
    step = 1e-6
    numeric = np.stack([
        (receiver_ranges(pose + e, layout.positions, transmitter)[0]
         - receiver_ranges(pose - e, layout.positions, transmitter)[0]) / (2 * step)
        for e in np.eye(3) * step
    ], axis=1)
    np.testing.assert_allclose(gradient, numeric, atol=1e-8)


def test_a_receiver_on_the_transmitter_has_no_gradient():
    distance, gradient = receiver_ranges(np.array([1.0, 1.0, 0.0]), enhanced_layout().positions, np.array([1.0, 1.0]))
    assert distance[0] == 0.0 and np.all(np.isnan(gradient[0]))
    assert np.all(np.isfinite(gradient[1:]))


@pytest.mark.parametrize("model", [
    WebotsModel(power=2.0, sigma=0.2), LogDistanceModel(p0_dbm=-45.0, exponent=2.7, sigma_db=3.0),
])
def test_reading_model_is_the_models_moments_and_their_slope(model):
    distance, packets = np.array([0.5, 1.0, 3.0]), np.array([1, 10, 100])
    mean, slope, variance = reading_model(model, distance, packets)
    m, s = model.reading_moments(distance, packets)
    np.testing.assert_allclose(mean, m)
    np.testing.assert_allclose(variance, s**2)
    step = 1e-6
    plus, minus = model.reading_moments(distance + step, packets)[0], model.reading_moments(distance - step, packets)[0]
    numeric = (plus - minus) / (2 * step)
    np.testing.assert_allclose(slope, numeric, rtol=1e-6)


def test_an_unknown_model_has_no_slope():
    class Other:
        def reading_moments(self, distance, packets):
            return distance, distance

    with pytest.raises(TypeError):
        reading_model(Other(), np.ones(2), np.ones(2))
