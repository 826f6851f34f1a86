"""The gateway's safety supervisor (services/loomo_gateway/supervisor.py) on the cases of issue 11: it brakes when
the robot could not stop before an object or a person, whatever control sent, and lets everything else pass."""
import math
from dataclasses import replace

import numpy as np
import pytest

from common import messages as m
from common.config import PillarsConfig
from services.loomo_gateway.supervisor import (SafetySupervisor, SupervisedObject, SupervisorParams, UnseenPerson,
                                               objects_from_map_obj, objects_from_t_obj, persons_from_map_obj,
                                               escape_trajectory, reach_distance, stopping_trajectory)
from services.loomo_gateway.supervisor import (EVADE_HOLD, LANE_MARGIN, LANE_MEMORY, LANE_SPREAD, Walker,
                                               in_lane)

CFG = PillarsConfig()
P_DEFAULT = SupervisorParams.from_config(CFG)
P = replace(P_DEFAULT, scan_angle=0.0)       # the stopping checks below, without the look-around before driving


def static(id_, x, y, r=0.12, label="object"):
    return SupervisedObject(id_, label, r, np.zeros(1), np.array([x]), np.array([y]))


def looked_round(sup, pose=(0.0, 0.0, 0.0), t=0.0):
    """The camera's cone swept all round `pose` at time `t` (as the look-around before the first drive does):
    step 2c's ground is seen wherever no body hides it."""
    for h in np.linspace(-math.pi, math.pi, 24, endpoint=False):
        sup.ground.observe((pose[0], pose[1], pose[2] + h), [], t)
    return sup


def warmed(pose=(0.0, 0.0, 0.0), v=0.0, seconds=1.0):
    """A supervisor that has seen the robot at `pose` for `seconds` (so the ground ahead counts as seen), having
    looked round there first."""
    sup = SafetySupervisor(P)
    looked_round(sup, pose)
    for k in range(int(seconds / 0.05) + 1):
        sup.update(0.0, 0.0, (*pose, v, 0.0, 0.0), [], k * 0.05, 0.0)
    return sup, int(seconds / 0.05) * 0.05 + 0.05


def state(pose=(0.0, 0.0, 0.0), v=0.0, w=0.0, age=0.02):
    return (*pose, v, w, age)


def test_stopping_trajectory_holds_then_brakes_along_the_same_arc():
    t, x, y, th = stopping_trajectory((0.0, 0.0, 0.0), 0.5, 0.0, 0.5, latency=0.2, decel=1.0)
    assert t[-1] == pytest.approx(0.2 + 0.5, abs=1e-9)
    assert x[-1] == pytest.approx(0.5 * 0.2 + 0.5 ** 2 / 2, abs=0.02)
    assert np.allclose(y, 0.0) and np.allclose(th, 0.0)
    _, x, y, th = stopping_trajectory((0.0, 0.0, 0.0), 0.4, 0.8, 0.4, latency=0.2, decel=1.0)
    assert y[-1] > 0 and th[-1] > 0                                                  # turns left
    # radius of the arc is v / w = 0.5 m: every point lies on that circle
    assert np.allclose(np.hypot(x, y - 0.5), 0.5, atol=0.01)
    # turning in place: no translation
    _, x, y, _ = stopping_trajectory((1.0, 2.0, 0.3), 0.0, 1.0, 0.0, latency=0.2, decel=1.0)
    assert np.allclose(x, 1.0) and np.allclose(y, 2.0)


def test_free_way_passes_unchanged():
    sup, now = warmed()
    d = sup.update(0.5, 0.1, state(v=0.5), [static(1, 3.0, 0.0)], now, 0.05)
    assert d.action == "pass" and (d.v, d.w) == (0.5, 0.1)
    assert d.clearance > 2.0


def test_brakes_before_an_object_it_could_not_stop_for():
    sup, now = warmed()
    # marker 0.55 m ahead: footprint + marker = 0.37, so 0.18 m of room; stopping from 0.5 m/s takes ~0.25 m
    d = sup.update(0.5, 0.0, state(v=0.5), [static(4, 0.55, 0.0)], now, 0.05)
    assert d.action in ("slow", "stop") and d.v < 0.5
    assert d.object_id == 4 and "object 4" in d.reason
    # the command sent keeps the margin at its stop, or is a full stop
    assert d.action == "stop" or d.clearance >= P.margin


def test_a_wide_object_from_its_extent_is_respected():
    """A row of touching objects mapped as one of radius 1.5 m: its centre is far, its face is near."""
    sup, now = warmed()
    wide = static(2, 2.0, 0.0, r=1.5)
    d = sup.update(0.5, 0.0, state(v=0.5), [wide], now, 0.05)
    assert d.action in ("slow", "stop")
    d_point = looked_round(SafetySupervisor(P)).update(0.5, 0.0, state(v=0.5), [static(2, 2.0, 0.0)], now, 0.05)
    assert d_point.action in ("pass", "limit_unseen")          # the same centre as a small marker: far away


def test_brakes_for_a_person_predicted_to_cross_the_path():
    sup, now = warmed()
    # a person 0.7 m to the right of a point 0.35 m ahead, walking left at 1.0 m/s: in the path within 0.7 s
    t = np.array([0.0, 0.5, 1.0, 1.5])
    person = SupervisedObject(7, "person", 0.25, t, np.full(4, 0.35), -0.7 + 1.0 * t)
    d = sup.update(0.5, 0.0, state(v=0.5), [person], now, 0.05)
    assert d.action in ("slow", "stop") and d.object_id == 7
    # the same person standing where he is now is no reason to brake
    still = SupervisedObject(7, "person", 0.25, np.zeros(1), np.array([0.35]), np.array([-0.7]))
    assert sup.update(0.5, 0.0, state(v=0.5), [still], now + 0.05, 0.05).action == "pass"


def test_a_robot_already_too_close_may_back_off_or_turn_but_not_approach():
    # (a robot without the lock-step app's ultrasonic stop, as the stream simulator: with it, the app holds this
    # robot, 0.03 m of front range from the marker, whatever is sent: see ..._a_decision_says_held)
    sup, now = warmed()
    sup.p = replace(P, ultrasonic_stop=0.0)
    near = static(3, 0.40, 0.0)                                # clearance 0.03 < margin
    assert sup.update(0.3, 0.0, state(), [near], now, 0.05).action == "stop"
    assert sup.update(-0.1, 0.0, state(), [near], now, 0.05).action == "pass"
    # backing off faster than v_unseen: the camera does not see behind the robot
    assert sup.update(-0.3, 0.0, state(), [near], now, 0.05).action == "limit_unseen"
    assert sup.update(0.0, 1.0, state(), [near], now, 0.05).action == "pass"


def test_a_stale_prediction_caps_the_speed_on_the_same_arc_and_says_so():
    """Issue 12: Prediction dead (the gateway names it in `degraded`): forwards at no more than v_degraded, v and w
    scaled together; a slower command and a turn in place pass unchanged; fresh again, the full speed."""
    sup, now = warmed()
    why = "prediction's newest t_obj 1.40 s old"
    d = sup.update(0.5, 0.2, state(v=0.5), [static(1, 3.0, 0.0)], now, 0.05, degraded=why)
    assert d.action == "limit_degraded" and d.reason == why
    assert d.v == pytest.approx(P.v_degraded) and d.w / d.v == pytest.approx(0.2 / 0.5)
    assert sup.update(-0.5, 0.0, state(), [], now, 0.05, degraded=why).v == pytest.approx(-P.v_degraded)
    slow = sup.update(0.1, 0.2, state(v=0.1), [], now, 0.05, degraded=why)
    assert slow.action == "pass" and (slow.v, slow.w) == (0.1, 0.2)
    turn = sup.update(0.0, 1.0, state(), [], now, 0.05, degraded=why)
    assert (turn.v, turn.w) == (0.0, 1.0)
    back = sup.update(0.5, 0.2, state(v=0.5), [static(1, 3.0, 0.0)], now, 0.05)
    assert back.action == "pass" and back.v == 0.5
    # the stopping check still runs on the capped command: a marker close ahead slows it further
    near = sup.update(0.5, 0.0, state(), [static(2, 0.42, 0.0)], now, 0.05, degraded=why)
    assert near.action == "slow" and 0.0 <= near.v < P.v_degraded


def test_speed_is_capped_towards_ground_not_seen_long_enough():
    sup, now = warmed(pose=(0.0, 0.0, 0.0))
    # the robot has just turned to face +y: the ground there was outside the camera's cone 0.6 s ago
    turned = (0.0, 0.0, math.pi / 2)
    d = sup.update(0.5, 0.0, state(pose=turned), [], now, 0.05)
    assert d.action == "limit_unseen" and d.v == pytest.approx(P.v_unseen)
    # after seen_time facing that way, the full speed passes
    for k in range(1, 16):
        d = sup.update(0.5, 0.0, state(pose=turned), [], now + 0.05 * k, 0.05)
    assert d.action == "pass" and d.v == 0.5
    # a crawl needs no look
    fresh = looked_round(SafetySupervisor(P))
    assert fresh.update(0.1, 0.0, state(), [], P.seen_time, 0.05).action == "pass"


def test_no_state_or_no_map_stops():
    sup, now = warmed()
    d = sup.update(0.4, 0.2, None, [], now, 0.05)
    assert d.action == "no_state" and (d.v, d.w) == (0.0, 0.0)
    d = sup.update(0.4, 0.2, state(age=2.0), [], now, 0.05)
    assert d.action == "no_state"
    d = sup.update(0.4, 0.2, state(), [], now, 5.0)
    assert d.action == "no_map" and (d.v, d.w) == (0.0, 0.0)
    assert sup.update(0.4, 0.2, state(), [], now, None).action == "no_map"
    d = sup.update(0.4, 0.2, state(), [], now, 0.05, perception_age=None)
    assert d.action == "no_perception" and (d.v, d.w) == (0.0, 0.0)
    assert sup.update(0.4, 0.2, state(), [], now, 0.05, perception_age=3.0).action == "no_perception"
    d = sup.update(0.4, 0.2, state(), [], now, 0.05, perception_age=0.1, perception_up=0.5)
    assert d.action == "no_perception" and "up for 0.50 s" in d.reason
    # standing still needs no map and no state
    assert sup.update(0.0, 0.0, state(), [], now, None).action == "pass"
    assert sup.update(0.0, 0.0, None, [], now, None).action == "pass"


def test_messages_become_objects_with_their_extent_and_predicted_times():
    hdr = m.Header(stamp=10.0, seq=0, source="t", frame="world")
    mo = m.MapObj(header=hdr, objects=[
        m.MappedObject(id=1, x=1.0, y=0.0, label="object", first_seen=0, last_seen=9, n_obs=3, radius=0.4),
        m.MappedObject(id=2, x=2.0, y=0.0, label="object", first_seen=0, last_seen=9, n_obs=3)])
    a, b = objects_from_map_obj(mo, P)
    assert a.radius == pytest.approx(0.4)
    assert b.radius == pytest.approx(CFG.planning.safety_radius_object - CFG.planning.margin_object
                                     - CFG.robot.footprint_radius)
    to = m.TObj(header=hdr, trajectories=[m.Trajectory(id=5, label="person", points=[
        m.TrajPoint(x=0.0, y=0.0, t=0.0), m.TrajPoint(x=1.0, y=0.0, t=1.0)])])
    (p,) = objects_from_t_obj(to, P, now=10.5)
    px, _ = p.position(np.array([0.0]))
    assert px[0] == pytest.approx(0.5)                          # half a second after the stamp
    assert p.radius == pytest.approx(0.25, abs=1e-9)


def test_a_person_follows_his_tracked_velocity_and_his_circle_holds_the_forecast_too():
    """The supervisor keeps to physics: a learned forecast that has a walker stop (prediction.algo lstm) does
    not move him off his constant-velocity track; his circle grows to hold the forecast's body as well.  A
    linear forecast is that track: nothing changes."""
    hdr = m.Header(stamp=10.0, seq=0, source="t", frame="world")
    ts = np.arange(5.0)
    stopping = [m.TrajPoint(x=2.6 - 0.25 * t + 0.1 * t * t / 2, y=0.0, t=t) for t in ts]   # decelerating 0.1 m/s²
    linear = [m.TrajPoint(x=2.6 - 0.25 * t, y=1.0, t=t) for t in ts]
    to = m.TObj(header=hdr, trajectories=[m.Trajectory(id=4, label="person", vx=-0.25, points=stopping),
                                          m.Trajectory(id=5, label="person", vx=-0.25, points=linear)])
    a, b = objects_from_t_obj(to, P, now=10.0)
    t = np.linspace(0.0, 4.0, 41)
    x, y = a.position(t)
    np.testing.assert_allclose(x, 2.6 - 0.25 * t, atol=1e-9)
    forecast = 2.6 - 0.25 * t + 0.05 * t * t
    assert np.all(np.abs(forecast - x) + a.radius <= a.radius_at(t) + 1e-9)       # its body inside the circle
    assert float(a.radius_at(np.array([4.0]))[0]) == pytest.approx(a.radius + 0.8)
    assert b.spread is None and b.radius_at(t) == b.radius
    np.testing.assert_allclose(b.position(t)[0], 2.6 - 0.25 * t, atol=1e-9)
    mo = m.MapObj(header=hdr, objects=[
        m.MappedObject(id=4, x=2.6, y=0.0, label="person", first_seen=0, last_seen=10, n_obs=9, radius=0.3)])
    (q,) = persons_from_map_obj(mo, to, P)                      # step 4's memory: the tracked velocity too
    assert (q.vx, q.vy) == pytest.approx((-0.25, 0.0))


def test_bad_parameters_are_refused():
    with pytest.raises(ValueError):
        SafetySupervisor(SupervisorParams(decel=0.0))


def test_steps_aside_for_a_person_walking_at_it_rather_than_waiting_to_be_hit():
    """A person 1.2 m ahead walks straight at the robot at 0.6 m/s: braking in his way is worse than turning
    and moving off his line, so the supervisor lets the evasive command through (and still refuses to drive
    on into him)."""
    sup, now = warmed()
    t = np.linspace(0.0, 3.0, 7)
    person = SupervisedObject(9, "person", 0.25, t, 1.2 - 0.6 * t, np.zeros_like(t))
    ahead = sup.update(0.3, 0.0, state(), [person], now, 0.05)
    # not on into him, and not standing in his way either: backing off (turning or not) gains the most
    assert ahead.action == "slow" and ahead.v == pytest.approx(-P.v_back)
    aside = sup.update(-0.1, 1.0, state(), [person], now + 0.05, 0.05)        # backing off while turning away
    assert aside.v < 0.0 and aside.action == "slow"


def test_steps_off_a_slow_walkers_line_rather_than_backing_off_along_it():
    """A walker 1.2 m ahead comes at 0.3 m/s.  Backing off straight at v_back keeps its distance only while it
    backs off, and he walks on: the robot, inside his lane (step 3c), turns to leave it across his line."""
    sup, now = warmed()
    t = np.linspace(0.0, 4.0, 9)
    person = SupervisedObject(9, "person", 0.25, t, 1.2 - 0.3 * t, np.zeros_like(t), predicted=True)
    d = sup.update(0.3, 0.0, state(), [person], now, 0.05)
    assert d.action == "give_way" and d.v == 0.0 and d.w != 0.0, d


def test_the_evasion_chosen_keeps_being_chosen_while_nothing_passes():
    """Alternating arcs to the left and right back off straight along the walker's line: from one command to
    the next, the no-pass choice holds unless another beats it by EVADE_STICK."""
    sup, now = warmed()
    t = np.linspace(0.0, 4.0, 9)
    person = SupervisedObject(9, "person", 0.25, t, 1.2 - 0.3 * t, 0.01 + np.zeros_like(t))
    first = sup.update(0.3, 0.0, state(), [person], now, 0.05)
    assert first.action == "slow"
    # the next command, with the mirror image of the scene: the other arc is as good, the first one is kept
    mirrored = SupervisedObject(9, "person", 0.25, t, 1.2 - 0.3 * t, -0.01 + np.zeros_like(t))
    second = sup.update(0.3, 0.0, state(), [mirrored], now + 0.05, 0.05)
    assert (second.v, second.w) == (first.v, first.w)


def test_escapes_across_a_walkers_line_by_turning_then_driving():
    """A walker 2.6 m ahead comes at 0.8 m/s along the robot's axis, markers stand right behind it: nothing passes
    the stopping check, and backing off (straight or turning) drives into a marker.  The supervisor turns in place
    towards a heading across his line (step 3's turn-then-drive escapes), and once facing it, drives off at the
    speed that unseen ground allows."""
    sup, now = warmed()
    t = np.linspace(0.0, 4.0, 9)
    walker = SupervisedObject(9, "person", 0.25, t, 2.6 - 0.8 * t, np.zeros_like(t), predicted=True)
    behind = [static(1, -0.55, 0.0), static(2, -0.5, 0.35), static(3, -0.5, -0.35)]
    d = sup.update(0.3, 0.0, state(), [walker, *behind], now, 0.05)
    assert d.action == "give_way" and d.v == 0.0 and abs(d.w) > 0.5 and "forwards" in d.reason, d
    heading = math.radians(float(d.reason.rsplit("facing ", 1)[1].rstrip("°")))
    assert 0.25 * math.pi <= abs(heading) <= 0.75 * math.pi        # across his line, not along it
    assert math.copysign(1.0, d.w) == math.copysign(1.0, heading)
    # judged as kept up, the escape keeps 0.3 m more from his body than standing in his way
    hold = EVADE_HOLD * P.look_ahead
    gaps = []
    for tt, x, y, _ in (escape_trajectory((0.0, 0.0, 0.0), heading, 0.0, P, P.look_ahead - P.latency, hold),
                        stopping_trajectory((0.0, 0.0, 0.0), 0.0, 0.0, 0.0, P.latency, P.decel, hold)):
        ox, oy = walker.position(tt, extrapolate=True)
        gaps.append(float(np.min(np.hypot(x - ox, y - oy) - 0.25 - P.footprint)))
    assert gaps[0] > gaps[1] + 0.3, gaps
    # facing it 1.8 s later, the walker 1.44 m nearer: it drives across his line (forwards at v_unseen, that
    # ground was not seen before, or backing off, which now also leaves his line)
    later = SupervisedObject(9, "person", 0.25, t, 1.16 - 0.8 * t, np.zeros_like(t), predicted=True)
    go = sup.update(0.3, 0.0, state((0.0, 0.0, heading)), [later, *behind], now + 1.8, 0.05)
    assert go.action == "give_way" and go.v >= P.v_unseen - 1e-9 and abs(go.w) <= 0.5 * P.w_look, go


def test_too_close_to_advance_it_may_still_turn_away():
    """0.02 m from a marker ahead, the controller asks for an arc that passes closer first: the advance is
    refused but the turn goes through, so the robot can face away (a full stop left it pushing against the
    refusal for good)."""
    sup, now = warmed()
    marker = static(1, 0.5, 0.2)                 # 0.54 m away: 0.17 m beyond contact
    near = static(1, 0.39, 0.0)                  # 0.39 m ahead: 0.02 m beyond contact, margin 0.01
    d = sup.update(0.15, -0.4, state(), [near], now, 0.05)
    assert d.action == "slow" and d.v < 0.05 and d.w < 0.0
    assert sup.update(0.15, -0.4, state(), [marker], now, 0.05).action == "pass"


def test_looks_around_before_the_first_drive_then_lets_control_drive():
    """Before its first drive the robot turns to scan_angle left, then right, then back (turns in place only);
    afterwards control's commands pass."""
    sup = SafetySupervisor(P_DEFAULT)
    a = P_DEFAULT.scan_angle
    theta, now, seen, dt = 0.0, 0.0, [], 0.05
    for _ in range(400):
        d = sup.update(0.3, 0.0, state(pose=(0.0, 0.0, theta)), [], now, 0.05)
        if d.action != "look":
            break
        assert d.v == 0.0 and d.w != 0.0
        theta += d.w * dt
        seen.append(theta)
        now += dt
    assert sup.scan_done and d.action in ("pass", "limit_unseen") and d.v > 0.0
    assert max(seen) == pytest.approx(a, abs=0.11) and min(seen) == pytest.approx(-a, abs=0.11)
    assert abs(theta) <= 0.11
    # standing still is not a drive: no look-around for (0, 0)
    assert SafetySupervisor(P_DEFAULT).update(0.0, 0.0, state(), [], 0.0, 0.05).action == "pass"


def test_reach_grows_with_the_square_then_at_the_speed_limit():
    assert reach_distance(0.5, 1.0, 1.0) == pytest.approx(0.125)
    assert reach_distance(1.0, 1.0, 1.0) == pytest.approx(0.5)
    assert reach_distance(3.0, 1.0, 1.0) == pytest.approx(2.5)
    assert reach_distance(3.0, 0.0, 1.0) == 0.0


def person_seen(id_, x, y, t_seen, vx=0.0, vy=0.0, predicted=True):
    return UnseenPerson(id_, t_seen, x, y, vx, vy, 0.25, predicted=predicted)


def test_looking_for_one_person_does_not_stop_a_move_off_another_walkers_line():
    """two_persons: the robot was moving off the line of head-on walker B (out of sight, coming at it) when the
    growing disc of crosser A, who had walked away out of sight, became the nearest; step 4 stopped the robot to
    look for A, and B walked into it.  Standing is judged against every walker coming at the robot, not only the
    nearest disc's person: the move that keeps further from B's track goes on."""
    sup, now = warmed(pose=(0.0, 0.0, -math.pi / 2))
    crosser = person_seen(2, -1.2, -0.6, now - 2.0, vx=-0.3)          # walked away to the robot's right
    walker = person_seen(1, 2.5, 0.3, now - 1.0, vx=-0.8, vy=-0.1)     # B: his track runs through the robot
    sup.observe_persons([crosser, walker], now, (0.0, 0.0, -math.pi / 2))
    d = sup.update(0.3, 0.0, state(pose=(0.0, 0.0, -math.pi / 2), v=0.3), [], now, 0.05)
    assert d.action != "look" and d.v > 0.0, d
    # with no walker coming at it, the nearest disc is looked for as before
    sup2, now2 = warmed(pose=(0.0, 0.0, -math.pi / 2))
    sup2.observe_persons([person_seen(2, -1.2, -0.6, now2 - 2.0, vx=-0.3)], now2, (0.0, 0.0, -math.pi / 2))
    d2 = sup2.update(0.3, 0.0, state(pose=(0.0, 0.0, -math.pi / 2), v=0.3), [], now2, 0.05)
    assert d2.action == "look" and d2.v == 0.0, d2


def test_the_memory_of_a_person_keeps_predictions_velocity_for_the_same_detection():
    """Prediction drops an unseen walker's trajectory a moment before the map drops him; the map's own velocity
    for that same last detection must not overwrite Prediction's (the walker then lost `predicted`, and the
    robot stopped its escape to turn back and look for him: two_persons, a collision).  A newer detection
    replaces the memory whatever its source."""
    sup = SafetySupervisor(P)
    sup.observe_persons([person_seen(1, 2.0, 0.5, 10.0, vx=-0.8)], 10.5)
    sup.observe_persons([person_seen(1, 2.0, 0.5, 10.0, vx=-0.3, predicted=False)], 12.0)
    h = sup.persons[1]
    assert h.predicted and h.vx == -0.8
    sup.observe_persons([person_seen(1, 1.5, 0.4, 12.5, vx=-0.5, predicted=False)], 12.6)
    assert not sup.persons[1].predicted and sup.persons[1].vx == -0.5
    sup.observe_persons([person_seen(1, 1.5, 0.4, 12.5, vx=-0.7)], 12.7)         # Prediction's, same detection
    assert sup.persons[1].predicted and sup.persons[1].vx == -0.7


def test_a_person_out_of_sight_is_looked_for_before_driving_where_he_could_be():
    """A person was seen standing 1.6 m to the robot's right front, then left the view (the robot turned away).
    Right after, the way ahead passes; once he has been out of sight long enough to reach the robot's stop, the
    supervisor turns the robot towards where he was instead of driving on, and stands once he is in view."""
    sup, now = warmed()
    sup.observe_persons([person_seen(3, 1.0, -1.25, now)], now, (0.0, 0.0, 0.0))
    assert sup.update(0.3, 0.0, state(v=0.3), [], now + 0.1, 0.05).action == "pass"      # just seen
    late = now + 1.8
    sup.observe_persons([], late, (0.0, 0.0, 0.0))         # the map has dropped him; not in view (-51°)
    d = sup.update(0.3, 0.0, state(v=0.3), [], late, 0.05)
    assert d.action == "look" and d.v == 0.0 and d.w < 0.0 and d.object_id == 3
    # turned to face him: stands and waits for the map
    facing = (0.0, 0.0, math.atan2(-1.25, 1.0))
    d = sup.update(0.3, 0.0, state(pose=facing, v=0.0), [], late + 0.05, 0.05)
    assert d.action == "look" and (d.v, d.w) == (0.0, 0.0)
    # standing (turning in place included) where he could walk into it within look_ahead: looks for him too
    d = sup.update(0.0, 0.8, state(), [], late, 0.05)
    assert d.action == "look" and d.v == 0.0 and d.w < 0.0 and "walking into the robot" in d.reason
    # one seen 5 m away and out of sight as long: too far to matter yet
    far, t0 = warmed()
    far.observe_persons([person_seen(4, 3.0, -4.0, t0)], t0, (0.0, 0.0, 0.0))
    assert far.update(0.3, 0.0, state(v=0.3), [], t0 + 1.8, 0.05).action == "pass"
    assert far.update(0.0, 0.8, state(), [], t0 + 1.8, 0.05).action == "pass"


def test_evading_a_walker_out_of_sight_is_not_turned_back_towards_him():
    """A walker came head-on at 0.3 m/s and the robot turned right to step out of his line, which put him out of
    sight at its left front.  Driving on away from where he can be beats standing to look for him (his disc
    reaches the robot there as well); driving back towards him is still refused for a look."""
    sup, now = warmed()
    sup.observe_persons([person_seen(3, 1.2, 0.9, now, vx=-0.3)], now, (0.0, 0.0, 0.0))
    late = now + 1.5
    away = (0.0, 0.0, -1.2)                                 # heading right, he is 89° to the left
    sup.observe_persons([], late, away)
    d = sup.update(0.25, 0.0, state(pose=away, v=0.25), [], late, 0.05)
    assert d.action != "look" and d.v > 0.0
    towards = (0.0, 0.0, 1.2)                               # heading left, across his line: he is out of view
    d = sup.update(0.25, 0.0, state(pose=towards, v=0.25), [], late, 0.05)
    assert d.action in ("look", "give_way") and d.v == 0.0, d    # step 4 looks, or step 3c keeps out of his lane
    # one who stood when last seen may have set off anywhere: driving away from his place is no evasion, look
    aside = (0.0, 0.0, -0.6)                                # he is 1.25 rad to the left, in front of the axle
    for vx, action in ((-0.3, "limit_unseen"), (0.0, "look")):
        sup, t0 = warmed()
        sup.observe_persons([person_seen(4, 1.2, 0.9, t0, vx=vx)], t0, (0.0, 0.0, 0.0))
        sup.observe_persons([], t0 + 1.5, aside)
        assert sup.update(0.25, 0.0, state(pose=aside, v=0.25), [], t0 + 1.5, 0.05).action == action


def test_a_hidden_walker_coming_at_the_standing_robot_is_stepped_away_from_not_waited_for():
    """A walker 3 m ahead came at 0.8 m/s and has been out of sight for 0.7 s (hidden behind another person, in
    front of the robot).  Standing to look for him leaves the robot on his track: it steps out of his way,
    whatever control asks (here: stand; step 3c or step 4, whichever comes first), and does not turn back to look
    the tick after."""
    sup, now = warmed()
    sup.observe_persons([person_seen(3, 3.0, 0.05, now, vx=-0.8)], now, (0.0, 0.0, 0.0))
    late = now + 0.7
    sup.observe_persons([], late, (0.0, 0.0, 0.0))
    d = sup.update(0.0, 0.0, state(), [], late, 0.05)
    assert d.action in ("slow", "give_way") and (d.v, d.w) != (0.0, 0.0) and "stepping out" in d.reason, d
    again = sup.update(0.0, 0.0, state(), [], late + 0.05, 0.05)
    assert again.action == d.action and (again.v, again.w) == (d.v, d.w), again
    # one who stood when last seen is looked for (where he is now is unknown)
    sup, now = warmed()
    sup.observe_persons([person_seen(3, 1.0, 0.05, now)], now, (0.0, 0.0, 0.0))
    sup.observe_persons([], now + 0.7, (0.0, 0.0, 0.0))
    assert sup.update(0.0, 0.0, state(), [], now + 0.7, 0.05).action == "look"


def test_a_crossing_walker_out_of_sight_timed_to_meet_the_robot_is_looked_for():
    """He comes at the robot too (a constant bearing, 58° to the left, out of view), but driving on meets him
    where standing lets him pass in front: the supervisor looks rather than driving on."""
    sup, now = warmed()
    sup.observe_persons([person_seen(5, 1.0, 1.6, now, vy=-0.4)], now, (0.0, 0.0, 0.0))
    late = now + 1.0
    sup.observe_persons([], late, (0.0, 0.0, 0.0))
    assert sup.persons[5].approach_speed(late, (0.0, 0.0, 0.0)) > 0.1
    d = sup.update(0.25, 0.0, state(v=0.25), [], late, 0.05)
    # driving on is refused: step 3c keeps the robot out of his lane (by the app's ultrasonic stop and its margin
    # too, so that he does not pass right in front of it and freeze it), or step 4 looks
    assert d.action in ("look", "give_way") and d.v == 0.0, d


def test_a_person_out_of_sight_is_forgotten_when_looked_for_and_not_there():
    sup, now = warmed()
    sup.observe_persons([person_seen(3, 1.0, -1.25, now)], now, (0.0, 0.0, 0.0))
    facing = (0.0, 0.0, math.atan2(-1.25, 1.0))
    t = now + 1.0
    while t < now + 1.0 + P.look_wait + 0.2:
        sup.observe_persons([], t, facing)                  # his place in view, nobody mapped there
        t += 0.05
    assert 3 not in sup.persons
    assert sup.update(0.3, 0.0, state(v=0.3), [], t, 0.05).action != "look"


def test_a_person_seen_again_under_a_new_id_replaces_his_memory():
    sup, now = warmed()
    sup.observe_persons([person_seen(3, 1.0, -1.25, now)], now, (0.0, 0.0, 0.0))
    later = now + 2.0
    sup.observe_persons([person_seen(7, 1.3, -1.0, later)], later, (0.0, 0.0, 0.0))
    assert set(sup.persons) == {7}
    # and a walker's memory follows his tracked velocity: from (1, -2) at 0.5 m/s towards +y
    sup.observe_persons([person_seen(8, 1.0, -2.0, later, vy=0.5)], later, (0.0, 0.0, 0.0))
    assert sup.persons[8].centre(later + 2.0) == pytest.approx((1.0, -1.0))


def test_a_slow_walkers_lane_widens_by_his_headings_uncertainty():
    """towards: a 0.2 m/s walker's heading, from the map's 0.12 m/s velocity 1-sigma, is known to about ±35°;
    his line was estimated 15° off, the robot (0.3 m on his left) was judged on his right and stepped out that
    way, across his true line.  The lane widens by tan of his heading's 1-sigma (at most LANE_HEADING_MAX):
    a point 1.5 m ahead and 1.0 m off his estimated line is in it; with a well-known heading it is not."""
    from services.loomo_gateway.supervisor import LANE_HEADING_MAX
    horizon = 2.0 * P.look_ahead
    slow = Walker(1, 2.0, 0.0, -0.2, 0.0, 0.25, v_std=0.12)
    sure = Walker(1, 2.0, 0.0, -0.2, 0.0, 0.25, v_std=0.01)
    assert slow.spread == pytest.approx(math.tan(min(LANE_HEADING_MAX, 0.12 / 0.2)))
    assert sure.spread == LANE_SPREAD
    assert bool(in_lane(slow, 0.0, 0.5, 1.0, P.footprint, horizon)[0])
    assert not bool(in_lane(sure, 0.0, 0.5, 1.0, P.footprint, horizon)[0])
    # a fast walker with the same velocity error: barely wider than LANE_SPREAD
    assert Walker(1, 2.0, 0.0, -0.8, 0.0, 0.25, v_std=0.12).spread == pytest.approx(math.tan(0.15))


def test_a_person_tracked_beside_a_hidden_one_is_not_taken_for_him():
    """two_persons: the crosser, tracked by the map all along, passed where the hidden head-on walker could be
    by then (his reach grows at 1 m/s); he was taken for the walker, whose memory was dropped, and the walker
    walked into the robot.  Only a track begun after his last detection can be him under a new id."""
    sup, now = warmed()
    sup.observe_persons([person_seen(1, 2.5, 0.0, now, vx=-0.8)], now, (0.0, 0.0, 0.0))
    later = now + 2.0
    beside = UnseenPerson(2, later, 1.3, 0.9, 0.0, 0.3, 0.25, predicted=True, first_seen=now - 5.0)
    sup.observe_persons([beside], later, (0.0, 0.0, 0.0))
    assert set(sup.persons) == {1, 2}
    # a track begun since then, in the same place, may be him: his memory restarts from it
    new = UnseenPerson(3, later, 1.3, 0.9, 0.0, 0.3, 0.25, predicted=True, first_seen=now + 1.5)
    sup.observe_persons([new], later, (0.0, 0.0, 0.0))
    assert 1 not in sup.persons and 3 in sup.persons


def test_a_crosser_tracked_beside_a_hidden_walker_does_not_end_his_lane():
    """Step 3c's memory: a settled track that began before the walker's last estimate, passing near his
    walked-on track, is someone else; his lane stays.  A track begun since then in the same place is him."""
    sup, now = warmed()
    b = walker_at(1, 3.0, 0.0, -0.8, 0.0)
    assert sup.update(0.0, 0.0, state(), [b], now, 0.05).action == "give_way"
    crosser = replace(static(5, 1.4, 0.5, r=0.25, label="person"), track_age=10.0)   # 0.5 m off his track
    d = sup.update(0.0, 0.0, state(), [crosser], now + 2.0, 0.05)
    assert d.action == "give_way" and d.object_id == 1, d
    sup, now = warmed()
    assert sup.update(0.0, 0.0, state(), [b], now, 0.05).action == "give_way"
    new = replace(static(6, 1.4, 0.5, r=0.25, label="person"), track_age=1.6)
    d = sup.update(0.0, 0.0, state(), [new], now + 2.0, 0.05)
    assert d.action != "give_way", d


def test_a_walkers_velocity_that_jumps_keeps_his_old_track_as_well():
    """two_persons: one detection of the crosser, 0.6 m short of the hidden head-on walker, was matched to him:
    his speed went from 0.75 to 1.59 m/s, his walked-on track passed the robot while he was still 2 m out, and
    the robot stopped giving way.  A velocity jump he cannot have made keeps the old track too.  (The robot
    faces away: he is out of the camera's view.)"""
    side = (0.0, 0.0, math.pi / 2)
    sup, now = warmed(pose=side)
    b = walker_at(1, 3.5, 0.0, -0.75, 0.0)
    assert sup.update(0.0, 0.0, state(pose=side), [b], now, 0.05).action == "give_way"
    fast = walker_at(1, 3.2, 0.0, -1.6, 0.0)            # 0.15 m ahead of his walked-on track, twice as fast
    sup.update(0.0, 0.0, state(pose=side), [fast], now + 0.2, 0.05)
    late = now + 3.5                                    # the fast track has passed the robot, the old one not
    d = sup.update(0.0, 0.0, state(pose=side), [], late, 0.05)
    assert d.action == "give_way" and d.object_id == -1_000_001, d
    # a smooth change (his filter's 0.2-s updates) keeps one track: by then it has passed the robot
    sup, now = warmed(pose=side)
    assert sup.update(0.0, 0.0, state(pose=side), [b], now, 0.05).action == "give_way"
    for k in range(1, 12):
        sup.update(0.0, 0.0, state(pose=side), [walker_at(1, 3.5 - 0.75 * 0.2 * k, 0.0, -0.75 - 0.08 * k, 0.0)],
                   now + 0.2 * k, 0.05)
    d = sup.update(0.0, 0.0, state(pose=side), [], now + 6.0, 0.05)
    assert d.action != "give_way", d


def test_map_persons_take_their_velocity_from_their_predicted_trajectory():
    hdr = m.Header(stamp=10.0, seq=0, source="t", frame="world")
    mo = m.MapObj(header=hdr, objects=[
        m.MappedObject(id=1, x=1.0, y=0.0, label="object", first_seen=0, last_seen=9, n_obs=3, radius=0.4),
        m.MappedObject(id=2, x=2.0, y=1.0, label="person", first_seen=0, last_seen=9.5, n_obs=3, radius=0.33)])
    to = m.TObj(header=hdr, trajectories=[m.Trajectory(id=2, label="person", points=[
        m.TrajPoint(x=2.0, y=1.0, t=0.0), m.TrajPoint(x=2.0, y=1.5, t=1.0)])])
    (q,) = persons_from_map_obj(mo, to, P)
    assert (q.id, q.t_seen, q.x, q.y) == (2, 9.5, 2.0, 1.0)
    assert (q.vx, q.vy) == pytest.approx((0.0, 0.5))
    assert q.radius == pytest.approx(max(0.25, 0.33 / m.PERSON_WIDTH_RATIO))
    (q,) = persons_from_map_obj(mo, None, P)
    assert (q.vx, q.vy) == (0.0, 0.0)


def test_a_person_out_of_sight_behind_the_robot_matters_only_if_he_walks_at_it():
    sup, now = warmed()
    sup.observe_persons([person_seen(5, -1.0, 0.2, now, vx=-0.3)], now, (0.0, 0.0, 0.0))   # walking away
    late = now + 1.5
    assert sup.update(0.3, 0.0, state(v=0.3), [], late, 0.05).action == "pass"
    assert sup.update(0.0, 0.0, state(), [], late, 0.05).action == "pass"
    sup.observe_persons([person_seen(6, -1.0, 0.2, now, vx=0.5)], now, (0.0, 0.0, 0.0))    # coming after it
    d = sup.update(0.0, 0.0, state(), [], late, 0.05)
    # the robot stands in his lane: it steps out of it (step 3c) rather than waiting to see him
    assert d.action == "give_way" and d.object_id == 6 and abs(d.w) > 0.0, d
    # one 1 m beside his line is looked for
    sup, now = warmed()
    sup.observe_persons([person_seen(7, -1.0, 1.2, now, vx=0.5)], now, (0.0, 0.0, 0.0))
    d = sup.update(0.0, 0.0, state(), [], now + 1.5, 0.05)
    assert d.action == "look" and d.object_id == 7 and abs(d.w) > 0.0, d

def test_a_standing_person_abeam_is_looked_for_one_well_behind_is_not():
    """Out of sight 2.6 m to the right and a little behind the axle (2°): not behind, looked for; 1 m straight
    behind: not."""
    for (px, py), looked_for in (((-0.09, -2.6), True), ((-1.0, 0.0), False)):
        sup, now = warmed()
        sup.observe_persons([person_seen(4, px, py, now)], now, (0.0, 0.0, 0.0))
        sup.observe_persons([], now + 0.7, (0.0, 0.0, 0.0))
        assert bool(sup.unseen_discs(now + 0.7, (0.0, 0.0, 0.0))) == looked_for, (px, py)


def test_behind_is_judged_by_the_way_the_robot_came_as_well_as_by_its_heading():
    """The robot drove 0.75 m along x and its heading swung to 0.95 rad on the way back to its path: a standing
    person out of sight at its right front, beside the way ahead, is behind its axle but not behind it on its
    way, and is looked for; one beside the way it has come is not."""
    for px, looked_for in ((0.95, True), (0.3, False)):
        sup = SafetySupervisor(P)
        for k in range(61):                                  # 3 s at 0.25 m/s along x
            sup.update(0.0, 0.0, state((0.0125 * k, 0.0, 0.0), v=0.25), [], 0.05 * k, 0.0)
        now = 3.0
        pose = (0.75, 0.0, 0.95)
        sup.observe_persons([person_seen(4, px, -0.6, now)], now, pose)
        sup.observe_persons([], now + 0.7, pose)
        assert bool(sup.unseen_discs(now + 0.7, pose)) == looked_for, px


def test_the_look_around_once_begun_goes_on_while_control_lives_and_stops_when_it_dies():
    """Control's (0, 0) (its plan went away) does not leave the robot halfway round; a dead controller (the
    gateway's deadline passed) stops it."""
    sup = SafetySupervisor(P_DEFAULT)
    first = sup.update(0.3, 0.0, state(), [], 0.0, 0.05)
    assert first.action == "look" and first.w > 0.0
    paused = sup.update(0.0, 0.0, state(pose=(0.0, 0.0, 0.5)), [], 0.05, 0.05)
    assert paused.action == "look" and paused.w > 0.0
    dead = sup.update(0.0, 0.0, state(pose=(0.0, 0.0, 0.6)), [], 0.1, 0.05, control_alive=False)
    assert dead.action == "pass" and (dead.v, dead.w) == (0.0, 0.0)
    again = sup.update(0.3, 0.0, state(pose=(0.0, 0.0, 0.6)), [], 0.15, 0.05)
    assert again.action == "look" and again.w > 0.0 and "1 of 3" in again.reason


def test_with_prediction_off_map_persons_move_on_at_their_own_velocity():
    """A person the map has seen walking along y = 0 at 0.5 m/s: the supervisor's own fit extrapolates him (the
    last check does not rely on Prediction), a marker stays where it is, and one detection is no velocity."""
    from services.loomo_gateway.supervisor import MapPersonVelocity

    def map_at(t, x):
        return m.MapObj(header=m.Header(stamp=t, seq=0, source="t", frame="world"), objects=[
            m.MappedObject(id=4, x=x, y=0.0, label="person", first_seen=0, last_seen=t, n_obs=3),
            m.MappedObject(id=1, x=2.0, y=1.0, label="object", first_seen=0, last_seen=t, n_obs=3)])

    vel = MapPersonVelocity()
    vel.update(map_at(10.0, 1.0))
    assert vel.velocity(4) == (0.0, 0.0)
    for k in range(1, 9):
        vel.update(map_at(10.0 + 0.1 * k, 1.0 + 0.05 * k))
    assert vel.velocity(4) == pytest.approx((0.5, 0.0), abs=1e-9)
    person, marker = objects_from_map_obj(map_at(10.8, 1.4), P, now=11.0, velocity=vel)
    px, _ = person.position(np.array([0.0, 2.0]))
    assert px == pytest.approx([1.5, 2.5])
    assert len(marker.t) == 1 and marker.x[0] == 2.0
    (q,) = persons_from_map_obj(map_at(10.8, 1.4), None, P, vel)
    assert (q.vx, q.vy) == pytest.approx((0.5, 0.0))
    vel.update(m.MapObj(header=m.Header(stamp=11.0, seq=0, source="t", frame="world"), objects=[]))
    assert vel.velocity(4) == (0.0, 0.0)                      # forgotten with the map's entry


def test_with_prediction_off_a_person_the_map_tracks_has_the_maps_velocity():
    """map_obj carries the tracking map's velocity (v_std > 0): the supervisor takes it rather than its own fit,
    which an outlier bends (a standing person, one position 0.45 m off)."""
    from services.loomo_gateway.supervisor import MapPersonVelocity

    def map_at(t, x, tracked):
        extra = {"vx": 0.02, "vy": 0.0, "v_std": 0.1} if tracked else {}
        return m.MapObj(header=m.Header(stamp=t, seq=0, source="t", frame="world"), objects=[
            m.MappedObject(id=4, x=x, y=0.0, label="person", first_seen=0, last_seen=t, n_obs=3, **extra)])

    for tracked in (False, True):
        vel = MapPersonVelocity()
        for k, x in enumerate((2.0, 2.0, 2.0, 2.0, 2.45)):
            vel.update(map_at(10.0 + 0.2 * k, x, tracked))
        vx, _ = vel.velocity(4)
        assert (vx == 0.02) if tracked else (vx > 0.3), vx


@pytest.mark.parametrize("label,extent", [("object", 0.0), ("object", 0.05), ("object", 0.09), ("object", 0.4),
                                          ("person", 0.0), ("person", 0.2), ("person", 0.45)])
def test_object_radius_agrees_with_the_planners_contact_radius(label, extent):
    """The planner's fallback plans keep the supervisor's margin plus the tracking error from the contact radius:
    the supervisor must measure clearance from the same circle (a 0.12-m floor for a 0.09-m marker here pinned
    the robot against it in mixed_sizes)."""
    from services.planning.obstacles import safety_radius
    _, contact = safety_radius(CFG.planning, label, extent, CFG.robot.footprint_radius)
    msg = m.MapObj(header=m.Header(stamp=0.0, seq=0, source="t", frame="world"),
                   objects=[m.MappedObject(id=1, x=1.0, y=0.0, label=label, first_seen=0.0, last_seen=0.0, n_obs=3,
                                            radius=extent)])
    ob, = objects_from_map_obj(msg, P_DEFAULT)
    assert ob.radius + P_DEFAULT.footprint == pytest.approx(contact, abs=1e-9)


def test_forward_motion_into_the_apps_ultrasonic_stop_zone_is_refused_the_turn_kept():
    """Issue 13: under robot.ultrasonic_stop (0.5 m) of front range the lock-step app lets the robot neither drive
    nor turn (a run of static_objects stood 0.16 m from its start for the rest of the run).  Creeping at a marker
    0.95 m ahead (0.58 m from the sensor) is refused, the turn away kept; off the beam, or with ground enough
    left before the zone, the command passes; inside the zone already, the app decides."""
    sup, now = warmed()
    marker = [static(1, 0.95, 0.05)]
    d = sup.update(0.15, -0.3, state(v=0.15), marker, now, 0.05)
    assert d.action == "ultrasonic" and (d.v, d.w) == (0.0, -0.3) and "front range" in d.reason
    sup, now = warmed(pose=(0.0, 0.0, -0.9))                 # turned away: the marker is off the beam
    d = sup.update(0.15, -0.3, state(pose=(0.0, 0.0, -0.9), v=0.15), marker, now, 0.05)
    assert d.action == "pass" and (d.v, d.w) == (0.15, -0.3)
    sup, now = warmed()                                        # 1.6 m ahead: the stop is far from the zone
    d = sup.update(0.15, 0.0, state(v=0.15), [static(1, 1.6, 0.3)], now, 0.05)
    assert d.action == "pass"
    sup, now = warmed()                                        # inside the zone already: as the app does
    d = sup.update(0.3, 0.0, state(v=0.0), [static(1, 0.7, 0.0)], now, 0.05)
    assert d.action != "ultrasonic"
    sup = looked_round(SafetySupervisor(replace(P, ultrasonic_stop=0.0)))    # a robot without the rule
    for k in range(21):
        sup.update(0.0, 0.0, state(), [], k * 0.05, 0.0)
    assert sup.update(0.15, -0.3, state(v=0.15), marker, 1.1, 0.05).action == "pass"


def test_the_ultrasonic_zone_does_not_hold_a_robot_stopping_at_the_goal():
    """Held by the app within planning.arrive_tolerance of the goal, the robot has arrived: the planner lets a path
    into the zone only that near the goal (goal_by_obstacle: no heading that arrives keeps both objects out)."""
    marker = [static(1, 1.85, 0.05)]                 # the first case above, 0.9 m further on
    for goal, action in (((3.0, 1.0), "ultrasonic"), ((1.0, 0.0), "pass")):
        sup = looked_round(SafetySupervisor(replace(P, goal=goal)))
        for k in range(21):
            sup.update(0.0, 0.0, state(pose=(0.9, 0.0, 0.0)), [], k * 0.05, 0.0)
        d = sup.update(0.15, 0.0, state(pose=(0.9, 0.0, 0.0), v=0.15), marker, 1.1, 0.05)
        assert d.action == action, (goal, d)


def test_a_robot_that_holds_each_command_for_its_cycle_is_given_that_much_more_latency():
    """A lock-step robot reads one command per cycle (0.2-0.45 s) and holds it: the stop is judged with the
    command held that long, not just the gateway's 0.05 s command period."""
    sup, now = warmed()
    marker = [static(4, 0.75, 0.0)]
    fast = sup.update(0.3, 0.0, state(v=0.3), marker, now, 0.05)
    sup, now = warmed()
    held = sup.update(0.3, 0.0, state(v=0.3), marker, now, 0.05, robot_cycle=0.45)
    assert held.stop_distance > fast.stop_distance or held.v < fast.v
    assert held.v <= fast.v


def test_a_turn_that_sweeps_the_ultrasonic_beam_onto_a_near_object_is_refused():
    """A marker 0.63 m off 35° to the left, out of the beam: turning left brings it in at under 0.6 m (frozen by
    the app, as an external controller was in CI); turning right is free."""
    sup, now = warmed()
    marker = [static(1, 0.52, 0.36)]
    d = sup.update(0.0, 1.0, state(), marker, now, 0.05)
    assert d.action == "ultrasonic" and (d.v, d.w) == (0.0, 0.0) and "standing" in d.reason
    d = sup.update(0.0, -1.0, state(), marker, now + 0.05, 0.05)
    assert d.action == "pass" and d.w == -1.0


def test_the_ultrasonic_zone_is_judged_with_the_yaw_rate_the_robot_has():
    """The base's yaw rate lags the command (large_objects: turning at 0.63 rad/s, commanded 0.3, the heading swung
    0.4 rad past its plan onto an object beside the way, and the app froze the robot there).  Driving straight
    past a marker 1 m off at 30° to the left passes; the same command while the robot still turns left at
    0.8 rad/s would sweep the beam onto it: refused.  Turning right, away from it, passes."""
    marker = [static(1, 0.866, 0.5)]
    for w_now, action in ((0.0, "pass"), (0.8, "ultrasonic"), (-0.8, "pass")):
        sup, now = warmed(v=0.2)
        d = sup.update(0.2, 0.0, state(v=0.2, w=w_now), marker, now, 0.05)
        assert d.action == action, (w_now, d)
        assert (d.v > 0.0) == (action == "pass")


def walker_at(id_, x0, y0, vx, vy, horizon=None):
    """A seen person walking at (vx, vy) from (x0, y0), over the map's prediction horizon (look_ahead)."""
    t = np.array([0.0, P.look_ahead if horizon is None else horizon])
    return SupervisedObject(id_, "person", 0.25, t, x0 + vx * t, y0 + vy * t, predicted=True)


def test_standing_in_a_walkers_way_the_robot_steps_aside_before_he_is_look_ahead_away():
    """Issue 13, RRT* head-on: with no path (he blocks it), control asks the robot to stand; standing passes the
    3-s check while he is 1.6 m out at 0.25 m/s, and by the time it fails, stepping out of his line takes longer
    than he does to arrive.  Standing in his lane (the strip he walks over within LANE_TIME × look_ahead), the
    robot gives way: it turns off his line (and drives off, once facing away), ending further from him."""
    sup, now = warmed()
    walker = walker_at(1, 1.9, 0.05, -0.25, 0.0)              # 1.4 m from the footprint: 5.6 s away
    d = sup.update(0.0, 0.0, state(), [walker], now, 0.05)
    assert d.action == "give_way" and (d.v, d.w) != (0.0, 0.0), d
    assert "stepping out to his" in d.reason
    # kept up, it leaves his line: facing the escape heading, it drives off before he arrives (5.6 s)
    pose, t = (0.0, 0.0, 0.0), now
    for _ in range(90):                                           # 4.5 s of 0.05-s commands, integrated
        d = sup.update(0.0, 0.0, state(pose), [walker_at(1, 1.9 - 0.25 * (t - now), 0.05, -0.25, 0.0)], t, 0.05)
        pose = (pose[0] + d.v * math.cos(pose[2]) * 0.05, pose[1] + d.v * math.sin(pose[2]) * 0.05,
                pose[2] + d.w * 0.05)
        t += 0.05
    # off his line by more than the two bodies' radii and the margin: he walks past the footprint
    assert abs(pose[1] - 0.05) > 0.5 + P.margin, pose


def test_no_giving_way_to_a_walker_who_passes_by_walks_away_or_stands():
    sup, now = warmed()
    for person in (walker_at(1, 2.1, 1.2, -0.25, 0.0),         # his line passes 1.2 m beside the robot
                   walker_at(1, 1.5, 0.0, 0.25, 0.0),          # walking away along the robot's axis
                   walker_at(1, 0.9, 0.0, 0.0, 0.0)):          # standing 0.4 m ahead of the footprint
        d = sup.update(0.0, 0.0, state(), [person], now, 0.05)
        assert d.action == "pass" and (d.v, d.w) == (0.0, 0.0), (person, d)
        now += 0.05


def test_a_move_back_into_a_walkers_way_is_given_way_to_and_one_away_from_him_passes():
    """RRT* (Prediction off) plans round a walker's circle of the moment: the plan turned the robot back towards
    him and passed the 3-s check until nothing did.  A move that, kept up and then standing, lets him walk into
    the robot, as standing would, is replaced by a way out of his line; driving away from one who follows passes."""
    sup, now = warmed()
    d = sup.update(0.1, -0.4, state(v=0.1), [walker_at(1, 1.9, 0.05, -0.25, 0.0)], now, 0.05)
    assert d.action == "give_way" and (d.v, d.w) != (0.1, -0.4), d
    sup, now = warmed((0.0, 0.0, math.pi))
    d = sup.update(0.25, 0.0, state((0.0, 0.0, math.pi), v=0.25), [walker_at(1, 1.9, 0.05, -0.2, 0.0)], now, 0.05)
    assert d.action == "pass" and (d.v, d.w) == (0.25, 0.0), d


def test_inside_the_apps_ultrasonic_stop_a_decision_says_held():
    """A robot that starts 0.4 m of front range from a marker (mixed_sizes) is held by the lock-step app whatever
    is sent; every decision says so (`held`), whatever else it decides, so that a run held for good can end
    `blocked`; out of the zone it does not."""
    sup, now = warmed()
    marker = static(1, 0.25 + 0.4 + 0.15, 0.0, r=0.15)              # 0.40 m from the sensor to its surface
    for cmd in ((0.0, 0.8), (-0.1, 0.0), (0.2, 0.0)):
        d = sup.update(*cmd, state(), [marker], now, 0.05)
        assert d.held, d
        now += 0.05
    far = static(1, 0.25 + 0.7 + 0.15, 0.0, r=0.15)
    assert not sup.update(0.0, 0.8, state(), [far], now, 0.05).held


def test_an_arc_that_turns_the_beam_off_a_marker_by_its_end_is_still_kept_out_of_the_zone():
    """small_markers: the stop check of step 3b looked at the front range where the robot stops only; an arc that
    turned the beam off a marker by its end passed, drove into the app's ultrasonic zone on the way, and the app
    held the robot there for good.  The nearest the beam comes along the way counts: the drive is refused, the
    turn kept."""
    from common.geometry import front_range
    sup, now = warmed()
    marker = static(1, 0.92, 0.13, r=0.1)                       # 0.58 m of front range, near the beam's edge
    _, x, y, th = stopping_trajectory((0.0, 0.0, 0.0), 0.25, -0.9, 0.25, P.latency, P.decel, P.look_ahead)
    circles = [(0.92, 0.13, 0.1)]
    assert front_range((x[-1], y[-1], th[-1]), P.footprint, P.ultrasonic_half_angle, 1.5, circles) == 1.5
    assert min(front_range(q, P.footprint, P.ultrasonic_half_angle, 1.5, circles) for q in zip(x, y, th)) < 0.6
    d = sup.update(0.25, -0.9, state(v=0.25), [marker], now, 0.05)
    assert d.action == "ultrasonic" and (d.v, d.w) == (0.0, -0.9), d


def test_markers_predicted_standing_by_t_obj_count_for_the_ultrasonic_zone_and_a_person_for_held():
    """With Prediction on, t_obj carries the markers too, as standing trajectories: step 3b must count them (it
    counted only single-point objects, and drove large_objects' robot into the zone); a person standing 0.4 m
    ahead holds the robot (`held`) as a marker does (ahead_slow)."""
    sup, now = warmed()
    t = np.linspace(0.0, 3.0, 5)
    marker = SupervisedObject(1, "object", 0.15, t, np.full(5, 0.25 + 0.55 + 0.15), np.zeros(5), predicted=True)
    d = sup.update(0.25, 0.0, state(v=0.25), [marker], now, 0.05)
    assert d.action == "ultrasonic" and d.v == 0.0 and not d.held, d
    person = SupervisedObject(2, "person", 0.25, t, np.full(5, 0.25 + 0.4 + 0.25), np.zeros(5), predicted=True)
    assert sup.update(0.0, 0.0, state(), [person], now + 0.05, 0.05).held


def test_a_fresh_detection_the_map_has_not_confirmed_counts_for_the_ultrasonic_zone():
    """Estimation restarted: its rebuilt map was empty for 7 s while the camera saw the marker 0.55 m ahead, and
    the robot drove into the app's zone (held for good).  The newest detections count for step 3b and `held`."""
    sup, now = warmed()
    seen = static(-1, 0.25 + 0.55 + 0.12, 0.0)
    assert sup.update(0.25, 0.0, state(v=0.25), [], now, 0.05).action != "ultrasonic"
    d = sup.update(0.25, 0.0, state(v=0.25), [], now + 0.05, 0.05, detections=[seen])
    assert d.action == "ultrasonic" and d.v == 0.0, d
    near = static(-1, 0.25 + 0.4 + 0.12, 0.0)
    assert sup.update(0.0, 0.0, state(), [], now + 0.1, 0.05, detections=[near]).held


# ---- step 3c: walkers' lanes --------------------------------------------------------------------------------
def test_a_walkers_lane_runs_ahead_of_him_widening_and_frees_behind_him():
    wk = Walker(1, 2.0, 0.0, -0.5, 0.0, 0.25)                   # at (2, 0), walking -x at 0.5 m/s
    horizon = 6.0                                               # 3 m of lane ahead of him
    r = 0.25 + P.footprint + LANE_MARGIN
    inside, lat, half = in_lane(wk, np.zeros(5), np.array([2.0, 1.0, -0.9, -1.7, 2.7]),
                                np.array([0.0, 0.5, 0.0, 0.0, 0.0]), P.footprint, horizon)
    assert list(inside) == [True, True, True, False, False]     # ahead of him up to 3 m + r (0.6); not behind
    assert half[1] == pytest.approx(r + LANE_SPREAD * 1.0)      # 1 m ahead: wider by the heading's error
    assert lat[1] == pytest.approx(-0.5)                        # walking -x, +y is his right
    beside = in_lane(wk, 0.0, 1.0, r + LANE_SPREAD + 0.01, P.footprint, horizon)[0]
    assert not bool(beside)
    # 3 s on, he has walked 1.5 m: where he was is free, and the lane ends where it ended
    later = in_lane(wk, np.full(3, 3.0), np.array([1.5, 0.0, -1.7]), np.zeros(3), P.footprint, horizon)[0]
    assert list(later) == [False, True, False]


def test_a_robot_outside_a_lane_is_not_let_into_it_and_waits_turning_only():
    """A walker crosses 0.9 m ahead of the robot from its left at 0.5 m/s: driving on would take it into his lane
    within its stop; the robot stands (the turn goes through) until he has passed, then drives on."""
    sup, now = warmed(v=0.3)
    d = sup.update(0.5, 0.2, state(v=0.3), [walker_at(1, 0.9, 2.0, 0.0, -0.5)], now, 0.05)
    assert d.action == "give_way" and (d.v, d.w) == (0.0, 0.2) and "lane" in d.reason, d
    # once he is past (0.9 m to the right of the robot's way), it drives on
    d = sup.update(0.5, 0.2, state(v=0.0), [walker_at(1, 0.9, -0.9, 0.0, -0.5)], now + 5.0, 0.05)
    assert d.action in ("pass", "limit_unseen") and d.v > 0.0, d


def test_a_walker_lost_from_view_keeps_his_lane_and_a_young_track_there_takes_his_velocity():
    """Head-on, RRT*: the robot stepped out of a walker's lane, turning him out of the camera's view; the map
    dropped him and picked him up again as a new id whose first velocity pointed 70° off his way.  His lane stays
    (walked on from his last estimate), and the young track where he would be keeps the old velocity: the
    robot is not sent back into his way."""
    pose = (0.0, 0.8, -math.pi / 2)                             # 0.8 m beside his line, facing it
    sup, now = warmed(pose=pose)
    here = state(pose=pose)
    assert sup.update(0.0, 0.0, here, [walker_at(1, 1.5, 0.0, -0.25, 0.0)], now, 0.05).action == "pass"
    # out of sight: driving towards his line is refused (his lane, walked on for 2 s: he is at x = 1.0)
    d = sup.update(0.5, 0.0, here, [], now + 2.0, 0.05)
    assert d.action == "give_way" and d.v == 0.0 and "into his lane" in d.reason, d
    # a 0.5-s-old track where he would be (x = 0.875), walking 67° off his way: his lane, walked on, is what
    # the robot keeps out of; on its own velocity, the young track's lane would have the robot step out of it
    young = replace(walker_at(2, 0.875, 0.0, -0.05, 0.12), track_age=0.5)
    d = sup.update(0.5, 0.0, here, [young], now + 2.5, 0.05)
    assert d.action == "give_way" and d.v == 0.0 and d.object_id == 2 and "into his lane" in d.reason, d
    fresh, now2 = warmed(pose=pose)
    d = fresh.update(0.5, 0.0, here, [young], now2, 0.05)
    assert "stepping out" in d.reason, d
    # forgotten once his track has passed the robot (x = 1.5 - 0.25 t, behind it by then), LANE_MEMORY at most
    d = sup.update(0.5, 0.0, here, [], now + LANE_MEMORY + 0.1, 0.05)
    assert d.action != "give_way", d


def test_a_walker_seen_again_under_a_new_id_keeps_the_side_the_robot_steps_out_to():
    """two_persons: the robot was stepping out of the head-on walker's way when the map picked him up again as
    a new id; the side choice restarted for the new id and the robot turned back and forth while he came.  A
    young track that takes over a remembered walker takes over the side chosen for him too."""
    sup, now = warmed()
    d = sup.update(0.0, 0.0, state(), [walker_at(1, 2.5, 0.05, -0.8, 0.0)], now, 0.05)
    assert d.action == "give_way" and "to his left" in d.reason, d
    side = sup._lane_side[1]
    young = replace(walker_at(3, 2.26, 0.0, -0.8, 0.0), track_age=0.3)      # where he would be, 0.3 s on
    (wk,) = sup._walkers([young], now + 0.3, (0.0, 0.0, 0.0))
    assert wk.id == 3 and sup._lane_side[3] == side
    d = sup.update(0.0, 0.0, state(), [young], now + 0.3, 0.05)
    assert d.action == "give_way" and d.object_id == 3 and "to his left" in d.reason, d


def test_a_person_seen_near_a_hidden_walkers_track_is_not_taken_for_him_from_far():
    """two_persons: a head-on walker out of sight for 2 s, a crosser standing 1.4 m from where his track has
    taken him; step 4's reach (where he can be at all) covered the crosser, the walker was forgotten, and he
    walked into the robot.  His lane stays; a person seen on his track (0.3 m off it) is him."""
    sup, now = warmed()
    b = walker_at(1, 3.0, 0.0, -0.8, 0.0)
    assert sup.update(0.0, 0.0, state(), [b], now, 0.05).action == "give_way"
    crosser = static(5, 1.4, 1.4, r=0.25, label="person")      # his track has taken him to (1.4, 0) by then
    d = sup.update(0.0, 0.0, state(), [crosser], now + 2.0, 0.05)
    assert d.action == "give_way" and d.object_id == 1, d
    sup, now = warmed()
    assert sup.update(0.0, 0.0, state(), [b], now, 0.05).action == "give_way"
    standing = static(6, 1.4, 0.3, r=0.25, label="person")      # on his walked-on track, standing: it is him
    d = sup.update(0.0, 0.0, state(), [standing], now + 2.0, 0.05)
    assert d.action != "give_way", d


def test_a_walkers_estimate_that_jumps_keeps_his_old_track_as_well():
    """two_persons: as the head-on walker left the camera's view, his map estimate jumped 1.3 m aside and his
    speed doubled; by the new estimate the robot stood outside his lane and stopped stepping out, and he walked
    into it.  A jump further than he can have walked off his track keeps the old track too, walked on."""
    sup, now = warmed()
    b = walker_at(1, 3.0, 0.1, -0.75, -0.02)
    assert sup.update(0.0, 0.0, state(), [b], now, 0.05).action == "give_way"
    jumped = walker_at(1, 1.6, 1.4, -1.4, 0.03)                  # 1.3 m aside: the robot is outside this lane
    d = sup.update(0.0, 0.0, state(), [jumped], now + 0.2, 0.05)
    assert d.action == "give_way" and "stepping out" in d.reason, d
    # a smooth estimate (no jump) replaces the old one: no second lane
    sup, now = warmed()
    assert sup.update(0.0, 0.0, state(), [walker_at(1, 3.0, 1.4, -0.75, 0.0)], now, 0.05).action != "give_way"
    d = sup.update(0.0, 0.0, state(), [walker_at(1, 2.85, 1.4, -0.75, 0.0)], now + 0.2, 0.05)
    assert d.action != "give_way", d


def test_the_way_out_of_a_crossers_lane_does_not_cross_in_front_of_him():
    """two_persons: inside a crosser's lane, the way out chosen led across his line at v_evade, into him (the
    ways out were judged against everything but the walkers).  A crosser 0.8 m to the robot's right comes at it
    at 0.4 m/s; behind the robot stand markers, so backing off out of his lane is closed: the robot must not
    drive forwards across his line in front of him."""
    sup, now = warmed()
    crosser = walker_at(1, 0.4, -0.8, 0.0, 0.4)                 # walks +y along x = 0.4, 0.3 m of gap now
    behind = [static(2, -0.55, 0.0), static(3, -0.5, 0.35), static(4, -0.5, -0.35)]
    d = sup.update(0.0, 0.0, state(), [crosser, *behind], now, 0.05)
    assert d.v <= 0.0, d                             # facing +x: no drive forwards now
    if d.action == "give_way" and "forwards" in d.reason:
        heading = math.radians(float(d.reason.rsplit("facing ", 1)[1].rstrip("°")))
        assert math.cos(heading) < 0.5, d           # not towards +x, across his line ahead of him


def test_a_turn_towards_a_near_object_is_refused_while_the_robot_still_turns_that_way():
    """Suite large_objects / mixed_sizes_clear: refused drives ("ultrasonic"), the turn kept at 0.75 -> 0.25 rad/s
    towards a near object while the base still turned that way at 0.7 rad/s: judged only against standing with
    that yaw rate, both swept alike and the turn went on until the beam met the object and the app froze the
    robot for good.  The turn commanded towards it is refused; the same turn away from it is kept."""
    d_obj = P.footprint + P.ultrasonic_stop + P.ultrasonic_margin + 0.3      # its surface at the zone's reach
    marker = [static(1, d_obj * math.cos(0.6), d_obj * math.sin(0.6), r=0.3)]
    for w, kept in ((0.6, False), (-0.6, True)):
        sup, now = warmed(v=0.2)
        d = sup.update(0.2, w, state(v=0.2, w=0.7), marker, now, 0.05)
        assert d.action == "ultrasonic" and d.v == 0.0 and d.w == (w if kept else 0.0), (w, d)


def test_a_walker_whose_estimate_slows_within_its_uncertainty_keeps_his_lane():
    """towards, seed 960: a 0.2 m/s walker's last detection at the edge of the view, as the robot turned off his
    line, put him at 0.09 ± 0.12 m/s; step 3c forgot him (under APPROACH_MIN), step 4 turned the robot back to
    look for him, in his way, and so back and forth.  Seen slower than APPROACH_MIN but not by his 1-σ, he keeps
    his lane; sure that he stands (v_std small), he is forgotten."""
    sup, now = warmed()
    assert sup.update(0.0, 0.0, state(), [walker_at(1, 2.0, 0.05, -0.25, 0.0)], now, 0.05).action == "give_way"
    slowed = replace(walker_at(1, 1.95, 0.05, -0.09, -0.03), v_std=0.12, track_age=8.0)
    d = sup.update(0.0, 0.0, state(), [slowed], now + 0.2, 0.05)
    assert d.action == "give_way" and d.object_id == 1 and "stepping out" in d.reason, d
    sup, now = warmed()
    assert sup.update(0.0, 0.0, state(), [walker_at(1, 2.0, 0.05, -0.25, 0.0)], now, 0.05).action == "give_way"
    stands = replace(walker_at(1, 1.95, 0.05, -0.02, 0.0), v_std=0.03, track_age=8.0)
    d = sup.update(0.0, 0.0, state(), [stands], now + 0.2, 0.05)
    assert d.action != "give_way", d


def test_the_look_for_a_person_out_of_sight_does_not_turn_the_ultrasonic_beam_onto_a_marker():
    """walker_and_markers, seed 972: the look for a walker out of sight turned the robot to face a marker 0.35 m
    away; the lock-step app froze it there (robot.ultrasonic_stop) and the walker walked into it.  The look
    takes step 3b's rule: the short way sweeps the beam onto the marker, so the long way round, or, with the
    person within the camera's view already, standing."""
    marker = static(7, 0.95 * math.cos(-0.44), 0.95 * math.sin(-0.44))       # 0.58 m of range, 25° right
    sup, now = warmed()
    sup.observe_persons([person_seen(3, 1.0, -1.25, now)], now, (0.0, 0.0, 0.0))          # 51° right
    late = now + 1.8
    sup.observe_persons([], late, (0.0, 0.0, 0.0))
    free = sup.update(0.3, 0.0, state(v=0.3), [], late, 0.05)
    assert free.action == "look" and free.w < 0.0                                  # no marker: the short way
    d = sup.update(0.3, 0.0, state(v=0.3), [marker], late, 0.05)
    assert d.action == "look" and d.v == 0.0 and d.w > 0.0 and "long way round" in d.reason, d
    sup, now = warmed()
    sup.observe_persons([person_seen(3, 1.5, -0.55, now)], now, (0.0, 0.0, 0.0))          # 20° right: in view
    late = now + 1.8
    sup.observe_persons([], late, (0.0, 0.0, 0.0))
    d = sup.update(0.3, 0.0, state(v=0.3), [marker], late, 0.05)
    assert d.action == "look" and (d.v, d.w) == (0.0, 0.0) and "ultrasonic" in d.reason, d


def test_driving_onto_ground_hidden_behind_an_object_stands_and_looks_first():
    """Suite cluster_pair, seed 1003: the back one of two touching objects was hidden behind the front one on the
    way in and outside the camera's cone while the robot drove round the front one; never mapped, it was driven
    into at 0.25 m/s.  Ground the camera never saw (in the front object's shadow) within UNSEEN_MARGIN of the
    footprint's stop is not driven onto: the robot stands and turns to look.  The same drive with nothing that
    hid that ground passes."""
    front = static(1, 1.2, 0.4, r=0.2)
    pose = (1.65, -0.05, math.radians(54.0))
    for hidden, expected in ((True, ("unseen_ground",)), (False, ("pass", "limit_unseen"))):
        sup = SafetySupervisor(replace(P, known_ground=True))
        for h in np.linspace(-math.pi, math.pi, 24, endpoint=False):      # looked round at the start
            sup.ground.observe((0.0, 0.0, h), [(1.2, 0.4, 0.2)] if hidden else [], 0.0)
        way = [(0.9, -0.1, -15.0), (1.1, -0.23, -15.0), (1.34, -0.23, 0.0), (1.5, -0.18, 25.0), (1.6, -0.1, 45.0)]
        for k, (x, y, h) in enumerate(way):                               # round the front one, as in the run
            d = sup.update(0.25, 0.0, state(pose=(x, y, math.radians(h)), v=0.25), [front] if hidden else [],
                           2.0 + 0.2 * k, 0.05)
            if k < 4 or not hidden:
                assert d.action in ("pass", "limit_unseen"), (hidden, k, d)   # no unseen ground on the way here
        d = sup.update(0.25, 0.0, state(pose=pose, v=0.25), [front] if hidden else [], 3.0, 0.05)
        assert d.action in expected, (hidden, d)
        if hidden:
            assert d.v == 0.0 and d.w >= 0.0 and "not seen by the camera" in d.reason   # stands, or turns left


def test_the_way_out_of_a_lane_keeps_driving_forwards_or_backing_off_once_chosen():
    """two_persons with react, seed 1101: no way out of a 0.8 m/s walker's lane kept clear any more, and the
    furthest one traded between driving forwards (facing -73°) and backing off (facing +107°) from one command to
    the next: the robot turned ±1 rad/s on the spot for 2.4 s and never drove off.  Once chosen, the way of
    driving out is kept, as the side is, unless the other keeps EVADE_STICK further."""
    from services.loomo_gateway.supervisor import EVADE_STICK, _furthest

    def way(side, back, gap):
        return (True, False, False, 1.0, side, back, 0.0, None, (gap, gap, 3))
    fwd, back = way(1.0, False, -0.20), way(1.0, True, -0.20 + 0.6 * EVADE_STICK)
    assert _furthest([fwd, back], None, None) is back                        # nothing chosen yet: the furthest
    assert _furthest([fwd, back], 1.0, False) is fwd                         # forwards chosen: kept
    far_back = way(1.0, True, -0.20 + 1.5 * EVADE_STICK)
    assert _furthest([fwd, far_back], 1.0, False) is far_back                # unless the other keeps clearly further
    other_side = way(-1.0, False, -0.20 + 0.8 * EVADE_STICK)
    assert _furthest([fwd, other_side], 1.0, False) is fwd                   # (side and way count together)
