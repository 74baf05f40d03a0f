"""The dataset store: one folder per collection, ``meta.json`` plus ``data.npz`` of named arrays.

Format ``lbw-dataset`` version 3. The arrays are the drive's perception records (``log_*``, see
:class:`lbw.data.drive.DriveLog`) and the samples (``sample_*``, see
:class:`lbw.data.samples.Samples`); BEVs are re-rendered from them on demand (docs/data.md says
why: 40x smaller than bit-packed tensors and fast enough to render while training). A folder is
written under a temporary name and renamed when complete, so a crash leaves no half dataset; a
reader refuses an unknown format or version, a missing or truncated file, and arrays of the wrong
length, each with a message that says what is wrong.
"""

from __future__ import annotations

import json
import os
import shutil
import zipfile
from dataclasses import dataclass, fields
from pathlib import Path
from typing import Any

import numpy as np

from lbw.data.drive import DriveLog
from lbw.data.samples import Samples
from lbw.versioned_json import read_versioned

FORMAT = "lbw-dataset"
# 2: collection drives relocate the ego (DriveConfig.relocate_every); 3: samples say whether
# their label brakes and whether the ego perceived why (lbw.data.hidden: sample_brakes,
# sample_ahead_perceived, sample_cause, sample_hidden_cause, sample_true_cause)
VERSION = 3
DATA_FILE = "data.npz"
META_FILE = "meta.json"


class DatasetError(ValueError):
    """A dataset folder that cannot be read."""


@dataclass(frozen=True)
class StoredDataset:
    path: Path
    meta: dict[str, Any]
    log: DriveLog
    samples: Samples


def write_dataset(path: Path, meta: dict[str, Any], log: DriveLog, samples: Samples) -> int:
    """Write atomically; returns the size of the data file [bytes]."""
    path = Path(path)
    tmp = path.with_name(path.name + f".tmp-{os.getpid()}")
    shutil.rmtree(tmp, ignore_errors=True)
    tmp.mkdir(parents=True)
    arrays = {f"log_{f.name}": getattr(log, f.name) for f in fields(DriveLog)}
    arrays |= {f"sample_{f.name}": getattr(samples, f.name) for f in fields(Samples)}
    np.savez(tmp / DATA_FILE, **arrays)
    size = (tmp / DATA_FILE).stat().st_size
    full = {"format": FORMAT, "version": VERSION, **meta, "data_bytes": size}
    (tmp / META_FILE).write_text(json.dumps(full, indent=2) + "\n")
    if path.exists():
        shutil.rmtree(path)
    tmp.rename(path)
    return size


def read_meta(path: Path) -> dict[str, Any]:
    path = Path(path)
    meta_file = path / META_FILE
    if not meta_file.is_file():
        raise DatasetError(f"{path}: not a dataset folder (no {META_FILE})")
    meta = read_versioned(meta_file, FORMAT, VERSION, DatasetError, "dataset")
    return meta


def read_dataset(path: Path) -> StoredDataset:
    path = Path(path)
    meta = read_meta(path)
    data = path / DATA_FILE
    if not data.is_file():
        raise DatasetError(f"{path}: {DATA_FILE} is missing")
    size = data.stat().st_size
    if size != meta.get("data_bytes"):
        raise DatasetError(
            f"{data}: truncated or changed ({size} bytes, meta.json says {meta.get('data_bytes')})"
        )
    try:
        with np.load(data) as z:
            arrays = {k: z[k] for k in z.files}
    except (zipfile.BadZipFile, ValueError, OSError, EOFError) as e:
        raise DatasetError(f"{data}: unreadable ({e})") from e
    try:
        log = DriveLog(**{f.name: arrays[f"log_{f.name}"] for f in fields(DriveLog)})
        samples = Samples(**{f.name: arrays[f"sample_{f.name}"] for f in fields(Samples)})
    except KeyError as e:
        raise DatasetError(f"{data}: array {e.args[0]} is missing") from e
    _check_lengths(data, log, samples)
    return StoredDataset(path, meta, log, samples)


def _check_lengths(data: Path, log: DriveLog, samples: Samples) -> None:
    t, d, s = log.frames, len(log.det_xy), len(samples)
    want = {
        f"log_{f.name}": (t + 1 if f.name == "det_offset" else d if f.name.startswith("det_") else t)
        for f in fields(DriveLog)
    }
    for f in fields(DriveLog):
        n = len(getattr(log, f.name))
        if n != want[f"log_{f.name}"]:
            raise DatasetError(f"{data}: log_{f.name} has {n} rows, expected {want[f'log_{f.name}']}")
    for f in fields(Samples):
        if len(getattr(samples, f.name)) != s:
            raise DatasetError(
                f"{data}: sample_{f.name} has {len(getattr(samples, f.name))} rows, expected {s}"
            )
    if int(log.det_offset[-1]) != d or (samples.frame >= t).any():
        raise DatasetError(f"{data}: detection offsets or sample frames point outside the arrays")
