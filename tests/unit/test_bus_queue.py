"""A subscription's bounded queue (common.bus): a flood costs old messages, never memory or fresh ones."""
from __future__ import annotations

import threading
import time

from common.bus import QUEUE_DEFAULT, Bus, open_client
from common.clock import Clock
from tests.harness import wait_until


def test_a_flood_on_a_slow_consumer_drops_the_oldest_and_the_newest_arrives_at_once(router_endpoint):
    sub_bus = Bus(open_client(router_endpoint, None), "loomo", "planning", Clock())
    pub_bus = Bus(open_client(router_endpoint, None), "loomo", "estimation", Clock())
    got, busy = [], threading.Event()

    def slow(msg):                           # a consumer that needs 20 ms a message
        busy.set()
        time.sleep(0.02)
        got.append(msg.x)
    try:
        sub_bus.subscribe("x_v", slow)
        pub = pub_bus.publisher("x_v")
        time.sleep(0.5)
        n = 3000                             # 60 s of work for the consumer, sent in well under a second
        for i in range(n):
            pub.publish(x=float(i), y=0.0, theta=0.0, v=0.0, w=0.0)
        t_sent = time.monotonic()
        assert wait_until(lambda: got and got[-1] == float(n - 1), 5.0), got[-5:]
        late = time.monotonic() - t_sent
        print(f"newest after {late:.3f} s; delivered {len(got)} of {n}, dropped {sub_bus.overflow['x_v']}")
        # the newest message came within the queue's depth of consumer time, not after 3000 × 20 ms
        assert late < (QUEUE_DEFAULT + 5) * 0.02 + 1.0, late
        assert len(got) < 200 and sub_bus.overflow["x_v"] + len(got) == sub_bus.received["x_v"]
        assert got == sorted(got)            # what is delivered stays in order
    finally:
        sub_bus.close()
        pub_bus.close()


def test_losing_the_router_and_getting_it_back_is_logged(caplog):
    import logging

    from common.bus import open_router
    from pillars.system.launcher import free_port
    endpoint = f"tcp/127.0.0.1:{free_port()}"
    router = open_router(endpoint)
    bus = Bus(open_client(endpoint, None), "loomo", "planning", Clock())
    try:
        with caplog.at_level(logging.WARNING, logger="pillars.bus"):
            time.sleep(1.0)
            assert bus.router_lost_since is None
            router.close()
            assert wait_until(lambda: bus.router_lost_since is not None, 5.0)
            router = open_router(endpoint)
            assert wait_until(lambda: bus.router_lost_since is None, 15.0)
        text = caplog.text
        assert "planning: lost the Zenoh router" in text and "Zenoh router back after" in text
        assert bus.router_losses == 1
    finally:
        bus.close()
        router.close()
