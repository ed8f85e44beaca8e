"""Robot programs: pure state machines stepped once per tick, identical in every runtime.

``program.step(inbox) -> (reply, fix_or_None)``. The batch simulator calls it in a loop; the
robot process calls it on each Inbox that arrives over Zenoh. Nothing here reads a clock, a
global or a socket, and every random choice comes from a counter-based stream keyed by the
robot and the tick, so the same inboxes give the same replies and fixes anywhere.

Agent protocol (the paper's): stand still; for each beacon A, B, C in turn tune the radio to its
channel and average ``K`` packets per receiver; compute a fix; move; repeat ``fixes`` times.

Beacon failover: when an inbox says a beacon left the swarm, every agent runs the same election
on the same roster at the same tick: the live agent with the smallest id that holds no beacon role
yet takes the lost role (with none left, every agent says so: ``failover-failed``).
With the ``surveyed`` localizer it stops, takes the lost beacon's channel and announces its own
last fix as its global coordinates, so every other agent goes on localizing in the original
frame. The robot-only (``paper``) setting cannot keep its frame: a new beacon elsewhere would
define another one, so its agents stop giving fixes and say why (``frame-lost``).
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass, field

import numpy as np

from swarm.core.scenario import BEACON_ROLE_NAMES, Scenario, signal_model
from swarm.core.estimators import BEACON_ROLES, BeaconObservation, Fix, Measurement, get_estimator
from swarm.core.messages import FOREVER, RADIO_OFF, Burst, Inbox, PublishedFix, Reply, RobotSpec
from swarm.core.rng import Stream, name_word
from swarm.core.survey import SurveyError, beacon_coordinates


def robot_spec(scenario: Scenario, robot_id: str) -> RobotSpec:
    """What robot ``robot_id`` is told about ``scenario`` (no positions of anyone)."""
    robot = scenario.robot(robot_id)
    layout = scenario.layout_of(robot)
    return RobotSpec(
        id=robot.id,
        role=robot.role,
        receiver_names=layout.names,
        receiver_positions=tuple(tuple(float(v) for v in p) for p in layout.positions),
        seed=scenario.seed,
        dt_s=scenario.dt_s,
        slots_per_tick=scenario.slots_per_tick,
        channels=scenario.channels,
        beacon_channels=scenario.beacon_channels,
        beacon_ids={r.role[-1]: r.id for r in scenario.robots if r.role in BEACON_ROLE_NAMES},
        agents=tuple(r.id for r in scenario.robots if r.role == "agent"),
        radio=scenario.radio,
        beacons=scenario.beacons,
        agent=scenario.agent,
        chatter=scenario.chatter,
        channel=robot.channel,
    )


@dataclass(frozen=True)
class Step:
    """What one tick of a program produced: its reply, maybe a fix, and events for the log
    (``(kind, text)`` pairs such as role changes)."""

    reply: Reply
    pose: PublishedFix | None = None
    events: tuple[tuple[str, str], ...] = ()


def runs_of(inbox: Inbox, role: str) -> list[np.ndarray]:
    """The reading blocks ``(packets, receivers)`` of every run of beacon ``role`` in ``inbox``."""
    readings = np.asarray(inbox.readings, dtype=float)
    blocks, start = [], 0
    for source in inbox.sources:
        if source.role == role and source.count:
            blocks.append(readings[start : start + source.count].reshape(source.count, -1))
        start += source.count
    return blocks


def packets_in_tick(rate_hz: float, dt_s: float, tick: int) -> int:
    """Packets sent in tick ``tick`` at ``rate_hz``: ``floor((k+1) r dt) - floor(k r dt)``."""
    per_tick = rate_hz * dt_s
    # The small guard keeps exact rates (1000 Hz x 10 ms) exact under float rounding.
    return math.floor((tick + 1) * per_tick + 1e-9) - math.floor(tick * per_tick + 1e-9)


class BeaconProgram:
    """A beacon stands still and transmits its role on its own channel every tick.

    With ``beacons.survey`` it first surveys (:mod:`swarm.core.survey`): it tunes to each other
    beacon's channel in turn and averages ``survey_packets`` packets at its centre receiver
    ("measure"), then announces its two ranges in its packets and listens until it has heard
    both others' ranges ("share"); from then on every packet carries its global coordinates.
    It transmits throughout (a separate transceiver from its receivers).
    """

    def __init__(self, spec: RobotSpec, prior: np.ndarray | None = None) -> None:
        if spec.role not in BEACON_ROLE_NAMES or spec.channel is None:
            raise ValueError(f"{spec.id}: a beacon needs a beacon role and a channel")
        self.spec = spec
        self.role = spec.role[-1]
        self.others = [r for r in BEACON_ROLES if r != self.role]
        self.coordinates: tuple[float, float, float] | None = None
        self.phase = "measure" if spec.beacons.survey else "serve"
        self.target = 0
        self._centre = spec.layout.centre_index
        self._model = signal_model(spec.radio, spec.beacons.tx_power)  # it ranges the other beacons
        self._sums = {r: [0.0, 0] for r in self.others}
        self.ranges: tuple[float, float, float] | None = None
        self._heard: dict[str, tuple[float, float, float]] = {}
        #: Why the survey failed, if it did (the beacon then serves without coordinates).
        self.survey_failure: str | None = None
        #: Readings it could not use (NaN, infinite or of the wrong shape).
        self.rejected_readings = 0
        per_tick = spec.beacons.packet_rate_hz * spec.dt_s
        self._steady_rate = abs(per_tick - round(per_tick)) < 1e-9
        # A replacement knows roughly where it stands (``prior``, its dead-reckoned pose): it
        # locates itself precisely from the two remaining beacons before it announces anything.
        self.prior = None if prior is None else np.asarray(prior, dtype=float)
        if self.prior is not None:
            self.phase = "locate"
            self._located = {r: _Accumulator.empty(spec.layout.size) for r in self.others}

    @property
    def done(self) -> bool:
        """Beacons serve until the run ends; they never hold the run up."""
        return True

    def step(self, inbox: Inbox) -> Step:
        """Survey if still surveying; transmit this tick's packets on the beacon channel."""
        channel, events = RADIO_OFF, ()
        if self.phase == "locate":
            channel, events = self._locate(inbox)
        if self.phase == "measure":
            channel = self._measure(inbox)
        if self.phase == "share":
            channel, events = self._share(inbox)
        n = packets_in_tick(self.spec.beacons.packet_rate_hz, self.spec.dt_s, inbox.tick)
        burst = Burst(self.spec.channel, tuple(range(n)), "beacon", self.role, self.coordinates, self.ranges)
        # Serving at a whole number of packets per tick, it does the same thing every tick.
        steady = self.phase == "serve" and self._steady_rate
        reply = Reply(self.spec.id, inbox.tick, channel, (burst,) if n else (), done=True,
                        until=FOREVER if steady else inbox.tick)
        return Step(reply, None, events)

    def _locate(self, inbox: Inbox) -> tuple[int, tuple[tuple[str, str], ...]]:
        """Average ``survey_packets`` of each remaining beacon, then solve for its own pose."""
        pending = [r for r in self.others if self._located[r].count.min() < self.spec.beacons.survey_packets]
        if pending:
            role = pending[0]
            if inbox.channel == self.spec.beacon_channels[role] and role in inbox.coordinates:
                acc = self._located[role]
                self.rejected_readings += acc.add(runs_of(inbox, role))
                acc.coordinates = inbox.coordinates[role]
            pending = [r for r in self.others if self._located[r].count.min() < self.spec.beacons.survey_packets]
            if pending:
                return self.spec.beacon_channels[pending[0]], ()
        measurement = Measurement(self.spec.layout, self._model, {r: a.observation() for r, a in self._located.items()})
        fix = get_estimator("surveyed")(measurement, planar=self.spec.agent.planar, initial=self.prior, roles=tuple(self.others))
        self.phase = "serve"
        if fix.ok:
            self.coordinates = tuple(float(v) for v in fix.position)
            text = f"{self.spec.id} located itself at {', '.join(f'{v:.3f}' for v in self.coordinates)} as beacon {self.role}"
            return RADIO_OFF, (("located", text),)
        self.coordinates = tuple(float(v) for v in self.prior[:3])
        return RADIO_OFF, (("locate-failed", f"{self.spec.id}: {fix.reason}; announcing its dead-reckoned position"),)

    def _measure(self, inbox: Inbox) -> int:
        role = self.others[self.target]
        if inbox.channel == self.spec.beacon_channels[role]:
            for block in runs_of(inbox, role):
                if block.shape[1] != self.spec.layout.size:
                    self.rejected_readings += block.size
                    continue
                values = block[:, self._centre]
                finite = np.isfinite(values)
                self.rejected_readings += int((~finite).sum())
                values = values[finite]
                self._sums[role][0] += float(values.sum())
                self._sums[role][1] += len(values)
        if self._sums[role][1] >= self.spec.beacons.survey_packets:
            self.target += 1
            if self.target == len(self.others):
                self._finish_measuring()
                return self._share_channel()
        return self.spec.beacon_channels[self.others[self.target]]

    def _finish_measuring(self) -> None:
        ranges = {self.role: 0.0}
        for role, (total, count) in self._sums.items():
            mean = total / count
            ranges[role] = float(self._model.range_from_reading(mean)) if self._model.valid_reading(mean) else math.nan
        self.ranges = tuple(ranges[r] for r in BEACON_ROLES)
        self._heard[self.role] = self.ranges
        self.phase = "share"

    def _share_channel(self) -> int:
        missing = [r for r in self.others if r not in self._heard]
        return self.spec.beacon_channels[missing[0]] if missing else RADIO_OFF

    def _share(self, inbox: Inbox) -> tuple[int, tuple[tuple[str, str], ...]]:
        for role, ranges in inbox.ranges.items():
            if role in self.others:
                self._heard[role] = tuple(ranges)
        if all(r in self._heard for r in BEACON_ROLES):
            self.phase = "serve"
            try:
                self.coordinates = beacon_coordinates(self._heard)[self.role]
            except SurveyError as exc:
                # It serves without coordinates: agents that need them will wait; say why.
                self.survey_failure = str(exc)
                return RADIO_OFF, (("survey-failed", f"beacon {self.role} ({self.spec.id}): {exc}; serving without coordinates"),)
            return RADIO_OFF, ()
        return self._share_channel(), ()


@dataclass
class _Accumulator:
    """Running sum and count of finite readings per receiver."""

    total: np.ndarray
    count: np.ndarray
    coordinates: tuple[float, float, float] | None = None

    @classmethod
    def empty(cls, receivers: int) -> "_Accumulator":
        return cls(np.zeros(receivers), np.zeros(receivers, dtype=np.int64))

    def add(self, blocks: list[np.ndarray]) -> int:
        """Add the finite readings of reading blocks ``(packets, receivers)``; returns how many
        readings could not be used (not finite, or in a block of another layout's shape)."""
        rejected = 0
        for block in blocks:
            if block.shape[1] != len(self.total):
                rejected += block.size
                continue
            finite = np.isfinite(block)
            self.total += np.where(finite, block, 0.0).sum(axis=0)
            self.count += finite.sum(axis=0)
            rejected += int((~finite).sum())
        return rejected

    def observation(self) -> BeaconObservation:
        with np.errstate(invalid="ignore", divide="ignore"):
            mean = np.where(self.count > 0, self.total / np.maximum(self.count, 1), np.nan)
        coords = None if self.coordinates is None else np.array(self.coordinates, dtype=float)
        return BeaconObservation(mean=mean, count=self.count.copy(), coordinates=coords)


@dataclass
class AgentState:
    """Everything an agent remembers between ticks."""

    phase: str = "measure"  # "measure" | "move" | "done"
    target: int = 0  # index into BEACON_ROLES while measuring
    fixes: int = 0
    accumulators: dict[str, _Accumulator] = field(default_factory=dict)
    plan: list[tuple[float, float, int]] = field(default_factory=list)  # (v, omega, ticks) segments
    last_fix: Fix | None = None
    rejected_readings: int = 0
    frame_lost: str | None = None  # the lost beacon role, robot-only setting
    dead_reckoning: np.ndarray | None = None  # (x, y, z, heading): last fix + odometry since


class AgentProgram:
    """An agent runs the paper's protocol: tune, collect, fix, move."""

    def __init__(self, spec: RobotSpec) -> None:
        if spec.role != "agent":
            raise ValueError(f"{spec.id}: not an agent")
        self.spec = spec
        self.layout = spec.layout
        self.model = signal_model(spec.radio, spec.beacons.tx_power)  # it ranges the beacons
        self.estimator = get_estimator(spec.agent.localizer)
        self.state = AgentState(accumulators={r: _Accumulator.empty(self.layout.size) for r in BEACON_ROLES})
        self._needs_coordinates = spec.agent.localizer == "surveyed"
        self.live_agents = set(spec.agents)
        self.live_beacons = dict(spec.beacon_ids)
        #: Set when this agent won an election: the beacon program it becomes.
        self.successor: BeaconProgram | None = None
        self._key = name_word(spec.id)
        self._motion = Stream(spec.seed, "motion")
        self._chatter = Stream(spec.seed, "chatter")
        self._last_command = (0.0, 0.0)

    @property
    def done(self) -> bool:
        """True once the agent has made all its fixes."""
        return self.state.phase == "done"

    @property
    def rejected_readings(self) -> int:
        """Readings it could not use (NaN, infinite or of the wrong shape), as an agent and as
        the beacon it may have become."""
        return self.state.rejected_readings + (self.successor.rejected_readings if self.successor else 0)

    def step(self, inbox: Inbox) -> Step:
        """Consume one tick's readings; decide this tick's channel, motion and transmissions."""
        state, pose = self.state, None
        if state.dead_reckoning is not None and inbox.odometry != (0.0, 0.0):
            # The world's motion model: x += d cos(h), y += d sin(h), then h += dh.
            distance, turn = inbox.odometry
            state.dead_reckoning[0] += distance * math.cos(state.dead_reckoning[3])
            state.dead_reckoning[1] += distance * math.sin(state.dead_reckoning[3])
            state.dead_reckoning[3] += turn
        events = self._membership(inbox.lost) if inbox.lost else ()
        if self.successor is not None:
            step = self.successor.step(inbox)
            return Step(step.reply, None, events + step.events)
        if state.frame_lost is not None and state.phase != "done":
            # Say it once, as a fix that failed, and stop: any later fix would be in another frame.
            lost = Fix.failed(self.spec.agent.localizer, "frame-lost", f"beacon {state.frame_lost} is gone")
            pose = PublishedFix(self.spec.id, inbox.tick, state.fixes, lost)
            state.fixes += 1
            state.phase, state.plan = "done", []
        if state.phase == "measure":
            self._collect(inbox)
            acc = state.accumulators[BEACON_ROLES[state.target]]
            if acc.count.min() >= self.spec.agent.packets_per_source:
                state.target += 1
                if state.target == len(BEACON_ROLES):
                    pose = self._fix(inbox.tick)
        command, channel = (0.0, 0.0), RADIO_OFF
        if state.phase == "move":  # the radio stays off for every tick the robot moves in
            command = self._next_command()
        elif state.phase == "measure":
            channel = self.spec.beacon_channels[BEACON_ROLES[state.target]]
        reply = Reply(
            self.spec.id, inbox.tick, channel, self._chatter_bursts(inbox.tick), command, state.fixes, self.done,
            until=self._until(inbox.tick, moving=command != (0.0, 0.0)),
        )
        return Step(reply, pose, events)

    def _until(self, tick: int, moving: bool) -> int:
        """The last tick this tick's actions are sure to stand for (see :class:`Reply`)."""
        state = self.state
        if self.spec.chatter.enabled and self.spec.chatter.rate_hz > 0.0:
            return tick  # chatter is random per tick
        if moving:
            # Still inside the segment just commanded: the same command for its remaining ticks.
            return tick + state.plan[0][2] if state.plan and state.plan[0][:2] == self._last_command else tick
        if state.phase == "done":
            return FOREVER
        # Measuring: the target beacon's count cannot reach K before this many more inboxes.
        acc = state.accumulators[BEACON_ROLES[state.target]]
        missing = self.spec.agent.packets_per_source - int(acc.count.min())
        per_tick = max(1, math.ceil(self.spec.beacons.packet_rate_hz * self.spec.dt_s - 1e-9))
        return tick + max(1, math.ceil(missing / per_tick)) - 1
    def _membership(self, lost: tuple[str, ...]) -> tuple[tuple[str, str], ...]:
        """Update the roster; on a lost beacon, run the election (module docstring)."""
        events = []
        self.live_agents.difference_update(lost)
        for role, holder in list(self.live_beacons.items()):
            if holder not in lost:
                continue
            del self.live_beacons[role]
            events.append(("beacon-lost", f"{self.spec.id} saw beacon {role} ({holder}) leave"))
            # Readings of the lost beacon (and any fix in progress) are void.
            self.state.accumulators = {r: _Accumulator.empty(self.layout.size) for r in BEACON_ROLES}
            self.state.target = 0
            if not self._needs_coordinates:
                self.state.frame_lost = role
                events.append(("frame-lost", f"{self.spec.id}: robot-only localization cannot keep the frame without {role}"))
                continue
            # An agent that already stands in for a beacon cannot take a second role.
            candidates = self.live_agents - set(self.live_beacons.values())
            elected = min(candidates) if candidates else None
            self.live_beacons[role] = elected
            if elected is None:
                events.append(("failover-failed", f"{self.spec.id}: no agent is left to take beacon {role}"))
            elif elected == self.spec.id:
                events.append(self._take_role(role))
        return tuple(events)

    def _take_role(self, role: str) -> tuple[str, str]:
        # Where it stands now, roughly: its last fix carried forward by odometry since.
        if self.state.dead_reckoning is None:
            return ("failover-failed", f"{self.spec.id} was elected beacon {role} but has no fix to start from")
        spec = dataclasses.replace(self.spec, role=f"beacon-{role}", channel=self.spec.beacon_channels[role])
        self.successor = BeaconProgram(spec, prior=self.state.dead_reckoning.copy())
        self.state.phase, self.state.plan = "done", []
        return ("role-change", f"{self.spec.id} became beacon {role}")

    def _collect(self, inbox: Inbox) -> None:
        role = BEACON_ROLES[self.state.target]
        if inbox.channel != self.spec.beacon_channels[role]:
            return
        if self._needs_coordinates and role not in inbox.coordinates:
            return  # the beacons are still surveying: these packets cannot be used yet
        acc = self.state.accumulators[role]
        self.state.rejected_readings += acc.add(runs_of(inbox, role))
        if role in inbox.coordinates:
            acc.coordinates = inbox.coordinates[role]

    def _fix(self, tick: int) -> PublishedFix:
        state = self.state
        measurement = Measurement(
            layout=self.layout,
            model=self.model,
            observations={r: state.accumulators[r].observation() for r in BEACON_ROLES},
            min_packets=self.spec.agent.packets_per_source,
        )
        fix = self.estimator(measurement, planar=self.spec.agent.planar)
        reply = PublishedFix(self.spec.id, tick, state.fixes, fix)
        state.fixes += 1
        state.last_fix = fix
        if fix.ok:
            state.dead_reckoning = np.array([*fix.position, fix.heading], dtype=float)
        state.accumulators = {r: _Accumulator.empty(self.layout.size) for r in BEACON_ROLES}
        state.target = 0
        if state.fixes >= self.spec.agent.fixes:
            state.phase = "done"
        else:
            state.plan = self._plan_motion(fix, state.fixes)
            state.phase = "move" if state.plan else "measure"
        return reply

    def _plan_motion(self, fix: Fix, fix_index: int) -> list[tuple[float, float, int]]:
        """Segments ``(v, omega, ticks)`` to drive after fix number ``fix_index``."""
        motion, dt = self.spec.agent.motion, self.spec.dt_s
        if motion.mode == "static":
            return []
        if motion.mode == "line":
            if fix_index % motion.fixes_per_stop:
                return []
            return _segments(0.0, motion.step_m, motion, dt)
        u = self._motion.uniform(self._key, fix_index, np.arange(3))
        if fix.ok:
            xmin, ymin, xmax, ymax = motion.arena
            target = np.array([xmin + u[0] * (xmax - xmin), ymin + u[1] * (ymax - ymin)])
            delta = target - fix.position[:2]
            turn = math.remainder(math.atan2(delta[1], delta[0]) - fix.heading, 2 * math.pi)
            distance = min(float(np.hypot(*delta)), motion.max_step_m)
        else:  # lost: a random turn and a short hop, then try again
            turn, distance = (u[0] * 2 - 1) * math.pi, 0.5 * u[1]
        return _segments(turn, distance, motion, dt)

    def _next_command(self) -> tuple[float, float]:
        plan = self.state.plan
        v, omega, ticks = plan[0]
        if ticks == 1:
            plan.pop(0)
        else:
            plan[0] = (v, omega, ticks - 1)
        if not plan:
            self.state.phase = "measure"
        self._last_command = (v, omega)
        return (v, omega)

    def _chatter_bursts(self, tick: int) -> tuple[Burst, ...]:
        chatter = self.spec.chatter
        if not chatter.enabled or chatter.rate_hz == 0.0:
            return ()
        u = self._chatter.uniform(self._key, tick, np.arange(3))
        if u[0] >= chatter.rate_hz * self.spec.dt_s:
            return ()
        channels = chatter.channels or self.spec.channels
        channel = channels[min(int(u[1] * len(channels)), len(channels) - 1)]
        slot = min(int(u[2] * self.spec.slots_per_tick), self.spec.slots_per_tick - 1)
        return (Burst(channel, (slot,), "chatter"),)


def _segments(turn: float, distance: float, motion, dt: float) -> list[tuple[float, float, int]]:
    """Turn in place by ``turn`` rad, then drive ``distance`` m, in whole ticks at or below the
    configured rates (the last tick is not shortened: the rate is lowered to fit)."""
    plan = []
    if abs(turn) > 0.0:
        n = max(1, math.ceil(abs(turn) / (motion.turn_rate_rps * dt)))
        plan.append((0.0, turn / (n * dt), n))
    if distance > 0.0:
        n = max(1, math.ceil(distance / (motion.speed_mps * dt)))
        plan.append((distance / (n * dt), 0.0, n))
    return plan


def make_program(spec: RobotSpec) -> BeaconProgram | AgentProgram:
    """The program for a robot's role."""
    return BeaconProgram(spec) if spec.role in BEACON_ROLE_NAMES else AgentProgram(spec)
