"""The world's collision space (:mod:`lbw.sim.world`): a pymunk space of sensor shapes for the
vehicles, pedestrians, buildings (in convex pieces) and light poles, with the default
bounding-box tree, which is exact for queries on kinematic shapes (``use_spatial_hash`` missed
them). It reports a collision event per contact and answers what a shape belongs to."""

from __future__ import annotations

from collections import Counter

import numpy as np
import pymunk
import pymunk.batch as pmb
import shapely

from lbw.sim.town import Town
from lbw.sim.vehicles import VehicleParams
from lbw.sim.world_types import Event, EventType

CT_VEHICLE, CT_PEDESTRIAN, CT_STATIC = 1, 2, 3
POLE_RADIUS = 0.3  # [m] a traffic light's pole


def convex_pieces(polygon: np.ndarray) -> list[np.ndarray]:
    """The polygon itself when convex, else its constrained Delaunay triangles."""
    poly = shapely.Polygon(polygon)
    if poly.convex_hull.area - poly.area < 1e-6 * max(poly.area, 1.0):
        return [polygon]
    tris = shapely.constrained_delaunay_triangles(poly)
    return [np.asarray(t.exterior.coords)[:-1] for t in tris.geoms if t.area > 1e-9]


class CollisionSpace:
    """Sensor shapes of ``vehicles`` vehicles (boxes of ``vp``'s size), ``pedestrians`` pedestrians
    (circles of ``pedestrian_radius``), the town's buildings and light poles. :meth:`sync` moves
    the bodies to the agents' poses, :meth:`step` reports the collisions that begin."""

    def __init__(
        self, town: Town, vehicles: int, pedestrians: int, vp: VehicleParams, pedestrian_radius: float
    ):
        self.vehicles, self.pedestrians = vehicles, pedestrians
        self.vehicle_size = (vp.length, vp.width)
        self.pedestrian_radius = pedestrian_radius
        self.static_pieces: list[tuple[np.ndarray, int]] = []  # (convex outline, static index)
        self.poles: list[tuple[np.ndarray, int]] = []  # (light pole centre, static index)
        self._pending: list[Event] = []  # events of the step being taken
        self._step_count = 0  # its number
        space = pymunk.Space()  # default bounding-box tree (exact for kinematic shapes)
        self.space = space
        self._touching: Counter[tuple[int, int, int, int]] = Counter()  # touching shape pairs per contact
        self._bodies: list[pymunk.Body] = []
        self.shape_owner: dict[pymunk.Shape, tuple[int, int]] = {}  # -> (CT_* type, index)
        for i in range(vehicles):
            body = pymunk.Body(body_type=pymunk.Body.KINEMATIC)
            shape: pymunk.Shape = pymunk.Poly.create_box(body, (vp.length, vp.width))
            shape.sensor = True
            shape.collision_type = CT_VEHICLE
            # a group of its own: a sensor on vehicle i queries with group i + 1 to skip its own box
            shape.filter = pymunk.ShapeFilter(group=i + 1, categories=0b001, mask=0b111)
            space.add(body, shape)
            self._bodies.append(body)
            self.shape_owner[shape] = (CT_VEHICLE, i)
        for i in range(pedestrians):
            body = pymunk.Body(body_type=pymunk.Body.KINEMATIC)
            shape = pymunk.Circle(body, pedestrian_radius)
            shape.sensor = True
            shape.collision_type = CT_PEDESTRIAN
            shape.filter = pymunk.ShapeFilter(categories=0b010, mask=0b001)  # pedestrians hit vehicles only
            space.add(body, shape)
            self._bodies.append(body)
            self.shape_owner[shape] = (CT_PEDESTRIAN, i)
        for k, poly in enumerate(town.buildings):
            for piece in convex_pieces(poly):  # pymunk.Poly would take a concave outline's hull
                shape = pymunk.Poly(space.static_body, [tuple(p) for p in piece])
                shape.sensor = True
                shape.collision_type = CT_STATIC
                shape.filter = pymunk.ShapeFilter(categories=0b100, mask=0b001)
                space.add(shape)
                self.shape_owner[shape] = (CT_STATIC, k)
                self.static_pieces.append((np.asarray(piece, np.float64), k))
        for g in town.light_groups:
            shape = pymunk.Circle(space.static_body, POLE_RADIUS, tuple(g.position))
            shape.sensor = True
            shape.collision_type = CT_STATIC
            shape.filter = pymunk.ShapeFilter(categories=0b100, mask=0b001)
            space.add(shape)
            self.shape_owner[shape] = (CT_STATIC, len(town.buildings) + g.id)
            self.poles.append((np.asarray(g.position, np.float64), len(town.buildings) + g.id))
        space.on_collision(CT_VEHICLE, None, begin=self._on_contact, separate=self._on_separate)
        # body order as the batch API iterates it
        buf = pmb.Buffer()
        pmb.get_space_bodies(space, pmb.BodyFields.BODY_ID, buf)
        ids = np.frombuffer(buf.int_buf(), dtype=np.int64)
        by_id = {b.id: k for k, b in enumerate(self._bodies)}
        # the static body is iterated too: it reads the all-zero last row of the sync buffer
        self._batch_order = np.array([by_id.get(int(x), -1) for x in ids], dtype=np.int64)
        fields = pmb.get_body_layout(pmb.BodyFields.POSITION | pmb.BodyFields.ANGLE).fields
        pos_at, ang_at = fields[pmb.BodyFields.POSITION][0], fields[pmb.BodyFields.ANGLE][0]
        self._batch_columns = np.empty(3, np.int64)
        self._batch_columns[[pos_at, pos_at + 1, ang_at]] = [0, 1, 2]  # record column -> x, y, yaw

    def _contact_pair(self, arbiter: pymunk.Arbiter) -> tuple[int, int, int, int]:
        """(vehicle, its index, other's type, other's index) of a touching pair of shapes."""
        a, b = arbiter.shapes
        ta, ia = self.shape_owner[a]
        tb, ib = self.shape_owner[b]
        if ta != CT_VEHICLE:
            (ta, ia), (tb, ib) = (tb, ib), (ta, ia)
        return ta, ia, tb, ib

    def _on_contact(self, arbiter: pymunk.Arbiter, space: pymunk.Space, data: object) -> None:
        """A collision event per contact: when a vehicle starts touching something it touched
        with none of its shapes (a building is several convex pieces) the step before."""
        pair = self._contact_pair(arbiter)
        self._touching[pair] += 1
        if self._touching[pair] > 1:
            return
        _, ia, tb, ib = pair
        kind = {
            CT_VEHICLE: EventType.COLLISION_VEHICLE,
            CT_PEDESTRIAN: EventType.COLLISION_PEDESTRIAN,
            CT_STATIC: EventType.COLLISION_STATIC,
        }[tb]
        self._pending.append(Event(kind, ia, ib, self._step_count))
        if tb == CT_VEHICLE:
            self._pending.append(Event(kind, ib, ia, self._step_count))

    def _on_separate(self, arbiter: pymunk.Arbiter, space: pymunk.Space, data: object) -> None:
        pair = self._contact_pair(arbiter)
        self._touching[pair] -= 1
        if self._touching[pair] <= 0:
            del self._touching[pair]

    def sync(self, pose: np.ndarray, ped_xy: np.ndarray) -> None:
        """Move the bodies to the vehicles' ``pose`` ``(N, 3)`` and the pedestrians' ``ped_xy``
        ``(P, 2)``."""
        n, np_ = self.vehicles, self.pedestrians
        data = np.zeros((n + np_ + 1, 3))
        data[:n] = pose
        if np_:
            data[n : n + np_, :2] = ped_xy
        buf = pmb.Buffer()
        buf.set_float_buf(np.ascontiguousarray(data[self._batch_order][:, self._batch_columns]).reshape(-1))
        pmb.set_space_bodies(self.space, pmb.BodyFields.POSITION | pmb.BodyFields.ANGLE, buf)

    def moved(self, vehicle: int, pose: np.ndarray, ped_xy: np.ndarray) -> None:
        """``vehicle`` was moved between steps (a respawn): sync the bodies and update its shape's
        cached outline, which pymunk otherwise updates only in the next step, so that queries
        before it (a LiDAR scan) find the vehicle where it is."""
        self.sync(pose, ped_xy)
        self.space.reindex_shapes_for_body(self._bodies[vehicle])

    def step(self, dt: float, step_count: int) -> list[Event]:
        """Step the space by ``dt``; the collisions that begin, as events of step ``step_count``,
        sorted by vehicle, type and counterpart."""
        self._step_count = step_count
        self._pending = []
        self.space.step(dt)
        return sorted(set(self._pending), key=lambda e: (e.agent, e.type, e.counterpart))

    def identify(self, shape: pymunk.Shape) -> tuple[str, int]:
        """What a shape of this space is: ``("vehicle", i)``, ``("pedestrian", i)`` or
        ``("static", k)`` (buildings first, then light poles)."""
        kind, index = self.shape_owner[shape]
        return {CT_VEHICLE: "vehicle", CT_PEDESTRIAN: "pedestrian", CT_STATIC: "static"}[kind], index
