"""The lattice search, PRRT*'s resolution-complete fallback (services/planning/lattice.py), and the planner using
it while the robot stands without a path.  Paths are checked here with the sensor's own range formula and a
plain distance check, not with the planner's checks."""
from __future__ import annotations

import math

import numpy as np
import pytest

from common import messages as m
from common.config import config_from_dict, load_config
from common.geometry import front_ranges
from services.planning import Obstacle, Planner
from services.planning.lattice import DIRS, HEADINGS, RING, lattice_path
from services.planning.obstacles import ObstacleSet, safety_radius
from services.planning.resample import THETA, X, Y, resample_cornered
from services.planning.ultrasonic import UltrasonicZone, ZoneSpec

DATA = load_config().model_dump(mode="json")
DATA["planning"]["time_budget"] = 60.0               # results, not speed, on a loaded machine
CFG = config_from_dict(DATA)
PC, FP = CFG.planning, CFG.robot.footprint_radius
SPEC = ZoneSpec.from_config(CFG)
WORK = PC.work_area
# four objects of 0.15, 0.25, 0.4 and 0.08 m on the way to (3, 1): the only way is a gap 0.83 m wide between the
# surfaces of the second and third, which the ultrasonic zone lets the robot through on a few headings only
GAP = [(1.0, 0.10, 0.15), (1.5, 0.75, 0.25), (2.1, -0.60, 0.40), (2.5, 0.55, 0.08)]
GOAL = (3.0, 1.0)


def objects(spec, scale=None):
    out = []
    for i, (x, y, r) in enumerate(spec):
        sr, contact = safety_radius(PC, "object", r, FP)
        ob = Obstacle.static(i, x, y, sr, "object", contact)
        out.append(ob.scaled(scale, CFG.safety.margin + 0.06) if scale else ob)
    return out


def obstacle_set(obs, pose, goal=GOAL, arrive=0.075):
    zone = UltrasonicZone(obs, SPEC, pose)
    zone.arrive_at(goal, arrive)
    return ObstacleSet(obs, escape_from=np.array(pose[:2]), zone=zone)


def independent_check(pts, obs, goal=GOAL, arrive=0.075):
    """Every resampled pose outside every circle and the work area's edge, and (outside the arrival circle) no
    object nearer than the zone's reach in the ±15° beam, by the sensor's formula."""
    x0, x1, y0, y1 = WORK
    for x, y, th in pts[:, [X, Y, THETA]]:
        assert x0 - 1e-6 <= x <= x1 + 1e-6 and y0 - 1e-6 <= y <= y1 + 1e-6
        for ob in obs:
            assert math.hypot(x - ob.x[0], y - ob.y[0]) > ob.radius - 1e-9
        if math.hypot(x - goal[0], y - goal[1]) > arrive:
            circles = [(float(ob.x[0]), float(ob.y[0]), ob.contact_radius - FP) for ob in obs]
            rng = front_ranges(np.array([x]), np.array([y]), np.array([th]), FP, SPEC.half_angle, math.inf, circles)
            assert rng[0] >= SPEC.reach - 1e-6, (x, y, th, rng[0])


def test_the_headings_are_the_integer_directions_of_one_ring():
    assert len(DIRS) == 8 * RING and len(set(map(tuple, DIRS))) == len(DIRS)
    assert np.all(np.max(np.abs(DIRS), axis=1) == RING)
    gaps = np.diff(np.concatenate([HEADINGS, [HEADINGS[0] + 2 * math.pi]]))
    assert np.all(gaps > 0) and gaps.max() < math.radians(15)          # finer than the beam's half angle


def test_the_lattice_finds_the_narrow_way_and_it_keeps_every_circle_and_the_zone():
    pose = (0.0, 0.0, 0.0)
    obs = objects(GAP, PC.fallback_radius_scale)
    poly = lattice_path(pose, GOAL, 0.075, obstacle_set(obs, pose), WORK)
    assert poly is not None
    assert tuple(poly[0]) == (0.0, 0.0) and math.hypot(poly[-1][0] - GOAL[0], poly[-1][1] - GOAL[1]) <= 0.075
    pts = resample_cornered(poly, pose[2], PC.speed, CFG.control.dt, CFG.robot.w_max)
    independent_check(pts, obs)
    # it goes through the gap between the second and the third object
    between = [(x, y) for x, y in pts[:, [X, Y]] if 1.5 <= x <= 2.1]
    assert between and all(-0.6 < y < 0.75 for _, y in between)


def test_no_way_on_the_lattice_is_none():
    """With the full safety radii the gap is closed (an exhaustive search on a finer lattice finds none either);
    a goal inside a ring of objects is never reached."""
    pose = (0.0, 0.0, 0.0)
    assert lattice_path(pose, GOAL, 0.075, obstacle_set(objects(GAP), pose), WORK) is None
    ring = [(2.0 + 0.6 * math.cos(a), 0.0 + 0.6 * math.sin(a), 0.15) for a in np.linspace(0, 2 * math.pi, 9)[:-1]]
    goal = (2.0, 0.0)
    assert lattice_path(pose, goal, 0.075, obstacle_set(objects(ring), pose, goal), WORK) is None


def test_a_robot_outside_the_work_area_gets_no_lattice_path():
    pose = (-0.5, 0.0, 0.0)
    assert lattice_path(pose, GOAL, 0.075, obstacle_set(objects(GAP, 0.8), pose), WORK) is None


def test_the_planner_standing_without_a_path_takes_the_lattice_plan():
    """PRRT* finds the gap by chance only; standing a cycle without a path, the planner searches the lattice."""
    pl = Planner(CFG)
    pl._last_status = "no_path"                       # the robot stood without a path last cycle
    x_v = m.XV(header=m.Header(stamp=10.0, seq=0, source="test", frame="world"), x=0.0, y=0.0, theta=0.0,
               v=0.0, w=0.0)
    obs = objects(GAP)
    out = pl.update(x_v, obs, 10.0)
    assert out.status == "rrt" and pl.used_fallback
    independent_check(out.points, objects(GAP, PC.fallback_radius_scale))


@pytest.mark.parametrize("seed", range(3))
def test_random_scenes_lattice_paths_are_free(seed):
    """Scenes the lattice was not written for: each path found keeps every circle and the zone."""
    rng = np.random.default_rng(seed)
    spec = [(float(rng.uniform(0.6, 2.6)), float(rng.uniform(-0.9, 0.9)), float(rng.uniform(0.08, 0.4)))
            for _ in range(5)]
    pose = (0.0, 0.0, float(rng.uniform(-math.pi, math.pi)))
    obs = [ob for ob in objects(spec, 0.8) if math.hypot(ob.x[0], ob.y[0]) > ob.radius + 0.7]
    goal = (3.0, float(rng.uniform(-1.0, 1.0)))
    poly = lattice_path(pose, goal, 0.075, obstacle_set(obs, pose, goal), WORK)
    if poly is not None:
        pts = resample_cornered(poly, pose[2], PC.speed, CFG.control.dt, CFG.robot.w_max)
        independent_check(pts, obs, goal)
