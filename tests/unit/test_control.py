"""Control pillar: MPC closed loop on the Eq. 10 model, bounds, dR weights, heading wrap, fallback,
reference selection and the stop rules."""
from __future__ import annotations

import math

import numpy as np
import pytest

from common import messages as m
from common.config import load_config
from services.control import MPC, ControlOutput, Controller, PathTracker

CFG = load_config()
C, R = CFG.control, CFG.robot
DT = C.dt
E = CFG.planning.speed * DT                     # path point spacing made by the planner


def control_cfg(**kw):
    return C.model_copy(update=kw)


def step(x, v, w):
    """Paper Eq. 10 (the plant of the closed-loop tests)."""
    th = x[2] + w * DT
    return np.array([x[0] + v * DT * math.cos(th), x[1] + v * DT * math.sin(th), th])


def model_path(w, n, speed=CFG.planning.speed):
    """Points one control step apart, driven with constant (speed, w) through Eq. 10 (chord headings)."""
    pts = [np.zeros(3)]
    for _ in range(n - 1):
        pts.append(step(pts[-1], speed, w))
    P = np.array(pts)
    return np.column_stack([P, np.full(n, speed), np.arange(n) * DT])


def closed_loop(P, x0, mpc, steps=None):
    tr = PathTracker(mpc.N, CFG.planning.arrive_tolerance)
    tr.set_path(P, key=1)
    x, u = np.array(x0, float), np.zeros(2)
    xs, us, fallbacks = [x], [], 0
    for _ in range(steps or len(P) + 30):
        ref = tr.update(x)
        if ref.goal_reached:
            break
        res = mpc.solve(x, ref.ref, u)
        fallbacks += not res.success
        u = np.array([res.v, res.w])
        us.append(u)
        x = step(x, *u)
        xs.append(x)
    return np.array(xs), np.array(us), fallbacks, ref


def assert_bounds(us):
    v, w = us[:, 0], us[:, 1]
    assert v.min() >= 0.0 and v.max() <= R.v_max + 1e-12
    assert np.abs(w).max() <= R.w_max + 1e-12
    dv = np.diff(np.concatenate([[0.0], v]))
    dw = np.diff(np.concatenate([[0.0], w]))
    assert np.abs(dv).max() <= C.dv_max * DT + 1e-9
    assert np.abs(dw).max() <= C.dw_max * DT + 1e-9


@pytest.mark.parametrize("n", [6, 20])
def test_follows_a_straight_line_within_5cm(n):
    P = model_path(0.0, 60)
    xs, us, fb, ref = closed_loop(P, (0.0, 0.0, 0.15), MPC(C, R, n_horizon=n))   # 8.6° heading error
    assert fb == 0 and ref.goal_reached
    assert np.abs(xs[:, 1]).max() < 0.05
    assert abs(xs[-1, 1]) < 0.05 and abs(xs[-1, 0] - P[-1, 0]) < CFG.planning.arrive_tolerance
    assert_bounds(us)


@pytest.mark.parametrize("n", [6, 20])
def test_follows_an_arc_within_5cm(n):
    w = 0.25                                                   # 1 m radius at 0.25 m/s
    P = model_path(w, 80)
    # circle through the path points
    A = np.column_stack([2 * P[:, 0], 2 * P[:, 1], np.ones(len(P))])
    cx, cy, c0 = np.linalg.lstsq(A, P[:, 0] ** 2 + P[:, 1] ** 2, rcond=None)[0]
    radius = math.sqrt(c0 + cx ** 2 + cy ** 2)
    xs, us, fb, ref = closed_loop(P, (0.0, 0.0, 0.0), MPC(C, R, n_horizon=n))
    assert fb == 0 and ref.goal_reached
    cross = np.abs(np.hypot(xs[:, 0] - cx, xs[:, 1] - cy) - radius)
    assert cross[8:].max() < 0.05                              # after the start-up from rest
    assert_bounds(us)
    assert np.median(us[10:-10, 1]) == pytest.approx(w, rel=0.1)


def dv_dw_roughness(dr):
    """Closed loop from rest onto an arc with an initial offset: normalised Σ(Δv/Δv_max)², Σ(Δw/Δw_max)²."""
    mpc = MPC(control_cfg(dr=dr), R, n_horizon=6)
    P = model_path(0.4, 50)
    _, us, fb, _ = closed_loop(P, (0.0, 0.08, -0.2), mpc, steps=40)
    assert fb == 0
    d = np.diff(np.vstack([[0.0, 0.0], us]), axis=0)
    return (np.sum((d[:, 0] / (C.dv_max * DT)) ** 2), np.sum((d[:, 1] / (C.dw_max * DT)) ** 2))


def test_dr_weights_apply_to_the_right_variables():
    # dr[0] penalises Δv, dr[1] penalises Δw (the original swapped them, §f.1)
    rv_a, rw_a = dv_dw_roughness((0.9, 0.1))
    rv_b, rw_b = dv_dw_roughness((0.1, 0.9))
    assert rv_a < rv_b                 # heavier Δv weight -> smoother v
    assert rw_a > rw_b                 # lighter Δw weight -> rougher w
    mpc = MPC(control_cfg(dr=(0.9, 0.1)), R)
    assert mpc.dR[0] == pytest.approx(C.w_dr * 0.9 / (C.dv_max * DT) ** 2)
    assert mpc.dR[1] == pytest.approx(C.w_dr * 0.1 / (C.dw_max * DT) ** 2)


def test_heading_error_is_wrapped():
    mpc = MPC(C, R)
    th_ref = math.radians(179.0)
    x0 = np.array([0.0, 0.0, math.radians(-179.0)])
    ref = np.array([[E * k * math.cos(th_ref), E * k * math.sin(th_ref), th_ref] for k in range(mpc.N + 1)])
    res = mpc.solve(x0, ref, (0.2, 0.0))
    assert res.success
    # 2° to turn (clockwise from -179° to +179°, i.e. negative w), not 358° counter-clockwise
    assert abs(res.w) < 0.1
    assert res.w <= 1e-6
    assert np.all(np.isfinite(res.predicted))


def test_weights_are_normalised_as_in_the_paper():
    mpc = MPC(C, R)
    assert mpc.N == C.n_horizon == 6
    # original-system.md §b.2: Q = [4.125, 4.125, 80.25], dR = [57.6, 14.4] at the paper-era parameters
    np.testing.assert_allclose(mpc.Q, [4.125, 4.125, 80.25], rtol=1e-3)
    np.testing.assert_allclose(mpc.dR, [57.6, 14.4], rtol=1e-6)


def test_warm_start_is_the_previous_solution_shifted():
    """The next solve starts from the previous plan shifted by one step (its first command has been applied),
    not from the unshifted plan the original reused (§c.5 step 7)."""
    mpc = MPC(C, R, n_horizon=6)
    N = mpc.N
    P = model_path(0.0, 40)
    x = np.zeros(3)
    res = mpc.solve(x, P[:N + 1, :3], (0.0, 0.0))            # from rest: v ramps, so the plan is not constant
    assert res.success
    U = np.concatenate([res.u[:, 0], res.u[:, 1]])
    assert np.ptp(res.u[:, 0]) > 0.1                          # shifted and unshifted differ by a lot
    x = step(x, res.v, res.w)
    res2 = mpc.solve(x, P[1:N + 2, :3], (res.v, res.w))
    assert res2.success
    shifted = np.concatenate([U[1:N], U[N - 1:N], U[N + 1:], U[-1:]])
    np.testing.assert_allclose(mpc.last_guess, shifted, atol=1e-12)
    assert not np.allclose(mpc.last_guess, U, atol=1e-3)
    # after a reset (a stop) the guess is the reference's feed-forward, rate-limited from the last command
    mpc.reset()
    mpc.solve(np.zeros(3), P[:N + 1, :3], (0.0, 0.0))
    ramp = np.minimum(C.dv_max * DT * np.arange(1, N + 1), CFG.planning.speed)
    np.testing.assert_allclose(mpc.last_guess[:N], ramp, atol=1e-9)
    np.testing.assert_allclose(mpc.last_guess[N:], 0.0, atol=1e-9)


def test_lateral_offset_decays_with_bounded_error():
    """From 0.2 m beside a straight path the closed loop converges without overshoot or constraint violation.
    The paper-era weights (e_max_y = 0.2 m) make the lateral decay very slow (common/config.py, ControlConfig):
    the test uses a tighter lateral normalisation through the config, the law is unchanged."""
    P = model_path(0.0, 90)
    mpc = MPC(control_cfg(e_max=(0.2, 0.05, C.e_max[2])), R, n_horizon=20)
    xs, us, fb, ref = closed_loop(P, (0.0, 0.2, 0.0), mpc)
    assert fb == 0 and ref.goal_reached
    y = xs[:, 1]
    assert y.max() <= 0.2 + 1e-9 and y.min() > -0.02           # no overshoot to the other side
    assert y[int(10 / DT)] < 0.04                               # 10 s: under a fifth of the offset
    assert abs(y[-1]) < 0.01
    assert np.abs(xs[:, 2]).max() < 0.3
    assert_bounds(us)
    # the paper-era default also reduces the offset, only slowly, and never diverges
    xs, us, fb, _ = closed_loop(P, (0.0, 0.2, 0.0), MPC(C, R, n_horizon=6))
    assert fb == 0 and 0.0 < xs[-1, 1] < 0.2 and np.all(np.diff(xs[5:, 1]) <= 1e-6)
    assert_bounds(us)


def test_solver_failure_gives_a_logged_safe_deceleration(caplog):
    """Every solver failing (here: all three raise) -> the Controller publishes the safe deceleration with
    status solver_fallback and logs it; the message is finite."""
    ctl = Controller(CFG)
    P = model_path(0.0, 40)

    def broken(**kw):
        raise RuntimeError("simulated solver crash")
    ctl.mpc.solver = ctl.mpc.solver_convex = ctl.mpc.solver_ipopt = broken
    ctl.u_prev = np.array([0.3, -0.2])
    with caplog.at_level("WARNING", logger="control"):
        out = ctl.update(path_msg(P), 0.1, xv_msg(np.zeros(3)), 0.0)
    assert out.status == "solver_fallback" and out.solver_status.startswith("fallback")
    assert out.v == pytest.approx(0.3 - C.dv_max * DT) and out.w == pytest.approx(-0.2 + C.dw_max * DT)
    assert any("MPC failed" in r.getMessage() for r in caplog.records)
    msg = m.ControlCmds(header=hdr(1.0), **out.fields())
    assert all(math.isfinite(v) for v in (msg.v, msg.w)) and len(msg.predicted) == ctl.mpc.N + 1
    # decelerating to a standstill within v / (dv_max·Δt) cycles, never below 0
    for _ in range(10):
        out = ctl.update(path_msg(P), 0.1, xv_msg(np.zeros(3)), 0.0)
    assert out.v == 0.0 and out.w == 0.0
    # NaN in the state never reaches the wire
    out = ctl.update(path_msg(P), 0.1, np.array([np.nan, 0.0, 0.0]), 0.0)
    assert out.status == "stop_stale_input" and (out.v, out.w) == (0.0, 0.0)
    out = ControlOutput(float("nan"), float("inf"), "ok", predicted=np.array([[np.nan, 0, 0], [1, 2, 3]]))
    f = out.fields()
    assert (f["v"], f["w"]) == (0.0, 0.0) and len(f["predicted"]) == 1


def test_fallback_on_bad_input_is_finite_and_decelerates():
    mpc = MPC(C, R)
    ref = model_path(0.0, mpc.N + 1)[:, :3]
    for x0, rf in (([np.nan, 0.0, 0.0], ref), ([0.0, 0.0, 0.0], np.full_like(ref, np.inf)),
                   ([0.0, 0.0, 0.0], ref[:3])):
        res = mpc.solve(x0, rf, (0.4, 0.3))
        assert not res.success and res.status.startswith("fallback")
        assert math.isfinite(res.v) and math.isfinite(res.w)
        assert res.v == pytest.approx(0.4 - C.dv_max * DT)
        assert res.w == pytest.approx(0.3 - C.dw_max * DT)
    # a non-finite or out-of-range previous command is sanitised, the solve still works within the bounds
    res = mpc.solve([0.0, 0.0, 0.0], ref, (np.nan, 5.0))
    assert res.success and 0 <= res.v <= C.dv_max * DT + 1e-12
    res = mpc.solve([0.0, 0.0, 0.0], ref, (3.0, -4.0))
    assert res.success and R.v_max - C.dv_max * DT - 1e-9 <= res.v <= R.v_max
    assert -R.w_max <= res.w <= -R.w_max + C.dw_max * DT + 1e-9


def test_tracker_never_jumps_back_and_pads_the_end():
    # a path that comes back close to its start (a narrow U): the robot near the start again at the end
    P = np.vstack([model_path(0.0, 20), model_path(0.0, 20)[::-1] + [0, 0.05, 0, 0, 0]])
    tr = PathTracker(6, 0.15)
    tr.set_path(P, key=1)
    for k in range(0, 30):
        ref = tr.update(P[k, :3])
    assert tr.index >= 29                          # not back at the nearby first points
    ref = tr.update(P[-2, :3])
    assert ref.ref.shape == (7, 3)
    np.testing.assert_allclose(ref.ref[-1], P[-1, :3])
    np.testing.assert_allclose(ref.ref[2:], np.repeat(P[-1:, :3], 5, axis=0))


def hdr(stamp, seq=0, frame="world", valid=True):
    return m.Header(stamp=stamp, seq=seq, source="test", frame=frame, valid=valid)


def path_msg(P, stamp=0.0, status="straight", seq=0):
    return m.Path(header=hdr(stamp, seq), status=status, goal_x=float(P[-1, 0]), goal_y=float(P[-1, 1]),
                  points=[m.PathPoint(x=p[0], y=p[1], theta=p[2], v=p[3], t=p[4]) for p in P])


def xv_msg(x, stamp=0.0):
    return m.XV(header=hdr(stamp), x=float(x[0]), y=float(x[1]), theta=float(x[2]), v=0.0, w=0.0)


def test_controller_stop_rules_and_message():
    ctl = Controller(CFG)
    P = model_path(0.0, 40)
    x = np.zeros(3)
    assert ctl.update(None, math.inf, xv_msg(x), 0.0).status == "stop_no_path"
    assert ctl.update(path_msg(P, status="no_path"), 0.1, xv_msg(x), 0.0).status == "stop_no_path"
    assert ctl.update(path_msg(P), C.path_timeout + 0.1, xv_msg(x), 0.0).status == "stop_no_path"
    assert ctl.update(path_msg(P), 0.1, None, math.inf).status == "stop_stale_input"
    assert ctl.update(path_msg(P), 0.1, xv_msg(x), C.state_timeout + 0.1).status == "stop_stale_input"
    assert ctl.update(path_msg(P, status="goal_reached"), 0.1, xv_msg(x), 0.0).status == "goal_reached"
    out = ctl.update(path_msg(P), 0.1, xv_msg(x), 0.0)
    assert out.status == "ok" and 0 < out.v <= C.dv_max * DT + 1e-12
    msg = m.ControlCmds(header=hdr(1.0), **out.fields())
    assert m.decode(m.encode(msg), m.ControlCmds).v == pytest.approx(out.v)
    assert len(msg.predicted) == ctl.mpc.N + 1
    # at the end of the path within the tolerance: goal reached, (0, 0)
    out = ctl.update(path_msg(P, seq=1), 0.1, xv_msg(P[-1, :3] - [0.05, 0, 0]), 0.0)
    assert out.status == "goal_reached" and out.v == 0.0 and out.w == 0.0


def test_planner_and_controller_reach_the_goal_around_the_static_objects():
    """Closed loop: Planner every planning.dt, Controller every control.dt, Eq. 10 plant; the robot reaches
    the goal and never comes within any object's safety radius."""
    from services.planning import Obstacle, Planner
    from services.loomo_sim.scenario import load_scenario
    sc = load_scenario("static_objects")
    obs = [Obstacle.static(i + 1, o.x, o.y, CFG.planning.safety_radius_object) for i, o in enumerate(sc.objects)]
    planner, ctl = Planner(CFG), Controller(CFG)
    x, t, next_plan, seq, path = np.zeros(3), 0.0, 0.0, 0, None
    clearance, statuses, out = math.inf, set(), None
    while t < 60.0:
        if t >= next_plan - 1e-9:
            plan = planner.update(x, obs, t)
            statuses.add(plan.status)
            path = m.Path(header=hdr(t, seq), **plan.path_fields())
            seq += 1
            next_plan += CFG.planning.dt
        out = ctl.update(path, t - path.header.stamp, xv_msg(x, t), 0.0)
        assert out.status in ("ok", "goal_reached")
        if out.status == "goal_reached":
            break
        x = step(x, out.v, out.w)
        t += DT
        clearance = min(clearance, min(math.hypot(x[0] - o.x[0], x[1] - o.y[0]) - o.radius for o in obs))
    assert out.status == "goal_reached"
    assert math.hypot(x[0] - 3.0, x[1] - 1.0) <= CFG.planning.arrive_tolerance
    assert clearance > 0.0
    assert "rrt" in statuses
    assert t < 30.0


def test_control_service_stops_without_path_and_drives_with_one():
    import time
    from services.control import service
    from tests.harness import in_process_service

    cmds = []
    with in_process_service("control", service.run, CFG) as (test, start):
        test.subscribe("control_cmds", cmds.append)
        start()
        xv, pp = test.publisher("x_v"), test.publisher("path")
        t_end = time.time() + 0.8
        while time.time() < t_end:                            # x_v but no path
            xv.publish(x=0.0, y=0.0, theta=0.0, v=0.0, w=0.0)
            time.sleep(0.05)
        P = model_path(0.0, 40)
        pts = [m.PathPoint(x=p[0], y=p[1], theta=p[2], v=p[3], t=p[4]) for p in P]
        t_end = time.time() + 1.2
        while time.time() < t_end:
            xv.publish(x=0.0, y=0.0, theta=0.0, v=0.0, w=0.0)
            pp.publish(status="straight", goal_x=P[-1, 0], goal_y=0.0, points=pts)
            time.sleep(0.05)
    statuses = [c.status for c in cmds]
    assert statuses[0] == "stop_no_path" and cmds[0].v == 0.0
    ok = [c for c in cmds if c.status == "ok"]
    assert ok and all(0.0 <= c.v <= R.v_max and math.isfinite(c.w) for c in ok)
    assert ok[-1].v > 0.0 and len(ok[-1].predicted) == C.n_horizon + 1


def test_a_solve_within_a_step_keeps_the_rate_limits_per_second():
    """control.react solves again on a new path before the step is over: the first move may change v and w by
    dv_max and dw_max times the time since the last command only, and the warm start is not shifted (its
    first command has not been applied for a step)."""
    mpc = MPC(C, R, n_horizon=6)
    N = mpc.N
    P = model_path(0.0, 40)
    res = mpc.solve(np.zeros(3), P[:N + 1, :3], (0.0, 0.0))
    assert res.success and 0.5 * C.dv_max * DT < res.v <= C.dv_max * DT + 1e-9   # a full step: up to dv_max·Δt
    warm = np.concatenate([res.u[:, 0], res.u[:, 1]])
    again = mpc.solve(np.zeros(3), P[:N + 1, :3], (res.v, res.w), first=0.2)
    np.testing.assert_allclose(mpc.last_guess, warm, atol=1e-12)
    assert again.success and again.v - res.v <= 0.2 * C.dv_max * DT + 1e-9
    assert again.v > res.v                                                        # and still ramps
    turn = mpc.solve(np.zeros(3), model_path(0.8, 40)[:N + 1, :3], (again.v, 0.0), first=0.2)
    assert abs(turn.w) <= 0.2 * C.dw_max * DT + 1e-9
