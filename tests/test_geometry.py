"""SE(2) helpers of lbw.geometry: frame round trips, pose algebra, angle wrapping, boxes, polylines."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from hypothesis.extra.numpy import arrays

from lbw.geometry import (
    box_corners,
    compose,
    local_to_world,
    offset_polyline,
    polyline_headings,
    polyline_lengths,
    relative_pose,
    resample_polyline,
    rotation_matrix,
    segments_intersect,
    unit_vector,
    world_to_local,
    wrap_angle,
)

coord = st.floats(-1e3, 1e3, allow_nan=False, allow_infinity=False)
yaw = st.floats(-20.0, 20.0, allow_nan=False, allow_infinity=False)
poses = st.tuples(coord, coord, yaw).map(lambda t: np.array(t, dtype=np.float64))
points = arrays(np.float64, st.tuples(st.integers(1, 6), st.just(2)), elements=coord)


def _angle_close(a: np.ndarray, b: np.ndarray, atol: float = 1e-9) -> bool:
    return bool(np.all(np.abs(wrap_angle(np.asarray(a) - np.asarray(b))) < atol))


# -- frames ------------------------------------------------------------------------------------


@settings(database=None, deadline=None)  # no example database left in the checkout
@given(points, poses)
def test_world_local_round_trip(pts: np.ndarray, pose: np.ndarray) -> None:
    local = world_to_local(pts, pose)
    assert local.shape == pts.shape
    np.testing.assert_allclose(local_to_world(local, pose), pts, atol=1e-9)
    np.testing.assert_allclose(world_to_local(local_to_world(pts, pose), pose), pts, atol=1e-9)


@settings(database=None, deadline=None)  # no example database left in the checkout
@given(points, poses)
def test_world_to_local_preserves_distances(pts: np.ndarray, pose: np.ndarray) -> None:
    local = world_to_local(pts, pose)
    np.testing.assert_allclose(
        np.linalg.norm(local, axis=-1), np.linalg.norm(pts - pose[:2], axis=-1), rtol=1e-9, atol=1e-9
    )


def test_world_to_local_axes() -> None:
    pose = np.array([10.0, 5.0, math.pi / 2])  # facing north
    # a point 2 m north is 2 m ahead, a point 3 m west is 3 m to the left
    local = world_to_local(np.array([[10.0, 7.0], [7.0, 5.0]]), pose)
    np.testing.assert_allclose(local, [[2.0, 0.0], [0.0, 3.0]], atol=1e-12)


def test_frames_vectorised_over_leading_dims() -> None:
    rng = np.random.default_rng(0)
    pose = rng.normal(size=(4, 3))
    pts = rng.normal(size=(4, 5, 2))
    out = world_to_local(pts, pose)
    assert out.shape == (4, 5, 2)
    for k in range(4):
        np.testing.assert_allclose(out[k], world_to_local(pts[k], pose[k]), atol=1e-12)


@settings(database=None, deadline=None)  # no example database left in the checkout
@given(yaw)
def test_rotation_matrix_and_unit_vector(theta: float) -> None:
    r = rotation_matrix(theta)
    np.testing.assert_allclose(r @ r.T, np.eye(2), atol=1e-12)
    assert np.linalg.det(r) == pytest.approx(1.0)
    np.testing.assert_allclose(r @ np.array([1.0, 0.0]), unit_vector(theta), atol=1e-12)


# -- pose algebra ------------------------------------------------------------------------------


@settings(database=None, deadline=None)  # no example database left in the checkout
@given(poses, poses)
def test_relative_pose_inverts_compose(a: np.ndarray, b: np.ndarray) -> None:
    world = compose(a, b)
    back = relative_pose(a, world)
    np.testing.assert_allclose(back[:2], b[:2], atol=1e-8)
    assert _angle_close(back[2], b[2])
    again = compose(a, relative_pose(a, b))
    np.testing.assert_allclose(again[:2], b[:2], atol=1e-8)
    assert _angle_close(again[2], b[2])


@settings(database=None, deadline=None)  # no example database left in the checkout
@given(poses, poses, poses)
def test_compose_is_associative(a: np.ndarray, b: np.ndarray, c: np.ndarray) -> None:
    left = compose(compose(a, b), c)
    right = compose(a, compose(b, c))
    np.testing.assert_allclose(left[:2], right[:2], atol=1e-7)
    assert _angle_close(left[2], right[2], 1e-9)


@settings(database=None, deadline=None)  # no example database left in the checkout
@given(poses)
def test_relative_pose_of_itself_is_identity(a: np.ndarray) -> None:
    rel = relative_pose(a, a)
    np.testing.assert_allclose(rel, [0.0, 0.0, 0.0], atol=1e-9)


def test_compose_known_value() -> None:
    a = np.array([1.0, 2.0, math.pi / 2])
    b = np.array([3.0, 0.0, math.pi / 2])  # 3 m ahead of a, turned left again
    np.testing.assert_allclose(compose(a, b), [1.0, 5.0, -math.pi], atol=1e-12)


# -- angles ------------------------------------------------------------------------------------


@settings(database=None, deadline=None)  # no example database left in the checkout
@given(st.floats(-1e4, 1e4, allow_nan=False, allow_infinity=False))
def test_wrap_angle_range_and_equivalence(angle: float) -> None:
    w = float(wrap_angle(angle))
    assert -math.pi <= w < math.pi
    assert math.cos(w) == pytest.approx(math.cos(angle), abs=1e-9)
    assert math.sin(w) == pytest.approx(math.sin(angle), abs=1e-9)


@settings(database=None, deadline=None)  # no example database left in the checkout
@given(st.floats(-math.pi + 1e-9, math.pi - 1e-9, allow_nan=False))
def test_wrap_angle_identity_inside_range(angle: float) -> None:
    assert float(wrap_angle(angle)) == pytest.approx(angle, abs=1e-12)


def test_wrap_angle_edges_and_arrays() -> None:
    assert float(wrap_angle(math.pi)) == pytest.approx(-math.pi)
    assert float(wrap_angle(-math.pi)) == pytest.approx(-math.pi)
    assert float(wrap_angle(3 * math.pi / 2)) == pytest.approx(-math.pi / 2)
    out = wrap_angle(np.array([[0.0, 2 * math.pi], [7.0, -7.0]]))
    assert out.shape == (2, 2)
    np.testing.assert_allclose(out, [[0.0, 0.0], [7.0 - 2 * math.pi, -7.0 + 2 * math.pi]], atol=1e-12)


# -- boxes -------------------------------------------------------------------------------------


def _shoelace(poly: np.ndarray) -> float:
    x, y = poly[:, 0], poly[:, 1]
    return 0.5 * float(np.sum(x * np.roll(y, -1) - np.roll(x, -1) * y))


@settings(database=None, deadline=None)  # no example database left in the checkout
@given(poses, st.floats(0.1, 20.0), st.floats(0.1, 10.0))
def test_box_corners_ccw_and_size(pose: np.ndarray, length: float, width: float) -> None:
    c = box_corners(pose, length, width)
    assert c.shape == (4, 2)
    # counter-clockwise: positive signed area equal to length * width
    assert _shoelace(c) == pytest.approx(length * width, rel=1e-6)
    edges = np.linalg.norm(np.roll(c, -1, axis=0) - c, axis=1)  # FL->RL, RL->RR, RR->FR, FR->FL
    np.testing.assert_allclose(edges, [length, width, length, width], rtol=1e-7, atol=1e-7)
    np.testing.assert_allclose(c.mean(axis=0), pose[:2], atol=1e-8)
    local = world_to_local(c, pose)
    np.testing.assert_allclose(
        local,
        [
            [length / 2, width / 2],
            [-length / 2, width / 2],
            [-length / 2, -width / 2],
            [length / 2, -width / 2],
        ],
        atol=1e-8,
    )


def test_box_corners_known_and_vectorised() -> None:
    c = box_corners(np.array([0.0, 0.0, 0.0]), 4.0, 2.0)
    np.testing.assert_allclose(c, [[2, 1], [-2, 1], [-2, -1], [2, -1]], atol=1e-12)
    pose = np.array([[0.0, 0.0, 0.0], [5.0, 5.0, math.pi / 2]])
    cs = box_corners(pose, np.array([4.0, 6.0]), np.array([2.0, 1.0]))
    assert cs.shape == (2, 4, 2)
    np.testing.assert_allclose(cs[0], c, atol=1e-12)
    np.testing.assert_allclose(cs[1], [[4.5, 8.0], [4.5, 2.0], [5.5, 2.0], [5.5, 8.0]], atol=1e-12)


# -- polylines ---------------------------------------------------------------------------------


def _distance_to_polyline(p: np.ndarray, line: np.ndarray) -> np.ndarray:
    a, b = line[:-1], line[1:]
    ab = b - a
    t = np.clip(((p[:, None, :] - a) * ab).sum(-1) / np.maximum((ab * ab).sum(-1), 1e-12), 0, 1)
    proj = a + t[..., None] * ab
    return np.linalg.norm(p[:, None, :] - proj, axis=-1).min(1)


polylines = arrays(np.float64, st.tuples(st.integers(2, 8), st.just(2)), elements=st.floats(-100, 100))


@settings(max_examples=60, database=None, deadline=None)
@given(polylines, st.floats(0.2, 5.0))
def test_resample_polyline_properties(line: np.ndarray, spacing: float) -> None:
    total = polyline_lengths(line)[-1]
    out = resample_polyline(line, spacing)
    np.testing.assert_allclose(out[0], line[0], atol=1e-9)
    np.testing.assert_allclose(out[-1], line[-1], atol=1e-9)
    assert len(out) == max(int(np.ceil(total / spacing)), 1) + 1
    if total > 1e-6:
        # samples lie on the original polyline, equally spaced in arc length, never more than spacing
        assert np.all(_distance_to_polyline(out, line) < 1e-6)
        step = total / (len(out) - 1)
        assert step <= spacing + 1e-9
        # chords between neighbouring samples never exceed the arc-length step
        assert np.all(np.linalg.norm(np.diff(out, axis=0), axis=1) <= step + 1e-9)
    assert polyline_lengths(out)[-1] <= total + 1e-9


def test_polyline_lengths_known() -> None:
    line = np.array([[0.0, 0.0], [3.0, 4.0], [3.0, 10.0]])
    np.testing.assert_allclose(polyline_lengths(line), [0.0, 5.0, 11.0])


def test_resample_straight_line_is_uniform() -> None:
    line = np.array([[0.0, 0.0], [10.0, 0.0]])
    out = resample_polyline(line, 0.5)
    np.testing.assert_allclose(out[:, 0], np.arange(0.0, 10.01, 0.5), atol=1e-12)
    np.testing.assert_allclose(out[:, 1], 0.0)


@settings(database=None, deadline=None)  # no example database left in the checkout
@given(st.floats(-5.0, 5.0), st.floats(0.0, 2 * math.pi), st.floats(2.0, 50.0))
def test_offset_straight_polyline(offset: float, heading: float, length: float) -> None:
    d = np.array([math.cos(heading), math.sin(heading)])
    line = np.linspace(0.0, length, 11)[:, None] * d
    out = offset_polyline(line, offset)
    left = np.array([-d[1], d[0]])
    np.testing.assert_allclose(out - line, np.broadcast_to(offset * left, line.shape), atol=1e-9)


@pytest.mark.parametrize("offset", [-2.0, -0.5, 0.5, 2.0])
def test_offset_circle_changes_radius(offset: float) -> None:
    radius = 20.0
    a = np.linspace(0.0, math.pi, 400)
    ccw = radius * np.stack([np.cos(a), np.sin(a)], -1)  # counter-clockwise: centre on the left
    r_out = np.linalg.norm(offset_polyline(ccw, offset), axis=1)
    np.testing.assert_allclose(r_out, radius - offset, atol=1e-3)
    r_cw = np.linalg.norm(offset_polyline(ccw[::-1], offset), axis=1)
    np.testing.assert_allclose(r_cw, radius + offset, atol=1e-3)


def test_polyline_headings() -> None:
    line = np.array([[0.0, 0.0], [1.0, 1.0], [2.0, 2.0]])
    np.testing.assert_allclose(polyline_headings(line), math.pi / 4)


def test_segments_intersect() -> None:
    p1, p2 = np.array([0.0, 0.0]), np.array([2.0, 2.0])
    assert segments_intersect(p1, p2, np.array([0.0, 2.0]), np.array([2.0, 0.0]))
    assert not segments_intersect(p1, p2, np.array([3.0, 0.0]), np.array([3.0, 5.0]))
    assert not segments_intersect(p1, p2, np.array([0.0, 1.0]), np.array([2.0, 3.0]))  # parallel
    # vectorised
    q1 = np.array([[0.0, 2.0], [3.0, 0.0]])
    q2 = np.array([[2.0, 0.0], [3.0, 5.0]])
    np.testing.assert_array_equal(segments_intersect(p1[None], p2[None], q1, q2), [True, False])


def test_wrap_angle_just_below_minus_pi_stays_in_range() -> None:
    angle = float(np.nextafter(-math.pi, -math.inf))
    w = float(wrap_angle(angle))
    assert -math.pi <= w < math.pi
