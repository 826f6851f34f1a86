"""Robot state EKF (Algo_Robot = ekf): lower error than the raw noisy odometry, the real Δt and the state
order (bugs §f.10), heading wrap, odometry restarts, re-initialisation."""
from __future__ import annotations

import math

import numpy as np
import pytest

from common import messages as m
from common.config import PillarsConfig, config_from_dict
from common.geometry import compose, relative, wrap
from services.estimation.ekf import EKFRobotStateEstimator, UnicycleEKF
from services.estimation.algorithms import ROBOT_STATE_ALGOS
from services.estimation.robot_state import RobotStateEstimator

CFG = PillarsConfig()
X0 = (2.0, -1.0, 0.7)                           # where the odometry frame puts the robot's start


def imu(t, seq, pose, v, w):
    return m.XImu(header=m.Header(stamp=t, seq=seq, source="test", frame="odom"), x=pose[0], y=pose[1],
                  theta=pose[2], v=v, w=w)


def drive(seed=0, T=30.0, sigma=(0.02, 0.02, 0.05, 0.05), v_fn=None, w_fn=None, x0=X0, t0=0.0, dt_jitter=0.01):
    """Unicycle truth (world frame) at ~20 Hz with irregular stamps; x_imu = truth in the odom frame + white
    noise of the given σ (x/y, θ, v, w).  Returns [(truth (x, y, θ, v, w), x_imu)]."""
    rng = np.random.default_rng(seed)
    v_fn = v_fn or (lambda t: min(0.5, 0.1 * t) if t < 20 else max(0.0, 0.5 - 0.2 * (t - 20)))
    w_fn = w_fn or (lambda t: 0.4 * math.sin(0.3 * t))
    s, t, out = np.zeros(5), t0, []
    while t < t0 + T:
        dt = 0.05 + rng.uniform(-dt_jitter, dt_jitter)
        v, w = v_fn(t - t0), w_fn(t - t0)
        thm = s[2] + 0.5 * w * dt
        s = np.array([s[0] + v * dt * math.cos(thm), s[1] + v * dt * math.sin(thm), s[2] + w * dt, v, w])
        t += dt
        n = rng.normal(0.0, [sigma[0], sigma[0], sigma[1], sigma[2], sigma[3]])
        pose = compose(x0, (s[0] + n[0], s[1] + n[1], s[2] + n[2]))
        out.append((s.copy(), imu(t, len(out), pose, s[3] + n[3], s[4] + n[4])))
    return out


def errors(est, data):
    """Run `est` over data; RMS of the position error [m], and of θ, v, w, against the truth expressed in the
    estimator's own start frame (its X0 is the first, noisy, x_imu)."""
    got = np.array([[s.x, s.y, s.theta, s.v, s.w] for s in (est.update(d[1]) for d in data)])
    truth = np.array([[*relative(est.x0, compose(X0, tuple(s[:3]))), s[3], s[4]] for s, _ in data])
    d = got - truth
    d[:, 2] = wrap(d[:, 2])
    d = d[20:]                                    # after the first second
    return np.array([math.sqrt(np.mean(d[:, 0] ** 2 + d[:, 1] ** 2)), *np.sqrt(np.mean(d[:, 2:] ** 2, axis=0))])


def ekf(**kw) -> EKFRobotStateEstimator:
    return EKFRobotStateEstimator.from_config(config_from_dict({"estimation": {"algo": "ekf", **kw}}).estimation,
                                              CFG.robot)


@pytest.mark.parametrize("seed", [0, 1])
def test_ekf_lowers_the_error_of_noisy_odometry(seed):
    data = drive(seed)
    raw = errors(RobotStateEstimator(), data)
    filt = errors(ekf(), data)
    ratio = filt / raw
    # measured: position 0.26, θ 0.33-0.38, v 0.49-0.51, w 0.67 of the raw RMS error
    assert ratio[0] < 0.45 and ratio[1] < 0.6 and ratio[2] < 0.7 and ratio[3] < 0.85, ratio
    assert raw[0] == pytest.approx(0.02 * math.sqrt(2), rel=0.2)     # the noise is what the test says


def test_prediction_uses_the_real_time_step():
    """§f.10: the original predicted with dt = 1/0.05 = 20 s.  Noise-free x_imu on an arc at irregular stamps
    (20-100 ms apart): the estimate stays on the truth, and one prediction step moves v·Δt."""
    rng = np.random.default_rng(3)
    v, w = 0.4, 0.25
    est = ekf()
    t, s = 0.0, np.zeros(3)
    worst = 0.0
    for k in range(100):
        dt = rng.uniform(0.02, 0.1)
        thm = s[2] + 0.5 * w * dt
        s = np.array([s[0] + v * dt * math.cos(thm), s[1] + v * dt * math.sin(thm), s[2] + w * dt])
        t += dt
        out = est.update(imu(t, k, compose(X0, tuple(s)), v, w))
        truth = relative(est.x0, compose(X0, tuple(s)))
        if k > 0:
            worst = max(worst, math.hypot(out.x - truth[0], out.y - truth[1]))
    assert worst < 1e-6
    f = UnicycleEKF()
    f.init([1.0, 2.0, math.pi / 2, 0.5, 0.0])
    f.predict(0.05)
    np.testing.assert_allclose(f.s, [1.0, 2.025, math.pi / 2, 0.5, 0.0], atol=1e-12)
    P_before = f.P.copy()
    f.predict(0.0)                                         # same stamp: nothing moves
    np.testing.assert_array_equal(f.P, P_before)


def test_state_and_measurement_share_one_order():
    """§f.10: the original fed [x, y, θ, v, w, a] into a state ordered [x, y, θ, v, a, w].  With v and w of
    different sizes and signs the filter's v and w must be the measured ones, and its motion must match."""
    est = ekf()
    data = drive(4, T=10.0, sigma=(0.005, 0.005, 0.02, 0.02), v_fn=lambda t: 0.45, w_fn=lambda t: -0.2)
    states = [est.update(d[1]) for d in data]
    tail = states[len(states) // 2:]
    assert np.mean([s.v for s in tail]) == pytest.approx(0.45, abs=0.01)
    assert np.mean([s.w for s in tail]) == pytest.approx(-0.2, abs=0.01)
    # heading rate of the estimate is w, speed along the path is v
    dth = (tail[-1].theta - tail[0].theta) / (tail[-1].stamp - tail[0].stamp)
    assert dth == pytest.approx(-0.2, abs=0.01)


def test_heading_wraps_through_pi():
    """Driving a circle (θ passes ±π several times): the estimate's heading error stays small; no 2π jumps
    and no averaging of +π and −π to 0."""
    data = drive(5, T=40.0, v_fn=lambda t: 0.3, w_fn=lambda t: 0.5)
    est = ekf()
    worst = 0.0
    for i, (s, x) in enumerate(data):
        out = est.update(x)
        assert -math.pi < out.theta <= math.pi
        truth = relative(est.x0, compose(X0, tuple(s[:3])))[2]
        if i > 20:
            worst = max(worst, abs(wrap(out.theta - truth)))
    assert worst < 0.06


def test_odometry_restart_continue_and_reset():
    data = drive(6, T=4.0, sigma=(1e-4, 1e-4, 1e-4, 1e-4), v_fn=lambda t: 0.5, w_fn=lambda t: 0.0)
    for mode in ("continue", "reset"):
        est = ekf(on_restart=mode)
        for _, x in data:
            last = est.update(x)
        assert last.x == pytest.approx(2.0, abs=0.05)
        # the robot app restarts: its odometry begins again at (0, 0, 0), the robot standing still
        t = data[-1][1].header.stamp
        s = est.update(imu(t + 0.05, 0, (0.0, 0.0, 0.0), 0.0, 0.0))
        assert s.restarted and est.restarts == 1
        if mode == "continue":
            assert est.reinits == 0
            assert (s.x, s.y) == pytest.approx((last.x, last.y), abs=0.03)
            # 0.3 m forward in the new odometry is 0.3 m further along the unchanged start frame
            for k in range(1, 11):
                s = est.update(imu(t + 0.05 + 0.1 * k, k, (0.03 * k, 0.0, 0.0), 0.3, 0.0))
            assert s.x == pytest.approx(last.x + 0.3, abs=0.03) and not s.restarted
        else:
            assert est.reinits == 1
            assert (s.x, s.y, s.theta, s.v) == pytest.approx((0.0, 0.0, 0.0, 0.0), abs=1e-12)


def test_reinitialises_on_a_long_gap_or_time_going_back():
    est = ekf(ekf={"max_gap": 1.0})
    est.update(imu(10.0, 0, X0, 0.2, 0.0))
    est.update(imu(10.05, 1, compose(X0, (0.01, 0.0, 0.0)), 0.2, 0.0))
    assert est.reinits == 0
    # 3 s later, 0.6 m further (not a restart for the calibration: 2·v_max·Δt = 12 m)
    s = est.update(imu(13.05, 2, compose(X0, (0.61, 0.0, 0.0)), 0.2, 0.0))
    assert est.reinits == 1 and s.x == pytest.approx(0.61, abs=1e-9)      # at the measurement, not predicted
    s = est.update(imu(12.0, 3, compose(X0, (0.62, 0.0, 0.0)), 0.2, 0.0))
    assert est.reinits == 2 and s.x == pytest.approx(0.62, abs=1e-9)
    with pytest.raises(ValueError):
        est.update(imu(12.1, 4, (math.inf, 0.0, 0.0), 0.0, 0.0))


def test_registry_and_config():
    cfg = config_from_dict({"estimation": {"algo": "ekf", "ekf": {"sigma_xy": 0.1, "max_gap": 2.0}}})
    assert ROBOT_STATE_ALGOS.get("ekf") is EKFRobotStateEstimator
    est = ROBOT_STATE_ALGOS.make(cfg.estimation.algo, cfg.estimation, cfg.robot)
    assert isinstance(est, EKFRobotStateEstimator) and est.max_gap == 2.0
    assert est.filter.R[0, 0] == pytest.approx(0.01)
    assert est.calibration.on_restart == cfg.estimation.on_restart
    assert isinstance(ROBOT_STATE_ALGOS.make(CFG.estimation.algo, CFG.estimation, CFG.robot), RobotStateEstimator)


def test_service_runs_the_ekf():
    """estimation.algo = ekf through the service over Zenoh: x_v follows a robot driving at 0.5 m/s."""
    import time

    from services.estimation.service import run
    from tests.harness import in_process_service, wait_until

    cfg = config_from_dict({"estimation": {"algo": "ekf", "mapping": {"active": False}}})
    got = []
    with in_process_service("estimation", run, cfg, join_timeout=3.0) as (tb, start):
        clock = tb.clock
        tb.subscribe("x_v", got.append)
        start()
        time.sleep(0.2)
        pub = tb.publisher("x_imu")
        t0 = clock.now()
        for k in range(20):
            t = t0 + 0.05 * k
            pub.publish(stamp=t, **dict(zip(("x", "y", "theta"), compose(X0, (0.5 * 0.05 * k, 0.0, 0.0)))),
                        v=0.5, w=0.0)
            while clock.now() < t + 0.05:
                time.sleep(0.005)
        wait_until(lambda: got and got[-1].header.stamp == pytest.approx(t, abs=1e-9), timeout=2.0)
    last = got[-1]
    assert last.header.stamp == pytest.approx(t, abs=1e-9)          # the estimate of the last x_imu
    assert last.x == pytest.approx(0.5 * 0.05 * 19, abs=0.01) and abs(last.y) < 1e-6
    assert last.v == pytest.approx(0.5, abs=1e-6) and last.header.frame == "world"
