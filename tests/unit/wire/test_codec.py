"""The wire format: golden bytes pin it, round trips keep every bit, bad payloads are rejected."""

import dataclasses

import msgpack
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from swarm.wire import codec
from swarm.core.scenario import load_scenario
from swarm.core.estimators import Fix
from swarm.core.evaluate import FixRecord
from swarm.core.messages import Burst, Inbox, PublishedFix, Reply, Source
from swarm.core.programs import robot_spec

# Golden payloads of schema version 3 (version 1 named the per-tick reply "report"; version 3 made
# cross-talk data messages: bursts of kind "message" with a payload, inbox runs that carry it, links in the status). A change here is a wire-format change: bump VERSION.
GOLDEN_REPLY = bytes.fromhex(
    "8aa17603a16ba57265706c79a5726f626f74a27231a47469636b0ca2636802a662757273747301a3636d6492cb3fe000"
    "0000000000cbbfd0000000000000a5666978657303a4646f6e65c2a5756e74696cff"
)
GOLDEN_BURST = bytes.fromhex(
    "8ca17603a16ba27478a5726f626f74a142a47469636b07a373657100a2636802a5736c6f747393000102a46b696e64a6"
    "626561636f6ea4726f6c65a142a6636f6f72647393cb4010000000000000cb0000000000000000cb0000000000000000"
    "a672616e676573c0a464617461c0"
)
GOLDEN_INBOX = bytes.fromhex(
    "8ba17603a16ba5696e626f78a47469636b05a2636801a37372639293a141a1410194a27232a001c4026869a27264c420"
    "000000000000d03f000000000000e03f000000000000c03f000000000000f03fa57368617065920202a6636f6f726473"
    "80a672616e67657380a36f646f92cb0000000000000000cb0000000000000000a46c6f737490"
)
GOLDEN_POSE = bytes.fromhex(
    "8ba17603a16ba4706f7365a5726f626f74a27231a47469636b1ea5696e64657800a66d6574686f64a57061706572a370"
    "6f7393cb3ff0000000000000cb4000000000000000cb0000000000000000a3686467cb3fe0000000000000a3636f76c0"
    "a6726561736f6ec0a664657461696ca0"
)
GOLDEN_MESSAGE = bytes.fromhex(
    "8ca17603a16ba27478a5726f626f74a27232a47469636b09a373657101a2636803a5736c6f74739104a46b696e64a76d"
    "657373616765a4726f6c65a0a6636f6f726473c0a672616e676573c0a464617461c4060068656c6c6f"
)
GOLDEN_CONTROL = bytes.fromhex("83a17603a16ba7636f6e74726f6ca3636d64a873687574646f776e")


def test_reply_golden_bytes():
    reply = Reply("r1", 12, 2, (Burst(2, (0,), "message", payload=b"hi"),), (0.5, -0.25), 3, False)
    assert codec.encode_reply(reply) == GOLDEN_REPLY
    decoded, bursts = codec.decode_reply(GOLDEN_REPLY)
    assert decoded.until == -1
    assert bursts == 1
    assert (decoded.robot, decoded.tick, decoded.channel, decoded.command, decoded.fixes, decoded.done) == (
        "r1", 12, 2, (0.5, -0.25), 3, False)


def test_burst_golden_bytes():
    burst = Burst(2, (0, 1, 2), "beacon", "B", (4.0, 0.0, 0.0))
    assert codec.encode_burst("B", 7, 0, burst) == GOLDEN_BURST
    assert codec.decode_burst(GOLDEN_BURST) == ("B", 7, 0, burst)


def test_inbox_golden_bytes():
    inbox = Inbox(5, 1, (Source("A", "A", 1), Source("r2", "", 1, b"hi")), np.array([[0.25, 0.5], [0.125, 1.0]]), {}, {},
                  (0.0, 0.0))
    assert codec.encode_inbox(inbox) == GOLDEN_INBOX
    decoded = codec.decode_inbox(GOLDEN_INBOX)
    assert decoded.readings.tolist() == [[0.25, 0.5], [0.125, 1.0]]
    assert decoded.sources == (("A", "A", 1, None), ("r2", "", 1, b"hi"))
    assert decoded.messages[0].sender == "r2" and decoded.messages[0].payload == b"hi"
    assert decoded.messages[0].readings.tolist() == [0.125, 1.0]


def test_message_burst_golden_bytes():
    burst = Burst.message(3, b"\x00hello", slot=4)
    assert codec.encode_burst("r2", 9, 1, burst) == GOLDEN_MESSAGE
    assert codec.decode_burst(GOLDEN_MESSAGE) == ("r2", 9, 1, burst)


def test_pose_golden_bytes():
    pose = PublishedFix("r1", 30, 0, Fix("paper", np.array([1.0, 2.0, 0.0]), 0.5))
    assert codec.encode_pose(pose) == GOLDEN_POSE
    decoded = codec.decode_pose(GOLDEN_POSE)
    assert decoded.fix.position.tolist() == [1.0, 2.0, 0.0] and decoded.fix.heading == 0.5


def test_a_batch_of_inboxes_comes_back_in_tick_order_and_gaps_are_refused():
    batch = [Inbox(7, 1, (Source("A", "A", 1),), np.array([[0.5, 0.25]])), Inbox(8), Inbox(9, lost=("B",))]
    back, answer, resync = codec.decode_inboxes(codec.encode_inboxes(batch))
    assert answer and not resync and [i.tick for i in back] == [7, 8, 9] and back[2].lost == ("B",)
    assert back[0].readings.tolist() == [[0.5, 0.25]]
    assert codec.decode_inboxes(codec.encode_inboxes(batch, answer=False))[1] is False
    assert codec.decode_inboxes(codec.encode_inboxes(batch, resync=True))[2] is True
    assert [i.tick for i in codec.decode_inboxes(GOLDEN_INBOX)[0]] == [5]  # a single inbox is a batch of one
    with pytest.raises(codec.CodecError, match="consecutive"):
        codec.decode_inboxes(codec.encode_inboxes([Inbox(7), Inbox(9)]))


def test_control_golden_bytes():
    assert codec.encode_control("shutdown") == GOLDEN_CONTROL
    assert codec.decode_control(GOLDEN_CONTROL) == "shutdown"


def test_floats_cross_the_wire_bit_for_bit():
    rng = np.random.default_rng(1)
    readings = rng.normal(size=(7, 5)) * 10.0 ** rng.integers(-300, 300, size=(7, 5))
    inbox = Inbox(3, 2, (Source("A", "A", 3), Source("r1", "", 1), Source("C", "C", 3)), readings, {"B": (4.0, 1e-300, -0.0)}, {}, (0.1, 0.2))
    decoded = codec.decode_inbox(codec.encode_inbox(inbox))
    assert decoded.readings.tobytes() == readings.tobytes()
    assert decoded.coordinates == {"B": (4.0, 1e-300, -0.0)}
    cov = rng.normal(size=(4, 4))
    pose = PublishedFix("r9", 1, 2, Fix("ml", rng.normal(size=3), 0.123456789, cov))
    back = codec.decode_pose(codec.encode_pose(pose)).fix
    assert back.position.tobytes() == pose.fix.position.tobytes() and back.covariance.tobytes() == cov.tobytes()


def test_spec_round_trip_holds_no_pose():
    scenario = load_scenario()
    spec = robot_spec(scenario, "r1")
    assert codec.decode_spec(codec.encode_spec(spec)) == spec
    assert not hasattr(spec, "position") and not hasattr(spec, "heading_deg")


def test_truth_round_trip():
    poses = np.arange(8.0).reshape(2, 4)
    tick, ids, roles, back = codec.decode_truth(codec.encode_truth(9, ["A", "r1"], ["beacon-A", "agent"], poses))
    assert (tick, ids, roles) == (9, ("A", "r1"), ("beacon-A", "agent")) and np.array_equal(back, poses)


@pytest.mark.parametrize(
    ("payload", "reason"),
    [
        (b"\xc1", "malformed"),
        (b"", "malformed"),
        (msgpack.packb([1, 2]), "malformed"),
        (msgpack.packb({"v": 1, "k": "reply"}), "version"),
        (msgpack.packb({"k": "reply"}), "version"),
        (msgpack.packb({"v": True, "k": "reply"}), "version"),  # True == 1 in Python
        (msgpack.packb({"v": 1.0, "k": "reply"}), "version"),
        (msgpack.packb({"v": codec.VERSION, "k": "inbox"}), "kind"),
        (msgpack.packb({"v": codec.VERSION, "k": "reply", "robot": "r1"}), "field"),
        (GOLDEN_REPLY[:-3], "malformed"),
        (b"\x00" * (codec.MAX_PAYLOAD + 1), "oversized"),
    ],
)
def test_bad_payloads_are_rejected_with_their_reason(payload, reason):
    with pytest.raises(codec.CodecError) as info:
        codec.decode_reply(payload)
    assert info.value.reason == reason


def test_inbox_with_readings_that_do_not_fill_their_shape_is_rejected():
    data = msgpack.unpackb(GOLDEN_INBOX)
    data["shape"] = [2, 3]
    with pytest.raises(codec.CodecError, match="do not fill"):
        codec.decode_inbox(msgpack.packb(data))


@pytest.mark.parametrize("shape", [[0, 2**64 - 1], [2**40, 0], [1, 1, 1, 0], [0, 0, 0]])
def test_an_array_shape_no_payload_can_hold_is_rejected(shape):
    # Zero elements fill the byte count, but numpy would refuse the reshape (or a robot would
    # take a 3-D array for its 2-D readings).
    data = msgpack.unpackb(GOLDEN_INBOX)
    data["rd"], data["shape"] = b"", shape
    with pytest.raises(codec.CodecError, match="no array"):
        codec.decode_inbox(msgpack.packb(data))


@pytest.mark.parametrize(("field", "value"), [("slots", [0, 1, 1]), ("seq", -1)])
def test_a_burst_with_a_repeated_slot_or_a_negative_number_is_rejected(field, value):
    data = msgpack.unpackb(GOLDEN_BURST)
    data[field] = value
    with pytest.raises(codec.CodecError) as info:
        codec.decode_burst(msgpack.packb(data))
    assert info.value.reason == "field"


def test_event_extras_are_typed_and_cannot_stand_in_for_fields():
    event = codec.decode_event(codec.encode_event(4, "rejections", "r1", "2 inputs rejected", rejections={"malformed": 2}))
    assert event == {"tick": 4, "kind": "rejections", "robot": "r1", "text": "2 inputs rejected", "rejections": {"malformed": 2}}
    timing = codec.decode_event(codec.encode_event(9, "finished", "medium", "", timing={"ticks": 9, "p50_ms": 0.5}))
    assert timing["timing"] == {"ticks": 9, "p50_ms": 0.5}
    for extra in ({"tick": "zz"}, {"robot": "r2"}, {"rejections": 5}, {"rejections": {"x": -1}}, {"rejections": {"x": 1.5}},
                  {"timing": {"p50_ms": float("nan")}}, {"rejections": {"x": True}}, {"colour": {}}):
        with pytest.raises(codec.CodecError) as info:
            codec.decode_event(msgpack.packb({"v": codec.VERSION, "k": "event", "tick": 4, "kind": "k", "robot": "r1", "text": "", "extra": extra}))
        assert info.value.reason == "field", extra


def test_a_fix_that_claims_success_without_a_finite_pose_is_rejected():
    data = msgpack.unpackb(GOLDEN_POSE)
    data["pos"] = [float("nan"), 0.0, 0.0]
    with pytest.raises(codec.CodecError):
        codec.decode_pose(msgpack.packb(data))


DECODERS = [
    codec.decode_inbox, codec.decode_inboxes, codec.decode_reply, codec.decode_burst, codec.decode_pose, codec.decode_truth,
    codec.decode_spec, codec.decode_status, codec.decode_event, codec.decode_control, codec.decode_fix_record,
    codec.decode_ack,
]

plain = st.recursive(
    st.none() | st.booleans() | st.integers(-(2**63), 2**64 - 1) | st.floats() | st.text(max_size=8) | st.binary(max_size=16),
    lambda children: st.lists(children, max_size=4) | st.dictionaries(st.text(max_size=6), children, max_size=5),
    max_leaves=20,
)


def _mutated(golden: bytes):
    base = msgpack.unpackb(golden)
    return st.dictionaries(st.sampled_from(sorted(base) + ["x"]), plain, max_size=4).map(lambda d: {**base, **d})


@settings(max_examples=300, deadline=None)
@given(st.binary(max_size=64) | plain.map(lambda v: msgpack.packb(v, use_bin_type=True)))
def test_no_decoder_raises_anything_but_codec_error_on_arbitrary_bytes(payload):
    for decode in DECODERS:
        try:
            decode(payload)
        except codec.CodecError:
            pass


@settings(max_examples=300, deadline=None)
@given(st.sampled_from([GOLDEN_REPLY, GOLDEN_BURST, GOLDEN_INBOX, GOLDEN_POSE]).flatmap(_mutated))
def test_no_decoder_raises_anything_but_codec_error_on_mutated_fields(data):
    payload = msgpack.packb(data, use_bin_type=True)
    for decode in DECODERS:
        try:
            decode(payload)
        except codec.CodecError:
            pass


# A fix the medium scored (kind "fix", on fix/<robot>), an acknowledgement of the end of the
# run (kind "ack"), and a final status carrying the scored counts.
GOLDEN_FIX_RECORD = bytes.fromhex(
    "de0010a17603a16ba3666978a5726f626f74a27231a47469636b1ea5696e64657802a174cb3fd3333333333333a66d65"
    "74686f64a57061706572a5747275746893cb3ff0000000000000cb4000000000000000cb0000000000000000a9747275"
    "74685f686467cb3fe0000000000000a365737493cb3ff4000000000000cb4000000000000000cb0000000000000000a3"
    "686467cb3fd0000000000000a3657272cb3fd0000000000000a76864675f657272cbbfd0000000000000a6726561736f"
    "6ec0a3636f7694cb3ff0000000000000cb0000000000000000cb0000000000000000cb4000000000000000a5636f765f"
    "6e02"
)
GOLDEN_ACK = bytes.fromhex("84a17603a16ba361636ba773657276696365a87265636f72646572a673636f72656481a2723104")
GOLDEN_STATUS = bytes.fromhex(
    "88a17603a16ba6737461747573a57374617465a866696e6973686564a47469636b07a5666978657381a2723104a66465"
    "7461696ca4646f6e65a673636f72656481a2723104a56c696e6b739193a27231a2723203"
)
SCORED = FixRecord("r1", 30, 2, 0.3, "paper", (1.0, 2.0, 0.0), 0.5, (1.25, 2.0, 0.0), 0.25, 0.25, -0.25, None,
                   ((1.0, 0.0), (0.0, 2.0)))


def test_fix_record_golden_bytes():
    assert codec.encode_fix_record(SCORED) == GOLDEN_FIX_RECORD
    assert codec.decode_fix_record(GOLDEN_FIX_RECORD) == SCORED


def test_ack_and_final_status_golden_bytes():
    assert codec.encode_ack("recorder", {"r1": 4}) == GOLDEN_ACK
    assert codec.decode_ack(GOLDEN_ACK) == ("recorder", {"r1": 4})
    assert codec.encode_status("finished", 7, {"r1": 4}, "done", scored={"r1": 4}, links={("r1", "r2"): 3}) == GOLDEN_STATUS
    assert codec.decode_status(GOLDEN_STATUS)["scored"] == {"r1": 4}
    assert codec.decode_status(GOLDEN_STATUS)["links"] == {("r1", "r2"): 3}
    # A progress status without the counts (as sent before the medium scored fixes) has none.
    assert codec.decode_status(codec.encode_status("running", 3, {"r1": 0}))["scored"] == {}


def test_a_scored_fix_keeps_every_bit_and_a_failed_one_its_reason():
    exact = dataclasses.replace(SCORED, error_m=0.1 + 0.2, truth=(1 / 3, -2 / 7, 0.0))
    assert codec.decode_fix_record(codec.encode_fix_record(exact)) == exact
    failed = FixRecord("r2", 4, 0, 0.04, "paper", (1.0, 2.0, 0.0), 0.5, None, None, None, None, "frame-lost")
    assert codec.decode_fix_record(codec.encode_fix_record(failed)) == failed


@pytest.mark.parametrize("change", [{"est": None}, {"reason": "x"}, {"cov_n": 0}, {"cov": [1.0]}, {"truth": [1.0]},
                                    {"tick": "7"}])
def test_a_scored_fix_that_contradicts_itself_is_refused(change):
    data = {**msgpack.unpackb(GOLDEN_FIX_RECORD), **change}
    with pytest.raises(codec.CodecError) as info:
        codec.decode_fix_record(msgpack.packb(data))
    assert info.value.reason == "field"


def test_an_ack_with_a_negative_count_is_refused():
    with pytest.raises(codec.CodecError):
        codec.decode_ack(msgpack.packb({**msgpack.unpackb(GOLDEN_ACK), "scored": {"r1": -1}}))


@settings(max_examples=300, deadline=None)
@given(st.sampled_from([GOLDEN_FIX_RECORD, GOLDEN_ACK, GOLDEN_STATUS]).flatmap(_mutated))
def test_no_decoder_raises_anything_but_codec_error_on_mutated_end_of_run_fields(data):
    payload = msgpack.packb(data, use_bin_type=True)
    for decode in DECODERS:
        try:
            decode(payload)
        except codec.CodecError:
            pass
