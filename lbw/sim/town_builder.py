"""Turn a :class:`TownSpec` into a :class:`Town`: the lane network (:mod:`lbw.sim.lane_network`:
lanes, junction connectors, roundabout rings, lights), then the areas around it and the look-up
rasters (:mod:`lbw.sim.town_areas`: sidewalks, pedestrian rings, crossings, buildings)."""

from __future__ import annotations

import math

import numpy as np
from shapely.geometry import box

from lbw.sim.lane_network import build_lane_network
from lbw.sim.town_areas import (
    GRID_RES,
    building_footprints,
    crossings,
    drivable_area,
    lane_heading_grid,
    polygons,
    rasterize,
    sidewalk_rings,
)
from lbw.sim.town_spec import TownSpec
from lbw.sim.town_types import Town, TownGrid


def build_town(spec: TownSpec) -> Town:
    """Build the full :class:`Town` from a validated spec."""
    b = build_lane_network(spec)

    drivable = drivable_area(b.lanes, b.junctions)
    sw = spec.sidewalk_width
    with_walks = drivable.buffer(sw, join_style="mitre", mitre_limit=2.0)
    sidewalk_area = with_walks.difference(drivable)
    rings = sidewalk_rings(drivable, sw)
    x0, y0, x1, y1 = spec.bounds
    blocks = box(x0, y0, x1, y1).difference(with_walks)
    buildings = building_footprints(blocks, spec)

    origin = np.array([x0, y0])
    shape = (int(math.ceil((y1 - y0) / GRID_RES)), int(math.ceil((x1 - x0) / GRID_RES)))
    d_polys = polygons(drivable)
    drv_ext = [np.asarray(p.exterior.coords) for p in d_polys]
    drv_holes = [np.asarray(h.coords) for p in d_polys for h in p.interiors]
    drivable_grid = rasterize(drv_ext, drv_holes, origin, shape)
    heading = lane_heading_grid(b.lanes, origin, shape)
    building_grid = rasterize(buildings, [], origin, shape)

    sw_polys = polygons(sidewalk_area)
    return Town(
        name=spec.name,
        bounds=spec.bounds,
        lane_width=spec.lane_width,
        sidewalk_width=sw,
        speed_limit=spec.speed_limit,
        lanes=b.lanes,
        junctions=b.junctions,
        light_groups=b.light_groups,
        crossings=crossings(b, rings),
        sidewalk_rings=rings,
        buildings=buildings,
        drivable=drv_ext,
        drivable_holes=drv_holes,
        sidewalks=[np.asarray(p.exterior.coords) for p in sw_polys],
        sidewalk_holes=[np.asarray(h.coords) for p in sw_polys for h in p.interiors],
        markings=b.markings,
        yield_zones=b.yield_zones,
        grid=TownGrid(origin, GRID_RES, drivable_grid, heading, building_grid),
        source=spec.source,
    )
