"""Kinematic MPC (paper §3.5, Eq. 10-12), built once with CasADi.

Model, Eq. 10 (two-wheel robot, updated heading used for the position step):
    θ_{i+1} = θ_i + w_i·Δt,   x_{i+1} = x_i + v_i·Δt·cos(θ_{i+1}),   y_{i+1} = y_i + v_i·Δt·sin(θ_{i+1})
Cost, Eq. 12, over k = 1..N predicted states against the reference:
    e_x, e_y = position error along / across the reference heading; e_θ = wrap(θ − θ_ref) via atan2(sin, cos)
    J = Σ Q_x e_x² + Q_y e_y² + Q_θ e_θ²  +  Σ dR_v Δv² + dR_w Δw²
    Q_k = w_Q·q_k / e_max_k²,  dR_k = w_dR·dr_k / (du_max_k·Δt)²,  Δu_0 = u_0 − u_previous.
    dr[0] weights Δv and dr[1] weights Δw (the original swapped them, §f.1).
Bounds: 0 ≤ v ≤ v_max, |w| ≤ w_max, |Δv| ≤ dv_max·Δt, |Δw| ≤ dw_max·Δt (every step, the first one too).
Solver: nlpsol sqpmethod + qrqp with the exact Hessian, warm-started from the previous solution shifted by
one step; if it fails, sqpmethod with a convexified Hessian, then ipopt; if all fail (or the inputs are not
finite) the result is a safe deceleration flagged as fallback, never NaN.
"""
from __future__ import annotations

import logging
import math
import time
from dataclasses import dataclass, field

import casadi as ca
import numpy as np

log = logging.getLogger("control.mpc")


@dataclass
class MPCResult:
    v: float
    w: float
    predicted: np.ndarray          # (N+1, 3) x, y, θ from the current state with the chosen controls
    status: str                    # solver return status, or "fallback: <reason>"
    solve_time: float              # wall seconds
    success: bool
    u: np.ndarray = field(default_factory=lambda: np.zeros((0, 2)))   # (N, 2) planned (v, w) sequence

    @property
    def fallback(self) -> bool:
        return not self.success


class MPC:
    def __init__(self, control_cfg, robot_cfg, n_horizon: int | None = None, max_sqp_iter: int = 30):
        c = control_cfg
        self.N = N = int(n_horizon or c.n_horizon)
        self.dt = dt = float(c.dt)
        self.v_max = float(robot_cfg.v_max)
        self.w_max = float(robot_cfg.w_max)
        self.dv = float(c.dv_max) * dt            # per-step rate limits
        self.dw = float(c.dw_max) * dt
        self.Q = np.array([c.w_q * q / e ** 2 for q, e in zip(c.q, c.e_max)])
        self.dR = np.array([c.w_dr * c.dr[0] / self.dv ** 2, c.w_dr * c.dr[1] / self.dw ** 2])
        self._build(max_sqp_iter)
        self._u_warm: np.ndarray | None = None

    # -- construction (once) ----------------------------------------------------------------------------------
    def _rollout(self, x0, V, W):
        xs = [x0]
        x, y, th = x0[0], x0[1], x0[2]
        for i in range(self.N):
            th = th + W[i] * self.dt
            x = x + V[i] * self.dt * ca.cos(th)
            y = y + V[i] * self.dt * ca.sin(th)
            xs.append(ca.vertcat(x, y, th))
        return xs

    def _build(self, max_sqp_iter: int) -> None:
        N = self.N
        U = ca.SX.sym("u", 2 * N)                 # [v_0..v_{N-1}, w_0..w_{N-1}]
        x0 = ca.SX.sym("x0", 3)
        ref = ca.SX.sym("ref", 3 * (N + 1))       # row-major (N+1) x 3
        u_prev = ca.SX.sym("u_prev", 2)
        V, W = U[:N], U[N:]
        xs = self._rollout(x0, V, W)
        Qx, Qy, Qt = (float(q) for q in self.Q)
        J = 0
        for k in range(1, N + 1):
            xr, yr, tr = ref[3 * k], ref[3 * k + 1], ref[3 * k + 2]
            dx, dy = xs[k][0] - xr, xs[k][1] - yr
            ex = ca.cos(tr) * dx + ca.sin(tr) * dy            # along the reference heading
            ey = -ca.sin(tr) * dx + ca.cos(tr) * dy           # across it
            dth = xs[k][2] - tr
            eth = ca.atan2(ca.sin(dth), ca.cos(dth))          # wrapped: +179° vs −179° is 2°, not 358°
            J += Qx * ex ** 2 + Qy * ey ** 2 + Qt * eth ** 2
        dV = ca.vertcat(V[0] - u_prev[0], V[1:] - V[:-1])
        dW = ca.vertcat(W[0] - u_prev[1], W[1:] - W[:-1])
        J += float(self.dR[0]) * ca.sumsqr(dV) + float(self.dR[1]) * ca.sumsqr(dW)
        g = ca.vertcat(dV, dW)
        p = ca.vertcat(x0, ref, u_prev)
        nlp = {"x": U, "p": p, "f": J, "g": g}
        sqp_opts = {
            "qpsol": "qrqp",
            "qpsol_options": {"print_iter": False, "print_header": False, "print_info": False,
                              "error_on_fail": False},
            "max_iter": max_sqp_iter,
            "print_header": False, "print_iteration": False, "print_status": False, "print_time": False,
            "error_on_fail": False,
        }
        # exact Hessian: 3-4 SQP iterations from a warm start.  If the QP is not convex there, the same
        # method with the Hessian's negative eigenvalues clipped is tried, then ipopt.
        self.solver = ca.nlpsol("mpc_sqp", "sqpmethod", nlp, sqp_opts)
        self.solver_convex = ca.nlpsol("mpc_sqp_convex", "sqpmethod", nlp,
                                       dict(sqp_opts, convexify_strategy="eigen-clip"))
        self.solver_ipopt = ca.nlpsol("mpc_ipopt", "ipopt", nlp, {
            "ipopt.print_level": 0, "print_time": False, "ipopt.sb": "yes", "ipopt.max_iter": 200,
            "error_on_fail": False,
        })
        self.predict = ca.Function("predict", [x0, U], [ca.horzcat(*xs).T])
        self.lbx = np.concatenate([np.zeros(N), -self.w_max * np.ones(N)])
        self.ubx = np.concatenate([self.v_max * np.ones(N), self.w_max * np.ones(N)])
        self.lbg = np.concatenate([-self.dv * np.ones(N), -self.dw * np.ones(N)])
        self.ubg = np.concatenate([self.dv * np.ones(N), self.dw * np.ones(N)])

    # -- per cycle ---------------------------------------------------------------------------------------------
    def reset(self) -> None:
        """Forget the warm start (after a stop or a new path)."""
        self._u_warm = None

    def _clip_prev(self, u_prev) -> np.ndarray:
        u = np.asarray(u_prev, dtype=float).reshape(-1)[:2] if u_prev is not None else np.zeros(2)
        if len(u) < 2 or not np.all(np.isfinite(u)):
            u = np.zeros(2)
        return np.array([min(max(u[0], 0.0), self.v_max), min(max(u[1], -self.w_max), self.w_max)])

    def fallback(self, u_prev, reason: str, x0=None, t0: float | None = None) -> MPCResult:
        """Safe deceleration: v towards 0 by dv_max·Δt, w towards 0 by dw_max·Δt (rate limits respected)."""
        up = self._clip_prev(u_prev)
        v = max(0.0, up[0] - self.dv)
        w = math.copysign(max(0.0, abs(up[1]) - self.dw), up[1])
        self._u_warm = None
        pred = np.zeros((0, 3))
        if x0 is not None and np.all(np.isfinite(np.asarray(x0, dtype=float))):
            U = np.concatenate([np.full(self.N, v), np.full(self.N, w)])
            pred = np.array(self.predict(np.asarray(x0, dtype=float), U))
        st = 0.0 if t0 is None else time.perf_counter() - t0
        return MPCResult(v, w, pred, f"fallback: {reason}"[:64], st, False,
                         np.column_stack([np.full(self.N, v), np.full(self.N, w)]))

    def _enforce(self, U: np.ndarray, up: np.ndarray) -> np.ndarray:
        """Project a solver result onto the bounds exactly (solver tolerances leave ~1e-9 violations)."""
        N = self.N
        V, W = U[:N].copy(), U[N:].copy()
        pv, pw = up
        for i in range(N):
            V[i] = min(max(V[i], pv - self.dv, 0.0), pv + self.dv, self.v_max)
            W[i] = min(max(W[i], pw - self.dw, -self.w_max), pw + self.dw, self.w_max)
            pv, pw = V[i], W[i]
        return np.concatenate([V, W])

    def solve(self, x0, ref, u_prev=(0.0, 0.0)) -> MPCResult:
        t0 = time.perf_counter()
        N = self.N
        try:
            x0 = np.asarray(x0, dtype=float).reshape(3)
            ref = np.asarray(ref, dtype=float).reshape(N + 1, 3)
        except (ValueError, TypeError) as e:
            log.error("mpc: bad input shape: %s", e)
            return self.fallback(u_prev, "bad input", None, t0)
        if not (np.all(np.isfinite(x0)) and np.all(np.isfinite(ref))):
            return self.fallback(u_prev, "non-finite input", x0, t0)
        up = self._clip_prev(u_prev)
        if self._u_warm is not None:
            Vw, Ww = self._u_warm[:N], self._u_warm[N:]
            guess = np.concatenate([Vw[1:], Vw[-1:], Ww[1:], Ww[-1:]])     # shifted by one step
        else:
            guess = np.concatenate([np.full(N, up[0]), np.full(N, up[1])])
        p = np.concatenate([x0, ref.reshape(-1), up])
        args = dict(x0=guess, p=p, lbx=self.lbx, ubx=self.ubx, lbg=self.lbg, ubg=self.ubg)
        status = "?"
        solvers = (("sqp", self.solver), ("sqp-convex", self.solver_convex), ("ipopt", self.solver_ipopt))
        for name, solver in solvers:
            try:
                sol = solver(**args)
                st = solver.stats()
                status = f"{name}: {st.get('return_status', '?')}"
                U = np.array(sol["x"]).reshape(-1)
                if st.get("success", False) and np.all(np.isfinite(U)):
                    U = self._enforce(U, up)
                    self._u_warm = U
                    pred = np.array(self.predict(x0, U))
                    return MPCResult(float(U[0]), float(U[N]), pred, status[:64], time.perf_counter() - t0,
                                     True, np.column_stack([U[:N], U[N:]]))
            except RuntimeError as e:           # CasADi raises on evaluation errors
                status = f"error: {e}"[:64]
            log.debug("mpc: %s failed (%s)", solver.name(), status)
        return self.fallback(u_prev, status, x0, t0)
