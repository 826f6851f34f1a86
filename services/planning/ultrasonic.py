"""The robot app's ultrasonic stop as a constraint on paths (robot.ultrasonic_stop).

The lock-step Loomo app stops the robot for good once its front ultrasonic range (a beam of ±half_angle on the
heading, from footprint_radius ahead of the centre) falls under ultrasonic_stop, and the safety supervisor
refuses a motion that would bring a static object nearer than that plus safety.ultrasonic_margin into the beam
(services/loomo_gateway/supervisor.py, 3b).  A path that keeps the safety circles but points the robot at an
object within that reach is one the robot cannot drive: it stopped 0.5 m short of a goal that lies 0.4 m from an
object straight ahead of its approach (suite goal_by_obstacle), and froze in front of a gap it could only pass
heading straight through (mixed_sizes_clear).  So a path is also checked pose by pose, with its heading, against
this zone, the same range formula as the sensor (common.geometry.front_ranges).  Only obstacles that stay where
they are count: a walker in the beam holds the robot only until he has walked on.

Where the robot already stands with an object in the zone, that object's reach shrinks to just under its range
now (as ObstacleSet does for a safety circle): a path may turn it out of the beam or keep it where it is, never
bring it nearer.
"""
from __future__ import annotations

import cmath
import math
from dataclasses import dataclass, replace

import numpy as np

from common.geometry import front_ranges
from services.planning.obstacles import STAYS_SPREAD

ZONE_STEP = 0.05           # [m] an edge's poses are checked at least this densely
TURN_STEP = 0.1            # [rad] a turn on the spot is checked at least this densely
ZONE_ESCAPE_EPS = 1e-3     # [m] an object already in the zone may not come nearer than its range now less this
SEARCH_ANGLE = 0.05        # [rad] the tree searches with the beam this much wider (the controller's heading error,
#                            the resampler's rounded corners)
SEARCH_REACH = 0.02        # [m] ... and this much longer


@dataclass(frozen=True)
class ZoneSpec:
    footprint: float           # robot.footprint_radius: the sensor sits this far ahead of the centre [m]
    half_angle: float          # robot.ultrasonic_half_angle [rad]
    reach: float               # robot.ultrasonic_stop + safety.ultrasonic_margin [m]

    @classmethod
    def from_config(cls, cfg) -> "ZoneSpec | None":
        """None where the robot has no such stop (robot.ultrasonic_stop 0)."""
        if cfg.robot.ultrasonic_stop <= 0.0:
            return None
        return cls(cfg.robot.footprint_radius, cfg.robot.ultrasonic_half_angle,
                   cfg.robot.ultrasonic_stop + cfg.safety.ultrasonic_margin)

    def widened(self) -> "ZoneSpec":
        """The tree's search zone (SEARCH_ANGLE, SEARCH_REACH)."""
        return replace(self, half_angle=self.half_angle + SEARCH_ANGLE, reach=self.reach + SEARCH_REACH)


def _ranges(x, y, th, footprint: float, half_angle: float, cx, cy, r) -> np.ndarray:
    """(P, K) front range from each pose to each object alone (inf: not in the beam; 0: the sensor inside it):
    the sensor's own formula, common.geometry.front_ranges, one object at a time."""
    out = np.empty((len(np.atleast_1d(th)), len(cx)))
    for k, circle in enumerate(zip(cx, cy, r)):
        out[:, k] = front_ranges(x, y, th, footprint, half_angle, math.inf, [circle])
    return out


class UltrasonicZone:
    """The zone in front of the robot that a path must keep static objects out of.

    `objects`: planning Obstacles; those that stay where they are count (static, or predicted standing), persons
    not, each
    where it is now and by its own radius (contact_radius less the footprint: the radius the supervisor gives it
    too).  `pose`: the robot's (x, y, theta) now, for the shrunk
    reach of an object already in the zone."""

    def __init__(self, objects, spec: ZoneSpec, pose=None):
        self.spec = spec
        self.arrival: tuple[complex, float] | None = None          # arrive_at()
        # (not persons, even standing ones: a young track has no velocity yet, and a person in the beam holds
        # the robot only until he walks on; paths round persons are the timed checks' and the supervisor's)
        static = [ob for ob in objects if ob.label != "person" and (
            ob.is_static or (float(np.ptp(ob.x)) <= STAYS_SPREAD and float(np.ptp(ob.y)) <= STAYS_SPREAD))]
        self.cx = np.array([float(ob.x[0]) for ob in static])
        self.cy = np.array([float(ob.y[0]) for ob in static])
        self.r = np.array([max(0.0, float(ob.contact_radius) - spec.footprint) for ob in static])
        self.reach = np.full(len(static), spec.reach)
        self.shrunk: list[int] = []
        if pose is not None and len(static):
            now = _ranges([pose[0]], [pose[1]], np.array([float(pose[2])]), spec.footprint, spec.half_angle,
                          self.cx, self.cy, self.r)[0]
            inside = now < spec.reach
            self.reach = np.where(inside, np.maximum(0.0, now - ZONE_ESCAPE_EPS), self.reach)
            self.shrunk = [static[i].id for i in np.flatnonzero(inside)]
        # for the tree's scalar checks: (centre, radius, reach)
        self.items = [(complex(a, b), float(c), float(d)) for a, b, c, d in zip(self.cx, self.cy, self.r, self.reach)]
        self._cos_half = math.cos(spec.half_angle)

    def __len__(self):
        return len(self.items)

    def arrive_at(self, goal, radius: float) -> None:
        """Poses within `radius` of `goal` are not checked: there the robot has arrived (planning.arrive_tolerance),
        and the app, or the supervisor before it, stopping it there is arriving.  Near an object the cone of
        headings that reach the goal itself can be empty where one that reaches this circle is not."""
        self.arrival = (complex(goal[0], goal[1]), float(radius))

    def blocked(self, x, y, th) -> np.ndarray:
        """Per pose: some object nearer than its reach in the beam (not within the arrival circle)."""
        th = np.atleast_1d(np.asarray(th, dtype=float))
        if not len(self.items) or not len(th):
            return np.zeros(len(th), dtype=bool)
        x, y = np.atleast_1d(np.asarray(x, dtype=float)), np.atleast_1d(np.asarray(y, dtype=float))
        rng = _ranges(x, y, th, self.spec.footprint, self.spec.half_angle, self.cx, self.cy, self.r)
        out = np.any(rng < self.reach[None, :], axis=1)
        if self.arrival is not None:
            out &= np.abs(x + 1j * y - self.arrival[0]) > self.arrival[1]
        return out

    def polyline_blocked(self, xy) -> bool:
        """A polyline driven forward along its segments (heading = each segment's direction), checked at least
        every ZONE_STEP: some pose blocked.  Zero-length segments (turns in place) have no heading of their own:
        checks with headings use blocked() on the resampled points."""
        xy = np.asarray(xy, dtype=float).reshape(-1, 2)
        if not len(self.items) or len(xy) < 2:
            return False
        xs, ys, ts = [], [], []
        for (x0, y0), (x1, y1) in zip(xy[:-1], xy[1:]):
            L = math.hypot(x1 - x0, y1 - y0)
            if L < 1e-9:
                continue
            f = np.linspace(0.0, 1.0, max(2, int(math.ceil(L / ZONE_STEP)) + 1))
            xs.append(x0 + f * (x1 - x0))
            ys.append(y0 + f * (y1 - y0))
            ts.append(np.full(len(f), math.atan2(y1 - y0, x1 - x0)))
        if not xs:
            return False
        return bool(np.any(self.blocked(np.concatenate(xs), np.concatenate(ys), np.concatenate(ts))))

    def turn_check(self, x: float, y: float, heading: float):
        """A function h -> the turn in place at (x, y) from `heading` to h, the shorter way round as the resampler
        turns, keeps every object out of the zone (checked every degree; the root of a tree, where the robot
        may turn a long way before its first edge)."""
        offs = np.radians(np.arange(-180, 181))
        bad = self.blocked(np.full(len(offs), x), np.full(len(offs), y), heading + offs)
        cum = np.concatenate([[0], np.cumsum(bad)])

        def free(h: float) -> bool:
            off = math.degrees(math.atan2(math.sin(h - heading), math.cos(h - heading)))
            lo, hi = (180, 180 + math.ceil(off)) if off >= 0.0 else (180 + math.floor(off), 180)
            return cum[hi + 1] == cum[lo]
        return free

    def near(self, z: complex, reach: float) -> list:
        """The objects an edge of length <= reach from or to z can bring into the zone (triangle inequality)."""
        lim = reach + self.spec.footprint
        return [it for it in self.items if abs(z - it[0]) - it[1] - it[2] <= lim]

    def edge_free(self, a: complex, b: complex, items, u_in: complex | None = None) -> bool:
        """Scalar check of one tree edge a→b against `items` (from near()): plain Python, as the tree's other
        per-edge checks (prrt_star), because an edge reaches one or two objects at most.  `u_in`: the unit
        direction the robot arrives at `a` with; the turn on the spot from it onto the edge is checked too
        (every TURN_STEP), as resample_cornered drives a corner."""
        d = b - a
        L = abs(d)
        if L < 1e-12 or not items:
            return True
        u = d / L
        poses = []                                      # (position, unit heading) to check
        if u_in is not None:
            turn = math.atan2((u * u_in.conjugate()).imag, (u * u_in.conjugate()).real)
            m = int(abs(turn) / TURN_STEP)
            poses += [(a, u_in * cmath.exp(1j * turn * j / (m + 1))) for j in range(m + 1)]
        n = max(1, int(math.ceil(L / ZONE_STEP)))
        poses += [(a + d * (k / n), u) for k in range(n + 1)]
        if self.arrival is not None:
            g, rg = self.arrival
            poses = [(p, h) for p, h in poses if abs(p - g) > rg]
        fp = self.spec.footprint
        half = self.spec.half_angle
        cos_half = self._cos_half
        for o, r, reach in items:
            for p, h in poses:
                w = (o - p - h * fp) * h.conjugate()    # the object seen from the sensor, heading along +x
                dist = abs(w)
                if dist - r >= reach:
                    continue
                if dist <= r:
                    return False
                # in the beam: |bearing| - asin(r / dist) <= half; cheap test first (bearing within half)
                if w.real >= cos_half * dist:
                    return False
                bearing = math.atan2(abs(w.imag), w.real)
                if bearing - math.asin(min(1.0, r / dist)) <= half:
                    return False
        return True
