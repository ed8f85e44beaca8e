"""What the built-in programs share: the beacons' packet schedule and per-receiver running means."""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from swarm.core.estimators import BeaconObservation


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

    def add(self, block: np.ndarray) -> int:
        """Add the finite readings of a block ``(packets, receivers)`` (as
        :meth:`Inbox.packets` gives them); returns how many readings could not be used (not
        finite, or in a block of another layout's shape)."""
        if not len(block):
            return 0
        if block.shape[1] != len(self.total):
            return block.size
        finite = np.isfinite(block)
        self.total += np.where(finite, block, 0.0).sum(axis=0)
        self.count += finite.sum(axis=0)
        return int((~finite).sum())

    def observation(self) -> BeaconObservation:
        with np.errstate(invalid="ignore", divide="ignore"):
            mean = np.where(self.count > 0, self.total / np.maximum(self.count, 1), np.nan)
        coords = None if self.coordinates is None else np.array(self.coordinates, dtype=float)
        return BeaconObservation(mean=mean, count=self.count.copy(), coordinates=coords)
