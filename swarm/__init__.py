"""rssi-swarm: robot swarms that localize themselves in one global frame from RSSI alone.

The public API is curated here; the submodules hold the pure core (``geometry``, ``radio``,
``estimators``, ``crlb``, ``config``, ``world``, ``protocol``, ``sim``) and the process shells.
Names are imported on first use, so a robot process that needs only its program and the bus
does not pay for the rest (memory per process matters at 64+ processes).
"""

from importlib import import_module

__version__ = "0.1.0"

_EXPORTS = {
    "BatchResult": "sim",
    "BeaconObservation": "estimators",
    "Bound": "crlb",
    "Fix": "estimators",
    "FixRecord": "evaluate",
    "Layout": "geometry",
    "LogDistanceModel": "radio",
    "Measurement": "estimators",
    "Scenario": "config",
    "ScenarioError": "config",
    "WebotsModel": "radio",
    "basic_layout": "geometry",
    "beacon_frame": "geometry",
    "enhanced_layout": "geometry",
    "get_estimator": "estimators",
    "load_scenario": "config",
    "parse_scenario": "config",
    "run_batch": "sim",
}

__all__ = sorted(_EXPORTS)


def __getattr__(name: str):
    if name in _EXPORTS:
        value = getattr(import_module(f".{_EXPORTS[name]}", __name__), name)
        globals()[name] = value
        return value
    raise AttributeError(f"module 'swarm' has no attribute {name!r}")


def __dir__():
    return sorted(list(globals()) + __all__)
