"""The steering of the waypoint controller (lbw.control.pid) rule by rule, on waypoints built here:
the PID and the aim waypoint of each command, pure pursuit (the default) and the PID lateral
modes; no episode, no town. Expected values come from geometry worked out by hand (inscribed
angles, the circle through the rear axle tangent to the heading, constant-acceleration
distances), not from the module's own formulas."""

from __future__ import annotations

import math

import numpy as np
import pytest
from pid_waypoints import VP, left_circle, line

from lbw.control.pid import ControllerConfig, Lateral, Pid, PidController, PidGains
from lbw.sim.town import Movement
from lbw.sim.vehicles import VehicleParams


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
