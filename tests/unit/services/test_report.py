"""services.report rebuilds the recorder's fixes exactly, failed ones and covariances too."""

from __future__ import annotations

import json
import logging
import math
import subprocess

import numpy as np
import pytest

from services import report
from services.recorder import Recorder, finalize_recording, open_recording, read_session, rerun_executable
from swarm.core.evaluate import FixRecord, format_table, per_robot_table
from swarm.core.messages import Inbox, Source
from swarm.runtime.process import OutputPathError

DT_S = 0.01


def _fix(robot, tick, index, ok=True, covariance=None):
    truth = (1.0 / 3.0 + tick, math.pi / 7.0, 0.0)
    estimate = (truth[0] + 1e-9 / 3.0, truth[1] - 0.1 / 3.0, -0.2 / 7.0) if ok else None
    return FixRecord(
        robot=robot, tick=tick, index=index, sim_time_s=tick * DT_S, method="paper", truth=truth,
        truth_heading_rad=math.e / 10.0, estimate=estimate, heading_rad=(0.1 / 3.0 if ok else None),
        error_m=(float(np.linalg.norm(np.subtract(estimate, truth))) if ok else None),
        heading_error_rad=(-1.0 / 9.0 if ok else None), reason=(None if ok else "collinear beacons"),
        covariance=covariance,
    )


@pytest.fixture
def recorded(tmp_path):
    path = tmp_path / "unit.rrd"
    rec = open_recording("unit-run", str(path))
    recorder = Recorder(rec, DT_S)
    ids, roles = ("A", "B", "C", "r1", "r2"), ("beacon-A", "beacon-B", "beacon-C", "agent", "agent")
    poses = np.array([[0, 0, 0, 0], [4.1 / 3.0, 0, 0, 0], [2, 3.3, 0.1, 0], [1, 1, 0, 0], [2, 2, 0, 0]], dtype=float)
    recorder.truth(0, ids, roles, poses)
    recorder.rx("r1", Inbox(tick=1, channel=2, sources=(Source("B", "B", 1),), readings=np.array([[0.5, 0.7, np.nan]])))
    recorder.rx("r2", Inbox(tick=1, channel=2, sources=(Source("B", "B", 1),), readings=np.array([[0.5, 0.7, 0.9]])))
    covariance = tuple(tuple(float(i * 4 + j) / 7.0 for j in range(4)) for i in range(4))
    fixes = [
        _fix("r1", 10, 0, ok=False),  # a failed fix first: its None fields are not typed yet
        _fix("r1", 20, 1, covariance=covariance),
        _fix("r2", 20, 0),
        _fix("r1", 30, 2, ok=False),  # None after typed values: an empty value
        _fix("r1", 40, 3),  # no covariance after one with
    ]
    for record in fixes:
        recorder.fix(record)
    rec.flush()
    rec.disconnect()
    assert finalize_recording(str(path), logging.getLogger("test"))  # footer written, as the recorder does
    return path, fixes


def test_a_session_reads_back_before_and_after_it_is_finalized(tmp_path):
    path = tmp_path / "plain.rrd"
    rec = open_recording("plain-run", str(path))
    recorder = Recorder(rec, DT_S)
    ids, roles = ("A", "B", "C", "r1"), ("beacon-A", "beacon-B", "beacon-C", "agent")
    for tick in range(0, 40, 10):
        recorder.truth(tick, ids, roles, np.array([[0, 0, 0, 0], [4, 0, 0, 0], [2, 3.4, 0, 0], [1, 1, 0, tick]], dtype=float))
    recorder.flush_truth()
    rec.flush()
    rec.disconnect()
    verify = [rerun_executable(), "rrd", "verify", str(path)]
    assert subprocess.run(verify, capture_output=True).returncode != 0  # no footer yet: a killed recorder's file
    with pytest.warns(Warning, match="footer"):
        assert read_session(str(path)).ticks("/world/robots/r1/truth") == [0, 10, 20, 30]  # still valid
    assert finalize_recording(str(path), logging.getLogger("test"))
    assert subprocess.run(verify, capture_output=True).returncode == 0
    assert read_session(str(path)).ticks("/world/robots/r1/truth") == [0, 10, 20, 30]


def test_a_file_that_cannot_be_finalized_is_left_as_it_was(tmp_path, caplog):
    path = tmp_path / "broken.rrd"
    path.write_bytes(b"not an rrd at all")
    assert not finalize_recording(str(path), logging.getLogger("test"), timeout_s=30)
    assert path.read_bytes() == b"not an rrd at all"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["broken.rrd"]  # nothing left aside
    assert "without its footer" in caplog.text


def test_fixes_come_back_exactly(recorded):
    path, fixes = recorded
    session = read_session(str(path))
    back = report.load_fixes(session)
    assert [r.to_dict() for r in back] == [r.to_dict() for r in sorted(fixes, key=lambda r: (r.tick, r.robot))]


def test_beacons_are_exact_and_the_blueprint_names_the_first_agent(recorded):
    path, _ = recorded
    session = read_session(str(path))
    beacons = report.load_beacons(session)
    assert sorted(beacons) == ["A", "B", "C"]
    assert beacons["B"][0][1].tolist() == [4.1 / 3.0, 0.0, 0.0]  # float64, not the float32 point
    assert len(session.blueprints) == 1
    views = {(v["kind"], v["origin"]) for v in session.views}
    assert views == {("3D", "/world"), ("TimeSeries", "/metrics/error"), ("TimeSeries", "/metrics/fixes"),
                     ("TimeSeries", "/metrics/rssi/r1"), ("TimeSeries", "/metrics/packets/r1"),
                     ("TextLog", "/events"), ("Dataframe", "/tables/fixes")}
    assert session.children("/metrics/rssi") == ["/metrics/rssi/r1"]  # the first agent only
    assert session.ticks("/metrics/rssi/r1/ch2") == [0]  # heard during the tick before the inbox's
    # the mean linear power 0.6, in dB
    assert session.column("/metrics/rssi/r1/ch2", "Scalars:scalars") == [[pytest.approx(10 * math.log10(0.6), abs=1e-12)]]


def test_report_prints_the_table_and_writes_json_and_png(recorded, tmp_path, capsys):
    path, fixes = recorded
    assert report.report(path, tmp_path / "r.json", tmp_path / "r.png") == 0
    out = capsys.readouterr().out
    assert out.startswith(format_table(per_robot_table(fixes)) + "\n")
    assert "5 fixes (2 failed)" in out
    document = json.loads((tmp_path / "r.json").read_text())
    assert document["run_id"] == "unit-run"
    assert document["fixes"] == json.loads(json.dumps([f.to_dict() for f in sorted(fixes, key=lambda r: (r.tick, r.robot))]))
    head = (tmp_path / "r.png").read_bytes()[:24]
    assert head[:8] == b"\x89PNG\r\n\x1a\n" and head[12:16] == b"IHDR"
    assert (int.from_bytes(head[16:20], "big"), int.from_bytes(head[20:24], "big")) == report.PNG_SIZE_PX


def test_report_refuses_what_is_not_a_recording(tmp_path):
    with pytest.raises(report.ReportError, match="no such file"):
        report.report(tmp_path / "missing.rrd")
    (tmp_path / "bad.rrd").write_bytes(b"not a recording")
    with pytest.raises(report.ReportError, match="cannot read"):
        report.report(tmp_path / "bad.rrd")


def test_report_refuses_a_recording_without_fixes_and_unwritable_outputs_before_reading(tmp_path):
    path = tmp_path / "empty.rrd"
    rec = open_recording("unit-run", str(path))
    Recorder(rec, DT_S).truth(0, ("A", "r1"), ("beacon-A", "agent"), np.zeros((2, 4)))
    rec.flush()
    rec.disconnect()
    assert finalize_recording(str(path), logging.getLogger("test"))
    with pytest.raises(report.ReportError, match="holds no fixes"):
        report.report(path)
    with pytest.raises(OutputPathError, match="does not exist"):  # checked before reading
        report.report(tmp_path / "missing.rrd", tmp_path / "nodir" / "r.json")


def test_the_png_draws_each_robot_in_the_viewers_colour(recorded, tmp_path):
    from matplotlib.image import imread

    from services.recorder import robot_colours

    path, _ = recorded
    report.report(path, png_path=tmp_path / "r.png", out=open("/dev/null", "w"))
    pixels = np.round(imread(str(tmp_path / "r.png"))[:, :, :3] * 255).astype(int)
    for robot, rgb in robot_colours(["r1", "r2"]).items():
        exact = np.all(pixels == np.array(rgb), axis=2)
        assert exact.sum() > 50, f"{robot}'s colour {rgb} is not in the figure"
