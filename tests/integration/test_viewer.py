"""A fresh session in the real (native) Rerun viewer: tools/viewer_screenshot.py renders it on a
virtual display with a CPU Vulkan driver, and the picture shows the arena.

It needs Debian's ``xvfb``, ``mesa-vulkan-drivers`` and ``imagemagick`` (``.ci/run`` installs
them); without them the test is skipped and says which are missing.
"""

from __future__ import annotations

import numpy as np
import pytest
from helpers.tools import load_tool

from services.recorder import robot_colours

pytestmark = pytest.mark.integration

screenshot_tool = load_tool("viewer_screenshot")
MISSING = screenshot_tool.missing_prerequisites()

#: Where the layout puts the views on the tool's screen, as fractions of its width and height
#: (the map is the left of three columns, the 3D view the middle one; both end above the tables).
MAP_REGION = ((0.0, 0.38), (0.06, 0.69))
PERSPECTIVE_REGION = ((0.39, 0.69), (0.06, 0.69))


def read_rgb(path) -> np.ndarray:
    from matplotlib.image import imread

    return np.round(imread(str(path))[:, :, :3] * 255).astype(int)


def region(pixels: np.ndarray, fractions) -> np.ndarray:
    (x0, x1), (y0, y1) = fractions
    height, width, _ = pixels.shape
    return pixels[int(y0 * height):int(y1 * height), int(x0 * width):int(x1 * width)]


def eroded(mask: np.ndarray, radius: int) -> np.ndarray:
    """Pixels whose whole (2 radius + 1) square is in ``mask``: text strokes and lines vanish,
    the spheres drawn for beacons and robots stay."""
    out = mask.copy()
    for dy in range(-radius, radius + 1):
        for dx in range(-radius, radius + 1):
            out &= np.roll(np.roll(mask, dy, 0), dx, 1)
    return out


def blob_sizes(mask: np.ndarray) -> list[int]:
    """Sizes of the 4-connected groups of ``mask``, largest first."""
    seen = np.zeros_like(mask)
    sizes = []
    for y, x in zip(*np.nonzero(mask)):
        if seen[y, x]:
            continue
        seen[y, x] = True
        stack, size = [(y, x)], 0
        while stack:
            cy, cx = stack.pop()
            size += 1
            for ny, nx in ((cy + 1, cx), (cy - 1, cx), (cy, cx + 1), (cy, cx - 1)):
                if 0 <= ny < mask.shape[0] and 0 <= nx < mask.shape[1] and mask[ny, nx] and not seen[ny, nx]:
                    seen[ny, nx] = True
                    stack.append((ny, nx))
        sizes.append(size)
    return sorted(sizes, reverse=True)


def beacons_drawn(view: np.ndarray) -> int:
    """Beacons are white spheres: bright blobs that survive erosion (labels do not)."""
    return sum(1 for size in blob_sizes(eroded(np.all(view >= 200, axis=2), 3)) if size >= 5)


def robot_drawn(view: np.ndarray, colour) -> int:
    """The largest blob near ``colour`` (a robot's true pose is a sphere in its colour)."""
    near = np.abs(view - np.array(colour)).max(axis=2) < 40
    return (blob_sizes(eroded(near, 1)) or [0])[0]


@pytest.mark.skipif(bool(MISSING), reason="the real-viewer test needs " + ", ".join(MISSING))
def test_a_fresh_session_shows_the_arena_in_the_real_viewer(swarm_launch, tmp_path):
    run = swarm_launch()  # the demo: beacons A, B, C and agents r1, r2
    assert run.wait_finished(timeout_s=180)
    assert run.stop() == 0
    out = screenshot_tool.screenshot(run.record, tmp_path / "session.png")
    pixels = read_rgb(out)
    height, width, _ = pixels.shape
    assert width >= 1280 and height >= 720
    assert len(np.unique(pixels[::7, ::7].reshape(-1, 3), axis=0)) > 50  # not blank, not one colour

    top_down, perspective = region(pixels, MAP_REGION), region(pixels, PERSPECTIVE_REGION)
    assert beacons_drawn(top_down) >= 3, "beacons A, B and C are not all on the map"
    for robot, colour in robot_colours(["r1", "r2"]).items():
        assert robot_drawn(top_down, colour) >= 15, f"{robot} is not on the map in its colour {colour}"
        assert robot_drawn(perspective, colour) >= 10, f"{robot} is not in the 3D view in its colour {colour}"

