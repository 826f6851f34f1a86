"""Planar frame transforms shared by the pillars (SE(2), angles in radians)."""
from __future__ import annotations

import math

import numpy as np


def wrap(a):
    """Wrap angle(s) to (-pi, pi], the range of every angle on the wire (docs/wire-format.md).  The one angle
    wrap of the project; atan2 alone gives -pi for an odd multiple of pi, which is mapped to pi."""
    if isinstance(a, np.ndarray):
        r = np.arctan2(np.sin(a), np.cos(a))
        return np.where(r <= -np.pi, np.pi, r)
    r = math.atan2(math.sin(a), math.cos(a))
    return math.pi if r <= -math.pi else r


def body_to_world(pose, px, py):
    """Point(s) in the body frame of `pose` = (x, y, theta) -> world frame."""
    x, y, th = pose[0], pose[1], pose[2]
    c, s = math.cos(th), math.sin(th)
    return x + c * px - s * py, y + s * px + c * py


def world_to_body(pose, wx, wy):
    """World point(s) -> body frame of `pose` = (x, y, theta)."""
    x, y, th = pose[0], pose[1], pose[2]
    c, s = math.cos(th), math.sin(th)
    dx, dy = wx - x, wy - y
    return c * dx + s * dy, -s * dx + c * dy


def compose(a, b):
    """Pose a ⊕ b: b expressed in a's frame -> world."""
    x, y = body_to_world(a, b[0], b[1])
    return (x, y, wrap(a[2] + b[2]))


def relative(a, b):
    """Pose of b in a's frame (a⁻¹ ⊕ b); Eq. 5 with a = X0."""
    x, y = world_to_body(a, b[0], b[1])
    return (x, y, wrap(b[2] - a[2]))


def front_range(pose, offset: float, half_angle: float, max_range: float, circles) -> float:
    """A forward range sensor's reading: from the sensor (on the heading, `offset` ahead of pose's position) to
    the nearest surface of a circle (x, y, r) reaching into its beam (within half_angle of the heading), at most
    max_range; 0 when the sensor is inside one.  The robot's front ultrasonic sensor, in the simulator and in the
    gateway's model of it."""
    return float(front_ranges(pose[0], pose[1], pose[2], offset, half_angle, max_range, circles)[0])


def front_ranges(x, y, th, offset: float, half_angle: float, max_range: float, circles) -> np.ndarray:
    """front_range at every pose of a trajectory (x, y, th: arrays, or scalars); a circle's centre may be arrays
    of the same length (a body moving along with the trajectory's times)."""
    x, y, th = (np.atleast_1d(np.asarray(a, dtype=float)) for a in (x, y, th))
    sx, sy = x + offset * np.cos(th), y + offset * np.sin(th)
    best = np.full(np.broadcast(sx, sy).shape, float(max_range))
    inside = np.zeros(best.shape, dtype=bool)
    for cx, cy, r in circles:
        dx, dy = cx - sx, cy - sy
        d = np.hypot(dx, dy)
        inside |= d <= r
        in_beam = (np.abs(wrap(np.arctan2(dy, dx) - th)) - np.arcsin(np.minimum(1.0, r / np.maximum(d, 1e-12)))
                   <= half_angle)
        best = np.where(in_beam & (d > r), np.minimum(best, d - r), best)
    return np.where(inside, 0.0, best)
