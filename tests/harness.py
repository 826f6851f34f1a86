"""Test harness: one service's real main loop in a thread, on its own in-process Zenoh router."""
from __future__ import annotations

import argparse
import contextlib
import logging
import threading

from common.bus import Bus, open_client, open_router
from common.clock import Clock
from pillars.system.launcher import free_port
from common.runtime import ServiceContext


@contextlib.contextmanager
def in_process_service(name: str, run, cfg):
    """Start `run(ctx)` of service `name` with `cfg`; yield a second Bus (source "test") to talk to it."""
    ep = f"tcp/127.0.0.1:{free_port()}"
    router = open_router(ep)
    clock, stop = Clock(), threading.Event()
    bus = Bus(open_client(ep), cfg.namespace, name, clock)
    ctx = ServiceContext(name, cfg, bus, clock, stop, logging.getLogger(name), argparse.Namespace())
    th = threading.Thread(target=run, args=(ctx,), daemon=True)
    test = Bus(open_client(ep), cfg.namespace, "test", clock)
    try:
        yield test, th.start
    finally:
        stop.set()
        th.join(5.0)
        test.close()
        bus.close()
        router.close()
