"""The robots' answers to a tick: replies and bursts filed as they arrive, checked first."""

from __future__ import annotations

from dataclasses import dataclass, field

from swarm.core.messages import Burst, Reply
from swarm.core.scenario import Scenario
from swarm.runtime.process import Rejections
from swarm.wire import codec
from swarm.wire.keys import KeyExprError, Keys

from services.medium.membership import Membership


@dataclass
class TickAnswers:
    """Replies and bursts received for one tick, per robot."""

    replies: dict[str, tuple[Reply, int]] = field(default_factory=dict)
    bursts: dict[str, dict[int, Burst]] = field(default_factory=dict)
    completed: set[str] = field(default_factory=set)

    def update(self, robot: str) -> bool:
        """Note that ``robot`` may now be complete (its reply and every burst it announced are
        in); returns whether it is."""
        entry = self.replies.get(robot)
        # Only bursts numbered below the count the reply announced fill it (others are dropped).
        if entry is not None and sum(1 for i in self.bursts.get(robot, {}) if i < entry[1]) >= entry[1]:
            self.completed.add(robot)
            return True
        return False

    def reply(self, robot: str) -> Reply:
        reply, n = self.replies[robot]
        bursts = self.bursts.get(robot, {})
        return Reply(
            robot=reply.robot, tick=reply.tick, channel=reply.channel,
            bursts=tuple(bursts[i] for i in sorted(bursts) if i < n),
            command=reply.command, fixes=reply.fixes, done=reply.done, until=reply.until,
        )


class Answers:
    """Files the replies and bursts of the tick being collected, after checking who sent them,
    for which tick and what they claim; everything refused is counted in ``rejections``.

    ``standing`` holds each robot's last fresh reply (its commitment: ``Reply.until``), which the
    medium acts on for the ticks the robot is not asked. The caller serialises access.
    """

    def __init__(self, scenario: Scenario, keys: Keys, members: Membership, rejections: Rejections) -> None:
        self.scenario = scenario
        self.keys = keys
        self.members = members
        self.rejections = rejections
        self.by_tick: dict[int, TickAnswers] = {}
        self.standing: dict[str, Reply] = {}

    def of(self, tick: int) -> TickAnswers:
        return self.by_tick.setdefault(tick, TickAnswers())

    def _sender(self, key: str, claimed: str) -> str | None:
        try:
            robot = self.keys.sender(key, claimed)
        except KeyExprError as exc:
            self.rejections.reject(exc.reason, str(exc))
            return None
        if robot not in self.members.alive_robots:
            self.rejections.reject("unknown-robot", f"{key}: {robot!r} is not a live robot of the scenario")
            return None
        return robot

    def _check_tick(self, tick: int, now: int, robot: str, kind: str) -> bool:
        standing = self.standing.get(robot)
        if standing is not None and tick == standing.tick < now:
            return False  # its last answer sent again after a reconnection: already acted on
        if tick < now:
            self.rejections.reject("stale-tick", f"{kind} of {robot} for tick {tick} during tick {now}")
            return False
        if tick > now:
            self.rejections.reject("future-tick", f"{kind} of {robot} for tick {tick} during tick {now}")
            return False
        return True

    def file_reply(self, key: str, payload: bytes, now: int) -> str | None:
        """File a reply during tick ``now``; returns its robot, or None when it was rejected."""
        try:
            reply, n_bursts = codec.decode_reply(payload)
        except codec.CodecError as exc:
            self.rejections.reject(exc.reason, f"reply on {key}: {exc}")
            return None
        robot = self._sender(key, reply.robot)
        if robot is None or not self._check_tick(reply.tick, now, robot, "reply"):
            return None
        answers = self.of(reply.tick)
        if robot in answers.replies:
            if answers.replies[robot][0] != reply:  # the same one again is a resend, not an error
                self.rejections.reject("duplicate", f"second reply of {robot} for tick {reply.tick}")
            return None
        answers.replies[robot] = (reply, n_bursts)
        return robot

    def file_burst(self, key: str, payload: bytes, now: int) -> str | None:
        """File a burst during tick ``now``; returns its robot, or None when it was rejected."""
        try:
            robot_claim, tick, seq, burst = codec.decode_burst(payload)
        except codec.CodecError as exc:
            self.rejections.reject(exc.reason, f"tx on {key}: {exc}")
            return None
        robot = self._sender(key, robot_claim)
        # What a burst says is checked before its tick: a forged one is counted as such.
        if robot is None or not self._burst_claims_hold(key, robot, burst):
            return None
        if not self._check_tick(tick, now, robot, "tx"):
            return None
        mine = self.of(tick).bursts.setdefault(robot, {})
        # One radio sends at most one packet per slot: more than slots_per_tick packets in a
        # tick is no transmitter's (and would cost the tick's arrays their size).
        sent = sum(len(b.slots) for i, b in mine.items() if i != seq) + len(burst.slots)
        if seq >= self.scenario.slots_per_tick or sent > self.scenario.slots_per_tick:
            self.rejections.reject("field", f"tx of {robot}: burst {seq} makes {sent} packets in tick {tick}, more than slots_per_tick")
            return None
        mine[seq] = burst
        return robot

    def _burst_claims_hold(self, key: str, robot: str, burst: Burst) -> bool:
        """Whether a burst's channel, slots, kind and beacon role are its sender's to use."""
        holder = self.members.beacon_holders.get(burst.role)
        if self.keys.parse(key)[1] != str(burst.channel):
            self.rejections.reject("mismatch", f"tx on {key} claims channel {burst.channel}")
        elif burst.channel not in self.scenario.channels or any(s >= self.scenario.slots_per_tick for s in burst.slots):
            self.rejections.reject("field", f"tx of {robot}: channel {burst.channel} or slots {burst.slots} out of range")
        elif burst.kind not in ("beacon", "message"):
            self.rejections.reject("field", f"tx of {robot}: kind {burst.kind!r} is neither beacon nor message")
        elif burst.kind == "beacon" and holder != robot:
            self.rejections.reject("impersonation", f"tx of {robot} as beacon {burst.role!r}, held by {holder!r}")
        elif burst.kind == "beacon" and burst.payload is not None:
            self.rejections.reject("field", f"beacon tx of {robot} carries a payload")
        elif burst.kind != "beacon" and (burst.role or burst.coordinates is not None or burst.ranges is not None):
            self.rejections.reject("impersonation", f"{burst.kind} tx of {robot} carries a beacon's role or coordinates")
        elif burst.kind == "message" and (burst.payload is None or len(burst.slots) != 1):
            self.rejections.reject("field", f"message tx of {robot}: a message is one packet with a payload")
        elif burst.kind == "message" and len(burst.payload) > self.scenario.messages.max_bytes:
            self.rejections.reject("oversize-message", f"message tx of {robot}: {len(burst.payload)} bytes "
                                   f"> messages.max_bytes = {self.scenario.messages.max_bytes}")
        else:
            return True
        return False
