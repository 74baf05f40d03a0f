"""The ego's perception, one path for collection and test time.

A collection (``lbw.data.drive``) and the learned agent at test time (``lbw.control.agent``)
perceive the same way: :func:`perceive` casts the LiDAR, detects vehicles and pedestrians with
noise and reads the visible lights; :func:`scene` draws what was detected as a BEV scene with the
size priors of :class:`EgoPerception` (the pedestrian radius, the vehicle box). The collection's
perception config is stored with the dataset (its drive config) and with every model trained on
it (the checkpoint's ``perception``), so an agent perceives as its training data was perceived.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

import numpy as np
from pydantic import TypeAdapter

from lbw.artifacts import config_dict, restore_defaults
from lbw.bev.render import Scene
from lbw.geometry import box_corners
from lbw.perception.detection import DetectionConfig, Detections, detect, perceive_lights
from lbw.perception.lidar import HitKind, LidarConfig, LidarScan, scan
from lbw.sim.pedestrians import PedestrianConfig
from lbw.sim.vehicles import VehicleParams

if TYPE_CHECKING:
    from lbw.sim.world import World

_VEHICLE = VehicleParams()


@dataclass(frozen=True)
class EgoPerception:
    lidar: LidarConfig = LidarConfig()
    detection: DetectionConfig = DetectionConfig()
    pedestrian_radius: float = PedestrianConfig().radius  # [m] a detected pedestrian's disc in the BEV
    box_length: float = _VEHICLE.length  # [m] a detected vehicle's box in the BEV
    box_width: float = _VEHICLE.width  # [m]

    def to_dict(self) -> dict[str, Any]:
        return config_dict(self)

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> EgoPerception:
        """The config of a stored :meth:`to_dict` (its rounded floats restored to the defaults'
        exact values where they are the defaults)."""
        return restore_defaults(TypeAdapter(cls).validate_python(data), cls())


@dataclass(frozen=True)
class Perceived:
    """What the ego perceived at one step."""

    lidar: LidarScan
    detections: Detections
    lights: np.ndarray  # (G,) int8 light states, -1 = not seen


def perceive(world: World, rng: np.random.Generator, config: EgoPerception, agent: int = 0) -> Perceived:
    """One step's perception by ``agent`` of ``world``: LiDAR scan, noisy detections (drawing
    from ``rng``), visible lights."""
    lidar = scan(world, agent, config.lidar)
    detections = detect(world, lidar, rng, config.detection)
    return Perceived(lidar, detections, perceive_lights(world, agent, config.detection))


def scene(perceived: Perceived, config: EgoPerception) -> Scene:
    """The BEV scene of a perception (the perceiving car's own box is not drawn)."""
    det = perceived.detections
    vehicles = det.kind == HitKind.VEHICLE
    boxes = box_corners(np.c_[det.xy[vehicles], det.yaw[vehicles]], config.box_length, config.box_width)
    return Scene(
        boxes.reshape(-1, 4, 2),
        det.xy[~vehicles].astype(np.float64),
        config.pedestrian_radius,
        perceived.lights,
        perceived.lidar.end_points,
    )
