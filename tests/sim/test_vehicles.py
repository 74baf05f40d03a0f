"""The kinematic bicycle model against closed forms: circles, straight lines, braking distance."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from hypothesis.extra.numpy import arrays

from lbw.sim.vehicles import VehicleParams, slip_angle, step_bicycle, turn_radius

DT = 0.1
NO_ROLL = VehicleParams(rolling_decel=0.0)


def _drive(
    pose: np.ndarray, speed: float, control: tuple[float, float, float], steps: int, params: VehicleParams
):
    p = np.asarray(pose, dtype=np.float64).reshape(1, 3).copy()
    v = np.array([speed], dtype=np.float64)
    c = np.array([control], dtype=np.float64)
    poses, speeds = [p[0].copy()], [v[0]]
    for _ in range(steps):
        p, v = step_bicycle(p, v, c, DT, params)
        poses.append(p[0].copy())
        speeds.append(v[0])
    return np.array(poses), np.array(speeds)


def _fit_circle(xy: np.ndarray) -> tuple[np.ndarray, float]:
    """Least-squares (Kasa) circle fit: returns centre and radius."""
    x, y = xy[:, 0], xy[:, 1]
    a = np.stack([2 * x, 2 * y, np.ones_like(x)], -1)
    b = x**2 + y**2
    (cx, cy, c), *_ = np.linalg.lstsq(a, b, rcond=None)
    return np.array([cx, cy]), math.sqrt(c + cx**2 + cy**2)


@pytest.mark.parametrize("steer", [1.0, 0.5, 0.2, -0.3, -1.0])
@pytest.mark.parametrize("speed", [3.0, 10.0])
def test_constant_steer_traces_closed_form_circle(steer: float, speed: float) -> None:
    start = np.array([12.0, -7.0, 0.7])
    radius = turn_radius(steer, NO_ROLL)
    # about one and a half laps
    steps = int(math.ceil(1.5 * 2 * math.pi * radius / (speed * DT)))
    poses, speeds = _drive(start, speed, (steer, 0.0, 0.0), steps, NO_ROLL)
    np.testing.assert_allclose(speeds, speed, rtol=0, atol=1e-12)  # no throttle, brake or rolling loss
    centre, fitted = _fit_circle(poses[:, :2])
    assert fitted == pytest.approx(radius, rel=1e-6)
    dist = np.linalg.norm(poses[:, :2] - centre, axis=1)
    np.testing.assert_allclose(dist, radius, rtol=1e-6)
    # the centre lies to the side the car steers to, perpendicular to the course (yaw + slip angle)
    beta = float(slip_angle(np.array(steer), NO_ROLL))
    course = start[2] + beta
    side = math.copysign(1.0, steer)
    expected_centre = start[:2] + side * radius * np.array([-math.sin(course), math.cos(course)])
    np.testing.assert_allclose(centre, expected_centre, atol=1e-6 * radius)
    # yaw rate of the closed form
    yaw_rate = speed * math.sin(beta) / NO_ROLL.rear_to_center
    total_yaw = np.unwrap(poses[:, 2])[-1] - start[2]
    assert total_yaw == pytest.approx(yaw_rate * steps * DT, rel=1e-9)


def test_turn_radius_closed_form() -> None:
    p = VehicleParams()
    delta = p.max_steer
    beta = math.atan(p.rear_to_center / p.wheelbase * math.tan(delta))
    assert turn_radius(1.0, p) == pytest.approx(p.rear_to_center / math.sin(beta))
    assert turn_radius(-1.0, p) == pytest.approx(turn_radius(1.0, p))
    assert turn_radius(0.0, p) == math.inf
    assert turn_radius(0.5, p) > turn_radius(1.0, p)
    # steering saturates at |steer| = 1
    assert turn_radius(3.0, p) == pytest.approx(turn_radius(1.0, p))


@pytest.mark.parametrize("heading", [0.0, 1.0, -2.5, math.pi])
def test_zero_steer_drives_straight(heading: float) -> None:
    start = np.array([3.0, 4.0, heading])
    poses, speeds = _drive(start, 7.0, (0.0, 0.0, 0.0), 50, NO_ROLL)
    direction = np.array([math.cos(heading), math.sin(heading)])
    along = (poses[:, :2] - start[:2]) @ direction
    across = (poses[:, :2] - start[:2]) @ np.array([-direction[1], direction[0]])
    np.testing.assert_allclose(across, 0.0, atol=1e-9)
    np.testing.assert_allclose(along, 7.0 * DT * np.arange(51), atol=1e-9)
    np.testing.assert_allclose(np.cos(poses[:, 2] - heading), 1.0, atol=1e-12)


def test_straight_line_with_constant_acceleration() -> None:
    p = NO_ROLL
    poses, speeds = _drive(np.zeros(3), 0.0, (0.0, 1.0, 0.0), 20, p)
    t = DT * np.arange(21)
    np.testing.assert_allclose(speeds, p.max_accel * t, atol=1e-12)
    np.testing.assert_allclose(poses[:, 0], 0.5 * p.max_accel * t**2, atol=1e-9)


@pytest.mark.parametrize("v0", [10.0, 4.0])
def test_braking_distance(v0: float) -> None:
    p = NO_ROLL
    poses, speeds = _drive(np.array([0.0, 0.0, 0.3]), v0, (0.0, 0.0, 1.0), 40, p)
    assert speeds[-1] == 0.0
    stop = int(np.argmax(speeds == 0.0))
    assert abs(stop - v0 / (p.max_brake * DT)) <= 1.0  # float residue may need one more step
    distance = float(np.linalg.norm(poses[-1, :2] - poses[0, :2]))
    expected = v0**2 / (2 * p.max_brake)
    # within the error of a single step of constant deceleration
    assert abs(distance - expected) <= 0.5 * p.max_brake * DT**2
    # stopped: no creeping afterwards
    np.testing.assert_array_equal(poses[stop:], np.broadcast_to(poses[stop], poses[stop:].shape))


def test_braking_includes_rolling_resistance() -> None:
    p = VehicleParams()
    poses, speeds = _drive(np.zeros(3), 10.0, (0.0, 0.0, 1.0), 40, p)
    expected = 10.0**2 / (2 * (p.max_brake + p.rolling_decel))
    assert abs(poses[-1, 0] - expected) <= 0.5 * (p.max_brake + p.rolling_decel) * DT**2


def test_coasting_slows_by_rolling_resistance_and_stops() -> None:
    p = VehicleParams()
    _, speeds = _drive(np.zeros(3), 1.0, (0.0, 0.0, 0.0), 80, p)
    assert speeds[1] == pytest.approx(1.0 - p.rolling_decel * DT)
    assert speeds[-1] == 0.0


def test_max_speed_caps() -> None:
    p = VehicleParams()
    _, speeds = _drive(np.zeros(3), p.max_speed - 0.1, (0.0, 1.0, 0.0), 10, p)
    assert speeds.max() == pytest.approx(p.max_speed)


controls = arrays(np.float64, (6, 3), elements=st.floats(-3.0, 3.0, allow_nan=False))
speeds_st = arrays(np.float64, (6,), elements=st.floats(0.0, 20.0, allow_nan=False))


@settings(max_examples=80, database=None, deadline=None)
@given(speeds_st, st.lists(controls, min_size=1, max_size=5))
def test_speed_never_negative_nor_above_max(speed: np.ndarray, seq: list[np.ndarray]) -> None:
    p = VehicleParams()
    pose = np.zeros((6, 3))
    v = speed.copy()
    for c in seq:
        for _ in range(5):
            pose, v = step_bicycle(pose, v, c, DT, p)
            assert np.all(v >= 0.0)
            assert np.all(v <= p.max_speed)
            assert np.all(np.isfinite(pose))
            assert np.all((pose[:, 2] >= -math.pi) & (pose[:, 2] <= math.pi))


def test_vectorised_rows_are_independent() -> None:
    p = VehicleParams()
    rng = np.random.default_rng(1)
    pose = rng.normal(size=(5, 3))
    speed = rng.uniform(0, 10, 5)
    control = np.column_stack([rng.uniform(-1, 1, 5), rng.uniform(0, 1, 5), rng.uniform(0, 1, 5)])
    out_pose, out_speed = step_bicycle(pose, speed, control, DT, p)
    for i in range(5):
        pi, vi = step_bicycle(pose[i : i + 1], speed[i : i + 1], control[i : i + 1], DT, p)
        np.testing.assert_allclose(out_pose[i], pi[0], atol=1e-12)
        assert out_speed[i] == pytest.approx(vi[0])
