"""Town files: the versioned, human-writable description of a town's road network.

A town file (``lbw/sim/towns/<Name>.json``, or any path) holds nodes and the roads between them;
:mod:`lbw.sim.town_builder` turns it into lanes, junctions, sidewalks and buildings. Format
``lbw-town`` version 1::

    {"format": "lbw-town", "version": 1, "name": "Town02",
     "bounds": [xmin, ymin, xmax, ymax],                       # [m]
     "lane_width": 3.5, "sidewalk_width": 3.0, "speed_limit_kmh": 30,
     "buildings": {"setback": 1.0, "lot": 30.0, "alley": 3.0},  # optional
     "nodes": [{"id": "A", "xy": [0, 0]},                       # a node of degree 2 is a corner,
               {"id": "R", "xy": [200, 200], "roundabout": {"radius": 25}}, ...],
     "roads": [{"from": "A", "to": "B", "lanes": 1,             # lanes in each direction
                "via": [[x, y], ...]}, ...]}                     # optional shape points

Nodes of degree >= 3 are junctions with traffic lights (roundabouts have none). Add a town by
dropping a file into ``lbw/sim/towns/``.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from lbw.versioned_json import check_header, read_json

TOWN_FORMAT = "lbw-town"
TOWN_VERSION = 1
TOWNS_DIR = Path(__file__).parent / "towns"


class TownFileError(ValueError):
    """A town file is missing, malformed, or of an unknown version."""


@dataclass(frozen=True)
class NodeSpec:
    id: str
    xy: tuple[float, float]
    roundabout_radius: float | None = None  # [m] ring lane centre radius, None = not a roundabout


@dataclass(frozen=True)
class RoadSpec:
    start: str
    end: str
    lanes: int  # lanes per direction
    via: tuple[tuple[float, float], ...] = ()

    @property
    def id(self) -> str:
        return f"{self.start}-{self.end}"


@dataclass(frozen=True)
class BuildingSpec:
    setback: float = 1.0  # [m] gap between sidewalk and building
    lot: float = 30.0  # [m] side of the grid cells that split blocks into buildings
    alley: float = 3.0  # [m] gap between neighbouring buildings


@dataclass(frozen=True)
class TownSpec:
    name: str
    bounds: tuple[float, float, float, float]
    lane_width: float  # [m]
    sidewalk_width: float  # [m]
    speed_limit: float  # [m/s]
    nodes: tuple[NodeSpec, ...]
    roads: tuple[RoadSpec, ...]
    buildings: BuildingSpec = field(default_factory=BuildingSpec)
    source: str = ""


def available_towns() -> list[str]:
    """Names of the towns shipped in ``lbw/sim/towns``."""
    return sorted(p.stem for p in TOWNS_DIR.glob("*.json") if not p.stem.endswith(".routes"))


def town_path(name_or_path: str | Path) -> Path:
    """Resolve a town name (``Town01``) or a file path to the town file."""
    p = Path(name_or_path)
    if p.suffix == ".json" and p.exists():
        return p
    candidate = TOWNS_DIR / f"{name_or_path}.json"
    if candidate.exists():
        return candidate
    raise TownFileError(f"unknown town {str(name_or_path)!r}; available: {', '.join(available_towns())}")


def _require(obj: dict[str, Any], key: str, where: str) -> Any:
    if key not in obj:
        raise TownFileError(f"{where}: missing field {key!r}")
    return obj[key]


def _number(value: Any, where: str, *, positive: bool = False) -> float:
    if isinstance(value, bool) or not isinstance(value, int | float):
        raise TownFileError(f"{where}: expected a number, got {value!r}")
    if positive and value <= 0:
        raise TownFileError(f"{where}: must be > 0, got {value!r}")
    return float(value)


def _point(value: Any, where: str) -> tuple[float, float]:
    if not isinstance(value, list | tuple) or len(value) != 2:
        raise TownFileError(f"{where}: expected [x, y], got {value!r}")
    return (_number(value[0], where), _number(value[1], where))


def parse_town(data: Any, source: str = "<dict>") -> TownSpec:
    """Validate a decoded town file and return its :class:`TownSpec`."""
    check_header(data, TOWN_FORMAT, TOWN_VERSION, source, TownFileError, "town file")
    name = _require(data, "name", source)
    bounds_raw = _require(data, "bounds", source)
    if not isinstance(bounds_raw, list) or len(bounds_raw) != 4:
        raise TownFileError(f"{source}: bounds must be [xmin, ymin, xmax, ymax]")
    bounds = tuple(_number(b, f"{source}: bounds") for b in bounds_raw)
    if bounds[2] <= bounds[0] or bounds[3] <= bounds[1]:
        raise TownFileError(f"{source}: bounds must have xmax > xmin and ymax > ymin")
    nodes: dict[str, NodeSpec] = {}
    raw_nodes = _require(data, "nodes", source)
    if not isinstance(raw_nodes, list) or not raw_nodes:
        raise TownFileError(f"{source}: nodes must be a non-empty list")
    for i, n in enumerate(raw_nodes):
        where = f"{source}: nodes[{i}]"
        if not isinstance(n, dict):
            raise TownFileError(f"{where}: expected an object")
        nid = str(_require(n, "id", where))
        if nid in nodes:
            raise TownFileError(f"{where}: duplicate node id {nid!r}")
        radius = None
        if "roundabout" in n:
            radius = _number(_require(n["roundabout"], "radius", where + ".roundabout"), where, positive=True)
        nodes[nid] = NodeSpec(nid, _point(_require(n, "xy", where), where + ".xy"), radius)
    roads: list[RoadSpec] = []
    raw_roads = _require(data, "roads", source)
    if not isinstance(raw_roads, list) or not raw_roads:
        raise TownFileError(f"{source}: roads must be a non-empty list")
    seen: set[frozenset[str]] = set()
    for i, r in enumerate(raw_roads):
        where = f"{source}: roads[{i}]"
        if not isinstance(r, dict):
            raise TownFileError(f"{where}: expected an object")
        a, b = str(_require(r, "from", where)), str(_require(r, "to", where))
        for end in (a, b):
            if end not in nodes:
                raise TownFileError(f"{where}: unknown node {end!r}")
        if a == b:
            raise TownFileError(f"{where}: a road cannot start and end at the same node {a!r}")
        key = frozenset((a, b))
        if key in seen:
            raise TownFileError(f"{where}: a second road between {a!r} and {b!r}")
        seen.add(key)
        lanes = r.get("lanes", 1)
        if not isinstance(lanes, int) or isinstance(lanes, bool) or not 1 <= lanes <= 3:
            raise TownFileError(f"{where}: lanes must be 1, 2 or 3 per direction, got {lanes!r}")
        via = tuple(_point(p, f"{where}.via[{k}]") for k, p in enumerate(r.get("via", [])))
        roads.append(RoadSpec(a, b, lanes, via))
    degree = {nid: 0 for nid in nodes}
    for road in roads:
        degree[road.start] += 1
        degree[road.end] += 1
    for nid, d in degree.items():
        if d == 0:
            raise TownFileError(f"{source}: node {nid!r} has no road")
        if d == 1:
            raise TownFileError(f"{source}: node {nid!r} is a dead end (one road); every node needs >= 2")
        if nodes[nid].roundabout_radius is not None and d < 3:
            raise TownFileError(f"{source}: roundabout {nid!r} needs >= 3 roads, has {d}")
    b = data.get("buildings", {})
    buildings = BuildingSpec(
        setback=_number(b.get("setback", 1.0), f"{source}: buildings.setback"),
        lot=_number(b.get("lot", 30.0), f"{source}: buildings.lot", positive=True),
        alley=_number(b.get("alley", 3.0), f"{source}: buildings.alley"),
    )
    return TownSpec(
        name=str(name),
        bounds=bounds,  # type: ignore[arg-type]
        lane_width=_number(data.get("lane_width", 3.5), f"{source}: lane_width", positive=True),
        sidewalk_width=_number(data.get("sidewalk_width", 3.0), f"{source}: sidewalk_width", positive=True),
        speed_limit=_number(data.get("speed_limit_kmh", 30), f"{source}: speed_limit_kmh", positive=True)
        / 3.6,
        nodes=tuple(nodes.values()),
        roads=tuple(roads),
        buildings=buildings,
        source=source,
    )


def load_town_spec(name_or_path: str | Path) -> TownSpec:
    """Read and validate a town file by name or path."""
    path = town_path(name_or_path)
    return parse_town(read_json(path, TownFileError), source=str(path))
