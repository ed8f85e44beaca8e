"""The shared weighted least-squares solver (swarm.core.estimators.least_squares)."""

from __future__ import annotations

import numpy as np
import pytest

from swarm.core.estimators.least_squares import curvature_by_differences, levenberg_marquardt

ANCHORS = np.array([[0.0, 0.0], [4.0, 0.0], [2.0, 3.5], [-1.0, 2.0]])


def predict(params):
    """Ranges (P, 4) from points (P, 2) to the anchors, their Jacobian and whether finite."""
    diff = params[:, None, :] - ANCHORS[None, :, :]
    d = np.linalg.norm(diff, axis=-1)
    return d, diff / d[..., None], np.all(np.isfinite(d), axis=1)


def exact_curvature(params):
    diff = params[:, None, :] - ANCHORS[None, :, :]
    d = np.linalg.norm(diff, axis=-1)
    unit = diff / d[..., None]
    return (np.eye(2)[None, None] - unit[..., :, None] * unit[..., None, :]) / d[..., None, None]


@pytest.mark.parametrize("newton", [False, True], ids=["gauss-newton", "newton"])
def test_each_problem_of_a_batch_is_solved_on_its_own(newton):
    truth = np.array([[1.0, 1.0], [3.0, 2.5], [-2.0, -1.0]])
    observed = predict(truth)[0]
    weights = np.array([[1.0, 2.0, 3.0, 4.0]] * 3)
    curvature = (lambda p: curvature_by_differences(predict, p)) if newton else None
    solution = levenberg_marquardt(predict, observed, weights, truth + 0.7, curvature=curvature)
    assert solution.converged.all()
    np.testing.assert_allclose(solution.params, truth, atol=1e-9)
    np.testing.assert_allclose(solution.cost, 0.0, atol=1e-18)


def test_the_weights_stay_those_given_so_the_minimum_is_the_weighted_one():
    # Inconsistent ranges: the minimum moves towards the heavily weighted anchors, and it is
    # the stationary point of sum w r^2 with the given weights, J^T W r = 0.
    observed = predict(np.array([[1.0, 1.0]]))[0] + np.array([[0.3, -0.2, 0.1, 0.4]])
    weights = np.array([[10.0, 1.0, 1.0, 0.1]])
    solution = levenberg_marquardt(predict, observed, weights, np.array([[1.5, 0.5]]),
                                   curvature=lambda p: curvature_by_differences(predict, p))
    assert solution.converged.all()
    gradient = np.einsum("pmi,pm,pm->pi", solution.jacobian, weights, observed - solution.predicted)
    np.testing.assert_allclose(gradient, 0.0, atol=1e-9)


def test_curvature_by_differences_matches_the_exact_second_derivatives():
    points = np.array([[1.0, 1.0], [5.0, -3.0]])
    np.testing.assert_allclose(curvature_by_differences(predict, points), exact_curvature(points), atol=1e-8)
