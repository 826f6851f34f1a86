"""The whole pipeline through real processes: router, simulated Loomo, gateway and the five pillars."""
import math

import numpy as np
import pytest

from common.config import PillarsConfig
from pillars.study.figures import plot_run
from pillars.system.run import run_scenario

pytestmark = pytest.mark.integration


def _logs(res):
    return "\n".join(f"--- {p.name}\n" + "\n".join(p.read_text().splitlines()[-15:])
                     for p in sorted((res.run_dir / "logs").glob("*.log")))


@pytest.mark.parametrize("app_loop", ["lockstep", "stream"])
def test_static_objects_reaches_goal_without_collision(tmp_path, app_loop):
    res = run_scenario("scenarios/static_objects.yaml", tmp_path / "run", rate=2.0, figure=plot_run,
                       overrides={"robot": {"app_loop": app_loop}})
    assert res.outcome == "goal_reached", _logs(res)
    assert res.collisions == 0, res.truth.collisions
    assert res.died == [], _logs(res)
    tr = res.truth.trace
    x, y = np.array(tr.x), np.array(tr.y)
    # It went around the markers: every object stays clear of the robot footprint at all times...
    for o in res.truth.objects:
        clearance = np.hypot(x - o.x, y - o.y).min() - o.radius - res.truth.footprint_radius
        assert clearance > 0.0
    # ...so it drove further than the 3.16 m straight line, and ended at the goal.
    assert 3.25 < res.path_length < 5.0
    assert math.hypot(x[-1] - 3.0, y[-1] - 1.0) < 0.25
    assert res.png is not None and res.png.stat().st_size > 20_000
    assert set(res.cpu) >= {"router", "loomo_sim", "loomo_gateway", "perception", "estimation", "planning",
                            "control"}
    st = res.truth.stats
    if app_loop == "lockstep":
        # issue 13: the robot app blocks on one box frame and one command per step.  No command older than one
        # robot cycle at the robot: none ever had a newer one queued behind it, and none waited in the robot's
        # socket for as long as a cycle (before: a command per gateway tick, so a queue that grew by one a cycle)
        assert st["app_cycles"] > 50 and st["app_short_reads"] == 0
        assert st["app_cmd_backlog"] == 0, st
        assert st["app_cmd_wait_max"] < st["app_cycle_p50"], st
        assert st["box_frames"] >= st["app_cycles"] - 2            # every step got its box frame (one may be cut)
    else:
        assert st["port1_sent"] > 50                               # it streamed


def test_killing_control_stops_robot_and_spares_the_others(tmp_path):
    """Kill the controller mid-run: the gateway's deadline stops the robot; no other process crashes."""
    # killed once the robot has moved 1 s without a pause (the look-around or the drive): a kill at a fixed
    # time once came before a loaded CI machine had the robot moving
    res = run_scenario("scenarios/no_detections.yaml", tmp_path / "run", rate=2.0,
                       kill_after_moving={"control": 1.0}, scenario_overrides={"duration_max": 30.0},
                       restart="no")                 # this test is the gateway's deadline, not the supervisor
    assert "control" in res.killed, "the robot never moved for 1 s: " + _logs(res)
    assert res.outcome == "timeout"
    assert res.died == [], _logs(res)
    t_kill = res.killed["control"] - res.truth.t0_pipeline         # in the simulator's time
    tr = res.truth.trace
    t, v, w = np.array(tr.t), np.array(tr.v), np.array(tr.w)
    v_cmd, w_cmd = np.array(tr.v_cmd), np.array(tr.w_cmd)
    before = (t > t_kill - 2.0) & (t < t_kill - 0.2)
    after = t > t_kill + 1.5          # command deadline 0.6 s, actuation lag, sampling
    assert np.abs(v[before]).max() > 0.1 or np.abs(w[before]).max() > 0.1, "the robot was not moving"
    assert after.sum() > 20
    assert np.all(v_cmd[after] == 0.0) and np.all(w_cmd[after] == 0.0)
    assert np.all(np.abs(v[after]) < 0.02) and np.all(np.abs(w[after]) < 0.02)


def test_perception_killed_the_robot_stops_and_the_gateway_says_why(tmp_path):
    """Issue 12 case 4: kill perception for good while the robot drives (seen before: one of three markers mapped,
    the robot drove on into the third, nobody logged anything).  Its detections stop: the safety supervisor
    stops the robot within obstacle_timeout plus the braking, the gateway's log names perception, and nothing
    is hit."""
    res = run_scenario("scenarios/static_objects.yaml", tmp_path / "run", rate=2.0,
                       kill_after_moving={"perception": 1.0}, scenario_overrides={"duration_max": 30.0},
                       restart="no")
    assert "perception" in res.killed, "the robot never moved for 1 s: " + _logs(res)
    assert res.died == [], _logs(res)
    t_kill = res.killed["perception"] - res.truth.t0_pipeline
    tr = res.truth.trace
    t, v, v_cmd = np.array(tr.t), np.array(tr.v), np.array(tr.v_cmd)
    after = t > t_kill + 1.0 + 1.0         # obstacle_timeout 1 s, then braking and the base's lag
    assert after.sum() > 20
    assert np.all(v_cmd[after] == 0.0) and np.all(np.abs(v[after]) < 0.02), "it drove on without perception"
    log = (res.run_dir / "logs" / "loomo_gateway.log").read_text()
    assert "safety: no_perception" in log and "newest detections" in log
    assert res.collisions == 0
    assert res.outcome != "goal_reached"


def test_prediction_killed_the_robot_drives_on_slowly_and_the_gateway_says_why(tmp_path):
    """Issue 12 case 4 for Prediction: kill it for good while the robot drives (Prediction on); the safety
    supervisor caps the speed at safety.v_degraded from then on, the gateway's log names Prediction, and the robot
    still reaches the goal (slowing, not stopping: it can drive without Prediction)."""
    res = run_scenario("scenarios/static_objects.yaml", tmp_path / "run", rate=2.0,
                       overrides={"prediction": {"active": True}}, kill_after_moving={"prediction": 1.0},
                       scenario_overrides={"duration_max": 90.0}, restart="no")
    assert "prediction" in res.killed, "the robot never moved for 1 s: " + _logs(res)
    assert res.died == [], _logs(res)
    cap = PillarsConfig().safety.v_degraded
    t_kill = res.killed["prediction"] - res.truth.t0_pipeline
    tr = res.truth.trace
    t, v, v_cmd = np.array(tr.t), np.array(tr.v), np.array(tr.v_cmd)
    after = t > t_kill + 1.0 + 0.5        # t_obj stale after obstacle_timeout 1 s; then the base's lag
    assert after.sum() > 40
    assert np.abs(v_cmd[after]).max() <= cap + 1e-6 and np.abs(v[after]).max() <= cap + 0.02
    assert np.abs(v[after]).max() > 0.5 * cap, "it stopped instead of driving on slowly"
    log = (res.run_dir / "logs" / "loomo_gateway.log").read_text()
    assert "safety: prediction's newest t_obj" in log and f"driving at most {cap:.2f} m/s" in log
    assert res.collisions == 0
    assert res.outcome == "goal_reached", _logs(res)


def test_estimation_killed_mid_run_is_restarted_and_the_robot_still_reaches_the_goal(tmp_path):
    """Issue 12 case 2 end to end: kill -9 estimation while the robot drives; the run's supervisor starts it
    again (counted in the summary), it restores the world frame, and the robot ends at the goal, not offset by
    where it stood at the restart (seen before: (3.92, 0.84) for (3, 1))."""
    res = run_scenario("scenarios/static_objects.yaml", tmp_path / "run", rate=2.0,
                       kill_after_moving={"estimation": 2.0})
    assert "estimation" in res.killed, "the robot never moved for 2 s: " + _logs(res)
    assert res.summary_data.restarts == {"estimation": 1}, _logs(res)
    assert res.died == [], _logs(res)
    assert res.collisions == 0
    assert res.outcome == "goal_reached", _logs(res)
    tr = res.truth.trace
    assert math.hypot(tr.x[-1] - 3.0, tr.y[-1] - 1.0) < 0.25
    log = (res.run_dir / "logs" / "estimation.log").read_text()
    assert "---- restart 1 ----" in log and "world frame restored" in log
