"""What a world keeps from one tick to the next: one cache, value keys, one invalidation rule.

A tick is mostly the last one again (beacons serve the same burst, agents stand still and
listen to one beacon for ``K`` packets), so :class:`~swarm.core.world.World` keeps what it
computed, stage by stage. Each stage is kept with the *value* it was made for (its key) and
lists the stages it is made from:

==============  ==============================================  ====================
stage           key (what it was made for)                      made from
==============  ==============================================  ====================
transmissions   the packets on air: per robot, the channel,     (nothing)
                slots and kind of each burst
plan            every robot's channel (and the tick, when a     transmissions
                plan cannot be reused)
noise           the ticks its block of draws covers (a block    plan
                holds for any tick it covers)
powers          the poses of the robots the plan involves       plan
readings        the ticks its block of readings covers          noise, powers
runs            what the bursts announce, and which of the      plan
                plan's pairs the SIR threshold keeps
==============  ==============================================  ====================

The one rule: a stage is used while its key holds; a stage made anew drops every stage made
from it, directly or not. A cache made with ``enabled=False`` keeps nothing: the world then
makes every tick's deliveries with :func:`swarm.core.radio.receive`, the reference the kept
stages are tested against.
"""

from __future__ import annotations

from typing import Any, NamedTuple

#: Each stage and the stages it is made from.
STAGES: dict[str, tuple[str, ...]] = {
    "transmissions": (),
    "plan": ("transmissions",),
    "noise": ("plan",),
    "powers": ("plan",),
    "readings": ("noise", "powers"),
    "runs": ("plan",),
}


def _dependents(stage: str) -> tuple[str, ...]:
    """The stages made from ``stage``, directly or through others (``stage`` first)."""
    found = [stage]
    for name, sources in STAGES.items():
        if any(source in found for source in sources) and name not in found:
            found.append(name)
    return tuple(found)


_DROPPED = {stage: _dependents(stage) for stage in STAGES}


class Kept(NamedTuple):
    """A stage's value and the key it was made for."""

    key: Any
    value: Any


class DeliveryCache:
    """The stages a world keeps (module docstring), each with the key it was made for."""

    def __init__(self, enabled: bool = True) -> None:
        self.enabled = enabled
        self._entries: dict[str, Kept] = {}

    def find(self, stage: str, key: Any) -> Kept | None:
        """What is kept for ``stage`` if it was made for ``key``, else None."""
        kept = self._entries.get(stage)
        return kept if kept is not None and (kept.key is key or kept.key == key) else None

    def find_block(self, stage: str, tick: int) -> Kept | None:
        """What is kept for ``stage``, a block of ticks under the key ``(first tick, ticks)``,
        if it covers ``tick``, else None."""
        kept = self._entries.get(stage)
        return kept if kept is not None and kept.key[0] <= tick < kept.key[0] + kept.key[1] else None

    def keep(self, stage: str, key: Any, value: Any) -> Kept:
        """Keep ``value`` for ``stage`` under ``key``, dropping every stage made from the one it
        replaces."""
        for dropped in _DROPPED[stage]:
            self._entries.pop(dropped, None)
        kept = Kept(key, value)
        if self.enabled:
            self._entries[stage] = kept
        return kept
