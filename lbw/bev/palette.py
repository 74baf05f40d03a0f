"""The BEV's colours: one palette for the figures (``lbw.figures_bev``) and the recordings
(``lbw.record.streams``), so a picture in the docs and a frame in the viewer look the same."""

from __future__ import annotations

import numpy as np

from lbw.bev.render import Channel

RGB = tuple[int, int, int]
BEV_COLORS: dict[Channel, RGB] = {
    Channel.ROAD: (95, 95, 100),
    Channel.MARKING: (235, 235, 235),
    Channel.VEHICLE: (70, 140, 235),
    Channel.PEDESTRIAN: (250, 150, 30),
    Channel.RED: (225, 45, 45),
    Channel.YELLOW: (240, 210, 40),
    Channel.GREEN: (60, 200, 70),
}
# later channels are drawn over earlier ones where they overlap
DRAW_ORDER = (Channel.ROAD, Channel.MARKING, Channel.RED, Channel.YELLOW, Channel.GREEN,
              Channel.VEHICLE, Channel.PEDESTRIAN)  # fmt: skip
EMPTY_COLOR: RGB = (25, 28, 32)
_LUT = np.array([EMPTY_COLOR] + [BEV_COLORS[Channel(c)] for c in range(len(Channel))], np.uint8)


def class_ids(planes: np.ndarray) -> np.ndarray:
    """``(H, W)`` uint8 class ids (channel + 1, 0 = empty) from planes ``(>= 7, H, W)``: the
    channel drawn last (``DRAW_ORDER``) wins where several are set."""
    ids = np.zeros(planes.shape[1:], np.uint8)
    for ch in DRAW_ORDER:
        ids[planes[ch] > 0] = int(ch) + 1
    return ids


def bev_rgb(planes: np.ndarray) -> np.ndarray:
    """``(H, W, 3)`` uint8 RGB picture of the BEV planes in the palette's colours."""
    return _LUT[class_ids(planes)]
