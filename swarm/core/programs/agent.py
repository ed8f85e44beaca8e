"""The agent program: the paper's protocol (tune, collect, fix, move) and beacon failover."""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass, field

import numpy as np

from swarm.core.estimators import Fix
from swarm.core.messages import FOREVER, Burst, Inbox, RobotSpec
from swarm.core.programs.api import Action, Program
from swarm.core.programs.beacon import BeaconProgram
from swarm.core.programs.listening import BeaconFix
from swarm.core.rng import Stream, name_word


@dataclass
class AgentState:
    """Everything an agent remembers between ticks."""

    phase: str = "measure"  # "measure" | "move" | "done"
    fixes: int = 0
    plan: list[tuple[float, float, int]] = field(default_factory=list)  # (v, omega, ticks) segments
    last_fix: Fix | None = None
    frame_lost: str | None = None  # the lost beacon role, robot-only setting
    dead_reckoning: np.ndarray | None = None  # (x, y, z, heading): last fix + odometry since


class AgentProgram(Program):
    """An agent runs the paper's protocol: tune, collect, fix, move (module docstring of
    :mod:`swarm.core.programs`). It commits to every tick it knows the outcome of: until the
    beacon it listens to cannot have sent enough packets, to the end of a motion segment, and
    for good once done."""

    def __init__(self, spec: RobotSpec) -> None:
        if spec.role != "agent":
            raise ValueError(f"{spec.id}: not an agent")
        super().__init__(spec)
        #: Its stop-and-listen fixes (what it heard of each beacon so far).
        self.listening = BeaconFix(spec)
        self.state = AgentState()
        self.live_agents = set(spec.agents)
        self.live_beacons = dict(spec.beacon_ids)
        #: Set when this agent won an election: the beacon program it becomes.
        self.successor: BeaconProgram | None = None
        self._key = name_word(spec.id)
        self._motion = Stream(spec.seed, "motion")
        self._chatter = Stream(spec.seed, "chatter")
        self._last_command = (0.0, 0.0)
        self._committed_until = -1  # the last tick its last action stands for

    @property
    def done(self) -> bool:
        """True once the agent has made all its fixes."""
        return self.state.phase == "done"

    @property
    def rejected_readings(self) -> int:
        """Readings it could not use (NaN, infinite or of the wrong shape), as an agent and as
        the beacon it may have become."""
        return self.listening.rejected_readings + (self.successor.rejected_readings if self.successor else 0)

    def step(self, inbox: Inbox) -> Action | None:
        """Consume one tick's readings; decide this tick's channel, motion and transmissions."""
        state, fix = self.state, None
        if state.dead_reckoning is not None and inbox.odometry != (0.0, 0.0):
            # The world's motion model: x += d cos(h), y += d sin(h), then h += dh.
            distance, turn = inbox.odometry
            state.dead_reckoning[0] += distance * math.cos(state.dead_reckoning[3])
            state.dead_reckoning[1] += distance * math.sin(state.dead_reckoning[3])
            state.dead_reckoning[3] += turn
        events = self._membership(inbox.lost) if inbox.lost else ()
        if self.successor is not None:
            action = self.successor.step(inbox)  # never None on a tick with events (one with lost robots)
            return dataclasses.replace(action, events=events + action.events) if events else action
        if state.frame_lost is not None and state.phase != "done":
            # Say it once, as a fix that failed, and stop: any later fix would be in another frame.
            fix = Fix.failed(self.spec.agent.localizer, "frame-lost", f"beacon {state.frame_lost} is gone")
            state.fixes += 1
            state.phase, state.plan = "done", []
        if state.phase == "measure":
            fix = self.listening.add(inbox)
            if fix is not None:
                self._fixed(fix)
        command, channel = (0.0, 0.0), None
        if state.phase == "move":  # the radio stays off for every tick the robot moves in
            command = self._next_command()
        elif state.phase == "measure":
            channel = self.listening.channel
        if inbox.tick <= self._committed_until and fix is None and not events:
            return None  # the same channel, packets and command as committed
        self._committed_until = self._until(inbox.tick, moving=command != (0.0, 0.0))
        return Action(listen=channel, drive=command, transmit=self._chatter_bursts(inbox.tick), pose=fix,
                      until=self._committed_until, done=self.done, events=events)

    def _until(self, tick: int, moving: bool) -> int:
        """The last tick this tick's actions are sure to stand for (see :class:`~swarm.core.programs.api.Action`)."""
        state = self.state
        if self.spec.chatter.enabled and self.spec.chatter.rate_hz > 0.0:
            return tick  # chatter is random per tick
        if moving:
            # Still inside the segment just commanded: the same command for its remaining ticks.
            return tick + state.plan[0][2] if state.plan and state.plan[0][:2] == self._last_command else tick
        if state.phase == "done":
            return FOREVER
        return self.listening.committed_until(tick)  # measuring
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
            self.listening.restart()
            if not self.listening.needs_coordinates:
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

    def _fixed(self, fix: Fix) -> None:
        """After a fix: count it, carry it forward by odometry, plan the next move."""
        state = self.state
        state.fixes += 1
        state.last_fix = fix
        if fix.ok:
            state.dead_reckoning = np.array([*fix.position, fix.heading], dtype=float)
        if state.fixes >= self.spec.agent.fixes:
            state.phase = "done"
        else:
            state.plan = self._plan_motion(fix, state.fixes)
            state.phase = "move" if state.plan else "measure"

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
        return (Burst.message(channel, b"", slot),)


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
