"""The world: ground truth of a scenario's robots, advanced one tick at a time."""

from __future__ import annotations

from collections import Counter
from collections.abc import Mapping

import numpy as np

from swarm.core.geometry import Frame, beacon_frame, receiver_positions
from swarm.core.messages import Inbox, Reply
from swarm.core.rng import Stream, name_word
from swarm.core.scenario import BEACON_ROLE_NAMES, Scenario, channel_rules, signal_model
from swarm.core.world.air import AirKeys
from swarm.core.world.cache import DeliveryCache
from swarm.core.world.delivery import Delivery
from swarm.core.world.motion import Motion


class World:
    """Ground truth of a scenario's robots, advanced one tick at a time.

    ``cache=False`` keeps nothing from one tick to the next (:mod:`swarm.core.world.cache`):
    every tick's deliveries are made afresh by :func:`swarm.core.radio.receive`, with the same
    readings bit for bit.
    """

    def __init__(self, scenario: Scenario, cache: bool = True) -> None:
        self.scenario = scenario
        self.ids = [r.id for r in scenario.robots]
        self.index = {rid: i for i, rid in enumerate(self.ids)}
        self.layouts = [scenario.layout_of(r) for r in scenario.robots]
        self.poses = np.array([[*r.position, np.radians(r.heading_deg)] for r in scenario.robots], dtype=float)
        self.alive = np.ones(len(self.ids), dtype=bool)
        self._gone: set[int] = set()  # the robots alive is False for: asked every tick
        #: Each robot's id as a noise counter word (:func:`swarm.core.rng.name_word`).
        self.words = np.array([name_word(rid) for rid in self.ids], dtype=np.uint64)
        roles = {r.role: i for i, r in enumerate(scenario.robots)}
        a, b, c = (self.poses[roles[name], :3] for name in BEACON_ROLE_NAMES)
        #: The global frame of the beacons' true positions, to express truth as robots see it.
        self.frame: Frame = beacon_frame(a, b, c)
        self.tick = 0
        self._lost: list[str] = []
        #: The robots whose command the last step clamped, with what they commanded.
        self.clamped: list[tuple[str, tuple[float, float]]] = []
        #: Data messages delivered so far per link, ``(sender, receiver) -> count``.
        self.message_links: Counter[tuple[str, str]] = Counter()
        motion = scenario.agent.motion
        self._motion = Motion(scenario.dt_s, motion.speed_mps, motion.turn_rate_rps, motion.odometry_sigma,
                              Stream(scenario.seed, "odometry"), motion.odometry_drift_rad_per_m)
        # Receiver rows are fixed; their positions change only when a robot moves.
        self._rx_start = np.concatenate([[0], np.cumsum([layout.size for layout in self.layouts])])
        self._rx_position = np.concatenate([receiver_positions(self.poses[i], l)[0] for i, l in enumerate(self.layouts)])
        self._delivery = Delivery(
            signal_model(scenario.radio), channel_rules(scenario.radio), Stream(scenario.seed, "rssi"),
            Stream(scenario.seed, "loss"), self.words,
            rx_owner=np.concatenate([np.full(l.size, i) for i, l in enumerate(self.layouts)]),
            rx_index=np.concatenate([np.arange(l.size) for l in self.layouts]),
            rx_position=self._rx_position,
            tx_power={"beacon": scenario.beacons.tx_power, "message": scenario.messages.tx_power},
            cache=DeliveryCache(enabled=cache),
        )
        self._keys: AirKeys | None = None  # the last tick's, to skip working out the same again
        self._moved = True  # whether a pose changed in the last step (or none was taken)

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
        current = tuple(map(replies.get, self.ids))
        if self._gone:
            current = tuple(None if i in self._gone else r for i, r in enumerate(current))
        keys = self._keys = AirKeys.of(current, self._keys)
        air, runs, readings = self._delivery.deliver(self.ids, keys, self.poses, tick, self._moved)
        odometry, moved, clamped = self._motion.drive(self.poses, current, air.order, self.words, tick)
        self._moved = bool(moved)
        for i in moved:
            rows = slice(self._rx_start[i], self._rx_start[i + 1])
            self._rx_position[rows] = receiver_positions(self.poses[i], self.layouts[i])[0]
        self.clamped = [(self.ids[i], command) for i, command in clamped]
        lost, self._lost = tuple(self._lost), []
        inboxes = {}
        for rid, tuned_to, sources, start, stop, shape, coordinates, ranges, i in runs:
            inboxes[rid] = Inbox(tick + 1, tuned_to, sources, readings[start:stop].reshape(shape), dict(coordinates),
                                 dict(ranges), odometry[i], lost)
            if keys.messages:
                for source in sources:
                    if source.payload is not None:
                        self.message_links[source.sender, rid] += source.count
        self.tick = tick + 1
        return inboxes
