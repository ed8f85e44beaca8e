"""The delivery planner: plans for one set of packets on air, made of robots' shares kept per
channel."""

from __future__ import annotations

import dataclasses

import numpy as np

from swarm.core.radio.channels import Channels, Receivers, Transmissions
from swarm.core.radio.planning import DeliveryPlan, laid_out, plan_of_pairs, plan_deliveries, reusable_plans
from swarm.core.rng import Stream


class DeliveryPlanner:
    """Delivery plans for one set of packets on air while robots tune in and out.

    A reusable plan is made of each listening robot's share, pair after pair: the packets on
    its channel but its own, with its readings' rows and noise counter words. A share depends on the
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
        self._reusable = reusable_plans(channels)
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
        offset, entry_pair = laid_out(per_pair)
        pairs = (robot, packet, offset, per_pair, entry_pair, entry_row, entry_packet, entry_slot, noise_state)
        return plan_of_pairs(self.channels, tx, rx, pairs, True)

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


def _listening(channel: np.ndarray) -> list[tuple[int, int]]:
    """``(robot, channel)`` of every robot tuned to a channel."""
    return [(robot, tuned) for robot, tuned in enumerate(channel.tolist()) if tuned >= 0]
