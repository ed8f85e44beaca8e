"""The core radio objects a scenario's ``[radio]`` table describes."""

from __future__ import annotations

import math
import warnings

from swarm.core.radio import MIN_DISTANCE_M, Channels, LogDistanceModel, RadioModel, WebotsModel
from swarm.core.scenario.schema import RadioConfig, Scenario


def peak_power(scenario: Scenario) -> float:
    """Received power (the model's unit) of all the scenario's robots sending in one slot at
    the strongest transmit power, each at the distance floor ``MIN_DISTANCE_M``; inf when that
    overflows."""
    strongest = max(scenario.beacons.tx_power, scenario.messages.tx_power)
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", RuntimeWarning)  # numpy overflow: inf is the answer
            return float(signal_model(scenario.radio).mean_power(MIN_DISTANCE_M)) * strongest * len(scenario.robots)
    except OverflowError:  # Python's float power raises instead
        return math.inf


def signal_model(radio: RadioConfig, tx_power: float = 1.0) -> RadioModel:
    """The core radio model a :class:`RadioConfig` describes, for an emitter sending at
    ``tx_power`` times the radio's power (linear): Webots ``P = power * tx_power``,
    log-distance ``p0_dbm + 10 log10(tx_power)`` (the medium scales every packet's power by
    its sender's factor; a robot reading beacons inverts with the beacons' one)."""
    if radio.model == "webots":
        return WebotsModel(power=radio.power * tx_power, sigma=radio.sigma)
    p0_dbm = radio.p0_dbm + 10.0 * math.log10(tx_power)
    return LogDistanceModel(p0_dbm=p0_dbm, d0_m=radio.d0_m, exponent=radio.exponent, sigma_db=radio.sigma_db)


def channel_rules(radio: RadioConfig) -> Channels:
    """Coupling and loss rules of a :class:`RadioConfig`."""
    return Channels(
        adjacent_leak=radio.adjacent_leak,
        max_range_m=radio.max_range_m,
        loss_probability=radio.loss_probability,
        sir_threshold_db=radio.sir_threshold_db,
    )
