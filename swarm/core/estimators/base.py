"""What every estimator takes and returns: averaged readings in, a :class:`Fix` out.

An estimator never raises on bad data and never returns NaN: impossible input gives a Fix with
``ok = False`` and a machine-readable ``reason`` (one of :data:`REASONS`).
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass

import numpy as np

from swarm.core.geometry import Layout
from swarm.core.radio import RadioModel

#: The three beacon roles that fix the global frame: A origin, B on +x, C on the +y side.
BEACON_ROLES = ("A", "B", "C")

#: Every reason an estimator may give for not producing a fix.
REASONS = {
    "missing-beacon": "no observation of one of the beacons A, B, C",
    "too-few-packets": "a receiver averaged fewer packets than required",
    "reading-not-finite": "a mean reading is NaN or infinite",
    "reading-not-positive": "a mean reading is <= 0 and cannot be turned into a range",
    "coincident-beacons": "two beacons coincide, so they fix no frame",
    "collinear-beacons": "the beacons are collinear, so they fix no frame",
    "range-overflow": "the readings imply ranges too large to compute a frame from in floating point",
    "layout-unsupported": "the receiver layout cannot support this estimator",
    "beacon-coordinates-unknown": "the estimator needs the beacons' global coordinates",
    "not-converged": "the iterative solver did not converge",
    "readings-inconsistent": "the readings fit no pose with the beacons where they say they are",
    "frame-lost": "a beacon that fixed the frame is gone and the frame cannot be kept without a survey",
}


@dataclass(frozen=True)
class BeaconObservation:
    """Averaged readings of one beacon's packets, one entry per receiver of the layout.

    Parameters
    ----------
    mean : numpy.ndarray, shape (m,)
        Mean reading per receiver, in the radio model's unit (linear or dBm).
    count : numpy.ndarray, shape (m,)
        Number of packets averaged per receiver.
    coordinates : numpy.ndarray or None, shape (3,)
        The beacon's global coordinates in metres, when it announces them (surveyed setting).
    """

    mean: np.ndarray
    count: np.ndarray
    coordinates: np.ndarray | None = None


@dataclass(frozen=True)
class Measurement:
    """Everything a robot knows when it computes a fix.

    Parameters
    ----------
    layout : Layout
        The robot's own receivers.
    model : RadioModel
        The radio calibration used to turn readings into ranges.
    observations : Mapping[str, BeaconObservation]
        Per beacon role (``"A"``, ``"B"``, ``"C"``).
    min_packets : int
        Fewest packets a receiver must have averaged for its reading to be used.
    """

    layout: Layout
    model: RadioModel
    observations: Mapping[str, BeaconObservation]
    min_packets: int = 1


@dataclass(frozen=True)
class Fix:
    """A global pose estimate, or the reason there is none.

    ``position`` is ``(x, y, z)`` in metres and ``heading`` the azimuth of the robot's +x axis in
    radians, both in the beacons' global frame. ``covariance`` (4 x 4, over x, y, z, heading) is
    given by estimators that know it; a coordinate held fixed (planar option) has zero variance.
    """

    method: str
    position: np.ndarray | None = None
    heading: float | None = None
    covariance: np.ndarray | None = None
    reason: str | None = None
    detail: str = ""

    @property
    def ok(self) -> bool:
        """True when the fix holds a pose."""
        return self.reason is None

    @staticmethod
    def failed(method: str, reason: str, detail: str = "") -> "Fix":
        """A fix that carries only the reason it failed."""
        assert reason in REASONS, reason
        return Fix(method=method, reason=reason, detail=detail or REASONS[reason])


def chi2_quantile(dof: int, z: float) -> float:
    """Wilson-Hilferty approximation of the chi-square(dof) quantile at standard normal ``z``:
    ``dof (1 - a + z sqrt(a))^3`` with ``a = 2 / (9 dof)``."""
    if dof <= 0:
        return 0.0
    a = 2.0 / (9.0 * dof)
    return dof * max(1.0 - a + z * np.sqrt(a), 0.0) ** 3


def is_noise_free(model: RadioModel) -> bool:
    """True when the model's range information is infinite (``sigma = 0``)."""
    with np.errstate(divide="ignore", over="ignore", invalid="ignore"):
        return not np.all(np.isfinite(model.range_information(np.ones(1), np.ones(1))))


def range_weights(model: RadioModel, distance: np.ndarray, counts: np.ndarray) -> np.ndarray:
    """Weights of squared range residuals, ``w = I_d(d, K)`` in 1/m^2 (the Fisher information
    of each mean reading about its distance); for a noise-free model, whose information is
    infinite, the relative weights ``K / d^2``, which have the same minimizer. A weight that is
    not finite (a range of 0) counts 0."""
    with np.errstate(divide="ignore", over="ignore", invalid="ignore"):
        if is_noise_free(model):
            w = counts / np.square(distance)
        else:
            w = np.asarray(model.range_information(distance, counts), dtype=float)
    return np.where(np.isfinite(w), w, 0.0)


def beacon_ranges(
    method: str, measurement: Measurement, roles: tuple[str, ...] = BEACON_ROLES
) -> dict[str, np.ndarray] | Fix:
    """Turn each beacon's mean readings into ranges per receiver, or say why they cannot be.

    Returns
    -------
    dict or Fix
        Ranges in metres per role of ``roles`` (``d = model.range_from_reading(mean)``), or a
        failed Fix.
    """
    ranges: dict[str, np.ndarray] = {}
    for role in roles:
        obs = measurement.observations.get(role)
        if obs is None:
            return Fix.failed(method, "missing-beacon", f"no packets of beacon {role}")
        mean = np.asarray(obs.mean, dtype=float)
        count = np.asarray(obs.count)
        if mean.shape != (measurement.layout.size,) or count.shape != mean.shape:
            return Fix.failed(method, "layout-unsupported", f"beacon {role}: readings do not match the layout")
        if np.any(count < measurement.min_packets):
            return Fix.failed(
                method, "too-few-packets",
                f"beacon {role}: {int(count.min())} packets < {measurement.min_packets}",
            )
        if not np.all(np.isfinite(mean)):
            return Fix.failed(method, "reading-not-finite", f"beacon {role}: mean reading not finite")
        if not np.all(measurement.model.valid_reading(mean)):
            return Fix.failed(method, "reading-not-positive", f"beacon {role}: mean reading <= 0")
        ranges[role] = measurement.model.range_from_reading(mean)
    return ranges
