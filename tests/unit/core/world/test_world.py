"""The world's tick (swarm.core.world): motion limits, and deliveries kept from tick to tick
against a twin world that keeps nothing (``World(scenario, cache=False)``)."""

from __future__ import annotations

import dataclasses
import math
from unittest import mock

import numpy as np
import pytest

from swarm.core.world import delivery as delivery_module
from swarm.core.scenario import load_scenario
from swarm.core.messages import FOREVER, Burst, Reply
from swarm.core.radio import DeliveryPlan, DeliveryPlanner
from swarm.core.world import World

SCENARIO = load_scenario(overrides=["radio.adjacent_leak=0.1"])
MOTION = SCENARIO.agent.motion
DT = SCENARIO.dt_s


def replies(command, r2_chatters=False):
    """Beacons send their bursts, r1 listens to A's channel, r2 sends ``command`` (and, when
    ``r2_chatters``, a packet next to A's channel in A's first slot: in r1's slot sums)."""
    out = {rid: Reply(rid, 0, bursts=(Burst(ch, tuple(range(10)), "beacon", rid),)) for rid, ch in (("A", 1), ("B", 2), ("C", 3))}
    out["r1"] = Reply("r1", 0, channel=1)
    chatter = (Burst.message(2, b""),) if r2_chatters else ()
    out["r2"] = Reply("r2", 0, bursts=chatter, command=command)
    return out


def r2_pose(world):
    return world.poses[world.index["r2"]].copy()


def assert_same_inboxes(kept, fresh, tick):
    assert kept.keys() == fresh.keys()
    for rid in kept:
        a, b = kept[rid], fresh[rid]
        # repr tells 0.0 from -0.0 and 0 from 0.0 in what the beacons announced.
        assert (a.tick, a.channel, a.sources, repr(a.coordinates), repr(a.ranges), a.odometry, a.lost, a.readings.shape) == (
            b.tick, b.channel, b.sources, repr(b.coordinates), repr(b.ranges), b.odometry, b.lost, b.readings.shape), (tick, rid)
        assert a.readings.tobytes() == b.readings.tobytes(), (tick, rid)


def test_a_command_within_the_limits_moves_the_robot_exactly():
    world = World(SCENARIO)
    before = r2_pose(world)
    world.step(replies((MOTION.speed_mps, MOTION.turn_rate_rps)))
    after = r2_pose(world)
    assert world.clamped == []
    assert math.hypot(*(after[:2] - before[:2])) == pytest.approx(MOTION.speed_mps * DT, rel=1e-12)
    assert after[3] - before[3] == pytest.approx(MOTION.turn_rate_rps * DT, rel=1e-12)


@pytest.mark.parametrize("command", [(1e308, 0.0), (-50.0, 0.0), (0.0, 1e308), (0.0, -40.0), (7.0, 9.0)])
def test_a_command_beyond_the_limits_is_clamped_and_listed(command):
    world = World(SCENARIO)
    before = r2_pose(world)
    inboxes = world.step(replies(command))
    after = r2_pose(world)
    assert world.clamped == [("r2", command)]
    assert math.hypot(*(after[:2] - before[:2])) <= MOTION.speed_mps * DT * (1 + 1e-9)
    assert abs(after[3] - before[3]) <= MOTION.turn_rate_rps * DT * (1 + 1e-9)
    distance, turn = inboxes["r2"].odometry
    assert abs(distance) <= MOTION.speed_mps * DT * 1.1 and abs(turn) <= MOTION.turn_rate_rps * DT * 1.1  # noisy odometry
    world.step(replies((0.0, 0.0)))
    assert world.clamped == []  # per step


@pytest.mark.parametrize("command", [(math.nan, 0.0), (0.0, math.inf), (-math.inf, math.nan)])
def test_a_non_finite_command_is_no_motion_and_listed(command):
    world = World(SCENARIO)
    before = r2_pose(world)
    inboxes = world.step(replies(command))
    assert np.array_equal(r2_pose(world), before) and inboxes["r2"].odometry == (0.0, 0.0)
    assert [robot for robot, _ in world.clamped] == ["r2"]


def test_a_runaway_command_cannot_poison_another_robots_readings():
    # Unclamped, omega = 1e308 took r2's heading to inf within ~180 ticks, its pose to NaN, and
    # the NaN power of its chatter (leaking into channel 1) into r1's slot sums.
    world = World(SCENARIO)
    for _ in range(300):
        inboxes = world.step(replies((1e308, 1e308), r2_chatters=True))
        assert np.all(np.isfinite(inboxes["r1"].readings)) and inboxes["r1"].readings.shape == (10, 5)
    assert np.all(np.isfinite(world.poses))


@pytest.mark.parametrize("scenario", [load_scenario(), SCENARIO, load_scenario(overrides=["radio.sir_threshold_db=3.0"])],
                         ids=["isolated", "leaking", "sir"])
def test_a_kept_delivery_plan_gives_the_readings_of_a_fresh_one_and_is_remade_on_any_change(scenario):
    # World keeps what the replies put on air, its delivery plan, noise drawn ahead for as long
    # as every reply commits to, and the inboxes' runs. A twin world makes everything afresh
    # every tick; every inbox of the two must be identical through channel switches, new
    # packets (r2's chatter shares B's slot: slot sums, and SIR losses), a listener driving
    # within a commitment, and a robot leaving (its reply still sent) and coming back.
    def script(tick):
        moving = tick in (5, 6) or tick >= 9
        out = replies((MOTION.speed_mps, 1.0) if moving else (0.0, 0.0), r2_chatters=4 <= tick <= 6)
        if tick in (5, 6):  # as many packets, in another slot, then on another channel
            out["r2"] = dataclasses.replace(out["r2"], bursts=(Burst.message(2 if tick == 5 else 3, b"", 1),))
        for beacon in "ABC":
            out[beacon] = dataclasses.replace(out[beacon], tick=tick, until=FOREVER)
        out["r1"] = Reply("r1", tick, channel=1, until=2) if tick < 3 else Reply("r1", tick, channel=2, until=19)
        out["r2"] = dataclasses.replace(out["r2"], tick=tick, until=3 if tick < 4 else tick)
        if tick >= 8:  # back: r2 listens to C and drives on, committed to the end
            out["r2"] = dataclasses.replace(out["r2"], channel=3, until=19)
        return out

    planned, drawn = [], []

    real_plan = DeliveryPlanner.plan

    def counted(planner, tx, rx, tick):
        planned.append(tick)
        return real_plan(planner, tx, rx, tick)

    real_noise = DeliveryPlan.noise

    def noise(plan, first_tick, ticks=1):
        drawn.append((first_tick, ticks))
        return real_noise(plan, first_tick, ticks)

    kept_world, fresh_world = World(scenario), World(scenario, cache=False)
    for tick in range(20):
        if tick == 7:
            kept_world.remove("r2"), fresh_world.remove("r2")
        if tick == 8:
            kept_world.rejoin("r2"), fresh_world.rejoin("r2")
        replies_now = script(tick)  # r2's reply of tick 7 too, when it is gone: ignored
        with mock.patch.object(DeliveryPlanner, "plan", counted), mock.patch.object(DeliveryPlan, "noise", noise):
            kept = kept_world.step(replies_now)
        assert_same_inboxes(kept, fresh_world.step(replies_now), tick)
    assert np.array_equal(kept_world.poses, fresh_world.poses)
    # Remade at the start, when r1 switches channel (3), when r2's chatter starts, moves and
    # stops (4, 5, 6, 7: it also leaves) and when it comes back to listen (8); kept through r2's
    # motion (9-19).
    assert planned == [0, 3, 4, 5, 6, 7, 8]
    # Noise for as long as everyone committed: ticks 0-2 (r1), one tick at a time while r2
    # commits to nothing, 7-19 once it has left (its return at 8 voids that plan), then 8-19.
    assert drawn == [(0, 3), (3, 1), (4, 1), (5, 1), (6, 1), (7, 13), (8, 12)]


@pytest.mark.parametrize(("scenario", "chatter_channel", "heard"), [
    (load_scenario(overrides=["channels=[1, 2, 3, 4]"]), 4, False), (SCENARIO, 2, True),
], ids=["chatter-unheard", "chatter-in-r1s-slot-sums"])
def test_powers_are_read_once_while_the_plans_robots_stand_still_and_again_once_one_moves(scenario, chatter_channel, heard):
    # r1 listens to A, committed, still. Ticks 0-9: r2 drives with its radio off and
    # sends nothing, so no reading depends on where it is: r1's powers are computed once and
    # read once, with the noise of all ten ticks. Ticks 10-19: r2 chatters as it drives, in
    # A's first slot; on a channel nobody hears (isolated packets) nothing changes, but next
    # to A's channel, with leak, r1's slot sums depend on where r2 is: powers and readings
    # every tick. Tick 20: r2 stops and falls silent; at 25 r1's new reply (the same channel)
    # starts it driving: tick 25 is read from the block, where r1 still is, then every tick
    # afresh. A twin world that makes everything afresh each tick gives the same inboxes.
    def script(tick):
        out = replies((MOTION.speed_mps, 1.0) if tick < 20 else (0.0, 0.0))
        for beacon in "ABC":
            out[beacon] = dataclasses.replace(out[beacon], tick=tick, until=FOREVER)
        until = 9 if tick < 10 else 19 if tick < 20 else 29
        out["r1"] = Reply("r1", tick, channel=1, until=until, command=(0.5, 0.0) if tick >= 25 else (0.0, 0.0))
        chatter = (Burst.message(chatter_channel, b""),) if 10 <= tick < 20 else ()
        out["r2"] = dataclasses.replace(out["r2"], tick=tick, bursts=chatter, until=until)
        return out

    powered, read = [], []
    real_powers, real_read = delivery_module.received_powers, delivery_module.read_powers

    def powers(*args):
        powered.append(kept_world.tick)
        return real_powers(*args)

    def reading(model, powers, normals):
        read.append((kept_world.tick, len(normals)))  # the ticks of noise read at once
        return real_read(model, powers, normals)

    kept_world, fresh_world = World(scenario), World(scenario, cache=False)
    r2_start = r2_pose(kept_world)
    for tick in range(30):
        replies_now = script(tick)
        with mock.patch("swarm.core.world.delivery.received_powers", side_effect=powers), mock.patch("swarm.core.world.delivery.read_powers", side_effect=reading):
            kept = kept_world.step(replies_now)
        assert_same_inboxes(kept, fresh_world.step(replies_now), tick)
        assert [(source.sender, source.count) for source in kept["r1"].sources] == [("A", 10)]
    assert not np.array_equal(r2_pose(kept_world)[:2], r2_start[:2])
    # Every still stretch is read to its end at once; a moving robot's, tick by tick.
    expected = [(0, 10), *([(t, 1) for t in range(10, 20)] if heard else [(10, 10)]), (20, 10), *[(t, 1) for t in range(26, 30)]]
    assert read == expected and powered == [t for t, _ in expected]


def test_inboxes_follow_sir_losses_that_come_and_go_within_one_plan():
    # r2 sends the same packet in B's first slot on B's channel every tick, driving to r1 and
    # back: below the SIR threshold of -3 dB that packet of B's is lost at r1, then heard again,
    # all under one plan. A tick with losses must not lend its inboxes' runs to another.
    scenario = load_scenario(overrides=["radio.sir_threshold_db=-3.0"])
    beacons = {rid: Reply(rid, 0, bursts=(Burst(ch, tuple(range(10)), "beacon", rid),), until=FOREVER)
               for rid, ch in (("A", 1), ("B", 2), ("C", 3))}
    listening = Reply("r1", 0, channel=2, until=FOREVER)
    kept_world, fresh_world = World(scenario), World(scenario, cache=False)
    heard_b = []
    for tick in range(240):
        v = MOTION.speed_mps if tick < 120 else -MOTION.speed_mps
        replies_now = {**beacons, "r1": listening, "r2": Reply("r2", tick, bursts=(Burst.message(2, b""),), command=(v, 0.0))}
        kept = kept_world.step(replies_now)
        assert_same_inboxes(kept, fresh_world.step(replies_now), tick)
        heard_b.append(sum(source.count for source in kept["r1"].sources if source.role == "B"))
    # B's packet in r2's slot: heard, lost on the way in, heard again (its other nine always).
    assert heard_b[0] == 10 and 9 in heard_b and heard_b[-1] == 10



def test_announced_coordinates_reach_the_inboxes_bit_for_bit_and_may_be_arrays():
    # Replies equal by == (0.0 == -0.0 == 0) put the same packets on air; the inboxes must still
    # carry exactly what each tick's bursts announce. Announcing an array is no error either.
    kept_world, fresh_world = World(load_scenario()), World(load_scenario(), cache=False)
    for tick, announced in enumerate([(0.0, 0.0, 0.0), (-0.0, 0.0, 0.0), (0, 0, 0), np.array([1.0, 2.0, 0.0]), (1.0, 2.0, 0.0)]):
        replies_now = {rid: Reply(rid, tick, bursts=(Burst(ch, tuple(range(10)), "beacon", rid, coordinates=announced),), until=FOREVER)
                       for rid, ch in (("A", 1), ("B", 2), ("C", 3))}
        replies_now.update(r1=Reply("r1", tick, channel=1, until=FOREVER), r2=Reply("r2", tick, channel=2, until=FOREVER))
        kept = kept_world.step(replies_now)
        assert repr(kept["r1"].coordinates["A"]) == repr(announced)
        assert_same_inboxes(kept, fresh_world.step(replies_now), tick)



def test_a_burst_of_another_kind_is_sent_at_its_own_power():
    # Same channel, same slot, every tick a new reply: only the kind changes, and with it the
    # transmit power (messages at a quarter of a beacon's here).
    scenario = load_scenario(overrides=["messages.tx_power=0.25"])
    kept_world, fresh_world = World(scenario), World(scenario, cache=False)
    for tick in range(4):
        burst = Burst.message(1, b"") if tick % 2 else Burst.beacon(1, (0,), "A")
        replies_now = {"A": Reply("A", tick, bursts=(burst,), until=FOREVER),
                       "r1": Reply("r1", tick, channel=1, until=FOREVER)}
        kept = kept_world.step(replies_now)
        assert_same_inboxes(kept, fresh_world.step(replies_now), tick)


def test_announced_arrays_that_print_alike_still_reach_the_inboxes_as_sent():
    # numpy rounds an array's repr: two announcements that print the same must still be told apart.
    kept_world = World(load_scenario())
    for tick, announced in enumerate([np.array([1.0, 2.0, 0.0]), np.array([1.0 + 1e-12, 2.0, 0.0])]):
        replies_now = {rid: Reply(rid, tick, bursts=(Burst(ch, tuple(range(10)), "beacon", rid, coordinates=announced),), until=FOREVER)
                       for rid, ch in (("A", 1), ("B", 2), ("C", 3))}
        replies_now.update(r1=Reply("r1", tick, channel=1, until=FOREVER), r2=Reply("r2", tick, channel=2, until=FOREVER))
        assert kept_world.step(replies_now)["r1"].coordinates["A"] is announced
