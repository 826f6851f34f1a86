"""A short ring buffer of (stamp, pose) to look up the robot pose at a detection's time."""
from __future__ import annotations

import bisect
import threading
from collections import deque

from common.geometry import wrap


class PoseHistory:
    """Thread-safe history of (stamp, (x, y, theta)), stamps non-decreasing; `at(t)` interpolates.

    `at(t)` returns None when t lies outside [oldest - tolerance, newest + tolerance]: a pose too far
    from any known one must not place a detection on the map.  Inside the tolerance but outside the
    buffer it holds the nearest pose (no extrapolation: the robot's motion over a few tens of ms is
    smaller than the depth noise)."""

    def __init__(self, horizon: float = 3.0, maxlen: int = 2000, tolerance: float = 0.25):
        self.horizon, self.tolerance = horizon, tolerance
        self._t: deque[float] = deque(maxlen=maxlen)
        self._p: deque[tuple[float, float, float]] = deque(maxlen=maxlen)
        self._lock = threading.Lock()

    def __len__(self) -> int:
        return len(self._t)

    def add(self, stamp: float, pose) -> None:
        with self._lock:
            if self._t and stamp < self._t[-1]:
                # Time went backwards (a restarted clock or publisher): the old entries are useless.
                self._t.clear()
                self._p.clear()
            elif self._t and stamp == self._t[-1]:
                # Same stamp again: the newer pose wins (interpolation needs strictly increasing times).
                self._t.pop()
                self._p.pop()
            self._t.append(float(stamp))
            self._p.append((float(pose[0]), float(pose[1]), float(pose[2])))
            while self._t and self._t[0] < stamp - self.horizon:
                self._t.popleft()
                self._p.popleft()

    def newest_stamp(self) -> float | None:
        with self._lock:
            return self._t[-1] if self._t else None

    def at(self, t: float, snap: float = 0.0) -> tuple[float, float, float] | None:
        """The pose at t; with `snap`, the pose of a stamp within snap of t if there is one (the nearest)."""
        with self._lock:
            if not self._t:
                return None
            ts = list(self._t)
            if snap > 0.0:
                i = bisect.bisect_left(ts, t)
                near = [k for k in (i - 1, i) if 0 <= k < len(ts) and abs(ts[k] - t) <= snap]
                if near:
                    return self._p[min(near, key=lambda k: abs(ts[k] - t))]
            if t <= ts[0]:
                return self._p[0] if ts[0] - t <= self.tolerance else None
            if t >= ts[-1]:
                return self._p[-1] if t - ts[-1] <= self.tolerance else None
            i = bisect.bisect_right(ts, t)
            t0, t1 = ts[i - 1], ts[i]
            p0, p1 = self._p[i - 1], self._p[i]
        a = 0.0 if t1 == t0 else (t - t0) / (t1 - t0)
        dth = wrap(p1[2] - p0[2])
        return (p0[0] + a * (p1[0] - p0[0]), p0[1] + a * (p1[1] - p0[1]), wrap(p0[2] + a * dth))
