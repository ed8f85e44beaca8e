"""The tracking agent: it drives all the time and fuses odometry with every tick's readings.

Where the paper's agent stands still for K packets of each beacon before each fix, this one
stands still once, for the first fix (:class:`~swarm.core.programs.listening.BeaconFix` with the
``surveyed`` localizer: pose and covariance from the beacons' announced coordinates), and then
drives from waypoint to waypoint without stopping. Each tick it listens to the next beacon in
turn (A, B, C, A, ...) and runs the pose EKF of :mod:`swarm.core.tracking.ekf` on what the last
tick brought, in the order the world produced it::

    update with the readings of tick k - 1 (taken at the pose of tick k - 1)
    predict with the odometry of tick k - 1        ->  the pose at tick k

and publishes that estimate, with its covariance, ``publish_hz`` times per second. Its waypoints
are random points of ``agent.motion.arena`` (global frame) drawn from its own random stream; it
steers toward the current one by its own estimate, at ``speed_mps``, turning at most at the
motors' rate. It needs the beacons' global coordinates (``beacons.coordinates``, or
``beacons.survey = true``); without
them, in the paper's robot-only setting, there is nothing to fuse readings against (the beacons
would have to join the filter's state) and it says so at the start.
"""

from __future__ import annotations

import math

import numpy as np

from swarm.core.estimators import BEACON_ROLES, Fix
from swarm.core.messages import FOREVER, Inbox, RobotSpec
from swarm.core.programs.api import Action, Program
from swarm.core.programs.listening import BeaconFix
from swarm.core.scenario import signal_model
from swarm.core.tracking import OdometryNoise, TrackState, predict, update

#: The method name of the poses it publishes.
METHOD = "tracking"
#: A waypoint this close (m, by the estimate) is reached: the next one is drawn.
WAYPOINT_REACHED_M = 0.3
#: Heading error (rad) to turn rate: the command is ``omega = GAIN * error``, within the motors.
STEERING_GAIN = 2.0


class TrackingAgent(Program):
    """Drive and track (module docstring).

    Parameters
    ----------
    spec : RobotSpec
        The robot's spec; ``agent.motion`` gives the arena, the motors' limits and the odometry
        noise the filter assumes (the world's own: ``odometry_sigma``, ``odometry_drift_rad_per_m``).
    duration_s : float
        Sim seconds it tracks after its first fix; then it stops and is done.
    publish_hz : float
        Poses published per sim second (at most one per tick).
    speed_mps : float or None
        Cruise speed, at most the motors'; default 80 % of ``speed_mps``.
    gate_z : float or None
        The EKF's innovation gate, in standard deviations (None: no gate).
    """

    def __init__(self, spec: RobotSpec, duration_s: float = 20.0, publish_hz: float = 20.0,
                 speed_mps: float | None = None, gate_z: float | None = 5.0) -> None:
        super().__init__(spec)
        motion = spec.agent.motion
        self.speed = min(motion.speed_mps, 0.8 * motion.speed_mps if speed_mps is None else speed_mps)
        self.turn_rate = motion.turn_rate_rps
        self.arena = motion.arena
        self.noise = OdometryNoise(motion.odometry_sigma, motion.odometry_sigma, motion.odometry_drift_rad_per_m)
        self.model = signal_model(spec.radio, spec.beacons.tx_power)
        self.layout = spec.layout
        self.gate_z = gate_z
        self.publish_every = max(1, round(1.0 / (publish_hz * spec.dt_s)))
        self.duration_ticks = round(duration_s / spec.dt_s)
        self.listening = BeaconFix(spec, localizer="surveyed")
        self.role_of_channel = {channel: role for role, channel in spec.beacon_channels.items()}
        self.state: TrackState | None = None
        self.started = -1  # the tick of its first fix
        self.waypoint: np.ndarray | None = None
        self.rejected_updates = 0

    def step(self, inbox: Inbox) -> Action | None:
        if self.state is None:
            return self._first_fix(inbox)
        if inbox.tick - self.started >= self.duration_ticks:
            return None if inbox.tick <= self.committed_until else Action(done=True, until=FOREVER)
        self._update(inbox)
        self.state = predict(self.state, inbox.odometry, self.noise)
        published = self._pose() if (inbox.tick - self.started) % self.publish_every == 0 else None
        role = BEACON_ROLES[inbox.tick % len(BEACON_ROLES)]
        return Action(listen=self.spec.beacon_channels[role], drive=self._steer(), pose=published)

    def _first_fix(self, inbox: Inbox) -> Action | None:
        """Stand still and take the first fix from the beacons, then start driving."""
        if not self.spec.beacons.announce_coordinates:
            if inbox.tick <= self.committed_until:
                return None
            return Action(done=True, until=FOREVER, events=(("tracking-unavailable", (
                f"{self.spec.id}: tracking needs the beacons' coordinates (beacons.coordinates or beacons.survey)")),))
        fix = self.listening.add(inbox)
        if inbox.tick <= self.committed_until:
            return None
        if fix is None or not fix.ok:
            return Action(listen=self.listening.channel, until=self.listening.committed_until(inbox.tick),
                          pose=fix)
        keep = [0, 1, 3]  # x, y, heading of the fix's (x, y, z, heading)
        self.state = TrackState(np.array([fix.position[0], fix.position[1], fix.heading]),
                                np.asarray(fix.covariance)[np.ix_(keep, keep)])
        self.started = inbox.tick
        return Action(listen=self.spec.beacon_channels[BEACON_ROLES[inbox.tick % 3]], drive=self._steer(),
                      pose=self._pose(method=fix.method))

    def _update(self, inbox: Inbox) -> None:
        role = self.role_of_channel.get(inbox.channel)
        if role is None or role not in inbox.coordinates:
            return
        mean, count = inbox.mean(role=role)
        if mean.shape != (self.layout.size,):
            return
        correction = update(self.state, mean, count, np.asarray(inbox.coordinates[role][:2]), self.layout, self.model,
                            gate_z=self.gate_z)
        if correction.accepted:
            self.state = correction.state
        elif correction.reason != "no-readings":
            self.rejected_updates += 1

    def _steer(self) -> tuple[float, float]:
        """Toward the current waypoint, by the estimate: full speed, turning at most at the motors' rate."""
        x, y, heading = self.state.mean
        if self.waypoint is None or math.hypot(self.waypoint[0] - x, self.waypoint[1] - y) < WAYPOINT_REACHED_M:
            xmin, ymin, xmax, ymax = self.arena
            self.waypoint = self.random.uniform([xmin, ymin], [xmax, ymax])
        error = math.remainder(math.atan2(self.waypoint[1] - y, self.waypoint[0] - x) - heading, 2 * math.pi)
        omega = max(-self.turn_rate, min(self.turn_rate, STEERING_GAIN * error))
        # Slow down in sharp turns, so that the robot does not circle its waypoint.
        return (self.speed * max(0.2, math.cos(error)), omega)

    def _pose(self, method: str = METHOD) -> Fix:
        """The estimate as a fix: (x, y, 0), heading, and the 4 x 4 covariance over x, y, z, heading."""
        mean, p = self.state.mean, self.state.covariance
        covariance = np.zeros((4, 4))
        keep = [0, 1, 3]
        covariance[np.ix_(keep, keep)] = p
        return Fix(method, np.array([mean[0], mean[1], 0.0]), float(mean[2]), covariance)
