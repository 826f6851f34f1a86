"""`pillars replay REC.mcap [--rate R] [--loop] [--keys ...]`: republish the recorded payloads on their keys
with the recorded timing (R times faster), and the recorded time on <namespace>/@clock, so a service started
with clock.mode "follow" runs on the recording's time."""
from __future__ import annotations

import threading
import time
from pathlib import Path

from pillars.system.record import read_recording
from pillars.tools.replay.driver import ClockDriver


def republish(rec_path: str | Path, endpoint: str, rate: float = 1.0, loop: bool = False,
              names: list[str] | None = None, stop: threading.Event | None = None,
              clock_period: float = 0.02) -> int:
    """Publish the recording's payloads with the recorded timing (`rate` times faster) and the recorded
    time on @clock; returns the number of messages published."""
    from common.bus import open_client

    rec = read_recording(rec_path)
    msgs = [r for r in rec.messages if not names or r.name in names]
    if not msgs:
        raise ValueError(f"{rec_path}: nothing to publish")
    msgs.sort(key=lambda r: r.log_time)
    stop = stop or threading.Event()
    session = open_client(endpoint, None)      # publishes every recorded key: a development router only
    token = session.liveliness().declare_token(f"{rec.namespace}/@alive/pillars_replay")
    driver = ClockDriver(session, rec.namespace, msgs[0].log_time)
    pubs = {n: session.declare_publisher(f"{rec.namespace}/{n}") for n in {r.name for r in msgs}}
    scale = rec.clock_rate * rate
    n = 0
    try:
        while not stop.is_set():
            wall0, t0 = time.monotonic(), msgs[0].log_time
            for r in msgs:
                due = wall0 + (r.log_time - t0) / scale
                while not stop.is_set():
                    now = time.monotonic()
                    driver.publish_time(t0 + (min(now, due) - wall0) * scale)
                    if now >= due:
                        break
                    time.sleep(min(clock_period, due - now))
                if stop.is_set():
                    break
                pubs[r.name].put(r.data)
                n += 1
            if not loop:
                break
    finally:
        driver.close()
        token.undeclare()
        session.close()
    return n
