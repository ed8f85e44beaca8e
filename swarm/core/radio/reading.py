"""Reading a delivery plan: the noise-free slot powers at the receivers, the SIR threshold, and
the noisy readings; and :func:`receive`, one tick's readings made from nothing kept."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from swarm.core.geometry import paired_distances, pairwise_distances
from swarm.core.radio.channels import Channels, Deliveries, Receivers, Transmissions
from swarm.core.radio.models import RadioModel
from swarm.core.radio.planning import DeliveryPlan, laid_out, plan_deliveries
from swarm.core.rng import Stream

#: Distance floor in metres: a receiver inside an emitter would read infinite power.
MIN_DISTANCE_M = 1e-3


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
    transmissions excluded. Noise is drawn from counter words of the link and the packet, never by array position,
    and each slot total is summed in a canonical (ascending) order, so readings are bit-identical
    whatever the order of the rows and whichever unrelated robots exist.

    This is :func:`read_deliveries` of :func:`plan_deliveries`: a caller that keeps a
    ``reusable`` plan while its listeners and packets stay the same gets the same readings.
    """
    plan = plan_deliveries(channels, tx, rx, tick, rssi, loss)
    return read_deliveries(model, channels, plan, tx, rx, tick)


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
            offset = laid_out(plan.per_pair[keep])[0]
            return ReceivedPowers(robot_idx[keep], packet_idx[keep], offset, total[kept], kept)
    return ReceivedPowers(robot_idx, packet_idx, offset, total, None)


def read_powers(model: RadioModel, powers: ReceivedPowers, normals: np.ndarray) -> Deliveries:
    """The deliveries of ``powers`` read with the plan's noise draws ``normals``: one tick's,
    (E,), or a block of ticks', (ticks, E), for readings (ticks, E'), row ``k`` the same bits as
    reading row ``k`` alone (the model's reading is elementwise)."""
    if powers.kept is not None:
        normals = normals[..., powers.kept]
    return Deliveries(powers.robot, powers.packet, model.measure(powers.total, normals), powers.offset)
