"""Hostile and broken input on a real run: rejected, counted per kind, never fatal, never silent."""

import msgpack
import numpy as np
import pytest

from services.recorder import read_session
from swarm import codec
from swarm.config import load_scenario
from swarm.keys import Keys
from swarm.messages import Burst, Inbox, Report, Source
from swarm.sim import run_batch

pytestmark = pytest.mark.integration


def test_bad_input_is_rejected_counted_and_changes_nothing(swarm_launch, bus_to):
    overrides = ["agent.fixes=20"]  # long enough (a few seconds) to still be running when hit
    run = swarm_launch(overrides=overrides)
    keys = Keys(run.run_id)
    run.wait_for_fixes(1)
    bus = bus_to(run.endpoint)
    report = codec.encode_report(Report("r1", 0))
    bad_for_medium = {
        "malformed": (keys.report("r1"), b"\xc1\xc1\xc1"),
        "truncated": (keys.report("r1"), report[:-4]),
        "oversized": (keys.report("r1"), b"\x00" * (codec.MAX_PAYLOAD + 1)),
        "version": (keys.report("r1"), msgpack.packb({"v": 99, "k": "report"})),
        "kind": (keys.report("r1"), codec.encode_inbox(Inbox(tick=1))),
        "unknown-robot": (keys.report("zz"), codec.encode_report(Report("zz", 5))),
        "stale-tick": (keys.report("r1"), report),  # tick 0, long past
        "mismatch": (keys.tx(1, "A"), codec.encode_burst("r2", 5, 0, Burst(1, (0,), "beacon", "A"))),
    }
    for key, payload in bad_for_medium.values():
        bus.put(key, payload)
    # Well formed but for a tick long past that ended no batch it had (the same batch sent again
    # after a reconnection is recognised and ignored; this is not that).
    nan_inbox = Inbox(tick=5, channel=1, sources=(Source("A", "A", 2),), readings=np.array([[np.nan] * 5, [-np.inf] * 5]))
    for payload in (b"junk", codec.encode_inbox(nan_inbox)[:10], codec.encode_inbox(nan_inbox)):
        bus.put(keys.rx("r1"), payload)
    assert run.wait_finished(timeout_s=120)
    assert run.stop() == 0  # nobody died of it

    summary = run.summary
    medium = summary["rejections_by_source"]["medium"]
    for kind in ("malformed", "oversized", "version", "kind", "unknown-robot", "stale-tick", "mismatch"):
        assert medium.get(kind, 0) >= 1, (kind, medium)
    robot = summary["rejections_by_source"]["r1"]
    assert robot.get("malformed", 0) >= 2 and robot.get("stale-tick", 0) >= 1, robot
    assert summary["rejections"]["malformed"] >= 4
    # The run is exactly what it would have been without the noise.
    batch = run_batch(load_scenario(overrides=overrides))
    key = lambda f: (f["tick"], f["robot"])  # noqa: E731
    assert sorted(summary["fixes"], key=key) == sorted((r.to_dict() for r in batch.fixes), key=key)
    # The counts are in the recording too.
    session = read_session(str(run.record))
    assert session.rows("/metrics/rejections/medium/stale-tick") == 1
    assert session.rows("/metrics/rejections/r1/malformed") == 1
