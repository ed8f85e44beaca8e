"""The cooperative agent: agents that know where they are share it, and the others localize from
beacons and neighbours together, so the beacons' frame reaches far beyond their range.

The agents stand still. Time runs in cycles: ``beacon_ticks`` ticks listening to each beacon's
channel in turn, then ``message_ticks`` on the shared message ``channel``. Everything heard is
averaged per sender and receiver over the whole run: the beacons' packets (whose coordinates
they announce: ``beacons.coordinates`` or ``beacons.survey``) and the neighbours' data messages, each of which
carries its sender's latest estimate and covariance and what it heard of each of its neighbours
(packets and mean reading at its centre receiver): so each agent knows both directions of every
link it is on, its own readings of a neighbour and the neighbour's readings of it, which measure
the same distance. At the end of every cycle an agent solves for its position from every anchor
it has heard at least ``min_packets`` times (both directions pooled)
(:func:`swarm.core.tracking.localize_cooperatively`: each reading weighted by its noise and by
its anchor's uncertainty); once it has a position it publishes it (an event says which anchors
it used) and shares it in its own messages. Every agent sends, with a position or not, on a fixed
schedule, so that no two share a slot: agent ``i`` of the roster sends in slot ``i mod slots_per_tick`` of every
tick ``t`` with ``t mod P = i div slots_per_tick``, ``P = ceil(agents / slots_per_tick)``.

Only the centre receiver is used (an agent standing still does not know its heading), and the
heading it publishes is 0 with the variance of a uniform angle. With ``cooperate = false`` it
uses the beacons alone: the baseline of ``tools/bench_cooperative.py``.
"""

from __future__ import annotations

import math
import struct

import numpy as np

from swarm.core.estimators import BEACON_ROLES, Fix
from swarm.core.messages import FOREVER, Burst, Inbox, RobotSpec
from swarm.core.programs.api import Action, Program
from swarm.core.programs.common import Accumulator
from swarm.core.scenario import signal_model
from swarm.core.tracking import localize_cooperatively

METHOD = "cooperative"
#: A shared estimate: x, y (m) and the covariance's xx, xy, yy (m^2), little-endian float64; all
#: NaN from an agent with no position yet.
ESTIMATE = struct.Struct("<5d")
#: What an agent heard of one neighbour, at its centre receiver: the neighbour's index in the
#: roster, how many of its packets, and their mean reading.
HEARD = struct.Struct("<HHd")
#: The variance of a heading nobody estimated: uniform on [-pi, pi).
UNKNOWN_HEADING_VARIANCE = math.pi**2 / 3.0


def encode_message(estimate: tuple[np.ndarray, np.ndarray] | None, heard: list[tuple[int, int, float]]) -> bytes:
    """An agent's message: its estimate (or NaNs) and what it heard of each neighbour."""
    position, covariance = estimate if estimate is not None else (np.full(2, np.nan), np.full((2, 2), np.nan))
    head = ESTIMATE.pack(position[0], position[1], covariance[0, 0], covariance[0, 1], covariance[1, 1])
    return head + b"".join(HEARD.pack(index, min(count, 65535), mean) for index, count, mean in heard)


def decode_message(payload: bytes) -> tuple[tuple[np.ndarray, np.ndarray] | None, dict[int, tuple[int, float]]] | None:
    """``(estimate or None, {neighbour index: (packets, mean reading)})`` of a message; None when
    it is no such message."""
    if len(payload) < ESTIMATE.size or (len(payload) - ESTIMATE.size) % HEARD.size:
        return None
    x, y, xx, xy, yy = ESTIMATE.unpack_from(payload)
    estimate = None
    if all(map(math.isfinite, (x, y, xx, xy, yy))):
        estimate = (np.array([x, y]), np.array([[xx, xy], [xy, yy]]))
    heard = {}
    for offset in range(ESTIMATE.size, len(payload), HEARD.size):
        index, count, mean = HEARD.unpack_from(payload, offset)
        if count and math.isfinite(mean):
            heard[index] = (count, mean)
    return estimate, heard


class CooperativeAgent(Program):
    """Localize from beacons and neighbours (module docstring).

    Parameters
    ----------
    spec : RobotSpec
        The robot's spec; its messages must be as loud as the beacons (``messages.tx_power =
        beacons.tx_power``): one radio model ranges both.
    channel : int
        The channel the agents share their estimates on (not a beacon's).
    cycles : int
        Cycles it runs before it is done.
    beacon_ticks, message_ticks : int
        Ticks per beacon, and on the message channel, per cycle.
    min_packets : int
        Packets an anchor must have been heard at the centre receiver to be used.
    cooperate : bool
        Use the neighbours' estimates (false: the beacons alone).
    """

    def __init__(self, spec: RobotSpec, channel: int, cycles: int = 12, beacon_ticks: int = 10,
                 message_ticks: int = 30, min_packets: int = 20, cooperate: bool = True) -> None:
        super().__init__(spec)
        if spec.messages.tx_power != spec.beacons.tx_power:
            raise ValueError("the cooperative agent ranges beacons and messages with one model: "
                             "set messages.tx_power = beacons.tx_power")
        if channel in spec.beacon_channels.values():
            raise ValueError(f"channel {channel} is a beacon's: share estimates on another")
        self.channel, self.cycles, self.min_packets, self.cooperate = channel, cycles, min_packets, cooperate
        self.plan = [spec.beacon_channels[r] for r in BEACON_ROLES for _ in range(beacon_ticks)] + [channel] * message_ticks
        self.model = signal_model(spec.radio, spec.beacons.tx_power)
        self.layout = spec.layout
        slots = spec.slots_per_tick
        self.roster = {name: k for k, name in enumerate(spec.agents)}
        index = self.roster[spec.id]
        self.period, self.send_phase, self.slot = math.ceil(len(spec.agents) / slots), index // slots, index % slots
        self.beacons = {r: Accumulator.empty(self.layout.size) for r in BEACON_ROLES}
        self.neighbours: dict[str, Accumulator] = {}
        self.shared: dict[str, tuple[np.ndarray, np.ndarray]] = {}  # each neighbour's latest estimate
        self.heard_by: dict[str, tuple[int, float]] = {}  # what each neighbour heard of this agent
        self.index = index
        self.estimate: tuple[np.ndarray, np.ndarray] | None = None
        self._rejected = 0

    @property
    def rejected_readings(self) -> int:
        return self._rejected

    def step(self, inbox: Inbox) -> Action | None:
        self._take(inbox)
        tick, length = inbox.tick, len(self.plan)
        if tick >= self.cycles * length:
            return None if inbox.tick <= self.committed_until else Action(done=True, until=FOREVER)
        pose, events = None, ()
        if tick and tick % length == 0:
            pose, events = self._localize()
        if tick <= self.committed_until and pose is None:
            return None
        transmit = ()
        if tick % self.period == self.send_phase:
            transmit = (Burst.message(self.channel, encode_message(self.estimate, self._heard()), self.slot),)
        return Action(listen=self.plan[tick % length], transmit=transmit, until=self._until(tick, transmit != ()),
                      pose=pose, events=events)

    def _until(self, tick: int, sending: bool) -> int:
        """The last tick of this action: this one when sending (a committed burst repeats), else
        up to the next change of channel or the next tick it sends in."""
        if sending:
            return tick
        length = len(self.plan)
        position = tick % length
        end = tick + next((k for k in range(1, length - position) if self.plan[position + k] != self.plan[position]),
                          length - position) - 1
        end = min(end, (tick // length + 1) * length - 1)  # a fix at the end of the cycle
        wait = (self.send_phase - tick) % self.period or self.period
        return min(end, tick + wait - 1)

    def _take(self, inbox: Inbox) -> None:
        """Average what the last tick heard: a beacon's packets, the neighbours' messages."""
        role = next((r for r, ch in self.spec.beacon_channels.items() if ch == inbox.channel), None)
        if role is not None and role in inbox.coordinates:
            self._rejected += self.beacons[role].add(inbox.packets(role=role))
            self.beacons[role].coordinates = inbox.coordinates[role]
        if inbox.channel != self.channel:
            return
        for message in inbox.messages:
            decoded = decode_message(message.payload)
            if decoded is None or message.sender not in self.roster:
                continue
            estimate, heard = decoded
            if estimate is not None:
                self.shared[message.sender] = estimate
            if self.index in heard:
                self.heard_by[message.sender] = heard[self.index]
            accumulator = self.neighbours.setdefault(message.sender, Accumulator.empty(self.layout.size))
            self._rejected += accumulator.add(message.readings[None, :])

    def _heard(self) -> list[tuple[int, int, float]]:
        """What it heard of each neighbour so far, at its centre receiver, for its message."""
        centre, out = self.layout.centre_index, []
        for name, accumulator in sorted(self.neighbours.items()):
            count = int(accumulator.count[centre])
            if count:
                out.append((self.roster[name], count, float(accumulator.total[centre] / count)))
        return out

    def _within_range(self, position: np.ndarray, anchors: np.ndarray, covariances: np.ndarray) -> bool:
        """Whether every anchor it heard lies within the radio's range of ``position`` (give or
        take three of the anchor's standard deviations): a solution that puts one beyond it is
        the mirror image of the true one, or built on a neighbour's bad estimate."""
        reach = self.spec.radio.max_range_m + 3.0 * np.sqrt(np.trace(covariances, axis1=1, axis2=2))
        return bool(np.all(np.hypot(*(anchors - position).T) <= reach))

    def _localize(self) -> tuple[Fix | None, tuple[tuple[str, str], ...]]:
        """Solve from every anchor heard enough; the fix to publish and the event that says
        which anchors it used."""
        centre = self.layout.centre_index
        names, anchors, covariances, means, counts = [], [], [], [], []
        candidates = [(r, a, np.asarray(a.coordinates[:2]) if a.coordinates else None, np.zeros((2, 2)))
                      for r, a in self.beacons.items()]
        if self.cooperate:
            candidates += [(n, a, *self.shared[n]) for n, a in sorted(self.neighbours.items()) if n in self.shared]
        for name, accumulator, position, covariance in candidates:
            observation = accumulator.observation()
            if name in self.heard_by:  # the neighbour's readings of this agent: the same distance
                theirs, their_mean = self.heard_by[name]
                mine = observation.count[centre]
                mean = (observation.mean[centre] * mine + their_mean * theirs) / (mine + theirs) if mine else their_mean
                observation.mean[centre], observation.count[centre] = mean, mine + theirs
            if position is None or observation.count[centre] < self.min_packets:
                continue
            names.append(name)
            anchors.append(position)
            covariances.append(covariance)
            means.append(observation.mean)
            counts.append(observation.count)
        if len(anchors) < 3:
            return None, ()
        found = localize_cooperatively(np.array(anchors), np.array(covariances), np.array(means), np.array(counts),
                                       self.layout, self.model)
        if not found.ok or not self._within_range(found.position, np.array(anchors), np.array(covariances)):
            return None, ()
        self.estimate = (found.position, found.covariance)
        covariance = np.zeros((4, 4))
        covariance[:2, :2] = found.covariance
        covariance[3, 3] = UNKNOWN_HEADING_VARIANCE
        fix = Fix(METHOD, np.array([found.position[0], found.position[1], 0.0]), 0.0, covariance)
        return fix, (("cooperative-fix", f"{self.spec.id} used {', '.join(names)}"),)
