"""Test harness: one service's real main loop in a thread, on its own in-process Zenoh router."""
from __future__ import annotations

import argparse
import contextlib
import logging
import threading
import time

from common.bus import Bus, open_client, open_router
from common.clock import Clock
from pillars.system.launcher import free_port
from common.runtime import ServiceContext


@contextlib.contextmanager
def in_process_service(name: str, run, cfg, join_timeout: float = 5.0):
    """Start `run(ctx)` of service `name` with `cfg`; yield a second Bus (source "test") to talk to it and
    `start`, which starts the service's thread and returns it (stopped and joined, up to `join_timeout` s,
    when the block ends)."""
    ep = f"tcp/127.0.0.1:{free_port()}"
    router = open_router(ep)
    clock, stop = Clock(), threading.Event()
    bus = Bus(open_client(ep, None), cfg.namespace, name, clock)
    ctx = ServiceContext(name, cfg, bus, clock, stop, logging.getLogger(name), argparse.Namespace())
    th = threading.Thread(target=run, args=(ctx,), daemon=True)
    test = Bus(open_client(ep, None), cfg.namespace, "test", clock)

    def start() -> threading.Thread:
        th.start()
        return th

    try:
        yield test, start
    finally:
        stop.set()
        if th.is_alive():
            th.join(join_timeout)
        test.close()
        bus.close()
        router.close()


def wait_until(predicate, timeout: float = 3.0, interval: float = 0.02) -> bool:
    """Poll `predicate()` until it is true (True) or `timeout` seconds have passed (its last value)."""
    t_end = time.time() + timeout
    while time.time() < t_end:
        if predicate():
            return True
        time.sleep(interval)
    return bool(predicate())
