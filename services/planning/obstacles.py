"""Obstacles for the planner: safety circles that may move along a predicted trajectory.

Every obstacle lives in the "world" frame (the X_V start frame) with times in seconds *from now* (the moment
the plan is made).  A static object is one point, valid at all times.  A predicted one is a polyline in time:
its position at time t is the linear interpolation of its points, held constant before the first and after
the last point.  A predicted one may also grow: `spread` adds to its radius point by point (the prediction's
uncertainty, which grows with the time ahead), linearly in between.  Each obstacle is interpolated at the
robot's own time on each path segment (original bug §f.3 picked one global "nearest time" for all objects),
and an id is never used as a time (original bug §f.5).
"""
from __future__ import annotations

import logging
import math
from dataclasses import dataclass, replace

import numpy as np

from common.config import RobotConfig
from common.messages import PERSON_WIDTH_RATIO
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
    spread: np.ndarray | None = None    # added to the radius at each point [m] (None: 0)
    contact_radius: float = 0.0         # object + robot footprint [m]: inside it the two touch; no fallback
    #                                     may shrink the safety radius below it

    def __post_init__(self):
        self.t = np.atleast_1d(np.asarray(self.t, dtype=float))
        self.x = np.atleast_1d(np.asarray(self.x, dtype=float))
        self.y = np.atleast_1d(np.asarray(self.y, dtype=float))
        self.spread = (np.zeros_like(self.t) if self.spread is None
                       else np.atleast_1d(np.asarray(self.spread, dtype=float)))
        if not (len(self.t) == len(self.x) == len(self.y) == len(self.spread) >= 1):
            raise ValueError(f"obstacle {self.id}: t, x, y (and spread) must have the same length >= 1")
        if not (np.all(np.isfinite(self.t)) and np.all(np.isfinite(self.x)) and np.all(np.isfinite(self.y))):
            raise ValueError(f"obstacle {self.id}: non-finite trajectory")
        if not (np.all(np.isfinite(self.spread)) and np.all(self.spread >= 0)):
            raise ValueError(f"obstacle {self.id}: spread must be finite and >= 0")
        if len(self.t) > 1 and np.any(np.diff(self.t) <= 0):
            raise ValueError(f"obstacle {self.id}: trajectory times must increase strictly")
        if not (self.radius >= 0 and math.isfinite(self.radius)):
            raise ValueError(f"obstacle {self.id}: bad radius {self.radius}")

    @classmethod
    def static(cls, id: int, x: float, y: float, radius: float, label: str = "object",
               contact_radius: float = 0.0) -> "Obstacle":
        return cls(id=id, radius=radius, t=[0.0], x=[x], y=[y], label=label, contact_radius=contact_radius)

    def scaled(self, scale: float, floor: float = 0.0) -> "Obstacle":
        """The planner's fallback: safety radius (and spread) × scale, but never below the contact radius plus
        `floor` (what the safety supervisor keeps, and the controller's tracking error)."""
        return replace(self, radius=min(self.radius, max(self.contact_radius + floor, self.radius * scale)),
                       spread=self.spread * scale)

    @property
    def is_static(self) -> bool:
        return len(self.t) == 1

    def position(self, t):
        """Position(s) at time(s) t [s from now]; held constant outside the trajectory's time span."""
        t = np.asarray(t, dtype=float)
        if self.is_static:
            return np.broadcast_to(self.x[0], t.shape).copy(), np.broadcast_to(self.y[0], t.shape).copy()
        return np.interp(t, self.t, self.x), np.interp(t, self.t, self.y)

    def radius_at(self, t):
        """Safety radius at time(s) t (radius + spread, interpolated; held outside the time span)."""
        return self.radius + np.interp(np.asarray(t, dtype=float), self.t, self.spread)


def safety_radius(planning_cfg, label: str, extent: float = 0.0, footprint: float | None = None
                  ) -> tuple[float, float]:
    """(safety radius, contact radius) [m] of an object of class `label` and estimated radius `extent`
    (0: unknown) for a robot of footprint radius `footprint` (None: the RobotConfig default).

    Unknown extent: the configured safety_radius_<label>, which assumes the paper's objects (a 0.12 m marker,
    a 0.25 m person); its contact radius is what that assumption leaves after the margin.  Known extent:
    extent + footprint + margin_<label>, each obstacle by its own size (a wide one is never entered, a thin
    pole leaves a passage open).  A person never gets less than the default: his box is his widest pose's,
    and a walker's arms and legs change it frame by frame."""
    if footprint is None:
        footprint = RobotConfig().footprint_radius
    person = label == "person"
    base = planning_cfg.safety_radius_person if person else planning_cfg.safety_radius_object
    margin = planning_cfg.margin_person if person else planning_cfg.margin_object
    extent = extent if (extent > 0.0 and math.isfinite(extent)) else 0.0
    if extent == 0.0:
        return base, base - margin
    if person:
        body = extent / PERSON_WIDTH_RATIO          # the body's radius under the arms' and shoulders' width
        return max(base, body + footprint + margin), max(body + footprint, base - margin)
    return extent + footprint + margin, extent + footprint


def positions_at(obstacles: list[Obstacle], t: float) -> np.ndarray:
    """(K, 2) positions of all obstacles at one time."""
    if not obstacles:
        return np.zeros((0, 2))
    return np.array([[float(v) for v in ob.position(t)] for ob in obstacles])


STAYS_SPREAD = 0.05       # [m] predicted points within this in x and in y: the obstacle stays where it is (as the
#                           safety supervisor's _stays)
ESCAPE_EPS = 1e-3         # robot inside a safety circle: it may not get closer than (current distance − this) [m]


def seg_origin_dist(p0: np.ndarray, d: np.ndarray) -> np.ndarray:
    """Distance from the origin to the segments p0 → p0 + d (complex arrays, broadcast): exact, no sampling."""
    dd = (d * d.conjugate()).real
    u = np.clip(-(p0 * d.conjugate()).real / np.where(dd > 0.0, dd, 1.0), 0.0, 1.0)
    return np.abs(p0 + u * d)


class ObstacleSet:
    """Vectorised, exact clearance queries against a list of obstacles.

    The robot moves along a straight segment a→b at constant speed between times t_a and t_b; an obstacle
    moves linearly between its trajectory points.  Between consecutive obstacle time stamps the *relative*
    position is therefore linear in time, so the smallest distance over the segment is the distance from
    the origin to a few relative segments, in closed form: nothing can slip between two samples, and each
    obstacle is interpolated at the robot's own time on the segment (per object, never a global nearest
    time, original bug §f.3).  Static obstacles are points valid at all times (segment–point distance, not
    the infinite line, §f.4).

    `escape_from`: the robot's current position.  If the robot is already inside an obstacle's safety circle
    (estimation noise, a person stepping close), a plan that enters the circle would be impossible and the
    robot would freeze forever; for that obstacle only, the allowed radius shrinks to just below the current
    distance, so a plan may move away from it (or keep its distance) but never get closer.

    `zone`: the robot app's ultrasonic stop (services/planning/ultrasonic.py), checked with the headings of
    the path's segments by path_collides, or None.

    `inflate`: extra radius [m], used while searching so that the later resampling (which rounds the
    corners) has room; the final check of a path uses inflate = 0.

    A growing obstacle (`spread`): between two of its time stamps the check uses the larger of the two radii,
    which keeps the closed form and errs on the safe side."""

    def __init__(self, obstacles: list[Obstacle], escape_from=None, inflate: float = 0.0, zone=None):
        self.obstacles = list(obstacles)
        self.zone = zone              # services.planning.ultrasonic.UltrasonicZone, or None: no such check
        radii = np.array([ob.radius for ob in self.obstacles], dtype=float) + inflate
        self.escaping: list[int] = []
        if escape_from is not None and self.obstacles:
            p0 = positions_at(self.obstacles, 0.0)
            d0 = np.hypot(p0[:, 0] - escape_from[0], p0[:, 1] - escape_from[1])
            r0 = radii + np.array([ob.spread[0] for ob in self.obstacles])
            inside = d0 < r0 + ESCAPE_EPS
            if np.any(inside):
                self.escaping = [self.obstacles[i].id for i in np.flatnonzero(inside)]
                log.debug("robot inside the safety radius of obstacle(s) %s: escape mode", self.escaping)
            radii = np.where(inside, np.maximum(0.0, d0 - ESCAPE_EPS), radii)
        else:
            inside = np.zeros(len(self.obstacles), dtype=bool)
        self.radii = radii
        static = [i for i, ob in enumerate(self.obstacles) if ob.is_static]
        dynamic = [i for i, ob in enumerate(self.obstacles) if not ob.is_static]
        # static obstacles as complex positions (x + iy): one vectorised segment–point distance for all
        self.static_z = np.array([self.obstacles[i].x[0] + 1j * self.obstacles[i].y[0] for i in static],
                                 dtype=complex)
        self.static_r = radii[static] if static else np.zeros(0)
        # moving obstacles: trajectory (t, x + iy), radius, and a bounding circle of the whole trajectory
        # (every position it can take lies in it) so that far-away ones are skipped without interpolation
        # radii per trajectory point (spread added; an escaped obstacle keeps the shrunk radius throughout)
        self.dynamic = [(self.obstacles[i].t, self.obstacles[i].x + 1j * self.obstacles[i].y,
                         np.full(len(self.obstacles[i].t), radii[i]) if inside[i]
                         else radii[i] + self.obstacles[i].spread)
                        for i in dynamic]
        self.dynamic_z = np.array([z.mean() for _, z, _ in self.dynamic], dtype=complex)
        self.dynamic_reach = np.array([float(np.max(r)) + float(np.max(np.abs(z - z.mean())))
                                       for _, z, r in self.dynamic])

    def __len__(self):
        return len(self.obstacles)

    def clearance(self, x: np.ndarray, y: np.ndarray, t: np.ndarray) -> np.ndarray:
        """Points: smallest (distance − safety radius) over all obstacles at each point's time; +inf if none."""
        z = np.asarray(x, dtype=float) + 1j * np.asarray(y, dtype=float)
        t = np.broadcast_to(np.asarray(t, dtype=float), z.shape)
        out = np.full(z.shape, np.inf)
        if len(self.static_z):
            out = np.minimum(out, np.min(np.abs(z[..., None] - self.static_z) - self.static_r, axis=-1))
        for tt, oz, r in self.dynamic:
            o = np.interp(t, tt, oz.real) + 1j * np.interp(t, tt, oz.imag)
            out = np.minimum(out, np.abs(z - o) - np.interp(t, tt, r))
        return out

    def collides(self, x, y, t) -> np.ndarray:
        """Per point: inside some obstacle's safety circle at that point's time."""
        return self.clearance(x, y, t) <= 0.0

    def segment_clearance(self, a, b, t_a, t_b) -> np.ndarray:
        """Segments a[i]→b[i] (complex x + iy) driven from time t_a[i] to t_b[i]: exact smallest
        (distance − safety radius) over all obstacles; +inf if none.  (The PRRT* loop uses scalar versions
        of the same closed forms on the one or two obstacles an edge can reach, prrt_star._moving_free.)"""
        a, b = np.broadcast_arrays(np.atleast_1d(np.asarray(a, dtype=complex)),
                                   np.atleast_1d(np.asarray(b, dtype=complex)))
        t_a = np.broadcast_to(np.asarray(t_a, dtype=float), a.shape)
        t_b = np.broadcast_to(np.asarray(t_b, dtype=float), a.shape)
        out = np.full(a.shape, np.inf)
        d = b - a
        sz, sr = self.static_z, self.static_r
        if len(sz):
            out = np.minimum(out, np.min(seg_origin_dist(a[:, None] - sz, d[:, None]) - sr, axis=1))
        dyn = self.dynamic
        if dyn:
            dur = t_b - t_a
            moving = dur > 0.0
            safe_dur = np.where(moving, dur, 1.0)
        for tt, oz, r in dyn:
            # time grid per segment: its ends plus the obstacle's time stamps inside it (sorted by clipping)
            g = np.concatenate([t_a[:, None], np.clip(tt[None, :], t_a[:, None], t_b[:, None]), t_b[:, None]],
                               axis=1)
            frac = (g - t_a[:, None]) / safe_dur[:, None]
            # a zero-duration segment (a jump at one instant): one piece a→b with the obstacle where it is then
            frac = np.where(moving[:, None], frac, 0.0)
            frac[~moving, -1] = 1.0
            rel = a[:, None] + frac * d[:, None] - (np.interp(g, tt, oz.real) + 1j * np.interp(g, tt, oz.imag))
            rg = np.interp(g, tt, r)
            r_piece = np.maximum(rg[:, :-1], rg[:, 1:])
            out = np.minimum(out, np.min(seg_origin_dist(rel[:, :-1], np.diff(rel, axis=1)) - r_piece, axis=1))
        return out


def path_collides(xy, t, obstacles, escape_from=None) -> bool:
    """True if the timed polyline (points xy at times t, straight and at constant speed between them) enters
    any safety circle at the matching time (exact, see ObstacleSet), or, driven along its segments, brings a
    static object into the set's ultrasonic zone."""
    obs = obstacles if isinstance(obstacles, ObstacleSet) else ObstacleSet(obstacles, escape_from)
    xy = np.asarray(xy, dtype=float).reshape(-1, 2)
    t = np.asarray(t, dtype=float).reshape(-1)
    if len(obs) == 0 or len(xy) == 0:
        return False
    z = xy[:, 0] + 1j * xy[:, 1]
    if len(z) == 1:
        return bool(np.any(obs.collides(xy[:, 0], xy[:, 1], t)))
    if bool(np.any(obs.segment_clearance(z[:-1], z[1:], t[:-1], t[1:]) <= 0.0)):
        return True
    return obs.zone is not None and obs.zone.polyline_blocked(xy)


# ---- building the obstacle list from messages --------------------------------------------------------------
def obstacles_from_map_obj(msg, planning_cfg, footprint: float | None = None) -> list[Obstacle]:
    """Map_obj (world frame, static estimates): one point per object, valid at all times, its circle sized
    by its estimated radius (safety_radius)."""
    out = []
    for o in msg.objects:
        r, contact = safety_radius(planning_cfg, o.label, o.radius, footprint)
        out.append(Obstacle.static(o.id, o.x, o.y, r, o.label, contact))
    return out


def obstacles_from_t_obj(msg, planning_cfg, now: float, footprint: float | None = None) -> list[Obstacle]:
    """T_obj (world frame): point times are relative to the message stamp; shift them to "seconds from now",
    replace the part already in the past by the interpolated position at t = 0, and drop points beyond the
    planning horizon (predictions that far ahead are not trusted, Table 9 T_h_path).  A person's safety
    radius grows by planning.sigma_scale × each point's σ, capped at planning.person_radius_max.  An object
    (not a person) predicted to stay within STAYS_SPREAD is a static obstacle where it is now."""
    age = max(0.0, now - msg.header.stamp)
    horizon = planning_cfg.horizon
    out = []
    for tr in msg.trajectories:
        pts = sorted(tr.points, key=lambda p: p.t)
        t = np.array([p.t for p in pts]) - age
        x = np.array([p.x for p in pts])
        y = np.array([p.y for p in pts])
        radius, contact = safety_radius(planning_cfg, tr.label, tr.radius, footprint)
        # a person's circle grows with the prediction's uncertainty, up to person_radius_max
        k = planning_cfg.sigma_scale if tr.label == "person" else 0.0
        sig = np.array([p.sigma for p in pts])
        spread = np.clip(k * sig, 0.0, max(0.0, planning_cfg.person_radius_max - radius))
        keep = np.concatenate([[True], np.diff(t) > 1e-9])     # duplicate times: keep the first
        t, x, y, spread = t[keep], x[keep], y[keep], spread[keep]
        if len(t) > 1:
            x0, y0, s0 = np.interp(0.0, t, x), np.interp(0.0, t, y), np.interp(0.0, t, spread)
            future = (t > 1e-9) & (t <= horizon)
            t = np.concatenate([[0.0], t[future]])
            x = np.concatenate([[x0], x[future]])
            y = np.concatenate([[y0], y[future]])
            spread = np.concatenate([[s0], spread[future]])
        else:
            t = np.zeros(1)
        if (tr.label != "person" and float(np.ptp(x)) <= STAYS_SPREAD and float(np.ptp(y)) <= STAYS_SPREAD
                and not np.any(spread > 0.0)):
            # Prediction predicts the markers too, standing: a static obstacle where it is now (free_goal moves
            # a goal out of static circles only, and the ultrasonic zone counts what stays)
            out.append(Obstacle.static(tr.id, float(x[0]), float(y[0]), radius, tr.label, contact))
            continue
        out.append(Obstacle(id=tr.id, radius=radius, t=t, x=x, y=y, label=tr.label, spread=spread,
                            contact_radius=contact))
    return out


def obstacles_from_p_obj(msg, x_v, planning_cfg, first_id: int = 1, footprint: float | None = None
                         ) -> list[Obstacle]:
    """P_obj (base_link frame) with the robot state current when it arrived -> static world obstacles.
    Used when Mapping is off; the detections carry no ids, so they get consecutive ones."""
    pose = (x_v.x, x_v.y, x_v.theta) if hasattr(x_v, "x") else tuple(x_v)
    out = []
    for k, o in enumerate(msg.objects):
        wx, wy = body_to_world(pose, o.x, o.y)
        r, contact = safety_radius(planning_cfg, o.label, o.radius, footprint)
        out.append(Obstacle.static(first_id + k, wx, wy, r, o.label, contact))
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
