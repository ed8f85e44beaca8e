"""The launch plan: which processes a run starts, in which order, where, with which command line.

:func:`plan_launch` is a pure function of the scenario, the hosts file and what the launcher was
asked for (:class:`LaunchRequest`). It starts nothing and opens no socket: the port of a local
router, the routers' Zenoh ids and the run's credential and TLS files are made by the launcher
first (:mod:`services.launcher.run`) and handed in as values (:class:`RunSecurity`).

A run starts, in this order:

1. **The routers** (:attr:`LaunchPlan.routers`): one ``router`` on loopback (the default
   ``router`` transport); one ``router-<host>`` per host of a hosts file, each listening on its
   host's address and linked to the first host's router; or, with the ``embedded`` transport,
   the ``medium`` itself, whose session is the router. Joining a router that is already running
   (``swarm launch --router ENDPOINT``) starts none: runs that share a router are kept apart by
   their keys alone (``swarm/<run>/...``).
2. **The launcher joins** at :attr:`LaunchPlan.endpoint`, once the process named
   :attr:`LaunchPlan.listener` accepts connections there.
3. **The members** (:attr:`LaunchPlan.members`): the ``recorder``, the ``medium`` (unless it is
   the router) and one ``robot`` process per robot, each joining its own host's router.
4. The run is up once every process but the routers holds its liveliness token
   (:attr:`LaunchPlan.tokens`). The medium starts ticking once the robots, the recorder and the
   launcher hold theirs.

Each process is a :class:`ProcessSpec`: its name (a robot's id, ``medium``, ``recorder``,
``router`` or ``router-<host>``), its kind, its ``swarm`` command line and the shell prefix
that runs it on its host. Robots on this machine or in one of its network namespaces are
forked by that host's spawner (:attr:`ProcessSpec.forked`, see :mod:`services.spawner`); every
other process starts as a fresh interpreter (:meth:`ProcessSpec.command`). A host behind a
remote shell (``ssh``) gets each command line as one quoted string, and ``--exit-with-stdin``.

Security (:func:`security_mode`): authentication and the generated ACL are on for every run,
loopback included, unless the scenario says ``[security] enabled = false`` or the launcher was
asked for ``--insecure`` (:data:`INSECURE_WARNING` says what that exposes); TLS is on by default
across hosts and an option on one machine. With authentication every process gets
``--credentials`` (its own user and password) and the routers the password dictionary and the
ACL; with TLS every endpoint is ``tls/...``, clients get the run's CA (and, with mutual TLS, the
client certificate) and routers their certificate. A router the run joins (``--router``) knows
none of that, so joining one needs the run to be insecure.

The recorder writes the recording to a partial file of the run beside it (``--partial``) and
moves it over ``--output`` once it is complete (see :mod:`swarm.runtime.outputs`).
"""

from __future__ import annotations

import shlex
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING

from services.launcher.hosts import HostsConfig
from swarm.core.scenario import Scenario, ScenarioError

if TYPE_CHECKING:  # the files' type only: making them (openssl) is the launcher's business
    from swarm.runtime.security import TlsFiles

#: ``router``: a separate router process every process connects to. ``embedded``: the medium's
#: own session is the router, which saves a hop and a process on every message of a tick.
TRANSPORTS = ("router", "embedded")


def forks_robots(prefix: tuple[str, ...] | list[str]) -> bool:
    """Whether robots behind ``prefix`` can be forked by a spawner: on this machine (no prefix)
    or in a network namespace of it, where pids and files are this machine's. Behind any other
    prefix (``ssh HOST``) they start as fresh interpreters."""
    return not prefix or list(prefix[:3]) == ["ip", "netns", "exec"]


@dataclass(frozen=True)
class ProcessSpec:
    """One process to start: ``swarm <argv>`` behind ``prefix``."""

    name: str
    kind: str  # router | medium | recorder | robot
    argv: tuple[str, ...]
    prefix: tuple[str, ...] = ()  # the shell prefix that runs a command on its host
    forked: bool = False  # forked by its host's spawner instead of started as a fresh interpreter
    remote: bool = False  # the prefix hands the command to a remote shell (HostConfig.runs_remotely)

    def command(self, python: str) -> list[str]:
        """The command line that starts it as a fresh ``python`` interpreter."""
        if not self.remote:
            return [*self.prefix, python, "-m", "swarm.cli", *self.argv]
        # A remote shell (ssh) joins its arguments with spaces for the far side's shell: one
        # quoted string keeps every argument whole. Signals stop at the local client, so the far
        # process also ends when its stdin, a pipe the launcher holds, closes.
        return [*self.prefix, shlex.join([python, "-m", "swarm.cli", "--exit-with-stdin", *self.argv])]

    @property
    def token(self) -> str | None:
        """The liveliness token that says it is up (``robot/r1``, ``service/medium``); a router holds none."""
        if self.kind == "router":
            return None
        return f"{'robot' if self.kind == 'robot' else 'service'}/{self.name}"


@dataclass(frozen=True)
class SecurityMode:
    """Whether a run authenticates its processes, encrypts its links, and asks clients for a
    certificate too."""

    authenticated: bool = False
    tls: bool = False
    mtls: bool = False


#: What a run without authentication exposes; the launcher warns with it.
INSECURE_WARNING = (
    "security is off (--insecure or [security] enabled = false): any process that can reach the "
    "router can join the run without credentials, read all of it (truth included), put 'shutdown' "
    "on its control key, publish as any robot or as the medium, and stall a robot with a forged inbox"
)


def security_mode(scenario: Scenario, multi_host: bool, insecure: bool = False) -> SecurityMode:
    """The scenario's ``[security]``: authentication unless it is off there or ``insecure``;
    TLS as it says, else across hosts only. ``insecure`` turns every part off."""
    if insecure:
        return SecurityMode()
    security = scenario.security
    tls = security.tls if security.tls is not None else multi_host
    return SecurityMode(
        authenticated=security.enabled,
        tls=tls,
        mtls=tls and (security.mtls if security.mtls is not None else tls),
    )


@dataclass(frozen=True)
class RunSecurity:
    """The run's security files and router ids, made before planning, as each process's options."""

    credentials: Mapping[str, Path] = field(default_factory=dict)  # process name -> its credentials file
    dictionary: Path | None = None  # the routers' user:password file
    acl: Path | None = None  # the routers' access-control configuration
    tls: TlsFiles | None = None
    mtls: bool = False
    router_ids: Mapping[str, str] = field(default_factory=dict)  # router name -> Zenoh id (the ACL names them)

    @property
    def scheme(self) -> str:
        return "tls" if self.tls else "tcp"

    def login(self, name: str) -> list[str]:
        """Process ``name``'s credentials option (none in a run without authentication)."""
        return ["--credentials", str(self.credentials[name])] if name in self.credentials else []

    def client(self) -> list[str]:
        """What a session shows the router it joins: the CA to trust, and its certificate for mutual TLS."""
        if self.tls is None:
            return []
        options = ["--tls-ca", str(self.tls.ca)]
        if self.mtls:
            options += ["--tls-client-certificate", str(self.tls.client_certificate),
                        "--tls-client-key", str(self.tls.client_key)]
        return options

    def router(self, name: str | None = None) -> list[str]:
        """What a router enforces and presents (``name``: a router process, which the ACL names by its id)."""
        options = [] if self.dictionary is None else ["--auth-dictionary", str(self.dictionary), "--acl", str(self.acl)]
        if self.tls is not None:
            options += [*self.client(), "--tls-certificate", str(self.tls.certificate), "--tls-key", str(self.tls.key)]
        if name in self.router_ids:
            options += ["--zid", self.router_ids[name]]
        return options


@dataclass(frozen=True)
class LaunchRequest:
    """What the launcher was asked for besides the scenario and the hosts."""

    run_id: str
    record: str = "session.rrd"
    record_partial: str | None = None  # where the recorder writes until the recording is complete
    scenario_args: tuple[str, ...] = ()  # how the medium loads this same scenario (see scenario_args())
    transport: str = "router"
    realtime: float | None = None
    viewer_url: str | None = None
    router: str | None = None  # join the router running at this endpoint instead of starting one
    insecure: bool = False  # no authentication, ACL or TLS, whatever the scenario says


def scenario_args(scenario: str | None, overrides: tuple[str, ...]) -> tuple[str, ...]:
    """The medium's options that load the scenario the launcher loaded."""
    args = [] if scenario is None else ["--scenario", scenario]
    for item in overrides:
        args += ["--set", item]
    return tuple(args)


def router_names(hosts: HostsConfig | None, request: LaunchRequest) -> list[str]:
    """The router processes a run starts: one per host, one, or none (embedded, or joined)."""
    if request.router is not None or request.transport == "embedded":
        return []
    return [f"router-{h.name}" for h in hosts.hosts] if hosts is not None else ["router"]


def check_launch(scenario: Scenario, request: LaunchRequest, hosts: HostsConfig | None = None,
                 hosts_source: str = "<hosts>") -> None:
    """Refuse, before anything starts, a launch its options cannot run: ValueError for options
    that contradict each other, :class:`ScenarioError` for a scenario these options cannot play."""
    if request.transport not in TRANSPORTS:
        raise ValueError(f"transport must be one of {TRANSPORTS}, not {request.transport!r}")
    if hosts is not None and request.transport != "router":
        raise ValueError("a multi-host run links one router per host: use transport 'router'")
    if request.router is not None and (hosts is not None or request.transport != "router"):
        raise ValueError("a run joining a running router is on one host, with transport 'router'")
    if hosts is not None:
        hosts.placement(scenario, hosts_source)
        hosts.check_faults(scenario, hosts_source)
    elif any(f.action in ("cut", "restore") for f in scenario.faults):
        raise ScenarioError(scenario.source, "faults", "cut and restore need a multi-host run (--hosts)")
    if request.router is not None:
        mode = security_mode(scenario, hosts is not None, request.insecure)
        if mode.authenticated or mode.tls:
            raise ScenarioError(scenario.source, "security",
                                "a router the run joins (--router) cannot know the run's credentials or certificates: "
                                "join it with --insecure (or [security] enabled = false), which leaves the run open "
                                "to every process that reaches that router")
        for i, fault in enumerate(scenario.faults):
            if fault.target == "router":
                raise ScenarioError(scenario.source, f"faults[{i}].target",
                                    "the router the run joins (--router) is not the run's to fault")


@dataclass(frozen=True)
class _Place:
    """Where one process runs: its host's shell prefix, and the router it joins there."""

    prefix: tuple[str, ...]
    endpoint: str
    remote: bool = False


@dataclass(frozen=True)
class LaunchPlan:
    """The processes of a run, in the order they start (module docstring)."""

    endpoint: str  # where the launcher joins the run
    listener: str | None  # the process listening there (None: a router the run joins)
    routers: tuple[ProcessSpec, ...]
    members: tuple[ProcessSpec, ...]

    @property
    def processes(self) -> tuple[ProcessSpec, ...]:
        return self.routers + self.members

    @property
    def tokens(self) -> frozenset[str]:
        """The liveliness tokens that say every process of the run is up."""
        return frozenset(s.token for s in self.processes if s.token is not None)


def plan_launch(
    scenario: Scenario,
    request: LaunchRequest,
    security: RunSecurity = RunSecurity(),
    hosts: HostsConfig | None = None,
    port: int | None = None,
) -> LaunchPlan:
    """The processes that run ``scenario`` as ``request`` asks, on ``hosts`` (a hosts file) or
    this machine, where a router of the run listens on loopback ``port``."""
    endpoint = _endpoint(request, security, hosts, port)
    places = _places(scenario, security, hosts, endpoint)
    lease = ("--lease-ms", str(scenario.lease_ms))
    medium = _medium(scenario, request, security, places["medium"], endpoint, lease)
    if request.transport == "embedded":
        routers, listener = (medium,), "medium"
    else:
        routers = _routers(request, security, hosts, endpoint, lease)
        listener = routers[0].name if routers else None

    def member(name: str, kind: str, *args: str) -> ProcessSpec:
        place = places[name]
        argv = (kind, "--run", request.run_id, "--connect", place.endpoint, *lease, *security.login(name),
                *security.client(), *args)
        return ProcessSpec(name, kind, argv, place.prefix, kind == "robot" and forks_robots(place.prefix), place.remote)

    recorder = ["--output", request.record, *(["--partial", request.record_partial] if request.record_partial else []),
                "--dt-s", repr(scenario.dt_s), "--radio-model", scenario.radio.model]
    agents = [r.id for r in scenario.robots if r.role == "agent"]
    if agents:  # named up front: it listens to that robot's inboxes before the first tick
        recorder += ["--rssi-robot", agents[0]]
    if request.viewer_url:
        recorder += ["--connect-viewer", request.viewer_url]
    members = [member("recorder", "recorder", *recorder)]
    if request.transport == "router":
        members.append(medium)
    members += [member(r.id, "robot", "--id", r.id) for r in scenario.robots]
    return LaunchPlan(endpoint, listener, routers, tuple(members))


def _endpoint(request: LaunchRequest, security: RunSecurity, hosts: HostsConfig | None, port: int | None) -> str:
    """Where the launcher joins: the router it was told to join, the first host's, or loopback ``port``."""
    if request.router is not None:
        return request.router
    if hosts is not None:
        return hosts.endpoint(hosts.hosts[0], security.scheme)
    if port is None:
        raise ValueError("a run that starts its own router on this machine needs the port it listens on")
    return f"{security.scheme}/127.0.0.1:{port}"


def _places(scenario: Scenario, security: RunSecurity, hosts: HostsConfig | None, endpoint: str) -> dict[str, _Place]:
    """Where the medium, the recorder and each robot run, by name: on their hosts, or all here."""
    if hosts is not None:
        return {name: _Place(tuple(h.argv_prefix), hosts.endpoint(h, security.scheme), h.runs_remotely)
                for name, h in hosts.placement(scenario).items()}
    here = _Place((), endpoint)
    return {name: here for name in ["medium", "recorder", *(r.id for r in scenario.robots)]}


def _medium(scenario: Scenario, request: LaunchRequest, security: RunSecurity, place: _Place, endpoint: str,
            lease: tuple[str, str]) -> ProcessSpec:
    argv = ["medium", "--run", request.run_id, *lease, *security.login("medium"), *request.scenario_args,
            "--wait-for", "recorder,launcher", "--ack-from", "recorder"]
    if request.transport == "embedded":
        argv += ["--listen", endpoint, *security.router()]
    else:
        argv += ["--connect", place.endpoint, *security.client()]
    if request.realtime:
        argv += ["--realtime", repr(request.realtime)]
    return ProcessSpec("medium", "medium", tuple(argv), place.prefix, remote=place.remote)


def _routers(request: LaunchRequest, security: RunSecurity, hosts: HostsConfig | None, endpoint: str,
             lease: tuple[str, str]) -> tuple[ProcessSpec, ...]:
    """The run's routers: none when it joins one, one on loopback, or one per host linked to the first."""
    if request.router is not None:
        return ()
    if hosts is None:
        return (ProcessSpec("router", "router", ("router", "--listen", endpoint, *lease, *security.router("router"))),)
    routers = []
    for host in hosts.hosts:
        name, here = f"router-{host.name}", hosts.endpoint(host, security.scheme)
        link = [] if here == endpoint else ["--connect", endpoint]
        argv = ("router", "--listen", here, *link, *lease, *security.login(name), *security.router(name))
        routers.append(ProcessSpec(name, "router", argv, tuple(host.argv_prefix), remote=host.runs_remotely))
    return tuple(routers)
