"""Estimators: each turns a :class:`Measurement` into a :class:`Fix`.

``paper`` is the seed paper's closed form; ``surveyed`` is the joint maximum likelihood with
beacons' coordinates known; ``ml`` is the maximum likelihood without them (the paper's
robot-only setting). Look one up by name with :func:`get_estimator`.

Each estimator module is imported when it is first asked for: a robot process runs one
localizer, and every module it never imports is memory it does not pay for 64 times over.
"""

import importlib
from collections.abc import Callable

from swarm.core.estimators.base import BEACON_ROLES, REASONS, BeaconObservation, Fix, Measurement

Estimator = Callable[..., Fix]

#: The localizer names a scenario may pick; each is the module ``swarm.core.estimators.<name>``.
LOCALIZERS = ("paper", "ml", "surveyed")


def get_estimator(name: str) -> Estimator:
    """The estimator called ``name`` (one of :data:`LOCALIZERS`): its module's ``estimate``.
    Scenarios find localizers through :func:`swarm.core.plugins.load_localizer`, which also
    knows installed and ``module:function`` ones."""
    if name not in LOCALIZERS:
        raise ValueError(f"unknown localizer {name!r}; known: {sorted(LOCALIZERS)}")
    return importlib.import_module(f"{__name__}.{name}").estimate


__all__ = ["BEACON_ROLES", "LOCALIZERS", "REASONS", "BeaconObservation", "Estimator", "Fix", "Measurement", "get_estimator"]
