"""Where artifacts live and how configs name them (docs/design.md section 4).

A step's artifact folder is ``runs/<kind>/<hash>/`` where the hash is a stable content hash of
its frozen config; ``LBW_RUNS_DIR`` moves ``runs/``.
"""

from __future__ import annotations

import dataclasses
import enum
import functools
import hashlib
import json
import os
import subprocess
import typing
from pathlib import Path
from typing import Any, TypeVar

import lbw

T = TypeVar("T")


def runs_dir() -> Path:
    return Path(os.environ.get("LBW_RUNS_DIR", "runs"))


OMIT_DEFAULT = {"omit_default": True}  # field metadata: a field added later keeps old keys valid


@functools.cache
def _float_fields(cls: type) -> frozenset[str]:
    """The fields of a dataclass annotated ``float`` (or ``float | None``)."""
    hints = typing.get_type_hints(cls)
    return frozenset(f.name for f in dataclasses.fields(cls) if hints[f.name] in (float, float | None))


def _plain(value: Any) -> Any:
    if dataclasses.is_dataclass(value) and not isinstance(value, type):
        floats = _float_fields(type(value))
        out = {}
        for f in dataclasses.fields(value):
            v = getattr(value, f.name)
            if f.metadata.get("omit_default") and v == f.default:
                continue
            if f.name in floats and isinstance(v, int) and not isinstance(v, bool):
                v = float(v)  # DriveConfig(minutes=60) is the same config as minutes=60.0
            out[f.name] = _plain(v)
        return out
    if isinstance(value, enum.Enum):
        return value.value
    if isinstance(value, (list, tuple)):
        return [_plain(v) for v in value]
    if isinstance(value, dict):
        return {str(k): _plain(v) for k, v in value.items()}
    if isinstance(value, float):
        return round(value, 12)
    return value


def restore_defaults(value: T, default: T) -> T:
    """``value`` (a dataclass read back from its :func:`config_dict`) with every field whose plain
    form equals ``default``'s set to ``default``'s exact value: config dicts round floats to 12
    decimals, so ``radians(2.0)`` comes back 4e-13 off, and a perception or training run must not
    differ from the one that wrote the record."""
    changes: dict[str, Any] = {}
    for f in dataclasses.fields(value):  # type: ignore[arg-type]
        v, d = getattr(value, f.name), getattr(default, f.name)
        if dataclasses.is_dataclass(v) and dataclasses.is_dataclass(d):
            changes[f.name] = restore_defaults(v, d)
        elif v is not d and _plain(v) == _plain(d):
            changes[f.name] = d
    return dataclasses.replace(value, **changes)  # type: ignore[type-var]


def code_version() -> dict[str, Any]:
    """The code that made an artifact: the package version and, in a git checkout, the commit
    and whether the tree had uncommitted changes (``None`` outside git)."""
    root = Path(lbw.__file__).resolve().parent.parent

    def git(*args: str) -> str | None:
        try:
            done = subprocess.run(["git", *args], cwd=root, capture_output=True, text=True, timeout=10)
        except (OSError, subprocess.SubprocessError):
            return None
        return done.stdout.strip() if done.returncode == 0 else None

    commit = git("rev-parse", "HEAD")
    status = git("status", "--porcelain", "--untracked-files=no") if commit else None
    return {"package": lbw.__version__, "commit": commit, "dirty": bool(status) if commit else None}


def config_dict(config: Any) -> dict:
    """A frozen dataclass config as plain JSON data."""
    out = _plain(config)
    assert isinstance(out, dict)
    return out


def config_hash(config: Any, salt: str = "") -> str:
    """Stable 16-hex-digit content hash of a config (and a format ``salt``)."""
    text = json.dumps(config_dict(config), sort_keys=True, separators=(",", ":")) + salt
    return hashlib.sha256(text.encode()).hexdigest()[:16]
