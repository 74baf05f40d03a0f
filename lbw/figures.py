"""Pictures for people: top-down town maps with traffic and routes (``lbw figure town``).

Drawing lives here, apart from the simulator (the simulator never draws).
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import cv2
import numpy as np

from lbw.geometry import box_corners
from lbw.sim.town import Movement, Town

BGR = tuple[int, int, int]
COLORS: dict[str, BGR] = {
    "ground": (190, 205, 190),
    "building": (120, 110, 105),
    "sidewalk": (205, 205, 205),
    "road": (85, 85, 85),
    "marking": (240, 240, 240),
    "center": (60, 200, 235),
    "crosswalk": (235, 235, 235),
    "vehicle": (200, 120, 40),
    "ego": (40, 40, 230),
    "pedestrian": (30, 140, 250),
    "green": (60, 200, 60),
    "yellow": (40, 220, 240),
    "red": (40, 40, 220),
}
ROUTE_COLORS: list[BGR] = [(180, 60, 200), (40, 160, 240), (200, 180, 40), (90, 200, 120), (240, 120, 120)]


@dataclass(frozen=True)
class Canvas:
    """World -> pixel mapping for a top-down picture (north up)."""

    x0: float
    y1: float
    px_per_m: float
    width: int
    height: int

    @classmethod
    def for_town(cls, town: Town, px_per_m: float) -> Canvas:
        x0, y0, x1, y1 = town.bounds
        return cls(x0, y1, px_per_m, int((x1 - x0) * px_per_m), int((y1 - y0) * px_per_m))

    def px(self, xy: np.ndarray) -> np.ndarray:
        xy = np.asarray(xy, dtype=np.float64)
        out = np.empty(xy.shape)
        out[..., 0] = (xy[..., 0] - self.x0) * self.px_per_m
        out[..., 1] = (self.y1 - xy[..., 1]) * self.px_per_m
        return np.round(out * 4).astype(np.int32)  # 2 bits of sub-pixel precision (shift=2)


def draw_town(town: Town, px_per_m: float = 3.0) -> tuple[np.ndarray, Canvas]:
    """The static map: ground, buildings, sidewalks, roads, markings, crosswalks, stop lines."""
    cv = Canvas.for_town(town, px_per_m)
    img = np.full((cv.height, cv.width, 3), COLORS["ground"], np.uint8)
    aa = cv2.LINE_AA

    def fill(polys: list[np.ndarray], color: BGR) -> None:
        if polys:
            cv2.fillPoly(img, [cv.px(p) for p in polys], color, aa, shift=2)

    fill(town.sidewalks, COLORS["sidewalk"])
    fill(town.sidewalk_holes, COLORS["ground"])
    fill(town.drivable, COLORS["road"])
    fill(town.drivable_holes, COLORS["sidewalk"])
    fill(town.buildings, COLORS["building"])
    thick = max(1, int(round(0.15 * px_per_m)))
    for line, style in town.markings:
        p = cv.px(line)
        if style == "dashed":
            n = len(p)
            for k in range(0, n - 1, 12):
                cv2.polylines(img, [p[k : min(k + 6, n)]], False, COLORS["marking"], thick, aa, shift=2)
        else:
            color = COLORS["center"] if len(line) > 2 else COLORS["marking"]
            cv2.polylines(img, [p], False, color, thick, aa, shift=2)
    for c in town.crossings:
        a, b = c.points
        d = b - a
        n = np.array([-d[1], d[0]]) / max(np.linalg.norm(d), 1e-6)
        if c.marked:
            steps = np.linspace(0, 1, max(int(np.linalg.norm(d) / 1.0), 2))
            for t in steps[::2]:
                p0 = a + d * t - n * 1.4
                p1 = a + d * t + n * 1.4
                cv2.line(
                    img,
                    tuple(cv.px(p0)),
                    tuple(cv.px(p1)),
                    COLORS["crosswalk"],
                    max(1, int(0.5 * px_per_m)),
                    aa,
                    shift=2,
                )
    return img, cv


def draw_lights(img: np.ndarray, cv: Canvas, town: Town, states: np.ndarray) -> None:
    """Each approach: its stop line in its most permissive colour and one lamp per movement, placed
    left to right as a driver sees them (left turn, straight, right turn)."""
    names = ["green", "yellow", "red"]
    r = max(2, int(1.0 * cv.px_per_m))
    order = {Movement.LEFT: 0, Movement.STRAIGHT: 1, Movement.FOLLOW: 1, Movement.RIGHT: 2}
    for members in town.approach_signals():
        members.sort(key=lambda m: order[town.light_groups[m].movement])
        first = town.light_groups[members[0]]
        best = min(int(states[m]) for m in members)
        width = max(1, int(0.4 * cv.px_per_m))
        a, b = first.stop_line
        cv2.line(img, tuple(cv.px(a)), tuple(cv.px(b)), COLORS[names[best]], width, cv2.LINE_AA, shift=2)
        along = (a - b) / max(float(np.linalg.norm(a - b)), 1e-6)  # from the right kerb towards the centre
        for k, m in enumerate(reversed(members)):  # the right-turn lamp nearest the kerb
            at = first.position + along * (2.2 * k * r / cv.px_per_m)
            cv2.circle(img, tuple(cv.px(at)), r * 4, COLORS[names[int(states[m])]], -1, cv2.LINE_AA, shift=2)


def draw_agents(
    img: np.ndarray,
    cv: Canvas,
    poses: np.ndarray,
    length: float,
    width: float,
    ego: int | None = None,
    pedestrians: np.ndarray | None = None,
) -> None:
    corners = box_corners(poses, length, width)
    for i, c in enumerate(corners):
        color = COLORS["ego"] if i == ego else COLORS["vehicle"]
        cv2.fillPoly(img, [cv.px(c)], color, cv2.LINE_AA, shift=2)
        front = (c[0] + c[3]) / 2
        cv2.line(
            img, tuple(cv.px(poses[i, :2])), tuple(cv.px(front)), (255, 255, 255), 1, cv2.LINE_AA, shift=2
        )
    if pedestrians is not None:
        for p in pedestrians:
            cv2.circle(
                img,
                tuple(cv.px(p)),
                max(2, int(0.6 * cv.px_per_m)) * 4,
                COLORS["pedestrian"],
                -1,
                cv2.LINE_AA,
                shift=2,
            )


def draw_route(img: np.ndarray, cv: Canvas, points: np.ndarray, color: BGR) -> None:
    p = cv.px(points)
    cv2.polylines(img, [p], False, color, max(2, int(0.8 * cv.px_per_m)), cv2.LINE_AA, shift=2)
    cv2.circle(img, tuple(p[0]), int(2.5 * cv.px_per_m) * 4, color, -1, cv2.LINE_AA, shift=2)
    cv2.drawMarker(img, tuple(p[-1] // 4), color, cv2.MARKER_TILTED_CROSS, int(6 * cv.px_per_m), 3)


def save_png(img: np.ndarray, out: str | Path) -> Path:
    out = Path(out)
    out.parent.mkdir(parents=True, exist_ok=True)
    if not cv2.imwrite(str(out), img):
        raise OSError(f"could not write {out}")
    return out
