import pytest

from swarm.wire.keys import Keys, KeyExprError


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
