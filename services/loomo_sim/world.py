"""The simulated Loomo's world: unicycle physics, wheel odometry, walking persons, ground-truth collisions.

Frames: the truth is kept in the robot's *start frame* (the scenario's frame: start pose (0, 0, 0), x forward,
y left).  Odometry lives in the odom frame, where the start pose is scenario.robot.start_odom (not zero), so
the estimation's Eq. 3-5 calibration is exercised.  Everything advances in fixed physics steps of pipeline
time (PHYSICS_DT = 0.01 s, i.e. 100 Hz); nothing here reads a clock.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from common.geometry import compose, front_range, wrap

PHYSICS_DT = 0.01


def integrate_unicycle(pose: tuple[float, float, float], v: float, w: float, dt: float) -> tuple[float, float, float]:
    """Exact motion for constant (v, w) over dt: an arc of radius v/w (a straight line when w ~ 0)."""
    x, y, th = pose
    dth = w * dt
    if abs(dth) < 1e-9:
        return x + v * dt * math.cos(th), y + v * dt * math.sin(th), th
    r = v / w
    return (x + r * (math.sin(th + dth) - math.sin(th)),
            y - r * (math.cos(th + dth) - math.cos(th)),
            wrap(th + dth))


def clip_to_wheel_limits(v: float, w: float, wheelbase: float, v_wheel_max: float) -> tuple[float, float]:
    """Clip (v, w) so that neither wheel exceeds v_wheel_max.  Both are scaled by the same factor, so the
    robot still drives the commanded arc (curvature w/v), only slower."""
    vl, vr = v - 0.5 * w * wheelbase, v + 0.5 * w * wheelbase
    s = max(abs(vl), abs(vr)) / v_wheel_max
    if s > 1.0:
        return v / s, w / s
    return v, w


class FirstOrderLag:
    """y' = (u - y) / tau, discretised exactly for a command held over each step.
    `step` returns the new output and the mean output over the step (for exact displacement)."""

    def __init__(self, tau: float, y0: float = 0.0):
        self.tau = max(0.0, float(tau))
        self.y = float(y0)

    def step(self, u: float, dt: float) -> tuple[float, float]:
        if self.tau <= 0.0:
            self.y = float(u)
            return self.y, self.y
        a = math.exp(-dt / self.tau)
        y0 = self.y
        self.y = u + (y0 - u) * a
        mean = u + (y0 - u) * self.tau / dt * (1.0 - a)
        return self.y, mean


class DiffDriveRobot:
    """The Loomo base: differential drive with the physical wheel-speed limit and first-order actuation lag.
    State `pose` is the truth in the start frame; `v`, `w` are the actual (lagged) velocities."""

    def __init__(self, wheelbase: float, v_max_physical: float, actuation_lag: float,
                 pose: tuple[float, float, float] = (0.0, 0.0, 0.0)):
        self.wheelbase, self.v_wheel_max = wheelbase, v_max_physical
        self.pose = tuple(float(p) for p in pose)
        self._v = FirstOrderLag(actuation_lag)
        self._w = FirstOrderLag(actuation_lag)
        self.v_cmd = 0.0      # the clipped command the motors track
        self.w_cmd = 0.0

    @property
    def v(self) -> float:
        return self._v.y

    @property
    def w(self) -> float:
        return self._w.y

    def step(self, v_cmd: float, w_cmd: float, dt: float) -> tuple[float, float]:
        """Advance dt; returns the body-frame increments (distance along the arc, heading change)."""
        self.v_cmd, self.w_cmd = clip_to_wheel_limits(v_cmd, w_cmd, self.wheelbase, self.v_wheel_max)
        _, v_mean = self._v.step(self.v_cmd, dt)
        _, w_mean = self._w.step(self.w_cmd, dt)
        self.pose = integrate_unicycle(self.pose, v_mean, w_mean, dt)
        return v_mean * dt, w_mean * dt


class WheelOdometry:
    """Integrates the wheel increments in the odom frame, starting at `start_odom`.

    Noise model (scenario.noise), a random walk that does not depend on the 100 Hz step: after driving D
    metres the distance error has std odom_xy_std * sqrt(D [m]) and the heading error std
    odom_theta_std * sqrt(D [m]) [rad].  Zero std gives start_odom ⊕ truth exactly."""

    def __init__(self, start_odom: tuple[float, float, float], xy_std: float = 0.0, theta_std: float = 0.0,
                 rng: np.random.Generator | None = None):
        self.pose = tuple(float(p) for p in start_odom)
        self.xy_std, self.theta_std = xy_std, theta_std
        self.rng = rng or np.random.default_rng(0)
        self.v = 0.0
        self.w = 0.0

    def step(self, ds: float, dth: float, dt: float) -> None:
        if self.xy_std > 0 or self.theta_std > 0:
            root = math.sqrt(abs(ds))
            n1, n2 = self.rng.standard_normal(2)
            ds = ds + self.xy_std * root * n1
            dth = dth + self.theta_std * root * n2
        self.v, self.w = ds / dt, dth / dt
        self.pose = integrate_unicycle(self.pose, self.v, self.w, dt)


@dataclass
class PersonTrack:
    """A person walking along start -> goal at `speed` from `start_time` (s after the run starts)."""
    start: tuple[float, float]
    goal: tuple[float, float]
    speed: float
    radius: float
    height: float
    start_time: float = 0.0
    continue_past_goal: bool = True
    _dir: tuple[float, float] = field(init=False)
    _length: float = field(init=False)

    def __post_init__(self):
        dx, dy = self.goal[0] - self.start[0], self.goal[1] - self.start[1]
        self._length = math.hypot(dx, dy)
        self._dir = (dx / self._length, dy / self._length) if self._length > 1e-9 else (1.0, 0.0)

    def walked(self, t: float) -> float:
        """Distance walked at time t [m]."""
        d = self.speed * max(0.0, t - self.start_time)
        return d if self.continue_past_goal else min(d, self._length)

    def position(self, t: float) -> tuple[float, float]:
        d = self.walked(t)
        return self.start[0] + self._dir[0] * d, self.start[1] + self._dir[1] * d

    @property
    def heading(self) -> float:
        return math.atan2(self._dir[1], self._dir[0])

    def moving(self, t: float) -> bool:
        return t >= self.start_time and self.speed > 0 and (self.continue_past_goal or self.walked(t) < self._length)


class CollisionMonitor:
    """Ground-truth contacts between the robot footprint circle and each object / person circle.
    One contact episode (from first touch until separation) counts once."""

    def __init__(self, footprint_radius: float):
        self.footprint_radius = footprint_radius
        self.events: list[dict] = []          # {kind, index, t, t_end, min_distance}
        self._open: dict[tuple[str, int], dict] = {}

    def update(self, t: float, robot_xy: tuple[float, float],
               bodies: list[tuple[str, int, float, float, float]]) -> list[dict]:
        """bodies: (kind, index, x, y, radius).  Returns the episodes that started at this update."""
        started = []
        for kind, idx, x, y, r in bodies:
            gap = math.hypot(x - robot_xy[0], y - robot_xy[1]) - (self.footprint_radius + r)
            key = (kind, idx)
            ev = self._open.get(key)
            if gap < 0.0:
                if ev is None:
                    ev = {"kind": kind, "index": idx, "t": round(t, 4), "t_end": None,
                          "min_distance": round(gap, 4)}
                    self._open[key] = ev
                    self.events.append(ev)
                    started.append(ev)
                else:
                    ev["min_distance"] = round(min(ev["min_distance"], gap), 4)
            elif ev is not None:
                ev["t_end"] = round(t, 4)
                del self._open[key]
        return started

    @property
    def count(self) -> int:
        return len(self.events)


class GoalMonitor:
    """goal_reached: within `radius` of the goal with |v| < v_still for `hold` seconds in a row."""

    def __init__(self, goal: tuple[float, float], radius: float, v_still: float = 0.02, hold: float = 1.0):
        self.goal, self.radius, self.v_still, self.hold = goal, radius, v_still, hold
        self._since: float | None = None

    def update(self, t: float, xy: tuple[float, float], v: float) -> bool:
        near = math.hypot(xy[0] - self.goal[0], xy[1] - self.goal[1]) <= self.radius
        if near and abs(v) < self.v_still:
            if self._since is None:
                self._since = t
            return t - self._since >= self.hold - 1e-9
        self._since = None
        return False


class World:
    """Robot + odometry + static objects + persons + collision truth, advanced in fixed physics steps."""

    def __init__(self, scenario, cfg):
        noise = scenario.noise
        self.scenario = scenario
        self.robot = DiffDriveRobot(cfg.robot.wheelbase, cfg.robot.v_max_physical, noise.actuation_lag)
        self.odom = WheelOdometry(scenario.robot.start_odom, noise.odom_xy_std, noise.odom_theta_std,
                                  np.random.default_rng([scenario.seed, 0]))
        self.objects = list(scenario.objects)
        # not markers, but things a robot can hit all the same: in the collision truth (a circle of their radius)
        self.distractors = list(getattr(scenario, "distractors", []))
        self.persons = [PersonTrack(tuple(p.start), tuple(p.goal), p.speed, p.radius, p.height, p.start_time,
                                    p.continue_past_goal) for p in scenario.persons]
        self._with_robot = [p.start_with_robot for p in scenario.persons]
        # world time of the first command that drives (v != 0): turning in place first (the gateway's look-around
        # before the first drive) is part of coming up, and does not start the persons' clocks
        self.motion_t0: float | None = None
        self.collisions = CollisionMonitor(cfg.robot.footprint_radius)
        self.t = 0.0
        self.steps = 0
        self.path_length = 0.0

    def person_time(self, i: int, t: float | None = None) -> float:
        """Person i's own clock: world time, or time since the robot first drove (start_with_robot)."""
        t = self.t if t is None else t
        if not self._with_robot[i]:
            return t
        return 0.0 if self.motion_t0 is None else max(0.0, t - self.motion_t0)

    def persons_at(self, t: float | None = None) -> list[tuple[float, float]]:
        return [p.position(self.person_time(i, t)) for i, p in enumerate(self.persons)]

    def step(self, v_cmd: float, w_cmd: float, dt: float = PHYSICS_DT) -> None:
        x0, y0, _ = self.robot.pose
        if self.motion_t0 is None and abs(v_cmd) > 1e-3:
            self.motion_t0 = self.t
        ds, dth = self.robot.step(v_cmd, w_cmd, dt)
        self.odom.step(ds, dth, dt)
        self.steps += 1
        self.t = self.steps * dt
        x1, y1, _ = self.robot.pose
        self.path_length += math.hypot(x1 - x0, y1 - y0)
        self.collisions.update(self.t, (x1, y1), self.bodies())

    def bodies(self) -> list[tuple[str, int, float, float, float]]:
        """(kind, index, x, y, radius) of everything the robot can hit, now."""
        out = [("object", i, o.x, o.y, o.radius) for i, o in enumerate(self.objects)]
        out += [("person", i, *p.position(self.person_time(i)), p.radius) for i, p in enumerate(self.persons)]
        out += [("distractor", i, d.x, d.y, d.radius) for i, d in enumerate(self.distractors)]
        return out

    def ultrasonic(self, offset: float, half_angle: float, max_range: float) -> float:
        """The front ultrasonic range [m] (common.geometry.front_range over every body)."""
        return front_range(self.robot.pose, offset, half_angle, max_range,
                           [(bx, by, r) for _kind, _i, bx, by, r in self.bodies()])

    def odom_expected(self) -> tuple[float, float, float]:
        """Noise-free odometry pose: start_odom ⊕ truth (for checks)."""
        return compose(self.scenario.robot.start_odom, self.robot.pose)
