"""The seed paper's estimator: closed-form trilateration per receiver group, then the frame.

For the centre receiver C at the origin and a perimeter receiver at ``l``, the ranges satisfy
``d_l^2 = |s - l|^2 = d_C^2 - 2 l.s + |l|^2``, hence ``l . s = (d_C^2 - d_l^2 + |l|^2) / 2``.
A group is two perimeter receivers not collinear with C; its 2 x 2 system gives ``(x, y)`` of
the source ``s``. For the paper's receivers at ``r`` along the robot's axes (F ahead, L left, B behind, R right)
these are::

    F (r,0,0):  x =  (d_C^2 - d_F^2 + r^2) / (2r)      B (-r,0,0): x = -(d_C^2 - d_B^2 + r^2) / (2r)
    L (0,r,0):  y =  (d_C^2 - d_L^2 + r^2) / (2r)      R (0,-r,0): y = -(d_C^2 - d_R^2 + r^2) / (2r)

and ``z = +sqrt(d_C^2 - x^2 - y^2)`` (radicand clamped at 0, and taken as 0 within rounding
error of it: that error grows like ``eps d_C^3 / r``, since ``x`` carries ``eps d_C^2 / r``).
The groups are consecutive
perimeter receivers in azimuth order: (F,L), (L,B), (B,R), (R,F) for the enhanced layout and
(F,L), (R,F) for the basic one; their estimates of ``(x, y, z)`` are averaged.

With coplanar receivers the sign of z is undetermined and the paper takes +: a beacon *below*
the receiver plane is mirrored above it and the fix is wrong. A layout with a receiver off the
plane has no ambiguity; for it the linear system over all perimeter receivers is solved for
``(x, y, z)`` at once (least squares), a generalization the paper does not cover.

The robot's global pose then follows from the beacons' robocentric positions ``a, b, c`` by
:func:`swarm.core.geometry.beacon_frame`: position ``R (0 - a)``, heading of ``R e_x``.
"""

from __future__ import annotations

from functools import lru_cache

import numpy as np

from swarm.core.geometry import DegenerateFrameError, Layout, beacon_frame
from swarm.core.estimators.base import BEACON_ROLES, Fix, Measurement, beacon_ranges

METHOD = "paper"
#: The z radicand counts as zero below ``RADICAND_TOLERANCE * d_C^2 * (1 + d_C / r)`` (its
#: rounding error scales like that; ``r`` the smallest perimeter receiver radius).
RADICAND_TOLERANCE = 1e-13
#: DegenerateFrameError messages of :func:`swarm.core.geometry.beacon_frame` -> Fix reasons.
FRAME_REASONS = {
    "coincident beacons": "coincident-beacons",
    "collinear beacons": "collinear-beacons",
    "non-finite beacons": "range-overflow",
}


@lru_cache(maxsize=32)
def receiver_groups(layout: Layout) -> tuple[int, tuple[tuple[int, int], ...]]:
    """Index of the centre receiver and the paper's groups of perimeter receiver indices.

    Raises
    ------
    ValueError
        When the layout has no receiver at the origin or no usable group.
    """
    at_origin = np.flatnonzero(np.all(layout.positions == 0.0, axis=1))
    if len(at_origin) != 1:
        raise ValueError("the paper's method needs exactly one receiver at the robot centre")
    centre = int(at_origin[0])
    perimeter = [i for i in range(layout.size) if i != centre]
    if not layout.coplanar:
        # One least-squares group over all of them: it needs them to span space, or the
        # minimum-norm answer silently drops the missing direction.
        if np.linalg.matrix_rank(layout.positions[perimeter]) < 3:
            raise ValueError("receivers off the z = 0 plane must, with the others, span all three directions")
        return centre, (tuple(perimeter),)
    azimuth = {i: np.arctan2(layout.positions[i, 1], layout.positions[i, 0]) for i in perimeter}
    ring = sorted(perimeter, key=azimuth.__getitem__)
    groups = []
    for i, j in zip(ring, ring[1:] + ring[:1]):
        li, lj = layout.positions[i, :2], layout.positions[j, :2]
        if i != j and abs(li[0] * lj[1] - li[1] * lj[0]) > 1e-9 * np.dot(li, li) ** 0.5 * np.dot(lj, lj) ** 0.5:
            groups.append((i, j))
    if not groups:
        raise ValueError("no two perimeter receivers are non-collinear with the centre")
    return centre, tuple(groups)


def robocentric_position(layout: Layout, ranges: np.ndarray) -> np.ndarray:
    """Source position in the robot frame from one range per receiver (metres)."""
    centre, groups = receiver_groups(layout)
    d2 = np.square(ranges)
    rhs_all = 0.5 * (d2[centre] - d2 + np.sum(np.square(layout.positions), axis=1))
    if not layout.coplanar:
        (members,) = groups
        idx = list(members)
        solution, *_ = np.linalg.lstsq(layout.positions[idx], rhs_all[idx], rcond=None)
        return solution
    radius = min(np.linalg.norm(layout.positions[k, :2]) for group in groups for k in group)
    zero_below = RADICAND_TOLERANCE * d2[centre] * (1.0 + ranges[centre] / radius)
    estimates = []
    for i, j in groups:
        xy = np.linalg.solve(layout.positions[[i, j], :2], rhs_all[[i, j]])
        radicand = d2[centre] - xy @ xy
        # A radicand within rounding error of zero is zero: else an in-plane beacon's z would be
        # sqrt(rounding noise), ~1e-7 d, and tilt the frame by as much.
        z = np.sqrt(radicand) if radicand > zero_below else 0.0
        estimates.append((xy[0], xy[1], z))
    return np.mean(estimates, axis=0)


def estimate(measurement: Measurement, planar: bool = False) -> Fix:
    """Global pose by the paper's method (no covariance: the paper gives none).

    ``planar`` is accepted for a uniform estimator signature and has no effect: the paper's
    method always takes z from the clamped square root.
    """
    try:
        receiver_groups(measurement.layout)
    except ValueError as exc:
        return Fix.failed(METHOD, "layout-unsupported", str(exc))
    ranges = beacon_ranges(METHOD, measurement)
    if isinstance(ranges, Fix):
        return ranges
    a, b, c = (robocentric_position(measurement.layout, ranges[role]) for role in BEACON_ROLES)
    try:
        frame = beacon_frame(a, b, c)
    except DegenerateFrameError as exc:
        return Fix.failed(METHOD, FRAME_REASONS[str(exc)], f"robocentric beacons: {exc}")
    position = frame.to_global(np.zeros(3))
    heading = float(frame.heading_to_global(0.0))
    if not (np.all(np.isfinite(position)) and np.isfinite(heading)):
        return Fix.failed(METHOD, "range-overflow")
    return Fix(method=METHOD, position=position, heading=heading)
