"""Formation: every agent drives to its own slot of a formation, steering by its own fixes.

An agent stands still and takes a fix from the beacons (:class:`swarm.BeaconFix`, the paper's
stop-and-listen), publishes it, turns toward its slot and drives at most ``step_m`` toward it,
then fixes again; it is done once a fix puts it within ``tolerance_m`` of its slot, or after
``max_fixes`` fixes. Slots are in the beacons' global frame (metres): beacon A at the origin,
B on the +x axis.
"""

from __future__ import annotations

import math

import numpy as np

import swarm


class Formation(swarm.Program):
    """Drive to ``slots[robot id]`` by fixes (module docstring).

    Parameters
    ----------
    spec : swarm.RobotSpec
        The robot's spec, from the runtime.
    slots : dict of str to [x, y]
        Each agent's slot, global frame, metres.
    tolerance_m : float
        A fix this close to the slot ends the agent's task.
    step_m : float
        The farthest it drives on one fix (a bad fix cannot send it far).
    max_fixes : int
        It gives up after this many fixes.
    """

    def __init__(self, spec: swarm.RobotSpec, slots: dict, tolerance_m: float = 0.25, step_m: float = 1.0,
                 max_fixes: int = 8) -> None:
        super().__init__(spec)
        self.slot = np.array(slots[spec.id], dtype=float)
        self.tolerance_m, self.step_m, self.max_fixes = tolerance_m, step_m, max_fixes
        self.listening = swarm.BeaconFix(spec)
        self.fixes = 0
        self.segments: list[tuple[float, float, int]] = []  # (v m/s, omega rad/s, ticks) still to drive

    def step(self, inbox: swarm.Inbox) -> swarm.Action | None:
        fix = self.listening.add(inbox)  # readings count only while tuned to a beacon
        if inbox.tick <= self.committed_until:
            return None  # as committed: listening (no fix completes sooner), driving, or done
        if self.segments:
            return self._drive(inbox.tick)
        if fix is None:
            return swarm.Action(listen=self.listening.channel, until=self.listening.committed_until(inbox.tick))
        self.fixes += 1
        if fix.ok and np.hypot(*(self.slot - fix.position[:2])) <= self.tolerance_m or self.fixes >= self.max_fixes:
            return swarm.Action(pose=fix, done=True, until=swarm.FOREVER)
        self.segments = self._plan(fix)
        action = self._drive(inbox.tick)
        return swarm.Action(drive=action.drive, pose=fix, until=action.until)

    def _plan(self, fix: swarm.Fix) -> list[tuple[float, float, int]]:
        """Turn toward the slot, then drive toward it; a failed fix gets a random turn and a short hop."""
        if fix.ok:
            delta = self.slot - fix.position[:2]
            turn = math.remainder(math.atan2(delta[1], delta[0]) - fix.heading, 2 * math.pi)
            distance = min(float(np.hypot(*delta)), self.step_m)
        else:
            turn, distance = self.random.uniform(-math.pi, math.pi), 0.3
        motion, dt = self.spec.agent.motion, self.spec.dt_s
        turn_ticks = max(1, math.ceil(abs(turn) / (motion.turn_rate_rps * dt)))
        drive_ticks = max(1, math.ceil(distance / (motion.speed_mps * dt)))
        return [(0.0, turn / (turn_ticks * dt), turn_ticks), (distance / (drive_ticks * dt), 0.0, drive_ticks)]

    def _drive(self, tick: int) -> swarm.Action:
        """Start the next segment: its command for all its ticks, radio off."""
        v, omega, ticks = self.segments.pop(0)
        return swarm.Action(drive=(v, omega), until=tick + ticks - 1)
