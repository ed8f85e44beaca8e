"""Maximum likelihood in the paper's robot-only setting (beacons' global coordinates unknown).

Model
-----
The robot measures each beacon ``j`` (A, B, C) at each of its receivers ``l_i`` (robot frame,
metres). Receiver ``i`` averages ``K_ij`` packets of beacon ``j``; the mean reading is inverted
to a range ``d_hat_ij = model.range_from_reading(mean_ij)`` in metres. The unknowns are the
beacons' robocentric positions ``s_j`` (metres, robot frame); the predicted ranges are

    d_ij(s_j) = |s_j - l_i|.

To first order in the noise each range is Gaussian about ``d_ij`` with variance
``1 / I_d(d_ij, K_ij)``, where ``I_d`` is the Fisher information of a range from the mean of
``K`` packets (:meth:`WebotsModel.range_information`: ``(2/d)^2 (K/sigma^2 + 2)`` in 1/m^2;
:meth:`LogDistanceModel.range_information`: ``(10 eta / (d ln 10))^2 K / sigma_dB^2``). The
negative log-likelihood is then, up to constants and to first order,

    L(s_A, s_B, s_C) = 1/2 sum_j sum_i w_ij (d_hat_ij - d_ij(s_j))^2,  w_ij = I_d(d_hat_ij, K_ij)

(the weights at the measured ranges: fixed, so the solver minimizes one function; see
:func:`_levenberg_marquardt`).

Beacon ``j``'s readings depend on ``s_j`` only, so ``L`` is a sum of one term per beacon and the
joint MLE is three independent weighted least-squares fits. Each is solved by Newton's method
(Gauss-Newton where the full Hessian is not positive definite) with Levenberg-Marquardt
damping, in polar (spherical) coordinates about the array centre, started from the paper's
closed form (:func:`swarm.core.estimators.paper.robocentric_position`; a generic linearized
multilateration when the layout has no centre receiver). A fit whose final cost is implausibly
large for a chi-square with ``m - n`` degrees of freedom (``m`` receivers, ``n`` unknowns) is
restarted from a ring of starts around the robot and the best minimum kept, so a bad start
(even the mirror image of the beacon) cannot leave the solver in the wrong basin.

The robot's global pose is a function ``g(s_A, s_B, s_C)`` (:func:`swarm.core.geometry.beacon_frame`:
position ``R (0 - s_A)``, heading the azimuth of ``R e_x``), so by the invariance of maximum
likelihood ``g(s_hat)`` is the MLE of the pose. Each beacon's covariance is its inverse Fisher
information at the solution,

    Sigma_j = (J_j^T W_j J_j)^-1,   J_j = d d_.j / d s_j,   W_j = diag(w_.j)     (m^2),

and the pose covariance (``Fix.covariance``, 4 x 4 over ``(x, y, z, heading)`` in m^2, m rad
and rad^2) propagates them through ``g`` to *second* order (:func:`pose_covariance`):

    Cov(pose) = G Sigma G^T + 1/2 tr(H_k Sigma H_l Sigma) + b b^T,   b_k = 1/2 tr(H_k Sigma),

with ``G`` and ``H_k`` the Jacobian and Hessians of ``g`` in polar (spherical) coordinates of the
beacons, by central differences. It is the mean-square-error matrix about the true pose. The
first-order ``G Sigma G^T`` alone (the Cramer-Rao bound's form) is overconfident here: the
frame's rotation error swings the fix along a circle about beacon A, and the circle's sagitta is
larger than the first-order error across it (a mean NEES of ~14 instead of 3 at sigma = 0.1;
~3.1 with the second-order terms, see ``tests/unit/core/estimators/test_ml.py``).

Planar (default, ground robots)
-------------------------------
Every beacon's height relative to the robot is known (``heights``, default 0: all in one
plane); the unknowns are ``(x_j, y_j)``. This needs three receivers whose horizontal positions
are not collinear. With in-plane beacons the global z is identically 0 (zero variance).

Full 3-D (``planar=False``) and the z-sign ambiguity
---------------------------------------------------
The unknowns are ``(x_j, y_j, z_j)``. When every receiver lies in one horizontal plane
``z = z0`` (the paper's layouts, ``z0 = 0``), every range depends on ``z_j`` only through
``u_j = (z_j - z0)^2``:

    d_ij^2 = (x_j - l_ix)^2 + (y_j - l_iy)^2 + u_j,

so ``z0 + t`` and ``z0 - t`` have *exactly* the same likelihood: the data cannot tell a beacon
above the receiver plane from its mirror image below it. The estimator fits ``(x, y, u)``,
which is regular (the Fisher information in ``z`` itself vanishes at ``z = z0``), constrains
``u >= 0`` (a fit with ``u < 0`` is refitted with ``u = 0``: the constrained maximum), and takes
``z = z0 + sqrt(u)``, the + sign, as the paper does. A beacon that really is below the plane is
therefore mirrored and the fix is wrong: that is a property of the data, not of the solver.
The reported z-variance uses ``Var z = Var u / (4 u + sqrt(2 pi) sd_u)``: the delta method
``Var u / (4 u)`` when ``u`` is well determined, and at ``u = 0`` the second moment
``E[max(u', 0)] = sd_u / sqrt(2 pi)`` of the clamped estimate, instead of an infinite
variance. The fix's ``detail`` says that the sign was taken, and the covariance describes the
chosen (+) mode only.

A layout with a receiver off the plane (e.g. one on a mast at ``(0, 0, h)``) makes the ranges
depend on ``z`` to first order (``d_T^2 - d_C^2 = h^2 - 2 h z``), so the mirror image no
longer fits the data: the estimator then fits ``(x, y, z)`` directly and recovers beacons below
the robot's plane.

Accuracy: why the pose errors are heavy-tailed
----------------------------------------------
The per-beacon fits are in their asymptotic regime: over ``tools/bench_accuracy.py``'s arena
fixes (Webots sigma 0.1-0.3) the range and bearing errors, in standard deviations of the inverse
Fisher information, have unit variance and kurtosis 2.9-3.3, and the likelihood-ratio
statistic ``2 (L(s_true) - L(s_hat))`` over the six beacon coordinates follows chi2(6). The
solver finds the global minimum (no lower one from 108 further starts per beacon), and the
exact likelihood of the mean readings (``N(S, sigma^2 S^2 / K)``) moves the fixes by < 1 % of
the bound in the median, with the same RMSE as the first-order ``L`` above.

The pose error's tail comes from ``g``. In the plane the global position ``(x, y)`` (A at the
origin, B on +x) depends on A and B only, C fixing the sign of ``y``: with the ranges
``rho_A``, ``rho_B`` (m) and the angle ``Delta = phi_A - phi_B`` (rad) between their bearings,

    |AB|^2 = rho_A^2 + rho_B^2 - 2 rho_A rho_B cos Delta,
    x = (rho_A^2 - rho_B^2 + |AB|^2) / (2 |AB|),   y = +-sqrt(rho_A^2 - x^2)   (m).

Ranges are known to centimetres, bearings across the receivers' 0.4 m span only to ~0.2 rad
at 6 m (sigma = 0.2), so far from A and B, where ``Delta`` is a few of its standard deviations,
the fix is strongly nonlinear in ``Delta`` and the first-order bound ``G I^-1 G^T`` is loose:
in one of the benchmark's worst fixes at sigma = 0.2 (``tests/unit/core/estimators/test_ml.py``),
bearing errors of +1.3 and -1.9 sd shrink ``|Delta|`` from 0.68 to 0.12 rad and ``|AB|`` from
4.0 to 2.0 m, and move the fix by 3.1 m where the bound is 0.25 m (its covariance: 4.2 m).
These are maximum-likelihood fixes, not search failures; a second-order bias correction
``g(s_hat) - 1/2 tr(H Sigma)`` makes them worse (it pushes a folded ``Delta`` further in).
Inside the beacons' triangle ``|Delta| >= 60`` degrees (a point inside an equilateral triangle
sees each side under at least the triangle's angle) and the fix is close to linear: there the
RMSE is 1.01-1.03 x the bound at sigma 0.1-0.3, against 1.13-1.45 over the arena. Figures:
``tools/bench_accuracy.py``'s module docstring.

Failures are :class:`~swarm.core.estimators.base.Fix` objects with a reason from
:data:`~swarm.core.estimators.base.REASONS`; no NaN ever leaves this module.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import lru_cache

import numpy as np

from swarm.core.geometry import DegenerateFrameError, Layout, beacon_frame
from swarm.core.radio import RadioModel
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
from swarm.core.estimators.paper import robocentric_position

METHOD = "ml"
#: Iteration cap per fit (a fit that reaches it is restarted, then fails as "not-converged").
MAX_ITERATIONS = 200
#: Bearings of the ring of restart points.
RING_STARTS = 12
#: Restart when the cost exceeds the chi-square(m - n) quantile at this many standard normal
#: deviations (Wilson-Hilferty; about 3e-7 upper tail): a correct fit almost never does.
RESTART_Z = 5.0
#: ``u = (z - z0)^2`` below ``RADICAND_TOLERANCE * d^2 * (1 + d / r)`` is rounding error: zero
#: (``r`` the receivers' horizontal half-aperture; as in :mod:`swarm.core.estimators.paper`).
RADICAND_TOLERANCE = 1e-13
#: Ranges above this many metres cannot be squared safely in floating point.
MAX_RANGE_M = 1e150
#: Relative rank tolerance for collinear / coplanar receiver layouts.
RANK_TOLERANCE = 1e-9
#: Central-difference step of the frame map's derivatives: radians for angles, and times
#: max(1, rho) metres for ranges (a second difference needs a step ~ eps^(1/4)).
JACOBIAN_STEP = 1e-4

#: :class:`DegenerateFrameError` messages -> Fix reasons.
FRAME_REASONS = {
    "coincident beacons": "coincident-beacons",
    "collinear beacons": "collinear-beacons",
    "non-finite beacons": "range-overflow",
}

#: What is estimated of one beacon's robocentric position ``s``: ``planar``: (x, y) at a known
#: height; ``free``: (x, y, z); ``squared``: (x, y, u = (z - z0)^2) (coplanar receivers at z0).
#: The solver works in polar / spherical coordinates of these (see :func:`_predict`).
MODES = ("planar", "free", "squared")


@dataclass(frozen=True)
class LayoutShape:
    """What a receiver layout can resolve (see :func:`layout_shape`)."""

    planar_ok: bool  # three receivers with non-collinear horizontal positions
    spatial_rank: int  # affine rank of the receiver positions (0..3)
    horizontal_plane: float | None  # z0 when every receiver has the same height


@lru_cache(maxsize=32)
def layout_shape(layout: Layout) -> LayoutShape:
    """Affine rank of a layout's receivers, in the plane and in space."""
    pos = layout.positions
    centred = pos - pos.mean(axis=0)
    scale = max(float(np.max(np.abs(centred))), 1e-300)

    def rank(a: np.ndarray) -> int:
        if len(a) < 2:
            return 0
        s = np.linalg.svd(a / scale, compute_uv=False)
        return int(np.sum(s > RANK_TOLERANCE * max(s[0], 1e-300))) if s[0] > RANK_TOLERANCE else 0

    same_height = bool(np.all(pos[:, 2] == pos[0, 2]))
    return LayoutShape(
        planar_ok=rank(centred[:, :2]) == 2,
        spatial_rank=rank(centred),
        horizontal_plane=float(pos[0, 2]) if same_height else None,
    )


@dataclass(frozen=True)
class SourceFit:
    """Weighted least-squares fits of ``P`` sources (beacons), one row each.

    Attributes
    ----------
    params : numpy.ndarray, shape (P, n)
        The fitted curvilinear parameters of ``mode`` about the array centre ``c``
        (:func:`fit_sources`): ``(rho, phi)``, ``(rho, phi, psi)`` or ``(rho, phi, u)``.
    position : numpy.ndarray, shape (P, 3)
        Robocentric source positions, metres.
    covariance : numpy.ndarray, shape (P, 3, 3)
        Covariance of ``position`` in m^2, inverse Fisher information (a known height has zero
        variance; ``squared``: the regularized z-variance of the module docstring).
    cost : numpy.ndarray, shape (P,)
        ``sum_i w_i (d_hat_i - d_i)^2`` at the solution (dimensionless, ~ chi2(m - n)).
    converged : numpy.ndarray of bool, shape (P,)
    iterations : int
        Levenberg-Marquardt iterations of the main pass.
    restarted : numpy.ndarray of bool, shape (P,)
        Which fits needed the ring of restarts.
    """

    params: np.ndarray
    position: np.ndarray
    covariance: np.ndarray
    cost: np.ndarray
    converged: np.ndarray
    iterations: int
    restarted: np.ndarray


# --- one batch of independent per-beacon fits -------------------------------------------------
#
# Parameters are curvilinear about the array centre c (the receivers' centroid): the likelihood
# of a small array is a thin valley along the sphere |s - c| = d_C, which is straight in these
# coordinates and curved (slow for Gauss-Newton) in Cartesian ones.
#
#   planar:  (rho, phi):      s = c + (rho cos phi, rho sin phi, .),  s_z = h (known)
#   free:    (rho, phi, psi): s = c + rho (cos psi cos phi, cos psi sin phi, sin psi)
#   squared: (rho, phi, u):   |s - c| = rho, (s_z - z0)^2 = u, horizontal distance
#            g = sqrt(rho^2 - u); ranges d^2 = |c_xy + g e(phi) - l_xy|^2 + u depend on u only.


def _predict(mode: str, receivers: np.ndarray, params: np.ndarray, heights: np.ndarray, centre: np.ndarray):
    """Predicted ranges ``d`` (P, m) in metres, Jacobian ``dd/dparams`` (P, m, n), validity (P,).

    With ``e = (cos phi, sin phi)``, ``e' = (-sin phi, cos phi)`` and ``t_i = s_xy - l_i,xy``:

    planar:  ``d^2 = |t|^2 + (h - l_z)^2``,  ``dd/drho = t.e / d``, ``dd/dphi = rho t.e' / d``;
    free:    ``dd/dq = (s - l) . ds/dq / d``;
    squared: ``d^2 = |t|^2 + u``, ``dd/drho = (rho / g) t.e / d``, ``dd/dphi = g t.e' / d``,
             ``dd/du = (1/2 - t.e / (2 g)) / d``.
    """
    rho, phi = params[:, 0], params[:, 1]
    e = np.stack([np.cos(phi), np.sin(phi)], -1)
    e_perp = np.stack([-np.sin(phi), np.cos(phi)], -1)
    ok = np.all(np.isfinite(params), axis=1)
    if mode == "planar":
        s = np.column_stack([centre[0] + rho * e[:, 0], centre[1] + rho * e[:, 1], heights])
        diff = s[:, None, :] - receivers[None, :, :]
        radicand = np.sum(np.square(diff), axis=-1)
        ds = np.stack([np.column_stack([e, np.zeros_like(rho)]), np.column_stack([rho[:, None] * e_perp, np.zeros_like(rho)])], -1)
    elif mode == "free":
        psi = params[:, 2]
        cp, sp = np.cos(psi), np.sin(psi)
        unit = np.column_stack([cp * e[:, 0], cp * e[:, 1], sp])
        s = centre + rho[:, None] * unit
        diff = s[:, None, :] - receivers[None, :, :]
        radicand = np.sum(np.square(diff), axis=-1)
        d_psi = np.column_stack([-sp * e[:, 0], -sp * e[:, 1], cp]) * rho[:, None]
        d_phi = np.column_stack([rho[:, None] * cp[:, None] * e_perp, np.zeros_like(rho)])
        ds = np.stack([unit, d_phi, d_psi], -1)
    else:
        u = params[:, 2]
        g2 = rho * rho - u
        ok &= g2 > 0.0
        g = np.sqrt(np.where(g2 > 0.0, g2, 1.0))
        t = (centre[:2] + g[:, None] * e)[:, None, :] - receivers[None, :, :2]
        radicand = np.sum(np.square(t), axis=-1) + u[:, None]
    ok &= np.all(np.isfinite(radicand) & (radicand > 0.0), axis=1)
    d = np.sqrt(np.where(radicand > 0.0, radicand, 1e-300))
    d = np.where(np.isfinite(d), d, 1e300)
    if mode == "squared":
        te = np.einsum("pmk,pk->pm", t, e)
        tp = np.einsum("pmk,pk->pm", t, e_perp)
        jac = np.stack([(rho / g)[:, None] * te, g[:, None] * tp, 0.5 - te / (2.0 * g[:, None])], -1) / d[..., None]
    else:
        jac = np.einsum("pmk,pkn->pmn", diff, ds) / d[..., None]
    return d, np.where(np.isfinite(jac), jac, 0.0), ok


def _cartesian(mode: str, params: np.ndarray, heights: np.ndarray, centre: np.ndarray, z0: float):
    """Robocentric positions (P, 3) and ``ds/dparams`` (P, 3, n); ``squared`` takes z >= z0."""
    rho, phi = params[:, 0], params[:, 1]
    c, s_ = np.cos(phi), np.sin(phi)
    zeros = np.zeros_like(rho)
    if mode == "planar":
        pos = np.column_stack([centre[0] + rho * c, centre[1] + rho * s_, heights])
        ds = np.stack([np.column_stack([c, s_, zeros]), np.column_stack([-rho * s_, rho * c, zeros])], -1)
        return pos, ds
    if mode == "free":
        psi = params[:, 2]
        cp, sp = np.cos(psi), np.sin(psi)
        unit = np.column_stack([cp * c, cp * s_, sp])
        ds = np.stack(
            [unit, np.column_stack([-rho * cp * s_, rho * cp * c, zeros]), rho[:, None] * np.column_stack([-sp * c, -sp * s_, cp])],
            -1,
        )
        return centre + rho[:, None] * unit, ds
    u = np.maximum(params[:, 2], 0.0)
    g = np.sqrt(np.maximum(rho * rho - u, 0.0))
    pos = np.column_stack([centre[0] + g * c, centre[1] + g * s_, z0 + np.sqrt(u)])
    g_safe = np.where(g > 0.0, g, 1.0)
    ds = np.stack(
        [
            np.column_stack([rho / g_safe * c, rho / g_safe * s_, zeros]),
            np.column_stack([-g * s_, g * c, zeros]),
            np.column_stack([-c / (2.0 * g_safe), -s_ / (2.0 * g_safe), zeros]),  # dz/du: set by the caller
        ],
        -1,
    )
    return pos, ds


def _levenberg_marquardt(mode, receivers, ranges, counts, model, start, heights, centre):
    """Fit ``sum_i w_i (d_hat_i - d_i(p))^2`` for each row independently
    (:func:`~swarm.core.estimators.least_squares.levenberg_marquardt`, Newton steps where the
    full Hessian is positive definite): ``(params, cost, converged, iterations)``.

    The weights ``w_i = I_d(d_hat_i, K_i)`` are the Fisher weights at the *measured* ranges,
    fixed for the whole solve, so that it descends one function (why:
    :mod:`~swarm.core.estimators.least_squares`). Noise comparable to the aperture makes the
    residual term of the Hessian as large as the Gauss-Newton one, where plain Gauss-Newton
    converges only linearly: the ranges' second derivatives come from central differences of
    the analytic Jacobian.
    """
    def predict(params: np.ndarray):
        return _predict(mode, receivers, params, heights, centre)

    solution = levenberg_marquardt(
        predict,
        ranges,
        range_weights(model, ranges, counts),
        start,
        curvature=lambda params: curvature_by_differences(predict, params, HESSIAN_STEP),
        max_iterations=MAX_ITERATIONS,
        step_tolerance=STEP_TOLERANCE,
        information_tolerance=None if is_noise_free(model) else INFORMATION_TOLERANCE,
    )
    return solution.params, solution.cost, solution.converged, solution.iterations


def _ring(mode: str, ranges: np.ndarray, params: np.ndarray, count: int = RING_STARTS) -> np.ndarray:
    """Restart points (P, count, n): every bearing at the current range (or the mean range).

    ``planar`` keeps ``rho`` the horizontal distance (``mean d`` when unknown), ``free`` and
    ``squared`` keep their third parameter (elevation, u) or use 0."""
    n_prob, n_par = params.shape
    rho = np.where(np.isfinite(params[:, 0]) & (params[:, 0] > 0.0), params[:, 0], np.mean(ranges, axis=1))
    ring = np.empty((n_prob, count, n_par))
    ring[..., 0] = rho[:, None]
    ring[..., 1] = 2.0 * np.pi * np.arange(count) / count
    if n_par == 3:
        third = np.where(np.isfinite(params[:, 2]), params[:, 2], 0.0)
        if mode == "squared":
            third = np.clip(third, 0.0, 0.99 * rho * rho)
        ring[..., 2] = third[:, None]
    return ring


def _best_ring_points(mode, receivers, ranges, counts, model, ring, heights, centre, keep: int) -> np.ndarray:
    """The ``keep`` ring points (P, keep, n) of lowest cost for each source."""
    n_prob, count, n_par = ring.shape
    flat = ring.reshape(-1, n_par)
    rep = np.repeat(np.arange(n_prob), count)
    d, _, ok = _predict(mode, receivers, flat, heights[rep], centre)
    cost = np.sum(range_weights(model, ranges[rep], counts[rep]) * np.square(ranges[rep] - d), axis=1)
    cost = np.where(ok & np.isfinite(cost), cost, np.inf).reshape(n_prob, count)
    order = np.argsort(cost, axis=1, kind="stable")[:, :keep]
    return np.take_along_axis(ring, order[..., None], axis=1)


def to_params(mode: str, positions: np.ndarray, centre: np.ndarray, z0: float = 0.0) -> np.ndarray:
    """Curvilinear parameters (P, n) of robocentric positions (P, 3) (inverse of the fit's map;
    ``squared`` loses the sign of ``z - z0``)."""
    delta = np.asarray(positions, dtype=float) - centre
    horizontal = np.hypot(delta[:, 0], delta[:, 1])
    phi = np.arctan2(delta[:, 1], delta[:, 0])
    if mode == "planar":
        return np.column_stack([horizontal, phi])
    if mode == "free":
        return np.column_stack([np.linalg.norm(delta, axis=1), phi, np.arctan2(delta[:, 2], horizontal)])
    dz = np.asarray(positions, dtype=float)[:, 2] - z0
    return np.column_stack([np.hypot(horizontal, dz), phi, dz * dz])


def fit_sources(
    receivers: np.ndarray,
    ranges: np.ndarray,
    counts: np.ndarray,
    model: RadioModel,
    mode: str,
    start: np.ndarray,
    heights: np.ndarray | None = None,
    centre: np.ndarray | None = None,
) -> SourceFit:
    """Weighted least-squares (first-order maximum-likelihood) fits of independent sources.

    Parameters
    ----------
    receivers : numpy.ndarray, shape (m, 3)
        Receiver positions ``l_i`` in the robot frame, metres.
    ranges : numpy.ndarray, shape (P, m)
        Measured ranges ``d_hat`` (metres), one row per source.
    counts : numpy.ndarray, shape (P, m)
        Packets averaged per range (``K``), for the weights ``w = I_d(d, K)``.
    model : RadioModel
        Provides ``range_information``.
    mode : {"planar", "free", "squared"}
        ``planar`` fits ``(x, y)`` at known ``heights``; ``free`` fits ``(x, y, z)``;
        ``squared`` fits ``(x, y, u = (z - z0)^2)`` for receivers all at the height ``z0`` of
        ``centre`` and returns ``z = z0 + sqrt(u)`` with ``u >= 0`` (the + sign).
        Internally each is parametrized about ``centre`` (see :func:`to_params`).
    start : numpy.ndarray, shape (P, 3)
        Initial robocentric positions (metres); rows that are not finite start from the best
        point of a ring of bearings at the mean range.
    heights : numpy.ndarray, shape (P,), optional
        Known source heights in the robot frame (metres), ``planar`` only (default 0).
    centre : numpy.ndarray, shape (3,), optional
        Pole of the parametrization (default: the receivers' centroid).

    Returns
    -------
    SourceFit
    """
    if mode not in MODES:
        raise ValueError(f"mode must be one of {MODES}, not {mode!r}")
    receivers = np.asarray(receivers, dtype=float).reshape(-1, 3)
    centre = receivers.mean(axis=0) if centre is None else np.asarray(centre, dtype=float).reshape(3)
    z0 = float(centre[2])
    ranges = np.atleast_2d(np.asarray(ranges, dtype=float))
    counts = np.broadcast_to(np.asarray(counts, dtype=float), ranges.shape)
    n_prob = len(ranges)
    n_par = 2 if mode == "planar" else 3
    heights = np.zeros(n_prob) if heights is None else np.broadcast_to(np.asarray(heights, dtype=float), (n_prob,))
    with np.errstate(all="ignore"):
        start = to_params(mode, np.asarray(start, dtype=float).reshape(n_prob, 3), centre, z0)
    if mode == "squared":
        start[:, 2] = np.minimum(start[:, 2], 0.99 * np.square(start[:, 0]))

    bad_start = ~np.all(np.isfinite(start), axis=1) | ~(start[:, 0] > 0.0)
    if np.any(bad_start):
        ring = _ring(mode, ranges, np.full((n_prob, n_par), np.nan))
        picked = _best_ring_points(mode, receivers, ranges, counts, model, ring, heights, centre, 1)[:, 0]
        start[bad_start] = picked[bad_start]

    params, cost, converged, iterations = _levenberg_marquardt(mode, receivers, ranges, counts, model, start, heights, centre)

    restarted = _restart_from_ring(mode, receivers, ranges, counts, model, heights, centre, params, cost, converged)
    if mode == "squared":
        _onto_plane(receivers, ranges, counts, model, centre, params, cost, converged)

    position, covariance = _positions_and_covariance(mode, receivers, params, counts, model, heights, centre)
    finite = np.all(np.isfinite(position), axis=1) & np.all(np.isfinite(covariance), axis=(1, 2))
    return SourceFit(
        params=params,
        position=position,
        covariance=covariance,
        cost=cost,
        converged=converged & finite,
        iterations=iterations,
        restarted=restarted,
    )


def _restart_from_ring(mode, receivers, ranges, counts, model, heights, centre, params, cost, converged) -> np.ndarray:
    """Restart the fits whose cost no correct fit would reach (or that failed) from the best
    points of a ring of bearings, keeping the better minimum (``params``, ``cost`` and
    ``converged`` are updated in place); returns which fits were restarted."""
    n_par = params.shape[1]
    threshold = chi2_quantile(receivers.shape[0] - n_par, RESTART_Z)
    restarted = ~converged | ~(cost <= threshold)
    if np.any(restarted):
        idx = np.flatnonzero(restarted)
        ring = _ring(mode, ranges[idx], np.where(converged[idx, None], params[idx], np.nan))
        picks = _best_ring_points(mode, receivers, ranges[idx], counts[idx], model, ring, heights[idx], centre, 2)
        rows = np.repeat(idx, picks.shape[1])
        p2, c2, ok2, _ = _levenberg_marquardt(
            mode, receivers, ranges[rows], counts[rows], model, picks.reshape(-1, n_par), heights[rows], centre
        )
        for k, row in enumerate(rows):
            if ok2[k] and (not converged[row] or c2[k] < cost[row]):
                params[row], cost[row], converged[row] = p2[k], c2[k], True
    return restarted


def _onto_plane(receivers, ranges, counts, model, centre, params, cost, converged) -> None:
    """``squared`` fits with ``u >= 0``, in place: an in-plane source's ``u`` is rounding error;
    a negative ``u``'s constrained optimum lies on ``u = 0``, i.e. the planar fit at height z0."""
    z0 = float(centre[2])
    rho = np.abs(params[:, 0])
    aperture = max(float(np.max(np.linalg.norm(receivers[:, :2] - centre[:2], axis=1))), 1e-300)
    zero_below = RADICAND_TOLERANCE * np.square(rho) * (1.0 + rho / aperture)
    on_plane = converged & (params[:, 2] <= zero_below)
    if np.any(on_plane):
        idx = np.flatnonzero(on_plane)
        flat_start = np.column_stack([np.sqrt(np.maximum(np.square(params[idx, 0]) - params[idx, 2], 0.0)), params[idx, 1]])
        p_plane, c_plane, ok_plane, _ = _levenberg_marquardt(
            "planar", receivers, ranges[idx], counts[idx], model, flat_start, np.full(len(idx), z0), centre
        )
        params[idx, 0], params[idx, 1], params[idx, 2] = np.abs(p_plane[:, 0]), p_plane[:, 1], 0.0
        cost[idx] = c_plane
        converged[idx] &= ok_plane


def _positions_and_covariance(mode, receivers, params, counts, model, heights, centre):
    """Robocentric positions (P, 3) and their covariance (P, 3, 3) from the inverse Fisher

    ``Sigma_q = (J^T W J)^-1`` in the fit's parameters, mapped by ``S = ds/dq``:
    ``Sigma_s = S Sigma_q S^T``. For ``squared`` the z row of ``S`` is the regularized
    ``dz/du = 1 / sqrt(4 u + sqrt(2 pi) sd_u)`` (module docstring)."""
    n_prob = len(params)
    d, jac, _ = _predict(mode, receivers, params, heights, centre)
    w = range_weights(model, d, counts)
    information = np.einsum("pmi,pm,pmj->pij", jac, w, jac)
    cov_params = np.full(information.shape, np.nan)
    for k in range(n_prob):
        try:
            if np.all(np.isfinite(information[k])) and np.linalg.cond(information[k]) < 1e15:
                cov_params[k] = np.linalg.inv(information[k])
        except np.linalg.LinAlgError:
            pass
    if is_noise_free(model):
        cov_params = np.where(np.isfinite(cov_params), 0.0, np.nan)  # exact data: zero covariance
    position, ds = _cartesian(mode, params, heights, centre, float(centre[2]))
    if mode == "squared":
        u = np.maximum(params[:, 2], 0.0)
        var_u = cov_params[:, 2, 2]
        sd_u = np.sqrt(np.where(var_u >= 0.0, var_u, np.nan))
        spread = 4.0 * u + np.sqrt(2.0 * np.pi) * sd_u
        ds[:, 2, 2] = np.where(spread > 0.0, 1.0 / np.sqrt(np.where(spread > 0.0, spread, 1.0)), 0.0)
    covariance = ds @ cov_params @ np.transpose(ds, (0, 2, 1))
    return position, 0.5 * (covariance + np.transpose(covariance, (0, 2, 1)))


# --- the global pose and its covariance ------------------------------------------------------


def frame_pose(a: np.ndarray, b: np.ndarray, c: np.ndarray) -> np.ndarray:
    """Global ``(x, y, z, heading)`` of the robot from robocentric beacons, vectorized.

    The same equations as :func:`swarm.core.geometry.beacon_frame` over arrays of shape
    (..., 3): ``z_hat = unit((b - a) x (c - a))``, ``y_hat = unit(z_hat x (b - a))``,
    ``x_hat = y_hat x z_hat``; position ``(-a . x_hat, -a . y_hat, -a . z_hat)``
    (metres) and heading ``atan2(y_hat_x, x_hat_x)`` (radians, the azimuth of the robot's
    forward axis ``R e_x``). Degenerate inputs give NaN here; callers check the frame first.
    """
    u, v = b - a, c - a
    # Scale by a power of two (exact), as beacon_frame does, so products cannot under/overflow.
    exponent = np.frexp(np.maximum(np.max(np.abs(u), axis=-1), np.max(np.abs(v), axis=-1)))[1]
    u, v = np.ldexp(u, -exponent[..., None]), np.ldexp(v, -exponent[..., None])
    n = np.cross(u, v)
    z_hat = n / np.linalg.norm(n, axis=-1, keepdims=True)
    y_hat = np.cross(z_hat, u)
    y_hat = y_hat / np.linalg.norm(y_hat, axis=-1, keepdims=True)
    x_hat = np.cross(y_hat, z_hat)
    position = np.stack([-np.sum(a * x_hat, -1), -np.sum(a * y_hat, -1), -np.sum(a * z_hat, -1)], -1)
    heading = np.arctan2(y_hat[..., 0], x_hat[..., 0])  # R e_x = (x_hat_x, y_hat_x, z_hat_x)
    return np.concatenate([position, heading[..., None]], -1)


def _to_curvilinear(s: np.ndarray, centre: np.ndarray, free: tuple[int, ...]) -> tuple[np.ndarray, np.ndarray]:
    """Polar (planar) or spherical (3-D) coordinates of a source about ``centre``, and their
    Jacobian with respect to the free Cartesian coordinates.

    Planar: ``q = (rho, phi)``, ``rho = |s - c|_xy`` (m), ``phi = atan2(dy, dx)`` (rad).
    3-D: ``q = (rho, phi, psi)``, ``rho = |s - c|``, ``psi = asin(dz / rho)`` (elevation, rad).
    """
    dx, dy, dz = s - centre
    h2 = dx * dx + dy * dy
    h = np.sqrt(h2)
    if len(free) == 2:
        q = np.array([h, np.arctan2(dy, dx)])
        jac = np.array([[dx / h, dy / h], [-dy / h2, dx / h2]])
        return q, jac
    rho2 = h2 + dz * dz
    rho = np.sqrt(rho2)
    q = np.array([rho, np.arctan2(dy, dx), np.arctan2(dz, h)])
    jac = np.array(
        [
            [dx / rho, dy / rho, dz / rho],
            [-dy / h2, dx / h2, 0.0],
            [-dx * dz / (rho2 * h), -dy * dz / (rho2 * h), h / rho2],
        ]
    )
    return q, jac


def _from_curvilinear(q: np.ndarray, base: np.ndarray, centre: np.ndarray, free: tuple[int, ...]) -> np.ndarray:
    """Inverse of :func:`_to_curvilinear` over (..., 3, len(free)) -> (..., 3, 3) positions."""
    out = np.broadcast_to(base, q.shape[:-1] + (3,)).copy()
    if len(free) == 2:
        out[..., 0] = centre[0] + q[..., 0] * np.cos(q[..., 1])
        out[..., 1] = centre[1] + q[..., 0] * np.sin(q[..., 1])
        return out
    h = q[..., 0] * np.cos(q[..., 2])
    out[..., 0] = centre[0] + h * np.cos(q[..., 1])
    out[..., 1] = centre[1] + h * np.sin(q[..., 1])
    out[..., 2] = centre[2] + q[..., 0] * np.sin(q[..., 2])
    return out


def pose_covariance(
    beacons: np.ndarray,
    covariances: np.ndarray,
    free: tuple[int, ...],
    centre: np.ndarray | None = None,
    second_order: bool = True,
) -> np.ndarray:
    """Mean-square-error matrix (4, 4) of ``(x, y, z, heading)`` from the beacons' covariances.

    Parameters
    ----------
    beacons : numpy.ndarray, shape (3, 3)
        Robocentric positions of A, B, C, metres.
    covariances : numpy.ndarray, shape (3, 3, 3)
        Their covariances (m^2), robot frame (known coordinates: zero rows).
    free : tuple of int
        The coordinates that were estimated: ``(0, 1)`` planar, ``(0, 1, 2)`` 3-D.
    centre : numpy.ndarray, shape (3,), optional
        Centre of the receiver array (default the origin): the pole of the curvilinear
        coordinates below.
    second_order : bool
        Add the second-order terms (default); else the first-order ``G Sigma G^T``.

    Notes
    -----
    Each beacon is re-expressed in polar ``(rho, phi)`` (planar) or spherical
    ``(rho, phi, psi)`` coordinates about the array centre, with ``Sigma_q = T Sigma_s T^T``
    (``T = dq/ds``; the Fisher information transforms exactly so at the point). In those
    coordinates a small array's range-only fit is nearly linear (its errors are a range
    error and a bearing error), so the remaining nonlinearity is the frame map
    ``pose = f(q)``. With ``G = df/dq`` and ``H_k = d^2 f_k / dq^2`` (central differences)
    and ``q_hat - q ~ N(0, Sigma_q)``, the second-order expansion
    ``f(q_hat) - f(q) = G e + 1/2 e^T H e`` has

        bias_k = 1/2 tr(H_k Sigma_q),
        MSE_kl = (G Sigma_q G^T)_kl + 1/2 tr(H_k Sigma_q H_l Sigma_q) + bias_k bias_l.

    The second-order terms matter in the robot-only setting: the frame's rotation error
    ``delta`` (~0.1 rad at sigma = 0.1) swings the fix along a circle about beacon A, whose
    radial error ``|a| delta^2 / 2`` exceeds the first-order radial standard deviation (a few
    mm), so a first-order covariance is overconfident in that direction by a large factor.
    """
    beacons = np.asarray(beacons, dtype=float)
    centre = np.zeros(3) if centre is None else np.asarray(centre, dtype=float)
    q0, sigma = _curvilinear_covariance(beacons, covariances, free, centre)
    g, hess = _frame_map_derivatives(q0, beacons, free, centre, second_order)
    cov = g @ sigma @ g.T
    if second_order:
        hs = np.einsum("kij,jl->kil", hess, sigma)
        bias = 0.5 * np.einsum("kii->k", hs)
        cov = cov + 0.5 * np.einsum("kij,lji->kl", hs, hs) + np.outer(bias, bias)
    return 0.5 * (cov + cov.T)


def _curvilinear_covariance(beacons: np.ndarray, covariances: np.ndarray, free: tuple[int, ...], centre: np.ndarray):
    """The beacons in curvilinear coordinates about ``centre``, ``q0`` (3, n_free), and their
    joint covariance ``Sigma_q = T Sigma_s T^T`` (3 n_free, 3 n_free), block diagonal."""
    n_free = len(free)
    q0 = np.zeros((3, n_free))
    sigma = np.zeros((3 * n_free, 3 * n_free))
    for j in range(3):
        q0[j], t = _to_curvilinear(beacons[j], centre, free)
        block = slice(j * n_free, (j + 1) * n_free)
        sigma[block, block] = t @ covariances[j][np.ix_(free, free)] @ t.T
    return q0, sigma


def _frame_map_derivatives(q0: np.ndarray, beacons: np.ndarray, free: tuple[int, ...], centre: np.ndarray,
                           second_order: bool) -> tuple[np.ndarray, np.ndarray]:
    """``G = df/dq`` (4, n) and ``H_k = d^2 f_k / dq^2`` (4, n, n, zero unless ``second_order``)
    of the frame map ``f`` at ``q0`` by central differences: ``JACOBIAN_STEP`` radians for
    angles, times ``max(1, rho)`` metres for ranges; the heading unwrapped about ``f(q0)``."""
    n_free = q0.shape[1]
    n = 3 * n_free
    flat0 = q0.ravel()
    steps = JACOBIAN_STEP * np.where(np.arange(n) % n_free == 0, np.maximum(1.0, np.abs(flat0)), 1.0)
    e = np.diag(steps)
    points = [flat0]
    for i in range(n):
        points += [flat0 + e[i], flat0 - e[i]]
    pairs = [(i, k) for i in range(n) for k in range(i + 1, n)] if second_order else []
    for i, k in pairs:
        points += [flat0 + e[i] + e[k], flat0 + e[i] - e[k], flat0 - e[i] + e[k], flat0 - e[i] - e[k]]
    q = np.asarray(points).reshape(len(points), 3, n_free)
    s = _from_curvilinear(q, beacons, centre, free)
    f = frame_pose(s[:, 0], s[:, 1], s[:, 2])
    f[:, 3] = f[0, 3] + ((f[:, 3] - f[0, 3] + np.pi) % (2.0 * np.pi) - np.pi)  # unwrap about f0
    f0 = f[0]
    g = np.empty((4, n))
    hess = np.zeros((4, n, n))
    for i in range(n):
        plus, minus = f[1 + 2 * i], f[2 + 2 * i]
        g[:, i] = (plus - minus) / (2.0 * steps[i])
        hess[:, i, i] = (plus - 2.0 * f0 + minus) / steps[i] ** 2
    for m, (i, k) in enumerate(pairs):
        pp, pm, mp, mm = f[1 + 2 * n + 4 * m : 5 + 2 * n + 4 * m]
        hess[:, i, k] = hess[:, k, i] = (pp - pm - mp + mm) / (4.0 * steps[i] * steps[k])
    return g, hess


# --- the estimator -----------------------------------------------------------------------------


def start_positions(layout: Layout, ranges: np.ndarray) -> np.ndarray:
    """Initial robocentric positions (3, 3) from the paper's closed form, or a linearized
    multilateration when the paper's method does not support the layout."""
    rows = []
    for d in ranges:
        try:
            s = robocentric_position(layout, d)
        except (ValueError, np.linalg.LinAlgError):
            s = _linear_multilateration(layout.positions, d)
        rows.append(s)
    return np.asarray(rows, dtype=float)


def _linear_multilateration(receivers: np.ndarray, d: np.ndarray) -> np.ndarray:
    """``|s - l_i|^2 = d_i^2`` minus its mean over i is linear in ``s``: least squares.

    ``2 (l_i - l_mean) . s = (|l_i|^2 - mean |l|^2) - (d_i^2 - mean d^2)``; an unresolved z
    (coplanar receivers) is taken from the mean radicand, + sign.
    """
    a = 2.0 * (receivers - receivers.mean(axis=0))
    sq = np.sum(np.square(receivers), axis=1)
    b = (sq - sq.mean()) - (np.square(d) - np.mean(np.square(d)))
    s, _, rank, _ = np.linalg.lstsq(a, b, rcond=None)
    if rank < 3:
        radicand = np.mean(np.square(d) - np.sum(np.square(s[None, :2] - receivers[:, :2]), axis=1))
        s[2] = receivers[:, 2].mean() + np.sqrt(max(radicand, 0.0))
    return s


def estimate(measurement: Measurement, planar: bool = True, heights=None) -> Fix:
    """Global pose and covariance by maximum likelihood, beacons' coordinates unknown.

    Parameters
    ----------
    measurement : Measurement
        Mean readings per receiver of beacons A, B, C (their coordinates are not used).
    planar : bool
        Beacons' heights relative to the robot known (``heights``); else full 3-D with the
        z-sign convention of the module docstring.
    heights : sequence of 3 floats, optional
        Robot-frame heights of A, B, C in metres when ``planar`` (default all 0).

    Returns
    -------
    Fix
        ``position`` (m), ``heading`` (rad) in the beacons' frame, ``covariance`` 4 x 4 over
        ``(x, y, z, heading)``; or a failed Fix with its reason.
    """
    layout = measurement.layout
    shape = layout_shape(layout)
    if planar and not shape.planar_ok:
        return Fix.failed(METHOD, "layout-unsupported", "planar ML needs 3 receivers not collinear in the plane")
    if not planar and shape.spatial_rank < 2:
        return Fix.failed(METHOD, "layout-unsupported", "3-D ML needs 3 receivers that are not collinear")
    if not planar and shape.spatial_rank == 2 and shape.horizontal_plane is None:
        # Every range is the same for a beacon and its mirror image across the receivers' plane;
        # only a horizontal plane has a convention (+z) to pick one by.
        return Fix.failed(
            METHOD, "layout-unsupported", "3-D ML with every receiver in one tilted plane cannot tell a beacon from its mirror image"
        )
    with np.errstate(over="ignore", divide="ignore"):  # huge ranges are refused just below
        ranges = beacon_ranges(METHOD, measurement)
    if isinstance(ranges, Fix):
        return ranges
    d_hat = np.stack([ranges[role] for role in BEACON_ROLES])  # (3, m) metres
    if not np.all(np.isfinite(d_hat)) or np.max(d_hat) > MAX_RANGE_M:
        return Fix.failed(METHOD, "range-overflow")
    counts = np.stack([np.asarray(measurement.observations[role].count, dtype=float) for role in BEACON_ROLES])

    detail = ""
    centre = layout.positions.mean(axis=0)  # the pole of the per-beacon parametrization
    if planar:
        mode, free = "planar", (0, 1)
        h = np.zeros(3) if heights is None else np.asarray(heights, dtype=float).reshape(-1)
        if h.shape != (3,) or not np.all(np.isfinite(h)):
            return Fix.failed(METHOD, "layout-unsupported", "heights must be 3 finite numbers (A, B, C)")
    elif shape.horizontal_plane is not None:
        mode, free, h = "squared", (0, 1, 2), None
        detail = "coplanar receivers: the z-sign of each beacon is ambiguous; took +z (the paper's convention)"
    else:
        mode, free, h = "free", (0, 1, 2), None

    with np.errstate(all="ignore"):
        start = start_positions(layout, d_hat)
        fit = fit_sources(layout.positions, d_hat, counts, measurement.model, mode, start, heights=h, centre=centre)
    if not np.all(fit.converged):
        bad = [role for role, ok in zip(BEACON_ROLES, fit.converged) if not ok]
        return Fix.failed(METHOD, "not-converged", f"no maximum-likelihood fit for beacon(s) {', '.join(bad)}")

    try:
        frame = beacon_frame(*fit.position)
    except DegenerateFrameError as exc:
        return Fix.failed(METHOD, FRAME_REASONS[str(exc)], f"robocentric beacons: {exc}")
    position = frame.to_global(np.zeros(3))
    heading = float(frame.heading_to_global(0.0))
    heading = float((heading + np.pi) % (2.0 * np.pi) - np.pi)
    with np.errstate(all="ignore"):
        covariance = pose_covariance(fit.position, fit.covariance, free, centre)
    if not (np.all(np.isfinite(position)) and np.isfinite(heading)):
        return Fix.failed(METHOD, "range-overflow")
    if not np.all(np.isfinite(covariance)):
        return Fix.failed(METHOD, "not-converged", "the pose covariance is not finite")
    return Fix(method=METHOD, position=position, heading=heading, covariance=covariance, detail=detail)
