"""The geometry of the waypoint controller (lbw.control.pid) rule by rule, on waypoints built here:
the tangent arc, the free circle and the waypoint path; no episode, no town. Expected values come
from geometry worked out by hand (inscribed angles, the circle through the rear axle tangent to
the heading, constant-acceleration distances), not from the module's own formulas."""

from __future__ import annotations

import math

import numpy as np
import pytest
from pid_waypoints import left_circle, line

from lbw.control.pid import (
    arc_curvature,
    fit_circle,
    path_distances,
    path_point,
    point_on_arc,
    project_on_circle,
)


# -- the tangent arc -------------------------------------------------------------------------------
def test_arc_curvature_of_points_on_a_tangent_circle_is_one_over_its_radius() -> None:
    phi = np.linspace(0.2, 1.0, 5)
    assert arc_curvature(left_circle(10.0, phi)) == pytest.approx(0.1, rel=1e-9)
    assert arc_curvature(left_circle(10.0, phi) * [1, -1]) == pytest.approx(-0.1, rel=1e-9)  # right
    # a tight, short arc (its points within a metre of the origin) is fitted too
    assert arc_curvature(left_circle(0.5, np.linspace(0.3, 1.2, 4))) == pytest.approx(2.0, rel=1e-9)
    assert arc_curvature(line(2.0)) == 0.0
    assert arc_curvature(np.zeros((5, 2))) == 0.0  # standing: no circle, straight


def test_arc_curvature_is_the_least_squares_fit_of_points_off_any_tangent_circle() -> None:
    """Minimising sum (kappa r^2 - 2 y)^2 over kappa: kappa = 2 sum(y r^2) / sum(r^4). For (1, 0)
    and (2, 1): r^2 = 1 and 5, kappa = 2 x 5 / 26."""
    assert arc_curvature(np.array([[1.0, 0.0], [2.0, 1.0]])) == pytest.approx(10.0 / 26.0, rel=1e-12)
    # the straight cut-off is strictly below sum(r^4) = 1e-9: one waypoint y to the side with
    # y^4 = 1e-9 exactly in floating point is a circle of diameter y (kappa = 2 y^3 / y^4)
    y = 0.005623413251903491
    assert float(np.float64(y * y) ** 2) == 1e-9
    assert arc_curvature(np.array([[0.0, y]])) == pytest.approx(2.0 / y, rel=1e-12)


def test_point_on_arc_is_at_half_the_turned_angle() -> None:
    # chord 10 m on a circle of radius 10 m: the chord subtends 60 deg, it points 30 deg to the side
    assert np.allclose(point_on_arc(0.1, 10.0), [10.0 * math.cos(math.pi / 6), 5.0], atol=1e-12)
    assert np.allclose(point_on_arc(-0.1, 10.0), [10.0 * math.cos(math.pi / 6), -5.0], atol=1e-12)
    # a chord longer than the diameter: the point straight to the side (90 deg)
    assert np.allclose(point_on_arc(1.0, 3.0), [0.0, 3.0], atol=1e-12)
    assert np.allclose(point_on_arc(-1.0, 3.0), [0.0, -3.0], atol=1e-12)
    # (nearly) straight: exactly ahead
    assert point_on_arc(5e-8, 10.0).tolist() == [10.0, 0.0]
    assert point_on_arc(1e-6, 0.5).tolist() == [0.5, 0.0]
    # curvature x chord = 1e-6 exactly is an arc: half the angle, 5e-7 rad, to the side
    p = point_on_arc(1e-6, 1.0)
    assert p[1] == pytest.approx(5e-7, rel=1e-9) and p[0] == pytest.approx(1.0, abs=1e-12)
    assert point_on_arc(0.0, 4.0).tolist() == [4.0, 0.0]


# -- the free circle -------------------------------------------------------------------------------
def test_fit_circle_recovers_a_circle_through_its_points() -> None:
    a = np.array([0.0, 0.9, 2.1, 3.0, 4.4, 5.5])  # uneven angles: no symmetry helps the fit
    pts = np.array([3.0, -4.0]) + 5.0 * np.stack([np.cos(a), np.sin(a)], -1)
    centre, radius = fit_circle(pts)
    assert np.allclose(centre, [3.0, -4.0], atol=1e-9) and radius == pytest.approx(5.0, abs=1e-9)
    # through the origin, as the controller fits it
    pts = np.concatenate([np.zeros((1, 2)), left_circle(10.0, np.array([0.3, 0.5, 0.9]))])
    centre, radius = fit_circle(pts)
    assert np.allclose(centre, [0.0, 10.0], atol=1e-9) and radius == pytest.approx(10.0, abs=1e-9)


def test_fit_circle_of_a_symmetric_ring_is_its_centre_and_rms_radius() -> None:
    """Four points at 4 m and four at 2 m from (4, 0), each set a square: by symmetry the
    algebraic fit is centred on (4, 0) with radius sqrt(mean(r^2)) = sqrt((4 * 16 + 4 * 4) / 8)."""
    pts = np.array([[0, 0], [4, 4], [8, 0], [4, -4], [2, 0], [4, 2], [6, 0], [4, -2]], float)
    centre, radius = fit_circle(pts)
    assert np.allclose(centre, [4.0, 0.0], atol=1e-12) and radius == pytest.approx(math.sqrt(10.0))


def test_fit_circle_of_a_millimetre_circle_is_not_mistaken_for_a_line() -> None:
    a = np.array([0.0, 1.0, 2.5, 4.0])
    pts = np.array([1.0, 2.0]) + 1e-3 * np.stack([np.cos(a), np.sin(a)], -1)
    centre, radius = fit_circle(pts)
    assert np.allclose(centre, [1.0, 2.0], atol=1e-9) and radius == pytest.approx(1e-3, rel=1e-6)


def test_fit_circle_of_a_centimetre_arc_is_still_a_circle() -> None:
    """A 1 cm arc of a 1 m circle: the points are nearly collinear (determinant / trace^2 about
    2e-6), far from the 1e-9 that counts as a line."""
    a = np.linspace(0.0, 0.01, 5)
    centre, radius = fit_circle(np.stack([np.cos(a), np.sin(a)], -1))
    assert np.allclose(centre, 0.0, atol=1e-6) and radius == pytest.approx(1.0, abs=1e-6)


def test_fit_circle_gives_none_for_a_line_and_for_a_huge_circle() -> None:
    assert fit_circle(line(2.0)) is None
    assert fit_circle(np.ones((4, 2))) is None  # one point four times
    a = np.array([0.0, 0.5 * math.pi, math.pi, 1.5 * math.pi])
    huge = 10000.5 * np.stack([np.cos(a), np.sin(a)], -1)
    assert fit_circle(huge) is None  # radius over 10 km: as good as straight
    centre, radius = fit_circle(huge * (9999.5 / 10000.5))
    assert radius == pytest.approx(9999.5, rel=1e-9) and np.allclose(centre, 0.0, atol=1e-6)
    # 10 km exactly is still a circle
    square = np.array([[1e4, 0.0], [0.0, 1e4], [-1e4, 0.0], [0.0, -1e4]])
    centre, radius = fit_circle(square)
    assert radius == 1e4 and centre.tolist() == [0.0, 0.0]


def test_project_on_circle_is_the_nearest_point_of_it() -> None:
    circle = (np.array([0.0, 10.0]), 10.0)
    assert np.allclose(project_on_circle(np.array([5.0, 10.0]), circle), [10.0, 10.0])
    assert np.allclose(project_on_circle(np.array([0.5, 10.0]), circle), [10.0, 10.0])
    assert np.allclose(project_on_circle(np.array([0.0, -3.0]), circle), [0.0, 0.0])
    centre = np.array([0.0, 10.0])
    assert project_on_circle(centre, circle).tolist() == [0.0, 10.0]  # the centre: itself
    # a nanometre off the centre is off it
    assert project_on_circle(np.array([1e-9, 0.0]), (np.zeros(2), 2.0)).tolist() == [2.0, 0.0]
    assert project_on_circle(np.array([3.0, 4.0]), None).tolist() == [3.0, 4.0]  # no circle: itself


# -- the waypoint path -----------------------------------------------------------------------------
def test_path_point_walks_the_path_from_the_origin() -> None:
    corner = np.array([[2.0, 0.0], [2.0, 2.0]])  # 2 m east, then 2 m north
    assert np.allclose(path_point(corner, 1.0), [1.0, 0.0])
    assert np.allclose(path_point(corner, 3.0), [2.0, 1.0])
    assert np.allclose(path_point(corner, 5.0), [2.0, 3.0])  # past the end: on along the last segment
    assert np.allclose(path_point(corner, -1.0), [-1.0, 0.0])  # before the start: back along the first
    # a path standing still at its end extends its last real segment
    assert np.allclose(path_point(np.array([[2.0, 0.0], [2.0, 0.0]]), 5.0), [5.0, 0.0])
    assert np.allclose(
        path_point(np.array([[1.0, 0.0], [1.0, 1.0], [1.0, 1.0], [1.0, 1.0]]), 4.0), [1.0, 3.0]
    )
    # ... but a short real last segment is a segment
    assert np.allclose(path_point(np.array([[2.0, 0.0], [2.0, 0.5]]), 4.0), [2.0, 2.0])
    # a path that starts standing
    standing_start = np.array([[0.0, 0.0], [0.0, 0.0], [0.0, 3.0]])
    assert np.allclose(path_point(standing_start, 1.0), [0.0, 1.0])
    assert path_point(standing_start, 0.0).tolist() == [0.0, 0.0]  # at the start: the origin
    # before the start of it there is no direction (the controller's look-ahead is never negative)
    with np.errstate(invalid="ignore"):
        assert np.isnan(path_point(standing_start, -1.0)).all()
    # a last segment of 1e-6 m exactly is a real one
    tiny_end = np.array([[2.0, 0.0], [2.0, 1e-6]])
    assert np.allclose(path_point(tiny_end, 4.0), [2.0, 2.0 + 1e-6], atol=1e-9)


def test_path_point_of_a_path_under_10_cm_is_straight_ahead() -> None:
    assert path_point(np.array([[0.0, 0.05]]), 3.0).tolist() == [3.0, 0.0]
    assert path_point(np.zeros((5, 2)), 3.0).tolist() == [3.0, 0.0]
    assert np.allclose(path_point(np.array([[0.0, 0.1]]), 3.0), [0.0, 3.0])  # 10 cm is a path
    assert np.allclose(path_point(np.array([[0.0, 0.5]]), 3.0), [0.0, 3.0])


def test_path_distances_are_cumulative_along_the_path() -> None:
    wp = np.array([[3.0, 4.0], [3.0, 4.0], [6.0, 8.0], [6.0, 0.0]])
    assert np.allclose(path_distances(wp), [5.0, 5.0, 10.0, 18.0])
