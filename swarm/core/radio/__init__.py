"""Radio models: mean received power, per-packet noise, ranging, and cross-talk reception.

Two signal models share one interface:

- :class:`WebotsModel` (default, the seed paper's simulator): ``S = P / d**2`` and each packet's
  reading is ``S * (1 + sigma * n)`` with ``n ~ N(0, 1)`` (Webots ``signalStrengthNoise``: the
  standard deviation is proportional to the signal). Readings are linear power.
- :class:`LogDistanceModel`: ``RSSI = P0 - 10 * eta * log10(d / d0) + sigma_dB * n`` in dBm
  (log-distance path loss with log-normal shadowing, drawn per packet).

A receiver's reading is the *total* in-channel power during the packet (RSSI is a power meter):
co-channel transmissions that overlap it in time (same tick and slot) add their power, adjacent
channels leak ``adjacent_leak`` of theirs. Readings are averaged per receiver over ``K`` packets
in the model's own unit (linear for Webots, dBm for log-distance) and turned into a range with
:meth:`range_from_reading`.

- :mod:`~swarm.core.radio.models`: the signal models;
- :mod:`~swarm.core.radio.channels`: the channels' rules, packets, receivers and deliveries;
- :mod:`~swarm.core.radio.planning`: who receives which packet (:func:`plan_deliveries`);
- :mod:`~swarm.core.radio.planner`: plans kept per robot and channel (:class:`DeliveryPlanner`);
- :mod:`~swarm.core.radio.reading`: powers and readings of a plan, and :func:`receive`, the
  reference path made from nothing kept.
"""

from swarm.core.radio.channels import Channels, Deliveries, Receivers, Transmissions
from swarm.core.radio.models import LogDistanceModel, RadioModel, WebotsModel
from swarm.core.radio.planner import DeliveryPlanner
from swarm.core.radio.planning import DeliveryPlan, plan_deliveries, reusable_plans
from swarm.core.radio.reading import (
    MIN_DISTANCE_M,
    ReceivedPowers,
    read_deliveries,
    read_powers,
    receive,
    received_powers,
)

__all__ = [
    "MIN_DISTANCE_M", "Channels", "Deliveries", "DeliveryPlan", "DeliveryPlanner", "LogDistanceModel", "RadioModel",
    "ReceivedPowers", "Receivers", "Transmissions", "WebotsModel", "plan_deliveries", "read_deliveries", "read_powers",
    "receive", "received_powers", "reusable_plans",
]
