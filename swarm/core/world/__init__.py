"""The world: ground truth, motion and radio delivery; the core of the medium service.

One :meth:`World.step` per tick: given every live robot's :class:`Reply` for tick ``k`` it
computes what each robot's radio receives during tick ``k`` (poses at tick ``k``), integrates the
motion commands to tick ``k + 1``, and returns each robot's :class:`Inbox` for tick ``k + 1``.
The batch simulator and the medium process both drive exactly this class.

Motion is a unicycle integrated per tick (Euler, heading at the start of the tick):
``x += v dt cos(h)``, ``y += v dt sin(h)``, ``h += omega dt``. Odometry replies the commanded
displacement with relative noise ``odometry_sigma`` on distance and turn. A robot cannot drive
faster than its motors: a command beyond the scenario's ``speed_mps`` / ``turn_rate_rps`` is
clamped to them, and a non-finite one is no motion (both listed in :attr:`World.clamped`), so
no reply can take a pose, and the packets sent from it, to inf or NaN.

A tick is mostly the last one again: beacons serve the same burst, agents stand still and
listen to one beacon for ``K`` packets and say so (``Reply.until``). So the world keeps what
the replies put on air while every one sends the same bursts, with a
:class:`~swarm.core.radio.DeliveryPlanner` that keeps each robot's share of a plan per channel;
while every one also tunes the same channel, the delivery plan itself (when no packet can be
lost at random or out of range), the noise of the ticks every reply commits to, drawn in one
block, and the inboxes' runs. The plan's powers (:func:`~swarm.core.radio.received_powers`) hold
while none of the robots sending or receiving in it moves: while every one of them is told to
stand still, they are read once with all the noise drawn ahead, else every tick. Every reading
is the same bit for bit as when everything is made afresh (tests/unit/test_world.py compares
twin worlds).
"""

from __future__ import annotations

import math
import operator
from collections.abc import Mapping

import numpy as np

from swarm.core.scenario import BEACON_ROLE_NAMES, Scenario, channel_rules, signal_model
from swarm.core.geometry import Frame, beacon_frame, receiver_positions
from swarm.core.messages import Burst, Inbox, Reply, Source
from swarm.core.radio import (
    Deliveries,
    DeliveryPlan,
    DeliveryPlanner,
    ReceivedPowers,
    Receivers,
    Transmissions,
    read_powers,
    received_powers,
)
from swarm.core.rng import Stream, name_word


#: Ticks of noise a committed swarm's delivery plan draws ahead, in one block, and the most draws
#: in that block: a tick's few hundred draws cost as many numpy calls as a thousand ticks' worth,
#: while a block past the caches would cost more per draw than it saves.
NOISE_TICKS_AHEAD = 64
NOISE_BLOCK_DRAWS = 2**15


class _OnAir:
    """What the live robots' replies put on air during a tick, but for where the robots stand:
    ``replies`` (per robot, None for one not stepping), those stepping (``order``) and their
    channels (``tuned``), the receivers (``rx``: the world's own position arrays, which move in
    place, with each robot's channel, -1 for none), the packets (``tx``, its positions those of
    the tick it was made), their bursts and each packet's burst."""

    __slots__ = ("replies", "order", "tuned", "rx", "tx", "bursts", "burst_of_packet")

    def __init__(self, replies, order, tuned, rx, tx, bursts, burst_of_packet) -> None:
        self.replies, self.order, self.tuned, self.rx = replies, order, tuned, rx
        self.tx, self.bursts, self.burst_of_packet = tx, bursts, burst_of_packet


def _same_packets(a: Reply | None, b: Reply | None) -> bool:
    """Whether replies ``a`` and ``b`` put the same packets on air: bursts on the same channels
    and slots, of the same kind (so power). Roles and what bursts announce change no reading:
    they are taken from the newer reply."""
    if a is b:
        return True
    if a is None or b is None or len(a.bursts) != len(b.bursts):
        return False
    return all(x.channel == y.channel and x.slots == y.slots and x.kind == y.kind for x, y in zip(a.bursts, b.bursts))


class World:
    """Ground truth of a scenario's robots, advanced one tick at a time."""

    def __init__(self, scenario: Scenario) -> None:
        self.scenario = scenario
        self.ids = [r.id for r in scenario.robots]
        self.index = {rid: i for i, rid in enumerate(self.ids)}
        self.layouts = [scenario.layout_of(r) for r in scenario.robots]
        self.poses = np.array([[*r.position, np.radians(r.heading_deg)] for r in scenario.robots], dtype=float)
        self.alive = np.ones(len(self.ids), dtype=bool)
        self._gone: set[int] = set()  # the robots alive is False for: asked every tick
        self.keys = np.array([name_word(rid) for rid in self.ids], dtype=np.uint64)
        self.model = signal_model(scenario.radio)
        self.rules = channel_rules(scenario.radio)
        self._rssi = Stream(scenario.seed, "rssi")
        # Every packet's noise key starts (sender, receiving robot): hash that once per link.
        self._link_state = self._rssi.state(self.keys[:, None], self.keys[None, :])
        self._loss = Stream(scenario.seed, "loss")
        self._odometry = Stream(scenario.seed, "odometry")
        self._tx_power = {"beacon": scenario.beacons.tx_power, "chatter": scenario.chatter.tx_power}
        roles = {r.role: i for i, r in enumerate(scenario.robots)}
        a, b, c = (self.poses[roles[name], :3] for name in BEACON_ROLE_NAMES)
        #: The global frame of the beacons' true positions, to express truth as robots see it.
        self.frame: Frame = beacon_frame(a, b, c)
        self.tick = 0
        self._lost: list[str] = []
        #: The robots whose command the last step clamped, with what they commanded.
        self.clamped: list[tuple[str, tuple[float, float]]] = []
        motion = scenario.agent.motion
        # A hair above the limits: the agents' plans reach them up to rounding (swarm.core.programs).
        self._max_speed = motion.speed_mps * (1.0 + 1e-9)
        self._max_turn = motion.turn_rate_rps * (1.0 + 1e-9)
        # Receiver rows are fixed; their positions change only when a robot moves.
        self._rx_owner = np.concatenate([np.full(l.size, i) for i, l in enumerate(self.layouts)])
        self._rx_index = np.concatenate([np.arange(l.size) for l in self.layouts])
        self._rx_count = [l.size for l in self.layouts]
        self._rx_start = np.concatenate([[0], np.cumsum(self._rx_count)])
        self._rx_position = np.concatenate([receiver_positions(self.poses[i], l)[0] for i, l in enumerate(self.layouts)])
        # What the last tick put on air, its delivery plan and the robots that send or receive in
        # it, the plan's noise drawn ahead, its powers and readings while those robots stand
        # still, and its inboxes' runs (module docstring).
        self._air: _OnAir | None = None
        self._plan: DeliveryPlan | None = None
        self._planned_for: _OnAir | None = None
        self._planner: DeliveryPlanner | None = None
        self._planner_for: Transmissions | None = None  # the packets on air it plans for
        self._involved = np.zeros(len(self.ids), dtype=bool)
        self._noise: tuple[int, np.ndarray] | None = None  # (first tick, draws per tick and entry)
        self._powers: ReceivedPowers | None = None
        self._read: tuple[int, Deliveries] | None = None  # (first tick, readings per tick and entry)
        self._runs: list[tuple] | None = None
        self._runs_for: np.ndarray | None = None  # the deliveries' pairs the runs were made for

    def remove(self, robot_id: str) -> None:
        """Drop a robot that died: it no longer transmits, receives or moves, and every other
        robot's next inbox says so."""
        if self.alive[self.index[robot_id]]:
            self.alive[self.index[robot_id]] = False
            self._gone.add(self.index[robot_id])
            self._lost.append(robot_id)

    def rejoin(self, robot_id: str) -> None:
        """Let a dropped robot back in, where it stood when it left."""
        self.alive[self.index[robot_id]] = True
        self._gone.discard(self.index[robot_id])

    def truth(self) -> np.ndarray:
        """Every robot's true pose ``(x, y, z, heading)`` in the beacons' global frame, (N, 4)."""
        position = self.frame.to_global(self.poses[:, :3])
        heading = self.frame.heading_to_global(self.poses[:, 3])
        return np.concatenate([position, heading[:, None]], axis=1)

    def initial_inboxes(self) -> dict[str, Inbox]:
        """The empty inboxes of tick 0."""
        return {rid: Inbox(tick=0) for rid, live in zip(self.ids, self.alive) if live}

    def step(self, replies: Mapping[str, Reply]) -> dict[str, Inbox]:
        """Deliver tick ``k``'s packets, move every robot to ``k + 1``, return the next inboxes.

        ``replies`` must hold one reply of the current tick per live robot; replies of dead or
        unknown robots are ignored.
        """
        tick = self.tick
        air = self._on_air(replies)
        plan = self._plan
        if plan is None or not plan.reusable or self._planned_for is not air:
            if self._planner_for is not air.tx:
                self._planner, self._planner_for = DeliveryPlanner(self.rules, self._rssi, self._loss), air.tx
            plan = self._plan = self._planner.plan(self._transmissions_now(air), air.rx, tick)
            self._planned_for, self._noise, self._powers, self._read = air, None, None, None
            # The robots whose poses the plan's powers depend on: its receivers, and the senders
            # of the packets that reach a reading (only the delivered ones, when isolated).
            self._involved = np.zeros(len(self.ids), dtype=bool)
            self._involved[plan.robot] = True
            self._involved[air.tx.sender.take(plan.packet) if plan.isolated else air.tx.sender] = True
        deliveries, readings = self._readings(air, tick)
        odometry, moved = self._move(air.order, replies)
        if moved and self._involved[moved].any():
            self._powers = self._read = None  # made at poses that no longer hold
        lost, self._lost = tuple(self._lost), []

        # The runs of each robot's inbox follow from the deliveries' pairs: the plan's own, for
        # as long as it holds, unless the SIR threshold dropped some.
        if self._runs is None or self._runs_for is not deliveries.robot:
            self._runs, self._runs_for = self._inbox_runs(air, deliveries), deliveries.robot
        runs = self._runs
        inboxes = {}
        for rid, tuned_to, sources, start, stop, shape, coordinates, ranges, i in runs:
            inboxes[rid] = Inbox(tick + 1, tuned_to, sources, readings[start:stop].reshape(shape), dict(coordinates),
                                 dict(ranges), odometry[i], lost)
        self.tick = tick + 1
        return inboxes

    def _on_air(self, replies: Mapping[str, Reply]) -> "_OnAir":
        """What the live robots' replies put on air this tick: the last tick's while every one
        tunes the same channel and sends the same bursts (a commitment, a beacon serving); a
        new one with the last tick's packets while they only tune other channels."""
        current = tuple(map(replies.get, self.ids))
        if self._gone:
            current = tuple(None if i in self._gone else r for i, r in enumerate(current))
        air = self._air
        if air is not None and all(map(operator.is_, current, air.replies)):
            return air
        if air is not None and all(map(_same_packets, current, air.replies)):
            # New replies that put the same packets on air (the batch simulator's, each tick;
            # agents tuning to another beacon): the packets hold, but what the bursts announce
            # is taken from these, bit for bit (0.0 == -0.0), so the inboxes' runs are made
            # again. While every robot tunes the same channel, the plan holds too.
            order, tx, burst_of_packet = air.order, air.tx, air.burst_of_packet
            bursts = [(self.ids[i], burst) for i in order for burst in current[i].bursts]
            if all(current[i].channel == air.replies[i].channel for i in order):
                air.replies, air.bursts, self._runs = current, bursts, None
                return air
        else:
            order = [i for i, reply in enumerate(current) if reply is not None]
            tx, bursts, burst_of_packet = self._transmissions(order, replies)
        tuned = [int(current[i].channel) for i in order]
        channel = np.full(len(self.ids), -1, dtype=np.int64)
        channel[order] = tuned
        self._air = air = _OnAir(current, order, tuned, self._receivers(channel), tx, bursts, burst_of_packet)
        return air

    def _transmissions_now(self, air: "_OnAir") -> Transmissions:
        """The packets on air, from where their senders stand this tick."""
        tx = air.tx
        return Transmissions(self.poses[:, :3].take(tx.sender, axis=0), tx.channel, tx.slot, tx.power, tx.sender, tx.sender_key)

    def _readings(self, air: "_OnAir", tick: int) -> tuple[Deliveries, np.ndarray]:
        """This tick's deliveries and their readings, (E,). While the plan's robots stand still
        their powers hold, and so they are read once for every tick of noise drawn ahead."""
        if self._read is None or not self._read[0] <= tick < self._read[0] + len(self._read[1].readings):
            if self._powers is None:
                self._powers = received_powers(self.model, self.rules, self._plan, self._transmissions_now(air), air.rx)
            normals = self._normals(air, tick)
            if len(normals) > 1 and not self._standing(air):
                normals = normals[:1]  # this tick's: a robot of the plan moves on
            self._read = (tick, read_powers(self.model, self._powers, normals))
        first, block = self._read
        return block, block.readings[tick - first]

    def _standing(self, air: "_OnAir") -> bool:
        """Whether every robot of the plan is commanded to stand still (its reply says no
        motion): their powers hold for as long as their replies do."""
        replies = air.replies
        return all(tuple(replies[i].command) == (0.0, 0.0) for i in np.flatnonzero(self._involved).tolist())

    def _normals(self, air: "_OnAir", tick: int) -> np.ndarray:
        """The plan's noise draws from ``tick`` on, (ticks, E): drawn ahead, in one block, for
        as many ticks as every reply commits to (up to ``NOISE_TICKS_AHEAD`` and
        ``NOISE_BLOCK_DRAWS`` draws), since a reusable plan holds that long; one tick's when
        nothing is committed."""
        if self._noise is None or not self._noise[0] <= tick < self._noise[0] + len(self._noise[1]):
            committed = min((r.committed_until for r in air.replies if r is not None), default=tick)
            entries = max(1, len(self._plan.noise_state))
            ticks = max(1, min(committed - tick + 1, NOISE_TICKS_AHEAD, NOISE_BLOCK_DRAWS // entries))
            if not self._plan.reusable:
                ticks = 1  # remade next tick
            self._noise = (tick, self._plan.noise(tick, ticks))
        return self._noise[1][tick - self._noise[0]:]

    def _inbox_runs(self, air: "_OnAir", deliveries) -> list[tuple]:
        """Per listening robot: ``(id, channel, sources, first and end reading, readings shape,
        coordinates, ranges, robot index)`` of its inbox from ``deliveries``."""
        # Runs of packets from one burst at one robot: pairs come sorted by robot, then packet,
        # and a burst's packets are consecutive, so a run starts where (robot, burst) changes.
        # Found for all robots at once; per-run, not per-packet, work from here on.
        bursts, burst_of_packet = air.bursts, air.burst_of_packet
        n_pairs = len(deliveries.robot)
        run_key = deliveries.robot * len(bursts) + burst_of_packet[deliveries.packet]
        new_run = np.empty(n_pairs, dtype=bool)
        new_run[:1] = True
        np.not_equal(run_key[1:], run_key[:-1], out=new_run[1:])
        run_start = new_run.nonzero()[0]
        run_robot = deliveries.robot[run_start].tolist()
        run_burst = burst_of_packet[deliveries.packet[run_start]].tolist()
        run_bounds = [*run_start.tolist(), n_pairs]

        # A robot's pairs, runs and readings are contiguous, in robot order, and only the robots
        # of ``order`` listen.
        runs = []
        run, entry = 0, 0
        for i, tuned_to in zip(air.order, air.tuned):
            sources, coordinates, ranges, packets = [], {}, {}, 0
            while run < len(run_robot) and run_robot[run] == i:
                who, burst = bursts[run_burst[run]]
                count = run_bounds[run + 1] - run_bounds[run]
                sources.append(Source(who, burst.role, count))
                if burst.coordinates is not None:
                    coordinates[burst.role] = burst.coordinates
                if burst.ranges is not None:
                    ranges[burst.role] = burst.ranges
                packets += count
                run += 1
            size = packets * self._rx_count[i]
            runs.append((self.ids[i], tuned_to, tuple(sources), entry, entry + size, (packets, self._rx_count[i]),
                         coordinates, ranges, i))
            entry += size
        # Robots outside ``order`` are tuned to -1 and receive nothing: every run was handed out.
        assert run == len(run_robot) and entry == deliveries.readings.shape[-1]
        return runs

    def _transmissions(
        self, order: list[int], replies: Mapping[str, Reply]
    ) -> tuple[Transmissions, list[tuple[str, Burst]], np.ndarray]:
        """Every packet on air, the bursts ``(sender id, burst)`` they belong to, and the burst
        index of each packet."""
        sender, channel, slot, burst_of_packet, power, bursts = [], [], [], [], [], []
        for i in order:
            for burst in replies[self.ids[i]].bursts:
                n = len(burst.slots)
                sender += [i] * n
                channel += [burst.channel] * n
                slot += burst.slots
                burst_of_packet += [len(bursts)] * n
                power += [self._tx_power.get(burst.kind, 1.0)] * n
                bursts.append((self.ids[i], burst))
        # One conversion for the four integer columns (each conversion has a fixed cost).
        sender_arr, channel_arr, slot_arr, burst_arr = np.array([sender, channel, slot, burst_of_packet], dtype=np.int64)
        tx = Transmissions(
            position=self.poses[:, :3].take(sender_arr, axis=0),  # refreshed by _transmissions_now
            channel=channel_arr,
            slot=slot_arr,
            power=np.array(power, dtype=float),
            sender=sender_arr,
            sender_key=self.keys.take(sender_arr),
        )
        return tx, bursts, burst_arr

    def _receivers(self, channel: np.ndarray) -> Receivers:
        return Receivers(
            position=self._rx_position,
            owner=self._rx_owner,
            index=self._rx_index,
            centre=self.poses[:, :3],
            channel=channel,
            robot_key=self.keys,
            link_state=self._link_state,
        )

    def _move(self, order: list[int], replies: Mapping[str, Reply]) -> tuple[dict[int, tuple[float, float]], list[int]]:
        """Each stepping robot's odometry, and the robots whose pose changed."""
        dt = self.scenario.dt_s
        sigma = self.scenario.agent.motion.odometry_sigma
        odometry, moved = {}, []
        self.clamped = []
        for i in order:
            command = tuple(replies[self.ids[i]].command)
            if command == (0.0, 0.0):  # standing still, the common case
                odometry[i] = (0.0, 0.0)
                continue
            v, omega = command
            if not (math.isfinite(v) and math.isfinite(omega)):
                v, omega = 0.0, 0.0
            elif abs(v) > self._max_speed or abs(omega) > self._max_turn:
                v = min(max(v, -self._max_speed), self._max_speed)
                omega = min(max(omega, -self._max_turn), self._max_turn)
            if (v, omega) != command:
                self.clamped.append((self.ids[i], command))
            if v == 0.0 and omega == 0.0:
                odometry[i] = (0.0, 0.0)
            else:
                moved.append(i)
                h = self.poses[i, 3]
                self.poses[i, 0] += v * dt * np.cos(h)
                self.poses[i, 1] += v * dt * np.sin(h)
                self.poses[i, 3] = h + omega * dt
                rows = slice(self._rx_start[i], self._rx_start[i + 1])
                self._rx_position[rows] = receiver_positions(self.poses[i], self.layouts[i])[0]
                n = self._odometry.normal(self.keys[i], self.tick, np.arange(2))
                odometry[i] = (float(v * dt * (1 + sigma * n[0])), float(omega * dt * (1 + sigma * n[1])))
        return odometry, moved
