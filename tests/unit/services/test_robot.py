"""The robot process's start (services.robot), against a stand-in bus."""

from __future__ import annotations

from swarm.wire import codec
from swarm.core.scenario import load_scenario
from swarm.wire.keys import Keys
from services.robot import fetch_spec
from swarm.core.programs import robot_spec


class LateQueryableBus:
    """A bus whose spec queries reach nobody ``misses`` times, then the medium's queryable."""

    def __init__(self, payload: bytes, misses: int) -> None:
        self.payload, self.misses, self.asked = payload, misses, 0

    def query(self, key: str, timeout_s: float) -> list[tuple[str, bytes]]:
        assert timeout_s > 0
        self.asked += 1
        return [] if self.asked <= self.misses else [(key, self.payload)]


def test_the_spec_is_asked_again_until_the_medium_s_queryable_is_reachable():
    spec = robot_spec(load_scenario(), "r1")
    bus = LateQueryableBus(codec.encode_spec(spec), misses=3)
    assert fetch_spec(bus, Keys("run1"), "r1", timeout_s=5.0) == spec
    assert bus.asked == 4


def test_no_spec_within_the_timeout_is_none_not_a_hang():
    bus = LateQueryableBus(b"", misses=10**9)
    assert fetch_spec(bus, Keys("run1"), "r1", timeout_s=0.3) is None
    assert bus.asked >= 1
