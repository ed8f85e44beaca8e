"""Batch simulator throughput: packet receptions (receivers x packets) per second as N grows.

For each N it builds 3 beacons + N - 3 agents spread over a square that grows with N (so the
swarm's density stays that of the 64-robot arena), runs the world's tick (``World.step``, the
vectorized core the medium runs) with the agents listening to the beacons' channels in turn as
the paper's protocol has them (:class:`Workload`), and counts the readings it computes. The Ns
are measured interleaved, a window of ticks of each in turn, and each N's cost per tick is its median window's (:func:`measure`): the machine is shared and its
speed drifts by up to 2x over seconds, which would otherwise land on whichever N ran then. Cost
per reception is printed next to the first N's, and the tick's cost is split into a part fixed
per tick and a part per reception by a least-squares fit over the Ns (:func:`tick_cost_fit`):
the fixed part is what a small swarm's few receptions cannot spread.

Inside the same ticks it also times the world's arithmetic on its own
(:func:`swarm.core.radio.received_powers` and :func:`swarm.core.radio.read_powers`: distances, powers and
readings over the delivered entries) without the bookkeeping around it (packets, plans, noise
draws, inboxes). How far that part's cost per reception spans over the Ns bounds how flat any
tick made of the same numpy calls can be.

    python tools/bench_batch.py [--ns 8 64 1024] [--seconds S] [--json PATH]
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

from swarm.core.world import delivery as delivery_module  # noqa: E402
from swarm.core.scenario import parse_scenario  # noqa: E402
from swarm.core.messages import FOREVER, Burst, Reply  # noqa: E402
from swarm.runtime.process import output_path  # noqa: E402
from swarm.core.world import World  # noqa: E402

DEFAULT_NS = (8, 16, 32, 64, 128, 256, 512, 1024)
#: Ticks an agent listens to one beacon: K = 100 packets at 10 per tick.
LISTEN_TICKS = 10
WARMUP_TICKS = 2 * LISTEN_TICKS
WINDOW_S = 0.01


def scenario_data(n: int, seed: int = 1) -> dict:
    rng = np.random.default_rng(seed)
    side = 6.0 * max(1.0, (n / 64) ** 0.5)
    robots = [
        {"id": "A", "role": "beacon-A", "position": [0.0, 0.0, 0.0], "channel": 1},
        {"id": "B", "role": "beacon-B", "position": [4.0, 0.0, 0.0], "channel": 2},
        {"id": "C", "role": "beacon-C", "position": [2.0, 3.4641016151377544, 0.0], "channel": 3},
    ]
    for k in range(n - 3):
        x, y = rng.uniform(-1.0, side - 1.0, size=2)
        robots.append({"id": f"r{k}", "role": "agent", "position": [float(x), float(y), 0.0]})
    return {"name": f"batch-{n}", "seed": seed, "robots": robots}


class _TimedArithmetic:
    """While entered, the world's arithmetic (``ARITHMETIC``, as the world's deliveries look it
    up in :mod:`swarm.core.world.delivery` on every step) adds the time spent inside to ``seconds``."""

    ARITHMETIC = ("received_powers", "read_powers")

    def __init__(self) -> None:
        self.seconds = 0.0
        self._originals = {name: getattr(delivery_module, name) for name in self.ARITHMETIC}

    def _timed(self, function):
        def timed(*args):
            start = time.perf_counter()
            result = function(*args)
            self.seconds += time.perf_counter() - start
            return result
        return timed

    def __enter__(self) -> "_TimedArithmetic":
        for name, function in self._originals.items():
            setattr(delivery_module, name, self._timed(function))
        return self

    def __exit__(self, *exc) -> None:
        for name, function in self._originals.items():
            setattr(delivery_module, name, function)


class Workload:
    """One N's world, driven as the paper's protocol drives it, timed window by window.

    Beacons serve a 10-packet burst every tick (a commitment until further notice); every agent listens to
    A, B and C in turn for ``LISTEN_TICKS`` ticks each (K = 100 packets), committing to each
    stretch, and the agents start round-robin, so a third of them hears each beacon. Every
    tick delivers as many readings (nothing moves, nothing is lost): they are counted after
    each window, outside the timing, and must not change.
    """

    def __init__(self, n: int, reading: _TimedArithmetic) -> None:
        self.n = n
        self.reading = reading
        self.world = World(parse_scenario(scenario_data(n)))
        channels = {"A": 1, "B": 2, "C": 3}
        self.beacons = {rid: Reply(rid, 0, bursts=(Burst(channels[rid], tuple(range(10)), "beacon", rid),), until=FOREVER)
                        for rid in self.world.ids if rid in channels}
        self.agents = [(rid, i) for i, rid in enumerate(self.world.ids) if rid not in channels]
        self._stretch, self._replies = -1, {}
        began = time.perf_counter()
        for _ in range(WARMUP_TICKS):  # first calls pay for caches and lazy imports: not timed
            inboxes = self.world.step(self.replies(self.world.tick))
        # Whole stretches, so every window pays its share of the new plans and noise blocks.
        stretches = WINDOW_S * WARMUP_TICKS / (time.perf_counter() - began) / LISTEN_TICKS
        self.window = LISTEN_TICKS * max(1, round(stretches))
        self.per_tick = self._readings(inboxes)
        self.costs: list[float] = []  # seconds per tick, one per window
        self.reading_costs: list[float] = []  # of which in the arithmetic

    def replies(self, tick: int) -> dict[str, Reply]:
        """Every robot's reply at ``tick``: the agents' are new at each stretch, as the medium
        gets them; within one, the same."""
        stretch = tick // LISTEN_TICKS
        if stretch != self._stretch:
            first = stretch * LISTEN_TICKS
            self._replies = {**self.beacons, **{
                rid: Reply(rid, first, channel=1 + (i + stretch) % 3, until=first + LISTEN_TICKS - 1) for rid, i in self.agents}}
            self._stretch = stretch
        return self._replies

    @staticmethod
    def _readings(inboxes) -> int:
        return sum(inbox.readings.size for inbox in inboxes.values())

    def run_window(self) -> None:
        # One stretch untimed first: the window measures this N's steady state, not the misses
        # in caches the previous N's window filled with its own arrays.
        for _ in range(LISTEN_TICKS):
            self.world.step(self.replies(self.world.tick))
        self.reading.seconds = 0.0
        start = time.perf_counter()
        for _ in range(self.window):
            inboxes = self.world.step(self.replies(self.world.tick))
        self.costs.append((time.perf_counter() - start) / self.window)
        self.reading_costs.append(self.reading.seconds / self.window)
        if self._readings(inboxes) != self.per_tick:
            raise RuntimeError(f"N={self.n}: a tick delivered {self._readings(inboxes)} readings, the first {self.per_tick}")

    def row(self) -> dict:
        cost = float(np.median(self.costs))
        ticks = self.window * len(self.costs)
        return {"n": self.n, "ticks": ticks, "windows": len(self.costs), "receptions": ticks * self.per_tick,
                "receptions_per_s": self.per_tick / cost, "ns_per_reception": 1e9 * cost / self.per_tick,
                "ms_per_tick": 1e3 * cost,
                "reading_ns_per_reception": 1e9 * float(np.median(self.reading_costs)) / self.per_tick}


def measure(ns: list[int], seconds: float) -> list[dict]:
    """Receptions per second of World.step at each N, interleaved: one window of
    ``WINDOW_S`` of each N in turn for ``seconds`` per N in all (at least three windows each),
    each N's cost per tick the median of its windows; and the part of it in the world's
    arithmetic, the same way."""
    with _TimedArithmetic() as reading:
        loads = [Workload(n, reading) for n in ns]
        start = time.perf_counter()
        while time.perf_counter() - start < seconds * len(ns) or len(loads[0].costs) < 3:
            for load in loads:
                load.run_window()
    return [load.row() for load in loads]


def tick_cost_fit(rows: list[dict]) -> tuple[float, float]:
    """``(fixed ms per tick, ns per reception)`` of the line ``ms_per_tick = fixed + c x
    receptions per tick`` through the rows, least squares in relative error (each row weighted
    by 1 / its ms per tick, so the small swarms count as much as the large ones). Needs two
    rows with different reception counts."""
    per_tick = np.array([r["receptions"] / r["ticks"] for r in rows])
    ms = np.array([r["ms_per_tick"] for r in rows])
    if len(np.unique(per_tick)) < 2:
        raise ValueError("the fit needs two Ns with different receptions per tick")
    slope, fixed = np.polyfit(per_tick, ms, 1, w=1.0 / ms)
    return float(fixed), float(slope * 1e6)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--ns", type=int, nargs="+", default=list(DEFAULT_NS))
    parser.add_argument("--seconds", type=float, default=2.0, help="time per N (the Ns run interleaved)")
    parser.add_argument("--json", default=None, type=output_path)
    args = parser.parse_args(argv)
    rows = measure(args.ns, args.seconds)
    print(f"{'N':>5} {'ticks':>6} {'receptions/s':>13} {'ns/reception':>12} {'ms/tick':>8} {'cost vs N=' + str(args.ns[0]):>12}"
          f" {'of it arithmetic':>16}")
    for row in rows:
        row["cost_ratio"] = row["ns_per_reception"] / rows[0]["ns_per_reception"]
        print(f"{row['n']:>5} {row['ticks']:>6} {row['receptions_per_s']:>13.3g} {row['ns_per_reception']:>12.0f} "
              f"{row['ms_per_tick']:>8.2f} {row['cost_ratio']:>12.2f} {row['reading_ns_per_reception']:>16.0f}")
    document = {"rows": rows}
    if len({r["receptions"] / r["ticks"] for r in rows}) > 1:
        fixed_ms, ns_per_reception = tick_cost_fit(rows)
        costs = [r["ns_per_reception"] for r in rows]
        reading_costs = [r["reading_ns_per_reception"] for r in rows]
        print(f"tick = {1e3 * fixed_ms:.0f} us fixed + {ns_per_reception:.0f} ns per reception (fit over the Ns); "
              f"cost per reception spans {max(costs) / min(costs):.2f}x, "
              f"the arithmetic's alone {max(reading_costs) / min(reading_costs):.2f}x")
        document.update(fixed_ms_per_tick=fixed_ms, fit_ns_per_reception=ns_per_reception, cost_span=max(costs) / min(costs),
                        reading_cost_span=max(reading_costs) / min(reading_costs))
    if args.json:
        Path(args.json).write_text(json.dumps(document, indent=2))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
