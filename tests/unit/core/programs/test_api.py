"""The robot-program API, driven by the batch simulator: what a program is handed, what of its
actions is carried out, what is refused and counted, and how it is loaded."""

import importlib.metadata
from pathlib import Path

import numpy as np
import pytest

import swarm
from swarm.core import plugins
from swarm.core.messages import RADIO_OFF, Inbox, Source
from swarm.core.programs import REFUSALS, Action, ProgramHost, robot_spec
from swarm.core.scenario import ScenarioError, load_scenario, scenario_text
from swarm.core.sim import run_batch
from swarm.core.world import World

FEW = ["agent.fixes=2"]


def scenario_with(program: str, params: str = "{}", more=()):
    return load_scenario(overrides=[f'agent.program="{program}"', f"agent.params={params}", *FEW, *more])


def host(program="helpers.programs:Idle", params="{}", robot="r1", more=()):
    return ProgramHost(robot_spec(scenario_with(program, params, more), robot))


def test_the_inbox_reads_packets_by_sender_and_role_and_averages_finite_readings():
    readings = np.array([[1.0, 2.0], [3.0, np.nan], [5.0, 6.0], [7.0, 8.0]])
    inbox = Inbox(4, 1, (Source("A", "A", 2), Source("r2", "", 1, b"hi"), Source("A", "A", 1)), readings)
    assert inbox.packets(role="A").tolist()[0] == [1.0, 2.0] and len(inbox.packets(role="A")) == 3
    assert inbox.packets("r2").tolist() == [[5.0, 6.0]]
    assert inbox.packets("nobody").shape == (0, 2)
    mean, count = inbox.mean(role="A")
    assert mean.tolist() == [11.0 / 3, 5.0] and count.tolist() == [3, 2]
    assert inbox.senders == ("A", "A", "r2", "A")
    (message,) = inbox.messages
    assert (message.sender, message.payload, message.readings.tolist()) == ("r2", b"hi", [5.0, 6.0])
    empty_mean, empty_count = Inbox(5, 1, (), np.zeros((0, 2))).mean()
    assert np.isnan(empty_mean).all() and empty_count.tolist() == [0, 0]


def test_an_action_becomes_the_reply_and_none_repeats_it():
    h = host()
    first = h.step(Inbox(0)).reply
    assert (first.channel, first.command, first.done, first.until) == (RADIO_OFF, (0.0, 0.0), True, swarm.FOREVER)
    again = h.step(Inbox(1)).reply
    assert again.tick == 1 and again.acts_as(first) and h.refused == {}


def test_keep_publishes_within_a_commitment_and_a_changed_action_is_refused():
    class Committed(swarm.Program):
        def step(self, inbox):
            if inbox.tick == 0:
                return Action(listen=1, until=5)
            if inbox.tick == 2:
                return Action(keep=True, events=[("note", "still listening")], pose=swarm.Fix("mine", np.zeros(3), 0.0))
            return Action(listen=2)  # a change within the commitment on ticks 1, 3, 4, 5

    h = ProgramHost(robot_spec(load_scenario(), "r1"), Committed(robot_spec(load_scenario(), "r1")))
    steps = [h.step(Inbox(k)) for k in range(8)]
    assert [s.reply.channel for s in steps] == [1] * 6 + [2, 2]  # refused until tick 5, then taken
    assert h.refused == {"broken-commitment": 4}
    assert steps[2].events == (("note", "still listening"),) and steps[2].pose.index == 0
    assert steps[6].reply.fixes == 1


@pytest.mark.parametrize(("what", "refusal"), [
    ("unknown-channel", "unknown-channel"), ("beyond-limits", "beyond-limits"), ("not-finite", "beyond-limits"),
    ("oversize-message", "oversize-message"), ("bad-slot", "bad-transmission"), ("not-an-action", "bad-action"),
    ("broken-commitment", "broken-commitment"), ("bad-pose", "bad-pose"),
])
def test_what_a_robot_cannot_do_is_refused_counted_and_never_done(what, refusal):
    scenario = scenario_with("helpers.programs:Misbehaving", f'{{what = "{what}", ticks = 20}}')
    result = run_batch(scenario)
    assert result.completed and not result.failed
    assert set(result.refused) == {"r1", "r2"} and set(result.refused["r1"]) == {refusal} and refusal in REFUSALS
    expected = 20  # one a tick
    if what == "broken-commitment":
        # Tick k commits to channel 1 + k % 2 until k + 5: every odd tick changes what tick k - 1
        # committed to (10 refused), and the done action of ticks 20-23 changes what tick 18
        # committed to until 23 (4 more); tick 24's is taken, and the run ends.
        expected = 10 + 4
    assert result.refused["r1"][refusal] == expected
    assert result.links == {}  # no refused message went out
    if what == "bad-pose":
        assert [f.reason for f in result.fixes if f.robot == "r1"] == ["not-converged"] * 20


def test_a_refused_command_leaves_the_robot_where_it_stood():
    scenario = scenario_with("helpers.programs:Misbehaving", '{what = "beyond-limits", ticks = 20}')
    world = World(scenario)
    hosts = {rid: ProgramHost(robot_spec(scenario, rid)) for rid in world.ids}
    start = world.poses.copy()
    inboxes = world.initial_inboxes()
    for _ in range(20):
        inboxes = world.step({rid: h.step(inboxes[rid]).reply for rid, h in hosts.items()})
    assert np.array_equal(world.poses, start) and world.clamped == []


def test_a_program_that_raises_leaves_the_swarm_with_its_traceback_and_the_rest_goes_on():
    scenario = load_scenario(overrides=[*FEW, 'robots.r2.program="helpers.programs:Misbehaving"',
                                        'robots.r2.params={what = "raise", ticks = 40}'])
    result = run_batch(scenario)
    assert list(result.failed) == ["r2"] and "RuntimeError: the program's own bug" in result.failed["r2"]
    assert "step" in result.failed["r2"]  # the traceback, not just the message
    assert [e for e in result.events if e["kind"] == "program-failed"] == [
        {"tick": 40, "kind": "program-failed", "robot": "r2", "text": "RuntimeError: the program's own bug"}]
    assert result.completed and len([f for f in result.fixes if f.robot == "r1"]) == 2


def test_messages_reach_the_robots_tuned_to_their_channel_with_a_reading_per_receiver():
    scenario = load_scenario(overrides=['agent.program="helpers.programs:Chatty"', "agent.params={ticks = 5}",
                                        'robots.r2.params={slot = 1, ticks = 5}'])
    result = run_batch(scenario)
    heard = [e for e in result.events if e["kind"] == "heard"]
    # r1 hears r2's message of the tick before, and r2 r1's, at each of their 5 receivers.
    assert {e["text"] for e in heard if e["robot"] == "r1"} == {f"r2 r2:{k} 5" for k in range(5)}
    assert {e["text"] for e in heard if e["robot"] == "r2"} == {f"r1 r1:{k} 5" for k in range(5)}
    assert result.links == {("r1", "r2"): 5, ("r2", "r1"): 5}
    assert run_batch(scenario).events == result.events  # the same deliveries, run again


def test_a_programs_random_stream_is_seeded_by_run_and_robot():
    spec = robot_spec(load_scenario(), "r1")
    assert swarm.Program(spec).random.random() == swarm.Program(spec).random.random()
    other = robot_spec(load_scenario(), "r2")
    assert swarm.Program(spec).random.random() != swarm.Program(other).random.random()


def test_a_program_file_is_found_relative_to_its_scenario(tmp_path):
    (tmp_path / "mine.py").write_text("import swarm\n\nclass Mine(swarm.Program):\n"
                                      "    def step(self, inbox):\n        return swarm.Action(done=True)\n")
    scenario_file = tmp_path / "s.toml"
    scenario_file.write_text(scenario_text())
    scenario = load_scenario(scenario_file, ['agent.program="mine.py:Mine"'])
    assert scenario.agent.program == f"{tmp_path / 'mine.py'}:Mine"  # absolute: any process finds it
    assert run_batch(scenario).completed


@pytest.mark.parametrize(("override", "path", "problem"), [
    ('agent.program="nosuch_module_xyz:Robot"', "agent.program", "cannot import 'nosuch_module_xyz'"),
    ('agent.program="helpers.programs:Missing"', "agent.program", "'helpers.programs' has no 'Missing'"),
    ('agent.program="helpers.programs:NotAProgram"', "agent.program", "has no step(inbox) method"),
    ('agent.program="helpers.programs:not_a_class"', "agent.program", "is a function, not a class"),
    ('agent.program="helpers.programs"', "agent.program", "is not 'package.module:Name'"),
    ('agent.program="nofile.py:Robot"', "agent.program", "no such file"),
    ('robots.r2.program="helpers.programs:WithParams"', "robots[4].program", "missing a required argument: 'speed'"),
    ('agent.localizer="nosuch"', "agent.localizer", "unknown localizer 'nosuch'; known: ml, paper, surveyed"),
    ('agent.localizer="nosuch_module_xyz:estimate"', "agent.localizer", "cannot import 'nosuch_module_xyz'"),
    ('agent.localizer="helpers.programs:nearest_beacon"', "agent.localizer", "needs the beacons' coordinates"),
    ("agent.params={speed = 1.0}", "agent.params", "params are for a program"),
])
def test_a_program_or_localizer_that_cannot_be_loaded_is_named_with_its_key_path(override, path, problem):
    with pytest.raises(ScenarioError) as info:
        load_scenario(overrides=[override])
    assert info.value.path == path and problem in info.value.problem


def test_bad_params_are_named_before_anything_runs():
    with pytest.raises(ScenarioError, match=r"agent\.program: WithParams\(spec, \*\*params\) does not take these params: "
                                            r"got an unexpected keyword argument 'sped'"):
        load_scenario(overrides=['agent.program="helpers.programs:WithParams"', "agent.params={speed = 1.0, sped = 1.0}"])


def test_localizers_are_found_by_module_function_and_by_entry_point(monkeypatch):
    scenario = load_scenario(overrides=['agent.localizer="helpers.programs:nearest_beacon"', "beacons.survey=true",
                                        "beacons.survey_packets=50", "agent.fixes=1"])
    fixes = run_batch(scenario).fixes
    assert {f.method for f in fixes} == {"nearest-beacon"} and all(f.reason is None for f in fixes)

    mine = importlib.metadata.EntryPoint("nearest", "helpers.programs:nearest_beacon", plugins.LOCALIZER_GROUP)
    installed = importlib.metadata.entry_points

    def with_mine(**selection):
        found = installed(**selection)
        return [*found, mine] if selection.get("group") == plugins.LOCALIZER_GROUP else found

    monkeypatch.setattr(importlib.metadata, "entry_points", with_mine)
    plugins.installed_localizers.cache_clear()  # read once per process: read them again
    try:
        assert plugins.load_localizer("nearest") is plugins.load_localizer("helpers.programs:nearest_beacon")
        assert load_scenario(overrides=['agent.localizer="nearest"', "beacons.survey=true"]).agent.localizer == "nearest"
    finally:
        monkeypatch.undo()
        plugins.installed_localizers.cache_clear()
    assert "nearest" not in plugins.installed_localizers()


def test_the_built_in_localizers_are_entry_points_of_the_installed_package():
    names = {entry.name for entry in importlib.metadata.entry_points(group=plugins.LOCALIZER_GROUP)}
    assert {"paper", "ml", "surveyed"} <= names
    for name in ("paper", "ml", "surveyed"):
        assert plugins.load_localizer(name) is swarm.get_estimator(name)


def test_the_benchmarks_user_agent_on_the_public_api_gives_the_built_in_agents_fixes():
    # tools/programs/static_agent.py is what bench_runtime --program measures against the built-in agent.
    path = Path(__file__).resolve().parents[4] / "tools" / "programs" / "static_agent.py"
    static = ['agent.motion.mode="static"', "agent.fixes=1000000", "max_ticks=400"]
    builtin = run_batch(load_scenario(overrides=static)).fixes
    user = run_batch(load_scenario(overrides=[*static, f'agent.program="{path}:StaticAgent"'])).fixes
    assert len(builtin) == 2 * (400 // 30) and [f.to_dict() for f in user] == [f.to_dict() for f in builtin]


def test_a_change_of_membership_frees_the_program_to_react_and_none_still_repeats_its_action():
    class Listening(swarm.Program):
        def __init__(self, spec, react: bool):
            super().__init__(spec)
            self.react, self.seen = react, []

        def step(self, inbox):
            self.seen.append(self.committed_until)
            if inbox.tick == 0:
                return Action(listen=1, until=10)
            if inbox.lost and self.react:
                return Action(listen=2)
            return None

    spec = robot_spec(load_scenario(), "r1")
    for react, channels in ((False, [1, 1, 1]), (True, [1, 2, 2])):
        program = Listening(spec, react)
        h = ProgramHost(spec, program)
        steps = [h.step(Inbox(0)), h.step(Inbox(1)), h.step(Inbox(2, lost=("r2",))), h.step(Inbox(3))]
        assert [s.reply.channel for s in steps[1:]] == channels and h.refused == {}
        assert program.seen == [-1, 10, -1, 10 if not react else 2]  # -1: free to act on the lost tick


def test_an_action_of_the_wrong_shapes_is_refused_in_parts_never_a_crash():
    class Sloppy(swarm.Program):
        def step(self, inbox):
            return [
                Action(transmit=swarm.Burst.message(1, b"one")),  # one burst, not a tuple: taken
                Action(transmit=42), Action(events="text"), Action(drive="fast"), Action(until=1.5),
                Action(listen=True), Action(pose="here"),
            ][inbox.tick]

    spec = robot_spec(load_scenario(), "r1")
    h = ProgramHost(spec, Sloppy(spec))
    steps = [h.step(Inbox(k)) for k in range(7)]
    assert steps[0].reply.bursts == (swarm.Burst.message(1, b"one"),)
    assert h.refused == {"bad-transmission": 1, "bad-action": 3, "unknown-channel": 1, "bad-pose": 1}
    assert steps[6].pose.fix.reason == "not-converged"  # published as a failed fix, with the reason
