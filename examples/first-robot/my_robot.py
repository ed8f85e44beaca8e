import math

import swarm


class GoTo(swarm.Program):
    """Fix from the beacons, turn toward (x, y), drive there; again, `fixes` times."""

    def __init__(self, spec, x=2.0, y=1.2, fixes=3):
        super().__init__(spec)
        self.goal, self.fixes_left, self.moves = (x, y), fixes, []
        self.listening = swarm.BeaconFix(spec)   # the paper's stop-and-listen fix

    def step(self, inbox):
        fix = self.listening.add(inbox)           # readings count only while tuned in
        if inbox.tick <= self.committed_until:
            return None                           # as committed: listening, driving or done
        if self.moves:                            # (v m/s, omega rad/s, ticks)
            v, omega, ticks = self.moves.pop(0)
            return swarm.Action(drive=(v, omega), until=inbox.tick + ticks - 1)
        if fix is None:                           # stand still, tuned to the next beacon
            return swarm.Action(listen=self.listening.channel, until=self.listening.committed_until(inbox.tick))
        self.fixes_left -= 1
        if self.fixes_left == 0:
            return swarm.Action(pose=fix, done=True, until=swarm.FOREVER)
        dx, dy = self.goal[0] - fix.position[0], self.goal[1] - fix.position[1]
        turn = math.remainder(math.atan2(dy, dx) - fix.heading, 2 * math.pi)
        motors, dt = self.spec.agent.motion, self.spec.dt_s
        n_turn = math.ceil(abs(turn) / (motors.turn_rate_rps * dt)) or 1  # ticks, within the motors
        n_drive = math.ceil(math.hypot(dx, dy) / (motors.speed_mps * dt)) or 1
        self.moves = [(0.0, turn / (n_turn * dt), n_turn), (math.hypot(dx, dy) / (n_drive * dt), 0.0, n_drive)]
        return swarm.Action(pose=fix)             # publish the fix; move from the next tick
