"""ClockDriver: the replay's side of common.clock's driven modes, on <namespace>/@clock.

* follow: the replay publishes the time (`publish_time`) and answers time queries; a service started with
  clock.mode "follow" runs on the recording's time (`pillars replay REC.mcap`).
* lockstep: the service's Rate loops tick only when told.  `step` sets the time, names the loops to tick,
  and waits until the service acknowledges on <namespace>/@clock/ack/<source> that it is waiting again, after
  publishing (`pillars replay REC.mcap --service NAME`); `wait_ready` waits until its loops first wait.
"""
from __future__ import annotations

import threading
import time

import msgpack
import zenoh

from common.clock import ACK_KEY, CLOCK_KEY, in_order

TICK_TIMEOUT = 60.0            # wall s for one tick's acknowledgement


class ClockDriver:
    """The replay's side of common.clock's driven modes: publishes the time, answers time queries, and
    (lockstep) waits for the service's acknowledgements."""

    def __init__(self, session, namespace: str, t0: float):
        self.session, self.t, self.seq = session, float(t0), 0
        key = f"{namespace}/{CLOCK_KEY}"
        self._pub = session.declare_publisher(key, congestion_control=zenoh.CongestionControl.BLOCK)
        self._qbl = session.declare_queryable(key, self._on_query)
        self._cond = threading.Condition()
        self.acks: dict[str, dict] = {}
        self._ack_sub = session.declare_subscriber(f"{namespace}/{ACK_KEY}/*", in_order(self._on_ack))

    def _on_query(self, query) -> None:
        query.reply(query.key_expr, msgpack.packb({"t": self.t}))

    def _on_ack(self, sample) -> None:
        source = str(sample.key_expr).rsplit("/", 1)[-1]
        body = msgpack.unpackb(sample.payload.to_bytes())
        with self._cond:
            self.acks[source] = body
            self._cond.notify_all()

    def publish_time(self, t: float) -> None:
        self.t = float(t)
        self._pub.put(msgpack.packb({"t": self.t, "seq": -1, "tick": []}))

    def wait_ready(self, source: str, loops: set[str], timeout: float, alive=lambda: True) -> bool:
        deadline = time.monotonic() + timeout
        with self._cond:
            while time.monotonic() < deadline and alive():
                a = self.acks.get(source)
                if a is not None and loops <= set(a.get("waiting", ())):
                    return True
                self._cond.wait(0.1)
        return False

    def step(self, t: float, tick: list[str], source: str, timeout: float = TICK_TIMEOUT,
             alive=lambda: True) -> bool:
        """Set the time to t, tick the named loops, wait until the service acknowledges."""
        self.seq += 1
        self.t = max(self.t, float(t))
        seq = self.seq
        self._pub.put(msgpack.packb({"t": self.t, "seq": seq, "tick": list(tick)}))
        deadline = time.monotonic() + timeout
        with self._cond:
            while time.monotonic() < deadline:
                a = self.acks.get(source)
                if a is not None and a.get("seq") == seq:
                    return True
                if not alive():
                    return False
                self._cond.wait(0.05)
        return False

    def close(self) -> None:
        for x in (self._ack_sub, self._qbl, self._pub):
            try:
                x.undeclare()
            except Exception:
                pass
