"""Bus hop latency: the typed bus (common.bus) against raw Zenoh, peer-to-peer Zenoh and plain TCP.

One hop, one way: a sender and a receiver in this process on two sessions (two sockets), the router a separate
process as in a deployment; the latency is the receiver's callback time minus the time before the put.  Each transport carries the same three payloads (x_v: a small message; path: 50 points;
camera: one 320 x 240 BGR image), back to back (the next ping when the pong is in) and paced (20 Hz, as the
pipeline runs).  Transports:
* typed: Bus.publisher(...).put(model) -> the router -> Bus.latest(...) (decode and validation on Zenoh's
  receiving thread: what a pillar's Latest holders see), echoed the same way;
* typed_queued: the same through Bus.subscribe(...) with its queue and thread (a callback that may block);
* zenoh: raw bytes, session.put -> the router -> declare_subscriber's callback, echoed as bytes;
* p2p: raw bytes between two peer-mode sessions connected directly (no router);
* tcp: raw bytes over one loopback TCP connection (length-prefixed).
The router is a separate process (pillars.system.router), as in a deployment.  Times are wall time of the
pinging thread (perf_counter); on a loaded machine the p99 mostly measures preemption.
"""
from __future__ import annotations

import json
import socket
import struct
import subprocess
import sys
import threading
import time

import numpy as np

TRANSPORTS = ("typed", "typed_queued", "zenoh", "p2p", "tcp")
PAYLOADS = ("x_v", "path", "camera")
PING = "bench/hop"


def add_arguments(p) -> None:
    p.add_argument("--count", type=int, default=300, help="round trips per case back to back")
    p.add_argument("--paced", type=int, default=100, help="round trips per case at --rate")
    p.add_argument("--rate", type=float, default=20.0, help="paced round trips per second")
    p.add_argument("--transports", nargs="+", default=list(TRANSPORTS), choices=TRANSPORTS)
    p.add_argument("--payloads", nargs="+", default=list(PAYLOADS), choices=PAYLOADS)
    p.add_argument("--json", help="also write the figures to this JSON file")


def sample_message(name: str):
    """The benchmark's message of each payload kind (common.messages models)."""
    from common import messages as m
    h = m.Header(stamp=1000.0, seq=0, source="bench", frame="camera" if name == "camera" else "world",
                 inputs={"x_imu": 999.95})
    if name == "x_v":
        return m.XV(header=h, x=1.0, y=-0.5, theta=0.3, v=0.25, w=0.05)
    if name == "path":
        return m.Path(header=h, status="rrt", goal_x=3.0, goal_y=1.0,
                      points=[m.PathPoint(x=0.05 * k, y=0.01 * k, theta=0.2, v=0.25, t=0.25 * k) for k in range(50)])
    if name == "camera":
        return m.Camera(header=h, width=320, height=240, encoding="bgr8", data=bytes(320 * 240 * 3))
    raise KeyError(name)


# ---- one hop ---------------------------------------------------------------------------------------------
class _Hop:
    """A sender and a receiver in this process on separate sessions (or sockets): `send()` one message and
    `wait()` until the receiver's callback has it; `arrived` is perf_counter at the callback."""

    def __init__(self):
        self.got = threading.Event()
        self.arrived = 0.0
        self.closers: list = []

    def received(self, *_args) -> None:
        self.arrived = time.perf_counter()
        self.got.set()

    def close(self) -> None:
        for c in self.closers:
            try:
                c()
            except Exception:
                pass


def _hop(transport: str, payload: str, router: str) -> tuple[_Hop, callable]:
    from common import messages as m
    msg = sample_message(payload)
    data = m.encode(msg)
    hop = _Hop()
    if transport == "tcp":
        srv = socket.create_server(("127.0.0.1", 0))
        tx = socket.create_connection(srv.getsockname())
        rx, _ = srv.accept()
        srv.close()
        for sk in (tx, rx):
            sk.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
        f = rx.makefile("rb")

        def read_loop():
            while True:
                head = f.read(4)
                if len(head) < 4:
                    return
                f.read(struct.unpack("<I", head)[0])
                hop.received()
        threading.Thread(target=read_loop, daemon=True).start()
        frame = struct.pack("<I", len(data)) + data
        hop.closers = [tx.close, rx.close]
        return hop, lambda: tx.sendall(frame)
    import zenoh

    from common.bus import Bus, open_client, zenoh_config
    from common.clock import Clock
    from pillars.system.launcher import free_port
    if transport in ("typed", "typed_queued"):
        tx = Bus(open_client(router, None), "bench", "bench_tx", Clock())
        rx = Bus(open_client(router, None), "bench", "bench_rx", Clock())
        pub = tx.publisher(payload)
        rx.subscribe(payload, hop.received, inline=transport == "typed")
        _wait_matched(pub.matched)
        hop.closers = [tx.close, rx.close]
        return hop, lambda: pub.put(msg)
    if transport == "p2p":
        ep = f"tcp/127.0.0.1:{free_port()}"
        rx_s = zenoh.open(zenoh_config("peer", listen=[ep]))
        tx_s = zenoh.open(zenoh_config("peer", connect=[ep], listen=[]))
    else:
        rx_s, tx_s = open_client(router, None), open_client(router, None)
    sub = rx_s.declare_subscriber(PING, lambda sample: (sample.payload.to_bytes(), hop.received()))
    zp = tx_s.declare_publisher(PING)
    _wait_matched(lambda: bool(zp.matching_status.matching))
    hop.closers = [sub.undeclare, tx_s.close, rx_s.close]
    return hop, lambda: zp.put(data)


def _one_way(hop: _Hop, send, n: int, period: float) -> np.ndarray:
    """n messages, each after the previous one arrived (period 0) or on a grid of `period`; latencies [s]."""
    out = np.empty(n)
    next_at = time.perf_counter()
    for k in range(-5, n):                       # 5 warm-up messages
        if period > 0:
            next_at += period
            time.sleep(max(0.0, next_at - time.perf_counter()))
        hop.got.clear()
        t0 = time.perf_counter()
        send()
        if not hop.got.wait(5.0):
            raise TimeoutError("a message did not arrive within 5 s")
        if k >= 0:
            out[k] = hop.arrived - t0
    return out


def _case(transport: str, payload: str, router: str, counts: tuple[int, int], period: float) -> dict:
    hop, send = _hop(transport, payload, router)
    try:
        return {"back_to_back": _one_way(hop, send, counts[0], 0.0), "paced": _one_way(hop, send, counts[1], period)}
    finally:
        hop.close()


def _wait_matched(matched, timeout: float = 10.0) -> None:
    t_end = time.monotonic() + timeout
    while not matched():
        if time.monotonic() > t_end:
            raise TimeoutError("the echo process's subscriber never matched")
        time.sleep(0.02)
    time.sleep(0.1)


def run(a) -> int:
    from pillars.system.launcher import free_port
    router = f"tcp/127.0.0.1:{free_port()}"
    rp = subprocess.Popen([sys.executable, "-m", "pillars.system.router", "--listen", router],
                          stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    time.sleep(1.0)
    rows = []
    try:
        for payload in a.payloads:
            for transport in a.transports:
                r = _case(transport, payload, router, (a.count, a.paced), 1.0 / a.rate)
                for mode, v in r.items():
                    rows.append({"payload": payload, "transport": transport, "mode": mode, "n": len(v),
                                 "p50_ms": float(np.percentile(v, 50) * 1e3),
                                 "p99_ms": float(np.percentile(v, 99) * 1e3)})
                print(f"  {payload:<7} {transport:<6} " + "  ".join(
                    f"{row['mode']}: p50 {row['p50_ms']:.3f} ms p99 {row['p99_ms']:.3f} ms"
                    for row in rows if row["payload"] == payload and row["transport"] == transport), flush=True)
    finally:
        rp.terminate()
        rp.wait(timeout=10)
    print(format_table(rows))
    if a.json:
        with open(a.json, "w") as f:
            json.dump(rows, f, indent=1)
    return 0


def format_table(rows: list[dict]) -> str:
    by = {(r["payload"], r["transport"], r["mode"]): r for r in rows}
    lines = ["| payload | mode | " + " | ".join(f"{t} p50 / p99 [ms]" for t in TRANSPORTS) + " | typed / zenoh (p50) |",
             "|---|---|" + "---|" * (len(TRANSPORTS) + 1)]
    for payload in PAYLOADS:
        for mode in ("back_to_back", "paced"):
            cells = []
            for t in TRANSPORTS:
                r = by.get((payload, t, mode))
                cells.append(f"{r['p50_ms']:.3f} / {r['p99_ms']:.3f}" if r else "–")
            ty, ze = by.get((payload, "typed", mode)), by.get((payload, "zenoh", mode))
            ratio = f"{ty['p50_ms'] / ze['p50_ms']:.2f}x" if ty and ze and ze["p50_ms"] > 0 else "–"
            if any(c != "–" for c in cells):
                lines.append(f"| {payload} | {mode} | " + " | ".join(cells) + f" | {ratio} |")
    return "\n".join(lines)
