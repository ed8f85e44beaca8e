"""What a tick puts on air and what it delivers: the channels' rules, the packets, the receivers,
and the deliveries read at them."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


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
    emitter that is no robot); ``sender_word`` is the stable 64-bit word of the sender's id that
    starts the noise streams' counter words; ``slot`` is the packet's time slot within the tick: packets overlap
    in time exactly when they share a slot.
    """

    position: np.ndarray  # (T, 3) metres
    channel: np.ndarray  # (T,) int
    slot: np.ndarray  # (T,) int
    power: np.ndarray  # (T,) relative transmit power (linear factor)
    sender: np.ndarray  # (T,) int
    sender_word: np.ndarray  # (T,) uint64


@dataclass(frozen=True)
class Receivers:
    """Every receiver of every listening robot, flattened to one row per receiver.

    ``owner`` gives the robot index of each receiver row and ``index`` its position in that
    robot's layout; ``channel`` is the channel each robot is tuned to (-1: radio off).

    ``link_state``, optional, (N, N), is ``rssi.state(robot_word[s], robot_word[r])`` for every
    sender robot ``s`` and receiving robot ``r``, made from the ``rssi`` stream passed to
    :func:`receive` with these receivers: the first two words of every packet's noise counter words,
    which never change for a fixed set of robots, hashed once instead of every tick. It is used
    only when every packet's sender is one of these robots, whose ``robot_word`` must then be
    the packet's ``sender_word`` (as :class:`~swarm.core.world.World` builds them).
    """

    position: np.ndarray  # (Q, 3) metres
    owner: np.ndarray  # (Q,) int robot index
    index: np.ndarray  # (Q,) int receiver index within the robot's layout
    centre: np.ndarray  # (N, 3) each robot's centre
    channel: np.ndarray  # (N,) int
    robot_word: np.ndarray  # (N,) uint64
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
