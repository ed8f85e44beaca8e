"""The robot-program API: what a program is handed each tick, and what it answers.

A robot program is a class. The runtime makes one per robot, ``Program(spec, **params)``, with
the robot's :class:`~swarm.core.messages.RobotSpec` and the scenario's ``params`` table, and
then calls ``step(inbox)`` once per tick, in tick order, in ``swarm launch`` (one process per
robot) and in ``swarm batch`` alike::

    import swarm

    class Listener(swarm.Program):
        # Listens to beacon A for a second, then says how strong it was.

        def step(self, inbox: swarm.Inbox) -> swarm.Action:
            mean, count = inbox.mean(role="A")
            if inbox.tick == 100:
                return swarm.Action(done=True, events=[("heard", f"A at {mean[0]:.3g}")])
            return swarm.Action(listen=self.spec.beacon_channels["A"])

The :class:`~swarm.core.messages.Inbox` holds all the robot can know of tick ``k - 1``: its
receivers' readings per packet with each packet's sender id, the data messages it heard with
their readings, what beacons announced, its odometry, the robots that left. The
:class:`Action` says what the robot does during tick ``k``: the channel it listens to, the
packets it sends (:meth:`~swarm.core.messages.Burst.message`, or a beacon's), its motion
command, a pose estimate to publish, and how long all that stands (``until``).

Commitments make a swarm fast: a program that knows it will do the same for the next ticks
(stand and listen until it has enough packets, drive a straight segment, serve as a beacon)
says ``until=k + n``; the medium then needs no answer from it before tick ``k + n + 1`` and
sends the inboxes of those ticks in one batch. ``step`` is still called on every one of them, to
collect what they carry, and answers ``None`` (its last action again), ``Action(keep=True,
events=...)`` to say something meanwhile, or the same action. A
program that commits to nothing answers every tick, which is correct but slower. A change of
membership (an inbox whose ``lost`` is not empty) cancels every commitment, so that robots can
react to it.

Nothing in a program may read a clock or any shared state: the same inboxes must give the same
actions, which is what makes ``swarm launch`` and ``swarm batch`` agree bit for bit. Draw random
numbers from :attr:`Program.random`.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from swarm.core.estimators import Fix
from swarm.core.messages import Burst, Inbox, RobotSpec


@dataclass(frozen=True)
class Action:
    """What a robot does during one tick.

    Parameters
    ----------
    listen : int or None
        The channel its radio listens to (one of ``spec.channels``), None for none; what it
        hears arrives in the next inbox.
    drive : (float, float)
        The motion command ``(v m/s, omega rad/s)``, within ``spec.agent.motion.speed_mps`` and
        ``turn_rate_rps``; the robot moves as a unicycle over the tick (``x += v dt cos h``,
        ``y += v dt sin h``, ``h += omega dt``).
    transmit : tuple of Burst
        What it sends: :meth:`Burst.message` (data, to every robot tuned to that channel that
        receives it) or, for the robot holding a beacon role, :meth:`Burst.beacon`. At most
        ``spec.slots_per_tick`` packets, one per slot.
    pose : Fix or None
        A pose estimate to publish (global frame: metres, radians; a 4 x 4 covariance over x, y,
        z, heading when it has one). The runtime scores it against the truth and records it.
    until : int or None
        The last tick this action stands for (see the module docstring); None: this tick only.
    done : bool
        It has finished its task; a run ends when every agent's program is done.
    events : tuple of (str, str)
        ``(kind, text)`` pairs for the run's log and recording.
    keep : bool
        Keep doing what the last action said (its listen, transmit, drive, until and done) and
        take only ``pose`` and ``events`` from this one: how a program publishes within a
        commitment. ``None`` is ``Action(keep=True)``.

    An action the robot cannot carry out is refused and counted as a rejection of that robot
    (listed in the launch summary): an unknown channel, a command beyond the motors' limits or
    not finite, a message over ``spec.messages.max_bytes``, packets in slots out of range or
    twice in one, a changed action within a commitment. The rest of the action still happens.
    """

    listen: int | None = None
    drive: tuple[float, float] = (0.0, 0.0)
    transmit: tuple[Burst, ...] = ()
    pose: Fix | None = None
    until: int | None = None
    done: bool = False
    events: tuple[tuple[str, str], ...] = ()
    keep: bool = False


class Program:
    """The base class of robot programs (module docstring).

    Subclasses define :meth:`step`; a constructor that takes params calls
    ``super().__init__(spec)`` first. Attributes: :attr:`spec` (the robot's
    :class:`~swarm.core.messages.RobotSpec`), :attr:`random` (a numpy generator seeded for this
    run and robot) and :attr:`committed_until`, which the runtime keeps: the last tick the
    robot's current action stands for (-1 when none; a change of membership resets it), so that
    ``if inbox.tick <= self.committed_until: return None`` is all a program needs to keep its
    commitments.
    """

    def __init__(self, spec: RobotSpec) -> None:
        self.spec = spec
        self.committed_until = -1
        self._random: np.random.Generator | None = None

    @property
    def random(self) -> np.random.Generator:
        """This robot's random generator: the same draws in every runtime (see
        :meth:`RobotSpec.random`)."""
        if self._random is None:
            self._random = self.spec.random()
        return self._random

    @property
    def rejected_readings(self) -> int:
        """Readings this program could not use (not finite, or of another layout's shape),
        reported with the robot's rejections; programs that check readings count them here."""
        return 0

    def step(self, inbox: Inbox) -> Action | None:
        """Decide tick ``inbox.tick`` from what the robot heard during the tick before.

        Returns the tick's :class:`Action`; ``None`` repeats its last action (on the first tick:
        no action, the robot still and its radio off)."""
        raise NotImplementedError
