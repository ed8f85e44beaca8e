"""Cooperative localization: one agent's position from beacons and neighbours, and the network's
Cramer-Rao bound.

An *anchor* is any transmitter the agent hears whose position is known or estimated: a beacon
(exact, zero covariance) or a neighbour sharing its estimate ``b_a`` with covariance
``Sigma_a`` (global frame, metres). The agent's receivers read the mean of ``K`` packets of
each anchor (:mod:`.measurement`): ``z_aj ~ N(mu(d_aj), sigma_aj^2)``, ``d_aj`` the distance
from receiver ``j`` at ``p + R(h) l_j`` to ``b_a``.

The unknown is the agent's position ``p = (x, y)``; its heading ``h`` is given (from its own
tracker, :mod:`.ekf`) or, when ``None``, only the centre receiver is used, whose distances do
not depend on it. Why not estimate ``h`` too: the tracker that this fix feeds owns the heading
and knows it from odometry and every past reading; the position barely needs it (at 3 beacons,
K = 100, sigma 0.1 the known-beacons bound of :mod:`swarm.core.crlb` on the position is 6.403
mm with the heading estimated jointly, 6.402 mm with it known), and a wrong one barely moves
the fix (the enhanced layout's receivers turn about the centre: 0.1 rad off moved noise-free
fixes by 0.5 mm); with it all five receivers count, five times the centre's information.

An anchor's position error moves every one of its readings: to first order
``z_a = mu_a(p, b_a) + v_a + A_a (b_a_true - b_a)`` with ``A_a = d mu_a / d b_a = -H_a``
(a distance grows as the receiver moves away from the anchor and shrinks as the anchor moves
towards it), so its readings' covariance is the block

    R_a = diag(sigma_aj^2) + H_a Sigma_a H_a^T        (m x m per anchor),

the first-order "effective variance" of each reading on its diagonal and, off it, the
correlation a shared anchor error puts between its readings (folding it into independent
variances would count a neighbour's error as m independent ones: with 5 receivers, neighbours
known to 5-8 cm and ranging to millimetres, the fixes' NEES was 2.5 times its expected 2,
against 1.0 with the blocks). The estimate minimizes

    sum_a (z_a - mu_a(p))^T R_a^-1 (z_a - mu_a(p)) + (p - p0)^T P0^-1 (p - p0)   (prior optional)

by Levenberg-Marquardt (:func:`swarm.core.estimators.least_squares.levenberg_marquardt` on the
whitened residuals). ``R_a`` depends on ``p``: it is held fixed at the start for one solve and
then at that solve's result for a second (one re-weighting), so each solve minimizes one
function (see that module) and the final weights are those at the estimate. The covariance is
the inverse information ``(sum_a H_a^T R_a^-1 H_a + P0^-1)^-1`` at the estimate. The start is a
prior's mean, or the linear least squares of ``|p - b_a|^2 = r_a^2`` in ``(x, y, |p|^2)``
(multilateration) from the ranges the mean readings invert to. Cost: about 4 ms for 3 anchors
of 5 receivers (the batched solver's overhead, for a problem of 2 unknowns).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from swarm.core.estimators.least_squares import INFORMATION_TOLERANCE, STEP_TOLERANCE, levenberg_marquardt
from swarm.core.geometry import Layout
from swarm.core.radio import RadioModel
from swarm.core.tracking.measurement import reading_model, receiver_ranges

#: Why there is no estimate (:attr:`CooperativeFix.reason`).
REASONS = {
    "too-few-anchors": "fewer than 3 anchors with a usable reading (2 with a prior)",
    "collinear-anchors": "the anchors are collinear (within COLLINEAR_RATIO) and no prior picks the side",
    "not-converged": "the least-squares solve did not converge (or started with a receiver on an anchor)",
    "not-localizable": "the readings' information about the position is singular",
    "singular-readings": "a reading's variance is zero (a noise-free model and an exact anchor): no weights",
}

#: Anchors whose spread across their best-fit line is below this fraction of their spread along
#: it count as collinear: the two mirror positions about the line then fit the ranges almost
#: equally, and the multilateration start amplifies the ranges' errors by its inverse.
COLLINEAR_RATIO = 0.01
#: Levenberg-Marquardt iterations per solve before it counts as not converged (3 anchors of 5
#: receivers at sigma 0.1 and 100 packets took 7-30 for both solves together).
MAX_ITERATIONS = 100
#: Information matrices whose smallest eigenvalue is below this fraction of the largest are
#: singular.
SINGULAR_TOLERANCE = 1e-10


@dataclass(frozen=True)
class CooperativeFix:
    """An agent's position ``(x, y)`` (m, global frame) and its covariance (2, 2) (m^2), or the
    ``reason`` (a key of :data:`REASONS`) there is none; ``iterations`` of the solver."""

    position: np.ndarray | None = None
    covariance: np.ndarray | None = None
    reason: str | None = None
    iterations: int = 0

    @property
    def ok(self) -> bool:
        """True when the fix holds a position."""
        return self.reason is None


@dataclass(frozen=True)
class _Anchor:
    """One anchor's usable readings: its position (2,), covariance (2, 2), receiver offsets
    (n, 3), mean readings (n,) and packets (n,)."""

    xy: np.ndarray
    covariance: np.ndarray
    offsets: np.ndarray
    readings: np.ndarray
    packets: np.ndarray


def localize_cooperatively(
    anchors: np.ndarray,
    anchor_covariances: np.ndarray,
    readings_mean: np.ndarray,
    packets: np.ndarray,
    layout: Layout,
    model: RadioModel,
    heading: float | None = None,
    prior_mean: np.ndarray | None = None,
    prior_covariance: np.ndarray | None = None,
) -> CooperativeFix:
    """Estimate an agent's position from the mean readings of its anchors (module docstring).

    Parameters
    ----------
    anchors : numpy.ndarray, shape (M, 2)
        Anchor positions (estimates for neighbours), global frame, metres.
    anchor_covariances : numpy.ndarray, shape (M, 2, 2)
        Their covariances, m^2 (zeros for beacons).
    readings_mean : numpy.ndarray, shape (M, m)
        Mean reading of each anchor's packets per receiver of ``layout`` (model's unit).
    packets : numpy.ndarray, shape (M, m)
        Packets averaged per anchor and receiver; a reading with 0 packets, or that is not
        finite, is not used, nor is an anchor whose position or covariance is not finite.
    layout : Layout
        The agent's receivers.
    model : RadioModel
        The radio model of the readings.
    heading : float or None
        The agent's heading (rad, global frame), taken as known; ``None``: use only the centre
        receiver, which must then sit on the robot's axis (``ValueError`` otherwise).
    prior_mean, prior_covariance : numpy.ndarray, shapes (2,) and (2, 2), optional
        A Gaussian prior on the position (e.g. the agent's tracker); with it 2 anchors do.

    Returns
    -------
    CooperativeFix
    """
    if (prior_mean is None) != (prior_covariance is None):
        raise ValueError("a prior needs both its mean and its covariance")
    used = _usable_anchors(anchors, anchor_covariances, readings_mean, packets, layout, heading)
    has_prior = prior_mean is not None
    if len(used) < (2 if has_prior else 3):
        return CooperativeFix(reason="too-few-anchors")
    if not has_prior and _collinear(np.array([a.xy for a in used])):
        return CooperativeFix(reason="collinear-anchors")
    heading = 0.0 if heading is None else float(heading)
    prior = None
    if has_prior:
        prior_root = np.linalg.inv(np.linalg.cholesky(np.asarray(prior_covariance, dtype=float)))
        prior = (np.asarray(prior_mean, dtype=float), prior_root)
    point = prior[0] if prior is not None else _multilateration(used, model)
    iterations = 0
    for _ in range(2):  # weights at the start, then at the first solve's result
        try:
            solution = _solve(used, model, heading, prior, point)
        except np.linalg.LinAlgError:  # some R_a is not positive definite
            return CooperativeFix(reason="singular-readings", iterations=iterations)
        if solution is None or not solution.converged[0]:
            return CooperativeFix(reason="not-converged", iterations=iterations)
        iterations += solution.iterations
        point = solution.params[0]
    information = _information(used, model, heading, point)
    if prior is not None:
        information = information + prior[1].T @ prior[1]
    eig = np.linalg.eigvalsh(information)
    if not eig[0] > SINGULAR_TOLERANCE * eig[-1]:
        return CooperativeFix(reason="not-localizable", iterations=iterations)
    covariance = np.linalg.inv(information)
    return CooperativeFix(point, 0.5 * (covariance + covariance.T), None, iterations)


def _usable_anchors(anchors, covariances, readings_mean, packets, layout: Layout, heading) -> list[_Anchor]:
    """The anchors with at least one usable reading, each with only its usable readings."""
    anchors = np.asarray(anchors, dtype=float).reshape(-1, 2)
    covariances = np.asarray(covariances, dtype=float).reshape(-1, 2, 2)
    readings_mean = np.asarray(readings_mean, dtype=float).reshape(len(anchors), layout.size)
    packets = np.asarray(packets).reshape(len(anchors), layout.size)
    receivers = np.arange(layout.size)
    if heading is None:
        centre = layout.centre_index
        if np.any(layout.positions[centre, :2] != 0.0):
            raise ValueError("without a heading the layout needs a receiver on the robot's axis")
        receivers = receivers[[centre]]
    used = []
    for a in range(len(anchors)):
        if not (np.all(np.isfinite(anchors[a])) and np.all(np.isfinite(covariances[a]))):
            continue
        ok = receivers[(packets[a, receivers] > 0) & np.isfinite(readings_mean[a, receivers])]
        if len(ok):
            used.append(_Anchor(anchors[a], covariances[a], layout.positions[ok], readings_mean[a, ok], packets[a, ok]))
    return used


def _collinear(points: np.ndarray) -> bool:
    """True when the points' spread across their best-fit line is below :data:`COLLINEAR_RATIO`
    of their spread along it (singular values of the centred coordinates)."""
    spread = np.linalg.svd(points - points.mean(axis=0), compute_uv=False)
    return bool(spread[-1] <= COLLINEAR_RATIO * spread[0])


def _multilateration(used: Sequence[_Anchor], model: RadioModel) -> np.ndarray:
    """Start: least squares of ``-2 b_a . p + |p|^2 = r_a^2 - |b_a|^2`` in ``(x, y, |p|^2)``,
    ``r_a`` the mean of the ranges the anchor's valid readings invert to (receivers about the
    centre: their mean range is about the centre's); the anchors' centroid when fewer than 3
    anchors have a valid reading."""
    rows, rhs = [], []
    for anchor in used:
        valid = model.valid_reading(anchor.readings)
        if np.any(valid):
            r = float(np.mean(model.range_from_reading(anchor.readings[valid])))
            rows.append([-2.0 * anchor.xy[0], -2.0 * anchor.xy[1], 1.0])
            rhs.append(r * r - float(anchor.xy @ anchor.xy))
    if len(rows) < 3:
        return np.mean([a.xy for a in used], axis=0)
    solution = np.linalg.lstsq(np.array(rows), np.array(rhs), rcond=None)[0]
    return solution[:2] if np.all(np.isfinite(solution)) else np.mean([a.xy for a in used], axis=0)


def _anchor_terms(anchor: _Anchor, model: RadioModel, heading: float, point: np.ndarray):
    """At ``point``: the anchor's predicted readings (n,), their Jacobian wrt ``p`` (n, 2) and
    their covariance ``R_a`` (n, n) (module docstring); None when a receiver is on it."""
    distance, gradient = receiver_ranges((point[0], point[1], heading), anchor.offsets, anchor.xy)
    if not np.all(distance > 0.0):
        return None
    mu, slope, variance = reading_model(model, distance, anchor.packets)
    h = slope[:, None] * gradient[:, :2]
    return mu, h, np.diag(variance) + h @ anchor.covariance @ h.T


def _solve(used: Sequence[_Anchor], model: RadioModel, heading: float, prior, point: np.ndarray):
    """One Levenberg-Marquardt solve with every ``R_a`` fixed at ``point``, on the residuals
    whitened by ``L_a^-1`` (``R_a = L_a L_a^T``)."""
    whiteners = []
    for anchor in used:
        terms = _anchor_terms(anchor, model, heading, point)
        if terms is None:
            return None  # a receiver on an anchor: no weight to start from
        whiteners.append(np.linalg.inv(np.linalg.cholesky(terms[2])))
    observed = np.concatenate([w @ a.readings for w, a in zip(whiteners, used)]
                              + ([prior[1] @ prior[0]] if prior is not None else []))

    def predict(theta: np.ndarray):
        f, jac = [], []
        for w, anchor in zip(whiteners, used):
            terms = _anchor_terms(anchor, model, heading, theta[0])
            if terms is None:
                return np.zeros((1, len(observed))), np.zeros((1, len(observed), 2)), np.zeros(1, dtype=bool)
            f.append(w @ terms[0])
            jac.append(w @ terms[1])
        if prior is not None:
            f.append(prior[1] @ theta[0])
            jac.append(prior[1])
        return np.concatenate(f)[None], np.concatenate(jac)[None], np.ones(1, dtype=bool)

    return levenberg_marquardt(
        predict, observed[None], np.ones((1, len(observed))), np.asarray(point, dtype=float)[None],
        max_iterations=MAX_ITERATIONS, step_tolerance=STEP_TOLERANCE, information_tolerance=INFORMATION_TOLERANCE,
    )


def _information(used: Sequence[_Anchor], model: RadioModel, heading: float, point: np.ndarray) -> np.ndarray:
    """``sum_a H_a^T R_a^-1 H_a`` at ``point`` (2, 2)."""
    information = np.zeros((2, 2))
    for anchor in used:
        _, h, r = _anchor_terms(anchor, model, heading, point)
        information += h.T @ np.linalg.solve(r, h)
    return information


def network_information(
    agent_positions: np.ndarray,
    beacon_positions: np.ndarray,
    links: Sequence[tuple[int, int, int]],
    model: RadioModel,
    layout: Layout | None = None,
    headings: np.ndarray | None = None,
) -> np.ndarray:
    """Fisher information (2N, 2N) of every mean reading in the network about all agents'
    positions ``(x_0, y_0, x_1, y_1, ...)``, the beacons' coordinates known.

    Parameters
    ----------
    agent_positions : numpy.ndarray, shape (N, 2)
        True agent positions, global frame, metres.
    beacon_positions : numpy.ndarray, shape (B, 2)
        Known beacon positions, metres.
    links : sequence of (i, j, packets)
        Agent ``i`` averaged ``packets`` packets of node ``j`` at each of its receivers; ``j <
        N`` is agent ``j``, ``j >= N`` beacon ``j - N``. Listing ``(i, j)`` and ``(j, i)`` counts
        both directions' packets.
    model : RadioModel
        The radio model (its :meth:`range_information`).
    layout : Layout or None
        The agents' receivers; ``None``: one receiver at each agent's centre.
    headings : numpy.ndarray, shape (N,), optional
        The agents' headings (rad), known; required with a layout.

    Returns
    -------
    numpy.ndarray, shape (2N, 2N)
        ``J = sum_links sum_j I_d(d, K) g g^T`` where ``g`` is the gradient of the distance
        over all agents' coordinates: ``u`` (the unit vector from the transmitter to the
        receiver, horizontal part) at the receiving agent, ``-u`` at a transmitting agent.
    """
    agents = np.asarray(agent_positions, dtype=float).reshape(-1, 2)
    beacons = np.asarray(beacon_positions, dtype=float).reshape(-1, 2)
    n = len(agents)
    if layout is None:
        offsets, headings = np.zeros((1, 3)), np.zeros(n)
    elif headings is None:
        raise ValueError("a layout's receivers depend on the agents' headings: give them")
    else:
        offsets, headings = layout.positions, np.asarray(headings, dtype=float).reshape(n)
    information = np.zeros((2 * n, 2 * n))
    for i, j, count in links:
        if not (0 <= i < n and 0 <= j < n + len(beacons) and i != j):
            raise ValueError(f"link ({i}, {j}) does not join an agent to another node "
                             f"of {n} agents and {len(beacons)} beacons")
        if count <= 0:
            continue
        node = agents[j] if j < n else beacons[j - n]
        distance, gradient = receiver_ranges((agents[i, 0], agents[i, 1], headings[i]), offsets, node)
        u = gradient[:, :2]
        block = (u * model.range_information(distance, count)[:, None]).T @ u
        information[2 * i:2 * i + 2, 2 * i:2 * i + 2] += block
        if j < n:  # the transmitter's position is unknown too: it is informed as much
            information[2 * j:2 * j + 2, 2 * j:2 * j + 2] += block
            information[2 * i:2 * i + 2, 2 * j:2 * j + 2] -= block
            information[2 * j:2 * j + 2, 2 * i:2 * i + 2] -= block
    return information


def network_crlb(
    agent_positions: np.ndarray,
    beacon_positions: np.ndarray,
    links: Sequence[tuple[int, int, int]],
    model: RadioModel,
    layout: Layout | None = None,
    headings: np.ndarray | None = None,
) -> np.ndarray:
    """Per-agent position bound of the whole network (:func:`network_information`'s
    parameters): ``sqrt(trace)`` of agent ``i``'s 2 x 2 block of ``J^-1``, metres (N,).

    ``J`` may be singular (an agent out of reach, a group measuring only itself): an agent's
    position is then bounded iff both its coordinates are estimable, i.e. orthogonal to the
    null space of ``J`` (eigenvalues below :data:`SINGULAR_TOLERANCE` of the largest); its block
    is that of the pseudo-inverse, the CRLB of estimable functions. Other agents get ``inf``.
    """
    information = network_information(agent_positions, beacon_positions, links, model, layout, headings)
    eig, vectors = np.linalg.eigh(information)
    top = eig[-1] if len(eig) else 0.0
    if not top > 0.0:
        return np.full(len(information) // 2, np.inf)
    regular = eig > SINGULAR_TOLERANCE * top
    null = vectors[:, ~regular]
    covariance = (vectors[:, regular] / eig[regular]) @ vectors[:, regular].T
    out = np.sqrt(np.diagonal(covariance).reshape(-1, 2).sum(axis=1))
    # An agent's coordinates are estimable when the null space has (numerically) no part in them.
    unbounded = np.linalg.norm(null.reshape(len(out), 2 * null.shape[1]), axis=1) > 1e-6
    out[unbounded] = np.inf
    return out
