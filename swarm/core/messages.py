"""The messages between robots and the medium, as plain frozen dataclasses.

Per tick ``k`` the medium sends each robot an :class:`Inbox` (what its radio heard during tick
``k - 1`` and its odometry), and the robot answers with a :class:`Reply` (what it transmits,
which channel it listens to and how it moves during tick ``k``). A robot's :class:`Fix` goes out
on its own pose key. :class:`RobotSpec` is all a robot program is told about the scenario: no
pose, no other robot's position.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import NamedTuple

import numpy as np

from swarm.core.scenario import AgentConfig, BeaconsConfig, ChatterConfig, RadioConfig
from swarm.core.estimators import Fix
from swarm.core.geometry import Layout

#: ``Inbox.channel`` / ``Reply.channel`` of a robot whose radio listens to nothing.
RADIO_OFF = -1


@dataclass(frozen=True)
class Burst:
    """Packets a robot sends on one channel during one tick, one per slot in ``slots``.

    ``kind`` is ``"beacon"`` (then ``role`` is ``"A"``, ``"B"`` or ``"C"``, ``coordinates`` the
    beacon's global position once its survey fixed it, and ``ranges`` its surveyed distances to
    beacons A, B, C in metres, 0 to itself) or ``"chatter"``.
    """

    channel: int
    slots: tuple[int, ...]
    kind: str = "beacon"
    role: str = ""
    coordinates: tuple[float, float, float] | None = None
    ranges: tuple[float, float, float] | None = None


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
    (``""`` for chatter) and how many packets."""

    sender: str
    role: str
    count: int


@dataclass(frozen=True, init=False)
class Inbox:
    """What a robot's radio and odometry gave it for the tick before ``tick``.

    ``readings[i, j]`` is packet ``i``'s reading at receiver ``j`` of the robot's layout; the
    packets come in runs, one per burst heard, described by ``sources`` in order (a run is the
    unit of the hot path: robots look at runs, never at single packets). ``coordinates`` and
    ``ranges`` hold what beacons announced in those packets, per role. ``odometry`` is the noisy
    ``(distance m, heading change rad)`` the robot's wheels measured. ``lost`` names the robots
    that left the swarm since the last inbox (the network tells everyone at the same tick).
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


@dataclass(frozen=True)
class RobotSpec:
    """What a robot program is told: its identity, radio, receivers and protocol.

    Built by :func:`swarm.core.programs.robot_spec`; it holds no ground truth. ``beacon_ids`` maps
    each beacon role to the robot holding it and ``agents`` lists the agents: the roster a real
    swarm would share, with no positions.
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
    channel: int | None = None

    @property
    def layout(self) -> Layout:
        """The robot's receiver layout."""
        return Layout(self.receiver_names, self.receiver_positions)


@dataclass(frozen=True)
class PublishedFix:
    """A fix as a robot publishes it: which fix, at which tick, and the estimate."""

    robot: str
    tick: int
    index: int
    fix: Fix
