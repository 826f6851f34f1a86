"""Planning recovery from no_path: a retry with the safety radii × fallback_radius_scale, and a goal that lies
inside a safety circle (the plan ends at the nearest free point of the goal region).

Clearance is checked with the independent 1 cm sampler of test_planning, not with the planner's own code."""
from __future__ import annotations

import logging
import math

import numpy as np

from services.planning import Obstacle, Planner
from tests.unit.test_planning import cfg_with, min_clearance

R = 0.5                       # the default object safety radius


def scaled(obs, s):
    return [Obstacle.static(o.id, float(o.x[0]), float(o.y[0]), o.radius * s) for o in obs]


def test_defaults_keep_the_reduced_radius_above_object_plus_footprint():
    pc = cfg_with().planning
    assert 0.0 < pc.fallback_radius_scale < 1.0
    # 0.5 m -> 0.4 m, still larger than object radius 0.12 + robot footprint 0.25
    assert pc.safety_radius_object * pc.fallback_radius_scale > 0.12 + 0.25


def test_a_gap_passable_only_with_the_reduced_radii_gives_a_straight_plan():
    # two objects 0.45 m either side of the line y = 0 in a corridor 1 m wide: the 0.5 m circles close it
    # (they overlap and reach the walls), the 0.4 m circles leave the line free with 5 cm to spare
    cfg = cfg_with(goal=(3.0, 0.0), work_area=(0.0, 3.0, -0.5, 0.5), max_iter=200)
    obs = [Obstacle.static(1, 1.5, 0.45, R), Obstacle.static(2, 1.5, -0.45, R)]
    s = cfg.planning.fallback_radius_scale
    out = Planner(cfg).update((0.0, 0.0, 0.0), obs, 0.0)
    assert out.status == "straight"
    assert min_clearance(out.points[:, :2], out.points[:, 4], scaled(obs, s)) >= 0.0
    assert min_clearance(out.points[:, :2], out.points[:, 4], obs) < 0.0        # the reduction was needed
    assert [o.radius for o in out.obstacles] == [R * s, R * s]                 # published as checked
    # with the fallback off the same layout has no path
    out = Planner(cfg_with(goal=(3.0, 0.0), work_area=(0.0, 3.0, -0.5, 0.5), max_iter=200,
                           fallback_radius_scale=1.0)).update((0.0, 0.0, 0.0), obs, 0.0)
    assert out.status == "no_path" and len(out.points) == 0


def wall(spacing):
    """Objects across the whole work area at x = 1.5, `spacing` apart, one on the straight line."""
    ys = np.arange(-2, 3) * spacing
    return [Obstacle.static(k + 1, 1.5, float(y), R) for k, y in enumerate(ys) if abs(y) < 1.0 + R]


def test_a_wall_with_gaps_only_for_the_reduced_radii_is_crossed_by_prrt_with_the_reduced_clearance(caplog):
    # 0.95 m apart: the 0.5 m circles overlap (blocked), the 0.4 m ones leave 15 cm gaps
    obs = wall(0.95)
    cfg = cfg_with(goal=(3.0, 0.0))
    s = cfg.planning.fallback_radius_scale
    pl = Planner(cfg)
    with caplog.at_level(logging.WARNING, logger="planning"):
        out = pl.update((0.0, 0.0, 0.0), obs, 0.0)
    assert out.status == "rrt" and pl.used_fallback
    assert any("reduced clearance" in r.getMessage() for r in caplog.records)
    pts = out.points
    assert np.hypot(*(pts[-1, :2] - (3.0, 0.0))) < 1e-9
    assert min_clearance(pts[:, :2], pts[:, 4], scaled(obs, s)) >= 0.0         # ≥ 0.4 m everywhere
    assert min_clearance(pts[:, :2], pts[:, 4], obs) < 0.0                     # through a gap
    assert np.all(pts[:, 0] >= -1e-9) and np.all(np.abs(pts[:, 1]) <= 1.0 + 1e-9)
    # the next cycle from a point along it: the fallback plan is kept (hysteresis at the reduced radii)
    p = pts[8]
    nxt = pl.update((p[0], p[1], p[2]), obs, 2.0)
    assert nxt.status == "rrt"
    assert min_clearance(nxt.points[:, :2], nxt.points[:, 4], scaled(obs, s)) >= 0.0


def test_a_wall_blocked_even_with_the_reduced_radii_gives_no_path():
    obs = wall(0.75)                            # 0.4 m circles 0.75 m apart still overlap
    out = Planner(cfg_with(goal=(3.0, 0.0), max_iter=300)).update((0.0, 0.0, 0.0), obs, 0.0)
    assert out.status == "no_path" and len(out.points) == 0


def test_goal_inside_a_safety_circle_plans_to_the_nearest_free_point_of_the_goal_region():
    # the object 0.35 m from the goal: the nearest point outside its circle (+ search margin) is 0.18 m away,
    # inside the 0.2 m goal region, so the plan keeps the full safety radius
    cfg = cfg_with(goal=(2.5, 0.0))
    pc = cfg.planning
    ob = Obstacle.static(1, 2.5, 0.35, R)
    pl = Planner(cfg)
    out = pl.update((0.0, 0.0, 0.0), [ob], 0.0)
    assert out.status in ("straight", "rrt") and not pl.used_fallback
    end = out.points[-1, :2]
    assert min_clearance(out.points[:, :2], out.points[:, 4], [ob]) >= 0.0
    d_goal = math.hypot(end[0] - 2.5, end[1])
    assert d_goal <= pc.goal_tolerance
    assert abs(d_goal - (R + pc.search_margin - 0.35)) < 0.01                # the nearest one, straight out
    assert (out.goal[0], out.goal[1]) == (2.5, 0.0)                          # the task's goal is published
    # the robot at that point: goal reached (though 0.2 m from the configured goal)
    assert pl.update((end[0] - 0.05, end[1], 0.0), [ob], 1.0).status == "goal_reached"


def test_goal_free_only_for_the_reduced_radius_uses_the_fallback():
    # 0.3 m from the goal: 0.23 m out for the full radius (beyond the goal region), 0.1 m for 0.4 m
    cfg = cfg_with(goal=(2.5, 0.0))
    s = cfg.planning.fallback_radius_scale
    ob = Obstacle.static(1, 2.5, 0.3, R)
    pl = Planner(cfg)
    out = pl.update((0.0, 0.0, 0.0), [ob], 0.0)
    assert out.status in ("straight", "rrt") and pl.used_fallback
    assert min_clearance(out.points[:, :2], out.points[:, 4], scaled([ob], s)) >= 0.0
    assert math.hypot(out.points[-1, 0] - 2.5, out.points[-1, 1]) <= cfg.planning.goal_tolerance


def test_a_blocked_goal_gives_no_path_and_says_so_at_most_once_per_second(caplog):
    ob = Obstacle.static(1, 2.5, 0.0, R)        # on the goal: no point of the goal region is free
    pl = Planner(cfg_with(goal=(2.5, 0.0), max_iter=100))
    with caplog.at_level(logging.WARNING, logger="planning"):
        outs = [pl.update((0.0, 0.0, 0.0), [ob], now) for now in (0.0, 0.5, 0.9, 1.2)]
    assert all(o.status == "no_path" and len(o.points) == 0 for o in outs)
    blocked = [r for r in caplog.records if "blocked" in r.getMessage()]
    assert len(blocked) == 2                    # at t = 0 and t = 1.2
