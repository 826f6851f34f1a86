"""Pipeline clock: processes sharing (rate, epoch) agree on time; pacing reports lag instead of hiding it."""
import time

import msgpack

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


def test_rate_paces_and_counts_overruns():
    c = Clock(rate=1.0)
    r = Rate(0.02, c, "t")
    t0 = time.monotonic()
    for _ in range(10):
        r.sleep()
    assert 0.17 < time.monotonic() - t0 < 0.5
    assert r.overruns == 0
    time.sleep(0.1)          # a step that takes 5 periods
    r.sleep()
    assert r.overruns == 1 and r.lag > 0.05
    t1 = time.monotonic()
    r.sleep()                # no burst of catch-up ticks: the next tick waits again
    assert time.monotonic() - t1 > 0.005


def test_rate_stats_are_data_and_register_with_the_clock():
    c = Clock(rate=1.0)
    a = Rate(0.02, c, "a", report_every=0.05)
    Rate(0.5, c, "b")
    for _ in range(3):
        a.sleep()
    time.sleep(0.1)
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
