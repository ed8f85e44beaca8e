"""The medium's parts that need no bus: its run state, membership, scoring each fix once, its
tick clock."""

from __future__ import annotations

import logging

import numpy as np
import pytest

from services.medium import RunState
from services.medium import pacing
from services.medium.handshake import Acknowledgements
from services.medium.membership import Change, Membership
from services.medium.scoring import FixScoring
from swarm.core.estimators import Fix
from swarm.core.messages import PublishedFix, Reply
from swarm.core.scenario import load_scenario
from swarm.runtime.process import Rejections

IDS = ["A", "r1", "r2"]
TRUTH = np.array([[0.0, 0.0, 0.0, 0.0], [1.0, 2.0, 0.0, 0.5], [3.0, 4.0, 0.0, -0.5]])


def test_a_run_ends_through_its_final_status_whatever_stops_it():
    running = RunState.STARTING.on_started()
    assert running is RunState.RUNNING and running.ticking and not running.run_over
    assert running.on_final_status() is RunState.SERVING
    assert RunState.SERVING.on_shutdown() is RunState.LEAVING
    assert RunState.LEAVING.on_released() is RunState.EXITING
    # Shutdown during the run cuts it short; its final status still goes out, then it leaves.
    cut = running.on_shutdown()
    assert cut is RunState.CUT_SHORT and not cut.ticking and cut.on_final_status() is RunState.LEAVING
    # A signal: out as soon as the final status is.
    assert running.on_signal().on_final_status() is RunState.EXITING
    assert cut.on_signal().on_final_status() is RunState.EXITING
    assert RunState.SERVING.on_signal() is RunState.EXITING and RunState.LEAVING.on_signal() is RunState.EXITING
    # Before the run, either stops it at once.
    assert RunState.STARTING.on_shutdown() is RunState.EXITING and RunState.STARTING.on_signal() is RunState.EXITING
    assert RunState.SERVING.on_released() is RunState.SERVING  # released only once told to leave


@pytest.fixture
def scoring():
    published = []
    rejections = Rejections(logging.getLogger("test"))
    return FixScoring({"r1", "r2"}, IDS, 0.01, rejections, published.append), published, rejections


def fix(robot: str, tick: int, index: int, x: float = 1.5) -> PublishedFix:
    return PublishedFix(robot, tick, index, Fix("paper", np.array([x, 2.0, 0.0]), 0.5))


def test_a_fix_that_comes_before_its_tick_s_replies_is_scored_once_they_are_in(scoring):
    fixes, published, _ = scoring
    fixes.fix(fix("r1", 5, 0), now=5)
    assert published == [] and fixes.outstanding({"r1"}) == 0  # not counted by a reply yet
    assert fixes.replied(5, {"r1": Reply("r1", 5, fixes=1), "r2": Reply("r2", 5)}, lambda: TRUTH)
    [record] = published
    assert (record.robot, record.tick, record.index, record.truth) == ("r1", 5, 0, (1.0, 2.0, 0.0))
    assert record.error_m == pytest.approx(0.5) and record.sim_time_s == pytest.approx(0.05)
    assert fixes.scored["r1"] == 1 and fixes.outstanding({"r1", "r2"}) == 0


def test_a_fix_that_comes_after_its_tick_and_again_after_a_reconnection_is_scored_once(scoring):
    fixes, published, _ = scoring
    asked = []
    assert not fixes.replied(4, {"r1": Reply("r1", 4)}, lambda: asked.append(4) or TRUTH)
    assert asked == []  # no fix counted: no truth taken
    fixes.replied(5, {"r1": Reply("r1", 5, fixes=1), "r2": Reply("r2", 5, fixes=1)}, lambda: TRUTH)
    assert fixes.outstanding({"r1", "r2"}) == 2
    fixes.fix(fix("r2", 5, 0, x=3.0), now=6)
    fixes.fix(fix("r2", 5, 0, x=3.0), now=9)
    assert [r.robot for r in published] == ["r2"] and fixes.outstanding({"r1", "r2"}) == 1
    assert fixes.outstanding({"r2"}) == 0  # a lost robot's fixes are not waited for


def test_fixes_no_reply_counted_or_of_ticks_to_come_are_rejected_and_not_counted(scoring):
    fixes, published, rejections = scoring
    fixes.replied(5, {"r1": Reply("r1", 5, fixes=1)}, lambda: TRUTH)
    fixes.fix(fix("r1", 3, 999), now=6)  # a tick whose truth nobody kept: never scorable
    fixes.fix(fix("r1", 8, 1), now=6)
    fixes.fix(fix("A", 5, 0), now=6)  # a beacon makes no fixes
    assert published == [] and fixes.outstanding({"r1"}) == 1  # the forged fix settles nothing owed
    assert rejections.counts == {"unscorable": 1, "future-tick": 1, "unknown-robot": 1}
    fixes.fix(fix("r1", 5, 0), now=6)
    assert len(published) == 1 and fixes.outstanding({"r1"}) == 0


def test_a_fix_waiting_for_a_tick_that_counted_none_of_its_robot_is_unscorable(scoring):
    fixes, published, rejections = scoring
    fixes.fix(fix("r1", 5, 0), now=5)
    fixes.replied(5, {"r1": Reply("r1", 5)}, lambda: TRUTH)
    assert published == [] and rejections.counts == {"unscorable": 1}


def test_the_medium_waits_for_each_live_consumer_to_acknowledge_the_final_counts():
    acks = Acknowledgements(("launcher", "recorder"))
    alive = {"medium", "launcher", "recorder"}
    acks.acknowledged("recorder", {"r1": 2})  # before the final status: not enough yet
    assert acks.waiting_for(alive) == {"launcher", "recorder"}
    acks.final_status({"r1": 2, "r2": 1})
    assert acks.waiting_for(alive) == {"launcher", "recorder"}  # the recorder has no r2 fix
    acks.acknowledged("recorder", {"r1": 2, "r2": 1})
    acks.acknowledged("spoofer", {"r1": 2, "r2": 1})  # nobody waits for it
    assert acks.waiting_for(alive) == {"launcher"} and acks.done() == {"recorder"}
    assert acks.waiting_for(alive - {"launcher"}) == set()  # gone: not waited for
    assert Acknowledgements().waiting_for(alive) == set()


class FakeClock:
    """A monotonic clock that moves only when told to (no wall time in tests)."""

    def __init__(self) -> None:
        self.now = 100.0
        self.slept: list[float] = []

    def monotonic(self) -> float:
        return self.now

    def sleep(self, seconds: float) -> None:
        self.slept.append(seconds)
        self.now += seconds


def test_the_tick_clock_counts_wall_time_and_paces_from_the_first_tick_not_from_start_up(monkeypatch):
    fake = FakeClock()
    monkeypatch.setattr(pacing, "time", fake)
    clock = pacing.TickClock(dt_s=0.01, realtime=1.0)
    fake.now += 5.0  # waiting for every robot's token
    clock.start()
    for tick in range(1, 101):
        fake.now += 0.002  # the tick's work
        clock.answered(0.002)
        clock.pace(tick)
    timing = clock.timing()
    assert timing["ticks"] == 100 and timing["wall_s"] == pytest.approx(1.0)
    assert timing["ticks_per_s"] == pytest.approx(100.0)
    # Every tick waited for its due time: none ran unpaced to catch up with the start-up.
    assert len(fake.slept) == 100 and all(s == pytest.approx(0.008) for s in fake.slept)


def members_of(scenario: str = "failover") -> Membership:
    """Every robot of ``scenario`` up, and the run going."""
    members = Membership(load_scenario(scenario, ["reconnect_grace_ms=0"]))
    for robot in sorted(members.ids):
        assert members.robot(robot, alive=True, run_over=False) is Change.JOINED
    return members


def lose(members: Membership, robot: str) -> None:
    assert members.robot(robot, alive=False, run_over=False) is Change.LOST
    members.drop(robot)


def test_a_dropped_agent_is_let_back_in_but_a_dropped_beacon_is_not():
    members = members_of()
    lose(members, "r2")
    lose(members, "A")
    assert members.robot("r2", alive=True, run_over=False) is Change.REJOINED
    assert members.robot("A", alive=True, run_over=False) is Change.REFUSED
    assert "r2" in members.alive_robots and "A" not in members.alive_robots


def test_an_agent_dropped_while_standing_in_for_a_beacon_is_not_let_back_in():
    # The chaos campaign's seed 108: C lost, r1 takes its role; r1 paused past its lease and
    # dropped, r2 takes it over; r1 resumed still sends as beacon C.
    members = members_of()
    lose(members, "C")
    assert members.beacon_holders["C"] == "r1"
    lose(members, "r1")
    assert members.beacon_holders["C"] == "r2" and members.stood_in == {"r1": "C"}
    assert members.robot("r1", alive=True, run_over=False) is Change.REFUSED
    assert "r1" not in members.alive_robots and members.beacon_holders["C"] == "r2"


def test_elections_skip_agents_that_hold_a_role_or_were_ever_dropped_as_the_programs_do():
    members = members_of()
    lose(members, "r1")
    assert members.robot("r1", alive=True, run_over=False) is Change.REJOINED
    lose(members, "C")
    # r1 is back, but off every agent's roster for good: r2 is elected.
    assert members.beacon_holders["C"] == "r2"
    lose(members, "B")
    # r2 already stands in for C: a second role goes to r3.
    assert members.beacon_holders["B"] == "r3"
    lose(members, "A")
    assert members.beacon_holders["A"] is None  # nobody left to take it


class PutsRecorded:
    """A stand-in bus for the medium's end of the run: it records what is put, in order."""

    hosts_router = False

    def __init__(self) -> None:
        self.puts: list[tuple[str, bytes]] = []

    def put(self, key: str, payload: bytes) -> None:
        self.puts.append((key, payload))


def test_a_short_acknowledgement_gets_the_lost_records_again_then_the_final_status():
    from services.medium.medium import Medium
    from swarm.wire import codec
    from swarm.wire.keys import Keys

    scenario = load_scenario("demo")
    bus, keys = PutsRecorded(), Keys("run1")
    medium = Medium(scenario, "run1", bus, (), None, ack_from=("recorder",))
    truth = lambda: np.zeros((len(scenario.robots), 4))  # noqa: E731
    medium.scoring.replied(5, {"r1": Reply("r1", 5, fixes=2)}, truth)
    medium.scoring.fix(fix("r1", 5, 0), now=5)
    medium.scoring.fix(fix("r1", 5, 1), now=5)
    medium._announce_end("finished", "every agent is done", {})
    records = [p for k, p in bus.puts if k == keys.fix("r1")]
    assert len(records) == 2
    # A router restart lost both on the way to the recorder: it answers the final status short.
    bus.puts.clear()
    medium._on_ack(keys.ack("recorder"), codec.encode_ack("recorder", {}))
    assert [k for k, _ in bus.puts] == [keys.fix("r1"), keys.fix("r1"), keys.status]
    assert [p for _, p in bus.puts[:2]] == records
    assert codec.decode_status(bus.puts[2][1])["scored"] == {"r1": 2, "r2": 0}
    assert medium.acks.waiting_for({"recorder"}) == {"recorder"}
    # Complete now: nothing is sent again, and the medium no longer waits for it.
    bus.puts.clear()
    medium._on_ack(keys.ack("recorder"), codec.encode_ack("recorder", {"r1": 2}))
    assert bus.puts == [] and medium.acks.waiting_for({"recorder"}) == set()
