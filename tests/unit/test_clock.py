"""Pipeline clock: processes sharing (rate, epoch) agree on time; pacing reports lag instead of hiding it."""
import time

import msgpack
import pytest

from common.clock import Clock, LoopStats, Rate


def test_rate_scales_time():
    c = Clock(rate=4.0, epoch=time.time())
    t0 = c.now()
    time.sleep(0.1)
    assert 0.35 < c.now() - t0 < 0.6


def test_two_clocks_agree():
    e = time.time() - 10
    a, b = Clock(2.0, e), Clock(2.0, e)
    assert abs(a.now() - b.now()) < 1e-3
    assert abs(a.now() - 20.0) < 0.1


class ManualClock(Clock):
    """Pipeline time that moves only when slept or `work`ed: the counters below are exact, whatever the load
    on the machine (wall-clock versions of these tests flaked on a busy 2-core CI)."""

    def __init__(self):
        super().__init__()
        self.t = 100.0

    def now(self) -> float:
        return self.t

    def sleep(self, dt, stop=None) -> bool:
        self.t += max(0.0, dt)
        return True

    def work(self, dt: float) -> None:
        self.t += dt


def test_rate_paces_on_the_wall_clock():
    c = Clock(rate=1.0)
    r = Rate(0.02, c, "t")
    t0 = time.monotonic()
    for _ in range(10):
        r.sleep()
    assert 0.17 < time.monotonic() - t0 < 2.0     # it waits (upper bound: a loaded machine runs late, not early)


def test_rate_counts_overruns_and_does_not_burst():
    c = ManualClock()
    r = Rate(0.02, c, "t")
    for _ in range(10):
        r.sleep()
    assert r.overruns == 0 and abs(c.t - (100.0 + 10 * 0.02)) < 1e-9
    c.work(0.1)              # a step that takes 5 periods
    r.sleep()
    assert r.overruns == 1 and r.lag > 0.05
    r.sleep()                # back on the grid (the missed ticks are skipped, not made up)...
    t1 = c.t
    r.sleep()
    r.sleep()                # ...so no burst of catch-up ticks: each next tick waits a period again
    assert abs(c.t - t1 - 2 * 0.02) < 1e-9 and r.overruns == 1


def test_rate_stats_are_data_and_register_with_the_clock():
    c = ManualClock()
    a = Rate(0.02, c, "a", report_every=0.05)
    Rate(0.5, c, "b")
    for _ in range(3):
        a.sleep()
    c.work(0.1)
    a.sleep()                                # one overrun
    for _ in range(4):                       # past the report window: the window's worst lag restarts
        a.sleep()
    s = a.stats()
    assert isinstance(s, LoopStats) and (s.name, s.dt, s.ticks, s.overruns) == ("a", 0.02, 8, 1)
    assert s.worst_lag > 0.05 and s.window_worst_lag < s.worst_lag
    assert [x.name for x in c.loop_stats()] == ["a", "b"] and c.loop_stats()[1].ticks == 0
    assert LoopStats.from_dict(s.as_dict()) == s
    from common.runtime import stats_payload
    body = msgpack.unpackb(stats_payload("p", c, final=True))
    assert body["process"] == "p" and body["final"] and [lp["name"] for lp in body["loops"]] == ["a", "b"]


def test_rate_reacts_to_wake_between_ticks_without_moving_its_grid():
    """Issue 15: a loop woken by a new input runs at once (the input waits no tick), and its ticks stay where
    they were; a wake that came before a tick is that tick's, not one more iteration."""
    import threading
    c = Clock(rate=1.0)
    r = Rate(0.3, c, "t")
    wake = threading.Event()
    t0 = c.now()
    threading.Timer(0.05, wake.set).start()
    assert r.sleep(None, wake) and r.reacted and r.reactions == 1 and r.ticks == 0
    assert c.now() - t0 < 0.25 and not wake.is_set()          # woken well before the 0.3-s tick
    assert r.sleep(None, wake) and not r.reacted and r.ticks == 1
    assert 0.29 < c.now() - t0 < 0.6                          # the tick where it was due, not 0.3 s after the wake
    wake.set()                                                # (set while the tick's work ran: reacted on)
    assert r.sleep(None, wake) and r.reacted
    stop = threading.Event()
    stop.set()
    assert not r.sleep(stop, threading.Event())
    assert r.stats().reactions == 2
    assert LoopStats.from_dict(r.stats().as_dict()).reactions == 2
    assert LoopStats.from_dict({k: v for k, v in r.stats().as_dict().items() if k != "reactions"}).reactions == 0


def test_a_reacting_loop_runs_at_most_every_react_gap():
    """The router's rate limit of a reacting key (pillars.system.access) holds REACT_GAP between two messages:
    a wake right after an iteration's work waits out the gap, and so does a tick right after a reaction."""
    import threading
    from common.clock import REACT_GAP as G
    c = ManualClock()
    r = Rate(3 * G, c, "t")                               # ticks due at 100 + 3 G, 6 G, ...
    wake = threading.Event()
    wake.set()
    assert r.sleep(None, wake) and r.reacted and c.t == 100.0          # the first: at once
    c.work(0.5 * G)                                       # its work
    wake.set()
    assert r.sleep(None, wake) and r.reacted and c.t == pytest.approx(100.0 + 1.5 * G)    # the gap after it
    c.work(1.6 * G)                                       # past the tick's time
    assert r.sleep(None, wake) and not r.reacted and c.t == pytest.approx(100.0 + 4.1 * G)
    c.work(0.1 * G)
    assert r.sleep(None) and not r.reacted and c.t == pytest.approx(100.0 + 6 * G)         # on its grid again
