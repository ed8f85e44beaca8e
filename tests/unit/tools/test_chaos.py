"""tools/chaos.py: seeded schedules, and every invariant check on hand-made runs (each shown
to pass a clean run and to flag the violation it is there for)."""

from __future__ import annotations

import dataclasses

import pytest

from helpers.tools import load_tool
from swarm.core.scenario import load_scenario
from swarm.wire.keys import Keys

chaos = load_tool("chaos")
Fault = chaos.Fault
SCENARIO = load_scenario(chaos.SCENARIO, chaos.BASE_OVERRIDES)
NAMES = ["router", "recorder", "medium", "A", "B", "C", "r1", "r2", "r3", "spawner-0"]


def fix(robot, tick, error=0.01):
    return {"robot": robot, "tick": tick, "index": 0, "error_m": error, "estimate": [1.0, 1.0, 0.0]}


FIXES = [fix("r1", 432), fix("r2", 432), fix("r3", 432), fix("r2", 700), fix("r3", 900)]


def facts(schedule=(), summary=None, **changes):
    """A clean run of ``schedule`` (every process exited 0, the recording and the batch hold every
    fix), with ``summary`` entries and fields replaced."""
    base = {
        "state": "finished", "crashed": [], "restarted": [], "events": [], "fixes": list(FIXES),
        "processes": [{"name": n, "kind": "robot", "pid": 100 + i, "exit_code": 0} for i, n in enumerate(NAMES)],
        "rejections": {}, "rejections_by_source": {},
    }
    base.update(summary or {})
    made = chaos.RunFacts(
        scenario=SCENARIO, schedule=list(schedule), summary=base,
        recording=chaos.Recording(True, "", {(f["robot"], f["tick"]) for f in FIXES}),
        batch_fixes=list(FIXES), tree={100 + i: "python -m swarm.cli x" for i in range(len(NAMES))},
        survivors={}, launcher_code=0, injection=chaos.Injection(connected=True),
    )
    return dataclasses.replace(made, **changes)


def exited(codes: dict) -> list[dict]:
    return [{"name": n, "kind": "robot", "pid": 100 + i, "exit_code": codes.get(n, 0)} for i, n in enumerate(NAMES)]


def test_a_clean_run_violates_nothing():
    assert chaos.violations(facts()) == []


# --- schedules -----------------------------------------------------------------------------------


def test_the_same_seed_gives_the_same_schedule_and_others_differ():
    schedules = [chaos.draw_schedule(seed, SCENARIO) for seed in range(20)]
    assert schedules[:5] == [chaos.draw_schedule(seed, SCENARIO) for seed in range(5)]
    assert len({tuple(s) for s in schedules}) == 20


@pytest.mark.parametrize("seed", range(40))
def test_a_schedule_has_at_least_three_faults_within_the_rules(seed):
    schedule = chaos.draw_schedule(seed, SCENARIO)
    assert len(schedule) >= 3 and schedule == sorted(schedule, key=lambda f: (f.tick, f.action, f.target))
    beacons, agents = {"A", "B", "C"}, {"r1", "r2", "r3"}
    hit = [f.target for f in schedule if f.action in ("kill", "pause", "cut")]
    assert len(hit) == len(set(hit))
    assert sum(t in beacons for t in hit) <= 1 and sum(t in agents for t in hit) <= 1
    assert all(f.target in agents for f in schedule if f.action == "cut")
    for pause in (f for f in schedule if f.action in ("pause", "cut")):
        undo = "resume" if pause.action == "pause" else "restore"
        assert any(f.action == undo and f.target == pause.target and f.tick > pause.tick for f in schedule)
    restarts = [f.tick for f in schedule if f.action == "restart"]
    assert not (restarts and any(f.action == "cut" for f in schedule))
    for f in schedule:
        if f.action in chaos.INJECTIONS:
            assert all(abs(f.tick - t) >= chaos.RESTART_CLEARANCE for t in restarts)


def test_without_namespaces_no_link_cut_is_drawn():
    kinds = tuple(k for k in chaos.KINDS if k != "link-cut")
    assert not any(f.action == "cut" for seed in range(40) for f in chaos.draw_schedule(seed, SCENARIO, kinds))


def test_the_faults_override_holds_the_scenario_actions_only_and_names_a_cut_host():
    schedule = [Fault(500, "kill", "B"), Fault(600, "garbage", "r1"), Fault(700, "cut", "r2"), Fault(900, "restore", "r2")]
    text = chaos.faults_override(schedule, {"r2": "h2"})
    assert text == ('faults=[{tick = 500, action = "kill", target = "B"}, {tick = 700, action = "cut", target = "h2"}, '
                    '{tick = 900, action = "restore", target = "h2"}]')
    scenario = load_scenario(chaos.SCENARIO, chaos.run_overrides(3, schedule[:2]))
    assert [(f.tick, f.action, f.target) for f in scenario.faults] == [(500, "kill", "B")] and scenario.seed == 3


def test_only_a_run_whose_router_restarts_gets_a_reconnect_grace():
    # The grace also delays noticing a killed beacon: its failover came after the run's end.
    assert load_scenario(chaos.SCENARIO, chaos.run_overrides(3, [Fault(500, "kill", "B")])).reconnect_grace_ms == 0
    restart = chaos.run_overrides(3, [Fault(500, "kill", "B"), Fault(700, "restart", "router")])
    assert load_scenario(chaos.SCENARIO, restart).reconnect_grace_ms == 8000


def test_forged_messages_come_from_the_last_agent_no_fault_hits():
    assert chaos.forger(SCENARIO, [Fault(500, "kill", "B")]) == "r3"
    assert chaos.forger(SCENARIO, [Fault(500, "pause", "r3"), Fault(900, "resume", "r3")]) == "r2"


def test_each_injected_message_names_who_must_count_it():
    keys = Keys("run1")
    garbage = chaos.injection_payloads(Fault(600, "garbage", "r2"), keys, SCENARIO, "r3")
    assert [(key, counted) for key, _, counted in garbage] == [
        (keys.reply("r2"), [("medium", "malformed")]), (keys.rx("r2"), [("r2", "malformed")]),
        (keys.pose("r2"), [("medium", "malformed")]),
        (keys.fix("r2"), [("launcher", "malformed"), ("recorder", "malformed")]),
        (keys.event("r2"), [("launcher", "malformed"), ("recorder", "malformed")])]
    forged = chaos.injection_payloads(Fault(600, "forged", "A"), keys, SCENARIO, "r2")
    assert [(key, [kind for _, kind in counted]) for key, _, counted in forged] == [
        (keys.tx(1, "r2"), ["impersonation"]), (keys.tx(1, "A"), ["mismatch"]), (keys.reply("r2"), ["mismatch"]),
        (keys.reply(chaos.GHOST), ["unknown-robot"]), (keys.pose("r2"), ["mismatch"]),
        (keys.fix("r2"), ["mismatch", "mismatch"]), (keys.event("r2"), ["mismatch", "mismatch"])]
    # Drawn in the name of the sender itself, it forges the first other robot's.
    own = chaos.injection_payloads(Fault(600, "forged", "r2"), keys, SCENARIO, "r2")
    assert own[1][0] == keys.tx(1, "A") and own[2][0] == keys.reply("r2")


# --- each check flags what it is there for ------------------------------------------------------


def test_exits_a_missing_code_an_unexplained_crash_and_a_pid_the_summary_lacks_are_flagged():
    assert chaos.check_exits_accounted(facts([Fault(500, "kill", "r1")], {
        "processes": exited({"r1": -9}), "crashed": [{"name": "r1", "kind": "robot", "exit_code": -9}]})) == []
    missing = chaos.check_exits_accounted(facts(summary={"processes": exited({"medium": None})}))
    assert any("medium" in v and "no exit code" in v for v in missing)
    crash = chaos.check_exits_accounted(facts(summary={"processes": exited({"r2": 7}),
                                                      "crashed": [{"name": "r2", "kind": "robot", "exit_code": 7}]}))
    assert any("r2 crashed with no fault" in v for v in crash) and any("r2 (no fault" in v for v in crash)
    unlisted = chaos.check_exits_accounted(facts(tree={999: "python -m swarm.cli robot"}))
    assert any("pid 999" in v for v in unlisted)
    killed_quietly = chaos.check_exits_accounted(facts([Fault(500, "kill", "r1")]))
    assert any("r1 was killed yet exited with code 0" in v for v in killed_quietly)
    restart = chaos.check_exits_accounted(facts([Fault(500, "restart", "router")]))
    assert any("1 router restarts scheduled, 0" in v for v in restart)


def test_a_process_that_outlives_the_launcher_is_flagged():
    assert chaos.check_nothing_left(facts()) == []
    assert chaos.check_nothing_left(facts(survivors={4242: "python -m swarm.cli spawner"})) == [
        "pid 4242 (python -m swarm.cli spawner) still ran after the launcher exited"]


def test_a_recording_that_fails_verify_or_lacks_a_fix_is_flagged():
    bad = facts(recording=chaos.Recording(False, "Missing RRD footer", {(f["robot"], f["tick"]) for f in FIXES}))
    assert any("does not verify" in v and "footer" in v for v in chaos.check_recording(bad))
    short = facts(recording=chaos.Recording(True, "", {("r1", 432)}))
    assert any("4 fixes of the summary are not in the recording" in v for v in chaos.check_recording(short))
    assert chaos.check_recording(facts(recording=chaos.Recording(True, "", None))) == ["the recording cannot be read back"]


def test_a_killed_recorder_owes_only_the_fixes_older_than_its_death():
    held = {(f["robot"], f["tick"]) for f in FIXES if f["tick"] < 500}
    kill = Fault(790, "kill", "recorder")
    landed = {"events": [{"tick": 800, "kind": "fault", "robot": "recorder", "text": "kill at tick 800"}]}
    assert chaos.recorder_death_tick(facts([kill])) == 790 - 300  # 1.5 wall seconds at 2x real time
    assert chaos.recorder_death_tick(facts([kill], landed)) == 800 - 300  # where the kill landed
    assert chaos.check_recording(facts([kill], landed, recording=chaos.Recording(True, "", held))) == []
    early = {("r1", 432)}
    assert chaos.check_recording(facts([kill], landed, recording=chaos.Recording(True, "", early))) == [
        "2 fixes of the summary are not in the recording: [('r2', 432), ('r3', 432)]"]


def test_an_untouched_agent_whose_fixes_differ_from_the_batch_is_flagged_a_touched_one_is_not():
    changed = [dict(f, error_m=0.5) if (f["robot"], f["tick"]) == ("r2", 700) else f for f in FIXES]
    assert any("r2's fix at tick 700 differs" in v for v in chaos.check_untouched_match_batch(facts(batch_fixes=changed)))
    assert chaos.check_untouched_match_batch(facts([Fault(650, "pause", "r2"), Fault(1100, "resume", "r2")],
                                                   batch_fixes=changed)) == []
    lost = [f for f in FIXES if f["tick"] != 900]
    assert any("r3's fix at tick 900 is not one of the batch" in v for v in chaos.check_untouched_match_batch(facts(batch_fixes=lost)))
    assert any("missing from the run" in v for v in chaos.check_untouched_match_batch(facts(summary={"fixes": lost})))


def test_after_a_beacon_fault_only_the_fixes_before_it_must_match_the_batch():
    changed = [dict(f, error_m=0.5) if f["tick"] >= 700 else f for f in FIXES]
    assert chaos.check_untouched_match_batch(facts([Fault(650, "kill", "B")], batch_fixes=changed)) == []
    assert chaos.check_untouched_match_batch(facts([Fault(650, "kill", "B")], batch_fixes=[dict(f, error_m=0.5) for f in FIXES]))


def injected(*expected):
    return chaos.Injection(connected=True, expected=list(expected))


def test_an_injected_message_nobody_counted_is_flagged():
    counted = {"rejections_by_source": {"medium": {"malformed": 2}, "launcher": {"mismatch": 1}},
               "rejections": {"malformed": 2, "mismatch": 1}}
    ok = facts(summary=counted, injection=injected(("medium", "malformed", 2), ("launcher", "mismatch", 1)))
    assert chaos.check_rejections_counted(ok) == []
    short = facts(summary=counted, injection=injected(("medium", "malformed", 3), ("r2", "malformed", 1)))
    assert chaos.check_rejections_counted(short) == [
        "medium counted 2 rejections of kind malformed, 3 were injected",
        "r2 counted 0 rejections of kind malformed, 1 were injected"]
    # A killed robot's counts die with it: not owed.
    assert chaos.check_rejections_counted(dataclasses.replace(short, schedule=[Fault(500, "kill", "r2")])) == [
        "medium counted 2 rejections of kind malformed, 3 were injected"]


def test_totals_that_do_not_add_up_and_a_believed_forged_count_are_flagged():
    wrong = facts(summary={"rejections_by_source": {"medium": {"malformed": 2}}, "rejections": {"malformed": 1}})
    assert any("not the sum over sources" in v for v in chaos.check_rejections_counted(wrong))
    believed = facts(summary={"rejections_by_source": {"r2": {chaos.FORGED_KIND: 1}}, "rejections": {chaos.FORGED_KIND: 1}})
    assert any("forged count" in v for v in chaos.check_rejections_counted(believed))


def test_a_refused_outside_client_passes_only_where_security_is_on():
    refused = chaos.Injection(connected=False, refused="Timeout")
    assert chaos.check_rejections_counted(facts(injection=refused, security_on=True)) == []
    assert chaos.check_rejections_counted(facts(injection=refused)) == [
        "the outside client could not connect though security is off: Timeout"]
    assert chaos.check_rejections_counted(facts(security_on=True)) == [
        "security is on, yet an outside client without credentials connected"]


def test_an_agent_out_of_the_original_frame_after_a_failover_is_flagged():
    change = {"events": [{"tick": 760, "kind": "role-change", "robot": "r1", "text": "became beacon B"}]}
    assert chaos.check_failover_frame(facts(summary=change)) == []
    off = {**change, "fixes": [*FIXES, fix("r2", 1000, error=2.4), fix("r1", 1100, error=3.0), fix("r3", 700, error=None)]}
    assert chaos.check_failover_frame(facts(summary=off)) == [
        "r2's fix at tick 1000 is 2.40 m off after r1 took over at tick 760: not in the original frame"]


def test_a_launcher_exit_code_that_does_not_match_the_run_is_flagged():
    crashed = {"crashed": [{"name": "B", "kind": "robot", "exit_code": -9}]}
    assert chaos.check_exit_code(facts([Fault(700, "kill", "B")], crashed, launcher_code=1)) == []
    says_ok = chaos.check_exit_code(facts([Fault(700, "kill", "B")], crashed, launcher_code=0))
    assert any("exited 0, expected 1" in v for v in says_ok) and any("killed, yet the launcher exited OK" in v for v in says_ok)
    assert chaos.check_exit_code(facts(launcher_code=1)) == [
        "the launcher exited 1, expected 0 (state finished, crashed [])"]
    assert chaos.expected_exit_code(facts(summary={"state": "incomplete"})) == 3
    assert chaos.expected_exit_code(facts(summary={"state": "aborted"})) == 1


def test_totals_count_runs_faults_by_action_and_violations():
    runs = [{"faults": [{"action": "kill"}, {"action": "pause"}], "violations": ["x"]},
            {"faults": [{"action": "kill"}], "violations": []}]
    assert chaos.totals(runs) == {"runs": 2, "faults": {"kill": 2, "pause": 1}, "violations": 1}


@pytest.mark.parametrize("argv", [["--runs", "0"], ["--seed", "-1"]])
def test_no_run_or_a_negative_seed_is_refused(argv, capsys):
    with pytest.raises(SystemExit) as exit_info:
        chaos.main(argv)
    assert exit_info.value.code == 2 and "--runs >= 1" in capsys.readouterr().err


def test_a_json_output_it_cannot_write_is_refused_up_front(tmp_path, capsys):
    with pytest.raises(SystemExit) as exit_info:
        chaos.main(["--json", str(tmp_path / "nodir" / "out.json")])
    assert exit_info.value.code == 2 and "does not exist" in capsys.readouterr().err


def test_a_run_that_hung_or_did_not_finish_is_flagged_and_owes_exit_130_when_stopped():
    hung = facts(summary={"state": "running", "ticks": 1185}, timed_out=True, launcher_code=130)
    assert chaos.check_run_ended(hung) == [
        f"the run did not end within {chaos.RUN_TIMEOUT_S:.0f} s (stopped at tick 1185, state running): it hung"]
    assert chaos.check_exit_code(hung) == []
    assert chaos.check_run_ended(facts(summary={"state": "aborted", "detail": "no beacons"})) == [
        "the run ended 'aborted': no beacons"]
    assert chaos.check_run_ended(facts()) == []
