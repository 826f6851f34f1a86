"""PRRT* plan time and path length vs a plain list-based RRT* like the original's (same run, same layout).

Layout: the static-objects scenario (paper §4.2.2, scenarios/static_objects.yaml): its three objects with the
configured planning.safety_radius_object, start (0, 0) heading 0, the scenario's goal, the configured work
area.  Both planners run max_iter iterations (default 700, the original's) on every run, with another seed
per run; the runs of the two are interleaved so that load from other processes on a shared machine hits
both alike.

* PRRT*: services.planning.PRRTStar as the Planner calls it (obstacles inflated by planning.search_margin,
  the configured d_max, ψ_max, rewiring radius and goal region), timed from the obstacle set's construction
  to the smoothed path (steps 1-8).  The time budget is lifted so that every run does all iterations.
* baseline: pillars/study/bench/baseline_rrt_star.py (PythonRobotics-style: lists of Node objects, per-node loops,
  expand_dis = path_resolution = 0.2, connect_circle_dist 1.5, 5 % goal bias, search_until_max_iter).

Path length: the path each planner hands on (PRRT*: the smoothed path when smoothing succeeded, else the raw
tree path; baseline: its raw path).  "exact-free" counts the paths that stay outside every safety circle
when checked exactly (the baseline only tests the points of its edges, 0.2 m apart, so it may cut a circle).
The optimum is the shortest path around the circles (visibility graph over densely sampled, slightly
enlarged circle boundaries), for reference.
"""
from __future__ import annotations

import math
import time

import numpy as np


def add_arguments(p) -> None:
    p.add_argument("--runs", type=int, default=40, help="PRRT* runs (one seed each)")
    p.add_argument("--baseline-runs", type=int, default=20, help="baseline runs (one seed each; ~0.2 s each)")
    p.add_argument("--iterations", type=int, default=700, help="iterations of both planners")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--config", default=None, help="configuration file (default common/pillars.yaml)")
    p.add_argument("--scenario", default="static_objects", help="scenario whose objects and goal are used")


def _length(path) -> float:
    p = np.asarray(path, dtype=float).reshape(-1, 2)
    return float(np.sum(np.hypot(*np.diff(p, axis=0).T))) if len(p) > 1 else math.nan


def visibility_optimum(start, goal, circles, n_per_circle: int = 240) -> float:
    """Shortest start→goal path length avoiding the circles [(x, y, r)] (Dijkstra on a visibility graph whose
    nodes are points just outside each circle; converges to the tangent/arc optimum from above)."""
    pts = [np.asarray(start, float), np.asarray(goal, float)]
    a = np.linspace(0.0, 2 * math.pi, n_per_circle, endpoint=False)
    for cx, cy, r in circles:
        rr = (r + 1e-6) / math.cos(math.pi / n_per_circle)     # the polygon's edges stay outside the circle
        pts.extend(np.column_stack([cx + rr * np.cos(a), cy + rr * np.sin(a)]))
    P = np.array(pts)
    inside = np.zeros(len(P), dtype=bool)
    for cx, cy, r in circles:
        inside |= np.hypot(P[:, 0] - cx, P[:, 1] - cy) <= r
    inside[:2] = False
    P = P[~inside]
    D = P[None, :, :] - P[:, None, :]
    free = np.ones((len(P), len(P)), dtype=bool)
    dd = np.maximum(np.einsum("ijk,ijk->ij", D, D), 1e-300)
    for cx, cy, r in circles:
        p0 = P[:, None, :] - np.array([cx, cy])
        u = np.clip(-np.einsum("ijk,ijk->ij", p0, D) / dd, 0.0, 1.0)
        free &= np.hypot(*(p0 + u[..., None] * D).transpose(2, 0, 1)) > r
    W = np.where(free, np.sqrt(dd), np.inf)
    dist = np.full(len(P), np.inf)
    dist[0] = 0.0
    done = np.zeros(len(P), dtype=bool)
    for _ in range(len(P)):
        i = int(np.argmin(np.where(done, np.inf, dist)))
        if not math.isfinite(dist[i]) or i == 1:
            break
        done[i] = True
        dist = np.minimum(dist, dist[i] + W[i])
    return float(dist[1])


def _stats(times) -> tuple[float, float]:
    t = np.asarray(times) * 1e3
    return float(np.median(t)), float(np.percentile(t, 99))


def run(args) -> int:
    from pillars.study.bench.baseline_rrt_star import RRTStarBaseline
    from common.config import config_from_dict, load_config
    from services.loomo_sim.scenario import load_scenario
    from services.planning import Obstacle, PRRTStar
    from services.planning.obstacles import ObstacleSet, path_collides
    from services.planning.prrt_star import polyline_times

    cfg = load_config(args.config)
    sc = load_scenario(args.scenario)
    data = cfg.model_dump(mode="json")
    data["planning"].update(max_iter=args.iterations, time_budget=1e6, goal=list(sc.goal), seed=args.seed)
    pc = config_from_dict(data).planning
    r_obj = pc.safety_radius_object
    obstacles = [Obstacle.static(i + 1, o.x, o.y, r_obj) for i, o in enumerate(sc.objects)]
    circles = [(o.x, o.y, r_obj) for o in sc.objects]
    start, goal = (0.0, 0.0), tuple(sc.goal)
    exact = ObstacleSet(obstacles)                      # the true safety radii, no search margin

    def exact_free(path) -> bool:
        p = np.asarray(path, dtype=float).reshape(-1, 2)
        return len(p) > 1 and not path_collides(p, polyline_times(p, pc.speed), exact)

    prrt = PRRTStar(pc)
    res_p = {"t": [], "cpu": [], "len": [], "raw": [], "found": 0, "free": 0, "smoothed": 0}
    res_b = {"t": [], "cpu": [], "len": [], "found": 0, "free": 0}
    print(f"planning benchmark: {args.scenario}, {len(obstacles)} objects, safety radius {r_obj} m, "
          f"start {start} heading 0, goal {goal}, work area {tuple(pc.work_area)}, {args.iterations} iterations")
    prrt.plan(start, 0.0, goal, ObstacleSet(obstacles, np.array(start), pc.search_margin))   # warm-up
    prrt.plan_count = 0
    n_total = max(args.runs, args.baseline_runs)
    for k in range(n_total):
        if k < args.runs:
            w0, c0 = time.perf_counter(), time.thread_time()
            obs = ObstacleSet(obstacles, escape_from=np.array(start), inflate=pc.search_margin)
            res = prrt.plan(start, 0.0, goal, obs)
            res_p["t"].append(time.perf_counter() - w0)
            res_p["cpu"].append(time.thread_time() - c0)
            if res.found:
                res_p["found"] += 1
                res_p["smoothed"] += res.smoothed is not None
                res_p["len"].append(_length(res.best))
                res_p["raw"].append(_length(res.path))
                res_p["free"] += exact_free(res.best)
        if k < args.baseline_runs:
            w0, c0 = time.perf_counter(), time.thread_time()
            base = RRTStarBaseline(start, goal, circles, pc.work_area, expand_dis=0.2, path_resolution=0.2,
                                   goal_sample_rate=5, max_iter=args.iterations, connect_circle_dist=1.5,
                                   search_until_max_iter=True, seed=args.seed * 100003 + k)
            path = base.planning()
            res_b["t"].append(time.perf_counter() - w0)
            res_b["cpu"].append(time.thread_time() - c0)
            if path is not None:
                res_b["found"] += 1
                p = np.array(path[::-1], dtype=float)
                res_b["len"].append(_length(p))
                res_b["free"] += exact_free(p)

    opt = visibility_optimum(start, goal, circles)
    opt_search = visibility_optimum(start, goal, [(x, y, r + pc.search_margin) for x, y, r in circles])
    med_p, p99_p = _stats(res_p["t"])
    med_b, p99_b = _stats(res_b["t"])
    cpu_p, cpu_b = float(np.median(res_p["cpu"])) * 1e3, float(np.median(res_b["cpu"])) * 1e3
    len_p = float(np.mean(res_p["len"])) if res_p["len"] else math.nan
    len_b = float(np.mean(res_b["len"])) if res_b["len"] else math.nan
    n_p, n_b = len(res_p["t"]), len(res_b["t"])
    print()
    print(f"{'implementation':<34}{'median ms':>10}{'p99 ms':>9}{'CPU ms':>9}{'mean path m':>13}"
          f"{'success':>10}{'exact-free':>12}{'speed-up':>10}")
    print(f"{'baseline list RRT* (PythonRobotics)':<34}{med_b:>10.1f}{p99_b:>9.1f}{cpu_b:>9.1f}{len_b:>13.3f}"
          f"{res_b['found']:>6}/{n_b:<3}{res_b['free']:>8}/{n_b:<3}{1.0:>9.1f}x")
    print(f"{'PRRT* (services.planning)':<34}{med_p:>10.1f}{p99_p:>9.1f}{cpu_p:>9.1f}{len_p:>13.3f}"
          f"{res_p['found']:>6}/{n_p:<3}{res_p['free']:>8}/{n_p:<3}{med_b / med_p:>9.1f}x")
    print()
    print(f"optimum around the safety circles {opt:.3f} m (with the {pc.search_margin} m search margin "
          f"{opt_search:.3f} m); PRRT* raw tree path mean {np.mean(res_p['raw']):.3f} m, smoothed in "
          f"{res_p['smoothed']}/{res_p['found']} runs")
    print(f"targets: median <= 50 ms: {'yes' if med_p <= 50 else 'NO'} ({med_p:.1f}); >= 10x faster: "
          f"{'yes' if med_b / med_p >= 10 else 'NO'} ({med_b / med_p:.1f}x, CPU {cpu_b / cpu_p:.1f}x); "
          f"paths no longer: {'yes' if len_p <= len_b else 'NO'} ({len_p:.3f} vs {len_b:.3f} m)")
    return 0
