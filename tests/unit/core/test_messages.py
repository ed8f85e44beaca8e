"""The message types (swarm.core.messages)."""

from __future__ import annotations

import dataclasses
import inspect
import pickle

import numpy as np
import pytest

from swarm.core.messages import Inbox, Source


def test_inbox_init_takes_exactly_the_fields_in_order_with_their_defaults():
    # Inbox writes its own __init__ (one dict update instead of a setattr per field): it must
    # not drift from the fields, or replace() and the codec would lose or misplace one.
    parameters = list(inspect.signature(Inbox.__init__).parameters.values())[1:]
    fields = dataclasses.fields(Inbox)
    assert [p.name for p in parameters] == [f.name for f in fields]
    for parameter, field in zip(parameters, fields):
        if field.default is not dataclasses.MISSING:
            assert parameter.default == field.default, field.name
        elif field.default_factory is not dataclasses.MISSING:
            assert parameter.default is None, field.name  # None stands for a fresh default
        else:
            assert parameter.default is inspect.Parameter.empty, field.name


def test_inbox_defaults_are_fresh_and_the_instance_is_frozen():
    a, b = Inbox(1), Inbox(2)
    assert a.readings.shape == (0, 0) and a.coordinates == {} and a.ranges == {}
    assert a.coordinates is not b.coordinates and a.readings is not b.readings
    with pytest.raises(dataclasses.FrozenInstanceError):
        a.tick = 3


def test_inbox_replace_and_pickle_keep_every_field():
    inbox = Inbox(4, 2, (Source("A", "A", 1),), np.array([[0.5, 0.25]]), {"A": (0.0, 0.0, 0.0)}, {}, (0.1, 0.0), ("B",))
    moved = dataclasses.replace(inbox, tick=5)
    copied = pickle.loads(pickle.dumps(inbox))
    assert moved.tick == 5 and copied.tick == 4
    for copy in (moved, copied):
        assert np.array_equal(copy.readings, inbox.readings)
        for name in ("channel", "sources", "coordinates", "ranges", "odometry", "lost"):
            assert getattr(copy, name) == getattr(inbox, name), name
