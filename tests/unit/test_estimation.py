"""State estimation: Eq. 3-5 calibration, odometry restarts, Simple Mapping, pose look-up, and the service."""
import math
import threading
import time

import pytest

from common import messages as m
from common.config import PillarsConfig, config_from_dict
from common.geometry import compose
from services.estimation.algorithms import MAPPING_ALGOS, ROBOT_STATE_ALGOS
from services.estimation.mapping import PersonTrack, SimpleMapping, TrackingMapping
from common.pose_history import PoseHistory
from services.estimation.robot_state import RobotStateEstimator
from tests.harness import in_process_service, wait_until

X0 = (2.0, -1.5, 0.6)


def imu(x, y, th, stamp=0.0, seq=0, v=0.0, w=0.0):
    return m.XImu(header=m.Header(stamp=stamp, seq=seq, source="test", frame="odom"), x=x, y=y, theta=th, v=v, w=w)


def det(x, y, label="object"):
    return m.ObjectPosition(x=x, y=y, label=label)


# ---- Eq. 3-5 -----------------------------------------------------------------------------------------------
def test_first_x_imu_is_x0_and_later_ones_are_relative_to_it():
    est = RobotStateEstimator()
    s0 = est.update(imu(*X0, stamp=10.0, v=0.3, w=-0.1))
    assert (s0.x, s0.y, s0.theta) == pytest.approx((0, 0, 0), abs=1e-12)
    assert (s0.v, s0.w) == (0.3, -0.1)                     # body-frame rates pass through
    # 1 m ahead of X0 along its heading 0.6 rad -> (1, 0, 0) in the start frame.
    s1 = est.update(imu(X0[0] + math.cos(0.6), X0[1] + math.sin(0.6), 0.6, stamp=12.0, seq=1, v=0.5, w=0.2))
    assert (s1.x, s1.y, s1.theta) == pytest.approx((1.0, 0.0, 0.0), abs=1e-9)
    assert (s1.v, s1.w) == (0.5, 0.2)
    # A general pose: X0 ⊕ (0.7, -0.4, 0.9) must come back as (0.7, -0.4, 0.9).
    p = compose(X0, (0.7, -0.4, 0.9))
    s2 = est.update(imu(*p, stamp=14.0, seq=2))
    assert (s2.x, s2.y, s2.theta) == pytest.approx((0.7, -0.4, 0.9), abs=1e-9)
    assert est.x0 == X0 and not s2.restarted


@pytest.mark.parametrize("th0,th,expected", [(3.0, -3.0, 2 * math.pi - 6.0), (-3.0, 3.0, 6.0 - 2 * math.pi),
                                              (-math.pi / 2, math.pi, -math.pi / 2)])
def test_heading_wraps_across_pi(th0, th, expected):
    est = RobotStateEstimator()
    est.update(imu(1.0, 1.0, th0, stamp=0.0))
    s = est.update(imu(1.0, 1.0, th, stamp=1.0, seq=1))
    assert s.theta == pytest.approx(expected, abs=1e-9)
    assert -math.pi < s.theta <= math.pi
    assert not s.restarted


def _drive(est, start_pose, n, speed=0.5, dt=0.1, t0=0.0, seq0=0):
    """Straight motion along the start heading, one x_imu every dt."""
    x, y, th = start_pose
    out = []
    for i in range(n):
        d = speed * dt * i
        out.append(est.update(imu(x + d * math.cos(th), y + d * math.sin(th), th, stamp=t0 + dt * i,
                                  seq=seq0 + i, v=speed)))
    return out


def test_odometry_restart_reinitialises_and_keeps_the_world_frame():
    est = RobotStateEstimator()
    states = _drive(est, X0, 21)                     # 2 s at 0.5 m/s -> x_v = (1.0, 0, 0)
    assert states[-1].x == pytest.approx(1.0, abs=1e-9)
    # The robot app restarts: odometry begins again at (0, 0, 0) while the robot stands still.
    s = est.update(imu(0.0, 0.0, 0.0, stamp=2.1, seq=21))
    assert s.restarted and est.restarts == 1
    assert (s.x, s.y, s.theta) == pytest.approx((1.0, 0.0, 0.0), abs=1e-9)     # continuous
    # Moving 0.3 m forward in the new odometry is 0.3 m forward in the unchanged start frame.
    s = est.update(imu(0.3, 0.0, 0.0, stamp=2.8, seq=22))
    assert not s.restarted
    assert (s.x, s.y, s.theta) == pytest.approx((1.3, 0.0, 0.0), abs=1e-9)


@pytest.mark.parametrize("algo", ["default", "ekf"])
def test_a_restarted_estimator_restored_from_its_snapshot_keeps_the_world_frame(algo):
    """Issue 12: a restarted estimation process took the mid-run pose as its origin."""
    cfg = PillarsConfig()
    est = ROBOT_STATE_ALGOS.make(algo, cfg.estimation.model_copy(update={"algo": algo}), cfg.robot)
    states = _drive(est, X0, 21)                     # 1.0 m along the start heading
    snap = est.snapshot()
    fresh = ROBOT_STATE_ALGOS.make(algo, cfg.estimation.model_copy(update={"algo": algo}), cfg.robot)
    fresh.restore(snap)
    # 5 s later (estimation was down, the robot stood): the same odometry pose is the same world pose
    odom = compose(X0, (1.0, 0.0, 0.0))
    s = fresh.update(imu(*odom, stamp=2.0 + 5.0, seq=40))
    assert not s.restarted and fresh.x0 == pytest.approx(X0)
    assert (s.x, s.y) == pytest.approx((states[-1].x, states[-1].y), abs=1e-6)
    # without the snapshot: a new origin where it stands, the world moved by a metre
    other = ROBOT_STATE_ALGOS.make(algo, cfg.estimation.model_copy(update={"algo": algo}), cfg.robot)
    assert (other.update(imu(*odom, stamp=7.0, seq=40)).x, other.x0) == (pytest.approx(0.0), pytest.approx(odom))


def test_a_restored_estimator_meeting_restarted_odometry_continues_from_the_last_pose():
    est = RobotStateEstimator()
    _drive(est, X0, 21)
    fresh = RobotStateEstimator()
    fresh.restore(est.snapshot())
    # the robot app restarted too while estimation was down: its odometry begins at (0, 0, 0); 30 s passed, so the
    # time-scaled jump rule alone (max(1 m, 4 m/s × 30 s)) would have let 1.2 m pass as driving
    s = fresh.update(imu(0.0, 0.0, 0.0, stamp=32.0, seq=0))
    assert s.restarted
    assert (s.x, s.y) == pytest.approx((1.0, 0.0), abs=1e-6)


def test_a_restored_estimator_takes_a_turn_in_place_meanwhile_for_a_turn():
    # the supervisor's look-around turns the robot on while estimation is down: the same odometry, turned
    est = RobotStateEstimator()
    _drive(est, X0, 21)
    last = est.update(imu(X0[0] + 1.0 * math.cos(X0[2]), X0[1] + 1.0 * math.sin(X0[2]), X0[2], stamp=2.2, seq=22))
    fresh = RobotStateEstimator()
    fresh.restore(est.snapshot())
    s = fresh.update(imu(X0[0] + 1.0 * math.cos(X0[2]), X0[1] + 1.0 * math.sin(X0[2]), X0[2] - 1.2,
                         stamp=10.8, seq=23))
    assert not s.restarted and fresh.x0 == pytest.approx(est.x0)
    assert (s.x, s.y) == pytest.approx((last.x, last.y), abs=1e-6) and s.theta == pytest.approx(last.theta - 1.2)


def test_a_malformed_snapshot_is_refused():
    for bad in ({}, {"x0": [1, 2], "last_imu": [0, 0, 0, 0, 0], "last_x_v": [0, 0, 0, 0]},
                {"x0": [0, 0, 0], "last_imu": [0, 0, 0, 0, 0], "last_x_v": ["a", 0, 0, 0]}):
        with pytest.raises(ValueError):
            RobotStateEstimator().restore(bad)


def test_odometry_restart_reset_mode_takes_a_fresh_x0():
    est = RobotStateEstimator(on_restart="reset")
    _drive(est, X0, 11)
    s = est.update(imu(5.0, 5.0, 1.0, stamp=1.1, seq=11))
    assert s.restarted and est.x0 == (5.0, 5.0, 1.0)
    assert (s.x, s.y, s.theta) == pytest.approx((0, 0, 0), abs=1e-12)


def test_no_false_restart():
    est = RobotStateEstimator.from_config(PillarsConfig().estimation, PillarsConfig().robot)
    states = _drive(est, X0, 30, speed=2.0)          # the physical top speed: 0.2 m per message
    assert not any(s.restarted for s in states)
    last = states[-1]
    # A 5 s gap in the messages, in which the robot drove 2.5 m: not a restart (2·v_max·Δt = 20 m).
    p = compose(X0, (last.x + 2.5, 0.0, 0.0))
    s = est.update(imu(*p, stamp=2.9 + 5.0, seq=30))
    assert not s.restarted and s.x == pytest.approx(last.x + 2.5, abs=1e-9)
    # The gateway restarts (seq back to 0) while the odometry continues: not a restart either.
    s = est.update(imu(*compose(X0, (s.x + 0.05, 0.0, 0.0)), stamp=8.0, seq=0))
    assert not s.restarted and est.restarts == 0
    # A turn of 1.5 rad within 0.1 s is.
    s = est.update(imu(*compose(X0, (s.x, 0.0, 1.5)), stamp=8.1, seq=1))
    assert s.restarted


def test_registries():
    cfg = PillarsConfig()
    assert ROBOT_STATE_ALGOS.get("default") is RobotStateEstimator
    assert isinstance(ROBOT_STATE_ALGOS.make("default", cfg.estimation, cfg.robot), RobotStateEstimator)
    assert MAPPING_ALGOS.get("simple") is SimpleMapping and MAPPING_ALGOS.get("tracking") is TrackingMapping
    mp = MAPPING_ALGOS.make(cfg.estimation.mapping.algo, cfg.estimation.mapping)
    assert isinstance(mp, TrackingMapping)
    assert (mp.range_max, mp.motion_max, mp.forget_after) == (10.0, 0.5, 30.0)
    assert (mp.min_obs, mp.confirm_window, mp.forget_after_person) == (3, 1.5, 3.0)


# ---- Simple Mapping ----------------------------------------------------------------------------------------
def mapping(**kw):
    return SimpleMapping(**{"range_max": 10.0, "motion_max": 0.5, "forget_after": 30.0, **kw})


def test_range_gate_and_empty_slots():
    mp = mapping()
    objs = mp.update([det(9.9, 0.0), det(7.2, 7.2), det(0.0, 0.0), det(3.0, -1.0)], (0, 0, 0), 1.0)
    # 7.2·√2 = 10.18 m is out of range; (0, 0) is the robot's "no detection" slot.
    assert sorted((round(o.x, 6), round(o.y, 6)) for o in objs) == [(3.0, -1.0), (9.9, 0.0)]


def test_detection_placed_with_a_rotated_robot():
    mp = mapping()
    # Robot at (1, 2) facing +y: 2 m ahead and 0.5 m to its left is world (0.5, 4).
    objs = mp.update([det(2.0, 0.5)], (1.0, 2.0, math.pi / 2), 5.0)
    assert (objs[0].x, objs[0].y) == pytest.approx((0.5, 4.0), abs=1e-9)
    assert (objs[0].id, objs[0].first_seen, objs[0].last_seen, objs[0].n_obs) == (1, 5.0, 5.0, 1)
    # The same object seen from a different pose is associated, not duplicated.
    pose = (0.5, 2.0, 0.0)                               # 2 m below it, facing +x -> body (0, 2)
    objs = mp.update([det(0.05, 2.02)], pose, 5.2)
    assert len(objs) == 1 and objs[0].n_obs == 2
    assert (objs[0].x, objs[0].y) == pytest.approx((0.525, 4.01), abs=1e-9)


def test_slightly_moved_object_keeps_its_id():
    mp = mapping()
    mp.update([det(2.0, 0.0)], (0, 0, 0), 0.0)
    objs = mp.update([det(2.2, 0.1)], (0, 0, 0), 0.2)
    assert [o.id for o in objs] == [1]
    assert objs[0].n_obs == 2 and objs[0].last_seen == 0.2 and objs[0].first_seen == 0.0
    assert (objs[0].x, objs[0].y) == pytest.approx((2.1, 0.05), abs=1e-9)   # mean of the two
    # Farther than motion_max: a new object with the next id.
    objs = mp.update([det(2.9, 0.1)], (0, 0, 0), 0.4)
    assert [o.id for o in objs] == [1, 2]


def test_two_close_objects_stay_two():
    mp = mapping()
    mp.update([det(3.0, 0.0), det(3.0, 0.4)], (0, 0, 0), 0.0)
    assert len(mp) == 2
    # d1 is within motion_max of both, nearest to B; d2 is nearest to A.  The first-match rule of the
    # original would give both to A; the assignment gives one each.
    for k in range(5):
        objs = mp.update([det(3.0, 0.22), det(3.0, -0.1)], (0, 0, 0), 0.2 * (k + 1))
        assert [o.id for o in objs] == [1, 2]
        assert [o.n_obs for o in objs] == [k + 2, k + 2]
    a, b = objs
    assert a.y == pytest.approx(-0.1, abs=0.01) and b.y == pytest.approx(0.22, abs=0.01)


@pytest.mark.parametrize("algo", ["simple", "tracking"])
def test_an_object_inside_another_is_part_of_it(algo):
    """Two solid bodies cannot overlap: a second box on a 0.3-m crate's face, mapped as a 0.05-m object on its
    surface, closed the passage beside the crate.  Touching objects stay two."""
    mp = MAPPING_ALGOS.make(algo, PillarsConfig().estimation.mapping.model_copy(update={"min_obs": 1}))
    for k in range(4):
        t = 0.2 * k
        objs = mp.update([m.ObjectPosition(x=2.0, y=0.0, radius=0.3),
                          m.ObjectPosition(x=1.95, y=-0.26, radius=0.05),         # inside the crate
                          m.ObjectPosition(x=2.1, y=0.2, radius=0.0),             # inside, extent unknown
                          m.ObjectPosition(x=2.0, y=0.75, radius=0.12),           # beside it, 0.33 m off its face
                          m.ObjectPosition(x=2.0, y=0.99, radius=0.12)], (0, 0, 0), t)  # touching that one
    assert [(round(o.x, 2), round(o.y, 2)) for o in objs] == [(2.0, 0.0), (2.0, 0.75), (2.0, 0.99)]
    crate = objs[0]
    assert crate.id == 1 and crate.radius == pytest.approx(0.3) and crate.n_obs == 12  # its parts' detections too


def test_labels_are_not_mixed():
    mp = mapping()
    mp.update([det(3.0, 0.0, "object")], (0, 0, 0), 0.0)
    objs = mp.update([det(3.1, 0.0, "person")], (0, 0, 0), 0.2)
    assert [(o.id, o.label) for o in objs] == [(1, "object"), (2, "person")]


def test_all_five_slots_are_read():
    mp = mapping()
    slots = [det(1.0 + i, 0.3 * i) for i in range(5)]
    objs = mp.update(slots, (0, 0, 0), 0.0)
    assert len(objs) == 5
    assert any(o.x == pytest.approx(5.0) and o.y == pytest.approx(1.2) for o in objs)   # the 5th slot


def test_forgets_only_objects_that_should_have_been_seen():
    mp = mapping(forget_after=30.0)
    # One object ahead, one behind the robot, one ahead but beyond range_max.
    mp.update([det(2.0, 0.0), det(-2.0, 0.0), det(9.5, 0.0)], (0, 0, 0), 0.0)
    mp.update([], (-1.0, 0.0, 0.0), 0.1)                 # the robot backs up: the far one is out of range
    for k in range(1, 149):                               # up to t = 29.7 s
        t = 0.1 + 0.2 * k
        mp.update([], (-1.0, 0.0, 0.0), t)
    assert len(mp) == 3                                   # not yet forget_after
    for k in range(149, 153):                             # up to t = 30.5 s
        t = 0.1 + 0.2 * k
        mp.update([], (-1.0, 0.0, 0.0), t)
    remaining = mp.objects
    assert sorted(o.x for o in remaining) == [-2.0, 9.5]  # behind / out of range: kept
    # Ids are never reused.
    objs = mp.update([det(1.0, 1.0)], (0, 0, 0), t + 0.2)
    assert max(o.id for o in objs) == 4


def test_a_gap_in_p_obj_does_not_forget():
    mp = mapping(forget_after=5.0)
    mp.update([det(2.0, 0.0)], (0, 0, 0), 0.0)
    mp.update([], (0, 0, 0), 60.0)                        # perception was down for a minute
    assert len(mp) == 1


# ---- confirmation and person forgetting (the configured mapping) --------------------------------------------
def configured_mapping():
    mcfg = PillarsConfig().estimation.mapping       # min_obs 3, confirm_window 1.5 s, persons 3 s
    return MAPPING_ALGOS.make(mcfg.algo, mcfg)


def test_a_single_spurious_detection_never_reaches_the_map():
    mp = configured_mapping()
    # One depth phantom at (3.47, 1.18) among a real object seen every 0.2 s.
    assert mp.update([det(2.0, 0.0), det(3.47, 1.18)], (0, 0, 0), 0.0) == []
    published = []
    for k in range(1, 20):                                # 3.8 s: well past confirm_window
        published.append(mp.update([det(2.0, 0.0)], (0, 0, 0), 0.2 * k))
    assert all(all(abs(o.x - 3.47) > 0.5 for o in objs) for objs in published)
    assert [(o.id, round(o.x, 6)) for o in published[-1]] == [(1, 2.0)]
    assert len(mp) == 1                                   # the phantom was dropped, not kept tentative


def _confirmed_then_silent(mp, dets, pose=(0, 0, 0), n_seen=4, until=10.0):
    """Detect `dets` n_seen times 0.1 s apart, then nothing until `until`; the published maps after each update."""
    t, out = 0.0, []
    for k in range(n_seen):
        t = 0.1 * k
        out.append(mp.update(dets, pose, t))
    while t < until:
        t += 0.1
        out.append(mp.update([], pose, t))
    return out


def test_a_phantom_in_clear_view_is_dropped_for_want_of_detections():
    """4a: confirmed by 4 detections, then never detected again while in plain view 2 m ahead: dropped after
    weak_forget_after (3 s), not the 30 s of forget_after (a phantom in a passage blocked mixed_sizes)."""
    cfg = PillarsConfig().estimation.mapping
    mp = configured_mapping()
    maps = _confirmed_then_silent(mp, [m.ObjectPosition(x=2.0, y=0.1, label="object", radius=0.06)])
    t_gone = next(0.1 * (k - 3) for k, objs in enumerate(maps) if k > 3 and not objs)
    assert cfg.weak_forget_after <= t_gone <= cfg.weak_forget_after + 0.3


def test_negative_evidence_needs_a_clear_view_and_spares_well_seen_objects():
    cfg = PillarsConfig().estimation.mapping
    # seen many times (a real object the detector now misses): kept by forget_after
    mp = configured_mapping()
    assert _confirmed_then_silent(mp, [det(2.0, 0.0)], n_seen=cfg.weak_obs)[-1] != []
    # far (6 m), or at the edge of the view: not a clear view, kept
    for x, y in ((6.0, 0.0), (2.0, 0.95)):
        mp = configured_mapping()
        assert _confirmed_then_silent(mp, [det(x, y)])[-1] != [], (x, y)
    # hidden behind a nearer object the camera keeps seeing: kept
    mp = configured_mapping()
    near = m.ObjectPosition(x=1.2, y=0.0, label="object", radius=0.2)
    t, maps = 0.0, []
    for k in range(4):
        t = 0.1 * k
        mp.update([near, det(3.0, 0.05)], (0, 0, 0), t)
    while t < 10.0:
        t += 0.1
        maps.append(mp.update([near], (0, 0, 0), t))
    assert len(maps[-1]) == 2
    # a person is not static: his own rule (forget_after_person), not this one
    mp = configured_mapping()
    assert [o.label for o in _confirmed_then_silent(mp, [det(2.0, 0.0, "person")], until=2.5)[-1]] == ["person"]


def test_three_consistent_detections_are_confirmed_and_keep_their_id():
    mp = configured_mapping()
    assert mp.update([det(3.0, 1.0)], (0, 0, 0), 0.0) == []
    assert mp.update([det(3.02, 1.0)], (0, 0, 0), 0.5) == []
    objs = mp.update([det(2.98, 1.0)], (0, 0, 0), 1.0)
    assert [(o.id, o.n_obs, o.first_seen) for o in objs] == [(1, 3, 0.0)]
    assert (objs[0].x, objs[0].y) == pytest.approx((3.0, 1.0), abs=1e-9)     # "tracking": the running mean
    for k in range(3, 10):
        objs = mp.update([det(3.0, 1.0)], (0, 0, 0), 0.5 * k)
        assert [o.id for o in objs] == [1]
    # A second object confirmed later gets id 2; a tentative one that failed took no id.
    mp.update([det(5.0, -1.0)], (0, 0, 0), 5.0)           # never seen again: dropped
    for k in range(3):
        objs = mp.update([det(3.0, 1.0), det(4.0, 0.0)], (0, 0, 0), 7.0 + 0.2 * k)
    assert [(o.id, round(o.x, 3)) for o in objs] == [(1, 3.0), (2, 4.0)]


def test_detections_spread_over_more_than_confirm_window_are_not_confirmed():
    mp = configured_mapping()
    for t in (0.0, 0.8, 1.6, 2.4):                        # every 0.8 s: never 3 within 1.5 s of the first
        objs = mp.update([det(3.0, 1.0)], (0, 0, 0), t)
        assert objs == []


def test_a_person_is_forgotten_in_view_or_not_a_static_object_out_of_view_stays():
    mp = configured_mapping()
    # A person ahead, a static object ahead; both confirmed.
    for k in range(3):
        objs = mp.update([det(2.0, 0.0, "person"), det(3.0, 1.5)], (0, 0, 0), 0.2 * k)
    assert sorted(o.label for o in objs) == ["object", "person"]
    # The robot turns round (both now behind it) and nothing is seen for 3.2 s.
    turned = (0.0, 0.0, math.pi)
    for k in range(3, 16):                                # up to t = 3.0 s (2.6 s unseen): person still kept
        objs = mp.update([], turned, 0.2 * k)
    assert sorted(o.label for o in objs) == ["object", "person"]
    for k in range(16, 19):                               # up to t = 3.6 s: 3.2 s > forget_after_person unseen
        objs = mp.update([], turned, 0.2 * k)
    assert [(o.id, o.label) for o in objs] == [(2, "object")]
    # The static object out of view stays for much longer than forget_after_person.
    for k in range(18, 200):                              # up to t = 39.8 s, beyond forget_after too
        objs = mp.update([], turned, 0.2 * k)
    assert [o.label for o in objs] == ["object"]


def test_a_person_in_view_but_not_detected_is_forgotten_after_forget_after_person():
    mp = configured_mapping()
    for k in range(3):
        mp.update([det(2.0, 0.0, "person")], (0, 0, 0), 0.2 * k)
    objs = mp.update([det(2.0, 0.0, "person")], (0, 0, 0), 1.0)
    assert [o.id for o in objs] == [1]
    for k in range(1, 30):                                # p_obj every 0.1 s without him, up to t = 3.9 s
        objs = mp.update([], (0, 0, 0), 1.0 + 0.1 * k)
    assert [o.id for o in objs] == [1]                    # 2.9 s unseen
    for k in range(30, 32):
        objs = mp.update([], (0, 0, 0), 1.0 + 0.1 * k)
    assert objs == []                                     # 3.1 s unseen


# ---- Tracking Mapping: a Kalman filter per person -----------------------------------------------------------
def _walker(t, v=(0.0, 0.25), p0=(2.0, -1.0)):
    return p0[0] + v[0] * t, p0[1] + v[1] * t


def _walk_through_gap(mp, rng, v=(-0.06, 0.25), gap=(1.2, 3.7), noise=0.04):
    """Detections of a walker every 0.2 s (robot at the origin, heading 0), none during `gap`: ids seen."""
    ids = []
    for k in range(31):
        t = 0.2 * k
        if gap[0] < t < gap[1]:
            objs = mp.update([], (0.0, 0.0, 0.0), t)
        else:
            x, y = _walker(t, v)
            objs = mp.update([det(x + noise * rng.standard_normal(), y + noise * rng.standard_normal(), "person")],
                             (0.0, 0.0, 0.0), t)
        ids += [o.id for o in objs]
    return sorted(set(ids)), objs


def test_tracking_keeps_a_walker_through_a_detection_gap_where_simple_mapping_loses_him():
    """2.5 s unseen (out of view while the robot turns): the walker is 0.6 m further on.  The simple map
    starts a second person there (Prediction loses the track); the tracker keeps id 1 and his velocity."""
    import numpy as np
    v = (-0.06, 0.25)
    ids, objs = _walk_through_gap(mapping(min_obs=3, forget_after_person=3.0), np.random.default_rng(1), v)
    assert ids == [1, 2]
    mp = TrackingMapping(10.0, 0.5, 30.0, min_obs=3, forget_after_person=3.0)
    ids, objs = _walk_through_gap(mp, np.random.default_rng(1), v)
    assert ids == [1]
    x, y = _walker(6.0, v)
    assert math.hypot(objs[0].x - x, objs[0].y - y) < 0.06
    vx, vy = mp.velocity(1)
    assert math.hypot(vx - v[0], vy - v[1]) < 0.06
    assert mp.velocity(99) is None
    # map_obj carries it, with its 1-σ (below the filter's start, 0.7 m/s, after 5 s of detections)
    (o,) = mp.objects
    assert (o.vx, o.vy) == (vx, vy) and 0.0 < o.v_std < 0.2


def test_the_map_publishes_no_velocity_for_static_objects():
    mp = TrackingMapping(10.0, 0.5, 30.0, min_obs=2)
    for k in range(5):
        objs = mp.update([det(1.5, 0.2), det(2.5, -0.4, "person")], (0.0, 0.0, 0.0), 0.2 * k)
    marker, person = sorted(objs, key=lambda o: o.label)
    assert (marker.vx, marker.vy, marker.v_std) == (0.0, 0.0, 0.0)
    assert person.v_std > 0.0 and math.hypot(person.vx, person.vy) < 0.05      # he stands


def test_a_walker_seen_by_boxes_cut_by_the_image_side_keeps_his_track_across_the_ray():
    """A walker comes at the robot along y = 1 at 0.25 m/s; for his last 2 s the image's side cuts his box, which
    puts the detections 0.25 m towards the image centre (y = 0.75) and p_obj says so (`cut`).  Those
    detections are trusted along the ray only: his track stays within 0.12 m of his line and his velocity
    across it under 0.06 m/s; trusted as full ones they pulled him 0.2 m into the robot's way."""
    import numpy as np
    rng = np.random.default_rng(3)

    def run(flag):
        mp = TrackingMapping(10.0, 0.5, 30.0, min_obs=3, forget_after_person=3.0)
        for k in range(26):
            t = 0.2 * k
            x, y = 4.0 - 0.25 * t, 1.0
            cut = t > 3.0
            d = m.ObjectPosition(x=x + 0.02 * rng.standard_normal(),
                                 y=(y - 0.25 if cut else y) + 0.02 * rng.standard_normal(), label="person",
                                 radius=0.0 if cut else 0.33, cut=cut and flag)
            objs = mp.update([d], (0.0, 0.0, 0.0), t)
        (o,) = objs
        return o, mp.velocity(o.id)

    o, (vx, vy) = run(True)
    assert abs(o.y - 1.0) < 0.12 and abs(vy) < 0.06 and vx == pytest.approx(-0.25, abs=0.06)
    o, (vx, vy) = run(False)                         # the same boxes, not flagged: full trust
    assert o.y < 0.85


def test_a_crosser_at_the_image_side_is_tracked_across_the_ray_from_his_visible_edge():
    """person_crossing: a walker crossing at the edge of the view, his box cut by the image's side for 2 s while
    he walks across the ray at 0.12 m/s.  Along the ray only, his track kept the cross-range velocity of his
    first detections (here 0): 20° off his heading.  With p_obj's edge_y (the side of his box inside the image)
    and his radius known from uncut boxes, his centre lies his radius beyond that edge: the track follows him
    across the ray, within 0.1 m, and his cross-range velocity within 0.05 m/s (range only: 0.04 m/s off, here
    0.017)."""
    import numpy as np
    rng = np.random.default_rng(5)
    R = 0.33                                        # his radius as his uncut boxes give it

    def run(with_edge):
        mp = TrackingMapping(10.0, 0.5, 30.0, min_obs=3, forget_after_person=3.0)
        for k in range(26):
            t = 0.2 * k
            x, y = 3.0 - 0.2 * t, -1.6 + 0.12 * max(0.0, t - 1.0)     # the ray's side is -y: the image's right
            cut = t > 2.0
            visible = 0.4 * R                       # the part inside the image, from his left edge
            edge = y + R                            # his left edge (towards the image centre)
            dy = 0.02 * rng.standard_normal()
            d = m.ObjectPosition(x=x + 0.02 * rng.standard_normal(),
                                 y=(edge - 0.5 * visible if cut else y) + dy, label="person",
                                 radius=0.0 if cut else R, cut=cut,
                                 edge_y=(edge + dy) if cut and with_edge else None)
            objs = mp.update([d], (0.0, 0.0, 0.0), t)
        (o,) = objs
        return o, mp.velocity(o.id)

    y_true = -1.6 + 0.12 * 4.0
    o, (vx, vy) = run(True)
    assert abs(o.y - y_true) < 0.1 and vy == pytest.approx(0.12, abs=0.05), (o, vx, vy)
    err_edge = abs(vy - 0.12)
    o, (vx, vy) = run(False)                         # the same boxes without their edge: range only
    assert abs(vy - 0.12) > 0.03 and abs(vy - 0.12) > 2 * err_edge, (vy, err_edge)


def test_a_person_seen_again_after_a_gap_takes_his_mean_velocity_over_it():
    """two_persons: a head-on walker at 0.8 m/s, last estimated at 0.43 m/s, unseen for 2.4 s: the
    white-acceleration filter brought him back at 1.20 m/s (it puts the whole change at the end of the gap,
    about doubling it).  Seen again after more than REACQUIRE_GAP, his velocity is the chord over the gap."""
    tr = PersonTrack(5.0, 1.6, 0.0, meas_std=0.1, accel_std=0.3, speed0_std=0.7)
    for k in range(1, 8):                           # 0.43 m/s for 1.4 s
        tr.update(5.0 - 0.43 * 0.2 * k, 1.6, 0.2 * k)
    x_last = 5.0 - 0.43 * 1.4
    tr.update(x_last - 0.8 * 2.4, 1.6, 1.4 + 2.4)   # 2.4 s later, walked at 0.8 m/s meanwhile
    assert tr.velocity[0] == pytest.approx(-0.8, abs=0.1), tr.velocity
    # within REACQUIRE_GAP the filter's own update stands (0.2 s steps as before)
    tr2 = PersonTrack(5.0, 1.6, 0.0, meas_std=0.1, accel_std=0.3, speed0_std=0.7)
    for k in range(1, 8):
        tr2.update(5.0 - 0.43 * 0.2 * k, 1.6, 0.2 * k)
    before = tr2.velocity[0]
    tr2.update(x_last - 0.8 * 0.2, 1.6, 1.6)
    assert -0.8 < tr2.velocity[0] < before + 1e-9


def test_person_track_is_exact_on_noise_free_constant_velocity():
    tr = PersonTrack(1.0, 2.0, 0.0, meas_std=0.05, accel_std=0.5, speed0_std=1.0)
    for k in range(1, 30):
        tr.update(1.0 + 0.3 * 0.2 * k, 2.0 - 0.1 * 0.2 * k, 0.2 * k)
    assert tr.velocity == pytest.approx((0.3, -0.1), abs=2e-3)
    s, P = tr.predicted(tr.t + 2.0)
    assert s[:2] == pytest.approx((1.0 + 0.3 * 7.8, 2.0 - 0.1 * 7.8), abs=5e-3)
    assert P[0, 0] > tr.P[0, 0]                      # prediction grows the uncertainty
    s_old, _ = tr.predicted(tr.t - 1.0)              # an older stamp: no change (out-of-order p_obj)
    assert s_old == pytest.approx(tr.s)


def test_tracking_associates_static_objects_as_simple_mapping_does_and_averages_them():
    """Same ids, counts and times as "simple"; the position is the running mean of the world-frame detections
    (a static object does not move), where "simple" keeps its moving average."""
    import numpy as np

    from common.geometry import body_to_world, world_to_body
    rng = np.random.default_rng(3)
    a, b = mapping(min_obs=3), TrackingMapping(10.0, 0.5, 30.0, min_obs=3)
    seen = []
    for k in range(20):
        pose = (0.05 * k, 0.0, 0.01 * k)
        # two static objects at (1.5, 0.3) and (2.3, -0.3) in the world, seen with 3 cm noise
        dets = [det(*(np.array(world_to_body(pose, wx, wy)) + 0.03 * rng.standard_normal(2)), "object")
                for wx, wy in ((1.5, 0.3), (2.3, -0.3))]
        seen.append([body_to_world(pose, d.x, d.y) for d in dets])
        oa, ob = a.update(dets, pose, 0.2 * k), b.update(dets, pose, 0.2 * k)
        assert [(o.id, o.n_obs, o.last_seen) for o in oa] == [(o.id, o.n_obs, o.last_seen) for o in ob]
    mean = np.mean(np.array(seen), axis=0)
    assert [(o.x, o.y) for o in ob] == [pytest.approx(tuple(m)) for m in mean]


def test_pose_history_interpolates_and_refuses_far_times():
    h = PoseHistory(tolerance=0.25)
    h.add(10.0, (0.0, 0.0, 3.0))
    h.add(11.0, (1.0, 2.0, -3.0))
    x, y, th = h.at(10.5)
    assert (x, y) == pytest.approx((0.5, 1.0))
    assert abs(th) == pytest.approx(math.pi, abs=1e-9)    # through ±π, not through 0
    assert h.at(9.8) == (0.0, 0.0, 3.0) and h.at(11.2) == (1.0, 2.0, -3.0)
    assert h.at(9.5) is None and h.at(11.5) is None
    h.add(5.0, (9.0, 9.0, 0.0))                           # time went back: old entries dropped
    assert h.at(10.5) is None and h.at(5.0) == (9.0, 9.0, 0.0)


def test_pose_history_snaps_to_a_stamp_within_snap():
    """Mapping places a p_obj stamped 1-2 ms after an x_imu with that x_imu's pose, whether the next x_imu has
    come yet or not (interpolating once it had made the map depend on the order the two arrived in)."""
    h = PoseHistory()
    h.add(10.0, (0.0, 0.0, 0.0))
    assert h.at(10.0015, snap=0.02) == (0.0, 0.0, 0.0)
    h.add(10.2, (0.05, 0.0, 0.1))
    assert h.at(10.0015, snap=0.02) == (0.0, 0.0, 0.0)            # the same pose with the next x_imu in
    assert h.at(10.0015)[0] == pytest.approx(0.05 * 0.0015 / 0.2)  # without snap: interpolated
    assert h.at(10.19, snap=0.02) == (0.05, 0.0, 0.1)              # the nearer of two stamps
    assert h.at(10.1, snap=0.02)[0] == pytest.approx(0.025)        # none within snap: interpolated


# ---- the service over Zenoh --------------------------------------------------------------------------------
def test_service_publishes_x_v_and_map():
    from services.estimation.service import run
    cfg = config_from_dict({"estimation": {"state_timeout": 0.3, "mapping": {"dt": 0.05}}})
    x_v, maps = [], []
    with in_process_service("estimation", run, cfg, join_timeout=3.0) as (tb, start):
        clock = tb.clock
        tb.subscribe("x_v", x_v.append)
        tb.subscribe("map_obj", maps.append)
        pub_imu, pub_pobj = tb.publisher("x_imu"), tb.publisher("p_obj")
        th = start()
        assert wait_until(lambda: pub_imu.matched() and pub_pobj.matched(), timeout=30.0)
        assert x_v == []                                  # nothing before the first x_imu
        # X0, stamped 1 s ago (a π/2 turn within a few ms would be an odometry restart).
        pub_imu.publish(stamp=clock.now() - 1.0, x=X0[0], y=X0[1], theta=X0[2], v=0.0, w=0.0)
        # Robot turned by π/2 and moved 1 m ahead: x_v (1, 0, π/2).
        assert wait_until(lambda: len(x_v) > 0)
        p = compose(X0, (1.0, 0.0, math.pi / 2))
        pub_imu.publish(x=p[0], y=p[1], theta=p[2], v=0.2, w=0.0)
        assert wait_until(lambda: any(abs(s.x - 1.0) < 1e-9 for s in x_v))
        s = x_v[-1]
        assert (s.x, s.y, s.theta, s.v) == pytest.approx((1.0, 0.0, math.pi / 2, 0.2), abs=1e-9)
        assert s.header.valid and s.header.frame == "world"
        # An object 2 m ahead of the robot lies at world (1, 2); it is published once min_obs (3)
        # detections confirm it, not after the first.
        pub_pobj.publish(objects=[m.ObjectPosition(x=2.0, y=0.0), m.ObjectPosition(x=0.0, y=0.0)])
        n_maps = len(maps)
        assert wait_until(lambda: len(maps) > n_maps + 4)   # the first p_obj has been placed by now
        assert not any(mm.objects for mm in maps)
        for _ in range(2):
            time.sleep(0.05)
            pub_imu.publish(x=p[0], y=p[1], theta=p[2], v=0.0, w=0.0)      # a pose for the new p_obj
            pub_pobj.publish(objects=[m.ObjectPosition(x=2.0, y=0.0), m.ObjectPosition(x=0.0, y=0.0)])
        assert wait_until(lambda: any(mm.objects for mm in maps))
        obj = next(mm for mm in maps if mm.objects).objects
        assert len(obj) == 1 and (obj[0].x, obj[0].y) == pytest.approx((1.0, 2.0), abs=1e-6)
        # No more x_imu: x_v turns invalid after state_timeout.
        assert wait_until(lambda: not x_v[-1].header.valid, timeout=2.0)
    assert not th.is_alive()


def test_service_without_mapping_publishes_no_map():
    from services.estimation.service import run
    cfg = config_from_dict({"estimation": {"mapping": {"active": False}}})
    x_v, maps = [], []
    with in_process_service("estimation", run, cfg, join_timeout=3.0) as (tb, start):
        tb.subscribe("x_v", x_v.append)
        tb.subscribe("map_obj", maps.append)
        start()
        time.sleep(0.2)
        tb.publisher("x_imu").publish(x=1.0, y=1.0, theta=0.0, v=0.0, w=0.0)
        assert wait_until(lambda: len(x_v) >= 3)
        assert maps == []
        assert not any(t.name == "mapping" for t in threading.enumerate())


def test_pose_history_same_stamp_newest_wins():
    from common.pose_history import PoseHistory
    h = PoseHistory()
    h.add(10.0, (0.0, 0.0, 0.0))
    h.add(10.0, (0.0, 0.0, 1.0))
    assert h.at(10.0) == pytest.approx((0.0, 0.0, 1.0))
