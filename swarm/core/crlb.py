"""Cramer-Rao lower bounds on a robot's global pose, per information setting.

The data are the per-receiver *mean* readings of ``K`` packets from each beacon: the bound
applies to estimators that see only averaged readings (all of this project's estimators, and
the paper's). Why averaged: that is what the paper's protocol keeps. The raw packets hold a
little more: under the Webots model the packet-to-packet spread also scales with ``S``, so the
sample variance carries information about the distance. Per range the averaged information is
``(2/d)^2 (K/sigma^2 + 2)`` and the raw-packet information ``(2/d)^2 K (1/sigma^2 + 2)``; at
``sigma = 0.1`` the raw bound is lower by about 1 %. ``data="packets"`` gives that bound. Under
the log-distance model the mean of dBm readings is sufficient and both bounds coincide.

Settings (``setting=``):

- ``"robot-only"`` (the paper's): the robot alone measures the beacons and does not know their
  global coordinates. The unknowns are the beacons' robocentric positions; the global pose is a
  function ``g`` of them (:func:`swarm.core.geometry.beacon_frame`), so
  ``CRLB(g) = G I^-1 G^T`` with ``G`` the Jacobian of ``g``.
- ``"known-beacons"``: the beacons' global coordinates are known (surveyed); the unknowns are
  the robot's global position and heading directly. The heading turns the receivers about the
  global z axis, which is the world's vertical only when the beacons stand in a horizontal
  plane, as the survey makes them (and as :mod:`swarm.core.estimators.surveyed` assumes); for tilted
  beacons this bound is of a slightly different geometry (cm in the ranges at 2 m of tilt).

With ``planar=True`` every height is known (ground robots and beacons in one plane): the unknowns
are the horizontal coordinates, which is also what makes a coplanar layout's bound finite.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Literal

import numpy as np

from swarm.core.geometry import Layout, beacon_frame, receiver_positions, rotation_z, wrap_angle
from swarm.core.radio import LogDistanceModel, RadioModel, WebotsModel

Setting = Literal["robot-only", "known-beacons"]


@dataclass(frozen=True)
class Bound:
    """A Cramer-Rao bound: covariance over ``(x, y[, z], heading)`` in the global frame."""

    covariance: np.ndarray
    setting: str

    @property
    def position_rms_m(self) -> float:
        """sqrt(trace) of the position block: the bound on the position RMSE, metres."""
        n = self.covariance.shape[0] - 1
        return float(np.sqrt(np.trace(self.covariance[:n, :n])))

    @property
    def heading_rms_rad(self) -> float:
        """Bound on the heading RMSE, radians."""
        return float(np.sqrt(self.covariance[-1, -1]))


def _range_information(model: RadioModel, distance: np.ndarray, packets: int, data: str) -> np.ndarray:
    if data == "packets" and isinstance(model, WebotsModel):
        return (4.0 / np.square(distance)) * packets * (1.0 / model.sigma**2 + 2.0)
    if data not in ("averaged", "packets"):
        raise ValueError(f"data must be 'averaged' or 'packets', not {data!r}")
    return model.range_information(distance, packets)


def _jacobian(f, x: np.ndarray, step: float = 1e-6) -> np.ndarray:
    """Central-difference Jacobian of ``f`` at ``x``."""
    cols = []
    for k in range(len(x)):
        e = np.zeros_like(x)
        e[k] = step
        cols.append((np.ravel(f(x + e)) - np.ravel(f(x - e))) / (2 * step))
    return np.stack(cols, axis=1)


def crlb(
    beacons: np.ndarray,
    pose: np.ndarray,
    layout: Layout,
    model: RadioModel,
    packets: int,
    setting: Setting = "robot-only",
    planar: bool = True,
    data: str = "averaged",
) -> Bound:
    """Cramer-Rao bound on a robot's global pose.

    Parameters
    ----------
    beacons : numpy.ndarray, shape (3, 3)
        World positions of beacons A, B, C (metres).
    pose : numpy.ndarray, shape (4,)
        Robot ``(x, y, z, heading)`` in the world frame (metres, radians).
    layout : Layout
        The robot's receivers.
    model : WebotsModel or LogDistanceModel
        Signal and noise model; ``sigma`` (or ``sigma_db``) 0 gives a zero bound.
    packets : int
        Packets ``K`` averaged per receiver and beacon.
    setting : {"robot-only", "known-beacons"}
        Information setting (module docstring).
    planar : bool
        Heights known: bound the horizontal position and heading only.
    data : {"averaged", "packets"}
        Bound for estimators of the mean readings, or of every raw packet.

    Returns
    -------
    Bound
        Covariance over ``(x, y, heading)`` (planar) or ``(x, y, z, heading)``, global frame.
        Singular information (e.g. z of a coplanar scene with ``planar=False``) raises
        ``numpy.linalg.LinAlgError``; a receiver on a beacon, or a pose that is not finite,
        raises ``ValueError``.
    """
    beacons = np.asarray(beacons, dtype=float).reshape(3, 3)
    pose = np.asarray(pose, dtype=float).reshape(4)
    if not np.all(np.isfinite(pose)):
        raise ValueError(f"the pose must be finite, got {pose}")
    noise = model.sigma if isinstance(model, WebotsModel) else model.sigma_db
    n_out = 3 if planar else 4
    frame = beacon_frame(*beacons)
    if noise == 0.0:
        return Bound(np.zeros((n_out, n_out)), setting)
    rx_world = receiver_positions(pose, layout)[0]  # (m, 3)
    dims = 2 if planar else 3
    d_true = np.linalg.norm(rx_world[:, None, :] - beacons[None, :, :], axis=-1)
    if not np.all(d_true > 0.0):
        # A receiver on a beacon reads infinite power: the information would be infinite.
        raise ValueError("a receiver sits on a beacon: the bound is undefined there")
    info_per_range = _range_information(model, d_true, packets, data).ravel()
    if setting == "known-beacons":
        return Bound(_known_beacons_bound(beacons, pose, layout, frame, info_per_range, dims), setting)
    if setting != "robot-only":
        raise ValueError(f"unknown setting {setting!r}")
    return Bound(_robot_only_bound(beacons, pose, layout, info_per_range, dims), setting)


def _known_beacons_bound(beacons, pose, layout: Layout, frame, info_per_range: np.ndarray, dims: int) -> np.ndarray:
    """``(J^T W J)^-1`` over the global ``(x, y[, z], heading)``: the ranges ``|p + R(h) l_i -
    b_j|`` from the beacons' known global coordinates ``b_j``."""
    gb = frame.to_global(beacons)
    p0 = frame.to_global(pose[:3])
    h0 = float(frame.heading_to_global(pose[3]))
    rx_local = layout.positions

    def ranges(theta):
        p = p0.copy()
        p[:dims] = theta[:dims]
        q = p + rx_local @ rotation_z(theta[-1]).T
        return np.linalg.norm(q[:, None, :] - gb[None, :, :], axis=-1)

    theta0 = np.concatenate([p0[:dims], [h0]])
    jac = _jacobian(ranges, theta0)
    information = (jac * info_per_range[:, None]).T @ jac
    return np.linalg.inv(information)


def _robot_only_bound(beacons, pose, layout: Layout, info_per_range: np.ndarray, dims: int) -> np.ndarray:
    """``G (J^T W J)^-1 G^T``: the bound on the beacons' robocentric ``(x, y[, z])`` (the
    unknowns; heights known when planar), carried to the global pose by the Jacobian ``G`` of
    the frame the beacons define."""
    robocentric = (beacons - pose[:3]) @ rotation_z(pose[3])  # R^T (b - p) for each beacon
    rx_local = layout.positions

    def unpack(theta):
        s = robocentric.copy()
        s[:, :dims] = theta.reshape(3, dims)
        return s

    def ranges(theta):
        return np.linalg.norm(rx_local[:, None, :] - unpack(theta)[None, :, :], axis=-1)

    heading0 = float(beacon_frame(*robocentric).heading_to_global(0.0))

    def global_pose(theta):
        f = beacon_frame(*unpack(theta))
        p = f.to_global(np.zeros(3))
        # Unwrapped about the true heading: a central difference must not straddle the +-pi cut.
        heading = heading0 + float(wrap_angle(f.heading_to_global(0.0) - heading0))
        return np.concatenate([p[:dims], [heading]])

    theta0 = robocentric[:, :dims].ravel()
    jac = _jacobian(ranges, theta0)
    information = (jac * info_per_range[:, None]).T @ jac
    g = _jacobian(global_pose, theta0)
    return g @ np.linalg.inv(information) @ g.T


__all__ = ["Bound", "LogDistanceModel", "Setting", "WebotsModel", "crlb"]
