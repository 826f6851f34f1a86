"""Regenerate the reference recordings from full `pillars run` runs (see README.md beside this file)."""
from __future__ import annotations

import argparse
import tempfile
from pathlib import Path

from pillars.system.record import trim
from pillars.system.run import run_scenario
from common.topics import TOPICS

HERE = Path(__file__).resolve().parent
REPO = HERE.parent.parent
NO_CAMERA = [n for n in TOPICS if n != "camera"]


def record(scenario: str, dst: Path, keys: list[str], rate: float, seconds: float | None = None) -> None:
    with tempfile.TemporaryDirectory() as d:
        full = Path(d) / "full.mcap"
        res = run_scenario(str(REPO / "scenarios" / f"{scenario}.yaml"), Path(d) / "run", rate=rate,
                           record=str(full), record_keys=keys)
        print(f"{scenario}: {res.outcome}, {res.path_length:.2f} m")
        if seconds:
            from pillars.system.record import read_recording
            first = min(r.log_time for r in read_recording(full).messages if r.name in keys)
            n = trim(full, dst, first, first + seconds, keys)       # the first `seconds` of the kept keys
        else:
            n = trim(full, dst, None, None, keys)
        print(f"{dst.name}: {n} messages, {dst.stat().st_size / 1024:.0f} KiB")


def main() -> int:
    p = argparse.ArgumentParser()
    p.add_argument("--camera", action="store_true")
    a = p.parse_args()
    record("static_objects", HERE / "static_objects.mcap", NO_CAMERA, rate=2.0)
    record("person", HERE / "person.mcap", NO_CAMERA, rate=1.5)
    if a.camera:
        record("static_objects", HERE / "static_objects_camera.mcap", ["camera", "bboxes"], rate=2.0, seconds=24.0)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
