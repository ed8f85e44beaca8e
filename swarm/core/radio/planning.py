"""Delivery planning: who receives which packet at which receivers, and each reading's noise
counter words; the part of a reception that needs no power computed."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from swarm.core.geometry import pairwise_distances
from swarm.core.radio.channels import Channels, Receivers, Transmissions
from swarm.core.rng import Stream, hash_words, normal


@dataclass(frozen=True)
class DeliveryPlan:
    """Who receives which packet during one tick, and each reading's noise counter words: the part of
    :func:`receive` that needs no power computed, made by :func:`plan_deliveries`.

    ``robot``, ``packet`` and ``offset`` are the delivered pairs as in :class:`Deliveries`
    (before the SIR threshold, which needs the powers). One entry per reading follows, pair
    after pair: ``entry_pair``, ``entry_row`` (receiver row), ``entry_packet`` and
    ``entry_slot`` (the packet's slot), and ``noise_state``, the reading's noise counter words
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
        first_tick + k, slot)`` per entry. Each draw depends on its own counter words alone, so a block
        drawn at once holds the bits of its rows drawn one tick at a time."""
        tick = np.arange(first_tick, first_tick + ticks)[:, None]
        return normal(tick, self.entry_slot[None, :], state=self.noise_state[None, :])


def plan_deliveries(channels: Channels, tx: Transmissions, rx: Receivers, tick: int, rssi: Stream, loss: Stream) -> DeliveryPlan:
    """Which robot receives which packet at which receivers, and the readings' noise counter words
    (:class:`DeliveryPlan`); ``tick`` and the poses count only if packets can be lost at
    random or out of range."""
    n_tx = len(tx.channel)
    n_robots = len(rx.channel)
    reusable = reusable_plans(channels)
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
        draws = loss.uniform(tx.sender_word[None, :], rx.robot_word[:, None], tick, tx.slot[None, :])
        wanted &= draws >= channels.loss_probability
    robot_idx, packet_idx = np.nonzero(wanted)

    # One entry per (delivered pair, receiver of that pair's robot), pair-major; a robot's
    # receiver rows are contiguous, so entry k of a pair is row start[robot] + k.
    rx_count = np.bincount(rx.owner, minlength=n_robots)
    rx_start = np.cumsum(rx_count) - rx_count
    per_pair = rx_count[robot_idx]
    offset, entry_pair = laid_out(per_pair)
    entry_row = np.repeat(rx_start[robot_idx] - offset[:-1], per_pair) + np.arange(offset[-1])
    entry_packet = packet_idx[entry_pair]
    entry_slot = tx.slot[entry_packet]

    # The noise counter words (sender, robot, receiver index, tick, slot) up to the index: only the tick
    # changes from one tick to the next.
    entry_robot = rx.owner[entry_row]
    if rx.link_state is not None and tx.sender.min() >= 0:  # every sender is one of the robots
        link = rx.link_state.take(tx.sender[entry_packet] * n_robots + entry_robot)
        noise_state = hash_words(rx.index[entry_row], state=link)
    else:
        noise_state = rssi.state(tx.sender_word[entry_packet], rx.robot_word[entry_robot], rx.index[entry_row])

    pairs = (robot_idx, packet_idx, offset, per_pair, entry_pair, entry_row, entry_packet, entry_slot, noise_state)
    return plan_of_pairs(channels, tx, rx, pairs, reusable, (hears, delta))


def laid_out(per_pair: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Where each pair's entries start, (D + 1,), and each entry's pair, (E,), for pairs of
    ``per_pair`` entries each, laid out pair after pair."""
    offset = np.zeros(len(per_pair) + 1, dtype=np.intp)
    np.cumsum(per_pair, out=offset[1:])
    return offset, np.repeat(np.arange(len(per_pair)), per_pair)


def reusable_plans(channels: Channels) -> bool:
    """Whether plans under ``channels`` hold for every tick and pose: no packet can be lost at
    random or out of range (:attr:`DeliveryPlan.reusable`)."""
    return channels.loss_probability == 0.0 and not channels.max_range_m < np.inf


def _hearing(tx: Transmissions, rx: Receivers) -> tuple[np.ndarray, np.ndarray]:
    """``hears`` (the robot listens and is not the packet's sender: it gates the power a packet
    adds to a reading) and ``delta`` (how many channels apart robot and packet are), (N, T)."""
    hears = (rx.channel >= 0)[:, None] & (np.arange(len(rx.channel))[:, None] != tx.sender)
    return hears, np.abs(rx.channel[:, None] - tx.channel)


def plan_of_pairs(channels: Channels, tx: Transmissions, rx: Receivers, pairs: tuple, reusable: bool,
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
