"""What every process's main() shares: arguments, configuration, router endpoint, logging, the Zenoh session,
stop signals and a warning throttle.

Every command resolves its configuration and router endpoint here, the same way: --config, else
$PILLARS_CONFIG, else common/pillars.yaml; --connect, else $PILLARS_ROUTER, else transport.connect.

A service module provides `run(ctx)` (its main loop) and calls `service_main("name", run)` from main().
The algorithm itself lives in a plain class beside it, testable without Zenoh.  Logging and stop signals
need no Zenoh (the simulated Loomo, a robot with no bus, uses them too), so Zenoh is imported only by
service_main.
"""
from __future__ import annotations

import argparse
import logging
import math
import os
import signal
import sys
import threading
import time
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Callable

from common.clock import STATS_KEY, Clock
from common.config import ConfigError, PillarsConfig, load_config
from common.env import env

if TYPE_CHECKING:
    from common.bus import Bus

EXIT_CONFIG = 2
EXIT_TRANSPORT = 3
WARN_EVERY = 5.0             # seconds between two reports of one lasting condition
STOP_GRACE = 15.0            # wall s a process may take to shut down after SIGTERM/SIGINT (the launcher's
                             # own SIGKILL comes after 5 s; the simulator writes truth.json meanwhile)
STATS_PERIOD = 2.0          # wall seconds between two @stats publications of a process


def setup_logging(level: str = "INFO") -> None:
    logging.basicConfig(level=getattr(logging, level.upper(), logging.INFO),
                        format="%(asctime)s %(levelname)-7s %(name)s: %(message)s", datefmt="%H:%M:%S")


def install_stop_handlers(stop: threading.Event, grace: float | None = STOP_GRACE) -> None:
    """SIGTERM and SIGINT set `stop`; the main loop then shuts down cleanly.

    A shutdown that hangs (a Zenoh session that does not close while its peers go down at the same time) must
    not leave an orphan behind when nobody is left to SIGKILL it (a launcher killed with -9 only gets its
    children a SIGTERM, through PR_SET_PDEATHSIG): `grace` seconds after the first signal the process logs
    that it did not stop in time and exits regardless (None: wait for ever)."""
    def give_up(signum: int) -> None:
        logging.getLogger("pillars.runtime").error("did not stop within %.0f s of signal %d; exiting", grace, signum)
        logging.shutdown()
        os._exit(128 + signum)

    def handler(signum, _frame):
        if stop.is_set():
            return
        stop.set()
        if grace is not None:
            t = threading.Timer(grace, give_up, args=(signum,))
            t.daemon = True
            t.start()
            # and the kernel's own backstop: SIGALRM's default action ends the process even when a native call
            # holds the interpreter and the timer above cannot run (a router outlived its killed launcher by
            # 30 s in two CI runs, the timer's 15 s notwithstanding)
            signal.alarm(int(math.ceil(grace)) + 5)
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
    warn: WarnThrottle = field(init=False)     # throttled warnings, on the pipeline clock

    def __post_init__(self) -> None:
        self.warn = WarnThrottle(self.log, WARN_EVERY, self.clock.now)


class WarnThrottle:
    """`warn(key, fmt, *args)` logs at most once per `every` seconds per key (a condition that lasts, such as
    a silent input, is reported while it lasts without flooding the log).  `now`: the time source, e.g. a
    Clock's now (pipeline seconds); default the monotonic wall clock.  Returns whether it logged."""

    def __init__(self, log: logging.Logger, every: float = WARN_EVERY, now: Callable[[], float] = time.monotonic):
        self.log, self.every, self._now = log, float(every), now
        self._last: dict[str, float] = {}
        self._lock = threading.Lock()          # a service's loops run on threads of their own
        self.suppressed: dict[str, int] = {}

    def ready(self, key: str) -> bool:
        """True (and the key's window starts again) when `key` may be reported now."""
        t = self._now()
        with self._lock:
            if t - self._last.get(key, -float("inf")) >= self.every:
                self._last[key] = t
                return True
            self.suppressed[key] = self.suppressed.get(key, 0) + 1
            return False

    def warn(self, key: str, fmt: str, *args) -> bool:
        if not self.ready(key):
            return False
        self.log.warning(fmt, *args)
        return True


def add_deployment_arguments(p: argparse.ArgumentParser, connect: bool = True) -> argparse.ArgumentParser:
    """--config (and --connect) as every command has them; resolve with resolve_config / resolve_endpoint."""
    p.add_argument("--config", help="configuration file (default: $PILLARS_CONFIG or common/pillars.yaml)")
    if connect:
        p.add_argument("--connect", help="Zenoh router endpoint (default: $PILLARS_ROUTER or transport.connect)")
    return p


def resolve_config_path(config: str | None = None) -> str | None:
    """The configuration file a command reads: `config` (its --config), else $PILLARS_CONFIG; None = the default."""
    return config or env("PILLARS_CONFIG")


def resolve_config(config: str | None = None, overrides: dict | None = None) -> PillarsConfig:
    """The configuration a command runs with (resolve_config_path).  Raises ConfigError naming the bad field."""
    return load_config(resolve_config_path(config), overrides)


def resolve_config_or_report(prog: str, config: str | None = None) -> PillarsConfig | None:
    """resolve_config for a process's main(): on a bad configuration it prints "prog: <reason>" to stderr and
    returns None, and the caller exits with EXIT_CONFIG."""
    try:
        return resolve_config(config)
    except ConfigError as e:
        print(f"{prog}: {e}", file=sys.stderr)
        return None


def resolve_endpoint(connect: str | None, cfg: PillarsConfig) -> str:
    """The Zenoh router endpoint: `connect` (its --connect), else $PILLARS_ROUTER, else transport.connect."""
    return connect or env("PILLARS_ROUTER") or cfg.transport.connect


def resolve_robot_host(robot: str | None, cfg: PillarsConfig) -> str:
    """The Loomo's address: `robot` (the gateway's --robot), else $PILLARS_ROBOT_HOST, else robot.host."""
    return robot or env("PILLARS_ROBOT_HOST") or cfg.robot.host


def base_parser(name: str, description: str = "") -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog=f"python -m services.{name}", description=description)
    add_deployment_arguments(p)
    p.add_argument("--log-level", default="INFO")
    return p


def stats_payload(process: str, clock: Clock, final: bool = False) -> bytes:
    """The msgpack body of <namespace>/@stats/<process> (docs/wire-format.md, "Diagnostics"): the counters of
    every Rate loop of the process's clock."""
    import msgpack
    return msgpack.packb({"process": process, "wall": time.time(), "final": final,
                          "loops": [s.as_dict() for s in clock.loop_stats()]})


class StatsPublisher:
    """Publishes the process's loop counters on <namespace>/@stats/<process> every `period` wall seconds
    (from its own thread) and once more, marked final, at `close()` (before the session closes)."""

    def __init__(self, session, namespace: str, process: str, clock: Clock, period: float = STATS_PERIOD):
        self.process, self.clock, self.period = process, clock, period
        self.key = f"{namespace}/{STATS_KEY}/{process}"
        self._pub = session.declare_publisher(self.key)
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._loop, name="stats", daemon=True)
        self._thread.start()

    def publish(self, final: bool = False) -> None:
        try:
            self._pub.put(stats_payload(self.process, self.clock, final))
        except Exception as e:      # diagnostics must never take a service down
            logging.getLogger(self.process).debug("stats publication failed: %s", e)

    def _loop(self) -> None:
        while not self._stop.wait(self.period):
            if self.clock.loop_stats():
                self.publish()

    def close(self) -> None:
        self._stop.set()
        self._thread.join(timeout=2.0)
        self.publish(final=True)
        try:
            self._pub.undeclare()
        except Exception:
            pass


def service_main(name: str, run: Callable[[ServiceContext], None], argv: list[str] | None = None,
                 parser: argparse.ArgumentParser | None = None) -> int:
    parser = parser or base_parser(name)
    args = parser.parse_args(argv)
    setup_logging(args.log_level)
    log = logging.getLogger(name)
    cfg = resolve_config_or_report(name, args.config)
    if cfg is None:
        return EXIT_CONFIG
    from common.bus import Bus, open_client
    endpoint = resolve_endpoint(args.connect, cfg)
    stop = threading.Event()
    install_stop_handlers(stop)
    try:
        session = open_client(endpoint, name)
    except ConnectionError as e:
        print(f"{name}: {e}", file=sys.stderr)
        return EXIT_TRANSPORT
    clock = Clock.from_config(cfg.clock)
    bus = Bus(session, cfg.namespace, name, clock)
    stats = StatsPublisher(session, cfg.namespace, name, clock)
    log.info("started (router %s, namespace %s, clock rate %.2f)", endpoint, cfg.namespace, clock.rate)
    try:
        run(ServiceContext(name, cfg, bus, clock, stop, log, args))
    finally:
        if bus.decode_errors:
            log.warning("dropped malformed payloads: %s", dict(bus.decode_errors))
        if bus.overflow:
            log.warning("dropped unread (consumer behind, queue full): %s", dict(bus.overflow))
        stats.close()           # the final counters, before the session closes
        bus.close()
        log.info("stopped")
    return 0
