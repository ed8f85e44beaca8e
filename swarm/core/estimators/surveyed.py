"""Joint maximum likelihood of position and heading from beacons with known coordinates.

When the beacons announce their global coordinates ``b_j`` (after their mutual survey), the
robot's receivers at ``q_i = p + R(psi) l_i`` see ranges ``d_ij = |b_j - q_i|``. The centre
ranges over the beacons' long baseline fix the position; the perimeter receivers fix the
heading. With ranges ``d_hat`` inverted from the mean readings, the weighted least squares

    theta* = argmin sum_ij w_ij (d_hat_ij - d_ij(theta))^2,   w_ij = I_d(d_hat_ij, K_ij)

(``I_d`` the Fisher information of a range, :meth:`range_information`, at the measured range:
fixed during the solve) is the maximum-likelihood estimate to first order in the noise. It is
solved by Newton's method (Gauss-Newton where the full Hessian is not positive definite) with
Levenberg-Marquardt damping (:mod:`~swarm.core.estimators.least_squares`) from a closed-form
start; the covariance is the inverse Fisher information ``(J^T W J)^-1`` at the solution, its
weights at the fitted ranges. A noise-free model (``sigma = 0``: infinite information) is
solved with the relative weights ``K / d^2`` and gives a zero covariance; its ranges must then be
fitted exactly (``NOISE_FREE_RESIDUAL``), so noise-free readings with cross-talk in them (an
adjacent leak, chatter) give no fix, as any noise as small would. Singular information
(a parameter the geometry cannot observe, e.g. all beacons at one point) gives no fix.

The fit must explain the readings: at the right pose each mean reading is Gaussian about the
model's mean at its range, so their chi-square is ~ chi2(readings - unknowns). Beyond
``FIT_Z`` = 6 standard deviations the solve is started again from the start's position with
the heading around the circle (at 6 dB a start falls in a wrong basin about once in a hundred
fixes far outside the triangle: 0.5-1 m off, with a covariance of 0.1 m); the best fit wins,
and if none explains the readings (a beacon announcing a wrong place, another radio model)
there is no fix (``readings-inconsistent``) rather than a covariance that lies.

The planar option (default) holds z at ``height`` (ground robots in the beacons' plane) and
estimates ``(x, y, psi)``; without it z is estimated too, which needs beacons or receivers off
the robot's plane (a coplanar scene leaves z's sign ambiguous and its information zero).
"""

from __future__ import annotations

import functools

import numpy as np

from swarm.core.geometry import rotation_z
from swarm.core.estimators.base import (
    BEACON_ROLES,
    Fix,
    Measurement,
    beacon_ranges,
    chi2_quantile,
    is_noise_free,
    range_weights,
)
from swarm.core.estimators.least_squares import (
    HESSIAN_STEP,
    INFORMATION_TOLERANCE,
    STEP_TOLERANCE,
    curvature_by_differences,
    levenberg_marquardt,
)

METHOD = "surveyed"
#: Levenberg-Marquardt iterations before a solve counts as not converged. At sigma_dB = 6 a few
#: fixes in a thousand need 50-100 (the bench); none of its 24,000 needs more than 100.
MAX_ITERATIONS = 200
#: How far (in standard deviations of a standard normal) the fit's chi-square statistic may lie
#: before the readings count as inconsistent with the announced coordinates: 6 sigma, about
#: one correct fix in a billion (the bench's 24,000 fixes at up to 50 % and 6 dB have none).
FIT_Z = 6.0
#: Largest residual ``|d_hat - d| / (1 + d_hat)`` a fit of noise-free readings may leave: exact
#: readings are fitted to rounding, a beacon announced a millimetre off leaves about 1e-4.
NOISE_FREE_RESIDUAL = 1e-9
#: Headings around the circle a fit that explains the readings too badly is started again from.
HEADING_STARTS = 8
#: Information matrices whose smallest eigenvalue is below this fraction of the largest are
#: singular: the covariance would be meaningless (or negative).
SINGULAR_TOLERANCE = 1e-12


def _solve(model, d_hat, counts, planar_z, layout_xyz, beacons, theta):
    """Minimize ``sum w (d_hat - d(theta))^2`` from ``theta``
    (:func:`~swarm.core.estimators.least_squares.levenberg_marquardt`, Newton steps where the
    full Hessian is positive definite: readings that no pose explains leave residuals large
    enough to make Gauss-Newton zig-zag for hundreds of iterations), the weights ``I_d`` at the
    measured ranges, fixed for the solve (why: :mod:`~swarm.core.estimators.least_squares`):
    ``(theta, d, jacobian, converged)``."""

    def predict(params: np.ndarray):
        d, jac = _predict(params[0], planar_z, layout_xyz, beacons)
        return d.reshape(1, -1), jac.reshape(1, d.size, -1), np.all(np.isfinite(d), keepdims=True).reshape(1)

    weights = range_weights(model, d_hat, counts).reshape(1, -1)
    solution = levenberg_marquardt(predict, d_hat.reshape(1, -1), weights, theta[None, :],
                                   curvature=lambda params: curvature_by_differences(predict, params, HESSIAN_STEP),
                                   max_iterations=MAX_ITERATIONS,
                                   step_tolerance=STEP_TOLERANCE,
                                   information_tolerance=None if is_noise_free(model) else INFORMATION_TOLERANCE)
    n = len(theta)
    return (solution.params[0], solution.predicted[0].reshape(d_hat.shape), solution.jacobian[0].reshape(*d_hat.shape, n),
            bool(solution.converged[0]))


def _misfit(measurement: Measurement, roles, d: np.ndarray, counts: np.ndarray) -> float:
    """Chi-square of the mean readings at ranges ``d`` (m, beacons): at the true pose each mean
    reading is Gaussian about the model's mean at its range, so this is ~ chi2(readings -
    unknowns) (:meth:`~swarm.core.radio.WebotsModel.reading_moments`)."""
    means = np.stack([measurement.observations[role].mean for role in roles], axis=1)
    mu, sd = measurement.model.reading_moments(d, counts)
    return float(np.sum(np.square((means - mu) / sd)))


def _predict(theta: np.ndarray, planar_z: float | None, layout_xyz: np.ndarray, beacons: np.ndarray):
    """Predicted ranges (m, 3) and their Jacobian (m, 3, n_params) at ``theta``."""
    if planar_z is None:
        p, psi = theta[:3], theta[3]
    else:
        p, psi = np.array([theta[0], theta[1], planar_z]), theta[2]
    rot = rotation_z(psi)
    q = p + layout_xyz @ rot.T  # receivers in the global frame, (m, 3)
    diff = q[:, None, :] - beacons[None, :, :]  # (m, 3 beacons, 3)
    d = np.linalg.norm(diff, axis=-1)
    unit = diff / d[..., None]
    drot = np.array([[-np.sin(psi), -np.cos(psi), 0.0], [np.cos(psi), -np.sin(psi), 0.0], [0.0, 0.0, 0.0]])
    dq_dpsi = layout_xyz @ drot.T  # (m, 3)
    d_psi = np.einsum("mbk,mk->mb", unit, dq_dpsi)
    n_pos = 3 if planar_z is None else 2
    jac = np.concatenate([unit[..., :n_pos], d_psi[..., None]], axis=-1)
    return d, jac


def _initial_guess(ranges: dict[str, np.ndarray], centre: int, beacons: np.ndarray, planar_z, layout_xyz, d_hat, w):
    """Closed-form start: linear trilateration of the centre ranges, then the best of 16 headings.

    Without the planar option z = 0 is a saddle between the two mirror solutions of coplanar
    beacons, so the heights ``mean(b_z) +- sqrt(mean(dc^2 - |xy - b_xy|^2))`` are tried as well.
    """
    dc = np.array([r[centre] for r in ranges.values()])  # in the order of ``beacons``
    # |p - b_j|^2 = dc_j^2; subtracting the equation of A linearizes it in p.
    a_mat = 2.0 * (beacons[1:, :2] - beacons[0, :2])
    z = 0.0 if planar_z is None else planar_z
    rhs = (
        dc[0] ** 2 - dc[1:] ** 2
        + np.sum(beacons[1:, :2] ** 2, axis=1) - np.sum(beacons[0, :2] ** 2)
        + (beacons[1:, 2] - z) ** 2 - (beacons[0, 2] - z) ** 2
    )
    xy = np.linalg.lstsq(a_mat, rhs, rcond=None)[0]
    heights = [z]
    if planar_z is None:
        lift = np.sqrt(max(float(np.mean(dc**2 - np.sum((xy - beacons[:, :2]) ** 2, axis=1))), 0.0))
        heights += [float(np.mean(beacons[:, 2])) + lift, float(np.mean(beacons[:, 2])) - lift]
    best = None
    for height in heights:
        for psi in np.linspace(-np.pi, np.pi, 16, endpoint=False):
            theta = np.array([xy[0], xy[1], psi]) if planar_z is not None else np.array([xy[0], xy[1], height, psi])
            d, _ = _predict(theta, planar_z, layout_xyz, beacons)
            cost = float(np.sum(w * (d_hat - d) ** 2))
            if best is None or cost < best[0]:
                best = (cost, theta)
    return best[1]


def estimate(
    measurement: Measurement,
    planar: bool = True,
    height: float = 0.0,
    *,
    initial: np.ndarray | None = None,
    roles: tuple[str, ...] = BEACON_ROLES,
) -> Fix:
    """Global pose with covariance from beacons that announced their global coordinates.

    ``roles`` and ``initial`` serve a robot that must locate itself from fewer beacons, such
    as an agent taking over a lost beacon's role: with two beacons the closed-form start is
    ambiguous (the mirror image across their line fits as well), so the solver starts from
    ``initial`` ``(x, y, z, heading)`` (its dead-reckoned pose) and finds the nearby minimum.
    """
    inputs = _inputs(measurement, roles)
    if isinstance(inputs, Fix):
        return inputs
    ranges, beacons = inputs
    layout = measurement.layout
    planar_z = height if planar else None
    d_hat = np.stack([ranges[role] for role in roles], axis=1)  # (m, beacons)
    counts = np.stack([measurement.observations[role].count for role in roles], axis=1)
    if initial is not None:
        start = np.asarray(initial, dtype=float).reshape(4)
        theta = start[[0, 1, 3]] if planar else start.copy()
    else:
        try:
            w = range_weights(measurement.model, d_hat, counts)
            theta = _initial_guess(ranges, layout.centre_index, beacons, planar_z, layout.positions, d_hat, w)
        except np.linalg.LinAlgError:
            return Fix.failed(METHOD, "not-converged", "no closed-form start from these ranges")
    solve = functools.partial(_solve, measurement.model, d_hat, counts, planar_z, layout.positions, beacons)
    fitted = _best_fit(measurement, roles, solve, theta, d_hat, counts)
    if isinstance(fitted, Fix):
        return fitted
    return _fix_from(measurement.model, *fitted, counts, planar, height)


def _inputs(measurement: Measurement, roles: tuple[str, ...]) -> tuple[dict[str, np.ndarray], np.ndarray] | Fix:
    """The ranges per role and the announced beacon coordinates (beacons, 3), or why not."""
    ranges = beacon_ranges(METHOD, measurement, roles)
    if isinstance(ranges, Fix):
        return ranges
    coords = [measurement.observations[role].coordinates for role in roles]
    if any(c is None for c in coords):
        return Fix.failed(METHOD, "beacon-coordinates-unknown")
    beacons = np.array(coords, dtype=float)
    if not np.all(np.isfinite(beacons)):
        return Fix.failed(METHOD, "reading-not-finite", "announced beacon coordinates are not finite")
    if np.all(beacons == beacons[0]):
        return Fix.failed(METHOD, "coincident-beacons", "all announced beacon coordinates coincide")
    return ranges, beacons


def _best_fit(measurement: Measurement, roles, solve, theta_start: np.ndarray, d_hat: np.ndarray, counts: np.ndarray):
    """``(theta, d, jacobian)`` of the fit that explains the readings, or a failed Fix.

    A fit explains them when its misfit is within ``limit``: for noisy readings their
    chi-square within ``FIT_Z`` of chi2(readings - unknowns); noise-free readings have no
    chi-square (zero variance), so their ranges must be fitted exactly, up to the solver's
    rounding (``NOISE_FREE_RESIDUAL``)."""
    theta, d, jac, converged = solve(theta_start)
    if not converged:
        return Fix.failed(METHOD, "not-converged")
    noise_free = is_noise_free(measurement.model)
    dof = d_hat.size - theta.size
    if noise_free:
        def misfit_at(d: np.ndarray) -> float:
            return float(np.max(np.abs(d_hat - d) / (1.0 + d_hat)))

        limit = NOISE_FREE_RESIDUAL
    else:
        def misfit_at(d: np.ndarray) -> float:
            return _misfit(measurement, roles, d, counts)

        limit = chi2_quantile(dof, FIT_Z)
    misfit = misfit_at(d)
    if not misfit <= limit:
        # At high noise the start can fall in a wrong basin (the heading far off, the position
        # dragged with it). Start again from the same position with the heading around the
        # circle; the fit that explains the readings best wins.
        for k in range(1, HEADING_STARTS):
            start = theta_start.copy()
            start[-1] += 2.0 * np.pi * k / HEADING_STARTS
            again = solve(start)
            if not again[3]:
                continue
            misfit_again = misfit_at(again[1])
            if misfit_again < misfit:
                theta, d, jac, _ = again
                misfit = misfit_again
    if not misfit <= limit:
        # No pose explains the readings with the beacons where they say they are (a wrong
        # announcement, or another radio model): no covariance would tell the truth.
        if noise_free:
            return Fix.failed(METHOD, "readings-inconsistent", f"noise-free ranges missed by up to {misfit:.3g} x (1 + range)")
        return Fix.failed(METHOD, "readings-inconsistent", f"chi-square {misfit:.3g} for {dof} degrees of freedom")
    return theta, d, jac


def _fix_from(model, theta: np.ndarray, d: np.ndarray, jac: np.ndarray, counts: np.ndarray, planar: bool, height: float) -> Fix:
    """The fix at ``theta`` with its covariance, the inverse Fisher information ``(J^T W J)^-1``
    at the fitted ranges ``d`` (zero for a noise-free model), or why there is none."""
    w = range_weights(model, d, counts)
    flat = jac.reshape(-1, jac.shape[-1])
    information = (flat * w.ravel()[:, None]).T @ flat
    if not np.all(np.isfinite(information)):
        return Fix.failed(METHOD, "not-converged")
    eigenvalues = np.linalg.eigvalsh(information)
    if not eigenvalues[0] > SINGULAR_TOLERANCE * eigenvalues[-1]:
        # A parameter with no information at all (e.g. z of a coplanar scene, planar=False).
        return Fix.failed(METHOD, "layout-unsupported", "the Fisher information is singular")
    covariance = np.zeros((4, 4))
    keep = [0, 1, 3] if planar else [0, 1, 2, 3]
    if not is_noise_free(model):
        covariance[np.ix_(keep, keep)] = np.linalg.inv(information)
    if planar:
        position = np.array([theta[0], theta[1], height])
        heading = float(theta[2])
    else:
        position, heading = theta[:3].copy(), float(theta[3])
    heading = float((heading + np.pi) % (2 * np.pi) - np.pi)
    if not (np.all(np.isfinite(position)) and np.isfinite(heading) and np.all(np.isfinite(covariance))):
        return Fix.failed(METHOD, "not-converged")
    return Fix(method=METHOD, position=position, heading=heading, covariance=covariance)


#: It solves against the coordinates the surveyed beacons announce (swarm.core.plugins).
estimate.needs_beacon_coordinates = True
