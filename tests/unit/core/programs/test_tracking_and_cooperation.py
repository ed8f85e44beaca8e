"""The tracking agent and the cooperative agent, driven by the batch simulator."""

import numpy as np

from swarm.core.programs.cooperative import decode_message, encode_message
from swarm.core.scenario import load_scenario
from swarm.core.sim import run_batch


def test_the_tracking_agent_drives_and_publishes_poses_with_covariance_at_its_rate():
    scenario = load_scenario("tracking", ["agent.params.duration_s=4.0"])
    result = run_batch(scenario)
    assert result.completed and not result.refused
    for robot in ("r1", "r2", "r3"):
        mine = [f for f in result.fixes if f.robot == robot]
        first, tracked = mine[0], mine[1:]
        assert first.method == "surveyed" and {f.method for f in tracked} == {"tracking"}
        assert [b.tick - a.tick for a, b in zip(mine, mine[1:])] == [5] * len(tracked)  # 20 Hz at 10 ms
        assert len(tracked) == 4.0 * 20 - 1  # one every 5 ticks of the 400 after its first fix
        travelled = np.hypot(*np.subtract(tracked[-1].truth[:2], first.truth[:2]))
        assert travelled > 0.3  # it drove
        errors = np.array([[f.estimate[0] - f.truth[0], f.estimate[1] - f.truth[1], f.heading_error_rad] for f in tracked])
        nees = [e @ np.linalg.solve(np.asarray(f.covariance)[np.ix_([0, 1, 3], [0, 1, 3])], e) for e, f in zip(errors, tracked)]
        assert np.sqrt(np.mean(np.sum(errors[:, :2] ** 2, axis=1))) < 0.02  # a few mm against 10 % noise
        assert 0.3 < np.mean(nees) / 3 < 2.0  # its covariance tells its error


def test_the_tracking_agent_says_it_needs_the_beacons_coordinates_and_stops():
    result = run_batch(load_scenario("tracking", ["beacons.coordinates={}", 'agent.localizer="ml"']))
    assert result.completed and not result.fixes
    assert {e["kind"] for e in result.events if e["robot"] == "r1"} == {"tracking-unavailable"}


def test_a_message_carries_the_estimate_and_what_its_sender_heard_and_junk_is_none():
    position, covariance = np.array([1.5, -2.25]), np.array([[0.01, 0.002], [0.002, 0.03]])
    estimate, heard = decode_message(encode_message((position, covariance), [(3, 120, 0.0625), (7, 40, 0.5)]))
    assert np.array_equal(estimate[0], position) and np.array_equal(estimate[1], covariance)
    assert heard == {3: (120, 0.0625), 7: (40, 0.5)}
    assert decode_message(encode_message(None, [(1, 2, 0.25)])) == (None, {1: (2, 0.25)})  # no position yet
    assert decode_message(b"junk") is None and decode_message(encode_message(None, [])[:-1]) is None


def test_neighbours_carry_the_frame_beyond_the_beacons_range():
    together = run_batch(load_scenario("cooperative"))
    alone = run_batch(load_scenario("cooperative", ["agent.params.cooperate=false"]))
    localized = {f.robot for f in together.fixes if f.reason is None}
    by_beacons = {f.robot for f in alone.fixes if f.reason is None}
    assert by_beacons < localized and len(by_beacons) <= 10 and len(localized) >= 28  # of 30
    used = [e["text"] for e in together.events if e["kind"] == "cooperative-fix"]
    assert any("used a" in text for text in used)  # some fixes used neighbours, not only A, B, C
    assert alone.links == together.links  # the same messages; only the solver's use of them differs
    last = {}
    for f in together.fixes:
        last[f.robot] = f
    assert np.sqrt(np.mean([f.error_m ** 2 for f in last.values()])) < 0.1
