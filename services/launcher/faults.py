"""The fault schedule: a scenario's ``[[faults]]``, played on the run's processes at their ticks.

The clock is the medium's: as each truth message arrives, the launcher plays every fault due by
its tick (:meth:`FaultInjector.at_tick`), each once, in tick order (faults of one tick in the
order the scenario gives them). The actions:

- ``kill``, ``pause``, ``resume``: SIGKILL, SIGSTOP, SIGCONT to the target (a robot id,
  ``medium``, ``recorder`` or ``router``), if it still runs. What dies of it is a crash.
- ``restart``: kill the router and start it again at once with the same command line (a
  replacement, not a crash: it is listed in the summary's ``restarted``).
- ``cut``, ``restore``: run the command the hosts file gives for the host named by the target
  (its ``cut`` / ``restore``), from the launcher; a command that fails is said in the event.

Each fault played becomes an event of kind ``fault`` (``robot``: the target) in the summary.
"""

from __future__ import annotations

import shlex
import signal
import subprocess
from collections.abc import Iterable

from services.launcher.hosts import HostsConfig
from services.launcher.supervision import Supervisor
from swarm.core.scenario import FaultConfig

SIGNALS = {"kill": signal.SIGKILL, "pause": signal.SIGSTOP, "resume": signal.SIGCONT}
#: Seconds a host's cut or restore command may take.
HOST_COMMAND_TIMEOUT_S = 30


class FaultSchedule:
    """The faults not played yet, in tick order."""

    def __init__(self, faults: Iterable[FaultConfig]) -> None:
        self._pending = sorted(faults, key=lambda f: f.tick)  # stable: one tick's keep their order

    def due(self, tick: int) -> list[FaultConfig]:
        """Take the faults due by ``tick``, which are then no longer pending."""
        due = []
        while self._pending and self._pending[0].tick <= tick:
            due.append(self._pending.pop(0))
        return due


class FaultInjector:
    """Plays a :class:`FaultSchedule` on the processes of a :class:`Supervisor` and the hosts of
    a multi-host run."""

    def __init__(self, faults: Iterable[FaultConfig], supervisor: Supervisor, hosts: HostsConfig | None) -> None:
        self.schedule = FaultSchedule(faults)
        self.supervisor = supervisor
        self.hosts = hosts
        self.restarted: list[dict] = []  # each process a restart replaced, as it was

    def at_tick(self, tick: int) -> list[dict]:
        """Play the faults due at ``tick``; returns their events."""
        events = []
        for fault in self.schedule.due(tick):
            text = self._play(fault, tick)
            if text is not None:
                events.append({"tick": tick, "kind": "fault", "robot": fault.target, "text": text, "action": fault.action})
        return events

    def _play(self, fault: FaultConfig, tick: int) -> str | None:
        """Play one fault; what the event says of it (None: its target no longer runs)."""
        children = self.supervisor.children
        if fault.action == "restart":
            if fault.target not in children:
                return None
            self.restarted.append(self.supervisor.restart(fault.target))
            return f"restart at tick {tick}"
        if fault.action in ("cut", "restore"):
            host = next(h for h in self.hosts.hosts if h.name == fault.target)
            done = subprocess.run(shlex.split(getattr(host, fault.action)), capture_output=True, text=True,
                                  timeout=HOST_COMMAND_TIMEOUT_S)
            failed = f" (failed: {done.stderr.strip()})" if done.returncode else ""
            return f"{fault.action} host {host.name} at tick {tick}{failed}"
        if fault.target in children and children[fault.target].exit_code is None:
            self.supervisor.signal(fault.target, SIGNALS[fault.action])
            return f"{fault.action} at tick {tick}"
        return None
