"""The waypoint network: soft-argmax, heat-map to metres, fusion shapes, checkpoints."""

from __future__ import annotations

import pytest
import torch

from lbw.bev.render import BevConfig
from lbw.geometry import pixel_to_local
from lbw.model.checkpoint import CheckpointError, load_checkpoint, save_checkpoint
from lbw.model.waypoint_net import (
    NUM_COMMANDS,
    Fusion,
    ModelConfig,
    WaypointNet,
    select_command,
    soft_argmax,
)


def test_soft_argmax_recovers_a_known_peak() -> None:
    h = torch.full((2, 3, 24, 24), -50.0)
    h[0, 0, 5, 17] = 50.0  # row 5, column 17
    h[1, 2, 20, 3] = 50.0
    out = soft_argmax(h)
    assert out.shape == (2, 3, 2)
    assert torch.allclose(out[0, 0], torch.tensor([17.0, 5.0]), atol=1e-4)
    assert torch.allclose(out[1, 2], torch.tensor([3.0, 20.0]), atol=1e-4)
    # two equal peaks: the expectation lies halfway
    h2 = torch.full((24, 24), -50.0)
    h2[4, 4] = h2[4, 10] = 50.0
    assert torch.allclose(soft_argmax(h2), torch.tensor([7.0, 4.0]), atol=1e-4)


def test_heatmap_cells_map_to_the_bev_frame() -> None:
    """A peak in heat-map cell (row r, column c) covers BEV cells [4r, 4r + 4) x [4c, 4c + 4): its
    waypoint is the centre of that block, by the BEV's own pixel map."""
    bev = BevConfig()
    model = WaypointNet(ModelConfig.for_bev(bev))
    r, c = 7, 15
    cell = torch.tensor([[float(c), float(r)]])
    metres = model._origin - model._cell_scale * cell.flip(-1)
    centre_px = torch.tensor([4 * c + 1.5, 4 * r + 1.5])  # pixel-index coordinates of the block centre
    want = pixel_to_local(centre_px.numpy(), bev.resolution, bev.viewer)
    assert torch.allclose(metres[0], torch.tensor(want, dtype=torch.float32), atol=1e-5)


@pytest.mark.parametrize("fusion", list(Fusion))
def test_fusion_variants_shapes(fusion: Fusion) -> None:
    cfg = ModelConfig(fusion=fusion)
    model = WaypointNet(cfg).eval()
    b = 3
    bev = torch.rand(b, 7, 96, 96)
    vis = torch.rand(b, 1, 96, 96)
    out = model(bev, vis, torch.tensor([0.0, 3.0, 8.0]))
    assert out.shape == (b, NUM_COMMANDS, cfg.waypoints, 2)
    assert select_command(out, torch.tensor([0, 3, 1])).shape == (b, cfg.waypoints, 2)
    assert cfg.in_channels == (8 if fusion == Fusion.EARLY else 7)
    assert hasattr(model, "visibility_backbone") == (fusion == Fusion.LATE)
    # visibility matters exactly when it is fused
    other = model(bev, 1.0 - vis, torch.tensor([0.0, 3.0, 8.0]))
    assert torch.allclose(out, other) == (fusion == Fusion.NONE)


def test_checkpoint_round_trip(tmp_path) -> None:
    torch.manual_seed(0)
    bev = BevConfig()
    model = WaypointNet(ModelConfig.for_bev(bev, fusion=Fusion.LATE)).eval()
    file = save_checkpoint(tmp_path / "m", model, bev, {"variant": "lbw-late"})
    loaded = load_checkpoint(tmp_path / "m")
    assert loaded.config == model.config and loaded.bev == bev
    assert loaded.extra == {"variant": "lbw-late"}
    x, v, s = torch.rand(2, 7, 96, 96), torch.rand(2, 1, 96, 96), torch.tensor([1.0, 5.0])
    with torch.no_grad():
        assert torch.equal(model(x, v, s), loaded.model(x, v, s))
    assert load_checkpoint(file).config == model.config


def test_checkpoint_errors_are_clear(tmp_path) -> None:
    with pytest.raises(CheckpointError, match="no model checkpoint"):
        load_checkpoint(tmp_path / "missing")
    (tmp_path / "junk.pt").write_bytes(b"not a checkpoint")
    with pytest.raises(CheckpointError, match="not a readable checkpoint"):
        load_checkpoint(tmp_path / "junk.pt")
    torch.save({"format": "lbw-model", "version": 99}, tmp_path / "future.pt")
    with pytest.raises(CheckpointError, match="version 99"):
        load_checkpoint(tmp_path / "future.pt")
    model = WaypointNet(ModelConfig())
    file = save_checkpoint(tmp_path / "ok", model, BevConfig())
    payload = torch.load(file, weights_only=True)
    payload["model_config"]["widths"] = (8, 8, 8, 8)
    torch.save(payload, tmp_path / "mismatch.pt")
    with pytest.raises(CheckpointError, match="weights do not fit"):
        load_checkpoint(tmp_path / "mismatch.pt")
