"""The Zenoh router of a Pillars deployment: a Python session in router mode (no zenohd binary here)."""
from __future__ import annotations

import argparse
import logging
import sys
import threading

from common.bus import open_router
from common.runtime import EXIT_CONFIG, install_stop_handlers, resolve_config_or_report, setup_logging


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="python -m pillars.system.router", description=__doc__)
    p.add_argument("--config", help="configuration file (transport.router_listen)")
    p.add_argument("--listen", help="endpoint to listen on, e.g. tcp/0.0.0.0:7447")
    args = p.parse_args(argv)
    setup_logging()
    log = logging.getLogger("router")
    cfg = resolve_config_or_report("router", args.config)
    if cfg is None:
        return EXIT_CONFIG
    listen = args.listen or cfg.transport.router_listen
    stop = threading.Event()
    install_stop_handlers(stop)
    try:
        session = open_router(listen)
    except Exception as e:
        print(f"router: cannot listen on {listen}: {e}", file=sys.stderr)
        return 3
    log.info("Zenoh router listening on %s", listen)
    stop.wait()
    session.close()
    log.info("stopped")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
