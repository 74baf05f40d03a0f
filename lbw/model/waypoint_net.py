"""The conditional waypoint network (LBC's bird's-eye-view policy, sized for a CPU).

BEV ``(B, 7, H, W)`` -> conv backbone (two strided convolutions, two strided residual blocks:
stride 16) -> speed tiled as one extra channel -> transposed convolutions up to a heat-map grid
(stride 4 of the BEV) -> four command heads of ``K`` heat maps each -> spatial soft-argmax ->
waypoints ``(B, 4, K, 2)`` in metres, viewer frame (x forward, y left). Only the commanded head
is used (:func:`select_command`). The widths were chosen by measurement on a 2-core CPU
(docs/policy.md): almost all compute sits at low resolution.

With ``speed_head`` the network also predicts the current speed from the BEV features alone
(before the speed is tiled in): CILRS's auxiliary task (Codevilla et al. 2019), which makes the
features carry the scene's cues for moving or standing so the waypoints need not read them off
the speed input (the inertia problem, docs/policy.md).

The visibility map joins in one of three ways (:class:`Fusion`): ``none`` ignores it, ``early``
stacks it onto the BEV as an eighth input channel, ``late`` runs it through its own (narrower)
backbone and concatenates those features with the BEV's before the heads.

A :class:`ModelConfig` describes the network completely; checkpoints carry it
(:mod:`lbw.model.checkpoint`), so a model is rebuilt from its file alone.
"""

from __future__ import annotations

import enum
from dataclasses import dataclass
from typing import Any

import torch
from torch import nn

from lbw.bev.render import NUM_CHANNELS, BevConfig

NUM_COMMANDS = 4  # follow lane, left, right, straight
SPEED_SCALE = 10.0  # [m/s] speeds enter the network divided by this


class Fusion(enum.StrEnum):
    NONE = "none"
    EARLY = "early"
    LATE = "late"


@dataclass(frozen=True)
class ModelConfig:
    fusion: Fusion = Fusion.NONE
    waypoints: int = 5  # K
    widths: tuple[int, int, int, int] = (16, 24, 48, 96)  # channels at strides 2, 4, 8, 16
    visibility_widths: tuple[int, int, int, int] = (8, 12, 24, 48)  # late fusion's own backbone
    speed_input: bool = False  # tile the current speed after the backbone, as LBC (docs/policy.md)
    speed_head: bool = False  # also predict the current speed from the BEV features (CILRS)
    bev_size: int = 96  # [cells] H = W of the input
    bev_resolution: float = 0.4  # [m / cell]
    bev_behind: float = 8.0  # [m] the viewer stands this far above the bottom row

    def __post_init__(self) -> None:
        object.__setattr__(self, "fusion", Fusion(self.fusion))
        object.__setattr__(self, "widths", tuple(self.widths))
        object.__setattr__(self, "visibility_widths", tuple(self.visibility_widths))
        if self.bev_size % 16:
            raise ValueError(f"bev_size must be a multiple of 16, got {self.bev_size}")

    @staticmethod
    def for_bev(bev: BevConfig, **kwargs: Any) -> ModelConfig:
        return ModelConfig(bev_size=bev.size, bev_resolution=bev.resolution, bev_behind=bev.behind, **kwargs)

    @property
    def in_channels(self) -> int:
        return NUM_CHANNELS + int(self.fusion == Fusion.EARLY)

    @property
    def heatmap_stride(self) -> int:
        return 4


def _conv(c_in: int, c_out: int, stride: int) -> nn.Sequential:
    return nn.Sequential(
        nn.Conv2d(c_in, c_out, 3, stride, 1, bias=False), nn.BatchNorm2d(c_out), nn.ReLU(inplace=True)
    )


class _Residual(nn.Module):
    """A ResNet basic block (two 3x3 convolutions, batch norm, projection shortcut)."""

    def __init__(self, c_in: int, c_out: int, stride: int):
        super().__init__()
        self.body = nn.Sequential(
            nn.Conv2d(c_in, c_out, 3, stride, 1, bias=False),
            nn.BatchNorm2d(c_out),
            nn.ReLU(inplace=True),
            nn.Conv2d(c_out, c_out, 3, 1, 1, bias=False),
            nn.BatchNorm2d(c_out),
        )
        self.skip = (
            nn.Identity()
            if stride == 1 and c_in == c_out
            else nn.Sequential(nn.Conv2d(c_in, c_out, 1, stride, bias=False), nn.BatchNorm2d(c_out))
        )

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return torch.relu(self.body(x) + self.skip(x))


def backbone(c_in: int, widths: tuple[int, ...]) -> nn.Sequential:
    """``(B, c_in, H, W)`` -> ``(B, widths[3], H/16, W/16)``."""
    a, b, c, d = widths
    return nn.Sequential(_conv(c_in, a, 2), _conv(a, b, 2), _Residual(b, c, 2), _Residual(c, d, 2))


def _up(c_in: int, c_out: int) -> nn.Sequential:
    return nn.Sequential(
        nn.ConvTranspose2d(c_in, c_out, 4, 2, 1, bias=False),
        nn.BatchNorm2d(c_out),
        nn.ReLU(inplace=True),
    )


def soft_argmax(heatmaps: torch.Tensor) -> torch.Tensor:
    """``(..., G, G)`` logits -> ``(..., 2)`` expected (column, row) over the softmax, in cell
    units with cell centres at 0, 1, ..., G - 1."""
    *lead, h, w = heatmaps.shape
    p = torch.softmax(heatmaps.reshape(*lead, h * w), -1).reshape(*lead, h, w)
    cols = torch.arange(w, dtype=p.dtype, device=p.device)
    rows = torch.arange(h, dtype=p.dtype, device=p.device)
    col = (p.sum(-2) * cols).sum(-1)
    row = (p.sum(-1) * rows).sum(-1)
    return torch.stack([col, row], -1)


class WaypointNet(nn.Module):
    _origin: torch.Tensor  # (2,) [m] viewer-frame position of heat-map cell (0, 0)
    _cell_scale: torch.Tensor  # () [m] per heat-map cell

    def __init__(self, config: ModelConfig):
        super().__init__()
        cfg = self.config = config
        a, b, c, d = cfg.widths
        self.bev_backbone = backbone(cfg.in_channels, cfg.widths)
        features = d
        if cfg.fusion == Fusion.LATE:
            self.visibility_backbone = backbone(1, cfg.visibility_widths)
            features += cfg.visibility_widths[3]
        self.decoder = nn.Sequential(
            _conv(features + int(cfg.speed_input), c, 1),  # + the tiled speed; stride 16
            _up(c, b),  # stride 8
            _up(b, a),  # stride 4: the heat-map grid
        )
        self.heads = nn.Conv2d(a, NUM_COMMANDS * cfg.waypoints, 1)
        if cfg.speed_head:
            self.speed_head = nn.Sequential(
                nn.AdaptiveAvgPool2d(1),
                nn.Flatten(),
                nn.Linear(features, c),
                nn.ReLU(inplace=True),
                nn.Linear(c, 1),
            )
        # heat-map cell (column, row) -> viewer-frame metres: cell i spans BEV cells [4i, 4i + 4)
        scale = cfg.heatmap_stride
        viewer_col, viewer_row = cfg.bev_size / 2.0, cfg.bev_size - cfg.bev_behind / cfg.bev_resolution
        self.register_buffer("_cell_scale", torch.tensor(scale * cfg.bev_resolution), persistent=False)
        self.register_buffer(
            "_origin",
            torch.tensor([viewer_row - 0.5 * scale, viewer_col - 0.5 * scale]) * cfg.bev_resolution,
            persistent=False,
        )

    def forward(self, bev: torch.Tensor, visibility: torch.Tensor, speed: torch.Tensor) -> torch.Tensor:
        """``bev`` (B, 7, H, W), ``visibility`` (B, 1, H, W), ``speed`` (B,) [m/s] -> waypoints
        (B, 4, K, 2) [m] for every command."""
        return self.decode(self.encode(bev, visibility), speed)

    def encode(self, bev: torch.Tensor, visibility: torch.Tensor) -> torch.Tensor:
        """The scene's features ``(B, F, H/16, W/16)`` (the BEV's, and the visibility map's with
        late fusion)."""
        cfg = self.config
        x = torch.cat([bev, visibility], 1) if cfg.fusion == Fusion.EARLY else bev
        f = self.bev_backbone(x)  # (B, widths[3], H/16, W/16)
        if cfg.fusion == Fusion.LATE:
            f = torch.cat([f, self.visibility_backbone(visibility)], 1)
        return f

    def predicted_speed(self, features: torch.Tensor) -> torch.Tensor:
        """``(B,)`` [m/s] the current speed as the speed head reads it off ``features``."""
        if not self.config.speed_head:
            raise ValueError("this network has no speed head (ModelConfig.speed_head)")
        return self.speed_head(features)[:, 0] * SPEED_SCALE

    def decode(self, f: torch.Tensor, speed: torch.Tensor) -> torch.Tensor:
        """Features ``(B, F, h, w)`` and ``speed`` (B,) [m/s] -> waypoints (B, 4, K, 2) [m]."""
        cfg = self.config
        if cfg.speed_input:
            s = (speed / SPEED_SCALE).to(f.dtype)[:, None, None, None].expand(-1, 1, *f.shape[2:])
            f = torch.cat([f, s], 1)
        h = self.heads(self.decoder(f))  # (B, 4K, G, G)
        g = h.shape[-1]
        cell = soft_argmax(h.reshape(len(h), NUM_COMMANDS, cfg.waypoints, g, g))  # (B, 4, K, 2) col, row
        # row grows backwards (x = -row), column grows to the right (y = -col)
        return self._origin - self._cell_scale * cell.flip(-1)


def select_command(waypoints: torch.Tensor, command: torch.Tensor) -> torch.Tensor:
    """``(B, 4, K, 2)`` all heads, ``(B,)`` commands -> ``(B, K, 2)`` the commanded head."""
    return waypoints[torch.arange(len(command), device=waypoints.device), command]


def parameter_count(model: nn.Module) -> int:
    return sum(p.numel() for p in model.parameters())
