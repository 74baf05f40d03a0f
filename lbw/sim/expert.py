"""The expert autopilot (privileged): follows its route, keeps its distance, obeys lights, yields.

Vectorised over every vehicle it drives. Per vehicle:
- lateral: pure pursuit on the route at a speed-dependent look-ahead;
- desired speed: the speed limit, lowered ahead of curves so lateral acceleration stays under
  ``max_lat_accel``;
- longitudinal: the Intelligent Driver Model (IDM) towards the nearest of: a vehicle or
  pedestrian in the route corridor, a red (or stoppable yellow) stop line, a roundabout entry
  whose yield zone is busy, and a junction entry whose exit has no room ("don't block the box").
When two vehicles block each other (crossing paths), the one nearer the conflict goes first.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from lbw.sim.lights import LightState
from lbw.sim.routes_table import RouteTable
from lbw.sim.vehicles import VehicleParams


@dataclass(frozen=True)
class ExpertConfig:
    lookahead_min: float = 4.0  # [m] pure-pursuit look-ahead at rest
    lookahead_time: float = 0.7  # [s] added look-ahead per m/s
    max_lat_accel: float = 2.0  # [m/s^2] in curves
    horizon: int = 40  # [route points] look-ahead window (ROUTE_SPACING m each)
    accel: float = 2.0  # [m/s^2] IDM maximum acceleration
    comfort_decel: float = 3.0  # [m/s^2] IDM comfortable deceleration
    headway: float = 1.2  # [s] IDM time headway
    min_gap: float = 2.5  # [m] IDM standstill gap
    vehicle_corridor: float = 1.8  # [m] obstacle points closer than this to the route block it
    pedestrian_corridor: float = 2.6  # [m]
    stop_margin: float = 1.0  # [m] front bumper stops this far before a stop line
    yellow_decel: float = 4.0  # [m/s^2] stop for yellow only if this suffices
    yield_radius: float = 2.5  # [m] a vehicle this close to a yield zone point occupies it
    box_room: float = 7.0  # [m] room needed beyond a junction exit before entering


@dataclass
class ExpertInputs:
    """What the expert may look at (all privileged truth)."""

    pose: np.ndarray  # (N, 3) all vehicles
    speed: np.ndarray  # (N,) [m/s]
    ped_xy: np.ndarray  # (P, 2)
    light_states: np.ndarray  # (G,) LightState
    yield_zone_points: np.ndarray  # (Z_pts, 2)
    yield_zone_id: np.ndarray  # (Z_pts,) zone of each point
    num_zones: int


def _first_true(mask: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Index of the first True along the last axis and whether there is one."""
    any_ = mask.any(-1)
    return np.where(any_, mask.argmax(-1), mask.shape[-1]), any_


def expert_controls(
    rows: np.ndarray,
    inputs: ExpertInputs,
    routes: RouteTable,
    speed_limit: float,
    vp: VehicleParams,
    cfg: ExpertConfig,
) -> np.ndarray:
    """Controls ``(len(rows), 3)`` = (steer, throttle, brake) for the vehicles ``rows``."""
    pose = inputs.pose[rows]
    v = inputs.speed[rows]
    n = len(rows)
    H = cfg.horizon
    idx, frac = routes.window(rows, H)
    r2 = rows[:, None]
    dist_ahead = np.arange(H)[None, :] - frac[:, None]  # (n, H) [m] along the route
    wxy = routes.xy[r2, idx]  # (n, H, 2)
    at_end = routes.remaining()[rows]

    # -- desired speed: limit and curves --------------------------------------------------------
    kappa = np.maximum(routes.curvature[r2, idx], 1e-4)
    v_curve = np.sqrt(cfg.max_lat_accel / kappa)
    v_allow = np.sqrt(v_curve**2 + 2 * cfg.comfort_decel * np.maximum(dist_ahead, 0.0)).min(1)
    v_des = np.minimum(speed_limit, v_allow)

    # -- obstacles in the corridor -----------------------------------------------------------------
    half = vp.length / 2
    gap = np.full(n, np.inf)
    obst_speed = np.zeros(n)
    all_pose = inputs.pose
    fwd = np.stack([np.cos(all_pose[:, 2]), np.sin(all_pose[:, 2])], -1)
    spread = (vp.length / 2 - 0.3) * fwd
    veh_pts = np.concatenate([all_pose[:, :2] + spread, all_pose[:, :2], all_pose[:, :2] - spread])  # (3N, 2)
    nv = len(all_pose)
    owner = np.concatenate([np.arange(nv)] * 3)
    pts = np.concatenate([veh_pts, inputs.ped_xy])
    owner = np.concatenate([owner, -1 - np.arange(len(inputs.ped_xy))])  # peds: negative owners
    # coarse filter in each vehicle's frame
    c, s = np.cos(pose[:, 2])[:, None], np.sin(pose[:, 2])[:, None]
    dx = pts[None, :, 0] - pose[:, None, 0]
    dy = pts[None, :, 1] - pose[:, None, 1]
    lx = c * dx + s * dy
    ly = -s * dx + c * dy
    cand = (lx > -1.0) & (lx < H + 2.0) & (np.abs(ly) < 0.6 * H) & (owner[None, :] != rows[:, None])
    ii, oo = np.nonzero(cand)
    block_vehicle = np.full(n, -1)
    if ii.size:
        d = np.linalg.norm(wxy[ii] - pts[oo][:, None, :], axis=-1)  # (pairs, H)
        is_ped = owner[oo] < 0
        corridor = np.where(is_ped, cfg.pedestrian_corridor, cfg.vehicle_corridor)
        k, hit = _first_true(d < corridor[:, None])
        ii, oo, k, is_ped = ii[hit], oo[hit], k[hit], is_ped[hit]
        pair_gap = dist_ahead[ii, k] - half
        # mutual blocking between vehicles: the one nearer the conflict goes first
        veh = ~is_ped
        if veh.any():
            a_row, b_veh, g_ab = ii[veh], owner[oo[veh]], pair_gap[veh]
            me = rows[a_row]
            mutual_gap = np.full((nv, nv), np.inf)
            np.minimum.at(mutual_gap, (me, b_veh), g_ab)
            other = mutual_gap[b_veh, me]
            go_first = np.isfinite(other) & ((g_ab < other) | ((g_ab == other) & (me < b_veh)))
            keep = np.ones(len(ii), bool)
            keep[np.nonzero(veh)[0][go_first]] = False
            ii, oo, pair_gap, is_ped = ii[keep], oo[keep], pair_gap[keep], is_ped[keep]
        order = np.lexsort((pair_gap, ii))
        ii, oo, pair_gap, is_ped = ii[order], oo[order], pair_gap[order], is_ped[order]
        first = np.concatenate([[True], ii[1:] != ii[:-1]]) if ii.size else np.zeros(0, bool)
        gi = ii[first]
        gap[gi] = pair_gap[first]
        ob = owner[oo[first]]
        obst_speed[gi] = np.where(ob >= 0, inputs.speed[np.maximum(ob, 0)], 0.0)
        block_vehicle[gi] = np.where(ob >= 0, ob, -1)

    # -- stop lines ------------------------------------------------------------------------------
    stop_group = routes.stop_group[r2, idx]
    has_stop = stop_group >= 0
    if inputs.light_states.size and has_stop.any():
        state = np.where(has_stop, inputs.light_states[np.maximum(stop_group, 0)], LightState.GREEN)
        d_stop = dist_ahead - half - cfg.stop_margin
        can_stop = d_stop > v[:, None] ** 2 / (2 * cfg.yellow_decel)
        must = (state == LightState.RED) | ((state == LightState.YELLOW) & can_stop)
        must &= d_stop > -0.5  # already past the line: keep going
        k, hit = _first_true(must)
        gs = np.where(hit, d_stop[np.arange(n), np.minimum(k, H - 1)], np.inf)
        closer = gs < gap
        gap = np.where(closer, np.maximum(gs, 0.0), gap)
        obst_speed = np.where(closer, 0.0, obst_speed)

    # -- roundabout entries --------------------------------------------------------------------
    yz = routes.yield_zone[r2, idx]
    if inputs.num_zones and (yz >= 0).any():
        near = np.linalg.norm(inputs.yield_zone_points[:, None, :] - inputs.pose[None, :, :2], axis=-1) < cfg.yield_radius
        moving_or_any = near  # (Zp, N)
        busy = np.zeros((inputs.num_zones, nv), bool)
        np.logical_or.at(busy, inputs.yield_zone_id, moving_or_any)
        k, hit = _first_true(yz >= 0)
        kk = np.minimum(k, H - 1)
        zone = yz[np.arange(n), kk]
        d_y = dist_ahead[np.arange(n), kk] - half - cfg.stop_margin
        others = busy[np.maximum(zone, 0)].copy()
        others[np.arange(n), rows] = False
        wait = hit & others.any(1) & (d_y > -0.5)
        gy = np.where(wait, np.maximum(d_y, 0.0), np.inf)
        closer = gy < gap
        gap = np.where(closer, gy, gap)
        obst_speed = np.where(closer, 0.0, obst_speed)

    # -- don't block the box -----------------------------------------------------------------------
    jn = routes.junction[r2, idx]
    in_junction = jn[:, 0]
    k_in, has_j = _first_true(jn)
    after = jn & (np.arange(H)[None, :] >= k_in[:, None])
    exit_mask = (~jn) & (np.arange(H)[None, :] > k_in[:, None])
    k_out, has_out = _first_true(exit_mask)
    d_exit = np.where(has_out, dist_ahead[np.arange(n), np.minimum(k_out, H - 1)], np.inf)
    d_entry = dist_ahead[np.arange(n), np.minimum(k_in, H - 1)] - half - cfg.stop_margin
    slow_leader = (block_vehicle >= 0) & (obst_speed < 2.0)
    no_room = slow_leader & (gap + half < d_exit + cfg.box_room) & has_j & ~in_junction & (d_entry > -0.5)
    gb = np.where(no_room, np.maximum(d_entry, 0.0), np.inf)
    closer = gb < gap
    gap = np.where(closer, gb, gap)
    obst_speed = np.where(closer, 0.0, obst_speed)
    del after

    # -- route end (the ego's goal) ----------------------------------------------------------------
    ge = at_end - half + 2.0
    closer = ge < gap
    gap = np.where(closer, np.maximum(ge, 0.0), gap)
    obst_speed = np.where(closer, 0.0, obst_speed)

    # -- IDM ----------------------------------------------------------------------------------------
    v_des = np.maximum(v_des, 0.5)
    s_star = cfg.min_gap + v * cfg.headway + v * (v - obst_speed) / (2 * math.sqrt(cfg.accel * cfg.comfort_decel))
    s_star = np.maximum(s_star, cfg.min_gap)
    interaction = np.where(np.isfinite(gap), (s_star / np.maximum(gap, 0.05)) ** 2, 0.0)
    a = cfg.accel * (1 - (v / v_des) ** 4 - interaction)
    a = np.where(gap < 0.3, -vp.max_brake, a)

    # -- pure pursuit ------------------------------------------------------------------------------
    ld = cfg.lookahead_min + cfg.lookahead_time * v
    look = np.minimum(np.floor(frac + ld).astype(np.int64), H - 1)
    target = wxy[np.arange(n), look]
    tx = c[:, 0] * (target[:, 0] - pose[:, 0]) + s[:, 0] * (target[:, 1] - pose[:, 1])
    ty = -s[:, 0] * (target[:, 0] - pose[:, 0]) + c[:, 0] * (target[:, 1] - pose[:, 1])
    # pursuit about the rear axle
    tx_r = tx + vp.rear_to_center
    l2 = np.maximum(tx_r**2 + ty**2, 1.0)
    delta = np.arctan(2 * vp.wheelbase * ty / l2)
    steer = np.clip(delta / vp.max_steer, -1.0, 1.0)

    out = np.zeros((n, 3))
    out[:, 0] = steer
    out[:, 1] = np.where(a > 0, np.clip((a + vp.rolling_decel) / vp.max_accel, 0, 1), 0.0)
    out[:, 2] = np.where(a > 0, 0.0, np.clip(-a / vp.max_brake, 0, 1))
    out[:, 2] = np.where((v < 0.05) & (a <= 0), 1.0, out[:, 2])
    return out
