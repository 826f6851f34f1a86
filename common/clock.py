"""One clock for every process: pipeline time, pacing and lag reporting.

Pipeline time t = rate * (wall - epoch), wall = time.time().  All processes of a run get the same
(rate, epoch) from the configuration file, so they agree on t without exchanging messages, on one host
or across hosts with synchronised clocks.  rate 1, epoch 0 is plain Unix time (the default, and what a
real Loomo needs).  rate k > 1 runs the simulated world k times faster: every sample time dt becomes a
wall period dt/k, so each pillar still runs once per dt of pipeline time.  Computation is not scaled:
a planner that takes 50 ms of wall time takes 50*k ms of pipeline time, so lag shows up (and is
reported by `Rate`) instead of being hidden; pick k so that the slowest pillar still fits its dt.
"""
from __future__ import annotations

import logging
import threading
import time


class Clock:
    def __init__(self, rate: float = 1.0, epoch: float = 0.0):
        if rate <= 0:
            raise ValueError("clock rate must be > 0")
        self.rate = float(rate)
        self.epoch = float(epoch)

    @classmethod
    def from_config(cls, clock_cfg) -> "Clock":
        return cls(clock_cfg.rate, clock_cfg.epoch)

    def now(self) -> float:
        """Pipeline time [s]."""
        return self.rate * (time.time() - self.epoch)

    def sleep(self, dt: float, stop: threading.Event | None = None) -> bool:
        """Sleep dt seconds of pipeline time. Returns False if `stop` was set meanwhile."""
        wall = max(0.0, dt / self.rate)
        if stop is None:
            time.sleep(wall)
            return True
        return not stop.wait(wall)


class Rate:
    """Paces a loop at period dt (pipeline seconds) and measures how late each tick is.

    Missed ticks are skipped, not bunched: after an overrun the next tick is the next grid point in
    the future.  `lag` is how late the current tick started; `overruns` counts ticks that started more
    than half a period late.  Every `report_every` s it logs the worst lag seen.
    """

    def __init__(self, dt: float, clock: Clock, name: str, log: logging.Logger | None = None,
                 report_every: float = 10.0):
        if dt <= 0:
            raise ValueError("sample time must be > 0")
        self.dt, self.clock, self.name = dt, clock, name
        self.log = log or logging.getLogger(name)
        self._next = clock.now()
        self.ticks = 0
        self.overruns = 0
        self.lag = 0.0
        self.worst_lag = 0.0
        self._report_every = report_every
        self._last_report = self._next

    def sleep(self, stop: threading.Event | None = None) -> bool:
        """Wait for the next tick. Returns False if `stop` was set."""
        self._next += self.dt
        now = self.clock.now()
        if now < self._next:
            if not self.clock.sleep(self._next - now, stop):
                return False
            now = self.clock.now()
        elif stop is not None and stop.is_set():
            return False
        self.lag = max(0.0, now - self._next)
        if self.lag > 0.5 * self.dt:
            self.overruns += 1
            missed = int(self.lag // self.dt)
            self._next += missed * self.dt
        self.worst_lag = max(self.worst_lag, self.lag)
        self.ticks += 1
        if now - self._last_report >= self._report_every:
            if self.overruns:
                self.log.warning("%s: %d of %d ticks overran dt=%.3fs (worst lag %.3fs)",
                                 self.name, self.overruns, self.ticks, self.dt, self.worst_lag)
            self._last_report = now
            self.worst_lag = 0.0
        return True
