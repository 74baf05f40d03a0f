"""A built town: lanes in lane coordinates, junctions, lights, sidewalks, crossings, buildings.

The types live in :mod:`lbw.sim.town_types` (re-exported here); a town is built from a town file
by :func:`lbw.sim.town_builder.build_town`; use :func:`load_town` to get a cached instance.
Everything is in world metres (docs/design.md section 2).
"""

from __future__ import annotations

from functools import lru_cache
from pathlib import Path

from lbw.sim.town_builder import build_town
from lbw.sim.town_spec import load_town_spec, town_path
from lbw.sim.town_types import (
    Crossing,
    Junction,
    JunctionKind,
    Lane,
    LaneKind,
    LightGroup,
    Movement,
    Town,
    TownGrid,
)

__all__ = [
    "Crossing",
    "Junction",
    "JunctionKind",
    "Lane",
    "LaneKind",
    "LightGroup",
    "Movement",
    "Town",
    "TownGrid",
    "load_town",
]


@lru_cache(maxsize=8)
def _load_cached(path: str) -> Town:
    return build_town(load_town_spec(path))


def load_town(name_or_path: str | Path) -> Town:
    """Build (once per process) the town named ``Town01`` etc., or from a town file path."""
    return _load_cached(str(town_path(name_or_path).resolve()))
