"""The `pillars replay` command (registered by pillars.cli through pillars.tools.replay.register)."""
from __future__ import annotations

import threading
from pathlib import Path

from common.runtime import add_deployment_arguments
from pillars.system.processes import PROCESSES
from pillars.tools.replay.playback import republish
from pillars.tools.replay.service import replay_service


def _cmd_replay(a) -> int:
    from common.runtime import setup_logging
    setup_logging("WARNING")
    if a.service:
        try:
            res = replay_service(a.recording, a.service, atol=a.atol, rtol=a.rtol, pace=a.pace, speed=a.rate,
                                 sets=a.set, keep_budget=a.keep_budget, echo=a.verbose)
        except (ValueError, KeyError, OSError) as e:
            print(f"pillars replay: {e}")
            return 2
        text = res.report()
        print(text)
        if a.diff:
            Path(a.diff).write_text(text + "\n")
        return 0 if res.ok else 1
    from common.runtime import install_stop_handlers, resolve_config, resolve_endpoint
    cfg = resolve_config(a.config)
    endpoint = resolve_endpoint(a.connect, cfg)
    stop = threading.Event()
    install_stop_handlers(stop)
    try:
        n = republish(a.recording, endpoint, rate=a.rate, loop=a.loop, names=a.keys or None, stop=stop)
    except (ValueError, OSError, ConnectionError) as e:
        print(f"pillars replay: {e}")
        return 2
    print(f"pillars replay: {n} messages published on {endpoint}")
    return 0


def register(sub) -> None:
    p = sub.add_parser("replay", help="republish a recording, or replay one pillar against it (--service)")
    p.add_argument("recording", help="MCAP file made by pillars record / pillars run --record")
    p.add_argument("--service", choices=[s.name for s in PROCESSES if s.role == "pillar"],
                   help="start this pillar, feed it its recorded inputs, compare its outputs")
    p.add_argument("--rate", type=float, default=1.0, help="speed-up of the recorded timing")
    p.add_argument("--loop", action="store_true", help="republish: start again at the end")
    p.add_argument("--keys", nargs="+", help="republish: only these Table 1 names")
    add_deployment_arguments(p)           # republish: where the bus is
    p.add_argument("--pace", choices=["lockstep", "recorded"], default="lockstep",
                   help="--service: as fast as the service answers, or with the recorded timing")
    p.add_argument("--atol", type=float, default=1e-6, help="absolute tolerance of numeric fields")
    p.add_argument("--rtol", type=float, default=1e-6, help="relative tolerance of numeric fields")
    p.add_argument("--set", action="append", metavar="KEY=VALUE",
                   help="change a configuration value for the replay, e.g. planning.psi_max=0.6")
    p.add_argument("--keep-budget", action="store_true", help="planning: keep the recorded time budget")
    p.add_argument("--diff", metavar="FILE", help="also write the report to FILE")
    p.add_argument("-v", "--verbose", action="store_true", help="echo the service's log")
    p.set_defaults(fn=_cmd_replay)
