"""The checks a converted scenario must pass, one validator per section of the file.

Every problem raises :class:`ScenarioError` naming the file, the key path and what is wrong;
the sections are checked in the order of the file (top-level keys, radio, beacons, agent,
chatter, messages, the radio's peak power, layouts, robots, leases, faults, the beacons' frame,
and last the robots' programs, whose modules are imported), so a scenario with several problems
names the first.
"""

from __future__ import annotations

import math

from swarm.core.geometry import DegenerateFrameError, Layout, beacon_frame
from swarm.core.plugins import PluginError, load_localizer, load_program, needs_beacon_coordinates
from swarm.core.scenario.schema import (
    BEACON_ROLE_NAMES,
    BUILTIN_LAYOUTS,
    RESERVED_NAMES,
    RESERVED_PREFIXES,
    ROBOT_ID,
    SERVICE_NAMES,
    RobotConfig,
    Scenario,
    ScenarioError,
    reserved_name,
)
from swarm.core.scenario.signals import peak_power


class _Checks:
    """The checks' vocabulary for one scenario's ``source``: each raises at ``path``."""

    def __init__(self, source: str) -> None:
        self.source = source

    def require(self, ok: bool, path: str, problem: str) -> None:
        if not ok:
            raise ScenarioError(self.source, path, problem)

    def at_least(self, path: str, value: float, low: float, strict: bool = False, finite: bool = True) -> None:
        ok = value > low if strict else value >= low
        self.require(ok, path, f"must be {'>' if strict else '>='} {low:g}, got {value!r}")
        if finite and isinstance(value, float):
            self.require(math.isfinite(value), path, f"must be finite, got {value!r}")

    def below(self, path: str, value: int, high: int) -> None:
        self.require(value < high, path, f"must be < {high}, got {value!r}")

    def fraction(self, path: str, value: float, upper_open: bool = False) -> None:
        ok = 0.0 <= value < 1.0 if upper_open else 0.0 <= value <= 1.0
        self.require(ok, path, f"must be in [0, 1{')' if upper_open else ']'}, got {value!r}")


def check(scenario: Scenario) -> None:
    """Raise :class:`ScenarioError` at the first problem of ``scenario``, section by section."""
    checks = _Checks(scenario.source)
    _check_top_level(scenario, checks)
    _check_radio(scenario, checks)
    _check_beacons(scenario, checks)
    _check_agent(scenario, checks)
    _check_chatter(scenario, checks)
    checks.at_least("messages.max_bytes", scenario.messages.max_bytes, 0)
    checks.at_least("messages.tx_power", scenario.messages.tx_power, 0.0)
    _check_peak_power(scenario, checks)
    _check_layouts(scenario, checks)
    beacon_of_role = _check_robots(scenario, checks)
    checks.at_least("lease_ms", scenario.lease_ms, 100)
    checks.at_least("reconnect_grace_ms", scenario.reconnect_grace_ms, 0)
    checks.at_least("step_timeout_ms", scenario.step_timeout_ms, 1)
    _check_faults(scenario, checks)
    checks.require(any(r.role == "agent" for r in scenario.robots), "robots", "no robot has role agent")
    _check_beacon_frame(scenario, checks, beacon_of_role)
    _check_programs(scenario, checks)


def _check_top_level(scenario: Scenario, checks: _Checks) -> None:
    checks.at_least("seed", scenario.seed, 0)
    checks.require(scenario.seed < 2**63, "seed", "must be < 2**63")
    checks.at_least("dt_s", scenario.dt_s, 0.0, strict=True)
    checks.at_least("max_ticks", scenario.max_ticks, 1)
    checks.at_least("slots_per_tick", scenario.slots_per_tick, 1)
    checks.below("slots_per_tick", scenario.slots_per_tick, 2**31)
    checks.require(len(scenario.channels) > 0, "channels", "must name at least one channel")
    checks.require(len(set(scenario.channels)) == len(scenario.channels), "channels", "channels repeat")
    for i, ch in enumerate(scenario.channels):
        checks.at_least(f"channels[{i}]", ch, 0)
        checks.below(f"channels[{i}]", ch, 2**31)


def _check_radio(scenario: Scenario, checks: _Checks) -> None:
    radio = scenario.radio
    for name in ("power", "d0_m", "exponent", "max_range_m"):
        checks.at_least(f"radio.{name}", getattr(radio, name), 0.0, strict=True, finite=name != "max_range_m")
    checks.at_least("radio.sigma", radio.sigma, 0.0)
    checks.at_least("radio.sigma_db", radio.sigma_db, 0.0)
    checks.require(math.isfinite(radio.p0_dbm), "radio.p0_dbm", "must be finite")
    checks.fraction("radio.adjacent_leak", radio.adjacent_leak)
    checks.fraction("radio.loss_probability", radio.loss_probability, upper_open=True)


def _check_beacons(scenario: Scenario, checks: _Checks) -> None:
    beacons = scenario.beacons
    checks.at_least("beacons.packet_rate_hz", beacons.packet_rate_hz, 0.0, strict=True)
    checks.require(
        beacons.packet_rate_hz * scenario.dt_s <= scenario.slots_per_tick,
        "beacons.packet_rate_hz",
        f"{beacons.packet_rate_hz:g} Hz needs more than slots_per_tick = {scenario.slots_per_tick} per tick",
    )
    checks.at_least("beacons.tx_power", beacons.tx_power, 0.0, strict=True)
    checks.at_least("beacons.survey_packets", beacons.survey_packets, 1)
    if beacons.coordinates:
        _check_given_coordinates(beacons.coordinates, beacons.survey, checks)


def _check_given_coordinates(coordinates: dict, survey: bool, checks: _Checks) -> None:
    """Surveyed coordinates given in the beacons' own frame: A at the origin, B on +x, C on +y."""
    checks.require(not survey, "beacons.coordinates", "given coordinates need no survey: set beacons.survey = false")
    checks.require(sorted(coordinates) == ["A", "B", "C"], "beacons.coordinates", "must give A, B and C")
    for role, xyz in coordinates.items():
        checks.require(all(math.isfinite(v) for v in xyz), f"beacons.coordinates.{role}", "must be finite")
    a, b, c = (coordinates[r] for r in ("A", "B", "C"))
    checks.require(a == (0.0, 0.0, 0.0), "beacons.coordinates.A", "A is the frame's origin: [0, 0, 0]")
    checks.require(b[0] > 0.0 and b[1] == 0.0 and b[2] == 0.0, "beacons.coordinates.B", "B lies on +x: [d, 0, 0], d > 0")
    checks.require(c[1] > 0.0, "beacons.coordinates.C", "C lies on the +y side: y > 0")


def _check_agent(scenario: Scenario, checks: _Checks) -> None:
    agent = scenario.agent
    checks.at_least("agent.packets_per_source", agent.packets_per_source, 1)
    checks.at_least("agent.fixes", agent.fixes, 1)
    motion = agent.motion
    checks.at_least("agent.motion.speed_mps", motion.speed_mps, 0.0, strict=True)
    checks.at_least("agent.motion.turn_rate_rps", motion.turn_rate_rps, 0.0, strict=True)
    checks.at_least("agent.motion.step_m", motion.step_m, 0.0)
    checks.at_least("agent.motion.fixes_per_stop", motion.fixes_per_stop, 1)
    checks.at_least("agent.motion.odometry_sigma", motion.odometry_sigma, 0.0)
    checks.at_least("agent.motion.odometry_drift_rad_per_m", motion.odometry_drift_rad_per_m, 0.0)
    checks.at_least("agent.motion.max_step_m", motion.max_step_m, 0.0, strict=True)
    try:
        localizer = load_localizer(agent.localizer)
    except PluginError as exc:
        raise ScenarioError(scenario.source, "agent.localizer", str(exc)) from None
    checks.require(
        not needs_beacon_coordinates(localizer) or scenario.beacons.announce_coordinates,
        "agent.localizer",
        f"{agent.localizer!r} needs the beacons' coordinates: set beacons.survey = true (or beacons.coordinates)",
    )
    xmin, ymin, xmax, ymax = motion.arena
    checks.require(all(math.isfinite(v) for v in motion.arena), "agent.motion.arena", "must be finite")
    checks.require(xmin < xmax and ymin < ymax, "agent.motion.arena", "must be [xmin, ymin, xmax, ymax] with min < max")


def _check_programs(scenario: Scenario, checks: _Checks) -> None:
    """Every robot's program imports, is a class with ``step`` and takes its params; last, as
    importing a user's module runs its code."""
    checked: set[tuple[str, str]] = set()
    for i, robot in enumerate(scenario.robots):
        reference, params = scenario.program_of(robot)
        if robot.program is not None:
            path = f"robots[{i}].program"
        elif robot.role == "agent" and scenario.agent.program is not None:
            path = "agent.program"
        else:
            continue  # the built-ins take no params: a robot's own params are checked below
        if (reference, repr(params)) in checked:
            continue
        checked.add((reference, repr(params)))
        try:
            load_program(reference, params)
        except PluginError as exc:
            raise ScenarioError(scenario.source, path, str(exc)) from None
    for i, robot in enumerate(scenario.robots):
        checks.require(not robot.params or robot.program is not None or (robot.role == "agent" and scenario.agent.program),
                       f"robots[{i}].params", "params are for a program: set this robot's program (or agent.program)")
    checks.require(not scenario.agent.params or scenario.agent.program is not None, "agent.params",
                   "params are for a program: set agent.program")


def _check_chatter(scenario: Scenario, checks: _Checks) -> None:
    chatter = scenario.chatter
    checks.at_least("chatter.rate_hz", chatter.rate_hz, 0.0)
    checks.require(
        chatter.rate_hz * scenario.dt_s <= 1.0,
        "chatter.rate_hz",
        "at most one chatter packet per tick (rate_hz * dt_s <= 1)",
    )
    for i, ch in enumerate(chatter.channels):
        checks.require(ch in scenario.channels, f"chatter.channels[{i}]", f"channel {ch} is not in channels")


def _check_peak_power(scenario: Scenario, checks: _Checks) -> None:
    # The strongest total a reading can hold: every robot sending in one slot at the strongest
    # transmit power, each at the radio's distance floor. Beyond a float's range the medium's
    # slot sums would turn inf (and a zero coupling times inf into NaN).
    checks.require(
        math.isfinite(peak_power(scenario)),
        "radio",
        "the received power at 1 mm from the strongest transmitter overflows a float: lower"
        + (" radio.power" if scenario.radio.model == "webots" else " radio.p0_dbm or radio.exponent, or raise radio.d0_m"),
    )


def _check_layouts(scenario: Scenario, checks: _Checks) -> None:
    for name, custom in scenario.layouts.items():
        path = f"layouts.{name}"
        checks.require(name not in BUILTIN_LAYOUTS, path, f"{name!r} is a built-in layout name")
        checks.require(len(custom.names) == len(custom.positions), path, "names and positions differ in length")
        try:
            Layout(custom.names, custom.positions)
        except ValueError as exc:
            raise ScenarioError(scenario.source, path, str(exc)) from None


def _check_robots(scenario: Scenario, checks: _Checks) -> dict[str, int]:
    """Check every robot; returns the index of each beacon role's robot (``{"A": 0, ...}``)."""
    seen_ids: dict[str, int] = {}
    beacon_of_role: dict[str, int] = {}
    channel_owner: dict[int, str] = {}
    for i, robot in enumerate(scenario.robots):
        path = f"robots[{i}]"
        _check_robot_id(robot, path, seen_ids, checks)
        seen_ids[robot.id] = i
        checks.at_least(f"{path}.radius", robot.radius, 0.0, strict=True)
        checks.require(all(math.isfinite(v) for v in robot.position), f"{path}.position", "must be finite")
        checks.require(math.isfinite(robot.heading_deg), f"{path}.heading_deg", "must be finite")
        checks.require(
            robot.layout in BUILTIN_LAYOUTS or robot.layout in scenario.layouts,
            f"{path}.layout",
            f"unknown layout {robot.layout!r} (built-in: {', '.join(BUILTIN_LAYOUTS)}; custom: {', '.join(scenario.layouts) or 'none'})",
        )
        if robot.role in BEACON_ROLE_NAMES:
            _check_beacon_robot(scenario, robot, i, beacon_of_role, channel_owner, checks)
        else:
            checks.require(robot.channel is None, f"{path}.channel", "only beacons have a channel of their own")
    for role in ("A", "B", "C"):
        checks.require(role in beacon_of_role, "robots", f"no robot has role beacon-{role}")
    return beacon_of_role


def _check_robot_id(robot: RobotConfig, path: str, seen_ids: dict[str, int], checks: _Checks) -> None:
    checks.require(bool(ROBOT_ID.fullmatch(robot.id)), f"{path}.id", f"{robot.id!r} is not [A-Za-z0-9_-]{{1,64}}")
    checks.require(robot.id not in seen_ids, f"{path}.id", f"duplicate robot id {robot.id!r} (also robots[{seen_ids.get(robot.id)}])")
    checks.require(
        not reserved_name(robot.id),
        f"{path}.id",
        f"{robot.id!r} is the name of a process of the run (reserved: {', '.join(sorted(RESERVED_NAMES))},"
        f" {', '.join(p + '*' for p in RESERVED_PREFIXES)})",
    )


def _check_beacon_robot(scenario: Scenario, robot: RobotConfig, i: int, beacon_of_role: dict[str, int],
                        channel_owner: dict[int, str], checks: _Checks) -> None:
    """A beacon: the only one of its role, on a channel of the scenario that is its own."""
    path = f"robots[{i}]"
    role = robot.role[-1]
    checks.require(role not in beacon_of_role, f"{path}.role", f"second {robot.role} (first is robots[{beacon_of_role.get(role)}])")
    beacon_of_role[role] = i
    checks.require(robot.channel is not None, f"{path}.channel", "a beacon needs a channel")
    checks.require(robot.channel in scenario.channels, f"{path}.channel",
                   f"channel {robot.channel} is not in channels {list(scenario.channels)}")
    checks.require(
        robot.channel not in channel_owner,
        f"{path}.channel",
        f"channel {robot.channel} is already beacon {channel_owner.get(robot.channel)}'s",
    )
    channel_owner[robot.channel] = robot.id


def _check_faults(scenario: Scenario, checks: _Checks) -> None:
    robot_ids = {robot.id for robot in scenario.robots}
    for i, fault in enumerate(scenario.faults):
        checks.at_least(f"faults[{i}].tick", fault.tick, 0)
        checks.require(
            fault.action in ("cut", "restore") or fault.target in robot_ids or fault.target in SERVICE_NAMES,
            f"faults[{i}].target",
            f"{fault.target!r} is neither a robot of the scenario nor one of {', '.join(SERVICE_NAMES)}",
        )
        # State lives on in the router only: a restarted robot would begin its fixes again (the
        # scoring would drop them as repeats), a medium its ticks, a recorder its file.
        checks.require(
            fault.action != "restart" or fault.target == "router",
            f"faults[{i}].target",
            f"only the router can be restarted, not {fault.target!r} (kill, pause or resume it instead)",
        )


def _check_beacon_frame(scenario: Scenario, checks: _Checks, beacon_of_role: dict[str, int]) -> None:
    """The beacons must fix a frame: not coincident, not collinear, named counter-clockwise."""
    a, b, c = (scenario.robots[beacon_of_role[r]].position for r in "ABC")
    try:
        frame = beacon_frame(a, b, c)
    except DegenerateFrameError as exc:
        raise ScenarioError(scenario.source, "robots", f"beacons A, B, C are {exc.args[0].split()[0]}: they fix no frame") from None
    # The frame puts C on +y of A -> B; with A, B, C clockwise seen from above its z axis points
    # down, a mirror image of every robot's frame (x forward, y left, z up), in which turns and
    # headings change sign and the receivers' layout cannot be placed. Ranges alone cannot tell a
    # triangle from its mirror image, so the naming carries it.
    checks.require(
        frame.rotation[2, 2] > 0.0,
        "robots",
        "beacons A, B, C run clockwise seen from above (or stand in a vertical plane): name them "
        "counter-clockwise, so that C is on the left of A -> B",
    )
