"""Gateway (subprocess, real CLI) against the simulated Loomo (in-process) over TCP, and Zenoh (in-process router),
for both robot app loops (lock-step, the paper-era app; stream).

Checks: camera and x_imu reach Zenoh; boxes published on bboxes (by a stand-in for perception that answers every
frame with the yellow marker's box) come back as p_obj at the marker's position;
control_cmds move the robot; a frozen gateway (SIGSTOP) is stopped by the robot's own command watchdog
(robot.command_timeout); after gateway.command_deadline without commands the robot gets (0, 0); an invalid
command never reaches the robot; killing and restarting the robot makes the gateway reconnect; SIGTERM makes the
gateway send (0, 0) and exit 0.
"""
import math
import os
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

import cv2
import numpy as np
import pytest

from common.bus import Bus, open_client, open_router
from common.clock import Clock
from common.config import config_from_dict
from services.loomo_sim.scenario import RobotStart, Scenario, StaticObject
from services.loomo_sim import camera as cam_mod
from pillars.system.launcher import free_port, free_port_block
from services.loomo_sim.robot import SimRobot

pytestmark = pytest.mark.integration
REPO = Path(__file__).resolve().parents[2]


def wait_for(cond, timeout, step=0.02):
    t_end = time.monotonic() + timeout
    while time.monotonic() < t_end:
        if cond():
            return True
        time.sleep(step)
    return cond()


class SimThread:
    def __init__(self, scenario, cfg):
        self.robot = SimRobot(scenario, cfg).open()
        self.stop = threading.Event()
        self.thread = threading.Thread(target=self.robot.run, args=(self.stop,), daemon=True)
        self.thread.start()

    def kill(self):
        self.stop.set()
        self.thread.join(5)
        self.robot.close()


def yellow_box(img):
    hsv = cv2.cvtColor(img, cv2.COLOR_BGR2HSV)
    mask = cv2.inRange(hsv, np.array(cam_mod.MARKER_YELLOW_HSV_LO), np.array(cam_mod.MARKER_YELLOW_HSV_HI))
    ys, xs = np.where(mask > 0)
    return (xs.min() + xs.max()) / 2, (ys.min() + ys.max()) / 2, xs.max() - xs.min() + 1, ys.max() - ys.min() + 1


@pytest.mark.parametrize("app_loop", ["lockstep", "stream"])
def test_gateway_against_simulated_loomo(tmp_path, app_loop):
    zport, base = free_port(), free_port_block(6)
    endpoint = f"tcp/127.0.0.1:{zport}"
    overrides = {"transport": {"connect": endpoint},
                 "robot": {"base_port": base, "image_downscale": 4, "app_loop": app_loop},
                 "gateway": {"reconnect_min": 0.1, "reconnect_max": 0.4, "command_deadline": 0.6,
                             "command_period": 0.05},
                 # raw commands without a pipeline behind them (no x_v, map, detections): the safety supervisor
                 # would rightly stop them; it is tested in tests/unit/test_safety_supervisor.py, in
                 # tests/contract/test_consumers.py through the gateway, and in every closed-loop run
                 "safety": {"active": False}}
    cfg = config_from_dict(overrides)
    import yaml
    cfg_path = tmp_path / "pillars.yaml"
    cfg_path.write_text(yaml.safe_dump(cfg.model_dump(mode="json")))
    scenario = Scenario(name="it", duration_max=120, objects=[StaticObject(x=1.5, y=0.3)],
                        robot=RobotStart(start_odom=(2.0, -1.5, 0.6)))

    router = open_router(endpoint)
    sim = SimThread(scenario, cfg)
    log_path = tmp_path / "gateway.log"
    log_file = open(log_path, "w")
    env = {k: v for k, v in os.environ.items() if not k.startswith("PILLARS_")}
    gw = subprocess.Popen([sys.executable, "-m", "services.loomo_gateway", "--config", str(cfg_path),
                           "--connect", endpoint, "--robot", "127.0.0.1"],
                          cwd=REPO, stdout=log_file, stderr=subprocess.STDOUT, env=env)
    bus = Bus(open_client(endpoint, None), "loomo", "test", Clock())
    got = {"camera": [], "x_imu": [], "p_obj": []}
    for name in got:
        bus.subscribe(name, got[name].append)
    pub_box = bus.publisher("bboxes")

    def perceive(cam):
        """Perception's stand-in: the marker's box in an image twice the size (the gateway rescales)."""
        img = np.frombuffer(cam.data, np.uint8).reshape(cam.height, cam.width, 3)
        try:
            cx, cy, w, h = yellow_box(img)
            boxes = [{"cx": 2 * cx, "cy": 2 * cy, "w": 2 * w, "h": 2 * h, "label": "object"}]
        except ValueError:              # the marker out of view
            boxes = []
        pub_box.publish(image_width=2 * cam.width, image_height=2 * cam.height, image_stamp=cam.header.stamp,
                        boxes=boxes)
    bus.subscribe("camera", perceive)
    # the gateway passes control_cmds only from control (header.source): the commands come from a bus named so
    pub_cmd = Bus(bus.session, "loomo", "control", Clock()).publisher("control_cmds")
    try:
        # --- robot -> Zenoh ---------------------------------------------------------------------------------
        assert wait_for(lambda: got["camera"] and got["x_imu"], 15), log_path.read_text()
        cam = got["camera"][-1]
        assert (cam.width, cam.height, cam.encoding, len(cam.data)) == (160, 120, "bgr8", 160 * 120 * 3)
        imu = got["x_imu"][-1]
        assert (imu.x, imu.y) == pytest.approx((2.0, -1.5), abs=1e-5) and imu.header.frame == "odom"
        assert imu.theta == pytest.approx(0.6, abs=1e-6)
        assert abs(imu.header.stamp - time.time()) < 1.0

        # --- bboxes -> +5 -> +3 -> p_obj (boxes given in a 2x larger image: the gateway rescales) -------------
        n0 = len(got["p_obj"])
        assert wait_for(lambda: len(got["p_obj"]) > n0 + 3, 5)
        objs = got["p_obj"][-1].objects
        assert len(objs) == 1
        assert math.hypot(objs[0].x - 1.5, objs[0].y - 0.3) < 0.08
        assert sim.robot.box_frames <= sim.robot.stats()["port1_sent"]    # never more box frames than images

        # --- control_cmds move the robot ----------------------------------------------------------------------
        robot = sim.robot
        x_start = robot.world.robot.pose[0]
        for _ in range(15):
            pub_cmd.publish(v=0.3, w=0.0)
            time.sleep(0.1)
        assert robot.command == pytest.approx((0.3, 0.0), abs=1e-6)
        assert robot.world.robot.pose[0] - x_start > 0.25      # ~1.5 s at 0.3 m/s minus lag and start-up
        # --- a frozen gateway (SIGSTOP: its sockets stay open, no frames come): the robot's own watchdog stops it -
        timeouts0, x_frozen = robot.cmd_timeouts, robot.world.robot.pose[0]
        gw.send_signal(signal.SIGSTOP)
        try:
            t_frozen = time.monotonic()
            assert wait_for(lambda: robot.command == (0.0, 0.0), 2.0)
            stopped_after = time.monotonic() - t_frozen
            time.sleep(1.0)
            assert robot.servers[0].connected                  # not a disconnect: the watchdog did it
            assert abs(robot.world.robot.v) < 0.02
        finally:
            gw.send_signal(signal.SIGCONT)
        assert stopped_after < cfg.robot.command_timeout + 0.2
        assert robot.cmd_timeouts == timeouts0 + 1
        # 0.3 m/s for at most the timeout, then the base's braking: before the watchdog it drove on for 0.74 m
        assert robot.world.robot.pose[0] - x_frozen < 0.3 * (cfg.robot.command_timeout + 0.2) + 0.1
        # --- deadline: no fresh commands -> (0, 0), while the command port stays connected ---------------------
        time.sleep(0.6 + 0.3)
        assert robot.command == (0.0, 0.0)
        assert robot.servers[0].connected
        frames = robot.cmd_frames
        assert wait_for(lambda: robot.cmd_frames > frames + 3, 2)    # (0, 0) keeps coming every cycle
        # --- a command marked invalid never reaches the robot -------------------------------------------------
        for _ in range(5):
            pub_cmd.publish(valid=False, v=0.4, w=0.2)
            time.sleep(0.05)
        assert robot.command == (0.0, 0.0)

        # --- kill and restart the robot: the gateway reconnects ------------------------------------------------
        sim.kill()
        time.sleep(0.5)
        n_cam = len(got["camera"])
        time.sleep(0.3)
        assert len(got["camera"]) == n_cam                         # nothing while the robot is away
        sim = SimThread(scenario, cfg)
        assert wait_for(lambda: len(got["camera"]) > n_cam + 3 and sim.robot.servers[0].connected, 10), \
            log_path.read_text()
        assert wait_for(lambda: all(s.connected for s in sim.robot.servers.values()), 5)
        pub_cmd.publish(v=0.2, w=0.1)
        assert wait_for(lambda: sim.robot.command == pytest.approx((0.2, 0.1), abs=1e-6), 2)

        # --- shutdown: the gateway sends (0, 0) and exits 0 ----------------------------------------------------
        gw.send_signal(signal.SIGTERM)
        assert gw.wait(10) == 0
        assert sim.robot.command == (0.0, 0.0)
        log = log_path.read_text()
        assert "reconnected" in log and "sent (0, 0) to the robot" in log
        assert "no fresh control_cmds" in log and "control_cmds resumed" in log
        # a real robot's odometry (driving, braking, standing) is never taken for a torn frame (a rule against tiny
        # floats once dropped w = 9e-13 rad/s of a base at rest, for seconds)
        assert "implausible frame" not in log and "resynchronised" not in log
    finally:
        if gw.poll() is None:
            gw.kill()
            gw.wait(5)
        log_file.close()
        sim.kill()
        bus.close()
        router.close()
