"""Size of Rerun recordings per simulated minute (docs/recording.md).

    python scripts/recording_sizes.py runs/bench/*/recordings/*.rrd runs/datasets/*/drive.rrd

For each file: its bytes, the frames it holds (rows of ``world/ego``), the simulated minutes
(frames x 0.1 s) and MB per simulated minute; the static part (map image, blueprint, contexts)
is included, so short files overstate the rate a little. One JSON object per line.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

from lbw.record.streams import EGO_POSE
from lbw.record.verify import read_recording
from lbw.sim.world_types import DT


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("files", type=Path, nargs="+")
    for path in ap.parse_args().files:
        info = read_recording(path)
        frames = info.entities[f"/{EGO_POSE}"].rows
        minutes = frames * DT / 60.0
        entities = sorted(e for e in info.entities if not e.startswith(("/view", "/container")))
        print(
            json.dumps(
                {
                    "file": str(path),
                    "bytes": info.bytes,
                    "frames": frames,
                    "sim_minutes": round(minutes, 3),
                    "mb_per_sim_minute": round(info.bytes / 1e6 / minutes, 3) if minutes else None,
                    "has_bev": "/ego/bev" in info.entities and info.entities["/ego/bev"].rows > 0,
                    "entities": len(entities),
                }
            )
        )


if __name__ == "__main__":
    main()
