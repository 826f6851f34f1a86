"""The sockets of the Loomo protocol: the PC-side client (gateway) and the robot-side server (simulated Loomo).

Frames and their codec are in common.loomo.frames; here only connections, reconnection and framing of the
byte stream into whole frames (FrameReader) on each port.
"""
from __future__ import annotations

import fcntl
import logging
import select
import socket
import struct
import termios
import threading
import time
from typing import Callable, NamedTuple

from common.loomo.frames import FrameReader

log = logging.getLogger("pillars.loomo")

# Linux: the kernel stamps each received segment (CLOCK_REALTIME); read back with recvmsg (Python does not name it)
SO_TIMESTAMPNS = getattr(socket, "SO_TIMESTAMPNS", 35)
DIRECT_POLL = 0.1     # [s] a direct (lock-step) read or send looks at its stop event this often

# ---- sockets -------------------------------------------------------------------------------------------------
def _configure(sock: socket.socket, timeout: float) -> None:
    sock.settimeout(timeout)
    sock.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)   # small float frames must not wait for Nagle
    sock.setsockopt(socket.SOL_SOCKET, socket.SO_KEEPALIVE, 1)   # notice a robot that vanished without FIN


def _close(sock: socket.socket | None) -> None:
    if sock is None:
        return
    try:
        sock.shutdown(socket.SHUT_RDWR)   # also wakes a thread blocked in recv() on it
    except OSError:
        pass
    try:
        sock.close()
    except OSError:
        pass


class ProtocolClient:
    """PC side of one port: connects to host:port, reconnects with exponential back-off, logs every change.

    For a robot -> PC port give `frame_size` and `on_frame(frame_bytes)`; it is called on this client's thread
    with whole frames only.  For a PC -> robot port use `send(frame)`; the receive loop still runs so a
    closed connection is noticed at once (bytes the robot sends there are counted and discarded)."""

    def __init__(self, host: str, port: int, name: str, *, frame_size: int = 0,
                 on_frame: Callable[[bytes], None] | None = None,
                 on_connect: Callable[[], None] | None = None,
                 reconnect_min: float = 0.2, reconnect_max: float = 5.0,
                 connect_timeout: float = 2.0, io_timeout: float = 1.0, logger: logging.Logger | None = None,
                 frame_check=None):
        if reconnect_min <= 0 or reconnect_max < reconnect_min:
            raise ValueError("need 0 < reconnect_min <= reconnect_max")
        self.host, self.port, self.name = host, port, name
        self.frame_size, self.on_frame, self.on_connect = frame_size, on_frame, on_connect
        self.reconnect_min, self.reconnect_max = reconnect_min, reconnect_max
        self.connect_timeout, self.io_timeout = connect_timeout, io_timeout
        self.log = logger or log
        self.connects = 0
        self.disconnects = 0
        self.unexpected_bytes = 0
        # frame_check: a plausibility check with __call__(frame), pair(a, b) and reset() (frames.StatePlausibility):
        # implausible frames are dropped and the frame boundary found again (FrameReader)
        self.frame_check = frame_check
        self._reader = (FrameReader(frame_size, frame_check, frame_check.pair if frame_check else None)
                        if frame_size else None)
        self._resyncs_logged = 0
        self._sock: socket.socket | None = None
        self._send_lock = threading.Lock()
        self._stop = threading.Event()
        self._connected = threading.Event()
        self._thread = threading.Thread(target=self._loop, name=f"loomo-client-{name}", daemon=True)

    def start(self) -> "ProtocolClient":
        self._thread.start()
        return self

    @property
    def connected(self) -> bool:
        return self._connected.is_set()

    @property
    def resyncs(self) -> int:
        """Times the frame boundary was found again after implausible frames (frame_check)."""
        return self._reader.resyncs if self._reader is not None else 0

    def wait_connected(self, timeout: float) -> bool:
        return self._connected.wait(timeout)

    def send(self, frame: bytes) -> bool:
        """Send one whole frame; False when not connected.  A send that fails part-way closes the connection
        (the next one starts framing afresh), so the robot never sees a torn frame followed by good ones."""
        with self._send_lock:
            sock = self._sock
            if sock is None:
                return False
            try:
                sock.sendall(frame)
                return True
            except OSError as e:
                self.log.warning("%s (%s:%d): send failed: %s; reconnecting", self.name, self.host, self.port, e)
                _close(sock)
                return False

    def close(self) -> None:
        self._stop.set()
        with self._send_lock:
            _close(self._sock)
        self._thread.join(timeout=3.0)

    def close_gracefully(self) -> None:
        """Close after what was sent has left (FIN, not RST): used for the final (0, 0) command."""
        self._stop.set()
        with self._send_lock:
            sock = self._sock
            if sock is not None:
                try:
                    sock.shutdown(socket.SHUT_WR)
                except OSError:
                    pass
        self._thread.join(timeout=3.0)
        with self._send_lock:
            _close(self._sock)

    def _loop(self) -> None:
        delay = self.reconnect_min
        failures = 0
        lost_at: float | None = None
        while not self._stop.is_set():
            try:
                sock = socket.create_connection((self.host, self.port), timeout=self.connect_timeout)
            except OSError as e:
                failures += 1
                if failures == 1:
                    self.log.warning("%s: cannot connect to %s:%d (%s); retrying with back-off %.1f..%.1f s",
                                     self.name, self.host, self.port, e, self.reconnect_min, self.reconnect_max)
                else:
                    self.log.debug("%s: connect attempt %d failed: %s", self.name, failures, e)
                if self._stop.wait(delay):
                    break
                delay = min(2.0 * delay, self.reconnect_max)
                continue
            _configure(sock, self.io_timeout)
            if self._reader is not None:
                self._reader.reset()          # framing starts afresh on every connection
            if self.frame_check is not None:
                self.frame_check.reset()
            with self._send_lock:
                self._sock = sock
            self.connects += 1
            if lost_at is None and self.connects == 1:
                self.log.info("%s: connected to %s:%d", self.name, self.host, self.port)
            else:
                self.log.info("%s: reconnected to %s:%d after %.1f s (%d failed attempts)", self.name, self.host,
                              self.port, time.monotonic() - (lost_at or time.monotonic()), failures)
            failures, delay = 0, self.reconnect_min
            self._connected.set()
            if self.on_connect is not None:
                try:
                    self.on_connect()
                except Exception:
                    self.log.exception("%s: on_connect handler failed", self.name)
            reason = self._receive(sock)
            self._connected.clear()
            with self._send_lock:
                self._sock = None
            _close(sock)
            if self._stop.is_set():
                break
            self.disconnects += 1
            lost_at = time.monotonic()
            self.log.warning("%s: connection to %s:%d lost (%s); reconnecting", self.name, self.host, self.port,
                             reason)
            if self._stop.wait(delay):
                break

    def _receive(self, sock: socket.socket) -> str:
        while not self._stop.is_set():
            try:
                data = sock.recv(1 << 16)
            except socket.timeout:
                continue
            except OSError as e:
                return str(e)
            if not data:
                return "closed by the robot"
            if self._reader is None:
                self.unexpected_bytes += len(data)
                continue
            frames = self._reader.feed(data)
            if self._reader.resyncs > self._resyncs_logged:
                self._resyncs_logged = self._reader.resyncs
                self.log.warning("%s: frame boundary lost (%d implausible frames dropped so far): resynchronised, "
                                 "%d bytes skipped (resync %d)", self.name, self._reader.rejected,
                                 self._reader.skipped_bytes, self._reader.resyncs)
            for frame in frames:
                if self.on_frame is not None:
                    try:
                        self.on_frame(frame)
                    except Exception:   # a consumer bug must not kill the connection thread
                        self.log.exception("%s: frame handler failed", self.name)
        return "stopped"


class _ServerConn:
    """One accepted client of a ProtocolServer: a reader thread, and for robot -> PC ports a writer thread
    with a one-frame mailbox (a newer frame replaces an unsent one: a slow reader loses frames, never gets a
    torn one, and never blocks the caller)."""

    def __init__(self, server: "ProtocolServer", sock: socket.socket, addr):
        self.server, self.sock, self.addr = server, sock, addr
        self.active = time.monotonic()      # last whole frame received or sent (wall clock): the takeover rule
        self.closed = threading.Event()
        self._cv = threading.Condition()
        self._pending: bytes | None = None
        self.reader = FrameReader(server.frame_size) if server.frame_size else None
        if server.send_buffer:
            # the kernel then holds about one frame: a slow reader falls behind in the mailbox (which drops
            # old frames), not in megabytes of socket buffer (158 images, 16 s, queued before)
            sock.setsockopt(socket.SOL_SOCKET, socket.SO_SNDBUF, server.send_buffer)
        if server.direct:
            sock.setsockopt(socket.SOL_SOCKET, SO_TIMESTAMPNS, 1)
            self._threads = []               # the caller's thread reads and sends (ProtocolServer.read_once/send_direct)
            return
        self._threads = [threading.Thread(target=self._read_loop, name=f"loomo-srv-{server.name}-rx", daemon=True)]
        if server.transmit:
            self._threads.append(threading.Thread(target=self._write_loop, name=f"loomo-srv-{server.name}-tx",
                                                  daemon=True))

    def start(self) -> None:
        for t in self._threads:
            t.start()

    def post(self, frame: bytes) -> None:
        with self._cv:
            if self._pending is not None:
                self.server.frames_dropped += 1
            self._pending = frame
            self._cv.notify()

    def close(self, reason: str) -> None:
        if self.closed.is_set():
            return
        self.closed.set()
        with self._cv:
            self._cv.notify_all()
        _close(self.sock)
        self.server._on_conn_closed(self, reason)

    def _write_loop(self) -> None:
        while not self.closed.is_set():
            with self._cv:
                while self._pending is None and not self.closed.is_set():
                    self._cv.wait(0.5)
                frame, self._pending = self._pending, None
            if frame is None:
                continue
            try:
                self.sock.sendall(frame)   # whole frame or the client is dropped: never a torn frame
                self.server.frames_sent += 1
                self.active = time.monotonic()
            except OSError as e:
                self.close(f"send failed: {e}")
                return

    def read_once(self, n: int, stop: threading.Event) -> "DirectRead | None":
        """One recv() of at most n bytes, as the robot app reads: blocks until data come (no timeout), the
        connection ends, or `stop`.  None when it ended or stopped."""
        while not (self.closed.is_set() or stop.is_set()):
            try:
                readable, _, _ = select.select([self.sock], [], [], DIRECT_POLL)
            except (OSError, ValueError):
                self.close("socket closed")
                return None
            if not readable:
                continue
            try:
                data, anc, _flags, _addr = self.sock.recvmsg(n, socket.CMSG_SPACE(16))
            except (socket.timeout, BlockingIOError):
                continue
            except OSError as e:
                self.close(str(e))
                return None
            if not data:
                self.close("closed by the client")
                return None
            t_read = time.time()
            t_arrival = t_read
            for level, kind, payload in anc:
                if level == socket.SOL_SOCKET and kind == SO_TIMESTAMPNS and len(payload) >= 16:
                    sec, ns = struct.unpack("qq", payload[:16])
                    t_arrival = sec + 1e-9 * ns
            self.active = time.monotonic()
            try:    # (a MSG_PEEK recv on a socket with a timeout would first wait that long for data)
                queued = struct.unpack("i", fcntl.ioctl(self.sock.fileno(), termios.FIONREAD, b"\0\0\0\0"))[0]
            except OSError:
                queued = 0
            return DirectRead(data, max(0.0, t_read - t_arrival), queued)
        return None

    def send_direct(self, frame: bytes, stop: threading.Event) -> bool:
        """Send the whole frame on the caller's thread, as the robot app does: no send timeout (a reader that
        does not read blocks the sender), stopped only by `stop` or the connection's end."""
        view, sent = memoryview(frame), 0
        while sent < len(frame):
            if self.closed.is_set() or stop.is_set():
                return False
            try:
                _, writable, _ = select.select([], [self.sock], [], DIRECT_POLL)
                if writable:
                    sent += self.sock.send(view[sent:])
            except (socket.timeout, BlockingIOError):
                continue
            except (OSError, ValueError) as e:
                self.close(f"send failed: {e}")
                return False
        self.server.frames_sent += 1
        self.active = time.monotonic()
        return True

    def _read_loop(self) -> None:
        while not self.closed.is_set():
            try:
                data = self.sock.recv(1 << 16)
            except socket.timeout:
                continue
            except OSError as e:
                self.close(str(e))
                return
            if not data:
                self.close("closed by the client")
                return
            if self.reader is None:
                self.server.unexpected_bytes += len(data)
                continue
            for frame in self.reader.feed(data):
                self.active = time.monotonic()
                if self.server.on_frame is not None:
                    try:
                        self.server.on_frame(frame)
                    except Exception:
                        self.server.log.exception("%s: frame handler failed", self.server.name)


class DirectRead(NamedTuple):
    """One recv() of a direct (lock-step) server: the bytes, how long they had waited in the socket [wall s],
    and the bytes still queued behind them (a backlog: > 0 means what was read is not the newest)."""
    data: bytes
    waited: float
    queued: int


class ProtocolServer:
    """Robot side of one port: one client at a time.  A new client replaces (closes) the previous one, as the
    original robot's SocketServer does, unless `takeover_idle` is set and the previous one is still active (a
    whole frame received, or sent to it, within takeover_idle wall seconds): then the newcomer is refused (closed
    at once, counted in `refused`, logged).  A client that reconnected over and over used to hold the command
    port 87 % of the time against the gateway; a gateway that froze or vanished is idle and is replaced.

    Robot -> PC port (`transmit=True`): `send(frame)` hands the frame to the client's writer thread and returns
    at once (False when no client: the frame is simply skipped).  PC -> robot port: give `frame_size` and
    `on_frame(frame_bytes)`, called on the reader thread with whole frames only.  `on_disconnect(reason)` is
    called whenever the current client goes away (also when a newer client replaces it).

    `direct=True` (the lock-step robot app): no connection threads; the caller reads with read_once() (one
    recv(), blocking, as the app's single recv() per read) and sends with send_direct() (blocking, no send
    timeout).  `send_buffer` [bytes] bounds the kernel's send buffer of each client."""

    def __init__(self, host: str, port: int, name: str, *, transmit: bool, frame_size: int = 0,
                 on_frame: Callable[[bytes], None] | None = None,
                 on_connect: Callable[[], None] | None = None,
                 on_disconnect: Callable[[str], None] | None = None,
                 io_timeout: float = 2.0, takeover_idle: float | None = None,
                 direct: bool = False, send_buffer: int = 0, logger: logging.Logger | None = None):
        if not transmit and frame_size <= 0 and not direct:
            raise ValueError("a receiving port needs its frame size")
        self.host, self.port, self.name, self.transmit = host, port, name, transmit
        self.frame_size = 0 if transmit else frame_size
        self.on_frame, self.on_connect, self.on_disconnect = on_frame, on_connect, on_disconnect
        self.io_timeout = io_timeout
        if takeover_idle is not None and not takeover_idle > 0:
            raise ValueError("takeover_idle must be > 0 (or None: a new client always replaces the old)")
        self.takeover_idle = takeover_idle
        self.direct, self.send_buffer = direct, int(send_buffer)
        self.log = logger or log
        self.accepts = 0
        self.refused = 0
        self.frames_sent = 0
        self.frames_dropped = 0
        self.unexpected_bytes = 0
        self._lock = threading.Lock()
        self._conn: _ServerConn | None = None
        self._closed = threading.Event()
        self._listener: socket.socket | None = None
        self._thread: threading.Thread | None = None

    def start(self) -> "ProtocolServer":
        """Bind and listen (raises OSError if the port is taken), then accept on a thread."""
        ls = socket.socket(socket.AF_INET, socket.SOCK_STREAM)
        ls.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        try:
            ls.bind((self.host, self.port))
            ls.listen(5)
        except OSError:
            ls.close()
            raise
        ls.settimeout(0.2)   # lets the accept loop notice close()
        self._listener = ls
        self._thread = threading.Thread(target=self._accept_loop, name=f"loomo-srv-{self.name}", daemon=True)
        self._thread.start()
        return self

    @property
    def connected(self) -> bool:
        with self._lock:
            return self._conn is not None

    def send(self, frame: bytes) -> bool:
        with self._lock:
            conn = self._conn
        if conn is None:
            return False
        if self.direct:
            raise RuntimeError(f"{self.name}: a direct server sends with send_direct()")
        conn.post(frame)
        return True

    def send_direct(self, frame: bytes, stop: threading.Event) -> bool:
        """Direct servers: send the frame to the current client on this thread (blocking); False: no client,
        it went away, or `stop`."""
        with self._lock:
            conn = self._conn
        return conn is not None and conn.send_direct(frame, stop)

    def read_once(self, n: int, stop: threading.Event) -> DirectRead | None:
        """Direct servers: one recv() of at most n bytes from the current client, blocking; None: no client,
        it went away, or `stop`."""
        with self._lock:
            conn = self._conn
        return None if conn is None else conn.read_once(n, stop)

    def close(self) -> None:
        self._closed.set()
        if self._listener is not None:
            try:
                self._listener.close()
            except OSError:
                pass
        if self._thread is not None:
            self._thread.join(timeout=2.0)
        with self._lock:
            conn = self._conn
        if conn is not None:
            conn.close("server closed")

    def _accept_loop(self) -> None:
        while not self._closed.is_set():
            try:
                sock, addr = self._listener.accept()
            except socket.timeout:
                continue
            except OSError:
                if not self._closed.is_set():
                    self.log.exception("%s: accept failed", self.name)
                return
            with self._lock:
                busy = self._conn is not None and self._holds(self._conn)
            if busy:
                self._refuse(sock, addr)
                continue
            _configure(sock, self.io_timeout)
            conn = _ServerConn(self, sock, addr)
            with self._lock:
                old, self._conn = self._conn, conn
            self.accepts += 1
            if old is not None:
                old.close(f"replaced by a new client {addr[0]}:{addr[1]}")
            self.log.info("%s (port %d): client %s:%d connected", self.name, self.port, addr[0], addr[1])
            if self.on_connect is not None:
                try:
                    self.on_connect()
                except Exception:
                    self.log.exception("%s: on_connect handler failed", self.name)
            conn.start()

    def _holds(self, conn: _ServerConn) -> bool:
        """The current client keeps the port against a newcomer: takeover_idle set, and it is active and open
        (a peek finds no end of stream: a client that closed a moment ago gives way at once)."""
        if self.takeover_idle is None or conn.closed.is_set():
            return False
        if time.monotonic() - conn.active > self.takeover_idle:
            return False
        try:
            readable, _, _ = select.select([conn.sock], [], [], 0.0)
            if readable and conn.sock.recv(1, socket.MSG_PEEK | socket.MSG_DONTWAIT) == b"":
                return False
        except (OSError, ValueError):
            return False
        return True

    def _refuse(self, sock: socket.socket, addr) -> None:
        self.refused += 1
        _close(sock)
        if self.refused <= 3 or self.refused % 100 == 0:
            self.log.warning("%s (port %d): client %s:%d refused (%d so far): the current client is active",
                             self.name, self.port, addr[0], addr[1], self.refused)

    def _on_conn_closed(self, conn: _ServerConn, reason: str) -> None:
        with self._lock:
            if self._conn is conn:
                self._conn = None
        if not self._closed.is_set():
            self.log.warning("%s (port %d): client %s:%d dropped: %s", self.name, self.port, conn.addr[0],
                             conn.addr[1], reason)
        if self.on_disconnect is not None:
            try:
                self.on_disconnect(reason)
            except Exception:
                self.log.exception("%s: on_disconnect handler failed", self.name)
