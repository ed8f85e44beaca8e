"""`swarm report` on a real run's recording: the same table, the same fixes, a figure, a layout."""

import json
import os
import subprocess
import sys

import numpy as np
import pytest

from services.recorder import read_session
from services.report import PNG_SIZE_PX
from swarm.core.scenario import load_scenario
from swarm.core.evaluate import format_table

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
