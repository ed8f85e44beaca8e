"""Scenario files: TOML loaded into frozen dataclasses and validated.

Every problem names the file and the key path (``demo.toml: radio.sigma: must be >= 0, got
-0.1``) and raises :class:`ScenarioError`. A scenario holds:

``seed``, ``dt_s`` (tick length), ``max_ticks``, ``channels`` (the radio channels in use);
``[radio]`` the signal model and its noise knobs, documented on :class:`RadioConfig`;
``[beacons]`` the beacon packet rate; ``[agent]`` the localization protocol, its ``[agent.motion]``
and the localizer; ``[chatter]`` the cross-talk traffic; ``[layouts.NAME]`` custom receiver
layouts; ``[[robots]]`` each robot's id, role, initial pose, layout and (beacons) channel.

Overrides use dotted key paths, as on the command line (``--set radio.sigma=0.2``); a robot is
addressed by its id or its index: ``robots.r1.position=[1, 2, 0]``. Values are parsed as TOML,
falling back to a bare string.
"""

from __future__ import annotations

import copy
import math
import re
import tomllib
import types
import typing
import warnings
from dataclasses import MISSING, dataclass, field, fields, is_dataclass
from pathlib import Path
from typing import Any, Literal

from swarm.core.geometry import Layout, basic_layout, enhanced_layout

BEACON_ROLE_NAMES = ("beacon-A", "beacon-B", "beacon-C")
ROBOT_ID = re.compile(r"[A-Za-z0-9_-]{1,64}")  # use fullmatch: "$" would accept a trailing newline
BUILTIN_LAYOUTS = {"enhanced": enhanced_layout, "basic": basic_layout}
DEFAULT_SCENARIO = "demo"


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

    ``tx_power`` is the beacons' transmit power relative to ``radio.power`` (linear). Robots
    know it, as any RSSI ranging needs its reference power, and invert their readings with it
    (``signal_model(radio, tx_power)``); the chatter's own ``tx_power`` only adds interference.
    """

    packet_rate_hz: float = 1000.0
    tx_power: float = 1.0
    survey: bool = False
    survey_packets: int = 2000


@dataclass(frozen=True)
class MotionConfig:
    """How an agent moves between fixes.

    ``random``: turn toward a random target in ``arena`` (``[xmin, ymin, xmax, ymax]``, global
    frame, chosen from its own fix) and drive toward it, at most ``max_step_m`` (so that a bad fix
    cannot send the robot far away). ``line``: drive ``step_m`` straight ahead after every
    ``fixes_per_stop`` fixes. ``static``: never move.
    """

    mode: Literal["random", "line", "static"] = "random"
    speed_mps: float = 1.0
    turn_rate_rps: float = 3.0
    arena: tuple[float, float, float, float] = (-1.0, -2.0, 5.0, 5.0)
    step_m: float = 0.5
    fixes_per_stop: int = 1
    odometry_sigma: float = 0.01
    max_step_m: float = 2.0


@dataclass(frozen=True)
class AgentConfig:
    """The paper's protocol: per fix, tune to each beacon's channel and average
    ``packets_per_source`` packets, then localize with ``localizer`` and move; ``fixes`` times."""

    packets_per_source: int = 100
    fixes: int = 10
    localizer: Literal["paper", "surveyed", "ml"] = "paper"
    planar: bool = True
    motion: MotionConfig = field(default_factory=MotionConfig)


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
    """Cross-talk: each agent sends ``rate_hz`` packets per second on a random channel of
    ``channels`` (empty: all) in a random slot, as robots talking to each other would."""

    enabled: bool = False
    rate_hz: float = 50.0
    tx_power: float = 1.0
    channels: tuple[int, ...] = ()


@dataclass(frozen=True)
class LayoutConfig:
    """A custom receiver layout: names and robot-frame positions in metres."""

    names: tuple[str, ...]
    positions: tuple[tuple[float, float, float], ...]


@dataclass(frozen=True)
class RobotConfig:
    """One robot: ``role`` is ``beacon-A``, ``beacon-B``, ``beacon-C`` or ``agent``;
    ``position`` in metres and ``heading_deg`` in the world frame (ground truth, given only to
    the medium); ``layout`` names a built-in (``enhanced``, ``basic``) or ``[layouts.NAME]``."""

    id: str
    role: Literal["beacon-A", "beacon-B", "beacon-C", "agent"]
    position: tuple[float, float, float]
    heading_deg: float = 0.0
    layout: str = "enhanced"
    radius: float = 0.2
    channel: int | None = None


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
    """A whole scenario; build it with :func:`load_scenario` or :func:`parse_scenario`."""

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
    layouts: dict[str, LayoutConfig] = field(default_factory=dict)
    faults: tuple[FaultConfig, ...] = ()
    lease_ms: int = 3000
    reconnect_grace_ms: int = 0
    security: SecurityConfig = field(default_factory=SecurityConfig)
    source: str = field(default="<memory>", compare=False)

    def robot(self, robot_id: str) -> RobotConfig:
        """The robot called ``robot_id``."""
        for robot in self.robots:
            if robot.id == robot_id:
                return robot
        raise KeyError(robot_id)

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


# --- generic conversion of plain data into the dataclasses above, naming the key path ---------


def _type_name(tp: Any) -> str:
    origin = typing.get_origin(tp)
    if origin is Literal:
        return " or ".join(repr(a) for a in typing.get_args(tp))
    if origin in (types.UnionType, typing.Union):
        return " or ".join(_type_name(a) for a in typing.get_args(tp))
    if origin is tuple:
        return "an array"
    if origin is dict or is_dataclass(tp):
        return "a table"
    return {int: "an integer", float: "a number", str: "a string", bool: "a boolean", type(None): "unset"}.get(
        tp, str(tp)
    )


def convert(tp: Any, value: Any, path: str, source: str) -> Any:
    """Convert plain data (TOML or msgpack) to type ``tp``, raising ScenarioError at ``path``."""

    def fail(problem: str) -> typing.NoReturn:
        raise ScenarioError(source, path, problem)

    origin = typing.get_origin(tp)
    if is_dataclass(tp):
        if not isinstance(value, dict):
            fail(f"expected a table, got {type(value).__name__}")
        hints = typing.get_type_hints(tp)
        known = {f.name for f in fields(tp) if f.init and f.name != "source"}
        unknown = sorted(set(value) - known, key=str)  # keys need not be strings (msgpack)
        if unknown:
            fail(f"unknown key {unknown[0]!r} (known: {', '.join(sorted(known))})")
        kwargs = {}
        for f in fields(tp):
            if f.name not in known:
                continue
            sub = f"{path}.{f.name}" if path else f.name
            if f.name in value:
                kwargs[f.name] = convert(hints[f.name], value[f.name], sub, source)
            elif f.default is MISSING and f.default_factory is MISSING:
                raise ScenarioError(source, sub, "missing required key")
        return tp(**kwargs)
    if origin is Literal:
        if value not in typing.get_args(tp):
            fail(f"expected {_type_name(tp)}, got {value!r}")
        return value
    if origin in (types.UnionType, typing.Union):
        args = typing.get_args(tp)
        if value is None and type(None) in args:
            return None
        (inner,) = [a for a in args if a is not type(None)]
        return convert(inner, value, path, source)
    if origin is tuple:
        if not isinstance(value, (list, tuple)):
            fail(f"expected {_type_name(tp)}, got {type(value).__name__}")
        args = typing.get_args(tp)
        if len(args) == 2 and args[1] is Ellipsis:
            return tuple(convert(args[0], v, f"{path}[{i}]", source) for i, v in enumerate(value))
        if len(value) != len(args):
            fail(f"expected {len(args)} values, got {len(value)}")
        return tuple(convert(a, v, f"{path}[{i}]", source) for i, (a, v) in enumerate(zip(args, value)))
    if origin is dict:
        if not isinstance(value, dict):
            fail(f"expected a table, got {type(value).__name__}")
        _, vt = typing.get_args(tp)
        return {str(k): convert(vt, v, f"{path}.{k}", source) for k, v in value.items()}
    if tp is bool:
        if not isinstance(value, bool):
            fail(f"expected a boolean, got {value!r}")
        return value
    if tp is int:
        if isinstance(value, bool) or not isinstance(value, int):
            fail(f"expected an integer, got {value!r}")
        return value
    if tp is float:
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            fail(f"expected a number, got {value!r}")
        try:
            number = float(value)
        except OverflowError:
            fail(f"number out of range: {value!r}")
        if math.isnan(number):
            fail("expected a number, got nan")
        return number
    if tp is str:
        if not isinstance(value, str):
            fail(f"expected a string, got {value!r}")
        return value
    raise TypeError(f"unsupported type {tp!r}")


# --- semantic checks -------------------------------------------------------------------------


def _check(scenario: Scenario) -> None:
    src = scenario.source

    def require(ok: bool, path: str, problem: str) -> None:
        if not ok:
            raise ScenarioError(src, path, problem)

    def at_least(path: str, value: float, low: float, strict: bool = False, finite: bool = True) -> None:
        ok = value > low if strict else value >= low
        require(ok, path, f"must be {'>' if strict else '>='} {low:g}, got {value!r}")
        if finite and isinstance(value, float):
            require(math.isfinite(value), path, f"must be finite, got {value!r}")

    def below(path: str, value: int, high: int) -> None:
        require(value < high, path, f"must be < {high}, got {value!r}")

    def fraction(path: str, value: float, upper_open: bool = False) -> None:
        ok = 0.0 <= value < 1.0 if upper_open else 0.0 <= value <= 1.0
        require(ok, path, f"must be in [0, 1{')' if upper_open else ']'}, got {value!r}")

    at_least("seed", scenario.seed, 0)
    require(scenario.seed < 2**63, "seed", "must be < 2**63")
    at_least("dt_s", scenario.dt_s, 0.0, strict=True)
    at_least("max_ticks", scenario.max_ticks, 1)
    at_least("slots_per_tick", scenario.slots_per_tick, 1)
    below("slots_per_tick", scenario.slots_per_tick, 2**31)
    require(len(scenario.channels) > 0, "channels", "must name at least one channel")
    require(len(set(scenario.channels)) == len(scenario.channels), "channels", "channels repeat")
    for i, ch in enumerate(scenario.channels):
        at_least(f"channels[{i}]", ch, 0)
        below(f"channels[{i}]", ch, 2**31)

    radio = scenario.radio
    for name in ("power", "d0_m", "exponent", "max_range_m"):
        at_least(f"radio.{name}", getattr(radio, name), 0.0, strict=True, finite=name != "max_range_m")
    at_least("radio.sigma", radio.sigma, 0.0)
    at_least("radio.sigma_db", radio.sigma_db, 0.0)
    require(math.isfinite(radio.p0_dbm), "radio.p0_dbm", "must be finite")
    fraction("radio.adjacent_leak", radio.adjacent_leak)
    fraction("radio.loss_probability", radio.loss_probability, upper_open=True)

    at_least("beacons.packet_rate_hz", scenario.beacons.packet_rate_hz, 0.0, strict=True)
    require(
        scenario.beacons.packet_rate_hz * scenario.dt_s <= scenario.slots_per_tick,
        "beacons.packet_rate_hz",
        f"{scenario.beacons.packet_rate_hz:g} Hz needs more than slots_per_tick = {scenario.slots_per_tick} per tick",
    )
    at_least("beacons.tx_power", scenario.beacons.tx_power, 0.0, strict=True)
    at_least("beacons.survey_packets", scenario.beacons.survey_packets, 1)

    agent = scenario.agent
    at_least("agent.packets_per_source", agent.packets_per_source, 1)
    at_least("agent.fixes", agent.fixes, 1)
    motion = agent.motion
    at_least("agent.motion.speed_mps", motion.speed_mps, 0.0, strict=True)
    at_least("agent.motion.turn_rate_rps", motion.turn_rate_rps, 0.0, strict=True)
    at_least("agent.motion.step_m", motion.step_m, 0.0)
    at_least("agent.motion.fixes_per_stop", motion.fixes_per_stop, 1)
    at_least("agent.motion.odometry_sigma", motion.odometry_sigma, 0.0)
    at_least("agent.motion.max_step_m", motion.max_step_m, 0.0, strict=True)
    require(
        agent.localizer != "surveyed" or scenario.beacons.survey,
        "agent.localizer",
        "'surveyed' needs the beacons' coordinates: set beacons.survey = true",
    )
    xmin, ymin, xmax, ymax = motion.arena
    require(all(math.isfinite(v) for v in motion.arena), "agent.motion.arena", "must be finite")
    require(xmin < xmax and ymin < ymax, "agent.motion.arena", "must be [xmin, ymin, xmax, ymax] with min < max")

    at_least("chatter.rate_hz", scenario.chatter.rate_hz, 0.0)
    require(
        scenario.chatter.rate_hz * scenario.dt_s <= 1.0,
        "chatter.rate_hz",
        "at most one chatter packet per tick (rate_hz * dt_s <= 1)",
    )
    at_least("chatter.tx_power", scenario.chatter.tx_power, 0.0)
    for i, ch in enumerate(scenario.chatter.channels):
        require(ch in scenario.channels, f"chatter.channels[{i}]", f"channel {ch} is not in channels")

    # The strongest total a reading can hold: every robot sending in one slot at the strongest
    # transmit power, each at the radio's distance floor. Beyond a float's range the medium's
    # slot sums would turn inf (and a zero coupling times inf into NaN).
    require(
        math.isfinite(_peak_power(scenario)),
        "radio",
        "the received power at 1 mm from the strongest transmitter overflows a float: lower"
        + (" radio.power" if radio.model == "webots" else " radio.p0_dbm or radio.exponent, or raise radio.d0_m"),
    )

    for name, custom in scenario.layouts.items():
        path = f"layouts.{name}"
        require(name not in BUILTIN_LAYOUTS, path, f"{name!r} is a built-in layout name")
        require(len(custom.names) == len(custom.positions), path, "names and positions differ in length")
        try:
            Layout(custom.names, custom.positions)
        except ValueError as exc:
            raise ScenarioError(src, path, str(exc)) from None

    seen_ids: dict[str, int] = {}
    beacon_of_role: dict[str, int] = {}
    channel_owner: dict[int, str] = {}
    for i, robot in enumerate(scenario.robots):
        path = f"robots[{i}]"
        require(bool(ROBOT_ID.fullmatch(robot.id)), f"{path}.id", f"{robot.id!r} is not [A-Za-z0-9_-]{{1,64}}")
        require(robot.id not in seen_ids, f"{path}.id", f"duplicate robot id {robot.id!r} (also robots[{seen_ids.get(robot.id)}])")
        require(
            not reserved_name(robot.id),
            f"{path}.id",
            f"{robot.id!r} is the name of a process of the run (reserved: {', '.join(sorted(RESERVED_NAMES))},"
            f" {', '.join(p + '*' for p in RESERVED_PREFIXES)})",
        )
        seen_ids[robot.id] = i
        at_least(f"{path}.radius", robot.radius, 0.0, strict=True)
        require(all(math.isfinite(v) for v in robot.position), f"{path}.position", "must be finite")
        require(math.isfinite(robot.heading_deg), f"{path}.heading_deg", "must be finite")
        require(
            robot.layout in BUILTIN_LAYOUTS or robot.layout in scenario.layouts,
            f"{path}.layout",
            f"unknown layout {robot.layout!r} (built-in: {', '.join(BUILTIN_LAYOUTS)}; custom: {', '.join(scenario.layouts) or 'none'})",
        )
        if robot.role in BEACON_ROLE_NAMES:
            role = robot.role[-1]
            require(role not in beacon_of_role, f"{path}.role", f"second {robot.role} (first is robots[{beacon_of_role.get(role)}])")
            beacon_of_role[role] = i
            require(robot.channel is not None, f"{path}.channel", "a beacon needs a channel")
            require(robot.channel in scenario.channels, f"{path}.channel", f"channel {robot.channel} is not in channels {list(scenario.channels)}")
            require(
                robot.channel not in channel_owner,
                f"{path}.channel",
                f"channel {robot.channel} is already beacon {channel_owner.get(robot.channel)}'s",
            )
            channel_owner[robot.channel] = robot.id
        else:
            require(robot.channel is None, f"{path}.channel", "only beacons have a channel of their own")
    for role in ("A", "B", "C"):
        require(role in beacon_of_role, "robots", f"no robot has role beacon-{role}")
    at_least("lease_ms", scenario.lease_ms, 100)
    at_least("reconnect_grace_ms", scenario.reconnect_grace_ms, 0)
    for i, fault in enumerate(scenario.faults):
        at_least(f"faults[{i}].tick", fault.tick, 0)
        require(
            fault.action in ("cut", "restore") or fault.target in seen_ids or fault.target in SERVICE_NAMES,
            f"faults[{i}].target",
            f"{fault.target!r} is neither a robot of the scenario nor one of {', '.join(SERVICE_NAMES)}",
        )
        # State lives on in the router only: a restarted robot would begin its fixes again (the
        # scoring would drop them as repeats), a medium its ticks, a recorder its file.
        require(
            fault.action != "restart" or fault.target == "router",
            f"faults[{i}].target",
            f"only the router can be restarted, not {fault.target!r} (kill, pause or resume it instead)",
        )
    require(any(r.role == "agent" for r in scenario.robots), "robots", "no robot has role agent")

    # The beacons must fix a frame: not coincident, not collinear.
    from swarm.core.geometry import DegenerateFrameError, beacon_frame

    a, b, c = (scenario.robots[beacon_of_role[r]].position for r in "ABC")
    try:
        frame = beacon_frame(a, b, c)
    except DegenerateFrameError as exc:
        raise ScenarioError(src, "robots", f"beacons A, B, C are {exc.args[0].split()[0]}: they fix no frame") from None
    # The frame puts C on +y of A -> B; with A, B, C clockwise seen from above its z axis points
    # down, a mirror image of every robot's frame (x forward, y left, z up), in which turns and
    # headings change sign and the receivers' layout cannot be placed. Ranges alone cannot tell a
    # triangle from its mirror image, so the naming carries it.
    require(
        frame.rotation[2, 2] > 0.0,
        "robots",
        "beacons A, B, C run clockwise seen from above (or stand in a vertical plane): name them "
        "counter-clockwise, so that C is on the left of A -> B",
    )


# --- loading, overrides ----------------------------------------------------------------------


def parse_value(text: str) -> Any:
    """Parse an override value as TOML (``0.2``, ``[1, 2]``, ``"x"``, ``true``), else a string."""
    try:
        return tomllib.loads(f"v = {text}")["v"]
    except tomllib.TOMLDecodeError:
        return text


def apply_overrides(data: dict, overrides: typing.Iterable[str], source: str = "<overrides>") -> dict:
    """Return a copy of ``data`` with ``key.path=value`` overrides applied."""
    data = copy.deepcopy(data)
    for item in overrides:
        key, sep, text = item.partition("=")
        if not sep or not key.strip():
            raise ScenarioError(source, item, "an override is key.path=value")
        parts = key.strip().split(".")
        node: Any = data
        for depth, part in enumerate(parts):
            last = depth == len(parts) - 1
            where = ".".join(parts[: depth + 1])
            if isinstance(node, list):
                index = next((i for i, r in enumerate(node) if isinstance(r, dict) and r.get("id") == part), None)
                if index is None and part.isdigit() and int(part) < len(node):
                    index = int(part)
                if index is None:
                    raise ScenarioError(source, where, f"no robot with id or index {part!r}")
                if last:
                    node[index] = parse_value(text)
                else:
                    node = node[index]
            elif isinstance(node, dict):
                if last:
                    node[part] = parse_value(text)
                else:
                    node = node.setdefault(part, {})
            else:
                raise ScenarioError(source, where, "is not a table")
    return data


def parse_scenario(data: dict, source: str = "<memory>", overrides: typing.Iterable[str] = ()) -> Scenario:
    """Validate plain data (as from TOML) into a :class:`Scenario`."""
    data = apply_overrides(data, overrides, source)
    scenario = convert(Scenario, data, "", source)
    scenario = _replace_source(scenario, source)
    _check(scenario)
    return scenario


def _replace_source(scenario: Scenario, source: str) -> Scenario:
    object.__setattr__(scenario, "source", source)
    return scenario


def scenario_text(name: str = DEFAULT_SCENARIO) -> str:
    """The text of a scenario shipped with the package (``demo``, ``paper-noise``, ...)."""
    from importlib import resources  # here, not at the top: it pulls in tempfile, shutil, bz2, lzma

    return resources.files("swarm.core.scenario.shipped").joinpath(f"{name}.toml").read_text()


def load_scenario(path: str | Path | None = None, overrides: typing.Iterable[str] = ()) -> Scenario:
    """Load and validate a scenario file; ``None`` loads the embedded default (the demo).

    A bare name of a shipped scenario (``"paper-swarm"``) also works when no such file exists.
    """
    if path is None:
        source, text = f"<embedded {DEFAULT_SCENARIO}.toml>", scenario_text()
    else:
        p = Path(path)
        if not p.exists() and re.fullmatch(r"[a-z0-9-]+", str(path)):
            try:
                source, text = f"<embedded {path}.toml>", scenario_text(str(path))
            except FileNotFoundError:
                raise ScenarioError(str(path), "", "no such file or shipped scenario") from None
        else:
            source = str(p)
            try:
                text = p.read_text()
            except OSError as exc:
                raise ScenarioError(source, "", f"cannot read: {exc.strerror}") from None
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise ScenarioError(source, "", f"not valid TOML: {exc}") from None
    return parse_scenario(data, source, overrides)


def _peak_power(scenario: Scenario) -> float:
    """Received power (the model's unit) of all the scenario's robots sending in one slot at
    the strongest transmit power, each at the distance floor ``MIN_DISTANCE_M``; inf when that
    overflows."""
    from swarm.core.radio import MIN_DISTANCE_M

    strongest = max(scenario.beacons.tx_power, scenario.chatter.tx_power)
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", RuntimeWarning)  # numpy overflow: inf is the answer
            return float(signal_model(scenario.radio).mean_power(MIN_DISTANCE_M)) * strongest * len(scenario.robots)
    except OverflowError:  # Python's float power raises instead
        return math.inf


def signal_model(radio: RadioConfig, tx_power: float = 1.0) -> "RadioModel":
    """The core radio model a :class:`RadioConfig` describes, for an emitter sending at
    ``tx_power`` times the radio's power (linear): Webots ``P = power * tx_power``,
    log-distance ``p0_dbm + 10 log10(tx_power)`` (the medium scales every packet's power by
    its sender's factor; a robot reading beacons inverts with the beacons' one)."""
    from swarm.core.radio import LogDistanceModel, WebotsModel

    if radio.model == "webots":
        return WebotsModel(power=radio.power * tx_power, sigma=radio.sigma)
    p0_dbm = radio.p0_dbm + 10.0 * math.log10(tx_power)
    return LogDistanceModel(p0_dbm=p0_dbm, d0_m=radio.d0_m, exponent=radio.exponent, sigma_db=radio.sigma_db)


def channel_rules(radio: RadioConfig) -> "Channels":
    """Coupling and loss rules of a :class:`RadioConfig`."""
    from swarm.core.radio import Channels

    return Channels(
        adjacent_leak=radio.adjacent_leak,
        max_range_m=radio.max_range_m,
        loss_probability=radio.loss_probability,
        sir_threshold_db=radio.sir_threshold_db,
    )


if typing.TYPE_CHECKING:
    from swarm.core.radio import Channels, RadioModel
