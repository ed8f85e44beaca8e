"""Radio models: mean received power, per-packet noise, ranging, and cross-talk reception.

Two signal models share one interface:

- :class:`WebotsModel` (default, the seed paper's simulator): ``S = P / d**2`` and each packet's
  reading is ``S * (1 + sigma * n)`` with ``n ~ N(0, 1)`` (Webots ``signalStrengthNoise``: the
  standard deviation is proportional to the signal). Readings are linear power.
- :class:`LogDistanceModel`: ``RSSI = P0 - 10 * eta * log10(d / d0) + sigma_dB * n`` in dBm
  (log-distance path loss with log-normal shadowing, drawn per packet).

A receiver's reading is the *total* in-channel power during the packet (RSSI is a power meter):
co-channel transmissions that overlap it in time (same tick and slot) add their power, adjacent
channels leak ``adjacent_leak`` of theirs. Readings are averaged per receiver over ``K`` packets
in the model's own unit (linear for Webots, dBm for log-distance) and turned into a range with
:meth:`range_from_reading`.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass

import numpy as np

from swarm.core.geometry import paired_distances, pairwise_distances
from swarm.core.rng import Stream, hash_words, normal

_LN10 = np.log(10.0)


@dataclass(frozen=True)
class WebotsModel:
    """Inverse-square signal with relative Gaussian noise (Webots Receiver semantics).

    Parameters
    ----------
    power : float
        Emitter power ``P`` (linear); ``S = P / d**2`` at distance ``d`` metres.
    sigma : float
        Relative noise: a packet reads ``S * (1 + sigma * n)``, ``n ~ N(0, 1)``.
    """

    power: float = 1.0
    sigma: float = 0.1

    def mean_power(self, distance: np.ndarray) -> np.ndarray:
        """Noise-free received power ``P / d**2`` (linear)."""
        return self.power / np.square(distance)

    def measure(self, total_power: np.ndarray, normals: np.ndarray) -> np.ndarray:
        """Per-packet readings ``S_total * (1 + sigma * n)``; linear, may be <= 0 at high sigma."""
        return total_power * (1.0 + self.sigma * normals)

    def reading_moments(self, distance: np.ndarray, packets: int | np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Mean and standard deviation of the mean of ``K`` packets' readings at ``distance``
        (m): ``N(S, (sigma S)^2 / K)`` with ``S = P / d^2`` (linear)."""
        s = self.mean_power(distance)
        return s, self.sigma * s / np.sqrt(packets)

    def range_from_reading(self, reading: np.ndarray) -> np.ndarray:
        """Invert a mean reading: ``d = sqrt(P / S)``; only valid for ``S > 0``."""
        return np.sqrt(self.power / reading)

    def valid_reading(self, reading: np.ndarray) -> np.ndarray:
        """Mask of mean readings that can be inverted (finite and > 0)."""
        return np.isfinite(reading) & (reading > 0.0)

    def range_information(self, distance: np.ndarray, packets: int | np.ndarray) -> np.ndarray:
        """Fisher information about ``d`` in the mean of ``K`` packets, in 1/m^2.

        The mean reading is ``N(S, sigma^2 S^2 / K)``; with mean and variance both functions of
        ``d`` the Gaussian Fisher information is ``(S'/S)^2 (K / sigma^2 + 2)`` with
        ``S'/S = -2 / d``.
        """
        return (4.0 / np.square(distance)) * (np.asarray(packets) / self.sigma**2 + 2.0)


@dataclass(frozen=True)
class LogDistanceModel:
    """Log-distance path loss with log-normal shadowing, in dBm.

    Parameters
    ----------
    p0_dbm : float
        Received power at the reference distance, dBm.
    d0_m : float
        Reference distance, metres.
    exponent : float
        Path-loss exponent ``eta`` (2 in free space).
    sigma_db : float
        Shadowing standard deviation per packet, dB.
    """

    p0_dbm: float = -40.0
    d0_m: float = 1.0
    exponent: float = 2.0
    sigma_db: float = 4.0

    def mean_power(self, distance: np.ndarray) -> np.ndarray:
        """Noise-free received power in mW: ``10 ** ((P0 - 10 eta log10(d / d0)) / 10)``."""
        return 10.0 ** (self.p0_dbm / 10.0) * (np.asarray(distance) / self.d0_m) ** (-self.exponent)

    def measure(self, total_power: np.ndarray, normals: np.ndarray) -> np.ndarray:
        """Per-packet readings in dBm: ``10 log10(P_total) + sigma_dB * n``."""
        return 10.0 * np.log10(total_power) + self.sigma_db * normals

    def reading_moments(self, distance: np.ndarray, packets: int | np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Mean and standard deviation of the mean of ``K`` packets' readings at ``distance``
        (m): ``N(P0 - 10 eta log10(d / d0), sigma_dB^2 / K)`` in dBm."""
        mu = self.p0_dbm - 10.0 * self.exponent * np.log10(np.asarray(distance) / self.d0_m)
        return mu, np.broadcast_to(self.sigma_db / np.sqrt(packets), np.shape(mu))

    def range_from_reading(self, reading: np.ndarray) -> np.ndarray:
        """Invert a mean reading: ``d = d0 * 10 ** ((P0 - RSSI) / (10 eta))``."""
        return self.d0_m * 10.0 ** ((self.p0_dbm - np.asarray(reading)) / (10.0 * self.exponent))

    def valid_reading(self, reading: np.ndarray) -> np.ndarray:
        """Mask of mean readings that can be inverted (finite; any dBm value is a power)."""
        return np.isfinite(reading)

    def range_information(self, distance: np.ndarray, packets: int | np.ndarray) -> np.ndarray:
        """Fisher information about ``d`` in the mean of ``K`` dBm readings, in 1/m^2.

        ``d mu / d d = -10 eta / (d ln 10)`` and the mean has variance ``sigma_dB^2 / K``.
        """
        slope = 10.0 * self.exponent / (np.asarray(distance) * _LN10)
        return np.square(slope) * np.asarray(packets) / self.sigma_db**2


RadioModel = WebotsModel | LogDistanceModel


@dataclass(frozen=True)
class Channels:
    """How transmissions couple into a receiver and when they are lost.

    Parameters
    ----------
    adjacent_leak : float
        Fraction of a transmission's power that reaches a receiver tuned one channel away.
    max_range_m : float
        Packets whose emitter is farther than this from the receiving robot's centre are not
        received at all.
    loss_probability : float
        Probability that a packet is lost at a receiving robot, independently per robot.
    sir_threshold_db : float or None
        When set, a packet whose signal-to-interference ratio (averaged over the robot's
        receivers) is below this many dB is lost.
    """

    adjacent_leak: float = 0.0
    max_range_m: float = float("inf")
    loss_probability: float = 0.0
    sir_threshold_db: float | None = None


@dataclass(frozen=True)
class Transmissions:
    """All packets on air during one tick, one row per packet.

    ``sender`` indexes the robots of the :class:`Receivers` passed alongside (or -1 for an
    emitter that is no robot); ``sender_key`` is the stable 64-bit key of the sender's id that
    keys the noise streams; ``slot`` is the packet's time slot within the tick: packets overlap
    in time exactly when they share a slot.
    """

    position: np.ndarray  # (T, 3) metres
    channel: np.ndarray  # (T,) int
    slot: np.ndarray  # (T,) int
    power: np.ndarray  # (T,) relative transmit power (linear factor)
    sender: np.ndarray  # (T,) int
    sender_key: np.ndarray  # (T,) uint64


@dataclass(frozen=True)
class Receivers:
    """Every receiver of every listening robot, flattened to one row per receiver.

    ``owner`` gives the robot index of each receiver row and ``index`` its position in that
    robot's layout; ``channel`` is the channel each robot is tuned to (-1: radio off).

    ``link_state``, optional, (N, N), is ``rssi.state(robot_key[s], robot_key[r])`` for every
    sender robot ``s`` and receiving robot ``r``, made from the ``rssi`` stream passed to
    :func:`receive` with these receivers: the first two words of every packet's noise key,
    which never change for a fixed set of robots, hashed once instead of every tick. It is used
    only when every packet's sender is one of these robots, whose ``robot_key`` must then be
    the packet's ``sender_key`` (as :class:`~swarm.core.world.World` builds them).
    """

    position: np.ndarray  # (Q, 3) metres
    owner: np.ndarray  # (Q,) int robot index
    index: np.ndarray  # (Q,) int receiver index within the robot's layout
    centre: np.ndarray  # (N, 3) each robot's centre
    channel: np.ndarray  # (N,) int
    robot_key: np.ndarray  # (N,) uint64
    link_state: np.ndarray | None = None  # (N, N) uint64


@dataclass(frozen=True)
class Deliveries:
    """Packets received during one tick: pair ``p`` is packet ``packet[p]`` at robot ``robot[p]``.

    Pairs come sorted by robot, then by packet. ``readings`` holds, pair after pair, one reading
    per receiver of the pair's robot in layout order, so a robot's block reshapes to
    ``(its packets, its receivers)``; ``offset[p]`` is where pair ``p``'s readings start. Read
    with a block of ticks' noise (:func:`read_powers`), ``readings`` has a row per tick.
    """

    robot: np.ndarray  # (D,) int
    packet: np.ndarray  # (D,) int
    readings: np.ndarray  # (E,) with E = sum of the receiver counts of the pairs' robots, or (ticks, E)
    offset: np.ndarray  # (D + 1,) int


#: Distance floor in metres: a receiver inside an emitter would read infinite power.
MIN_DISTANCE_M = 1e-3


@dataclass(frozen=True)
class DeliveryPlan:
    """Who receives which packet during one tick, and each reading's noise key: the part of
    :func:`receive` that needs no power computed, made by :func:`plan_deliveries`.

    ``robot``, ``packet`` and ``offset`` are the delivered pairs as in :class:`Deliveries`
    (before the SIR threshold, which needs the powers). One entry per reading follows, pair
    after pair: ``entry_pair``, ``entry_row`` (receiver row), ``entry_packet`` and
    ``entry_slot`` (the packet's slot), and ``noise_state``, the reading's noise key
    ``(sender, robot, receiver index)`` hashed into the ``rssi`` stream, to continue with
    ``(tick, slot)``. ``isolated``: no packet can add power to another's reading (no adjacent
    leak, no two packets in one slot on one channel); otherwise ``coupling`` (robots x packets)
    holds the power fraction each robot's receivers take of each packet, and ``slot_rank`` and
    ``n_slots`` the packets' slots ranked among those on air.

    ``reusable``: the plan holds for every tick and every pose with the same listeners (the
    receivers' ``channel``) and the same packets' senders, channels and slots, because no
    packet can be lost at random or out of range. A caller that keeps it, as
    :class:`~swarm.core.world.World` does, skips planning while those stay the same.
    """

    robot: np.ndarray  # (D,) int
    packet: np.ndarray  # (D,) int
    offset: np.ndarray  # (D + 1,) int
    per_pair: np.ndarray  # (D,) int: readings of each pair (its robot's receiver count)
    entry_pair: np.ndarray  # (E,) int
    entry_row: np.ndarray  # (E,) int
    entry_packet: np.ndarray  # (E,) int
    entry_slot: np.ndarray  # (E,) int
    noise_state: np.ndarray  # (E,) uint64
    isolated: bool
    reusable: bool
    coupling: np.ndarray | None = None  # (N, T) float, when not isolated
    slot_rank: np.ndarray | None = None  # (T,) int, when not isolated
    n_slots: int = 0

    def noise(self, first_tick: int, ticks: int = 1) -> np.ndarray:
        """The readings' standard normal noise draws at ``ticks`` consecutive ticks from
        ``first_tick``, (ticks, E): row ``k`` is ``rssi.normal(sender, robot, index,
        first_tick + k, slot)`` per entry. Each draw depends on its own key alone, so a block
        drawn at once holds the bits of its rows drawn one tick at a time."""
        tick = np.arange(first_tick, first_tick + ticks)[:, None]
        return normal(tick, self.entry_slot[None, :], state=self.noise_state[None, :])


def receive(
    model: RadioModel,
    channels: Channels,
    tx: Transmissions,
    rx: Receivers,
    tick: int,
    rssi: Stream,
    loss: Stream,
) -> Deliveries:
    """Compute every reading of one tick, vectorized over receivers x packets (over the
    delivered pairs only, when no packet can add power to another's reading).

    A robot receives a packet when it is tuned to the packet's channel, is not its sender, is
    within ``max_range_m``, and the packet survives random loss and the SIR threshold. Its
    reading at each receiver is the noisy total in-channel power of the packet's slot::

        P[q, t]   = coupling(q, t) * power[t] * mean_power(|rx_q - tx_t|)
        total[q, t] = sum over t' in slot(t) of P[q, t']
        reading   = model.measure(total, n),  n = rssi.normal(sender, robot, index, tick, slot)

    with ``coupling`` 1 on channel, ``adjacent_leak`` one channel away, else 0, and a robot's own
    transmissions excluded. Noise is keyed by the link and the packet, never by array position,
    and each slot total is summed in a canonical (ascending) order, so readings are bit-identical
    whatever the order of the rows and whichever unrelated robots exist.

    This is :func:`read_deliveries` of :func:`plan_deliveries`: a caller that keeps a
    ``reusable`` plan while its listeners and packets stay the same gets the same readings.
    """
    plan = plan_deliveries(channels, tx, rx, tick, rssi, loss)
    return read_deliveries(model, channels, plan, tx, rx, tick)


def plan_deliveries(channels: Channels, tx: Transmissions, rx: Receivers, tick: int, rssi: Stream, loss: Stream) -> DeliveryPlan:
    """Which robot receives which packet at which receivers, and the readings' noise keys
    (:class:`DeliveryPlan`); ``tick`` and the poses count only if packets can be lost at
    random or out of range."""
    n_tx = len(tx.channel)
    n_robots = len(rx.channel)
    reusable = _reusable_plans(channels)
    if n_tx == 0 or n_robots == 0:
        empty = np.zeros(0, dtype=np.intp)
        return DeliveryPlan(empty, empty, np.zeros(1, dtype=np.intp), empty, empty, empty, empty, empty,
                            np.zeros(0, dtype=np.uint64), True, reusable)

    # Which robot gets which packet (before loss): tuned to its channel, not its own, in range.
    hears, delta = _hearing(tx, rx)
    wanted = (delta == 0) & hears
    if channels.max_range_m < np.inf:  # an unlimited range needs no centre distances
        wanted &= pairwise_distances(rx.centre, tx.position) <= channels.max_range_m
    if channels.loss_probability > 0.0:
        draws = loss.uniform(tx.sender_key[None, :], rx.robot_key[:, None], tick, tx.slot[None, :])
        wanted &= draws >= channels.loss_probability
    robot_idx, packet_idx = np.nonzero(wanted)

    # One entry per (delivered pair, receiver of that pair's robot), pair-major; a robot's
    # receiver rows are contiguous, so entry k of a pair is row start[robot] + k.
    rx_count = np.bincount(rx.owner, minlength=n_robots)
    rx_start = np.cumsum(rx_count) - rx_count
    per_pair = rx_count[robot_idx]
    offset, entry_pair = _laid_out(per_pair)
    entry_row = np.repeat(rx_start[robot_idx] - offset[:-1], per_pair) + np.arange(offset[-1])
    entry_packet = packet_idx[entry_pair]
    entry_slot = tx.slot[entry_packet]

    # The noise key (sender, robot, receiver index, tick, slot) up to the index: only the tick
    # changes from one tick to the next.
    entry_robot = rx.owner[entry_row]
    if rx.link_state is not None and tx.sender.min() >= 0:  # every sender is one of the robots
        link = rx.link_state.take(tx.sender[entry_packet] * n_robots + entry_robot)
        noise_state = hash_words(rx.index[entry_row], state=link)
    else:
        noise_state = rssi.state(tx.sender_key[entry_packet], rx.robot_key[entry_robot], rx.index[entry_row])

    pairs = (robot_idx, packet_idx, offset, per_pair, entry_pair, entry_row, entry_packet, entry_slot, noise_state)
    return _plan_of(channels, tx, rx, pairs, reusable, (hears, delta))


def _laid_out(per_pair: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Where each pair's entries start, (D + 1,), and each entry's pair, (E,), for pairs of
    ``per_pair`` entries each, laid out pair after pair."""
    offset = np.zeros(len(per_pair) + 1, dtype=np.intp)
    np.cumsum(per_pair, out=offset[1:])
    return offset, np.repeat(np.arange(len(per_pair)), per_pair)


def _reusable_plans(channels: Channels) -> bool:
    """Whether plans under ``channels`` hold for every tick and pose: no packet can be lost at
    random or out of range (:attr:`DeliveryPlan.reusable`)."""
    return channels.loss_probability == 0.0 and not channels.max_range_m < np.inf


def _hearing(tx: Transmissions, rx: Receivers) -> tuple[np.ndarray, np.ndarray]:
    """``hears`` (the robot listens and is not the packet's sender: it gates the power a packet
    adds to a reading) and ``delta`` (how many channels apart robot and packet are), (N, T)."""
    hears = (rx.channel >= 0)[:, None] & (np.arange(len(rx.channel))[:, None] != tx.sender)
    return hears, np.abs(rx.channel[:, None] - tx.channel)


def _plan_of(channels: Channels, tx: Transmissions, rx: Receivers, pairs: tuple, reusable: bool,
             hearing: tuple[np.ndarray, np.ndarray] | None = None) -> DeliveryPlan:
    """The plan of ``pairs`` (its fields from ``robot`` to ``noise_state``), with what the slot
    sums need unless the packets are isolated; ``hearing`` is :func:`_hearing`, if known."""
    # With no leak, a slot's total at a receiver holds only the packets on its robot's channel;
    # when no two packets share a slot and a channel that is the delivered packet alone, every
    # other term of the slot sum being an exact 0.0 (zero coupling times a finite power), so
    # ``total = 0.0 + P = P`` bit for bit. Then only the delivered entries' powers are needed:
    # no receivers x packets power matrix and no per-row sort.
    if channels.adjacent_leak == 0.0 and _no_shared_slot(tx.slot, tx.channel):
        return DeliveryPlan(*pairs, True, reusable)
    # Coupling 1 on channel, adjacent_leak one channel away, 0 beyond, and 0 where the robot
    # does not hear the packet at all.
    hears, delta = _hearing(tx, rx) if hearing is None else hearing
    coupling = np.array([1.0, channels.adjacent_leak, 0.0])[np.minimum(delta, 2)] * hears
    slot_rank, n_slots = _slot_ranks(tx.slot)
    return DeliveryPlan(*pairs, False, reusable, coupling, slot_rank, n_slots)


class DeliveryPlanner:
    """Delivery plans for one set of packets on air while robots tune in and out.

    A reusable plan is made of each listening robot's share, pair after pair: the packets on
    its channel but its own, with its readings' rows and noise keys. A share depends on the
    robot and its channel alone, so the planner keeps every share it makes, and a plan makes
    only those of robots tuned to a channel for the first time: agents that listen to the
    beacons in turn find theirs made. Its first plan is made whole and shared out only when a
    second is asked for: packets that change every tick (chatter) cost no more than fresh
    plans. A planner holds for the packets' senders, channels and slots and the receivers it
    first plans for; its caller makes a new one when those change (receivers' channels and
    everyone's positions and powers may). A plan that is not reusable
    (:class:`DeliveryPlan`) is made afresh by :func:`plan_deliveries`.
    """

    def __init__(self, channels: Channels, rssi: Stream, loss: Stream) -> None:
        self.channels, self.rssi, self.loss = channels, rssi, loss
        self._reusable = _reusable_plans(channels)
        # (robot, channel) -> packet, per_pair, entry_row, entry_packet, entry_slot, noise_state
        self._shares: dict[tuple[int, int], tuple[np.ndarray, ...]] = {}
        self._first: tuple[DeliveryPlan, np.ndarray] | None = None  # and its channels: not shared out yet

    def plan(self, tx: Transmissions, rx: Receivers, tick: int) -> DeliveryPlan:
        """:func:`plan_deliveries` ``(channels, tx, rx, tick, rssi, loss)``, bit for bit."""
        if not self._reusable or len(tx.channel) == 0 or (not self._shares and self._first is None):
            plan = plan_deliveries(self.channels, tx, rx, tick, self.rssi, self.loss)
            if self._reusable:
                self._first = (plan, rx.channel)
            return plan
        if self._first is not None:
            plan, tuned = self._first
            self._keep(plan, _listening(tuned))
            self._first = None
        listening = _listening(rx.channel)
        if not listening:
            return plan_deliveries(self.channels, tx, rx, tick, self.rssi, self.loss)
        new = [(robot, channel) for robot, channel in listening if (robot, channel) not in self._shares]
        if new:
            robots = [robot for robot, _ in new]
            tuned = np.full_like(rx.channel, -1)
            tuned[robots] = rx.channel[robots]
            self._keep(plan_deliveries(self.channels, tx, dataclasses.replace(rx, channel=tuned), tick, self.rssi, self.loss), new)
        shares = [self._shares[key] for key in listening]
        packet, per_pair, entry_row, entry_packet, entry_slot, noise_state = (np.concatenate(column) for column in zip(*shares))
        robot = np.repeat(np.array([robot for robot, _ in listening]), [len(share[0]) for share in shares])
        offset, entry_pair = _laid_out(per_pair)
        pairs = (robot, packet, offset, per_pair, entry_pair, entry_row, entry_packet, entry_slot, noise_state)
        return _plan_of(self.channels, tx, rx, pairs, True)

    def _keep(self, plan: DeliveryPlan, keys: list[tuple[int, int]]) -> None:
        """Keep the shares of ``plan``'s listening robots, ``keys`` ``(robot, channel)``."""
        # Its pairs come sorted by robot: each robot's are one run, and so are their entries.
        robots = [robot for robot, _ in keys]
        first = np.searchsorted(plan.robot, robots, "left").tolist()
        last = np.searchsorted(plan.robot, robots, "right").tolist()
        for key, a, b in zip(keys, first, last):
            e, f = int(plan.offset[a]), int(plan.offset[b])
            self._shares[key] = (plan.packet[a:b], plan.per_pair[a:b], plan.entry_row[e:f], plan.entry_packet[e:f],
                                 plan.entry_slot[e:f], plan.noise_state[e:f])


def read_deliveries(
    model: RadioModel,
    channels: Channels,
    plan: DeliveryPlan,
    tx: Transmissions,
    rx: Receivers,
    tick: int,
    normals: np.ndarray | None = None,
) -> Deliveries:
    """The readings of ``plan``'s deliveries at the receivers' and packets' positions of this
    tick, after the SIR threshold (:func:`receive` gives the equations): :func:`read_powers` of
    :func:`received_powers`. ``normals``, the plan's noise draws at ``tick``
    (``plan.noise(tick)[0]``), when the caller drew them ahead."""
    normals = plan.noise(tick)[0] if normals is None else normals
    return read_powers(model, received_powers(model, channels, plan, tx, rx), normals)


@dataclass(frozen=True)
class ReceivedPowers:
    """The noise-free part of a tick's deliveries (:func:`received_powers`): the pairs that
    pass the SIR threshold, as in :class:`Deliveries`, and ``total``, the noise-free power in
    each of their entries' slots, pair after pair. ``kept`` masks the plan's entries that
    ``total`` holds, or is None when it holds them all.

    It depends on the plan and the positions only, never on the tick: a caller whose robots
    stand still may read it with many ticks' noise at once (:func:`read_powers`).
    """

    robot: np.ndarray  # (D',) int
    packet: np.ndarray  # (D',) int
    offset: np.ndarray  # (D' + 1,) int
    total: np.ndarray  # (E',) linear power
    kept: np.ndarray | None  # (E,) bool over the plan's entries


def received_powers(model: RadioModel, channels: Channels, plan: DeliveryPlan, tx: Transmissions, rx: Receivers) -> ReceivedPowers:
    """The noise-free slot power of each of ``plan``'s entries at the receivers' and packets'
    positions, and which pairs the SIR threshold keeps (:func:`receive` gives the equations)."""
    entry_row, entry_packet = plan.entry_row, plan.entry_packet
    robot_idx, packet_idx, offset = plan.robot, plan.packet, plan.offset
    if plan.isolated:
        # ``take`` gathers rows several times faster than fancy indexing on small arrays.
        distance = paired_distances(rx.position.take(entry_row, axis=0), tx.position.take(entry_packet, axis=0))
        # The power of the general path below with coupling 1.0 (``1.0 * p`` is ``p``).
        total = tx.power.take(entry_packet) * model.mean_power(np.maximum(distance, MIN_DISTANCE_M))
    else:
        distance = pairwise_distances(rx.position, tx.position)
        power = plan.coupling[rx.owner] * tx.power[None, :] * model.mean_power(np.maximum(distance, MIN_DISTANCE_M))

        # RSSI is the total power in the packet's slot: sum the slot, then read it per entry. A
        # weighted bincount accumulates from 0.0 in index order (as an unbuffered np.add.at
        # would), and each row's contributions are fed in ascending order, so a slot's float
        # total depends only on the set of its contributions, never on the order of the rows
        # (float addition is not associative); zeros change nothing.
        n_slots = plan.n_slots
        ascending = np.argsort(power, axis=1, kind="stable")
        cell = np.arange(0, len(rx.owner) * n_slots, n_slots)[:, None] + plan.slot_rank[ascending]
        values = np.take_along_axis(power, ascending, axis=1)
        per_slot = np.bincount(cell.ravel(), values.ravel(), minlength=len(rx.owner) * n_slots)
        total = per_slot[entry_row * n_slots + plan.slot_rank[entry_packet]]

    if channels.sir_threshold_db is not None and len(robot_idx):
        signal = total if plan.isolated else power[entry_row, entry_packet]
        s = np.bincount(plan.entry_pair, signal, minlength=len(robot_idx))
        i = np.bincount(plan.entry_pair, total - signal, minlength=len(robot_idx))
        with np.errstate(divide="ignore", invalid="ignore"):
            sir_db = 10.0 * np.log10(s / i)
        keep = ~(sir_db < channels.sir_threshold_db)  # i == 0 gives +inf (or nan for s == 0)
        if not keep.all():  # else the plan's own pairs: a caller may know them (World does)
            kept = keep[plan.entry_pair]
            offset = _laid_out(plan.per_pair[keep])[0]
            return ReceivedPowers(robot_idx[keep], packet_idx[keep], offset, total[kept], kept)
    return ReceivedPowers(robot_idx, packet_idx, offset, total, None)


def read_powers(model: RadioModel, powers: ReceivedPowers, normals: np.ndarray) -> Deliveries:
    """The deliveries of ``powers`` read with the plan's noise draws ``normals``: one tick's,
    (E,), or a block of ticks', (ticks, E), for readings (ticks, E'), row ``k`` the same bits as
    reading row ``k`` alone (the model's reading is elementwise)."""
    if powers.kept is not None:
        normals = normals[..., powers.kept]
    return Deliveries(powers.robot, powers.packet, model.measure(powers.total, normals), powers.offset)


def _listening(channel: np.ndarray) -> list[tuple[int, int]]:
    """``(robot, channel)`` of every robot tuned to a channel."""
    return [(robot, tuned) for robot, tuned in enumerate(channel.tolist()) if tuned >= 0]


def _no_shared_slot(slot: np.ndarray, channel: np.ndarray) -> bool:
    """True when no two packets are on air in the same slot on the same channel.

    A set of Python pairs: cheaper than a numpy sort at a few dozen packets and linear in them,
    while the reception it gates is quadratic."""
    return len(set(zip(slot.tolist(), channel.tolist()))) == len(slot)


def _slot_ranks(slot: np.ndarray) -> tuple[np.ndarray, int]:
    """Each packet's slot as its rank among the distinct slots on air, and how many there are
    (``np.unique(slot, return_inverse=True)``, without a sort when the slots are dense)."""
    top = int(slot.max())
    if top >= 8 * len(slot) + 64 or slot.min() < 0:
        distinct, rank = np.unique(slot, return_inverse=True)
        return rank, len(distinct)
    present = np.zeros(top + 1, dtype=np.intp)
    present[slot] = 1
    rank = np.cumsum(present)
    return rank[slot] - 1, int(rank[-1])
