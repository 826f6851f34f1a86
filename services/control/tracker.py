"""Reference selection for the MPC: where on the path the robot is, and the next N+1 points.

The path's points are one control step apart (planning resamples them at speed·Δt_control), so the N+1
points from the closest one are the references for the N predicted steps.  The closest point is searched
forward from the previous one only (a path that passes near itself must not make the robot jump back), and
in a bounded window (it must not jump ahead either); only the first search on a new path covers all of it.
Distance is the position distance; the heading enters with a small weight only to order coincident points
(turn-in-place points share one position).
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from common.geometry import wrap

X, Y, THETA, V, T = range(5)


@dataclass
class Reference:
    ref: np.ndarray            # (N+1, 3) x, y, θ
    index: int                 # closest path index
    goal_reached: bool
    distance: float            # robot to the closest path point [m]


def path_array(path_msg) -> np.ndarray:
    """common.messages.Path -> (K, 5) [x, y, theta, v, t]."""
    return np.array([[p.x, p.y, p.theta, p.v, p.t] for p in path_msg.points], dtype=float).reshape(-1, 5)


class PathTracker:
    def __init__(self, n_horizon: int, arrive_tolerance: float, window: int | None = None,
                 heading_weight: float = 0.01):
        self.N = int(n_horizon)
        self.arrive_tolerance = float(arrive_tolerance)
        self.window = int(window if window is not None else max(2 * (self.N + 1), 20))
        self.heading_weight = heading_weight       # m² per rad²: 1 rad of heading ~ 0.1 m
        self.points = np.zeros((0, 5))
        self.key = None
        self.index = 0
        self._fresh = True

    def set_path(self, points: np.ndarray, key=None) -> bool:
        """Install a path; `key` (e.g. the path's header seq) identifies it: the same key keeps the progress.
        Returns True if the path is new."""
        if key is not None and key == self.key and len(points) == len(self.points):
            return False
        self.points = np.asarray(points, dtype=float).reshape(-1, 5)
        self.key = key
        self.index = 0
        self._fresh = True                  # no progress known yet: the first search covers the whole path
        return True

    def closest(self, pose) -> tuple[int, float]:
        P = self.points
        lo = min(self.index, len(P) - 1)
        hi = len(P) if self._fresh else min(len(P), lo + self.window + 1)
        self._fresh = False
        seg = P[lo:hi]
        d2 = (seg[:, X] - pose[0]) ** 2 + (seg[:, Y] - pose[1]) ** 2
        cost = d2 + self.heading_weight * wrap(seg[:, THETA] - pose[2]) ** 2
        i = lo + int(np.argmin(cost))
        return i, math.sqrt(float(d2[i - lo]))

    def update(self, pose) -> Reference:
        if len(self.points) == 0:
            raise ValueError("PathTracker.update: no path")
        i, dist = self.closest(pose)
        self.index = i
        last = len(self.points) - 1
        goal_dist = math.hypot(self.points[last, X] - pose[0], self.points[last, Y] - pose[1])
        # goal reached: the robot is within the arrive tolerance of the goal and nothing of the path is left
        # beyond it (the closest point is the last one, or only points inside the tolerance follow)
        rest = self.points[i:, :2]
        reached = goal_dist <= self.arrive_tolerance and bool(
            np.all(np.hypot(rest[:, 0] - pose[0], rest[:, 1] - pose[1]) <= self.arrive_tolerance))
        idx = np.minimum(np.arange(i, i + self.N + 1), last)          # pad with the last point
        ref = self.points[idx][:, [X, Y, THETA]].copy()
        return Reference(ref, i, reached, dist)
