"""The messages between robots and the medium, as plain frozen dataclasses.

Per tick ``k`` the medium sends each robot an :class:`Inbox` (what its radio heard during tick
``k - 1`` and its odometry), and the robot answers with a :class:`Reply` (what it transmits,
which channel it listens to and how it moves during tick ``k``). A robot's :class:`Fix` goes out
on its own pose key. :class:`RobotSpec` is all a robot program is told about the scenario: no
pose, no other robot's position. Robot programs see the :class:`Inbox` and send
:class:`Burst` es (:mod:`swarm.core.programs.api`); the rest is the runtime's.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any, NamedTuple

import numpy as np

from swarm.core.scenario import AgentConfig, BeaconsConfig, ChatterConfig, MessagesConfig, RadioConfig
from swarm.core.estimators import Fix
from swarm.core.geometry import Layout
from swarm.core.rng import name_word

#: ``Inbox.channel`` / ``Reply.channel`` of a robot whose radio listens to nothing.
RADIO_OFF = -1


@dataclass(frozen=True)
class Burst:
    """Packets a robot sends on one channel during one tick, one per slot in ``slots``.

    ``kind`` is ``"beacon"`` (then ``role`` is ``"A"``, ``"B"`` or ``"C"``, ``coordinates`` the
    beacon's global position in metres once its survey fixed it, and ``ranges`` its surveyed
    distances to beacons A, B, C in metres, 0 to itself) or ``"message"``: one packet carrying
    ``payload`` (at most ``messages.max_bytes`` bytes) to every robot tuned to ``channel`` that
    receives it. Make them with :meth:`message` and :meth:`beacon`.
    """

    channel: int
    slots: tuple[int, ...]
    kind: str = "beacon"
    role: str = ""
    coordinates: tuple[float, float, float] | None = None
    ranges: tuple[float, float, float] | None = None
    payload: bytes | None = None

    @classmethod
    def message(cls, channel: int, payload: bytes, slot: int = 0) -> "Burst":
        """A data message: ``payload`` sent in one packet on ``channel``, in slot ``slot`` of the tick."""
        return cls(channel, (slot,), "message", payload=bytes(payload))

    @classmethod
    def beacon(cls, channel: int, slots: tuple[int, ...], role: str,
               coordinates: tuple[float, float, float] | None = None,
               ranges: tuple[float, float, float] | None = None) -> "Burst":
        """Beacon packets of ``role`` (``"A"``, ``"B"``, ``"C"``) in ``slots`` on ``channel``: only
        the robot holding that role may send them (the medium counts any other as impersonation)."""
        return cls(channel, tuple(slots), "beacon", role, coordinates, ranges)


@dataclass(frozen=True)
class Reply:
    """A robot's answer for tick ``tick``: its actions during that tick.

    ``command`` is ``(v, omega)`` in m/s and rad/s; ``fixes`` counts the fixes it has made;
    ``done`` says it has finished its protocol. ``until`` is a commitment: the same channel,
    bursts and command stand for every tick up to and including ``until`` (a beacon serving,
    an agent averaging packets it knows cannot complete sooner, or driving a straight segment).
    The medium then needs no reply from it before ``until + 1`` and sends it the inboxes of
    those ticks in one batch; a change of membership cancels every commitment.
    """

    robot: str
    tick: int
    channel: int = RADIO_OFF
    bursts: tuple[Burst, ...] = ()
    command: tuple[float, float] = (0.0, 0.0)
    fixes: int = 0
    done: bool = False
    until: int = -1

    @property
    def committed_until(self) -> int:
        """The last tick this reply covers (at least its own)."""
        return max(self.until, self.tick)

    def acts_as(self, other: "Reply") -> bool:
        """True when this reply does on air and on the ground what ``other`` does."""
        return (self.channel, self.bursts, self.command) == (other.channel, other.bursts, other.command)


#: ``Reply.until`` of a reply that stands until something changes the swarm.
FOREVER = 2**62

#: The medium's status once a run has ended: ``finished`` (every live agent made its fixes),
#: ``incomplete`` (``max_ticks`` came first) or ``aborted`` (stopped, or no agent left).
END_STATES = ("finished", "incomplete", "aborted")


class Source(NamedTuple):
    """A run of consecutive packets in an Inbox from one burst: who sent them, its beacon role
    (``""`` for a message), how many packets, and a message's payload (None for beacon packets)."""

    sender: str
    role: str
    count: int
    payload: bytes | None = None


class Message(NamedTuple):
    """A data message a robot received: who sent it (the id its packet carries), its payload,
    and its reading at each of the receiver's antennas, ``(receivers,)`` in the radio model's
    unit (linear power for ``webots``, dBm for ``log-distance``)."""

    sender: str
    payload: bytes
    readings: np.ndarray


@dataclass(frozen=True, init=False)
class Inbox:
    """What a robot's radio and odometry gave it during the tick before ``tick``: what a robot
    program's ``step`` is handed to decide tick ``tick``.

    ``channel`` is the channel its radio was tuned to (:data:`RADIO_OFF` for none).
    ``readings[i, j]`` is packet ``i``'s reading at receiver ``j`` of the robot's layout, in the
    radio model's unit (linear power for ``webots``, dBm for ``log-distance``), each packet as the
    receiver reported it. The packets come in runs, one per burst heard, described by ``sources``
    in order: the sender id each packet carries, its beacon role and, for a data message, its
    payload. :meth:`packets`, :meth:`mean` and :attr:`messages` read them by sender or role.
    ``coordinates`` and ``ranges`` hold what beacons announced in those packets, per role
    (global frame, metres). ``odometry`` is the noisy ``(distance m, heading change rad)`` the
    robot's wheels measured over that tick. ``lost`` names the robots that left the swarm since
    the last inbox (the network tells everyone at the same tick).

    Example: the mean reading per receiver of beacon A's packets, and the messages heard::

        mean, count = inbox.mean(role="A")
        for message in inbox.messages:
            print(message.sender, message.payload, message.readings)
    """

    tick: int
    channel: int = RADIO_OFF
    sources: tuple[Source, ...] = ()
    readings: np.ndarray = field(default_factory=lambda: np.zeros((0, 0)))
    coordinates: dict[str, tuple[float, float, float]] = field(default_factory=dict)
    ranges: dict[str, tuple[float, float, float]] = field(default_factory=dict)
    odometry: tuple[float, float] = (0.0, 0.0)
    lost: tuple[str, ...] = ()

    def __init__(
        self,
        tick: int,
        channel: int = RADIO_OFF,
        sources: tuple[Source, ...] = (),
        readings: np.ndarray | None = None,
        coordinates: dict[str, tuple[float, float, float]] | None = None,
        ranges: dict[str, tuple[float, float, float]] | None = None,
        odometry: tuple[float, float] = (0.0, 0.0),
        lost: tuple[str, ...] = (),
    ) -> None:
        # The generated frozen __init__ sets each field through object.__setattr__; one update of
        # the instance dict costs half as much, and the medium builds an Inbox per robot per tick.
        # ``None`` stands for the fields' default factories (a fresh empty array or dict).
        vars(self).update(
            tick=tick,
            channel=channel,
            sources=sources,
            readings=np.zeros((0, 0)) if readings is None else readings,
            coordinates={} if coordinates is None else coordinates,
            ranges={} if ranges is None else ranges,
            odometry=odometry,
            lost=lost,
        )

    def packets(self, sender: str | None = None, *, role: str | None = None) -> np.ndarray:
        """Per-packet readings ``(packets, receivers)`` of the packets from ``sender`` (a robot
        id) or from the beacon holding ``role`` (``"A"``, ``"B"``, ``"C"``); all packets when
        neither is given. Messages are packets too (see :attr:`messages` for their payloads).
        Readings are in the radio model's unit; a reading can be NaN when the radio was fed one."""
        readings = self.readings
        if sender is None and role is None:
            return readings
        rows, start = [], 0
        for source in self.sources:
            if (sender is None or source.sender == sender) and (role is None or source.role == role):
                rows.append(readings[start:start + source.count])
            start += source.count
        if not rows:
            return readings[:0]
        return rows[0] if len(rows) == 1 else np.concatenate(rows)

    def mean(self, sender: str | None = None, *, role: str | None = None) -> tuple[np.ndarray, np.ndarray]:
        """Per receiver, the mean of the finite readings of :meth:`packets` and how many there
        were: ``(mean (receivers,), count (receivers,))``; the mean is NaN where the count is 0."""
        block = self.packets(sender, role=role)
        finite = np.isfinite(block)
        count = finite.sum(axis=0)
        with np.errstate(invalid="ignore", divide="ignore"):
            mean = np.where(finite, block, 0.0).sum(axis=0) / count
        return np.where(count > 0, mean, np.nan), count

    @property
    def senders(self) -> tuple[str, ...]:
        """The sender id each packet carries, one per row of :attr:`readings`."""
        return tuple(s.sender for s in self.sources for _ in range(s.count))

    @property
    def messages(self) -> tuple[Message, ...]:
        """The data messages heard, in the order they were on air."""
        found, start = [], 0
        for source in self.sources:
            if source.payload is not None:
                found.extend(Message(source.sender, source.payload, self.readings[i]) for i in range(start, start + source.count))
            start += source.count
        return tuple(found)


@dataclass(frozen=True)
class RobotSpec:
    """What a robot program is told: its identity, radio, receivers and protocol.

    Built by :func:`swarm.core.programs.robot_spec`; it holds no ground truth. ``beacon_ids`` maps
    each beacon role to the robot holding it and ``agents`` lists the agents: the roster a real
    swarm would share, with no positions. ``dt_s`` is the tick in seconds, ``channels`` the
    channels a robot may tune to and send on, ``slots_per_tick`` the packet slots of a tick,
    ``agent.motion`` the motors' limits (``speed_mps``, ``turn_rate_rps``), ``messages`` the data
    messages' size limit. ``program`` is the robot program it runs (``module:Class``, or
    ``/path/file.py:Class``) and ``params`` the keyword arguments its constructor is given;
    a ``step`` that runs longer than ``step_timeout_s`` (wall clock) is taken for hung.
    """

    id: str
    role: str
    receiver_names: tuple[str, ...]
    receiver_positions: tuple[tuple[float, float, float], ...]
    seed: int
    dt_s: float
    slots_per_tick: int
    channels: tuple[int, ...]
    beacon_channels: dict[str, int]
    beacon_ids: dict[str, str]
    agents: tuple[str, ...]
    radio: RadioConfig
    beacons: BeaconsConfig
    agent: AgentConfig
    chatter: ChatterConfig
    messages: MessagesConfig = field(default_factory=MessagesConfig)
    channel: int | None = None
    program: str = ""
    params: dict[str, Any] = field(default_factory=dict)
    step_timeout_s: float = 10.0

    @property
    def layout(self) -> Layout:
        """The robot's receiver layout."""
        return Layout(self.receiver_names, self.receiver_positions)

    def random(self, name: str = "program") -> np.random.Generator:
        """A numpy random generator of this run and robot, seeded from ``(seed, id, name)``: the
        same draws in ``swarm launch`` and ``swarm batch``, as a program is stepped on the same
        inboxes in the same order in both."""
        return np.random.default_rng([self.seed, name_word(self.id), name_word(name)])


@dataclass(frozen=True)
class PublishedFix:
    """A fix as a robot publishes it: which fix, at which tick, and the estimate."""

    robot: str
    tick: int
    index: int
    fix: Fix
