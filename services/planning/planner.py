"""The planning pillar's algorithm (paper §3.4, "Smooth MPC constrained Path Planning"), without I/O.

`Planner(cfg).update(x_v, obstacles, now) -> PlanOutput` once per Δt_path (and `react` between two, on new
obstacle inputs: the plan re-checked, replanned at once where it collides):
0. stuck?  The robot has stood within STUCK_RADIUS for STUCK_AFTER s on a plan that moves it (the safety
   supervisor refusing what the controller makes of a plan that grazes an object): the plan is dropped and
   the first attempt below lets the robot turn in place first (step 5b's free root), persons about or not;
1. goal reached?  (within planning.arrive_tolerance; latched while within ARRIVE_LATCH more, so noise on
   X_V near the goal does not restart the robot)
2. straight segment robot→goal free at the times the robot would be on it?  -> "straight"
3. else PRRT* (+ smoothing) -> resampled controller path, re-checked point by point -> "rrt";
   hysteresis: the previous plan's remaining part is kept while it is still collision-free and the new
   plan is not at least `improvement` (10 %) faster, so the robot does not switch sides every cycle;
4. no new path: keep the previous one while it is still free ("hold");
5. still nothing: steps 2-4 once more in the same cycle with the safety radii scaled by
   planning.fallback_radius_scale (never below an object's contact radius, its extent plus the robot's
   footprint, plus the safety supervisor's margin and FALLBACK_TRACKING_SLACK) and no search margin (a narrow corridor, e.g. between markers whose
   estimates are a little off, must not stop the robot for good: with no_path control stops, the camera
   sees the same scene and nothing changes); such a plan is published as usual with a warning;
5b. still nothing: PRRT* once more with the full radii and the root's edges free in every direction, the
   robot turning in place first (a dead end: the robot went round a marker on the side where the corridor
   to the next one turns out closed, and every direction within ψ_max of its heading is blocked; seen in
   1 static_objects run in 20, parked for good before this); not with persons about, who move on;
5b'. still nothing, the robot standing without a path since the last cycle, among static objects only: the
   free-root attempts again with the lattice search (lattice.py) instead of PRRT*: resolution-complete, it finds
   a narrow way that sampling finds by chance only (mixed_sizes_clear: a gap that the ultrasonic zone lets the
   robot through on a few headings only);
5c. still nothing, and a person (a moving obstacle) would reach the robot where it stands within the horizon:
   evade.  Standing still is what `no_path` does, and a walker who comes at the robot walks into it; so the
   planner tries short moves at robot.v_max (EVADE_RINGS around the robot, inside the work area, turning in
   place first where needed) followed by standing there until the horizon, and takes the one with the most clearance
   over that time, if it beats standing still by EVADE_GAIN.  Published as an "rrt" plan that is not kept
   as the previous plan (the next cycle plans to the goal again);
6. else "no_path" (empty; control stops).
If the goal lies inside a safety circle, the plan ends at the nearest free point of the goal region
(planning.goal_tolerance, inside the work area); none -> that attempt fails ("goal blocked" logged).
A path that enters a safety circle (of the radii of the attempt that made it) is never returned, except an
evasive one (5c, `evasive`): the least bad move when a person walks at the robot, which may still enter his.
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
from services.planning.lattice import lattice_path
from services.planning.prrt_star import PRRTStar, straight_line_collides
from services.planning.resample import T, THETA, V, X, Y, resample_cornered, resample_path
from services.planning.ultrasonic import UltrasonicZone, ZoneSpec

log = logging.getLogger("planning")

STUCK_AFTER = 3.0               # [s] standing this long on a plan that moves it: recovery (step 0)
STUCK_RADIUS = 0.03             # [m] ... within this distance
STUCK_TURN = 0.1                # [rad] ... and within this heading
LATER_BUDGET = 0.2               # share of planning.time_budget an attempt after the first gets at least
ESCAPE_ALIGN = math.radians(0.5)  # [rad] escaping a circle: the heading error left by the turn in place first
FALLBACK_TRACKING_SLACK = 0.06   # [m] the MPC's tracking error on a fallback plan, beyond the supervisor's margin
MOVED_ARRIVE_MIN = 0.08         # [m] see update(): above the controller's PATH_END_TOLERANCE
REACT_SEARCH_SHARE = 0.2        # share of planning.time_budget a reaction's search gets (react)
ARRIVE_LATCH = 0.05              # [m] X_V noise near the goal; twice arrive_tolerance before let a robot that
#                                 braked through the goal region at 0.5 m/s stop 0.20 m off and call it arrived
ARRIVAL_ZONE_SHARE = 0.5        # share of planning.arrive_tolerance around the goal exempt from the ultrasonic zone
KEPT_HEADING_MAX = 0.35         # [rad] a kept plan's heading this far off the robot's: it turns back onto it first
EVADE_RINGS = (0.3, 0.5, 0.8)   # [m] evasion targets around the robot (5c)
EVADE_ANGLES = 16
EVADE_GAIN = 0.05               # [m] an evasion must keep this much more clearance than standing still
EVADE_STEP = 0.25               # [s] time step of the standing-still checks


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
    evasive: bool = False                         # step 5c: a move out of a person's way, not a plan to the goal
    kept: bool = False                            # the rest of the last plan made (rrt kept, or hold)
    budget_cut: bool = False                      # a search of this cycle ended on planning.time_budget

    @property
    def duration(self) -> float:
        return float(self.points[-1, T]) if len(self.points) else math.inf

    def path_fields(self, max_obstacle_points: int = m.MAX_OBSTACLES) -> dict:
        """Fields of a common.messages.Path (everything but the header)."""
        pts = [m.PathPoint(x=float(p[X]), y=float(p[Y]), theta=float(wrap(float(p[THETA]))), v=float(p[V]),
                           t=max(0.0, float(p[T]))) for p in self.points[:m.MAX_PATH_POINTS]]
        obs = []
        for ob in self.obstacles:
            for k in range(len(ob.t)):
                if len(obs) >= max_obstacle_points:
                    break
                obs.append(m.Obstacle(x=float(ob.x[k]), y=float(ob.y[k]), radius=float(ob.radius + ob.spread[k]),
                                      t=max(0.0, float(ob.t[k])), id=max(0, int(ob.id))))
        return dict(status=self.status, goal_x=float(self.goal[0]), goal_y=float(self.goal[1]), points=pts,
                    obstacles=obs, plan_time=float(self.plan_time), iterations=int(self.iterations),
                    evasive=self.evasive, kept=self.kept, budget_cut=self.budget_cut)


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
        self.zone_spec = ZoneSpec.from_config(cfg)       # the robot app's ultrasonic stop (None: it has none)
        # the last plan *made* (straight or PRRT*), t relative to _prev_stamp; a kept or held plan is cut from
        # it, so the robot's offset is always measured against a real plan, never against its own last pose
        self._prev: np.ndarray | None = None
        self._prev_stamp = 0.0
        self._arrived = False
        self._arrived_at: tuple[float, float] | None = None    # the (possibly moved) goal reached
        self._blocked_logged = -math.inf           # pipeline time of the last "goal blocked" log line
        self.last_prrt = None                      # the last PRRTResult (tree, raw and smoothed path)
        self.used_fallback = False                 # the last plan was made with the reduced radii
        self._still_since: tuple[float, np.ndarray] | None = None   # (time, pose) the robot last moved from
        self.recoveries = 0                        # stuck recoveries (step 0) so far
        self._budget_cut = False                   # this cycle: a PRRT* search ended on its time budget
        self._last_status = ""                     # the status of the last plan published
        self._last_fallback = False                # ... made or kept with the fallback radii (step 5)
        self._last_evasive = False                 # ... an evasion (step 5c)

    def reset(self) -> None:
        self._prev, self._arrived, self._arrived_at = None, False, None
        self._still_since = None

    def _stuck(self, pose, now: float) -> bool:
        """Step 0: the robot has stood within STUCK_RADIUS, its heading within STUCK_TURN, for STUCK_AFTER seconds
        on a plan that asks it to move (the safety supervisor refuses what the controller makes of it, or the
        controller cannot follow it).  Holding that plan would hold the robot for good.  The clock runs only while
        there is a plan (a robot that stood without one, then got a plan starting with a turn in place, was found
        stuck at once and the plan dropped, cycle after cycle: mixed_sizes_clear), and a turn counts as moving."""
        pos = np.array(pose[:2], dtype=float)
        s = self._still_since
        if (self._prev is None or s is None or np.hypot(*(pos - s[1][:2])) > STUCK_RADIUS
                or abs(wrap(pose[2] - s[1][2])) > STUCK_TURN):
            self._still_since = (now, np.array(pose[:3], dtype=float))
            return False
        return now - s[0] >= STUCK_AFTER

    # ------------------------------------------------------------------------------------------------------
    def resample(self, poly, heading: float, cornered: bool = False, **kw) -> np.ndarray:
        if cornered:
            return resample_cornered(poly, heading, self.pcfg.speed, self.dt_c, self.w_max)
        return resample_path(poly, heading, self.pcfg.speed, self.dt_c, self.w_max, **kw)

    def points_collide(self, pts: np.ndarray, obs: ObstacleSet) -> bool:
        """The controller path enters a safety circle, or one of its poses (with its own heading: turns in place
        included) has a static object in the ultrasonic zone."""
        if len(pts) == 0:
            return True
        if obs.zone is not None and bool(np.any(obs.zone.blocked(pts[:, X], pts[:, Y], pts[:, THETA]))):
            return True
        return path_collides(pts[:, :2], pts[:, T], obs)

    def _remaining_previous(self, pose, now: float, obs: ObstacleSet) -> np.ndarray | None:
        """The part of the last path still ahead of the robot, re-timed from now, if still free.

        The robot is projected onto the segments of the last plan made (not onto its points, and not onto a
        kept copy): the remaining path is the robot's position followed by the plan's points after its
        projection.  Before, the closest point of the last *published* path was moved to the robot, and the next
        cycle measured the robot against that moved point, i.e. against its own last position: a robot that had
        drifted 7 cm off its plan's third point kept a path back to that point for good (its head followed the
        robot, its tail stayed, hysteresis never replaced it as its point count looked short), and the MPC,
        asked to go backwards, parked the robot (about 1 static_objects run in 20).
        The segment is searched only up to where the robot could be by now (its time stamp plus the time to
        cover max_offset), so a path that comes back near itself cannot make the plan skip ahead; the heading
        orders coincident (turn-in-place) points."""
        if self._prev is None or len(self._prev) < 2:
            return None
        P = self._prev
        t_reach = (now - self._prev_stamp) + self.max_offset / self.pcfg.speed
        hi = min(len(P) - 1, max(1, int(np.searchsorted(P[:, T], t_reach, side="right"))))
        a, b = P[:hi, :2], P[1:hi + 1, :2]
        d = b - a
        dd = np.einsum("ij,ij->i", d, d)
        u = np.clip(np.einsum("ij,ij->i", np.asarray(pose[:2]) - a, d) / np.where(dd > 0, dd, 1.0), 0.0, 1.0)
        proj = a + u[:, None] * d
        dist = np.hypot(proj[:, 0] - pose[0], proj[:, 1] - pose[1])
        k = int(np.argmin(dist ** 2 + 0.01 * wrap(P[1:hi + 1, THETA] - pose[2]) ** 2))
        if dist[k] > self.max_offset:
            return None
        j = k + 1 if (u[k] < 1.0 - 1e-9 or k + 2 >= len(P)) else k + 2     # the first point ahead of the robot
        start = P[j - 1].copy()
        start[X], start[Y] = pose[0], pose[1]                # it starts where the robot is
        target = start[THETA]                                # the heading the rest drives off with
        in_turn = bool(dd[k] <= 1e-12)
        if in_turn:
            # the robot is within a turn on the spot of the plan: it starts from the heading it has, past the
            # points of the turn it has already turned through (the point before the nearest heading, kept as
            # the start, had the zone judge a heading the robot had left: a lattice plan, found at the start of
            # mixed_sizes_clear facing an object 0.05 m outside the ultrasonic stop, was dropped for it a cycle
            # later, and plan and no_path alternated for 10 s)
            turn_dir = np.sign(wrap(P[k + 1, THETA] - P[k, THETA]))
            while (j < len(P) - 1 and np.hypot(*(P[j, :2] - P[j - 1, :2])) < 1e-9
                   and turn_dir * wrap(P[j, THETA] - pose[2]) <= 0.0):
                j += 1
            start[THETA], start[V] = pose[2], 0.0
            target = P[j, THETA]
        rest = np.vstack([start, P[j:]])
        rest[:, T] = np.arange(len(rest)) * self.dt_c
        if len(rest) < 2 or self.points_collide(rest, obs):
            return None
        # the plan was made for the heading it has here; the robot may face elsewhere (the supervisor's look
        # round, or a refused turn).  Judged with the plan's headings alone, a kept plan had the controller turn
        # and drive at once while the robot faced a marker in the ultrasonic zone: the supervisor refused the
        # drive and the plan was held until stuck recovery dropped it (static_objects in CI, ended blocked);
        # dropped instead, the next plan started wherever the look round had left the robot facing, up a dead
        # end (CI, 6.6 m).  So beyond KEPT_HEADING_MAX the robot turns back onto the plan on the spot first, and
        # that turn is checked like the rest (within it, the ±15° beam sweeps nothing the plan's first pose
        # does not see)
        off = float(wrap(target - pose[2]))
        if abs(off) > KEPT_HEADING_MAX:
            step = 0.5 * self.w_max * self.dt_c               # resample_path's turn on the spot
            hs = pose[2] + np.sign(off) * np.arange(0.0, abs(off), step)
            turn = np.tile(start, (len(hs), 1))
            turn[:, THETA], turn[:, V] = wrap(hs), 0.0
            rest = np.vstack([turn, rest[1:] if in_turn else rest])   # in a turn: its start is turn[0]
            rest[:, T] = np.arange(len(rest)) * self.dt_c
            if self.points_collide(rest, obs):
                return None
        return rest

    def _commit(self, status, pts, goal, now, obstacles, iters, t0, smoothed=False, fresh=True,
                kept: bool | None = None) -> PlanOutput:
        """kept (default: not fresh): the points are the rest of the last plan made; an evasion is neither."""
        if status in ("straight", "rrt", "hold"):
            if fresh:                                  # a kept or held plan leaves the plan it was cut from
                self._prev, self._prev_stamp = pts, now
        else:
            self._prev = None
        kept = (not fresh and status in ("rrt", "hold")) if kept is None else kept
        self._last_status, self._last_evasive = status, False
        return PlanOutput(status, pts, goal, now, obstacles, iters, time.perf_counter() - t0, smoothed,
                          kept=kept, budget_cut=self._budget_cut)

    # sample rings of the goal region for free_goal (with the projections out of each circle)
    _RINGS, _ANGLES = 8, 72
    _GOAL_EPS = 1e-3          # a moved goal lies this far outside the circle, not on it [m]

    def free_goal(self, goal, obs: ObstacleSet) -> tuple[float, float] | None:
        """The goal if it is outside every static safety circle of `obs`, else the nearest free point of the
        goal region (radius goal_tolerance, inside the work area), else None (goal blocked).  Moving
        obstacles (a person walking past) do not move the goal: the timed checks wait for them to pass,
        and a moved goal would soon be latched as reached short of the real one."""
        gx, gy = goal
        sz, sr = obs.static_z, obs.static_r

        def clearance(x, y):
            z = np.asarray(x, dtype=float) + 1j * np.asarray(y, dtype=float)
            return np.min(np.abs(z[:, None] - sz[None, :]) - sr[None, :], axis=1)

        if len(sz) == 0 or clearance([gx], [gy])[0] > 0.0:
            return goal
        tol = self.pcfg.goal_tolerance
        cand = []
        # nearest point outside each circle alone: straight out from its centre (exact for one circle)
        for oz, r in zip(sz, sr):
            d = abs(complex(gx, gy) - oz)
            if 1e-9 < d < r:
                s = (r - d + self._GOAL_EPS) / d
                cand.append((gx + s * (gx - oz.real), gy + s * (gy - oz.imag)))
        # several circles: the nearest free point of a polar grid (spacing ≤ tol/8 radially)
        rr = tol * np.arange(1, self._RINGS + 1) / self._RINGS
        aa = np.linspace(0.0, 2 * math.pi, self._ANGLES, endpoint=False)
        R, A = np.meshgrid(rr, aa)
        cx = np.concatenate([np.array([c[0] for c in cand]), (gx + R * np.cos(A)).ravel()])
        cy = np.concatenate([np.array([c[1] for c in cand]), (gy + R * np.sin(A)).ravel()])
        x0, x1, y0, y1 = self.pcfg.work_area
        d = np.hypot(cx - gx, cy - gy)
        ok = ((d <= tol + 1e-12) & (cx >= x0) & (cx <= x1) & (cy >= y0) & (cy <= y1)
              & (clearance(cx, cy) > 0.0))
        if not np.any(ok):
            return None
        j = int(np.flatnonzero(ok)[np.argmin(d[ok])])
        return float(cx[j]), float(cy[j])

    def evade(self, pose, obstacles: list[Obstacle]) -> np.ndarray | None:
        """Step 5c: the short move with the most clearance over the horizon (moving, then standing at its end),
        or None if standing still keeps clear or no move beats it by EVADE_GAIN."""
        pos = np.array(pose[:2], dtype=float)
        obs = ObstacleSet(obstacles, escape_from=pos)
        horizon = self.pcfg.horizon

        def standing(x: float, y: float, t_from: float) -> float:
            tt = np.arange(t_from, max(horizon, t_from) + 1e-9, EVADE_STEP)
            return float(np.min(obs.clearance(np.full_like(tt, x), np.full_like(tt, y), tt)))

        still = standing(pos[0], pos[1], 0.0)
        if still > 0.0:
            return None
        x0, x1, y0, y1 = self.pcfg.work_area
        best, best_pts = still + EVADE_GAIN, None
        for r in EVADE_RINGS:
            for a in np.linspace(0.0, 2 * math.pi, EVADE_ANGLES, endpoint=False):
                q = pos + r * np.array([math.cos(a), math.sin(a)])
                if not (x0 <= q[0] <= x1 and y0 <= q[1] <= y1):
                    continue
                # at the robot's operational top speed: getting out of the way is not cruising
                pts = resample_path(np.array([pos, q]), pose[2], self.cfg.robot.v_max, self.dt_c, self.w_max,
                                    align_threshold=self.pcfg.psi_max)
                if len(pts) < 2:
                    continue
                z = pts[:, X] + 1j * pts[:, Y]
                moving = float(np.min(obs.segment_clearance(z[:-1], z[1:], pts[:-1, T], pts[1:, T])))
                score = min(moving, standing(pts[-1, X], pts[-1, Y], float(pts[-1, T])))
                if score > best:
                    best, best_pts = score, pts
        return best_pts

    def _attempt(self, pose, goal, obs: ObstacleSet, obs_search: ObstacleSet, now: float, budget: float,
                 free_root: bool = False):
        """Steps 2-4 with one set of radii: (status, points, iterations, smoothed, fresh) or (None, ..., iterations);
        fresh: the points are a new plan, not the remaining part of the last one."""
        pos = np.array(pose[:2])
        # paper steps 1-2: the shortest path, if it is free
        if not straight_line_collides(pos, goal, obs_search, self.pcfg.speed):
            pts = self.resample(np.array([pos, goal]), pose[2])
            if not self.points_collide(pts, obs):
                return "straight", pts, 0, False, True

        new_pts, iters, smoothed = None, 0, False
        if self.pcfg.algo == "prrt_star":
            cfg0 = self.prrt.cfg
            update = {"time_budget": budget} if budget < cfg0.time_budget else {}
            if any(ob.label == "person" for ob in obs_search.obstacles):
                # searching on past max_iter is for static narrow passages; a person in the way moves on (and
                # step 5c's evasion handles one coming at the robot), and a search against moving obstacles
                # costs more per iteration: it would only spend the cycle's time budget
                update["max_iter_unfound"] = cfg0.max_iter
            if update:
                self.prrt.cfg = cfg0.model_copy(update=update)
            try:
                res = self.prrt.plan(pos, pose[2], goal, obs_search, free_root=free_root)
            finally:
                self.prrt.cfg = cfg0
            self.last_prrt = res
            iters = res.iterations
            self._budget_cut |= res.budget_cut
            if res.found:
                # a free root may leave at any angle: beyond ψ_max the robot turns in place first
                align = {"align_threshold": self.pcfg.psi_max} if free_root else {}
                tries = ([(res.smoothed, True, align)] if res.smoothed is not None else []) + [(res.path, False, align)]
                if obs.escaping:
                    # inside a circle, the resampler's rounded first corner (turning while it drives off along
                    # the old heading) comes closer, which escape mode forbids: turn in place onto the path first
                    tries.append((res.path, False, {"align_threshold": ESCAPE_ALIGN, "align_tolerance": ESCAPE_ALIGN}))
                if obs.zone is not None and len(obs.zone):
                    # a rounded corner swings the heading past the segments' and can point the ultrasonic beam at
                    # an object the tree's edges kept out of it: the tree path with its corners turned on the spot
                    tries.append((res.path, False, {"cornered": True}))
                for poly, sm, kw in tries:
                    pts = self.resample(poly, pose[2], **kw)
                    if not self.points_collide(pts, obs):
                        new_pts, smoothed = pts, sm
                        break
                if new_pts is None:
                    log.info("planning: PRRT* path fails the check after resampling; not used")
        prev = self._remaining_previous(pose, now, obs)
        if new_pts is not None:
            if prev is not None and new_pts[-1, T] > (1.0 - self.improvement) * prev[-1, T]:
                return "rrt", prev, iters, False, False
            return "rrt", new_pts, iters, smoothed, True
        if prev is not None:
            return "hold", prev, iters, False, False
        return None, None, iters, False, False

    def _lattice_attempt(self, pose, goal, obs: ObstacleSet, obs_search: ObstacleSet):
        """The lattice search (lattice.py) on the search set, driven with its corners turned on the spot, checked
        on the exact set: ("rrt", points, 0, False, True) or (None, ...)."""
        if any(ob.label == "person" or not ob.is_static for ob in obs_search.obstacles):
            return None, None, 0, False, False            # static scenes only: the timed checks are PRRT*'s
        poly = lattice_path(pose, goal, ARRIVAL_ZONE_SHARE * self.pcfg.arrive_tolerance, obs_search,
                            self.pcfg.work_area)
        if poly is None or len(poly) < 2:
            return None, None, 0, False, False
        pts = self.resample(poly, pose[2], cornered=True)
        if self.points_collide(pts, obs):
            log.info("planning: lattice path fails the check after resampling; not used")
            return None, None, 0, False, False
        return "rrt", pts, 0, False, True

    def _fallback_obstacles(self, obstacles: list[Obstacle]) -> list[Obstacle]:
        """Step 5's radii: × fallback_radius_scale, never closer than the safety supervisor lets the robot come
        (it would stop the robot on such a plan, and the plan, still free, would be held for good), plus the
        controller's tracking error."""
        floor = self.cfg.safety.margin + FALLBACK_TRACKING_SLACK
        return [ob.scaled(self.pcfg.fallback_radius_scale, floor) for ob in obstacles]

    def react(self, x_v, obstacles: list[Obstacle], now: float) -> PlanOutput | None:
        """Between two cycles (planning.react, issue 15): the obstacles have changed (a new map_obj or t_obj).
        The plan goes on while it is still free of them: the rest of it, re-timed from now and checked as step 3
        checks a kept plan (the radii it was made with, the ultrasonic zone), is published again, the decision
        taken on the new input.  Where it is not free (or the robot has arrived, or there is no plan to go on
        with: an evasion, no_path with a person about) a quick cycle runs now (`update` with REACT_SEARCH_SHARE
        of the search time and the safety radii only): a person who steps into the plan is planned round, or
        stopped for (no_path), within a fraction of planning.dt (a full search with persons about took up to
        0.36 s, during which the planner heard nothing); the full search (fallback radii, free root, stuck
        recovery, the lattice) stays paced by planning.dt.  None: nothing to publish (no_path among static
        objects only, where quick searches found and lost narrow fallback plans and goal_enclosed crept instead
        of ending blocked; a non-finite state)."""
        t0 = time.perf_counter()
        quick = REACT_SEARCH_SHARE * self.pcfg.time_budget
        if self._last_status == "goal_reached":
            return self.update(x_v, obstacles, now, time_budget=quick)     # cheap, and it notices the robot pushed off the goal
        pose = _pose_of(x_v)
        if not all(math.isfinite(v) for v in pose):
            return None
        if self._last_evasive or self._last_status not in ("straight", "rrt", "hold") or self._prev is None:
            if self._last_status == "no_path" and all(ob.is_static for ob in obstacles):
                return None          # nothing moves: the cycle's full search (quick ones let goal_enclosed creep)
            return self.update(x_v, obstacles, now, time_budget=quick)
        goal = (float(self.pcfg.goal[0]), float(self.pcfg.goal[1]))
        if math.hypot(goal[0] - pose[0], goal[1] - pose[1]) <= self.pcfg.arrive_tolerance:
            return self.update(x_v, obstacles, now, time_budget=quick)
        obs_list = self._fallback_obstacles(obstacles) if self._last_fallback else obstacles
        zone = None
        if self.zone_spec is not None:
            zone = UltrasonicZone(obs_list, self.zone_spec, pose)
            zone.arrive_at((float(self._prev[-1, X]), float(self._prev[-1, Y])),
                           ARRIVAL_ZONE_SHARE * self.pcfg.arrive_tolerance)
        rest = self._remaining_previous(pose, now, ObstacleSet(obs_list, escape_from=np.array(pose[:2]), zone=zone))
        if rest is None:
            return self.update(x_v, obstacles, now, time_budget=quick)
        self._budget_cut = False
        return self._commit(self._last_status, rest, goal, now, obs_list, 0, t0, fresh=False, kept=True)

    def update(self, x_v, obstacles: list[Obstacle], now: float, time_budget: float | None = None) -> PlanOutput:
        """time_budget: the cycle's search time instead of planning.time_budget (react's quick searches, which
        also leave out the lattice search of a robot standing without a path)."""
        t0 = time.perf_counter()
        quick = time_budget is not None
        time_budget = self.pcfg.time_budget if time_budget is None else float(time_budget)
        self.used_fallback = False
        self._budget_cut = False
        goal = (float(self.pcfg.goal[0]), float(self.pcfg.goal[1]))
        pose = _pose_of(x_v)
        if not all(math.isfinite(v) for v in pose):
            log.error("planning: non-finite robot state %s, no plan", pose)
            return self._commit("no_state", np.zeros((0, 5)), goal, now, obstacles, 0, t0)
        pos = np.array(pose[:2])
        tol = self.pcfg.arrive_tolerance

        def arrived(target) -> PlanOutput:
            self._arrived, self._arrived_at = True, target
            pts = np.array([[target[0], target[1], pose[2], 0.0, 0.0]])
            return self._commit("goal_reached", pts, goal, now, obstacles, 0, t0)

        d_goal = math.hypot(goal[0] - pose[0], goal[1] - pose[1])
        at = self._arrived_at if self._arrived_at is not None else goal
        if d_goal <= tol or (self._arrived and math.hypot(at[0] - pose[0], at[1] - pose[1]) <= tol + ARRIVE_LATCH):
            return arrived(at if self._arrived else goal)
        self._arrived, self._arrived_at = False, None

        scale = self.pcfg.fallback_radius_scale
        # (obstacles, search margin, fallback radii, free root, lattice search instead of PRRT*)
        attempts = [(obstacles, self.search_margin, False, False, False)]
        # (a quick search, react's: the safety radii only, and no stuck recovery; the cycle does the rest)
        if not quick and self._stuck(pose, now):
            # recovery (as navigation stacks rotate in place): forget the held plan and let the new one start
            # with a turn in place, whatever is about (the turn sweeps nothing of a round footprint)
            self.recoveries += 1
            log.warning("planning: the robot has not moved for %.1f s on its plan: dropping the plan, replanning "
                        "with a turn in place allowed (recovery %d)", STUCK_AFTER, self.recoveries)
            self._prev, self._still_since = None, (now, np.array(pose[:3], dtype=float))
            if self.pcfg.algo == "prrt_star":
                attempts.insert(0, (obstacles, self.search_margin, False, True, False))
        fallback_obs = None
        if scale < 1.0 and not quick:
            fallback_obs = self._fallback_obstacles(obstacles)
            attempts.append((fallback_obs, 0.0, True, False, False))
        if self.pcfg.algo == "prrt_star" and not any(ob.label == "person" for ob in obstacles) and not quick:
            # only among static objects: a person blocking the way moves on, so waiting is better there; and
            # with the fallback radii too (a robot that drove a narrow passage on a fallback plan and now
            # stands inside a circle, facing it, has its way out only behind it)
            attempts.append((obstacles, self.search_margin, False, True, False))
            if fallback_obs is not None:
                attempts.append((fallback_obs, 0.0, True, True, False))
        iters_all, blocked = 0, False
        budget = time_budget
        # standing without a path among static objects (last cycle no_path): the cycle's worst-case search time
        # split evenly, as no attempt is known to be the promising one; with the trees of failed searches grown
        # on from cycle to cycle (PRRTStar._kept), a narrow way that 4000 iterations rarely find is found in a
        # few cycles (mixed_sizes_clear: a 0.75 m gap the fallback radii leave 0.23 m of, which the ultrasonic
        # zone lets the robot enter on a few headings only); the first attempt's full budget went to the
        # safety radii, under which the gap is closed
        even = (self._last_status == "no_path" and not any(ob.label == "person" for ob in obstacles)
                and len(attempts) > 1 and not quick)
        if even:
            budget = time_budget * (1.0 + LATER_BUDGET * (len(attempts) - 1)) / len(attempts)
            # and, last, the lattice search (lattice.py): resolution-complete where sampling finds a narrow way by
            # chance only; about 0.5 s each, so only while the robot stands without a path
            attempts += [(obs_list, margin, fb, True, True) for obs_list, margin, fb, _fr, _l in attempts
                         if _fr and not _l]
        for obs_list, margin, fallback, free_root, lattice in attempts:
            zone = zone_search = None
            if self.zone_spec is not None:
                zone = UltrasonicZone(obs_list, self.zone_spec, pose)
                zone_search = UltrasonicZone(obs_list, self.zone_spec.widened(), pose)
            obs = ObstacleSet(obs_list, escape_from=pos, zone=zone)               # the final, exact check
            obs_search = ObstacleSet(obs_list, escape_from=pos, inflate=margin, zone=zone_search)
            target = self.free_goal(goal, obs_search)
            blocked = target is None
            if blocked:
                continue
            if zone is not None:
                # within this of the goal the robot has arrived whatever its beam meets (ultrasonic.py); the rest
                # of arrive_tolerance is room for the estimate's error and the controller's stop short of the end
                zone.arrive_at(target, ARRIVAL_ZONE_SHARE * tol)
                zone_search.arrive_at(target, ARRIVAL_ZONE_SHARE * tol)
            # a goal moved out of a safety circle: arrived once within arrive_tolerance of the goal through the
            # target (nearer the target, by MOVED_ARRIVE_MIN at least), not within it of the target alone: with
            # both tolerances added up the robot stood 0.22 m from a goal 0.06 m from its target
            if target != goal and math.hypot(target[0] - pose[0], target[1] - pose[1]) <= max(
                    MOVED_ARRIVE_MIN, tol - math.hypot(target[0] - goal[0], target[1] - goal[1])):
                return arrived(target)
            if (fallback or free_root) and not even:
                # the cycle's search time: what the first attempt left, but at least LATER_BUDGET of the budget
                # (a search that finds nothing runs on past max_iter until its budget is spent: with half the
                # budget for each of three later attempts a blocked cycle could take 1.25 s, over planning.dt)
                budget = max(LATER_BUDGET * time_budget, time_budget - (time.perf_counter() - t0))
            if lattice:
                status, pts, iters, smoothed, fresh = self._lattice_attempt(pose, target, obs, obs_search)
            else:
                status, pts, iters, smoothed, fresh = self._attempt(pose, target, obs, obs_search, now, budget,
                                                                    free_root)
            iters_all += iters
            if status is None:
                continue
            if fallback:
                self.used_fallback = True
                log.warning("planning: no path with the safety radii; %s plan with reduced clearance "
                            "(radii × %.2f, no search margin)", status, scale)
            if lattice:
                log.warning("planning: no PRRT* path; lattice plan (%d points)", len(pts))
            elif free_root:
                log.warning("planning: no path ahead of the robot; %s plan that turns it round first", status)
            if target != goal:
                log.debug("planning: goal (%.2f, %.2f) inside a safety circle; planning to (%.2f, %.2f)",
                         goal[0], goal[1], target[0], target[1])
            self._last_fallback = fallback
            return self._commit(status, pts, goal, now, obs_list, iters_all, t0, smoothed, fresh)
        if any(not ob.is_static for ob in obstacles):
            pts = self.evade(pose, obstacles)
            if pts is not None:
                log.warning("planning: no path, and a person would reach the robot where it stands: evading to "
                            "(%.2f, %.2f)", pts[-1, X], pts[-1, Y])
                out = self._commit("rrt", pts, goal, now, obstacles, iters_all, t0, False, fresh=False, kept=False)
                out.evasive = self._last_evasive = True
                return out
        if blocked and now - self._blocked_logged >= 1.0:
            self._blocked_logged = now
            log.warning("planning: goal (%.2f, %.2f) blocked: no free point within %.2f m of it, even with the "
                        "safety radii × %.2f", goal[0], goal[1], self.pcfg.goal_tolerance, scale)
        return self._commit("no_path", np.zeros((0, 5)), goal, now, obstacles, iters_all, t0)
