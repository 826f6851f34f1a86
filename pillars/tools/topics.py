"""Topic tools on a live bus: `pillars topics`, `pillars echo KEY`, `pillars hz KEY`.

* topics: every Table 1 key with its measured rate and the process that publishes it (header.source of
  the messages seen), plus the processes alive on the bus (Zenoh liveliness tokens <namespace>/@alive/*).
* echo: each message decoded and validated, one JSON line per message (bytes shown as their length
  unless --bytes); a malformed payload prints a JSON line with "error".
* hz: the rate of one key, every second: count, mean rate, min / max / std of the period.
"""
from __future__ import annotations

import json
import math
import statistics
import threading
import time
from collections import defaultdict

import msgpack

from common import messages as m
from common.topics import TOPICS, topic
from pillars.system.access import OBSERVER


def _name(key: str) -> str:
    return key.rsplit("/", 1)[-1]


def alive(session, namespace: str, timeout: float = 1.0) -> list[str]:
    """Processes with a liveliness token on the bus."""
    out = []
    for reply in session.liveliness().get(f"{namespace}/@alive/*", timeout=timeout):
        if reply.ok is not None:
            out.append(str(reply.ok.key_expr).rsplit("/", 1)[-1])
    return sorted(set(out))


class RateMeter:
    """Arrival times (wall) and publishers of the samples of some keys."""

    def __init__(self, session, namespace: str, names=None):
        self.times: dict[str, list[float]] = defaultdict(list)
        self.sources: dict[str, set[str]] = defaultdict(set)
        self.bytes: dict[str, int] = defaultdict(int)
        self._lock = threading.Lock()
        self._subs = [session.declare_subscriber(TOPICS[n].key(namespace), self._keeper(n))
                      for n in (names or TOPICS)]

    def _keeper(self, name: str):
        def keep(sample) -> None:
            t = time.monotonic()
            data = sample.payload.to_bytes()
            try:
                src = msgpack.unpackb(data, raw=False)["header"]["source"]
            except Exception:
                src = "?"
            with self._lock:
                self.times[name].append(t)
                self.sources[name].add(str(src))
                self.bytes[name] += len(data)
        return keep

    def rate(self, name: str, window: float) -> float:
        with self._lock:
            ts = list(self.times.get(name, ()))
        if len(ts) >= 2:
            return (len(ts) - 1) / max(ts[-1] - ts[0], 1e-9)
        return len(ts) / window if window > 0 else 0.0

    def close(self) -> None:
        for s in self._subs:
            s.undeclare()


def topics_table(session, namespace: str, duration: float = 2.0) -> list[dict]:
    meter = RateMeter(session, namespace)
    time.sleep(duration)
    meter.close()
    procs = set(alive(session, namespace))
    rows = []
    for t in TOPICS.values():
        srcs = sorted(meter.sources.get(t.name, ()))
        rows.append({"key": t.key(namespace), "n": len(meter.times.get(t.name, ())),
                     "hz": meter.rate(t.name, duration), "nominal_hz": t.nominal_hz,
                     "publishers": srcs, "expected_publisher": t.publisher,
                     "publisher_alive": t.publisher in procs or any(s in procs for s in srcs)})
    return rows


def to_json(msg: m.Message, full_bytes: bool = False) -> str:
    def default(o):
        if isinstance(o, (bytes, bytearray)):
            return o.hex() if full_bytes else {"bytes": len(o)}
        raise TypeError(type(o).__name__)
    return json.dumps(msg.model_dump(mode="python"), default=default, separators=(",", ":"))


# ---- CLI ---------------------------------------------------------------------------------------------------
def _session(a):
    from common.bus import open_client
    from common.runtime import resolve_config, resolve_endpoint
    cfg = resolve_config(a.config)
    endpoint = resolve_endpoint(a.connect, cfg)
    return open_client(endpoint, OBSERVER), cfg.namespace


def session_or_status(a, command: str):
    """(session, namespace) for a live command, or its exit status 3 after a clear message (no router)."""
    try:
        return _session(a)
    except ConnectionError as e:
        print(f"pillars {command}: {e}")
        return 3


def _cmd_topics(a) -> int:
    opened = session_or_status(a, "topics")
    if isinstance(opened, int):
        return opened
    session, ns = opened
    try:
        rows = topics_table(session, ns, a.duration)
        procs = alive(session, ns)
    finally:
        session.close()
    print(f"{'key':<22} {'Hz':>7} {'nominal':>7}  publisher")
    for r in rows:
        pub = ", ".join(r["publishers"]) if r["publishers"] else f"({r['expected_publisher']}: silent)"
        print(f"{r['key']:<22} {r['hz']:>7.2f} {r['nominal_hz']:>7.2f}  {pub}")
    print("alive: " + (", ".join(procs) if procs else "(no process)"))
    return 0


def _key_session(a, command: str):
    """(topic, session, namespace) for a command on one key, or the exit status after a clear message:
    2 for an unknown key, 3 when the router cannot be reached."""
    try:
        t = topic(_name(a.key))
        session, ns = _session(a)
    except (KeyError, ConnectionError) as e:
        print(f"pillars {command}: {e.args[0] if isinstance(e, KeyError) else e}")
        return 2 if isinstance(e, KeyError) else 3
    return t, session, ns


def _cmd_echo(a) -> int:
    opened = _key_session(a, "echo")
    if isinstance(opened, int):
        return opened
    t, session, ns = opened
    done = threading.Event()
    lock = threading.Lock()
    count = [0]

    def on_sample(sample) -> None:
        try:
            line = to_json(m.decode(sample.payload.to_bytes(), t.model), a.bytes)
        except m.DecodeError as e:
            line = json.dumps({"error": str(e)})
        with lock:
            if done.is_set():
                return
            print(line, flush=True)
            count[0] += 1
            if a.count and count[0] >= a.count:
                done.set()

    sub = session.declare_subscriber(t.key(ns), on_sample)
    try:
        done.wait(a.duration if a.duration else None)
    except KeyboardInterrupt:
        pass
    finally:
        sub.undeclare()
        session.close()
    return 0


def hz_lines(times: list[float]) -> str:
    if len(times) < 2:
        return f"{len(times)} message(s)"
    periods = [b - a for a, b in zip(times, times[1:])]
    mean = statistics.fmean(periods)
    std = statistics.pstdev(periods) if len(periods) > 1 else 0.0
    return (f"rate {1.0 / mean:.2f} Hz  ({len(times)} msgs)  period min {min(periods) * 1e3:.1f} ms "
            f"max {max(periods) * 1e3:.1f} ms std {std * 1e3:.1f} ms")


def _cmd_hz(a) -> int:
    opened = _key_session(a, "hz")
    if isinstance(opened, int):
        return opened
    t, session, ns = opened
    meter = RateMeter(session, ns, [t.name])
    t_end = time.monotonic() + a.duration if a.duration else math.inf
    try:
        while time.monotonic() < t_end:
            time.sleep(min(a.window, max(0.0, t_end - time.monotonic())))
            with meter._lock:
                ts = list(meter.times.get(t.name, ()))[-int(1000):]
            print(f"{t.key(ns)}: {hz_lines(ts)}", flush=True)
    except KeyboardInterrupt:
        pass
    finally:
        meter.close()
        session.close()
    return 0


def register(sub) -> None:
    from common.runtime import add_deployment_arguments as common_args

    p = sub.add_parser("topics", help="each key with its live rate and publisher; processes alive")
    common_args(p)
    p.add_argument("--duration", type=float, default=2.0, help="seconds to measure rates")
    p.set_defaults(fn=_cmd_topics)

    p = sub.add_parser("echo", help="print one key's messages, decoded, one JSON line each")
    p.add_argument("key", help="Table 1 name or key, e.g. x_v or loomo/x_v")
    common_args(p)
    p.add_argument("-n", "--count", type=int, default=0, help="stop after N messages")
    p.add_argument("--duration", type=float, default=0.0, help="stop after this many seconds")
    p.add_argument("--bytes", action="store_true", help="print binary fields in hex (default: their length)")
    p.set_defaults(fn=_cmd_echo)

    p = sub.add_parser("hz", help="measure one key's rate")
    p.add_argument("key")
    common_args(p)
    p.add_argument("--window", type=float, default=1.0, help="seconds between reports")
    p.add_argument("--duration", type=float, default=0.0, help="stop after this many seconds")
    p.set_defaults(fn=_cmd_hz)
