"""The runtime's side of the robot-program API: a program stepped, its actions checked.

:class:`ProgramHost` makes a robot's program from its spec (built-in or the user's, the same
way), steps it on each inbox and turns each :class:`~swarm.core.programs.api.Action` into the
robot's :class:`~swarm.core.messages.Reply`, refusing and counting what the robot cannot do
(:class:`Action` lists it). The batch simulator and the robot process both drive programs
through it, so a program meets the same checks in both.
"""

from __future__ import annotations

import math
from collections import Counter
from collections.abc import Callable
from dataclasses import dataclass
from numbers import Integral

import numpy as np

from swarm.core.estimators import Fix
from swarm.core.messages import RADIO_OFF, Burst, Inbox, PublishedFix, Reply, RobotSpec
from swarm.core.plugins import load_program
from swarm.core.programs.api import Action, Program
from swarm.core.scenario import BEACON_ROLE_NAMES, BUILTIN_PROGRAMS

#: The kinds of refused action a host counts (its robot's rejections).
REFUSALS = ("bad-action", "unknown-channel", "beyond-limits", "bad-transmission", "oversize-message",
            "bad-pose", "broken-commitment")


@dataclass(frozen=True)
class Step:
    """What one tick of a program produced: its reply, maybe a fix, and events for the log
    (``(kind, text)`` pairs such as role changes)."""

    reply: Reply
    pose: PublishedFix | None = None
    events: tuple[tuple[str, str], ...] = ()


def program_reference(spec: RobotSpec) -> str:
    """The program ``spec`` names, or the built-in of its role."""
    if spec.program:
        return spec.program
    return BUILTIN_PROGRAMS["beacon" if spec.role in BEACON_ROLE_NAMES else "agent"]


class ProgramHost:
    """Robot ``spec.id``'s program, stepped one inbox at a time (module docstring).

    ``refused`` counts refused actions per kind (:data:`REFUSALS`), and ``on_refusal`` is told
    why; ``fixes`` counts the poses it published. ``program`` is the program itself, when the
    caller made it. A program's exception is not caught here: the runtime ends that robot with the
    traceback (a robot process exits, the batch simulator drops it from the world).
    """

    def __init__(self, spec: RobotSpec, program=None, on_refusal: Callable[[str, str], None] | None = None) -> None:
        self.spec = spec
        self.on_refusal = on_refusal  # told (kind, why) of each refusal, e.g. to log it
        if program is None:
            program = load_program(program_reference(spec), spec.params)(spec, **spec.params)
        self.program = program
        self._keeps_commitments = isinstance(program, Program)
        self.refused: Counter[str] = Counter()
        self.fixes = 0
        self.done = False
        #: Its last reply, whose commitment (``Reply.until``) the medium relies on.
        self.standing: Reply | None = None
        self._channels = frozenset(spec.channels)
        motion = spec.agent.motion
        # A hair above the limits, as the world's motors (programs reach them up to rounding).
        self._max_speed = motion.speed_mps * (1.0 + 1e-9)
        self._max_turn = motion.turn_rate_rps * (1.0 + 1e-9)

    @property
    def rejected_readings(self) -> int:
        """Readings the program could not use (its own count)."""
        return self.program.rejected_readings

    def step(self, inbox: Inbox) -> Step:
        """Step the program on ``inbox``; the reply for tick ``inbox.tick``."""
        tick = inbox.tick
        # A change of membership cancels every commitment (the medium's rule): the program may
        # act anew this tick, and an action that repeats the last one stands as it did.
        cancelled = bool(inbox.lost)
        if cancelled:
            self._tell(-1)
        action = self.program.step(inbox)
        standing = self.standing
        if action is None or (type(action) is Action and action.keep):
            if standing is not None:
                again = self._again(standing, tick)
                if cancelled:
                    self._tell(again.committed_until)
                if action is None:
                    return Step(again)
                return Step(again, self._pose(action.pose, tick), self._events(action.events))
            action = Action() if action is None else Action(pose=action.pose, events=action.events)
        elif type(action) is not Action:
            self._refuse("bad-action", f"step returned {type(action).__name__}, not an Action")
            action = Action()
        reply = self._reply(action, tick)
        if not cancelled and standing is not None and standing.committed_until >= tick and not reply.acts_as(standing):
            self._refuse("broken-commitment", f"tick {tick} changes the action committed until tick {standing.until}")
            reply = self._again(standing, tick)
        self.standing, self.done = reply, reply.done
        self._tell(reply.committed_until)
        pose = self._pose(action.pose, tick)
        return Step(reply, pose, self._events(action.events))

    def _tell(self, committed_until: int) -> None:
        """Keep the program's :attr:`Program.committed_until` (a duck-typed program has none)."""
        if self._keeps_commitments:
            self.program.committed_until = committed_until

    def _again(self, standing: Reply, tick: int) -> Reply:
        """The standing reply, as the reply of ``tick``."""
        if standing.tick == tick:
            return standing
        return Reply(standing.robot, tick, standing.channel, standing.bursts, standing.command, self.fixes,
                     standing.done, standing.until)

    def _refuse(self, kind: str, why: str) -> None:
        self.refused[kind] += 1
        if self.on_refusal is not None:
            self.on_refusal(kind, why)

    def _reply(self, action: Action, tick: int) -> Reply:
        """``action`` as tick ``tick``'s reply, every part the robot cannot carry out refused."""
        channel = action.listen
        if channel is None:
            channel = RADIO_OFF
        elif _integer(channel) and int(channel) in self._channels:
            channel = int(channel)
        else:
            self._refuse("unknown-channel", f"listen={channel!r}: not one of {sorted(self._channels)}")
            channel = RADIO_OFF
        until = action.until
        if until is None:
            until = tick
        elif _integer(until):
            until = int(until)
        else:
            self._refuse("bad-action", f"until={until!r}: not a tick")
            until = tick
        return Reply(self.spec.id, tick, channel, self._bursts(action.transmit), self._command(action.drive),
                     self.fixes + (action.pose is not None), bool(action.done), max(until, tick))

    def _command(self, drive) -> tuple[float, float]:
        if type(drive) is tuple and drive == (0.0, 0.0):
            return (0.0, 0.0)
        try:
            v, omega = (float(x) for x in drive)
        except (TypeError, ValueError):
            self._refuse("bad-action", f"drive={drive!r}")
            return (0.0, 0.0)
        if not (math.isfinite(v) and math.isfinite(omega)) or abs(v) > self._max_speed or abs(omega) > self._max_turn:
            self._refuse("beyond-limits", f"drive={drive!r}: beyond {self._max_speed:g} m/s, {self._max_turn:g} rad/s")
            return (0.0, 0.0)
        return (v, omega)

    def _bursts(self, transmit) -> tuple[Burst, ...]:
        if type(transmit) is Burst:  # one burst, not in a tuple
            transmit = (transmit,)
        if not transmit:
            return ()
        if not isinstance(transmit, (tuple, list)):
            self._refuse("bad-transmission", f"transmit={transmit!r}: not a tuple of Bursts")
            return ()
        kept, used = [], set()
        limit, slots_per_tick = self.spec.messages.max_bytes, self.spec.slots_per_tick
        for burst in transmit:
            if type(burst) is not Burst or burst.kind not in ("beacon", "message"):
                self._refuse("bad-transmission", f"{burst!r}: not a Burst.message or Burst.beacon")
                continue
            if not _integer(burst.channel) or int(burst.channel) not in self._channels:
                self._refuse("unknown-channel", f"transmit on {burst.channel!r}: not one of {sorted(self._channels)}")
                continue
            slots = burst.slots
            if (not all(_integer(s) and 0 <= s < slots_per_tick for s in slots) or used.intersection(slots)
                    or len(set(slots)) != len(slots)):
                self._refuse("bad-transmission", f"slots {slots!r}: each in [0, {slots_per_tick}), once per tick")
                continue
            if not (type(burst.channel) is int and all(type(s) is int for s in slots)):
                burst = Burst(int(burst.channel), tuple(int(s) for s in slots), burst.kind, burst.role,
                              burst.coordinates, burst.ranges, burst.payload)
            if burst.kind == "message":
                if len(slots) != 1 or type(burst.payload) is not bytes or burst.role or burst.coordinates or burst.ranges:
                    self._refuse("bad-transmission", "a message is one packet with a bytes payload")
                    continue
                if len(burst.payload) > limit:
                    self._refuse("oversize-message", f"{len(burst.payload)} bytes > {limit}")
                    continue
            used.update(slots)
            kept.append(burst)
        return tuple(kept)

    def _pose(self, fix, tick: int) -> PublishedFix | None:
        if fix is None:
            return None
        if not isinstance(fix, Fix) or (fix.ok and not _finite_pose(fix)):
            self._refuse("bad-pose", f"{fix!r}")
            fix = Fix.failed(getattr(fix, "method", "program"), "not-converged", "the program published an invalid pose")
        self.fixes += 1
        return PublishedFix(self.spec.id, tick, self.fixes - 1, fix)

    def _events(self, events) -> tuple[tuple[str, str], ...]:
        if not events:
            return ()
        if not isinstance(events, (tuple, list)):
            self._refuse("bad-action", f"events={events!r}: not (kind, text) pairs")
            return ()
        good = tuple(tuple(e) for e in events
                     if isinstance(e, (tuple, list)) and len(e) == 2 and all(isinstance(x, str) for x in e))
        if len(good) != len(events):
            self._refuse("bad-action", "events are (kind, text) string pairs")
        return good


def _integer(value) -> bool:
    return isinstance(value, Integral) and not isinstance(value, bool)


def _finite_pose(fix: Fix) -> bool:
    """Whether an estimate is what the wire carries: a finite (x, y, z) and heading, and no
    covariance or a finite 4 x 4 one."""
    try:
        position = np.asarray(fix.position, dtype=float)
        heading = float(fix.heading)
        covariance = None if fix.covariance is None else np.asarray(fix.covariance, dtype=float)
    except (TypeError, ValueError):
        return False
    return (position.shape == (3,) and bool(np.isfinite(position).all()) and math.isfinite(heading)
            and (covariance is None or (covariance.shape == (4, 4) and bool(np.isfinite(covariance).all()))))
