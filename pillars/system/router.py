"""The Zenoh router of a Pillars deployment: a Python session in router mode (no zenohd binary here)."""
from __future__ import annotations

import argparse
import logging
import sys
import threading

from pathlib import Path

from common.bus import credentials, open_router
from common.env import env
from common.runtime import EXIT_CONFIG, install_stop_handlers, resolve_config_or_report, setup_logging
from pillars.system.access import DICTIONARY, ROUTER_USER, acl_config, rate_limits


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
    cred_dir = env("PILLARS_CREDENTIALS")
    dictionary = access = own = limits = None
    if cred_dir is None:
        log.warning("PILLARS_CREDENTIALS is not set: any client may connect and put on any key (development "
                    "only; `pillars run`, `pillars up` and compose.yaml set it)")
    else:
        dictionary = Path(cred_dir) / DICTIONARY
        if not dictionary.is_file():
            print(f"router: no {dictionary} (write a set with `pillars credentials --out {cred_dir}`)",
                  file=sys.stderr)
            return EXIT_CONFIG
        try:
            own = credentials(ROUTER_USER, cred_dir)
        except ConnectionError as e:
            print(f"router: {e}", file=sys.stderr)
            return EXIT_CONFIG
        access, limits = acl_config(cfg.namespace), rate_limits(cfg)
    try:
        session = open_router(listen, dictionary, access, own, limits)
    except Exception as e:
        print(f"router: cannot listen on {listen}: {e}", file=sys.stderr)
        return 3
    log.info("Zenoh router listening on %s%s%s", listen,
             f", credentials from {cred_dir}, access control from the process table" if access else "",
             f", rate limits per session ({len(limits[0]['rules'])} keys)" if limits else "")
    # wait in short slices: a signal the kernel hands to one of Zenoh's threads does not wake a main thread
    # blocked in an untimed wait, so the SIGTERM handler would never run (a router outlived its killed
    # launcher in CI); a timed wait returns and lets the interpreter run the pending handler
    while not stop.wait(0.2):
        pass
    session.close()
    log.info("stopped")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
