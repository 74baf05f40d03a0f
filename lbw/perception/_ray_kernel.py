"""The LiDAR's compiled ray caster (:mod:`lbw.perception.lidar`): one pass over the convex
outlines and circles in range, each tested only against the rays its bounding circle subtends.

The hit tests are Chipmunk's own (``cpPolyShapeSegmentQuery``, ``CircleSegmentQuery``), which
``pymunk.Space.segment_query_first`` runs, so the ranges agree with pymunk's to rounding: a ray
hits a convex outline or a circle where it enters it, and every ray hits a shape the origin lies
in (or on) at range 0, as ``cpShapeSegmentQuery`` decides by a point query first. Equal ranges
(two touching buildings) may name the other of the shapes than pymunk's tree walk does.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

TINY = 2.2250738585072014e-308  # DBL_MIN: Chipmunk's guard against dividing by zero


@njit(cache=True)
def _rays_facing(cx, cy, r, ax, ay, angle0, step, n_rays, max_range, out):  # pragma: no cover
    """The rays (indices into ``out``) that may hit a shape inside the circle (cx, cy, r); their
    count. Every ray when the origin lies inside it, none when it is out of range."""
    dx, dy = cx - ax, cy - ay
    d = math.hypot(dx, dy)
    if d - r > max_range:
        return 0
    if d <= r * 1.000001 + 1e-9:
        for k in range(n_rays):
            out[k] = k
        return n_rays
    half = math.asin(min(1.0, r / d))
    rel = (math.atan2(dy, dx) - angle0) / step
    lo = int(math.floor(rel - half / step)) - 1
    hi = int(math.ceil(rel + half / step)) + 1
    count = min(hi - lo + 1, n_rays)
    for j in range(count):
        out[j] = (lo + j) % n_rays
    return count


@njit(cache=True)
def _outline_rays(verts, count, ax, ay, angle0, step, n_rays, out):  # pragma: no cover
    """The rays (indices into ``out``) between the outline's extreme vertices as seen from the
    origin (outside the convex outline, so the span is under half a turn); their count."""
    cx, cy = 0.0, 0.0
    for i in range(count):
        cx += verts[i, 0]
        cy += verts[i, 1]
    centre = math.atan2(cy / count - ay, cx / count - ax)
    lo, hi = 0.0, 0.0
    for i in range(count):
        rel = math.atan2(verts[i, 1] - ay, verts[i, 0] - ax) - centre
        rel = (rel + math.pi) % (2.0 * math.pi) - math.pi
        lo, hi = min(lo, rel), max(hi, rel)
    first = int(math.floor((centre + lo - angle0) / step)) - 1
    last = int(math.ceil((centre + hi - angle0) / step)) + 1
    n = min(last - first + 1, n_rays)
    for j in range(n):
        out[j] = (first + j) % n_rays
    return n


@njit(cache=True)
def outline_normals(verts, counts):  # pragma: no cover
    """``(M, V, 2)`` each outline's plane normals as Chipmunk makes them: plane i belongs to the
    edge (i - 1) -> i and points out of a counter-clockwise outline."""
    normals = np.zeros(verts.shape)
    for m in range(verts.shape[0]):
        count = counts[m]
        for i in range(count):
            prev = i - 1 if i > 0 else count - 1  # the rows past ``count`` are padding
            ex, ey = verts[m, i, 0] - verts[m, prev, 0], verts[m, i, 1] - verts[m, prev, 1]
            inv = 1.0 / (math.sqrt(ex * ex + ey * ey) + TINY)
            normals[m, i, 0], normals[m, i, 1] = ey * inv, -ex * inv
    return normals


@njit(cache=True)
def _poly_alpha(ax, ay, bx, by, verts, normals, count):  # pragma: no cover
    """Chipmunk's segment query of a convex outline (counter-clockwise, radius 0): the fraction
    of a-b where it enters, 2.0 when it does not."""
    alpha = 2.0
    for i in range(count):
        prev = i - 1 if i > 0 else count - 1
        px, py = verts[prev, 0], verts[prev, 1]  # plane i: the edge prev -> i, v0 = vertex i
        vx, vy = verts[i, 0], verts[i, 1]
        nx, ny = normals[i, 0], normals[i, 1]
        an = ax * nx + ay * ny
        d = an - (vx * nx + vy * ny)
        if d < 0.0:
            continue
        bn = bx * nx + by * ny
        t = d / max(an - bn, TINY)
        if t < 0.0 or 1.0 < t:
            continue
        hx = ax * (1.0 - t) + bx * t
        hy = ay * (1.0 - t) + by * t
        dt = nx * hy - ny * hx
        if (nx * py - ny * px) <= dt <= (nx * vy - ny * vx):
            alpha = t
    return alpha


@njit(cache=True)
def _inside_poly(ax, ay, verts, normals, count):  # pragma: no cover
    """Whether the point lies in (or on) the convex outline: Chipmunk's point query distance <= 0."""
    for i in range(count):
        if normals[i, 0] * (ax - verts[i, 0]) + normals[i, 1] * (ay - verts[i, 1]) > 0.0:
            return False
    return True


@njit(cache=True)
def _hit_all(alpha, kind, index, what, which):  # pragma: no cover
    for k in range(alpha.shape[0]):
        if 0.0 < alpha[k]:
            alpha[k] = 0.0
            kind[k] = what
            index[k] = which


@njit(cache=True)
def _circle_alpha(ax, ay, bx, by, cx, cy, r):  # pragma: no cover
    dax, day = ax - cx, ay - cy
    dbx, dby = bx - cx, by - cy
    aa = dax * dax + day * day
    ab = dax * dbx + day * dby
    qa = aa - 2.0 * ab + (dbx * dbx + dby * dby)
    qb = ab - aa
    det = qb * qb - qa * (aa - r * r)
    if det >= 0.0:
        t = (-qb - math.sqrt(det)) / qa
        if 0.0 <= t <= 1.0:
            return t
    return 2.0


@njit(cache=True)
def cast_outlines(
    origin,
    ends,
    angle0,
    step,
    max_range,
    verts,
    normals,
    counts,
    bounds,
    kinds,
    indices,
    alpha,
    kind,
    index,
    rays,
):  # pragma: no cover
    """Cast the rays origin -> ``ends`` (R, 2), ray k at yaw ``angle0 + k * step``, against the
    convex outlines ``verts`` (M, V, 2; ``counts`` vertices each, counter-clockwise; ``bounds``
    (M, 3) a circle around each), keeping in ``alpha`` (R,) the nearest hit's fraction of the ray
    and in ``kind`` / ``index`` what it hit (``kinds`` / ``indices`` of the outline); ``rays``
    (R,) is scratch."""
    n_rays = ends.shape[0]
    ax, ay = origin[0], origin[1]
    for m in range(verts.shape[0]):
        gap = math.hypot(bounds[m, 0] - ax, bounds[m, 1] - ay)
        if gap - bounds[m, 2] > max_range:
            continue
        if gap <= bounds[m, 2] and _inside_poly(ax, ay, verts[m], normals[m], counts[m]):
            _hit_all(alpha, kind, index, kinds[m], indices[m])
            continue
        for j in range(_outline_rays(verts[m], counts[m], ax, ay, angle0, step, n_rays, rays)):
            k = rays[j]
            t = _poly_alpha(ax, ay, ends[k, 0], ends[k, 1], verts[m], normals[m], counts[m])
            if t < alpha[k]:
                alpha[k] = t
                kind[k] = kinds[m]
                index[k] = indices[m]


@njit(cache=True)
def cast_circles(
    origin, ends, angle0, step, max_range, circles, kinds, indices, alpha, kind, index, rays
):  # pragma: no cover
    """As :func:`cast_outlines` for circles (C, 3: x, y, radius)."""
    n_rays = ends.shape[0]
    ax, ay = origin[0], origin[1]
    for m in range(circles.shape[0]):
        cx, cy, r = circles[m, 0], circles[m, 1], circles[m, 2]
        if math.hypot(ax - cx, ay - cy) - r <= 0.0:
            _hit_all(alpha, kind, index, kinds[m], indices[m])
            continue
        for j in range(_rays_facing(cx, cy, r, ax, ay, angle0, step, n_rays, max_range, rays)):
            k = rays[j]
            t = _circle_alpha(ax, ay, ends[k, 0], ends[k, 1], cx, cy, r)
            if t < alpha[k]:
                alpha[k] = t
                kind[k] = kinds[m]
                index[k] = indices[m]


@njit(cache=True)
def cast_scene(
    origin,
    angles,
    max_range,
    verts,
    normals,
    counts,
    bounds,
    static_index,
    poles,
    pole_index,
    pose,
    skip,
    length,
    width,
    ped_xy,
    ped_radius,
):  # pragma: no cover
    """One scan of a world's shapes along the world yaws ``angles`` (R,), evenly spaced: the
    static outlines and poles, every vehicle's box but ``skip``'s (``pose`` (N, 3), boxes of
    ``length`` x ``width`` as pymunk's ``create_box``) and the pedestrians (circles of
    ``ped_radius``). Returns (alpha, kind, index) per ray, kinds as
    :class:`lbw.perception.lidar.HitKind` (1 static, 2 vehicle, 3 pedestrian; 0 nothing)."""
    n_rays = angles.shape[0]
    step = 2.0 * math.pi / n_rays
    ends = np.empty((n_rays, 2))
    for k in range(n_rays):
        ends[k, 0] = origin[0] + max_range * math.cos(angles[k])
        ends[k, 1] = origin[1] + max_range * math.sin(angles[k])
    alpha = np.ones(n_rays)
    kind = np.zeros(n_rays, np.int64)
    index = np.full(n_rays, -1, np.int64)
    rays = np.empty(n_rays, np.int64)
    args = (origin, ends, angles[0], step, max_range)
    static_kind = np.ones(verts.shape[0], np.int64)
    cast_outlines(*args, verts, normals, counts, bounds, static_kind, static_index, alpha, kind, index, rays)
    n = pose.shape[0]
    boxes = np.empty((max(n - 1, 0), 4, 2))
    box_bounds = np.empty((max(n - 1, 0), 3))
    box_index = np.empty(max(n - 1, 0), np.int64)
    hl, hw = length / 2.0, width / 2.0
    lx = (hl, hl, -hl, -hl)  # counter-clockwise
    ly = (-hw, hw, hw, -hw)
    m = 0
    for j in range(n):
        if j == skip:
            continue
        c, s = math.cos(pose[j, 2]), math.sin(pose[j, 2])
        for i in range(4):
            boxes[m, i, 0] = c * lx[i] - s * ly[i] + pose[j, 0]
            boxes[m, i, 1] = s * lx[i] + c * ly[i] + pose[j, 1]
        box_bounds[m, 0], box_bounds[m, 1], box_bounds[m, 2] = pose[j, 0], pose[j, 1], math.hypot(hl, hw)
        box_index[m] = j
        m += 1
    boxes, box_bounds, box_index = boxes[:m], box_bounds[:m], box_index[:m]
    box_count = np.full(m, 4, np.int64)
    box_kind = np.full(m, 2, np.int64)
    box_normals = outline_normals(boxes, box_count)
    cast_outlines(
        *args, boxes, box_normals, box_count, box_bounds, box_kind, box_index, alpha, kind, index, rays
    )
    pole_kind = np.ones(poles.shape[0], np.int64)
    cast_circles(*args, poles, pole_kind, pole_index, alpha, kind, index, rays)
    peds = np.empty((ped_xy.shape[0], 3))
    for i in range(ped_xy.shape[0]):
        peds[i, 0], peds[i, 1], peds[i, 2] = ped_xy[i, 0], ped_xy[i, 1], ped_radius
    ped_kind = np.full(ped_xy.shape[0], 3, np.int64)
    ped_index = np.arange(ped_xy.shape[0])
    cast_circles(*args, peds, ped_kind, ped_index, alpha, kind, index, rays)
    return alpha, kind, index
