"""The waypoint controller (lbw.control.pid) rule by rule, on waypoints built here: no episode, no
town. Expected values come from geometry worked out by hand (inscribed angles, the circle through
the rear axle tangent to the heading, constant-acceleration distances), not from the module's own
formulas."""

from __future__ import annotations

import math

import numpy as np
import pytest

from lbw.control.pid import (
    ControllerConfig,
    Lateral,
    Longitudinal,
    Pid,
    PidController,
    PidGains,
    arc_curvature,
    fit_circle,
    path_distances,
    path_point,
    point_on_arc,
    project_on_circle,
    speed_plan,
    target_speed,
)
from lbw.sim.town import Movement
from lbw.sim.vehicles import VehicleParams

VP = VehicleParams()  # wheelbase 2.7 m, rear axle 1.35 m behind the centre, 35 deg, 3 / 8 m/s^2, 0.2 coast


def line(step: float, k: int = 5, angle: float = 0.0) -> np.ndarray:
    """``k`` waypoints ``step`` [m] apart on the ray from the origin at ``angle`` [rad]."""
    return step * np.arange(1, k + 1)[:, None] * np.array([math.cos(angle), math.sin(angle)])


def left_circle(radius: float, phi: np.ndarray) -> np.ndarray:
    """Points at angles ``phi`` on the circle of ``radius`` through the origin tangent to +x (centre
    (0, radius)): the path of a car turning left from the origin."""
    return np.stack([radius * np.sin(phi), radius - radius * np.cos(phi)], -1)


# -- Pid -------------------------------------------------------------------------------------------
def test_pid_is_p_plus_i_over_the_window_mean_plus_d_over_one_step() -> None:
    pid = Pid(PidGains(2.0, 0.5, 3.0), window=2)
    assert pid.step(1.0) == pytest.approx(2.0 + 0.5 * 1.0)  # no derivative on the first step
    assert pid.step(3.0) == pytest.approx(6.0 + 0.5 * 2.0 + 3.0 * 2.0)
    # the window holds the last two errors only: mean(3, -2) = 0.5, not mean(1, 3, -2)
    assert pid.step(-2.0) == pytest.approx(-4.0 + 0.5 * 0.5 + 3.0 * -5.0)
    assert list(pid.errors) == [3.0, -2.0]


# -- aim waypoint per command ----------------------------------------------------------------------
def test_aim_waypoint_is_the_1_based_setting_of_the_command() -> None:
    cfg = ControllerConfig(aim_left=1, aim_right=3, aim_other=5)
    assert cfg.aim_waypoint(Movement.LEFT) == 0
    assert cfg.aim_waypoint(Movement.RIGHT) == 2
    assert cfg.aim_waypoint(Movement.FOLLOW) == 4
    assert cfg.aim_waypoint(Movement.STRAIGHT) == 4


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


# -- target speed and the plan fit -----------------------------------------------------------------
def test_target_speed_is_the_mean_spacing_of_the_first_waypoints_over_dt() -> None:
    wp = np.cumsum([[1.0, 0.0], [0.0, 2.0], [3.0, 0.0], [10.0, 0.0], [10.0, 0.0]], axis=0)
    assert target_speed(wp, ControllerConfig()) == pytest.approx((1 + 2 + 3) / 3 / 0.5)
    assert target_speed(wp, ControllerConfig(speed_waypoints=2, waypoint_dt=0.25)) == pytest.approx(
        1.5 / 0.25
    )


def constant_acceleration(v: float, a: float, dt: float = 0.5, k: int = 5) -> np.ndarray:
    t = dt * np.arange(1, k + 1)
    return np.stack([v * t + 0.5 * a * t * t, np.zeros(k)], -1)


def test_speed_plan_reads_speed_and_acceleration_off_constant_acceleration_waypoints() -> None:
    v, a = speed_plan(constant_acceleration(3.0, 2.0), ControllerConfig())
    assert v == pytest.approx(3.0, abs=1e-9) and a == pytest.approx(2.0, abs=1e-9)
    v, a = speed_plan(constant_acceleration(6.0, -1.0, dt=0.25), ControllerConfig(waypoint_dt=0.25))
    assert v == pytest.approx(6.0, abs=1e-9) and a == pytest.approx(-1.0, abs=1e-9)


def test_speed_plan_fits_the_first_speed_waypoints_and_never_fewer_than_two() -> None:
    # the first two follow s = 3 t + t^2 (v 3 m/s, a 2 m/s^2), the third does not
    wp = constant_acceleration(3.0, 2.0)
    wp[2:, 0] += 5.0
    v, a = speed_plan(wp, ControllerConfig(speed_waypoints=1))  # one waypoint: two are fitted
    assert v == pytest.approx(3.0, abs=1e-9) and a == pytest.approx(2.0, abs=1e-9)
    v, a = speed_plan(wp[:2], ControllerConfig(speed_waypoints=3))  # only two there
    assert v == pytest.approx(3.0, abs=1e-9) and a == pytest.approx(2.0, abs=1e-9)
    v, _ = speed_plan(wp, ControllerConfig(speed_waypoints=3))  # the third counts
    assert abs(v - 3.0) > 0.5


# -- the controller: state -------------------------------------------------------------------------
def test_a_new_controller_has_no_aim_and_no_target_yet() -> None:
    pid = PidController()
    assert pid.config == ControllerConfig()
    assert pid.aim.tolist() == [0.0, 0.0] and pid.target == 0.0
    assert pid.turn.gains == PidGains(1.0, 0.1) and pid.straight.gains == PidGains(0.8, 0.1)
    assert pid.speed.gains == PidGains(1.0, 0.1, 2.5)
    assert pid.turn.errors.maxlen == pid.straight.errors.maxlen == pid.speed.errors.maxlen == 20


# -- pure pursuit (the default lateral) ------------------------------------------------------------
def pursuit_steer(aim: np.ndarray, vp: VehicleParams = VP) -> float:
    """The normalised steer of the circle through the rear axle, tangent to the heading, that
    passes through ``aim`` (vehicle frame): centre (0, R) with |target - (0, R)| = R."""
    x, y = aim[0] + vp.rear_to_center, aim[1]
    if y == 0.0:
        return 0.0
    radius = (x * x + y * y) / (2.0 * y)
    return math.atan(vp.wheelbase / radius) / vp.max_steer


def test_pure_pursuit_aims_at_the_speed_dependent_look_ahead() -> None:
    pid = PidController()  # look-ahead 2.5 m + 0.6 s x speed
    wp = line(1.0, angle=0.3)
    aim = 3.7 * np.array([math.cos(0.3), math.sin(0.3)])  # at 2 m/s: 3.7 m along the path
    steer = pid.control(wp, speed=2.0, command=Movement.FOLLOW)[0]
    assert np.allclose(pid.aim, aim) and steer == pytest.approx(pursuit_steer(aim), rel=1e-9)
    assert steer == pytest.approx(0.3789, abs=1e-4)  # R = 11.46 m, wheels 13.3 deg
    # at rest, and backing: 2.5 m
    for speed in (0.0, -3.0):
        steer = pid.control(wp, speed=speed, command=Movement.FOLLOW)[0]
        assert np.allclose(pid.aim, 2.5 * np.array([math.cos(0.3), math.sin(0.3)])), speed
    # to the right: the mirror image
    steer = pid.control(wp * [1, -1], speed=2.0, command=Movement.FOLLOW)[0]
    assert steer == pytest.approx(-0.3789, abs=1e-4)
    # straight ahead: no steering whatever the command
    for command in Movement:
        assert pid.control(line(3.0), speed=6.0, command=command)[0] == 0.0


def test_pure_pursuit_follows_its_config() -> None:
    vp = VehicleParams(wheelbase=2.0, rear_to_center=1.0, max_steer=0.5)
    cfg = ControllerConfig(lookahead_min=1.0, lookahead_time=1.0, vehicle=vp)
    pid = PidController(cfg)
    steer = pid.control(line(1.0, angle=0.2), speed=2.0, command=Movement.LEFT)[0]
    aim = 3.0 * np.array([math.cos(0.2), math.sin(0.2)])  # 1 m + 1 s x 2 m/s
    assert np.allclose(pid.aim, aim) and steer == pytest.approx(pursuit_steer(aim, vp), rel=1e-9)
    assert steer == pytest.approx(0.2980, abs=1e-4)  # R = 13.32 m


def test_pure_pursuit_saturates_and_never_divides_by_less_than_one_square_metre() -> None:
    # a hard left: full lock, and a hard right: full lock the other way
    assert PidController().control(line(1.0, angle=1.2), 2.0, Movement.LEFT)[0] == 1.0
    assert PidController().control(line(1.0, angle=-1.2), 2.0, Movement.RIGHT)[0] == -1.0
    # an aim 0.29 m from the rear axle (behind the car): the squared distance counts as 1 m^2
    vp = VehicleParams(max_steer=1.5)
    pid = PidController(ControllerConfig(lookahead_min=1.5, vehicle=vp))
    angle = math.radians(170.0)
    steer = pid.control(line(1.0, angle=angle), speed=0.0, command=Movement.FOLLOW)[0]
    y = 1.5 * math.sin(angle)
    assert steer == pytest.approx(math.atan(2.0 * vp.wheelbase * y / 1.0) / 1.5, rel=1e-9)


# -- the PID lateral modes -------------------------------------------------------------------------
def test_direct_steers_by_the_angle_to_the_aim_waypoint_with_the_commands_gains() -> None:
    """Default gains: (1.0 + 0.1) at turns, (0.8 + 0.1) elsewhere on the first step (the integral
    of one error is the error), times the steer scale 2."""
    wp = np.array([[5.0, 0.0], [10.0, 1.0], [15.0, 4.0], [20.0, 9.0], [25.0, 16.0]])
    alpha = math.atan2(1.0, 10.0)  # waypoint 2
    cfg = ControllerConfig(lateral=Lateral.DIRECT)
    for command, gain in ((Movement.LEFT, 1.1), (Movement.RIGHT, 1.1), (Movement.FOLLOW, 0.9)):
        pid = PidController(cfg)
        assert pid.control(wp, 5.0, command)[0] == pytest.approx(2.0 * gain * alpha, rel=1e-9), command
        assert pid.aim.tolist() == [10.0, 1.0]
    pid = PidController(cfg)
    assert pid.control(wp, 5.0, Movement.STRAIGHT)[0] == pytest.approx(2.0 * 0.9 * alpha, rel=1e-9)
    # the configured gains and scale are the ones used
    cfg = ControllerConfig(
        lateral=Lateral.DIRECT,
        steer_turn=PidGains(0.5, 0.0),
        steer_straight=PidGains(0.25, 0.0),
        steer_scale=1.0,
    )
    assert PidController(cfg).control(wp, 5.0, Movement.LEFT)[0] == pytest.approx(0.5 * alpha, rel=1e-9)
    assert PidController(cfg).control(wp, 5.0, Movement.FOLLOW)[0] == pytest.approx(0.25 * alpha, rel=1e-9)


def test_each_command_aims_at_its_own_waypoint() -> None:
    wp = np.array([[4.0, 1.0], [8.0, 0.0], [8.0, -2.0], [10.0, 5.0], [12.0, 0.0]])
    cfg = ControllerConfig(
        lateral=Lateral.DIRECT,
        aim_left=1,
        aim_right=3,
        aim_other=4,
        steer_turn=PidGains(1.0, 0.0),
        steer_straight=PidGains(1.0, 0.0),
        steer_scale=1.0,
    )
    assert PidController(cfg).control(wp, 5.0, Movement.LEFT)[0] == pytest.approx(math.atan2(1, 4))
    assert PidController(cfg).control(wp, 5.0, Movement.RIGHT)[0] == pytest.approx(math.atan2(-2, 8))
    assert PidController(cfg).control(wp, 5.0, Movement.FOLLOW)[0] == pytest.approx(math.atan2(5, 10))


def test_the_idle_pid_forgets_and_the_active_one_remembers() -> None:
    """Integral only (kp = 0): the turn PID's output is the mean error since the last time the
    straight PID drove."""
    cfg = ControllerConfig(
        lateral=Lateral.DIRECT,
        steer_turn=PidGains(0.0, 1.0),
        steer_straight=PidGains(0.0, 1.0),
        steer_scale=1.0,
    )
    pid = PidController(cfg)
    a, b, c = (np.array([[1.0, y], [10.0, 10.0 * math.tan(y)]]) for y in (0.1, 0.3, -0.2))
    assert pid.control(a, 5.0, Movement.LEFT)[0] == pytest.approx(0.1)
    assert pid.control(b, 5.0, Movement.LEFT)[0] == pytest.approx(0.2)  # mean(0.1, 0.3)
    assert pid.control(c, 5.0, Movement.FOLLOW)[0] == pytest.approx(-0.2)  # the straight PID, fresh
    assert pid.control(b, 5.0, Movement.LEFT)[0] == pytest.approx(0.3)  # the turn PID was cleared
    assert pid.control(c, 5.0, Movement.STRAIGHT)[0] == pytest.approx(-0.2)  # cleared as well


def test_pid_steering_is_clipped_to_full_lock() -> None:
    wp = np.array([[1.0, 1.0], [1.0, 3.0]])  # waypoint 2 at 71.6 deg: 2 x 1.1 x 1.25 rad
    cfg = ControllerConfig(lateral=Lateral.DIRECT)
    assert PidController(cfg).control(wp, 5.0, Movement.LEFT)[0] == 1.0
    assert PidController(cfg).control(wp * [1, -1], 5.0, Movement.RIGHT)[0] == -1.0


def test_an_aim_waypoint_at_the_car_means_straight_ahead() -> None:
    """The aim waypoint within 1 mm of the origin: aim 1 m straight ahead, whatever the mode
    would make of it (the projection on a circle through the other waypoints is not ahead)."""
    wp = np.array([[5.0, 5.0], [0.0, 0.0005], [10.0, 0.0], [8.0, 6.0]])
    for lateral in (Lateral.DIRECT, Lateral.TANGENT_ARC, Lateral.LBC_PROJECTION):
        pid = PidController(ControllerConfig(lateral=lateral))
        assert pid.control(wp, 3.0, Movement.LEFT)[0] == 0.0, lateral
        assert pid.aim.tolist() == [1.0, 0.0], lateral
    # 0.9 m away is a real aim
    wp = np.array([[5.0, 5.0], [0.9, 0.1]])
    pid = PidController(ControllerConfig(lateral=Lateral.DIRECT))
    assert pid.control(wp, 3.0, Movement.FOLLOW)[0] == pytest.approx(1.8 * math.atan2(0.1, 0.9))
    # 1 mm exactly is a real aim: straight to the left, full lock
    wp = np.array([[5.0, 5.0], [0.0, 0.001]])
    assert pid.control(wp, 3.0, Movement.FOLLOW)[0] == 1.0 and pid.aim.tolist() == [0.0, 0.001]


def test_tangent_arc_aims_at_the_arc_point_at_the_waypoints_distance() -> None:
    """Waypoints on a left circle of radius 10 m tangent at the origin: the arc point at waypoint
    2's distance is waypoint 2 itself, at half its turned angle (inscribed angle)."""
    phi = np.array([0.2, 0.4, 0.6, 0.8, 1.0])
    cfg = ControllerConfig(lateral=Lateral.TANGENT_ARC, steer_scale=1.0)
    pid = PidController(cfg)
    steer = pid.control(left_circle(10.0, phi), 5.0, Movement.LEFT)[0]
    assert np.allclose(pid.aim, left_circle(10.0, phi)[1], atol=1e-9)
    assert steer == pytest.approx(1.1 * 0.2, rel=1e-9)
    # the same waypoints shifted 1 m to the left: the fitted arc still starts at the origin
    # heading +x, so the aim is not the (shifted) waypoint
    pid = PidController(cfg)
    pid.control(left_circle(10.0, phi) + [0.0, 1.0], 5.0, Movement.LEFT)
    assert not np.allclose(pid.aim, left_circle(10.0, phi)[1] + [0.0, 1.0], atol=0.05)


def test_lbc_projection_aims_at_the_aim_waypoint_projected_on_the_fitted_circle() -> None:
    """The origin and seven waypoints: squares at 4 m and 2 m from (4, 0). The fitted circle is
    centred on (4, 0) with radius sqrt(10); waypoint 2 (4, 2) projects to (4, sqrt(10))."""
    wp = np.array([[4, 4], [4, 2], [8, 0], [4, -4], [2, 0], [6, 0], [4, -2]], float)
    cfg = ControllerConfig(lateral=Lateral.LBC_PROJECTION, steer_scale=0.5)
    pid = PidController(cfg)
    steer = pid.control(wp, 5.0, Movement.FOLLOW)[0]
    assert np.allclose(pid.aim, [4.0, math.sqrt(10.0)], atol=1e-9)
    assert steer == pytest.approx(0.5 * 0.9 * math.atan2(math.sqrt(10.0), 4.0), rel=1e-9)
    # collinear waypoints: no circle, the waypoint itself
    pid = PidController(cfg)
    pid.control(line(2.0, angle=0.4), 5.0, Movement.FOLLOW)
    assert np.allclose(pid.aim, line(2.0, angle=0.4)[1])


def test_integer_waypoints_are_read_as_floats() -> None:
    pid = PidController(ControllerConfig(lateral=Lateral.DIRECT))
    pid.control([[3, 0], [6, 1], [9, 1]], 5.0, Movement.FOLLOW)
    assert pid.aim.dtype == np.float64 and pid.aim.tolist() == [6.0, 1.0]


# -- longitudinal ----------------------------------------------------------------------------------
def test_waypoints_that_stand_brake_fully_in_every_mode() -> None:
    for longitudinal in Longitudinal:
        pid = PidController(ControllerConfig(longitudinal=longitudinal))
        # target 0.9 m/s (spacing 0.45 m over 0.5 s): under the 1 m/s brake speed
        assert pid.control(line(0.45), speed=4.0, command=Movement.FOLLOW)[1:].tolist() == [0.0, 1.0]
        assert pid.target == pytest.approx(0.9)
        # 1 m/s exactly is a plan to move: at 1 m/s proportional wants no acceleration, only the coast
        _, throttle, brake = pid.control(line(0.5), speed=1.0, command=Movement.FOLLOW)
        assert brake == 0.0, longitudinal
    pid = PidController(ControllerConfig(brake_speed=3.0))
    assert pid.control(line(1.4), speed=0.0, command=Movement.FOLLOW)[1:].tolist() == [0.0, 1.0]


def test_proportional_gives_the_acceleration_through_the_vehicles_pedal_map() -> None:
    """Default: accel = 2/s x (target - speed); throttle = (accel + 0.2 coast) / 3 m/s^2, brake =
    -(accel + 0.2) / 8 m/s^2; no coasting drag at standstill."""
    pid = PidController()
    wp = line(3.0)  # target 6 m/s
    assert pid.control(wp, 5.0, Movement.FOLLOW)[1:] == pytest.approx([2.2 / 3.0, 0.0])
    assert pid.target == pytest.approx(6.0)
    assert pid.control(wp, 8.0, Movement.FOLLOW)[1:] == pytest.approx([0.0, 3.8 / 8.0])  # too fast
    assert pid.control(wp, 6.0, Movement.FOLLOW)[1:] == pytest.approx([0.2 / 3.0, 0.0])  # on target: the drag
    assert pid.control(wp, 5.95, Movement.FOLLOW)[1:] == pytest.approx([0.3 / 3.0, 0.0])
    assert pid.control(wp, 6.5, Movement.FOLLOW)[1:] == pytest.approx([0.0, 0.8 / 8.0])
    assert pid.control(wp, 0.5, Movement.FOLLOW)[1:].tolist() == [1.0, 0.0]  # saturates
    assert pid.control(line(1.0), 10.0, Movement.FOLLOW)[1:].tolist() == [0.0, 1.0]
    slow = line(0.6)  # 1.2 m/s from rest: 2.4 m/s^2, no drag
    assert pid.control(slow, 0.0, Movement.FOLLOW)[1:] == pytest.approx([0.8, 0.0])
    assert pid.control(slow, 0.5, Movement.FOLLOW)[1:] == pytest.approx([(1.4 + 0.2) / 3.0, 0.0])


def test_at_the_balance_of_drag_and_deceleration_neither_pedal_is_pressed() -> None:
    """accel = 2/s x (6 - 6.125) = -0.25 m/s^2 against a 0.25 m/s^2 drag: both pedals +0.0 (a
    recording writes 0.0, not -0.0)."""
    pid = PidController(ControllerConfig(vehicle=VehicleParams(rolling_decel=0.25)))
    _, throttle, brake = pid.control(line(3.0), 6.125, Movement.FOLLOW)
    assert (throttle, brake) == (0.0, 0.0) and not np.signbit(throttle) and not np.signbit(brake)


def test_proportional_uses_the_configured_gain_and_vehicle() -> None:
    vp = VehicleParams(max_accel=2.0, max_brake=4.0, rolling_decel=0.5)
    pid = PidController(ControllerConfig(speed_gain=0.5, vehicle=vp))
    assert pid.control(line(3.0), 5.0, Movement.FOLLOW)[1:] == pytest.approx([(0.5 + 0.5) / 2.0, 0.0])
    assert pid.control(line(3.0), 10.0, Movement.FOLLOW)[1:] == pytest.approx([0.0, (2.0 - 0.5) / 4.0])


def test_plan_feeds_the_planned_acceleration_forward() -> None:
    """Waypoints of s = 4 t + t^2 / 2 (v 4 m/s, a 1 m/s^2): accel = 1 + 2/s x (4 - speed)."""
    wp = constant_acceleration(4.0, 1.0)
    pid = PidController(ControllerConfig(longitudinal=Longitudinal.PLAN))
    assert pid.control(wp, 4.5, Movement.FOLLOW)[1:] == pytest.approx([0.2 / 3.0, 0.0])
    assert pid.target == pytest.approx(4.0)  # the plan's speed now, not the mean spacing (4.75)
    assert pid.control(wp, 4.0, Movement.FOLLOW)[1:] == pytest.approx([1.2 / 3.0, 0.0])
    assert pid.control(wp, 6.0, Movement.FOLLOW)[1:] == pytest.approx([0.0, 2.8 / 8.0])
    braking = constant_acceleration(6.0, -2.0)  # a = -2: brake even at the planned speed
    assert pid.control(braking, 6.0, Movement.FOLLOW)[1:] == pytest.approx([0.0, 1.8 / 8.0])


def test_lbc_throttle_pid_on_the_clipped_shortfall() -> None:
    """LBC: error = clip(target - speed, 0, 0.25); throttle = clip(PID(error), 0, 0.75) with kp 1,
    ki 0.1 (mean over the window), kd 2.5 (change over one step)."""
    pid = PidController(ControllerConfig(longitudinal=Longitudinal.LBC))
    wp = line(3.0)  # 6 m/s
    assert pid.control(wp, 5.0, Movement.FOLLOW)[1:] == pytest.approx([0.25 + 0.025, 0.0])
    assert pid.target == pytest.approx(6.0)
    # 5.9 m/s: error 0.1 -> 0.1 + 0.1 x 0.175 + 2.5 x (0.1 - 0.25) < 0: no throttle
    assert pid.control(wp, 5.9, Movement.FOLLOW)[1:].tolist() == [0.0, 0.0]
    # 5.8 m/s: error 0.2 -> 0.2 + 0.1 x mean(0.25, 0.1, 0.2) + 2.5 x 0.1
    assert pid.control(wp, 5.8, Movement.FOLLOW)[1:] == pytest.approx([0.2 + 0.1 * 0.55 / 3 + 0.25, 0.0])
    # a stop clears the PID: the next step has no derivative and a fresh integral
    pid.control(line(0.2), 5.0, Movement.FOLLOW)
    assert pid.control(wp, 5.9, Movement.FOLLOW)[1:] == pytest.approx([0.11, 0.0])
    # no shortfall counts negative; the output saturates at 0.75
    pid = PidController(ControllerConfig(longitudinal=Longitudinal.LBC))
    assert pid.control(wp, 7.0, Movement.FOLLOW)[1:].tolist() == [0.0, 0.0]
    # error 0 (not -1) then 0.1: 0.1 + 0.1 x mean(0, 0.1) + 2.5 x 0.1
    assert pid.control(wp, 5.9, Movement.FOLLOW)[1:] == pytest.approx([0.355, 0.0])
    pid = PidController(ControllerConfig(longitudinal=Longitudinal.LBC))
    pid.control(wp, 7.0, Movement.FOLLOW)
    assert pid.control(wp, 2.0, Movement.FOLLOW)[1:] == pytest.approx([0.75, 0.0])  # 0.8875 before


def test_lbc_brakes_gently_only_well_above_the_target() -> None:
    pid = PidController(ControllerConfig(longitudinal=Longitudinal.LBC))
    wp = line(3.0)  # 6 m/s
    assert pid.control(wp, 8.5, Movement.FOLLOW)[1:].tolist() == [0.0, 0.3]
    assert pid.control(wp, 8.0, Movement.FOLLOW)[1:].tolist() == [0.0, 0.0]  # 2 m/s over: coast
    # a shortfall's throttle, but too fast for the target: the brake wins
    cfg = ControllerConfig(
        longitudinal=Longitudinal.LBC, overspeed=-1.0, overspeed_brake=0.5, max_speed_error=1.0
    )
    assert PidController(cfg).control(wp, 5.5, Movement.FOLLOW)[1:].tolist() == [0.0, 0.5]
    cfg = ControllerConfig(longitudinal=Longitudinal.LBC, max_throttle=0.2, throttle=PidGains(1.0, 0.0))
    assert PidController(cfg).control(wp, 5.0, Movement.FOLLOW)[1:].tolist() == [0.2, 0.0]


def test_control_returns_steer_throttle_brake() -> None:
    out = PidController().control(line(3.0, angle=0.2), 5.0, Movement.FOLLOW)
    assert out.shape == (3,) and out[0] > 0.0 and out[1] > 0.0 and out[2] == 0.0
