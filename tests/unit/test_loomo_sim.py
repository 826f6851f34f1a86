"""The simulated Loomo: physics, odometry frame, rendering, depth lookup (Eq. 1), collisions, end of run."""
import json
import math
import subprocess
import sys
import time
from pathlib import Path

import cv2
import numpy as np
import pytest

from common.config import config_from_dict
from common.geometry import compose
from common.loomo import Box
from services.loomo_sim.scenario import Noise, Person, RobotStart, Scenario, StaticObject
from services.loomo_sim import camera as cam_mod
from services.loomo_sim.camera import PinholeCamera, RenderBody, SceneRenderer
from services.loomo_sim.depth import DepthLookup
from services.loomo_sim.robot import SimRobot
from services.loomo_sim.world import (CollisionMonitor, DiffDriveRobot, GoalMonitor, PersonTrack, World,
                                      clip_to_wheel_limits)

REPO = Path(__file__).resolve().parents[2]


def drive(robot, v, w, seconds, dt=0.01):
    for _ in range(int(round(seconds / dt))):
        robot.step(v, w, dt)


# ---- physics ------------------------------------------------------------------------------------------------
def test_straight_drive_without_lag():
    r = DiffDriveRobot(0.57, 2.0, actuation_lag=0.0)
    drive(r, 0.5, 0.0, 4.0)
    x, y, th = r.pose
    assert x == pytest.approx(2.0, abs=0.002) and abs(y) < 1e-9 and abs(th) < 1e-9


def test_straight_drive_with_first_order_lag():
    # x(T) = v (T - tau (1 - exp(-T/tau))) for a step command through a first-order lag
    tau, v, T = 0.3, 0.5, 4.0
    r = DiffDriveRobot(0.57, 2.0, actuation_lag=tau)
    drive(r, v, 0.0, T)
    assert r.pose[0] == pytest.approx(v * (T - tau * (1 - math.exp(-T / tau))), abs=0.002)
    r2 = DiffDriveRobot(0.57, 2.0, actuation_lag=tau)
    drive(r2, v, 0.0, tau)
    assert r2.v == pytest.approx(v * (1 - math.exp(-1)), abs=1e-3)    # 63 % after one time constant


def test_circle_of_known_radius():
    v, w = 0.4, 0.5                                   # radius 0.8 m, centre (0, 0.8)
    r = DiffDriveRobot(0.57, 2.0, actuation_lag=0.0)
    period = 2 * math.pi / w
    for k in range(int(period / 0.01)):
        r.step(v, w, 0.01)
        if k % 50 == 0:
            x, y, _ = r.pose
            assert math.hypot(x, y - 0.8) == pytest.approx(0.8, abs=0.003)
    x, y, th = r.pose
    assert math.hypot(x, y) < 0.01                   # back at the start after one period


def test_commands_clipped_to_wheel_limits():
    v, w = clip_to_wheel_limits(3.0, 0.0, 0.57, 2.0)
    assert v == pytest.approx(2.0) and w == 0.0
    v, w = clip_to_wheel_limits(1.5, 4.0, 0.57, 2.0)   # right wheel 1.5 + 1.14 = 2.64 > 2
    assert max(abs(v - 0.285 * w), abs(v + 0.285 * w)) == pytest.approx(2.0)
    assert w / v == pytest.approx(4.0 / 1.5)            # same arc, only slower
    r = DiffDriveRobot(0.57, 2.0, actuation_lag=0.0)
    drive(r, 10.0, 0.0, 1.0)
    assert r.pose[0] == pytest.approx(2.0, abs=0.002)


def _cfg(**over):
    return config_from_dict(over)


def test_odometry_starts_at_start_odom_and_tracks_truth():
    sc = Scenario(name="t", robot=RobotStart(start_odom=(2.0, -1.5, 0.6)), noise=Noise.none())
    world = World(sc, _cfg())
    assert world.odom.pose == (2.0, -1.5, 0.6)        # not zero: the estimation must calibrate (Eq. 3-5)
    for _ in range(300):
        world.step(0.3, 0.2)
    expected = compose((2.0, -1.5, 0.6), world.robot.pose)
    assert world.odom.pose == pytest.approx(expected, abs=1e-6)
    assert world.robot.pose[0] > 0.5                  # the truth (start frame) moved from (0, 0, 0)
    assert world.odom.v == pytest.approx(0.3, abs=1e-6) and world.odom.w == pytest.approx(0.2, abs=1e-6)


def test_odometry_noise_is_seeded():
    def run(seed):
        sc = Scenario(name="t", seed=seed, noise=Noise.none(odom_xy_std=0.05, odom_theta_std=0.05))
        w = World(sc, _cfg())
        for _ in range(400):
            w.step(0.5, 0.0)
        return w.odom.pose
    assert run(1) == run(1)
    assert run(1) != run(2)
    err = math.hypot(run(1)[0] - (2.0 + 2.0 * math.cos(0.6)), run(1)[1] - (-1.5 + 2.0 * math.sin(0.6)))
    assert 0 < err < 0.5


def test_person_walks_from_start_time():
    p = PersonTrack((1.0, 0.2), (5.0, 1.0), 0.25, 0.25, 1.7, start_time=2.0)
    assert p.position(1.0) == (1.0, 0.2)
    x, y = p.position(6.0)                            # 1 m walked along the line
    assert math.hypot(x - 1.0, y - 0.2) == pytest.approx(1.0)
    assert (y - 0.2) / (x - 1.0) == pytest.approx(0.8 / 4.0)
    far = p.position(100.0)
    assert far[0] > 5.0                               # continues past its goal
    stop = PersonTrack((0, 0), (1, 0), 1.0, 0.25, 1.7, continue_past_goal=False)
    assert stop.position(10.0) == pytest.approx((1.0, 0.0))


# ---- collisions / goal --------------------------------------------------------------------------------------
def test_collision_episodes_counted_once():
    mon = CollisionMonitor(0.25)
    obj = [("object", 0, 1.0, 0.0, 0.12)]
    xs = np.arange(0.0, 2.0, 0.01)
    for k, x in enumerate(xs):                        # drive straight through the object
        mon.update(k * 0.01, (x, 0.0), obj)
    assert mon.count == 1
    ev = mon.events[0]
    assert ev["kind"] == "object" and ev["index"] == 0
    assert ev["t"] == pytest.approx((1.0 - 0.37) / 1.0, abs=0.011)   # contact at distance 0.25 + 0.12
    assert ev["t_end"] == pytest.approx(1.37, abs=0.011)
    assert ev["min_distance"] == pytest.approx(-0.37, abs=0.01)
    for k, x in enumerate(xs[::-1]):                  # and back: a second episode
        mon.update(2.0 + k * 0.01, (x, 0.0), obj)
    assert mon.count == 2
    mon2 = CollisionMonitor(0.25)
    for k, x in enumerate(xs):                        # passing at 0.4 m lateral clearance: no contact
        mon2.update(k * 0.01, (x, 0.4), obj)
    assert mon2.count == 0


def test_world_counts_collision_with_object_and_person():
    sc = Scenario(name="t", objects=[StaticObject(x=1.0, y=0.0)], noise=Noise.none(),
                  persons=[Person(start=(3.0, 3.0), goal=(3.0, -3.0), speed=1.0)])
    w = World(sc, _cfg())
    for _ in range(400):
        w.step(1.0, 0.0)
    kinds = sorted(e["kind"] for e in w.collisions.events)
    assert kinds == ["object", "person"]             # robot and person both at (3, 0) at t = 3 s


def test_world_counts_collision_with_a_distractor():
    """A yellow box that is not a marker is still a box: driving into it is a collision."""
    sc = Scenario.model_validate({"name": "t", "noise": Noise.none().model_dump(),
                                  "distractors": [{"x": 1.0, "y": 0.0, "radius": 0.15, "height": 0.5}]})
    w = World(sc, _cfg())
    for _ in range(200):
        w.step(1.0, 0.0)
    assert [(e["kind"], e["index"]) for e in w.collisions.events] == [("distractor", 0)]


def test_goal_monitor_needs_one_second_still():
    g = GoalMonitor((3.0, 1.0), 0.2)
    assert not g.update(0.0, (3.05, 1.0), 0.0)
    assert not g.update(0.5, (3.05, 1.0), 0.01)
    assert not g.update(0.9, (3.05, 1.0), 0.05)      # moving again: timer restarts
    assert not g.update(1.0, (3.05, 1.0), 0.0)
    assert g.update(2.0, (3.05, 1.0), 0.0)
    assert not GoalMonitor((3.0, 1.0), 0.2).update(5.0, (3.3, 1.0), 0.0)


# ---- camera -------------------------------------------------------------------------------------------------
def _yellow_mask(img):
    hsv = cv2.cvtColor(img, cv2.COLOR_BGR2HSV)
    return cv2.inRange(hsv, np.array(cam_mod.MARKER_YELLOW_HSV_LO), np.array(cam_mod.MARKER_YELLOW_HSV_HI))


def test_intrinsics_scaled_by_downscale():
    c = PinholeCamera.loomo(4)
    assert (c.width, c.height) == (160, 120)
    assert c.fx == pytest.approx(359.5382 / 4) and c.cy == pytest.approx(251.9224 / 4)
    assert c.bearing(c.cx - c.fx) == pytest.approx(math.pi / 4)      # left of centre = positive bearing


def test_marker_is_yellow_where_expected():
    cam = PinholeCamera.loomo(2)
    img, depth = SceneRenderer(cam).render([RenderBody("object", 2.0, 0.0, 0.12, 0.6)])
    # projection of the marker: centre column cx, top at z = 0.6, bottom (floor) at z = 0
    u = int(round(cam.cx))
    v_top = cam.cy - cam.fy * (0.6 - 0.8) / 2.0
    v_floor = cam.cy + cam.fy * 0.8 / 2.0
    v_body = int(round(v_floor - 0.5 * (v_floor - v_top)))        # half height: yellow
    v_goggle = int(round(v_floor - 0.78 * (v_floor - v_top)))     # 78 %: goggle band
    v_overalls = int(round(v_floor - 0.1 * (v_floor - v_top)))    # 10 %: overalls
    assert tuple(img[v_body, u]) == cam_mod.MARKER_YELLOW_BGR
    assert tuple(img[v_goggle, u]) == cam_mod.MARKER_GOGGLE_BGR
    assert tuple(img[v_overalls, u]) == cam_mod.MARKER_OVERALLS_BGR
    assert depth[v_body, u] == 2000
    mask = _yellow_mask(img)
    cols = np.where(mask.any(axis=0))[0]
    width_px = cols.max() - cols.min() + 1
    assert width_px == pytest.approx(cam.fx * 0.24 / 2.0, abs=1.5)  # 2 r wide
    # nothing else in the scene is "marker yellow": a person and the floor/background stay out of the range
    img2, _ = SceneRenderer(cam).render([RenderBody("person", 2.5, 0.0, 0.25, 1.7, phase=0.5)])
    assert _yellow_mask(img2).sum() == 0
    assert (img2 == cam_mod.PERSON_SKIN_BGR).all(axis=2).sum() > 50


def test_person_figure_has_human_proportions():
    cam = PinholeCamera.loomo(2)
    r = SceneRenderer(cam)
    img, depth = r.render([RenderBody("person", 3.0, 0.0, 0.25, 1.7)])
    empty, _ = r.render([])
    not_bg = (img != empty).any(axis=2)
    assert np.all(np.abs(depth[not_bg].astype(int) - 3000) <= 30)     # the figure's depth is its distance
    rows = np.where(not_bg.any(axis=1))[0]
    cols = np.where(not_bg.any(axis=0))[0]
    h_px, w_px = rows.max() - rows.min() + 1, cols.max() - cols.min() + 1
    assert h_px == pytest.approx(cam.fy * 1.7 / 3.0, rel=0.05)
    assert 0.2 < w_px / h_px < 0.45


def test_nearer_body_hides_farther_one():
    cam = PinholeCamera.loomo(4)
    img, depth = SceneRenderer(cam).render([RenderBody("object", 1.0, 0.0, 0.12, 0.6),
                                            RenderBody("object", 3.0, 0.0, 0.3, 0.6)])
    u = int(round(cam.cx))
    v = int(round(cam.cy + cam.fy * (0.8 - 0.4) / 1.0))
    assert depth[v, u] == 1000


def test_render_time_320x240_three_markers():
    r = SceneRenderer(PinholeCamera.loomo(2))
    bodies = [RenderBody("object", 0.9, 0.3, 0.12, 0.6), RenderBody("object", 1.6, 0.53, 0.12, 0.6),
              RenderBody("object", 2.3, 0.77, 0.12, 0.6)]
    r.render(bodies)
    t0 = time.perf_counter()
    for _ in range(50):
        r.render(bodies)
    per_frame = (time.perf_counter() - t0) / 50
    assert per_frame < 0.010, f"render took {per_frame * 1e3:.1f} ms"


# ---- depth lookup (Eq. 1) -----------------------------------------------------------------------------------
def _box_from_yellow(img):
    """What a marker detector would send: the bounding box of the yellow pixels (centre, size)."""
    ys, xs = np.where(_yellow_mask(img) > 0)
    x0, x1, y0, y1 = xs.min(), xs.max(), ys.min(), ys.max()
    return Box((x0 + x1) / 2.0, (y0 + y1) / 2.0, float(x1 - x0 + 1), float(y1 - y0 + 1), 1.0)


@pytest.mark.parametrize("ds", [2, 4])
@pytest.mark.parametrize("obj", [(1.5, 0.3), (2.4, -0.6), (0.9, 0.45), (3.5, 0.0)])
def test_depth_lookup_of_rendered_marker(ds, obj):
    cam = PinholeCamera.loomo(ds)
    img, depth = SceneRenderer(cam).render([RenderBody("object", obj[0], obj[1], 0.12, 0.6)])
    box = _box_from_yellow(img)
    p = DepthLookup(cam).position(box, depth)
    assert p is not None
    assert math.hypot(p[0] - obj[0], p[1] - obj[1]) < 0.05
    assert abs(math.atan2(p[1], p[0]) - math.atan2(obj[1], obj[0])) < math.radians(2)


def test_depth_lookup_robot_pose_in_world():
    """Marker at a known world pose seen from a turned, displaced robot: P_obj is in the robot frame."""
    sc = Scenario(name="t", objects=[StaticObject(x=2.0, y=1.0)])
    robot = SimRobot(sc, _cfg(robot={"image_downscale": 2}))
    robot.world.robot.pose = (0.5, 0.2, 0.3)
    img, depth = robot.render()
    p = robot.lookup.position(_box_from_yellow(img), depth)
    c, s = math.cos(0.3), math.sin(0.3)
    ex, ey = c * 1.5 + s * 0.8, -s * 1.5 + c * 0.8
    assert math.hypot(p[0] - ex, p[1] - ey) < 0.05


def test_depth_lookup_slots_noise_and_misses():
    cam = PinholeCamera.loomo(4)
    img, depth = SceneRenderer(cam).render([RenderBody("object", 2.0, 0.2, 0.12, 0.6)])
    box = _box_from_yellow(img)
    lk = DepthLookup(cam)
    out = lk.update([None, box, None, Box(5, 5, 2, 2), None], depth)
    assert out[0] is None and out[2] is None and out[4] is None
    assert out[1] is not None
    assert out[3] is None                               # 2x2 px box (in the sky): fewer than 20 pixels
    assert lk.update([Box(80, 20, 30, 20)], depth) == [None]   # only sky: no return
    miss = DepthLookup(cam, p_miss=1.0)
    assert miss.position(box, depth) is None
    noisy = DepthLookup(cam, depth_std=0.05, rng=np.random.default_rng(3))
    xs = np.array([noisy.position(box, depth)[0] for _ in range(400)])
    assert xs.std() == pytest.approx(0.05 * 2.0, rel=0.2)
    assert xs.mean() == pytest.approx(2.0, abs=0.03)


# ---- the command-line run -----------------------------------------------------------------------------------
def test_cli_runs_scenario_and_writes_truth(tmp_path):
    scenario = tmp_path / "s.yaml"
    from pillars.system.launcher import free_port_block
    base = free_port_block(6)          # the robot's six ports in a row (one free port was not enough: flaky)
    scenario.write_text(
        "name: cli\nduration_max: 2.0\nobjects:\n  - {x: 0.9, y: 0.3}\n"
        "persons:\n  - {start: [1.0, 0.2], goal: [5.0, 1.0], speed: 0.5, start_with_robot: false}\n")
    cfg = tmp_path / "c.yaml"      # deployment settings come from the runner's config, not the scenario
    cfg.write_text(f"clock: {{rate: 4.0}}\nrobot: {{base_port: {base}}}\n")
    out = tmp_path / "run"
    p = subprocess.run([sys.executable, "-m", "services.loomo_sim", "--scenario", str(scenario), "--config", str(cfg),
                        "--out", str(out)], cwd=REPO, capture_output=True, text=True, timeout=30)
    assert p.returncode == 0, p.stderr
    assert "outcome=timeout" in p.stdout and p.stdout.count("\n") == 1
    truth = json.loads((out / "truth.json").read_text())
    assert truth["outcome"] == "timeout" and truth["duration"] == pytest.approx(2.0)
    tr = truth["trace"]
    assert len(tr["t"]) == pytest.approx(41, abs=1)      # 20 Hz over 2 s
    assert tr["x"][-1] == 0.0                            # no command: the robot stays put
    assert tr["odom_x"][0] == 2.0                        # odom start pose = scenario start_odom
    track = truth["persons"][0]["track"]
    assert math.hypot(track["x"][-1] - 1.0, track["y"][-1] - 0.2) == pytest.approx(1.0, abs=0.03)
    assert truth["objects"][0]["x"] == 0.9 and truth["n_collisions"] == 0
    from services.loomo_sim.truth import load_truth
    assert load_truth(out).trace.t == tr["t"]               # the file is a valid Truth


def test_load_truth_names_the_file_when_missing_or_malformed(tmp_path):
    from services.loomo_sim.truth import TruthFileError, load_truth
    with pytest.raises(TruthFileError, match="truth.json: cannot read"):
        load_truth(tmp_path)
    (tmp_path / "truth.json").write_text('{"scenario": "x", "outcome": "nowhere"}')
    with pytest.raises(TruthFileError, match=r"(?s)truth.json: not a valid truth.json.*outcome"):
        load_truth(tmp_path / "truth.json")


def test_cli_sigterm_writes_truth_interrupted(tmp_path):
    import signal
    import socket
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        base = min(s.getsockname()[1], 60000)
    scenario = tmp_path / "s.yaml"
    scenario.write_text("name: sig\nduration_max: 60.0\n")
    out = tmp_path / "run"
    p = subprocess.Popen([sys.executable, "-m", "services.loomo_sim", "--scenario", str(scenario), "--out", str(out),
                          "--base-port", str(base)],
                         cwd=REPO, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        t_end = time.monotonic() + 15
        while time.monotonic() < t_end:            # wait until the ports are up
            try:
                socket.create_connection(("127.0.0.1", base + 2), timeout=0.2).close()
                break
            except OSError:
                time.sleep(0.05)
        time.sleep(0.3)
        p.send_signal(signal.SIGTERM)
        stdout, stderr = p.communicate(timeout=10)
    finally:
        if p.poll() is None:
            p.kill()
    assert p.returncode == 0, stderr
    assert "outcome=interrupted" in stdout
    truth = json.loads((out / "truth.json").read_text())
    assert truth["outcome"] == "interrupted" and 0 < truth["duration"] < 60


def test_cli_rejects_bad_scenario(tmp_path):
    bad = tmp_path / "bad.yaml"
    bad.write_text("name: bad\nobjects:\n  - {x: 1.0}\n")
    p = subprocess.run([sys.executable, "-m", "services.loomo_sim", "--scenario", str(bad), "--out",
                        str(tmp_path / "r")], cwd=REPO, capture_output=True, text=True, timeout=30)
    assert p.returncode == 2 and "objects.0.y" in p.stderr


def test_run_ends_goal_reached_and_records_truth():
    """The stream robot loop (no clients) driven to a goal 1 m ahead, at clock rate 20."""
    import threading
    from common import loomo as lp
    cfg = _cfg(clock={"rate": 20.0}, planning={"goal": [1.0, 0.0]}, robot={"app_loop": "stream"})
    sc = Scenario(name="goal", goal=(1.0, 0.0), duration_max=30.0)
    robot = SimRobot(sc, cfg)
    done = threading.Event()

    def driver():                                   # a crude controller through the +0 frame handler
        while not done.is_set():
            x = robot.world.robot.pose[0]
            robot._on_cmd_frame(lp.encode_cmd(0.4 if x < 0.9 else 0.0, 0.0))
            time.sleep(0.002)
    th = threading.Thread(target=driver, daemon=True)
    th.start()
    try:
        outcome = robot.run(threading.Event())
    finally:
        done.set()
        th.join(2)
    assert outcome == "goal_reached"
    truth = robot.truth()
    assert truth.final_goal_distance <= cfg.planning.arrive_tolerance + 0.05
    assert truth.path_length == pytest.approx(truth.final_pose[0], abs=0.01)
    tr = truth.trace
    assert max(tr.v_cmd) == pytest.approx(0.4) and abs(tr.v[-1]) < 0.02
    assert 2.0 < truth.duration < 10.0


# ---- noise defaults (issue 5) --------------------------------------------------------------------------------
def test_default_noise_is_on_seeded_and_none_turns_it_off():
    n = Noise()
    assert n.odom_xy_std > 0 and n.depth_std > 0 and 0 < n.p_miss < 0.2 and 0 < n.p_spurious < 0.05
    assert 0.05 <= n.actuation_lag <= 0.3
    z = Noise.none()
    assert all(v == 0 for v in z.model_dump().values())
    assert Noise.none(p_miss=0.5).p_miss == 0.5


def test_spurious_returns_lie_on_the_bearing_at_a_wrong_range():
    cam = PinholeCamera.loomo(4)
    img, depth = SceneRenderer(cam).render([RenderBody("object", 2.0, 0.4, 0.12, 0.6)])
    box = _box_from_yellow(img)
    lk = DepthLookup(cam, p_spurious=1.0, rng=np.random.default_rng(5))
    pts = np.array([lk.position(box, depth) for _ in range(200)])
    bearing = math.atan2(0.4, 2.0)
    assert np.allclose(np.arctan2(pts[:, 1], pts[:, 0]), bearing, atol=math.radians(2))
    assert pts[:, 0].min() < 1.0 and pts[:, 0].max() > 4.0       # uniform over 0.5-6 m of depth
    clean = DepthLookup(cam, p_spurious=0.0).position(box, depth)
    assert math.hypot(clean[0] - 2.0, clean[1] - 0.4) < 0.05


def test_same_seed_same_noise_different_seed_different():
    def odom_after(seed):
        sc = Scenario(name="t", seed=seed)
        w = World(sc, _cfg())
        for _ in range(300):
            w.step(0.4, 0.1)
        return w.odom.pose
    assert odom_after(3) == odom_after(3)
    assert odom_after(3) != odom_after(4)


def test_person_starts_walking_with_the_robots_first_motion():
    sc = Scenario(name="t", persons=[Person(start=(2.0, 0.0), goal=(2.0, 2.0), speed=0.5),
                                     Person(start=(3.0, 0.0), goal=(3.0, 2.0), speed=0.5, start_with_robot=False)],
                  noise=Noise.none())
    w = World(sc, _cfg())
    for _ in range(200):                       # 2 s standing still: only the second person walks
        w.step(0.0, 0.0)
    assert w.persons_at() == [(2.0, 0.0), pytest.approx((3.0, 1.0))]
    for _ in range(100):                       # 1 s driving: the first has walked 0.5 m
        w.step(0.2, 0.0)
    assert w.persons_at()[0] == pytest.approx((2.0, 0.5), abs=1e-6)


# ---- optional scenario sections: appearance and distractors -------------------------------------------------
def test_scenario_without_appearance_renders_the_default_look():
    sc = Scenario(name="t", objects=[StaticObject(x=2.0, y=0.2)])
    assert sc.appearance is None and sc.distractors == []
    robot = SimRobot(sc, _cfg(robot={"image_downscale": 2}))
    img, depth = robot.render()
    ref, ref_depth = SceneRenderer(PinholeCamera.loomo(2)).render([RenderBody("object", 2.0, 0.2, 0.12, 0.6)])
    assert np.array_equal(img, ref) and np.array_equal(depth, ref_depth)


def test_scenario_appearance_and_distractors_are_drawn_and_recorded(tmp_path):
    from services.loomo_sim.scenario import load_scenario
    from services.loomo_sim.truth import load_truth, write_truth
    text = """
name: look
seed: 4
objects: [{x: 2.0, y: 0.3}]
appearance: {floor: tiles, wall: stripes, strength: 0.5, jpeg_quality: 0}
distractors:
  - {x: 1.6, y: -0.4, radius: 0.15, height: 0.5, shape: box}
  - {x: 2.5, y: 0.9, radius: 0.1, height: 0.9, shape: cylinder, colour: [40, 40, 200], band: [30, 30, 30]}
  - {x: 3.0, y: -1.0, radius: 0.12, shape: ball}
"""
    path = tmp_path / "look.yaml"
    path.write_text(text)
    sc = load_scenario(path)
    assert sc.appearance.floor == "tiles" and len(sc.distractors) == 3
    robot = SimRobot(sc, _cfg(robot={"image_downscale": 2}))
    assert robot.appearance.floor == "tiles" and robot.appearance.wall == "stripes"
    bodies = robot.render_bodies()
    assert [b.kind for b in bodies] == ["object", "distractor", "distractor", "distractor"]
    img, depth = robot.render()
    assert img.shape == (240, 320, 3) and img.dtype == np.uint8
    labels = robot.renderer.render(bodies, labels=True)[2]
    assert [lb.label for lb in labels] == ["marker", "distractor", "distractor", "distractor"]
    # the depth image is the flat look's: the appearance changes colours only
    plain = SimRobot(sc.model_copy(update={"appearance": None}), _cfg(robot={"image_downscale": 2}))
    assert np.array_equal(depth, plain.render()[1]) and not np.array_equal(img, plain.render()[0])
    with pytest.raises(Exception):
        Scenario(name="bad", distractors=[{"x": 1.0, "y": 0.0, "shape": "pyramid"}])
    truth = robot.truth()
    assert len(truth.distractors) == 3 and truth.appearance.floor == "tiles"
    back = load_truth(write_truth(tmp_path, truth))
    assert back.distractors == truth.distractors and back.appearance == truth.appearance


def test_the_endless_truth_trace_keeps_its_newest_samples_only():
    from services.loomo_sim.truth import TruthRecorder
    sc = Scenario(name="t", noise=Noise.none(), persons=[Person(start=(2.0, 2.0), goal=(2.0, -2.0), speed=0.5)])
    w = World(sc, _cfg())
    rec = TruthRecorder(w, keep=100)
    for _ in range(1000):
        w.step(0.3, 0.0, 0.05)
        rec.sample(0.3, 0.0)
    n = len(rec.trace["t"])
    assert 100 <= n <= 110 and rec.dropped == 1000 - n
    assert all(len(s) == n for s in rec.trace.values()) and len(rec.person_tracks[0]["x"]) == n
    assert rec.trace["t"][-1] == pytest.approx(w.t, abs=1e-4)        # the newest kept, the oldest gone
