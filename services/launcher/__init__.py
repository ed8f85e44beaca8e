"""``swarm launch``: start router, recorder, medium and one process per robot; supervise; stop.

The launcher validates the scenario before it starts anything, starts the router, joins it
itself (to follow progress and build the summary), then starts the recorder, the medium and the
robots, and waits on liveliness tokens until all are up. The medium starts ticking once every
robot, the recorder and the launcher hold their tokens. When the medium announces the end, the
launcher collects the last fixes, sends ``shutdown`` and stops everyone in order (robots and
medium, then the recorder, which finalizes the .rrd, then the router), escalating to SIGTERM and
SIGKILL after grace periods. Children run in their own session (a terminal's Ctrl-C reaches
only the launcher, which stops them in that order) and die with the launcher if it is killed.
"""

from __future__ import annotations

import functools
import json
import logging
import os
import platform
import secrets
import shlex
import signal
import socket
import subprocess
import sys
import tempfile
import threading
import time
from dataclasses import dataclass, field
from importlib import metadata
from pathlib import Path

from swarm.wire import codec
from swarm.wire.bus import Bus, BusConfig
from swarm.core.scenario import Scenario, ScenarioError, load_scenario
from swarm.core.evaluate import FixRecord, FixScorer, format_table, per_robot_table
from swarm.wire.keys import Keys, KeyExprError
from swarm.runtime.process import (
    STOP_GRACE_S,
    Mailbox,
    Rejections,
    die_with_parent,
    writable_output,
)
from services.launcher.hosts import load_hosts
from swarm.runtime.exits import ExitCode
from swarm.core.messages import END_STATES
from swarm.runtime.security import make_tls, read_credentials, write_run_security

#: Grace periods of the shutdown sequence, seconds.
EXIT_GRACE_S = 2.0
TERM_GRACE_S = 1.0
RECORDER_GRACE_S = 65.0  # > the recorder's own drain and finalize timeouts (it exits once done)
#: Wait at most this long after the end for fixes the medium counted to reach the launcher.
DRAIN_TIMEOUT_S = 3.0

#: ``router``: a separate router process every process connects to. ``embedded``: the medium's
#: own session is the router, which saves a hop and a process on every message of a tick.
TRANSPORTS = ("router", "embedded")


def free_port() -> int:
    """A TCP port on 127.0.0.1 that nothing listens on right now."""
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


@dataclass
class Child:
    """A process the launcher started."""

    name: str
    kind: str  # router | medium | recorder | robot
    process: subprocess.Popen | SpawnedProcess
    log_path: Path
    args: list[str] = field(default_factory=list)
    prefix: list[str] = field(default_factory=list)
    stopping: bool = False
    paused: bool = False

    @property
    def exit_code(self) -> int | None:
        return self.process.poll()

    def describe(self) -> dict:
        return {"name": self.name, "kind": self.kind, "pid": self.process.pid, "exit_code": self.process.poll()}

    def log_tail(self, lines: int = 15) -> str:
        try:
            return "\n".join(self.log_path.read_text(errors="replace").splitlines()[-lines:])
        except OSError:
            return ""


@dataclass
class Progress:
    """What the launcher knows of the run so far."""

    state: str = "starting"
    tick: int = 0
    fixes: dict[str, int] = field(default_factory=dict)
    detail: str = ""
    events: list[dict] = field(default_factory=list)
    rejections: dict[str, dict[str, int]] = field(default_factory=dict)  # per source, per kind
    timing: dict[str, float] = field(default_factory=dict)


class Launcher:
    """One multi-process run of a scenario. Use :meth:`start`, then :meth:`wait_finished`,
    then :meth:`stop` (always, e.g. in ``finally``); :func:`swarm.testing.launched` does so."""

    def __init__(
        self,
        scenario: str | Path | None = None,
        overrides: tuple[str, ...] = (),
        record: str | Path = "session.rrd",
        summary: str | Path | None = None,
        run_id: str | None = None,
        realtime: float | None = None,
        log_dir: str | Path | None = None,
        viewer_url: str | None = None,
        transport: str = "router",
        hosts: str | Path | None = None,
    ) -> None:
        if transport not in TRANSPORTS:
            raise ValueError(f"transport must be one of {TRANSPORTS}, not {transport!r}")
        self.transport = transport
        self.hosts = None if hosts is None else load_hosts(hosts)  # raises ScenarioError
        #: The prefixes that hand a command to a remote shell (HostConfig.runs_remotely).
        self._remote_prefixes = {tuple(h.argv_prefix) for h in self.hosts.hosts if h.runs_remotely} if self.hosts else set()
        if self.hosts is not None and transport != "router":
            raise ValueError("a multi-host run links one router per host: use transport 'router'")
        self.scenario_arg = None if scenario is None else str(scenario)
        self.overrides = tuple(overrides)
        self.scenario: Scenario = load_scenario(self.scenario_arg, self.overrides)  # raises ScenarioError
        self._placed = None if self.hosts is None else self.hosts.placement(self.scenario, str(hosts))
        if self.hosts is not None:
            self.hosts.check_faults(self.scenario, str(hosts))
        elif any(f.action in ("cut", "restore") for f in self.scenario.faults):
            raise ScenarioError(self.scenario.source, "faults", "cut and restore need a multi-host run (--hosts)")
        self.record = writable_output(record, "--record")
        self.summary_path = None if summary is None else writable_output(summary, "--summary")
        self.run_id = run_id or secrets.token_hex(4)
        self.keys = Keys(self.run_id)
        self.realtime = realtime
        self.viewer_url = viewer_url
        self.log_dir = Path(log_dir) if log_dir else Path(tempfile.mkdtemp(prefix=f"swarm-{self.run_id}-"))
        self.log_dir.mkdir(parents=True, exist_ok=True)
        self.endpoint = ""
        self.children: dict[str, Child] = {}
        self.spawners: dict[tuple[str, ...], Spawner] = {}  # one per host prefix, forks its robots
        self.bus: Bus | None = None
        self.mailbox = Mailbox()
        self.scorer = FixScorer(self.scenario.dt_s)
        #: Input the launcher itself refused (a run's processes publish to it; so may a hostile one).
        self.rejections = Rejections(logging.getLogger("swarm.launcher"))
        self.progress = Progress()
        self.alive: set[str] = set()
        self.crashed: list[dict] = []
        self.wall_start = time.monotonic()
        self.wall_end: float | None = None
        self.agents = [r.id for r in self.scenario.robots if r.role == "agent"]
        self.pending_faults = sorted(self.scenario.faults, key=lambda f: f.tick)
        self.restarted: list[dict] = []  # processes replaced by a "restart" fault

    # -- processes --------------------------------------------------------------------------

    def _spawn(self, name: str, kind: str, args: list[str], prefix: list[str] = ()) -> Child:
        """Start ``swarm <args>`` (on another host when ``prefix`` is a shell prefix such as
        ``ip netns exec NAME`` or ``ssh HOST``). Robots are forked by that host's spawner
        (:mod:`services.spawner`) where :func:`forks_robots`; the rest start as fresh interpreters."""
        log_path = self.log_dir / f"{name}.log"  # a restarted process appends to its log
        if kind == "robot" and forks_robots(list(prefix)):
            key = tuple(prefix)
            if key not in self.spawners:
                self.spawners[key] = Spawner(list(prefix), self.log_dir / f"spawner-{len(self.spawners)}.log")
            process = self.spawners[key].spawn(name, list(args), log_path)
        else:
            command = [sys.executable, "-m", "swarm.cli", *args]
            remote = tuple(prefix) in self._remote_prefixes
            if remote:
                # A remote shell (ssh) joins its arguments with spaces for the far side's shell:
                # one quoted string keeps every argument whole. Signals stop at the local client,
                # so the far process also ends when its stdin, a pipe this launcher holds, closes.
                command = [shlex.join([*command[:3], "--exit-with-stdin", *args])]
            with open(log_path, "ab") as log:
                process = subprocess.Popen(
                    [*prefix, *command],
                    stdin=subprocess.PIPE if remote else subprocess.DEVNULL, stdout=log, stderr=subprocess.STDOUT,
                    preexec_fn=functools.partial(die_with_parent, os.getpid()),
                )
        child = Child(name, kind, process, log_path, list(args), list(prefix))
        self.children[name] = child
        return child

    @staticmethod
    def _wait_listening(child: Child, endpoint: str, timeout_s: float) -> None:
        """Return once ``endpoint`` (``tcp/HOST:PORT`` or ``tls/...``, ``[v6]`` hosts and
        ``#``/``?`` metadata allowed) accepts TCP connections; raise RuntimeError, naming
        ``child``, if it exits first, TimeoutError after ``timeout_s``. An endpoint of another
        form is left to the Bus to reach."""
        address = endpoint.partition("/")[2].split("#")[0].split("?")[0]
        host, _, port = address.rpartition(":")
        host = host.removeprefix("[").removesuffix("]")
        if not (host and port.isdigit()):
            return
        deadline = time.monotonic() + timeout_s
        while True:
            code = child.process.poll()
            if code is not None:
                raise RuntimeError(f"{child.name} exited with code {code} before listening on {endpoint}; log: {child.log_path}")
            try:
                socket.create_connection((host, int(port)), timeout=0.5).close()
                return
            except OSError:
                if time.monotonic() > deadline:
                    raise TimeoutError(f"{child.name} is not listening on {endpoint} after {timeout_s:.0f} s; log: {child.log_path}") from None
                time.sleep(0.02)  # a process starting up: poll its port, not its log

    def _scenario_args(self) -> list[str]:
        args = [] if self.scenario_arg is None else ["--scenario", self.scenario_arg]
        for item in self.overrides:
            args += ["--set", item]
        return args

    def start(self, timeout_s: float = 60.0, announce=None) -> None:
        """Start every process and return once all of them are up (liveliness).

        ``announce()`` is called once the router's endpoint is known."""
        lease = ["--lease-ms", str(self.scenario.lease_ms)]
        robot_ids = [r.id for r in self.scenario.robots]
        multi = self.hosts is not None
        # Security is on by default across hosts, off by default on one machine's loopback.
        security = self.scenario.security
        self.authenticated = security.enabled if security.enabled is not None else multi
        self.tls = security.tls if security.tls is not None else multi
        self.mtls = self.tls and (security.mtls if security.mtls is not None else self.tls)
        scheme = "tls" if self.tls else "tcp"
        routers = {f"router-{h.name}": h for h in self.hosts.hosts} if multi else {"router": None}
        # Zenoh ids name the routers in the ACL; Zenoh refuses ids with a leading 0.
        router_zids = {name: f"{secrets.randbits(60) | 1 << 60:x}" for name in routers}
        creds: dict[str, list[str]] = {}
        router_security: list[str] = []
        client_tls: list[str] = []
        launcher_creds = None
        if self.authenticated:
            files, dictionary, acl = write_run_security(self.log_dir / "security", self.keys, robot_ids, router_zids)
            creds = {name: ["--credentials", str(path)] for name, path in files.items()}
            router_security = ["--auth-dictionary", str(dictionary), "--acl", str(acl)]
            launcher_creds = read_credentials(files["launcher"])
        if self.tls:
            addresses = [h.address for h in self.hosts.hosts] if multi else ["127.0.0.1"]
            tls = make_tls(self.log_dir / "security" / "tls", addresses)
            client_tls = ["--tls-ca", str(tls.ca)]
            if self.mtls:
                client_tls += ["--tls-client-certificate", str(tls.client_certificate),
                               "--tls-client-key", str(tls.client_key)]
            router_security += [*client_tls, "--tls-certificate", str(tls.certificate), "--tls-key", str(tls.key)]
            self.tls_files = tls
        # Where each process runs (a shell prefix) and which router it joins.
        if not multi:
            self.endpoint = f"{scheme}/127.0.0.1:{free_port()}"
            self._placement = {name: ([], self.endpoint) for name in [*robot_ids, "medium", "recorder"]}
        else:
            self.endpoint = self.hosts.endpoint(self.hosts.hosts[0], scheme)
            self._placement = {name: (h.argv_prefix, self.hosts.endpoint(h, scheme)) for name, h in self._placed.items()}

        def common(name: str) -> list[str]:
            return ["--run", self.run_id, "--connect", self._placement[name][1], *lease, *creds.get(name, []), *client_tls]

        medium = ["medium", "--run", self.run_id, *lease, *creds.get("medium", []), *self._scenario_args(),
                  "--wait-for", "recorder,launcher"]
        if self.transport == "embedded":
            medium += ["--listen", self.endpoint, *router_security]
        else:
            medium += ["--connect", self._placement["medium"][1], *client_tls]
        if self.realtime:
            medium += ["--realtime", repr(self.realtime)]
        if multi:
            first = self.hosts.endpoint(self.hosts.hosts[0], scheme)
            for name, host in routers.items():
                here = self.hosts.endpoint(host, scheme)
                link = [] if here == first else ["--connect", first]
                router = ["router", "--listen", here, *link, *lease, *creds.get(name, []), *router_security,
                          "--zid", router_zids[name]]
                self._spawn(name, "router", router, host.argv_prefix)
        elif self.transport == "router":
            self._spawn("router", "router", ["router", "--listen", self.endpoint, *lease, *router_security,
                                             "--zid", router_zids["router"]])
        else:
            self._spawn("medium", "medium", medium)
        if announce:
            announce()
        # The process that listens on the endpoint the launcher joins: one that exits instead (a
        # port it cannot bind, a bad TLS or ACL file) is named at once, not after the Bus's
        # connect timeout.
        listener = "medium" if self.transport == "embedded" else ("router" if not multi else next(iter(routers)))
        self._wait_listening(self.children[listener], self.endpoint, timeout_s)
        self.bus = Bus(BusConfig(
            connect=(self.endpoint,), connect_timeout_ms=int(timeout_s * 1000),
            user=launcher_creds and launcher_creds.user, password=launcher_creds and launcher_creds.password,
            tls_ca=client_tls[1] if client_tls else None,
            tls_client_certificate=str(self.tls_files.client_certificate) if self.mtls else None,
            tls_client_key=str(self.tls_files.client_key) if self.mtls else None,
        ))
        post = self.mailbox.post
        self.bus.subscribe(self.keys.truth, lambda k, p: post("truth", k, p))
        self.bus.subscribe(self.keys.pose("*"), lambda k, p: post("pose", k, p))
        self.bus.subscribe(self.keys.status, lambda k, p: post("status", k, p))
        self.bus.subscribe(self.keys.event("*"), lambda k, p: post("event", k, p))
        self.bus.watch_liveliness(self.keys.alive("*", "*"), lambda k, alive: post("alive", k, alive))
        self.bus.declare_token(self.keys.alive("service", "launcher"))
        recorder = ["recorder", *common("recorder"), "--output", str(self.record), "--dt-s", repr(self.scenario.dt_s),
                    "--radio-model", self.scenario.radio.model]
        if self.agents:  # named up front: it listens to that robot's inboxes before the first tick
            recorder += ["--rssi-robot", self.agents[0]]
        if self.viewer_url:
            recorder += ["--connect-viewer", self.viewer_url]
        self._spawn("recorder", "recorder", recorder, self._placement["recorder"][0])
        if self.transport == "router":
            self._spawn("medium", "medium", medium, self._placement["medium"][0])
        for robot in self.scenario.robots:
            self._spawn(robot.id, "robot", ["robot", *common(robot.id), "--id", robot.id], self._placement[robot.id][0])
        wanted = {"service/medium", "service/recorder"} | {f"robot/{r.id}" for r in self.scenario.robots}
        deadline = time.monotonic() + timeout_s
        while not wanted <= self.alive:
            if time.monotonic() > deadline:
                raise TimeoutError(f"not up within {timeout_s:.0f} s: {sorted(wanted - self.alive)}")
            self.poll(0.2)
            dead = [c for c in self.children.values() if c.exit_code is not None]
            if dead:
                raise RuntimeError(f"{dead[0].name} exited with code {dead[0].exit_code} while starting:\n{dead[0].log_tail()}")

    # -- following the run -------------------------------------------------------------------

    def poll(self, timeout_s: float = 0.0) -> None:
        """Handle what arrived (waiting up to ``timeout_s`` for the first item) and check children."""
        item = self.mailbox.take(timeout_s) if timeout_s > 0 else None
        items = ([item] if item else []) + self.mailbox.drain()
        for item in items:
            self._handle(item)
        for child in self.children.values():
            code = child.exit_code
            if code is not None and not child.stopping and all(c["name"] != child.name for c in self.crashed):
                self.crashed.append({"name": child.name, "kind": child.kind, "exit_code": code})
        for i, spawner in enumerate(self.spawners.values()):
            name = f"spawner-{i}"
            if spawner.died and all(c["name"] != name for c in self.crashed):
                self.crashed.append({"name": name, "kind": "spawner", "exit_code": spawner.popen.poll()})

    def _handle(self, item: tuple) -> None:
        """Act on one message: ``(kind, key, payload)``, or ``("alive", key, up)``. Bad input
        is counted in :attr:`rejections`, never raised: it must not take the run's driver down."""
        kind, key = item[0], item[1]
        try:
            if kind == "truth":
                tick, ids, _roles, poses = codec.decode_truth(item[2])
                self.scorer.add_truth(tick, ids, poses)
                self._inject_faults(tick)
            elif kind == "pose":
                pose = codec.decode_pose(item[2])
                if self.keys.parse(key)[1] != pose.robot:  # a robot publishes only its own fixes
                    self.rejections.reject("mismatch", f"pose on {key} claims to be from {pose.robot!r}")
                    return
                self.scorer.add_pose(pose)
            elif kind == "status":
                status = codec.decode_status(item[2])
                self.progress.state, self.progress.tick = status["state"], status["tick"]
                self.progress.fixes, self.progress.detail = status["fixes"], status["detail"]
            elif kind == "event":
                event = codec.decode_event(item[2])
                source = self.keys.parse(key)[1]
                if source != "medium" and event["robot"] != source:  # the medium reports on robots
                    self.rejections.reject("mismatch", f"event on {key} claims to be from {event['robot']!r}")
                    return
                self.progress.events.append(event)
                if event.get("rejections"):
                    self.progress.rejections[source] = dict(event["rejections"])
                if event.get("timing") and source == "medium":
                    self.progress.timing = dict(event["timing"])
            elif kind == "alive":
                _, who, name = self.keys.parse(key)
                (self.alive.add if item[2] else self.alive.discard)(f"{who}/{name}")
        except codec.CodecError as exc:
            self.rejections.reject(exc.reason, f"{kind} on {key}: {exc}")
        except KeyExprError as exc:
            self.rejections.reject("key", str(exc))
        except Exception as exc:  # well formed yet impossible (say a fix of a tick never simulated)
            self.rejections.reject("field", f"{kind} on {key}: {type(exc).__name__}: {exc}")

    @property
    def records(self) -> list[FixRecord]:
        """Scored fixes so far, in arrival order."""
        return self.scorer.records

    @property
    def fixes_expected(self) -> int:
        return len(self.agents) * self.scenario.agent.fixes

    @property
    def finished(self) -> bool:
        return self.progress.state in END_STATES

    def infrastructure_failure(self) -> dict | None:
        """The first crashed router, medium or spawner (its robots die with it), which ends any run."""
        return next((c for c in self.crashed if c["kind"] in ("router", "medium", "spawner")), None)

    def wait_finished(self, timeout_s: float | None = None, on_progress=None) -> bool:
        """Follow the run until the medium announces its end; False on timeout or a dead
        router/medium. ``on_progress(launcher)`` is called as status arrives."""
        deadline = None if timeout_s is None else time.monotonic() + timeout_s
        while not self.finished:
            if self.infrastructure_failure() or (deadline and time.monotonic() > deadline):
                return False
            self.poll(0.25)
            if on_progress:
                on_progress(self)
        # The last fixes and the medium's closing event (timing, rejection counts) travel on other
        # keys than its final status, from other sessions, and may arrive just after it.
        drain_until = time.monotonic() + DRAIN_TIMEOUT_S
        while time.monotonic() < drain_until and not (
            self.progress.timing and all(self.scorer.scored(r) >= n for r, n in self.progress.fixes.items())
        ):
            self.poll(0.1)
        return True

    # -- fault injection --------------------------------------------------------------------

    def _inject_faults(self, tick: int) -> None:
        """Play the scenario's ``[[faults]]`` that are due at ``tick``."""
        signals = {"kill": signal.SIGKILL, "pause": signal.SIGSTOP, "resume": signal.SIGCONT}
        while self.pending_faults and self.pending_faults[0].tick <= tick:
            fault = self.pending_faults.pop(0)
            if fault.action == "restart" and fault.target in self.children:
                old = self.children[fault.target]
                old.stopping = True  # replaced on purpose, not a crash
                old.process.kill()
                old.process.wait()
                self.restarted.append(old.describe())
                self._spawn(old.name, old.kind, old.args, old.prefix)
                self.progress.events.append({"tick": tick, "kind": "fault", "robot": old.name,
                                             "text": f"restart at tick {tick}", "action": "restart"})
            elif fault.action in ("cut", "restore"):
                host = next(h for h in self.hosts.hosts if h.name == fault.target)
                done = subprocess.run(shlex.split(getattr(host, fault.action)), capture_output=True, text=True, timeout=30)
                text = f"{fault.action} host {host.name} at tick {tick}" + (f" (failed: {done.stderr.strip()})" if done.returncode else "")
                self.progress.events.append({"tick": tick, "kind": "fault", "robot": host.name, "text": text,
                                             "action": fault.action})
            elif fault.target in self.children and self.children[fault.target].exit_code is None:
                self.signal(fault.target, signals[fault.action])
                self.progress.events.append(
                    {"tick": tick, "kind": "fault", "robot": fault.target, "text": f"{fault.action} at tick {tick}",
                     "action": fault.action}
                )

    def signal(self, name: str, signum: int) -> None:
        """Send ``signum`` to process ``name`` (a robot id, ``medium``, ``recorder``, ``router``)."""
        child = self.children[name]  # a fault, not a stop: if it exits, it is reported as crashed
        child.paused = signum == signal.SIGSTOP or (child.paused and signum != signal.SIGCONT)
        child.process.send_signal(signum)

    # -- stopping -----------------------------------------------------------------------------

    def stop(self) -> int:
        """Stop every process in order; returns the launcher's exit code (idempotent)."""
        if self.wall_end is None:
            self.wall_end = time.monotonic()
        self.poll(0.0)  # record any crash that happened before the stop
        for child in self.children.values():
            child.stopping = True
        if self.bus is not None and not self.bus.closed:
            try:
                self.bus.put(self.keys.control, codec.encode_control("shutdown"))
            except Exception:  # the router may be the thing that died
                pass
        # Whoever hosts the router goes last: the others need it to undeclare and finish.
        host = "router" if self.transport == "router" else "medium"
        workers = [c for c in self.children.values() if c.kind in ("robot", "medium") and c.kind != host]
        recorders = [c for c in self.children.values() if c.kind == "recorder"]
        # With the router or the medium dead the shutdown message may reach nobody: the
        # recorder is told by SIGTERM at once instead of after its (long) grace.
        cut_off = self.infrastructure_failure() is not None
        self._stop_group(workers, grace=EXIT_GRACE_S)
        self._stop_group(recorders, terminate=cut_off, grace=RECORDER_GRACE_S)
        if self.bus is not None:
            self.poll(0.0)
            self.bus.close()
        self._stop_group([c for c in self.children.values() if c.kind == host], terminate=True)
        for spawner in self.spawners.values():
            spawner.close()
        self.poll(0.0)
        if self.crashed or self.progress.state not in ("finished", "incomplete"):
            return ExitCode.FAILED
        return ExitCode.INCOMPLETE if self.progress.state == "incomplete" else ExitCode.OK

    def _stop_group(self, group: list[Child], terminate: bool = False, grace: float = EXIT_GRACE_S) -> None:
        """Let ``group`` exit on the shutdown message (or SIGTERM it at once with ``terminate``),
        then escalate to SIGTERM and SIGKILL after grace periods."""
        for child in group:
            child.stopping = True
            if child.paused:
                child.process.send_signal(signal.SIGCONT)
            if terminate and child.exit_code is None:
                child.process.send_signal(signal.SIGTERM)
        for sig, wait_s in ((None, grace), (signal.SIGTERM, TERM_GRACE_S), (signal.SIGKILL, TERM_GRACE_S)):
            running = [c for c in group if c.exit_code is None]
            if not running:
                return
            if sig is not None:
                for child in running:
                    child.process.send_signal(sig)
            deadline = time.monotonic() + wait_s
            for child in running:
                try:
                    child.process.wait(max(0.0, deadline - time.monotonic()))
                except subprocess.TimeoutExpired:
                    pass

    # -- reporting ----------------------------------------------------------------------------

    def summary(self) -> dict:
        """The run's summary: scenario, seed, versions, every fix, every process."""

        def version(dist: str) -> str | None:
            try:
                return metadata.version(dist)
            except metadata.PackageNotFoundError:
                return None

        end = self.wall_end or time.monotonic()
        return {
            "scenario": self.scenario.name,
            "source": self.scenario.source,
            "overrides": list(self.overrides),
            "seed": self.scenario.seed,
            "run_id": self.run_id,
            "state": self.progress.state,
            "detail": self.progress.detail,
            "ticks": self.progress.tick + 1 if self.progress.state != "starting" else 0,
            "sim_time_s": self.progress.tick * self.scenario.dt_s,
            "wall_time_s": end - self.wall_start,
            "record": str(self.record),
            "versions": {
                "rssi-swarm": version("rssi-swarm"),
                "eclipse-zenoh": version("eclipse-zenoh"),
                "rerun-sdk": version("rerun-sdk"),
                "numpy": version("numpy"),
                "python": platform.python_version(),
            },
            "robots": [{"id": r.id, "role": r.role} for r in self.scenario.robots],
            "fixes": [r.to_dict() for r in sorted(self.records, key=lambda r: (r.tick, r.robot))],
            "per_robot": per_robot_table(self.records),
            "processes": [c.describe() for c in self.children.values()]
            + [
                {"name": f"spawner-{i}", "kind": "spawner", "pid": s.popen.pid, "exit_code": s.popen.poll()}
                for i, s in enumerate(self.spawners.values())
            ],
            "restarted": self.restarted,
            "crashed": self.crashed,
            "events": self.progress.events,
            "rejections": self.rejection_totals(),
            "rejections_by_source": self.rejections_by_source(),
            "timing": self.progress.timing,
            "logs": str(self.log_dir),
        }

    def rejections_by_source(self) -> dict[str, dict[str, int]]:
        """Input rejected per process (medium, robots, the launcher itself), per kind."""
        mine = {"launcher": dict(self.rejections.counts)} if self.rejections.counts else {}
        return {**self.progress.rejections, **mine}

    def rejection_totals(self) -> dict[str, int]:
        """Input rejected anywhere in the run (medium, robots, the launcher), per kind."""
        totals: dict[str, int] = {}
        for counts in self.rejections_by_source().values():
            for kind, n in counts.items():
                totals[kind] = totals.get(kind, 0) + n
        return totals

    def write_summary(self) -> dict:
        summary = self.summary()
        if self.summary_path is not None:
            self.summary_path.write_text(json.dumps(summary, indent=2))
        return summary


def spawn_viewer(out=sys.stdout) -> str | None:
    """Start a Rerun viewer where there is a display and return the URL to stream to; where
    there is none, say how to watch from elsewhere and return None (never wait for a window).
    """
    if not (os.environ.get("DISPLAY") or os.environ.get("WAYLAND_DISPLAY")):
        print("swarm: no display here, so no viewer: run `rerun` where you have one and add "
              "--connect-viewer rerun+http://HOST:9876/proxy (or open the .rrd afterwards)", file=out)
        return None
    port = free_port()
    rerun = Path(sys.executable).with_name("rerun")
    subprocess.Popen([str(rerun), "--port", str(port)], stdin=subprocess.DEVNULL, stdout=subprocess.DEVNULL,
                     stderr=subprocess.DEVNULL, start_new_session=True)  # the viewer outlives the run
    url = f"rerun+http://127.0.0.1:{port}/proxy"
    print(f"swarm: streaming to a Rerun viewer at {url}", file=out)
    return url


class ProgressLine:
    """One progress line (fixes done / expected, tick), redrawn on a terminal and printed at
    most every 2 s otherwise; call it with the launcher as status arrives."""

    def __init__(self, stream=sys.stderr) -> None:
        self.stream = stream
        self.last = 0.0

    def __call__(self, launcher: Launcher) -> None:
        now = time.monotonic()
        tty = self.stream.isatty()
        if now - self.last < (0.2 if tty else 2.0):
            return
        self.last = now
        text = f"[swarm {launcher.run_id}] tick {launcher.progress.tick:>7}  fixes {len(launcher.records)}/{launcher.fixes_expected}"
        self.stream.write(("\r" + text) if tty else (text + "\n"))
        self.stream.flush()


def launch(
    scenario: str | None,
    overrides: tuple[str, ...],
    record: str,
    summary: str | None,
    realtime: float | None = None,
    viewer_url: str | None = None,
    transport: str = "router",
    hosts: str | None = None,
    out=sys.stdout,
) -> int:
    """The ``swarm launch`` command; returns its exit code."""
    launcher = Launcher(scenario, overrides, record, summary, realtime=realtime, viewer_url=viewer_url,
                        transport=transport, hosts=hosts)
    interrupted: list[int] = []

    def on_signal(signum, _frame):
        interrupted.append(signum)
        raise KeyboardInterrupt

    previous = {s: signal.signal(s, on_signal) for s in (signal.SIGINT, signal.SIGTERM)}
    code = ExitCode.FAILED
    try:
        n = len(launcher.scenario.robots)
        launcher.start(announce=lambda: print(
            f"swarm: run {launcher.run_id} on {launcher.endpoint}: {launcher.scenario.name}, "
            f"{n} robots + router, medium, recorder; logs in {launcher.log_dir}", file=out, flush=True))
        ok = launcher.wait_finished(on_progress=ProgressLine())
        if sys.stderr.isatty():
            sys.stderr.write("\n")
        if not ok:
            failed = launcher.infrastructure_failure()
            if failed:
                print(f"swarm: {failed['name']} died (exit code {failed['exit_code']}); the run cannot go on", file=out)
    except KeyboardInterrupt:
        print(f"\nswarm: interrupted by signal {interrupted[0] if interrupted else signal.SIGINT}; stopping", file=out)
    except (TimeoutError, RuntimeError) as exc:
        print(f"swarm: {exc}", file=out)
    finally:
        for s in (signal.SIGINT, signal.SIGTERM):  # a second Ctrl-C must not cut the shutdown short
            signal.signal(s, signal.SIG_IGN)
        code = launcher.stop()
        summary_data = launcher.write_summary()
        for s, handler in previous.items():
            signal.signal(s, handler)
    print(format_table(summary_data["per_robot"]), file=out)
    print(
        f"swarm: {summary_data['state']}{_why(summary_data)} after {summary_data['ticks']} ticks "
        f"({summary_data['sim_time_s']:.2f} s sim) in {summary_data['wall_time_s']:.1f} s wall; "
        f"{len(launcher.children)} processes; "
        + (f"recorded {launcher.record}" if launcher.record.is_file() else f"no recording at {launcher.record}"),
        file=out,
    )
    for crash in launcher.crashed:
        child = launcher.children.get(crash["name"])
        pid, log = (child.process.pid, child.log_path) if child else (None, launcher.log_dir / f"{crash['name']}.log")
        print(f"swarm: {crash['kind']} {crash['name']} (pid {pid}) exited with code {crash['exit_code']}; log: {log}", file=out)
    if interrupted:
        return ExitCode.INTERRUPTED
    return code


def _why(summary: dict) -> str:
    """`` (the medium's detail)`` for a run that did not simply finish."""
    return f" ({summary['detail']})" if summary["state"] != "finished" and summary.get("detail") else ""


# --- robots forked by a spawner (swarm/spawner.py speaks the other end) ------------------------

#: Seconds the launcher waits for a spawner to answer a fork request.
SPAWN_TIMEOUT_S = 30.0
#: Seconds a spawner gets to stop what is left of its children and exit once its stdin closes.
SPAWNER_CLOSE_S = 2 * STOP_GRACE_S + 2.0
#: Seconds between looks at a robot orphaned by its spawner's death (nobody reports its exit).
ORPHAN_POLL_S = 0.05


def forks_robots(prefix: list[str]) -> bool:
    """Whether robots behind ``prefix`` can be forked by a spawner: on this machine (no prefix)
    or in a network namespace of it, where pids and files are this machine's. Behind any other
    prefix (``ssh HOST``) they start as fresh interpreters."""
    return not prefix or list(prefix[:3]) == ["ip", "netns", "exec"]


class SpawnedProcess:
    """A robot forked by a :class:`Spawner`: the part of :class:`subprocess.Popen` the launcher uses."""

    def __init__(self, spawner: Spawner, pid: int) -> None:
        self.spawner, self.pid = spawner, pid

    def poll(self) -> int | None:
        return self.spawner.exit_code(self.pid)

    def wait(self, timeout: float | None = None) -> int:
        code = self.spawner.wait_exit(self.pid, timeout)
        if code is None:
            raise subprocess.TimeoutExpired(f"pid {self.pid}", timeout)
        return code

    def send_signal(self, signum: int) -> None:
        if self.poll() is None:  # never signal a pid whose exit is known (it may be reused)
            try:
                os.kill(self.pid, signum)
            except ProcessLookupError:
                pass  # reaped by the spawner; its exit code is on the way

    def kill(self) -> None:
        self.send_signal(signal.SIGKILL)


class Spawner:
    """Starts ``swarm spawner`` (behind a host's shell prefix) and forks robots through it."""

    def __init__(self, prefix: list[str], log_path: Path) -> None:
        env = dict(os.environ, OPENBLAS_NUM_THREADS="1")  # see swarm/spawner.py: fork single-threaded
        with open(log_path, "ab") as log:
            self.popen = subprocess.Popen(
                [*prefix, sys.executable, "-m", "swarm.cli", "spawner"], stdin=subprocess.PIPE,
                stdout=subprocess.PIPE, stderr=log, env=env, preexec_fn=functools.partial(die_with_parent, os.getpid()),
            )
        self._changed = threading.Condition()
        self._started: dict[str, int | str] = {}  # name -> pid, or the reason it could not fork
        self._exits: dict[int, int] = {}
        self._gone = False
        self.closing = False
        self._reader = threading.Thread(target=self._read, name="spawner-replies", daemon=True)
        self._reader.start()

    def spawn(self, name: str, argv: list[str], log_path: Path) -> SpawnedProcess:
        """Fork ``swarm <argv>`` as process ``name``; returns once it has a pid."""
        request = json.dumps({"name": name, "argv": argv, "log": str(log_path)}).encode() + b"\n"
        with self._changed:
            self._started.pop(name, None)
        try:
            self.popen.stdin.write(request)
            self.popen.stdin.flush()
        except (BrokenPipeError, ValueError):
            raise RuntimeError(f"the spawner has exited (code {self.popen.poll()}); cannot start {name}") from None
        with self._changed:
            if not self._changed.wait_for(lambda: name in self._started or self._gone, SPAWN_TIMEOUT_S):
                raise RuntimeError(f"the spawner did not start {name} within {SPAWN_TIMEOUT_S:.0f} s")
            started = self._started.get(name)
        if not isinstance(started, int):
            raise RuntimeError(f"the spawner could not start {name}: {started or 'it exited'}")
        return SpawnedProcess(self, started)

    @property
    def died(self) -> bool:
        """The spawner process ended while the launcher still needed it."""
        return not self.closing and self.popen.poll() is not None

    def exit_code(self, pid: int) -> int | None:
        with self._changed:
            return self._exit_code(pid)

    def wait_exit(self, pid: int, timeout: float | None) -> int | None:
        deadline = None if timeout is None else time.monotonic() + timeout
        with self._changed:
            while self._exit_code(pid) is None:
                left = None if deadline is None else deadline - time.monotonic()
                if left is not None and left <= 0:
                    return None
                step = left
                if self._gone:  # nobody reports exits any more: look again now and then
                    step = ORPHAN_POLL_S if left is None else min(left, ORPHAN_POLL_S)
                self._changed.wait(step)
            return self._exit_code(pid)

    def _exit_code(self, pid: int) -> int | None:
        if pid in self._exits:
            return self._exits[pid]
        if self._gone and not process_running(pid):
            return -signal.SIGTERM  # orphaned by the spawner's death: its parent-death signal
        return None

    def _read(self) -> None:
        try:
            for line in self.popen.stdout:
                try:
                    message = json.loads(line)
                except ValueError:
                    continue  # not the protocol (a library writing to stdout): never fatal
                with self._changed:
                    if "exit_code" in message:
                        self._exits[message["pid"]] = message["exit_code"]
                    else:
                        if "pid" in message:  # a pid the kernel reused: its old exit is not this one's
                            self._exits.pop(message["pid"], None)
                        self._started[message["name"]] = message.get("pid", message.get("error"))
                    self._changed.notify_all()
        finally:
            with self._changed:
                self._gone = True
                self._changed.notify_all()

    def close(self) -> None:
        """End the spawner: it stops the children it still has, reports them and exits."""
        self.closing = True
        try:
            self.popen.stdin.close()
        except OSError:
            pass
        try:
            self.popen.wait(SPAWNER_CLOSE_S)
        except subprocess.TimeoutExpired:
            self.popen.kill()
            self.popen.wait()
        self._reader.join(SPAWNER_CLOSE_S)
        self.popen.stdout.close()


def process_running(pid: int) -> bool:
    """Whether ``pid`` is a live process (a zombie has ended: only its parent has not reaped it)."""
    try:
        fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
    except OSError:
        return False
    return fields[0] != "Z"
