"""Message models for every Table 1 topic, and their wire format.

Schema rules (see docs/wire-format.md):
* SI units: metres, seconds, radians, m/s, rad/s.  Angles are wrapped to (-pi, pi].
* Every message carries one envelope, `header`: stamp (s, pipeline clock), seq, source, frame, valid.
* Evolve by adding optional fields with defaults; never reuse, rename or retype a field.
  Decoders ignore fields they do not know, so an old consumer keeps working with a newer producer.
* Wire format: a msgpack map of the model's fields (nested maps / arrays), image pixels as msgpack bin.
  NaN and infinity are rejected on decode; so are wrong types, missing fields and inconsistent sizes.
"""
from __future__ import annotations

from typing import Annotated, Literal

import msgpack
from pydantic import BaseModel, ConfigDict, Field, ValidationError, model_validator

Finite = Annotated[float, Field(allow_inf_nan=False)]
NonNeg = Annotated[float, Field(ge=0, allow_inf_nan=False)]

# Frames: "odom" = the robot's odometry world frame (X_IMU); "world" = the start frame of X_V (Eq. 3-5);
# "base_link" = robot body, x forward, y left; "camera" = image pixels.
Frame = Literal["odom", "world", "base_link", "camera"]

MAX_IMAGE_BYTES = 640 * 480 * 3


class DecodeError(ValueError):
    """A payload that is not a valid message of the expected type."""


class _Model(BaseModel):
    # extra="ignore": forward compatibility (a newer producer may add fields).
    # strict: "0.25" is not a float, as in the exported JSON Schema (ints are still accepted for floats).
    model_config = ConfigDict(extra="ignore", frozen=True, strict=True, allow_inf_nan=False)


class Header(_Model):
    stamp: NonNeg                 # seconds on the pipeline clock (common.clock)
    seq: int = Field(ge=0)        # per-publisher counter, starts at 0
    source: str = Field(max_length=64)
    frame: Frame
    valid: bool = True            # False: the producer knows this content is unusable (e.g. stale input)


class Message(_Model):
    header: Header


# ---- 1. camera ---------------------------------------------------------------------------------------------
class Camera(Message):
    width: int = Field(gt=0, le=640)
    height: int = Field(gt=0, le=480)
    encoding: Literal["bgr8", "rgb8"] = "bgr8"
    data: bytes = Field(max_length=MAX_IMAGE_BYTES)

    @model_validator(mode="after")
    def _size(self):
        if len(self.data) != self.width * self.height * 3:
            raise ValueError(f"image data has {len(self.data)} bytes, expected {self.width}x{self.height}x3")
        return self


# ---- 2. bboxes ---------------------------------------------------------------------------------------------
class BBox(_Model):
    cx: Finite                    # box centre [px] in the camera image that was detected
    cy: Finite
    w: NonNeg
    h: NonNeg
    score: Annotated[float, Field(ge=0, le=1, allow_inf_nan=False)] = 1.0
    label: str = Field("object", max_length=32)   # "object" (static marker) or "person"


class BBoxes(Message):
    image_width: int = Field(gt=0, le=640)
    image_height: int = Field(gt=0, le=480)
    image_stamp: NonNeg           # header.stamp of the camera frame the boxes come from
    boxes: list[BBox] = Field(max_length=5)


# ---- 3. p_obj ----------------------------------------------------------------------------------------------
class ObjectPosition(_Model):
    x: Finite                     # base_link frame [m]: x forward, y left (Eq. 1)
    y: Finite
    label: str = Field("object", max_length=32)


class PObj(Message):
    objects: list[ObjectPosition] = Field(max_length=5)


# ---- 4. x_imu ----------------------------------------------------------------------------------------------
class XImu(Message):
    x: Finite                     # odom frame [m]
    y: Finite
    theta: Finite                 # [rad]
    v: Finite                     # [m/s]
    w: Finite                     # [rad/s]


# ---- 5. x_v ------------------------------------------------------------------------------------------------
class XV(Message):
    x: Finite                     # world (start) frame, Eq. 5
    y: Finite
    theta: Finite
    v: Finite
    w: Finite


# ---- 6. map_obj --------------------------------------------------------------------------------------------
class MappedObject(_Model):
    id: int = Field(ge=1)
    x: Finite                     # world frame [m]
    y: Finite
    label: str = Field("object", max_length=32)
    first_seen: NonNeg
    last_seen: NonNeg
    n_obs: int = Field(ge=1)


class MapObj(Message):
    objects: list[MappedObject] = Field(max_length=256)


# ---- 7. t_obj ----------------------------------------------------------------------------------------------
class TrajPoint(_Model):
    x: Finite                     # world frame [m]
    y: Finite
    t: NonNeg                     # seconds after header.stamp (0 = the current observation)
    sigma: NonNeg = 0.0           # 1-σ position uncertainty of this point [m] (0: not estimated)


class Trajectory(_Model):
    id: int = Field(ge=1)
    label: str = Field("object", max_length=32)
    vx: Finite = 0.0              # estimated velocity [m/s], world frame
    vy: Finite = 0.0
    points: list[TrajPoint] = Field(min_length=1, max_length=200)


class TObj(Message):
    trajectories: list[Trajectory] = Field(max_length=256)


# ---- 8. path -----------------------------------------------------------------------------------------------
class PathPoint(_Model):
    x: Finite                     # world frame [m]
    y: Finite
    theta: Finite
    v: Finite
    t: NonNeg                     # seconds after header.stamp at which the robot should be here


class Obstacle(_Model):
    x: Finite                     # world frame [m], at time t after header.stamp
    y: Finite
    radius: NonNeg                # safety radius used by the planner
    t: NonNeg = 0.0
    id: int = 0


PathStatus = Literal["straight", "rrt", "hold", "no_path", "goal_reached", "no_state"]


class Path(Message):
    status: PathStatus
    goal_x: Finite
    goal_y: Finite
    points: list[PathPoint] = Field(max_length=2000)
    obstacles: list[Obstacle] = Field(default_factory=list, max_length=2000)
    plan_time: NonNeg = 0.0       # wall seconds the planner took
    iterations: int = Field(0, ge=0)


# ---- 9. control_cmds ---------------------------------------------------------------------------------------
class PredictedState(_Model):
    x: Finite
    y: Finite
    theta: Finite


ControlStatus = Literal["ok", "solver_fallback", "stop_no_path", "stop_stale_input", "goal_reached"]


class ControlCmds(Message):
    v: Finite                     # [m/s]
    w: Finite                     # [rad/s]
    status: ControlStatus = "ok"
    solver_status: str = Field("", max_length=64)
    solve_time: NonNeg = 0.0      # wall seconds
    path_seq: int = Field(-1, ge=-1)
    predicted: list[PredictedState] = Field(default_factory=list, max_length=200)


# ---- wire format -------------------------------------------------------------------------------------------
def encode(msg: Message) -> bytes:
    return msgpack.packb(msg.model_dump(mode="python"), use_bin_type=True)


def decode(payload: bytes, model: type[Message]) -> Message:
    """Decode and validate; raises DecodeError with a short reason."""
    try:
        data = msgpack.unpackb(payload, raw=False, strict_map_key=True)
    except Exception as e:  # msgpack raises several unrelated exception types
        raise DecodeError(f"not msgpack: {type(e).__name__}: {e}") from None
    if not isinstance(data, dict):
        raise DecodeError(f"expected a map, got {type(data).__name__}")
    try:
        return model.model_validate(data)
    except ValidationError as e:
        first = e.errors()[0]
        loc = ".".join(str(p) for p in first["loc"])
        raise DecodeError(f"{model.__name__}: {loc}: {first['msg']} ({e.error_count()} error(s))") from None
