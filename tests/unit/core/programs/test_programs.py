"""Robot programs as pure state machines: what an agent does tick by tick."""

import math

import numpy as np

from swarm.core.scenario import load_scenario
from swarm.core.messages import RADIO_OFF, Inbox, Source
from swarm.core.programs import AgentProgram, BeaconProgram, ProgramHost, packets_in_tick, robot_spec
from swarm.core.sim import run_batch
from swarm.core.world import World


def test_packet_schedule_spreads_fractional_rates_exactly():
    assert [packets_in_tick(1000.0, 0.01, k) for k in range(3)] == [10, 10, 10]
    assert sum(packets_in_tick(250.0, 0.01, k) for k in range(400)) == 1000
    assert sorted({packets_in_tick(250.0, 0.01, k) for k in range(400)}) == [2, 3]


def drive(scenario, ticks):
    world = World(scenario)
    programs = {rid: ProgramHost(robot_spec(scenario, rid)) for rid in world.ids}
    inboxes = world.initial_inboxes()
    log = []
    for _ in range(ticks):
        replies = {}
        for rid, program in programs.items():
            step = program.step(inboxes[rid])
            replies[rid] = step.reply
            log.append((world.tick, rid, step.reply, step.pose))
        inboxes = world.step(replies)
    return world, programs, log


def test_an_agent_never_listens_in_a_tick_it_moves_in():
    scenario = load_scenario(overrides=["agent.fixes=4"])
    _, _, log = drive(scenario, 1500)
    moving = [(t, rid, r) for t, rid, r, _ in log if r.command != (0.0, 0.0)]
    assert moving, "the agents never moved"
    assert all(reply.channel == RADIO_OFF for _, _, reply in moving)


def test_an_agent_cycles_through_the_beacon_channels_in_order_then_fixes():
    scenario = load_scenario()
    _, _, log = drive(scenario, 31)
    channels = [r.channel for t, rid, r, _ in log if rid == "r1"]
    assert channels[:30] == [1] * 10 + [2] * 10 + [3] * 10
    poses = [(t, p) for t, rid, _, p in log if rid == "r1" and p is not None]
    assert [t for t, _ in poses] == [30] and poses[0][1].fix.ok


def test_random_moves_never_exceed_the_step_cap():
    scenario = load_scenario(overrides=["agent.motion.max_step_m=0.5", "agent.fixes=6", "radio.sigma=0.4"])
    world, _, log = drive(scenario, 2000)
    dt = scenario.dt_s
    travelled = {}
    fix_count = {}
    for _, rid, reply, pose in log:
        if pose is not None:
            fix_count[rid] = fix_count.get(rid, 0) + 1
        key = (rid, fix_count.get(rid, 0))
        travelled[key] = travelled.get(key, 0.0) + reply.command[0] * dt
    assert max(travelled.values()) <= 0.5 + 1e-9


def test_bad_readings_are_counted_not_averaged():
    spec = robot_spec(load_scenario(), "r1")
    agent = AgentProgram(spec)
    readings = np.full((10, 5), 0.1)
    readings[0, 2] = np.nan
    readings[1, 0] = np.inf
    agent.step(Inbox(tick=1, channel=1, sources=(Source("A", "A", 10),), readings=readings))
    acc = agent.listening.accumulators["A"]
    assert agent.listening.rejected_readings == 2
    assert acc.count.tolist() == [9, 10, 9, 10, 10]
    assert np.allclose(acc.total / acc.count, 0.1)


def test_wrongly_shaped_readings_are_rejected():
    agent = AgentProgram(robot_spec(load_scenario(), "r1"))
    agent.step(Inbox(tick=1, channel=1, sources=(Source("A", "A", 1),), readings=np.ones((1, 3))))
    assert agent.rejected_readings == 3 and agent.listening.accumulators["A"].count.sum() == 0


def test_a_beacon_counts_the_readings_it_cannot_use_when_surveying_and_locating_itself():
    scenario = load_scenario("failover")
    surveying = BeaconProgram(robot_spec(scenario, "A"))  # measures B first, at its centre receiver
    bad = np.ones((2, 5))
    bad[0, surveying._centre] = np.nan
    surveying.step(Inbox(tick=1, channel=2, sources=(Source("B", "B", 2), Source("B", "B", 1)),
                         readings=np.concatenate([bad, np.ones((1, 5))]).reshape(3, 5)))
    surveying.step(Inbox(tick=2, channel=2, sources=(Source("B", "B", 1),), readings=np.ones((1, 3))))
    assert surveying.rejected_readings == 1 + 3

    # An agent elected beacon B locates itself from A and C: its readings count as the agent's.
    agent = AgentProgram(robot_spec(scenario, "r1"))
    agent.state.dead_reckoning = np.array([1.0, 1.0, 0.0, 0.3])
    agent.step(Inbox(tick=5, lost=("B",)))
    assert agent.successor is not None and agent.successor.phase == "locate"
    agent.step(Inbox(tick=6, channel=1, sources=(Source("A", "A", 1), Source("A", "A", 1)),
                     readings=np.array([[np.inf, 1, 1, 1, 1], [1, 1, 1, 1, 1.0]]), coordinates={"A": (0.0, 0.0, 0.0)}))
    agent.step(Inbox(tick=7, channel=1, sources=(Source("A", "A", 1),), readings=np.ones((1, 2)), coordinates={"A": (0.0, 0.0, 0.0)}))
    assert agent.rejected_readings == 1 + 2


def test_static_agents_do_not_move():
    scenario = load_scenario(overrides=['agent.motion.mode="static"', "agent.fixes=3"])
    world, _, log = drive(scenario, 400)
    assert sum(pose is not None for *_, pose in log) == 6  # both agents made their three fixes
    assert all(reply.command == (0.0, 0.0) for _, _, reply, _ in log)
    for robot in scenario.robots:
        assert tuple(world.poses[world.index[robot.id], :3]) == robot.position


def test_line_agents_move_straight():
    scenario = load_scenario(overrides=['agent.motion.mode="line"', "agent.motion.step_m=0.5", "agent.fixes=3"])
    world, _, _ = drive(scenario, 400)
    start = {r.id: r for r in scenario.robots}
    for rid in ("r1", "r2"):
        pose = world.poses[world.index[rid]]
        heading = math.radians(start[rid].heading_deg)
        moved = pose[:2] - np.array(start[rid].position[:2])
        assert np.isclose(np.linalg.norm(moved), 1.0)  # two 0.5 m steps after fixes 1 and 2
        assert np.allclose(moved / np.linalg.norm(moved), [math.cos(heading), math.sin(heading)])


def test_commitments_are_kept_and_tight():
    scenario = load_scenario(overrides=["agent.fixes=3"])
    _, _, log = drive(scenario, 900)
    by_robot = {}
    for tick, rid, reply, _ in log:
        by_robot.setdefault(rid, []).append(reply)
    for rid, replies in by_robot.items():
        promise = None
        for reply in replies:
            if promise is not None and promise.committed_until >= reply.tick:
                assert reply.acts_as(promise), (rid, reply.tick, promise)
            else:
                promise = reply
    agent = by_robot["r1"]
    # K = 100 at 10 packets a tick: the first reply cannot change before tick 10.
    assert agent[0].until == 9 and agent[10].channel != agent[9].channel
    assert all(r.until >= 2**40 for r in by_robot["A"])  # a beacon serving commits for good
    moving = [r for r in agent if r.command != (0.0, 0.0)]
    assert moving and max(r.until - r.tick for r in moving) > 10  # a whole segment at once


def test_chatter_commits_to_nothing():
    scenario = load_scenario(overrides=["chatter.enabled=true", "agent.fixes=2"])
    _, _, log = drive(scenario, 100)
    assert all(r.until <= r.tick for _, rid, r, _ in log if rid.startswith("r"))


def test_a_second_lost_beacon_goes_to_an_agent_that_holds_no_role_yet():
    # r1 (smallest id) takes B; when C leaves too, r1 already stands in for B: r2 takes C, and
    # r3 goes on localizing against A, r1 and r2.
    scenario = load_scenario("failover", overrides=[
        "agent.fixes=20", "max_ticks=8000",
        'faults=[{tick=1500, action="kill", target="B"}, {tick=2500, action="kill", target="C"}]',
    ])
    result = run_batch(scenario)
    changes = [(e["robot"], e["text"]) for e in result.events if e["kind"] == "role-change"]
    assert changes == [("r1", "r1 became beacon B"), ("r2", "r2 became beacon C")]
    assert not [e for e in result.events if e["kind"] == "failover-failed"]
    late = [f for f in result.fixes if f.tick > 2500]
    assert {f.robot for f in late} == {"r3"} and all(f.reason is None for f in late)
    assert result.completed


def test_an_agent_says_so_when_no_agent_is_left_to_take_a_lost_role():
    agent = AgentProgram(robot_spec(load_scenario("failover"), "r1"))
    agent.live_beacons = {"A": "r1", "B": "r2", "C": "r3"}  # every agent already holds a role
    step = agent.step(Inbox(tick=5, lost=("r2",)))
    assert ("failover-failed", "r1: no agent is left to take beacon B") in step.events
    assert agent.successor is None and agent.live_beacons["B"] is None
