"""Shared builders for the unit tests: noiseless readings from geometry, hypothesis strategies."""

from __future__ import annotations

import numpy as np
from hypothesis import assume
from hypothesis import strategies as st

from swarm.core.estimators import BeaconObservation, Measurement
from swarm.core.geometry import Layout, beacon_frame, receiver_positions, wrap_angle
from swarm.core.radio import LogDistanceModel, WebotsModel

ROLES = ("A", "B", "C")
#: The paper's distance-experiment triangle (side 4 m) and a robot pose inside it.
TRIANGLE = np.array([[0.0, 0.0, 0.0], [4.0, 0.0, 0.0], [2.0, 2.0 * np.sqrt(3.0), 0.0]])
POSE = np.array([1.2, 0.9, 0.0, 0.7])


def true_distances(layout: Layout, pose, beacons) -> np.ndarray:
    """Distance (m, 3) from each receiver of a robot at ``pose`` to each beacon (world frame)."""
    q = receiver_positions(np.asarray(pose, dtype=float), layout)[0]
    return np.linalg.norm(q[:, None, :] - np.asarray(beacons, dtype=float)[None, :, :], axis=-1)


def noiseless_readings(layout: Layout, pose, beacons, model=None) -> np.ndarray:
    """Mean readings (m, 3) a noise-free radio would give: ``S = P / d^2`` (or dBm)."""
    model = WebotsModel() if model is None else model
    d = true_distances(layout, pose, beacons)
    if isinstance(model, LogDistanceModel):
        return model.p0_dbm - 10.0 * model.exponent * np.log10(d / model.d0_m)
    return model.power / np.square(d)


def measurement_from(
    layout: Layout,
    readings: np.ndarray,
    model=None,
    packets: int = 100,
    coordinates=None,
    min_packets: int = 1,
) -> Measurement:
    """A Measurement with ``readings[:, j]`` as beacon j's mean, ``packets`` packets each."""
    model = WebotsModel() if model is None else model
    observations = {
        role: BeaconObservation(
            mean=np.array(readings[:, j], dtype=float),
            count=np.full(layout.size, packets),
            coordinates=None if coordinates is None else np.array(coordinates[j], dtype=float),
        )
        for j, role in enumerate(ROLES)
    }
    return Measurement(layout=layout, model=model, observations=observations, min_packets=min_packets)


def true_global_pose(pose, beacons) -> tuple[np.ndarray, float]:
    """The robot's global position and heading in the frame of ``beacons`` (A, B, C)."""
    frame = beacon_frame(*np.asarray(beacons, dtype=float))
    return frame.to_global(np.asarray(pose[:3], dtype=float)), float(frame.heading_to_global(pose[3]))


def heading_error(a: float, b: float) -> float:
    """|a - b| wrapped to [0, pi]."""
    return abs(float(wrap_angle(a - b)))


def min_angle_deg(a, b, c) -> float:
    """Smallest interior angle of triangle abc, degrees."""
    pts = [np.asarray(p, dtype=float) for p in (a, b, c)]
    angles = []
    for i in range(3):
        p, q, r = pts[i], pts[(i + 1) % 3], pts[(i + 2) % 3]
        u, v = q - p, r - p
        cos = np.dot(u, v) / (np.linalg.norm(u) * np.linalg.norm(v))
        angles.append(np.degrees(np.arccos(np.clip(cos, -1, 1))))
    return min(angles)


def coord(lo: float, hi: float):
    return st.floats(lo, hi, allow_nan=False, allow_infinity=False)


headings = coord(-np.pi, np.pi)


@st.composite
def scenes(draw, above: bool = True, span: float = 6.0, min_side: float = 1.5, min_angle: float = 15.0):
    """A robot pose and three well-conditioned beacons in or above its plane (world frame).

    Each beacon is either exactly in the robot's plane or 1 cm .. 2 m above it (``above``);
    beacons stand at least ``min_side`` apart, the triangle's smallest angle is at least
    ``min_angle`` degrees, every beacon is at least 0.5 m from the robot centre, and the
    beacons' plane is tilted by at most 45 degrees.
    """
    robot_z = draw(st.one_of(st.just(0.0), coord(-1.0, 1.0)))
    pose = np.array([draw(coord(-span, span)), draw(coord(-span, span)), robot_z, draw(headings)])
    beacons = []
    for _ in range(3):
        lift = draw(st.one_of(st.just(0.0), coord(0.01, 2.0))) if above else 0.0
        beacons.append([draw(coord(-span, span)), draw(coord(-span, span)), robot_z + lift])
    beacons = np.array(beacons)
    sides = [np.linalg.norm(beacons[i] - beacons[(i + 1) % 3]) for i in range(3)]
    assume(min(sides) >= min_side)
    assume(min_angle_deg(*beacons) >= min_angle)
    assume(np.min(np.linalg.norm(beacons[:, :2] - pose[:2], axis=1)) >= 0.5)
    # The beacons' plane tilted by at most 45 degrees: the heading (azimuth of the robot's
    # horizontal forward axis in that plane's frame) stays well defined.
    normal = np.cross(beacons[1] - beacons[0], beacons[2] - beacons[0])
    assume(abs(normal[2]) >= np.sqrt(0.5) * np.linalg.norm(normal))
    return pose, beacons
