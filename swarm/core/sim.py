"""The in-process batch simulator: the distributed runtime's tick loop on an in-memory bus.

It drives the same :class:`swarm.core.world.World` the medium service runs and the same robot
programs the robot processes run, in the same order per tick (replies of tick ``k``, then
deliveries, then inboxes of ``k + 1``), so a scenario and seed give the same fixes here and
through ``swarm launch``. Scheduled robot faults (``[[faults]]``) take the robot out of the world
at their tick, as the medium does when a robot's liveliness token goes; so does a robot program
that raises (its robot process would exit), with the traceback in a ``program-failed`` event.
"""

from __future__ import annotations

import traceback
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field

import numpy as np

from swarm.core.scenario import Scenario
from swarm.core.evaluate import FixRecord, score
from swarm.core.messages import Inbox, Reply
from swarm.core.programs import ProgramHost, robot_spec
from swarm.core.world import World


@dataclass(frozen=True)
class BatchResult:
    """Fixes of a batch run (in the order they were made), its events (``{"tick", "kind",
    "robot", "text"}``, as in a launch summary), how many ticks it took, the robots whose program
    raised (``failed``: robot -> traceback), the actions each robot's host refused
    (``refused``: robot -> kind -> count) and the data messages delivered per link (``links``:
    ``(sender, receiver)`` -> count)."""

    fixes: list[FixRecord]
    ticks: int
    completed: bool
    events: list[dict]
    failed: dict[str, str] = field(default_factory=dict)
    refused: dict[str, dict[str, int]] = field(default_factory=dict)
    links: dict[tuple[str, str], int] = field(default_factory=dict)


def run_batch(scenario: Scenario, observe: Callable[[int, np.ndarray, Mapping[str, Inbox]], None] | None = None) -> BatchResult:
    """Run ``scenario`` to completion (every agent done) or ``max_ticks``.

    ``observe(tick, truth, inboxes)``, when given, sees every tick before the robots step: every
    robot's true pose ``(x, y, z, heading)`` in the global frame, (N, 4) in the scenario's robot
    order, and the inboxes the live robots are handed (benchmarks measure against the truth of
    every tick, which the robots never see)."""
    world = World(scenario)
    hosts = {rid: ProgramHost(robot_spec(scenario, rid)) for rid in world.ids}
    agents = [rid for rid in world.ids if hosts[rid].spec.role == "agent"]
    faults = [f for f in scenario.faults if f.target in hosts and f.action in ("kill", "pause")]
    inboxes = world.initial_inboxes()
    records: list[FixRecord] = []
    events: list[dict] = []
    failed: dict[str, str] = {}
    committed: dict[str, Reply] = {}  # each robot's commitment (Reply.until), as the medium relies on it
    live = dict(hosts)

    def drop(rid: str, tick: int, kind: str, text: str) -> None:
        world.remove(rid)
        del live[rid]
        events.append({"tick": tick, "kind": kind, "robot": rid, "text": text})

    def result(ticks: int, completed: bool) -> BatchResult:
        refused = {rid: dict(host.refused) for rid, host in hosts.items() if host.refused}
        return BatchResult(records, ticks, completed, events, failed, refused, dict(world.message_links))

    for tick in range(scenario.max_ticks):
        membership_changed = False
        for fault in (f for f in faults if f.tick == tick and f.target in live):
            drop(fault.target, tick, "robot-lost", f"{fault.action}ed")
            membership_changed = True
        truth = world.truth()
        if observe is not None:
            observe(tick, truth, inboxes)
        replies = {}
        for rid, host in list(live.items()):
            try:
                step = host.step(inboxes[rid])
            except Exception:
                failed[rid] = traceback.format_exc()
                drop(rid, tick, "program-failed", failed[rid].strip().splitlines()[-1])
                membership_changed = True
                continue
            promise = committed.get(rid)
            if promise is not None and promise.committed_until >= tick and not step.reply.acts_as(promise):
                raise RuntimeError(f"{rid} broke its commitment of tick {promise.tick} (until {promise.until}) at {tick}")
            if promise is None or promise.committed_until < tick:
                committed[rid] = step.reply
            replies[rid] = committed[rid]  # as the medium: in a committed tick, the committed reply
            if step.pose is not None:
                records.append(score(step.pose, truth[world.index[rid]], scenario.dt_s))
            events.extend({"tick": tick, "kind": kind, "robot": rid, "text": text} for kind, text in step.events)
        if membership_changed:
            committed.clear()  # as in the medium: a change of membership cancels every commitment
        if all(live[rid].done for rid in agents if rid in live):
            return result(tick + 1, True)
        inboxes = world.step(replies)
    return result(scenario.max_ticks, False)
