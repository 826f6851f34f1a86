"""Zenoh transport: one session per process, typed publishers and validating subscribers.

Every service is a Zenoh *client* of one router at an explicit endpoint, multicast scouting off
(environment notes: multicast fails on loopback-only hosts).  `pillars up` runs the router as a Python
session in router mode (no router binary exists here).
"""
from __future__ import annotations

import json
import logging
import threading
import time
from collections import defaultdict, deque
from pathlib import Path
from typing import Callable, Generic, TypeVar

import zenoh

from common import messages as m
from common.clock import Clock
from common.env import env
from common.topics import Topic, topic

log = logging.getLogger("pillars.bus")
QUEUE_DEFAULT = 16                  # samples a subscription holds for a slow consumer; beyond, the oldest is dropped
QUEUE_DEPTH = {"camera": 2}         # 230 kB images: only the newest matter
ROUTER_CHECK = 0.5                  # [s] how often a Bus looks whether its session still has its router
M = TypeVar("M", bound=m.Message)


def zenoh_config(mode: str, connect: list[str] | None = None, listen: list[str] | None = None,
                 auth: dict | None = None, access: dict | None = None,
                 downsampling: list | None = None) -> zenoh.Config:
    """auth: Zenoh's transport/auth/usrpwd section (a client's user/password; a router's dictionary_file);
    access: a router's access_control section, downsampling its rate limits (pillars.system.access)."""
    conf = zenoh.Config()
    conf.insert_json5("mode", json.dumps(mode))
    conf.insert_json5("scouting/multicast/enabled", "false")
    if connect:
        conf.insert_json5("connect/endpoints", json.dumps(list(connect)))
    if listen is not None:
        conf.insert_json5("listen/endpoints", json.dumps(list(listen)))
    elif mode == "client":
        conf.insert_json5("listen/endpoints", "[]")
    if auth:
        conf.insert_json5("transport/auth/usrpwd", json.dumps(auth))
    if access:
        conf.insert_json5("access_control", json.dumps(access))
    if downsampling:
        conf.insert_json5("downsampling", json.dumps(downsampling))
    return conf


def credentials(user: str, directory: str | Path | None = None) -> tuple[str, str] | None:
    """(user, password) from DIR/<user>.cred, DIR = `directory`, else $PILLARS_CREDENTIALS; None when neither
    is set (a development router without authentication).  A set directory without a valid file for `user`
    is an error, never a silent fall-back to no credentials."""
    d = directory if directory is not None else env("PILLARS_CREDENTIALS")
    if d is None:
        return None
    path = Path(d) / f"{user}.cred"
    try:
        text = path.read_text().strip()
    except OSError as e:
        raise ConnectionError(f"no Zenoh credentials for {user!r}: {path}: {e.strerror} "
                              "(write a set with `pillars credentials --out DIR`)") from None
    name, sep, password = text.partition(":")
    if not sep or name != user or not password:
        raise ConnectionError(f"{path} is not one '{user}:password' line")
    return name, password


def open_router(listen: str, dictionary: str | Path | None = None, access: dict | None = None,
                own: tuple[str, str] | None = None, downsampling: list | None = None) -> zenoh.Session:
    """dictionary: the user:password file every client must match (None: no authentication)."""
    auth = None
    if dictionary is not None:
        auth = {"dictionary_file": str(dictionary)}
        if own is not None:
            auth.update(user=own[0], password=own[1])
    return zenoh.open(zenoh_config("router", listen=[listen], auth=auth, access=access, downsampling=downsampling))


def open_client(connect: str, user: str | None, credentials_dir: str | Path | None = None) -> zenoh.Session:
    """A client session as `user` (its credentials: see `credentials`); user None: without credentials (a
    private router without authentication, e.g. replay's)."""
    pair = credentials(user, credentials_dir) if user is not None else None
    auth = {"user": pair[0], "password": pair[1]} if pair else None
    try:
        return zenoh.open(zenoh_config("client", connect=[connect], auth=auth))
    except zenoh.ZError as e:
        hint = f" as {pair[0]!r} (wrong credentials?)" if pair else " (this router may require credentials)"
        raise ConnectionError(f"cannot reach the Zenoh router at {connect}{hint}: {e}") from None


class Latest(Generic[M]):
    """Thread-safe holder of the newest message of one topic (and when it arrived, pipeline time)."""

    def __init__(self):
        self._lock = threading.Lock()
        self._msg: M | None = None
        self._received = 0.0
        self.count = 0

    def set(self, msg: M, received: float) -> None:
        with self._lock:
            self._msg, self._received = msg, received
            self.count += 1

    def get(self) -> M | None:
        with self._lock:
            return self._msg

    def get_with_age(self, now: float) -> tuple[M | None, float]:
        with self._lock:
            if self._msg is None:
                return None, float("inf")
            return self._msg, now - self._msg.header.stamp


class TypedPublisher(Generic[M]):
    def __init__(self, bus: "Bus", t: Topic):
        self.topic = t
        self._bus = bus
        self._pub = bus.session.declare_publisher(t.key(bus.namespace))
        self.seq = 0

    def matched(self) -> bool:
        """Whether some subscriber on the bus would receive a put now (Zenoh's matching status): a test or a
        tool waits on it rather than for a fixed time, which a loaded machine outlasts."""
        return bool(self._pub.matching_status.matching)

    def header(self, stamp: float | None = None, valid: bool = True,
               inputs: dict[str, float] | None = None) -> m.Header:
        return m.Header(stamp=self._bus.clock.now() if stamp is None else stamp, seq=self.seq,
                        source=self._bus.source, frame=self.topic.frame, valid=valid, inputs=inputs or {})

    def put(self, msg: M) -> None:
        if not isinstance(msg, self.topic.model):
            raise TypeError(f"{self.topic.name} carries {self.topic.model.__name__}, not {type(msg).__name__}")
        self._pub.put(m.encode(msg))
        self.seq += 1

    def publish(self, stamp: float | None = None, valid: bool = True, inputs: dict[str, float] | None = None,
                **fields) -> M:
        """Build the message with a fresh header and put it; `inputs`: its provenance (header.inputs)."""
        msg = self.topic.model(header=self.header(stamp, valid, inputs), **fields)
        self.put(msg)
        return msg


class Bus:
    """A service's view of the pipeline: its Zenoh session, its clock and its decode statistics."""

    def __init__(self, session: zenoh.Session, namespace: str, source: str, clock: Clock):
        self.session, self.namespace, self.source, self.clock = session, namespace, source, clock
        self.decode_errors: dict[str, int] = defaultdict(int)
        self.received: dict[str, int] = defaultdict(int)
        self.overflow: dict[str, int] = defaultdict(int)     # decoded, then dropped unread (queue full)
        self._closed = False
        self._subs = []
        self._token = session.liveliness().declare_token(f"{namespace}/@alive/{source}")
        clock.attach(session, namespace, source)     # a driven clock (clock.mode, replay) follows the bus
        self.router_lost_since: float | None = None  # monotonic time the router went away (None: connected)
        self.router_losses = 0
        threading.Thread(target=self._watch_router, daemon=True, name="router-watch").start()

    def _watch_router(self) -> None:
        """Log losing the router and getting it back (the session reconnects by itself, silently)."""
        while not self._closed:
            time.sleep(ROUTER_CHECK)
            try:
                connected = bool(list(self.session.info.routers_zid()))
            except Exception:               # the session is closing
                return
            if not connected and self.router_lost_since is None and not self._closed:
                self.router_lost_since = time.monotonic()
                self.router_losses += 1
                log.warning("%s: lost the Zenoh router: nothing is sent or received until it is back",
                            self.source)
            elif connected and self.router_lost_since is not None:
                log.warning("%s: Zenoh router back after %.1f s", self.source,
                            time.monotonic() - self.router_lost_since)
                self.router_lost_since = None

    def publisher(self, name: str) -> TypedPublisher:
        return TypedPublisher(self, topic(name))

    def subscribe(self, name: str, callback: Callable[[m.Message], None], inline: bool = False) -> None:
        """Decode and validate on Zenoh's receiving thread, then call `callback(msg)` on a thread of this
        subscription.  A malformed payload is logged (rate-limited), counted in `decode_errors` and dropped; the
        service keeps running.  Between the two threads a bounded queue (QUEUE_DEPTH) drops the oldest message
        when the consumer falls behind, counted in `overflow`: zenoh-python's own callback queue is unbounded,
        and a flood grew processes by 40-200 MB and delayed fresh samples by seconds.
        inline: call `callback` on Zenoh's receiving thread itself, for a callback that only stores the message
        (Latest): the hand-over to the subscription's thread cost a thread switch per message (pillars bench
        bus), and a callback that cannot block needs no queue to protect Zenoh's thread from it."""
        t = topic(name)

        def decode(sample: zenoh.Sample):
            payload = sample.payload.to_bytes()
            try:
                msg = m.decode(payload, t.model)
            except m.DecodeError as e:
                self.decode_errors[name] += 1
                n = self.decode_errors[name]
                if n <= 5 or n % 100 == 0:
                    log.error("%s: dropped malformed %s payload #%d (%d bytes): %s",
                              self.source, name, n, len(payload), e)
                return None
            self.received[name] += 1
            return msg

        def deliver(msg) -> None:
            try:
                callback(msg)
            except Exception:  # a consumer bug must not kill the delivering thread silently
                log.exception("%s: handler for %s failed", self.source, name)

        key = t.key(self.namespace)
        if self.clock.mode == "lockstep" or inline:
            # replayed one tick at a time: callbacks on Zenoh's receiving thread keep inputs and clock
            # ticks in the order they were sent (common.clock, pillars.tools.replay)
            def on_sample(sample):
                msg = decode(sample)
                if msg is not None:
                    deliver(msg)
            self._subs.append(self.session.declare_subscriber(key, zenoh.handlers.Callback(on_sample,
                                                                                          indirect=False)))
            return
        queue: deque = deque()
        depth = QUEUE_DEPTH.get(name, QUEUE_DEFAULT)
        ready = threading.Condition()

        def on_sample(sample):
            msg = decode(sample)
            if msg is None:
                return
            with ready:
                if len(queue) >= depth:
                    queue.popleft()
                    self.overflow[name] += 1
                queue.append(msg)
                ready.notify()

        def pump() -> None:
            while True:
                with ready:
                    while not queue and not self._closed:
                        ready.wait(0.5)
                    if self._closed:
                        return
                    msg = queue.popleft()
                deliver(msg)
        threading.Thread(target=pump, daemon=True, name=f"sub-{name}").start()
        self._subs.append(self.session.declare_subscriber(key, zenoh.handlers.Callback(on_sample, indirect=False)))

    def latest(self, name: str, wake: threading.Event | None = None,
               wake_if: Callable[[m.Message], bool] | None = None) -> Latest:
        """The newest message of `name`; with `wake`, each arrival (for which `wake_if`, if given, is true)
        sets it: a loop paced by common.clock.Rate reacts to it (Rate.sleep's wake)."""
        holder: Latest = Latest()

        def store(msg) -> None:
            holder.set(msg, self.clock.now())
            if wake is not None and (wake_if is None or wake_if(msg)):
                wake.set()
        self.subscribe(name, store, inline=True)
        return holder

    def close(self) -> None:
        self._closed = True
        for s in self._subs:
            try:
                s.undeclare()
            except Exception:
                pass
        try:
            self._token.undeclare()
        except Exception:
            pass
        self.session.close()
