"""The world's vocabulary (:mod:`lbw.sim.world`): its step ``DT``, traffic conditions and how many
vehicles and pedestrians each means per town, the events a step reports, and :class:`WorldConfig`."""

from __future__ import annotations

import enum
from dataclasses import dataclass, field

from lbw.sim.expert import ExpertConfig
from lbw.sim.lights import LightConfig
from lbw.sim.pedestrians import PedestrianConfig
from lbw.sim.town import Town, load_town
from lbw.sim.vehicles import VehicleParams

DT = 0.1  # [s] world step


class Traffic(enum.StrEnum):
    EMPTY = "empty"
    REGULAR = "regular"
    DENSE = "dense"


# (vehicles, pedestrians) besides the ego, as NoCrash (docs/protocol.md)
TRAFFIC_COUNTS: dict[str, dict[Traffic, tuple[int, int]]] = {
    "Town01": {Traffic.EMPTY: (0, 0), Traffic.REGULAR: (20, 50), Traffic.DENSE: (100, 250)},
    "Town02": {Traffic.EMPTY: (0, 0), Traffic.REGULAR: (15, 50), Traffic.DENSE: (70, 150)},
    "Town03": {Traffic.EMPTY: (0, 0), Traffic.REGULAR: (30, 80), Traffic.DENSE: (120, 250)},
}


def traffic_counts(town: Town, traffic: Traffic | str) -> tuple[int, int]:
    """Background (vehicles, pedestrians) for a town and traffic condition; towns without an entry
    get Town01's counts scaled by their total road-lane length."""
    traffic = Traffic(traffic)
    if town.name in TRAFFIC_COUNTS:
        return TRAFFIC_COUNTS[town.name][traffic]
    vehicles, pedestrians = TRAFFIC_COUNTS["Town01"][traffic]

    def lane_length(t: Town) -> float:
        return sum(lane.length for lane in t.road_lanes())

    scale = lane_length(town) / lane_length(load_town("Town01"))
    return int(round(vehicles * scale)), int(round(pedestrians * scale))


class EventType(enum.StrEnum):
    COLLISION_VEHICLE = "collision_vehicle"
    COLLISION_PEDESTRIAN = "collision_pedestrian"
    COLLISION_STATIC = "collision_static"
    OFF_ROAD = "off_road"
    OPPOSITE_LANE = "opposite_lane"
    RED_LIGHT = "red_light"
    GOAL_REACHED = "goal_reached"


COLLISIONS = frozenset(
    {EventType.COLLISION_VEHICLE, EventType.COLLISION_PEDESTRIAN, EventType.COLLISION_STATIC}
)


@dataclass(frozen=True)
class Event:
    type: EventType
    agent: int  # vehicle index
    counterpart: int = -1  # other vehicle / pedestrian index / building index, -1 if none
    step: int = 0


@dataclass(frozen=True)
class WorldConfig:
    town: str = "Town01"
    traffic: Traffic = Traffic.REGULAR
    seed: int = 0
    num_vehicles: int | None = None  # override the traffic table
    num_pedestrians: int | None = None
    vehicle: VehicleParams = field(default_factory=VehicleParams)
    expert: ExpertConfig = field(default_factory=ExpertConfig)
    lights: LightConfig = field(default_factory=LightConfig)
    pedestrians: PedestrianConfig = field(default_factory=PedestrianConfig)
    stuck_after: float = 30.0  # [s] stopped this long, not queued for a red: a background vehicle respawns
    goal_radius: float = 5.0  # [m]
