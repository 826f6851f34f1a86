"""Prediction: Eq. 8-9 with real time stamps, history handling, and the service over Zenoh."""
import math
import time

import numpy as np
import pytest

from common import messages as m
from common.config import PredictionConfig, config_from_dict
from services.prediction.algorithms import PREDICTORS
from services.prediction.linear import ConstantVelocityPredictor, Observation
from services.prediction.service import PObjTracker
from tests.harness import in_process_service, wait_until


def predictor(**kw):
    return ConstantVelocityPredictor(**{"horizon": 2.0, "n_pred": 2, "n_past": 2, **kw})


def test_constant_velocity_within_1cm_at_the_horizon_with_irregular_stamps():
    v = np.array([0.25, -0.4])
    p0 = np.array([1.0, 2.0])
    pr = predictor(n_past=4)
    # Irregular observation times (a late frame, a dropped one): Eq. 8 with an assumed Δt would be wrong.
    for t in (10.0, 10.2, 10.45, 10.8):
        pr.observe([Observation(7, t, *(p0 + v * (t - 10.0)), label="person")])
    now = 10.9                                              # published a bit after the last observation
    (traj,) = pr.predict(now)
    assert traj.id == 7 and traj.label == "person"
    assert (traj.vx, traj.vy) == pytest.approx(tuple(v), abs=1e-9)
    assert [p.t for p in traj.points] == pytest.approx([0.0, 1.0, 2.0])
    for p in traj.points:
        truth = p0 + v * (now + p.t - 10.0)
        assert math.hypot(p.x - truth[0], p.y - truth[1]) < 0.01


def test_two_observations_is_exactly_eq8():
    pr = predictor()
    pr.observe([Observation(1, 0.0, 0.0, 0.0, label="person")])
    pr.observe([Observation(1, 0.15, 0.03, -0.015, label="person")])
    (traj,) = pr.predict(0.15)
    assert (traj.vx, traj.vy) == pytest.approx((0.2, -0.1), abs=1e-12)
    assert (traj.points[-1].x, traj.points[-1].y) == pytest.approx((0.03 + 0.4, -0.015 - 0.2), abs=1e-12)


def test_least_squares_averages_noise():
    rng = np.random.default_rng(0)
    pr = predictor(n_past=10)
    for k in range(10):
        t = 0.2 * k
        pr.observe([Observation(1, t, 0.5 * t + rng.normal(0, 0.01), 1.0 + rng.normal(0, 0.01), label="person")])
    (traj,) = pr.predict(1.8)
    assert traj.vx == pytest.approx(0.5, abs=0.03) and traj.vy == pytest.approx(0.0, abs=0.03)


def test_the_maps_tracked_velocity_is_taken_over_the_fit_an_outlier_bends():
    """A standing person, one observation 0.45 m off: the 5-point fit is bent by it, the map's filter is not."""
    xs = [2.0, 2.0, 2.0, 2.0, 2.45]
    fit, tracked = predictor(n_past=5), predictor(n_past=5)
    for k, x in enumerate(xs):
        fit.observe([Observation(1, 0.2 * k, x, 0.0, "person")])
        tracked.observe([Observation(1, 0.2 * k, x, 0.0, "person", vx=0.02, vy=0.0, v_std=0.15)])
    (bent,), (kept,) = fit.predict(0.8), tracked.predict(0.8)
    assert bent.vx > 0.3
    assert (kept.vx, kept.vy) == (0.02, 0.0)
    # its σ_v is the map's (above sigma_v_min): the points' uncertainty grows with it
    assert kept.points[-1].sigma == pytest.approx(math.hypot(0.05, 0.15 * 2.0))
    # without the map's velocity (v_std 0), the fit again
    tracked.observe([Observation(1, 1.0, 2.45, 0.0, "person")])
    assert tracked.predict(1.0)[0].vx != 0.02


def test_a_marker_is_predicted_where_it_is_whatever_its_depth_noise():
    """Class "object" (a static marker) does not move: its noisy positions give no velocity (they made markers
    drift and grow in the planner's view)."""
    rng = np.random.default_rng(1)
    pr = predictor(n_past=5)
    for k in range(5):
        pr.observe([Observation(2, 0.2 * k, 1.0 + 0.05 * k + rng.normal(0, 0.02), 0.5)])
    (traj,) = pr.predict(1.0)
    assert (traj.vx, traj.vy) == (0.0, 0.0)
    assert len({(p.x, p.y) for p in traj.points}) == 1


def test_static_object_stays_put_and_new_id_has_zero_velocity():
    pr = predictor(n_past=5)
    for k in range(6):
        pr.observe([Observation(3, 1.0 + 0.2 * k, 2.5, -0.5)])
    pr.observe([Observation(4, 2.0, 1.0, 1.0)])            # seen once
    trajs = {t.id: t for t in pr.predict(2.1)}
    for tid, (x, y) in ((3, (2.5, -0.5)), (4, (1.0, 1.0))):
        assert (trajs[tid].vx, trajs[tid].vy) == (0.0, 0.0)
        assert all((p.x, p.y) == pytest.approx((x, y), abs=1e-12) for p in trajs[tid].points)


def test_n_past_and_n_pred_respected():
    pr = predictor(n_past=3, n_pred=5, horizon=1.5)
    # Accelerating object: only the last 3 observations may shape the velocity.
    for t, x in ((0.0, 0.0), (1.0, 0.0), (2.0, 1.0), (3.0, 2.0), (4.0, 3.0)):
        pr.observe([Observation(1, t, x, 0.0, label="person")])
    assert [h[0] for h in pr.history(1)] == [2.0, 3.0, 4.0]
    (traj,) = pr.predict(4.0)
    assert traj.vx == pytest.approx(1.0, abs=1e-12)
    assert len(traj.points) == 6
    assert [p.t for p in traj.points] == pytest.approx([0.0, 0.3, 0.6, 0.9, 1.2, 1.5])
    assert [p.x for p in traj.points] == pytest.approx([3.0, 3.3, 3.6, 3.9, 4.2, 4.5])


def test_repeated_and_stale_observations():
    pr = predictor(stale_after=1.0)
    pr.observe([Observation(1, 5.0, 1.0, 0.0, label="person")])
    pr.observe([Observation(1, 5.0, 1.0, 0.0, label="person")])            # a map re-publishing the same last_seen
    pr.observe([Observation(1, 4.0, 9.0, 9.0, label="person")])            # older than what we have: ignored
    assert len(pr.history(1)) == 1
    pr.observe([Observation(1, 5.5, 1.2, 0.0, label="person")])
    (traj,) = pr.predict(6.0)
    assert traj.vx == pytest.approx(0.4)
    assert traj.points[0].x == pytest.approx(1.2 + 0.4 * 0.5)   # carried to the publishing time
    assert pr.predict(6.4) != []
    assert pr.predict(6.6) == []                             # 1.1 s without an observation: dropped
    assert pr.tracked_ids == []
    pr.observe([Observation(1, 7.0, 5.0, 0.0, label="person")])              # back: starts afresh, zero velocity
    (traj,) = pr.predict(7.0)
    assert (traj.vx, traj.points[-1].x) == (0.0, 5.0)


def test_registry_and_config():
    assert PREDICTORS.get("linear") is ConstantVelocityPredictor
    pr = PREDICTORS.make("linear", PredictionConfig(horizon=3.0, n_pred=4, n_past=6))
    assert (pr.horizon, pr.n_pred, pr.n_past) == (3.0, 4, 6)
    with pytest.raises(ValueError):
        ConstantVelocityPredictor(n_past=1)


def test_pobj_tracker_world_frame_and_ids():
    tr = PObjTracker(range_max=10.0, motion_max=0.5, memory=1.0)
    pose = (1.0, 1.0, math.pi / 2)                           # facing +y
    obs = tr.update([m.ObjectPosition(x=2.0, y=0.0, label="person")], pose, 1.0)
    assert [(o.id, round(o.x, 9), round(o.y, 9), o.t) for o in obs] == [(1, 1.0, 3.0, 1.0)]
    obs = tr.update([m.ObjectPosition(x=2.0, y=-0.1, label="person")], pose, 1.2)   # moved 0.1 m in +x
    assert [(o.id, round(o.x, 9), round(o.y, 9)) for o in obs] == [(1, 1.1, 3.0)]   # raw, not averaged
    assert tr.update([], pose, 1.4) == []
    obs = tr.update([m.ObjectPosition(x=2.0, y=-0.1, label="person")], pose, 2.5)   # 1.3 s later: new id
    assert [o.id for o in obs] == [2]


def test_pobj_tracker_reads_all_five_slots_and_places_them_in_the_world():
    """§f.7: the original read only 4 of the 5 p_obj slots; §f.8: without mapping it published the robot-frame
    positions as global.  Five persons, robot at (2, 1) facing -x: all five come out, in world coordinates."""
    tr = PObjTracker(range_max=10.0, motion_max=0.5, memory=1.0)
    pose = (2.0, 1.0, math.pi)
    slots = [m.ObjectPosition(x=1.0 + i, y=0.8 * (i - 2), label="person") for i in range(5)]
    obs = tr.update(slots, pose, 3.0)
    assert len(obs) == 5
    world = sorted((round(o.x, 9), round(o.y, 9)) for o in obs)
    # body (bx, by) with the robot facing -x: world = (2 - bx, 1 - by)
    expected = sorted((round(2.0 - (1.0 + i), 9), round(1.0 - 0.8 * (i - 2), 9)) for i in range(5))
    assert world == expected
    assert (-3.0, -0.6) in world                        # the fifth slot


def _old_pobj_tracker(range_max, motion_max, memory):
    """The tracker as it was before prediction had its own: Simple Mapping as a short-memory tracker."""
    from services.estimation.mapping import SimpleMapping
    assoc = SimpleMapping(range_max=range_max, motion_max=motion_max, forget_after=memory, alpha=1.0,
                          fov_half_angle=None)

    def update(detections, pose, stamp):
        objs = assoc.update(detections, pose, stamp)
        return [Observation(o.id, o.last_seen, o.x, o.y, o.label) for o in objs if o.last_seen == stamp]
    return update


@pytest.mark.parametrize("seed", range(5))
def test_pobj_tracker_gives_the_observations_of_the_mapping_based_one(seed):
    """A random stream: walkers and static objects close together (within motion_max of each other), both
    labels, missed detections, gaps longer than the memory, a few stamps out of order, filler (0, 0) slots
    and detections beyond range_max."""
    rng = np.random.default_rng(seed)
    new, old = PObjTracker(4.0, 0.5, memory=1.0), _old_pobj_tracker(4.0, 0.5, 1.0)
    # each object swings about its own centre (so they stay in range and now and then pass close to another)
    objs = [(rng.uniform(-1.5, 1.5, 2), rng.uniform(0.2, 0.8), rng.uniform(0, 2 * math.pi),
             rng.choice(["person", "object"])) for _ in range(6)]
    t, n_obs = 10.0, 0
    for _ in range(400):
        t += rng.choice([0.2, 0.2, 0.2, 0.7, 1.3])
        stamp = t - 0.3 if rng.random() < 0.05 else t
        pose = (rng.uniform(-1, 1), rng.uniform(-1, 1), rng.uniform(-math.pi, math.pi))
        slots = []
        for centre, amplitude, phase, label in objs:
            if rng.random() < 0.3:
                continue
            wx, wy = (centre + amplitude * np.array([math.cos(0.3 * t + phase), math.sin(0.2 * t + phase)])
                      + rng.normal(0, 0.05, 2))
            c, s = math.cos(pose[2]), math.sin(pose[2])
            dx, dy = wx - pose[0], wy - pose[1]
            slots.append(m.ObjectPosition(x=c * dx + s * dy, y=-s * dx + c * dy, label=str(label)))
        slots = slots[:3] + [m.ObjectPosition(x=0.0, y=0.0), m.ObjectPosition(x=4.5, y=0.1)]
        rng.shuffle(slots)
        got, want = new.update(slots, pose, stamp), old(slots, pose, stamp)
        assert [(o.id, o.t, o.label) for o in got] == [(o.id, o.t, o.label) for o in want]
        for a, b in zip(got, want):
            # SimpleMapping with alpha 1 wrote x + 1·(x_det − x), the new one x_det: equal up to rounding
            assert (a.x, a.y) == pytest.approx((b.x, b.y), abs=1e-12)
        n_obs += len(got)
    assert n_obs > 500 and max(o.id for o in got) > 20       # the stream did exercise new ids and forgetting


# ---- the service over Zenoh --------------------------------------------------------------------------------
@pytest.mark.parametrize("mapping_active", [True, False])
def test_service(mapping_active):
    from services.prediction.service import run
    cfg = config_from_dict({"prediction": {"active": True, "dt": 0.1},
                            "estimation": {"mapping": {"active": mapping_active}}})
    got = []
    with in_process_service("prediction", run, cfg, join_timeout=3.0) as (tb, start):
        clock = tb.clock
        tb.subscribe("t_obj", got.append)
        th = start()
        inputs = [tb.publisher("map_obj")] if mapping_active else [tb.publisher("x_v"), tb.publisher("p_obj")]
        assert wait_until(lambda: all(p.matched() for p in inputs), timeout=30.0)
        # A person walking +x at 0.5 m/s in the world; the robot sits at (1, 0) facing +y.
        pose = (1.0, 0.0, math.pi / 2)
        t0 = clock.now()
        for k in range(4):
            t = t0 + 0.2 * k
            wx, wy = 0.5 * 0.2 * k, 2.0
            if mapping_active:
                tb.publisher("map_obj").publish(stamp=t, objects=[m.MappedObject(
                    id=3, x=wx, y=wy, label="person", first_seen=t0, last_seen=t, n_obs=k + 1)])
            else:
                tb.publisher("x_v").publish(stamp=t, x=pose[0], y=pose[1], theta=pose[2], v=0.0, w=0.0)
                # body frame of the robot: x = wy - 0, y = -(wx - 1)
                tb.publisher("p_obj").publish(stamp=t, objects=[m.ObjectPosition(x=wy, y=1.0 - wx, label="person")])
                tb.publisher("x_v").publish(stamp=t + 0.01, x=pose[0], y=pose[1], theta=pose[2], v=0.0, w=0.0)
            while clock.now() < t + 0.2:
                time.sleep(0.005)
        last_t = t0 + 0.6

        def moving():
            return any(tr.vx > 0.4 for msg in got for tr in msg.trajectories)
        assert wait_until(moving)
        msg = next(msg for msg in got if any(tr.vx > 0.4 for tr in msg.trajectories))
        (tr,) = msg.trajectories
        assert tr.label == "person" and (mapping_active is False or tr.id == 3)
        assert (tr.vx, tr.vy) == pytest.approx((0.5, 0.0), abs=1e-6)
        for p in tr.points:
            truth_x = 0.5 * (msg.header.stamp + p.t - t0)
            assert p.x == pytest.approx(truth_x, abs=0.01) and p.y == pytest.approx(2.0, abs=1e-6)
        assert msg.header.frame == "world"
        # No new observation: after the stale time the trajectory is no longer published.
        assert wait_until(lambda: got[-1].header.stamp > last_t + 1.1 and got[-1].trajectories == [], timeout=3.0)
    assert not th.is_alive()


def test_points_carry_the_extrapolation_uncertainty_growing_with_time_and_age():
    """σ(τ) = sqrt(σ_p² + (σ_v·(age + τ))²): exact observations give σ_v = the floor sigma_v_min; noisy ones
    a larger slope error; a track not seen for a while starts wider."""
    pr = predictor(n_past=5, horizon=4.0, n_pred=4, sigma_p=0.05, sigma_v_min=0.1)
    for k in range(5):
        pr.observe([Observation(1, 0.2 * k, 0.3 * 0.2 * k, 0.0, "person")])
    (traj,) = pr.predict(0.8)
    sig = [p.sigma for p in traj.points]
    assert sig == pytest.approx([math.hypot(0.05, 0.1 * tau) for tau in (0, 1, 2, 3, 4)], abs=1e-9)
    (later,) = pr.predict(1.8)                                   # one second without an observation
    assert later.points[0].sigma == pytest.approx(math.hypot(0.05, 0.1), abs=1e-9)
    noisy = predictor(n_past=5, sigma_v_min=0.0)
    rng = np.random.default_rng(2)
    for k in range(5):
        noisy.observe([Observation(1, 0.2 * k, 0.06 * k + rng.normal(0, 0.05), rng.normal(0, 0.05))])
    (tr,) = noisy.predict(0.8)
    assert 0.02 < tr.points[-1].sigma / 2.0 < 0.5                # the slope's standard error, from the residuals
