"""Robot geometry: receiver layouts, planar poses and the beacons' global frame.

Conventions: the robot frame is right-handed with x forward, y left and
z up, its origin at the robot centre, where the transceiver (receiver ``C``) sits. A pose is
``(x, y, z, heading)`` in metres and radians; robots only turn about the vertical axis.

The seed paper has two sign slips that these conventions correct: its ``d_f^2`` carries
``+2rx`` for a sensor at ``+r`` (it must be ``-2rx``), and its table swaps L and R in the
"enhanced" column. Here L is always at ``+y`` and R at ``-y``.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

#: Default robot radius of the paper's robots, in metres.
PAPER_RADIUS_M = 0.20


@dataclass(frozen=True)
class Layout:
    """Receiver positions on a robot, in the robot frame.

    Parameters
    ----------
    names : tuple of str
        One name per receiver. ``"C"`` names the centre transceiver, which must sit at the
        origin; ``"F"``, ``"L"``, ``"B"`` and ``"R"`` name the paper's perimeter receivers.
    positions : numpy.ndarray, shape (n, 3)
        Receiver coordinates in metres, robot frame.
    """

    names: tuple[str, ...]
    positions: np.ndarray = field(repr=False)

    def __post_init__(self) -> None:
        positions = np.array(self.positions, dtype=float, copy=True).reshape(-1, 3)
        positions.setflags(write=False)
        object.__setattr__(self, "positions", positions)
        if len(self.names) != len(positions):
            raise ValueError(f"layout has {len(self.names)} names for {len(positions)} receivers")
        if len(set(self.names)) != len(self.names):
            raise ValueError(f"layout receiver names repeat: {self.names}")
        if not np.all(np.isfinite(positions)):
            raise ValueError("layout receiver positions must be finite")

    @property
    def size(self) -> int:
        """Number of receivers."""
        return len(self.names)

    def index(self, name: str) -> int:
        """Index of the receiver called ``name``."""
        return self.names.index(name)

    @property
    def centre_index(self) -> int:
        """Index of the receiver at the robot's centre (the transceiver), or of the one nearest
        to it when none is exactly there: the receiver whose ranges are the robot's own."""
        at_origin = np.flatnonzero(np.all(self.positions == 0.0, axis=1))
        return int(at_origin[0]) if len(at_origin) else int(np.argmin(np.linalg.norm(self.positions, axis=1)))

    @property
    def coplanar(self) -> bool:
        """True when every receiver lies in the robot's z = 0 plane (sign of z undetermined)."""
        return bool(np.all(self.positions[:, 2] == 0.0))

    def __eq__(self, other: object) -> bool:
        return (
            isinstance(other, Layout)
            and self.names == other.names
            and np.array_equal(self.positions, other.positions)
        )

    def __hash__(self) -> int:
        return hash((self.names, self.positions.tobytes()))


def basic_layout(radius: float = PAPER_RADIUS_M) -> Layout:
    """The paper's basic layout: centre C, front F, left L, right R."""
    r = float(radius)
    return Layout(("C", "F", "L", "R"), [(0, 0, 0), (r, 0, 0), (0, r, 0), (0, -r, 0)])


def enhanced_layout(radius: float = PAPER_RADIUS_M) -> Layout:
    """The paper's enhanced layout: centre C and four perimeter receivers F, L, B, R."""
    r = float(radius)
    return Layout(
        ("C", "F", "L", "B", "R"),
        [(0, 0, 0), (r, 0, 0), (0, r, 0), (-r, 0, 0), (0, -r, 0)],
    )


def rotation_z(heading: float | np.ndarray) -> np.ndarray:
    """Rotation matrix about +z by ``heading`` radians (robot frame -> world frame).

    Returns an array of shape ``(..., 3, 3)`` for an array of headings.
    """
    c, s = np.cos(heading), np.sin(heading)
    zeros, ones = np.zeros_like(c), np.ones_like(c)
    return np.stack(
        [np.stack([c, -s, zeros], -1), np.stack([s, c, zeros], -1), np.stack([zeros, zeros, ones], -1)],
        -2,
    )


def receiver_positions(poses: np.ndarray, layout: Layout) -> np.ndarray:
    """World coordinates of each robot's receivers.

    Parameters
    ----------
    poses : numpy.ndarray, shape (n, 4)
        ``(x, y, z, heading)`` per robot, metres and radians.
    layout : Layout
        The receiver layout shared by these robots.

    Returns
    -------
    numpy.ndarray, shape (n, m, 3)
        ``p_i + R(heading_i) l_j`` for robot i and receiver j.
    """
    poses = np.asarray(poses, dtype=float).reshape(-1, 4)
    rot = rotation_z(poses[:, 3])
    return poses[:, None, :3] + np.einsum("nij,mj->nmi", rot, layout.positions)


def pairwise_distances(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Euclidean distance from every point of ``a`` to every point of ``b``.

    Parameters
    ----------
    a : numpy.ndarray, shape (n, 3)
    b : numpy.ndarray, shape (k, 3)
        Points, metres.

    Returns
    -------
    numpy.ndarray, shape (n, k)
        ``d[i, j] = sqrt((a_ix - b_jx)^2 + (a_iy - b_jy)^2 + (a_iz - b_jz)^2)``, metres: the
        same float operations in the same order as ``np.linalg.norm(a[:, None] - b[None],
        axis=-1)``, so bit-identical to it, but on contiguous (n, k) planes instead of a
        trailing axis of 3 (3-6x faster, the medium's largest per-tick array).
    """
    dx = a[:, 0, None] - b[None, :, 0]
    dy = a[:, 1, None] - b[None, :, 1]
    dz = a[:, 2, None] - b[None, :, 2]
    return np.sqrt(dx * dx + dy * dy + dz * dz)


def paired_distances(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Euclidean distance from each point of ``a`` to the point of ``b`` in the same row.

    Parameters
    ----------
    a, b : numpy.ndarray, shape (n, 3)
        Points, metres.

    Returns
    -------
    numpy.ndarray, shape (n,)
        ``d[i] = sqrt((a_ix - b_ix)^2 + (a_iy - b_iy)^2 + (a_iz - b_iz)^2)``, metres, summed in
        that order: bit-identical to the matching entry of :func:`pairwise_distances`.
    """
    d = a - b
    d *= d
    return np.sqrt(d[:, 0] + d[:, 1] + d[:, 2])


def wrap_angle(angle: float | np.ndarray) -> float | np.ndarray:
    """Wrap an angle to [-pi, pi)."""
    return (np.asarray(angle) + np.pi) % (2 * np.pi) - np.pi


@dataclass(frozen=True)
class Frame:
    """The global frame fixed by beacons A, B and C, expressed in some parent frame.

    ``rotation`` has the global unit axes as rows, so ``global = rotation @ (p - origin)``.
    """

    origin: np.ndarray
    rotation: np.ndarray

    def to_global(self, points: np.ndarray) -> np.ndarray:
        """Express parent-frame points (..., 3) in the global frame."""
        return (np.asarray(points, dtype=float) - self.origin) @ self.rotation.T

    def heading_to_global(self, heading: float | np.ndarray) -> np.ndarray:
        """Global heading of a parent-frame direction at azimuth ``heading`` (planar robots)."""
        heading = np.asarray(heading, dtype=float)
        forward = np.stack([np.cos(heading), np.sin(heading), np.zeros_like(heading)], -1)
        g = forward @ self.rotation.T
        return np.arctan2(g[..., 1], g[..., 0])


class DegenerateFrameError(ValueError):
    """Beacons coincide or are collinear, so they define no frame."""


#: Relative tolerance below which |AB x AC| counts as zero (collinear beacons).
COLLINEAR_TOLERANCE = 1e-9


def beacon_frame(a: np.ndarray, b: np.ndarray, c: np.ndarray) -> Frame:
    """Build the global frame from beacon positions in any parent frame.

    With ``u = b - a`` and ``v = c - a``::

        z_hat = unit(u x v),  y_hat = unit(z_hat x u),  x_hat = y_hat x z_hat

    so A is the origin, B lies on +x and C in the xy-plane on the +y side. ``u`` and ``v`` are
    scaled by a power of two before the products (which is exact), so beacons at any finite
    scale give a finite frame instead of overflowing to NaN.

    Raises
    ------
    DegenerateFrameError
        ``"non-finite beacons"`` when a coordinate is NaN or infinite, ``"coincident beacons"``
        when two beacons coincide, ``"collinear beacons"`` when all three are collinear
        (|u x v| <= tol |u||v|).
    """
    a, b, c = (np.asarray(p, dtype=float).reshape(3) for p in (a, b, c))
    if not (np.all(np.isfinite(a)) and np.all(np.isfinite(b)) and np.all(np.isfinite(c))):
        raise DegenerateFrameError("non-finite beacons")
    u, v, w = b - a, c - a, c - b
    if not (np.all(np.isfinite(u)) and np.all(np.isfinite(v))):
        raise DegenerateFrameError("non-finite beacons")  # differences overflowed
    if not (np.any(u) and np.any(v) and np.any(w)):
        raise DegenerateFrameError("coincident beacons")
    # Scale by 2**-e (exact) so that norms and cross products cannot overflow or underflow.
    exponent = np.frexp(max(np.max(np.abs(u)), np.max(np.abs(v))))[1]
    u, v = np.ldexp(u, -exponent), np.ldexp(v, -exponent)
    nu, nv = np.linalg.norm(u), np.linalg.norm(v)
    n = np.cross(u, v)
    nn = np.linalg.norm(n)
    if nn <= COLLINEAR_TOLERANCE * nu * nv:
        raise DegenerateFrameError("collinear beacons")
    z_hat = n / nn
    y_hat = np.cross(z_hat, u)
    y_hat /= np.linalg.norm(y_hat)
    x_hat = np.cross(y_hat, z_hat)
    return Frame(origin=a, rotation=np.stack([x_hat, y_hat, z_hat]))
