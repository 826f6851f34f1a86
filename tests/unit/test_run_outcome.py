"""Outcome of a run (pillars.system.artifacts.run_outcome) from synthetic truth and recordings: any collision is a
failure, an unbroken no_path at the end with the robot still is "blocked", and the live watch that ends a blocked
run early (pillars.system.run.BlockedWatch)."""
import numpy as np
import pytest
from pydantic import ValidationError

from common import messages as m
from pillars.cli import RUN_EXIT
from pillars.system.artifacts import (BLOCKED_WINDOW, OUTCOMES, PATH_GAP_MAX, RunSeries, RunSummary, Truth,
                                      blocked_status, body_clearances, load_summary, min_clearance, no_path_since,
                                      run_outcome)
from pillars.system.run import EARLY_STOP_AFTER, BlockedWatch

T0 = 100.0          # pipeline clock at the truth's t = 0
DT = 0.05           # the simulator's trace period


def _truth(duration=30.0, outcome="timeout", moving_until=20.0, collisions=(), objects=(), persons=(),
           distractors=(), x_end=1.0):
    """A robot that drives along y = 0 to x_end until `moving_until`, then stands still there."""
    t = np.arange(0.0, duration + 1e-9, DT)
    x = np.minimum(t / moving_until, 1.0) * x_end
    v = np.where(t < moving_until, x_end / moving_until, 0.0)
    n = len(t)
    return Truth.model_validate({
        "scenario": "synthetic", "goal": (3.0, 0.0), "outcome": outcome, "duration": float(t[-1]),
        "t0_pipeline": T0, "final_goal_distance": 3.0 - x_end, "footprint_radius": 0.25,
        "path_length": x_end, "collisions": list(collisions),
        "trace": {"t": list(t), "x": list(x), "y": [0.0] * n, "theta": [0.0] * n, "v": list(v), "w": [0.0] * n,
                  "v_cmd": list(v), "w_cmd": [0.0] * n},
        "objects": [{"x": ox, "y": oy, "radius": r} for ox, oy, r in objects],
        "persons": [{"start": (0, 0), "goal": (1, 1), "radius": 0.25,
                     "track": {"x": [px] * n, "y": [py] * n}} for px, py in persons],
        "distractors": [{"x": dx, "y": dy, "radius": r} for dx, dy, r in distractors]})


def _path(stamp, status):
    return m.Path(header=m.Header(stamp=stamp, seq=0, source="planning", frame="world"), status=status,
                  goal_x=3.0, goal_y=0.0, points=[])


def _series(*runs):
    """runs: (status, t_from, t_to) in the truth's time, one message per 0.9 s (planning.dt)."""
    return RunSeries(path=[_path(T0 + t, status) for status, a, b in runs for t in np.arange(a, b + 1e-9, 0.9)])


def _xv(stamp, v, w=0.0, valid=True):
    return m.XV(header=m.Header(stamp=stamp, seq=0, source="estimation", frame="world", valid=valid),
                x=0.0, y=0.0, theta=0.0, v=v, w=w)


def test_no_path_for_the_window_with_the_robot_still_is_blocked():
    f = run_outcome(_truth(), _series(("straight", 0, 21.5), ("no_path", 22.4, 30.0)))
    assert f.outcome == "blocked" and not f.goal_reached and f.collisions == 0 and f.still
    assert f.no_path_for == pytest.approx(30.0 - 22.4)
    assert f.final_goal_distance == pytest.approx(2.0)


def test_a_collision_fails_the_run_whatever_else_happened():
    hit = [{"kind": "object", "index": 0, "t": 5.0, "t_end": 5.5, "min_distance": -0.02}]
    f = run_outcome(_truth(outcome="goal_reached", collisions=hit), _series(("straight", 0, 30)))
    assert f.outcome == "failed" and f.goal_reached and f.collisions == 1    # the goal reached is still told
    blocked_but_hit = run_outcome(_truth(collisions=hit * 2), _series(("no_path", 0, 30)))
    assert blocked_but_hit.outcome == "failed" and blocked_but_hit.collisions == 2


def test_not_blocked_while_the_robot_still_moves():
    f = run_outcome(_truth(moving_until=40.0), _series(("no_path", 0, 30)))
    assert f.outcome == "timeout" and not f.still and f.no_path_for >= BLOCKED_WINDOW
    # turning in place is moving too
    tr = _truth()
    tr.trace.w[-5] = 0.3
    assert run_outcome(tr, _series(("no_path", 0, 30))).outcome == "timeout"


def test_no_path_shorter_than_the_window_or_broken_is_not_blocked():
    assert run_outcome(_truth(), _series(("rrt", 0, 26), ("no_path", 26.5, 30))).outcome == "timeout"
    # one plan in between breaks the run of no_path
    assert run_outcome(_truth(), _series(("no_path", 0, 27), ("hold", 27.5, 27.5),
                                         ("no_path", 28.0, 30))).outcome == "timeout"
    # a planner silent longer than PATH_GAP_MAX: not "continuously" no_path...
    gap = _series(("no_path", 10, 21.7), ("no_path", 21.7 + PATH_GAP_MAX + 0.5, 30))    # 11.7 s + 4.8 s
    assert no_path_since(gap.path, T0 + 30.0) == pytest.approx(T0 + 21.7 + PATH_GAP_MAX + 0.5)
    assert run_outcome(_truth(), gap).outcome == "timeout"
    # ...nor one that fell silent before the end
    assert run_outcome(_truth(), _series(("no_path", 10, 30 - PATH_GAP_MAX - 1))).outcome == "timeout"


def test_what_came_after_the_end_of_the_truth_does_not_count():
    late = _series(("no_path", 0, 30)).path + [_path(T0 + 31.0, "straight")]
    assert run_outcome(_truth(), RunSeries(path=late)).outcome == "blocked"


def test_goal_reached_and_interrupted_and_no_truth():
    assert run_outcome(_truth(outcome="goal_reached"), _series(("straight", 0, 30))).outcome == "goal_reached"
    assert run_outcome(_truth(outcome="interrupted"), _series(("rrt", 0, 30))).outcome == "interrupted"
    # the runner stops a blocked run early: the simulator says interrupted, the recording says blocked
    assert run_outcome(_truth(outcome="interrupted"), _series(("no_path", 0, 30))).outcome == "blocked"
    f = run_outcome(None, RunSeries())
    assert f.outcome == "failed" and f.min_clearance is None


def test_min_clearance_covers_markers_persons_and_distractors():
    # the robot ends at (1, 0); footprint 0.25
    tr = _truth(objects=[(1.0, 1.0, 0.2)], persons=[(1.5, 0.0)], distractors=[(1.0, -0.6, 0.1)])
    c = body_clearances(tr)
    assert c == pytest.approx({"object1": 1.0 - 0.45, "person1": 0.5 - 0.5, "distractor1": 0.6 - 0.35})
    assert min_clearance(tr) == pytest.approx(0.0)
    assert min_clearance(_truth()) is None


def test_summary_outcome_is_typed_and_every_outcome_has_an_exit_code(tmp_path):
    assert set(OUTCOMES) == {"goal_reached", "blocked", "timeout", "interrupted", "failed"}
    assert set(RUN_EXIT) == set(OUTCOMES) and RUN_EXIT["goal_reached"] == 0
    assert all(RUN_EXIT[o] != 0 for o in OUTCOMES if o != "goal_reached")
    assert RUN_EXIT["failed"] != RUN_EXIT["blocked"] and 2 not in RUN_EXIT.values()   # 2: bad configuration
    with pytest.raises(ValidationError, match="outcome"):
        RunSummary(scenario="s", outcome="crashed", goal_reached=False, collisions=0, path_length=0.0,
                   duration=0.0)
    RunSummary(scenario="s", outcome="blocked", goal_reached=False, collisions=0, path_length=1.2, duration=20.0,
               min_clearance=0.31, final_goal_distance=1.8, no_path_for=10.5, stopped_early=True).write(tmp_path)
    back = load_summary(tmp_path)
    assert back.outcome == "blocked" and back.stopped_early and back.min_clearance == pytest.approx(0.31)


def test_the_live_watch_sees_no_path_with_the_robot_still():
    assert EARLY_STOP_AFTER > BLOCKED_WINDOW        # the recording must hold the whole window when it stops
    w = BlockedWatch()
    for i in range(25):                              # 22.5 s: moving, then still from 5 s; no_path from 2.7 s
        t = 0.9 * i
        w.on_path(_path(t, "no_path" if t > 2.0 else "rrt"))
        w.on_x_v(_xv(t, 0.2 if t < 5.0 else 0.0))
    assert w.blocked_for(21.6) == pytest.approx(21.6 - 5.4)
    w.on_x_v(_xv(22.0, 0.0, w=0.4))                   # turning: not still
    assert w.blocked_for(22.0) == 0.0
    w.on_x_v(_xv(22.5, 0.0))
    w.on_path(_path(22.5, "hold"))                    # a plan: the no_path run is over
    assert w.blocked_for(22.5) == 0.0


def test_the_live_watch_is_not_fooled_by_silence_or_order():
    w = BlockedWatch()
    assert w.blocked_for(10.0) == 0.0                  # nothing heard
    for t in (1.0, 1.9, 2.8):
        w.on_path(_path(t, "no_path"))
        w.on_x_v(_xv(t, 0.0))
    assert w.blocked_for(3.0) == pytest.approx(2.0)
    w.on_path(_path(0.5, "rrt"))                       # late, older than what decided already
    assert w.blocked_for(3.0) == pytest.approx(2.0)
    assert w.blocked_for(2.8 + PATH_GAP_MAX + 0.1) == 0.0   # the planner fell silent
    w.on_path(_path(2.8 + PATH_GAP_MAX + 1.0, "no_path"))   # after a gap: a new run of no_path
    w.on_x_v(_xv(2.8 + PATH_GAP_MAX + 1.0, 0.0))
    assert w.blocked_for(2.8 + PATH_GAP_MAX + 1.5) == pytest.approx(0.5)
    w2 = BlockedWatch()
    w2.on_path(_path(1.0, "no_path"))
    w2.on_x_v(_xv(1.0, 0.0, valid=False))               # an invalid state says nothing about standing still
    assert w2.blocked_for(2.0) == 0.0


def test_waiting_for_a_walker_is_not_blocked():
    """no_path with a moving obstacle among the message's (a person's predicted points spread out) is waiting:
    it breaks the run of no_path, for the outcome and for the live watch alike; a standing one still blocks."""
    def with_obstacles(stamp, points):
        p = _path(stamp, "no_path")
        return p.model_copy(update={"obstacles": [m.Obstacle(x=x, y=y, radius=0.6, t=t, id=3) for x, y, t in points]})

    walker = [(1.0, 0.0, 0.0), (1.4, 0.0, 1.0), (1.8, 0.0, 2.0)]
    standing = [(1.0, 0.0, 0.0), (1.01, 0.0, 1.0), (1.02, 0.0, 2.0)]
    assert blocked_status(with_obstacles(T0, walker)) == "waiting"
    assert blocked_status(with_obstacles(T0, standing)) == "no_path"
    assert blocked_status(_path(T0, "rrt")) == "rrt"
    stamps = np.arange(0.0, 30.0 + 1e-9, 0.9)
    waiting = RunSeries(path=[with_obstacles(T0 + t, walker) for t in stamps])
    assert run_outcome(_truth(), waiting).outcome == "timeout"
    blocked = RunSeries(path=[with_obstacles(T0 + t, standing) for t in stamps])
    assert run_outcome(_truth(), blocked).outcome == "blocked"
    watch = BlockedWatch()
    for t in stamps:
        watch.on_path(with_obstacles(T0 + t, walker))
        watch.on_x_v(m.XV(header=m.Header(stamp=T0 + t, seq=0, source="estimation", frame="world"),
                          x=0.0, y=0.0, theta=0.0, v=0.0, w=0.0))
    assert watch.blocked_for(T0 + 30.0) == 0.0


def _safety(stamp, held):
    return m.SafetyDecision(header=m.Header(stamp=stamp, seq=0, source="loomo_gateway", frame="base_link",
                                            valid=True), action="pass", v=0.2, w=0.0, cmd_v=0.2, cmd_w=0.0,
                            held=held)


def test_held_by_the_apps_ultrasonic_stop_for_the_window_is_blocked_and_the_watch_sees_it():
    """A robot that starts inside the lock-step app's ultrasonic stop (mixed_sizes: a marker 0.4 m ahead) has a
    plan and is held whatever is sent: decisions saying `held` for BLOCKED_WINDOW with the robot still end `blocked`, not
    at duration_max; a held spell the robot got out of is not."""
    plans = _series(("rrt", 0, 30.0))
    held = RunSeries(path=plans.path, safety=[_safety(T0 + t, bool(t >= 20.0))
                                              for t in np.arange(0.0, 30.0 + 1e-9, 0.05)])
    f = run_outcome(_truth(), held)
    assert f.outcome == "blocked" and f.no_path_for == 0.0 and f.held_for == pytest.approx(10.0, abs=0.06)
    over = RunSeries(path=plans.path, safety=[_safety(T0 + t, bool(t < 25.0))
                                              for t in np.arange(0.0, 30.0 + 1e-9, 0.05)])
    assert run_outcome(_truth(), over).outcome != "blocked"
    w = BlockedWatch()
    for i in range(200):
        t = 0.05 * i
        w.on_safety(_safety(t, bool(t >= 2.0)))
        w.on_x_v(_xv(t, 0.0))
    assert w.held_for(9.95) == pytest.approx(7.95) and w.blocked_for(9.95) == 0.0
    w.on_safety(_safety(10.0, False))
    assert w.held_for(10.0) == 0.0
