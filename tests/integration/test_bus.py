"""The bus's query against queryables that appear late (swarm.bus), on a loopback router."""

from __future__ import annotations

import threading
import time

import pytest

from swarm.bus import Bus, BusConfig
from swarm.launcher import free_port


@pytest.fixture
def router():
    endpoint = f"tcp/127.0.0.1:{free_port()}"
    with Bus(BusConfig(connect=(), listen=(endpoint,), mode="router")):
        yield endpoint


def test_a_query_waits_for_a_queryable_declared_after_it(router, bus_to):
    asking, serving = bus_to(router), bus_to(router)
    replies = []
    asked = threading.Event()

    def ask() -> None:
        asked.set()
        replies.extend(asking.query("demo/late", timeout_s=5.0, await_queryable_s=10.0))

    thread = threading.Thread(target=ask)
    thread.start()
    asked.wait()
    serving.serve("demo/late", lambda _key: b"here")
    thread.join(15.0)
    assert not thread.is_alive()
    assert replies == [("demo/late", b"here")]


def test_a_query_without_a_queryable_ends_empty_after_its_wait(router, bus_to):
    started = time.monotonic()
    assert bus_to(router).query("demo/nobody", timeout_s=1.0, await_queryable_s=0.5) == []
    assert time.monotonic() - started < 5.0  # bounded: never a hang
