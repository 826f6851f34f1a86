"""Flood: a scenario run as is and under a flood from a process with credentials, side by side (issue 12).

    pillars bench flood [--scenario scenarios/static_objects.yaml] [--user perception] [--rate 1]
    python -m pillars.study.bench.flood --config CONFIG --user perception [--size 200] [--rate 0]   # the flooder

The benchmark runs the scenario twice through every process, first without and then with the flooder beside
it, and prints per run the outcome, the robot's watchdog stops (no command frame for robot.command_timeout),
the distance left to the goal, the closest clearance, the driving time and the flood's puts per second.  Exit 1
if the flooded run collides, stops on the watchdog or misses a goal the baseline reached.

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
import re
import signal
import sys
import threading
import time
from pathlib import Path

FLOOD_RE = re.compile(r"flood: (\d+) puts in ([\d.]+) s, (\d+)/s")    # the flooder's last line (main)


def add_arguments(p) -> None:
    p.add_argument("--scenario", default="scenarios/static_objects.yaml", help="the world (default static_objects)")
    p.add_argument("--user", default="perception", help="whose password the flooder uses (default perception)")
    p.add_argument("--rate", type=float, default=1.0, help="clock rate of both runs (default 1)")
    p.add_argument("--out", default=None, help="folder of the two runs (default runs/flood-<time>)")


def run(args) -> int:
    from pillars.system.processes import ProcessSpec
    from pillars.system.run import run_scenario

    out = Path(args.out or Path("runs") / f"flood-{time.strftime('%Y%m%d-%H%M%S')}")
    flooder = ProcessSpec("flood", "pillars.study.bench.flood", "tool")
    rows = []
    for name, side in (("baseline", []), ("flooded", [(flooder, ["--config", "{config}", "--user", args.user])])):
        print(f"flood bench: {name} run of {args.scenario} ...", flush=True)
        res = run_scenario(args.scenario, out / name, rate=args.rate, side_processes=side)
        log = res.run_dir / "logs" / "flood.log"
        m = FLOOD_RE.search(log.read_text()) if log.is_file() else None
        stats = res.truth.stats if res.truth else {}
        rows.append((name, res.outcome, res.collisions, stats.get("cmd_timeouts", "?"), res.final_goal_distance,
                     res.min_clearance, res.duration, int(m.group(3)) if m else 0))
    print("\n| run | outcome | collisions | watchdog stops | goal distance [m] | closest [m] | driving [s] "
          "| flood puts/s |")
    print("|---|---|---|---|---|---|---|---|")
    def m2(x):
        return "–" if x is None else f"{x:.2f}"
    for r in rows:
        print(f"| {r[0]} | {r[1]} | {r[2]} | {r[3]} | {m2(r[4])} | {m2(r[5])} | {r[6]:.1f} | {r[7]} |")
    base, flooded = rows
    bad = flooded[2] > 0 or flooded[3] != 0 or (base[1] == "goal_reached" and flooded[1] != "goal_reached")
    print(f"\nflood bench: {'FAILED' if bad else 'ok'} (runs in {out})")
    return 1 if bad else 0


def main(argv: list[str] | None = None) -> int:
    from common.bus import open_client
    from common.runtime import resolve_endpoint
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
    session = open_client(resolve_endpoint(None, cfg), a.user)      # its password from $PILLARS_CREDENTIALS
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
        print(f"flood: {n} puts in {dt:.1f} s, {n / max(dt, 1e-9):.0f}/s, as {a.user!r}", flush=True)
        session.close()
    return 0


if __name__ == "__main__":
    sys.exit(main())
