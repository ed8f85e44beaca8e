"""Hostile and broken input on a real run: rejected, counted per kind, never fatal, never silent."""

import msgpack
import numpy as np
import pytest

from services.recorder import read_session
from swarm.wire import codec
from swarm.core.scenario import load_scenario
from swarm.wire.keys import Keys
from swarm.core.estimators import Fix
from swarm.core.evaluate import FixRecord
from swarm.core.messages import Burst, Inbox, PublishedFix, Reply, Source
from swarm.core.sim import run_batch

pytestmark = pytest.mark.integration


def test_bad_input_is_rejected_counted_and_changes_nothing(swarm_launch, bus_to):
    overrides = ["agent.fixes=20"]  # long enough (a few seconds) to still be running when hit
    run = swarm_launch(overrides=overrides)
    keys = Keys(run.run_id)
    run.wait_for_fixes(1)
    bus = bus_to(run)
    reply = codec.encode_reply(Reply("r1", 0))
    bad_for_medium = {
        "malformed": (keys.reply("r1"), b"\xc1\xc1\xc1"),
        "truncated": (keys.reply("r1"), reply[:-4]),
        "oversized": (keys.reply("r1"), b"\x00" * (codec.MAX_PAYLOAD + 1)),
        "version": (keys.reply("r1"), msgpack.packb({"v": 99, "k": "reply"})),
        "kind": (keys.reply("r1"), codec.encode_inbox(Inbox(tick=1))),
        "unknown-robot": (keys.reply("zz"), codec.encode_reply(Reply("zz", 5))),
        "stale-tick": (keys.reply("r1"), reply),  # tick 0, long past
        "mismatch": (keys.tx(1, "A"), codec.encode_burst("r2", 5, 0, Burst(1, (0,), "beacon", "A"))),
        # On r2's own keys, but as beacon A, or a data message carrying B's coordinates.
        "impersonation": (keys.tx(1, "r2"), codec.encode_burst("r2", 5, 0, Burst(1, (0,), "beacon", "A"))),
        "impersonation ": (keys.tx(2, "r2"), codec.encode_burst("r2", 5, 0, Burst(2, (0,), "message", "B", (9.0, 9.0, 0.0), payload=b""))),
        "field": (keys.tx(1, "r2"), codec.encode_burst("r2", 5, 0, Burst(1, (0,), "jammer"))),
        # A fix no reply counted, of a tick long past: the medium, which scores fixes, has no
        # truth kept for it. And an acknowledgement on the launcher's key in the recorder's name.
        "unscorable": (keys.pose("r1"), codec.encode_pose(PublishedFix("r1", 5, 999, Fix("paper", (50.0, 50.0, 0.0), 0.0)))),
        "mismatch ": (keys.ack("launcher"), codec.encode_ack("recorder", {"r1": 99})),
    }
    for key, payload in bad_for_medium.values():
        bus.put(key, payload)
    # Well formed but for a tick long past that ended no batch it had (the same batch sent again
    # after a reconnection is recognised and ignored; this is not that).
    nan_inbox = Inbox(tick=5, channel=1, sources=(Source("A", "A", 2),), readings=np.array([[np.nan] * 5, [-np.inf] * 5]))
    huge_shape = msgpack.unpackb(codec.encode_inbox(Inbox(tick=5)))
    huge_shape["rd"], huge_shape["shape"] = b"", [0, 2**64 - 1]  # zero bytes "fill" it; numpy would raise
    for payload in (b"junk", codec.encode_inbox(nan_inbox)[:10], codec.encode_inbox(nan_inbox), msgpack.packb(huge_shape)):
        bus.put(keys.rx("r1"), payload)
    for k in range(20):  # far ahead: held for a gap to fill, but no more than the medium resends
        bus.put(keys.rx("r1"), codec.encode_inbox(Inbox(tick=10**6 + 10 * k)))
    # A "let in again" batch of ticks to run unanswered that r2 never committed to: it froze r2
    # at tick 10**9 (every later inbox stale) or crashed it (a broken commitment, exit 7).
    bus.put(keys.rx("r2"), codec.encode_inboxes([Inbox(tick=10**9), Inbox(tick=10**9 + 1)], answer=False, resync=True))
    # For the launcher and the recorder, which every process publishes to: forged identities,
    # extras that would stand in for fields or break the summary, a burst repeating a slot.
    event = {"v": codec.VERSION, "k": "event", "tick": 3, "kind": "rejections", "robot": "r2", "text": "x"}
    forged_fix = PublishedFix("r1", 5, 999, Fix(method="paper", position=(50.0, 50.0, 0.0), heading=0.0))
    forged_record = FixRecord("r1", 5, 999, 0.05, "paper", (0.0, 0.0, 0.0), 0.0, (50.0, 50.0, 0.0), 0.0, 70.7, 0.0, None)
    for key, payload in (
        (keys.event("r2"), msgpack.packb({**event, "extra": {"rejections": 5}})),
        (keys.event("r2"), msgpack.packb({**event, "extra": {"tick": "zz"}})),
        (keys.event("r2"), codec.encode_event(3, "rejections", "r1", "x", rejections={"fake": 1})),
        (keys.pose("r2"), codec.encode_pose(forged_fix)),  # the medium, which scores fixes, refuses it
        (keys.fix("r2"), codec.encode_fix_record(forged_record)),  # a scored fix of r1 on r2's key
        (keys.tx(1, "A"), msgpack.packb({**msgpack.unpackb(codec.encode_burst("A", 5, 0, Burst(1, (0,), "beacon", "A"))), "slots": [0, 0]})),
    ):
        bus.put(key, payload)
    assert run.wait_finished(timeout_s=120)
    assert run.stop() == 0  # nobody died of it

    summary = run.summary
    medium = summary["rejections_by_source"]["medium"]
    for kind in ("malformed", "oversized", "version", "kind", "unknown-robot", "stale-tick", "field", "unscorable"):
        assert medium.get(kind, 0) >= 1, (kind, medium)
    assert medium.get("mismatch", 0) >= 3, medium  # a burst, a fix and an acknowledgement
    assert medium.get("impersonation", 0) >= 2, medium
    robot = summary["rejections_by_source"]["r1"]
    assert robot.get("malformed", 0) >= 2 and robot.get("stale-tick", 0) >= 1 and robot.get("field", 0) >= 1, robot
    assert robot.get("future-tick", 0) == 20 - 16, robot
    assert summary["rejections_by_source"]["r2"].get("uncommitted-tick", 0) >= 1, summary["rejections_by_source"]["r2"]
    for source in ("launcher", "recorder"):  # the event in r1's name, the scored fix on r2's key
        refused = summary["rejections_by_source"][source]
        assert refused.get("field", 0) >= 2 and refused.get("mismatch", 0) >= 2, (source, refused)
    assert "fake" not in summary["rejections"]  # r2 could not speak for r1
    assert summary["rejections"]["malformed"] >= 4
    # The run is exactly what it would have been without the noise.
    batch = run_batch(load_scenario(overrides=overrides))
    key = lambda f: (f["tick"], f["robot"])  # noqa: E731
    assert sorted(summary["fixes"], key=key) == sorted((r.to_dict() for r in batch.fixes), key=key)
    # The counts are in the recording too.
    session = read_session(str(run.record))
    assert session.rows("/metrics/rejections/medium/stale-tick") == 1
    assert session.rows("/metrics/rejections/r1/malformed") == 1


def test_a_commitment_too_big_for_one_payload_arrives_in_parts(swarm_launch):
    # 2000 packets per tick from each beacon and 120,000 per source: an agent commits to 60
    # ticks of 80 kB inboxes, 4.8 MB in all, over the 4 MiB a process accepts in one payload.
    overrides = ["slots_per_tick=2000", "beacons.packet_rate_hz=200000.0", "agent.packets_per_source=120000", "agent.fixes=1"]
    run = swarm_launch(overrides=overrides)
    assert run.wait_finished(timeout_s=240)
    assert run.stop() == 0
    assert "oversized" not in run.summary["rejections"], run.summary["rejections"]
    batch = run_batch(load_scenario(overrides=overrides))
    key = lambda f: (f["tick"], f["robot"])  # noqa: E731
    assert sorted(run.summary["fixes"], key=key) == sorted((r.to_dict() for r in batch.fixes), key=key)
