"""Pipeline clock: processes sharing (rate, epoch) agree on time; pacing reports lag instead of hiding it."""
import time

from common.clock import Clock, Rate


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
