"""Ground-truth recording of a simulated run and the truth.json it leaves in the run directory.

`Truth` is the model of truth.json (the simulator writes it, `pillars run` / `pillars experiment` read it with
`load_truth`); it lives here because the simulator may import only common/.
"""
from __future__ import annotations

import math
import os
from pathlib import Path
from typing import Literal

from pydantic import BaseModel, ConfigDict, Field, ValidationError

from .scenario import AppearanceSpec, Distractor, Person, StaticObject
from .world import World

TRACE_FIELDS = ("t", "x", "y", "theta", "v_cmd", "w_cmd", "v", "w", "odom_x", "odom_y", "odom_theta")


class TruthFileError(ValueError):
    """truth.json missing, unreadable or not a valid Truth; the message names the file."""


class _T(BaseModel):
    model_config = ConfigDict(extra="forbid")


class Track(_T):
    """A person's true positions, one per trace sample (start frame) [m]."""
    x: list[float] = Field(default_factory=list)
    y: list[float] = Field(default_factory=list)


class Trace(_T):
    """The robot's ground truth sampled at 20 Hz of pipeline time (start frame; odom_* in the odometry frame)."""
    t: list[float] = Field(default_factory=list)          # simulator seconds since the run started
    x: list[float] = Field(default_factory=list)
    y: list[float] = Field(default_factory=list)
    theta: list[float] = Field(default_factory=list)
    v_cmd: list[float] = Field(default_factory=list)      # the command last received from the gateway
    w_cmd: list[float] = Field(default_factory=list)
    v: list[float] = Field(default_factory=list)          # the base's actual speeds
    w: list[float] = Field(default_factory=list)
    odom_x: list[float] = Field(default_factory=list)
    odom_y: list[float] = Field(default_factory=list)
    odom_theta: list[float] = Field(default_factory=list)
    persons: list[Track] = Field(default_factory=list)


class Collision(_T):
    """One ground-truth contact episode (services.loomo_sim.world.CollisionMonitor)."""
    kind: Literal["object", "person", "distractor"]
    index: int                        # index in the scenario's objects / persons
    t: float                          # simulator seconds at first touch
    t_end: float | None = None        # separation (None: still touching at the end)
    min_distance: float = 0.0         # deepest overlap [m] (negative)


class TruthPerson(Person):
    track: Track = Field(default_factory=Track)


class Truth(_T):
    scenario: str
    description: str = ""
    seed: int = 0
    outcome: Literal["goal_reached", "timeout", "interrupted"]
    duration: float                   # pipeline seconds simulated
    t0_pipeline: float = 0.0          # pipeline clock at t = 0 (aligns with message stamps)
    goal: tuple[float, float]
    goal_radius: float = 0.0
    final_pose: tuple[float, float, float] = (0.0, 0.0, 0.0)
    final_goal_distance: float = 0.0
    path_length: float
    start_odom: tuple[float, float, float] = (0.0, 0.0, 0.0)
    footprint_radius: float
    collisions: list[Collision] = Field(default_factory=list)
    n_collisions: int = 0
    trace: Trace
    objects: list[StaticObject] = Field(default_factory=list)
    persons: list[TruthPerson] = Field(default_factory=list)
    stats: dict[str, int | float] = Field(default_factory=dict)  # protocol counters of the simulated robot
    distractors: list[Distractor] = Field(default_factory=list)   # drawn, not markers (scenario `distractors:`)
    appearance: AppearanceSpec | None = None                      # the scenario's `appearance:` (None: flat look)

    def driving_time(self) -> float:
        """Pipeline seconds from the first motion command to the end of the run (start-up is not driving)."""
        tr = self.trace
        moving = [t for t, v, w in zip(tr.t, tr.v_cmd, tr.w_cmd) if abs(v) > 1e-3 or abs(w) > 1e-3]
        return round(self.duration - (moving[0] if moving else 0.0), 3)


def load_truth(path: str | Path) -> Truth:
    """Read a truth.json (or RUN_DIR/truth.json); TruthFileError names the file if it is missing or malformed."""
    path = Path(path)
    if path.is_dir():
        path = path / "truth.json"
    try:
        text = path.read_text()
    except OSError as e:
        raise TruthFileError(f"{path}: cannot read the ground truth ({e.strerror})") from None
    try:
        return Truth.model_validate_json(text)
    except ValidationError as e:
        raise TruthFileError(f"{path}: not a valid truth.json: {e}") from None


class TruthRecorder:
    """Samples the world (called at 20 Hz of pipeline time by the robot loop).  `keep`: at most this many samples
    are kept, the oldest dropped (the endless simulator of `pillars up` and compose: its trace grew 0.6 MB/min)."""

    def __init__(self, world: World, keep: int | None = None):
        self.world = world
        self.keep = keep
        self.dropped = 0                    # samples dropped from the start of the trace
        self.trace: dict[str, list[float]] = {k: [] for k in TRACE_FIELDS}
        self.person_tracks: list[dict[str, list[float]]] = [{"x": [], "y": []} for _ in world.persons]

    def sample(self, v_cmd_received: float, w_cmd_received: float) -> None:
        w = self.world
        x, y, th = w.robot.pose
        ox, oy, oth = w.odom.pose
        for k, val in zip(TRACE_FIELDS, (w.t, x, y, th, v_cmd_received, w_cmd_received, w.robot.v, w.robot.w,
                                         ox, oy, oth)):
            self.trace[k].append(round(float(val), 5))
        for track, (px, py) in zip(self.person_tracks, w.persons_at()):
            track["x"].append(round(px, 5))
            track["y"].append(round(py, 5))
        n = len(self.trace[TRACE_FIELDS[0]])
        if self.keep is not None and n > self.keep + self.keep // 10:     # trimmed now and then, not per sample
            cut = n - self.keep
            for series in [*self.trace.values(), *(s for tr in self.person_tracks for s in tr.values())]:
                del series[:cut]
            self.dropped += cut

    def result(self, scenario, cfg, outcome: str, t0_pipeline: float, stats: dict | None = None) -> Truth:
        w = self.world
        goal = tuple(cfg.planning.goal)
        x, y, th = w.robot.pose
        return Truth.model_validate({
            "scenario": scenario.name,
            "description": scenario.description,
            "seed": scenario.seed,
            "outcome": outcome,                       # goal_reached | timeout | interrupted
            "duration": round(w.t, 4),                # pipeline seconds simulated
            "t0_pipeline": t0_pipeline,               # pipeline clock at t = 0 (aligns with message stamps)
            "goal": list(goal),
            "goal_radius": cfg.planning.arrive_tolerance + 0.05,
            "final_pose": [round(x, 5), round(y, 5), round(th, 5)],
            "final_goal_distance": round(math.hypot(x - goal[0], y - goal[1]), 5),
            "path_length": round(w.path_length, 5),
            "start_odom": list(scenario.robot.start_odom),
            "footprint_radius": cfg.robot.footprint_radius,
            "collisions": w.collisions.events,
            "n_collisions": w.collisions.count,
            "trace": {**self.trace, "persons": self.person_tracks},
            "objects": [o.model_dump() for o in scenario.objects],
            "persons": [{**p.model_dump(), "track": track} for p, track in zip(scenario.persons, self.person_tracks)],
            "stats": stats or {},
            "distractors": [d.model_dump() for d in scenario.distractors],
            "appearance": None if scenario.appearance is None else scenario.appearance.model_dump(),
        })


def write_truth(run_dir: str | Path, result: Truth) -> Path:
    """Write RUN_DIR/truth.json atomically (a reader never sees half a file)."""
    run_dir = Path(run_dir)
    run_dir.mkdir(parents=True, exist_ok=True)
    path = run_dir / "truth.json"
    tmp = path.with_suffix(".json.tmp")
    tmp.write_text(result.model_dump_json(indent=1))
    os.replace(tmp, path)
    return path
