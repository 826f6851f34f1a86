"""Driven clocks (clock.mode follow / lockstep): time and ticks come from a replay on <namespace>/@clock."""
import threading
import time

import pytest

from common.bus import Bus, open_client
from common.clock import Clock, DrivenClock, Rate
from common.config import ClockConfig
from pillars.tools.replay.driver import ClockDriver


@pytest.fixture()
def bus_pair(router_endpoint):
    driver_session = open_client(router_endpoint, None)
    yield router_endpoint, driver_session
    driver_session.close()


def test_wall_mode_is_the_default_clock():
    c = Clock.from_config(ClockConfig())
    assert type(c) is Clock and c.mode == "wall"
    assert isinstance(Clock.from_config(ClockConfig(mode="follow")), DrivenClock)


def test_follow_clock_takes_its_time_from_the_replay(bus_pair):
    ep, ds = bus_pair
    driver = ClockDriver(ds, "t", 100.0)
    clock = DrivenClock("follow")
    bus = Bus(open_client(ep, None), "t", "svc", clock)
    try:
        assert clock.now() == pytest.approx(100.0)          # answered by the driver's queryable
        woke = []
        th = threading.Thread(target=lambda: woke.append(clock.sleep(0.5)))
        th.start()
        time.sleep(0.3)
        assert not woke                                       # wall time passes, driven time does not
        driver.publish_time(100.6)
        th.join(10.0)
        assert woke == [True] and clock.now() == pytest.approx(100.6)
    finally:
        bus.close()
        driver.close()


def test_follow_clock_asks_again_for_a_replay_that_came_up_after_it(bus_pair):
    ep, ds = bus_pair
    clock = DrivenClock("follow")
    bus = Bus(open_client(ep, None), "t", "svc", clock)         # its query at attach finds no replay
    driver = ClockDriver(ds, "t", 42.0)                           # which publishes nothing until it advances
    try:
        t0 = time.monotonic()
        assert clock.now() == pytest.approx(42.0)
        assert time.monotonic() - t0 < 30.0
    finally:
        bus.close()
        driver.close()


def test_lockstep_loop_ticks_only_when_told_and_acknowledges(bus_pair):
    ep, ds = bus_pair
    driver = ClockDriver(ds, "t", 5.0)
    clock = DrivenClock("lockstep")
    bus = Bus(open_client(ep, None), "t", "svc", clock)
    stop = threading.Event()
    seen = []

    def loop():
        rate = Rate(0.1, clock, "work")
        while rate.sleep(stop):
            seen.append(clock.now())
            time.sleep(0.05)                                  # work: the ack must wait for it

    th = threading.Thread(target=loop)
    th.start()
    try:
        assert driver.wait_ready("svc", {"work"}, 5.0)
        time.sleep(0.2)
        assert seen == []                                     # no tick, no run
        assert driver.step(5.3, ["work"], "svc", timeout=5.0)
        assert seen == [pytest.approx(5.3)]
        assert driver.step(7.0, ["work"], "svc", timeout=5.0)
        assert driver.step(7.05, [], "svc", timeout=5.0)     # time only: acknowledged at once
        assert seen == [pytest.approx(5.3), pytest.approx(7.0)]
    finally:
        stop.set()
        th.join(2.0)
        bus.close()
        driver.close()
