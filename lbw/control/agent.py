"""The learned agent: the ego's own perception -> BEV -> waypoint network -> PID controller.

At test time the ego sees only what its sensors perceive (docs/design.md section 3): it casts its LiDAR,
detects vehicles and pedestrians with noise, reads the lights it can see, and the BEV is drawn
from those detections in its own frame, exactly as the ego samples of a collection were. The
high-level command comes from the route planner. One network call serves every episode that
steps together (``act`` takes a batch of worlds).

The network always runs on chunks of exactly ``inference_batch`` rows (the last chunk padded):
CPU kernels pick their algorithm by batch size, so a sample's output moves by ~1e-6 m between
batch sizes, and in closed loop that grows into a different episode. With a fixed chunk size an
episode's result does not depend on which other episodes happened to step beside it.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import torch

from lbw.bev.render import NUM_CHANNELS, NUM_PLANES, BevRenderer
from lbw.control.pid import ControllerConfig, PidController
from lbw.control.policy import Control
from lbw.model.checkpoint import Checkpoint, load_checkpoint
from lbw.model.waypoint_net import select_command
from lbw.perception.ego import EgoPerception, perceive, scene
from lbw.sim.world import World

PERCEPTION_STREAM = 23  # an episode's perception noise: default_rng([policy seed, 23])


def perception_rng(seed: int) -> np.random.Generator:
    """The generator the learned agent's perception draws its noise from in an episode."""
    return np.random.default_rng([seed, PERCEPTION_STREAM])


def perceived_planes(
    world: World,
    rng: np.random.Generator,
    perception: EgoPerception,
    renderer: BevRenderer,
    out: np.ndarray | None = None,
) -> np.ndarray:
    """What the ego perceives of ``world`` this step (noise drawn from ``rng``), drawn as its
    ``(8, H, W)`` uint8 planes: the 7 BEV channels and the visibility plane, into ``out``."""
    seen = perceive(world, rng, perception)
    return renderer.render(world.pose[0], scene(seen, perception), out)


@dataclass
class AgentState:
    """Per-episode state, and what the agent last saw and decided (for recordings)."""

    controller: PidController
    rng: np.random.Generator
    planes: np.ndarray | None = None  # (8, H, W) uint8 last BEV + visibility
    waypoints: np.ndarray = field(default_factory=lambda: np.zeros((0, 2)))  # (K, 2) [m] last prediction
    command: int = 0


class LearnedAgent:
    def __init__(
        self,
        checkpoint: Checkpoint | Path | str,
        controller: ControllerConfig | None = None,
        perception: EgoPerception | None = None,
        device: str = "cpu",
        inference_batch: int = 8,
    ):
        ckpt = checkpoint if isinstance(checkpoint, Checkpoint) else load_checkpoint(checkpoint)
        self.name = str(ckpt.extra.get("variant", "learned"))
        self.device = torch.device(device)
        self.model = ckpt.model.to(self.device).eval()
        self.bev = ckpt.bev
        self.controller = controller or ControllerConfig()
        # as the training data was perceived (the checkpoint's record), unless told otherwise
        stored = ckpt.extra.get("perception")
        self.perception = perception or (EgoPerception.from_dict(stored) if stored else EgoPerception())
        self.inference_batch = inference_batch
        self._renderers: dict[str, BevRenderer] = {}

    def start(self, world: World, seed: int) -> AgentState:
        return AgentState(PidController(self.controller), perception_rng(seed))

    def _renderer(self, world: World) -> BevRenderer:
        name = world.town.name
        if name not in self._renderers:
            self._renderers[name] = BevRenderer(world.town, self.bev)
        return self._renderers[name]

    def observe(self, world: World, state: AgentState, out: np.ndarray) -> None:
        """Perceive and render the ego's planes into ``out`` (8, H, W)."""
        perceived_planes(world, state.rng, self.perception, self._renderer(world), out)

    @torch.inference_mode()
    def predict(self, planes: np.ndarray, speed: np.ndarray, command: np.ndarray) -> np.ndarray:
        """``planes`` (N, 8, H, W) uint8, ``speed`` (N,) [m/s], ``command`` (N,) -> the commanded
        waypoints (N, K, 2) [m], computed in chunks of ``inference_batch``."""
        n, chunk = len(planes), self.inference_batch
        padded = -(-n // chunk) * chunk
        x = np.zeros((padded, *planes.shape[1:]), np.uint8)
        x[:n] = planes
        v = np.zeros(padded, np.float32)
        v[:n] = speed
        c = np.zeros(padded, np.int64)
        c[:n] = command
        out = []
        xb = torch.empty((chunk, *planes.shape[1:]), device=self.device, memory_format=torch.channels_last)
        for i in range(0, padded, chunk):
            xb.copy_(torch.from_numpy(x[i : i + chunk]))  # uint8 -> float, channels last, in one pass
            vb = torch.from_numpy(v[i : i + chunk]).to(self.device)
            cb = torch.from_numpy(c[i : i + chunk]).to(self.device)
            wp = self.model(xb[:, :NUM_CHANNELS], xb[:, NUM_CHANNELS:], vb)
            out.append(select_command(wp, cb).cpu())
        return torch.cat(out)[:n].numpy()

    def act(self, worlds: Sequence[World], states: Sequence[AgentState]) -> list[Control]:
        n, size = len(worlds), self.bev.size
        planes = np.empty((n, NUM_PLANES, size, size), np.uint8)
        for k, (world, state) in enumerate(zip(worlds, states, strict=True)):
            self.observe(world, state, planes[k])
        speed = np.array([w.speed[0] for w in worlds], np.float32)
        command = np.array([w.ego_command() for w in worlds], np.int64)
        wp = self.predict(planes, speed, command)
        out: list[Control] = []
        for k, (world, state) in enumerate(zip(worlds, states, strict=True)):
            state.planes, state.waypoints, state.command = planes[k], wp[k], int(command[k])
            out.append(state.controller.control(wp[k], float(world.speed[0]), state.command))
        return out
