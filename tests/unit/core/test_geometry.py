"""Layouts, rotations and the beacons' global frame (swarm.core.geometry)."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import assume, given
from hypothesis import strategies as st

from helpers.scenes import coord, headings, min_angle_deg
from swarm.core.geometry import (
    DegenerateFrameError,
    Layout,
    basic_layout,
    beacon_frame,
    enhanced_layout,
    paired_distances,
    pairwise_distances,
    receiver_positions,
    rotation_z,
    wrap_angle,
)

# --- distances -----------------------------------------------------------------------------


@given(st.integers(0, 6), st.integers(0, 6), st.integers(0, 2**32 - 1))
def test_pairwise_distances_are_bit_identical_to_numpy_norm(n, k, seed):
    rng = np.random.default_rng(seed)
    a, b = rng.normal(scale=5.0, size=(n, 3)), rng.normal(scale=5.0, size=(k, 3))
    expected = np.linalg.norm(a[:, None, :] - b[None, :, :], axis=-1)
    assert np.array_equal(pairwise_distances(a, b), expected)  # readings depend on every bit


@given(st.integers(0, 6), st.integers(0, 2**32 - 1))
def test_paired_distances_are_bit_identical_to_the_pairwise_diagonal(n, seed):
    rng = np.random.default_rng(seed)
    a, b = rng.normal(scale=5.0, size=(n, 3)), rng.normal(scale=5.0, size=(n, 3))
    assert np.array_equal(paired_distances(a, b), np.diagonal(pairwise_distances(a, b)))


# --- layouts -------------------------------------------------------------------------------


def test_enhanced_layout_follows_the_design_conventions():
    layout = enhanced_layout(0.2)
    expected = {"C": (0, 0, 0), "F": (0.2, 0, 0), "L": (0, 0.2, 0), "B": (-0.2, 0, 0), "R": (0, -0.2, 0)}
    assert layout.names == ("C", "F", "L", "B", "R")
    for name, position in expected.items():
        np.testing.assert_array_equal(layout.positions[layout.index(name)], position)
    assert layout.coplanar and layout.size == 5


def test_the_centre_receiver_is_the_one_at_the_origin_or_else_the_nearest():
    assert enhanced_layout().centre_index == 0 and basic_layout().centre_index == 0
    assert Layout(("F", "C", "L"), [(0.2, 0, 0), (0, 0, 0), (0, 0.2, 0)]).centre_index == 1
    assert Layout(("F", "T", "L"), [(0.2, 0, 0), (0, 0, 0.05), (0, 0.2, 0)]).centre_index == 1


def test_basic_layout_has_no_back_receiver():
    layout = basic_layout(0.3)
    assert layout.names == ("C", "F", "L", "R")
    np.testing.assert_array_equal(layout.positions[layout.index("L")], (0, 0.3, 0))
    np.testing.assert_array_equal(layout.positions[layout.index("R")], (0, -0.3, 0))


def test_layout_positions_are_read_only_and_layouts_hash_by_value():
    layout = enhanced_layout()
    with pytest.raises(ValueError):
        layout.positions[0, 0] = 1.0
    assert enhanced_layout() == layout and hash(enhanced_layout()) == hash(layout)
    assert enhanced_layout(0.3) != layout
    assert not Layout(("C", "T"), [(0, 0, 0), (0, 0, 0.1)]).coplanar


@pytest.mark.parametrize(
    "names, positions, match",
    [
        (("C", "F"), [(0, 0, 0)], "names for"),
        (("C", "C"), [(0, 0, 0), (1, 0, 0)], "repeat"),
        (("C", "F"), [(0, 0, 0), (np.nan, 0, 0)], "finite"),
        (("C", "F"), [(0, 0, 0), (np.inf, 0, 0)], "finite"),
    ],
)
def test_bad_layouts_are_refused(names, positions, match):
    with pytest.raises(ValueError, match=match):
        Layout(names, positions)


# --- rotations and receivers ---------------------------------------------------------------


@given(headings)
def test_rotation_z_is_a_proper_rotation_turning_x_to_the_heading(h):
    rot = rotation_z(h)
    np.testing.assert_allclose(rot @ rot.T, np.eye(3), atol=1e-15)
    assert np.linalg.det(rot) == pytest.approx(1.0, abs=1e-14)
    np.testing.assert_allclose(rot @ [1, 0, 0], [np.cos(h), np.sin(h), 0], atol=1e-15)
    np.testing.assert_array_equal(rot[2], [0, 0, 1])


def test_rotation_z_vectorizes():
    hs = np.array([0.0, 0.5, -2.0])
    stacked = rotation_z(hs)
    assert stacked.shape == (3, 3, 3)
    for h, rot in zip(hs, stacked):
        np.testing.assert_array_equal(rot, rotation_z(h))


def test_receiver_positions_turn_with_the_robot():
    layout = enhanced_layout(0.2)
    q = receiver_positions(np.array([[1.0, 2.0, 0.5, np.pi / 2]]), layout)
    assert q.shape == (1, 5, 3)
    q = q[0]
    np.testing.assert_allclose(q[layout.index("C")], [1.0, 2.0, 0.5], atol=1e-15)
    np.testing.assert_allclose(q[layout.index("F")], [1.0, 2.2, 0.5], atol=1e-15)  # forward is +y now
    np.testing.assert_allclose(q[layout.index("L")], [0.8, 2.0, 0.5], atol=1e-15)  # left is -x
    np.testing.assert_allclose(q[layout.index("R")], [1.2, 2.0, 0.5], atol=1e-15)
    # In-plane receivers keep the robot's z exactly (in-plane beacons must stay exactly in plane).
    assert np.all(q[:, 2] == 0.5)


@given(st.floats(-100, 100, allow_nan=False))
def test_wrap_angle_range_and_equivalence(a):
    w = float(wrap_angle(a))
    assert -np.pi <= w < np.pi
    assert np.cos(w) == pytest.approx(np.cos(a), abs=1e-9) and np.sin(w) == pytest.approx(np.sin(a), abs=1e-9)


# --- the beacons' frame --------------------------------------------------------------------

points = st.tuples(coord(-50, 50), coord(-50, 50), coord(-50, 50)).map(np.array)


def well_conditioned(a, b, c) -> bool:
    return min(np.linalg.norm(b - a), np.linalg.norm(c - a), np.linalg.norm(c - b)) > 0.5 and min_angle_deg(a, b, c) > 5


@given(points, points, points)
def test_frame_puts_a_at_origin_b_on_x_c_in_the_upper_xy_plane(a, b, c):
    assume(well_conditioned(a, b, c))
    frame = beacon_frame(a, b, c)
    rot = frame.rotation
    np.testing.assert_allclose(rot @ rot.T, np.eye(3), atol=1e-12)
    assert np.linalg.det(rot) == pytest.approx(1.0, abs=1e-12)  # right-handed
    ga, gb, gc = frame.to_global(np.stack([a, b, c]))
    scale = np.max(np.abs(np.stack([a, b, c]))) + 1.0
    np.testing.assert_allclose(ga, 0.0, atol=1e-12 * scale)
    assert gb[0] > 0 and abs(gb[1]) < 1e-12 * scale and abs(gb[2]) < 1e-12 * scale
    assert gc[1] > 0 and abs(gc[2]) < 1e-12 * scale
    # Distances are preserved.
    assert np.linalg.norm(gc - gb) == pytest.approx(np.linalg.norm(c - b), rel=1e-12)


@st.composite
def rotations_3d(draw):
    q = np.array([draw(coord(-1, 1)) for _ in range(4)])
    n = np.linalg.norm(q)
    assume(n > 0.1)
    w, x, y, z = q / n
    return np.array(
        [
            [1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)],
            [2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)],
            [2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)],
        ]
    )


@given(points, points, points, points, headings, headings, points)
def test_global_pose_is_invariant_under_rotating_the_scene_about_z_and_translating_it(a, b, c, p, h, phi, t):
    assume(well_conditioned(a, b, c))
    rot = rotation_z(phi)
    moved = [rot @ x + t for x in (a, b, c, p)]
    before, after = beacon_frame(a, b, c), beacon_frame(*moved[:3])
    np.testing.assert_allclose(after.to_global(moved[3]), before.to_global(p), atol=1e-9)
    # A robot turning about z: its heading turns with the scene (where the heading is defined:
    # the forward axis is not normal to the beacons' plane).
    forward = before.rotation @ [np.cos(h), np.sin(h), 0.0]
    assume(np.hypot(forward[0], forward[1]) > 0.1)
    dh = float(wrap_angle(after.heading_to_global(h + phi) - before.heading_to_global(h)))
    assert abs(dh) < 1e-9


@given(points, points, points, points, rotations_3d(), points, headings)
def test_global_coordinates_are_invariant_under_any_rigid_motion(a, b, c, p, rot, t, h):
    assume(well_conditioned(a, b, c))
    before = beacon_frame(a, b, c)
    after = beacon_frame(*(rot @ x + t for x in (a, b, c)))
    np.testing.assert_allclose(after.to_global(rot @ p + t), before.to_global(p), atol=1e-9)
    # Directions (the robot's forward axis) move with the scene: global frame axes satisfy R' = R Q^T.
    np.testing.assert_allclose(after.rotation, before.rotation @ rot.T, atol=1e-9)
    forward = np.array([np.cos(h), np.sin(h), 0.0])
    np.testing.assert_allclose(after.rotation @ (rot @ forward), before.rotation @ forward, atol=1e-9)


@given(points, points, points, points)
def test_mirroring_the_scene_flips_only_the_global_z(a, b, c, p):
    # The reason the paper must choose the sign of z: a mirrored scene gives the same (x, y).
    assume(well_conditioned(a, b, c))
    mirror = np.diag([1.0, 1.0, -1.0])
    before = beacon_frame(a, b, c).to_global(p)
    after = beacon_frame(*(mirror @ x for x in (a, b, c))).to_global(mirror @ p)
    np.testing.assert_allclose(after, before * [1, 1, -1], atol=1e-9)


def test_frame_survives_huge_and_tiny_scales():
    a, b, c = np.array([0.0, 0, 0]), np.array([4.0, 0, 0]), np.array([2.0, 3.0, 0])
    reference = beacon_frame(a, b, c).rotation
    for scale in (1e-150, 1e-8, 1e8, 1e150, 1e300):
        frame = beacon_frame(a * scale, b * scale, c * scale)
        assert np.all(np.isfinite(frame.rotation)), scale
        np.testing.assert_allclose(frame.rotation, reference, atol=1e-12)


@pytest.mark.parametrize(
    "a, b, c, reason",
    [
        ((1, 2, 0), (1, 2, 0), (3, 4, 0), "coincident beacons"),
        ((1, 2, 0), (3, 4, 0), (1, 2, 0), "coincident beacons"),
        ((1, 2, 0), (3, 4, 0), (3, 4, 0), "coincident beacons"),
        ((1, 1, 1), (1, 1, 1), (1, 1, 1), "coincident beacons"),
        ((0, 0, 0), (1, 1, 1), (2, 2, 2), "collinear beacons"),
        ((0, 0, 0), (4, 0, 0), (-3, 0, 0), "collinear beacons"),
        ((0, 0, 0), (4, 0, 0), (2, 1e-11, 0), "collinear beacons"),
    ],
)
def test_degenerate_beacons_raise_with_the_reason(a, b, c, reason):
    with pytest.raises(DegenerateFrameError, match=f"^{reason}$"):
        beacon_frame(np.array(a, float), np.array(b, float), np.array(c, float))


@pytest.mark.parametrize("bad", [np.nan, np.inf, -np.inf])
def test_non_finite_beacons_raise(bad):
    with pytest.raises(DegenerateFrameError, match="^non-finite beacons$"):
        beacon_frame(np.array([0.0, 0, 0]), np.array([4.0, bad, 0]), np.array([2.0, 3, 0]))


def test_nearly_collinear_but_resolvable_beacons_are_accepted():
    frame = beacon_frame(np.zeros(3), np.array([4.0, 0, 0]), np.array([2.0, 1e-6, 0]))
    np.testing.assert_allclose(frame.rotation, np.eye(3), atol=1e-12)
