"""Tracking while moving and cooperative localization: the pure math.

Every state is in the beacons' global frame: planar poses ``(x, y, h)`` in metres and radians,
robots and beacons at z = 0 (receivers at their layout's heights).

- :mod:`~swarm.core.tracking.odometry`: the unicycle step, its Jacobians, the odometry noise;
- :mod:`~swarm.core.tracking.measurement`: receiver distances, their gradient, a mean reading's
  mean, slope and variance (shared by the rest);
- :mod:`~swarm.core.tracking.ekf`: the pose EKF, :func:`predict` and :func:`update` (iterated
  on demand);
- :mod:`~swarm.core.tracking.pcrlb`: the posterior Cramer-Rao bound along a true trajectory;
- :mod:`~swarm.core.tracking.cooperative`: one agent's position from beacons and neighbours,
  and the network's Cramer-Rao bound.

Names are imported on first use, as in :mod:`swarm`: a robot that tracks with the EKF does not
load the cooperative solver or the bound.
"""

from importlib import import_module

_EXPORTS = {
    "CooperativeFix": "cooperative",
    "Correction": "ekf",
    "OdometryNoise": "odometry",
    "TrackState": "ekf",
    "information_step": "pcrlb",
    "jacobians": "odometry",
    "localize_cooperatively": "cooperative",
    "measurement_information": "pcrlb",
    "network_crlb": "cooperative",
    "network_information": "cooperative",
    "position_rms_bound": "pcrlb",
    "predict": "ekf",
    "propagate": "odometry",
    "reading_model": "measurement",
    "receiver_ranges": "measurement",
    "tichavsky_step": "pcrlb",
    "trajectory_pcrlb": "pcrlb",
    "update": "ekf",
}

__all__ = sorted(_EXPORTS)


def __getattr__(name: str):
    if name in _EXPORTS:
        value = getattr(import_module(f".{_EXPORTS[name]}", __name__), name)
        globals()[name] = value
        return value
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


def __dir__():
    return sorted(list(globals()) + __all__)
