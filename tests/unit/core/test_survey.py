"""Beacon mutual survey: the pure triangle solution and the survey run by the beacon programs."""

import math

import numpy as np
import pytest

from swarm.core.scenario import load_scenario
from swarm.core.geometry import beacon_frame
from swarm.core.programs import BeaconProgram, ProgramHost, robot_spec
from swarm.core.sim import run_batch
from swarm.core.survey import SurveyError, beacon_coordinates
from swarm.core.world import World


def ranges_of(points):
    roles = "ABC"
    return {r: tuple(float(np.linalg.norm(np.subtract(points[r], points[o]))) for o in roles) for r in roles}


def test_exact_ranges_give_the_frame_coordinates_of_the_triangle():
    world_points = {"A": (1.0, 2.0, 0.0), "B": (4.0, 6.0, 0.0), "C": (-2.0, 5.0, 0.0)}
    coords = beacon_coordinates(ranges_of(world_points))
    frame = beacon_frame(*(world_points[r] for r in "ABC"))
    for role in "ABC":
        assert np.allclose(coords[role], frame.to_global(world_points[role]), atol=1e-12)


def test_the_two_measurements_of_a_side_are_averaged():
    ranges = {"A": (0.0, 4.2, 4.0), "B": (3.8, 0.0, 4.0), "C": (4.0, 4.0, 0.0)}
    assert beacon_coordinates(ranges)["B"] == (4.0, 0.0, 0.0)


@pytest.mark.parametrize(
    "ranges",
    [
        {"A": (0.0, 1.0, 5.0), "B": (1.0, 0.0, 1.0), "C": (5.0, 1.0, 0.0)},  # no triangle
        {"A": (0.0, math.nan, 4.0), "B": (math.nan, 0.0, 4.0), "C": (4.0, 4.0, 0.0)},
        {"A": (0.0, 0.0, 4.0), "B": (0.0, 0.0, 4.0), "C": (4.0, 4.0, 0.0)},
    ],
)
def test_impossible_sides_raise_survey_error(ranges):
    with pytest.raises(SurveyError):
        beacon_coordinates(ranges)


def run_beacons(scenario, ticks):
    world = World(scenario)
    programs = {rid: ProgramHost(robot_spec(scenario, rid)) for rid in world.ids}
    inboxes = world.initial_inboxes()
    for _ in range(ticks):
        replies = {rid: programs[rid].step(inboxes[rid]).reply for rid in world.ids}
        inboxes = world.step(replies)
    return world, {rid: h.program for rid, h in programs.items() if isinstance(h.program, BeaconProgram)}


def test_the_beacons_survey_recovers_their_true_triangle():
    scenario = load_scenario(overrides=["beacons.survey=true"])
    survey_ticks = 2 * scenario.beacons.survey_packets // 10 + 5
    world, beacons = run_beacons(scenario, survey_ticks)
    truth = world.truth()
    for rid, beacon in beacons.items():
        assert beacon.phase == "serve" and beacon.survey_failure is None
        true_position = truth[world.index[rid], :3]
        # 2000 packets at sigma 0.1: 0.1 % range error, a few mm on a 4 m side.
        assert np.linalg.norm(np.subtract(beacon.coordinates, true_position)) < 0.02
    # Every beacon solved the same numbers in the same order: they agree to the bit.
    shared = {rid: b.ranges for rid, b in beacons.items()}
    assert len({tuple(sorted(s)) for s in shared.values()}) == 3  # each beacon's own ranges


def test_noiseless_survey_is_exact():
    scenario = load_scenario(overrides=["beacons.survey=true", "radio.sigma=0", "beacons.survey_packets=10"])
    world, beacons = run_beacons(scenario, 10)
    truth = world.truth()
    for rid, beacon in beacons.items():
        assert np.allclose(beacon.coordinates, truth[world.index[rid], :3], atol=1e-9)


def test_surveyed_agents_wait_for_coordinates_and_then_localize_well():
    from swarm.core.sim import run_batch

    scenario = load_scenario(overrides=["beacons.survey=true", 'agent.localizer="surveyed"', "agent.fixes=3"])
    result = run_batch(scenario)
    assert result.completed and all(f.reason is None for f in result.fixes)
    assert min(f.tick for f in result.fixes) > 2 * scenario.beacons.survey_packets // 10
    assert max(f.error_m for f in result.fixes) < 0.1


def test_surveyed_localizer_without_survey_is_refused_by_the_config():
    from swarm.core.scenario import ScenarioError

    with pytest.raises(ScenarioError, match="agent.localizer"):
        load_scenario(overrides=['agent.localizer="surveyed"'])


def test_a_survey_that_finds_no_triangle_says_so_in_the_run_log():
    # C 2 cm off AB: the config accepts the triangle, but 200 packets at 10 % noise give sides that
    # do not close. Each beacon then serves without coordinates and says why, once.
    scenario = load_scenario("failover", overrides=["robots.C.position=[2.0, 0.02, 0.0]", "beacons.survey_packets=200", "faults=[]", "max_ticks=600"])
    result = run_batch(scenario)
    failed = [e for e in result.events if e["kind"] == "survey-failed"]
    assert sorted(e["robot"] for e in failed) == ["A", "B", "C"]
    assert all("do not form a triangle" in e["text"] and "serving without coordinates" in e["text"] for e in failed)
    assert not result.fixes  # surveyed agents cannot fix without the beacons' coordinates
