"""Real multi-process runs on loopback: router, medium, recorder and one process per robot."""

import json
import os
import signal
import socket
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from services.recorder import read_session
from swarm.wire import codec
from swarm.runtime.security import read_credentials
from swarm.wire.bus import Bus, BusConfig, intersects
from swarm.core.scenario import load_scenario
from swarm.wire.keys import Keys
from services.launcher import Launcher
from swarm.core.sim import run_batch

pytestmark = pytest.mark.integration

FEW_FIXES = ["agent.fixes=4"]


def rrd_verify(path) -> subprocess.CompletedProcess:
    rerun = os.path.join(os.path.dirname(sys.executable), "rerun")
    return subprocess.run([rerun, "rrd", "verify", str(path)], capture_output=True, text=True, timeout=60)


def test_default_run_records_everything_and_matches_the_batch_simulator(swarm_launch):
    run = swarm_launch(overrides=FEW_FIXES)
    assert run.wait_finished(timeout_s=120)
    assert run.stop() == 0
    summary = run.summary
    agents = [r["id"] for r in summary["robots"] if r["role"] == "agent"]
    assert summary["state"] == "finished"
    assert len(summary["fixes"]) == 4 * len(agents)
    assert {p["name"] for p in summary["processes"]} == {"router", "medium", "recorder", "A", "B", "C", "r1", "r2", "spawner-0"}
    assert all(p["exit_code"] == 0 for p in summary["processes"]), summary["processes"]

    # The recording: verified by rerun, and holding what the summary says.
    assert rrd_verify(run.record).returncode == 0
    session = read_session(str(run.record))
    assert session.recordings == [("rssi-swarm", run.run_id)]
    for agent in agents:
        mine = [f for f in summary["fixes"] if f["robot"] == agent]
        assert session.rows(f"/world/robots/{agent}/estimate") == len(mine)
        # Truth every 10 ticks and at the last tick (services.medium TRUTH_EVERY): fixes come scored.
        truth_ticks = set(range(0, summary["ticks"], 10)) | {summary["ticks"] - 1}
        assert session.ticks(f"/world/robots/{agent}/truth") == sorted(truth_ticks)
        errors = session.column(f"/metrics/error/{agent}", "Scalars:scalars")
        assert np.allclose(np.ravel(errors), [f["error_m"] for f in mine], rtol=0, atol=1e-12)
        assert session.ticks(f"/metrics/error/{agent}") == [f["tick"] for f in mine]
        estimates = np.array(session.column(f"/world/robots/{agent}/estimate", "Points3D:positions")).reshape(-1, 3)
        assert np.allclose(estimates, [f["estimate"] for f in mine], atol=1e-5)  # rerun stores float32
    for beacon in ("A", "B", "C"):
        assert session.rows(f"/world/beacons/{beacon}") == 1
    events = " ".join(text for row in session.column("/events", "TextLog:text") for text in row)
    assert "[start]" in events and "[finished]" in events

    # Determinism contract: the same scenario and seed through the batch simulator.
    batch = run_batch(load_scenario(overrides=FEW_FIXES))
    assert batch.ticks == summary["ticks"]
    distributed = sorted(summary["fixes"], key=lambda f: (f["tick"], f["robot"]))
    in_process = sorted((r.to_dict() for r in batch.fixes), key=lambda f: (f["tick"], f["robot"]))
    assert [(f["robot"], f["tick"]) for f in distributed] == [(f["robot"], f["tick"]) for f in in_process]
    for d, b in zip(distributed, in_process):
        assert np.allclose(d["estimate"], b["estimate"], rtol=0, atol=1e-9)
        assert abs(d["heading_rad"] - b["heading_rad"]) <= 1e-9
        assert d["truth"] == b["truth"]


def test_a_killed_agent_is_dropped_and_reported(swarm_launch):
    run = swarm_launch(overrides=["agent.fixes=6"])
    run.wait_for_fixes(1, robot="r2")
    run.kill("r2")
    assert run.wait_finished(timeout_s=120)
    assert run.stop() == 1
    summary = run.summary
    assert summary["state"] == "finished"
    assert [c["name"] for c in summary["crashed"]] == ["r2"]
    assert summary["crashed"][0]["exit_code"] == -signal.SIGKILL
    assert len([f for f in summary["fixes"] if f["robot"] == "r1"]) == 6
    assert any(e["kind"] == "robot-lost" and e["robot"] == "r2" for e in summary["events"])
    assert rrd_verify(run.record).returncode == 0


def test_two_runs_on_one_router_are_kept_apart_by_their_keys_alone(swarm_router, swarm_launch, bus_to):
    # Both runs join the same router: nothing but their keys (swarm/<run>/...) keeps them apart.
    heard = []
    bus = bus_to(swarm_router)
    bus.subscribe("swarm/**", lambda key, _p: heard.append(key))
    # A router of no run knows none of a run's credentials: runs join it only insecure.
    first = swarm_launch(overrides=FEW_FIXES + ["seed=1"], router=swarm_router, insecure=True)
    second = swarm_launch(overrides=FEW_FIXES + ["seed=2"], router=swarm_router, insecure=True)
    assert first.run_id != second.run_id and first.endpoint == second.endpoint == swarm_router
    assert first.wait_finished(120) and second.wait_finished(120)
    assert first.stop() == 0 and second.stop() == 0
    # Both ran through that router, each under its own prefix.
    assert {key.split("/")[1] for key in heard} == {first.run_id, second.run_id}
    robots = {r.id for r in load_scenario().robots}
    key = lambda f: (f["tick"], f["robot"])  # noqa: E731
    for run, seed in ((first, 1), (second, 2)):
        summary = run.summary
        # Neither heard the other: its fixes are exactly its own batch run's (another run's fixes
        # or truth would add to them or change them), nobody refused anything, and it recorded itself only.
        batch = run_batch(load_scenario(overrides=FEW_FIXES + [f"seed={seed}"]))
        assert sorted(summary["fixes"], key=key) == sorted((r.to_dict() for r in batch.fixes), key=key)
        assert not summary["rejections"], summary["rejections_by_source"]
        assert {p["name"] for p in summary["processes"]} == robots | {"medium", "recorder", "spawner-0"}
        assert read_session(str(run.record)).recordings == [("rssi-swarm", run.run_id)]


def test_a_robot_process_subscribes_to_nothing_that_carries_truth(swarm_launch, bus_to):
    run = swarm_launch(overrides=FEW_FIXES)
    keys = Keys(run.run_id)
    bus = bus_to(run)
    robots = [r.id for r in load_scenario().robots]
    for robot in robots:
        replies = bus.query(keys.introspect(robot), timeout_s=5)
        assert len(replies) == 1, robot
        subscriptions = codec.decode_names(replies[0][1], "introspect")
        assert keys.rx(robot) in subscriptions
        for key in subscriptions:
            key = key.removeprefix("liveliness:")
            for forbidden in (keys.truth, keys.fix("*"), keys.rx("*"), keys.pose("*"), keys.tx("*", "*"), keys.reply("*")):
                if forbidden == keys.rx("*") and key == keys.rx(robot):
                    continue
                assert not intersects(key, forbidden), (robot, key, forbidden)
    # What a robot is told at start holds no pose of anyone.
    spec = bus.query(keys.spec("r1"), timeout_s=5)[0][1]
    text = json.dumps(codec.unpack(spec, "spec"), default=str)
    assert "position" not in text.replace("receiver_positions", "") and "heading_deg" not in text
    # The medium, which does hold truth, is the one publishing it.
    medium = codec.decode_names(bus.query(keys.introspect("medium"), timeout_s=5)[0][1], "introspect")
    assert not any(intersects(k.removeprefix("liveliness:"), keys.truth) for k in medium)
    run.wait_finished(120)



def test_a_run_cut_short_by_max_ticks_is_incomplete_not_finished(swarm_launch):
    # 300 ticks hold 2 of the demo's 10 fixes per agent: it used to say finished and exit 0.
    run = swarm_launch(overrides=["max_ticks=300"])
    assert run.wait_finished(timeout_s=120)
    assert run.stop() == 3
    summary = run.summary
    assert summary["state"] == "incomplete" and summary["ticks"] == 300
    assert "max_ticks 300 reached with 2 of 2 agents not done" in summary["detail"]
    assert all(p["exit_code"] == 0 for p in summary["processes"]), summary["processes"]
    assert 0 < len(summary["fixes"]) < 20


@pytest.mark.parametrize("transport", ["router", "embedded"])
def test_a_listener_that_cannot_bind_is_named_at_once(tmp_path, monkeypatch, transport):
    # The port is taken: the router (or the embedded medium) exits, which the launcher used to
    # find out only from its Bus's 60 s connect timeout.
    with socket.socket() as taken:
        taken.bind(("127.0.0.1", 0))  # bound, not listening: nothing answers a connect there
        monkeypatch.setattr("services.launcher.run.free_port", lambda: taken.getsockname()[1])
        launcher = Launcher(None, (), tmp_path / "s.rrd", transport=transport, log_dir=tmp_path / "logs")
        try:
            with pytest.raises(RuntimeError, match=f"{'router' if transport == 'router' else 'medium'} exited with code"):
                launcher.start(timeout_s=60)
        finally:
            assert launcher.stop() == 1
    assert all(c.process.poll() is not None for c in launcher.children.values())


def test_sigint_stops_every_process_and_the_recording_verifies(tmp_path):
    record, summary = tmp_path / "s.rrd", tmp_path / "s.json"
    launcher = subprocess.Popen(
        [sys.executable, "-m", "swarm.cli", "launch", "--record", str(record), "--summary", str(summary),
         "--set", "agent.fixes=50", "--realtime", "1.0"],  # paced: still running when hit
        stdout=subprocess.PIPE, stderr=subprocess.DEVNULL, text=True,
    )
    try:
        first = launcher.stdout.readline()
        assert first.startswith("swarm: run "), first
        run_id, endpoint = first.split()[2], first.split()[4].rstrip(":")
        keys = Keys(run_id)
        # Secured by default: join with the launcher's credentials, from the run's log folder.
        login = read_credentials(Path(first.rsplit("logs in ", 1)[1].strip()) / "security" / "launcher.credentials.json")
        with Bus(BusConfig(connect=(endpoint,), user=login.user, password=login.password)) as bus:
            running = []
            bus.subscribe(keys.status, lambda _k, p: running.append(codec.decode_status(p)["state"] == "running"))
            deadline = time.monotonic() + 60
            while not any(running):  # the run is ticking
                assert time.monotonic() < deadline, "the run never started"
                time.sleep(0.05)
        launcher.send_signal(signal.SIGINT)
        launcher.wait(timeout=120)  # a guard against a hang, not a bound on the stop
    finally:
        if launcher.poll() is None:
            launcher.kill()
            launcher.wait()
    assert launcher.returncode == 130
    data = json.loads(summary.read_text())
    assert data["state"] == "aborted"
    assert data["processes"] and not data["crashed"]  # stopped, none of them died on its own
    for process in data["processes"]:
        assert process["exit_code"] is not None, process  # every one exited before the launcher did
        with pytest.raises(ProcessLookupError):
            os.kill(process["pid"], 0)
    assert rrd_verify(record).returncode == 0


def test_a_second_launch_at_a_path_a_live_run_writes_exits_2_naming_that_run(swarm_launch, tmp_path):
    # Both used to exit 0, and the .rrd both recorders wrote failed `rerun rrd verify`.
    record, summary = tmp_path / "shared.rrd", tmp_path / "shared.json"
    first = swarm_launch(overrides=FEW_FIXES, record=record, summary=summary)
    for option, path in (("--record", record), ("--summary", summary)):
        others = ["--record", str(tmp_path / "own.rrd")] if option == "--summary" else []
        second = subprocess.run([sys.executable, "-m", "swarm.cli", "launch", *others, option, str(path)],
                                capture_output=True, text=True, timeout=60)
        assert second.returncode == 2, second.stderr
        assert f"{option} {path.resolve()}" in second.stderr and f"run {first.run_id}" in second.stderr
        assert "swarm: run " not in second.stdout  # it started nothing
    assert not (tmp_path / "own.rrd").exists()
    assert first.wait_finished(timeout_s=120)
    assert first.stop() == 0
    assert first.summary["recording"] == "complete"
    assert rrd_verify(record).returncode == 0
    assert json.loads(summary.read_text())["run_id"] == first.run_id
    assert [p.name for p in tmp_path.iterdir() if ".partial" in p.name] == []  # moved into place


@pytest.mark.parametrize(
    ("localizer", "extra", "max_error_m"),
    [("ml", [], 0.2), ("surveyed", ["beacons.survey=true"], 0.1)],
)
def test_a_scenarios_localizer_runs_distributed_exactly_as_in_the_batch_simulator(swarm_launch, localizer, extra, max_error_m):
    overrides = [*extra, f'agent.localizer="{localizer}"', "agent.fixes=3"]
    run = swarm_launch(overrides=overrides)
    assert run.wait_finished(timeout_s=120)
    assert run.stop() == 0
    fixes = sorted(run.summary["fixes"], key=lambda f: (f["tick"], f["robot"]))
    batch = sorted((r.to_dict() for r in run_batch(load_scenario(overrides=overrides)).fixes),
                   key=lambda f: (f["tick"], f["robot"]))
    assert len(fixes) == 6 and all(f["method"] == localizer and f["reason"] is None for f in fixes)
    assert [f["estimate"] for f in fixes] == [f["estimate"] for f in batch]
    assert [f["covariance"] for f in fixes] == [f["covariance"] for f in batch]
    assert max(f["error_m"] for f in fixes) < max_error_m
    session = read_session(str(run.record))
    assert session.rows("/world/robots/r1/uncertainty") == 3
