"""What the launcher learns of a run as it goes, and the summary it writes (``--summary PATH``).

:class:`Progress` follows the medium's status (state, tick, fixes counted per robot, the scored
fixes it published, why it ended) and the run's events. The fixes themselves come scored, once,
from the medium (which owns truth), into a :class:`~swarm.core.evaluate.ScoredFixes`.
:func:`run_summary` is the summary's JSON, :func:`run_exit_code` the launcher's exit code.

The summary's keys: ``scenario``, ``source``, ``overrides``, ``seed``, ``run_id``; ``state``
(``finished``, ``incomplete``, ``aborted``, ...) and ``detail``; ``ticks`` run, ``sim_time_s``,
``wall_time_s``; ``record`` (the .rrd path) and ``recording``, what became of it (``complete``,
``unfinalized``: the launcher moved the file of a recorder that did not finish into place, or
``none``; see :mod:`services.launcher.outputs`); ``versions`` of the packages that ran; ``robots``
(id and role); ``fixes`` (every scored fix, by tick then robot) and ``per_robot`` (the table
``swarm launch`` prints); ``processes`` (name, kind, pid, exit code of each, spawners too),
``restarted`` and ``crashed``; ``events``; ``rejections`` (bad input refused anywhere, per kind)
and ``rejections_by_source`` (a robot's include the actions its host refused); ``message_links``,
the data messages delivered per sender and receiver; the medium's ``timing``; and ``logs``, the log folder.
"""

from __future__ import annotations

import platform
from dataclasses import dataclass, field
from importlib import metadata
from pathlib import Path
from swarm.core.evaluate import FixRecord, per_robot_table
from swarm.core.scenario import BUILTIN_PROGRAMS, Scenario
from swarm.runtime.exits import ExitCode

@dataclass
class Progress:
    """What the launcher knows of the run so far."""

    state: str = "starting"
    tick: int = 0
    fixes: dict[str, int] = field(default_factory=dict)  # fixes the medium counted, per robot
    scored: dict[str, int] = field(default_factory=dict)  # scored fixes it published (final at the end)
    detail: str = ""
    events: list[dict] = field(default_factory=list)
    rejections: dict[str, dict[str, int]] = field(default_factory=dict)  # per source, per kind
    timing: dict[str, float] = field(default_factory=dict)
    links: dict[tuple[str, str], int] = field(default_factory=dict)  # data messages delivered per (sender, receiver)

    def update(self, status: dict) -> None:
        """Take the medium's latest status."""
        self.state, self.tick = status["state"], status["tick"]
        self.fixes, self.detail, self.scored = status["fixes"], status["detail"], status["scored"]
        self.links = status["links"] or self.links

    def add_event(self, source: str, event: dict) -> None:
        """Take an event from ``source`` (a robot, or the medium): its rejection counts replace
        that source's, and the medium's closing event carries the run's timing."""
        self.events.append(event)
        if event.get("rejections"):
            self.rejections[source] = dict(event["rejections"])
        if event.get("timing") and source == "medium":
            self.timing = dict(event["timing"])


def fixes_expected(scenario: Scenario) -> int | None:
    """The fixes the agents are to make: known for the built-in agent program (``agent.fixes``
    each), not for a user's, which decides itself when it is done."""
    agents = [r for r in scenario.robots if r.role == "agent"]
    if any(scenario.program_of(r)[0] != BUILTIN_PROGRAMS["agent"] for r in agents):
        return None
    return len(agents) * scenario.agent.fixes


def run_exit_code(state: str, crashed: list[dict]) -> ExitCode:
    """OK for a finished run, INCOMPLETE for one ``max_ticks`` cut short, FAILED for any other
    end or when any process died."""
    if crashed or state not in ("finished", "incomplete"):
        return ExitCode.FAILED
    return ExitCode.INCOMPLETE if state == "incomplete" else ExitCode.OK


def rejection_totals(by_source: dict[str, dict[str, int]]) -> dict[str, int]:
    """Input rejected anywhere in the run, per kind."""
    totals: dict[str, int] = {}
    for counts in by_source.values():
        for kind, n in counts.items():
            totals[kind] = totals.get(kind, 0) + n
    return totals


def versions() -> dict[str, str | None]:
    """The versions of what ran (None: not installed)."""

    def version(dist: str) -> str | None:
        try:
            return metadata.version(dist)
        except metadata.PackageNotFoundError:
            return None

    found = {dist: version(dist) for dist in ("rssi-swarm", "eclipse-zenoh", "rerun-sdk", "numpy")}
    return {**found, "python": platform.python_version()}


def run_summary(
    scenario: Scenario,
    *,
    overrides: tuple[str, ...],
    run_id: str,
    record: Path,
    progress: Progress,
    fixes: list[FixRecord],
    wall_time_s: float,
    processes: list[dict],
    restarted: list[dict],
    crashed: list[dict],
    rejections_by_source: dict[str, dict[str, int]],
    log_dir: Path,
    recording: str = "pending",
) -> dict:
    """The run's summary (module docstring)."""
    return {
        "scenario": scenario.name,
        "source": scenario.source,
        "overrides": list(overrides),
        "seed": scenario.seed,
        "run_id": run_id,
        "state": progress.state,
        "detail": progress.detail,
        "ticks": progress.tick + 1 if progress.state != "starting" else 0,
        "sim_time_s": progress.tick * scenario.dt_s,
        "wall_time_s": wall_time_s,
        "record": str(record),
        "recording": recording,
        "versions": versions(),
        "robots": [{"id": r.id, "role": r.role} for r in scenario.robots],
        "fixes": [r.to_dict() for r in sorted(fixes, key=lambda r: (r.tick, r.robot))],
        "per_robot": per_robot_table(fixes),
        "processes": processes,
        "restarted": restarted,
        "crashed": crashed,
        "events": progress.events,
        "rejections": rejection_totals(rejections_by_source),
        "rejections_by_source": rejections_by_source,
        "message_links": [{"sender": s, "receiver": r, "messages": n} for (s, r), n in sorted(progress.links.items())],
        "timing": progress.timing,
        "logs": str(log_dir),
    }
