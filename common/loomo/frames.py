"""The Loomo <-> PC socket protocol (original-system.md §d), byte for byte: ports, payload codec, framing.

The sockets that carry these frames are in common.loomo.link.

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

import functools
import logging
import math
import struct
import time
from dataclasses import dataclass
from typing import Callable, NamedTuple, Sequence

import numpy as np

log = logging.getLogger("pillars.loomo")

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


# The Loomo colour camera's intrinsics at 640x480 (original-system.md §e.8); the streamed image of
# IMG_DOWNSCALE = ds has them divided by ds.  The robot's depth lookup is co-registered with this image.
LOOMO_FX, LOOMO_FY, LOOMO_CX, LOOMO_CY = 359.5382, 358.7130, 327.4261, 251.9224


def focal_length_px(image_downscale: int) -> float:
    """Horizontal focal length [px] of the streamed image for IMG_DOWNSCALE = ds."""
    image_size(image_downscale)          # validates ds
    return LOOMO_FX / image_downscale


def principal_column_px(image_downscale: int) -> float:
    """Principal point column [px] of the streamed image for IMG_DOWNSCALE = ds."""
    image_size(image_downscale)          # validates ds
    return LOOMO_CX / image_downscale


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
LOG_EVERY_S = 10.0    # [s] a flood of implausible frames logs its first five, then one line per this
RESYNC_AFTER = 3      # implausible frames in a row that make a checking FrameReader look for the frame boundary


class FrameReader:
    """Accumulates a byte stream and yields whole fixed-size frames only.

    A partial frame is kept until the rest arrives (never dropped mid-connection).  Call reset() when a new
    connection starts: bytes of a dead connection must not be glued to the next one.

    With `check(frame) -> bool` (plausibility: finite, within physical bounds, continuous with what came before;
    called once per frame, in order), frames that fail it are never yielded (counted in `rejected`), and after
    RESYNC_AFTER of them in a row the reader resynchronises: the protocol has no frame markers, so one stray or
    lost byte misaligns every later frame (measured: one stray byte on the odometry port turned all later odometry
    into v = −1.07e8 m/s).  It tries every byte offset of the bytes held (the failed frames and what follows) and
    moves the boundary to the first at which RESYNC_AFTER frames in a row follow each other and the last good frame
    by `check_pair(a, b)` (pure: b plausible and consistent with a), counted in `resyncs`; none found, it searches
    again after RESYNC_AFTER more failed frames (it keeps 2 × RESYNC_AFTER of them, so every boundary is tried)."""

    def __init__(self, frame_size: int, check: Callable[[bytes], bool] | None = None,
                 check_pair: Callable[[bytes, bytes], bool] | None = None):
        if frame_size <= 0:
            raise ValueError("frame size must be > 0")
        if check_pair is not None and check is None:
            raise ValueError("check_pair needs check")
        self.frame_size = frame_size
        self.check, self.check_pair = check, check_pair
        self._buf = bytearray()
        self._failed = bytearray()     # the implausible frames in a row (at most 2 × RESYNC_AFTER)
        self._since_search = 0         # rejected frames since the last search (one search per RESYNC_AFTER)
        self._last_good: bytes | None = None
        self.frames = 0
        self.rejected = 0
        self.resyncs = 0
        self.skipped_bytes = 0         # bytes dropped to move the frame boundary

    def feed(self, data: bytes) -> list[bytes]:
        self._buf += data
        fs = self.frame_size
        out: list[bytes] = []
        while True:
            if (self.check_pair is not None and self._since_search >= RESYNC_AFTER
                    and len(self._failed) >= RESYNC_AFTER * fs):
                self._since_search = 0
                if self._resync():
                    continue
            if len(self._buf) < fs:
                return out
            frame = bytes(self._buf[:fs])
            del self._buf[:fs]
            if self.check is None or self.check(frame):
                self._failed.clear()
                self._since_search = 0
                self._last_good = frame
                self.frames += 1
                out.append(frame)
                continue
            self.rejected += 1
            self._since_search += 1
            self._failed += frame
            if len(self._failed) > 2 * RESYNC_AFTER * fs:
                del self._failed[:fs]

    def _resync(self) -> bool:
        """Move the frame boundary to where RESYNC_AFTER frames in a row check out; True if it moved."""
        fs, n = self.frame_size, RESYNC_AFTER
        data = bytes(self._failed) + bytes(self._buf)
        # boundaries within the failed frames (and one frame beyond): the frames after them are in the data held
        for off in range(1, min(len(data) - n * fs, len(self._failed) + fs) + 1):
            frames = [data[off + i * fs:off + (i + 1) * fs] for i in range(n)]
            chain = ([self._last_good] if self._last_good is not None else []) + frames
            if all(self.check_pair(a, b) for a, b in zip(chain, chain[1:])):
                self.resyncs += 1
                self.skipped_bytes += off
                self._failed.clear()
                self._buf = bytearray(data[off:])
                return True
        return False

    @property
    def pending(self) -> int:
        """Bytes of an incomplete frame waiting for the rest."""
        return len(self._buf)

    def reset(self) -> None:
        self._buf.clear()
        self._failed.clear()
        self._since_search = 0
        self._last_good = None


@functools.lru_cache(maxsize=1024)      # the resynchronisation search decodes each candidate several times
def _bounded_state(frame: bytes, v_limit: float, w_limit: float, pose_limit: float, theta_limit: float
                   ) -> OdomState | None:
    try:
        s = decode_state(frame)
    except ProtocolError:
        return None
    # (tiny values are no sign of a torn frame: a simulated base slowing down reports w = 9e-13 rad/s)
    ok = (abs(s.x) <= pose_limit and abs(s.y) <= pose_limit and abs(s.theta) <= theta_limit
          and abs(s.v) <= v_limit and abs(s.w) <= w_limit)
    return s if ok else None


class StatePlausibility:
    """The odometry port's (+2) frame check for FrameReader: `check(frame)` (stateful, in order), `pair(a, b)`
    (pure) and `reset()` (a new connection: a restarted robot may start its odometry anywhere).

    A frame is plausible when it decodes (finite), lies within physical bounds (|v| <= v_limit, |w| <= w_limit,
    |x|, |y| <= POSE_LIMIT, |theta| <= THETA_LIMIT) and is continuous with the last accepted one: moved at most
    v_limit·dt + STEP_SLACK and turned at most w_limit·dt + TURN_SLACK in the dt since (measured: three frames of
    x = 1e38 shifted the world frame, and the goal was missed by 0.42 m).  A new connection's reference is the first
    of START_AFTER frames in a row that follow each other (random bytes on the port had become 8,200 "valid"
    odometry frames per second).  Odometry that really jumped (an app that reset it) is taken as the new reference
    after REANCHOR_AFTER frames in a row that agree with each other, and logged: without it the robot would stop
    for good."""

    POSE_LIMIT = 1.0e4        # [m]
    THETA_LIMIT = 1.0e4       # [rad] (the robot may report its heading unwrapped)
    STEP_SLACK = 0.05         # [m] odometry noise and receipt jitter
    TURN_SLACK = 0.05         # [rad]
    PAIR_DT = 0.25            # [s] the longest time between two frames `pair` allows for (5 periods)
    REANCHOR_AFTER = 20       # 1 s of frames at 20 Hz
    START_AFTER = 3           # a new connection's first reference: frames in a row that follow each other

    def __init__(self, v_limit: float, w_limit: float, logger: logging.Logger | None = None,
                 clock: Callable[[], float] | None = None):
        self.v_limit, self.w_limit = float(v_limit), float(w_limit)
        self.log = logger or log
        self.clock = clock or time.monotonic
        self._last: tuple[float, OdomState] | None = None       # (receipt time, state) of the last accepted
        self._run: tuple[OdomState, int] | None = None          # bounded frames in a row off the last accepted
        self.rejected = {"bounds": 0, "jump": 0, "start": 0}
        self.reanchors = 0
        self._logged = -math.inf

    def _decode(self, frame: bytes) -> OdomState | None:
        return _bounded_state(frame, self.v_limit, self.w_limit, self.POSE_LIMIT, self.THETA_LIMIT)

    def _follows(self, a: OdomState, b: OdomState, dt: float) -> bool:
        turn = abs(math.remainder(b.theta - a.theta, 2.0 * math.pi))
        return (math.hypot(b.x - a.x, b.y - a.y) <= self.v_limit * dt + self.STEP_SLACK
                and turn <= self.w_limit * dt + self.TURN_SLACK)

    def pair(self, a: bytes, b: bytes) -> bool:
        sa, sb = self._decode(a), self._decode(b)
        return sa is not None and sb is not None and self._follows(sa, sb, self.PAIR_DT)

    def __call__(self, frame: bytes) -> bool:
        now = self.clock()
        s = self._decode(frame)
        if s is None:
            self._reject("bounds", frame)
            return False
        if self._last is not None and self._follows(self._last[1], s, max(0.0, now - self._last[0])):
            self._last, self._run = (now, s), None
            return True
        # no reference yet (a new connection), a torn frame, or odometry that really jumped: a run of frames that
        # follow each other decides
        run = 1 if self._run is None or not self._follows(self._run[0], s, self.PAIR_DT) else self._run[1] + 1
        self._run = (s, run)
        if run >= (self.START_AFTER if self._last is None else self.REANCHOR_AFTER):
            if self._last is not None:
                self.reanchors += 1
                self.log.warning("odometry jumped from (%.2f, %.2f, %.2f) to (%.2f, %.2f, %.2f) and stayed there for "
                                 "%d frames: taken as the new reference", self._last[1].x, self._last[1].y,
                                 self._last[1].theta, s.x, s.y, s.theta, run)
            self._last, self._run = (now, s), None
            return True
        if self._last is None:
            self.rejected["start"] += 1       # the first frames of a connection: not an error
        else:
            self._reject("jump", frame)
        return False

    def _reject(self, why: str, frame: bytes) -> None:
        self.rejected[why] += 1
        n = self.rejected["bounds"] + self.rejected["jump"]
        now = self.clock()
        if n <= 5 or now - self._logged >= LOG_EVERY_S:
            self._logged = now
            self.log.error("odometry (+2): implausible frame #%d (%s) not published: %s", n,
                           "beyond physical bounds or not finite" if why == "bounds" else
                           "not continuous with the last accepted one", frame.hex())

    def reset(self) -> None:
        self._last = self._run = None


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


