"""The versions of the code that produces each kind of artifact, carried by the artifacts' keys.

A dataset's key carries ``CODE_VERSIONS["dataset"]``, a model's ``CODE_VERSIONS["model"]`` (and
its dataset's key), a bench folder's ``CODE_VERSIONS["episode"]``. Bump a number when a change to
the code behind it changes what it produces: every artifact it made is then rebuilt, never
reused. So that no such change goes unnoticed, each kind also has a *fingerprint*: a hash of the
source (comments and docstrings left out) of every module its producer imports, directly or not
(``lbw.data.collect`` for datasets, ``lbw.train.bc`` for models, ``lbw.bench.runner`` for
episodes). ``lbw/code_fingerprints.json`` records the fingerprint each version was decided at,
and a test fails as soon as the code differs from it. Then decide:

- it changes what the artifacts hold (a simulator fix, another perception, a new loss): bump the
  version here;
- it does not (a refactor, a faster kernel with the same outputs): leave the version;

and record the fingerprints either way: ``python -m lbw.code_versions --record``.
"""

from __future__ import annotations

import argparse
import ast
import hashlib
import json
from pathlib import Path
from typing import Any

CODE_VERSIONS = {
    # 3: the dataset format; 4: World.respawn moves the pymunk body too (the LiDAR scans after one);
    # 5: the compiled LiDAR (ranges as pymunk's to 1e-12 m, but at exact ties, such as pedestrians
    # waiting on one spot, it may name the other object, and so detect another pedestrian)
    "dataset": 5,
    "model": 1,
    # 2: collisions counted per contact, collision records and turn deviations, opposite lane by
    # the footprint, the controller chosen on the oracle (its config is part of the key); 3: as
    # dataset 4 (background vehicles respawn during episodes); 4: as dataset 5 (the agent's LiDAR)
    "episode": 4,
}
PRODUCERS = {"dataset": "lbw.data.collect", "model": "lbw.train.bc", "episode": "lbw.bench.runner"}
ROOT = Path(__file__).resolve().parents[1]
FINGERPRINTS = Path(__file__).with_name("code_fingerprints.json")


def modules(packages: tuple[str, ...] = ("lbw",)) -> dict[str, Path]:
    """Every module of ``packages`` (dotted name -> file)."""
    out = {}
    for pkg in packages:
        for path in (ROOT / pkg).rglob("*.py"):
            name = ".".join(path.relative_to(ROOT).with_suffix("").parts)
            out[name.removesuffix(".__init__")] = path
    return out


def import_graph(packages: tuple[str, ...] = ("lbw",)) -> dict[str, set[str]]:
    """module -> the project modules it imports (every import: at the top, inside functions, under
    TYPE_CHECKING; a ``from package import name`` counts as the module ``package.name`` when that
    is one, else as ``package``)."""
    found = modules(packages)

    def resolve(name: str) -> str | None:
        while name and name not in found:
            name = name.rpartition(".")[0]
        return name or None

    graph: dict[str, set[str]] = {m: set() for m in found}
    for module, path in found.items():
        package = module if path.name == "__init__.py" else module.rpartition(".")[0]
        for node in ast.walk(ast.parse(path.read_text())):
            targets: list[str] = []
            if isinstance(node, ast.Import):
                targets = [a.name for a in node.names]
            elif isinstance(node, ast.ImportFrom):
                base = node.module or ""
                if node.level:
                    parts = package.split(".")[: len(package.split(".")) - node.level + 1]
                    base = ".".join([*parts, base] if base else parts)
                targets = [f"{base}.{a.name}" for a in node.names]  # a module, or a name in ``base``
            for target in targets:
                hit = resolve(target)
                if hit and hit != module:
                    graph[module].add(hit)
    return graph


def closure(module: str, graph: dict[str, set[str]]) -> list[str]:
    """``module`` and every module it imports, directly or not, sorted."""
    seen, todo = {module}, [module]
    while todo:
        for dep in graph[todo.pop()] - seen:
            seen.add(dep)
            todo.append(dep)
    return sorted(seen)


def _normalised(source: str) -> str:
    """The module's syntax tree without docstrings: comments, formatting and docs do not count."""
    tree = ast.parse(source)
    for node in ast.walk(tree):
        body = getattr(node, "body", None)
        if isinstance(body, list) and body and isinstance(body[0], ast.Expr):
            value = body[0].value
            if isinstance(value, ast.Constant) and isinstance(value.value, str):
                node.body = body[1:] or [ast.Pass()]  # type: ignore[attr-defined]
    return ast.dump(tree, annotate_fields=False)


def fingerprints() -> dict[str, dict[str, Any]]:
    """Each kind's fingerprint now, with the modules it covers."""
    graph = import_graph()
    files = modules()
    out: dict[str, dict[str, Any]] = {}
    for kind, producer in PRODUCERS.items():
        covered = [m for m in closure(producer, graph) if m != "lbw.code_versions"]
        digest = hashlib.sha256()
        for m in covered:
            digest.update(f"{m}\n{_normalised(files[m].read_text())}\n".encode())
        out[kind] = {"fingerprint": digest.hexdigest()[:16], "modules": covered}
    return out


def recorded() -> dict[str, dict[str, Any]]:
    return json.loads(FINGERPRINTS.read_text()) if FINGERPRINTS.is_file() else {}


def stale() -> list[str]:
    """The kinds whose code differs from the fingerprint recorded with their version (or whose
    version changed since it was recorded), each with the reason."""
    now, then = fingerprints(), recorded()
    out = []
    for kind, version in CODE_VERSIONS.items():
        old = then.get(kind, {})
        if old.get("version") != version:
            out.append(
                f"{kind}: version {version} has no recorded fingerprint (recorded: {old.get('version')})"
            )
        elif old.get("fingerprint") != now[kind]["fingerprint"]:
            before = set(old.get("modules", []))
            moved = sorted(set(now[kind]["modules"]) ^ before)
            extra = f" (modules added or removed: {', '.join(moved)})" if moved else ""
            out.append(f"{kind}: the code behind version {version} changed{extra}")
    return out


def record() -> None:
    now = fingerprints()
    table = {kind: {"version": CODE_VERSIONS[kind], **now[kind]} for kind in CODE_VERSIONS}
    FINGERPRINTS.write_text(json.dumps(table, indent=1) + "\n")


def main() -> None:
    ap = argparse.ArgumentParser(description="Check or record the code fingerprints of the artifact kinds.")
    ap.add_argument("--record", action="store_true", help="record the fingerprints of the code as it is")
    args = ap.parse_args()
    if args.record:
        record()
        print(f"recorded {FINGERPRINTS.relative_to(ROOT)}: {CODE_VERSIONS}")
        return
    problems = stale()
    print("\n".join(problems) or "every kind's code is as recorded")
    raise SystemExit(1 if problems else 0)


if __name__ == "__main__":
    main()
