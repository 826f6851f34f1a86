"""common.runtime: one resolution of configuration, endpoint and robot host; the warning throttle."""
import logging

from common.config import PillarsConfig
from common.runtime import WarnThrottle, resolve_endpoint, resolve_robot_host


def test_flag_beats_environment_beats_file(monkeypatch):
    cfg = PillarsConfig()
    monkeypatch.delenv("PILLARS_ROUTER", raising=False)
    monkeypatch.delenv("PILLARS_ROBOT_HOST", raising=False)
    assert resolve_endpoint(None, cfg) == cfg.transport.connect
    assert resolve_robot_host(None, cfg) == cfg.robot.host
    monkeypatch.setenv("PILLARS_ROUTER", "tcp/10.0.0.2:7447")
    monkeypatch.setenv("PILLARS_ROBOT_HOST", "10.0.0.9")
    assert resolve_endpoint(None, cfg) == "tcp/10.0.0.2:7447"
    assert resolve_robot_host(None, cfg) == "10.0.0.9"
    assert resolve_endpoint("tcp/127.0.0.1:1", cfg) == "tcp/127.0.0.1:1"
    assert resolve_robot_host("robot.local", cfg) == "robot.local"


def test_throttle_reports_a_lasting_condition_once_per_period(caplog):
    t = [0.0]
    throttle = WarnThrottle(logging.getLogger("t"), every=5.0, now=lambda: t[0])
    said = []
    for k in range(40):                     # 20 s of a condition checked every 0.5 s
        t[0] = 0.5 * k
        said.append(throttle.warn("stale", "input stale"))
    assert said.count(True) == 4            # at 0, 5, 10, 15 s
    assert throttle.suppressed["stale"] == 36
    assert throttle.warn("other", "another condition")   # keys are independent
    assert sum("input stale" in r.message for r in caplog.records) == 4


def test_a_hung_shutdown_still_ends_the_process(tmp_path):
    """SIGTERM sets stop; a process whose shutdown then hangs exits by itself after the grace period, so a
    launcher killed with -9 leaves no orphan behind."""
    import signal
    import subprocess
    import sys
    import time
    code = ("import threading, time\n"
            "from common.runtime import install_stop_handlers\n"
            "stop = threading.Event()\n"
            "install_stop_handlers(stop, grace=0.5)\n"
            "print('ready', flush=True)\n"
            "stop.wait()\n"
            "time.sleep(60)            # a shutdown that hangs\n")
    p = subprocess.Popen([sys.executable, "-c", code], stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    assert p.stdout.readline().strip() == "ready"
    t0 = time.monotonic()
    p.send_signal(signal.SIGTERM)
    rc = p.wait(timeout=20)
    assert rc == 128 + signal.SIGTERM
    assert time.monotonic() - t0 < 10
    assert "did not stop within" in p.stderr.read()
