"""The robot process (services.robot), against stand-in buses: its start, and its inboxes."""

from __future__ import annotations

import logging

from swarm.wire import codec
from swarm.core.scenario import load_scenario
from swarm.wire.keys import Keys
from services.robot import Robot, fetch_spec
from swarm.core.messages import Inbox
from swarm.core.programs import ProgramHost, robot_spec
from swarm.runtime.process import Mailbox


class LateQueryableBus:
    """A bus whose spec queries reach nobody ``misses`` times, then the medium's queryable."""

    def __init__(self, payload: bytes, misses: int) -> None:
        self.payload, self.misses, self.asked = payload, misses, 0

    def query(self, key: str, timeout_s: float) -> list[tuple[str, bytes]]:
        assert timeout_s > 0
        self.asked += 1
        return [] if self.asked <= self.misses else [(key, self.payload)]


def test_the_spec_is_asked_again_until_the_medium_s_queryable_is_reachable():
    spec = robot_spec(load_scenario(), "r1")
    bus = LateQueryableBus(codec.encode_spec(spec), misses=3)
    assert fetch_spec(bus, Keys("run1"), "r1", timeout_s=5.0) == spec
    assert bus.asked == 4


def test_no_spec_within_the_timeout_is_none_not_a_hang():
    bus = LateQueryableBus(b"", misses=10**9)
    assert fetch_spec(bus, Keys("run1"), "r1", timeout_s=0.3) is None
    assert bus.asked >= 1


class RecordingBus:
    """A stand-in bus that keeps what is put on it."""

    def __init__(self) -> None:
        self.puts: list[tuple[str, bytes]] = []

    def put(self, key: str, payload: bytes) -> None:
        self.puts.append((key, payload))


def beacon(robot_id: str = "A"):
    bus, keys = RecordingBus(), Keys("run1")
    host = ProgramHost(robot_spec(load_scenario(), robot_id))
    return Robot(keys, robot_id, host, bus, Mailbox(), logging.getLogger("test")), bus, keys


def test_a_robot_answers_the_tick_it_is_asked_with_its_bursts_then_its_reply():
    robot, bus, keys = beacon()
    robot.on_inbox(keys.rx("A"), codec.encode_inbox(Inbox(tick=0)))
    *bursts, (reply_key, payload) = bus.puts
    reply, n_bursts = codec.decode_reply(payload)
    assert reply_key == keys.reply("A") and (reply.robot, reply.tick) == ("A", 0)
    assert n_bursts == len(bursts) and all(keys.parse(k)[0] == "tx" for k, _ in bursts)


def test_a_batch_sent_again_is_ignored_one_ahead_is_held_and_junk_is_counted():
    robot, bus, keys = beacon()
    first = codec.encode_inbox(Inbox(tick=0))
    robot.on_inbox(keys.rx("A"), first)
    answered = len(bus.puts)
    robot.on_inbox(keys.rx("A"), first)  # the same batch again, after a reconnection
    assert len(bus.puts) == answered and robot.rejections.counts == {}
    robot.on_inbox(keys.rx("A"), codec.encode_inbox(Inbox(tick=2)))  # tick 1 is still on its way: held
    assert len(bus.puts) == answered
    robot.on_inbox(keys.rx("A"), codec.encode_inbox(Inbox(tick=1)))  # fills the gap: both run, in order
    ticks = [codec.decode_reply(p)[0].tick for k, p in bus.puts if k == keys.reply("A")]
    assert ticks == [0, 1, 2]
    robot.on_inbox(keys.rx("A"), b"junk")
    assert robot.rejections.counts == {"malformed": 1}


def test_a_batch_to_run_unanswered_beyond_its_commitment_is_refused():
    robot, bus, keys = beacon("r1")
    robot.on_inbox(keys.rx("r1"), codec.encode_inboxes([Inbox(tick=0), Inbox(tick=1)], answer=False))
    assert bus.puts == [] and robot.rejections.counts == {"uncommitted-tick": 1}
