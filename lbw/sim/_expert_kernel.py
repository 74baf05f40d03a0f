"""Compiled core of the expert (see :mod:`lbw.sim.expert` for the behaviour it implements).

Plain loops over (vehicle, route window, obstacle) compiled with numba: at our sizes (tens of
vehicles, hundreds of obstacle points, a 40-point window) numpy's per-call overhead, not
arithmetic, dominated the step; one compiled pass is about 10x cheaper.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from lbw.sim.lights import RED, YELLOW

BIG = 1e18
# what binds each vehicle's speed (drive's second output)
FREE, VEHICLE, PEDESTRIAN, LIGHT, YIELD, BOX, ROUTE_END = 0, 1, 2, 3, 4, 5, 6


@njit(cache=True)
def _window_index(progress: float, size: int, k: int) -> int:
    return min(int(math.floor(progress)) + k, size - 1)


@njit(cache=True)
def desired_speed(
    curv: np.ndarray,  # (L,) [1/m] one route row's curvature
    progress: float,  # [points]
    size: int,
    horizon: int,
    speed_limit: float,
    max_lat: float,
    comfort: float,
) -> float:
    """The speed limit, lowered so every curve of the window ahead can still be reached at no
    more than ``max_lat`` lateral acceleration braking at ``comfort`` [m/s]."""
    frac = progress - math.floor(progress)
    v_des = speed_limit
    for k in range(horizon):
        j = _window_index(progress, size, k)
        kap = max(curv[j], 1e-4)
        d = max(k - frac, 0.0)
        v_des = min(v_des, math.sqrt(max_lat / kap + 2.0 * comfort * d))
    return max(v_des, 0.5)


@njit(cache=True)
def idm_accel(
    v: float,
    v_des: float,
    gap: float,
    obst_v: float,
    accel: float,
    comfort: float,
    headway: float,
    min_gap: float,
    max_brake: float,
) -> float:
    """The Intelligent Driver Model's acceleration [m/s^2] towards an obstacle ``gap`` metres
    ahead moving at ``obst_v`` (``gap >= BIG``: none); full braking inside 0.3 m."""
    s_star = max(min_gap + v * headway + v * (v - obst_v) / (2.0 * math.sqrt(accel * comfort)), min_gap)
    inter = (s_star / max(gap, 0.05)) ** 2 if gap < BIG else 0.0
    a = accel * (1.0 - (v / v_des) ** 4 - inter)
    if gap < 0.3:
        a = -max_brake
    return a


@njit(cache=True)
def plan_distances(
    curv: np.ndarray,  # (L,) [1/m] the vehicle's route row curvature
    progress: float,  # [points] its position on the row
    size: int,
    speed: float,  # [m/s]
    gap: float,  # [m] to what binds its speed now (BIG: nothing)
    obst_v: float,  # [m/s] that obstacle's speed, assumed constant
    params: np.ndarray,  # see lbw.sim.expert._params
    dt: float,  # [s] integration step
    steps: np.ndarray,  # (K,) int: report the distance after these many steps
) -> np.ndarray:
    """The expert's own speed plan, rolled forward: ``(K,)`` distances [m] along the route it
    drives after ``steps`` steps of ``dt``, if the obstacle that binds it now keeps its speed
    (a stop line: stays put) and nothing else appears. Same desired speed and IDM as ``drive``."""
    horizon = int(params[0])
    speed_limit, max_lat, accel, comfort, headway, min_gap = (
        params[1],
        params[2],
        params[3],
        params[4],
        params[5],
        params[6],
    )
    max_accel, max_brake = params[16], params[17]
    out = np.zeros(steps.shape[0])
    v, s, t = speed, 0.0, 0.0
    last = int(steps.max())
    k = 0
    for n in range(1, last + 1):
        p = min(progress + s, size - 1.0)
        v_des = desired_speed(curv, p, size, horizon, speed_limit, max_lat, comfort)
        g = gap - s + obst_v * t if gap < BIG else BIG
        a = idm_accel(v, v_des, g, obst_v, accel, comfort, headway, min_gap, max_brake)
        a = min(max(a, -max_brake), max_accel)  # what the pedals can do
        v1 = max(v + a * dt, 0.0)
        s += 0.5 * (v + v1) * dt
        v = v1
        t += dt
        while k < steps.shape[0] and steps[k] == n:
            out[k] = s
            k += 1
    return out


@njit(cache=True)
def corridor_gaps(
    rows: np.ndarray,  # (n,) vehicle index of each driven row
    route_xy: np.ndarray,  # (N, L, 2) route table points
    progress: np.ndarray,  # (N,) [points]
    size: np.ndarray,  # (N,) valid points per row
    horizon: int,
    pts: np.ndarray,  # (M, 2) obstacle points
    owner: np.ndarray,  # (M,) vehicle index (>= 0) or -1 - pedestrian index
    num_vehicles: int,
    vehicle_corridor: float,
    pedestrian_corridor: float,
    half_length: float,
    pose: np.ndarray,  # (N, 3) every vehicle
) -> tuple[np.ndarray, np.ndarray]:
    """Per row: gap [m] to the nearest obstacle point within the corridor of its route window
    (inf if none) and the blocking vehicle (-1 for a pedestrian or none). When two driven
    vehicles block each other, the one further ahead goes first (in my frame the other is ``a``
    metres ahead, in its frame I am ``b`` ahead; if ``a > b`` I wait; ties: the lower index goes),
    but only while the other's body is beside it (gap <= 0): one that stands in front of it is
    never ignored, even if that leaves both waiting (a deadlock, resolved by respawning)."""
    n = rows.shape[0]
    M = pts.shape[0]
    pair = np.full((n, num_vehicles), BIG)
    ped_gap = np.full(n, BIG)
    cmax = max(vehicle_corridor, pedestrian_corridor)
    wx = np.empty(horizon)
    wy = np.empty(horizon)
    for i in range(n):
        r = rows[i]
        frac = progress[r] - math.floor(progress[r])
        lo_x, lo_y, hi_x, hi_y = BIG, BIG, -BIG, -BIG
        for k in range(horizon):
            j = _window_index(progress[r], size[r], k)
            wx[k] = route_xy[r, j, 0]
            wy[k] = route_xy[r, j, 1]
            lo_x = min(lo_x, wx[k])
            hi_x = max(hi_x, wx[k])
            lo_y = min(lo_y, wy[k])
            hi_y = max(hi_y, wy[k])
        lo_x -= cmax
        lo_y -= cmax
        hi_x += cmax
        hi_y += cmax
        for m in range(M):
            o = owner[m]
            if o == r:
                continue
            px = pts[m, 0]
            py = pts[m, 1]
            if px < lo_x or px > hi_x or py < lo_y or py > hi_y:
                continue
            c = vehicle_corridor if o >= 0 else pedestrian_corridor
            c2 = c * c
            for k in range(horizon):
                dx = wx[k] - px
                dy = wy[k] - py
                if dx * dx + dy * dy < c2:
                    g = k - frac - half_length
                    if o >= 0:
                        if g < pair[i, o]:
                            pair[i, o] = g
                    elif g < ped_gap[i]:
                        ped_gap[i] = g
                    break
    row_of = np.full(num_vehicles, -1)
    for i in range(n):
        row_of[rows[i]] = i
    gap = ped_gap.copy()
    blocker = np.full(n, -1)
    for i in range(n):
        me = rows[i]
        for j in range(num_vehicles):
            g = pair[i, j]
            if g >= BIG:
                continue
            r = row_of[j]
            if r >= 0 and pair[r, me] < BIG:
                dx = pose[j, 0] - pose[me, 0]
                dy = pose[j, 1] - pose[me, 1]
                other_ahead = dx * math.cos(pose[me, 2]) + dy * math.sin(pose[me, 2])
                me_ahead = -(dx * math.cos(pose[j, 2]) + dy * math.sin(pose[j, 2]))
                first = me_ahead > other_ahead or (me_ahead == other_ahead and me < j)
                if first and g <= 0.0:
                    continue  # mutual block, it is beside me and I am further ahead: I go first
            if g < gap[i]:
                gap[i] = g
                blocker[i] = j
    return gap, blocker


@njit(cache=True)
def zone_busy(
    zone_pts: np.ndarray,
    zone_dist: np.ndarray,
    zone_id: np.ndarray,
    num_zones: int,
    pose: np.ndarray,
    speed: np.ndarray,
    radius: float,
    near: float,
    horizon: float,
) -> np.ndarray:
    """``(Z, N)``: vehicle j holds yield zone z: it is within ``radius`` of a zone point that is
    within ``near`` metres of the merge, or further up but at a speed that reaches the merge
    within ``horizon`` seconds (a standing queue far up the ring does not stop the entry)."""
    busy = np.zeros((num_zones, pose.shape[0]), np.bool_)
    r2 = radius * radius
    for p in range(zone_pts.shape[0]):
        for j in range(pose.shape[0]):
            dx = zone_pts[p, 0] - pose[j, 0]
            dy = zone_pts[p, 1] - pose[j, 1]
            if dx * dx + dy * dy < r2 and (zone_dist[p] < near or zone_dist[p] < horizon * speed[j]):
                busy[zone_id[p], j] = True
    return busy


@njit(cache=True)
def drive(
    rows: np.ndarray,
    pose: np.ndarray,  # (N, 3)
    speed: np.ndarray,  # (N,)
    route_xy: np.ndarray,
    route_curv: np.ndarray,
    route_stop: np.ndarray,
    route_yield: np.ndarray,
    route_junction: np.ndarray,
    progress: np.ndarray,
    size: np.ndarray,
    gap_in: np.ndarray,  # (n,) from corridor_gaps
    blocker: np.ndarray,  # (n,)
    light_states: np.ndarray,  # (G,)
    busy: np.ndarray,  # (Z, N)
    params: np.ndarray,  # see lbw.sim.expert._params
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Controls ``(n, 3)`` = (steer, throttle, brake) for each driven row, what binds each
    row's speed (FREE, VEHICLE, PEDESTRIAN, LIGHT, YIELD, BOX, ROUTE_END) and the binding
    ``(n, 2)``: gap [m] to it (``BIG`` when free) and its speed [m/s]."""
    (
        horizon_f,
        speed_limit,
        max_lat,
        accel,
        comfort,
        headway,
        min_gap,
        stop_margin,
        yellow_decel,
        box_room,
        look_min,
        look_time,
        half,
        lr,
        wheelbase,
        max_steer,
        max_accel,
        max_brake,
        rolling,
    ) = params
    horizon = int(horizon_f)
    n = rows.shape[0]
    out = np.zeros((n, 3))
    why = np.zeros(n, np.int64)
    binding = np.zeros((n, 2))
    for i in range(n):
        r = rows[i]
        v = speed[r]
        frac = progress[r] - math.floor(progress[r])
        v_des = desired_speed(route_curv[r], progress[r], size[r], horizon, speed_limit, max_lat, comfort)
        gap = gap_in[i]
        obst_v = speed[blocker[i]] if blocker[i] >= 0 else 0.0
        reason = FREE if gap >= BIG else (VEHICLE if blocker[i] >= 0 else PEDESTRIAN)
        slow_leader = blocker[i] >= 0 and obst_v < 2.0
        in_junction = route_junction[r, _window_index(progress[r], size[r], 0)]
        seen_junction = False
        entry_d = BIG
        exit_d = BIG
        stop_found = False
        yield_found = False
        for k in range(horizon):
            j = _window_index(progress[r], size[r], k)
            d_line = k - frac - half - stop_margin
            # stop line: red, or yellow when there is room to stop
            g = route_stop[r, j]
            if g >= 0 and not stop_found and d_line > -0.5:
                st = light_states[g]
                if st == RED or (st == YELLOW and d_line > v * v / (2.0 * yellow_decel)):
                    stop_found = True
                    if max(d_line, 0.0) < gap:
                        gap = max(d_line, 0.0)
                        obst_v = 0.0
                        reason = LIGHT
            # roundabout entry: wait while the yield zone holds another vehicle
            z = route_yield[r, j]
            if z >= 0 and not yield_found and d_line > -0.5:
                yield_found = True
                occupied = False
                for q in range(busy.shape[1]):
                    if q != r and busy[z, q]:
                        occupied = True
                        break
                if occupied and max(d_line, 0.0) < gap:
                    gap = max(d_line, 0.0)
                    obst_v = 0.0
                    reason = YIELD
            # junction entry and exit along the window
            jn = route_junction[r, j]
            if jn and not seen_junction:
                seen_junction = True
                entry_d = d_line
            elif seen_junction and not jn and exit_d >= BIG:
                exit_d = k - frac
        # don't block the box: no entering while a slow leader leaves no room past the exit
        if seen_junction and not in_junction and slow_leader and entry_d > -0.5 and exit_d < BIG:
            if gap + half < exit_d + box_room and max(entry_d, 0.0) < gap:
                gap = max(entry_d, 0.0)
                obst_v = 0.0
                reason = BOX
        # the end of the route (the ego's goal)
        ge = size[r] - 1 - progress[r] - half + 2.0
        if ge < horizon and ge < gap:
            gap = max(ge, 0.0)
            obst_v = 0.0
            reason = ROUTE_END
        why[i] = reason
        binding[i, 0] = gap
        binding[i, 1] = obst_v
        a = idm_accel(v, v_des, gap, obst_v, accel, comfort, headway, min_gap, max_brake)
        # pure pursuit about the rear axle
        ld = look_min + look_time * v
        kk = min(int(math.floor(frac + ld)), horizon - 1)
        j = _window_index(progress[r], size[r], kk)
        c = math.cos(pose[r, 2])
        s = math.sin(pose[r, 2])
        dx = route_xy[r, j, 0] - pose[r, 0]
        dy = route_xy[r, j, 1] - pose[r, 1]
        tx = c * dx + s * dy + lr
        ty = -s * dx + c * dy
        delta = math.atan(2.0 * wheelbase * ty / max(tx * tx + ty * ty, 1.0))
        out[i, 0] = min(max(delta / max_steer, -1.0), 1.0)
        if a > 0:
            out[i, 1] = min(max((a + rolling) / max_accel, 0.0), 1.0)
        else:
            out[i, 2] = min(max(-a / max_brake, 0.0), 1.0)
            if v < 0.05:
                out[i, 2] = 1.0
    return out, why, binding


@njit(cache=True)
def queue_heads(leader: np.ndarray) -> np.ndarray:
    """Follow each vehicle's leader chain to its head (a loop stops where it closes)."""
    n = leader.shape[0]
    head = np.empty(n, np.int64)
    for i in range(n):
        h = i
        for _ in range(n):
            nxt = leader[h]
            if nxt < 0 or nxt == i:
                break
            h = nxt
        head[i] = h
    return head


@njit(cache=True)
def project_progress(
    xy: np.ndarray, route_xy: np.ndarray, progress: np.ndarray, size: np.ndarray, back: int, ahead: int
) -> np.ndarray:
    """Move each vehicle's route progress [points] to its projection on the nearest route segment
    within ``[progress - back, progress + ahead)`` (never more than ``back`` points backwards);
    returns the distance [m] to the route."""
    n = xy.shape[0]
    dist = np.empty(n)
    for i in range(n):
        base = int(math.floor(progress[i]))
        last = size[i] - 1
        best, best_p = BIG, progress[i]
        for k in range(base - back, base + ahead):
            a = min(max(k, 0), last)
            b = min(a + 1, last)
            ax, ay = route_xy[i, a, 0], route_xy[i, a, 1]
            abx, aby = route_xy[i, b, 0] - ax, route_xy[i, b, 1] - ay
            den = abx * abx + aby * aby
            t = 0.0
            if den > 1e-12:
                t = min(max(((xy[i, 0] - ax) * abx + (xy[i, 1] - ay) * aby) / den, 0.0), 1.0)
            d = math.hypot(xy[i, 0] - ax - t * abx, xy[i, 1] - ay - t * aby)
            if d < best:
                best = d
                best_p = a + (t if b > a else 0.0)
        progress[i] = max(best_p, progress[i] - back)
        dist[i] = best
    return dist


@njit(cache=True)
def light_demand(
    route_stop: np.ndarray, progress: np.ndarray, size: np.ndarray, reach: int, num_groups: int
) -> np.ndarray:
    """``(G,)``: some vehicle's route reaches the group's stop line within ``reach`` points."""
    demand = np.zeros(num_groups, np.bool_)
    for i in range(progress.shape[0]):
        base = int(math.floor(progress[i]))
        for k in range(reach):
            g = route_stop[i, min(base + k, size[i] - 1)]
            if g >= 0:
                demand[g] = True
                break
    return demand
