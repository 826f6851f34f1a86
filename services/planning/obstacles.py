"""Obstacles for the planner: safety circles that may move along a predicted trajectory.

Every obstacle lives in the "world" frame (the X_V start frame) with times in seconds *from now* (the moment
the plan is made).  A static object is one point, valid at all times.  A predicted one is a polyline in time:
its position at time t is the linear interpolation of its points, held constant before the first and after
the last point.  Each obstacle is interpolated at the time of each path point on its own (original bug §f.3
picked one global "nearest time" for all objects), and an id is never used as a time (original bug §f.5).
"""
from __future__ import annotations

import logging
import math
from dataclasses import dataclass

import numpy as np

from common.geometry import body_to_world

log = logging.getLogger("planning.obstacles")


@dataclass
class Obstacle:
    id: int
    radius: float                       # safety radius [m] (object/person + robot footprint + margin)
    t: np.ndarray                       # seconds from now, increasing, t[0] = 0
    x: np.ndarray                       # world frame [m]
    y: np.ndarray
    label: str = "object"

    def __post_init__(self):
        self.t = np.atleast_1d(np.asarray(self.t, dtype=float))
        self.x = np.atleast_1d(np.asarray(self.x, dtype=float))
        self.y = np.atleast_1d(np.asarray(self.y, dtype=float))
        if not (len(self.t) == len(self.x) == len(self.y) >= 1):
            raise ValueError(f"obstacle {self.id}: t, x, y must have the same length >= 1")
        if not (np.all(np.isfinite(self.t)) and np.all(np.isfinite(self.x)) and np.all(np.isfinite(self.y))):
            raise ValueError(f"obstacle {self.id}: non-finite trajectory")
        if len(self.t) > 1 and np.any(np.diff(self.t) <= 0):
            raise ValueError(f"obstacle {self.id}: trajectory times must increase strictly")
        if not (self.radius >= 0 and math.isfinite(self.radius)):
            raise ValueError(f"obstacle {self.id}: bad radius {self.radius}")

    @classmethod
    def static(cls, id: int, x: float, y: float, radius: float, label: str = "object") -> "Obstacle":
        return cls(id=id, radius=radius, t=[0.0], x=[x], y=[y], label=label)

    @property
    def is_static(self) -> bool:
        return len(self.t) == 1

    def position(self, t):
        """Position(s) at time(s) t [s from now]; held constant outside the trajectory's time span."""
        t = np.asarray(t, dtype=float)
        if self.is_static:
            return np.broadcast_to(self.x[0], t.shape).copy(), np.broadcast_to(self.y[0], t.shape).copy()
        return np.interp(t, self.t, self.x), np.interp(t, self.t, self.y)


def safety_radius(planning_cfg, label: str) -> float:
    return planning_cfg.safety_radius_person if label == "person" else planning_cfg.safety_radius_object


def positions_at(obstacles: list[Obstacle], t: float) -> np.ndarray:
    """(K, 2) positions of all obstacles at one time."""
    if not obstacles:
        return np.zeros((0, 2))
    return np.array([[float(v) for v in ob.position(t)] for ob in obstacles])


CHECK_STEP = 0.05          # max relative displacement robot↔obstacle between two collision samples [m]


class ObstacleSet:
    """Vectorised clearance queries against a list of obstacles.

    Paths are checked at samples; so that nothing slips between two samples, (a) samples are at most
    CHECK_STEP apart along the path *and* CHECK_STEP / (fastest obstacle speed) apart in time, and (b) every
    circle is enlarged by `margin`, the largest depth a straight chord of ≤ 2·CHECK_STEP relative motion can
    reach inside a circle while both its ends are outside.  So a path that passes the check stays outside
    every safety radius, not only at the samples.

    `escape_from`: the robot's current position.  If the robot is already inside an obstacle's safety circle
    (estimation noise, a person stepping close), a plan that enters the circle would be impossible and the
    robot would freeze forever; for that obstacle only, the allowed radius shrinks to just below the current
    distance, so a plan may move away from it (or keep its distance) but never get closer.

    `inflate`: extra radius [m], used while searching so that the later resampling (which rounds the
    corners) has room; the final check of a path uses inflate = 0."""

    def __init__(self, obstacles: list[Obstacle], escape_from=None, inflate: float = 0.0):
        self.obstacles = list(obstacles)
        radii = np.array([ob.radius for ob in self.obstacles], dtype=float) + inflate
        r_ref = max(float(radii.min()) if len(radii) else 1.0, 0.1)
        self.margin = (2 * CHECK_STEP) ** 2 / (8 * r_ref)
        self.escaping: list[int] = []
        if escape_from is not None and self.obstacles:
            p0 = positions_at(self.obstacles, 0.0)
            d0 = np.hypot(p0[:, 0] - escape_from[0], p0[:, 1] - escape_from[1])
            inside = d0 < radii + 2 * self.margin
            if np.any(inside):
                self.escaping = [self.obstacles[i].id for i in np.flatnonzero(inside)]
                log.debug("robot inside the safety radius of obstacle(s) %s: escape mode", self.escaping)
            radii = np.where(inside, np.maximum(0.0, d0 - 2 * self.margin), radii)
        self.radii = radii
        v_max = 0.0
        for ob in self.obstacles:
            if not ob.is_static:
                v_max = max(v_max, float(np.max(np.hypot(np.diff(ob.x), np.diff(ob.y)) / np.diff(ob.t))))
        self.time_step = CHECK_STEP / v_max if v_max > 1e-9 else math.inf
        static = [i for i, ob in enumerate(self.obstacles) if ob.is_static]
        self._static_xy = np.array([[self.obstacles[i].x[0], self.obstacles[i].y[0]] for i in static]).reshape(-1, 2)
        self._static_r = radii[static] if static else np.zeros(0)
        self._dynamic = [i for i, ob in enumerate(self.obstacles) if not ob.is_static]

    def __len__(self):
        return len(self.obstacles)

    def clearance(self, x: np.ndarray, y: np.ndarray, t: np.ndarray) -> np.ndarray:
        """Smallest (distance − safety radius) over all obstacles, per point; +inf with no obstacles."""
        x = np.asarray(x, dtype=float)
        y = np.asarray(y, dtype=float)
        t = np.broadcast_to(np.asarray(t, dtype=float), x.shape)
        out = np.full(x.shape, np.inf)
        if len(self._static_xy):
            d = np.hypot(x[..., None] - self._static_xy[:, 0], y[..., None] - self._static_xy[:, 1])
            out = np.minimum(out, np.min(d - self._static_r, axis=-1))
        for i in self._dynamic:
            ox, oy = self.obstacles[i].position(t)
            out = np.minimum(out, np.hypot(x - ox, y - oy) - self.radii[i])
        return out

    def collides(self, x, y, t) -> np.ndarray:
        """Per sample: inside some obstacle's safety circle (+ the sampling margin) at that sample's time."""
        return self.clearance(x, y, t) <= self.margin


def densify(xy: np.ndarray, t: np.ndarray, step: float = CHECK_STEP,
            time_step: float = math.inf) -> tuple[np.ndarray, np.ndarray]:
    """Insert points so consecutive samples are at most `step` apart and `time_step` apart in time (time
    interpolated linearly), so a collision check cannot step over an obstacle between two path points."""
    xy = np.asarray(xy, dtype=float).reshape(-1, 2)
    t = np.asarray(t, dtype=float).reshape(-1)
    if len(xy) < 2:
        return xy, t
    seg = np.hypot(*np.diff(xy, axis=0).T)
    n = np.ceil(seg / step)
    if math.isfinite(time_step):
        n = np.maximum(n, np.ceil(np.abs(np.diff(t)) / time_step))
    n = np.maximum(1, n).astype(int)
    idx = np.repeat(np.arange(len(seg)), n)
    frac = np.concatenate([np.arange(k) / k for k in n])
    pts = xy[idx] + frac[:, None] * (xy[idx + 1] - xy[idx])
    ts = t[idx] + frac * (t[idx + 1] - t[idx])
    return np.vstack([pts, xy[-1:]]), np.append(ts, t[-1])


def path_collides(xy, t, obstacles, escape_from=None) -> bool:
    """True if the timed polyline (points xy at times t) enters any safety circle at the matching time."""
    obs = obstacles if isinstance(obstacles, ObstacleSet) else ObstacleSet(obstacles, escape_from)
    if len(obs) == 0 or len(xy) == 0:
        return False
    pts, ts = densify(xy, t, CHECK_STEP, obs.time_step)
    return bool(np.any(obs.collides(pts[:, 0], pts[:, 1], ts)))


# ---- building the obstacle list from messages --------------------------------------------------------------
def obstacles_from_map_obj(msg, planning_cfg) -> list[Obstacle]:
    """Map_obj (world frame, static estimates): one point per object, valid at all times."""
    out = []
    for o in msg.objects:
        out.append(Obstacle.static(o.id, o.x, o.y, safety_radius(planning_cfg, o.label), o.label))
    return out


def obstacles_from_t_obj(msg, planning_cfg, now: float) -> list[Obstacle]:
    """T_obj (world frame): point times are relative to the message stamp; shift them to "seconds from now",
    replace the part already in the past by the interpolated position at t = 0, and drop points beyond the
    planning horizon (predictions that far ahead are not trusted, Table 9 T_h_path)."""
    age = max(0.0, now - msg.header.stamp)
    horizon = planning_cfg.horizon
    out = []
    for tr in msg.trajectories:
        pts = sorted(tr.points, key=lambda p: p.t)
        t = np.array([p.t for p in pts]) - age
        x = np.array([p.x for p in pts])
        y = np.array([p.y for p in pts])
        keep = np.concatenate([[True], np.diff(t) > 1e-9])     # duplicate times: keep the first
        t, x, y = t[keep], x[keep], y[keep]
        if len(t) > 1:
            x0, y0 = np.interp(0.0, t, x), np.interp(0.0, t, y)
            future = (t > 1e-9) & (t <= horizon)
            t = np.concatenate([[0.0], t[future]])
            x = np.concatenate([[x0], x[future]])
            y = np.concatenate([[y0], y[future]])
        else:
            t = np.zeros(1)
        out.append(Obstacle(id=tr.id, radius=safety_radius(planning_cfg, tr.label), t=t, x=x, y=y, label=tr.label))
    return out


def obstacles_from_p_obj(msg, x_v, planning_cfg, first_id: int = 1) -> list[Obstacle]:
    """P_obj (base_link frame) with the robot state current when it arrived -> static world obstacles.
    Used when Mapping is off; the detections carry no ids, so they get consecutive ones."""
    pose = (x_v.x, x_v.y, x_v.theta) if hasattr(x_v, "x") else tuple(x_v)
    out = []
    for k, o in enumerate(msg.objects):
        wx, wy = body_to_world(pose, o.x, o.y)
        out.append(Obstacle.static(first_id + k, wx, wy, safety_radius(planning_cfg, o.label), o.label))
    return out


def merge_obstacles(*lists: list[Obstacle]) -> list[Obstacle]:
    """Merge by id, a later list winning: pass (map_obj obstacles, t_obj obstacles) so that an object that
    has both a map entry and a predicted trajectory is one obstacle, moving along its trajectory."""
    by_id: dict[int, Obstacle] = {}
    anon: list[Obstacle] = []
    for lst in lists:
        for ob in lst:
            if ob.id > 0:
                by_id[ob.id] = ob
            else:
                anon.append(ob)
    return list(by_id.values()) + anon
