"""A user's robot program that does what the built-in agent does in a static scenario, on the
public API only: listen to A, B, C in turn (``swarm.BeaconFix``), publish the fix, start again;
commit to every tick it can, as the built-in agent does. ``tools/bench_runtime.py --program``
runs it against the built-in agent; the fixes are the same, bit for bit
(tests/unit/core/programs/test_api.py)."""

import swarm


class StaticAgent(swarm.Program):
    """Stand still and fix, forever."""

    def __init__(self, spec: swarm.RobotSpec) -> None:
        super().__init__(spec)
        self.listening = swarm.BeaconFix(spec)

    def step(self, inbox: swarm.Inbox) -> swarm.Action | None:
        fix = self.listening.add(inbox)
        if inbox.tick <= self.committed_until:
            return None  # listening: no fix completes within the commitment
        return swarm.Action(listen=self.listening.channel, until=self.listening.committed_until(inbox.tick), pose=fix)
