"""The recorder's drawing and layout: one colour per robot everywhere, honest geometry, a
blueprint framed to the arena; and what the log calls put in a session."""

from __future__ import annotations

import math

import numpy as np
import pytest

from services.recorder import Recorder, blueprint, open_recording, read_session, robot_colours
from services.recorder.drawing import CHANNEL_COLOURS, ROBOT_PALETTE, covariance_ellipse, error_strips, to_db, view_bounds
from swarm.core.evaluate import FixRecord
from swarm.core.messages import Inbox, Source

DT_S = 0.01


def test_robot_colours_do_not_depend_on_the_order_robots_are_named_in():
    assert robot_colours(["r2", "r1", "r3"]) == robot_colours(["r1", "r2", "r3"])
    assert robot_colours(["r1", "r2"])["r1"] == ROBOT_PALETTE[0]
    assert len(set(robot_colours([f"r{i}" for i in range(10)]).values())) == 10
    assert not set(CHANNEL_COLOURS) & set(ROBOT_PALETTE)  # an RSSI channel never looks like a robot


def test_a_fix_below_the_floor_gets_its_drop_line_and_one_on_it_none():
    assert error_strips((1, 1, 0), (1.2, 1.1, -0.17)) == [[[1, 1, 0], [1.2, 1.1, -0.17]], [[1.2, 1.1, -0.17], [1.2, 1.1, 0.0]]]
    assert error_strips((1, 1, 0), (1.2, 1.1, 0.0)) == [[[1, 1, 0], [1.2, 1.1, 0.0]]]


def test_rssi_is_shown_in_db():
    assert to_db(0.01, "dB") == pytest.approx(-20.0)
    assert to_db(0.0, "dB") is None  # a clamped reading has no level
    assert to_db(-61.5, "dBm") == -61.5


def test_the_ellipse_is_two_sigma_along_the_major_axis():
    half, quat = covariance_ellipse(np.diag([4.0, 1.0, 9.0]))
    assert half[:2] == pytest.approx([4.0, 2.0])  # 2 sigma along x, then y
    assert 2 * math.atan2(quat[2], quat[3]) == pytest.approx(0.0, abs=1e-12)


def test_the_framing_is_square_and_holds_every_point():
    low, high = view_bounds(np.array([[0, 0], [4, 0], [2, 3.46]]))
    assert (high - low)[0] == pytest.approx((high - low)[1])
    assert np.all(low <= [-1.5, -1.5]) and np.all(high >= [5.5, 4.96])


def _record(robot, tick, estimate, covariance=None):
    truth = (1.0, 1.0, 0.0)
    return FixRecord(robot=robot, tick=tick, index=0, sim_time_s=tick * DT_S, method="paper", truth=truth,
                     truth_heading_rad=0.0, estimate=estimate, heading_rad=0.1,
                     error_m=float(np.linalg.norm(np.subtract(estimate, truth))), heading_error_rad=0.1,
                     reason=None, covariance=covariance)


@pytest.fixture
def session(tmp_path):
    path = tmp_path / "s.rrd"
    rec = open_recording("unit", str(path))
    recorder = Recorder(rec, DT_S)
    ids, roles = ("A", "B", "C", "r1", "r2"), ("beacon-A", "beacon-B", "beacon-C", "agent", "agent")
    poses = np.array([[0, 0, 0, 0], [4, 0, 0, 0], [2, 3.46, 0, 0], [1, 1, 0, 0], [2, 2, 0, 0]], dtype=float)
    for tick in range(0, 120, 10):
        recorder.truth(tick, ids, roles, poses)
    for tick in range(1, 120):
        recorder.rx("r1", Inbox(tick=tick, channel=1, sources=(Source("A", "beacon-A", 2),), readings=np.full((2, 1), 0.01)))
    recorder.fix(_record("r1", 50, (1.1, 0.9, -0.17)))
    recorder.fix(_record("r2", 60, (2.1, 1.9, 0.0), covariance=((0.01, 0, 0), (0, 0.04, 0), (0, 0, 1.0))))
    recorder.flush_truth()
    rec.flush()
    rec.disconnect()
    return read_session(str(path))


def test_the_session_holds_db_rssi_packet_totals_and_a_rounded_table(session):
    assert session.column("/metrics/rssi/r1/ch1", "Scalars:scalars")[0] == [pytest.approx(-20.0)]
    assert session.column("/metrics/packets/r1/A", "Scalars:scalars") == [[200.0]]  # 100 ticks of 2 packets
    rows = [values for _, values in session.values("/tables/fixes")]
    assert rows[0]["robot"] == ["r1"] and rows[0]["z_cm"] == [-17] and rows[0]["ellipse"] == ["none"]
    assert session.column("/metrics/fixes/r2", "Scalars:scalars") == [[1.0]]
    assert rows[1]["ellipse"] == ["yes"]  # a string next to /fixes' float covariance


def test_only_a_fix_with_a_covariance_gets_an_ellipse_and_the_log_says_why(session):
    assert session.rows("/world/robots/r2/uncertainty") == 1
    assert session.rows("/world/robots/r1/uncertainty") == 0
    texts = [t[0] for t in session.column("/events", "TextLog:text")]
    assert any("r1: localizer 'paper' reports no covariance" in t for t in texts)


def test_the_blueprint_is_sent_once_and_has_every_view(session):
    assert len(session.blueprints) == 1
    names = {v["name"] for v in session.views}
    assert {"Map, top-down (grid 1 m)", "3D (off-plane fixes)", "RSSI heard by r1 (dB), per channel",
            "Events", "Fixes"} <= names


def test_a_blueprint_without_robots_is_still_a_layout():
    assert blueprint() is not None
