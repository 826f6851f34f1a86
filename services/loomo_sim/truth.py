"""Ground-truth recording of a simulated run and the truth.json it leaves in the run directory."""
from __future__ import annotations

import json
import math
import os
from pathlib import Path

from .world import World

TRACE_FIELDS = ("t", "x", "y", "theta", "v_cmd", "w_cmd", "v", "w", "odom_x", "odom_y", "odom_theta")


class TruthRecorder:
    """Samples the world (called at 20 Hz of pipeline time by the robot loop)."""

    def __init__(self, world: World):
        self.world = world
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

    def result(self, scenario, cfg, outcome: str, t0_pipeline: float, stats: dict | None = None) -> dict:
        w = self.world
        goal = tuple(cfg.planning.goal)
        x, y, th = w.robot.pose
        return {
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
        }


def write_truth(run_dir: str | Path, result: dict) -> Path:
    """Write RUN_DIR/truth.json atomically (a reader never sees half a file)."""
    run_dir = Path(run_dir)
    run_dir.mkdir(parents=True, exist_ok=True)
    path = run_dir / "truth.json"
    tmp = path.with_suffix(".json.tmp")
    tmp.write_text(json.dumps(result, indent=1))
    os.replace(tmp, path)
    return path
