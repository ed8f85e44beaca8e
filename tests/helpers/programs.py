"""Robot programs and a localizer the tests load by reference (``helpers.programs:Name``)."""

from __future__ import annotations

import time

import numpy as np

import swarm
from swarm.core.estimators import Fix


class Idle(swarm.Program):
    """Does nothing, and is done at once."""

    def step(self, inbox):
        return swarm.Action(done=True, until=swarm.FOREVER)


class WithParams(swarm.Program):
    """Takes params; done at tick ``stop``."""

    def __init__(self, spec, speed: float, stop: int = 3):
        super().__init__(spec)
        self.speed, self.stop = speed, stop

    def step(self, inbox):
        return swarm.Action(done=inbox.tick >= self.stop)


class NotAProgram:
    """A class without ``step``."""

    def __init__(self, spec):
        self.spec = spec


def not_a_class(spec):
    return None


class Misbehaving(swarm.Program):
    """Asks for one thing the robot cannot do, every tick, for ``ticks`` ticks; then is done.

    ``what``: ``unknown-channel``, ``beyond-limits``, ``not-finite``, ``oversize-message``,
    ``bad-slot``, ``not-an-action``, ``broken-commitment``, ``bad-pose``; or ``raise`` or
    ``hang`` at tick ``ticks``."""

    def __init__(self, spec, what: str, ticks: int = 20):
        super().__init__(spec)
        self.what, self.ticks = what, ticks

    def step(self, inbox):
        if inbox.tick >= self.ticks:
            if self.what == "raise":
                raise RuntimeError("the program's own bug")
            if self.what == "hang":
                time.sleep(3600)
            return swarm.Action(done=True, until=swarm.FOREVER)
        if self.what in ("raise", "hang"):
            return None
        limits = self.spec.agent.motion
        return {
            "unknown-channel": lambda: swarm.Action(listen=99),
            "beyond-limits": lambda: swarm.Action(drive=(2 * limits.speed_mps, 0.0)),
            "not-finite": lambda: swarm.Action(drive=(float("nan"), 0.0)),
            "oversize-message": lambda: swarm.Action(transmit=(swarm.Burst.message(1, b"x" * (self.spec.messages.max_bytes + 1)),)),
            "bad-slot": lambda: swarm.Action(transmit=(swarm.Burst.message(1, b"x", slot=self.spec.slots_per_tick),)),
            "not-an-action": lambda: "drive forward",
            "broken-commitment": lambda: swarm.Action(listen=1 + inbox.tick % 2, until=inbox.tick + 5),
            "bad-pose": lambda: swarm.Action(pose=Fix("mine", np.array([np.nan, 0.0, 0.0]), 0.0)),
        }[self.what]()


class Chatty(swarm.Program):
    """Sends ``b"<id>:<tick>"`` on channel 1 each tick in slot ``slot`` and logs every message it hears."""

    def __init__(self, spec, slot: int = 0, ticks: int = 10):
        super().__init__(spec)
        self.slot, self.ticks = slot, ticks

    def step(self, inbox):
        events = [("heard", f"{m.sender} {m.payload.decode()} {len(m.readings)}") for m in inbox.messages]
        burst = swarm.Burst.message(1, f"{self.spec.id}:{inbox.tick}".encode(), self.slot)
        return swarm.Action(listen=1, transmit=(burst,), done=inbox.tick >= self.ticks, events=events)


def nearest_beacon(measurement, planar=True) -> Fix:
    """A localizer: the robot is where the beacon it hears loudest is (coordinates announced)."""
    loudest = max(measurement.observations.items(), key=lambda item: float(np.nanmean(item[1].mean)))
    position = loudest[1].coordinates
    if position is None:
        return Fix.failed("nearest-beacon", "beacon-coordinates-unknown")
    return Fix("nearest-beacon", np.asarray(position, dtype=float), 0.0)


nearest_beacon.needs_beacon_coordinates = True
