"""The measurement model the filter, the bounds and the cooperative solver share.

A transmitter at ``b = (bx, by, 0)`` (global frame, metres) is heard by receiver ``j`` of a
robot at pose ``(x, y, h)``; the receiver sits at ``l_j = (lx, ly, lz)`` in the robot frame
(:class:`~swarm.core.geometry.Layout`), so at ``r_j = (x, y, 0) + R(h) l_j`` in the global frame
(planar robots: the robot's own z is 0, a receiver's height is its layout's ``lz``). The
3-D distance is

    d_j = sqrt((r_jx - bx)^2 + (r_jy - by)^2 + lz^2)

and the mean of ``K_j`` packets' readings is Gaussian about the radio model's mean reading at
``d_j``, ``N(mu(d_j), sigma_j^2)`` (:meth:`reading_moments` of the model).
"""

from __future__ import annotations

import math

import numpy as np

from swarm.core.radio import LogDistanceModel, RadioModel, WebotsModel

_LN10 = math.log(10.0)


def receiver_ranges(pose: np.ndarray, offsets: np.ndarray, transmitter_xy: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Distances from a robot's receivers to a transmitter, and their gradient wrt the pose.

    Parameters
    ----------
    pose : numpy.ndarray, shape (3,)
        ``(x, y, h)``, global frame, metres and radians.
    offsets : numpy.ndarray, shape (m, 3)
        Receiver positions ``l_j`` in the robot frame, metres.
    transmitter_xy : numpy.ndarray, shape (2,)
        The transmitter's global ``(bx, by)``, metres (at z = 0).

    Returns
    -------
    distance : numpy.ndarray, shape (m,)
        ``d_j``, metres (module docstring).
    gradient : numpy.ndarray, shape (m, 3)
        ``d d_j / d (x, y, h) = (ex, ey, ex (-s lx - c ly) + ey (c lx - s ly))`` with
        ``(ex, ey) = (r_j - b)_xy / d_j``, ``c, s = cos h, sin h``. The transmitter's own
        gradient is ``-(ex, ey)``.
    """
    x, y, h = float(pose[0]), float(pose[1]), float(pose[2])
    bx, by = float(transmitter_xy[0]), float(transmitter_xy[1])
    c, s = math.cos(h), math.sin(h)
    distance, gradient = [], []
    # A loop over Python floats: for a robot's handful of receivers it is 3x faster than the
    # dozen numpy calls of the vectorized form (each costs about a microsecond of overhead).
    for lx, ly, lz in offsets.tolist():
        ox, oy = c * lx - s * ly, s * lx + c * ly  # R(h) l_j; d/dh R(h) l_j = (-oy, ox)
        dx, dy = x - bx + ox, y - by + oy
        d = math.sqrt(dx * dx + dy * dy + lz * lz)
        inv = 1.0 / d if d > 0.0 else math.nan  # on the transmitter: no gradient
        distance.append(d)
        gradient.append((dx * inv, dy * inv, (dy * ox - dx * oy) * inv))
    return np.array(distance), np.array(gradient).reshape(len(distance), 3)


def reading_model(
    model: RadioModel, distance: np.ndarray, packets: np.ndarray
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Mean, slope and variance of the mean of ``packets`` readings at ``distance`` (m).

    Returns
    -------
    mean : numpy.ndarray
        ``mu(d)``: ``P / d^2`` (Webots, linear) or ``P0 - 10 eta log10(d / d0)`` (dBm).
    slope : numpy.ndarray
        ``d mu / d d`` per metre: ``-2 mu / d`` (Webots) or ``-10 eta / (d ln 10)`` (dBm).
    variance : numpy.ndarray
        ``(sigma mu)^2 / K`` (Webots) or ``sigma_dB^2 / K`` (dBm), the model's
        :meth:`reading_moments` squared.
    """
    mean, std = model.reading_moments(distance, packets)
    if isinstance(model, WebotsModel):
        slope = -2.0 * mean / distance
    elif isinstance(model, LogDistanceModel):
        slope = (-10.0 * model.exponent / _LN10) / distance
    else:
        raise TypeError(f"no reading slope for radio model {type(model).__name__}")
    return mean, slope, std * std
