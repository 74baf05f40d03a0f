"""Reading recordings back: is a file a complete ``.rrd``, and what does it hold.

:func:`check_recording` is cheap (header bytes, then the footer's manifest) and is what
``lbw view`` runs first, so a missing, truncated or foreign file is named clearly before any
viewer starts. :func:`read_recording` walks every chunk and reports each entity's rows and
timelines; :func:`rrd_verify` runs the wheel's own ``rerun rrd verify``.
"""

from __future__ import annotations

import subprocess
import warnings
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from lbw.record.streams import FRAME
from lbw.record.viewer import rerun_cli

MAGIC = b"RRF"  # every .rrd starts with RRF and a format digit (0.41 writes RRF2)


class RecordingError(ValueError):
    """A file that is not a readable, complete Rerun recording."""


@dataclass(frozen=True)
class EntityInfo:
    rows: int  # temporal rows over all chunks
    static_rows: int  # rows of static data
    timelines: frozenset[str]

    @property
    def static(self) -> bool:
        """Only static data."""
        return self.rows == 0 and self.static_rows > 0


@dataclass(frozen=True)
class RecordingInfo:
    path: Path
    bytes: int
    application_id: str
    recording_id: str
    blueprint: bool  # a default blueprint is stored in the file
    entities: dict[str, EntityInfo]  # by entity path, e.g. "/ego/bev"

    def timelines(self) -> set[str]:
        return set().union(*(e.timelines for e in self.entities.values()))


def check_file(path: Path) -> None:
    """Raise :class:`RecordingError` unless ``path`` is a file that starts like an ``.rrd``."""
    path = Path(path)
    if not path.exists():
        raise RecordingError(f"{path}: no such file")
    if not path.is_file():
        raise RecordingError(f"{path}: not a file")
    with path.open("rb") as f:
        head = f.read(4)
    if len(head) < 4 or not head.startswith(MAGIC) or not head[3:4].isdigit():
        raise RecordingError(
            f"{path}: not a Rerun recording (.rrd files start with {MAGIC.decode()}n, this one with {head!r})"
        )


def _reader(path: Path):  # -> rerun.chunk.RrdReader
    import rerun as rr

    check_file(path)
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("error")  # "no footer" is a warning in the SDK
            return rr.chunk.RrdReader(path)
    except (RuntimeError, ValueError, OSError, Warning) as exc:
        raise RecordingError(f"{path}: truncated or damaged recording ({_first_line(exc)})") from exc


def _first_line(exc: BaseException) -> str:
    text = str(exc).strip().splitlines()
    return text[0] if text else type(exc).__name__


def check_recording(path: Path) -> tuple[str, str]:
    """``(application id, recording id)`` of a complete recording, or :class:`RecordingError`
    naming what is wrong (missing, not an .rrd, truncated, no recording inside)."""
    path = Path(path)
    reader = _reader(path)
    try:
        entries = reader.recordings()
        if not entries:
            raise RecordingError(f"{path}: holds no recording (only {len(reader.blueprints())} blueprints)")
        reader.store(store=entries[0])  # reads the footer's manifest
    except (RuntimeError, ValueError, OSError) as exc:
        if isinstance(exc, RecordingError):
            raise
        raise RecordingError(f"{path}: truncated or damaged recording ({_first_line(exc)})") from exc
    return entries[0].application_id, entries[0].recording_id


def read_recording(path: Path) -> RecordingInfo:
    """Every entity of the first recording in ``path`` with its rows and timelines."""
    path = Path(path)
    app_id, rec_id = check_recording(path)
    reader = _reader(path)
    rows: dict[str, list[int]] = {}  # entity -> [temporal, static]
    timelines: dict[str, set[str]] = {}
    for chunk in reader.store(store=reader.recordings()[0]).stream():
        e = chunk.entity_path
        rows.setdefault(e, [0, 0])[int(chunk.is_static)] += chunk.num_rows
        timelines.setdefault(e, set()).update(chunk.timeline_names)
    entities = {e: EntityInfo(rows[e][0], rows[e][1], frozenset(timelines[e])) for e in sorted(rows)}
    return RecordingInfo(path, path.stat().st_size, app_id, rec_id, bool(reader.blueprints()), entities)


def rrd_verify(path: Path, timeout: float = 120.0) -> tuple[bool, str]:
    """Run ``rerun rrd verify path``: (passed, its output)."""
    done = subprocess.run(
        [str(rerun_cli()), "rrd", "verify", str(path)], capture_output=True, text=True, timeout=timeout
    )
    out = (done.stdout + done.stderr).strip()
    return done.returncode == 0 and "1 file verified without error" in out, out


def component_values(path: Path, entity: str, component: str) -> dict[int, np.ndarray]:
    """The temporal values of ``component`` (e.g. ``"Scalars:scalars"``) of ``entity`` (e.g.
    ``"/ego/controls"``) by frame, each as a flat array."""
    reader = _reader(Path(path))
    out: dict[int, np.ndarray] = {}
    for chunk in reader.store(store=reader.recordings()[0]).stream():
        if chunk.entity_path != entity or chunk.is_static:
            continue
        batch = chunk.to_record_batch()
        if component not in batch.schema.names:
            continue
        frames = batch.column(FRAME).to_pylist()
        for f, v in zip(frames, batch.column(component).to_pylist(), strict=True):
            if v is not None:
                out[int(f)] = np.asarray(v[0] if len(v) == 1 else v).reshape(-1)
    return out
