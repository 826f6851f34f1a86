"""What every process's main() shares: arguments, configuration, logging, the Zenoh session, signals.

A service module provides `run(ctx)` (its main loop) and calls `service_main("name", run)` from main().
The algorithm itself lives in a plain class beside it, testable without Zenoh.  Logging and stop signals
need no Zenoh (the simulated Loomo, a robot with no bus, uses them too), so Zenoh is imported only by
service_main.
"""
from __future__ import annotations

import argparse
import logging
import signal
import sys
import threading
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Callable

from common.clock import Clock
from common.config import ConfigError, PillarsConfig, load_config
from common.env import env

if TYPE_CHECKING:
    from common.bus import Bus

EXIT_CONFIG = 2
EXIT_TRANSPORT = 3


def setup_logging(level: str = "INFO") -> None:
    logging.basicConfig(level=getattr(logging, level.upper(), logging.INFO),
                        format="%(asctime)s %(levelname)-7s %(name)s: %(message)s", datefmt="%H:%M:%S")


def install_stop_handlers(stop: threading.Event) -> None:
    """SIGTERM and SIGINT set `stop`; the main loop then shuts down cleanly."""
    def handler(signum, _frame):
        stop.set()
    signal.signal(signal.SIGTERM, handler)
    signal.signal(signal.SIGINT, handler)


@dataclass
class ServiceContext:
    name: str
    cfg: PillarsConfig
    bus: "Bus"
    clock: Clock
    stop: threading.Event
    log: logging.Logger
    args: argparse.Namespace
    extra: dict = field(default_factory=dict)


def base_parser(name: str, description: str = "") -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog=f"python -m services.{name}", description=description)
    p.add_argument("--config", help="configuration file (default: $PILLARS_CONFIG or common/pillars.yaml)")
    p.add_argument("--connect", help="Zenoh router endpoint (default: $PILLARS_ROUTER or transport.connect)")
    p.add_argument("--log-level", default="INFO")
    return p


def load_service_config(args: argparse.Namespace) -> PillarsConfig:
    return load_config(args.config or env("PILLARS_CONFIG"))


def service_main(name: str, run: Callable[[ServiceContext], None], argv: list[str] | None = None,
                 parser: argparse.ArgumentParser | None = None) -> int:
    parser = parser or base_parser(name)
    args = parser.parse_args(argv)
    setup_logging(args.log_level)
    log = logging.getLogger(name)
    try:
        cfg = load_service_config(args)
    except ConfigError as e:
        print(f"{name}: {e}", file=sys.stderr)
        return EXIT_CONFIG
    from common.bus import Bus, open_client
    endpoint = args.connect or env("PILLARS_ROUTER") or cfg.transport.connect
    stop = threading.Event()
    install_stop_handlers(stop)
    try:
        session = open_client(endpoint)
    except ConnectionError as e:
        print(f"{name}: {e}", file=sys.stderr)
        return EXIT_TRANSPORT
    clock = Clock.from_config(cfg.clock)
    bus = Bus(session, cfg.namespace, name, clock)
    log.info("started (router %s, namespace %s, clock rate %.2f)", endpoint, cfg.namespace, clock.rate)
    try:
        run(ServiceContext(name, cfg, bus, clock, stop, log, args))
    finally:
        if bus.decode_errors:
            log.warning("dropped malformed payloads: %s", dict(bus.decode_errors))
        bus.close()
        log.info("stopped")
    return 0
