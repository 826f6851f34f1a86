"""The ground the depth camera has seen, for the safety supervisor's step 2c (issue 11).

Step 2 caps the speed towards ground that is not in the camera's cone now and seen_time ago; it judges the
point where the robot would stop, not what the camera could see there.  In suite cluster_pair (seed 1003) the
back one of two touching objects was hidden behind the front one on the way in, and outside the ±27° cone
(camera_fov_half) while the robot drove round the front one: it was never mapped, and the robot drove into it
at 0.25 m/s, every stop point "in view".

KnownGround keeps, per 0.1-m cell of the floor around the start, when the camera first saw it: inside the cone,
within see_range, and not in the shadow of a body it sees (a circle hides what lies behind it along the rays from
the camera).  The robot's own footprint counts as seen (it stands there).  A cell is known once it was seen
seen_time ago (perception, mapping and planning need that long to put an object there on the map).  Written
here, not taken from a library: a visibility grid of one cone and a few circles is twenty lines of numpy.
"""
from __future__ import annotations

import math

import numpy as np

CELL = 0.1                # [m] cell size
HALF = 15.0               # [m] the grid's half width around the first pose; outside it nothing is known


class KnownGround:
    def __init__(self, fov_half: float, see_range: float, footprint: float, seen_time: float,
                 cell: float = CELL, half: float = HALF):
        self.fov_half, self.see_range, self.footprint, self.seen_time = fov_half, see_range, footprint, seen_time
        self.cell, self.half = cell, half
        self.n = int(round(2 * half / cell))
        self.seen_at = np.full((self.n, self.n), np.inf)      # pipeline time a cell was first seen
        self.origin: tuple[float, float] | None = None        # world position of cell (0, 0)'s corner

    def _index(self, x, y):
        ix = np.floor((np.asarray(x, dtype=float) - self.origin[0]) / self.cell).astype(int)
        iy = np.floor((np.asarray(y, dtype=float) - self.origin[1]) / self.cell).astype(int)
        return ix, iy

    def _box(self, x: float, y: float, r: float):
        """Index ranges and cell centres of the cells within a square of half width r around (x, y)."""
        i0, j0 = self._index(x - r, y - r)
        i1, j1 = self._index(x + r, y + r)
        i0, j0 = max(0, int(i0)), max(0, int(j0))
        i1, j1 = min(self.n - 1, int(i1)), min(self.n - 1, int(j1))
        if i0 > i1 or j0 > j1:
            return None
        cx = self.origin[0] + (np.arange(i0, i1 + 1) + 0.5) * self.cell
        cy = self.origin[1] + (np.arange(j0, j1 + 1) + 0.5) * self.cell
        return (slice(i0, i1 + 1), slice(j0, j1 + 1)), *np.meshgrid(cx, cy, indexing="ij")

    def observe(self, pose, bodies: list[tuple[float, float, float]], now: float) -> None:
        """The camera at `pose` (x, y, heading) sees its cone at `now`, up to the bodies (x, y, radius) in it."""
        if self.origin is None:
            self.origin = (pose[0] - self.half, pose[1] - self.half)
        box = self._box(pose[0], pose[1], self.see_range)
        if box is None:
            return
        sl, gx, gy = box
        dx, dy = gx - pose[0], gy - pose[1]
        dist = np.hypot(dx, dy)
        bearing = np.arctan2(dy, dx)
        rel = (bearing - pose[2] + math.pi) % (2 * math.pi) - math.pi
        visible = (np.abs(rel) <= self.fov_half) & (dist <= self.see_range)
        for bx, by, br in bodies:
            d = math.hypot(bx - pose[0], by - pose[1])
            if d <= br:
                continue                     # (the robot inside a body's circle: its estimate, not a wall)
            half_angle = math.asin(min(1.0, br / d))
            off = np.abs((bearing - math.atan2(by - pose[1], bx - pose[0]) + math.pi) % (2 * math.pi) - math.pi)
            visible &= ~((off <= half_angle) & (dist > d - br))
        visible |= dist <= self.footprint        # where it stands
        cells = self.seen_at[sl]
        cells[visible] = np.minimum(cells[visible], now)

    def unknown(self, x, y, now: float) -> np.ndarray:
        """Per point: not seen at least seen_time before `now` (outside the grid: unknown)."""
        x, y = np.asarray(x, dtype=float), np.asarray(y, dtype=float)
        if self.origin is None:
            return np.ones(x.shape, dtype=bool)
        ix, iy = self._index(x, y)
        inside = (ix >= 0) & (iy >= 0) & (ix < self.n) & (iy < self.n)
        out = np.ones(x.shape, dtype=bool)
        out[inside] = ~(now - self.seen_at[ix[inside], iy[inside]] >= self.seen_time)
        return out
