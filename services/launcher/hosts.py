"""Where a run's processes go: ``swarm launch --hosts HOSTS.toml``.

    port = 7447                    # every host's router listens on address:port
    [[hosts]]
    name = "core"
    prefix = "ip netns exec lab-1" # how to run a command there ("ssh core.lab", or "" for here)
    remote = false                 # optional: the prefix hands the command to a remote shell
                                   # (default: when it starts with ssh)
    address = "10.77.0.1"          # where that host's router listens
    runs = ["medium", "recorder"]  # process names, or "beacons", "agents", "services"
    cut = "ip link set lab-1a down"   # optional: how to cut its link (a [[faults]] "cut"), and
    restore = "ip link set lab-1a up" # how to restore it, both run by the launcher

Every host runs a router; every router links to the first host's router, and each process
joins the router of its own host. A process that no host claims runs on the first host. The
launcher itself must reach the first host's router.
"""

from __future__ import annotations

import shlex
import tomllib
from dataclasses import dataclass
from pathlib import Path

from swarm.core.scenario import Scenario, ScenarioError, convert

GROUPS = {"beacons", "agents", "services"}
SERVICE_PROCESSES = ("medium", "recorder")


@dataclass(frozen=True)
class HostConfig:
    """One host: its name, the shell prefix that runs a command on it, its router's address."""

    name: str
    prefix: str = ""
    remote: bool | None = None
    address: str = "127.0.0.1"
    runs: tuple[str, ...] = ()
    cut: str = ""
    restore: str = ""

    @property
    def argv_prefix(self) -> list[str]:
        return shlex.split(self.prefix)

    @property
    def runs_remotely(self) -> bool:
        """Whether the prefix hands the command to a remote shell, as ``ssh`` does (it joins
        its arguments with spaces, and signals reach only the local client): ``remote``, or
        by default whether the prefix starts with ``ssh``."""
        if self.remote is not None:
            return self.remote
        argv = self.argv_prefix
        return bool(argv) and Path(argv[0]).name == "ssh"


@dataclass(frozen=True)
class HostsConfig:
    """The hosts of a multi-host run."""

    hosts: tuple[HostConfig, ...]
    port: int = 7447

    def endpoint(self, host: HostConfig, scheme: str = "tcp") -> str:
        """Where ``host``'s router listens (``tcp`` or ``tls``)."""
        return f"{scheme}/{host.address}:{self.port}"

    def check_faults(self, scenario: Scenario, source: str = "<hosts>") -> None:
        """Every ``cut``/``restore`` fault of ``scenario`` names a host that says how."""
        hosts = {h.name: h for h in self.hosts}
        for i, fault in enumerate(scenario.faults):
            if fault.action in ("cut", "restore"):
                host = hosts.get(fault.target)
                if host is None or not getattr(host, fault.action):
                    raise ScenarioError(source, f"hosts ({fault.target})",
                                        f"faults[{i}] {fault.action}s host {fault.target!r}, which has no {fault.action!r} command")

    def placement(self, scenario: Scenario, source: str = "<hosts>") -> dict[str, HostConfig]:
        """The host of every process of ``scenario`` (robots by id, ``medium``, ``recorder``)."""
        beacons = [r.id for r in scenario.robots if r.role != "agent"]
        agents = [r.id for r in scenario.robots if r.role == "agent"]
        names = {"beacons": beacons, "agents": agents, "services": list(SERVICE_PROCESSES)}
        known = set(beacons) | set(agents) | set(SERVICE_PROCESSES)
        placed: dict[str, HostConfig] = {}
        for i, host in enumerate(self.hosts):
            for j, entry in enumerate(host.runs):
                members = names.get(entry, [entry])
                if entry not in GROUPS and entry not in known:
                    raise ScenarioError(source, f"hosts[{i}].runs[{j}]", f"{entry!r} is no process of the scenario")
                for name in members:
                    if name in placed:
                        raise ScenarioError(source, f"hosts[{i}].runs[{j}]", f"{name} is already placed on {placed[name].name}")
                    placed[name] = host
        for name in known - set(placed):
            placed[name] = self.hosts[0]
        return placed


def load_hosts(path: str | Path) -> HostsConfig:
    """Load and check a hosts file (errors name the file and the key path)."""
    source = str(path)
    try:
        data = tomllib.loads(Path(path).read_text())
    except OSError as exc:
        raise ScenarioError(source, "", f"cannot read: {exc.strerror}") from None
    except tomllib.TOMLDecodeError as exc:
        raise ScenarioError(source, "", f"not valid TOML: {exc}") from None
    hosts = convert(HostsConfig, data, "", source)
    if not hosts.hosts:
        raise ScenarioError(source, "hosts", "name at least one host")
    if not 0 < hosts.port < 65536:
        raise ScenarioError(source, "port", f"must be a TCP port, got {hosts.port}")
    names = [h.name for h in hosts.hosts]
    if len(set(names)) != len(names):
        raise ScenarioError(source, "hosts", f"host names repeat: {names}")
    return hosts
