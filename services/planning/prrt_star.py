"""Prediction RRT* (paper §3.4, steps 1-8) and the straight-line test of "Smooth MPC constrained Path Planning".

Cost is time (t = d / speed) and every edge is checked against each obstacle at the time the robot would be
on it, so predicted trajectories (T_obj) are avoided where the obstacle will be, not where it is now.

Differences from the original code, on purpose (original-system.md §c.4, §f):
* the straight-line test checks the *segment* start→goal (not the infinite line, §f.4) at t = distance/speed;
* the turn limit ψ_max is the turn relative to the *parent* edge (the original clamped the absolute heading);
* each obstacle is interpolated at the robot's own time along each edge (§f.3), ids are never times (§f.5);
* the rotation before the smoothing spline is in radians (§f.2), and a smoothed path is only used if it is
  still collision-free;
* collision checks are exact (closed-form distance between the robot's segment and each obstacle's
  piecewise-linear motion, services/planning/obstacles.py), where the original tested sample points only.
Speed (pillars/study/bench/planning.py): whole-tree distance passes are vectorised numpy over a preallocated
array; the handful of neighbours per iteration are handled as Python scalars; samples that steer into a
static circle are rejected first; an edge is checked only against the obstacles it can reach.
"""
from __future__ import annotations

import bisect
import math
import time
from dataclasses import dataclass, field

import numpy as np
from scipy.interpolate import UnivariateSpline

from common.geometry import wrap
from services.planning.obstacles import ObstacleSet, path_collides

GOAL_LINK_REACH = 1.0       # [m] nodes this near the goal try a straight edge to it (step 5b, ultrasonic zone)
SHORT_END_SHARE = 0.6       # a path may end at a node within this share of arrive_tolerance of the goal (the
#                             controller stops up to its PATH_END_TOLERANCE before a path's end)
RESUME_TOL = 0.02           # [m] a failed search is grown on while start, obstacles and radii stay within this
RESUME_TOL_HEADING = 0.03   # [rad] ... and the heading within this
RESUME_KEEP = 6             # failed searches kept (a cycle's attempts)
RESUME_MAX_NODES = 60000    # a tree this large starts afresh
SPLINE_STEP = 0.05          # the smoothing spline is evaluated this densely along the path [m]


def straight_line_collides(start_xy, goal_xy, obstacles, speed: float, t0: float = 0.0,
                           escape_from=None) -> bool:
    """Paper steps 1-2: does the SEGMENT start→goal (not the infinite line, §f.4), driven at `speed` from
    time t0, enter a safety circle, or bring an object into the set's ultrasonic zone?  Each obstacle is taken
    where it will be when the robot is there (t = t0 + distance / speed), exactly (ObstacleSet.segment_clearance)."""
    start = np.asarray(start_xy, dtype=float)
    goal = np.asarray(goal_xy, dtype=float)
    obs = obstacles if isinstance(obstacles, ObstacleSet) else ObstacleSet(obstacles, escape_from)
    if len(obs) == 0:
        return False
    L = float(np.hypot(*(goal - start)))
    a, b = complex(start[0], start[1]), complex(goal[0], goal[1])
    if obs.zone is not None and obs.zone.polyline_blocked(np.array([start, goal])):
        return True
    return bool(obs.segment_clearance(np.array([a]), np.array([b]), t0, t0 + L / speed)[0] <= 0.0)


def _short_end(planning_cfg) -> float:
    """How near the goal a tree node may end a path (SHORT_END_SHARE of arrive_tolerance, within the goal region)."""
    return min(planning_cfg.arrive_tolerance, planning_cfg.goal_tolerance) * SHORT_END_SHARE


def polyline_times(poly: np.ndarray, speed: float, t0: float = 0.0) -> np.ndarray:
    return t0 + np.concatenate([[0.0], np.cumsum(np.hypot(*np.diff(poly, axis=0).T))]) / speed


def polyline_length(poly: np.ndarray) -> float:
    return float(np.sum(np.hypot(*np.diff(np.asarray(poly, dtype=float), axis=0).T))) if len(poly) > 1 else 0.0


# Per-edge checks inside the PRRT* loop: plain Python on complex scalars, because an edge can reach one or two
# obstacles at most and numpy's per-call cost would dominate.  The same closed forms as ObstacleSet.
def _origin_dist(p: complex, d: complex) -> float:
    """Distance from the origin to the segment p → p + d."""
    dd = d.real * d.real + d.imag * d.imag
    u = -(p.real * d.real + p.imag * d.imag) / dd if dd > 0.0 else 0.0
    u = 0.0 if u < 0.0 else (1.0 if u > 1.0 else u)
    return abs(p + u * d)


def _segment_free(a: complex, b: complex, circles) -> bool:
    """Segment a→b stays outside every static (centre, radius) circle (segment–point distance)."""
    d = b - a
    for o, r in circles:
        if _origin_dist(a - o, d) <= r:
            return False
    return True


def _position(ts: list, zs: list, t: float) -> complex:
    """Position at time t on a trajectory (times ts, complex positions zs), held outside its span."""
    if t <= ts[0]:
        return zs[0]
    if t >= ts[-1]:
        return zs[-1]
    j = bisect.bisect_right(ts, t)
    return zs[j - 1] + (zs[j] - zs[j - 1]) * ((t - ts[j - 1]) / (ts[j] - ts[j - 1]))


def _moving_free(a: complex, b: complex, t_a: float, t_b: float, moving) -> bool:
    """Segment a→b driven from t_a to t_b stays outside every moving obstacle [(times, positions, radii)]:
    each obstacle is interpolated at the robot's own time; between its time stamps the relative motion is
    linear, so each piece is an exact segment–origin distance, against the larger radius of its two ends."""
    d = b - a
    dur = t_b - t_a
    for ts, zs, rs in moving:
        p0 = a - _position(ts, zs, t_a)
        r0 = _position(ts, rs, t_a)
        if dur <= 0.0:
            if _origin_dist(p0, d) <= r0:
                return False
            continue
        lo, hi = bisect.bisect_right(ts, t_a), bisect.bisect_left(ts, t_b)
        for s in ts[lo:hi] + [t_b]:                       # the obstacle's time stamps inside (t_a, t_b), then t_b
            p1 = a + d * ((s - t_a) / dur) - _position(ts, zs, s)
            r1 = _position(ts, rs, s)
            if _origin_dist(p0, p1 - p0) <= (r0 if r0 > r1 else r1):
                return False
            p0, r0 = p1, r1
    return True


@dataclass
class PRRTResult:
    found: bool
    path: np.ndarray                     # (M, 2) start → goal (raw tree path, goal appended)
    cost: float                          # time [s] = length / speed
    iterations: int
    plan_time: float                     # wall seconds (compute budget)
    n_nodes: int
    smoothed: np.ndarray | None = None   # (K, 2) smoothed path if it is collision-free, else None
    budget_cut: bool = False             # the wall-time budget, not an iteration count, ended the search
    resumed: bool = False                # grown on from the same search's tree of the last call (it failed)
    tree_xy: np.ndarray = field(default_factory=lambda: np.zeros((0, 2)))
    tree_parent: np.ndarray = field(default_factory=lambda: np.zeros(0, dtype=int))

    @property
    def best(self) -> np.ndarray:
        return self.smoothed if self.smoothed is not None else self.path


class PRRTStar:
    """PRRT*: `plan(start_xy, start_heading, goal_xy, obstacles) -> PRRTResult`.

    `planning_cfg` is cfg.planning.  `rng` is a numpy Generator or None; with None each plan is seeded from
    planning.seed + plan counter, so a run with the same inputs is reproducible plan by plan.

    Implementation: node positions are complex numbers (x + iy) in a preallocated numpy array; the nearest
    node and the neighbours within r come from one vectorised distance pass over the whole tree each (with
    at most a few thousand nodes, a brute-force pass over a contiguous array is several times cheaper than one
    cKDTree query, let alone rebuilding the tree as it grows).  The few neighbours found (typically < 15)
    are then handled as Python scalars (turn limit, cost, lazy cheapest-first collision check, rewiring),
    where numpy's per-call overhead would dominate.  Samples that steer into a static safety circle are
    rejected before the neighbour search, and an edge is collision-checked only against the obstacles whose
    circle (for a moving one: the bounding circle of its whole trajectory) it can reach; the check is exact.

    The search runs max_iter iterations (the original's fixed count); if by then no node lies in the goal
    region, it goes on up to max_iter_unfound, always within time_budget."""

    def __init__(self, planning_cfg, rng: np.random.Generator | None = None, align_threshold: float = math.pi / 2):
        self.cfg = planning_cfg
        self._rng_fixed = rng
        self.plan_count = 0
        self.align_threshold = align_threshold
        self._kept: list = []            # (signature, tree) of the last failed searches, newest first

    def _rng(self) -> np.random.Generator:
        if self._rng_fixed is not None:
            return self._rng_fixed
        return np.random.default_rng([self.cfg.seed, self.plan_count])

    def rewire_radius(self, n_nodes: np.ndarray) -> np.ndarray:
        """r = min(gamma * sqrt(ln n / n), rewire_max) with n = nodes + 1 (the original's connect_circle_dist)."""
        n = np.asarray(n_nodes, dtype=float) + 1.0
        return np.minimum(self.cfg.rewire_gamma * np.sqrt(np.log(n) / n), self.cfg.rewire_max)

    # -- the algorithm ----------------------------------------------------------------------------------------
    def plan(self, start_xy, start_heading: float, goal_xy, obstacles, t0: float = 0.0,
             escape_from="start", free_root: bool = False) -> PRRTResult:
        """free_root: the root's edges may leave in any direction (the robot turns in place first)."""
        cfg = self.cfg
        t_start = time.perf_counter()
        rng = self._rng()
        self.plan_count += 1
        start = np.asarray(start_xy, dtype=float)
        goal = np.asarray(goal_xy, dtype=float)
        obs = obstacles if isinstance(obstacles, ObstacleSet) else ObstacleSet(
            obstacles, start if escape_from == "start" else escape_from)
        inv_speed = 1.0 / cfg.speed
        d_max = cfg.d_max
        cos_psi = math.cos(cfg.psi_max) - 1e-12          # turn ≤ ψ_max  <=>  cos(turn) ≥ cos ψ_max (ψ_max ≤ π)
        budget = cfg.time_budget
        x0, x1, y0, y1 = cfg.work_area
        max_iter = cfg.max_iter
        max_total = max(max_iter, cfg.max_iter_unfound)
        n_max = 2 * max_total + 1                        # every node, and the goal linked under as many (5b)
        # The tree: positions in a numpy array (the two whole-tree distance passes per iteration are
        # vectorised) mirrored in Python lists with everything else; per iteration only the few neighbours
        # within r are touched, where plain Python on scalars beats numpy's per-call cost.
        z_start = complex(start[0], start[1])
        signature = self._signature(z_start, start_heading, goal, obs, free_root, t0)
        kept = self._resumable(signature)
        goal_link_best = math.inf
        if kept is not None:
            # the same search failed last cycle (the robot stands, the world as it was): grow that tree on
            Zl, C, Uc, parent, children, goal_link_best = kept
            n = len(Zl)
            n_max += n
            Z = np.empty(n_max, dtype=complex)
            Z[:n] = Zl
        else:
            Z = np.empty(n_max, dtype=complex)           # node positions x + iy
            Zl: list[complex] = [z_start]                # the same, as Python complex
            C: list[float] = [float(t0)]                 # arrival time at the node [s from now] = cost
            Uc: list[complex] = [complex(math.cos(start_heading), -math.sin(start_heading))]  # conj(unit
            #                                              direction of the edge into the node)
            parent: list[int] = [-1]
            children: list[list[int]] = [[]]
            Z[0] = z_start
            n = 1
        r_tab = self.rewire_radius(np.arange(n_max + 1)).tolist()
        # A differential-drive robot facing away from the goal turns in place first (see resample_path),
        # so its current heading only limits the root's edges when the goal lies in front of it.
        to_goal = math.atan2(goal[1] - start[1], goal[0] - start[0])
        root_free = free_root or abs(float(wrap(to_goal - start_heading))) > self.align_threshold
        # all random numbers drawn up front (same stream every run with the same seed)
        use_goal = rng.random(max_iter) < cfg.goal_sample_rate
        samples = rng.uniform(x0, x1, max_iter) + 1j * rng.uniform(y0, y1, max_iter)
        samples[use_goal] = complex(goal[0], goal[1])
        samples = samples.tolist()
        if max_total > max_iter:
            # drawn after the first max_iter, so that the search up to max_iter stays the same stream
            extra = max_total - max_iter
            use_goal = rng.random(extra) < cfg.goal_sample_rate
            more = rng.uniform(x0, x1, extra) + 1j * rng.uniform(y0, y1, extra)
            more[use_goal] = complex(goal[0], goal[1])
            samples += more.tolist()
        z_goal = complex(goal[0], goal[1])
        goal_tol = cfg.goal_tolerance
        arrive_tol = _short_end(cfg)
        reached = False                                  # some node lies in the goal region
        static_list = list(zip(obs.static_z.tolist(), obs.static_r.tolist()))
        # moving obstacles: (bounding-circle centre, its radius + safety radius, (times, positions, radius))
        dynamic_list = [(complex(bz), float(br), (tt.tolist(), oz.tolist(), r.tolist()))
                        for bz, br, (tt, oz, r) in zip(obs.dynamic_z, obs.dynamic_reach, obs.dynamic)]
        zone = obs.zone if obs.zone is not None and len(obs.zone) else None     # the app's ultrasonic stop
        goal_link = (zone.near(z_goal, goal_tol) or None) if zone is not None else None   # 5b: objects by the goal
        # the root's edges: the robot turns on the spot onto them first (or rounds the corner), sweeping the beam
        root_turn_free = zone.turn_check(start[0], start[1], start_heading) if zone is not None else None
        it, budget_cut = 0, False
        for it in range(1, max_total + 1):
            if time.perf_counter() - t_start > budget:      # anytime: keep the best tree found so far
                it, budget_cut = it - 1, True
                break
            if it > max_iter and reached:                   # the original's fixed count, once a path exists
                it -= 1
                break
            # 1. sample (goal bias), nearest node, steer up to d_max
            q = samples[it - 1]
            d = np.abs(Z[:n] - q)
            i_near = int(d.argmin())
            dist = float(d[i_near])
            if dist < 1e-6:
                continue
            if dist <= d_max:
                new, step, dn = q, dist, d                  # the sample itself: its distances are known
            else:
                z_near = Zl[i_near]
                new, step = z_near + (q - z_near) * (d_max / dist), d_max
                dn = None
            r = r_tab[n]
            reach = r if r > step else step                 # no edge into `new` is longer than this
            # cheap rejection: a node inside a static safety circle can have no free edge; and the static
            # obstacles an edge into `new` can reach at all (triangle inequality), the only ones checked below
            rel = []
            for o, ro in static_list:
                gap = abs(new - o) - ro
                if gap <= 0.0:
                    break
                if gap <= reach:
                    rel.append((o, ro))
            else:
                gap = 1.0
            if gap <= 0.0:
                continue
            mov = [traj for bz, br, traj in dynamic_list if abs(new - bz) - br <= reach]
            zrel = zone.near(new, reach) if zone is not None else None
            # 4. neighbours within r (always including the nearest node)
            if dn is None:
                dn = np.abs(Z[:n] - new)
            near = (dn <= r).nonzero()[0]
            dnl = dn[near].tolist()
            near = near.tolist()
            if step > r:
                near.append(i_near)
                dnl.append(step)
            # ψ_max: turn relative to each candidate parent's incoming edge (not an absolute heading):
            # cos(turn) = Re(dz · conj(u_parent)) / |dz|; 2. cost = time = distance / speed
            cands = []
            for k, dk in zip(near, dnl):
                dz = new - Zl[k]
                if dk > 1e-9 and ((dz * Uc[k]).real >= cos_psi * dk or (root_free and k == 0)):
                    cands.append((C[k] + dk * inv_speed, k, dk))
            if not cands:
                continue
            cands.sort()
            # 3. choose the parent: the cheapest candidate whose edge is collision-free at the time the robot
            # is on it (checked lazily, cheapest first, only against the obstacles it can reach, exactly)
            chosen = None
            for cand in cands:
                k = cand[1]
                if rel and not _segment_free(Zl[k], new, rel):
                    continue
                if mov and not _moving_free(Zl[k], new, C[k], cand[0], mov):
                    continue
                if zrel and not zone.edge_free(Zl[k], new, zrel, None if k == 0 else Uc[k].conjugate()):
                    continue
                if k == 0 and root_turn_free is not None:
                    dz = new - z_start
                    if not root_turn_free(math.atan2(dz.imag, dz.real)):
                        continue
                chosen = cand
                break
            if chosen is None:
                continue
            # 5. append the node under the cheapest free parent
            c_n, p, dp = chosen
            u_n = (new - Zl[p]) / dp
            u_nc = u_n.conjugate()
            k_new = n
            Z[k_new] = new
            Zl.append(new)
            C.append(c_n)
            Uc.append(u_nc)
            parent.append(p)
            children.append([])
            children[p].append(k_new)
            n += 1
            if not reached and abs(new - z_goal) <= goal_tol:
                # reached only if the last edge, to the goal itself (appended in _finish), can be driven: with
                # the app's ultrasonic stop, near an object only some headings arrive (goal_by_obstacle), and
                # a search that stopped at the first node in the region found no path at all
                # (or the node itself is near enough to count as arrived, planning.arrive_tolerance: the path may
                # end there)
                rg = [(o, ro) for o, ro in static_list if abs(z_goal - o) - ro <= goal_tol]
                reached = (abs(new - z_goal) <= arrive_tol
                           or ((not rg or _segment_free(new, z_goal, rg))
                               and (zone is None or zone.edge_free(new, z_goal, zone.near(z_goal, goal_tol)))))
            # 5b. where the app's ultrasonic stop leaves only a narrow cone of headings onto the goal (an object
            # beside it), edges of d_max rarely line up into it (goal_by_obstacle: 5 of 6 searches of 4000
            # iterations found none): a node within GOAL_LINK_REACH tries the straight edge to the goal, checked
            # as every edge (the zone up to its arrival circle, UltrasonicZone.arrive_at), and adds the goal
            # under it where that arrives sooner
            if goal_link is not None and arrive_tol < abs(new - z_goal) <= GOAL_LINK_REACH:
                dzg = z_goal - new
                Lg = abs(dzg)
                cg = c_n + Lg * inv_speed
                if (cg < goal_link_best - 1e-9 and (dzg * u_nc).real >= cos_psi * abs(dzg)
                        and _segment_free(new, z_goal, [(o, ro) for o, ro in static_list if abs(new - o) - ro <= Lg])
                        and _moving_free(new, z_goal, c_n, cg,
                                         [traj for bz, br, traj in dynamic_list if abs(new - bz) - br <= Lg])
                        and zone.edge_free(new, z_goal, zone.near(new, Lg), u_n)):
                    goal_link_best = cg
                    Z[n] = z_goal
                    Zl.append(z_goal)
                    C.append(cg)
                    Uc.append((dzg / Lg).conjugate())
                    parent.append(k_new)
                    children.append([])
                    children[k_new].append(n)
                    n += 1
                    reached = True
            # 6. rewire neighbours through the new node where that is cheaper and the turn limits hold
            # (the parent and the root can never be cheaper through the new node)
            rew = []
            for k, dk in zip(near, dnl):
                cv = c_n + dk * inv_speed
                if cv < C[k] - 1e-9 and dk > 1e-9:
                    uk = (Zl[k] - new) / dk                   # unit direction new → k
                    if (uk * u_nc).real >= cos_psi:
                        rew.append((k, cv, uk))
            for k, cv, uk in rew:
                if cv >= C[k] - 1e-9:               # an earlier rewire in this loop already made k cheaper
                    continue
                if rel and not _segment_free(new, Zl[k], rel):
                    continue
                if mov and not _moving_free(new, Zl[k], c_n, cv, mov):
                    continue
                if zrel and not zone.edge_free(new, Zl[k], zrel, u_n):
                    continue
                ch = children[k]
                if ch and any((Uc[c] * uk).real < cos_psi for c in ch):
                    continue                        # re-parenting k would break its children's turn limit
                # no cycle: k is dearer than the new node (C[k] > cv > c_n), every ancestor of it is cheaper
                children[parent[k]].remove(k)
                parent[k] = k_new
                children[k_new].append(k)
                Uc[k] = uk.conjugate()
                delta = C[k] - cv
                stack = [k]                         # costs are additive: the whole subtree arrives earlier
                while stack:
                    x = stack.pop()
                    C[x] -= delta
                    stack.extend(children[x])
        xy = np.column_stack([Z[:n].real, Z[:n].imag])
        res = self._finish(xy, np.array(parent, dtype=int), np.array(C), n, it, goal, obs, t_start)
        res.budget_cut = budget_cut
        res.resumed = kept is not None
        self._keep(signature, None if res.found else (Zl, C, Uc, parent, children, goal_link_best))
        return res

    # -- a failed search grown on in the next cycle -------------------------------------------------------------
    @staticmethod
    def _signature(z_start: complex, heading: float, goal, obs: ObstacleSet, free_root: bool, t0: float):
        """What a search depends on; None where it cannot be resumed (moving obstacles: their times run on)."""
        if obs.dynamic:
            return None
        zone = obs.zone.reach if obs.zone is not None else np.zeros(0)
        return (z_start, float(heading), complex(goal[0], goal[1]), bool(free_root), float(t0),
                obs.static_z.copy(), obs.static_r.copy(), np.asarray(zone, dtype=float).copy())

    @staticmethod
    def _same(a, b) -> bool:
        """Two signatures of the same search, up to the estimates' jitter while the robot stands (RESUME_TOL).
        The tree's edges were checked against the old estimates: a path from it is checked again, exactly, in
        _finish and by the planner, so a stale edge can cost a path, never a collision."""
        if a is None or b is None or a[3] != b[3] or a[4] != b[4] or any(len(x) != len(y) for x, y in zip(a[5:], b[5:])):
            return False
        return (abs(a[0] - b[0]) <= RESUME_TOL and abs(float(wrap(a[1] - b[1]))) <= RESUME_TOL_HEADING
                and abs(a[2] - b[2]) <= 1e-6
                and all(float(np.max(np.abs(x - y), initial=0.0)) <= RESUME_TOL for x, y in zip(a[5:], b[5:])))

    def _resumable(self, signature):
        for i, (sig, tree) in enumerate(self._kept):
            if self._same(sig, signature):
                del self._kept[i]
                return tree
        return None

    def _keep(self, signature, tree) -> None:
        """Keep a failed search's tree (at most RESUME_KEEP, one per attempt of a cycle, under RESUME_MAX_NODES)."""
        if signature is None or tree is None or len(tree[0]) > RESUME_MAX_NODES:
            return
        self._kept = [(signature, tree)] + self._kept[:RESUME_KEEP - 1]

    @staticmethod
    def _branch(parent, i) -> list[int]:
        idx = []
        while i >= 0:
            idx.append(i)
            i = int(parent[i])
        return idx[::-1]

    def _finish(self, xy, parent, cost, n, it, goal, obs, t_start) -> PRRTResult:
        cfg = self.cfg
        speed = cfg.speed
        dg = np.hypot(*(xy[:n] - goal).T)
        in_goal = np.flatnonzero(dg <= cfg.goal_tolerance)
        total = cost[in_goal] + dg[in_goal] / speed
        best_path, best_cost = None, math.inf
        # cheapest first; each candidate's whole branch is re-checked with its final timing, because rewiring
        # makes a subtree earlier and its edges were checked at their old times (moving obstacles), and the
        # last edge to the goal itself was never checked
        # (a node within arrive_tolerance may end the path where the last edge to the goal cannot be driven: the
        # robot counts as arrived there; near an object the app's ultrasonic stop leaves only some headings in)
        arrive_tol = _short_end(cfg)
        for i in in_goal[np.argsort(total)]:
            idx = self._branch(parent, int(i))
            polys = [xy[idx]]
            if dg[i] > 1e-6:
                # end exactly at the goal (the resampler clamps the turn)
                polys = [np.vstack([xy[idx], goal])] + (polys if dg[i] <= arrive_tol else [])
            for poly in polys:
                if not path_collides(poly, polyline_times(poly, speed, cost[0]), obs):
                    best_path, best_cost = poly, polyline_length(poly) / speed
                    break
            if best_path is not None:
                break
        found = best_path is not None
        res = PRRTResult(found=found, path=best_path if found else np.zeros((0, 2)), cost=best_cost,
                         iterations=int(it), plan_time=0.0, n_nodes=n,
                         tree_xy=xy[:n].copy(), tree_parent=parent[:n].copy())
        if found:
            res.smoothed = smooth_path(best_path, obs, speed, t0=cost[0], levels=cfg.smooth_rms)
        res.plan_time = time.perf_counter() - t_start
        return res


def _rotate(xy: np.ndarray, angle: float) -> np.ndarray:
    """Rotate points by `angle` RADIANS about the origin (the original converted with deg2rad, §f.2)."""
    c, s = math.cos(angle), math.sin(angle)
    return xy @ np.array([[c, s], [-s, c]])


def smooth_path(path, obstacles, speed: float, t0: float = 0.0, levels=(0.05, 0.03, 0.015),
                step: float = SPLINE_STEP) -> np.ndarray | None:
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
