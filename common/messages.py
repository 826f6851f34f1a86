"""Message models for every Table 1 topic, and their wire format.

Schema rules (see docs/wire-format.md):
* SI units: metres, seconds, radians, m/s, rad/s.  Angles are wrapped to (-pi, pi].
* Every message carries one envelope, `header`: stamp (s, pipeline clock), seq, source, frame, valid, and
  inputs (Table 1 name -> header.stamp of each input the message was computed from: provenance).
* Evolve by adding optional fields with defaults; never reuse, rename or retype a field.
  Decoders ignore fields they do not know, so an old consumer keeps working with a newer producer.
* Wire format: a msgpack map of the model's fields (nested maps / arrays), image pixels as msgpack bin.
  NaN and infinity are rejected on decode; so are wrong types, missing fields and inconsistent sizes.
"""
from __future__ import annotations

from typing import Annotated, Literal

import msgpack
from pydantic import BaseModel, ConfigDict, Field, ValidationError, model_validator

from common.loomo.frames import FULL_HEIGHT, FULL_WIDTH, N_SLOTS

Finite = Annotated[float, Field(allow_inf_nan=False)]
NonNeg = Annotated[float, Field(ge=0, allow_inf_nan=False)]

# Frames: "odom" = the robot's odometry world frame (X_IMU); "world" = the start frame of X_V (Eq. 3-5);
# "base_link" = robot body, x forward, y left; "camera" = image pixels.
Frame = Literal["odom", "world", "base_link", "camera"]

# Size bounds of the messages: a decoder rejects a payload beyond them, so a faulty producer cannot make a
# consumer allocate without limit, and every consumer can size its buffers.  Producers cut to them.
MAX_IMAGE_WIDTH, MAX_IMAGE_HEIGHT = FULL_WIDTH, FULL_HEIGHT   # the Loomo camera's full resolution
MAX_IMAGE_BYTES = MAX_IMAGE_WIDTH * MAX_IMAGE_HEIGHT * 3      # one BGR / RGB frame of that size
MAX_BOXES = N_SLOTS              # the robot's box frame (port 8085) carries five boxes: more cannot reach it
MAX_POSITIONS = N_SLOTS          # the robot's position frames carry five slots, one per box
MAX_MAP_OBJECTS = 256            # a map of a room holds tens of objects; bounds map_obj to ~25 kB
MAX_TRAJECTORIES = MAX_MAP_OBJECTS   # Prediction predicts at most one trajectory per map object
MAX_TRAJ_POINTS = 200            # prediction.n_pred + 1 points, n_pred at most 100 (common.config), with room
MAX_PATH_POINTS = 2000           # points control.dt apart: 500 s of driving at the default 0.25 s
MAX_OBSTACLES = 2000             # the planner's safety circles, one per obstacle and predicted time
MAX_PREDICTED_STATES = 200       # the MPC's N + 1 predicted states (N = 6 by default)
MAX_REASON_LEN = 160              # a safety decision's reason, one log line
MAX_LABEL_LEN = 32               # class names ("object", "person") are short
MAX_SOURCE_LEN = 64              # a publisher's name (a service name, with a host or an instance suffix)
MAX_SOLVER_STATUS_LEN = 64       # a solver's return status, or a short error text
MAX_INPUTS = 8                   # header.inputs: a message is computed from at most a handful of keys
MAX_KEY_NAME_LEN = 32            # a Table 1 name ("control_cmds")


class DecodeError(ValueError):
    """A payload that is not a valid message of the expected type."""


class _Model(BaseModel):
    # extra="ignore": forward compatibility (a newer producer may add fields).
    # strict: "0.25" is not a float, as in the exported JSON Schema (ints are still accepted for floats).
    model_config = ConfigDict(extra="ignore", frozen=True, strict=True, allow_inf_nan=False)


class Header(_Model):
    stamp: NonNeg                 # seconds on the pipeline clock (common.clock)
    seq: int = Field(ge=0)        # per-publisher counter, starts at 0
    source: str = Field(max_length=MAX_SOURCE_LEN)
    frame: Frame
    valid: bool = True            # False: the producer knows this content is unusable (e.g. stale input)
    # Added by issue 15 (provenance): Table 1 name -> header.stamp of the message of that key this one was
    # computed from (the newest the producer used); empty for messages from the robot (camera, x_imu) and for
    # producers that have not filled it in.  `pillars trace` follows these links from control_cmds back to
    # the camera frame and the x_imu sample they answer.
    inputs: dict[Annotated[str, Field(max_length=MAX_KEY_NAME_LEN)], NonNeg] = Field(default_factory=dict,
                                                                                    max_length=MAX_INPUTS)


class Message(_Model):
    header: Header


# ---- 1. camera ---------------------------------------------------------------------------------------------
class Camera(Message):
    width: int = Field(gt=0, le=MAX_IMAGE_WIDTH)
    height: int = Field(gt=0, le=MAX_IMAGE_HEIGHT)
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
    label: str = Field("object", max_length=MAX_LABEL_LEN)   # "object" (static marker) or "person"


class BBoxes(Message):
    image_width: int = Field(gt=0, le=MAX_IMAGE_WIDTH)
    image_height: int = Field(gt=0, le=MAX_IMAGE_HEIGHT)
    image_stamp: NonNeg           # header.stamp of the camera frame the boxes come from
    boxes: list[BBox] = Field(max_length=MAX_BOXES)


# ---- 3. p_obj ----------------------------------------------------------------------------------------------
class ObjectPosition(_Model):
    x: Finite                     # base_link frame [m]: x forward, y left (Eq. 1)
    y: Finite
    label: str = Field("object", max_length=MAX_LABEL_LEN)
    # Estimated radius [m]: of the upright cylinder at (x, y) that the box's two sides are tangent to (box width,
    # focal length, the point's distance and bearing: loomo_gateway.object_extent); (x, y) stays the robot's
    # depth-lookup point.  0: not estimated.
    radius: NonNeg = 0.0
    # The detection's box touches the image's left or right side: the object is partly outside the image, and the
    # box's bearing (so (x, y)) is that of the visible part, off towards the image centre; radius is 0 then.
    cut: bool = False
    # Added (issue 11, 2026-12-24): for a cut box, the base_link y [m], at the point's x, of the box's side inside
    # the image (the edge of the body the camera sees); the body lies beyond it, away from (x, y).  None: not cut.
    edge_y: Finite | None = None


# A person's `radius` (his box's width, as a cylinder's) exceeds his body's: arms and shoulders.  Measured through
# the simulated camera and the robot's depth lookup, radius / body radius 1.23-1.33 (mean 1.28) for a 0.25 m person
# at 1.6-5 m and bearings -0.3..0.3 rad (object_extent's tangent form; 1.28-1.38 with the small-angle form before);
# consumers sizing a person's circle divide by this, taken at the low end so that the body is not underestimated.
PERSON_WIDTH_RATIO = 1.25


class PObj(Message):
    objects: list[ObjectPosition] = Field(max_length=MAX_POSITIONS)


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
    label: str = Field("object", max_length=MAX_LABEL_LEN)
    first_seen: NonNeg
    last_seen: NonNeg
    n_obs: int = Field(ge=1)
    radius: NonNeg = 0.0          # estimated radius [m], fused from p_obj's (0: not estimated)
    # A tracked person's velocity at last_seen [m/s], world frame, and its 1-σ error per axis (the larger of
    # the two); v_std 0: not tracked (static objects, the "simple" map), and vx, vy are 0 then.
    vx: Finite = 0.0
    vy: Finite = 0.0
    v_std: NonNeg = 0.0


class MapObj(Message):
    objects: list[MappedObject] = Field(max_length=MAX_MAP_OBJECTS)
    # added later (replay pins the mapping's input exactly): header.stamp of the newest p_obj the map has taken
    # in (placed, or dropped as invalid or without a pose); -1: none yet
    p_obj_stamp: float = Field(-1.0, ge=-1.0)


# ---- 7. t_obj ----------------------------------------------------------------------------------------------
class TrajPoint(_Model):
    x: Finite                     # world frame [m]
    y: Finite
    t: NonNeg                     # seconds after header.stamp (0 = the current observation)
    sigma: NonNeg = 0.0           # 1-σ position uncertainty of this point [m] (0: not estimated)


class Trajectory(_Model):
    id: int = Field(ge=1)
    label: str = Field("object", max_length=MAX_LABEL_LEN)
    vx: Finite = 0.0              # estimated velocity [m/s], world frame
    vy: Finite = 0.0
    radius: NonNeg = 0.0          # the object's estimated radius [m] (map_obj's; 0: not estimated)
    points: list[TrajPoint] = Field(min_length=1, max_length=MAX_TRAJ_POINTS)


class TObj(Message):
    trajectories: list[Trajectory] = Field(max_length=MAX_TRAJECTORIES)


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
    points: list[PathPoint] = Field(max_length=MAX_PATH_POINTS)
    obstacles: list[Obstacle] = Field(default_factory=list, max_length=MAX_OBSTACLES)
    plan_time: NonNeg = 0.0       # wall seconds the planner took
    iterations: int = Field(0, ge=0)
    evasive: bool = False         # a move out of a person's way (no path to the goal), not a plan to the goal
    kept: bool = False            # the rest of the previous plan (first point: the robot's position, the plan's heading)
    budget_cut: bool = False      # a search of this cycle was stopped by planning.time_budget (the plan depends on load)
    state_stamp: float = Field(-1.0, ge=-1.0)   # header.stamp of the x_v the plan started from; -1: none
    # added later (replay pins each input exactly): header.stamp of the map_obj / t_obj / p_obj whose objects
    # the plan avoided; -1: none of that key was used
    map_stamp: float = Field(-1.0, ge=-1.0)
    t_obj_stamp: float = Field(-1.0, ge=-1.0)
    p_obj_stamp: float = Field(-1.0, ge=-1.0)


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
    solver_status: str = Field("", max_length=MAX_SOLVER_STATUS_LEN)
    solve_time: NonNeg = 0.0      # wall seconds
    path_seq: int = Field(-1, ge=-1)
    predicted: list[PredictedState] = Field(default_factory=list, max_length=MAX_PREDICTED_STATES)


# ---- 10. safety (added by issue 11: not in the paper's Table 1) -------------------------------------------
SafetyAction = Literal["pass", "limit_unseen", "slow", "stop", "no_state", "no_map", "no_perception",
                       "look",     # "look" added later (issue 11's persons out of sight): values are only appended
                       "limit_degraded",   # added by issue 12: an input the robot can drive without is stale
                       "ultrasonic",       # added by issue 13: kept out of the lock-step app's ultrasonic stop zone
                       "give_way",         # added by issue 13: standing in a walker's way, the robot steps aside
                       "unseen_ground"]    # added by issue 11 (cluster_pair): stands and looks before ground never seen


class SafetyDecision(Message):
    """What the gateway's safety supervisor did with one command before it went to the robot."""
    action: SafetyAction
    v: Finite                     # sent to the robot [m/s]
    w: Finite                     # [rad/s]
    cmd_v: Finite                 # what control_cmds asked for
    cmd_w: Finite
    clearance: Finite | None = None   # smallest footprint-to-object distance along the sent command's stop [m]
    #                                   (None: no object known)
    object_id: int = 0            # the object that limited the command (map id; negative: a p_obj slot; 0: none)
    stop_distance: NonNeg = 0.0   # [m] the robot travels before standing still with the sent command
    reason: str = Field("", max_length=MAX_REASON_LEN)
    held: bool = False            # added by issue 13: an object or person (where the map has it now) is under
    #                               robot.ultrasonic_stop of front range: the lock-step app holds the robot whatever
    #                               is sent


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
