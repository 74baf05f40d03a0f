"""The one reader of the project's versioned JSON files (town files, route sets, dataset
metadata): a JSON object with a ``"format"`` name and an integer ``"version"``. Every mistake is
raised as the caller's error type, with a message that names the file and what is wrong."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any


def read_json(path: Path, error: type[Exception]) -> Any:
    """The decoded JSON of ``path``; ``error`` when it is not valid JSON."""
    try:
        return json.loads(Path(path).read_text())
    except json.JSONDecodeError as exc:
        raise error(f"{path}: not valid JSON ({exc})") from exc


def check_header(
    data: Any, fmt: str, version: int, source: str, error: type[Exception], what: str
) -> dict[str, Any]:
    """``data`` when it is a JSON object of format ``fmt`` and version ``version``, else
    ``error`` naming ``source`` and ``what`` the file is (e.g. "town file")."""
    if not isinstance(data, dict):
        raise error(f"{source}: a {what} is a JSON object")
    if data.get("format") != fmt:
        raise error(f"{source}: format must be {fmt!r}, got {data.get('format')!r}")
    if data.get("version") != version:
        raise error(
            f"{source}: unsupported {what} version {data.get('version')!r} (this build reads {version})"
        )
    return data


def read_versioned(path: Path, fmt: str, version: int, error: type[Exception], what: str) -> dict[str, Any]:
    """Read ``path`` and check its header (:func:`read_json`, :func:`check_header`)."""
    return check_header(read_json(path, error), fmt, version, str(path), error, what)
