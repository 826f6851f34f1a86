"""Planning service: x_v + map_obj / t_obj / p_obj -> path every planning.dt (paper §3.4, Table 8), and with
planning.react on each new obstacle input too (the plan re-checked, replanned at once where it collides).

Subscriptions follow the configuration: map_obj only if Mapping is active, t_obj only if Prediction is
active, p_obj only if Mapping is off (then each detection set is taken to the world frame with the x_v
current when it arrives).  A disabled pillar is simply not listened to.  The loop only does I/O and pacing;
the algorithm is `Planner.update` (planner.py).
"""
from __future__ import annotations

import math
import threading

from common.clock import Rate
from common.runtime import ServiceContext, base_parser, service_main
from services.planning.obstacles import (merge_obstacles, obstacles_from_map_obj, obstacles_from_p_obj,
                                         obstacles_from_t_obj)
from services.planning.planner import Planner

NAME = "planning"


class ObstacleInputs:
    """Holds the newest obstacle inputs and turns them into one obstacle list (world frame, t from now)."""

    def __init__(self, cfg, log, wake: threading.Event | None = None):
        """wake (planning.react): set when an input brings new detections or predictions (a map_obj whose
        p_obj_stamp moved on: the map publishes every mapping.dt, mostly unchanged)."""
        self.cfg, self.log, self.wake = cfg, log, wake
        self._lock = threading.Lock()
        self.map_obj = None
        self.t_obj = None
        self.p_obj_obstacles = []          # already in the world frame (x_v at arrival)
        self.p_obj_stamp = None
        self.prediction_stale = False       # Prediction is on, but its t_obj stopped (logged once per change)
        self._started = None
        self.used = {"map_stamp": -1.0, "t_obj_stamp": -1.0, "p_obj_stamp": -1.0}   # of the last obstacles()

    def on_map_obj(self, msg) -> None:
        with self._lock:
            fresh = self.map_obj is None or msg.p_obj_stamp != self.map_obj.p_obj_stamp
            self.map_obj = msg
        if fresh and self.wake is not None:
            self.wake.set()

    def on_t_obj(self, msg) -> None:
        with self._lock:
            self.t_obj = msg
        if self.wake is not None:
            self.wake.set()

    def on_p_obj(self, msg, x_v) -> None:
        if x_v is None:
            self.log.warning("planning: p_obj before any x_v; cannot place it in the world frame, dropped")
            return
        obs = obstacles_from_p_obj(msg, x_v, self.cfg.planning, footprint=self.cfg.robot.footprint_radius)
        with self._lock:
            self.p_obj_obstacles, self.p_obj_stamp = obs, msg.header.stamp
        if self.wake is not None:
            self.wake.set()

    def obstacles(self, now: float) -> list:
        pc = self.cfg.planning
        with self._lock:
            map_obj, t_obj, p_obs, p_stamp = self.map_obj, self.t_obj, list(self.p_obj_obstacles), self.p_obj_stamp
        used = {"map_stamp": -1.0, "t_obj_stamp": -1.0, "p_obj_stamp": -1.0}
        fp = self.cfg.robot.footprint_radius
        static = obstacles_from_map_obj(map_obj, pc, fp) if map_obj is not None else []
        if map_obj is not None and self.cfg.estimation.mapping.active:
            used["map_stamp"] = float(map_obj.header.stamp)
        if not self.cfg.estimation.mapping.active:
            static = p_obs
            if p_stamp is not None:
                used["p_obj_stamp"] = float(p_stamp)
        moving = []
        if self.cfg.prediction.active:
            self._started = now if self._started is None else self._started
            age = math.inf if t_obj is None else now - t_obj.header.stamp
            stale = age > pc.horizon + pc.dt and now - self._started > pc.horizon + pc.dt
            if stale != self.prediction_stale:
                self.prediction_stale = stale
                if stale:
                    self.log.warning("planning: no t_obj for %s (Prediction stale or dead): planning with the "
                                     "persons where the map last saw them", "ever" if t_obj is None else
                                     f"{age:.1f} s")
                else:
                    self.log.warning("planning: t_obj from Prediction again")
        # predictions older than the horizon say nothing about now: fall back to the static estimates
        if t_obj is not None and now - t_obj.header.stamp <= pc.horizon + pc.dt:
            moving = obstacles_from_t_obj(t_obj, pc, now, fp)
            used["t_obj_stamp"] = float(t_obj.header.stamp)
            if not self.cfg.estimation.mapping.active and moving:
                static = []                # the same detections, predicted (ids are not comparable)
                used["p_obj_stamp"] = -1.0
        self.used = used
        return merge_obstacles(static, moving)


PROVENANCE_KEYS = {"map_stamp": "map_obj", "t_obj_stamp": "t_obj", "p_obj_stamp": "p_obj"}


def provenance(x_v, used: dict[str, float]) -> dict[str, float]:
    """header.inputs of a path: the x_v it started from and the obstacle inputs it avoided (path's *_stamp
    fields, -1 = none, left out)."""
    out = {"x_v": float(x_v.header.stamp)} if x_v is not None else {}
    out.update({PROVENANCE_KEYS[k]: v for k, v in used.items() if k in PROVENANCE_KEYS and v >= 0.0})
    return out


def run(ctx: ServiceContext) -> None:
    cfg = ctx.cfg
    pc = cfg.planning
    planner = Planner(cfg)
    wake = threading.Event() if pc.react else None
    inputs = ObstacleInputs(cfg, ctx.log, wake)
    x_v_latest = ctx.bus.latest("x_v")
    if cfg.estimation.mapping.active:
        ctx.bus.subscribe("map_obj", inputs.on_map_obj)
    else:
        ctx.bus.subscribe("p_obj", lambda msg: inputs.on_p_obj(msg, x_v_latest.get()))
    if cfg.prediction.active:
        ctx.bus.subscribe("t_obj", inputs.on_t_obj)
    pub = ctx.bus.publisher("path")
    ctx.log.info("planning: algo %s, goal %s, mapping %s, prediction %s, every %.2f s%s", pc.algo, pc.goal,
                 cfg.estimation.mapping.active, cfg.prediction.active, pc.dt,
                 " and on each new obstacle input" if pc.react else "")
    rate = Rate(pc.dt, ctx.clock, NAME, ctx.log)
    last_status = None
    while rate.sleep(ctx.stop, wake):
        now = ctx.clock.now()
        x_v, age = x_v_latest.get_with_age(now)
        fresh_state = x_v is not None and age <= pc.input_timeout and x_v.header.valid
        if rate.reacted:
            # between two cycles: the plan re-checked against the new obstacles (Planner.react)
            try:
                obstacles = inputs.obstacles(now)
                out = planner.react(x_v, obstacles, now) if fresh_state else None
            except Exception:
                ctx.log.exception("planning: re-check failed; the next cycle plans")
                out = None
            if not fresh_state:             # no state to plan from: said at once, as the cycle says it
                pub.publish(stamp=now, status="no_state", goal_x=float(pc.goal[0]), goal_y=float(pc.goal[1]),
                            points=[], inputs=provenance(x_v, inputs.used))
            elif out is not None:
                pub.publish(stamp=now, state_stamp=x_v.header.stamp, **inputs.used, **out.path_fields(),
                            inputs=provenance(x_v, inputs.used))
                if out.status != last_status:
                    ctx.log.info("planning: %s", out.status)
                    last_status = out.status
            continue
        if not fresh_state:
            status = "no_state"
            pub.publish(stamp=now, status="no_state", goal_x=float(pc.goal[0]), goal_y=float(pc.goal[1]),
                        points=[])
        else:
            try:
                out = planner.update(x_v, inputs.obstacles(now), now)
                status = out.status
                pub.publish(stamp=now, state_stamp=x_v.header.stamp, **inputs.used, **out.path_fields(),
                            inputs=provenance(x_v, inputs.used))
            except Exception:     # never leave control with an old path silently
                ctx.log.exception("planning: update failed; publishing no_path")
                status = "no_path"
                planner.reset()
                pub.publish(stamp=now, status="no_path", goal_x=float(pc.goal[0]), goal_y=float(pc.goal[1]),
                            points=[])
        if status != last_status:
            ctx.log.info("planning: %s", status)
            last_status = status


def main(argv: list[str] | None = None) -> int:
    return service_main(NAME, run, argv, base_parser(NAME, "PRRT* path planning with prediction"))
