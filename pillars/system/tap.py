"""A passive Zenoh subscriber that keeps decoded messages of selected topics in memory.

`pillars run` uses it to draw the planned paths and obstacles of a run; it touches nothing it listens to.
"""
from __future__ import annotations

import threading
import time
from collections import defaultdict

import msgpack

from common import messages as m
from common.bus import Bus, open_client
from common.clock import STATS_KEY, Clock

TAP_TOPICS = ("x_v", "map_obj", "t_obj", "path", "control_cmds", "p_obj", "bboxes", "x_imu")


class BusTap:
    def __init__(self, endpoint: str, namespace: str, clock: Clock, topics=TAP_TOPICS, max_per_topic: int = 20000):
        self.bus = Bus(open_client(endpoint), namespace, "pillars_tap", clock)
        self.messages: dict[str, list[m.Message]] = defaultdict(list)
        self._lock = threading.Lock()
        self._max = max_per_topic
        for name in topics:
            self.bus.subscribe(name, self._keeper(name))
        self.stats: dict[str, dict] = {}       # process -> its newest @stats body (common.runtime)
        self._stats_sub = self.bus.session.declare_subscriber(f"{namespace}/{STATS_KEY}/*", self._on_stats)

    def _on_stats(self, sample) -> None:
        try:
            body = msgpack.unpackb(sample.payload.to_bytes())
            process = str(sample.key_expr).rsplit("/", 1)[-1]
        except Exception:
            return
        with self._lock:
            self.stats[process] = body

    def wait_final_stats(self, timeout: float = 2.0) -> None:
        """Wait until every process that published @stats has sent its final one (or `timeout` wall s)."""
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            with self._lock:
                if all(b.get("final") for b in self.stats.values()):
                    return
            time.sleep(0.02)

    def _keeper(self, name):
        def keep(msg):
            with self._lock:
                lst = self.messages[name]
                if len(lst) < self._max:
                    lst.append(msg)
        return keep

    def snapshot(self) -> dict[str, list[m.Message]]:
        with self._lock:
            return {k: list(v) for k, v in self.messages.items()}

    def close(self) -> None:
        try:
            self._stats_sub.undeclare()
        except Exception:
            pass
        self.bus.close()
