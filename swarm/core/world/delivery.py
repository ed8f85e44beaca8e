"""A world's radio deliveries, tick by tick, through its :class:`DeliveryCache`.

Each tick runs the stages of :mod:`swarm.core.world.cache` in order, each either found under
its key or made anew:

- transmissions: the packets on air (:func:`~swarm.core.world.air.on_air`) and a
  :class:`~swarm.core.radio.DeliveryPlanner` that keeps each robot's share of a plan per channel;
- plan: who receives which packet at which receivers (:meth:`DeliveryPlanner.plan`), and the
  robots whose poses its powers depend on (its receivers, and the senders of the packets that
  reach a reading: only the delivered ones, when isolated);
- noise: the plan's noise draws, in one block for as many ticks as every reply commits to;
- powers: the plan's noise-free powers (:func:`~swarm.core.radio.received_powers`), which hold
  while the plan's robots keep their poses;
- readings: the powers read with the noise (:func:`~swarm.core.radio.read_powers`): for every
  tick of noise drawn ahead while every robot of the plan is told to stand still, else this
  tick's;
- runs: where each robot's inbox lies in the deliveries (:func:`~swarm.core.world.inboxes.inbox_runs`).

Every reading is the same bit for bit as when everything is made afresh
(:func:`~swarm.core.radio.receive`; tests/unit/core/world compares twin worlds).
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np

from swarm.core.messages import Reply
from swarm.core.radio import (
    Channels,
    DeliveryPlan,
    DeliveryPlanner,
    RadioModel,
    Receivers,
    Transmissions,
    read_powers,
    receive,
    received_powers,
    reusable_plans,
)
from swarm.core.rng import Stream
from swarm.core.world.air import AirKeys, OnAir, bursts_on_air, on_air
from swarm.core.world.cache import DeliveryCache, Kept
from swarm.core.world.inboxes import InboxRun, inbox_runs
from swarm.core.world.motion import STILL

#: Ticks of noise a committed swarm's delivery plan draws ahead, in one block, and the most draws
#: in that block: a tick's few hundred draws cost as many numpy calls as a thousand ticks' worth,
#: while a block past the caches would cost more per draw than it saves.
NOISE_TICKS_AHEAD = 64
NOISE_BLOCK_DRAWS = 2**15


class Transmitted(NamedTuple):
    """The transmissions stage: the packets on air and the planner for them."""

    air: OnAir
    planner: DeliveryPlanner


class Planned(NamedTuple):
    """The plan stage: the plan, the receivers it was made for (their positions are the
    world's own arrays, which move in place), the robots it involves and the stepping robots'
    channels."""

    plan: DeliveryPlan
    rx: Receivers
    involved: np.ndarray  # (n,) int robot indices
    tuned: list[int]


class Delivery:
    """The deliveries of a world's robots (``word``: their noise words; their receivers'
    ``rx_owner``, ``rx_index`` and ``rx_position`` rows, the last moved in place by the world),
    under ``model`` and ``rules``, with noise from ``rssi`` and losses from ``loss``."""

    def __init__(self, model: RadioModel, rules: Channels, rssi: Stream, loss: Stream, word: np.ndarray,
                 rx_owner: np.ndarray, rx_index: np.ndarray, rx_position: np.ndarray, tx_power: dict[str, float],
                 cache: DeliveryCache) -> None:
        self.model, self.rules, self.rssi, self.loss = model, rules, rssi, loss
        self.word, self.tx_power, self.cache = word, tx_power, cache
        self.rx_owner, self.rx_index, self.rx_position = rx_owner, rx_index, rx_position
        self.rx_count = np.bincount(rx_owner, minlength=len(word)).tolist()
        # Every packet's noise words start (sender, receiving robot): hash that once per link.
        self.link_state = rssi.state(word[:, None], word[None, :])
        self._reusable = reusable_plans(rules)
        # The last tick's keys and what they found: a tick with the very same keys, no robot
        # moved since, and its readings still in the block finds the same stages again.
        self._last: tuple[AirKeys, OnAir, list[InboxRun]] | None = None

    def deliver(self, ids: list[str], keys: AirKeys, poses: np.ndarray, tick: int,
                moved: bool = True) -> tuple[OnAir, list[InboxRun], np.ndarray]:
        """What is on air at ``tick`` with the robots at ``poses`` (N, 4), each stepping robot's
        inbox run and the tick's readings, (E,). ``moved``: whether any pose changed since the
        last tick (if not, and the keys are the last tick's, every stage's key is too)."""
        cache = self.cache
        if not cache.enabled:
            return self._afresh(ids, keys, poses, tick)
        last = self._last
        if last is not None and last[0] is keys and not moved:
            block = cache.find_block("readings", tick)
            if block is not None:  # the common tick: the same stages, the next row of readings
                return last[1], last[2], block.value.readings[tick - block.key[0]]
        sent = cache.find("transmissions", keys.packets)
        if sent is None:
            air = on_air(keys.replies, poses[:, :3], self.word, self.tx_power)
            sent = cache.keep("transmissions", keys.packets, Transmitted(air, DeliveryPlanner(self.rules, self.rssi, self.loss)))
        air = sent.value.air
        plan_key = (keys.tuning, None if self._reusable else tick)
        planned = cache.find("plan", plan_key)
        if planned is None:
            planned = cache.keep("plan", plan_key, self._plan(sent.value, keys, poses, tick))
        readings, kept = self._readings(keys.replies, air, planned.value, poses, tick)
        deliveries = readings.value
        runs_key = (keys.announced, None if kept is None else kept.tobytes())
        runs = cache.find("runs", runs_key)
        if runs is None:
            made = inbox_runs(ids, self.rx_count, air.order, planned.value.tuned, bursts_on_air(ids, keys.replies, air.order),
                              air.burst_of_packet, deliveries)
            runs = cache.keep("runs", runs_key, made)
        self._last = (keys, air, runs.value)
        return air, runs.value, deliveries.readings[tick - readings.key[0]]

    def _afresh(self, ids: list[str], keys: AirKeys, poses: np.ndarray, tick: int) -> tuple[OnAir, list[InboxRun], np.ndarray]:
        """:meth:`deliver` from nothing kept: :func:`~swarm.core.radio.receive`, the reference
        the kept stages must match bit for bit."""
        air = on_air(keys.replies, poses[:, :3], self.word, self.tx_power)
        deliveries = receive(self.model, self.rules, air.tx, self._receivers(keys, poses), tick, self.rssi, self.loss)
        tuned = [keys.tuning[i] for i in air.order]
        runs = inbox_runs(ids, self.rx_count, air.order, tuned, bursts_on_air(ids, keys.replies, air.order), air.burst_of_packet,
                          deliveries)
        return air, runs, deliveries.readings

    def _receivers(self, keys: AirKeys, poses: np.ndarray) -> Receivers:
        return Receivers(position=self.rx_position, owner=self.rx_owner, index=self.rx_index, centre=poses[:, :3],
                         channel=np.array(keys.tuning, dtype=np.int64), robot_word=self.word, link_state=self.link_state)

    def _plan(self, sent: Transmitted, keys: AirKeys, poses: np.ndarray, tick: int) -> Planned:
        rx = self._receivers(keys, poses)
        tx = sent.air.tx
        plan = sent.planner.plan(_from(tx, poses), rx, tick)
        involved = np.zeros(len(self.word), dtype=bool)
        involved[plan.robot] = True
        involved[tx.sender.take(plan.packet) if plan.isolated else tx.sender] = True
        return Planned(plan, rx, np.flatnonzero(involved), [keys.tuning[i] for i in sent.air.order])

    def _readings(self, replies: tuple[Reply | None, ...], air: OnAir, planned: Planned, poses: np.ndarray,
                  tick: int) -> tuple[Kept, np.ndarray | None]:
        """The readings stage, a block of deliveries with readings (ticks, E) under the key
        ``(first tick, ticks)``, and which of the plan's entries the SIR threshold keeps (None:
        all). The plan's powers hold while its robots keep their poses; they are read once for
        every tick of noise drawn ahead while those robots are told to stand still."""
        cache = self.cache
        where = poses.take(planned.involved, axis=0).tobytes()
        powers = cache.find("powers", where)
        if powers is None:
            made = received_powers(self.model, self.rules, planned.plan, _from(air.tx, poses), planned.rx)
            powers = cache.keep("powers", where, made)
        # A block of readings lies within the block of noise it was read with: while it covers
        # the tick, so does the noise.
        block = cache.find_block("readings", tick)
        if block is None:
            normals = self._normals(replies, planned.plan, tick)
            if len(normals) > 1 and not _all_still(replies, planned.involved):
                normals = normals[:1]  # this tick's: a robot of the plan moves on
            block = cache.keep("readings", (tick, len(normals)), read_powers(self.model, powers.value, normals))
        return block, powers.value.kept

    def _normals(self, replies: tuple[Reply | None, ...], plan: DeliveryPlan, tick: int) -> np.ndarray:
        """The plan's noise draws from ``tick`` on, (ticks, E): drawn ahead, in one block, for
        as many ticks as every reply commits to (up to ``NOISE_TICKS_AHEAD`` and
        ``NOISE_BLOCK_DRAWS`` draws), since a reusable plan holds that long; one tick's when
        nothing is committed or the plan is remade every tick."""
        noise = self.cache.find_block("noise", tick)
        if noise is None:
            committed = min((r.committed_until for r in replies if r is not None), default=tick)
            entries = max(1, len(plan.noise_state))
            ticks = max(1, min(committed - tick + 1, NOISE_TICKS_AHEAD, NOISE_BLOCK_DRAWS // entries))
            if not plan.reusable:
                ticks = 1
            noise = self.cache.keep("noise", (tick, ticks), plan.noise(tick, ticks))
        return noise.value[tick - noise.key[0]:]


def _from(tx: Transmissions, poses: np.ndarray) -> Transmissions:
    """The packets ``tx`` sent from where their senders stand at ``poses``."""
    return Transmissions(poses[:, :3].take(tx.sender, axis=0), tx.channel, tx.slot, tx.power, tx.sender, tx.sender_word)


def _all_still(replies: tuple[Reply | None, ...], robots: np.ndarray) -> bool:
    """Whether every robot of ``robots`` is told to stand still (its reply says no motion):
    their powers hold for as long as their replies do."""
    return all(tuple(replies[i].command) == STILL for i in robots.tolist())
