"""Fixtures of the fast benchmark tests (tests/bench/test_episode_*.py)."""

from __future__ import annotations

from types import SimpleNamespace

import pytest
from episode_fakes import FakeWorld, Sim

from lbw.bench import episode, suites
from lbw.bench.suites import RouteSpec, Suite
from lbw.sim.world_types import Traffic


@pytest.fixture
def sim(monkeypatch) -> Sim:
    s = Sim()
    towns: dict[str, SimpleNamespace] = {}

    def load_town(name):
        s.loaded.append(name)
        return towns.setdefault(name, SimpleNamespace(name=name))

    def load_routes(town, route_set):
        s.route_sets.append((town, route_set))
        return [RouteSpec(i, (float(i), 0.0, 0.0), (float(i), 100.0, 0.0)) for i in range(12)]

    def route_for(town, spec):
        s.planned.append((town, spec))
        return s.route

    world = type("World", (FakeWorld,), {"sim": s})
    monkeypatch.setattr(episode, "World", world)
    monkeypatch.setattr(episode, "load_town", load_town)
    monkeypatch.setattr(episode, "load_routes", load_routes)
    monkeypatch.setattr(episode, "route_for", route_for)
    # a NoCrash suite whose success radius is not the world's default one
    monkeypatch.setitem(
        suites.SUITES,
        "nc-unit",
        Suite("nc-unit", "nocrash", Traffic.EMPTY, True, 5 / 3.6, 20.0, "Town02", 12.5),
    )
    return s
