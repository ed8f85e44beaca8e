"""rssi-swarm: robot swarms that localize themselves in one global frame from RSSI alone.

The public API is curated here; the submodules hold the pure core (``geometry``, ``radio``,
``estimators``, ``crlb``, ``config``, ``world``, ``protocol``, ``sim``) and the process shells.
"""

from .config import Scenario, ScenarioError, load_scenario, parse_scenario
from .crlb import Bound, crlb
from .estimators import BeaconObservation, Fix, Measurement, get_estimator
from .evaluate import FixRecord
from .geometry import Layout, basic_layout, beacon_frame, enhanced_layout
from .radio import LogDistanceModel, WebotsModel
from .sim import BatchResult, run_batch

__version__ = "0.1.0"

__all__ = [
    "BatchResult",
    "BeaconObservation",
    "Bound",
    "Fix",
    "FixRecord",
    "Layout",
    "LogDistanceModel",
    "Measurement",
    "Scenario",
    "ScenarioError",
    "WebotsModel",
    "basic_layout",
    "beacon_frame",
    "crlb",
    "enhanced_layout",
    "get_estimator",
    "load_scenario",
    "parse_scenario",
    "run_batch",
]
