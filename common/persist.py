"""State a pillar keeps across its own restart, in $PILLARS_STATE_DIR (common.env): one JSON file per pillar.

Written atomically (a temporary file renamed over the old one), so a process killed mid-write leaves the previous
file whole.  A file that cannot be read or parsed is reported and ignored: a pillar then starts afresh, as
without a state directory.
"""
from __future__ import annotations

import json
import logging
import os
from pathlib import Path

from common.env import env


def state_path(name: str) -> Path | None:
    """$PILLARS_STATE_DIR/<name>.json, None when no state directory is set."""
    d = env("PILLARS_STATE_DIR")
    return Path(d) / f"{name}.json" if d else None


def load_state(path: Path, log: logging.Logger) -> dict | None:
    if not path.exists():
        return None
    try:
        data = json.loads(path.read_text())
    except (OSError, ValueError) as e:
        log.error("state file %s unreadable (%s): starting afresh", path, e)
        return None
    if not isinstance(data, dict):
        log.error("state file %s holds no object: starting afresh", path)
        return None
    return data


def save_state(path: Path, data: dict) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(f".{path.name}.{os.getpid()}.tmp")
    tmp.write_text(json.dumps(data))
    os.replace(tmp, path)
