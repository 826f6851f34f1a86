"""Scenario files: a world for the simulated Loomo plus the configuration the pipeline runs with.

All positions are in the robot's *start frame* (the frame of X_V: the robot starts at (0, 0, 0) facing +x,
y to the left), as the paper gives them.  `robot.start_odom` is where that start pose lies in the robot's
odometry frame: it is deliberately not zero, so the estimation's Eq. 3-5 calibration matters.
See README.md, "Scenario format".
"""
from __future__ import annotations

from pathlib import Path
from typing import Annotated, Any, Literal

import yaml
from pydantic import BaseModel, ConfigDict, Field, ValidationError, model_validator

from common.config import ConfigError, PillarsConfig, config_from_dict, deep_merge, load_config

SCENARIO_DIR = Path(__file__).resolve().parents[2] / "scenarios"


class _S(BaseModel):
    model_config = ConfigDict(extra="forbid", frozen=True)


class RobotStart(_S):
    start_odom: tuple[float, float, float] = (2.0, -1.5, 0.6)   # x, y [m], theta [rad] in the odom frame


class StaticObject(_S):
    x: float
    y: float
    radius: float = Field(0.12, gt=0, le=1.0)     # physical radius [m] (collision truth, marker half-width)
    height: float = Field(0.6, gt=0, le=2.0)      # marker height [m]


class Person(_S):
    start: tuple[float, float]
    goal: tuple[float, float]
    speed: float = Field(0.25, ge=0, le=3.0)      # walking speed [m/s]
    radius: float = Field(0.25, gt=0, le=1.0)     # body radius [m] (collision truth)
    height: float = Field(1.7, gt=0, le=2.2)
    start_time: float = Field(0.0, ge=0)          # s after the run starts (after the robot first drives, below)
    # True: the person's clock starts with the robot's first command that drives it (v != 0; turning in place
    # before, as the gateway's look-around does, is coming up), so the encounter does not depend on how long the
    # pipeline took to come up (seconds, more under load); until then the person stands at start.
    start_with_robot: bool = True
    continue_past_goal: bool = True               # keep walking along the same line (paper 4.2.3: "does not stop")


class Noise(_S):
    """Sensor and actuation noise of the simulated robot, seeded by the scenario's seed.

    Defaults are plausible for a Loomo (README, "Simulated noise"): wheel odometry on a hard floor drifts about
    1 cm per metre driven and a few tenths of a degree per metre; the RealSense depth error is about 2 % of the
    range at 1-4 m; a box now and then gives no usable depth (occlusion, holes), and rarely a depth from the
    wrong surface; a self-balancing base follows (v, w) commands with a first-order lag of about 0.15 s.
    Set them all to 0 for a noise-free world."""
    odom_xy_std: float = Field(0.01, ge=0)          # odometry random walk: error std after D m is std*sqrt(D) [m/sqrt(m)]
    odom_theta_std: float = Field(0.005, ge=0)      # heading random walk [rad/sqrt(m)]
    depth_std: float = Field(0.02, ge=0)            # relative depth error (fraction of range)
    p_miss: float = Field(0.05, ge=0, le=1)         # probability a valid box gives no position (missed detection)
    p_spurious: float = Field(0.01, ge=0, le=1)     # probability a valid box's depth comes from a wrong surface:
    #                                                 a position on the box's bearing at a uniform range 0.5-6 m
    actuation_lag: float = Field(0.15, ge=0, le=2)  # first-order time constant of v and w [s]

    @classmethod
    def none(cls, **kw) -> "Noise":
        """A noise-free robot (exact odometry and depth, no misses), with `kw` set explicitly."""
        base = dict(odom_xy_std=0.0, odom_theta_std=0.0, depth_std=0.0, p_miss=0.0, p_spurious=0.0,
                    actuation_lag=0.0)
        return cls(**{**base, **kw})


# ---- optional sections: the camera's look and distractors ---------------------------------------------------
# appearance:                    # optional; absent (the default) = the flat look the shipped scenarios use
#   seed: 3                      # seeds the look (textures, lighting, per-frame sensor noise); absent: the scenario's seed
#   strength: 1.0                # 0..1 scales lighting, shadows, sensor noise, motion blur (0: textures only)
#   floor: tiles                 # optional fixed floor: plain | tiles | checker | planks | noise | gradient
#   wall: stripes                # optional fixed wall: plain | stripes | panels | noise | gradient
#   motion_blur: true            # smear from the robot's (v, w) over the exposure
#   sensor_noise: true           # Gaussian + signal-dependent noise
#   jpeg_quality: 60             # optional fixed JPEG quality (0: none); absent: as drawn from the seed
# distractors:                   # optional; static bodies drawn in the image that are NOT markers (no boxes expected)
#   - {x: 1.5, y: -0.4, radius: 0.15, height: 0.5, shape: box, colour: [0, 210, 255]}
#   - {x: 2.5, y: 0.8, radius: 0.1, height: 0.9, shape: cylinder, colour: [0, 200, 240], band: [30, 30, 30],
#      band_at: 0.6}
#   # shape: box | cylinder | ball (a ball's height is its diameter); colour and band are BGR 0..255
#   # (default colour: marker yellow); band: an optional stripe around it at band_at x height.
#   # Distractors are drawn (colour and depth image), listed in truth.json and in the collision truth (kind
#   # "distractor", a circle of their radius): the robot may not drive through one because it is not a marker.
# Neither section changes the depth image's geometry rules or any existing truth.json field.
FloorKind = Literal["plain", "tiles", "checker", "planks", "noise", "gradient"]
WallKind = Literal["plain", "stripes", "panels", "noise", "gradient"]
BGRColour = tuple[Annotated[int, Field(ge=0, le=255)], Annotated[int, Field(ge=0, le=255)],
                  Annotated[int, Field(ge=0, le=255)]]


class AppearanceSpec(_S):
    """The camera's randomised look (services/loomo_sim/camera.py, Appearance.random), see the comment above."""
    seed: int | None = None
    strength: float = Field(1.0, ge=0, le=1)
    floor: FloorKind | None = None
    wall: WallKind | None = None
    motion_blur: bool = True
    sensor_noise: bool = True
    jpeg_quality: int | None = Field(None, ge=0, le=100)


class Distractor(_S):
    """A static body drawn in the image that is not a marker (start frame)."""
    x: float
    y: float
    radius: float = Field(0.15, gt=0, le=1.0)
    height: float = Field(0.5, gt=0, le=2.5)
    shape: Literal["box", "cylinder", "ball"] = "box"
    colour: BGRColour = (0, 210, 255)
    band: BGRColour | None = None
    band_at: float = Field(0.5, ge=0, le=1)


class Scenario(_S):
    name: str
    description: str = ""
    duration_max: float = Field(90.0, gt=0)        # pipeline seconds before the run is called a timeout
    seed: int = 0
    goal: tuple[float, float] = (3.0, 1.0)         # start frame; becomes planning.goal
    # The room: the floor the robot may use, (x_min, x_max, y_min, y_max) in the start frame; becomes
    # planning.work_area.  None: the configuration's (the paper's 0..3 x -1..1).  A world property, like the goal.
    work_area: tuple[float, float, float, float] | None = None
    robot: RobotStart = RobotStart()
    objects: list[StaticObject] = Field(default_factory=list)
    persons: list[Person] = Field(default_factory=list)
    noise: Noise = Noise()
    appearance: AppearanceSpec | None = None       # None: the default flat look
    distractors: list[Distractor] = Field(default_factory=list)
    config: dict[str, Any] = Field(default_factory=dict)   # overrides merged into the pipeline configuration

    @model_validator(mode="after")
    def _cfg_dict(self):
        # Deployment settings (endpoints, ports, clock) belong to whoever runs the scenario, not to the world.
        for key in ("transport", "clock"):
            if key in self.config:
                raise ValueError(f"config may not override {key!r}: it is set by the runner")
        if {"host", "base_port"} & set(self.config.get("robot", {}) or {}):
            raise ValueError("config may not override robot.host or robot.base_port: they are set by the runner")
        return self

    def pipeline_config(self, base_path: str | Path | None = None, extra: dict | None = None) -> PillarsConfig:
        """The configuration this scenario runs with: base file + scenario overrides + goal (+ extra)."""
        base = load_config(base_path)
        data = deep_merge(base.model_dump(mode="json"), self.config)
        data = deep_merge(data, {"planning": {"goal": list(self.goal)}})
        if self.work_area is not None:
            data = deep_merge(data, {"planning": {"work_area": list(self.work_area)}})
        data = deep_merge(data, extra or {})
        return config_from_dict(data, f"scenario {self.name}")


def load_scenario(path: str | Path) -> Scenario:
    p = Path(path)
    if not p.exists() and not p.suffix and (SCENARIO_DIR / f"{p}.yaml").exists():
        p = SCENARIO_DIR / f"{p}.yaml"
    try:
        data = yaml.safe_load(p.read_text()) or {}
    except OSError as e:
        raise ConfigError(f"cannot read scenario {p}: {e.strerror}") from None
    except yaml.YAMLError as e:
        raise ConfigError(f"scenario {p} is not valid YAML: {e}") from None
    try:
        return Scenario.model_validate(data)
    except ValidationError as e:
        lines = [f"invalid scenario {p}:"] + [
            f"  {'.'.join(str(x) for x in err['loc'])}: {err['msg']}" for err in e.errors()]
        raise ConfigError("\n".join(lines)) from None
