"""What the robots' replies put on air during a tick, as values a cache can key on.

:class:`AirKeys` are the replies' values that decide what a tick delivers: the packets on air
(per robot, each burst's channel, slots and kind, which sets its power), every robot's channel,
and what the bursts announce (roles, coordinates, ranges: they change no reading, only what the
inboxes say). :class:`OnAir` is the packets themselves, laid out for the radio.
"""

from __future__ import annotations

import operator
from dataclasses import dataclass

import numpy as np

from swarm.core.messages import Burst, Reply
from swarm.core.radio import Transmissions

def _exactly(value) -> object:
    """``value`` as a key that tells apart every two values an inbox could tell apart: floats by
    ``repr`` (exact, and 0.0 is not -0.0 nor 0), arrays by dtype, shape and bytes (their
    ``repr`` rounds), sequences item by item."""
    if isinstance(value, np.ndarray):
        return ("array", value.dtype.str, value.shape, value.tobytes())
    if isinstance(value, (tuple, list)):
        return (type(value).__name__, *map(_exactly, value))
    return repr(value)


@dataclass(frozen=True)
class AirKeys:
    """The values of one tick's replies (one per robot, None for one not stepping) that decide
    its deliveries: ``packets`` (per robot, the channel, slots and kind of each burst, which
    sets its power; None for a robot not stepping) and ``tuning`` (every robot's channel, -1
    for none) decide the delivery plan, ``announced`` (per robot, each burst's role,
    coordinates and ranges, exactly: :func:`_exactly`) the inboxes' texts."""

    replies: tuple[Reply | None, ...]
    packets: tuple
    tuning: tuple[int, ...]
    announced: tuple
    messages: bool = False  # any data message on air

    @classmethod
    def of(cls, replies: tuple[Reply | None, ...], last: "AirKeys | None" = None) -> "AirKeys":
        """The keys of ``replies``. Replies are immutable, so the very replies of ``last``
        have its keys: they are not worked out again (the common tick)."""
        if last is not None and all(map(operator.is_, replies, last.replies)):
            return last
        # One pass, and no work for the many robots that send nothing (agents listening): the
        # keys of a new stretch's replies cost as little as the replies themselves.
        packets, tuning, announced, messages = [], [], [], False
        for reply in replies:
            if reply is None:  # not stepping (dead, or no reply): sends and hears nothing
                packets.append(None)
                tuning.append(-1)
                announced.append(())
                continue
            tuning.append(int(reply.channel))
            bursts = reply.bursts
            if bursts:
                packets.append(tuple((burst.channel, burst.slots, burst.kind) for burst in bursts))
                announced.append(tuple((burst.role, _exactly(burst.coordinates), _exactly(burst.ranges), burst.payload)
                                       for burst in bursts))
                messages = messages or any(burst.kind == "message" for burst in bursts)
            else:
                packets.append(())
                announced.append(())
        return cls(replies, tuple(packets), tuple(tuning), tuple(announced), messages)


@dataclass(frozen=True)
class OnAir:
    """The packets on air (``tx``, its positions those of the tick it was made: the world
    refreshes them), each packet's burst (``burst_of_packet``, indexing the stepping robots'
    bursts in order) and the robots stepping (``order``)."""

    tx: Transmissions
    burst_of_packet: np.ndarray
    order: list[int]


def on_air(replies: tuple[Reply | None, ...], positions: np.ndarray, words: np.ndarray, tx_power: dict[str, float]) -> OnAir:
    """Every packet the stepping robots' ``replies`` send, from ``positions`` (N, 3), with the
    robots' noise words ``words`` (N,) and each burst kind's transmit power (1.0 if unlisted)."""
    order = [i for i, reply in enumerate(replies) if reply is not None]
    sender, channel, slot, burst_of_packet, power = [], [], [], [], []
    bursts = 0
    for i in order:
        for burst in replies[i].bursts:
            n = len(burst.slots)
            sender += [i] * n
            channel += [burst.channel] * n
            slot += burst.slots
            burst_of_packet += [bursts] * n
            power += [tx_power.get(burst.kind, 1.0)] * n
            bursts += 1
    # One conversion for the four integer columns (each conversion has a fixed cost).
    sender_arr, channel_arr, slot_arr, burst_arr = np.array([sender, channel, slot, burst_of_packet], dtype=np.int64)
    tx = Transmissions(
        position=positions.take(sender_arr, axis=0),
        channel=channel_arr,
        slot=slot_arr,
        power=np.array(power, dtype=float),
        sender=sender_arr,
        sender_word=words.take(sender_arr),
    )
    return OnAir(tx, burst_arr, order)


def bursts_on_air(ids: list[str], replies: tuple[Reply | None, ...], order: list[int]) -> list[tuple[str, Burst]]:
    """``(sender id, burst)`` of every burst on air, in the order of :attr:`OnAir.burst_of_packet`."""
    return [(ids[i], burst) for i in order for burst in replies[i].bursts]
