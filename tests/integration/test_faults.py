"""Faults on real processes: beacon failover, dead services, bad configuration."""

import json
import os
import subprocess
import sys

import numpy as np
import pytest

from services.recorder import read_session

pytestmark = pytest.mark.integration


def rrd_verifies(path) -> bool:
    rerun = os.path.join(os.path.dirname(sys.executable), "rerun")
    return subprocess.run([rerun, "rrd", "verify", str(path)], capture_output=True, timeout=60).returncode == 0


def errors_around(summary, robot, tick):
    fixes = [f for f in summary["fixes"] if f["robot"] == robot and f["error_m"] is not None]
    before = [f["error_m"] for f in fixes if f["tick"] < tick]
    after = [f["error_m"] for f in fixes if f["tick"] > tick]
    return before, after


def assert_one_clean_failover(summary, lost="B"):
    changes = [e for e in summary["events"] if e["kind"] == "role-change"]
    assert len(changes) == 1, changes
    successor = changes[0]["robot"]
    assert f"became beacon {lost}" in changes[0]["text"]
    assert "impersonation" not in summary["rejections"]  # the medium knows whom the agents elected
    tick = changes[0]["tick"]
    others = [r["id"] for r in summary["robots"] if r["role"] == "agent" and r["id"] != successor]
    for robot in others:
        before, after = errors_around(summary, robot, tick)
        assert before and after, (robot, before, after)
        # Same global frame after the failover: errors stay small and within 2x of before.
        assert np.mean(after) <= 2.0 * np.mean(before), (robot, before, after)
        assert max(after) < 0.1
    return successor


def test_killing_beacon_b_hands_its_role_to_exactly_one_agent_and_keeps_the_frame(swarm_launch):
    run = swarm_launch("failover")
    assert run.wait_finished(timeout_s=180)
    assert run.stop() == 1  # B was killed: the launcher says so
    summary = run.summary
    assert [c["name"] for c in summary["crashed"]] == ["B"]
    assert_one_clean_failover(summary)
    session = read_session(str(run.record))
    texts = " ".join(t for row in session.column("/events", "TextLog:text") for t in row)
    assert "role-change" in texts and "robot-lost" in texts


def test_a_paused_beacon_is_dropped_after_its_lease_and_does_not_come_back_as_a_second_b(swarm_launch):
    faults = '[{tick = 1500, action = "pause", target = "B"}, {tick = 2000, action = "resume", target = "B"}]'
    # Paced (2x real time): a lease is wall time, and a hung beacon that committed to serving
    # is only noticed by its lease.
    run = swarm_launch("failover", overrides=[f"faults={faults}"], realtime=2.0)
    assert run.wait_finished(timeout_s=180)
    run.stop()
    summary = run.summary
    assert_one_clean_failover(summary)
    lost = [e for e in summary["events"] if e["kind"] == "robot-lost"]
    assert [e["robot"] for e in lost] == ["B"]
    # Back from SIGSTOP, the old B is not let in again: what it sends is rejected and counted.
    assert summary["rejections"].get("unknown-robot", 0) + summary["rejections"].get("rejoin", 0) > 0


def test_robot_only_setting_says_the_frame_is_lost_instead_of_giving_wrong_fixes(swarm_launch):
    run = swarm_launch(overrides=["agent.fixes=8", 'faults=[{tick = 700, action = "kill", target = "B"}]'])
    assert run.wait_finished(timeout_s=120)
    run.stop()
    summary = run.summary
    lost_at = next(e["tick"] for e in summary["events"] if e["kind"] == "robot-lost")
    after = [f for f in summary["fixes"] if f["tick"] > lost_at]
    assert after and all(f["reason"] == "frame-lost" and f["estimate"] is None for f in after)
    assert not [e for e in summary["events"] if e["kind"] == "role-change"]


@pytest.mark.parametrize("victim", ["medium", "router"])
def test_a_dead_medium_or_router_ends_the_run_and_names_it(tmp_path, victim):
    record, summary_path = tmp_path / "s.rrd", tmp_path / "s.json"
    faults = f'faults=[{{tick = 300, action = "kill", target = "{victim}"}}]'
    done = subprocess.run(
        [sys.executable, "-m", "swarm.cli", "launch", "--record", str(record), "--summary", str(summary_path),
         "--set", "agent.fixes=50", "--set", faults],
        capture_output=True, text=True, timeout=120,
    )
    assert done.returncode == 1
    assert f"{victim} died" in done.stdout
    summary = json.loads(summary_path.read_text())
    assert [c["name"] for c in summary["crashed"]][:1] == [victim]
    for process in summary["processes"]:
        assert process["exit_code"] is not None, process  # nobody left running
        with pytest.raises(ProcessLookupError):
            os.kill(process["pid"], 0)
    assert rrd_verifies(record)


def test_a_dead_recorder_is_reported_and_the_swarm_goes_on(swarm_launch):
    run = swarm_launch(overrides=["agent.fixes=4", 'faults=[{tick = 100, action = "kill", target = "recorder"}]'])
    assert run.wait_finished(timeout_s=120)
    assert run.stop() == 1
    summary = run.summary
    assert [c["name"] for c in summary["crashed"]] == ["recorder"]
    assert summary["state"] == "finished" and len(summary["fixes"]) == 8
    # It never moved its partial file over the target: the launcher did, and says so.
    assert summary["recording"] == "unfinalized"
    assert [p.name for p in run.record.parent.iterdir() if ".partial" in p.name] == []
    # A valid .rrd without its footer (`rerun rrd verify` asks for one): it reads back.
    assert read_session(str(run.record)).recordings == [("rssi-swarm", run.run_id)]


def test_a_killed_recorders_recording_is_put_in_place_and_the_launch_says_so(tmp_path):
    record = tmp_path / "s.rrd"
    record.write_text("an older run's recording")
    done = subprocess.run([sys.executable, "-m", "swarm.cli", "launch", "--record", str(record),
                           "--summary", str(tmp_path / "s.json"), "--set", "agent.fixes=2",
                           "--set", 'faults=[{tick = 50, action = "kill", target = "recorder"}]'],
                          capture_output=True, text=True, timeout=300)
    assert done.returncode == 1  # the recorder died
    assert f"the recorder did not finish {record}: moved what it wrote into place" in done.stdout
    summary = json.loads((tmp_path / "s.json").read_text())
    assert summary["recording"] == "unfinalized"
    assert read_session(str(record)).recordings == [("rssi-swarm", summary["run_id"])]  # the older file replaced


def test_a_bad_scenario_exits_2_naming_the_key_and_starts_nothing(tmp_path):
    from swarm.core.scenario import scenario_text

    bad = tmp_path / "bad.toml"
    bad.write_text(scenario_text("demo").replace("sigma = 0.1", "sigma = -0.1"))
    done = subprocess.run([sys.executable, "-m", "swarm.cli", "launch", str(bad), "--record", str(tmp_path / "s.rrd")],
                          capture_output=True, text=True, timeout=60)
    assert done.returncode == 2
    assert "radio.sigma" in done.stderr and str(bad) in done.stderr
    assert not (tmp_path / "s.rrd").exists()


def test_a_router_restart_within_the_grace_period_is_survived_and_changes_nothing(swarm_launch):
    overrides = ["agent.fixes=6", "reconnect_grace_ms=8000",
                 'faults=[{tick = 300, action = "restart", target = "router"}]']
    run = swarm_launch(overrides=overrides, realtime=1.0)  # paced: the restart lands mid-run
    assert run.wait_finished(timeout_s=180)
    assert run.stop() == 0
    summary = run.summary
    assert summary["state"] == "finished" and not summary["crashed"]
    assert [p["name"] for p in summary["restarted"]] == ["router"]
    assert not [e for e in summary["events"] if e["kind"] == "robot-lost"]
    assert not summary["rejections"]  # what was sent again was recognised as such
    # Nobody was dropped, so the run is exactly the batch simulator's.
    from swarm.core.scenario import load_scenario
    from swarm.core.sim import run_batch

    batch = run_batch(load_scenario(overrides=overrides))
    key = lambda f: (f["tick"], f["robot"])  # noqa: E731
    assert sorted(summary["fixes"], key=key) == sorted((r.to_dict() for r in batch.fixes), key=key)
    assert rrd_verifies(run.record)
