"""Randomized fault campaign: seeded schedules of faults on real runs, then invariant checks.

In the spirit of Jepsen's nemesis and FoundationDB's simulation testing: each run launches the
surveyed failover scenario (``swarm launch failover``, beacons survey each other so that an
agent can take a lost beacon's place) with its own seed and a random schedule of at least
three faults drawn from

- ``kill`` / ``pause`` + ``resume`` of an agent or a beacon (a lost beacon makes failover run),
- ``restart`` of the router (covered by ``reconnect_grace_ms``, set in those runs only: it also
  delays noticing a robot's loss by as long),
- ``kill`` of the recorder,
- ``garbage`` and ``forged`` messages put on the run's keys by an outside Zenoh client (this
  tool), at a tick it follows on the run's truth,
- ``cut`` + ``restore`` of the link of a host that runs one agent alone, where network
  namespaces can be made (root and iproute2); elsewhere the kind is skipped and listed.

After each run it checks invariants (:data:`CHECKS`) and lists every violation:

- the run ends by itself (finished, or incomplete at ``max_ticks``) within :data:`RUN_TIMEOUT_S`;
- every process's exit is accounted for in the summary (an exit code, explained by a fault);
- no process of the run's tree survives the launcher;
- the recording verifies (``rerun rrd verify``; a killed recorder's file once given its footer
  by ``rerun rrd optimize``) and holds every fix of the summary (a killed recorder's: every
  fix older than its death);
- the fixes of agents no fault touched equal the batch run's of the same scenario (up to the
  first beacon fault: after it, failover timing is wall time, which the batch does not model);
- every injected message was rejected and counted where the run is insecure (odd seeds on one
  host), and the outside client was refused where security is on (the default);
- after a failover every other agent stays in the original frame;
- the launcher's exit code matches what happened.

    python tools/chaos.py --runs N [--seed S] [--json PATH]

Measured 2026-12-18 (this 2-core machine, as root, so with link cuts; ``--runs 10 --seed 100``,
about 20 s of wall time a run): 10 runs, 49 faults (kill 9: the recorder 4 times, beacons 5;
pause 8 and resume 8; forged 10; garbage 5; router restart 3; cut 3 and restore 3), failovers
in 8 runs; 0 violations. The outside client was refused in the 6 secured runs and connected in
the 4 insecure ones (odd seeds on one host), where every injection was rejected and counted.
Two bugs this campaign found are fixed: an agent that stood in for a beacon, was dropped while
paused and came back hung the run (seed 108; it is now refused, ``robot-refused``), and a scored
fix published while the router restarted never reached the launcher, which then waited for it
while the medium waited for the launcher (seed 109; now a short acknowledgement gets the
records again).

JSON: ``{"runs": [{"seed", "faults": [{"tick", "action", "target"}], "violations": [...],
...}], "skipped_kinds": [...], "skipped_because", "totals": {"runs", "faults", "violations"}}``
(a run's seed reproduces it alone: ``--runs 1 --seed SEED``). Exit code 0 when no run has a
violation, 1 otherwise. Every process a run starts is stopped, even if the tool is interrupted
(Ctrl-C or SIGTERM): the launcher is told to stop its run, and what carries the run's marker
(:data:`MARKER`) after it is killed.
"""

from __future__ import annotations

import argparse
import json
import os
import re
import secrets
import shutil
import signal
import subprocess
import sys
import tempfile
import threading
import time
from collections import Counter
from contextlib import contextmanager, nullcontext
from dataclasses import asdict, dataclass, field
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

from services.recorder import read_session  # noqa: E402
from swarm.core.estimators import Fix  # noqa: E402
from swarm.core.evaluate import FixRecord  # noqa: E402
from swarm.core.messages import Burst, PublishedFix, Reply  # noqa: E402
from swarm.core.scenario import Scenario, load_scenario  # noqa: E402
from swarm.wire import codec  # noqa: E402
from swarm.wire.bus import Bus, BusConfig, BusError  # noqa: E402
from swarm.wire.keys import Keys  # noqa: E402
from swarm.runtime.exits import ExitCode  # noqa: E402
from swarm.runtime.process import output_path  # noqa: E402

#: The scenario every run launches, with :data:`BASE_OVERRIDES` and its own seed and faults.
SCENARIO = "failover"
#: Few fixes (a run is some 1600 ticks), a lease of 1 s, a router restart survived (the grace is
#: dropped from runs without a restart, see :func:`run_overrides`).
BASE_OVERRIDES = ("agent.fixes=5", "lease_ms=1000", "reconnect_grace_ms=8000")
#: Sim time runs at this many times wall time: a pause must outlast a (wall-time) lease.
REALTIME = 2.0
#: Faults fall in this tick range: after the beacons' survey (the first fixes come at ~430),
#: before the agents are done.
FIRST_TICK, LAST_TICK = 450, 1200
#: A paused robot or a cut link stays so this many ticks (2-3 wall seconds at REALTIME, over the
#: lease): the medium drops it.
HOLD_TICKS = (400, 600)
#: Injections keep this far (ticks) from a router restart: a client cut from its router loses
#: what it puts until it reconnects.
RESTART_CLEARANCE = 300
#: Fault kinds a run draws from; each draw adds one or two schedule entries.
KINDS = ("kill-agent", "kill-beacon", "pause-agent", "pause-beacon", "router-restart", "recorder-kill",
         "garbage", "forged", "link-cut")
#: Kinds that may come once per run (a second beacon fault could leave no agent to take over).
ONCE = {"router-restart", "recorder-kill", "link-cut"}
#: Draws per run (at least three faults, as the spec asks).
DRAWS = (3, 5)
#: An agent whose fix is further than this from the truth after a failover left the original
#: frame (in it, fixes are within centimetres; a mirrored or shifted frame is metres off).
FRAME_TOLERANCE_M = 0.25
#: A run that takes longer than this (wall seconds; a run takes some 20) is stopped: it hung.
RUN_TIMEOUT_S = 120.0
#: The recorder writes its chunks once a wall second (its chunk batcher's flush period): what it
#: held for less than this (wall seconds, with time for delivery and the file write) before a
#: SIGKILL may die with it.
RECORDER_FLUSH_S = 1.5
#: Seconds to wait, after the launcher exits, for the last of its process tree to go.
LEFTOVER_WAIT_S = 5.0
#: Environment variable every process of a run inherits from the launcher: finds them in /proc.
MARKER = "SWARM_CHAOS_RUN"
#: The rejection kind a forged event claims another robot counted: it must never be believed.
FORGED_KIND = "chaos-forged"
#: A robot no scenario has, whose replies are forged.
GHOST = "chaos-ghost"


@dataclass(frozen=True)
class Fault:
    """One schedule entry: at sim tick ``tick``, ``action`` hits ``target``.

    Scenario actions (``kill``, ``pause``, ``resume``, ``restart``, ``cut``, ``restore``) go to
    the launcher as ``[[faults]]`` (a ``cut``/``restore`` names the agent whose host's link it
    cuts); ``garbage`` and ``forged`` are this tool's own, put on the keys of robot ``target``
    (``garbage``) or in the name of robot ``target`` (``forged``)."""

    tick: int
    action: str
    target: str


SCENARIO_ACTIONS = ("kill", "pause", "resume", "restart", "cut", "restore")
INJECTIONS = ("garbage", "forged")


# --- schedules (pure) --------------------------------------------------------------------------


def draw_schedule(seed: int, scenario: Scenario, kinds: tuple[str, ...] = KINDS) -> list[Fault]:
    """A random schedule of ``DRAWS`` fault draws from ``kinds`` (at least three entries),
    sorted by tick; the same ``seed`` gives the same schedule.

    At most one beacon fault (kill or pause) and one agent fault per run, on different robots,
    and one of each :data:`ONCE` kind; injections keep :data:`RESTART_CLEARANCE` ticks from a
    router restart. A link cut isolates one agent (its host runs it alone) and makes the run
    multi-host, where routers are named per host: it never comes with a router restart."""
    rng = np.random.default_rng(seed)
    agents = [r.id for r in scenario.robots if r.role == "agent"]
    beacons = [r.id for r in scenario.robots if r.role != "agent"]
    faults: list[Fault] = []
    used: set[str] = set()
    robot_faulted = {"agent": False, "beacon": False}
    for _ in range(int(rng.integers(DRAWS[0], DRAWS[1] + 1))):
        open_kinds = [k for k in kinds if not (k in ONCE and k in used)
                      and not (k.endswith("-agent") and robot_faulted["agent"])
                      and not (k.endswith("-beacon") and robot_faulted["beacon"])
                      and not (k == "link-cut" and (robot_faulted["agent"] or "router-restart" in used))
                      and not (k == "router-restart" and "link-cut" in used)]
        kind = open_kinds[int(rng.integers(len(open_kinds)))]
        used.add(kind)
        tick = int(rng.integers(FIRST_TICK, LAST_TICK + 1))
        hold = int(rng.integers(HOLD_TICKS[0], HOLD_TICKS[1] + 1))
        if kind in ("kill-agent", "kill-beacon", "pause-agent", "pause-beacon", "link-cut"):
            role = "beacon" if kind.endswith("-beacon") else "agent"
            robot_faulted[role] = True
            pool = [r for r in (beacons if role == "beacon" else agents) if r not in _targets(faults)]
            target = pool[int(rng.integers(len(pool)))]
            if kind.startswith("kill"):
                faults.append(Fault(tick, "kill", target))
            elif kind.startswith("pause"):
                faults += [Fault(tick, "pause", target), Fault(tick + hold, "resume", target)]
            else:
                faults += [Fault(tick, "cut", target), Fault(tick + hold, "restore", target)]
        elif kind == "router-restart":
            faults.append(Fault(tick, "restart", "router"))
        elif kind == "recorder-kill":
            faults.append(Fault(tick, "kill", "recorder"))
        else:
            pool = agents + beacons if kind == "garbage" else beacons + agents
            faults.append(Fault(tick, kind, pool[int(rng.integers(len(pool)))]))
    return sorted(_clear_of_restarts(faults), key=lambda f: (f.tick, f.action, f.target))


def _targets(faults: list[Fault]) -> set[str]:
    return {f.target for f in faults if f.action in ("kill", "pause", "cut")}


def _clear_of_restarts(faults: list[Fault]) -> list[Fault]:
    """Move each injection :data:`RESTART_CLEARANCE` ticks before a router restart it falls near
    (or after it, where that is before :data:`FIRST_TICK`)."""
    restarts = [f.tick for f in faults if f.action == "restart"]
    moved = []
    for fault in faults:
        near = [t for t in restarts if abs(fault.tick - t) < RESTART_CLEARANCE]
        if fault.action in INJECTIONS and near:
            tick = near[0] - RESTART_CLEARANCE
            fault = Fault(tick if tick >= FIRST_TICK else near[0] + RESTART_CLEARANCE, fault.action, fault.target)
        moved.append(fault)
    return moved


def faults_override(schedule: list[Fault], cut_hosts: dict[str, str] | None = None) -> str:
    """The ``faults=[...]`` override of the schedule's scenario actions; a cut names the host
    of its robot (``cut_hosts``: robot -> host)."""
    entries = []
    for f in schedule:
        if f.action in SCENARIO_ACTIONS:
            target = (cut_hosts or {}).get(f.target, f.target) if f.action in ("cut", "restore") else f.target
            entries.append(f'{{tick = {f.tick}, action = "{f.action}", target = "{target}"}}')
    return f"faults=[{', '.join(entries)}]"


def run_overrides(seed: int, schedule: list[Fault], cut_hosts: dict[str, str] | None = None) -> list[str]:
    """Every ``--set`` of a run: the base, its seed, its faults. ``reconnect_grace_ms`` only
    where the router restarts: it also delays noticing a lost robot by as long, which would put
    a beacon's failover after the end of a run."""
    restarts = any(f.action == "restart" for f in schedule)
    base = [o for o in BASE_OVERRIDES if restarts or not o.startswith("reconnect_grace_ms=")]
    return [*base, f"seed={seed}", faults_override(schedule, cut_hosts)]


# --- what a run left behind, gathered for the checks -------------------------------------------


@dataclass
class Recording:
    """What the run's ``.rrd`` holds: whether it verifies (and what ``rerun`` said), and the
    ``(robot, tick)`` of every fix in it (None: unreadable)."""

    verified: bool
    verify_output: str = ""
    fixes: set[tuple[str, int]] | None = None
    footer_added: bool = False  # a killed recorder's file, given its footer first


@dataclass
class Injection:
    """What the outside client did: ``connected`` (else ``refused`` says why), the injections
    it made (``done``) and the ``(source, kind, count)`` rejections they must have caused."""

    connected: bool = False
    refused: str = ""
    done: list[dict] = field(default_factory=list)
    expected: list[tuple[str, str, int]] = field(default_factory=list)


@dataclass
class RunFacts:
    """Everything the invariant checks look at, for one run."""

    scenario: Scenario
    schedule: list[Fault]
    summary: dict
    recording: Recording
    batch_fixes: list[dict]
    tree: dict[int, str]  # pid -> command line of every swarm process seen in the run's tree
    survivors: dict[int, str]  # the ones still alive once the launcher had exited
    launcher_code: int
    injection: Injection
    security_on: bool = False
    timed_out: bool = False  # this tool stopped the launcher after RUN_TIMEOUT_S


# --- invariant checks (pure): each takes a run's facts, returns its violations ---------------


def _killed(facts: RunFacts) -> set[str]:
    return {f.target for f in facts.schedule if f.action == "kill"}


def _paused(facts: RunFacts) -> set[str]:
    return {f.target for f in facts.schedule if f.action == "pause"}


def check_exits_accounted(facts: RunFacts) -> list[str]:
    """Every process has an exit code in the summary, explained: a killed one ``-9`` and listed
    as crashed, an untouched one 0; no crash without a fault behind it; every swarm process seen
    in the run's tree is one the summary lists (or a restarted router)."""
    out = []
    summary = facts.summary
    killed, paused = _killed(facts), _paused(facts)
    crashed = {c["name"] for c in summary.get("crashed", [])}
    for p in summary.get("processes", []):
        name, code = p["name"], p["exit_code"]
        if code is None:
            out.append(f"{name} (pid {p['pid']}) has no exit code in the summary")
        elif name in killed and code != -signal.SIGKILL:
            out.append(f"{name} was killed yet exited with code {code}, not -9")
        elif name not in killed | paused and code != 0:
            out.append(f"{name} (no fault touched it) exited with code {code}")
    for name in sorted(killed - crashed):
        if any(p["name"] == name for p in summary.get("processes", [])):
            out.append(f"{name} was killed but is not listed as crashed")
    for name in sorted(crashed - killed - paused):
        out.append(f"{name} crashed with no fault behind it")
    restarts = sum(f.action == "restart" for f in facts.schedule)
    if len(summary.get("restarted", [])) != restarts:
        out.append(f"{restarts} router restarts scheduled, {len(summary.get('restarted', []))} in the summary")
    listed = {p["pid"] for p in summary.get("processes", [])} | {p["pid"] for p in summary.get("restarted", [])}
    for pid, cmdline in sorted(facts.tree.items()):
        if pid not in listed:
            out.append(f"pid {pid} ({cmdline}) ran in the run's tree but is not in the summary")
    return out


def check_nothing_left(facts: RunFacts) -> list[str]:
    """No process of the run's tree outlives the launcher."""
    return [f"pid {pid} ({cmdline}) still ran after the launcher exited" for pid, cmdline in sorted(facts.survivors.items())]


def recorder_death_tick(facts: RunFacts) -> int | None:
    """The tick before which a killed recorder had written every fix it got: the tick its kill
    landed (the launcher's ``fault`` event; the schedule's if none) less :data:`RECORDER_FLUSH_S`
    of wall time at :data:`REALTIME`; None if it was not killed."""
    kill = next((f.tick for f in facts.schedule if f.action == "kill" and f.target == "recorder"), None)
    if kill is None:
        return None
    landed = next((e["tick"] for e in facts.summary.get("events", [])
                   if e.get("kind") == "fault" and e.get("robot") == "recorder"), kill)
    return landed - int(RECORDER_FLUSH_S * REALTIME / facts.scenario.dt_s)


def check_recording(facts: RunFacts) -> list[str]:
    """The recording verifies and holds every fix of the summary (a killed recorder's: those
    older than :func:`recorder_death_tick`)."""
    rec = facts.recording
    out = [] if rec.verified else [f"the recording does not verify: {rec.verify_output.strip()[-300:]}"]
    if rec.fixes is None:
        return out + ["the recording cannot be read back"]
    death = recorder_death_tick(facts)
    wanted = {(f["robot"], f["tick"]) for f in facts.summary.get("fixes", []) if death is None or f["tick"] < death}
    missing = sorted(wanted - rec.fixes, key=lambda rt: (rt[1], rt[0]))
    if missing:
        out.append(f"{len(missing)} fixes of the summary are not in the recording: {missing[:5]}")
    return out


def touched_agents(facts: RunFacts) -> set[str]:
    """Agents a fault hit directly (killed, paused, cut off)."""
    agents = {r.id for r in facts.scenario.robots if r.role == "agent"}
    return agents & {f.target for f in facts.schedule if f.action in ("kill", "pause", "cut")}


def batch_cutoff(facts: RunFacts) -> int | None:
    """The tick of the first beacon fault (kill or pause), from which every agent's fixes depend
    on when the run noticed it (wall time); None without one."""
    beacons = {r.id for r in facts.scenario.robots if r.role != "agent"}
    ticks = [f.tick for f in facts.schedule if f.action in ("kill", "pause") and f.target in beacons]
    return min(ticks) if ticks else None


def check_untouched_match_batch(facts: RunFacts) -> list[str]:
    """The fixes of agents no fault touched equal the batch run's, bit for bit (before
    :func:`batch_cutoff`)."""
    untouched = {r.id for r in facts.scenario.robots if r.role == "agent"} - touched_agents(facts)
    cutoff = batch_cutoff(facts)

    def pick(fixes: list[dict]) -> dict[tuple[str, int], dict]:
        return {(f["robot"], f["tick"]): f for f in fixes
                if f["robot"] in untouched and (cutoff is None or f["tick"] < cutoff)}

    real, batch = pick(facts.summary.get("fixes", [])), pick(facts.batch_fixes)
    out = []
    for key in sorted(set(real) | set(batch), key=lambda rt: (rt[1], rt[0])):
        if key not in real:
            out.append(f"{key[0]}'s fix at tick {key[1]} of the batch run is missing from the run")
        elif key not in batch:
            out.append(f"{key[0]}'s fix at tick {key[1]} is not one of the batch run's")
        elif real[key] != batch[key]:
            out.append(f"{key[0]}'s fix at tick {key[1]} differs from the batch run's "
                       f"(error {real[key]['error_m']} vs {batch[key]['error_m']} m)")
    return out


def check_rejections_counted(facts: RunFacts) -> list[str]:
    """Every injected message was rejected and counted by each process it reached (a process
    that was killed or paused takes its counts with it); the totals add the sources up; no
    forged count got in. Where security is on, the outside client must have been refused."""
    inj, summary = facts.injection, facts.summary
    if not inj.connected:
        if facts.security_on:
            return []
        return [f"the outside client could not connect though security is off: {inj.refused}"]
    if facts.security_on:
        return ["security is on, yet an outside client without credentials connected"]
    by_source = summary.get("rejections_by_source", {})
    gone = _killed(facts) | _paused(facts)
    out = []
    for source, kind, count in inj.expected:
        if source in gone:
            continue
        got = by_source.get(source, {}).get(kind, 0)
        if got < count:
            out.append(f"{source} counted {got} rejections of kind {kind}, {count} were injected")
    totals: Counter = Counter()
    for counts in by_source.values():
        totals.update(counts)
    if dict(totals) != summary.get("rejections", {}):
        out.append(f"rejection totals {summary.get('rejections')} are not the sum over sources {dict(totals)}")
    if FORGED_KIND in summary.get("rejections", {}):
        out.append(f"a forged count ({FORGED_KIND!r}) was taken for a real one")
    return out


def check_failover_frame(facts: RunFacts) -> list[str]:
    """After each failover (a ``role-change``) every agent that did not take the role keeps
    localizing in the original frame: each fix after it within :data:`FRAME_TOLERANCE_M`."""
    out = []
    changes = [e for e in facts.summary.get("events", []) if e.get("kind") == "role-change"]
    successors = {e["robot"] for e in changes}
    for change in changes:
        for f in facts.summary.get("fixes", []):
            if f["robot"] in successors or f["tick"] <= change["tick"] or f.get("error_m") is None:
                continue
            if f["error_m"] > FRAME_TOLERANCE_M:
                out.append(f"{f['robot']}'s fix at tick {f['tick']} is {f['error_m']:.2f} m off after "
                           f"{change['robot']} took over at tick {change['tick']}: not in the original frame")
    return out


def check_run_ended(facts: RunFacts) -> list[str]:
    """The run came to its end by itself (finished, or incomplete at max_ticks) within
    :data:`RUN_TIMEOUT_S`."""
    if facts.timed_out:
        return [f"the run did not end within {RUN_TIMEOUT_S:.0f} s (stopped at tick {facts.summary.get('ticks')}, "
                f"state {facts.summary.get('state')}): it hung"]
    if facts.summary.get("state") not in ("finished", "incomplete"):
        return [f"the run ended {facts.summary.get('state')!r}: {facts.summary.get('detail')}"]
    return []


def expected_exit_code(facts: RunFacts) -> int:
    """What the launcher should say: INTERRUPTED if this tool stopped it; FAILED if a process
    crashed (a fault killed one) or the run did not end; INCOMPLETE at max_ticks; else OK."""
    summary = facts.summary
    if facts.timed_out:
        return ExitCode.INTERRUPTED
    if summary.get("crashed") or summary.get("state") not in ("finished", "incomplete"):
        return ExitCode.FAILED
    return ExitCode.INCOMPLETE if summary["state"] == "incomplete" else ExitCode.OK


def check_exit_code(facts: RunFacts) -> list[str]:
    """The launcher's exit code matches what happened; a run in which a fault killed one of its
    processes cannot end OK."""
    out = []
    expected = expected_exit_code(facts)
    if facts.launcher_code != expected:
        out.append(f"the launcher exited {facts.launcher_code}, expected {int(expected)} "
                   f"(state {facts.summary.get('state')}, crashed {[c['name'] for c in facts.summary.get('crashed', [])]})")
    if _killed(facts) and facts.launcher_code == ExitCode.OK:
        out.append(f"{sorted(_killed(facts))} killed, yet the launcher exited OK")
    return out


#: Every invariant, by name.
CHECKS = {
    "run-ended": check_run_ended,
    "exits-accounted": check_exits_accounted,
    "nothing-left": check_nothing_left,
    "recording": check_recording,
    "untouched-match-batch": check_untouched_match_batch,
    "rejections-counted": check_rejections_counted,
    "failover-frame": check_failover_frame,
    "exit-code": check_exit_code,
}


def violations(facts: RunFacts) -> list[str]:
    """Every violation of every check, each prefixed with its check's name."""
    return [f"{name}: {v}" for name, check in CHECKS.items() for v in check(facts)]


# --- the outside client: garbage and forged messages on the run's keys -------------------------


def forger(scenario: Scenario, schedule: list[Fault]) -> str:
    """The agent forged messages come from: the last one no fault hits. It stays live and never
    takes a beacon's role (failover elects the live agent with the smallest id, and a run
    faults at most one agent and one beacon), so what it is refused for is always the same."""
    hit = {f.target for f in schedule if f.action in ("kill", "pause", "cut")}
    return [r.id for r in scenario.robots if r.role == "agent" and r.id not in hit][-1]


def injection_payloads(fault: Fault, keys: Keys, scenario: Scenario, sender: str) -> list[tuple[str, bytes, list[tuple[str, str]]]]:
    """What one injection puts: ``(key, payload, [(source, kind)])``, each source being a
    process that must count one rejection of ``kind`` for it.

    ``garbage`` on robot X's keys: undecodable bytes as its reply and its fix (the medium, which
    scores fixes), as its inbox (X itself), as its scored fix and its event (the launcher and the
    recorder). ``forged`` in robot Y's name, from ``sender`` Z (:func:`forger`): a burst on Z's
    key claiming Y's beacon role (A's if Y is an agent), a burst on Y's key signed Z and a reply
    on Z's key signed Y (the key and the payload disagree), a reply of a robot the scenario does
    not have, a fix of Y (the medium), a scored fix of Y and an event of Y counting a rejection
    (:data:`FORGED_KIND`) (the launcher and the recorder), all on Z's keys."""
    x = fault.target
    if fault.action == "garbage":
        return [
            (keys.reply(x), b"\xc1\xc1\xc1", [("medium", "malformed")]),
            (keys.rx(x), b"junk", [(x, "malformed")]),
            (keys.pose(x), b"\xc1 not a fix", [("medium", "malformed")]),
            (keys.fix(x), b"\xc1 not a record", [("launcher", "malformed"), ("recorder", "malformed")]),
            (keys.event(x), b"\xff", [("launcher", "malformed"), ("recorder", "malformed")]),
        ]
    z = sender
    y = x if x != z else next(r.id for r in scenario.robots if r.id != z)
    role = scenario.robot(y).role
    letter = role[-1] if role != "agent" else "A"
    channel = scenario.channels[0]
    fix = PublishedFix(y, 5, 999, Fix(method="paper", position=(50.0, 50.0, 0.0), heading=0.0))
    record = FixRecord(y, 5, 999, 0.05, "paper", (0.0, 0.0, 0.0), 0.0, (50.0, 50.0, 0.0), 0.0, 70.7, 0.0, None)
    return [
        (keys.tx(channel, z), codec.encode_burst(z, 5, 0, Burst(channel, (0,), "beacon", letter)), [("medium", "impersonation")]),
        (keys.tx(channel, y), codec.encode_burst(z, 5, 0, Burst(channel, (0,), "beacon", letter)), [("medium", "mismatch")]),
        (keys.reply(z), codec.encode_reply(Reply(y, 5)), [("medium", "mismatch")]),
        (keys.reply(GHOST), codec.encode_reply(Reply(GHOST, 5)), [("medium", "unknown-robot")]),
        (keys.pose(z), codec.encode_pose(fix), [("medium", "mismatch")]),
        (keys.fix(z), codec.encode_fix_record(record), [("launcher", "mismatch"), ("recorder", "mismatch")]),
        (keys.event(z), codec.encode_event(3, "rejections", y, "forged", rejections={FORGED_KIND: 1}),
         [("launcher", "mismatch"), ("recorder", "mismatch")]),
    ]


class Injector:
    """An outside Zenoh client of a run: follows its tick on ``truth`` and, at each injection's
    tick, puts :func:`injection_payloads`. Where it cannot connect (security on: it has no
    credentials), ``refused`` says why and nothing is put."""

    def __init__(self, endpoint: str, run_id: str, scenario: Scenario, schedule: list[Fault]) -> None:
        self.keys, self.scenario, self.sender = Keys(run_id), scenario, forger(scenario, schedule)
        self.pending = [f for f in schedule if f.action in INJECTIONS]
        self.facts = Injection()
        self._tick = -1
        self._changed = threading.Condition()
        self._stop = False
        try:
            self.bus = Bus(BusConfig(connect=(endpoint,), connect_timeout_ms=5000))
        except BusError as exc:
            self.bus, self.facts.refused = None, str(exc)
            return
        self.facts.connected = True
        self.bus.subscribe(self.keys.truth, self._on_truth)
        self._thread = threading.Thread(target=self._run, name="chaos-injector", daemon=True)
        self._thread.start()

    def _on_truth(self, _key: str, payload: bytes) -> None:
        try:
            tick = codec.decode_truth(payload)[0]
        except codec.CodecError:
            return
        with self._changed:
            self._tick = max(self._tick, tick)
            self._changed.notify_all()

    def _run(self) -> None:
        while True:
            with self._changed:
                self._changed.wait_for(lambda: self._stop or (self.pending and self._tick >= self.pending[0].tick))
                if self._stop:
                    return
                fault, tick = self.pending.pop(0), self._tick
            for key, payload, counted in injection_payloads(fault, self.keys, self.scenario, self.sender):
                self.bus.put(key, payload)
                self.facts.expected += [(source, kind, 1) for source, kind in counted]
            self.facts.done.append({**asdict(fault), "at_tick": tick})

    def close(self) -> Injection:
        """Stop and close the session; what it did."""
        if self.bus is not None:
            with self._changed:
                self._stop = True
                self._changed.notify_all()
            self._thread.join(5.0)
            self.bus.close()
        self.facts.expected = _merge(self.facts.expected)
        return self.facts


def _merge(expected: list[tuple[str, str, int]]) -> list[tuple[str, str, int]]:
    """Sum the counts of equal ``(source, kind)``."""
    total: Counter = Counter()
    for source, kind, count in expected:
        total[(source, kind)] += count
    return [(source, kind, count) for (source, kind), count in sorted(total.items())]


# --- link cuts: hosts in network namespaces on one bridge ---------------------------------------


def _ip(*args: str) -> None:
    subprocess.run(["ip", *args], check=True, capture_output=True, timeout=30)


@dataclass
class Lab:
    """Two hosts in network namespaces joined by a bridge (this machine's side holds the
    bridge's address, so the launcher reaches the first host's router): the first runs the
    services and every robot but one agent, the second that agent alone, and a cut sets the
    second's veth end on the bridge down."""

    namespaces: tuple[str, str]
    addresses: tuple[str, str]
    links: tuple[str, str]

    @staticmethod
    def unavailable() -> str | None:
        """Why namespaces cannot be made here, or None."""
        if os.geteuid() != 0 or shutil.which("ip") is None:
            return "network namespaces need root and iproute2"
        probe = f"chaos{secrets.token_hex(3)}"
        for kind, add in (("netns", ["netns", "add", probe]), ("link", ["link", "add", probe, "type", "bridge"])):
            try:
                _ip(*add)
            except subprocess.CalledProcessError as exc:
                return f"ip {' '.join(add[:2])} failed: {exc.stderr.decode().strip()}"
            subprocess.run(["ip", kind, "del", probe], capture_output=True, timeout=30)
        return None

    @staticmethod
    @contextmanager
    def made():
        """The lab, torn down on the way out (whatever happened)."""
        tag = secrets.token_hex(2)
        subnet, bridge = f"10.78.{int(tag, 16) % 250}", f"ch{tag}br"
        namespaces, links = (f"ch{tag}h1", f"ch{tag}h2"), (f"c{tag}1a", f"c{tag}2a")
        made = []
        try:
            _ip("link", "add", bridge, "type", "bridge")
            made.append(("link", bridge))
            _ip("addr", "add", f"{subnet}.254/24", "dev", bridge)
            _ip("link", "set", bridge, "up")
            for i, (ns, link) in enumerate(zip(namespaces, links), start=1):
                _ip("netns", "add", ns)
                made.append(("netns", ns))
                inner = f"c{tag}{i}b"
                _ip("link", "add", link, "type", "veth", "peer", "name", inner)
                # Deleted by name: a namespace outlives its deletion while sockets in it linger
                # (TIME_WAIT), and with it the veth pair.
                made.append(("link", link))
                _ip("link", "set", inner, "netns", ns)
                _ip("link", "set", link, "master", bridge, "up")
                _ip("-n", ns, "addr", "add", f"{subnet}.{i}/24", "dev", inner)
                _ip("-n", ns, "link", "set", inner, "up")
                _ip("-n", ns, "link", "set", "lo", "up")
            yield Lab(namespaces, (f"{subnet}.1", f"{subnet}.2"), links)
        finally:
            for kind, name in reversed(made):
                subprocess.run(["ip", kind, "del", name], capture_output=True, timeout=30)

    def cut_hosts(self, robot: str) -> dict[str, str]:
        """The host a cut of ``robot`` cuts off."""
        return {robot: self.namespaces[1]}

    def hosts_file(self, path: Path, scenario: Scenario, alone: str) -> Path:
        """A hosts file with agent ``alone`` on the second host, everything else on the first."""
        rest = [r.id for r in scenario.robots if r.id != alone]
        lines = ["port = 7447"]
        for ns, address, link, runs in zip(self.namespaces, self.addresses, self.links, (["services", *rest], [alone])):
            lines += ["[[hosts]]", f'name = "{ns}"', f'prefix = "ip netns exec {ns}"', f'address = "{address}"',
                      f"runs = {json.dumps(runs)}", f'cut = "ip link set {link} down"', f'restore = "ip link set {link} up"']
        path.write_text("\n".join(lines) + "\n")
        return path


# --- running one scenario ------------------------------------------------------------------------


def marked_processes(token: str) -> dict[int, str]:
    """Live processes (not zombies) whose environment holds ``MARKER=token``: pid -> command line."""
    found = {}
    needle = f"{MARKER}={token}".encode()
    for entry in os.listdir("/proc"):
        if not entry.isdigit():
            continue
        try:
            if needle not in Path(f"/proc/{entry}/environ").read_bytes().split(b"\0"):
                continue
            state = Path(f"/proc/{entry}/stat").read_text().rsplit(")", 1)[1].split()[0]
            cmdline = Path(f"/proc/{entry}/cmdline").read_bytes().replace(b"\0", b" ").decode(errors="replace").strip()
        except OSError:
            continue
        if state != "Z":
            found[int(entry)] = cmdline
    return found


class TreeWatch:
    """Samples the run's process tree (every swarm process that carries the marker) while the
    launcher runs, so that the checks know every pid it had."""

    def __init__(self, token: str, launcher_pid: int, interval_s: float = 0.2) -> None:
        self.token, self.launcher_pid, self.interval_s = token, launcher_pid, interval_s
        self.seen: dict[int, str] = {}
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, name="chaos-tree", daemon=True)
        self._thread.start()

    def _run(self) -> None:
        while not self._stop.wait(self.interval_s):
            for pid, cmdline in marked_processes(self.token).items():
                if pid != self.launcher_pid and "swarm.cli" in cmdline:  # not its helpers (rerun, ip)
                    self.seen.setdefault(pid, cmdline)

    def stop(self) -> dict[int, str]:
        self._stop.set()
        self._thread.join()
        return self.seen


def leftovers(token: str, wait_s: float = LEFTOVER_WAIT_S) -> dict[int, str]:
    """The run's processes still alive ``wait_s`` after the launcher exited (they are given that
    long to finish); each is then killed, as this tool started it."""
    deadline = time.monotonic() + wait_s
    while (left := marked_processes(token)) and time.monotonic() < deadline:
        time.sleep(0.1)
    for pid in left:
        try:
            os.kill(pid, signal.SIGKILL)
        except ProcessLookupError:
            pass
    return left


def verify_recording(path: Path, recorder_killed: bool) -> Recording:
    """``rerun rrd verify`` the recording (a killed recorder's, once ``rerun rrd optimize`` has
    given a copy its footer, as the recorder itself does at the end) and read its fixes back."""
    rerun = str(Path(sys.executable).with_name("rerun"))
    target, footer_added = path, False
    if not path.is_file():
        return Recording(False, f"no recording at {path}")
    if recorder_killed:
        target = path.with_name(f"{path.stem}.footer.rrd")
        done = subprocess.run([rerun, "rrd", "optimize", str(path), "-o", str(target)], capture_output=True, text=True, timeout=120)
        if done.returncode != 0:
            return Recording(False, f"rerun rrd optimize: {done.stderr}")
        footer_added = True
    done = subprocess.run([rerun, "rrd", "verify", str(target)], capture_output=True, text=True, timeout=120)
    try:
        session = read_session(str(target))
        fixes = {(path.rsplit("/", 1)[1], tick) for path in session.children("/fixes") for tick in session.ticks(path)}
    except Exception:  # whatever the file holds, the check reports it unreadable
        fixes = None
    return Recording(done.returncode == 0, done.stdout + done.stderr, fixes, footer_added)


def batch_fixes(overrides: list[str], workdir: Path) -> list[dict]:
    """``swarm batch`` of the run's scenario: its fixes."""
    out = workdir / "batch.json"
    command = [sys.executable, "-m", "swarm.cli", "batch", SCENARIO, "--json", str(out)]
    for item in overrides:
        command += ["--set", item]
    subprocess.run(command, check=True, capture_output=True, timeout=600)
    return json.loads(out.read_text())["fixes"]


#: Seconds a launcher gets to stop its run on SIGINT (its recorder alone may take 65) before
#: it is killed (its children die with it: they hold its parent-death signal).
STOP_S = 120.0


def stop_launcher(launcher: subprocess.Popen) -> None:
    """Stop a launcher still running: SIGINT (it stops its children in order), then SIGKILL."""
    if launcher.poll() is None:
        launcher.send_signal(signal.SIGINT)
        try:
            launcher.wait(STOP_S)
        except subprocess.TimeoutExpired:
            launcher.kill()
            launcher.wait()


ANNOUNCE = re.compile(r"^swarm: run (\S+) on (\S+):")


@dataclass
class Launched:
    """What one launch left: its summary, the launcher's exit code, the process tree seen, what
    survived it, what the outside client did, whether it had to be stopped."""

    summary: dict
    code: int
    tree: dict[int, str]
    survivors: dict[int, str]
    injection: Injection
    timed_out: bool


def launch_run(overrides: list[str], schedule: list[Fault], workdir: Path, hosts: Path | None,
               insecure: bool = False) -> Launched:
    """Launch one run and inject while it runs. The launcher is stopped (SIGINT: it stops its
    children in order) if this tool is interrupted or the run overstays :data:`RUN_TIMEOUT_S`."""
    token = secrets.token_hex(8)
    summary_path, log = workdir / "summary.json", workdir / "launcher.log"
    command = [sys.executable, "-m", "swarm.cli", "launch", SCENARIO, "--record", str(workdir / "run.rrd"),
               "--summary", str(summary_path), "--realtime", repr(REALTIME)]
    command += ["--hosts", str(hosts)] if hosts else []
    command += ["--insecure"] if insecure else []
    for item in overrides:
        command += ["--set", item]
    launcher = subprocess.Popen(command, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True,
                                env={**os.environ, MARKER: token}, start_new_session=True)
    watch, injector, lines = TreeWatch(token, launcher.pid), None, []
    injection = Injection(refused="the launcher never announced its endpoint")
    timed_out = threading.Event()

    def overstayed() -> None:
        if launcher.poll() is None:
            timed_out.set()
            stop_launcher(launcher)

    deadline = time.monotonic() + RUN_TIMEOUT_S
    timer = threading.Timer(RUN_TIMEOUT_S, overstayed)
    timer.start()
    try:
        for line in launcher.stdout:
            lines.append(line)
            found = ANNOUNCE.match(line)
            if found and injector is None:
                scenario = load_scenario(SCENARIO, overrides)
                injector = Injector(found.group(2), found.group(1), scenario, schedule)
        code = launcher.wait(max(1.0, deadline - time.monotonic() + 2 * STOP_S))
    finally:
        timer.cancel()
        stop_launcher(launcher)
        if injector is not None:
            injection = injector.close()
        tree = watch.stop()
        left = leftovers(token)
        log.write_text("".join(lines))
    summary = json.loads(summary_path.read_text()) if summary_path.is_file() else {}
    return Launched(summary, code, tree, left, injection, timed_out.is_set())


def runs_insecure(seed: int, multi_host: bool) -> bool:
    """Whether run ``seed`` is launched with ``--insecure``. Security is on by default, where the
    outside client must be refused; odd seeds of single-host runs turn it off so that what the
    client injects reaches the processes and is checked against their rejection counts."""
    return not multi_host and seed % 2 == 1


def run_one(seed: int, workdir: Path, kinds: tuple[str, ...], lab: "Lab | None" = None) -> dict:
    """One seeded run: its schedule, launch, checks; the run's record for the JSON."""
    workdir.mkdir(parents=True, exist_ok=True)
    base = load_scenario(SCENARIO, BASE_OVERRIDES)
    schedule = draw_schedule(seed, base, kinds)
    cut = next((f.target for f in schedule if f.action == "cut"), None)
    hosts = lab.hosts_file(workdir / "hosts.toml", base, cut) if lab and cut else None
    overrides = run_overrides(seed, schedule, lab.cut_hosts(cut) if hosts else None)
    scenario = load_scenario(SCENARIO, overrides)
    insecure = runs_insecure(seed, hosts is not None)
    run = launch_run(overrides, schedule, workdir, hosts, insecure)
    summary, injection = run.summary, run.injection
    facts = RunFacts(
        scenario=scenario, schedule=schedule, summary=summary,
        recording=verify_recording(workdir / "run.rrd", any(f.action == "kill" and f.target == "recorder" for f in schedule)),
        batch_fixes=batch_fixes(overrides, workdir), tree=run.tree, survivors=run.survivors, launcher_code=run.code,
        injection=injection, security_on=scenario.security.enabled and not insecure, timed_out=run.timed_out,
    )
    found = violations(facts) if summary else ["the launcher wrote no summary"]
    return {
        "seed": seed,
        "faults": [asdict(f) for f in schedule],
        "violations": found,
        "launcher_exit_code": run.code,
        "state": summary.get("state"),
        "fixes": len(summary.get("fixes", [])),
        "events": [f"{e['tick']} {e['kind']} {e['robot']}" for e in summary.get("events", []) if e.get("kind") != "rejections"],
        "injector": "connected" if injection.connected else f"refused: {injection.refused}",
        "injected": injection.done,
        "processes_seen": len(run.tree),
        "hosts": hosts is not None,
        "workdir": str(workdir),
    }


def campaign(runs: int, seed: int, workdir: Path, out=sys.stdout) -> dict:
    """``runs`` runs, seeds ``seed``, ``seed + 1``, ...: one line each as it ends, and the result."""
    lab_problem = Lab.unavailable()
    kinds = KINDS if lab_problem is None else tuple(k for k in KINDS if k != "link-cut")
    result: dict = {"runs": [], "skipped_kinds": [] if lab_problem is None else ["link-cut"],
                    "skipped_because": lab_problem}
    with Lab.made() if lab_problem is None else nullcontext() as lab:
        for i in range(runs):
            record = run_one(seed + i, workdir / f"run-{seed + i}", kinds, lab)
            result["runs"].append(record)
            faults = ", ".join(f"{f['action']} {f['target']}@{f['tick']}" for f in record["faults"])
            print(f"chaos: seed {record['seed']}: {faults}: {len(record['violations'])} violations", file=out, flush=True)
            for v in record["violations"]:
                print(f"  {v}", file=out)
    result["totals"] = totals(result["runs"])
    return result


def totals(runs: list[dict]) -> dict:
    """Runs, faults by action, and violations of a campaign."""
    return {"runs": len(runs), "faults": dict(Counter(f["action"] for r in runs for f in r["faults"])),
            "violations": sum(len(r["violations"]) for r in runs)}


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--runs", type=int, default=3)
    parser.add_argument("--seed", type=int, default=1)
    parser.add_argument("--json", default=None, type=output_path)
    parser.add_argument("--workdir", default=None, help="where each run's files go (default: a new temporary directory)")
    args = parser.parse_args(argv)
    if args.runs < 1 or args.seed < 0:
        parser.error(f"needs --runs >= 1 and --seed >= 0, got {args.runs} and {args.seed}")
    workdir = Path(args.workdir) if args.workdir else Path(tempfile.mkdtemp(prefix="chaos-"))
    previous = signal.signal(signal.SIGTERM, _interrupt)  # stopped like Ctrl-C: every run's processes too
    try:
        result = campaign(args.runs, args.seed, workdir)
    finally:
        signal.signal(signal.SIGTERM, previous)
    t = result["totals"]
    print(f"chaos: {t['runs']} runs, faults {t['faults']}, {t['violations']} violations"
          + (f"; skipped {result['skipped_kinds']} ({result['skipped_because']})" if result["skipped_kinds"] else ""))
    if args.json:
        Path(args.json).write_text(json.dumps(result, indent=2))
    return 0 if t["violations"] == 0 else 1


def _interrupt(_signum, _frame) -> None:
    raise KeyboardInterrupt


if __name__ == "__main__":
    raise SystemExit(main())
