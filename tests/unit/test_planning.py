"""Path planning pillar: obstacles, straight line, PRRT*, smoothing, resampling, Planner hysteresis.

Clearance is checked here with an independent, finer checker (1 cm samples, own interpolation), not with
the planner's own collision code."""
from __future__ import annotations

import math

import numpy as np
import pytest

from common import messages as m
from common.config import config_from_dict, load_config
from services.loomo_sim.scenario import load_scenario
from services.planning import (Obstacle, Planner, PRRTStar, merge_obstacles, obstacles_from_map_obj,
                               obstacles_from_p_obj, obstacles_from_t_obj, resample_path, smooth_path,
                               straight_line_collides)
from services.planning.prrt_star import _rotate, polyline_times

def _with_planning(cfg, **planning):
    data = cfg.model_dump(mode="json")
    data["planning"].update(planning)
    return config_from_dict(data)


# The defaults, except that the anytime budget is lifted: on a loaded machine 0.5 s of wall time may cut a
# search short, and these tests check results, not speed (the budget itself: test_time_budget_...).
CFG = _with_planning(load_config(), time_budget=60.0)
PC = CFG.planning


def cfg_with(**planning):
    return _with_planning(CFG, **planning)


def hdr(stamp=10.0, frame="world"):
    return m.Header(stamp=stamp, seq=0, source="test", frame=frame)


def min_clearance(xy, t, obstacles, step=0.01):
    """Independent check: min over the path of (distance to obstacle at that time − radius)."""
    xy = np.asarray(xy, float)
    t = np.asarray(t, float)
    seg = np.hypot(*np.diff(xy, axis=0).T)
    s = np.concatenate([[0], np.cumsum(seg)])
    ss = np.linspace(0, s[-1], max(2, int(s[-1] / step) + 2))
    px, py, pt = np.interp(ss, s, xy[:, 0]), np.interp(ss, s, xy[:, 1]), np.interp(ss, s, t)
    if np.any(seg == 0):      # turn-in-place points: positions repeat, check their times too
        px = np.concatenate([px, xy[:, 0]])
        py = np.concatenate([py, xy[:, 1]])
        pt = np.concatenate([pt, t])
    best = math.inf
    for ob in obstacles:
        ox, oy = np.interp(pt, ob.t, ob.x), np.interp(pt, ob.t, ob.y)
        best = min(best, float(np.min(np.hypot(px - ox, py - oy) - ob.radius)))
    return best


def static_layout():
    sc = load_scenario("static_objects")
    return [Obstacle.static(i + 1, o.x, o.y, PC.safety_radius_object) for i, o in enumerate(sc.objects)]


# ---- obstacles from messages ---------------------------------------------------------------------------------
def test_obstacle_interpolates_and_holds():
    ob = Obstacle(id=1, radius=0.6, t=[0, 1, 2], x=[0, 1, 1], y=[0, 0, 2])
    assert ob.position(0.5) == pytest.approx((0.5, 0.0))
    assert ob.position(1.5) == pytest.approx((1.0, 1.0))
    assert ob.position(7.0) == pytest.approx((1.0, 2.0))        # held after the last point
    st = Obstacle.static(3, 2.0, -1.0, 0.5)
    assert st.position(100.0) == pytest.approx((2.0, -1.0))


def test_map_obj_ids_are_not_times_and_t_obj_replaces_same_id():
    mo = m.MapObj(header=hdr(), objects=[
        m.MappedObject(id=7, x=1.0, y=0.5, label="object", first_seen=0, last_seen=10, n_obs=3),
        m.MappedObject(id=2, x=2.0, y=-0.5, label="person", first_seen=0, last_seen=10, n_obs=3)])
    static = obstacles_from_map_obj(mo, PC)
    ob7 = [o for o in static if o.id == 7][0]
    # valid at every time, in particular not only "near t = 7 s" (original bug §f.5)
    for t in (0.0, 3.0, 7.0, 50.0):
        assert ob7.position(t) == pytest.approx((1.0, 0.5))
    assert ob7.radius == PC.safety_radius_object
    assert [o for o in static if o.id == 2][0].radius == PC.safety_radius_person
    # t_obj stamped 0.5 s ago: times shift by -0.5, the past is cut at the interpolated present
    to = m.TObj(header=hdr(stamp=9.5), trajectories=[m.Trajectory(id=2, label="person", vx=0.5, points=[
        m.TrajPoint(x=2.0, y=-0.5, t=0.0), m.TrajPoint(x=2.5, y=-0.5, t=1.0), m.TrajPoint(x=3.0, y=-0.5, t=2.0),
        m.TrajPoint(x=4.0, y=-0.5, t=4.0)])])
    moving = obstacles_from_t_obj(to, PC, now=10.0)
    assert len(moving) == 1
    mv = moving[0]
    assert mv.t[0] == 0.0 and mv.x[0] == pytest.approx(2.25)
    assert np.all(mv.t <= PC.horizon + 1e-9)                      # 3.5 s point dropped (horizon 2 s)
    merged = merge_obstacles(static, moving)
    assert sorted(o.id for o in merged) == [2, 7]
    assert not [o for o in merged if o.id == 2][0].is_static     # the trajectory wins


def test_p_obj_goes_to_world_with_the_robot_pose():
    po = m.PObj(header=hdr(frame="base_link"), objects=[m.ObjectPosition(x=1.0, y=0.0)])
    xv = m.XV(header=hdr(), x=1.0, y=2.0, theta=math.pi / 2, v=0.0, w=0.0)
    obs = obstacles_from_p_obj(po, xv, PC)
    assert obs[0].position(0.0) == pytest.approx((1.0, 3.0), abs=1e-9)


# ---- straight line -------------------------------------------------------------------------------------------
def test_straight_line_checks_the_segment_not_the_infinite_line():
    start, goal = (0.0, 0.0), (3.0, 1.0)
    r = PC.safety_radius_object
    behind_goal = [Obstacle.static(1, 4.5, 1.5, r)]              # on the line's extension, 1.58 m past the goal
    before_start = [Obstacle.static(1, -1.5, -0.5, r)]
    on_segment = [Obstacle.static(1, 1.5, 0.5, r)]
    beside = [Obstacle.static(1, 1.5, 0.5 + r * 1.2 * math.sqrt(10) / 3, r)]   # 1.2 r from the line
    assert not straight_line_collides(start, goal, behind_goal, PC.speed)
    assert not straight_line_collides(start, goal, before_start, PC.speed)
    assert straight_line_collides(start, goal, on_segment, PC.speed)
    assert not straight_line_collides(start, goal, beside, PC.speed)


def crossing(t_cross, x_cross=1.5, v=0.25):
    """A person walking along +y through (x_cross, 0) at time t_cross."""
    t = np.linspace(0, 40, 81)
    return Obstacle(id=5, radius=PC.safety_radius_person, t=t, x=np.full_like(t, x_cross),
                    y=(t - t_cross) * v, label="person")


def test_moving_obstacle_blocks_only_when_it_is_there_at_the_same_time():
    start, goal = (0.0, 0.0), (3.0, 0.0)
    t_robot = 1.5 / PC.speed                                      # robot reaches x = 1.5 at 6 s
    assert straight_line_collides(start, goal, [crossing(t_robot)], PC.speed)
    assert not straight_line_collides(start, goal, [crossing(t_robot + 25.0)], PC.speed)
    assert not straight_line_collides(start, goal, [crossing(t_robot - 15.0)], PC.speed)
    # the planner drives straight through the place the person will have left
    pl = Planner(cfg_with(goal=(3.0, 0.0)))
    out = pl.update((0.0, 0.0, 0.0), [crossing(t_robot + 25.0)], now=0.0)
    assert out.status == "straight"
    out = Planner(cfg_with(goal=(3.0, 0.0), max_iter=400)).update((0.0, 0.0, 0.0), [crossing(t_robot)], now=0.0)
    assert out.status in ("rrt", "no_path")
    if out.status == "rrt":
        assert min_clearance(out.points[:, :2], out.points[:, 4], [crossing(t_robot)]) >= 0.0


# ---- PRRT* -----------------------------------------------------------------------------------------------------
def random_layout(rng):
    obs = []
    for k in range(rng.integers(1, 5)):
        label = "person" if rng.random() < 0.3 else "object"
        r = PC.safety_radius_person if label == "person" else PC.safety_radius_object
        for _ in range(50):
            x, y = rng.uniform(0.4, 2.8), rng.uniform(-1.0, 1.2)
            if math.hypot(x, y) > r + 0.1 and math.hypot(x - 3.0, y - 1.0) > r + 0.1:
                break
        if label == "person":             # walking, sampled like a t_obj (0.5 s steps over the horizon)
            vx, vy = rng.uniform(-0.3, 0.3, 2)
            t = np.arange(0.0, PC.horizon + 1e-9, 0.5)
            obs.append(Obstacle(id=k + 1, radius=r, t=t, x=x + vx * t, y=y + vy * t, label=label))
        else:
            obs.append(Obstacle.static(k + 1, x, y, r))
    return obs


def test_prrt_paths_never_enter_a_safety_radius_over_random_layouts():
    cfg = cfg_with(max_iter=300)
    pl = Planner(cfg)
    rng = np.random.default_rng(1234)
    found = 0
    n_layouts = 300
    for trial in range(n_layouts):
        obs = random_layout(rng)
        heading = rng.uniform(-0.5, 0.5)
        pl.reset()
        out = pl.update((0.0, 0.0, heading), obs, now=0.0)
        # a plan is checked against the radii it was made with: the safety radii, or (fallback, when there
        # is no path with them) the radii × fallback_radius_scale; the published obstacles say which
        checked = out.obstacles
        scale = PC.fallback_radius_scale if pl.used_fallback else 1.0
        assert [ob.radius for ob in checked] == pytest.approx([ob.radius * scale for ob in obs])
        if out.evasive:                  # step 5c: the least bad move out of a walker's way, no plan to the goal
            assert out.status == "rrt" and any(not ob.is_static for ob in obs)
        elif out.status in ("straight", "rrt"):
            found += 1
            assert min_clearance(out.points[:, :2], out.points[:, 4], checked) >= 0.0, trial
            # a walking person may end its prediction on the goal: the plan then ends in the goal region
            assert np.hypot(*(out.points[-1, :2] - PC.goal)) <= PC.goal_tolerance and out.points[-1, 3] == 0.0
        else:
            assert out.status == "no_path" and len(out.points) == 0
        res = pl.last_prrt
        # (an evasive move's last search is one that failed, possibly with the fallback radii)
        if out.status == "rrt" and not out.evasive and res is not None and res.found:
            assert min_clearance(res.path, polyline_times(res.path, PC.speed), checked) >= 0.0, trial
            if res.smoothed is not None:
                assert min_clearance(res.smoothed, polyline_times(res.smoothed, PC.speed), checked) >= 0.0, trial
    assert found >= 0.6 * n_layouts        # most layouts are passable (some are blocked for real)


def test_static_objects_layout_is_solved_around_the_markers():
    obs = static_layout()
    res = PRRTStar(PC).plan((0.0, 0.0), 0.0, PC.goal, obs)
    assert res.found
    assert np.hypot(*(res.path[-1] - PC.goal)) < 1e-9
    assert min_clearance(res.path, polyline_times(res.path, PC.speed), obs) >= 0.0
    # the straight line is blocked; the detour is longer but not absurd
    length = res.cost * PC.speed
    assert math.hypot(3.0, 1.0) < length < 5.0


def test_turn_limit_is_relative_to_the_parent_edge():
    obs = static_layout()
    heading0 = 0.3
    res = PRRTStar(PC).plan((0.0, 0.0), heading0, PC.goal, obs)
    xy, par = res.tree_xy, res.tree_parent
    assert len(xy) > 50
    head = np.full(len(xy), np.nan)
    head[0] = heading0
    for i in range(1, len(xy)):
        p = par[i]
        head[i] = math.atan2(xy[i, 1] - xy[p, 1], xy[i, 0] - xy[p, 0])
    turns = [abs(math.remainder(head[i] - head[par[i]], 2 * math.pi)) for i in range(1, len(xy))]
    assert max(turns) <= PC.psi_max + 1e-6
    # and the tree is not limited in absolute heading (the original clamped |heading| <= psi_max)
    assert np.nanmax(np.abs(head)) > PC.psi_max


def test_same_seed_same_path_and_different_seed_differs():
    obs = static_layout()
    a = Planner(CFG).update((0.0, 0.0, 0.0), obs, 0.0)
    b = Planner(CFG).update((0.0, 0.0, 0.0), obs, 0.0)
    c = Planner(cfg_with(seed=99)).update((0.0, 0.0, 0.0), obs, 0.0)
    assert a.status == "rrt"
    np.testing.assert_array_equal(a.points, b.points)
    assert a.points.shape != c.points.shape or not np.allclose(a.points, c.points)


# ---- smoothing -----------------------------------------------------------------------------------------------
def test_rotation_is_in_radians():
    assert _rotate(np.array([[1.0, 0.0]]), math.pi / 2) == pytest.approx(np.array([[0.0, 1.0]]), abs=1e-12)


def test_smoothing_works_for_a_path_that_goes_mostly_sideways():
    # start -> goal at 95°: in the unrotated frame x is not monotonic, so a spline y(x) fitted without the
    # rotation (the degree bug: a 1.7° turn) drops most points; rotated by 95° (radians!) it is a clean fit
    goal = np.array([-0.26, 3.0])
    s = np.linspace(0, 1, 16)
    line = s[:, None] * goal
    normal = np.array([goal[1], -goal[0]]) / np.linalg.norm(goal)
    zig = line + (0.04 * np.sin(np.arange(16) * 2.1))[:, None] * normal
    zig[0], zig[-1] = 0.0, goal
    sm = smooth_path(zig, [], PC.speed)
    assert sm is not None
    assert np.allclose(sm[0], zig[0]) and np.allclose(sm[-1], goal)
    # the smoothed path follows the raw one closely and is smoother (smaller heading changes)
    lateral = np.abs(sm @ normal)                 # deviation from the start-goal line
    assert lateral.max() < 0.04                    # the raw zigzag reaches 0.04 m on both sides
    along = sm @ (goal / np.linalg.norm(goal))
    assert np.all(np.diff(along) > 0)              # it runs from start to goal without folding back
    def max_turn(p):
        h = np.arctan2(*np.diff(p, axis=0).T[::-1])
        return np.max(np.abs(np.angle(np.exp(1j * np.diff(h)))))
    assert max_turn(sm) < max_turn(zig)
    # unrotated x is not monotonic here: the degree bug could not have fitted this path
    assert np.any(np.diff(zig[:, 0]) < 0) and np.any(np.diff(zig[:, 0]) > 0)


def test_smoothed_path_that_would_collide_is_rejected():
    # a raw path hugging an obstacle: smoothing would cut the corner into it, so it must not be used
    obs = [Obstacle.static(1, 1.0, 0.0, 0.5)]
    raw = np.array([[0.0, 0.0], [0.2, 0.6], [0.5, 0.75], [1.0, 0.78], [1.5, 0.75], [1.8, 0.6], [2.0, 0.0]])
    sm = smooth_path(raw, obs, PC.speed)
    if sm is not None:
        assert min_clearance(sm, polyline_times(sm, PC.speed), obs) >= 0.0


# ---- resampling ---------------------------------------------------------------------------------------------
def test_resample_spacing_heading_clamp_and_goal():
    dt, w_max, speed = CFG.control.dt, CFG.robot.w_max, PC.speed
    poly = np.array([[0.0, 0.0], [1.0, 0.0], [1.0, 1.0]])        # a 90° corner
    pts = resample_path(poly, 0.0, speed, dt, w_max)
    steps = np.hypot(*np.diff(pts[:, :2], axis=0).T)
    assert np.all(steps[:-1] == pytest.approx(speed * dt))
    assert steps[-1] <= speed * dt + 1e-9
    dth = np.abs(np.angle(np.exp(1j * np.diff(pts[:-1, 2]))))
    assert dth.max() <= w_max * dt + 1e-9
    np.testing.assert_allclose(pts[:, 4], np.arange(len(pts)) * dt)
    assert pts[-1, 0] == 1.0 and pts[-1, 1] == 1.0 and pts[-1, 3] == 0.0
    assert np.all(pts[1:-1, 3] == speed)


def test_resample_turns_in_place_when_facing_away():
    dt, w_max, speed = CFG.control.dt, CFG.robot.w_max, PC.speed
    pts = resample_path(np.array([[0.0, 0.0], [2.0, 0.0]]), math.pi, speed, dt, w_max)
    in_place = np.flatnonzero((pts[:, 3] == 0.0) & (np.hypot(pts[:, 0], pts[:, 1]) < 1e-12))
    assert len(in_place) >= int(math.radians(170) / (0.5 * w_max * dt))
    dth = np.abs(np.angle(np.exp(1j * np.diff(pts[in_place, 2]))))
    assert dth.max() <= 0.5 * w_max * dt + 1e-9
    moving = pts[in_place[-1] + 1:]
    assert abs(math.remainder(moving[0, 2], 2 * math.pi)) < math.radians(10) + 1e-9


# ---- planner -------------------------------------------------------------------------------------------------
def test_planner_straight_goal_reached_and_no_path():
    pl = Planner(CFG)
    out = pl.update((0.0, 0.0, 0.0), [], 0.0)
    assert out.status == "straight"
    fields = out.path_fields()
    m.Path(header=hdr(), **fields)                                 # valid message
    assert pl.update((2.95, 1.02, 0.3), [], 1.0).status == "goal_reached"
    # goal inside an obstacle: nothing is free, nothing is published
    blocked = [Obstacle.static(1, 3.0, 1.0, 0.5)]
    out = Planner(cfg_with(max_iter=100)).update((0.0, 0.0, 0.0), blocked, 0.0)
    assert out.status == "no_path" and len(out.points) == 0


def test_goal_reached_is_latched_for_estimate_noise_only():
    """no_detections at 0.5 m/s: the robot passed within arrive_tolerance at speed and braked 0.33 m beyond; a
    latch of twice the tolerance then called it arrived 0.17 m off by its estimate, 0.20 m off in truth.  The
    latch holds for X_V noise (ARRIVE_LATCH) only: further off, the robot is brought back."""
    from services.planning.planner import ARRIVE_LATCH
    tol = CFG.planning.arrive_tolerance
    pl = Planner(CFG)
    assert pl.update((3.0 - 0.9 * tol, 1.0, 0.0), [], 0.0).status == "goal_reached"
    assert pl.update((3.0 + tol + 0.5 * ARRIVE_LATCH, 1.0, 0.0), [], 1.0).status == "goal_reached"   # noise
    assert pl.update((3.0 + tol + 2 * ARRIVE_LATCH, 1.0, 0.0), [], 2.0).status != "goal_reached"    # overshot
    assert pl.update((3.0 + tol + 0.5 * ARRIVE_LATCH, 1.0, 0.0), [], 3.0).status != "goal_reached"  # unlatched


def planned_static_layout():
    """The static_objects markers, a planner and its first plan (PRRT*: the straight line is blocked)."""
    obs = static_layout()
    pl = Planner(CFG)
    first = pl.update((0.0, 0.0, 0.0), obs, 0.0)
    assert first.status == "rrt"
    return obs, pl, first


def test_planner_holds_the_previous_plan_and_drops_it_when_it_collides():
    obs, pl, first = planned_static_layout()
    # a new cycle from a point along the plan: the next plan is not 10 % faster -> the same route is kept
    p = first.points[8]
    second = pl.update((p[0], p[1], p[2]), obs, 2.0)
    assert second.status == "rrt"
    np.testing.assert_allclose(second.points[1:, :2], first.points[9:, :2])
    # the message says so: a kept plan starts at the robot's position with the plan's heading, not the robot's
    assert not first.kept and second.kept and not first.budget_cut and not second.budget_cut
    # the planner fails (no iterations left) but the old plan is still free -> hold
    pl.prrt.cfg = cfg_with(max_iter=10, time_budget=1e-9).planning
    third = pl.update((p[0], p[1], p[2]), obs, 3.0)
    assert third.status == "hold" and len(third.points) > 2
    assert third.kept and third.budget_cut and third.path_fields()["budget_cut"]     # the budget ended the search
    # an obstacle appears on the held plan -> it must not be kept
    q = third.points[len(third.points) // 2]
    fourth = pl.update((p[0], p[1], p[2]), obs + [Obstacle.static(9, q[0], q[1], 0.5)], 4.0)
    assert fourth.status == "no_path" and len(fourth.points) == 0


def test_robot_inside_a_safety_radius_may_only_move_away():
    # estimation noise put the robot 0.4 m from an object whose safety radius is 0.5 m
    ob = Obstacle.static(1, 0.4, 0.0, 0.5)
    pl = Planner(cfg_with(goal=(-1.5, 0.0), work_area=(-2.0, 1.0, -1.0, 1.0)))
    out = pl.update((0.0, 0.0, math.pi), [ob], 0.0)
    assert out.status == "straight"                           # away from it: allowed
    d = np.hypot(out.points[:, 0] - 0.4, out.points[:, 1])
    assert np.all(np.diff(d) >= -1e-9)
    # towards it: not allowed (the distance would shrink below the current 0.4 m)
    out = Planner(cfg_with(goal=(1.5, 0.0), max_iter=100)).update((0.0, 0.0, 0.0), [ob], 0.0)
    if len(out.points):
        d = np.hypot(out.points[:, 0] - 0.4, out.points[:, 1])
        assert d.min() >= 0.4 - 0.01


def test_robot_inside_a_circle_facing_it_turns_in_place_and_backs_out_round_it():
    # seen on a narrow-passage layout: the robot, on a fallback plan, ended 0.36 m from a pole whose safety
    # radius is 0.47 m, facing past it; the resampler rounded the first corner towards the pole, escape mode
    # refused every plan, and the robot stood there for good ("blocked")
    pole = (0.9, 0.35)
    ob = Obstacle.static(3, *pole, 0.47)
    start = (0.62, 0.13)
    d0 = math.hypot(start[0] - pole[0], start[1] - pole[1])
    for heading in (1.74, 1.2, 0.67, -0.3):                  # past the pole, at it, straight at it, beside it
        pl = Planner(cfg_with(goal=(2.5, 0.6), work_area=(0.0, 3.0, -1.0, 1.0)), np.random.default_rng(0))
        out = pl.update((*start, heading), [ob], 0.0)
        assert out.status in ("straight", "rrt") and not out.evasive, heading
        d = np.hypot(out.points[:, 0] - pole[0], out.points[:, 1] - pole[1])
        assert d.min() >= d0 - 2e-3, (heading, d.min() - d0)


def test_resample_turns_in_place_to_within_a_tolerance_below_one_step():
    pts = resample_path(np.array([[0.0, 0.0], [0.0, 1.0]]), 0.0, 0.25, 0.25, 1.0,
                        align_threshold=math.radians(0.5), align_tolerance=math.radians(0.5))
    turning = pts[pts[:, 3] == 0.0][:-1]
    assert np.allclose(turning[:, :2], 0.0)
    assert abs(turning[-1, 2] - math.pi / 2) <= math.radians(0.5)
    assert np.all(np.abs(np.diff(turning[:, 2])) <= 0.5 * 1.0 * 0.25 + 1e-12)  # never more than a step


def test_search_goes_on_past_max_iter_while_nothing_reaches_the_goal():
    # a 0.25-m gap in a wall of circles across the work area: 80 iterations rarely find it
    wall = [Obstacle.static(i, 1.5, y, 0.25) for i, y in enumerate(np.arange(-1.0, 1.01, 0.5)) if abs(y) > 0.3]
    found_short = found_long = 0
    for seed in range(8):
        short = PRRTStar(cfg_with(max_iter=80, max_iter_unfound=80, time_budget=5.0).planning,
                         np.random.default_rng(seed)).plan((0.0, 0.0), 0.0, (3.0, 0.0), wall)
        long = PRRTStar(cfg_with(max_iter=80, max_iter_unfound=3000, time_budget=5.0).planning,
                        np.random.default_rng(seed)).plan((0.0, 0.0), 0.0, (3.0, 0.0), wall)
        assert short.iterations == 80
        found_short += short.found
        found_long += long.found
        if long.found:
            assert min_clearance(long.path, polyline_times(long.path, PC.speed), wall) >= 0.0
            assert long.iterations < 3000                      # it stops soon after the goal region is reached
    assert found_long == 8 and found_short < found_long


def test_planning_service_publishes_paths_over_zenoh():
    import time
    from services.planning import service
    from tests.harness import in_process_service

    cfg = cfg_with(dt=0.3)
    paths = []
    with in_process_service("planning", service.run, cfg) as (test, start):
        test.subscribe("path", paths.append)
        start()
        time.sleep(0.8)                                        # no x_v yet -> no_state
        xv, mo = test.publisher("x_v"), test.publisher("map_obj")
        t_end = time.time() + 2.0
        while time.time() < t_end:
            xv.publish(x=0.0, y=0.0, theta=0.0, v=0.0, w=0.0)
            mo.publish(objects=[m.MappedObject(id=4, x=1.5, y=0.5, first_seen=0, last_seen=1, n_obs=2)])
            time.sleep(0.05)
    statuses = [p.status for p in paths]
    assert "no_state" in statuses
    planned = [p for p in paths if p.status == "rrt"]
    assert planned, statuses
    p = planned[-1]
    assert p.obstacles and p.obstacles[0].id == 4 and p.obstacles[0].radius == PC.safety_radius_object
    xy = np.array([[q.x, q.y] for q in p.points])
    assert np.hypot(xy[:, 0] - 1.5, xy[:, 1] - 0.5).min() >= PC.safety_radius_object


# ---- exact collision checks --------------------------------------------------------------------------------
def test_exact_segment_check_agrees_with_fine_sampling():
    """ObstacleSet.segment_clearance (closed form) vs 20 000 samples per segment, with static and moving
    obstacles, zero-duration segments and segments that start before / end after a trajectory's span."""
    from services.planning.obstacles import ObstacleSet
    rng = np.random.default_rng(7)
    worst = 0.0
    for trial in range(200):
        tt = np.concatenate([[0.0], np.sort(rng.uniform(0.1, 5.0, rng.integers(1, 5)))])
        mover = Obstacle(id=1, radius=0.3, t=tt, x=rng.uniform(-1, 1, len(tt)), y=rng.uniform(-1, 1, len(tt)))
        obs = ObstacleSet([mover, Obstacle.static(2, *rng.uniform(-1, 1, 2), 0.2)])
        a, b = rng.uniform(-1, 1, 2), rng.uniform(-1, 1, 2)
        ta = rng.uniform(0, 4)
        tb = ta + (rng.uniform(0, 3) if trial % 5 else 0.0)
        exact = obs.segment_clearance(np.array([complex(*a)]), np.array([complex(*b)]), ta, tb)[0]
        u = np.linspace(0.0, 1.0, 20001)
        sampled = obs.clearance(a[0] + u * (b[0] - a[0]), a[1] + u * (b[1] - a[1]), ta + u * (tb - ta)).min()
        assert exact <= sampled + 1e-9                       # never optimistic
        worst = max(worst, sampled - exact)
    assert worst < 1e-3                                      # and not pessimistic either


def test_a_chord_through_a_circle_between_two_edge_points_collides():
    # both ends 0.2 m apart and outside the circle, the middle 5 mm inside: a check at the edge's points only
    # (the original's path_resolution = expand_dis = 0.2) misses it
    from services.planning.obstacles import path_collides
    r = 0.5
    y = 0.495
    ob = [Obstacle.static(1, 0.0, 0.0, r)]
    edge = np.array([[-0.1, y], [0.1, y]])
    assert np.hypot(*edge.T).min() > r                          # both ends outside
    assert path_collides(edge, [0.0, 0.8], ob)
    # a very fast person crossing the robot's segment between two 5 cm samples is caught as well
    fast = Obstacle(id=2, radius=0.3, t=[0.0, 4.0], x=[0.5, 0.5], y=[-20.0, 20.0], label="person")
    assert path_collides(np.array([[0.0, 0.0], [1.0, 0.0]]), [0.0, 4.0], [fast])


# ---- bugs of the original (original-system.md §f) that must not come back ---------------------------------
def test_bug_f3_each_object_is_interpolated_at_its_own_time_not_a_global_nearest_time():
    """§f.3: the original chose, for each check time, the obstacles whose time stamp is globally nearest.
    Here a static object sits on the line (robot there at t = 4 s) and a far-away person has trajectory
    stamps up to 8 s: a global nearest-time selection at t = 4 s sees only the person and calls the line
    free.  And a person crossing the line between two sparse stamps must be taken where it is then."""
    start, goal = (0.0, 0.0), (3.0, 0.0)
    t_arrive = 1.0 / PC.speed                                    # at x = 1 after 4 s
    on_line = Obstacle.static(1, 1.0, 0.0, PC.safety_radius_object)
    t = np.arange(0.0, 8.01, 1.0)
    far = Obstacle(id=2, radius=PC.safety_radius_person, t=t, x=np.full_like(t, -3.0), y=np.full_like(t, 2.0),
                   label="person")
    assert straight_line_collides(start, goal, [on_line, far], PC.speed)
    out = Planner(cfg_with(goal=goal, work_area=(0.0, 3.0, -1.2, 1.2))).update((0.0, 0.0, 0.0), [on_line, far], 0.0)
    assert out.status == "rrt"
    assert min_clearance(out.points[:, :2], out.points[:, 4], [on_line, far]) >= 0.0
    # crossing at x = 0.5: stamps at 0 s (y = -2) and 4 s (y = +2); it is on the line at 2 s, when the robot
    # is there.  The nearest stamp (0 s or 4 s) puts it 2 m away.
    crosser = Obstacle(id=3, radius=PC.safety_radius_person, t=[0.0, 4.0], x=[0.5, 0.5], y=[-2.0, 2.0],
                       label="person")
    assert straight_line_collides(start, goal, [crosser], PC.speed)
    # ... and not when the robot comes 3 s later (it has left by then)
    assert not straight_line_collides(start, goal, [crosser], PC.speed, t0=3.0)
    assert t_arrive == pytest.approx(4.0)


def test_bug_f5_mapped_objects_are_valid_at_every_time_whatever_their_id():
    """§f.5: the original put the map id into the time field, so object k counted only near t = k s.  Here
    ids 2, 7 and 40 sit on the way; every path keeps clear of all three at all times, and the published
    obstacles carry t = 0 (valid from now on), not the id."""
    mo = m.MapObj(header=hdr(), objects=[
        m.MappedObject(id=i, x=x, y=y, label="object", first_seen=0, last_seen=10, n_obs=5)
        for i, (x, y) in zip((2, 7, 40), ((0.9, 0.30), (1.6, 0.53), (2.3, 0.77)))])
    obs = obstacles_from_map_obj(mo, PC)
    for ob in obs:
        assert ob.is_static and list(ob.t) == [0.0]
    # a person's prediction makes times matter (a t_obj with stamps 0..2 s)
    person = Obstacle(id=9, radius=PC.safety_radius_person, t=[0.0, 1.0, 2.0], x=[1.0, 1.0, 1.0],
                      y=[-1.6, -1.7, -1.8], label="person")
    out = Planner(CFG).update((0.0, 0.0, 0.0), merge_obstacles(obs, [person]), 0.0)
    assert out.status == "rrt"
    assert min_clearance(out.points[:, :2], out.points[:, 4], obs + [person]) >= 0.0
    published = [o for o in out.path_fields()["obstacles"] if o.id in (2, 7, 40)]
    assert sorted(o.id for o in published) == [2, 7, 40] and all(o.t == 0.0 for o in published)


def test_bug_f4_straight_line_is_a_segment_timed_by_distance_over_speed():
    """§f.4: the original tested the infinite line through start and goal and timed its 20 points by
    i·Δt_control.  An object just beyond the goal on the line's extension must not block it, and a person
    crossing where the robot will be at distance / speed must.  (Beyond the reach of the app's ultrasonic stop
    from the goal: nearer, the robot arriving facing it would be stopped short, services/planning/ultrasonic.py.)"""
    start, goal = (0.0, 0.0), (3.0, 0.0)
    beyond = Obstacle.static(1, 4.0, 0.0, PC.safety_radius_object)
    assert not straight_line_collides(start, goal, [beyond], PC.speed)
    out = Planner(cfg_with(goal=goal)).update((0.0, 0.0, 0.0), [beyond], 0.0)
    assert out.status == "straight"
    # the robot reaches x = 1.5 at 6 s: a person walking through there then blocks the line
    assert straight_line_collides(start, goal, [crossing(1.5 / PC.speed, x_cross=1.5)], PC.speed)
    # a person standing at x = 2.05 only from 2.5 s to 3.5 s (the robot is at x < 0.9 then) does not; the
    # original timed point 13 of 20 (x = 2.05) by 13 · Δt_control = 3.25 s and would have seen it there
    visitor = Obstacle(id=6, radius=PC.safety_radius_person, t=[0.0, 2.4, 2.5, 3.5, 3.6],
                       x=[2.05] * 5, y=[10.0, 10.0, 0.0, 0.0, 10.0], label="person")
    assert 13 * CFG.control.dt == pytest.approx(3.25)
    assert not straight_line_collides(start, goal, [visitor], PC.speed)


def test_bug_turn_limit_absolute_clamp_would_never_reach_a_goal_to_the_side():
    """§c.4 step 6.3: the original clamped the absolute heading of each edge to ±ψ_max.  A goal straight to
    the robot's left behind an object needs headings near π/2: with an absolute clamp no edge ever moves
    left of ±0.8 rad and there is no path.  The relative limit finds one, and no tree edge turns more
    than ψ_max relative to its parent."""
    goal = (0.0, 3.0)
    obs = [Obstacle.static(1, 0.0, 1.5, PC.safety_radius_object)]
    pc = cfg_with(goal=goal, work_area=(-1.5, 1.5, -0.3, 3.3)).planning
    res = PRRTStar(pc).plan((0.0, 0.0), math.pi / 2, goal, obs)
    assert res.found
    assert min_clearance(res.path, polyline_times(res.path, PC.speed), obs) >= 0.0
    xy, par = res.tree_xy, res.tree_parent
    head = np.arctan2(xy[1:, 1] - xy[par[1:], 1], xy[1:, 0] - xy[par[1:], 0])
    parent_head = np.where(par[1:] == 0, math.pi / 2, np.concatenate([[math.pi / 2], head])[par[1:]])
    assert np.abs(np.angle(np.exp(1j * (head - parent_head)))).max() <= pc.psi_max + 1e-6
    assert np.abs(head).max() > pc.psi_max + 0.5


def test_bug_f2_smoothing_rotation_in_radians_on_a_path_straight_up():
    """§f.2: rotating by goal_angle *degrees* (1.57° for a path along +y) leaves x nearly constant, so the
    spline y(x) cannot be fitted; in radians the path lies along x and is smoothed."""
    goal = np.array([0.0, 2.0])
    yy = np.linspace(0.0, 2.0, 12)
    zig = np.column_stack([0.03 * np.sin(np.arange(12) * 2.3), yy])
    zig[0], zig[-1] = 0.0, goal
    sm = smooth_path(zig, [], PC.speed)
    assert sm is not None
    assert np.all(np.diff(sm[:, 1]) > 0) and np.abs(sm[:, 0]).max() < 0.03
    assert np.allclose(sm[-1], goal)
    bad = _rotate(zig, -math.radians(math.pi / 2))             # what the degree bug does
    assert np.sum(np.diff(bad[:, 0]) <= 1e-6) >= 3              # x not increasing: points would be dropped


# ---- optimality ---------------------------------------------------------------------------------------------
def tangent_arc_tangent(d, r):
    """Shortest path between two points at distance d on opposite sides of a circle of radius r centred on
    the segment between them, both d/2 from the centre: two tangents and the arc between them."""
    h = d / 2
    return 2 * math.sqrt(h * h - r * r) + r * (math.pi - 2 * math.acos(r / h))


def test_prrt_star_is_within_a_few_percent_of_the_optimum_around_one_circle():
    r = PC.safety_radius_object
    opt = tangent_arc_tangent(3.0, r)                      # 3.168 m for r = 0.5
    lengths = []
    for seed in range(5):
        cfg = cfg_with(goal=(3.0, 0.0), work_area=(0.0, 3.0, -1.2, 1.2), seed=seed)
        pl = Planner(cfg)
        obs = [Obstacle.static(1, 1.5, 0.0, r)]
        out = pl.update((0.0, 0.0, 0.0), obs, 0.0)
        assert out.status == "rrt"
        assert min_clearance(out.points[:, :2], out.points[:, 4], obs) >= 0.0
        L = float(np.sum(np.hypot(*np.diff(out.points[:, :2], axis=0).T)))
        assert L >= opt - 1e-6                             # nothing shorter exists (else it cut the circle)
        assert L <= 1.06 * opt, (seed, L, opt)
        lengths.append(L)
    assert np.mean(lengths) <= 1.035 * opt, (lengths, opt)


def test_prrt_star_in_an_empty_layout_gives_the_straight_line():
    # the planner takes the straight line itself; PRRT* alone (forced) gets within 2 % of it as well
    out = Planner(CFG).update((0.0, 0.0, 0.0), [], 0.0)
    assert out.status == "straight"
    L = float(np.sum(np.hypot(*np.diff(out.points[:, :2], axis=0).T)))
    assert L == pytest.approx(math.hypot(3.0, 1.0), rel=1e-3)          # heading 0 -> 0.32 rad: one clamped turn
    lateral = np.abs(out.points[:, 0] * 1.0 - out.points[:, 1] * 3.0) / math.hypot(3.0, 1.0)
    assert lateral.max() < 0.02
    for seed in range(3):
        res = PRRTStar(cfg_with(seed=seed).planning).plan((0.0, 0.0), math.atan2(1.0, 3.0), PC.goal, [])
        assert res.found
        L = float(np.sum(np.hypot(*np.diff(res.best, axis=0).T)))
        assert math.hypot(3.0, 1.0) - 1e-9 <= L <= 1.02 * math.hypot(3.0, 1.0), (seed, L)


# ---- anytime, no path, control --------------------------------------------------------------------------------
def test_time_budget_stops_the_search_early_and_keeps_the_best_so_far():
    obs = static_layout()
    full = PRRTStar(PC).plan((0.0, 0.0), 0.0, PC.goal, obs)
    assert full.iterations == PC.max_iter
    short = PRRTStar(cfg_with(time_budget=1e-4).planning).plan((0.0, 0.0), 0.0, PC.goal, obs)
    assert short.iterations < PC.max_iter
    assert short.n_nodes <= full.n_nodes
    if short.found:                                          # whatever it returns is still collision-free
        assert min_clearance(short.path, polyline_times(short.path, PC.speed), obs) >= 0.0


def test_no_path_is_published_empty_and_control_stops_on_it():
    from services.control.controller import Controller
    obs = static_layout()
    pl, ctl = Planner(CFG), Controller(CFG)
    first = pl.update((0.0, 0.0, 0.0), obs, 0.0)
    assert first.status == "rrt"
    xv = m.XV(header=hdr(0.0), x=0.0, y=0.0, theta=0.0, v=0.0, w=0.0)
    drive = ctl.update(m.Path(header=hdr(0.0), **first.path_fields()), 0.0, xv, 0.0)
    assert drive.status in ("ok", "solver_fallback")
    # the goal gets blocked (a person stands on it): no plan, no hold through the person
    blocker = Obstacle.static(9, PC.goal[0], PC.goal[1], PC.safety_radius_person, "person")
    out = Planner(cfg_with(max_iter=100)).update((0.0, 0.0, 0.0), obs + [blocker], 0.9)
    assert out.status == "no_path" and len(out.points) == 0
    out = pl.update((0.0, 0.0, 0.0), obs + [blocker], 0.9)
    assert out.status == "no_path" and len(out.points) == 0     # the held plan ends in the person: dropped
    msg = m.Path(header=hdr(0.9), **out.path_fields())
    msg = m.decode(m.encode(msg), m.Path)
    assert msg.status == "no_path" and msg.points == []
    stop = ctl.update(msg, 0.0, xv, 0.0)
    assert stop.status == "stop_no_path" and stop.v == 0.0 and stop.w == 0.0


def test_held_plan_is_dropped_when_a_prediction_crosses_it_later():
    """Hold keeps the previous plan only while it is collision-free *at the predicted times*."""
    obs = static_layout()
    pl = Planner(CFG)
    first = pl.update((0.0, 0.0, 0.0), obs, 0.0)
    assert first.status == "rrt"
    pl.prrt.cfg = cfg_with(max_iter=10, time_budget=1e-9).planning       # the search finds nothing now
    k = len(first.points) * 2 // 3
    q = first.points[k]
    t_there = q[4]
    # a person who will stand on the plan's point k exactly when the robot gets there, and far away before
    walker = Obstacle(id=8, radius=PC.safety_radius_person, t=[0.0, t_there, t_there + 5],
                      x=[q[0] + 4.0, q[0], q[0]], y=[q[1], q[1], q[1]], label="person")
    assert pl.update((0.0, 0.0, 0.0), obs, 0.5).status == "hold"
    out = pl.update((0.0, 0.0, 0.0), obs + [walker], 1.0)
    assert out.status == "no_path" and len(out.points) == 0
    # the same person arriving there long after the robot has passed does not drop it
    pl2 = Planner(CFG)
    pl2.update((0.0, 0.0, 0.0), obs, 0.0)
    pl2.prrt.cfg = pl.prrt.cfg
    late = Obstacle(id=8, radius=PC.safety_radius_person, t=[0.0, t_there + 30, t_there + 35],
                    x=[q[0] + 4.0, q[0], q[0]], y=[q[1], q[1], q[1]], label="person")
    assert pl2.update((0.0, 0.0, 0.0), obs + [late], 1.0).status == "hold"


def test_prrt_star_grows_around_a_predicted_person_not_through_it():
    """The tree's edges are checked against each moving obstacle at the edge's own times: a person walking
    slowly across the straight line must be passed (a tree grown through it would leave no free branch)."""
    t = np.arange(0.0, 2.0 + 1e-9, 0.5)         # 2 s of prediction, then he stands
    person = Obstacle(id=4, radius=PC.safety_radius_person, t=t, x=1.5 + 0.0 * t, y=0.45 - 0.1 * t,
                      label="person")
    for seed in range(3):
        res = PRRTStar(cfg_with(seed=seed).planning).plan((0.0, 0.0), 0.0, PC.goal, [person])
        assert res.found, seed
        assert min_clearance(res.path, polyline_times(res.path, PC.speed), [person]) >= 0.0
        # the tree is not a straight shot through the person's place: most nodes keep clear of where it
        # is at their own arrival time
        xy, par = res.tree_xy, res.tree_parent
        times = np.zeros(len(xy))
        for i in range(1, len(xy)):
            times[i] = times[par[i]] + math.hypot(*(xy[i] - xy[par[i]])) / PC.speed
        px, py = person.position(times)
        inside = np.mean(np.hypot(xy[:, 0] - px, xy[:, 1] - py) < person.radius)
        assert inside < 0.04, inside             # (rewiring makes some subtrees earlier afterwards)


def test_planner_switches_to_a_new_plan_that_is_clearly_faster():
    """Hysteresis: the previous plan is kept unless the new one is `improvement` (10 %) faster; here the
    big obstacle that forced a wide detour is gone, so the new, much shorter plan replaces it."""
    obs = static_layout()
    pl = Planner(cfg_with(work_area=(0.0, 3.0, -2.0, 1.0)))
    big = Obstacle.static(7, 1.6, 0.2, 1.0)
    detour = pl.update((0.0, 0.0, 0.0), obs + [big], 0.0)
    assert detour.status == "rrt"
    out = pl.update((0.0, 0.0, 0.0), obs, 0.9)
    assert out.status == "rrt"
    assert out.duration < (1.0 - PC.improvement) * (detour.duration - 0.9)
    assert min_clearance(out.points[:, :2], out.points[:, 4], obs) >= 0.0


def test_a_predicted_persons_circle_grows_with_its_uncertainty():
    """sigma in t_obj widens a person's safety circle point by point (capped), not an object's; the exact
    check uses the larger radius of each piece, and PRRT*'s per-edge check agrees with ObstacleSet."""
    from services.planning.obstacles import ObstacleSet
    from services.planning.prrt_star import _moving_free
    cfg = cfg_with(sigma_scale=2.0, person_radius_max=1.0).planning
    pts = [m.TrajPoint(x=1.0 + 0.1 * k, y=0.0, t=float(k), sigma=0.1 * k) for k in range(5)]
    msg = m.TObj(header=hdr(10.0), trajectories=[m.Trajectory(id=1, label="person", points=pts),
                                                 m.Trajectory(id=2, label="object", points=pts)])
    person, obj = obstacles_from_t_obj(msg, cfg, 10.0)
    assert person.radius_at([0.0, 1.0, 2.0, 4.0]) == pytest.approx([0.6, 0.8, 1.0, 1.0])   # capped at 1.0
    assert obj.radius_at([0.0, 2.0]) == pytest.approx([0.5, 0.5])
    # a robot standing 0.9 m from the person's path: clear of the base radius, not of the grown one
    obs = ObstacleSet([person])
    a = complex(1.2, 0.9)
    assert obs.segment_clearance(np.array([a]), np.array([a]), 0.0, 0.0)[0] > 0.0       # at t = 0 (r 0.6)
    assert obs.segment_clearance(np.array([a]), np.array([a]), 3.0, 3.0)[0] < 0.0       # at t = 3 (r 1.0)
    rng = np.random.default_rng(5)
    traj = [(tt.tolist(), oz.tolist(), r.tolist()) for tt, oz, r in obs.dynamic]
    for _ in range(300):
        p, q = complex(*rng.uniform(0, 2.5, 2)), complex(*rng.uniform(-1, 1, 2))
        ta = rng.uniform(0, 4)
        tb = ta + rng.uniform(0, 2)
        exact = obs.segment_clearance(np.array([p]), np.array([q]), ta, tb)[0]
        assert _moving_free(p, q, ta, tb, traj) == (exact > 0.0)
        u = np.linspace(0.0, 1.0, 4001)
        sampled = obs.clearance(p.real + u * (q - p).real, p.imag + u * (q - p).imag, ta + u * (tb - ta)).min()
        assert exact <= sampled + 1e-9                       # never optimistic


def test_a_kept_plan_never_sends_the_robot_back_to_a_point_it_has_passed():
    """Seen in about 1 static_objects run in 20: the robot, still finishing its previous (straight) plan, drifted
    7 cm past the new plan's third point.  Taking the closest point and moving it to the robot left the next
    point behind it; the plan's head then followed the robot while its tail stayed, and the MPC parked the
    robot.  The kept plan must always go on from the robot's projection onto the path."""
    pl = Planner(CFG)
    # the plan of that run (8.09 s): from (0.03, 0.0) down to the right, below object 1
    xs = np.array([0.033, 0.095, 0.152, 0.200, 0.238, 0.287, 0.344, 0.403, 0.462, 0.522, 0.581])
    ys = np.array([0.001, -0.010, -0.035, -0.074, -0.124, -0.163, -0.189, -0.208, -0.229, -0.250, -0.270])
    th = np.arctan2(np.gradient(ys), np.gradient(xs))
    P = np.column_stack([xs, ys, th, np.full(len(xs), 0.25), np.arange(len(xs)) * CFG.control.dt])
    pl._prev, pl._prev_stamp = P, 8.09
    step = PC.speed * CFG.control.dt
    from services.planning.obstacles import ObstacleSet
    free = ObstacleSet([])
    # the robot's poses at the next planning cycles of that run (it kept heading right, off the plan)
    n_left = len(P)
    for now, pose in [(8.99, (0.166, 0.030, 0.269)), (9.89, (0.281, 0.052, 0.04)), (10.79, (0.378, 0.033, -0.479)),
                      (11.69, (0.428, -0.003, -0.722))]:
        rest = pl._remaining_previous(pose, now, free)
        if rest is None:
            break                                  # off the plan: a new one is made, also fine
        # the first leg is at most a step plus the allowed offset, and the plan is used up as the robot goes
        # (the bug kept all of it: the head moved with the robot, the tail stayed); a turn on the spot back onto
        # the plan (the robot faces over KEPT_HEADING_MAX off it) comes first where needed
        ahead = rest[np.hypot(rest[:, 0] - pose[0], rest[:, 1] - pose[1]) > 1e-12]
        assert float(np.hypot(*(ahead[0, :2] - np.asarray(pose[:2])))) <= step + PC.max_offset
        assert len(ahead) < n_left
        n_left = len(ahead)
        # what the planner keeps to cut the next cycle's remaining path from is the plan made, not this copy
        pl._commit("hold", rest, (3.0, 1.0), now, [], 0, 0.0, fresh=False)
        assert pl._prev is P


def test_a_dead_end_among_markers_is_left_by_turning_round():
    """Seen in 1 static_objects run in 20: the robot went round marker 1 on the left, where the corridor to
    marker 2 turned out closed (marker 2 and the work area's edge); every direction within ψ_max of its
    heading was blocked, and the planner answered no_path for good.  It must plan a way back instead."""
    objs = [Obstacle.static(1, 0.86, 0.28, 0.5), Obstacle.static(2, 1.58, 0.53, 0.5),
            Obstacle.static(3, 2.27, 0.78, 0.5)]
    pose = (0.725, 0.87, -0.253)
    out = Planner(CFG).update(pose, objs, 0.0)
    assert out.status == "rrt" and len(out.points) > 2
    assert min_clearance(out.points[:, :2], out.points[:, 4], objs) > 0.0
    # it turns in place first (the first points share the robot's position)
    assert np.hypot(out.points[1, 0] - pose[0], out.points[1, 1] - pose[1]) < 1e-9
    # not with a person about: he moves on, so the robot waits rather than turning round
    with_person = objs + [Obstacle.static(4, 1.9, -0.9, 0.6, label="person")]
    assert Planner(CFG).update(pose, with_person, 0.0).status == "no_path"


def test_no_path_with_a_person_walking_at_the_robot_evades_instead_of_standing_in_his_way():
    """Step 5c: the goal's way is shut (a wall of static circles) and a person walks straight at the robot:
    standing still (no_path) would be walked into, so the planner moves the robot off his line."""
    pl = Planner(cfg_with(work_area=(-1.0, 3.0, -1.5, 1.5)))
    wall = [Obstacle.static(10 + k, 2.0, -1.5 + 0.5 * k, 0.5) for k in range(7)]       # x = 2, y -1.5..1.5
    t = np.arange(0.0, PC.horizon + 1e-9, 0.5)
    person = Obstacle(id=4, radius=PC.safety_radius_person, t=t, x=1.3 - 0.3 * t, y=np.zeros_like(t),
                      label="person")
    out = pl.update((0.0, 0.0, 0.0), wall + [person], now=0.0)
    assert out.status == "rrt" and out.evasive and len(out.points)
    assert out.path_fields()["evasive"] is True
    end = out.points[-1]
    # off his line: where it stands afterwards he passes at least 0.4 m further off than where it stood
    from services.planning.obstacles import ObstacleSet
    obs = ObstacleSet([person])
    tt = np.arange(0.0, PC.horizon + 1e-9, 0.25)
    still = np.min(obs.clearance(np.zeros_like(tt), np.zeros_like(tt), tt))
    after = tt[tt >= end[4]]
    moved = np.min(obs.clearance(np.full_like(after, end[0]), np.full_like(after, end[1]), after))
    assert still < -0.4 and moved > still + 0.4 and moved > -0.1
    assert abs(end[1]) > 0.2
    # without the person the same wall is just no_path (nothing to evade)
    assert Planner(cfg_with(work_area=(-1.0, 3.0, -1.5, 1.5))).update((0.0, 0.0, 0.0), wall, 0.0).status == "no_path"


def test_a_robot_standing_on_a_plan_that_moves_it_drops_the_plan_and_may_turn_in_place():
    """Step 0: a held plan the robot does not follow (the supervisor refuses the controller's approach to a
    marker) would hold it for good; after STUCK_AFTER s standing still the plan is dropped and replanned with
    a turn in place allowed."""
    from services.planning.planner import STUCK_AFTER
    pl = Planner(CFG)
    obs = static_layout()
    pose = (0.0, 0.0, 0.0)
    first = pl.update(pose, obs, 0.0)
    assert first.status in ("rrt", "straight") and pl.recoveries == 0
    t = 0.0
    while t < STUCK_AFTER + 1.0:
        t += CFG.planning.dt
        pl.update(pose, obs, t)
    assert pl.recoveries == 1
    # moving on resets the watch
    pl.update((0.2, 0.0, 0.0), obs, t + 0.9)
    assert pl.recoveries == 1


def test_the_stuck_watch_runs_only_on_a_plan_and_a_turn_in_place_is_moving():
    """A robot that stood without a plan, then got one that starts with a turn in place, was found stuck at
    once and the plan dropped, cycle after cycle (mixed_sizes_clear); a long turn on the spot is moving too."""
    from services.planning.planner import STUCK_AFTER
    pl = Planner(CFG)
    pose = np.array([0.0, 0.0, 0.0])
    t = 0.0
    while t < STUCK_AFTER + 1.0:                  # standing, no plan
        assert not pl._stuck(pose, t)
        t += CFG.planning.dt
    pl._prev = np.zeros((3, 5))                    # now a plan
    assert not pl._stuck(pose, t)
    for _ in range(10):                           # turning on the spot at 0.3 rad per cycle: never stuck
        t += CFG.planning.dt
        pose = pose + np.array([0.0, 0.0, 0.3])
        assert not pl._stuck(pose, t)
    t0 = t
    while t - t0 < STUCK_AFTER - 1e-9:            # then standing on it: stuck after STUCK_AFTER
        t += CFG.planning.dt
        stuck = pl._stuck(pose, t)
        assert stuck == (t - t0 >= STUCK_AFTER)
    t += CFG.planning.dt
    assert pl._stuck(pose, t)


def test_planning_says_when_predictions_stop_and_when_they_come_back(caplog):
    import logging

    from services.planning.service import ObstacleInputs
    cfg = config_from_dict({"prediction": {"active": True}})
    log = logging.getLogger("planning-test")
    inputs = ObstacleInputs(cfg, log)
    h = cfg.planning.horizon + cfg.planning.dt
    with caplog.at_level(logging.WARNING, logger="planning-test"):
        inputs.obstacles(0.0)
        inputs.obstacles(h - 0.1)                      # start-up: Prediction may not be up yet
        assert not inputs.prediction_stale and not caplog.records
        inputs.obstacles(h + 0.1)
        assert inputs.prediction_stale and "no t_obj for ever (Prediction stale or dead)" in caplog.text
        inputs.on_t_obj(m.TObj(header=m.Header(stamp=h + 0.5, seq=0, source="prediction", frame="world"),
                               trajectories=[]))
        inputs.obstacles(h + 0.6)
        assert not inputs.prediction_stale and "t_obj from Prediction again" in caplog.text
        inputs.obstacles(2 * h + 1.0)
        assert inputs.prediction_stale and caplog.text.count("stale or dead") == 2


def test_a_kept_plan_turns_the_robot_back_onto_it_when_it_faces_away():
    """Seen in CI (static_objects, ended blocked): the supervisor's look round turned the robot 0.85 rad off its
    plan, towards a marker in the ultrasonic zone; kept with its own headings, the controller turned and drove
    at once and the supervisor refused the drive.  Dropped instead, the next plan started up a dead end.  Beyond
    KEPT_HEADING_MAX the kept plan starts with a turn on the spot from the robot's heading, checked with the
    zone: a turn that sweeps the beam onto a near marker drops the plan."""
    from services.planning.obstacles import ObstacleSet
    from services.planning.planner import KEPT_HEADING_MAX
    from services.planning.resample import THETA, V
    from services.planning.ultrasonic import UltrasonicZone, ZoneSpec
    pl = Planner(CFG)
    xs = np.linspace(0.0, 2.0, 41)
    P = np.column_stack([xs, np.zeros_like(xs), np.zeros_like(xs), np.full(len(xs), PC.speed),
                         np.arange(len(xs)) * CFG.control.dt])
    pl._prev, pl._prev_stamp = P, 10.0
    free = ObstacleSet([])
    for off in (0.0, 0.9 * KEPT_HEADING_MAX, -0.9 * KEPT_HEADING_MAX, 1.1 * KEPT_HEADING_MAX, 0.85, -math.pi + 0.1):
        rest = pl._remaining_previous((0.3, 0.01, off), 10.5, free)
        assert rest is not None and rest[0, 0] == 0.3
        if abs(off) <= KEPT_HEADING_MAX:
            assert rest[1, 0] > 0.3 and rest[0, THETA] == 0.0
        else:                                   # turns on the spot from the robot's heading, the short way
            turn = rest[rest[:, V] == 0.0]
            assert turn[0, THETA] == pytest.approx(off) and np.all(turn[:, 0] == 0.3)
            assert np.all(np.abs(np.diff(turn[:, THETA])) <= 0.5 * CFG.robot.w_max * CFG.control.dt + 1e-9)
            assert np.all(np.abs(turn[:, THETA]) <= abs(off) + 1e-9)
            assert np.all(np.diff(rest[:, 4]) > 0)
    # a marker 0.75 m off at -0.55 rad (to the right): turning from 1.2 rad back to 0 is free (away from
    # it), turning from -1.2 rad back to 0 sweeps the beam over it: the plan is dropped
    ob = Obstacle.static(1, 0.3 + 0.75 * math.cos(-0.55), 0.01 + 0.75 * math.sin(-0.55), 0.34, "object", 0.37)
    for heading, kept in ((1.2, True), (-1.2, False)):
        pose = (0.3, 0.01, heading)
        zone = UltrasonicZone([ob], ZoneSpec.from_config(CFG), pose)
        rest = pl._remaining_previous(pose, 10.5, ObstacleSet([], zone=zone))
        assert (rest is not None) == kept, heading


def test_a_kept_plan_in_a_turn_on_the_spot_starts_from_the_heading_the_robot_has():
    """Seen in mixed_sizes_clear: a plan that starts with a turn on the spot (0.075 -> -0.785 rad), the robot
    turned to -0.109 by the next cycle; the rest kept the turn's point before the nearest heading (0.075, a
    heading the robot had left, facing an object just outside the ultrasonic stop) as its start, the zone blocked
    it and the plan was dropped.  The rest starts from the robot's heading and goes on with the turn beyond it."""
    from services.planning.obstacles import ObstacleSet
    from services.planning.resample import THETA, V
    pl = Planner(CFG)
    hs = np.arange(0.075, -0.785, -0.125)
    turn = np.column_stack([np.zeros((len(hs), 2)), hs, np.zeros(len(hs)), np.zeros(len(hs))])
    xs = np.linspace(0.0, 1.0, 21)[1:]
    drive = np.column_stack([xs * math.cos(-0.785), xs * math.sin(-0.785), np.full(len(xs), -0.785),
                             np.full(len(xs), PC.speed), np.zeros(len(xs))])
    P = np.vstack([turn, drive])
    P[:, 4] = np.arange(len(P)) * CFG.control.dt
    pl._prev, pl._prev_stamp = P, 10.0
    for heading in (-0.109, -0.05, 0.075, -0.4):
        rest = pl._remaining_previous((0.0, 0.0, heading), 10.9, ObstacleSet([]))
        assert rest is not None and rest[0, THETA] == heading and rest[0, V] == 0.0
        in_turn = rest[(rest[:, 0] == 0.0) & (rest[:, 1] == 0.0)]
        assert np.all(in_turn[1:, THETA] < heading) and np.all(np.diff(in_turn[:, THETA]) < 0)   # on, never back
        assert rest[-1, 0] == pytest.approx(P[-1, 0]) and np.all(np.diff(rest[:, 4]) > 0)
    # the turn's first heading has an object in the zone (to the left, near), the robot's heading has not: kept
    from services.planning.ultrasonic import UltrasonicZone, ZoneSpec
    spec = ZoneSpec.from_config(CFG)
    d = CFG.robot.footprint_radius + spec.reach + 0.08 - 0.05
    ob = Obstacle.static(1, d * math.cos(0.35), d * math.sin(0.35), 0.34, "object", CFG.robot.footprint_radius + 0.08)
    pose = (0.0, 0.0, -0.109)
    zone = UltrasonicZone([ob], spec, pose)
    blocked = zone.blocked(np.zeros(2), np.zeros(2), np.array([0.075, -0.109]))
    assert bool(blocked[0]) and not bool(blocked[1])
    assert pl._remaining_previous(pose, 10.9, ObstacleSet([], zone=zone)) is not None


def test_react_keeps_a_free_plan_and_replans_at_once_where_it_collides():
    """planning.react (issue 15): between two cycles, a new map or prediction re-checks the plan.  Still free:
    its rest, re-timed from now, goes out again (kept, the same status); blocked: a quick cycle runs at once
    and the plan goes round."""
    obs, pl, first = planned_static_layout()
    p = first.points[6]
    kept = pl.react((p[0], p[1], p[2]), obs, 1.5)
    assert kept is not None and kept.status == "rrt" and kept.kept and kept.iterations == 0
    np.testing.assert_allclose(kept.points[1:, :2], first.points[7:, :2])
    assert kept.points[0, 4] == 0.0 and np.all(np.diff(kept.points[:, 4]) > 0)      # re-timed from now
    # a person steps onto the rest of the plan: replanned now, round him
    q = first.points[len(first.points) * 2 // 3]
    person = Obstacle.static(9, q[0], q[1], PC.safety_radius_person)
    from services.planning.obstacles import ObstacleSet
    moved = pl.react((p[0], p[1], p[2]), obs + [person], 1.6)
    assert moved is not None and moved.status in ("rrt", "straight") and not moved.kept
    assert not pl.points_collide(moved.points, ObstacleSet(obs + [person]))


def test_react_after_an_evasion_or_without_a_path_replans_only_where_a_person_is_about():
    """An evasion (step 5c) is no plan to keep: the next new input re-judges it (a quick cycle: REACT_SEARCH_SHARE
    of the time budget); so does no_path with a person about, who walks on.  Among static objects only, no_path
    waits for the cycle (quick searches found and lost narrow fallback plans: goal_enclosed crept)."""
    from services.planning import planner as planner_module
    pl = Planner(cfg_with(max_iter=50, time_budget=0.5))
    wall = [Obstacle.static(20 + k, 1.0, y, 0.3) for k, y in enumerate(np.arange(-1.2, 1.3, 0.2))]
    assert pl.update((0.0, 0.0, 0.0), wall, 0.0).status == "no_path"
    assert pl.react((0.0, 0.0, 0.0), wall, 0.1) is None
    budgets = []
    real = pl.update
    pl.update = lambda *a, **kw: budgets.append(kw.get("time_budget")) or real(*a, **kw)
    walker = Obstacle(id=5, radius=PC.safety_radius_person, t=np.array([0.0, 10.0]), x=np.array([0.6, -4.4]),
                      y=np.array([0.0, 0.0]), label="person")               # at the robot, 0.6 m out, 0.5 m/s
    out = pl.react((0.0, 0.0, 0.0), wall + [walker], 0.2)
    assert budgets == [pytest.approx(planner_module.REACT_SEARCH_SHARE * 0.5)]
    assert out is not None and (out.evasive or out.status in ("no_path", "rrt")) and not out.kept   # the cycle ran
    if out.evasive:
        again = pl.react((0.0, 0.0, 0.0), wall + [walker], 0.3)
        assert again is not None and (again.evasive or again.status == "no_path") and not again.kept
