"""Speed and pedals of the waypoint controller (lbw.control.pid) rule by rule, on waypoints built
here: the target speed, the speed plan's fit and each longitudinal mode; no episode, no town.
Expected values come from geometry worked out by hand (inscribed angles, the circle through the
rear axle tangent to the heading, constant-acceleration distances), not from the module's own
formulas."""

from __future__ import annotations

import numpy as np
import pytest
from pid_waypoints import line

from lbw.control.pid import ControllerConfig, Longitudinal, PidController, PidGains, speed_plan, target_speed
from lbw.sim.town import Movement
from lbw.sim.vehicles import VehicleParams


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
