"""The paper's stop-and-listen fix as a part programs are built from.

:class:`BeaconFix` listens to beacons A, B, C in turn, averages ``packets`` packets per receiver
from each, and then localizes with the scenario's localizer. The built-in agent is made of one;
a user's program uses it the same way::

    class GoTo(swarm.Program):
        def __init__(self, spec, goal=(2.0, 1.0)):
            super().__init__(spec)
            self.listening = swarm.BeaconFix(spec)

        def step(self, inbox):
            fix = self.listening.add(inbox)          # feed it every inbox
            if fix is None:                          # still listening: stand still, tuned in
                return swarm.Action(listen=self.listening.channel,
                                    until=self.listening.committed_until(inbox.tick))
            ...                                      # a fix (global frame): steer by it
"""

from __future__ import annotations

import math

from swarm.core.estimators import BEACON_ROLES, Fix, Measurement
from swarm.core.messages import Inbox, RobotSpec
from swarm.core.plugins import load_localizer, needs_beacon_coordinates
from swarm.core.programs.common import Accumulator
from swarm.core.scenario import signal_model


class BeaconFix:
    """One fix from the beacons at a time: listen to :attr:`channel`, :meth:`add` every inbox.

    Parameters
    ----------
    spec : RobotSpec
        The robot's spec: its receivers, the beacons' channels and packet rate, the radio
        model it inverts readings with.
    localizer : str, optional
        A localizer reference (:func:`swarm.core.plugins.load_localizer`); default the
        scenario's ``agent.localizer``.
    packets : int, optional
        Packets averaged per receiver from each beacon; default ``agent.packets_per_source``.

    The robot must stand still while it listens: the readings of one fix are averaged as if
    taken at one pose. Readings that are not finite, or of another layout's shape, are counted
    in :attr:`rejected_readings`, never averaged. With a localizer that needs the beacons'
    coordinates, packets that do not carry them yet (beacons still surveying) are skipped.
    """

    def __init__(self, spec: RobotSpec, localizer: str | None = None, packets: int | None = None) -> None:
        self.spec = spec
        self.layout = spec.layout
        self.packets = spec.agent.packets_per_source if packets is None else packets
        self.localize = load_localizer(spec.agent.localizer if localizer is None else localizer)
        self.needs_coordinates = needs_beacon_coordinates(self.localize)
        self.model = signal_model(spec.radio, spec.beacons.tx_power)  # it ranges the beacons
        self.rejected_readings = 0
        self._per_tick = max(1, math.ceil(spec.beacons.packet_rate_hz * spec.dt_s - 1e-9))
        self.restart()

    def restart(self) -> None:
        """Drop what it heard so far and start again with beacon A (a beacon left, or the
        robot moved)."""
        self.target = 0  # index into BEACON_ROLES
        self.accumulators = {role: Accumulator.empty(self.layout.size) for role in BEACON_ROLES}

    @property
    def role(self) -> str:
        """The beacon it listens to now."""
        return BEACON_ROLES[self.target]

    @property
    def channel(self) -> int:
        """The channel to listen to now: the current beacon's."""
        return self.spec.beacon_channels[BEACON_ROLES[self.target]]

    def add(self, inbox: Inbox) -> Fix | None:
        """Take what ``inbox`` heard from the current beacon; the fix once all three have been
        heard ``packets`` times at every receiver (then it starts over), else None."""
        role = BEACON_ROLES[self.target]
        acc = self.accumulators[role]
        if inbox.channel == self.spec.beacon_channels[role] and (not self.needs_coordinates or role in inbox.coordinates):
            self.rejected_readings += acc.add(inbox.packets(role=role))
            if role in inbox.coordinates:
                acc.coordinates = inbox.coordinates[role]
        if acc.count.min() < self.packets:
            return None
        self.target += 1
        if self.target < len(BEACON_ROLES):
            return None
        measurement = Measurement(self.layout, self.model, {r: a.observation() for r, a in self.accumulators.items()},
                                  min_packets=self.packets)
        self.restart()
        return self.localize(measurement, planar=self.spec.agent.planar)

    def committed_until(self, tick: int) -> int:
        """The last tick the robot can commit to listening on :attr:`channel` from ``tick``:
        the current beacon cannot have sent ``packets`` packets to every receiver sooner."""
        missing = self.packets - int(self.accumulators[BEACON_ROLES[self.target]].count.min())
        return tick + max(1, math.ceil(missing / self._per_tick)) - 1
