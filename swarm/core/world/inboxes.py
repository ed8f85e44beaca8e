"""Each listening robot's inbox laid out from a tick's deliveries, run by run."""

from __future__ import annotations

import numpy as np

from swarm.core.messages import Burst, Source
from swarm.core.radio import Deliveries


#: Where one robot's inbox lies in a tick's deliveries: ``(robot id, channel, sources, start,
#: stop, shape, coordinates, ranges, robot index)``: its readings are ``readings[start:stop]``
#: of ``shape`` (packets, receivers), ``coordinates`` and ``ranges`` what the beacons announced,
#: by role. A plain tuple: a tick makes one per listening robot, and a named tuple costs ten times
#: as much to make.
InboxRun = tuple[str, int, tuple[Source, ...], int, int, tuple[int, int], dict, dict, int]


def inbox_runs(ids: list[str], receivers: list[int], order: list[int], tuned: list[int],
               bursts: list[tuple[str, Burst]], burst_of_packet: np.ndarray, deliveries: Deliveries) -> list[InboxRun]:
    """Per stepping robot of ``order`` (tuned to ``tuned``, with ``receivers[i]`` receivers
    each), its :data:`InboxRun` in ``deliveries`` of the packets of ``bursts``."""
    # Runs of packets from one burst at one robot: pairs come sorted by robot, then packet,
    # and a burst's packets are consecutive, so a run starts where (robot, burst) changes.
    # Found for all robots at once; per-run, not per-packet, work from here on.
    n_pairs = len(deliveries.robot)
    run_key = deliveries.robot * len(bursts) + burst_of_packet[deliveries.packet]
    new_run = np.empty(n_pairs, dtype=bool)
    new_run[:1] = True
    np.not_equal(run_key[1:], run_key[:-1], out=new_run[1:])
    run_start = new_run.nonzero()[0]
    run_robot = deliveries.robot[run_start].tolist()
    run_burst = burst_of_packet[deliveries.packet[run_start]].tolist()
    run_bounds = [*run_start.tolist(), n_pairs]

    # A robot's pairs, runs and readings are contiguous, in robot order, and only the robots
    # of ``order`` listen.
    runs = []
    run, entry = 0, 0
    for i, tuned_to in zip(order, tuned):
        sources, coordinates, ranges, packets = [], {}, {}, 0
        while run < len(run_robot) and run_robot[run] == i:
            who, burst = bursts[run_burst[run]]
            count = run_bounds[run + 1] - run_bounds[run]
            sources.append(Source(who, burst.role, count, burst.payload))
            if burst.coordinates is not None:
                coordinates[burst.role] = burst.coordinates
            if burst.ranges is not None:
                ranges[burst.role] = burst.ranges
            packets += count
            run += 1
        size = packets * receivers[i]
        runs.append((ids[i], tuned_to, tuple(sources), entry, entry + size, (packets, receivers[i]), coordinates, ranges, i))
        entry += size
    # Robots outside ``order`` are tuned to -1 and receive nothing: every run was handed out.
    assert run == len(run_robot) and entry == deliveries.readings.shape[-1]
    return runs
