"""One clock for every process: pipeline time, pacing and lag reporting.

Pipeline time t = rate * (wall - epoch), wall = time.time().  All processes of a run get the same
(rate, epoch) from the configuration file, so they agree on t without exchanging messages, on one host
or across hosts with synchronised clocks.  rate 1, epoch 0 is plain Unix time (the default, and what a
real Loomo needs).  rate k > 1 runs the simulated world k times faster: every sample time dt becomes a
wall period dt/k, so each pillar still runs once per dt of pipeline time.  Computation is not scaled:
a planner that takes 50 ms of wall time takes 50*k ms of pipeline time, so lag shows up (and is
reported by `Rate`) instead of being hidden; pick k so that the slowest pillar still fits its dt.

Driven clocks (clock.mode, used by `pillars replay`): the time comes from the bus instead of the wall.
The replayer publishes {"t", "seq", "tick"} (msgpack) on <namespace>/@clock and answers queries there with
the current time.  "follow": now() is the last published t; sleep() and Rate wait until t passes their
deadline.  "lockstep": additionally every Rate loop ticks only when its name is in "tick"; once every
loop it released is waiting again, the clock acknowledges the update on <namespace>/@clock/ack/<process>
({"seq", "t", "loops", "waiting"}), after the outputs of that tick (same session, same priority: Zenoh
keeps them in order).  So a replay can step a service through recorded time one tick at a time,
deterministic whatever the machine load.
"""
from __future__ import annotations

import logging
import threading
import time
import dataclasses
from dataclasses import dataclass

import msgpack


CLOCK_KEY = "@clock"                    # <namespace>/@clock: driven time (see the module docstring)
ACK_KEY = "@clock/ack"                  # <namespace>/@clock/ack/<process>: lockstep acknowledgements
STATS_KEY = "@stats"                    # <namespace>/@stats/<process>: the Rate loops' counters (common.runtime)
REACT_GAP = 0.01                        # [s] a loop that reacts to its inputs (Rate.sleep's wake) starts at least this
#                                         long after its last iteration ended, so its messages come at most this often:
#                                         the router's rate limit of its key (pillars.system.access) allows that
FIRST_TIME_TIMEOUT = 60.0               # wall seconds a driven clock waits for its first time
QUERY_AGAIN = 1.0                       # wall seconds between two queries for it meanwhile


def in_order(callback):
    """A Zenoh callback run on the receiving thread, so samples of all keys reach it in arrival order
    (zenoh-python's default runs each subscriber's callbacks on a thread of its own)."""
    import zenoh
    return zenoh.handlers.Callback(callback, indirect=False)


class Clock:
    mode = "wall"

    def __init__(self, rate: float = 1.0, epoch: float = 0.0):
        if rate <= 0:
            raise ValueError("clock rate must be > 0")
        self.rate = float(rate)
        self.epoch = float(epoch)
        self._rates: list[Rate] = []         # every Rate loop paced by this clock, in creation order

    def add_loop(self, rate: "Rate") -> None:
        """Called by Rate: the process's loops, whose counters `loop_stats` reports."""
        self._rates.append(rate)

    def loop_stats(self) -> list["LoopStats"]:
        """The counters of every Rate loop of this clock (one process: one clock)."""
        return [r.stats() for r in list(self._rates)]

    @classmethod
    def from_config(cls, clock_cfg) -> "Clock":
        mode = getattr(clock_cfg, "mode", "wall")
        if mode != "wall":
            return DrivenClock(mode, clock_cfg.rate)
        return cls(clock_cfg.rate, clock_cfg.epoch)

    def attach(self, session, namespace: str, source: str) -> None:
        """Called by common.bus.Bus with its Zenoh session; a wall clock needs nothing from the bus."""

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


@dataclass(frozen=True)
class LoopStats:
    """The counters of one Rate loop at one moment (what `Rate.stats()` returns, what @stats carries)."""
    name: str                  # the loop's name (the process table, pillars.system.processes, names each output's)
    dt: float                  # period [pipeline s]
    ticks: int                 # ticks so far
    overruns: int              # ticks that started more than dt/2 late
    worst_lag: float           # worst lag over the whole run [pipeline s]
    window_worst_lag: float    # worst lag since the last report line (report_every)
    lag: float                 # lag of the current tick
    reactions: int = 0         # extra iterations on a new input between ticks (Rate.sleep's `wake`)

    def as_dict(self) -> dict:
        return dataclasses.asdict(self)

    @classmethod
    def from_dict(cls, d: dict) -> "LoopStats":
        return cls(str(d["name"]), float(d["dt"]), int(d["ticks"]), int(d["overruns"]), float(d["worst_lag"]),
                   float(d.get("window_worst_lag", 0.0)), float(d.get("lag", 0.0)), int(d.get("reactions", 0)))


class Rate:
    """Paces a loop at period dt (pipeline seconds) and measures how late each tick is.

    Missed ticks are skipped, not bunched: after an overrun the next tick is the next grid point in
    the future.  With a `wake` event (set by a subscription when a new input arrives) the loop also runs as
    soon as the input is there, between ticks ("reacting", issue 15: a loop that waits for its tick adds up
    to dt of latency per stage); such an iteration (`reacted` True) leaves the grid where it is and counts
    in `reactions`, not in `ticks`.  A driven "lockstep" clock ignores `wake` (a replay steps loops tick by
    tick, deterministic).  `lag` is how late the current tick started; `overruns` counts ticks that started more
    than half a period late.  Every `report_every` s it logs the worst lag of that window; `stats()` gives
    the counters as data, and the loop registers with its clock so the process can publish them all
    (common.runtime.service_main, on <namespace>/@stats/<process>).
    """

    def __init__(self, dt: float, clock: Clock, name: str, log: logging.Logger | None = None,
                 report_every: float = 10.0):
        if dt <= 0:
            raise ValueError("sample time must be > 0")
        self.dt, self.clock, self.name = dt, clock, name
        self.log = log or logging.getLogger(name)
        if clock.mode == "lockstep":
            clock.register_loop(name)
        self._next = clock.now()
        self.ticks = 0
        self.overruns = 0
        self.lag = 0.0
        self.reactions = 0
        self.reacted = False             # this iteration is a reaction to `wake`, not a tick
        self._last_end = -float("inf")      # when the last iteration ended (sleep was called): REACT_GAP from it
        self.worst_lag = 0.0             # over the whole run
        self.window_worst_lag = 0.0      # since the last report line
        self._report_every = report_every
        self._last_report = self._next
        clock.add_loop(self)

    WAKE_SLICE = 0.05           # [wall s] waiting on `wake`, the deadline and `stop` are looked at this often

    def _wait(self, due: float, stop: threading.Event | None, wake: threading.Event) -> bool | None:
        """True: `wake` was set before `due` (pipeline time); False: `due` came; None: `stop` was set."""
        while True:
            if wake.is_set():
                return True
            now = self.clock.now()
            if now >= due:
                return False
            if stop is not None and stop.is_set():
                return None
            if wake.wait(min(self.WAKE_SLICE, (due - now) / self.clock.rate)):
                return True

    def _keep_gap(self, stop: threading.Event | None) -> bool:
        """Wait until REACT_GAP after the last iteration ended (the key's rate limit); False if `stop` was set."""
        gap = self._last_end + REACT_GAP - self.clock.now()
        return gap <= 0.0 or self.clock.sleep(gap, stop)

    def stats(self) -> LoopStats:
        return LoopStats(self.name, self.dt, self.ticks, self.overruns, self.worst_lag, self.window_worst_lag,
                         self.lag, self.reactions)

    def sleep(self, stop: threading.Event | None = None, wake: threading.Event | None = None) -> bool:
        """Wait for the next tick, or (with `wake`) until `wake` is set, whichever comes first; `wake` is
        cleared when it ends the wait.  Returns False if `stop` was set."""
        self.reacted = False
        if self.ticks or self.reactions:
            self._last_end = self.clock.now()   # the last iteration's work (and its publishing) ended here
        if self.clock.mode == "lockstep":
            if not self.clock.wait_tick(self.name, stop):
                return False
            self.ticks += 1
            self.lag = 0.0
            return True
        due = self._next + self.dt
        now = self.clock.now()
        if self.clock.mode == "follow" and now < due - 2 * self.dt:
            self._next = now                    # the replay jumped back in time (--loop): restart the grid
            due = now + self.dt
        if now < due:
            if wake is None:
                if not self.clock.sleep(due - now, stop):
                    return False
            else:
                woke = self._wait(due, stop, wake)
                if woke is None:
                    return False
                if woke:
                    if not self._keep_gap(stop):
                        return False
                    wake.clear()
                    self.reacted = True
                    self.reactions += 1
                    self.lag = 0.0
                    return True
            now = self.clock.now()
        elif stop is not None and stop.is_set():
            return False
        if wake is not None:
            wake.clear()                        # what woke it meanwhile, this tick takes in
            if not self._keep_gap(stop):        # (a reaction just before the tick: REACT_GAP between them)
                return False
            now = self.clock.now()
        self._next = due
        self.lag = max(0.0, now - self._next)
        if self.lag > 0.5 * self.dt:
            self.overruns += 1
            missed = int(self.lag // self.dt)
            self._next += missed * self.dt
        self.worst_lag = max(self.worst_lag, self.lag)
        self.window_worst_lag = max(self.window_worst_lag, self.lag)
        self.ticks += 1
        if now - self._last_report >= self._report_every:
            if self.overruns:
                self.log.warning("%s: %d of %d ticks overran dt=%.3fs (worst lag %.3fs)",
                                 self.name, self.overruns, self.ticks, self.dt, self.window_worst_lag)
            self._last_report = now
            self.window_worst_lag = 0.0
        return True


class DrivenClock(Clock):
    """Pipeline time published by a replay on <namespace>/@clock ("follow" and "lockstep" modes)."""

    def __init__(self, mode: str = "follow", rate: float = 1.0):
        if mode not in ("follow", "lockstep"):
            raise ValueError(f"unknown driven clock mode {mode!r}")
        super().__init__(rate, 0.0)
        self.mode = mode
        self._cond = threading.Condition()
        self._t: float | None = None
        self._loops: set[str] = set()       # Rate loops of this process (lockstep)
        self._waiting: set[str] = set()     # loops blocked in wait_tick
        self._ticks: set[str] = set()       # ticks given and not yet taken
        self._await: set[str] = set()       # loops released by update `_seq` that are not back yet
        self._seq = -1
        self._session = None
        self._namespace = ""
        self._ack_key = ""
        self._log = logging.getLogger("pillars.clock")

    # ---- bus side -------------------------------------------------------------------------------------
    def attach(self, session, namespace: str, source: str) -> None:
        self._session, self._namespace = session, namespace
        key = f"{namespace}/{CLOCK_KEY}"
        self._ack_key = f"{namespace}/{ACK_KEY}/{source}"
        self._sub = session.declare_subscriber(key, in_order(lambda sample: self.on_update(sample.payload.to_bytes())))
        self._query_time()

    def _query_time(self, timeout: float = 5.0) -> None:
        """Ask the replay for its current time (it answers without a tick); no replay yet: the first update
        will bring the time."""
        if self._session is None:
            return
        try:
            for reply in self._session.get(f"{self._namespace}/{CLOCK_KEY}", timeout=timeout):
                if reply.ok is not None:
                    self.set_time(msgpack.unpackb(reply.ok.payload.to_bytes())["t"])
        except Exception as e:
            self._log.debug("clock query failed: %s", e)

    def set_time(self, t: float) -> None:
        with self._cond:
            self._t = float(t)
            self._cond.notify_all()

    def on_update(self, payload: bytes) -> None:
        try:
            u = msgpack.unpackb(payload)
            t, seq, tick = float(u["t"]), int(u.get("seq", -1)), list(u.get("tick", ()))
        except Exception as e:
            self._log.error("malformed clock update dropped: %s", e)
            return
        with self._cond:
            self._t = t
            if self.mode == "lockstep" and seq >= 0:
                self._seq = seq
                self._ticks.update(tick)
                self._await = set(tick)
            self._cond.notify_all()
            done = self.mode == "lockstep" and seq >= 0 and not self._await
        if done:
            self._ack()

    def _ack(self) -> None:
        if self._session is None:
            return
        with self._cond:
            body = {"seq": self._seq, "t": self._t, "loops": sorted(self._loops), "waiting": sorted(self._waiting)}
        try:
            self._session.put(self._ack_key, msgpack.packb(body))
        except Exception as e:
            self._log.error("clock acknowledgement failed: %s", e)

    # ---- process side ---------------------------------------------------------------------------------
    def now(self) -> float:
        deadline = time.monotonic() + FIRST_TIME_TIMEOUT
        while True:
            with self._cond:
                if self._cond.wait_for(lambda: self._t is not None, timeout=QUERY_AGAIN):
                    return self._t
            if time.monotonic() >= deadline:
                raise RuntimeError(f"clock mode {self.mode!r}: no time received on @clock "
                                   f"within {FIRST_TIME_TIMEOUT:.0f} s (is `pillars replay` running?)")
            # ask again: a query sent before the router knew the replay's queryable got no answer, and the
            # replay publishes only when it advances time (a test's driver, a paused replay: never)
            self._query_time(timeout=QUERY_AGAIN)

    def sleep(self, dt: float, stop: threading.Event | None = None) -> bool:
        """Wait until the driven time has advanced by dt (or `stop`)."""
        deadline = self.now() + dt
        with self._cond:
            while self._t < deadline:
                if stop is not None and stop.is_set():
                    return False
                self._cond.wait(0.05)
        return not (stop is not None and stop.is_set())

    def register_loop(self, name: str) -> None:
        with self._cond:
            if name in self._loops:
                raise ValueError(f"two Rate loops named {name!r} in one lockstep process")
            self._loops.add(name)

    def wait_tick(self, name: str, stop: threading.Event | None = None) -> bool:
        """Lockstep: block until the replay ticks loop `name`; acknowledge when all released loops are back."""
        with self._cond:
            self._waiting.add(name)
            back = name in self._await
            self._await.discard(name)
            done = back and not self._await
            hello = not back and name not in self._ticks
        if done or hello:      # `hello`: a loop waiting for the first time tells the replay it is ready
            self._ack()
        with self._cond:
            while name not in self._ticks:
                if stop is not None and stop.is_set():
                    self._waiting.discard(name)
                    return False
                self._cond.wait(0.05)
            self._ticks.discard(name)
            self._waiting.discard(name)
        return True
