"""Beacon mutual survey: from the beacons' ranges to each other, their global coordinates.

Never moving, each beacon averages many packets of the other two at its centre receiver, so
its ranges to them are far more precise than any mobile robot's (relative std
``sigma / (2 sqrt(K))``: 0.1 % at sigma 0.1, K = 2000). Every beacon shares its two ranges; each
side is then the mean of its two measurements, and the global frame (A the origin, B on +x,
C in the xy-plane on the +y side: :func:`swarm.core.geometry.beacon_frame`) places the beacons at

    A = (0, 0, 0),   B = (|AB|, 0, 0),   C = (x_C, y_C, 0),
    x_C = (|AB|^2 + |AC|^2 - |BC|^2) / (2 |AB|),   y_C = +sqrt(|AC|^2 - x_C^2)

(ground beacons: the triangle's plane is the global xy-plane). Every beacon computes this from
the same six numbers in the same order, so all of them agree to the last bit.
"""

from __future__ import annotations

import math

from swarm.core.estimators import BEACON_ROLES


class SurveyError(ValueError):
    """The measured sides do not form a triangle (or a side is not a positive finite range)."""


def side_lengths(ranges: dict[str, tuple[float, float, float]]) -> tuple[float, float, float]:
    """``(|AB|, |AC|, |BC|)`` from each beacon's ranges to ``(A, B, C)``, both ends averaged."""
    a, b, c = (ranges[role] for role in BEACON_ROLES)
    sides = (0.5 * (a[1] + b[0]), 0.5 * (a[2] + c[0]), 0.5 * (b[2] + c[1]))
    if not all(math.isfinite(s) and s > 0.0 for s in sides):
        raise SurveyError(f"sides {sides} are not positive finite ranges")
    return sides


def beacon_coordinates(ranges: dict[str, tuple[float, float, float]]) -> dict[str, tuple[float, float, float]]:
    """Global coordinates of beacons A, B, C from their shared ranges (module docstring)."""
    ab, ac, bc = side_lengths(ranges)
    x_c = (ab * ab + ac * ac - bc * bc) / (2.0 * ab)
    radicand = ac * ac - x_c * x_c
    if not radicand > 0.0:
        raise SurveyError(f"sides {ab:.3f}, {ac:.3f}, {bc:.3f} m do not form a triangle")
    return {"A": (0.0, 0.0, 0.0), "B": (ab, 0.0, 0.0), "C": (x_c, math.sqrt(radicand), 0.0)}
