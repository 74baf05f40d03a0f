"""Compiled inner loops of :mod:`lbw.sim.pedestrians` (numpy per-call overhead dominated at our
sizes: hundreds of pedestrians, a few vehicles near each)."""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from lbw.sim.lights import RED

WALK, WAIT, CROSS = 0, 1, 2


@njit(cache=True)
def advance(
    dt,
    mode,
    s,
    direction,
    speed,
    target,
    cross_t,
    crossing,
    cross_from,
    cross_a,
    cross_b,
    xy,
    yaw,
    vehicle_points,
    ahead,
    side,
):  # noqa: ANN001
    """Walk the walkers along their rings and the crossers along their crossings (a crosser waits
    while a vehicle point is within ``ahead`` m in front and ``side`` m sideways). Updates the
    crossers' ``xy``/``yaw``; returns who reached their next crossing end and who finished."""
    n = s.shape[0]
    arrived = np.zeros(n, np.bool_)
    finished = np.zeros(n, np.bool_)
    for i in range(n):
        if mode[i] == WALK:
            s[i] += direction[i] * speed[i] * dt
            arrived[i] = (s[i] - target[i]) * direction[i] >= 0.0
        elif mode[i] == CROSS:
            c = crossing[i]
            if cross_from[i] == 0:
                ax, ay, bx, by = cross_a[c, 0], cross_a[c, 1], cross_b[c, 0], cross_b[c, 1]
            else:
                ax, ay, bx, by = cross_b[c, 0], cross_b[c, 1], cross_a[c, 0], cross_a[c, 1]
            dx, dy = bx - ax, by - ay
            length = max(math.hypot(dx, dy), 1e-6)
            ux, uy = dx / length, dy / length
            blocked = False
            for k in range(vehicle_points.shape[0]):
                rx = vehicle_points[k, 0] - xy[i, 0]
                ry = vehicle_points[k, 1] - xy[i, 1]
                fx = rx * ux + ry * uy
                fy = -rx * uy + ry * ux
                if 0.0 < fx < ahead and abs(fy) < side:
                    blocked = True
                    break
            if not blocked:
                cross_t[i] += speed[i] * dt
            f = min(cross_t[i] / length, 1.0)
            xy[i, 0] = ax + f * dx
            xy[i, 1] = ay + f * dy
            yaw[i] = math.atan2(dy, dx)
            finished[i] = f >= 1.0
    return arrived, finished


@njit(cache=True)
def ring_positions(mode, ring, s, direction, ring_offset, ring_n, ring_step, ring_len, ring_pts, xy, yaw):  # noqa: ANN001
    """Positions and headings of everyone on a ring (walking or waiting)."""
    for i in range(s.shape[0]):
        if mode[i] == CROSS:
            continue
        r = ring[i]
        u = (s[i] % ring_len[r]) / ring_step[r]
        i0 = int(math.floor(u)) % ring_n[r]
        i1 = (i0 + 1) % ring_n[r]
        f = u - math.floor(u)
        a = ring_offset[r] + i0
        b = ring_offset[r] + i1
        dx = ring_pts[b, 0] - ring_pts[a, 0]
        dy = ring_pts[b, 1] - ring_pts[a, 1]
        xy[i, 0] = ring_pts[a, 0] + f * dx
        xy[i, 1] = ring_pts[a, 1] + f * dy
        h = math.atan2(dy, dx)
        yaw[i] = h if direction[i] > 0 else h + math.pi


@njit(cache=True)
def may_cross(mode, crossing, cross_a, cross_b, cross_groups, light_states, vehicle_points, signal_gap, gap):  # noqa: ANN001
    """Who of the waiting may step out: a signalled crossing needs all its groups red and no
    vehicle within ``signal_gap`` of it; an unsignalled one no vehicle within ``gap``."""
    n = mode.shape[0]
    go = np.zeros(n, np.bool_)
    for i in range(n):
        if mode[i] != WAIT:
            continue
        c = crossing[i]
        signalled = cross_groups[c, 0] >= 0
        if signalled:
            for g in cross_groups[c]:
                if g >= 0 and light_states[g] != RED:
                    signalled = False  # a green or yellow signal of the approach: wait
                    break
            if not signalled:
                continue
        radius = signal_gap if cross_groups[c, 0] >= 0 else gap
        ax, ay = cross_a[c, 0], cross_a[c, 1]
        abx, aby = cross_b[c, 0] - ax, cross_b[c, 1] - ay
        den = max(abx * abx + aby * aby, 1e-9)
        clear = True
        for k in range(vehicle_points.shape[0]):
            px, py = vehicle_points[k, 0], vehicle_points[k, 1]
            t = min(max(((px - ax) * abx + (py - ay) * aby) / den, 0.0), 1.0)
            if math.hypot(ax + t * abx - px, ay + t * aby - py) < radius:
                clear = False
                break
        go[i] = clear
    return go


@njit(cache=True)
def crossing_points(mode, crossing, cross_a, cross_b, xy):  # noqa: ANN001
    """Obstacle points for drivers: every pedestrian, plus every metre of an occupied crossing."""
    n = mode.shape[0]
    total = n
    for i in range(n):
        if mode[i] == CROSS:
            c = crossing[i]
            total += max(int(math.hypot(cross_b[c, 0] - cross_a[c, 0], cross_b[c, 1] - cross_a[c, 1])), 2) + 1
    pts = np.empty((total, 2))
    owner = np.empty(total, np.int64)
    pts[:n] = xy
    for i in range(n):
        owner[i] = i
    k = n
    for i in range(n):
        if mode[i] != CROSS:
            continue
        c = crossing[i]
        m = max(int(math.hypot(cross_b[c, 0] - cross_a[c, 0], cross_b[c, 1] - cross_a[c, 1])), 2)
        for q in range(m + 1):
            f = q / m
            pts[k, 0] = cross_a[c, 0] + f * (cross_b[c, 0] - cross_a[c, 0])
            pts[k, 1] = cross_a[c, 1] + f * (cross_b[c, 1] - cross_a[c, 1])
            owner[k] = i
            k += 1
    return pts, owner
