"""The world: ground truth, motion and radio delivery; the core of the medium service.

One :meth:`World.step` per tick: given every live robot's :class:`Report` for tick ``k`` it
computes what each robot's radio receives during tick ``k`` (poses at tick ``k``), integrates the
motion commands to tick ``k + 1``, and returns each robot's :class:`Inbox` for tick ``k + 1``.
The batch simulator and the medium process both drive exactly this class.

Motion is a unicycle integrated per tick (Euler, heading at the start of the tick):
``x += v dt cos(h)``, ``y += v dt sin(h)``, ``h += omega dt``. Odometry reports the commanded
displacement with relative noise ``odometry_sigma`` on distance and turn. A robot cannot drive
faster than its motors: a command beyond the scenario's ``speed_mps`` / ``turn_rate_rps`` is
clamped to them, and a non-finite one is no motion (both listed in :attr:`World.clamped`), so
no report can take a pose, and the packets sent from it, to inf or NaN.
"""

from __future__ import annotations

import math
from collections.abc import Mapping

import numpy as np

from .config import BEACON_ROLE_NAMES, Scenario, channel_rules, signal_model
from .geometry import Frame, beacon_frame, receiver_positions
from .messages import Burst, Inbox, Report, Source
from .radio import DeliveryPlan, Receivers, Transmissions, plan_deliveries, read_deliveries
from .rng import Stream, name_key


class World:
    """Ground truth of a scenario's robots, advanced one tick at a time."""

    def __init__(self, scenario: Scenario) -> None:
        self.scenario = scenario
        self.ids = [r.id for r in scenario.robots]
        self.index = {rid: i for i, rid in enumerate(self.ids)}
        self.layouts = [scenario.layout_of(r) for r in scenario.robots]
        self.poses = np.array([[*r.position, np.radians(r.heading_deg)] for r in scenario.robots], dtype=float)
        self.alive = np.ones(len(self.ids), dtype=bool)
        self.keys = np.array([name_key(rid) for rid in self.ids], dtype=np.uint64)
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
        # A hair above the limits: the agents' plans reach them up to rounding (swarm.protocol).
        self._max_speed = motion.speed_mps * (1.0 + 1e-9)
        self._max_turn = motion.turn_rate_rps * (1.0 + 1e-9)
        # Receiver rows are fixed; their positions change only when a robot moves.
        self._rx_owner = np.concatenate([np.full(l.size, i) for i, l in enumerate(self.layouts)])
        self._rx_index = np.concatenate([np.arange(l.size) for l in self.layouts])
        self._rx_count = [l.size for l in self.layouts]
        self._rx_start = np.concatenate([[0], np.cumsum(self._rx_count)])
        self._rx_position = np.concatenate([receiver_positions(self.poses[i], l)[0] for i, l in enumerate(self.layouts)])
        # The last tick's delivery plan and what it was planned for (listeners' channels, and
        # the packets' senders, channels and slots): a reusable plan holds while those stay
        # the same, as they do for the many ticks a protocol keeps its beacons and listeners.
        self._plan: DeliveryPlan | None = None
        self._planned_for: tuple[bytes, ...] = ()

    def remove(self, robot_id: str) -> None:
        """Drop a robot that died: it no longer transmits, receives or moves, and every other
        robot's next inbox says so."""
        if self.alive[self.index[robot_id]]:
            self.alive[self.index[robot_id]] = False
            self._lost.append(robot_id)

    def rejoin(self, robot_id: str) -> None:
        """Let a dropped robot back in, where it stood when it left."""
        self.alive[self.index[robot_id]] = True

    def truth(self) -> np.ndarray:
        """Every robot's true pose ``(x, y, z, heading)`` in the beacons' global frame, (N, 4)."""
        position = self.frame.to_global(self.poses[:, :3])
        heading = self.frame.heading_to_global(self.poses[:, 3])
        return np.concatenate([position, heading[:, None]], axis=1)

    def initial_inboxes(self) -> dict[str, Inbox]:
        """The empty inboxes of tick 0."""
        return {rid: Inbox(tick=0) for rid, live in zip(self.ids, self.alive) if live}

    def step(self, reports: Mapping[str, Report]) -> dict[str, Inbox]:
        """Deliver tick ``k``'s packets, move every robot to ``k + 1``, return the next inboxes.

        ``reports`` must hold one report of the current tick per live robot; reports of dead or
        unknown robots are ignored.
        """
        tick = self.tick
        ids = self.ids
        order = [i for i, live in enumerate(self.alive.tolist()) if live and ids[i] in reports]
        tuned = [int(reports[ids[i]].channel) for i in order]
        channel = np.full(len(ids), -1, dtype=np.int64)
        channel[order] = tuned
        tx, bursts, burst_of_packet = self._transmissions(order, reports)
        rx = self._receivers(channel)
        planned_for = (channel.tobytes(), tx.sender.tobytes(), tx.channel.tobytes(), tx.slot.tobytes())
        if self._plan is None or not self._plan.reusable or planned_for != self._planned_for:
            self._plan = plan_deliveries(self.rules, tx, rx, tick, self._rssi, self._loss)
            self._planned_for = planned_for
        deliveries = read_deliveries(self.model, self.rules, self._plan, tx, rx, tick)
        odometry = self._move(order, reports)
        lost, self._lost = tuple(self._lost), []

        # Runs of packets from one burst at one robot: pairs come sorted by robot, then packet,
        # and a burst's packets are consecutive, so a run starts where (robot, burst) changes.
        # Found for all robots at once; per-run, not per-packet, work from here on.
        n_pairs = len(deliveries.robot)
        run_key = deliveries.robot * len(bursts) + burst_of_packet[deliveries.packet]
        new_run = np.empty(n_pairs, dtype=bool)
        new_run[:1] = True
        np.not_equal(run_key[1:], run_key[:-1], out=new_run[1:])
        run_start = new_run.nonzero()[0]
        run_robot = deliveries.robot[run_start].tolist()
        run_burst = burst_of_packet[deliveries.packet[run_start]].tolist()
        run_bounds = [*run_start.tolist(), n_pairs]

        # Split into per-robot inboxes: a robot's pairs, runs and readings are contiguous, in
        # robot order, and only the robots of ``order`` listen.
        inboxes = {}
        run, entry = 0, 0
        for i, tuned_to in zip(order, tuned):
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
            readings = deliveries.readings[entry : entry + size].reshape(packets, self._rx_count[i])
            entry += size
            inboxes[ids[i]] = Inbox(tick + 1, tuned_to, tuple(sources), readings, coordinates, ranges, odometry[i], lost)
        # Robots outside ``order`` are tuned to -1 and receive nothing: every run was handed out.
        assert run == len(run_robot) and entry == len(deliveries.readings)
        self.tick = tick + 1
        return inboxes

    def _transmissions(
        self, order: list[int], reports: Mapping[str, Report]
    ) -> tuple[Transmissions, list[tuple[str, Burst]], np.ndarray]:
        """Every packet on air, the bursts ``(sender id, burst)`` they belong to, and the burst
        index of each packet."""
        sender, channel, slot, burst_of_packet, power, bursts = [], [], [], [], [], []
        for i in order:
            for burst in reports[self.ids[i]].bursts:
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
            position=self.poses[:, :3].take(sender_arr, axis=0),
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

    def _move(self, order: list[int], reports: Mapping[str, Report]) -> dict[int, tuple[float, float]]:
        dt = self.scenario.dt_s
        sigma = self.scenario.agent.motion.odometry_sigma
        odometry = {}
        self.clamped = []
        for i in order:
            v, omega = command = tuple(reports[self.ids[i]].command)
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
                h = self.poses[i, 3]
                self.poses[i, 0] += v * dt * np.cos(h)
                self.poses[i, 1] += v * dt * np.sin(h)
                self.poses[i, 3] = h + omega * dt
                rows = slice(self._rx_start[i], self._rx_start[i + 1])
                self._rx_position[rows] = receiver_positions(self.poses[i], self.layouts[i])[0]
                n = self._odometry.normal(self.keys[i], self.tick, np.arange(2))
                odometry[i] = (float(v * dt * (1 + sigma * n[0])), float(omega * dt * (1 + sigma * n[1])))
        return odometry
