"""Odometry: the unicycle step a robot's wheels report, and how far that report can be trusted.

A planar pose is ``s = (x, y, h)`` in the beacons' global frame (metres, metres, radians). One
tick's odometry is an increment ``u = (d, dh)``: the distance driven along the heading (m) and
the turn (rad). The motion is the one :mod:`swarm.core.world.motion` integrates, Euler with the
heading at the start of the tick::

    x' = x + d cos h,    y' = y + d sin h,    h' = h + dh.

The odometry noise model (:class:`OdometryNoise`) is relative, like the world's, plus a heading
drift that grows with the distance driven (wheel slip, unequal wheel radii)::

    d_meas  = d  (1 + a n1)
    dh_meas = dh (1 + b n2) + c |d| n3,          n1, n2, n3 ~ N(0, 1) independent,

with ``a = distance_fraction``, ``b = turn_fraction``, ``c = heading_drift_rad_per_m``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from swarm.core.geometry import wrap_angle


@dataclass(frozen=True)
class OdometryNoise:
    """Noise of one tick's odometry (module docstring).

    Parameters
    ----------
    distance_fraction : float
        ``a``: standard deviation of the distance, relative to the distance (dimensionless).
    turn_fraction : float
        ``b``: standard deviation of the turn, relative to the turn (dimensionless).
    heading_drift_rad_per_m : float
        ``c``: standard deviation of the heading drift per metre driven, rad/m.
    """

    distance_fraction: float
    turn_fraction: float
    heading_drift_rad_per_m: float

    def __post_init__(self) -> None:
        values = (self.distance_fraction, self.turn_fraction, self.heading_drift_rad_per_m)
        if not all(math.isfinite(v) and v >= 0.0 for v in values):
            raise ValueError(f"odometry noise must be finite and >= 0, got {values}")

    def increment_covariance(self, odometry: tuple[float, float] | np.ndarray) -> np.ndarray:
        """Covariance of the true increment ``(d, dh)`` given the measured one, 2 x 2 (m^2, rad^2).

        To first order ``d = d_meas (1 - a n1)`` and ``dh = dh_meas (1 - b n2) - c |d_meas| n3``:
        the measured values stand in for the true ones in the standard deviations (the standard
        practice; the error is second order in the noise)::

            Sigma_u = diag((a d_meas)^2, (b dh_meas)^2 + (c d_meas)^2).

        The two are uncorrelated: n3 enters the turn only. A robot standing still (``d_meas =
        dh_meas = 0``) has ``Sigma_u = 0``: it is known not to move.
        """
        d, dh = float(odometry[0]), float(odometry[1])
        var_d = (self.distance_fraction * d) ** 2
        var_dh = (self.turn_fraction * dh) ** 2 + (self.heading_drift_rad_per_m * d) ** 2
        return np.array([[var_d, 0.0], [0.0, var_dh]])

    def measure(self, increment: tuple[float, float] | np.ndarray, normals: np.ndarray) -> np.ndarray:
        """The odometry a robot reports for the true ``increment`` ``(d, dh)``, with ``normals``
        ``(n1, n2, n3)`` standard normal draws: ``(d (1 + a n1), dh (1 + b n2) + c |d| n3)``."""
        d, dh = float(increment[0]), float(increment[1])
        n1, n2, n3 = normals
        return np.array([
            d * (1.0 + self.distance_fraction * n1),
            dh * (1.0 + self.turn_fraction * n2) + self.heading_drift_rad_per_m * abs(d) * n3,
        ])


def propagate(state: np.ndarray, odometry: tuple[float, float] | np.ndarray) -> np.ndarray:
    """The pose after one tick: ``(x + d cos h, y + d sin h, wrap(h + dh))``.

    Parameters
    ----------
    state : numpy.ndarray, shape (3,)
        ``(x, y, h)``, global frame, metres and radians.
    odometry : (float, float)
        ``(d, dh)``: distance along the heading (m) and turn (rad).

    Returns
    -------
    numpy.ndarray, shape (3,)
        The new pose, heading wrapped to [-pi, pi).
    """
    x, y, h = float(state[0]), float(state[1]), float(state[2])
    d, dh = float(odometry[0]), float(odometry[1])
    return np.array([x + d * math.cos(h), y + d * math.sin(h), float(wrap_angle(h + dh))])


def jacobians(state: np.ndarray, odometry: tuple[float, float] | np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Jacobians of :func:`propagate` at ``state`` and ``odometry``.

    Returns
    -------
    F : numpy.ndarray, shape (3, 3)
        ``d s' / d s = [[1, 0, -d sin h], [0, 1, d cos h], [0, 0, 1]]``; ``det F = 1``, so ``F``
        is always invertible (the bound's recursion relies on it).
    G : numpy.ndarray, shape (3, 2)
        ``d s' / d u = [[cos h, 0], [sin h, 0], [0, 1]]``. Its rank is 2: an increment moves the
        robot along its heading only, so the process noise ``G Sigma_u G^T`` is always singular
        (nothing moves the robot sideways within one tick).
    """
    h, d = float(state[2]), float(odometry[0])
    c, s = math.cos(h), math.sin(h)
    f = np.array([[1.0, 0.0, -d * s], [0.0, 1.0, d * c], [0.0, 0.0, 1.0]])
    g = np.array([[c, 0.0], [s, 0.0], [0.0, 1.0]])
    return f, g
