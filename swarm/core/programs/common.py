"""What both programs share: a tick's result, reading runs out of an inbox, the beacons' packet
schedule, and per-receiver running means."""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from swarm.core.estimators import BeaconObservation
from swarm.core.messages import Inbox, PublishedFix, Reply


@dataclass(frozen=True)
class Step:
    """What one tick of a program produced: its reply, maybe a fix, and events for the log
    (``(kind, text)`` pairs such as role changes)."""

    reply: Reply
    pose: PublishedFix | None = None
    events: tuple[tuple[str, str], ...] = ()


def runs_of(inbox: Inbox, role: str) -> list[np.ndarray]:
    """The reading blocks ``(packets, receivers)`` of every run of beacon ``role`` in ``inbox``."""
    readings = np.asarray(inbox.readings, dtype=float)
    blocks, start = [], 0
    for source in inbox.sources:
        if source.role == role and source.count:
            blocks.append(readings[start : start + source.count].reshape(source.count, -1))
        start += source.count
    return blocks


def packets_in_tick(rate_hz: float, dt_s: float, tick: int) -> int:
    """Packets sent in tick ``tick`` at ``rate_hz``: ``floor((k+1) r dt) - floor(k r dt)``."""
    per_tick = rate_hz * dt_s
    # The small guard keeps exact rates (1000 Hz x 10 ms) exact under float rounding.
    return math.floor((tick + 1) * per_tick + 1e-9) - math.floor(tick * per_tick + 1e-9)


@dataclass
class Accumulator:
    """Running sum and count of finite readings per receiver."""

    total: np.ndarray
    count: np.ndarray
    coordinates: tuple[float, float, float] | None = None

    @classmethod
    def empty(cls, receivers: int) -> "Accumulator":
        return cls(np.zeros(receivers), np.zeros(receivers, dtype=np.int64))

    def add(self, blocks: list[np.ndarray]) -> int:
        """Add the finite readings of reading blocks ``(packets, receivers)``; returns how many
        readings could not be used (not finite, or in a block of another layout's shape)."""
        rejected = 0
        for block in blocks:
            if block.shape[1] != len(self.total):
                rejected += block.size
                continue
            finite = np.isfinite(block)
            self.total += np.where(finite, block, 0.0).sum(axis=0)
            self.count += finite.sum(axis=0)
            rejected += int((~finite).sum())
        return rejected

    def observation(self) -> BeaconObservation:
        with np.errstate(invalid="ignore", divide="ignore"):
            mean = np.where(self.count > 0, self.total / np.maximum(self.count, 1), np.nan)
        coords = None if self.coordinates is None else np.array(self.coordinates, dtype=float)
        return BeaconObservation(mean=mean, count=self.count.copy(), coordinates=coords)
