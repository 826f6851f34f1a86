"""The planning pillar's algorithm (paper §3.4, "Smooth MPC constrained Path Planning"), without I/O.

`Planner(cfg).update(x_v, obstacles, now) -> PlanOutput` once per Δt_path:
1. goal reached?  (within planning.arrive_tolerance; latched while within twice that, so noise on X_V
   near the goal does not restart the robot)
2. straight segment robot→goal free at the times the robot would be on it?  -> "straight"
3. else PRRT* (+ smoothing) -> resampled controller path, re-checked point by point -> "rrt";
   hysteresis: the previous plan's remaining part is kept while it is still collision-free and the new
   plan is not at least `improvement` (10 %) faster, so the robot does not switch sides every cycle;
4. no new path: keep the previous one while it is still free ("hold"), else "no_path" (empty; control stops).
A path that enters a safety circle is never returned.
"""
from __future__ import annotations

import logging
import math
import time
from dataclasses import dataclass, field

import numpy as np

from common import messages as m
from common.geometry import wrap
from services.planning.obstacles import Obstacle, ObstacleSet, path_collides
from services.planning.prrt_star import PRRTStar, straight_line_collides
from services.planning.resample import MAX_POINTS, T, THETA, V, X, Y, resample_path

log = logging.getLogger("planning")


@dataclass
class PlanOutput:
    status: str                                   # straight | rrt | hold | no_path | goal_reached | no_state
    points: np.ndarray                            # (K, 5): x, y, theta, v, t (t from `stamp`)
    goal: tuple[float, float]
    stamp: float                                  # pipeline time the plan refers to (t = 0)
    obstacles: list[Obstacle] = field(default_factory=list)
    iterations: int = 0
    plan_time: float = 0.0                        # wall seconds spent in update()
    smoothed: bool = False

    @property
    def duration(self) -> float:
        return float(self.points[-1, T]) if len(self.points) else math.inf

    def path_fields(self, max_obstacle_points: int = 2000) -> dict:
        """Fields of a common.messages.Path (everything but the header)."""
        pts = [m.PathPoint(x=float(p[X]), y=float(p[Y]), theta=float(wrap(float(p[THETA]))), v=float(p[V]),
                           t=max(0.0, float(p[T]))) for p in self.points[:MAX_POINTS]]
        obs = []
        for ob in self.obstacles:
            for k in range(len(ob.t)):
                if len(obs) >= max_obstacle_points:
                    break
                obs.append(m.Obstacle(x=float(ob.x[k]), y=float(ob.y[k]), radius=float(ob.radius),
                                      t=max(0.0, float(ob.t[k])), id=max(0, int(ob.id))))
        return dict(status=self.status, goal_x=float(self.goal[0]), goal_y=float(self.goal[1]), points=pts,
                    obstacles=obs, plan_time=float(self.plan_time), iterations=int(self.iterations))


def _pose_of(x_v) -> tuple[float, float, float]:
    if hasattr(x_v, "x"):
        return float(x_v.x), float(x_v.y), float(x_v.theta)
    x, y, th = (float(v) for v in list(x_v)[:3])
    return x, y, th


class Planner:
    def __init__(self, cfg, rng: np.random.Generator | None = None):
        self.cfg = cfg
        self.pcfg = cfg.planning
        self.dt_c = cfg.control.dt
        self.w_max = cfg.robot.w_max
        self.prrt = PRRTStar(cfg.planning, rng)
        self.improvement = cfg.planning.improvement
        self.max_offset = cfg.planning.max_offset        # robot further than this from the old plan -> it is not kept
        self.search_margin = cfg.planning.search_margin  # searched with radii + this; resampling rounds corners
        self._prev: np.ndarray | None = None       # last published path, t relative to _prev_stamp
        self._prev_stamp = 0.0
        self._arrived = False
        self.last_prrt = None                      # the last PRRTResult (tree, raw and smoothed path)

    def reset(self) -> None:
        self._prev, self._arrived = None, False

    # ------------------------------------------------------------------------------------------------------
    def resample(self, poly, heading: float) -> np.ndarray:
        return resample_path(poly, heading, self.pcfg.speed, self.dt_c, self.w_max)

    def points_collide(self, pts: np.ndarray, obs: ObstacleSet) -> bool:
        if len(pts) == 0:
            return True
        return path_collides(pts[:, :2], pts[:, T], obs)

    def _remaining_previous(self, pose, now: float, obs: ObstacleSet) -> np.ndarray | None:
        """The part of the last path from the robot's closest point on, re-timed from now, if still free.
        The closest point is searched only up to where the robot could be by now (its time stamp plus the
        time to cover max_offset), so a path that comes back near itself cannot make the plan skip ahead."""
        if self._prev is None or len(self._prev) < 2:
            return None
        P = self._prev
        t_reach = (now - self._prev_stamp) + self.max_offset / self.pcfg.speed
        hi = max(1, int(np.searchsorted(P[:, T], t_reach, side="right")))
        d2 = (P[:hi, X] - pose[0]) ** 2 + (P[:hi, Y] - pose[1]) ** 2
        # heading as a tie-break between coincident (turn-in-place) points
        d2 = d2 + 0.01 * wrap(P[:hi, THETA] - pose[2]) ** 2
        i = int(np.argmin(d2))
        if math.hypot(P[i, X] - pose[0], P[i, Y] - pose[1]) > self.max_offset:
            return None
        rest = P[i:].copy()
        rest[0, X], rest[0, Y] = pose[0], pose[1]        # it starts where the robot is
        rest[:, T] = np.arange(len(rest)) * self.dt_c
        if len(rest) < 2 or self.points_collide(rest, obs):
            return None
        return rest

    def _commit(self, status, pts, goal, now, obstacles, iters, t0, smoothed=False) -> PlanOutput:
        if status in ("straight", "rrt", "hold"):
            self._prev, self._prev_stamp = pts, now
        else:
            self._prev = None
        return PlanOutput(status, pts, goal, now, obstacles, iters, time.perf_counter() - t0, smoothed)

    def update(self, x_v, obstacles: list[Obstacle], now: float) -> PlanOutput:
        t0 = time.perf_counter()
        goal = (float(self.pcfg.goal[0]), float(self.pcfg.goal[1]))
        pose = _pose_of(x_v)
        if not all(math.isfinite(v) for v in pose):
            log.error("planning: non-finite robot state %s, no plan", pose)
            return self._commit("no_state", np.zeros((0, 5)), goal, now, obstacles, 0, t0)
        pos = np.array(pose[:2])
        d_goal = math.hypot(goal[0] - pose[0], goal[1] - pose[1])
        tol = self.pcfg.arrive_tolerance
        if d_goal <= tol or (self._arrived and d_goal <= 2 * tol):
            self._arrived = True
            pts = np.array([[goal[0], goal[1], pose[2], 0.0, 0.0]])
            return self._commit("goal_reached", pts, goal, now, obstacles, 0, t0)
        self._arrived = False
        obs = ObstacleSet(obstacles, escape_from=pos)                     # the final, exact check
        obs_search = ObstacleSet(obstacles, escape_from=pos, inflate=self.search_margin)

        # paper steps 1-2: the shortest path, if it is free
        if not straight_line_collides(pos, goal, obs_search, self.pcfg.speed):
            pts = self.resample(np.array([pos, goal]), pose[2])
            if not self.points_collide(pts, obs):
                return self._commit("straight", pts, goal, now, obstacles, 0, t0)

        new_pts, iters, smoothed = None, 0, False
        if self.pcfg.algo == "prrt_star":
            res = self.prrt.plan(pos, pose[2], goal, obs_search)
            self.last_prrt = res
            iters = res.iterations
            if res.found:
                tries = ([(res.smoothed, True)] if res.smoothed is not None else []) + [(res.path, False)]
                for poly, sm in tries:
                    pts = self.resample(poly, pose[2])
                    if not self.points_collide(pts, obs):
                        new_pts, smoothed = pts, sm
                        break
                if new_pts is None:
                    log.info("planning: PRRT* path fails the check after resampling; not used")
        prev = self._remaining_previous(pose, now, obs)
        if new_pts is not None:
            if prev is not None and new_pts[-1, T] > (1.0 - self.improvement) * prev[-1, T]:
                return self._commit("rrt", prev, goal, now, obstacles, iters, t0)
            return self._commit("rrt", new_pts, goal, now, obstacles, iters, t0, smoothed)
        if prev is not None:
            return self._commit("hold", prev, goal, now, obstacles, iters, t0)
        return self._commit("no_path", np.zeros((0, 5)), goal, now, obstacles, iters, t0)
