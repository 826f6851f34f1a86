"""The simulated Loomo's lock-step app loop (robot.app_loop: lockstep, original-system.md §c.6) against a PC client
written from the byte layout alone: one image and one state per step, then the app blocks on one box frame and on
one command; the app's own rules (|w| >= 2 ignored, the ultrasonic stop); commands the base cannot drive refused;
how long each command waited at the robot, and whether a newer one was already queued behind it."""
from __future__ import annotations

import socket
import struct
import threading
import time

import pytest

from common import loomo as lp
from common.config import config_from_dict
from pillars.system.launcher import free_port_block
from services.loomo_sim.robot import APP_SLEEP, SimRobot
from services.loomo_sim.scenario import Scenario, StaticObject
from tests.harness import wait_until

W, H = lp.image_size(2)


class LockstepPC:
    """A PC side as the paper-era nodes were: six TCP clients, fixed-size frames, no framing beyond sizes."""

    def __init__(self, base: int):
        self.socks = {off: socket.create_connection(("127.0.0.1", base + off), timeout=5.0) for off in range(6)}

    def recv_exact(self, off: int, n: int) -> bytes:
        buf = b""
        while len(buf) < n:
            chunk = self.socks[off].recv(n - len(buf))
            if not chunk:
                raise EOFError(f"port +{off} closed")
            buf += chunk
        return buf

    def cycle(self, cmd: bytes | None, boxes: bytes | None = None) -> lp.OdomState:
        """One robot step: take the image and state, answer with a box frame, take the positions, send cmd."""
        self.recv_exact(lp.PORT_IMAGE, W * H * 3)
        state = lp.decode_state(self.recv_exact(lp.PORT_STATE, 20))
        self.socks[lp.PORT_BOXES].sendall(boxes if boxes is not None else lp.encode_boxes([]))
        self.recv_exact(lp.PORT_POS_PRED, 40)
        self.recv_exact(lp.PORT_POS_MAP, 40)
        if cmd is not None:
            self.socks[lp.PORT_CMD].sendall(cmd)
        return state

    def close(self):
        for s in self.socks.values():
            s.close()


@pytest.fixture
def app():
    started = []

    def start(objects=(), **robot):
        base = free_port_block(6)
        cfg = config_from_dict({"robot": {"base_port": base, **robot}, "clock": {"rate": 1.0}})
        robot_ = SimRobot(Scenario(name="t", goal=(3.0, 1.0), duration_max=60.0, objects=list(objects)), cfg).open()
        stop = threading.Event()
        th = threading.Thread(target=robot_.run, args=(stop,), daemon=True)
        th.start()
        pc = LockstepPC(base)
        started.append((robot_, stop, th, pc))
        return robot_, pc
    yield start
    for robot_, stop, th, pc in started:
        stop.set()
        th.join(5)
        robot_.close()
        pc.close()


def test_one_image_and_state_per_step_and_the_app_waits_for_the_pc(app):
    robot, pc = app()
    pc.cycle(lp.encode_cmd(0.2, 0.0))
    # the PC holds its box frame back: the app blocks (no new image, no timeout drops the client)
    pc.recv_exact(lp.PORT_IMAGE, W * H * 3)
    pc.recv_exact(lp.PORT_STATE, 20)
    cycles = robot.app["cycles"]
    time.sleep(2.5)                                              # longer than the stream mode's 2 s send timeout
    assert robot.app["cycles"] == cycles and all(s.connected for s in robot.servers.values())
    pc.socks[lp.PORT_IMAGE].settimeout(0.2)
    with pytest.raises(socket.timeout):                          # nothing streams meanwhile
        pc.socks[lp.PORT_IMAGE].recv(1)
    assert robot.command == (0.0, 0.0)                           # the base's watchdog stopped the wheels
    pc.socks[lp.PORT_BOXES].sendall(lp.encode_boxes([]))
    pc.recv_exact(lp.PORT_POS_PRED, 40)
    pc.recv_exact(lp.PORT_POS_MAP, 40)
    pc.socks[lp.PORT_CMD].sendall(lp.encode_cmd(0.1, 0.0))
    assert wait_until(lambda: robot.command == pytest.approx((0.1, 0.0)))
    for _ in range(5):
        pc.cycle(lp.encode_cmd(0.1, 0.0))
    st = robot.stats()
    assert st["app_cmd_backlog"] == 0 and st["app_cmd_wait_max"] < 0.05 and st["app_short_reads"] == 0
    assert st["app_cycle_p50"] == pytest.approx(APP_SLEEP, abs=0.05)


def test_two_commands_per_step_make_every_later_one_stale(app):
    """The original's bug, as the robot sees it: a PC that sends more commands than the app reads builds a queue,
    and the app executes ever older ones (counted: a newer one was waiting behind what it read)."""
    robot, pc = app()
    for k in range(6):
        pc.cycle(lp.encode_cmd(0.01 * k, 0.0) + lp.encode_cmd(0.01 * k + 0.005, 0.0))
    # step k sent 0.01 k and 0.01 k + 0.005; the app read one a step: the sixth read is what step 2 sent second
    assert wait_until(lambda: robot.command[0] == pytest.approx(0.025, abs=1e-6))
    assert robot.stats()["app_cmd_backlog"] >= 5


def test_the_apps_rules_w_ignored_refused_commands_and_ultrasonic_stop(app):
    robot, pc = app()
    pc.cycle(lp.encode_cmd(0.2, 0.3))
    assert wait_until(lambda: robot.command == pytest.approx((0.2, 0.3)))
    pc.cycle(lp.encode_cmd(0.4, 2.5))                 # |w| >= 2: ignored, the base keeps the last command
    pc.cycle(None)                                    # (the app reads that frame at the end of the next step)
    assert robot.app["cmd_ignored_w"] == 1 and robot.command == pytest.approx((0.2, 0.3))
    pc.socks[lp.PORT_CMD].sendall(lp.encode_cmd(0.2, 0.3))
    pc.cycle(struct.pack(">2f", -0.1, 0.0))           # packed big-endian: v reads -4.3e8 m/s, refused: stop
    pc.cycle(None)
    assert robot.cmd_refused == 1 and robot.command == (0.0, 0.0)
    pc.socks[lp.PORT_CMD].sendall(lp.encode_cmd(0.0, 0.0))


def test_under_half_a_metre_of_ultrasonic_range_the_app_lets_the_robot_neither_drive_nor_turn(app):
    # an object 0.7 m ahead of the centre: 0.7 - 0.25 (sensor on the footprint) - 0.1 (its radius) = 0.35 m
    robot, pc = app(objects=[StaticObject(x=0.7, y=0.0, radius=0.1)])
    for _ in range(4):                                # three readings make the mean
        pc.cycle(lp.encode_cmd(0.1, 0.4))
    assert robot.app["ultrasonic_stops"] >= 1
    assert robot.command == pytest.approx((0.0, 0.0))            # min(0, 0.2 - v_now) with v_now 0, w = 0
    assert robot.world.ultrasonic(0.25, 0.26, 1.5) == pytest.approx(0.35, abs=0.03)
    for cmd in ((0.5, 0.0), (-0.3, 0.0), (0.0, 1.0)):           # nor ahead, nor back, nor a turn (§c.6: v_now)
        stops = robot.app["ultrasonic_stops"]
        pc.cycle(lp.encode_cmd(*cmd))
        assert wait_until(lambda: robot.app["ultrasonic_stops"] == stops + 1), cmd
        assert robot.command == pytest.approx((0.0, 0.0)), cmd


def test_driving_into_the_ultrasonic_zone_the_app_brakes_by_the_excess_over_0_2_m_per_s(app):
    """min(0, 0.2 - v_now): a base faster than 0.2 m/s when the range drops under 0.5 m is sent backwards by the
    excess (a hard brake), then stands."""
    robot, pc = app(objects=[StaticObject(x=1.6, y=0.0, radius=0.1)])
    sent_back, t_end = [], time.monotonic() + 8.0
    while time.monotonic() < t_end and not sent_back:
        pc.cycle(lp.encode_cmd(0.45, 0.0))
        if robot.command[0] < 0.0:
            sent_back.append((robot.command, robot.world.robot.v))
    assert sent_back, "the base was never sent backwards"
    (v_cmd, w_cmd), _ = sent_back[0]
    assert w_cmd == 0.0 and -0.25 - 1e-6 <= v_cmd < 0.0      # 0.2 - v_now, v_now at most the 0.45 asked
    ranges = []
    for _ in range(8):          # asked on, it creeps in and out of the zone's edge (the app's own behaviour)
        pc.cycle(lp.encode_cmd(0.45, 0.0))
        ranges.append(robot.world.ultrasonic(0.25, 0.26, 1.5))
    assert 0.2 < min(ranges) < 0.5                                   # braked short of the object


def test_a_frame_split_by_the_pc_is_read_as_the_app_reads_it(app):
    """One recv() per read: a box frame sent in two pieces with a pause is read short (zero-filled), counted."""
    robot, pc = app()
    pc.cycle(lp.encode_cmd(0.0, 0.0))
    pc.recv_exact(lp.PORT_IMAGE, W * H * 3)
    pc.recv_exact(lp.PORT_STATE, 20)
    frame = lp.encode_boxes([])
    pc.socks[lp.PORT_BOXES].sendall(frame[:40])
    time.sleep(0.2)
    pc.socks[lp.PORT_BOXES].sendall(frame[40:])
    assert wait_until(lambda: robot.app["short_reads"] >= 1)
