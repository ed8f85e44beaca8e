"""Estimators: each turns a :class:`Measurement` into a :class:`Fix`.

``paper`` is the seed paper's closed form; ``surveyed`` is the joint maximum likelihood with
beacons' coordinates known; ``ml`` is the maximum likelihood without them (the paper's
robot-only setting). Look one up by name with :func:`get_estimator`.
"""

from collections.abc import Callable

from . import ml, paper, surveyed
from .base import BEACON_ROLES, REASONS, BeaconObservation, Fix, Measurement

Estimator = Callable[..., Fix]

ESTIMATORS: dict[str, Estimator] = {
    paper.METHOD: paper.estimate,
    surveyed.METHOD: surveyed.estimate,
    ml.METHOD: ml.estimate,
}


def get_estimator(name: str) -> Estimator:
    """The estimator called ``name`` (one of :data:`ESTIMATORS`)."""
    try:
        return ESTIMATORS[name]
    except KeyError:
        raise ValueError(f"unknown localizer {name!r}; known: {sorted(ESTIMATORS)}") from None


__all__ = ["BEACON_ROLES", "ESTIMATORS", "REASONS", "BeaconObservation", "Estimator", "Fix", "Measurement", "get_estimator"]
