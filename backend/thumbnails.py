"""Episode thumbnails: the town map around the ego's driven path, read back from the episode's
``.rrd`` (the ego's pose stream), with the start and the end marked by the outcome's colour.

Made on first request and cached under ``runs/cache/thumbnails/`` by the recording's path, size
and modification time, so a re-recorded episode gets a new picture.
"""

from __future__ import annotations

import hashlib
from collections.abc import Callable
from pathlib import Path

import cv2
import numpy as np

SIZE = (240, 160)
"""Thumbnail width and height [px]."""
PX_PER_M = 2.0
"""Scale the town is drawn at before cropping [px / m]."""
MIN_SPAN_M = 60.0
"""Smallest crop around the path [m] (a car that barely moved still shows its street)."""
MARGIN_M = 15.0
"""Map shown beyond the path on each side [m]."""
PATH_BGR = (235, 120, 30)
START_BGR = (255, 255, 255)
OUTCOME_BGR = {"success": (80, 175, 60), "collision": (40, 40, 220), "timeout": (0, 170, 240)}
EGO_POSE = "/world/ego"
TRANSLATION = "Transform3D:translation"


def cache_path(runs_dir: Path, source: Path, kind: str = "thumbnails", prefix: str = "") -> Path:
    """``runs/cache/<kind>/<prefix><digest>.png``, named by ``source``'s path, size and
    modification time."""
    st = source.stat()
    digest = hashlib.sha1(f"{source.resolve()}|{st.st_size}|{st.st_mtime_ns}".encode()).hexdigest()[:20]
    return runs_dir / "cache" / kind / f"{prefix}{digest}.png"


def _cached(path: Path, make: Callable[[], bytes]) -> Path:
    """``path``, written from ``make()`` in one step when it is not there yet."""
    if not path.is_file():
        path.parent.mkdir(parents=True, exist_ok=True)
        tmp = path.with_suffix(".tmp")
        tmp.write_bytes(make())
        tmp.replace(path)
    return path


def _png(img: np.ndarray, what: str) -> bytes:
    ok, png = cv2.imencode(".png", img)
    if not ok:
        raise RuntimeError(f"PNG encoding of the {what} failed")
    return png.tobytes()


def driven_path(recording: Path) -> np.ndarray:
    """The ego's positions ``(T, 2)`` [m], frame by frame."""
    from lbw.record.verify import component_values

    by_frame = component_values(recording, EGO_POSE, TRANSLATION)
    return np.array([by_frame[f][:2] for f in sorted(by_frame)], dtype=np.float64).reshape(-1, 2)


def render(recording: Path, town_name: str, outcome: str) -> bytes:
    """The thumbnail PNG of one recorded episode."""
    from lbw.figures import draw_town
    from lbw.sim.town import load_town

    img, canvas = draw_town(load_town(town_name), px_per_m=PX_PER_M)
    xy = driven_path(recording)
    color = OUTCOME_BGR.get(outcome, (160, 160, 160))
    if len(xy):
        px = canvas.px(xy)
        cv2.polylines(img, [px], False, PATH_BGR, 3, cv2.LINE_AA, shift=2)
        cv2.circle(img, tuple(int(v) for v in px[0]), 4 * 5, START_BGR, -1, cv2.LINE_AA, shift=2)
        cv2.circle(img, tuple(int(v) for v in px[-1]), 4 * 6, color, -1, cv2.LINE_AA, shift=2)
        img = _crop(img, xy, canvas)
    return _png(cv2.resize(img, SIZE, interpolation=cv2.INTER_AREA), "thumbnail")


def _crop(img: np.ndarray, xy: np.ndarray, canvas) -> np.ndarray:  # canvas: lbw.figures.Canvas
    """The window of the thumbnail's aspect ratio around the path, inside the image."""
    lo, hi = xy.min(0) - MARGIN_M, xy.max(0) + MARGIN_M
    center = (lo + hi) / 2
    aspect = SIZE[0] / SIZE[1]
    h_m = max(MIN_SPAN_M, hi[1] - lo[1], (hi[0] - lo[0]) / aspect)
    w_m = h_m * aspect
    u0 = int((center[0] - w_m / 2 - canvas.x0) * canvas.px_per_m)
    v0 = int((canvas.y1 - center[1] - h_m / 2) * canvas.px_per_m)
    w, h = int(w_m * canvas.px_per_m), int(h_m * canvas.px_per_m)
    H, W = img.shape[:2]
    w, h = min(w, W), min(h, H)
    u0, v0 = min(max(0, u0), W - w), min(max(0, v0), H - h)
    return img[v0 : v0 + h, u0 : u0 + w]


def thumbnail(runs_dir: Path, recording: Path, town_name: str, outcome: str) -> Path:
    """The cached thumbnail file of ``recording`` (rendered when missing)."""
    return _cached(cache_path(runs_dir, recording), lambda: render(recording, town_name, outcome))


def dataset_figure(runs_dir: Path, folder: Path) -> Path:
    """The cached Fig. 2 of the dataset in ``folder`` (lbw.figures_bev.dataset_figure), made on
    first request; named by its data file's path, size and modification time. A
    ``ValueError`` (a drive without a watched car) or ``DatasetError`` says why there is none."""
    from lbw.data.store import DATA_FILE, read_dataset
    from lbw.figures_bev import dataset_figure as draw

    path = cache_path(runs_dir, folder / DATA_FILE, kind="figures", prefix="dataset-")
    return _cached(path, lambda: _png(draw(read_dataset(folder)), "dataset figure"))
