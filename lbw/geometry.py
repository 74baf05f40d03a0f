"""All SE(2) math of LbW Lab: poses, frame transforms, yaw wrapping, boxes.

Conventions (docs/design.md section 2): world metres, x east, y north, yaw in radians counter-clockwise
from +x. An agent frame has its origin at the agent's box centre, x forward, y left. A pose is an
array ``(..., 3)`` of ``(x [m], y [m], yaw [rad])``. Every function is pure and vectorised over
leading dimensions.
"""

from __future__ import annotations

import numpy as np

Array = np.ndarray


def wrap_angle(angle: Array | float) -> Array:
    """Wrap angles [rad] into [-pi, pi)."""
    wrapped = (np.asarray(angle) + np.pi) % (2.0 * np.pi) - np.pi
    return np.where(wrapped >= np.pi, -np.pi, wrapped)  # (a + pi) % 2pi can round up to 2pi


def rotation_matrix(yaw: Array | float) -> Array:
    """Rotation matrices ``(..., 2, 2)`` for yaws ``(...)`` [rad]."""
    c, s = np.cos(yaw), np.sin(yaw)
    return np.stack([np.stack([c, -s], -1), np.stack([s, c], -1)], -2)


def unit_vector(yaw: Array | float) -> Array:
    """Heading unit vectors ``(..., 2)``."""
    yaw = np.asarray(yaw, dtype=np.float64)
    return np.stack([np.cos(yaw), np.sin(yaw)], -1)


def world_to_local(points: Array, pose: Array) -> Array:
    """Express world points ``(..., P, 2)`` in the frame of ``pose`` ``(..., 3)``."""
    pose = np.asarray(pose, dtype=np.float64)
    d = np.asarray(points, dtype=np.float64) - pose[..., None, :2]
    c, s = np.cos(pose[..., 2])[..., None], np.sin(pose[..., 2])[..., None]
    return np.stack([c * d[..., 0] + s * d[..., 1], -s * d[..., 0] + c * d[..., 1]], -1)


def local_to_world(points: Array, pose: Array) -> Array:
    """Inverse of :func:`world_to_local`: frame points ``(..., P, 2)`` to world."""
    pose = np.asarray(pose, dtype=np.float64)
    p = np.asarray(points, dtype=np.float64)
    c, s = np.cos(pose[..., 2])[..., None], np.sin(pose[..., 2])[..., None]
    x = c * p[..., 0] - s * p[..., 1] + pose[..., None, 0]
    y = s * p[..., 0] + c * p[..., 1] + pose[..., None, 1]
    return np.stack([x, y], -1)


def compose(a: Array, b: Array) -> Array:
    """Pose ``b`` given in frame ``a``, expressed in the world: ``a (+) b``."""
    a, b = np.asarray(a, dtype=np.float64), np.asarray(b, dtype=np.float64)
    xy = local_to_world(b[..., None, :2], a)[..., 0, :]
    return np.concatenate([xy, wrap_angle(a[..., 2] + b[..., 2])[..., None]], -1)


def relative_pose(frame: Array, pose: Array) -> Array:
    """World ``pose`` as seen from world pose ``frame``: ``frame^-1 (+) pose``."""
    frame, pose = np.asarray(frame, dtype=np.float64), np.asarray(pose, dtype=np.float64)
    xy = world_to_local(pose[..., None, :2], frame)[..., 0, :]
    return np.concatenate([xy, wrap_angle(pose[..., 2] - frame[..., 2])[..., None]], -1)


def box_corners(pose: Array, length: Array | float, width: Array | float) -> Array:
    """Corners ``(..., 4, 2)`` of boxes centred on ``pose``: front-left, rear-left, rear-right,
    front-right (counter-clockwise)."""
    pose = np.asarray(pose, dtype=np.float64)
    hl = np.asarray(length, dtype=np.float64)[..., None] / 2.0
    hw = np.asarray(width, dtype=np.float64)[..., None] / 2.0
    sign_x = np.array([1.0, -1.0, -1.0, 1.0])
    sign_y = np.array([1.0, 1.0, -1.0, -1.0])
    local = np.stack(np.broadcast_arrays(sign_x * hl, sign_y * hw), -1)
    return local_to_world(local, pose)


def polyline_lengths(points: Array) -> Array:
    """Cumulative arc length ``(P,)`` [m] along a polyline ``(P, 2)``, starting at 0."""
    seg = np.linalg.norm(np.diff(points, axis=0), axis=1)
    return np.concatenate([[0.0], np.cumsum(seg)])


def resample_polyline(points: Array, spacing: float) -> Array:
    """Resample a polyline ``(P, 2)`` at (near) uniform ``spacing`` [m], keeping both ends."""
    s = polyline_lengths(points)
    n = max(int(np.ceil(s[-1] / spacing)), 1)
    t = np.linspace(0.0, s[-1], n + 1)
    return np.stack([np.interp(t, s, points[:, 0]), np.interp(t, s, points[:, 1])], -1)


def polyline_headings(points: Array) -> Array:
    """Heading [rad] at each vertex of a polyline ``(P, 2)`` (central differences)."""
    d = np.gradient(points, axis=0)
    return np.arctan2(d[:, 1], d[:, 0])


def offset_polyline(points: Array, offset: float) -> Array:
    """Shift a polyline sideways by ``offset`` [m] (positive = to its left)."""
    yaw = polyline_headings(points)
    normal = np.stack([-np.sin(yaw), np.cos(yaw)], -1)
    return points + offset * normal


def segments_intersect(p1: Array, p2: Array, q1: Array, q2: Array) -> Array:
    """Whether segments ``p1-p2`` and ``q1-q2`` (each ``(..., 2)``) properly intersect."""

    def cross(o: Array, a: Array, b: Array) -> Array:
        return (a[..., 0] - o[..., 0]) * (b[..., 1] - o[..., 1]) - (a[..., 1] - o[..., 1]) * (
            b[..., 0] - o[..., 0]
        )

    d1, d2 = cross(q1, q2, p1), cross(q1, q2, p2)
    d3, d4 = cross(p1, p2, q1), cross(p1, p2, q2)
    return (d1 * d2 < 0) & (d3 * d4 < 0)


# -- BEV pixel grids -----------------------------------------------------------------------------
# A BEV grid is H x W cells of ``resolution`` [m / cell]; the viewer stands at ``viewer`` =
# (column, row) in *corner* coordinates (cell (r, c) spans [c, c + 1) x [r, r + 1)), looking up:
# forward = up (decreasing row), left = left (decreasing column). Pixel coordinates returned here
# are OpenCV's: the centre of cell (r, c) is at (c, r).


def local_to_pixel(points: Array, resolution: float, viewer: tuple[float, float]) -> Array:
    """Agent-frame points ``(..., 2)`` [m] to pixel coordinates ``(..., 2)`` (column, row)."""
    p = np.asarray(points, dtype=np.float64)
    col = viewer[0] - p[..., 1] / resolution - 0.5
    row = viewer[1] - p[..., 0] / resolution - 0.5
    return np.stack([col, row], -1)


def pixel_to_local(pixels: Array, resolution: float, viewer: tuple[float, float]) -> Array:
    """Inverse of :func:`local_to_pixel`."""
    q = np.asarray(pixels, dtype=np.float64)
    x = (viewer[1] - q[..., 1] - 0.5) * resolution
    y = (viewer[0] - q[..., 0] - 0.5) * resolution
    return np.stack([x, y], -1)


def world_to_pixel(points: Array, pose: Array, resolution: float, viewer: tuple[float, float]) -> Array:
    """World points ``(..., P, 2)`` to the pixel grid of an agent at ``pose`` ``(..., 3)``."""
    return local_to_pixel(world_to_local(points, pose), resolution, viewer)


def pixel_to_world(pixels: Array, pose: Array, resolution: float, viewer: tuple[float, float]) -> Array:
    return local_to_world(pixel_to_local(pixels, resolution, viewer), pose)


def world_to_pixel_affine(pose: Array, resolution: float, viewer: tuple[float, float]) -> Array:
    """``(2, 3)`` matrix ``A`` with ``pixel = A[:, :2] @ xy + A[:, 2]``: :func:`world_to_pixel`
    for one pose as a single affine map (the hot path of the rasteriser)."""
    px, py, yaw = float(pose[0]), float(pose[1]), float(pose[2])
    c, s, k = np.cos(yaw), np.sin(yaw), 1.0 / resolution
    return np.array(
        [
            [s * k, -c * k, viewer[0] - 0.5 - (s * px - c * py) * k],
            [-c * k, -s * k, viewer[1] - 0.5 + (c * px + s * py) * k],
        ]
    )


def pixel_to_raster_affine(
    pose: Array,
    resolution: float,
    viewer: tuple[float, float],
    raster_origin: Array,
    raster_resolution: float,
) -> Array:
    """``(2, 3)`` affine map from BEV pixel coordinates to the pixel coordinates of a world
    raster whose cell (r, c) spans ``x in origin_x + [c, c + 1) * res``, ``y in origin_y + [r, r + 1)
    * res`` (rows grow with y). Feed it to ``cv2.warpAffine(..., flags=WARP_INVERSE_MAP)``."""
    # pixel (u, v) -> agent frame -> world, written out (this runs once per rendered BEV)
    px, py, yaw = float(pose[0]), float(pose[1]), float(pose[2])
    c, s = np.cos(yaw), np.sin(yaw)
    k = resolution / raster_resolution
    u0, v0 = viewer[0] - 0.5, viewer[1] - 0.5  # pixel of the viewer, centre coordinates
    # local x = (v0 - v) * res, y = (u0 - u) * res; world = p + R(yaw) (x, y)
    ox = (px - float(raster_origin[0])) / raster_resolution - 0.5
    oy = (py - float(raster_origin[1])) / raster_resolution - 0.5
    return np.array(
        [
            [s * k, -c * k, ox + (c * v0 - s * u0) * k],
            [-c * k, -s * k, oy + (s * v0 + c * u0) * k],
        ]
    )
