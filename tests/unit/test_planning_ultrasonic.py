"""The robot app's ultrasonic stop as a constraint on paths (services/planning/ultrasonic.py)."""
from __future__ import annotations

import cmath
import math

import numpy as np

from common import messages as m
from common.config import config_from_dict, load_config
from common.geometry import front_ranges
from services.planning import Obstacle, Planner
from services.planning.obstacles import obstacles_from_t_obj, safety_radius
from services.planning.resample import THETA, V, X, Y, resample_cornered
from services.planning.ultrasonic import UltrasonicZone, ZoneSpec


def _cfg(**robot):
    data = load_config().model_dump(mode="json")
    data["planning"]["time_budget"] = 60.0          # results, not speed, on a loaded machine
    data["robot"].update(robot)
    return config_from_dict(data)


CFG = _cfg()
SPEC = ZoneSpec.from_config(CFG)
FP = CFG.robot.footprint_radius


def marker(i, x, y, r):
    sr, contact = safety_radius(CFG.planning, "object", r, FP)
    return Obstacle.static(i, x, y, sr, "object", contact)


def test_zone_is_the_sensor_range_under_the_stop_plus_margin():
    assert SPEC.reach == CFG.robot.ultrasonic_stop + CFG.safety.ultrasonic_margin
    assert ZoneSpec.from_config(_cfg(ultrasonic_stop=0.0)) is None
    rng = np.random.default_rng(3)
    obs = [marker(i, *rng.uniform(-1.5, 1.5, 2), rng.uniform(0.05, 0.4)) for i in range(4)]
    zone = UltrasonicZone(obs, SPEC)
    x, y = rng.uniform(-2, 2, 3000), rng.uniform(-2, 2, 3000)
    th = rng.uniform(-math.pi, math.pi, 3000)
    circles = [(float(o.x[0]), float(o.y[0]), o.contact_radius - FP) for o in obs]
    sensor = front_ranges(x, y, th, FP, SPEC.half_angle, 10.0, circles)
    assert np.array_equal(zone.blocked(x, y, th), sensor < SPEC.reach)
    assert 100 < int(np.sum(sensor < SPEC.reach)) < 2900           # both cases were drawn


def test_tree_edge_check_agrees_with_the_polyline_check():
    rng = np.random.default_rng(4)
    obs = [marker(i, *rng.uniform(-1, 1, 2), rng.uniform(0.05, 0.3)) for i in range(3)]
    zone = UltrasonicZone(obs, SPEC)
    disagree = blocked = 0
    for _ in range(400):
        a = complex(*rng.uniform(-1.5, 1.5, 2))
        b = a + cmath.rect(rng.uniform(0.05, 0.4), rng.uniform(-math.pi, math.pi))
        free = zone.edge_free(a, b, zone.near(a, abs(b - a)))
        blocked += not free
        disagree += free == zone.polyline_blocked([[a.real, a.imag], [b.real, b.imag]])
    assert disagree == 0 and 20 < blocked < 380


def test_an_object_already_in_the_zone_may_not_come_nearer():
    ob = marker(1, 1.0, 0.0, 0.12)                    # 0.63 m from the sensor of a robot at the origin, in the beam
    zone = UltrasonicZone([ob], SPEC, pose=(0.1, 0.0, 0.0))
    assert zone.shrunk == [1]
    assert not zone.blocked([0.1], [0.0], [0.0])[0]                 # where it stands
    assert zone.blocked([0.12], [0.0], [0.0])[0]                    # nearer: no
    assert not zone.blocked([0.1], [0.0], [1.0])[0]                 # turned away: yes


def test_cornered_resampling_drives_each_segment_on_its_own_heading():
    poly = np.array([[0.0, 0.0], [0.5, 0.0], [0.5, 0.6], [1.0, 1.0]])
    pts = resample_cornered(poly, math.pi, 0.25, 0.25, 1.0)
    moving = pts[:, V] > 0
    seg_heading = np.arctan2(np.diff(pts[:, Y]), np.diff(pts[:, X]))
    step = np.hypot(np.diff(pts[:, X]), np.diff(pts[:, Y]))
    assert np.allclose(seg_heading[step > 1e-9], pts[1:, THETA][step > 1e-9])
    assert np.all(step <= 0.25 * 0.25 + 1e-9)                        # never faster than speed
    assert np.all(np.abs(np.angle(np.exp(1j * np.diff(pts[:, THETA])))) <= 0.5 * 0.25 + 1e-9)
    assert pts[-1, V] == 0.0 and np.allclose(pts[-1, :2], poly[-1])
    assert not np.any(moving[np.flatnonzero(step <= 1e-9) + 1])     # turns are on the spot


def test_the_robot_arrives_at_a_goal_beside_two_objects_on_a_heading_the_app_lets_it_arrive_on():
    # suite goal_by_obstacle: the straight approach points the beam at the object beyond the goal, and the app
    # stops the robot 0.5 m short of it for good
    obs = [marker(1, 2.4, 0.95, 0.25), marker(2, 3.0, 0.15, 0.2)]
    cfg = config_from_dict({**CFG.model_dump(mode="json"),
                            "planning": {**CFG.planning.model_dump(mode="json"), "goal": [2.4, 0.3]}})
    zone = UltrasonicZone(obs, SPEC)
    found = 0
    for seed in range(4):
        pl = Planner(config_from_dict({**cfg.model_dump(mode="json"),
                                       "planning": {**cfg.planning.model_dump(mode="json"), "seed": seed}}))
        out = pl.update((0.0, 0.0, 0.0), obs, 0.0)
        if out.status not in ("straight", "rrt"):
            continue
        found += 1
        pts = out.points
        assert out.status == "rrt"                      # the straight line ends facing the second object
        assert not np.any(zone.blocked(pts[:, X], pts[:, Y], pts[:, THETA]))
        assert math.hypot(pts[-1, X] - 2.4, pts[-1, Y] - 0.3) <= cfg.planning.arrive_tolerance
    assert found >= 3
    # without the app's stop the planner drives straight at it
    free = Planner(config_from_dict({**cfg.model_dump(mode="json"),
                                     "robot": {**cfg.robot.model_dump(mode="json"), "ultrasonic_stop": 0.0}}))
    assert free.update((0.0, 0.0, 0.0), obs, 0.0).status == "straight"


def test_a_marker_predicted_standing_is_a_static_obstacle_and_a_walker_is_not():
    def traj(i, label, vx):
        return m.Trajectory(id=i, label=label, radius=0.12,
                            points=[m.TrajPoint(x=1.0 + vx * t, y=0.5, t=t, sigma=0.0) for t in (0.0, 1.0, 2.0)])
    msg = m.TObj(header=m.Header(stamp=5.0, seq=0, source="test", frame="world"),
                 trajectories=[traj(1, "object", 0.01), traj(2, "object", 0.4), traj(3, "person", 0.0)])
    out = {o.id: o for o in obstacles_from_t_obj(msg, CFG.planning, 5.0, FP)}
    assert out[1].is_static and not out[2].is_static and not out[3].is_static
    assert abs(float(out[1].x[0]) - 1.0) < 1e-9


def test_a_failed_search_is_grown_on_while_the_robot_stands_and_started_afresh_when_it_moved():
    from services.planning import PRRTStar
    from services.planning.obstacles import ObstacleSet
    pc = CFG.planning.model_copy(update={"max_iter": 50, "max_iter_unfound": 50})
    wall = [Obstacle.static(i, 1.5, y, 0.3) for i, y in enumerate(np.arange(-1.0, 1.01, 0.25))]   # closed
    prrt = PRRTStar(pc)
    first = prrt.plan((0.0, 0.0), 0.0, (2.5, 0.0), ObstacleSet(wall, np.zeros(2)))
    again = prrt.plan((0.005, 0.0), 0.0, (2.5, 0.0), ObstacleSet(wall, np.zeros(2)))
    assert not first.found and not again.found
    assert again.resumed and again.n_nodes > first.n_nodes
    moved = prrt.plan((0.3, 0.0), 0.0, (2.5, 0.0), ObstacleSet(wall, np.array([0.3, 0.0])))
    assert not moved.resumed
    walker = Obstacle(id=99, radius=0.6, t=[0.0, 4.0], x=[2.0, 2.0], y=[-1.0, 1.0], label="person")
    prrt.plan((0.3, 0.0), 0.0, (2.5, 0.0), ObstacleSet(wall + [walker], np.array([0.3, 0.0])))
    assert not prrt.plan((0.3, 0.0), 0.0, (2.5, 0.0), ObstacleSet(wall + [walker], np.array([0.3, 0.0]))).resumed


def test_persons_do_not_count_for_the_zone():
    """A person in the beam holds the robot only until he walks on, and a young track has no velocity yet."""
    standing = Obstacle.static(5, 1.0, 0.0, 0.6, "person", 0.5)
    assert len(UltrasonicZone([standing, marker(1, 2.0, 0.0, 0.12)], SPEC)) == 1
