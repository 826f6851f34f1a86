"""The Loomo <-> PC socket protocol (original-system.md §d), byte for byte, plus framing and socket helpers.

The robot (a real Loomo running the VITA app, or services.loomo_sim) is the TCP *server* on six ports,
base_port + 0 .. + 5 (config robot.base_port, 8080 on the real robot); the PC side (services.loomo_gateway)
is the TCP *client*.  Payloads are raw arrays of little-endian IEEE-754 float32 (or raw image bytes):
no header, no length, no id, no checksum.  Framing therefore relies on the fixed sizes alone, and every
reader here accumulates bytes in a `FrameReader` that yields only whole frames and keeps a partial frame
until the rest arrives (the original PC code threw bytes away on an over-long read and desynchronised for
good, §f.14; the original robot read with one recv() and ignored partial reads).

| offset | direction   | payload                                                        | bytes     |
|--------|-------------|----------------------------------------------------------------|-----------|
| +0     | PC -> robot | v [m/s], w [rad/s]                                  '<2f'      | 8         |
| +1     | robot -> PC | image W x H x 3 uint8, row-major, pixel-interleaved, **BGR**   | W*H*3     |
| +2     | robot -> PC | odometry x, y [m], theta [rad] (odom frame), v, w   '<5f'      | 20        |
| +3     | robot -> PC | five (x, y) [m] in the robot frame (x fwd, y left)  '<10f'     | 40        |
| +4     | robot -> PC | the same ten floats as +3                           '<10f'     | 40        |
| +5     | PC -> robot | five boxes (cx, cy, w, h, label) [px of the sent image] '<25f' | 100       |

W = 640 / ds, H = 480 / ds with ds = robot.image_downscale.  Our image bytes are BGR (OpenCV order); the
original app's order is "probably BGR" (§e.6), so a real Loomo is read the same way.

Empty slots: a position slot of exactly (0, 0) means "no return" — the protocol has no other way to say it.
An object cannot physically be at the robot's own origin, so nothing is lost.  Unlike the original
read-back (§f.6, §f.7) all FIVE slots are read, and a slot is empty only when BOTH x and y are 0: an
object lying on one axis (x == 0 or y == 0) is kept.  A box slot is valid when label > 0.5; unused slots are
all zeros.  Incoming frames with NaN or infinity are rejected as a whole (counted and logged), never
partially used.
"""
from __future__ import annotations

import logging
import math
import socket
import struct
import threading
import time
from dataclasses import dataclass
from typing import Callable, NamedTuple, Sequence

import numpy as np

log = logging.getLogger("pillars.loomo_protocol")

# ---- ports --------------------------------------------------------------------------------------------------
PORT_CMD = 0          # PC -> robot: (v, w)
PORT_IMAGE = 1        # robot -> PC: raw BGR image
PORT_STATE = 2        # robot -> PC: odometry (x, y, theta, v, w)
PORT_POS_MAP = 3      # robot -> PC: object positions (read by mapping / planning in the original)
PORT_POS_PRED = 4     # robot -> PC: the same positions (read by prediction in the original)
PORT_BOXES = 5        # PC -> robot: five bounding boxes

N_SLOTS = 5           # both the box frame and the position frames carry five slots
FULL_WIDTH, FULL_HEIGHT = 640, 480

CMD = struct.Struct("<2f")
STATE = struct.Struct("<5f")
POSITIONS = struct.Struct("<10f")
BOXES = struct.Struct("<25f")


class ProtocolError(ValueError):
    """A frame that is not a valid payload of its port (wrong size, NaN/inf, bad values)."""


@dataclass(frozen=True)
class PortSpec:
    offset: int
    name: str
    to_robot: bool        # True: PC -> robot (the robot reads); False: robot -> PC (the PC reads)

    def port(self, base_port: int) -> int:
        return base_port + self.offset

    def frame_size(self, image_downscale: int) -> int:
        if self.offset == PORT_IMAGE:
            w, h = image_size(image_downscale)
            return w * h * 3
        return {PORT_CMD: CMD.size, PORT_STATE: STATE.size, PORT_POS_MAP: POSITIONS.size,
                PORT_POS_PRED: POSITIONS.size, PORT_BOXES: BOXES.size}[self.offset]


PORTS: tuple[PortSpec, ...] = (
    PortSpec(PORT_CMD, "cmd", True),
    PortSpec(PORT_IMAGE, "image", False),
    PortSpec(PORT_STATE, "state", False),
    PortSpec(PORT_POS_MAP, "positions_map", False),
    PortSpec(PORT_POS_PRED, "positions_pred", False),
    PortSpec(PORT_BOXES, "boxes", True),
)


def image_size(image_downscale: int) -> tuple[int, int]:
    """(W, H) of the streamed image for IMG_DOWNSCALE = ds."""
    if image_downscale < 1 or FULL_WIDTH % image_downscale or FULL_HEIGHT % image_downscale:
        raise ValueError(f"image_downscale {image_downscale} must divide 640 and 480")
    return FULL_WIDTH // image_downscale, FULL_HEIGHT // image_downscale


# ---- payload types -------------------------------------------------------------------------------------------
class OdomState(NamedTuple):
    x: float        # odom frame [m]
    y: float
    theta: float    # [rad]
    v: float        # [m/s]
    w: float        # [rad/s]


class Box(NamedTuple):
    cx: float       # box centre [px of the sent image]
    cy: float
    w: float        # width, height [px]
    h: float
    label: float = 1.0   # > 0.5 = valid


def _finite_or_raise(values: Sequence[float], what: str) -> None:
    for i, v in enumerate(values):
        if not math.isfinite(v):
            raise ProtocolError(f"{what}: float #{i} is {v!r} (NaN/inf not allowed)")


def _unpack(st: struct.Struct, frame: bytes, what: str) -> tuple[float, ...]:
    if len(frame) != st.size:
        raise ProtocolError(f"{what}: frame has {len(frame)} bytes, expected {st.size}")
    values = st.unpack(frame)
    _finite_or_raise(values, what)
    return values


def _pack(st: struct.Struct, values: Sequence[float], what: str) -> bytes:
    values = [float(v) for v in values]
    _finite_or_raise(values, what)
    try:
        return st.pack(*values)
    except (struct.error, OverflowError) as e:   # |value| beyond float32 range
        raise ProtocolError(f"{what}: {e}") from None


# +0 ----------------------------------------------------------------------------------------------------------
def encode_cmd(v: float, w: float) -> bytes:
    return _pack(CMD, (v, w), "cmd")


def decode_cmd(frame: bytes) -> tuple[float, float]:
    v, w = _unpack(CMD, frame, "cmd")
    return v, w


# +1 ----------------------------------------------------------------------------------------------------------
def encode_image(image: np.ndarray, image_downscale: int) -> bytes:
    """H x W x 3 uint8 BGR array -> raw bytes (row-major, pixel-interleaved, no padding)."""
    w, h = image_size(image_downscale)
    if image.shape != (h, w, 3) or image.dtype != np.uint8:
        raise ProtocolError(f"image: expected uint8 array of shape {(h, w, 3)}, got {image.dtype} {image.shape}")
    return np.ascontiguousarray(image).tobytes()


def decode_image(frame: bytes, image_downscale: int) -> np.ndarray:
    """Raw bytes -> H x W x 3 uint8 BGR array (read-only view of the bytes)."""
    w, h = image_size(image_downscale)
    if len(frame) != w * h * 3:
        raise ProtocolError(f"image: frame has {len(frame)} bytes, expected {w}x{h}x3 = {w * h * 3}")
    return np.frombuffer(frame, dtype=np.uint8).reshape(h, w, 3)


# +2 ----------------------------------------------------------------------------------------------------------
def encode_state(x: float, y: float, theta: float, v: float, w: float) -> bytes:
    return _pack(STATE, (x, y, theta, v, w), "state")


def decode_state(frame: bytes) -> OdomState:
    return OdomState(*_unpack(STATE, frame, "state"))


# +3 / +4 -----------------------------------------------------------------------------------------------------
def encode_positions(positions: Sequence[tuple[float, float] | None]) -> bytes:
    """Up to five (x, y) robot-frame positions, None for an empty slot -> 40 bytes.

    Slot i answers box i of the box frame.  (0, 0) is the protocol's empty marker, so a real position is
    never exactly (0, 0) (it would be the robot's own origin)."""
    if len(positions) > N_SLOTS:
        raise ProtocolError(f"positions: {len(positions)} slots, at most {N_SLOTS}")
    flat: list[float] = []
    for p in list(positions) + [None] * (N_SLOTS - len(positions)):
        flat.extend((0.0, 0.0) if p is None else (float(p[0]), float(p[1])))
    return _pack(POSITIONS, flat, "positions")


def decode_positions(frame: bytes) -> list[tuple[float, float] | None]:
    """40 bytes -> five slots; None where the slot is empty, i.e. x == 0 AND y == 0 (all five slots read)."""
    v = _unpack(POSITIONS, frame, "positions")
    return [None if (v[2 * i] == 0.0 and v[2 * i + 1] == 0.0) else (v[2 * i], v[2 * i + 1])
            for i in range(N_SLOTS)]


# +5 ----------------------------------------------------------------------------------------------------------
def encode_boxes(boxes: Sequence[Box]) -> bytes:
    """Up to five boxes (centre, size, label in pixels of the sent image) -> 100 bytes, zero-padded."""
    if len(boxes) > N_SLOTS:
        raise ProtocolError(f"boxes: {len(boxes)} boxes, at most {N_SLOTS}")
    flat: list[float] = []
    for b in boxes:
        if b.w < 0 or b.h < 0:
            raise ProtocolError(f"boxes: negative size {b.w}x{b.h}")
        flat.extend((b.cx, b.cy, b.w, b.h, b.label))
    flat.extend([0.0] * (5 * (N_SLOTS - len(boxes))))
    return _pack(BOXES, flat, "boxes")


def decode_boxes(frame: bytes) -> list[Box | None]:
    """100 bytes -> five slots; None where label <= 0.5 (or the box has no area)."""
    v = _unpack(BOXES, frame, "boxes")
    out: list[Box | None] = []
    for i in range(N_SLOTS):
        b = Box(*v[5 * i: 5 * i + 5])
        out.append(b if (b.label > 0.5 and b.w > 0 and b.h > 0) else None)
    return out


DECODERS: dict[int, Callable] = {PORT_CMD: decode_cmd, PORT_STATE: decode_state, PORT_POS_MAP: decode_positions,
                                 PORT_POS_PRED: decode_positions, PORT_BOXES: decode_boxes}


# ---- framing -------------------------------------------------------------------------------------------------
class FrameReader:
    """Accumulates a byte stream and yields whole fixed-size frames only.

    A partial frame is kept until the rest arrives (never dropped mid-connection).  Call reset() when a new
    connection starts: bytes of a dead connection must not be glued to the next one."""

    def __init__(self, frame_size: int):
        if frame_size <= 0:
            raise ValueError("frame size must be > 0")
        self.frame_size = frame_size
        self._buf = bytearray()
        self.frames = 0

    def feed(self, data: bytes) -> list[bytes]:
        self._buf += data
        n = len(self._buf) // self.frame_size
        if n == 0:
            return []
        end = n * self.frame_size
        chunk = bytes(self._buf[:end])
        del self._buf[:end]
        self.frames += n
        fs = self.frame_size
        return [chunk[i * fs:(i + 1) * fs] for i in range(n)]

    @property
    def pending(self) -> int:
        """Bytes of an incomplete frame waiting for the rest."""
        return len(self._buf)

    def reset(self) -> None:
        self._buf.clear()


class FrameValidator:
    """Decodes whole frames of one port; a rejected frame is counted and logged (rate-limited), never used."""

    def __init__(self, name: str, decode: Callable[[bytes], object], logger: logging.Logger | None = None):
        self.name, self.decode = name, decode
        self.log = logger or log
        self.accepted = 0
        self.rejected = 0

    def __call__(self, frame: bytes):
        try:
            value = self.decode(frame)
        except ProtocolError as e:
            self.rejected += 1
            if self.rejected <= 5 or self.rejected % 100 == 0:
                self.log.error("%s: rejected frame #%d: %s", self.name, self.rejected, e)
            return None
        self.accepted += 1
        return value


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
                 connect_timeout: float = 2.0, io_timeout: float = 1.0, logger: logging.Logger | None = None):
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
        self._reader = FrameReader(frame_size) if frame_size else None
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
            for frame in self._reader.feed(data):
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
        self.closed = threading.Event()
        self._cv = threading.Condition()
        self._pending: bytes | None = None
        self.reader = FrameReader(server.frame_size) if server.frame_size else None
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
            except OSError as e:
                self.close(f"send failed: {e}")
                return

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
                if self.server.on_frame is not None:
                    try:
                        self.server.on_frame(frame)
                    except Exception:
                        self.server.log.exception("%s: frame handler failed", self.server.name)


class ProtocolServer:
    """Robot side of one port: one client at a time; a new accept replaces (closes) the previous client, as
    the original robot's SocketServer does.

    Robot -> PC port (`transmit=True`): `send(frame)` hands the frame to the client's writer thread and returns
    at once (False when no client: the frame is simply skipped).  PC -> robot port: give `frame_size` and
    `on_frame(frame_bytes)`, called on the reader thread with whole frames only.  `on_disconnect(reason)` is
    called whenever the current client goes away (also when a newer client replaces it)."""

    def __init__(self, host: str, port: int, name: str, *, transmit: bool, frame_size: int = 0,
                 on_frame: Callable[[bytes], None] | None = None,
                 on_connect: Callable[[], None] | None = None,
                 on_disconnect: Callable[[str], None] | None = None,
                 io_timeout: float = 2.0, logger: logging.Logger | None = None):
        if not transmit and frame_size <= 0:
            raise ValueError("a receiving port needs its frame size")
        self.host, self.port, self.name, self.transmit = host, port, name, transmit
        self.frame_size = 0 if transmit else frame_size
        self.on_frame, self.on_connect, self.on_disconnect = on_frame, on_connect, on_disconnect
        self.io_timeout = io_timeout
        self.log = logger or log
        self.accepts = 0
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
        conn.post(frame)
        return True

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
