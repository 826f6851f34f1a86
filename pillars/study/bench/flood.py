"""Flood: one client that has credentials puts on every Table 1 key as fast as it can (issue 12, case 6).

    python -m pillars.study.bench.flood --config CONFIG --user perception [--size 200] [--rate 0]

The worst that the access control lets in: a process of the pipeline gone wrong (its own password), putting
with Zenoh's default congestion control (drop) on all ten keys. The router refuses the keys the user does not
publish (pillars/system/access.py). Its own key passes and reaches its subscribers, who must drop what they
cannot decode without losing what they need. The payload is random bytes: a well-formed message with false
content is a question for the receiver's checks, not for congestion. The flood runs until SIGTERM (or
--seconds). At the end it prints one line, `flood: N puts ... R/s`.
"""
from __future__ import annotations

import argparse
import os
import signal
import sys
import threading
import time

FLOOD_LINE = "flood:"


def main(argv: list[str] | None = None) -> int:
    from common.bus import open_client
    from common.env import env
    from common.config import load_config
    from common.topics import TOPICS

    ap = argparse.ArgumentParser(prog="python -m pillars.study.bench.flood", description=__doc__.split("\n\n")[0])
    ap.add_argument("--config", required=True, help="the run's configuration (router endpoint, namespace)")
    ap.add_argument("--user", default="perception", help="whose credentials (default perception)")
    ap.add_argument("--size", type=int, default=200, help="payload bytes (default 200)")
    ap.add_argument("--rate", type=float, default=0.0, help="puts per second in all (default 0: as fast as it can)")
    ap.add_argument("--seconds", type=float, default=0.0, help="stop after this long (default 0: at SIGTERM)")
    a = ap.parse_args(argv)
    if a.size < 1 or a.rate < 0 or a.seconds < 0:
        ap.error("--size must be >= 1, --rate and --seconds >= 0")
    cfg = load_config(a.config)
    stop = threading.Event()
    signal.signal(signal.SIGTERM, lambda *_: stop.set())
    signal.signal(signal.SIGINT, lambda *_: stop.set())
    session = open_client(env("PILLARS_ROUTER") or cfg.transport.connect, a.user)   # PILLARS_CREDENTIALS
    pubs = [session.declare_publisher(t.key(cfg.namespace)) for t in TOPICS.values()]
    payload = os.urandom(a.size)
    print(f"flood: as {a.user!r} on {len(pubs)} keys, {a.size} B each, "
          f"{'as fast as it can' if a.rate == 0 else f'{a.rate:g}/s'}", flush=True)
    n, t0 = 0, time.monotonic()
    period = 1.0 / a.rate if a.rate > 0 else 0.0
    try:
        while not stop.is_set() and (a.seconds == 0 or time.monotonic() - t0 < a.seconds):
            pubs[n % len(pubs)].put(payload)
            n += 1
            if period:
                wait = t0 + n * period - time.monotonic()
                if wait > 0:
                    time.sleep(wait)
    finally:
        dt = time.monotonic() - t0
        print(f"{FLOOD_LINE} {n} puts in {dt:.1f} s, {n / max(dt, 1e-9):.0f}/s, as {a.user!r}", flush=True)
        session.close()
    return 0


if __name__ == "__main__":
    sys.exit(main())
