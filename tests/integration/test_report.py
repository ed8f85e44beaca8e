"""The end of a real run: `swarm report` on its recording (the same table, the same fixes, a
figure, a layout), the fixes the medium scored, and the medium's end-of-run handshake."""

import json
import os
import subprocess
import sys
import threading
from contextlib import ExitStack

import numpy as np
import pytest

from services.launcher import free_port
from services.recorder import read_session
from services.report import PNG_SIZE_PX
from swarm.core.scenario import load_scenario
from swarm.core.evaluate import ScoredFixes, format_table
from swarm.core.messages import END_STATES
from swarm.wire import codec
from swarm.wire.keys import Keys

pytestmark = pytest.mark.integration


def png_size(path) -> tuple[int, int]:
    """Width and height from a PNG's IHDR chunk (the first, right after the 8-byte signature)."""
    head = open(path, "rb").read(24)
    assert head[:8] == b"\x89PNG\r\n\x1a\n", head[:8]
    assert head[12:16] == b"IHDR"
    return int.from_bytes(head[16:20], "big"), int.from_bytes(head[20:24], "big")


def test_report_of_a_recorded_run_matches_its_summary(swarm_launch, tmp_path):
    run = swarm_launch(overrides=["agent.fixes=3"])
    assert run.wait_finished(timeout_s=120)
    assert run.stop() == 0
    summary = json.loads((tmp_path / "summary-0.json").read_text())
    assert len(summary["fixes"]) == 6

    rerun = os.path.join(os.path.dirname(sys.executable), "rerun")
    verified = subprocess.run([rerun, "rrd", "verify", str(run.record)], capture_output=True, text=True, timeout=60)
    assert verified.returncode == 0, verified.stderr

    out_json, out_png = tmp_path / "report.json", tmp_path / "report.png"
    done = subprocess.run(
        [sys.executable, "-m", "swarm.cli", "report", str(run.record), "--json", str(out_json), "--png", str(out_png)],
        capture_output=True, text=True, timeout=120,
    )
    assert done.returncode == 0, done.stderr
    # The table swarm launch printed, from the recording alone.
    assert done.stdout.startswith(format_table(summary["per_robot"]) + "\n"), done.stdout
    document = json.loads(out_json.read_text())
    assert document["run_id"] == run.run_id
    assert [r["robot"] for r in document["per_robot"]] == [r["robot"] for r in summary["per_robot"]]
    for mine, theirs in zip(document["per_robot"], summary["per_robot"]):
        assert mine["fixes"] == theirs["fixes"] and mine["failed"] == theirs["failed"]
        assert mine["mean_error_m"] == pytest.approx(theirs["mean_error_m"], rel=1e-12)
        assert mine["max_error_m"] == theirs["max_error_m"]
    # Every field of every fix, floats bit for bit (the recorder stores float64 AnyValues).
    assert document["fixes"] == summary["fixes"]

    assert png_size(out_png) == PNG_SIZE_PX == (1500, 500)

    # The recording opens laid out, and holds the RSSI the third view plots.
    session = read_session(str(run.record))
    assert session.blueprints, "no blueprint in the .rrd"
    agents = [r["id"] for r in summary["robots"] if r["role"] == "agent"]
    views = {(v["kind"], v["origin"]) for v in session.views}
    assert {("3D", "/world"), ("TimeSeries", "/metrics/error"), ("TimeSeries", f"/metrics/rssi/{agents[0]}"),
            ("TextLog", "/events")} <= views
    channels = load_scenario().channels
    assert session.children("/metrics/rssi") == [f"/metrics/rssi/{agents[0]}"]  # the chosen robot only
    series = session.children(f"/metrics/rssi/{agents[0]}")
    assert series == sorted(f"/metrics/rssi/{agents[0]}/ch{c}" for c in channels)
    for path in series:
        values = np.ravel(session.column(path, "Scalars:scalars"))
        # dB of a mean linear power: finite exactly when that power is > 0 (Webots, 4 m apart: -20..+20)
        assert len(values) > 0 and np.all(np.isfinite(values)) and np.all(np.abs(values) < 60)
        assert all(0 <= t < summary["ticks"] for t in session.ticks(path))
    # From the very first tick: the recorder listens before the medium starts (it used to
    # subscribe on the first truth and miss the first fix's readings).
    assert min(session.ticks(f"/metrics/rssi/{agents[0]}/ch{channels[0]}")) == 0


def test_the_medium_scores_every_fix_once_before_its_final_status_and_as_the_summary_does(swarm_launch, bus_to):
    # Paced at half real time so that this consumer is listening well before the first fix.
    run = swarm_launch(overrides=["agent.fixes=3"], realtime=0.5)
    keys = Keys(run.run_id)
    scored, statuses, ended = ScoredFixes(), [], threading.Event()

    def on_status(_key: str, payload: bytes) -> None:
        status = codec.decode_status(payload)
        # What the medium published before this status is in: the records it counts.
        statuses.append({**status, "held": dict(scored.counts)})
        if status["state"] in END_STATES:
            ended.set()

    bus = bus_to(run)
    bus.subscribe(keys.fix("*"), lambda key, payload: scored.add(codec.decode_fix_record(payload)))
    bus.subscribe(keys.status, on_status)
    assert run.wait_finished(timeout_s=120)
    assert ended.wait(timeout=60)
    assert run.stop() == 0
    summary = run.summary
    final = next(s for s in statuses if s["state"] in END_STATES)
    assert final["state"] == "finished"
    assert final["scored"] == {r["robot"]: r["fixes"] for r in summary["per_robot"]}
    # Every record is one of the summary's fixes, with every field bit for bit. Every fix made
    # after this consumer began to listen (its first status) is in, and was in before the final
    # status: the medium scores a fix of tick k after its status of tick k, and every record
    # before its final status.
    fixes = {(f["robot"], f["index"]): f for f in summary["fixes"]}
    received = {(r.robot, r.index): r.to_dict() for r in scored.records}
    assert all(fixes[k] == record for k, record in received.items())
    listened_from = statuses[0]["tick"]
    later = {k for k, f in fixes.items() if f["tick"] >= listened_from}
    assert later, "the run was over before this test listened"
    assert later <= set(received)
    # Nothing came after the final status: after the last one, since a record a consumer missed
    # is sent again and then the final status once more (swarm.wire.protocol); under load a
    # record can be among those sent again.
    last_final = [s for s in statuses if s["state"] in END_STATES][-1]
    assert last_final["held"] == dict(scored.counts)


def _start(stack: ExitStack, log, *args: str) -> subprocess.Popen:
    """A swarm process logging to ``log``, stopped and reaped when ``stack`` closes."""
    output = stack.enter_context(open(log, "wb"))
    process = subprocess.Popen([sys.executable, "-m", "swarm.cli", *args], stdout=output, stderr=subprocess.STDOUT)

    def stop() -> None:
        if process.poll() is None:
            process.kill()
        process.wait(timeout=30)

    stack.callback(stop)
    return process


@pytest.mark.parametrize("consumer_leaves", [False, True])
def test_the_medium_exits_once_its_consumers_acknowledged_the_end_or_are_gone(bus_to, tmp_path, consumer_leaves):
    # The medium hosts the router; this test is the consumer it waits for ("checker"); a
    # consumer that never came ("ghost") is not waited for.
    run, endpoint = "handshake", f"tcp/127.0.0.1:{free_port()}"
    keys = Keys(run)
    with ExitStack() as stack:
        medium = _start(stack, tmp_path / "medium.log", "medium", "--run", run, "--listen", endpoint, "--set", "agent.fixes=1",
                        "--wait-for", "checker", "--ack-from", "checker,ghost")
        robots = [_start(stack, tmp_path / f"{r.id}.log", "robot", "--run", run, "--id", r.id, "--connect", endpoint)
                  for r in load_scenario().robots]
        consumer = bus_to(endpoint)
        scored, final, ended = ScoredFixes(), {}, threading.Event()

        def on_status(_key: str, payload: bytes) -> None:
            status = codec.decode_status(payload)
            if status["state"] in END_STATES and not ended.is_set():
                final.update(status)
                ended.set()

        consumer.subscribe(keys.fix("*"), lambda _k, payload: scored.add(codec.decode_fix_record(payload)))
        consumer.subscribe(keys.status, on_status)
        consumer.declare_token(keys.alive("service", "checker"))
        assert ended.wait(timeout=120), "no final status"
        assert final["state"] == "finished" and scored.complete(final["scored"]), (final, scored.counts)
        consumer.put(keys.control, codec.encode_control("shutdown"))
        for robot in robots:
            assert robot.wait(timeout=60) == 0
        # The robots left on shutdown; the medium does not leave before its consumer is done.
        assert medium.poll() is None
        if consumer_leaves:
            consumer.close()  # its token goes with its session
        else:
            consumer.put(keys.ack("checker"), codec.encode_ack("checker", dict(scored.counts)))
        assert medium.wait(timeout=60) == 0, (tmp_path / "medium.log").read_text()[-2000:]
