"""Motion: a unicycle integrated per tick, commands clamped to the motors, noisy odometry.

Euler with the heading at the start of the tick: ``x += v dt cos(h)``, ``y += v dt sin(h)``,
``h += omega dt``. Odometry reports the commanded displacement ``(d, dh) = (v dt, omega dt)``
with relative noise ``s = odometry_sigma`` on distance and turn and a heading drift ``c =
odometry_drift_rad_per_m`` per metre: ``(d (1 + s n1), dh (1 + s n2) + c |d| n3)`` (the model
:class:`swarm.core.tracking.OdometryNoise` filters with). A robot cannot drive faster than its motors: a command
beyond ``speed_mps`` / ``turn_rate_rps`` is clamped to them, and a non-finite one is no motion
(both listed as clamped), so no reply can take a pose, and the packets sent from it, to inf or
NaN.
"""

from __future__ import annotations

import math

import numpy as np

from swarm.core.messages import Reply
from swarm.core.rng import Stream

#: The command of a robot told to stand still: no speed, no turn.
STILL = (0.0, 0.0)


class Motion:
    """The motion of a scenario's robots: ``dt_s`` per tick, the motors' limits and the
    odometry noise (``sigma``, ``drift``, drawn from ``odometry``)."""

    def __init__(self, dt_s: float, speed_mps: float, turn_rate_rps: float, sigma: float, odometry: Stream,
                 drift: float = 0.0) -> None:
        self.dt_s, self.sigma, self.drift, self._odometry = dt_s, sigma, drift, odometry
        # A hair above the limits: the agents' plans reach them up to rounding (swarm.core.programs).
        self.max_speed = speed_mps * (1.0 + 1e-9)
        self.max_turn = turn_rate_rps * (1.0 + 1e-9)

    def limited(self, command: tuple[float, float]) -> tuple[float, float]:
        """``command`` within the motors' limits (no motion when not finite)."""
        v, omega = command
        if not (math.isfinite(v) and math.isfinite(omega)):
            return STILL
        if abs(v) > self.max_speed or abs(omega) > self.max_turn:
            return min(max(v, -self.max_speed), self.max_speed), min(max(omega, -self.max_turn), self.max_turn)
        return v, omega

    def drive(self, poses: np.ndarray, replies: tuple[Reply | None, ...], order: list[int], word: np.ndarray,
              tick: int) -> tuple[dict[int, tuple[float, float]], list[int], list[tuple[int, tuple[float, float]]]]:
        """Move each stepping robot of ``order`` in ``poses`` (N, 4, in place) by its reply's
        command over tick ``tick``: its odometry, the robots that moved, and the robots whose
        command was clamped with what they commanded. ``word`` (N,) are the robots' noise words."""
        dt = self.dt_s
        odometry, moved, clamped = {}, [], []
        for i in order:
            command = tuple(replies[i].command)
            if command == (0.0, 0.0):  # still, the common case (a literal: no global look-up)
                odometry[i] = (0.0, 0.0)
                continue
            v, omega = self.limited(command)
            if (v, omega) != command:
                clamped.append((i, command))
            if v == 0.0 and omega == 0.0:
                odometry[i] = (0.0, 0.0)
                continue
            moved.append(i)
            h = poses[i, 3]
            poses[i, 0] += v * dt * np.cos(h)
            poses[i, 1] += v * dt * np.sin(h)
            poses[i, 3] = h + omega * dt
            # Counter-based draws: the third is drawn only with a drift, and the first two are
            # the same either way.
            n = self._odometry.normal(word[i], tick, np.arange(3 if self.drift else 2))
            turn = omega * dt * (1 + self.sigma * n[1])
            if self.drift:
                turn += self.drift * abs(v * dt) * n[2]
            odometry[i] = (float(v * dt * (1 + self.sigma * n[0])), float(turn))
        return odometry, moved, clamped
