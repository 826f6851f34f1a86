"""Step 4 of "Smooth MPC constrained Path Planning": turn a polyline into controller points.

Points are spaced e = speed·Δt_control apart, so consecutive points are one control step apart in time
(t = index·Δt_control).  Each point carries the heading of the step that reaches it; a heading change larger
than w_max·Δt_control is clamped and the point is re-placed at distance e along the clamped heading
(original §c.4 item 8), so the MPC never gets a reference it cannot follow.  If the robot faces away from
the path (> 90°), turn-in-place points (v = 0) at w_max/2 come first.  The last point is the goal, v = 0.
"""
from __future__ import annotations

import math

import numpy as np

from common.geometry import wrap
from common.messages import MAX_PATH_POINTS

# columns of a resampled path
X, Y, THETA, V, T = range(5)


def _arc_lengths(poly: np.ndarray) -> np.ndarray:
    return np.concatenate([[0.0], np.cumsum(np.hypot(*np.diff(poly, axis=0).T))])


def _point_at(poly: np.ndarray, s_cum: np.ndarray, s: float) -> np.ndarray:
    s = min(max(s, 0.0), s_cum[-1])
    return np.array([np.interp(s, s_cum, poly[:, 0]), np.interp(s, s_cum, poly[:, 1])])


def _project(poly: np.ndarray, s_cum: np.ndarray, p: np.ndarray, s_lo: float, s_hi: float) -> float:
    """Arc length of the point of the polyline closest to p, searched in [s_lo, s_hi] (vectorised over
    segments) so progress along a path that comes back near itself never jumps."""
    a, b = poly[:-1], poly[1:]
    ab = b - a
    L2 = np.maximum(np.einsum("ij,ij->i", ab, ab), 1e-18)
    u = np.clip(np.einsum("ij,ij->i", p - a, ab) / L2, 0.0, 1.0)
    s = s_cum[:-1] + u * np.sqrt(L2)
    s = np.clip(s, s_lo, s_hi)
    q = np.stack([np.interp(s, s_cum, poly[:, 0]), np.interp(s, s_cum, poly[:, 1])], axis=1)
    d = np.hypot(*(q - p).T)
    return float(s[np.argmin(d)])


def _distinct(poly) -> np.ndarray:
    """(M, 2) without repeated points: they carry no direction."""
    poly = np.asarray(poly, dtype=float).reshape(-1, 2)
    if len(poly) == 0:
        return poly
    return poly[np.concatenate([[True], np.hypot(*np.diff(poly, axis=0).T) > 1e-9])]


def resample_path(poly, start_heading: float, speed: float, dt: float, w_max: float,
                  align_threshold: float = math.pi / 2, align_tolerance: float = math.radians(10.0)) -> np.ndarray:
    """Polyline (M, 2) starting at the robot -> (K, 5) array of [x, y, theta, v, t]."""
    poly = _distinct(poly)
    if len(poly) == 0:
        return np.zeros((0, 5))
    e = speed * dt
    dth_max = w_max * dt
    start = poly[0]
    rows: list[tuple[float, float, float, float]] = []     # x, y, theta, v
    heading = float(wrap(start_heading))
    rows.append((start[0], start[1], heading, 0.0))
    if len(poly) == 1:
        return _finish(rows, dt)
    s_cum = _arc_lengths(poly)
    total = s_cum[-1]

    # turn in place towards the path's first direction when it lies behind the robot
    first_dir = math.atan2(*(_point_at(poly, s_cum, min(e, total)) - start)[::-1])
    err = float(wrap(first_dir - heading))
    if abs(err) > align_threshold:
        step = 0.5 * w_max * dt
        while abs(err) > max(align_tolerance, step) and len(rows) < MAX_PATH_POINTS // 2:
            heading = float(wrap(heading + math.copysign(step, err)))
            rows.append((start[0], start[1], heading, 0.0))
            err = float(wrap(first_dir - heading))
        if abs(err) > align_tolerance:                  # a tolerance below one step: the last, partial step
            heading = float(first_dir)
            rows.append((start[0], start[1], heading, 0.0))

    p = start.copy()
    s_prog = 0.0
    max_steps = int(3 * total / e) + 200
    for _ in range(max_steps):
        if len(rows) >= MAX_PATH_POINTS - 1:
            break
        goal_left = float(np.hypot(*(poly[-1] - p)))
        if goal_left <= e and total - s_prog <= 2 * e:
            break
        target = _point_at(poly, s_cum, s_prog + e)
        if np.hypot(*(target - p)) < 0.25 * e:           # lagging behind after clamping: look further ahead
            target = _point_at(poly, s_cum, s_prog + 2 * e)
        want = math.atan2(target[1] - p[1], target[0] - p[0])
        turn = float(wrap(want - heading))
        heading = float(wrap(heading + float(np.clip(turn, -dth_max, dth_max))))
        p = p + e * np.array([math.cos(heading), math.sin(heading)])
        rows.append((p[0], p[1], heading, speed))
        s_prog = max(s_prog, _project(poly, s_cum, p, s_prog, min(total, s_prog + 3 * e)))
    # the goal itself, stopped, reached along the last step's direction
    g = poly[-1]
    if np.hypot(*(g - p)) > 1e-6:
        heading = math.atan2(g[1] - p[1], g[0] - p[0])
    rows.append((g[0], g[1], heading, 0.0))
    return _finish(rows, dt)


def resample_cornered(poly, start_heading: float, speed: float, dt: float, w_max: float) -> np.ndarray:
    """The polyline driven as the tree's edges are checked against the ultrasonic zone
    (services/planning/ultrasonic.py): straight along each segment at up to `speed`, turning on the spot
    (v = 0, at w_max/2 as resample_path's first turn) onto each segment's heading at its start.  Slower than
    resample_path's rounded corners, whose heading swings past the segments' own near a corner; the planner
    takes it where those do not keep the zone clear.  Same columns and timing as resample_path."""
    poly = _distinct(poly)
    if len(poly) == 0:
        return np.zeros((0, 5))
    e = speed * dt
    step = 0.5 * w_max * dt
    heading = float(wrap(start_heading))
    rows: list[tuple[float, float, float, float]] = [(poly[0, 0], poly[0, 1], heading, 0.0)]
    for a, b in zip(poly[:-1], poly[1:]):
        want = math.atan2(b[1] - a[1], b[0] - a[0])
        err = float(wrap(want - heading))
        while abs(err) > 1e-9 and len(rows) < MAX_PATH_POINTS - 1:
            heading = float(wrap(heading + math.copysign(min(step, abs(err)), err)))
            rows.append((a[0], a[1], heading, 0.0))
            err = float(wrap(want - heading))
        L = float(np.hypot(*(b - a)))
        n = max(1, int(math.ceil(L / e - 1e-9)))
        for k in range(1, n + 1):
            if len(rows) >= MAX_PATH_POINTS - 1:
                break
            q = a + (b - a) * (k / n)
            rows.append((q[0], q[1], want, L / n / dt))
    rows[-1] = (*rows[-1][:3], 0.0)                     # stopped at the goal
    return _finish(rows, dt)


def _finish(rows, dt) -> np.ndarray:
    a = np.array(rows, dtype=float).reshape(-1, 4)
    return np.column_stack([a, np.arange(len(a)) * dt])


def path_duration(points: np.ndarray) -> float:
    return float(points[-1, T]) if len(points) else math.inf
