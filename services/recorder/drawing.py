"""What a session looks like, without rerun: colours, sizes and the geometry drawn from a fix.

One palette, by robot: :func:`robot_colours` gives every agent the same colour in every view and
plot of the recording and in ``swarm report --png``; beacons are neutral, RSSI channels have
colours of their own (:data:`CHANNEL_COLOURS`) that no robot uses.
"""

from __future__ import annotations

import numpy as np

#: sRGB of the i-th agent (by id, sorted), cycling after ten: the
#: Tableau 10 palette (distinct for most colour-vision deficiencies), brightened for a dark view.
ROBOT_PALETTE = (
    (78, 142, 224), (255, 142, 43), (88, 196, 98), (240, 82, 82), (176, 122, 224),
    (176, 122, 96), (240, 130, 200), (170, 170, 170), (200, 200, 60), (40, 200, 210),
)
BEACON_COLOUR = (235, 235, 235)
#: Colours of RSSI channels 1.. (a channel beyond them takes the viewer's default colour).
CHANNEL_COLOURS = ((255, 210, 0), (0, 200, 255), (255, 60, 160), (150, 255, 110), (255, 120, 40), (170, 150, 255))
#: Radii and widths, metres: true poses are larger than estimates so both show when they coincide.
#: Links that carried data messages: thin, translucent, one colour (the robots keep theirs).
LINK_COLOUR = (120, 220, 255, 150)
LINK_RADIUS_M = 0.015
TRUTH_RADIUS_M = 0.12
ESTIMATE_RADIUS_M = 0.07
BEACON_RADIUS_M = 0.2
ARROW_M = 0.3
#: Uncertainty ellipses are drawn at this many standard deviations.
SIGMA = 2.0


def robot_colours(robots) -> dict[str, tuple[int, int, int]]:
    """``{robot: sRGB}`` for the agents ``robots``, by sorted id (so that the viewer, which
    learns the robots from the first truth, and ``swarm report``, which reads them back from the
    fixes, agree); the palette cycles."""
    return {robot: ROBOT_PALETTE[i % len(ROBOT_PALETTE)] for i, robot in enumerate(sorted(set(robots)))}


def channel_colour(channel: int) -> tuple[int, int, int] | None:
    return CHANNEL_COLOURS[channel - 1] if 1 <= channel <= len(CHANNEL_COLOURS) else None


def faded(colour: tuple[int, int, int], alpha: int) -> tuple[int, int, int, int]:
    """``colour`` with opacity ``alpha`` (0-255): trails are drawn behind the poses."""
    return (*colour, alpha)


def heading_vector(heading: float) -> list[float]:
    """An arrow of :data:`ARROW_M` metres along ``heading`` (radians from +x) in the floor plane."""
    return [ARROW_M * float(np.cos(heading)), ARROW_M * float(np.sin(heading)), 0.0]


def covariance_ellipse(covariance: np.ndarray) -> tuple[list[float], list[float]]:
    """2-sigma half sizes and the rotation (xyzw quaternion about z) of the xy covariance."""
    values, vectors = np.linalg.eigh(np.asarray(covariance)[:2, :2])
    half = SIGMA * np.sqrt(np.maximum(values, 0.0))
    angle = float(np.arctan2(vectors[1, 1], vectors[0, 1]))  # the major axis (largest value)
    return [float(half[1]), float(half[0]), 0.01], [0.0, 0.0, float(np.sin(angle / 2)), float(np.cos(angle / 2))]


def error_strips(truth, estimate) -> list[list[list[float]]]:
    """Truth to estimate, and (when the estimate is off the floor) its drop to ``z = 0``.

    The swarm is planar, but a 3-D fix may not be: its height is drawn as it is, with a vertical
    line down (or up) to where it stands on the floor, so that a fix below the grid reads as an
    error in z rather than as a robot underground.
    """
    truth = [float(v) for v in truth]
    estimate = [float(v) for v in estimate]
    strips = [[truth, estimate]]
    if abs(estimate[2]) > 1e-6:
        strips.append([estimate, [estimate[0], estimate[1], 0.0]])
    return strips


def to_db(mean_power: float, unit: str) -> float | None:
    """A mean reading in dB: ``10 log10(P)`` of a linear power (None for ``P <= 0``), a dBm
    reading as it is."""
    if unit == "dBm":
        return float(mean_power)
    return 10.0 * float(np.log10(mean_power)) if mean_power > 0 else None


def view_bounds(points: np.ndarray, margin_m: float = 1.5) -> tuple[np.ndarray, np.ndarray]:
    """The floor box ``(low xy, high xy)`` around ``points`` (n x >=2), widened by ``margin_m``
    on every side and made square (the map's pixels are square)."""
    xy = np.asarray(points, dtype=float)[:, :2]
    low, high = xy.min(axis=0) - margin_m, xy.max(axis=0) + margin_m
    half = float((high - low).max()) / 2.0
    centre = (low + high) / 2.0
    return centre - half, centre + half
