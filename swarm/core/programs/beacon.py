"""The beacon program: it stands still, surveys the other beacons when asked to, and serves its
role on its own channel every tick."""

from __future__ import annotations

import math

import numpy as np

from swarm.core.estimators import BEACON_ROLES, Measurement, get_estimator
from swarm.core.messages import FOREVER, Burst, Inbox, RobotSpec
from swarm.core.programs.api import Action, Program
from swarm.core.programs.common import Accumulator, packets_in_tick
from swarm.core.scenario import BEACON_ROLE_NAMES, signal_model
from swarm.core.survey import SurveyError, beacon_coordinates


class BeaconProgram(Program):
    """A beacon stands still and transmits its role on its own channel every tick.

    With ``beacons.survey`` it first surveys (:mod:`swarm.core.survey`): it tunes to each other
    beacon's channel in turn and averages ``survey_packets`` packets at its centre receiver
    ("measure"), then announces its two ranges in its packets and listens until it has heard
    both others' ranges ("share"); from then on every packet carries its global coordinates.
    It transmits throughout (a separate transceiver from its receivers). Once serving at a whole
    number of packets per tick it commits for good (``until=FOREVER``) and answers ``None``.
    """

    def __init__(self, spec: RobotSpec, prior: np.ndarray | None = None) -> None:
        if spec.role not in BEACON_ROLE_NAMES or spec.channel is None:
            raise ValueError(f"{spec.id}: a beacon needs a beacon role and a channel")
        super().__init__(spec)
        self.role = spec.role[-1]
        self.others = [r for r in BEACON_ROLES if r != self.role]
        # Given coordinates (a surveyor's) are announced from the start; else the survey's, once done.
        self.coordinates: tuple[float, float, float] | None = spec.beacons.coordinates.get(self.role)
        self.phase = "measure" if spec.beacons.survey else "serve"
        self.target = 0
        self._centre = spec.layout.centre_index
        self._model = signal_model(spec.radio, spec.beacons.tx_power)  # it ranges the other beacons
        self._sums = {r: [0.0, 0] for r in self.others}
        self.ranges: tuple[float, float, float] | None = None
        self._heard: dict[str, tuple[float, float, float]] = {}
        #: Why the survey failed, if it did (the beacon then serves without coordinates).
        self.survey_failure: str | None = None
        self._rejected_readings = 0
        self._serving = False  # it has answered a standing serve action (until FOREVER)
        per_tick = spec.beacons.packet_rate_hz * spec.dt_s
        self._steady_rate = abs(per_tick - round(per_tick)) < 1e-9
        # A replacement knows roughly where it stands (``prior``, its dead-reckoned pose): it
        # locates itself precisely from the two remaining beacons before it announces anything.
        self.prior = None if prior is None else np.asarray(prior, dtype=float)
        if self.prior is not None:
            self.phase = "locate"
            self._located = {r: Accumulator.empty(spec.layout.size) for r in self.others}

    @property
    def rejected_readings(self) -> int:
        """Readings it could not use (NaN, infinite or of the wrong shape)."""
        return self._rejected_readings

    def step(self, inbox: Inbox) -> Action | None:
        """Survey if still surveying; transmit this tick's packets on the beacon channel."""
        if self._serving and not inbox.lost:
            return None  # committed for good; a change of membership asks again
        channel, events = None, ()
        if self.phase == "locate":
            channel, events = self._locate(inbox)
        if self.phase == "measure":
            channel = self._measure(inbox)
        if self.phase == "share":
            channel, events = self._share(inbox)
        n = packets_in_tick(self.spec.beacons.packet_rate_hz, self.spec.dt_s, inbox.tick)
        burst = Burst.beacon(self.spec.channel, tuple(range(n)), self.role, self.coordinates, self.ranges)
        # Serving at a whole number of packets per tick, it does the same thing every tick.
        self._serving = self.phase == "serve" and self._steady_rate
        return Action(listen=channel, transmit=(burst,) if n else (), done=True,
                      until=FOREVER if self._serving else None, events=events)

    def _locate(self, inbox: Inbox) -> tuple[int | None, tuple[tuple[str, str], ...]]:
        """Average ``survey_packets`` of each remaining beacon, then solve for its own pose."""
        pending = [r for r in self.others if self._located[r].count.min() < self.spec.beacons.survey_packets]
        if pending:
            role = pending[0]
            if inbox.channel == self.spec.beacon_channels[role] and role in inbox.coordinates:
                acc = self._located[role]
                self._rejected_readings += acc.add(inbox.packets(role=role))
                acc.coordinates = inbox.coordinates[role]
            pending = [r for r in self.others if self._located[r].count.min() < self.spec.beacons.survey_packets]
            if pending:
                return self.spec.beacon_channels[pending[0]], ()
        measurement = Measurement(self.spec.layout, self._model, {r: a.observation() for r, a in self._located.items()})
        fix = get_estimator("surveyed")(measurement, planar=self.spec.agent.planar, initial=self.prior, roles=tuple(self.others))
        self.phase = "serve"
        if fix.ok:
            self.coordinates = tuple(float(v) for v in fix.position)
            text = f"{self.spec.id} located itself at {', '.join(f'{v:.3f}' for v in self.coordinates)} as beacon {self.role}"
            return None, (("located", text),)
        self.coordinates = tuple(float(v) for v in self.prior[:3])
        return None, (("locate-failed", f"{self.spec.id}: {fix.reason}; announcing its dead-reckoned position"),)

    def _measure(self, inbox: Inbox) -> int | None:
        role = self.others[self.target]
        if inbox.channel == self.spec.beacon_channels[role]:
            block = inbox.packets(role=role)
            if block.shape[1] != self.spec.layout.size:
                self._rejected_readings += block.size
            elif len(block):
                values = block[:, self._centre]
                finite = np.isfinite(values)
                self._rejected_readings += int((~finite).sum())
                values = values[finite]
                self._sums[role][0] += float(values.sum())
                self._sums[role][1] += len(values)
        if self._sums[role][1] >= self.spec.beacons.survey_packets:
            self.target += 1
            if self.target == len(self.others):
                self._finish_measuring()
                return self._share_channel()
        return self.spec.beacon_channels[self.others[self.target]]

    def _finish_measuring(self) -> None:
        ranges = {self.role: 0.0}
        for role, (total, count) in self._sums.items():
            mean = total / count
            ranges[role] = float(self._model.range_from_reading(mean)) if self._model.valid_reading(mean) else math.nan
        self.ranges = tuple(ranges[r] for r in BEACON_ROLES)
        self._heard[self.role] = self.ranges
        self.phase = "share"

    def _share_channel(self) -> int | None:
        missing = [r for r in self.others if r not in self._heard]
        return self.spec.beacon_channels[missing[0]] if missing else None

    def _share(self, inbox: Inbox) -> tuple[int | None, tuple[tuple[str, str], ...]]:
        for role, ranges in inbox.ranges.items():
            if role in self.others:
                self._heard[role] = tuple(ranges)
        if all(r in self._heard for r in BEACON_ROLES):
            self.phase = "serve"
            try:
                self.coordinates = beacon_coordinates(self._heard)[self.role]
            except SurveyError as exc:
                # It serves without coordinates: agents that need them will wait; say why.
                self.survey_failure = str(exc)
                return None, (("survey-failed", f"beacon {self.role} ({self.spec.id}): {exc}; serving without coordinates"),)
            return None, ()
        return self._share_channel(), ()
