"""The SLSQP baseline of `pillars bench control` solves the same problem as the CasADi MPC: same cost, same
bounds; and the benchmark's closed loop runs."""
from __future__ import annotations

import math

import numpy as np
import pytest

from pillars.study.bench.slsqp_mpc import SLSQPMPC
from common.config import load_config
from services.control import MPC

CFG = load_config()
C, R = CFG.control, CFG.robot


def arc_ref(N, w=0.3, y0=0.05):
    e, dt = CFG.planning.speed * C.dt, C.dt
    th = w * dt * np.arange(N + 1)
    return np.column_stack([np.cumsum(np.r_[0.0, e * np.cos(th[1:])]), y0 + np.cumsum(np.r_[0.0, e * np.sin(th[1:])]),
                            th])


@pytest.mark.parametrize("N", [6, 20])
def test_same_cost_function(N):
    mpc = MPC(C, R, n_horizon=N)
    base = SLSQPMPC(mpc)
    rng = np.random.default_rng(N)
    for _ in range(5):
        x0 = rng.normal(0, [0.1, 0.1, 3.0])
        ref = arc_ref(N) + rng.normal(0, [0.05, 0.05, 2.0], (N + 1, 3))
        up = np.array([rng.uniform(0, R.v_max), rng.uniform(-R.w_max, R.w_max)])
        U = np.concatenate([rng.uniform(0, R.v_max, N), rng.uniform(-R.w_max, R.w_max, N)])
        assert base.cost(U, x0, ref, up) == pytest.approx(float(mpc.cost(x0, ref.reshape(-1), up, U)), rel=1e-10)


def test_slsqp_reaches_the_casadi_optimum_within_the_bounds():
    N = 6
    mpc = MPC(C, R, n_horizon=N)
    base = SLSQPMPC(mpc)
    x0, ref, up = np.array([0.0, 0.0, 0.1]), arc_ref(N), np.array([0.2, 0.0])
    r = mpc.solve(x0, ref, up)
    s = base.solve(x0, ref, up)
    assert r.success and s.success
    U = np.concatenate([r.u[:, 0], r.u[:, 1]])
    j_casadi = base.cost(U, x0, ref, up)
    assert s.cost == pytest.approx(j_casadi, rel=1e-3)
    assert s.cost >= j_casadi - 1e-6                  # CasADi's solution is (at least) as good
    v, w = s.u[:, 0], s.u[:, 1]
    assert v.min() >= 0 and v.max() <= R.v_max and np.abs(w).max() <= R.w_max
    assert np.abs(np.diff(np.r_[up[0], v])).max() <= mpc.dv + 1e-6
    assert np.abs(np.diff(np.r_[up[1], w])).max() <= mpc.dw + 1e-6


def test_benchmark_episode_reaches_the_goal():
    from pillars.study.bench.control import run_episode
    mpc = MPC(C, R, n_horizon=6)
    ep = run_episode(CFG, mpc, SLSQPMPC(mpc), seed=0)
    assert ep.reached and ep.fallbacks == 0 and ep.duration < 30.0
    assert len(ep.problems) == len(ep.times) > 30
    assert ep.problems[0].cold and not any(p.cold for p in ep.problems[1:])
    assert max(ep.cross) < 0.15 and all(math.isfinite(c) for c in ep.costs)
