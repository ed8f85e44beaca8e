"""Supervision: starting a run's processes, noticing the ones that die, stopping them in groups.

A :class:`Supervisor` starts each :class:`~services.launcher.plan.ProcessSpec` as a
:class:`Child`: a robot the plan marks ``forked`` through its host's
:class:`~services.launcher.spawner_client.Spawner`, anything else as a fresh interpreter behind
its host's shell prefix, its output appended to ``<log_dir>/<name>.log``. Children run in
their own session (a terminal's Ctrl-C reaches only the launcher, which stops them in order)
and die with the launcher if it is killed.

A child that exits while nobody is stopping it is a crash (:attr:`Supervisor.crashed`), and so
is a spawner that dies (its robots die with it). Stopping goes group by group
(:meth:`Supervisor.stop_group`): let the group exit on the run's ``shutdown`` message, then
SIGTERM, then SIGKILL, each after a grace period.
"""

from __future__ import annotations

import functools
import os
import signal
import socket
import subprocess
import sys
import time
from dataclasses import dataclass
from pathlib import Path

from services.launcher.plan import ProcessSpec
from services.launcher.spawner_client import SpawnedProcess, Spawner
from swarm.runtime.process import die_with_parent

#: Grace periods of the shutdown sequence, seconds.
EXIT_GRACE_S = 2.0
TERM_GRACE_S = 1.0
RECORDER_GRACE_S = 65.0  # > the recorder's own drain and finalize timeouts (it exits once done)


def free_port() -> int:
    """A TCP port on 127.0.0.1 that nothing listens on right now."""
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


@dataclass
class Child:
    """A process the launcher started."""

    spec: ProcessSpec
    process: subprocess.Popen | SpawnedProcess
    log_path: Path
    stopping: bool = False  # being stopped (or replaced) on purpose: its exit is no crash
    paused: bool = False  # SIGSTOPped: it gets SIGCONT before it is asked to stop

    @property
    def name(self) -> str:
        return self.spec.name

    @property
    def kind(self) -> str:
        """``router``, ``medium``, ``recorder`` or ``robot``."""
        return self.spec.kind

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


def wait_listening(child: Child, endpoint: str, timeout_s: float) -> None:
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


class Supervisor:
    """The processes of one run, by name, and the spawners that forked its robots."""

    def __init__(self, log_dir: Path) -> None:
        self.log_dir = log_dir
        self.children: dict[str, Child] = {}
        self.spawners: dict[tuple[str, ...], Spawner] = {}  # one per host prefix, forks its robots
        self.crashed: list[dict] = []  # {"name", "kind", "exit_code"} of each process that died

    def start(self, spec: ProcessSpec) -> Child:
        """Start ``spec`` (again, if it ran before: a restarted process appends to its log)."""
        log_path = self.log_dir / f"{spec.name}.log"
        if spec.forked:
            process = self._spawner(spec.prefix).spawn(spec.name, list(spec.argv), log_path)
        else:
            with open(log_path, "ab") as log:
                process = subprocess.Popen(
                    spec.command(sys.executable),
                    stdin=subprocess.PIPE if spec.remote else subprocess.DEVNULL, stdout=log, stderr=subprocess.STDOUT,
                    preexec_fn=functools.partial(die_with_parent, os.getpid()),
                )
        child = Child(spec, process, log_path)
        self.children[spec.name] = child
        return child

    def _spawner(self, prefix: tuple[str, ...]) -> Spawner:
        if prefix not in self.spawners:
            self.spawners[prefix] = Spawner(list(prefix), self.log_dir / f"spawner-{len(self.spawners)}.log")
        return self.spawners[prefix]

    def restart(self, name: str) -> dict:
        """Kill process ``name`` and start it again with the same command line; returns what
        the old one was (it was replaced on purpose: no crash)."""
        old = self.children[name]
        old.stopping = True
        old.process.kill()
        old.process.wait()
        self.start(old.spec)
        return old.describe()

    def signal(self, name: str, signum: int) -> None:
        """Send ``signum`` to process ``name`` (a fault, not a stop: if it exits, it crashed)."""
        child = self.children[name]
        child.paused = signum == signal.SIGSTOP or (child.paused and signum != signal.SIGCONT)
        child.process.send_signal(signum)

    def check(self) -> None:
        """Note every child that exited unasked, and every spawner that died, as crashed (once)."""
        known = {c["name"] for c in self.crashed}
        for child in self.children.values():
            code = child.exit_code
            if code is not None and not child.stopping and child.name not in known:
                self.crashed.append({"name": child.name, "kind": child.kind, "exit_code": code})
        for i, spawner in enumerate(self.spawners.values()):
            name = f"spawner-{i}"
            if spawner.died and name not in known:
                self.crashed.append({"name": name, "kind": "spawner", "exit_code": spawner.popen.poll()})

    def describe(self) -> list[dict]:
        """Every process of the run, spawners included: name, kind, pid, exit code."""
        return [c.describe() for c in self.children.values()] + [
            {"name": f"spawner-{i}", "kind": "spawner", "pid": s.popen.pid, "exit_code": s.popen.poll()}
            for i, s in enumerate(self.spawners.values())
        ]

    # -- stopping -----------------------------------------------------------------------------

    def stopping_all(self) -> None:
        """From now on an exit is part of the stop, not a crash."""
        for child in self.children.values():
            child.stopping = True

    def stop_members(self, router_kind: str, cut_off: bool) -> None:
        """Stop robots and the medium (unless it hosts the router), then the recorder, which
        finalizes the recording; ``cut_off``: the shutdown message may reach nobody, so the
        recorder is told by SIGTERM at once instead of after its (long) grace."""
        self.stop_group([c for c in self.children.values() if c.kind == "robot"], grace=EXIT_GRACE_S)
        # The medium leaves once its consumers acknowledged the end of the run or are gone (its
        # exit is bounded by their liveliness, swarm.wire.protocol): it gets the recorder's grace.
        self.stop_group([c for c in self.children.values() if c.kind == "medium" and router_kind != "medium"],
                        grace=RECORDER_GRACE_S)
        self.stop_group([c for c in self.children.values() if c.kind == "recorder"], terminate=cut_off,
                        grace=RECORDER_GRACE_S)

    def stop_routers(self, router_kind: str) -> None:
        """Stop whoever hosts the router (kind ``router``, or the embedded ``medium``), last:
        the others need it to undeclare and finish; then the spawners."""
        self.stop_group([c for c in self.children.values() if c.kind == router_kind], terminate=True)
        for spawner in self.spawners.values():
            spawner.close()

    def stop_group(self, group: list[Child], terminate: bool = False, grace: float = EXIT_GRACE_S) -> None:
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
