"""pillars topics / echo / hz against a live bus."""
import json
import subprocess
import sys
import threading
from pathlib import Path

import pytest

from common.bus import Bus, open_client
from common.clock import Clock
from pillars.tools.topics import alive, hz_lines, topics_table

pytestmark = pytest.mark.integration
ROOT = Path(__file__).resolve().parents[2]


@pytest.fixture()
def live_bus(router_endpoint):
    ep = router_endpoint
    bus = Bus(open_client(ep, None), "loomo", "estimation", Clock())
    pub = bus.publisher("x_v")
    stop = threading.Event()

    def run():
        i = 0
        while not stop.wait(0.05):                 # 20 Hz
            pub.publish(x=0.01 * i, y=0.0, theta=0.0, v=0.2, w=0.0)
            i += 1

    th = threading.Thread(target=run, daemon=True)
    th.start()
    yield ep
    stop.set()
    th.join(1)
    bus.close()


def test_topics_lists_rate_and_publisher(live_bus):
    s = open_client(live_bus, None)
    try:
        rows = {r["key"]: r for r in topics_table(s, "loomo", 1.5)}
        procs = alive(s, "loomo")
    finally:
        s.close()
    assert 15.0 < rows["loomo/x_v"]["hz"] < 25.0
    assert rows["loomo/x_v"]["publishers"] == ["estimation"] and rows["loomo/x_v"]["publisher_alive"]
    assert rows["loomo/path"]["n"] == 0 and rows["loomo/path"]["publishers"] == []
    assert "estimation" in procs


def test_echo_prints_decoded_json_lines(live_bus):
    out = subprocess.run([sys.executable, "-m", "pillars.cli", "echo", "x_v", "--connect", live_bus, "-n", "3",
                          "--duration", "10"], cwd=ROOT, capture_output=True, text=True, timeout=30)
    lines = [json.loads(x) for x in out.stdout.splitlines()]
    assert len(lines) == 3, out.stdout + out.stderr
    assert all(x["header"]["source"] == "estimation" and x["v"] == 0.2 for x in lines)
    assert lines[1]["header"]["seq"] == lines[0]["header"]["seq"] + 1


def test_hz_reports_the_rate(live_bus):
    out = subprocess.run([sys.executable, "-m", "pillars.cli", "hz", "loomo/x_v", "--connect", live_bus,
                          "--duration", "2.2"], cwd=ROOT, capture_output=True, text=True, timeout=30)
    last = out.stdout.strip().splitlines()[-1]
    hz = float(last.split("rate ", 1)[1].split(" Hz")[0])
    assert 15.0 < hz < 25.0, out.stdout
    assert hz_lines([0.0, 0.1, 0.2]).startswith("rate 10.00 Hz")
