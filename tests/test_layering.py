"""The layering of the code, read from its imports (every import, at the top, inside functions or
under TYPE_CHECKING): lbw never imports backend, and no module imports one that imports it back."""

from __future__ import annotations

from lbw.code_versions import import_graph as project_imports

PACKAGES = ("lbw", "backend")


def import_graph() -> dict[str, set[str]]:
    return project_imports(PACKAGES)


def cycles(graph: dict[str, set[str]]) -> list[list[str]]:
    """The strongly connected components of more than one module (Tarjan)."""
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    on_stack: set[str] = set()
    out: list[list[str]] = []

    def visit(v: str) -> None:
        index[v] = low[v] = len(index)
        stack.append(v)
        on_stack.add(v)
        for w in sorted(graph[v]):
            if w not in index:
                visit(w)
                low[v] = min(low[v], low[w])
            elif w in on_stack:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            component = []
            while True:
                w = stack.pop()
                on_stack.discard(w)
                component.append(w)
                if w == v:
                    break
            if len(component) > 1:
                out.append(sorted(component))

    for v in sorted(graph):
        if v not in index:
            visit(v)
    return out


def test_lbw_never_imports_backend() -> None:
    graph = import_graph()
    wrong = {
        m: sorted(t for t in ts if t.startswith("backend")) for m, ts in graph.items() if m.startswith("lbw")
    }
    assert not {m: ts for m, ts in wrong.items() if ts}


def test_no_module_imports_one_that_imports_it_back() -> None:
    assert cycles(import_graph()) == []


def test_the_cycle_finder_finds_a_planted_circle() -> None:
    graph = import_graph()
    graph["lbw.sim.geometry_probe"] = {"lbw.pipeline"}
    graph["lbw.pipeline"] = graph["lbw.pipeline"] | {"lbw.sim.geometry_probe"}
    assert ["lbw.pipeline", "lbw.sim.geometry_probe"] in cycles(graph)
    assert (
        "lbw.sim.town" in graph["lbw.sim.town_builder"]
        or "lbw.sim.town_types" in graph["lbw.sim.town_builder"]
    )
