"""The wall-clock side of the tick loop: latencies, real-time pacing, progress cadence."""

from __future__ import annotations

import time

from swarm.core.evaluate import LatencyHistogram

#: Publish a progress status at most this often (seconds of wall time).
STATUS_INTERVAL_S = 0.25


class TickClock:
    """Measures each tick (first inbox sent -> last reply in), paces the run at ``realtime``
    times real time when asked, and says when a progress status is due.

    Wall time counts from :meth:`start`, the first tick: the wait for every member's token
    before it is start-up, not ticking (counted in, it lowered ``ticks_per_s`` by the start-up
    time, and real-time pacing let the first ticks run unpaced to catch up with it).
    """

    def __init__(self, dt_s: float, realtime: float | None) -> None:
        self.dt_s = dt_s
        self.realtime = realtime
        self.latencies = LatencyHistogram()
        self.start()

    def start(self) -> None:
        """The first tick is about to go out: wall time and pacing count from now."""
        self.wall_start = self.last_status = time.monotonic()

    def answered(self, seconds: float) -> None:
        self.latencies.add(seconds)

    def pace(self, next_tick: int) -> None:
        """With ``realtime``, wait until ``next_tick`` is due."""
        if self.realtime:
            delay = self.wall_start + next_tick * self.dt_s / self.realtime - time.monotonic()
            if delay > 0:
                time.sleep(delay)

    def status_due(self) -> bool:
        if time.monotonic() - self.last_status > STATUS_INTERVAL_S:
            self.last_status = time.monotonic()
            return True
        return False

    def timing(self) -> dict:
        """Ticks, wall seconds, ticks per second and the latency p50/p99 (ms) so far."""
        wall = time.monotonic() - self.wall_start
        ticks = self.latencies.total
        timing = {"ticks": ticks, "wall_s": wall, "ticks_per_s": ticks / wall if wall > 0 else 0.0}
        if ticks:
            timing.update(p50_ms=1e3 * self.latencies.percentile(50), p99_ms=1e3 * self.latencies.percentile(99))
        return timing
