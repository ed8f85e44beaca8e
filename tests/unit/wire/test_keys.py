import pytest

from swarm.wire.keys import Keys, KeyExprError, SenderMismatch


def test_every_key_starts_with_the_run_and_parses_back():
    keys = Keys("run1")
    cases = {
        keys.rx("r1"): ("rx", "r1"),
        keys.reply("r1"): ("reply", "r1"),
        keys.tx(3, "B"): ("tx", "3", "B"),
        keys.pose("r2"): ("pose", "r2"),
        keys.spec("A"): ("spec", "A"),
        keys.truth: ("truth",),
        keys.status: ("status",),
        keys.control: ("control",),
        keys.event("medium"): ("event", "medium"),
        keys.introspect("r1"): ("introspect", "r1"),
        keys.alive("robot", "r1"): ("alive", "robot", "r1"),
    }
    for key, parsed in cases.items():
        assert key.startswith("swarm/run1/")
        assert keys.parse(key) == parsed


def test_two_runs_never_share_a_key():
    a, b = Keys("a"), Keys("b")
    with pytest.raises(KeyExprError):
        b.parse(a.rx("r1"))


@pytest.mark.parametrize("bad", ["swarm/run1/rx", "swarm/run1/rx/r1/extra", "swarm/run1/tx/x/B", "swarm/run1/nope/r1",
                                 "other/run1/rx/r1", "swarm/run1/rx/r 1"])
def test_malformed_keys_are_refused(bad):
    with pytest.raises(KeyExprError):
        Keys("run1").parse(bad)


@pytest.mark.parametrize("bad", ["", "a/b", "a*", "x" * 65])
def test_names_that_would_break_key_expressions_are_refused(bad):
    with pytest.raises(KeyExprError):
        Keys(bad)
    with pytest.raises(KeyExprError):
        Keys("ok").rx(bad)


def test_scored_fixes_and_acknowledgements_have_their_own_keys():
    keys = Keys("run1")
    assert keys.parse(keys.fix("r1")) == ("fix", "r1")
    assert keys.parse(keys.ack("recorder")) == ("ack", "recorder")
    assert keys.fix() == "swarm/run1/fix/*" and keys.fix() != keys.pose()


def test_the_sender_a_key_names_must_be_the_one_its_payload_claims():
    keys = Keys("run1")
    assert keys.sender(keys.pose("r1"), "r1") == "r1"
    assert keys.sender(keys.tx(2, "B"), "B") == "B"
    with pytest.raises(SenderMismatch) as info:
        keys.sender(keys.pose("r1"), "r2")
    assert info.value.reason == "mismatch" and "pose on swarm/run1/pose/r1 claims to be from 'r2'" in str(info.value)
    with pytest.raises(KeyExprError) as info:
        keys.sender("swarm/run1/pose/r1/x", "r1")
    assert info.value.reason == "key"
    with pytest.raises(SenderMismatch):
        keys.sender(keys.truth, "medium")  # a key that names nobody
