"""rssi-swarm: robot swarms that localize themselves in one global frame from RSSI alone.

The public API is curated here: a robot program subclasses :class:`Program` and answers each
:class:`Inbox` with an :class:`Action` (see :mod:`swarm.core.programs.api`). ``swarm.core`` holds the pure core (geometry, radio, estimators,
crlb, scenario, world, programs, the batch simulator), ``swarm.wire`` the wire boundary (keys,
codec, bus) and ``swarm.runtime`` what every process shares; the processes live in ``services``.
Names are imported on first use, so a robot process that needs only its program and the bus
does not pay for the rest (memory per process matters at 64+ processes).
"""

from importlib import import_module

__version__ = "0.1.0"

_EXPORTS = {
    # Writing a robot program (swarm.core.programs.api).
    "Action": "core.programs",
    "BeaconFix": "core.programs",
    "Burst": "core.messages",
    "FOREVER": "core.messages",
    "Inbox": "core.messages",
    "Message": "core.messages",
    "Program": "core.programs",
    "RobotSpec": "core.messages",
    # Scenarios, runs and results.
    "BatchResult": "core.sim",
    "BeaconObservation": "core.estimators",
    "Bound": "core.crlb",
    "Fix": "core.estimators",
    "FixRecord": "core.evaluate",
    "Layout": "core.geometry",
    "LogDistanceModel": "core.radio",
    "Measurement": "core.estimators",
    "Scenario": "core.scenario",
    "ScenarioError": "core.scenario",
    "WebotsModel": "core.radio",
    "basic_layout": "core.geometry",
    "beacon_frame": "core.geometry",
    "enhanced_layout": "core.geometry",
    "get_estimator": "core.estimators",
    "load_scenario": "core.scenario",
    "parse_scenario": "core.scenario",
    "run_batch": "core.sim",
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
