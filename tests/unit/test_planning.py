"""Path planning pillar: obstacles, straight line, PRRT*, smoothing, resampling, Planner hysteresis.

Clearance is checked here with an independent, finer checker (1 cm samples, own interpolation), not with
the planner's own collision code."""
from __future__ import annotations

import math

import numpy as np
import pytest

from common import messages as m
from common.config import config_from_dict, load_config
from common.scenario import load_scenario
from services.planning import (Obstacle, Planner, PRRTStar, merge_obstacles, obstacles_from_map_obj,
                               obstacles_from_p_obj, obstacles_from_t_obj, resample_path, smooth_path,
                               straight_line_collides)
from services.planning.prrt_star import _rotate, polyline_times

CFG = load_config()
PC = CFG.planning


def cfg_with(**planning):
    data = CFG.model_dump(mode="json")
    data["planning"].update(planning)
    return config_from_dict(data)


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
    cfg = cfg_with(max_iter=300, time_budget=5.0)
    pl = Planner(cfg)
    rng = np.random.default_rng(1234)
    found = 0
    for trial in range(100):
        obs = random_layout(rng)
        heading = rng.uniform(-0.5, 0.5)
        pl.reset()
        out = pl.update((0.0, 0.0, heading), obs, now=0.0)
        if out.status in ("straight", "rrt"):
            found += 1
            assert min_clearance(out.points[:, :2], out.points[:, 4], obs) >= 0.0, trial
            assert np.hypot(*(out.points[-1, :2] - PC.goal)) < 1e-9 and out.points[-1, 3] == 0.0
        else:
            assert out.status == "no_path" and len(out.points) == 0
        res = pl.last_prrt
        if out.status == "rrt" and res is not None and res.found:
            assert min_clearance(res.path, polyline_times(res.path, PC.speed), obs) >= 0.0, trial
            if res.smoothed is not None:
                assert min_clearance(res.smoothed, polyline_times(res.smoothed, PC.speed), obs) >= 0.0, trial
    assert found >= 60                     # most layouts are passable (some are blocked for real)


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


def test_planner_holds_the_previous_plan_and_drops_it_when_it_collides():
    obs = static_layout()
    pl = Planner(CFG)
    first = pl.update((0.0, 0.0, 0.0), obs, 0.0)
    assert first.status == "rrt"
    # a new cycle from a point along the plan: the next plan is not 10 % faster -> the same route is kept
    p = first.points[8]
    second = pl.update((p[0], p[1], p[2]), obs, 2.0)
    assert second.status == "rrt"
    np.testing.assert_allclose(second.points[1:, :2], first.points[9:, :2])
    # the planner fails (no iterations left) but the old plan is still free -> hold
    pl.prrt.cfg = cfg_with(max_iter=10, time_budget=1e-9).planning
    third = pl.update((p[0], p[1], p[2]), obs, 3.0)
    assert third.status == "hold" and len(third.points) > 2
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


def test_planning_service_publishes_paths_over_zenoh():
    import argparse
    import logging
    import socket
    import threading
    import time
    from common.bus import Bus, open_client, open_router
    from common.clock import Clock
    from common.service import ServiceContext
    from services.planning import service

    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        ep = f"tcp/127.0.0.1:{s.getsockname()[1]}"
    router = open_router(ep)
    clock, stop = Clock(), threading.Event()
    cfg = cfg_with(dt=0.3)
    bus = Bus(open_client(ep), cfg.namespace, "planning", clock)
    ctx = ServiceContext("planning", cfg, bus, clock, stop, logging.getLogger("planning"), argparse.Namespace())
    th = threading.Thread(target=service.run, args=(ctx,), daemon=True)
    test = Bus(open_client(ep), cfg.namespace, "test", clock)
    paths = []
    try:
        test.subscribe("path", paths.append)
        th.start()
        time.sleep(0.8)                                        # no x_v yet -> no_state
        xv, mo = test.publisher("x_v"), test.publisher("map_obj")
        t_end = time.time() + 2.0
        while time.time() < t_end:
            xv.publish(x=0.0, y=0.0, theta=0.0, v=0.0, w=0.0)
            mo.publish(objects=[m.MappedObject(id=4, x=1.5, y=0.5, first_seen=0, last_seen=1, n_obs=2)])
            time.sleep(0.05)
    finally:
        stop.set()
        th.join(5.0)
        test.close()
        bus.close()
        router.close()
    statuses = [p.status for p in paths]
    assert "no_state" in statuses
    planned = [p for p in paths if p.status == "rrt"]
    assert planned, statuses
    p = planned[-1]
    assert p.obstacles and p.obstacles[0].id == 4 and p.obstacles[0].radius == PC.safety_radius_object
    xy = np.array([[q.x, q.y] for q in p.points])
    assert np.hypot(xy[:, 0] - 1.5, xy[:, 1] - 0.5).min() >= PC.safety_radius_object
