"""The scenario's schema: frozen dataclasses, one per table of a scenario file, and the names
a scenario may not use."""

from __future__ import annotations

import math
import re
from dataclasses import dataclass, field
from typing import Any, Literal

from swarm.core.geometry import Layout, basic_layout, enhanced_layout

BEACON_ROLE_NAMES = ("beacon-A", "beacon-B", "beacon-C")
ROBOT_ID = re.compile(r"[A-Za-z0-9_-]{1,64}")  # use fullmatch: "$" would accept a trailing newline
BUILTIN_LAYOUTS = {"enhanced": enhanced_layout, "basic": basic_layout}
DEFAULT_SCENARIO = "demo"
#: The program each role runs unless the scenario names another.
BUILTIN_PROGRAMS = {"agent": "swarm.core.programs.agent:AgentProgram", "beacon": "swarm.core.programs.beacon:BeaconProgram"}


class ScenarioError(ValueError):
    """A scenario is malformed; the message names the file and the key path."""

    def __init__(self, source: str, path: str, problem: str) -> None:
        self.source, self.path, self.problem = source, path, problem
        super().__init__(f"{source}: {path or '<top>'}: {problem}")


@dataclass(frozen=True)
class RadioConfig:
    """The radio medium's knobs.

    ``model``: ``"webots"`` (``S = power / d^2``, a packet reads ``S (1 + sigma n)``) or
    ``"log-distance"`` (``RSSI = p0_dbm - 10 exponent log10(d / d0_m) + sigma_db n``, dBm).
    ``adjacent_leak``: fraction of power heard one channel away (0..1). ``max_range_m``: no
    reception beyond this centre distance. ``loss_probability``: independent packet loss per
    receiving robot (0..1). ``sir_threshold_db``: packets below this signal-to-interference
    ratio are lost (unset: never).
    """

    model: Literal["webots", "log-distance"] = "webots"
    power: float = 1.0
    sigma: float = 0.1
    p0_dbm: float = -40.0
    d0_m: float = 1.0
    exponent: float = 2.0
    sigma_db: float = 4.0
    adjacent_leak: float = 0.0
    max_range_m: float = math.inf
    loss_probability: float = 0.0
    sir_threshold_db: float | None = None


@dataclass(frozen=True)
class BeaconsConfig:
    """Beacons transmit ``packet_rate_hz`` packets per second on their channel (slot-aligned).

    With ``survey``, the beacons first measure each other (``survey_packets`` packets averaged
    per other beacon, at their centre receivers), share those ranges in their packets, fix the
    triangle's geometry and from then on announce their global coordinates in every packet: the
    information the ``surveyed`` localizer needs.

    ``coordinates`` (``{A = [x, y, z], B = ..., C = ...}``, metres) are the beacons' global
    coordinates as a surveyor measured them before the run: the beacons announce them from the
    first packet on, with no survey of their own (the ``surveyed`` setting with exact anchors).
    They are given in the beacons' own frame (A at the origin, B on +x, C on the +y side); the
    scenario checks that.

    ``tx_power`` is the beacons' transmit power relative to ``radio.power`` (linear). Robots
    know it, as any RSSI ranging needs its reference power, and invert their readings with it
    (``signal_model(radio, tx_power)``); data messages have their own (``messages.tx_power``).
    """

    packet_rate_hz: float = 1000.0
    tx_power: float = 1.0
    survey: bool = False
    survey_packets: int = 2000
    coordinates: dict[str, tuple[float, float, float]] = field(default_factory=dict)

    @property
    def announce_coordinates(self) -> bool:
        """Whether the beacons' packets carry their coordinates (given, or once surveyed)."""
        return self.survey or bool(self.coordinates)


@dataclass(frozen=True)
class MotionConfig:
    """How an agent moves between fixes.

    ``random``: turn toward a random target in ``arena`` (``[xmin, ymin, xmax, ymax]``, global
    frame, chosen from its own fix) and drive toward it, at most ``max_step_m`` (so that a bad fix
    cannot send the robot far away). ``line``: drive ``step_m`` straight ahead after every
    ``fixes_per_stop`` fixes. ``static``: never move.

    ``speed_mps`` and ``turn_rate_rps`` are the motors' limits, for every program. Odometry: a
    tick's measured ``(distance d, turn dh)`` is ``(d (1 + s n1), dh (1 + s n2) + c |d| n3)``
    with ``s = odometry_sigma`` (relative) and ``c = odometry_drift_rad_per_m`` (a heading drift
    that grows with the distance driven), ``n`` standard normal from the run's ``odometry`` stream.
    """

    mode: Literal["random", "line", "static"] = "random"
    speed_mps: float = 1.0
    turn_rate_rps: float = 3.0
    arena: tuple[float, float, float, float] = (-1.0, -2.0, 5.0, 5.0)
    step_m: float = 0.5
    fixes_per_stop: int = 1
    odometry_sigma: float = 0.01
    odometry_drift_rad_per_m: float = 0.0
    max_step_m: float = 2.0


@dataclass(frozen=True)
class AgentConfig:
    """The agents' defaults.

    ``program`` is the robot program every agent runs unless its ``[[robots]]`` entry names its
    own: ``"package.module:Class"`` or ``"path/to/file.py:Class"`` (relative to the scenario
    file); unset, the paper's protocol (:class:`swarm.core.programs.AgentProgram`). ``params`` is
    passed to its constructor as keyword arguments.

    The paper's protocol: per fix, tune to each beacon's channel and average
    ``packets_per_source`` packets, then localize with ``localizer`` and move; ``fixes`` times.
    ``localizer`` is a built-in (``paper``, ``ml``, ``surveyed``), the name of an installed
    ``rssi_swarm.localizers`` entry point, or ``"package.module:function"``
    (:mod:`swarm.core.plugins`).
    """

    packets_per_source: int = 100
    fixes: int = 10
    localizer: str = "paper"
    planar: bool = True
    motion: MotionConfig = field(default_factory=MotionConfig)
    program: str | None = None
    params: dict[str, Any] = field(default_factory=dict)


@dataclass(frozen=True)
class SecurityConfig:
    """``enabled``: every process authenticates with its own random password and the router
    enforces an access-control list generated from the scenario (:mod:`swarm.runtime.security`): a robot
    may publish only as itself and can never publish truth. ``tls``: every link is TLS, with a
    certificate authority made for the run; ``mtls``: clients must present a certificate of the
    run's CA too (unset: as ``tls``). ``enabled`` is on unless set false (or ``swarm launch
    --insecure``); ``tls`` and ``mtls``, unset, are on for a multi-host run (``--hosts``) only."""

    enabled: bool = True
    tls: bool | None = None
    mtls: bool | None = None


@dataclass(frozen=True)
class ChatterConfig:
    """Cross-talk: each agent of the built-in program sends ``rate_hz`` data messages per second
    (empty ones, at ``messages.tx_power``) on a random channel of ``channels`` (empty: all) in a
    random slot, as robots talking to each other would."""

    enabled: bool = False
    rate_hz: float = 50.0
    channels: tuple[int, ...] = ()


@dataclass(frozen=True)
class MessagesConfig:
    """Data messages between robots (:meth:`swarm.core.messages.Burst.message`): one packet each,
    with at most ``max_bytes`` bytes of payload, sent at ``tx_power`` relative to ``radio.power``
    (linear) and delivered like every other packet (range, loss, SIR, per-receiver readings)."""

    max_bytes: int = 64
    tx_power: float = 1.0


@dataclass(frozen=True)
class LayoutConfig:
    """A custom receiver layout: names and robot-frame positions in metres."""

    names: tuple[str, ...]
    positions: tuple[tuple[float, float, float], ...]


@dataclass(frozen=True)
class RobotConfig:
    """One robot: ``role`` is ``beacon-A``, ``beacon-B``, ``beacon-C`` or ``agent``;
    ``position`` in metres and ``heading_deg`` in the world frame (ground truth, given only to
    the medium); ``layout`` names a built-in (``enhanced``, ``basic``) or ``[layouts.NAME]``.
    ``program`` and ``params``: the robot program it runs and its constructor's keyword arguments
    (unset: ``[agent] program`` for an agent, the built-in beacon for a beacon; see
    :class:`AgentConfig`)."""

    id: str
    role: Literal["beacon-A", "beacon-B", "beacon-C", "agent"]
    position: tuple[float, float, float]
    heading_deg: float = 0.0
    layout: str = "enhanced"
    radius: float = 0.2
    channel: int | None = None
    program: str | None = None
    params: dict[str, Any] = field(default_factory=dict)


@dataclass(frozen=True)
class FaultConfig:
    """A scheduled fault: at sim tick ``tick``, ``action`` (``kill``: SIGKILL, ``pause``:
    SIGSTOP, ``resume``: SIGCONT) hits ``target``, a robot id or ``medium``, ``recorder``,
    ``router``; ``restart`` kills the router and starts it again at once (survived when
    ``reconnect_grace_ms`` covers it; no other process keeps its state across a restart); ``cut`` and ``restore`` run the commands a multi-host run's hosts file gives for
    the host named ``target`` (its ``cut`` / ``restore``). The batch simulator plays robot kills
    and pauses only: the robot leaves the world at that tick (a paused one is only noticed after
    its lease in a real run, and one that resumes is not let back in)."""

    tick: int
    action: Literal["kill", "pause", "resume", "restart", "cut", "restore"]
    target: str


SERVICE_NAMES = ("medium", "recorder", "router")

#: Names the run's own processes go by, which no robot may take: they key the launcher's
#: processes (``Launcher.children``: ``router``, ``router-<host>`` in a multi-host run,
#: ``medium``, ``recorder``; ``spawner-<n>`` in crash reports and log files, in
#: swarm/launcher.py) and their credentials and ACL subjects (``swarm.runtime.security.SERVICES``:
#: ``medium``, ``recorder``, ``launcher``, and the routers' names). A robot called ``medium``
#: would replace the medium's entry, and with security on be given the medium's password.
RESERVED_NAMES = frozenset({*SERVICE_NAMES, "launcher"})
RESERVED_PREFIXES = ("router-", "spawner-")


def reserved_name(name: str) -> bool:
    """Whether ``name`` is (or could be) the name of one of the run's own processes."""
    return name in RESERVED_NAMES or name.startswith(RESERVED_PREFIXES)


@dataclass(frozen=True)
class Scenario:
    """A whole scenario; build it with :func:`load_scenario` or :func:`parse_scenario`.

    ``step_timeout_ms``: a robot program whose ``step`` runs longer than this (wall clock) is
    taken for hung; its process logs where it hangs and leaves the swarm, like a frozen robot.
    """

    robots: tuple[RobotConfig, ...]
    name: str = "scenario"
    seed: int = 0
    dt_s: float = 0.01
    max_ticks: int = 200_000
    slots_per_tick: int = 10
    channels: tuple[int, ...] = (1, 2, 3)
    radio: RadioConfig = field(default_factory=RadioConfig)
    beacons: BeaconsConfig = field(default_factory=BeaconsConfig)
    agent: AgentConfig = field(default_factory=AgentConfig)
    chatter: ChatterConfig = field(default_factory=ChatterConfig)
    messages: MessagesConfig = field(default_factory=MessagesConfig)
    layouts: dict[str, LayoutConfig] = field(default_factory=dict)
    faults: tuple[FaultConfig, ...] = ()
    lease_ms: int = 3000
    reconnect_grace_ms: int = 0
    step_timeout_ms: int = 10_000
    security: SecurityConfig = field(default_factory=SecurityConfig)
    source: str = field(default="<memory>", compare=False)

    def robot(self, robot_id: str) -> RobotConfig:
        """The robot called ``robot_id``."""
        for robot in self.robots:
            if robot.id == robot_id:
                return robot
        raise KeyError(robot_id)

    def program_of(self, robot: RobotConfig) -> tuple[str, dict[str, Any]]:
        """The program ``robot`` runs and its constructor's keyword arguments: its own, else
        ``[agent] program`` for an agent (with ``[agent] params`` under its own), else the
        built-in of its role."""
        if robot.program is not None:
            return robot.program, dict(robot.params)
        if robot.role == "agent":
            ref = self.agent.program or BUILTIN_PROGRAMS["agent"]
            return ref, {**self.agent.params, **robot.params}
        return BUILTIN_PROGRAMS["beacon"], dict(robot.params)

    def layout_of(self, robot: RobotConfig) -> Layout:
        """The receiver layout of ``robot``."""
        if robot.layout in BUILTIN_LAYOUTS:
            return BUILTIN_LAYOUTS[robot.layout](robot.radius)
        custom = self.layouts[robot.layout]
        return Layout(custom.names, custom.positions)

    @property
    def beacon_channels(self) -> dict[str, int]:
        """Channel of each beacon role, ``{"A": 1, ...}``."""
        return {r.role[-1]: r.channel for r in self.robots if r.role in BEACON_ROLE_NAMES}
