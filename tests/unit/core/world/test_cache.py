"""The world's cache (swarm.core.world.cache): value keys and its one invalidation rule."""

from __future__ import annotations

import pytest

from swarm.core.world.cache import STAGES, DeliveryCache


def filled() -> DeliveryCache:
    cache = DeliveryCache()
    for stage in STAGES:
        cache.keep(stage, "key", stage)
    return cache


def test_a_stage_is_found_by_an_equal_key_only():
    cache = DeliveryCache()
    cache.keep("plan", (1, 2, 3), "the plan")
    assert cache.find("plan", (1, 2, 3)).value == "the plan"  # an equal key, another object
    assert cache.find("plan", (1, 2, 4)) is None
    assert cache.find("noise", (1, 2, 3)) is None


def test_a_block_is_found_for_every_tick_it_covers():
    cache = DeliveryCache()
    cache.keep("noise", (10, 5), "draws")
    assert [tick for tick in range(8, 17) if cache.find_block("noise", tick) is not None] == [10, 11, 12, 13, 14]


@pytest.mark.parametrize(("remade", "dropped"), [
    ("transmissions", set(STAGES)),
    ("plan", {"plan", "noise", "powers", "readings", "runs"}),
    ("noise", {"noise", "readings"}),
    ("powers", {"powers", "readings"}),
    ("readings", {"readings"}),
    ("runs", {"runs"}),
])
def test_a_stage_made_anew_drops_every_stage_made_from_it_and_no_other(remade, dropped):
    cache = filled()
    cache.keep(remade, "new key", "new value")
    kept = {stage for stage in STAGES if cache.find(stage, "key") is not None}
    assert kept == set(STAGES) - dropped
    assert cache.find(remade, "new key").value == "new value"


def test_a_disabled_cache_keeps_nothing():
    cache = DeliveryCache(enabled=False)
    assert cache.keep("plan", "key", "the plan").value == "the plan"
    assert cache.find("plan", "key") is None
