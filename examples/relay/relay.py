"""Relay: a message passed hop by hop across a swarm whose radios reach only their neighbours.

The ``origin`` robot sends ``messages`` numbered messages, one every ``period_ticks``. Time is
cut into rounds of ``round_ticks``; a robot listens on ``channel`` all round, and at the start
of a round sends the oldest message it has to pass on, for that one tick, in a slot of its own
random choice, so that two neighbours rarely collide. A message it hears for the first time is logged (an event
``received``, with its hop count) and queued to be sent on, ``repeats`` times, since a packet
can be lost. Every robot stops at ``deadline_tick``.

A round is at most two commitments (send and listen for one tick, then listen to the end of the
round; a commitment repeats its packets every tick, so sending is never committed further): the
runtime needs one or two answers per round, not one per tick, and ``step`` still sees every
message of the round.
"""

from __future__ import annotations

import swarm


def encode(origin: str, seq: int, hops: int) -> bytes:
    """A relayed message: who started it, its number, how many hops it has made."""
    return f"{origin}:{seq}:{hops}".encode()


def decode(payload: bytes) -> tuple[str, int, int] | None:
    """``(origin, seq, hops)`` of a payload, None when it is no relayed message."""
    try:
        origin, seq, hops = payload.decode().split(":")
        return origin, int(seq), int(hops)
    except ValueError:  # UnicodeDecodeError is one too
        return None


class Relay(swarm.Program):
    """Pass messages on (module docstring)."""

    def __init__(self, spec: swarm.RobotSpec, origin: str, channel: int, messages: int = 3, period_ticks: int = 40,
                 round_ticks: int = 5, repeats: int = 2, deadline_tick: int = 400) -> None:
        super().__init__(spec)
        self.origin, self.channel = origin, channel
        self.messages, self.period_ticks, self.round_ticks = messages, period_ticks, round_ticks
        self.repeats, self.deadline_tick = repeats, deadline_tick
        self.seen: set[tuple[str, int]] = set()
        self.outbox: list[bytes] = []  # payloads still to send, oldest first
        self._sent_at = -1  # the tick it last sent in

    def step(self, inbox: swarm.Inbox) -> swarm.Action | None:
        tick = inbox.tick
        events = [event for message in inbox.messages if (event := self._heard(message))]
        if tick >= self.deadline_tick:
            return swarm.Action(done=True, until=swarm.FOREVER, events=events)
        if self.spec.id == self.origin and tick % self.period_ticks == 0 and tick // self.period_ticks < self.messages:
            seq = tick // self.period_ticks
            self.seen.add((self.origin, seq))
            self.outbox += [encode(self.origin, seq, 0)] * self.repeats
        phase = tick % self.round_ticks
        round_end = tick - phase + self.round_ticks - 1
        if phase == 0 and self.outbox:  # send for this one tick (a commitment repeats its packets)
            slot = int(self.random.integers(self.spec.slots_per_tick))
            transmit = (swarm.Burst.message(self.channel, self.outbox.pop(0), slot),)
            self._sent_at = tick
            return swarm.Action(listen=self.channel, transmit=transmit, until=tick, events=events)
        if phase == 0 or self.sent_last_tick(tick):  # listen for the rest of the round
            return swarm.Action(listen=self.channel, until=round_end, events=events)
        return swarm.Action(keep=True, events=events) if events else None  # as committed

    def sent_last_tick(self, tick: int) -> bool:
        return self._sent_at == tick - 1

    def _heard(self, message: swarm.Message) -> tuple[str, str] | None:
        """Take in a message: the event that says so when it is new (queued to pass on), else None."""
        found = decode(message.payload)
        if found is None or found[:2] in self.seen:
            return None
        origin, seq, hops = found
        self.seen.add((origin, seq))
        self.outbox += [encode(origin, seq, hops + 1)] * self.repeats
        return ("received", f"message {seq} of {origin} from {message.sender} after {hops + 1} hops")
