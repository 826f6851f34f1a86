"""MPC solve time: CasADi (services.control.mpc) vs the original's SciPy SLSQP with finite differences.

Workload: closed loops through the static-objects scenario (paper §4.2.2): the Planner replans every
planning.dt (PRRT* around the three objects, resampled one control step apart), the Controller (reference
selection + MPC) runs every control.dt, and the plant is the Eq. 10 model with a little pose noise (5 mm,
0.3°) so that consecutive problems are realistic, not identical.  Each episode uses another planner seed
and a slightly different start pose, and runs from rest to the goal, so the sequence contains the
start from rest, new paths, curves around the objects and the stop.

Baseline on identical problems: every problem the CasADi MPC solved is recorded with its initial guess
(x0, reference, previous command, guess) and the SLSQP solver (pillars/study/bench/slsqp_mpc.py) solves the same
problem from the same guess.  Both costs are evaluated with the same Eq. 12 function, so "mean J" shows
that the speed is not bought with a worse solution.  At N = 20 SLSQP takes about a second per problem,
so only an evenly spaced subset (--baseline-max) is solved there; the CasADi figures of that subset are
printed too.  Tracking error: the closed loop's distance from the robot to the path it follows (mean and
max); the SLSQP closed loop is run as well where it is affordable (--baseline-closed-loop).
Times are wall seconds of each solve (what the control loop sees) and, beside them, the solving thread's
CPU time: on a shared machine the wall p99 mostly measures preemption by other processes.
"""
from __future__ import annotations

import math
import time
from dataclasses import dataclass, field

import numpy as np

from common.geometry import wrap

DEFAULT_NS = (6, 20)


def add_arguments(p) -> None:
    p.add_argument("--n", type=int, nargs="+", default=list(DEFAULT_NS), help="MPC horizons (steps)")
    p.add_argument("--episodes", type=int, default=6, help="closed-loop episodes per horizon")
    p.add_argument("--baseline-max", type=int, default=20,
                   help="at most this many of the recorded problems are solved by SLSQP per horizon")
    p.add_argument("--baseline-closed-loop", type=int, nargs="*", default=[6],
                   help="horizons at which SLSQP also drives one closed-loop episode (slow at N=20)")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--config", default=None, help="configuration file (default common/pillars.yaml)")


@dataclass
class Problem:
    x0: np.ndarray
    ref: np.ndarray
    u_prev: np.ndarray
    guess: np.ndarray
    cold: bool                      # no previous solution to warm-start from


@dataclass
class Episode:
    problems: list[Problem] = field(default_factory=list)
    times: list[float] = field(default_factory=list)      # solve wall seconds
    cpu: list[float] = field(default_factory=list)        # solve CPU seconds of this thread
    costs: list[float] = field(default_factory=list)
    cross: list[float] = field(default_factory=list)      # robot to the followed path [m]
    fallbacks: int = 0
    reached: bool = False
    duration: float = 0.0


class _Recorder:
    """Wraps an MPC for the Controller: records every problem, its solve time and its cost."""

    def __init__(self, mpc, scorer, episode: Episode, record: bool = True):
        self.mpc, self.scorer, self.ep, self.record = mpc, scorer, episode, record
        self.N = mpc.N

    def reset(self) -> None:
        self.mpc.reset()

    def solve(self, x0, ref, u_prev, first: float = 1.0):
        up = self.mpc._clip_prev(u_prev)
        if self.record:
            self.ep.problems.append(Problem(np.array(x0, float), np.array(ref, float), up.copy(),
                                            self.mpc.initial_guess(up, ref).copy(), self.mpc._u_warm is None))
        c0 = time.thread_time()
        res = self.mpc.solve(x0, ref, u_prev, first)
        self.ep.cpu.append(time.thread_time() - c0)
        self.ep.times.append(res.solve_time)
        U = np.concatenate([res.u[:, 0], res.u[:, 1]])
        self.ep.costs.append(self.scorer.cost(U, np.asarray(x0, float), np.asarray(ref, float), up))
        self.ep.fallbacks += not res.success
        return res


class _SLSQPAsMPC:
    """The SLSQP baseline behind the MPC interface the Controller uses."""

    def __init__(self, base, mpc):
        self.base, self.mpc, self.N = base, mpc, mpc.N
        self._u_warm = None

    def reset(self) -> None:
        self.base.reset()
        self._u_warm = None

    def _clip_prev(self, u):
        return self.mpc._clip_prev(u)

    def initial_guess(self, up, ref=None):
        if self.base._u_warm is None:
            return np.concatenate([np.full(self.N, up[0]), np.full(self.N, up[1])])
        Vw, Ww = self.base._u_warm[:self.N], self.base._u_warm[self.N:]
        return np.concatenate([Vw[1:], Vw[-1:], Ww[1:], Ww[-1:]])

    def solve(self, x0, ref, u_prev, first: float = 1.0):
        """(first: the benchmark's episodes run one solve per step, always 1)"""
        from services.control.mpc import MPCResult
        up = self.mpc._clip_prev(u_prev)
        r = self.base.solve(x0, ref, up)
        self._u_warm = self.base._u_warm
        U = np.concatenate([r.u[:, 0], r.u[:, 1]])
        U = self.mpc._enforce(U, up)
        pred = np.array(self.mpc.predict(np.asarray(x0, float), U))
        return MPCResult(float(U[0]), float(U[self.N]), pred, r.status[:64], r.solve_time, True,
                         np.column_stack([U[:self.N], U[self.N:]]))


def _cross_track(P: np.ndarray, p) -> float:
    """Distance from p to the polyline through the path points."""
    a, b = P[:-1, :2], P[1:, :2]
    if len(a) == 0:
        return float(math.hypot(P[0, 0] - p[0], P[0, 1] - p[1]))
    ab = b - a
    L2 = np.maximum((ab ** 2).sum(axis=1), 1e-12)
    s = np.clip(((np.asarray(p[:2]) - a) * ab).sum(axis=1) / L2, 0.0, 1.0)
    q = a + s[:, None] * ab
    return float(np.min(np.hypot(q[:, 0] - p[0], q[:, 1] - p[1])))


def run_episode(cfg, solver, scorer, seed: int, record: bool = True, t_max: float = 60.0) -> Episode:
    from common import messages as m
    from services.loomo_sim.scenario import load_scenario
    from services.control import Controller
    from services.control.tracker import path_array
    from services.planning import Obstacle, Planner

    rng = np.random.default_rng(1000 + seed)
    sc = load_scenario("static_objects")
    obs = [Obstacle.static(i + 1, o.x, o.y, cfg.planning.safety_radius_object) for i, o in enumerate(sc.objects)]
    planner = Planner(cfg, rng=np.random.default_rng(seed))
    ep = Episode()
    ctl = Controller(cfg, mpc=_Recorder(solver, scorer, ep, record))
    dt, dt_plan = cfg.control.dt, cfg.planning.dt
    x = np.array([rng.normal(0, 0.03), rng.normal(0, 0.03), rng.normal(0, 0.1)])
    t, next_plan, seq, path, P = 0.0, 0.0, 0, None, None

    def hdr(stamp, s):
        return m.Header(stamp=stamp, seq=s, source="bench", frame="world")

    while t < t_max:
        if t >= next_plan - 1e-9:
            plan = planner.update(x, obs, t)
            path = m.Path(header=hdr(t, seq), **plan.path_fields())
            seq += 1
            next_plan += dt_plan
            if path.points:
                P = path_array(path)
        xv = m.XV(header=hdr(t, 0), x=float(x[0]), y=float(x[1]), theta=float(wrap(x[2])),
                  v=0.0, w=0.0)
        out = ctl.update(path, t - path.header.stamp, xv, 0.0)
        if out.status == "goal_reached":
            ep.reached = True
            break
        if P is not None and out.status in ("ok", "solver_fallback"):
            ep.cross.append(_cross_track(P, x))
        th = x[2] + out.w * dt                                   # Eq. 10 plant + pose noise
        x = np.array([x[0] + out.v * dt * math.cos(th), x[1] + out.v * dt * math.sin(th), th])
        x += rng.normal(0.0, [0.005, 0.005, math.radians(0.3)])
        t += dt
    ep.duration = t
    return ep


def _ms(a) -> tuple[float, float]:
    a = np.asarray(a, float) * 1e3
    return float(np.median(a)), float(np.percentile(a, 99))


def run(args) -> int:
    import casadi
    import scipy

    from pillars.study.bench.slsqp_mpc import SLSQPMPC
    from common.config import load_config
    from services.control import MPC

    cfg = load_config(args.config)
    print(f"pillars bench control: casadi {casadi.__version__}, scipy {scipy.__version__}; dt_control "
          f"{cfg.control.dt}s, {args.episodes} closed-loop episodes of the static-objects scenario per N")
    rows = []
    for N in args.n:
        t_build = time.perf_counter()
        mpc = MPC(cfg.control, cfg.robot, n_horizon=N)
        t_build = time.perf_counter() - t_build
        base = SLSQPMPC(mpc)
        eps = [run_episode(cfg, mpc, base, args.seed + k) for k in range(args.episodes)]
        probs = [p for e in eps for p in e.problems]
        times = np.array([t for e in eps for t in e.times])
        costs = np.array([c for e in eps for c in e.costs])
        cold = np.array([p.cold for p in probs])
        cross = np.concatenate([e.cross for e in eps])
        # the same problems, from the same initial guesses, solved by SLSQP
        idx = np.unique(np.linspace(0, len(probs) - 1, min(args.baseline_max, len(probs))).round().astype(int))
        b_times, b_cpu, b_costs, b_fail = [], [], [], 0
        for i in idx:
            p = probs[i]
            c0 = time.thread_time()
            r = base.solve(p.x0, p.ref, p.u_prev, guess=p.guess)
            b_cpu.append(time.thread_time() - c0)
            b_times.append(r.solve_time)
            b_costs.append(r.cost)
            b_fail += not r.success
        b_times, b_costs = np.array(b_times), np.array(b_costs)
        cpu = np.array([t for e in eps for t in e.cpu])
        med, p99 = _ms(times)
        smed, sp99 = _ms(times[idx])
        bmed, bp99 = _ms(b_times)
        cmed, cp99 = _ms(cpu)
        scmed, scp99 = _ms(cpu[idx])
        bcmed, bcp99 = _ms(b_cpu)
        bl = None
        if N in (args.baseline_closed_loop or []):
            bl = run_episode(cfg, _SLSQPAsMPC(SLSQPMPC(mpc), mpc), base, args.seed, record=False)
        rows.append(dict(N=N, build=t_build, cmed=cmed, cp99=cp99, scmed=scmed, scp99=scp99, bcmed=bcmed,
                         bcp99=bcp99, n=len(times), n_cold=int(cold.sum()), med=med, p99=p99,
                         cold_max=float(times[cold].max() * 1e3) if cold.any() else float("nan"),
                         warm_p99=_ms(times[~cold])[1], fallbacks=sum(e.fallbacks for e in eps),
                         reached=sum(e.reached for e in eps), cost=float(costs.mean()),
                         cross_mean=float(cross.mean()), cross_max=float(cross.max()),
                         nb=len(idx), smed=smed, sp99=sp99, bmed=bmed, bp99=bp99, b_fail=b_fail,
                         s_cost=float(costs[idx].mean()), b_cost=float(b_costs.mean()),
                         b_worse=float(np.mean(b_costs > costs[idx] * (1 + 1e-3) + 1e-9)),
                         bl=bl))
    print()
    hdr = (f"{'solver':<15}{'N':>4}{'solves':>8}{'median ms':>11}{'p99 ms':>9}{'speed-up':>16}"
           f"{'cpu med/p99 ms':>19}{'mean J':>10}{'cross mean/max cm':>20}")
    print(hdr)
    print("-" * len(hdr))
    for r in rows:
        bl = r["bl"]
        print(f"{'casadi sqp':<15}{r['N']:>4}{r['n']:>8}{r['med']:>11.2f}{r['p99']:>9.2f}{'':>16}"
              f"{r['cmed']:>10.2f} /{r['cp99']:>7.2f}{r['cost']:>10.4f}"
              f"{100 * r['cross_mean']:>11.1f} /{100 * r['cross_max']:>5.1f}")
        print(f"{'  same subset':<15}{r['N']:>4}{r['nb']:>8}{r['smed']:>11.2f}{r['sp99']:>9.2f}{'':>16}"
              f"{r['scmed']:>10.2f} /{r['scp99']:>7.2f}{r['s_cost']:>10.4f}")
        su = f"{r['bmed'] / r['smed']:.0f}x / {r['bp99'] / r['sp99']:.0f}x"
        cl = (f"{100 * float(np.mean(bl.cross)):>11.1f} /{100 * float(np.max(bl.cross)):>5.1f}" if bl is not None
              else f"{'(not run)':>18}")
        print(f"{'scipy slsqp fd':<15}{r['N']:>4}{r['nb']:>8}{r['bmed']:>11.2f}{r['bp99']:>9.2f}{su:>16}"
              f"{r['bcmed']:>10.2f} /{r['bcp99']:>7.2f}{r['b_cost']:>10.4f}{cl}")
    print("\nspeed-up = SLSQP / CasADi on the identical problems, median / p99 (wall).  cpu: the solving thread's"
          " CPU time,\nwhich a shared machine's preemption does not inflate.  mean J: Eq. 12 of the returned"
          " solution,\nsame function for both.  cross: robot to the followed path in the closed loop (SLSQP's own"
          " closed loop where run).")
    for r in rows:
        print(f"N={r['N']}: built in {r['build']:.2f}s; {r['reached']}/{args.episodes} episodes reached the goal, "
              f"{r['fallbacks']} fallbacks; {r['n_cold']} cold starts (max {r['cold_max']:.2f} ms), warm p99 "
              f"{r['warm_p99']:.2f} ms; SLSQP worse than CasADi (J +0.1%) on {100 * r['b_worse']:.0f}% of "
              f"problems, {r['b_fail']} SLSQP failures")
    return 0
