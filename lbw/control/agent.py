"""The learned agent: the ego's own perception -> BEV -> waypoint network -> PID controller.

At test time the ego sees only what its sensors perceive (docs/design.md section 3): it casts its LiDAR,
detects vehicles and pedestrians with noise, reads the lights it can see, and the BEV is drawn
from those detections in its own frame, exactly as the ego samples of a collection were. The
high-level command comes from the route planner. One network call serves every episode that
steps together (``act`` takes a batch of worlds).

The network runs on chunks of ``inference_batch`` rows, the last one padded: CPU kernels pick
their algorithm by batch size, so a sample's output can move by ~1e-6 m between batch sizes, and
in closed loop that grows into a different episode. The last chunk is padded only up to the
smallest batch size that this model, on this machine, is measured to compute bit for bit as a
full chunk does (:func:`batch_invariant_sizes`, probed once per agent and torch thread count),
else to a full chunk. So an episode's result never depends on which other episodes happened to
step beside it, and the last episodes of a benchmark, which step alone, do not pay for seven
rows of padding each.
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
        # channels last: the convolutions' fastest layout on the CPU, the same outputs (torch's
        # stubs lack the keyword Module.to takes)
        self.model.to(memory_format=torch.channels_last)  # type: ignore[call-overload]
        self.bev = ckpt.bev
        self.controller = controller or ControllerConfig()
        # as the training data was perceived (the checkpoint's record), unless told otherwise
        stored = ckpt.extra.get("perception")
        self.perception = perception or (EgoPerception.from_dict(stored) if stored else EgoPerception())
        self.inference_batch = inference_batch
        # per torch thread count: the batch sizes computed as a full chunk computes
        self._sizes: dict[int, tuple[int, ...]] = {}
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

    def _chunk_size(self, rows: int) -> int:
        """The batch a chunk of ``rows`` rows runs in (``rows`` <= ``inference_batch``)."""
        threads = torch.get_num_threads()  # the kernels, and so the sizes, depend on it
        if threads not in self._sizes:
            shape = (self.bev.size, self.bev.size)
            sizes = batch_invariant_sizes(self.model, self.inference_batch, shape, self.device)
            self._sizes[threads] = sizes
        return min((s for s in self._sizes[threads] if s >= rows), default=self.inference_batch)

    @torch.inference_mode()
    def predict(self, planes: np.ndarray, speed: np.ndarray, command: np.ndarray) -> np.ndarray:
        """``planes`` (N, 8, H, W) uint8, ``speed`` (N,) [m/s], ``command`` (N,) -> the commanded
        waypoints (N, K, 2) [m], computed in chunks of ``inference_batch`` (module docstring)."""
        n, chunk = len(planes), self.inference_batch
        out = []
        for i in range(0, n, chunk):
            rows = min(chunk, n - i)
            bev, vis, v, c = _network_inputs(self._chunk_size(rows), planes.shape[2:], self.device)
            # uint8 -> float, NCHW -> channels last, in one pass per input
            bev[:rows].copy_(torch.from_numpy(planes[i : i + rows, :NUM_CHANNELS]))
            vis[:rows].copy_(torch.from_numpy(planes[i : i + rows, NUM_CHANNELS:]))
            v[:rows].copy_(torch.from_numpy(np.asarray(speed[i : i + rows], np.float32)))
            c[:rows].copy_(torch.from_numpy(np.asarray(command[i : i + rows], np.int64)))
            wp = self.model(bev, vis, v)
            out.append(select_command(wp, c)[:rows].cpu())
        return torch.cat(out).numpy()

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


def _network_inputs(
    size: int, hw: tuple[int, ...], device: torch.device
) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor, torch.Tensor]:
    """Zeroed inputs of a ``size``-row chunk: BEV (channels last), visibility, speed, command."""
    cl = torch.channels_last
    bev = torch.empty((size, NUM_CHANNELS, *hw), device=device, memory_format=cl).zero_()
    vis = torch.empty((size, NUM_PLANES - NUM_CHANNELS, *hw), device=device, memory_format=cl).zero_()
    return bev, vis, torch.zeros(size, device=device), torch.zeros(size, dtype=torch.int64, device=device)


@torch.inference_mode()
def batch_invariant_sizes(
    model: torch.nn.Module, chunk: int, hw: tuple[int, int], device: torch.device | str = "cpu"
) -> tuple[int, ...]:
    """The batch sizes below ``chunk`` in which ``model`` computes every row bit for bit as in a
    batch of ``chunk`` rows, under the current torch threads. Measured on a seeded random probe
    (planes uniform in [0, 1), speeds 0-10 m/s), comparing the output of *every layer*, not only
    the waypoints: a kernel's algorithm depends on the shapes, not the values, and a different
    algorithm shows in its raw outputs, while a soft-argmax can round a difference away."""
    g = torch.Generator().manual_seed(0)
    probe = torch.rand((chunk, NUM_PLANES, *hw), generator=g)
    speed = torch.rand(chunk, generator=g) * 10.0
    device = torch.device(device)
    layers = [m for m in model.modules() if not list(m.children())]

    def run(size: int) -> list[torch.Tensor]:
        seen: list[torch.Tensor] = []
        hooks = [m.register_forward_hook(lambda _m, _i, out: seen.append(out.cpu())) for m in layers]
        try:
            bev, vis, v, _ = _network_inputs(size, hw, device)
            bev.copy_(probe[:size, :NUM_CHANNELS])
            vis.copy_(probe[:size, NUM_CHANNELS:])
            v.copy_(speed[:size])
            seen.append(model(bev, vis, v).cpu())
        finally:
            for h in hooks:
                h.remove()
        return seen

    full = run(chunk)
    return tuple(
        s for s in range(1, chunk) if all(torch.equal(a, b[:s]) for a, b in zip(run(s), full, strict=True))
    )
