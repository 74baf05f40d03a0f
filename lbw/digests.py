"""Content digests of stored artifacts: what a step made is checked before it is reused.

When a step makes its artifact (a dataset, a model, a bench step's episode files and
recordings) it records the SHA-256 of every file in ``runs/digests/<kind>/<step key>.json``.
Before the artifact is reused, the files are hashed again: an artifact whose files changed or
went missing since (a hand-edited episode, a truncated dataset, a disk error) is not reused; its
files are moved to ``runs/quarantine/`` (nothing is deleted) and the step runs again. An artifact
without a record (made before digests existed) is trusted once and recorded. ``lbw verify``
checks every record; the service's ``POST /api/artifacts/verify`` checks every artifact its
database points to.
"""

from __future__ import annotations

import hashlib
import json
import os
import shutil
import time
from collections.abc import Iterable
from dataclasses import dataclass
from pathlib import Path
from typing import Literal

from lbw.artifacts import runs_dir

Status = Literal["ok", "unrecorded", "changed"]
CHUNK = 1 << 20


@dataclass(frozen=True)
class Check:
    status: Status
    detail: str = ""  # for "changed": which files, and how

    @property
    def reusable(self) -> bool:
        return self.status != "changed"


def file_sha256(path: Path) -> str:
    h = hashlib.sha256()
    with open(path, "rb") as f:
        while block := f.read(CHUNK):
            h.update(block)
    return h.hexdigest()


def record_path(kind: str, key: str) -> Path:
    return runs_dir() / "digests" / kind / f"{key}.json"


def _relative(path: Path) -> str:
    return os.path.relpath(path.resolve(), runs_dir().resolve())


def files_under(folder: Path) -> list[Path]:
    """Every file of an artifact folder, in a fixed order."""
    return sorted(p for p in folder.rglob("*") if p.is_file())


def record(kind: str, key: str, files: Iterable[Path]) -> str:
    """Record the digests of ``files`` (paths under the runs folder) as the artifact of step
    ``key``; returns the artifact's digest (over the files' names and digests)."""
    hashed = {_relative(p): file_sha256(p) for p in sorted(files)}
    total = hashlib.sha256(json.dumps(hashed, sort_keys=True).encode()).hexdigest()
    out = record_path(kind, key)
    out.parent.mkdir(parents=True, exist_ok=True)
    tmp = out.with_name(out.name + f".tmp-{os.getpid()}")
    tmp.write_text(json.dumps({"digest": total, "files": hashed}, indent=1, sort_keys=True) + "\n")
    tmp.replace(out)
    return total


def recorded(kind: str, key: str) -> dict | None:
    try:
        return json.loads(record_path(kind, key).read_text())
    except (OSError, json.JSONDecodeError):
        return None


def check(kind: str, key: str) -> Check:
    """Whether step ``key``'s recorded files are still what it made."""
    rec = recorded(kind, key)
    if rec is None:
        return Check("unrecorded")
    root, problems = runs_dir(), []
    for name, digest in sorted(rec.get("files", {}).items()):
        path = root / name
        if not path.is_file():
            problems.append(f"{name} is missing")
        elif file_sha256(path) != digest:
            problems.append(f"{name} changed")
    if not problems:
        return Check("ok")
    shown = "; ".join(problems[:3]) + (f" and {len(problems) - 3} more" if len(problems) > 3 else "")
    return Check("changed", shown)


def recorded_files(kind: str, key: str) -> list[Path]:
    """The files step ``key``'s record names that are still there."""
    names = (recorded(kind, key) or {}).get("files", {})
    return [p for p in (runs_dir() / n for n in sorted(names)) if p.exists()]


def quarantine(kind: str, key: str, paths: Iterable[Path]) -> Path:
    """Move ``paths`` (files or folders under the runs folder) and the step's record to
    ``runs/quarantine/<time>-<kind>-<key>/``, keeping their places relative to the runs folder;
    returns that folder."""
    root = runs_dir()
    dest = root / "quarantine" / f"{time.strftime('%Y%m%dT%H%M%S')}-{kind}-{key}"
    for path in [*paths, record_path(kind, key)]:
        if path.exists():
            target = dest / _relative(path)
            target.parent.mkdir(parents=True, exist_ok=True)
            shutil.move(str(path), str(target))
    return dest


def all_records() -> list[tuple[str, str]]:
    """``(kind, key)`` of every recorded artifact."""
    folder = runs_dir() / "digests"
    return sorted((p.parent.name, p.stem) for p in folder.glob("*/*.json")) if folder.is_dir() else []
