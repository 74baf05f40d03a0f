"""Recording closed-loop episodes: one ``.rrd`` per episode, recording id = episode id.

:func:`lbw.bench.episode.run_episodes` makes an :class:`EpisodeRecorder` per episode when given a
``record_dir`` and calls :meth:`EpisodeRecorder.log_step` after the policy acts, before the world
steps, so a frame holds the world the policy saw, what it perceived (``state.planes``), what it
decided (``state.waypoints``, the controller's aim and target speed) and the control it sent.
Policies that do not perceive (the expert, the oracle) get the ego's perceived BEV and
visibility drawn here, by the learned agent's perception and renderer without a network, from a
random stream of the recorder's own: an episode drives the same whether it is recorded or not.
The events of the step that led to a frame (collisions, red lights, ...) are logged at
that frame.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

from lbw.bev.render import NUM_PLANES, BevConfig, BevRenderer
from lbw.control.agent import perceived_planes
from lbw.perception.ego import EgoPerception
from lbw.record import streams as s
from lbw.record.blueprint import episode_blueprint
from lbw.sim.world import World
from lbw.sim.world_types import DT


class PerceivedPlanes:
    """The ego's perceived BEV and visibility ``(8, H, W)`` uint8 for a policy that has none."""

    def __init__(self, world: World, bev: BevConfig, seed: int, perception: EgoPerception | None = None):
        self.perception = perception or EgoPerception()
        self.renderer = BevRenderer(world.town, bev)
        self.rng = np.random.default_rng([seed, 29])  # a stream of its own, not the agent's
        self.out = np.zeros((NUM_PLANES, bev.size, bev.size), np.uint8)

    def __call__(self, world: World) -> np.ndarray:
        return perceived_planes(world, self.rng, self.perception, self.renderer, self.out)


class EpisodeRecorder:
    """Writes one episode to ``path``; ``route`` ``(P, 2)`` [m] is the ego's route; ``seed`` seeds
    the perception drawn for policies that do not perceive."""

    def __init__(
        self,
        path: Path,
        episode_id: str,
        world: World,
        route: np.ndarray | None = None,
        bev: BevConfig | None = None,
        config: s.RecordConfig | None = None,
        seed: int = 0,
    ):
        self.path = Path(path)
        self.config = cfg = config or s.RecordConfig()
        self.bev = bev or BevConfig()
        self._seed = seed
        self._perceived: PerceivedPlanes | None = None  # made at the first frame without planes
        self.rec = s.open_stream(self.path, episode_id, episode_blueprint(world.town), cfg)
        self._lights, self._light_owner = s.light_strips(world.town, self.bev)
        self.frames = 0  # frames logged
        self._static(world, route)

    def _static(self, world: World, route: np.ndarray | None) -> None:
        rec, vp = self.rec, world.config.vehicle
        s.log_world_frame(rec)
        s.log_map(rec, world.town, self.config.map_px_per_m)
        if route is not None:
            s.log_route(rec, route)
        s.log_light_outlines(rec, self._lights)
        s.log_box(rec, s.EGO_BOX, vp.length, vp.width, s.EGO_COLOR)
        s.log_follow_frame(rec)
        s.log_bev_contexts(rec, s.BEV, s.VISIBILITY_MAP)
        s.log_series_styles(rec)

    def log_step(self, world: World, state: Any, control: np.ndarray | None) -> None:
        """Frame ``world.step_count``: the world before the step, the policy's ``state`` after
        it acted and its ``control`` (``None``: the world's expert drives; its control is read
        back after the step, so it is logged with the next frame)."""
        frame = world.step_count
        if frame % self.config.every:
            return
        rec = self.rec
        s.set_frame(rec, frame, DT)
        self._log_world(world)
        planes = getattr(state, "planes", None)
        if planes is None:
            self._perceived = self._perceived or PerceivedPlanes(world, self.bev, self._seed)
            planes = self._perceived(world)
        s.log_planes(rec, s.BEV, s.VISIBILITY_MAP, planes)
        waypoints = getattr(state, "waypoints", None)
        if waypoints is not None and len(waypoints):
            s.log_bev_waypoints(rec, s.BEV_WAYPOINTS, waypoints, self.bev, s.WAYPOINT_COLOR, self.config)
            s.log_ego_path(rec, waypoints)
        applied = world.control[0] if control is None else control
        s.log_controls(rec, applied)
        pid = getattr(state, "controller", state)
        target = getattr(pid, "target", None)
        s.log_speed(rec, float(world.speed[0]), None if target is None else float(target))
        s.log_command(rec, int(getattr(state, "command", world.ego_command())))
        self.frames += 1

    def _log_world(self, world: World) -> None:
        rec, vp = self.rec, world.config.vehicle
        s.log_ego_pose(rec, world.pose[0])
        s.log_boxes(rec, s.VEHICLES, world.pose[1:], vp.length, vp.width, s.VEHICLE_COLOR)
        s.log_pedestrians(rec, world.peds.xy, world.config.pedestrians.radius)
        s.log_light_states(rec, world.light_states, self._light_owner)
        for e in world.events:
            if e.agent == 0:
                s.log_event(rec, f"{e.type} (counterpart #{e.counterpart}) at t={world.t:.1f} s")

    def close(self, world: World | None = None, outcome: str | None = None) -> Path:
        """Log the final world (and the episode's ``outcome``), write the footer; returns the path."""
        if world is not None:
            s.set_frame(self.rec, world.step_count, DT)
            self._log_world(world)
            if outcome:
                s.log_event(self.rec, outcome, level="INFO")
        s.close_stream(self.rec)
        return self.path
