"""The in-process batch simulator: the distributed runtime's tick loop on an in-memory bus.

It drives the same :class:`swarm.core.world.World` the medium service runs and the same robot
programs the robot processes run, in the same order per tick (replies of tick ``k``, then
deliveries, then inboxes of ``k + 1``), so a scenario and seed give the same fixes here and
through ``swarm launch``. Scheduled robot faults (``[[faults]]``) take the robot out of the world
at their tick, as the medium does when a robot's liveliness token goes.
"""

from __future__ import annotations

from dataclasses import dataclass

from swarm.core.scenario import Scenario
from swarm.core.evaluate import FixRecord, score
from swarm.core.messages import Reply
from swarm.core.programs import AgentProgram, make_program, robot_spec
from swarm.core.world import World


@dataclass(frozen=True)
class BatchResult:
    """Fixes of a batch run (in the order they were made), its events (``{"tick", "kind",
    "robot", "text"}``, as in a launch summary) and how many ticks it took."""

    fixes: list[FixRecord]
    ticks: int
    completed: bool
    events: list[dict]


def run_batch(scenario: Scenario) -> BatchResult:
    """Run ``scenario`` to completion (every agent done) or ``max_ticks``."""
    world = World(scenario)
    programs = {rid: make_program(robot_spec(scenario, rid)) for rid in world.ids}
    faults = [f for f in scenario.faults if f.target in programs and f.action in ("kill", "pause")]
    inboxes = world.initial_inboxes()
    records: list[FixRecord] = []
    events: list[dict] = []
    committed: dict[str, Reply] = {}  # each robot's commitment (Reply.until), as the medium relies on it
    for tick in range(scenario.max_ticks):
        membership_changed = False
        for fault in (f for f in faults if f.tick == tick and f.target in programs):
            world.remove(fault.target)
            del programs[fault.target]
            membership_changed = True
            events.append({"tick": tick, "kind": "robot-lost", "robot": fault.target, "text": f"{fault.action}ed"})
        truth = world.truth()
        replies = {}
        for rid, program in programs.items():
            step = program.step(inboxes[rid])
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
        if all(p.done for p in programs.values() if isinstance(p, AgentProgram)):
            return BatchResult(records, tick + 1, True, events)
        inboxes = world.step(replies)
    return BatchResult(records, scenario.max_ticks, False, events)
