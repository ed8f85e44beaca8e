"""Weighted nonlinear least squares: batched Levenberg-Marquardt for the range fits.

Both maximum-likelihood localizers fit predicted ranges ``f(theta)`` to measured ranges ``y``
(metres): :mod:`~swarm.core.estimators.ml` one beacon's robocentric position per problem,
:mod:`~swarm.core.estimators.surveyed` the robot's pose. Each problem ``p`` minimizes

    L_p(theta) = sum_i w_i (y_i - f_i(theta))^2,      r = y - f(theta),

independently of the others (the batch shares only the numpy calls). Each iteration solves
the damped normal equations

    (H + lambda (diag(N) + floor) I) step = g,    N = J^T W J,   g = J^T W r,

with ``J = df/dtheta`` and ``W = diag(w)``, ``floor = 1e-12 max(diag N)`` (so a parameter the
data do not move keeps a finite, zero step). ``H`` is the Gauss-Newton ``N``, or, when the caller
gives the predictions' second derivatives ``f''``, Newton's

    H = N - sum_i w_i r_i f''_i        (half the Hessian of L)

where that is positive definite (large residuals make Gauss-Newton converge only linearly). A
step that does not raise ``L`` is taken and ``lambda`` shrinks tenfold; else ``lambda`` grows
tenfold. A problem has converged when an accepted step is small (below ``step_tolerance (1 +
|theta|_inf)``, or, with ``information_tolerance``, ``step^T N step`` below it: a step far
below one standard deviation) or when ``lambda`` passes its maximum (no descent direction left:
a minimum to machine precision).

Weights that depend on the parameters
-------------------------------------
A range's Fisher weight ``w = I_d(d, K)`` depends on the true range ``d``, so one may weigh each
residual at the current prediction, ``w_i = I_d(f_i(theta_k), K_i)`` (iteratively re-weighted
least squares), or at the measurement, ``w_i = I_d(y_i, K_i)``, fixed for the whole solve. Only
the fixed weights make ``L`` one function of ``theta``: Levenberg-Marquardt's test "the step
lowers L" compares two values of the same function and the iteration descends to a stationary
point of it. Re-weighted, the cost of a step is measured under weights that move with it; the
fixed points solve ``J^T W(theta) r = 0``, which is the gradient of no single function (that
of ``sum w(theta) r^2`` has the extra term ``sum r^2 dw/dtheta``), so the accept test can cycle,
as it does along the flat bearing valley of a distant beacon. The exact Gaussian likelihood of
a parameter-dependent variance, ``sum [w(f) r^2 - log w(f)]``, is one function too, but needs
the weights' derivatives and moves the minimum by a relative ``O(sigma^2 / K)`` only. For a mean
of ``K`` packets, ``w(y) / w(f) = 1 + O(sigma / sqrt(K))``: the fixed-weight, re-weighted and
exact fits agree to first order in the noise, all efficient. Both localizers therefore give
fixed weights at the measured ranges (:func:`~swarm.core.estimators.base.range_weights` of
``y``), the first-order negative log-likelihood of their module docstrings.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

#: Initial, minimum and maximum damping ``lambda`` (relative to diag(J^T W J)).
DAMPING_START, DAMPING_MIN, DAMPING_MAX = 1e-3, 1e-12, 1e12

#: ``predict(theta (P, n)) -> (f (P, m), J (P, m, n), ok (P,))``: the predictions, their
#: Jacobian and whether they could be made (a problem whose trial is not ok rejects the step).
Predict = Callable[[np.ndarray], tuple[np.ndarray, np.ndarray, np.ndarray]]


@dataclass(frozen=True)
class Solution:
    """The end of a batched solve: per problem its parameters (P, n), predictions (P, m) and
    Jacobian (P, m, n) there, its cost ``L`` (P,), whether it converged (P,), and how many
    iterations the batch ran."""

    params: np.ndarray
    predicted: np.ndarray
    jacobian: np.ndarray
    cost: np.ndarray
    converged: np.ndarray
    iterations: int


#: A step below ``STEP_TOLERANCE * (1 + |params|_inf)`` (the parameters' units) ends a solve, and
#: so does one whose squared length in standard deviations, ``step^T J^T W J step``, is below
#: ``INFORMATION_TOLERANCE`` (a flat likelihood valley converges slowly in metres): both far below
#: any error the noise leaves.
STEP_TOLERANCE = 1e-12
INFORMATION_TOLERANCE = 1e-14
#: Relative step of the central differences for the predictions' second derivatives.
HESSIAN_STEP = 1e-5


def levenberg_marquardt(
    predict: Predict,
    observed: np.ndarray,
    weights: np.ndarray,
    start: np.ndarray,
    *,
    curvature: Callable[[np.ndarray], np.ndarray] | None = None,
    max_iterations: int = 200,
    step_tolerance: float = 1e-12,
    information_tolerance: float | None = None,
) -> Solution:
    """Minimize ``sum_i w_i (y_i - f_i(theta))^2`` for each row of ``observed`` (P, m) from
    ``start`` (P, n) with fixed ``weights`` (P, m) (module docstring). ``curvature(theta)``,
    optional, gives the predictions' second derivatives (P, m, n, n) for Newton steps."""
    params = np.array(start, dtype=float)
    n_prob, n_par = params.shape
    f, jac, ok = predict(params)
    damping = np.full(n_prob, DAMPING_START)
    done = np.zeros(n_prob, dtype=bool)
    converged = np.zeros(n_prob, dtype=bool)
    iterations = 0
    for iterations in range(1, max_iterations + 1):
        active = ~done & ok
        if not np.any(active):
            break
        r = observed - f
        cost = np.sum(weights * r * r, axis=1)
        normal = np.einsum("pmi,pm,pmj->pij", jac, weights, jac)
        grad = np.einsum("pmi,pm,pm->pi", jac, weights, r)
        step = _damped_step(_hessian(normal, weights, r, params, curvature), normal, grad, damping)
        trial = params + step
        f_t, jac_t, ok_t = predict(trial)
        cost_t = np.sum(weights * np.square(observed - f_t), axis=1)
        accept = active & ok_t & (cost_t <= cost)
        small = np.max(np.abs(step), axis=1) <= step_tolerance * (1.0 + np.max(np.abs(params), axis=1))
        if information_tolerance is not None:
            small |= np.einsum("pi,pij,pj->p", step, normal, step) <= information_tolerance
        params[accept], f[accept], jac[accept] = trial[accept], f_t[accept], jac_t[accept]
        damping = np.where(accept, np.maximum(damping / 10.0, DAMPING_MIN), np.where(active, damping * 10.0, damping))
        finished = active & ((accept & small) | (damping > DAMPING_MAX))
        converged |= finished
        done |= finished
    cost = np.sum(weights * np.square(observed - f), axis=1)
    converged &= ok & np.all(np.isfinite(params), axis=1) & np.isfinite(cost)
    return Solution(params, f, jac, cost, converged, iterations)


def curvature_by_differences(predict: Predict, params: np.ndarray, relative_step: float = HESSIAN_STEP) -> np.ndarray:
    """The predictions' second derivatives ``d^2 f_i / dtheta^2`` (P, m, n, n) by central
    differences of the analytic Jacobian, each parameter stepped by ``relative_step`` times
    ``max(1, |theta_k|)``, symmetrized."""
    n_par = params.shape[1]
    scale = np.maximum(1.0, np.abs(params))
    out = None
    for k in range(n_par):
        step = np.zeros_like(params)
        step[:, k] = relative_step * scale[:, k]
        _, jac_plus, _ = predict(params + step)
        _, jac_minus, _ = predict(params - step)
        if out is None:
            out = np.empty(jac_plus.shape + (n_par,))
        out[..., k] = (jac_plus - jac_minus) / (2.0 * step[:, k, None, None])
    return 0.5 * (out + np.swapaxes(out, 2, 3))


def _hessian(normal: np.ndarray, weights: np.ndarray, r: np.ndarray, params: np.ndarray,
             curvature: Callable[[np.ndarray], np.ndarray] | None) -> np.ndarray:
    """``H``: Newton's ``N - sum w r f''`` where it is positive definite, else Gauss-Newton's ``N``."""
    if curvature is None:
        return normal
    hessian = normal - np.einsum("pm,pm,pmij->pij", weights, r, curvature(params))
    definite = np.all(np.linalg.eigvalsh(np.where(np.isfinite(hessian), hessian, 0.0)) > 0.0, axis=1)
    return np.where(definite[:, None, None], hessian, normal)


def _damped_step(hessian: np.ndarray, normal: np.ndarray, grad: np.ndarray, damping: np.ndarray) -> np.ndarray:
    """Solve ``(H + lambda (diag(N) + floor) I) step = g`` per problem (least squares where
    singular); a step that is not finite is no step."""
    diag = np.diagonal(normal, axis1=1, axis2=2)
    floor = 1e-12 * np.max(diag, axis=1, keepdims=True) + 1e-300
    system = hessian + (damping[:, None] * (diag + floor))[:, :, None] * np.eye(hessian.shape[-1])
    try:
        step = np.linalg.solve(system, grad[..., None])[..., 0]
    except np.linalg.LinAlgError:
        step = np.stack([np.linalg.lstsq(a, b, rcond=None)[0] for a, b in zip(system, grad)])
    return np.where(np.isfinite(step), step, 0.0)
