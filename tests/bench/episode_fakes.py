"""The stand-in world of the fast episode tests (tests/bench/test_episode_*.py), and the routes and
scripts they drive.

The world is replaced by :class:`FakeWorld`: the test puts every agent where it wants and says
which events each step reports, so every expectation is worked out by hand. The ``sim`` fixture
(tests/bench/conftest.py) puts it, and stand-ins for the towns and the routes, in place."""

from __future__ import annotations

import math
from types import SimpleNamespace

import numpy as np

from lbw.sim.planner import Route
from lbw.sim.world_types import DT, Event, EventType, WorldConfig

BRAKE = np.array([0.0, 0.0, 1.0])
VEHICLE, PEDESTRIAN, STATIC = (
    EventType.COLLISION_VEHICLE,
    EventType.COLLISION_PEDESTRIAN,
    EventType.COLLISION_STATIC,
)
# a route heading 0.6435 rad everywhere (cos 0.8, sin 0.6) through points that zig-zag, so the
# lateral deviation -dx * 0.6 + dy * 0.8 from the interpolated point is easy to work out by hand
YAW = math.atan2(0.6, 0.8)


def make_route(xy, command=None, junction=None, yaw=None) -> Route:
    xy = np.asarray(xy, dtype=float)
    n = len(xy)
    return Route(
        lanes=[0],
        xy=xy,
        yaw=np.full(n, YAW) if yaw is None else np.asarray(yaw, dtype=float),
        curvature=np.zeros(n),
        lane=np.zeros(n, dtype=int),
        command=np.zeros(n, dtype=int) if command is None else np.asarray(command),
        stop_group=np.full(n, -1),
        yield_zone=np.full(n, -1),
        junction=np.zeros(n, dtype=bool) if junction is None else np.asarray(junction, dtype=bool),
    )


ZIGZAG = [(0.0, 0.0), (10.0, 10.0), (20.0, 30.0), (30.0, 60.0)]  # 4 points: 3 m long


class FakeWorld:
    """Stands in for :class:`lbw.sim.world.World`: agents where the test puts them, events as the
    test's script says (``{step: (move, events)}``, steps counted from 1)."""

    sim: Sim

    def __init__(self, config: WorldConfig, *, ego_route: Route, town) -> None:
        self.config, self.ego_route, self.town = config, ego_route, town
        n = len(ego_route)
        # the ego at the route's start; two other vehicles far away, moving
        self.pose = np.array([[*ego_route.xy[0], ego_route.yaw[0]], [50.0, -40.0, 1.0], [-30.0, 25.0, -2.0]])
        self.speed = np.array([0.0, 6.0, 3.0])
        # every agent has its own route; only row 0 is the ego's
        self.routes = SimpleNamespace(
            progress=np.array([0.0, 2.0, 1.0]),
            size=np.array([n, n + 5, n + 9]),
            xy=np.stack([ego_route.xy, ego_route.xy + 100.0, ego_route.xy - 100.0]),
            yaw=np.stack([ego_route.yaw, ego_route.yaw + 1.0, ego_route.yaw - 1.0]),
        )
        self.peds = SimpleNamespace(
            xy=np.array([[100.0, 100.0], [10.5, 7.1234]]), speed=np.array([0.7, 1.23456])
        )
        self.t = 0.0
        self.controls: list = []
        self.script = self.sim.scripts.get(config.seed, {})
        self.sim.worlds.append(self)

    def step(self, control):
        self.controls.append(control)
        self.t += DT  # as the world does: ten steps make 0.9999999999999999 s
        move, events = self.script.get(len(self.controls), (None, ()))
        if move is not None:
            move(self)
        return list(events)


class Sim:
    """What the stand-ins saw and what they should do."""

    def __init__(self) -> None:
        self.route = make_route(ZIGZAG)
        self.scripts: dict[int, dict] = {}  # by world seed (1000 * traffic seed + route)
        self.worlds: list[FakeWorld] = []
        self.loaded: list[str] = []  # towns
        self.route_sets: list[tuple] = []  # load_routes calls
        self.planned: list[tuple] = []  # route_for calls


def ev(kind: EventType, counterpart: int = -1, agent: int = 0) -> Event:
    return Event(kind, agent, counterpart)


def move_ego(x: float, y: float, yaw: float | None = None, speed: float | None = None):
    def move(w: FakeWorld) -> None:
        w.pose[0, :2] = (x, y)
        if yaw is not None:
            w.pose[0, 2] = yaw
        if speed is not None:
            w.speed[0] = speed

    return move


def _two_steps(sim: Sim, seed: int = 0) -> None:
    """Step 1: the ego drives 5 m to (3, 4), runs two red lights, leaves the road (two reports
    of it), while other agents collide and reach goals. Step 2: it turns to face +y, hits vehicle
    #1 (3.3 m ahead, 1.6 m left) and a building, drives in the opposite lane and reaches its goal,
    all at once."""

    def into_vehicle(w: FakeWorld) -> None:
        move_ego(3.0, 4.0, math.pi / 2, 4.56789)(w)
        w.pose[1] = (1.4, 7.3, 0.0)
        w.speed[1] = 2.34567

    sim.scripts[seed] = {
        1: (
            move_ego(3.0, 4.0),
            [
                ev(EventType.RED_LIGHT),
                ev(EventType.RED_LIGHT),
                ev(EventType.OFF_ROAD),
                ev(EventType.OFF_ROAD),
                ev(VEHICLE, 2, agent=1),  # not the ego's
                ev(EventType.GOAL_REACHED, agent=2),
            ],
        ),
        2: (
            into_vehicle,
            [ev(VEHICLE, 1), ev(STATIC, 4), ev(EventType.OPPOSITE_LANE), ev(EventType.GOAL_REACHED)],
        ),
    }
