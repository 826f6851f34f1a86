"""Prediction RRT* (paper §3.4, steps 1-8) and the straight-line test of "Smooth MPC constrained Path Planning".

Cost is time (t = d / speed) and every edge is checked against each obstacle at the time the robot would be
on it, so predicted trajectories (T_obj) are avoided where the obstacle will be, not where it is now.

Differences from the original code, on purpose (original-system.md §c.4, §f):
* the straight-line test checks the *segment* start→goal (not the infinite line, §f.4) at t = distance/speed;
* the turn limit ψ_max is the turn relative to the *parent* edge (the original clamped the absolute heading);
* each obstacle is interpolated at each edge point's own time (§f.3), ids are never times (§f.5);
* the rotation before the smoothing spline is in radians (§f.2), and a smoothed path is only used if it is
  still collision-free.
Nodes live in preallocated numpy arrays; nearest/neighbour queries and collision checks are vectorised.
"""
from __future__ import annotations

import math
import time
from dataclasses import dataclass, field

import numpy as np
from scipy.interpolate import UnivariateSpline

from common.geometry import wrap
from services.planning.obstacles import CHECK_STEP, ObstacleSet, path_collides


def straight_line_collides(start_xy, goal_xy, obstacles, speed: float, step: float = CHECK_STEP,
                           t0: float = 0.0, escape_from=None) -> bool:
    """Paper steps 1-2: does the segment start→goal, driven at `speed` from time t0, enter a safety circle?"""
    start = np.asarray(start_xy, dtype=float)
    goal = np.asarray(goal_xy, dtype=float)
    obs = obstacles if isinstance(obstacles, ObstacleSet) else ObstacleSet(obstacles, escape_from)
    if len(obs) == 0:
        return False
    L = float(np.hypot(*(goal - start)))
    step = min(step, speed * obs.time_step)            # moving obstacles: fine enough in time as well
    n = max(2, int(math.ceil(L / step)) + 1)
    s = np.linspace(0.0, L, n)                         # distance along the SEGMENT only (§f.4)
    u = s / L if L > 0 else np.zeros(n)
    pts = start + u[:, None] * (goal - start)
    return bool(np.any(obs.collides(pts[:, 0], pts[:, 1], t0 + s / speed)))


def polyline_times(poly: np.ndarray, speed: float, t0: float = 0.0) -> np.ndarray:
    return t0 + np.concatenate([[0.0], np.cumsum(np.hypot(*np.diff(poly, axis=0).T))]) / speed


def polyline_length(poly: np.ndarray) -> float:
    return float(np.sum(np.hypot(*np.diff(np.asarray(poly, dtype=float), axis=0).T))) if len(poly) > 1 else 0.0


@dataclass
class PRRTResult:
    found: bool
    path: np.ndarray                     # (M, 2) start → goal (raw tree path, goal appended)
    cost: float                          # time [s] = length / speed
    iterations: int
    plan_time: float                     # wall seconds (compute budget)
    n_nodes: int
    smoothed: np.ndarray | None = None   # (K, 2) smoothed path if it is collision-free, else None
    tree_xy: np.ndarray = field(default_factory=lambda: np.zeros((0, 2)))
    tree_parent: np.ndarray = field(default_factory=lambda: np.zeros(0, dtype=int))

    @property
    def best(self) -> np.ndarray:
        return self.smoothed if self.smoothed is not None else self.path


class PRRTStar:
    """PRRT*: `plan(start_xy, start_heading, goal_xy, obstacles) -> PRRTResult`.

    `planning_cfg` is cfg.planning.  `rng` is a numpy Generator or None; with None each plan is seeded from
    planning.seed + plan counter, so a run with the same inputs is reproducible plan by plan."""

    def __init__(self, planning_cfg, rng: np.random.Generator | None = None, align_threshold: float = math.pi / 2):
        self.cfg = planning_cfg
        self._rng_fixed = rng
        self.plan_count = 0
        self.align_threshold = align_threshold

    def _rng(self) -> np.random.Generator:
        if self._rng_fixed is not None:
            return self._rng_fixed
        return np.random.default_rng([self.cfg.seed, self.plan_count])

    # -- helpers ----------------------------------------------------------------------------------------------
    def _edges_free(self, obs: ObstacleSet, a: np.ndarray, b: np.ndarray, t_a: np.ndarray) -> np.ndarray:
        """Batch check of edges a[i]→b[i] starting at times t_a[i]; True = collision-free."""
        if len(obs) == 0 or len(a) == 0:
            return np.ones(len(a), dtype=bool)
        d = np.hypot(*(b - a).T)
        step = min(CHECK_STEP, self.cfg.speed * obs.time_step)
        n = max(2, int(math.ceil(float(d.max()) / step)) + 1)
        u = np.linspace(0.0, 1.0, n)                                  # spacing <= CHECK_STEP on every edge
        px = a[:, 0:1] + u * (b[:, 0:1] - a[:, 0:1])
        py = a[:, 1:2] + u * (b[:, 1:2] - a[:, 1:2])
        pt = t_a[:, None] + u * (d[:, None] / self.cfg.speed)
        return ~np.any(obs.collides(px, py, pt), axis=1)

    def _turn_ok(self, parent_heading: np.ndarray, edge_heading: np.ndarray, is_root: np.ndarray,
                 root_free: bool) -> np.ndarray:
        ok = np.abs(wrap(edge_heading - parent_heading)) <= self.cfg.psi_max + 1e-9
        return ok | (is_root & root_free)

    # -- the algorithm ----------------------------------------------------------------------------------------
    def plan(self, start_xy, start_heading: float, goal_xy, obstacles, t0: float = 0.0,
             escape_from="start") -> PRRTResult:
        cfg = self.cfg
        t_start = time.perf_counter()
        rng = self._rng()
        self.plan_count += 1
        start = np.asarray(start_xy, dtype=float)
        goal = np.asarray(goal_xy, dtype=float)
        obs = obstacles if isinstance(obstacles, ObstacleSet) else ObstacleSet(
            obstacles, start if escape_from == "start" else escape_from)
        speed = cfg.speed
        x0, x1, y0, y1 = cfg.work_area
        n_max = cfg.max_iter + 1
        xy = np.empty((n_max, 2))
        parent = np.full(n_max, -1, dtype=int)
        cost = np.empty(n_max)                  # arrival time at the node [s from now]
        heading = np.empty(n_max)               # heading of the edge into the node (root: the robot's heading)
        xy[0] = start
        cost[0] = t0
        heading[0] = float(start_heading)
        n = 1
        # A differential-drive robot facing away from the goal turns in place first (see resample_path),
        # so its current heading only limits the root's edges when the goal lies in front of it.
        to_goal = math.atan2(goal[1] - start[1], goal[0] - start[0])
        root_free = abs(float(wrap(to_goal - start_heading))) > self.align_threshold
        # all random numbers drawn up front (same stream every run with the same seed)
        use_goal = rng.random(cfg.max_iter) < cfg.goal_sample_rate
        samples = np.column_stack([rng.uniform(x0, x1, cfg.max_iter), rng.uniform(y0, y1, cfg.max_iter)])
        samples[use_goal] = goal
        it = 0
        for it in range(1, cfg.max_iter + 1):
            if time.perf_counter() - t_start > cfg.time_budget:
                it -= 1
                break
            # 1. sample (goal bias), nearest node, steer up to d_max
            q = samples[it - 1]
            d2 = np.einsum("ij,ij->i", xy[:n] - q, xy[:n] - q)
            i_near = int(np.argmin(d2))
            dist = math.sqrt(d2[i_near])
            if dist < 1e-6:
                continue
            step = min(cfg.d_max, dist)
            new = xy[i_near] + (q - xy[i_near]) * (step / dist)
            # 4. neighbours within r (always including the nearest node)
            r = min(cfg.rewire_gamma * math.sqrt(math.log(n + 1) / (n + 1)), cfg.rewire_max)
            dn = np.hypot(*(xy[:n] - new).T)
            near = np.flatnonzero(dn <= r)
            if i_near not in near:
                near = np.append(near, i_near)
            # candidate parents: turn limit w.r.t. their incoming edge, then cheapest collision-free
            h_edge = np.arctan2(new[1] - xy[near, 1], new[0] - xy[near, 0])
            ok = self._turn_ok(heading[near], h_edge, near == 0, root_free)
            if not np.any(ok):
                continue
            cand = near[ok]
            c_new = cost[cand] + dn[cand] / speed
            order = np.argsort(c_new)
            cand, c_new, h_cand = cand[order], c_new[order], h_edge[ok][order]
            # 2-3. cost = time; collision at the time the robot is on the edge
            free = self._edges_free(obs, xy[cand], np.broadcast_to(new, (len(cand), 2)), cost[cand])
            if not np.any(free):
                continue
            j = int(np.argmax(free))
            k_new = n
            xy[k_new] = new
            parent[k_new] = cand[j]
            cost[k_new] = c_new[j]
            heading[k_new] = h_cand[j]
            n += 1
            # 6. rewire neighbours through the new node where it is cheaper and the turn limits still hold
            others = near[near != cand[j]]
            others = others[others != 0]
            if len(others):
                c_via = cost[k_new] + dn[others] / speed
                better = c_via < cost[others] - 1e-9
                others, c_via = others[better], c_via[better]
            if len(others):
                h_via = np.arctan2(xy[others, 1] - new[1], xy[others, 0] - new[0])
                ok = np.abs(wrap(h_via - heading[k_new])) <= cfg.psi_max + 1e-9
                others, c_via, h_via = others[ok], c_via[ok], h_via[ok]
            if len(others):
                free = self._edges_free(obs, np.broadcast_to(new, (len(others), 2)), xy[others],
                                        np.full(len(others), cost[k_new]))
                for k, ck, hk in zip(others[free], c_via[free], h_via[free]):
                    children = np.flatnonzero(parent[:n] == k)
                    if len(children) and np.any(np.abs(wrap(heading[children] - hk)) > cfg.psi_max + 1e-9):
                        continue                    # re-parenting k would break its children's turn limit
                    if self._is_ancestor(parent, int(k), k_new):
                        continue
                    delta = cost[k] - ck
                    parent[k] = k_new
                    heading[k] = hk
                    self._shift_subtree(parent, cost, n, int(k), delta)
        return self._finish(xy, parent, cost, heading, n, it, start, goal, obs, t_start, root_free)

    @staticmethod
    def _is_ancestor(parent: np.ndarray, k: int, node: int) -> bool:
        while node >= 0:
            if node == k:
                return True
            node = parent[node]
        return False

    @staticmethod
    def _shift_subtree(parent, cost, n, k, delta):
        """Lower the arrival time of k and all its descendants by delta (costs are additive)."""
        frontier = np.array([k])
        par = parent[:n]
        while len(frontier):
            cost[frontier] -= delta
            frontier = np.flatnonzero(np.isin(par, frontier))

    def _branch(self, parent, i) -> list[int]:
        idx = []
        while i >= 0:
            idx.append(i)
            i = parent[i]
        return idx[::-1]

    def _finish(self, xy, parent, cost, heading, n, it, start, goal, obs, t_start, root_free) -> PRRTResult:
        cfg = self.cfg
        speed = cfg.speed
        dg = np.hypot(*(xy[:n] - goal).T)
        in_goal = np.flatnonzero(dg <= cfg.goal_tolerance)
        total = cost[in_goal] + dg[in_goal] / speed
        best_path, best_cost = None, math.inf
        # cheapest first; each candidate's whole branch is re-checked with its final timing, because rewiring
        # makes a subtree earlier and its edges were checked at their old times (moving obstacles)
        for i in in_goal[np.argsort(total)]:
            idx = self._branch(parent, int(i))
            poly = xy[idx]
            if dg[i] > 1e-6:
                poly = np.vstack([poly, goal])      # end exactly at the goal (the resampler clamps the turn)
            if path_collides(poly, polyline_times(poly, speed, cost[0]), obs):
                continue
            best_path, best_cost = poly, polyline_length(poly) / speed
            break
        found = best_path is not None
        res = PRRTResult(found=found, path=best_path if found else np.zeros((0, 2)), cost=best_cost,
                         iterations=int(it), plan_time=0.0, n_nodes=n,
                         tree_xy=xy[:n].copy(), tree_parent=parent[:n].copy())
        if found:
            res.smoothed = smooth_path(best_path, obs, speed, t0=cost[0])
        res.plan_time = time.perf_counter() - t_start
        return res


def _rotate(xy: np.ndarray, angle: float) -> np.ndarray:
    """Rotate points by `angle` RADIANS about the origin (the original converted with deg2rad, §f.2)."""
    c, s = math.cos(angle), math.sin(angle)
    return xy @ np.array([[c, s], [-s, c]])


def smooth_path(path, obstacles, speed: float, t0: float = 0.0, levels=(0.05, 0.03, 0.015),
                step: float = CHECK_STEP) -> np.ndarray | None:
    """Steps 7-8: rotate by −angle(start→goal) so x runs along the path, fit a smoothing spline y(x) where x
    increases strictly, evaluate it densely and rotate back.  Tries the smoothest level first (RMS deviation
    `levels` [m]) and returns the first result that is still collision-free, else None (keep the raw path)."""
    path = np.asarray(path, dtype=float)
    if len(path) < 4:
        return None
    origin = path[0]
    angle = math.atan2(path[-1, 1] - origin[1], path[-1, 0] - origin[0])
    local = _rotate(path - origin, -angle)
    # keep points whose x increases strictly (a spline y(x) needs it); start and goal always kept
    keep = [0]
    for i in range(1, len(local)):
        if local[i, 0] > local[keep[-1], 0] + 1e-6:
            keep.append(i)
    if keep[-1] != len(local) - 1:
        if local[-1, 0] > local[keep[-2] if len(keep) > 1 else 0, 0] + 1e-6:
            keep[-1] = len(local) - 1
        else:
            return None
    pts = local[keep]
    m = len(pts)
    if m < 4:
        return None
    k = min(4, m - 1)          # original: degree 4
    w = np.ones(m)
    w[0] = w[-1] = 10.0        # pin start and goal
    obs = obstacles if isinstance(obstacles, ObstacleSet) else ObstacleSet(obstacles, path[0])
    L = float(pts[-1, 0] - pts[0, 0])
    xs = np.linspace(pts[0, 0], pts[-1, 0], max(m, int(math.ceil(L / step)) + 1))
    for rms in levels:
        try:
            spl = UnivariateSpline(pts[:, 0], pts[:, 1], w=w, k=k, s=m * rms * rms)
        except Exception:       # FITPACK refuses some degenerate inputs; the raw path stays valid
            continue
        ys = spl(xs)
        if not np.all(np.isfinite(ys)):
            continue
        ys[0], ys[-1] = pts[0, 1], pts[-1, 1]
        out = _rotate(np.column_stack([xs, ys]), angle) + origin
        if not path_collides(out, polyline_times(out, speed, t0), obs):
            return out
    return None
