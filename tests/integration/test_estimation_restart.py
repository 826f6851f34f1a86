"""Issue 12: kill -9 estimation mid-run and start it again (what compose's restart policy does): the world frame
must not move.  Before, the new process took the mid-run pose as its origin: markers mapped 0.9 m off, the robot
stopped 1 m from its goal.  Estimation runs as a real process against an in-process router; x_imu comes from a
bus named like the gateway."""
import math
import os
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

import pytest

from common.bus import Bus, open_client, open_router
from common.clock import Clock
from pillars.system.launcher import free_port

pytestmark = pytest.mark.integration
REPO = Path(__file__).resolve().parents[2]


def _start(endpoint, state_dir, log_path):
    env = {k: v for k, v in os.environ.items() if not k.startswith("PILLARS_")}
    env["PILLARS_STATE_DIR"] = str(state_dir)
    return subprocess.Popen([sys.executable, "-m", "services.estimation", "--connect", endpoint],
                            cwd=REPO, stdout=open(log_path, "a"), stderr=subprocess.STDOUT, env=env)


def test_estimation_killed_and_restarted_keeps_the_world_frame(tmp_path):
    endpoint = f"tcp/127.0.0.1:{free_port()}"
    router = open_router(endpoint)
    bus = Bus(open_client(endpoint, None), "loomo", "loomo_gateway", Clock())
    pub = bus.publisher("x_imu")
    got = []
    bus.subscribe("x_v", got.append)
    odom = {"x": 2.0, "y": -1.5, "v": 0.0}          # the odometry frame: the robot starts at (2, -1.5), heading 0.6
    stop = threading.Event()

    def robot():
        while not stop.is_set():
            odom["x"] += odom["v"] * math.cos(0.6) * 0.05
            odom["y"] += odom["v"] * math.sin(0.6) * 0.05
            pub.publish(x=odom["x"], y=odom["y"], theta=0.6, v=odom["v"], w=0.0)
            time.sleep(0.05)

    log_path = tmp_path / "estimation.log"
    est = _start(endpoint, tmp_path / "state", log_path)
    threading.Thread(target=robot, daemon=True).start()
    try:
        t_end = time.monotonic() + 20
        while not got and time.monotonic() < t_end:
            time.sleep(0.05)
        assert got, log_path.read_text()
        odom["v"] = 0.3                               # drive 0.6 m along the start heading
        time.sleep(2.0)
        odom["v"] = 0.0
        time.sleep(1.0)                               # (at least one save after the stop: every 0.5 s)
        before = got[-1]
        assert before.x == pytest.approx(0.6, abs=0.05) and abs(before.y) < 0.02
        est.send_signal(signal.SIGKILL)
        est.wait(5)
        time.sleep(1.0)                               # down for a second (the supervisor stops the robot)
        n = len(got)
        est = _start(endpoint, tmp_path / "state", log_path)
        t_end = time.monotonic() + 20
        while len(got) <= n + 5 and time.monotonic() < t_end:
            time.sleep(0.05)
        after = got[-1]
        log = log_path.read_text()
        assert len(got) > n + 5, log
        # the same world: where it stood, not a new origin at (0, 0)
        assert math.hypot(after.x - before.x, after.y - before.y) < 0.02, (before, after, log)
        assert abs(after.theta - before.theta) < 0.01
        assert "world frame restored" in log
    finally:
        stop.set()
        est.send_signal(signal.SIGTERM)
        try:
            est.wait(5)
        except subprocess.TimeoutExpired:
            est.kill()
        bus.close()
        router.close()
