"""Kinematic MPC (paper §3.5, Eq. 10-12), built once with CasADi.

Model, Eq. 10 (two-wheel robot, updated heading used for the position step):
    θ_{i+1} = θ_i + w_i·Δt,   x_{i+1} = x_i + v_i·Δt·cos(θ_{i+1}),   y_{i+1} = y_i + v_i·Δt·sin(θ_{i+1})
Cost, Eq. 12, over k = 1..N predicted states against the reference:
    e_x, e_y = position error along / across the reference heading; e_θ = wrap(θ − θ_ref) via atan2(sin, cos)
    J = Σ Q_x e_x² + Q_y e_y² + Q_θ e_θ²  +  Σ dR_v Δv² + dR_w Δw²
    Q_k = w_Q·q_k / e_max_k²,  dR_k = w_dR·dr_k / (du_max_k·Δt)²,  Δu_0 = u_0 − u_previous.
    dr[0] weights Δv and dr[1] weights Δw (the original swapped them, §f.1).
Bounds: 0 ≤ v ≤ v_max, |w| ≤ w_max, |Δv| ≤ dv_max·Δt, |Δw| ≤ dw_max·Δt (every step, the first one too).

Decision variables: the rates z = [Δv_0..Δv_{N-1}, Δw_0..Δw_{N-1}], u_i = u_previous + Σ_{j≤i} Δu_j.  The same
problem as over u, but the rate limits, the constraints active most often (a start from rest or a stop
ramps v at dv_max for many steps), become simple bounds, and the rarely active v, w limits the linear
constraints; the active-set QP then has little to do.
Solver: nlpsol sqpmethod with the exact Hessian and qpOASES (control.qp_solver), warm-started from the
previous solution shifted by one step (its first command has been applied, the last is repeated).  Without
a previous solution the guess is the reference's own feed-forward (v from the point spacing, w from the
heading change), rate-limited from the previous command.  If the solve fails: sqpmethod with qrqp and a
convexified Hessian, then ipopt; if all fail (or the inputs are not finite) the result is a safe
deceleration flagged as fallback, never NaN.
"""
from __future__ import annotations

import contextlib
import ctypes
import logging
import math
import os
import sys
import time
from dataclasses import dataclass, field

import casadi as ca
import numpy as np

from common.geometry import wrap
from common.messages import MAX_SOLVER_STATUS_LEN

log = logging.getLogger("control.mpc")


@contextlib.contextmanager
def _quiet_stdout():
    """qpOASES prints its banner on fd 1 whenever a solver is built; keep stdout (benchmark tables, CLI
    output) clean.  Does nothing if fd 1 cannot be redirected."""
    try:
        sys.stdout.flush()
        saved = os.dup(1)
    except (OSError, ValueError):
        yield
        return
    try:
        with open(os.devnull, "w") as null:
            os.dup2(null.fileno(), 1)
            yield
    finally:
        try:                                    # the banner sits in C's stdout buffer until flushed
            ctypes.CDLL(None).fflush(None)
        except (OSError, AttributeError):
            pass
        os.dup2(saved, 1)
        os.close(saved)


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
    name = "mpc"

    def __init__(self, control_cfg, robot_cfg, n_horizon: int | None = None):
        c = control_cfg
        self.N = int(n_horizon or c.n_horizon)
        self.dt = dt = float(c.dt)
        self.v_max = float(robot_cfg.v_max)
        self.w_max = float(robot_cfg.w_max)
        self.dv = float(c.dv_max) * dt            # per-step rate limits
        self.dw = float(c.dw_max) * dt
        self.Q = np.array([c.w_q * q / e ** 2 for q, e in zip(c.q, c.e_max)])
        self.dR = np.array([c.w_dr * c.dr[0] / self.dv ** 2, c.w_dr * c.dr[1] / self.dw ** 2])
        self._build(c.qp_solver, c.sqp_tol, c.sqp_max_iter)
        self._u_warm: np.ndarray | None = None
        self.last_guess: np.ndarray | None = None  # the u-space starting point of the last solve

    @classmethod
    def from_config(cls, control_cfg, robot_cfg) -> "MPC":
        return cls(control_cfg, robot_cfg)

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

    def _cost(self, x0, ref, u_prev, V, W):
        N = self.N
        xs = self._rollout(x0, V, W)
        Qx, Qy, Qt = (float(q) for q in self.Q)
        J = 0
        for k in range(1, N + 1):
            xr, yr, tr = ref[3 * k], ref[3 * k + 1], ref[3 * k + 2]
            dx, dy = xs[k][0] - xr, xs[k][1] - yr
            ex = ca.cos(tr) * dx + ca.sin(tr) * dy            # along the reference heading
            ey = -ca.sin(tr) * dx + ca.cos(tr) * dy           # across it
            dth = xs[k][2] - tr
            # wrapped: +179° vs −179° is 2°, not 358° (common.geometry.wrap, spelt in CasADi symbols)
            eth = ca.atan2(ca.sin(dth), ca.cos(dth))
            J += Qx * ex ** 2 + Qy * ey ** 2 + Qt * eth ** 2
        dV = ca.vertcat(V[0] - u_prev[0], V[1:] - V[:-1])
        dW = ca.vertcat(W[0] - u_prev[1], W[1:] - W[:-1])
        J += float(self.dR[0]) * ca.sumsqr(dV) + float(self.dR[1]) * ca.sumsqr(dW)
        return J, xs

    def _build(self, qp_solver: str, tol: float, max_iter: int) -> None:
        N = self.N
        x0 = ca.SX.sym("x0", 3)
        ref = ca.SX.sym("ref", 3 * (N + 1))       # row-major (N+1) x 3
        u_prev = ca.SX.sym("u_prev", 2)
        p = ca.vertcat(x0, ref, u_prev)
        # the cost over u (for scoring any control sequence) ...
        U = ca.SX.sym("u", 2 * N)                 # [v_0..v_{N-1}, w_0..w_{N-1}]
        J_u, xs = self._cost(x0, ref, u_prev, U[:N], U[N:])
        self.cost = ca.Function("cost", [x0, ref, u_prev, U], [J_u])
        self.predict = ca.Function("predict", [x0, U], [ca.horzcat(*xs).T])
        # ... and the same cost over the rates z, which the solver works on
        Z = ca.SX.sym("z", 2 * N)
        V = u_prev[0] + ca.cumsum(Z[:N])
        W = u_prev[1] + ca.cumsum(Z[N:])
        J_z, _ = self._cost(x0, ref, u_prev, V, W)
        nlp = {"x": Z, "p": p, "f": J_z, "g": ca.vertcat(V, W)}
        sqp = {"max_iter": int(max_iter), "tol_du": float(tol), "print_header": False, "print_iteration": False,
               "print_status": False, "print_time": False, "error_on_fail": False}
        qrqp = {"qpsol": "qrqp", "qpsol_options": {"print_iter": False, "print_header": False, "print_info": False,
                                                   "error_on_fail": False}}
        qpoases = {"qpsol": "qpoases", "qpsol_options": {"printLevel": "none", "error_on_fail": False}}
        main = qpoases if qp_solver == "qpoases" else qrqp
        with _quiet_stdout():
            self.solver = ca.nlpsol("mpc_sqp", "sqpmethod", nlp, dict(sqp, **main))
            # not convex at the current iterate: the Hessian's negative eigenvalues clipped
            self.solver_convex = ca.nlpsol("mpc_sqp_convex", "sqpmethod", nlp,
                                           dict(sqp, convexify_strategy="eigen-clip", **qrqp))
            self.solver_ipopt = ca.nlpsol("mpc_ipopt", "ipopt", nlp, {
                "ipopt.print_level": 0, "print_time": False, "ipopt.sb": "yes", "ipopt.max_iter": 200,
                "error_on_fail": False,
            })
        self.lbz = np.concatenate([-self.dv * np.ones(N), -self.dw * np.ones(N)])
        self.ubz = -self.lbz
        self.lbu = np.concatenate([np.zeros(N), -self.w_max * np.ones(N)])
        self.ubu = np.concatenate([self.v_max * np.ones(N), self.w_max * np.ones(N)])

    # -- per cycle ---------------------------------------------------------------------------------------------
    def reset(self) -> None:
        """Forget the warm start (after a stop)."""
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
            pred = self.rollout(np.asarray(x0, dtype=float), U)
        st = 0.0 if t0 is None else time.perf_counter() - t0
        return MPCResult(v, w, pred, f"fallback: {reason}"[:MAX_SOLVER_STATUS_LEN], st, False,
                         np.column_stack([np.full(self.N, v), np.full(self.N, w)]))

    def feedforward(self, ref, u_prev) -> np.ndarray:
        """The controls that drive the reference itself (v from the point spacing, w from the heading
        change), rate-limited from u_prev: the guess when there is no previous solution."""
        ref = np.asarray(ref, dtype=float).reshape(self.N + 1, 3)
        v = np.hypot(np.diff(ref[:, 0]), np.diff(ref[:, 1])) / self.dt
        dth = np.diff(ref[:, 2])
        w = wrap(dth) / self.dt
        return self._enforce(np.concatenate([v, w]), self._clip_prev(u_prev))

    def initial_guess(self, u_prev, ref=None, shift: bool = True) -> np.ndarray:
        """The solver's starting point in u = [v_0..v_{N-1}, w_0..w_{N-1}]: the previous solution shifted by one
        step (its first command has been applied; the last one is repeated).  Without one (start, after a stop
        or a failure) the reference's feed-forward, or the previous command held if there is no reference."""
        N = self.N
        if self._u_warm is not None:
            Vw, Ww = self._u_warm[:N], self._u_warm[N:]
            if not shift:               # solved again within the same step (first < 1): not applied yet
                return self._u_warm.copy()
            return np.concatenate([Vw[1:], Vw[-1:], Ww[1:], Ww[-1:]])
        if ref is not None:
            return self.feedforward(ref, u_prev)
        up = self._clip_prev(u_prev)
        return np.concatenate([np.full(N, up[0]), np.full(N, up[1])])

    def rollout(self, x0, U) -> np.ndarray:
        """Eq. 10 from x0 with U = [v..., w...]: (N+1, 3) states (numpy; the same as `predict`)."""
        N, dt = self.N, self.dt
        U = np.asarray(U, dtype=float)
        th = x0[2] + np.cumsum(U[N:]) * dt
        out = np.empty((N + 1, 3))
        out[0] = x0
        out[1:, 0] = x0[0] + np.cumsum(U[:N] * dt * np.cos(th))
        out[1:, 1] = x0[1] + np.cumsum(U[:N] * dt * np.sin(th))
        out[1:, 2] = th
        return out

    def _enforce(self, U: np.ndarray, up: np.ndarray, first: float = 1.0) -> np.ndarray:
        """Project a control sequence onto the bounds exactly, step by step (solver tolerances leave ~1e-9
        violations); the first step's rate limits × `first`."""
        N = self.N
        U = np.asarray(U, dtype=float).tolist()          # plain floats: a 2N-step loop in microseconds
        pv, pw = float(up[0]), float(up[1])
        dv, dw, v_max, w_max = self.dv, self.dw, self.v_max, self.w_max
        for i in range(N):
            k = first if i == 0 else 1.0
            pv = U[i] = min(max(U[i], pv - k * dv, 0.0), pv + k * dv, v_max)
            pw = U[N + i] = min(max(U[N + i], pw - k * dw, -w_max), pw + k * dw, w_max)
        return np.array(U)

    def _rate_bounds(self, first: float) -> tuple[np.ndarray, np.ndarray]:
        if first >= 1.0:
            return self.lbz, self.ubz
        lb = self.lbz.copy()
        lb[0] *= first
        lb[self.N] *= first
        return lb, -lb

    def _rates(self, U: np.ndarray, up: np.ndarray, first: float = 1.0) -> np.ndarray:
        N = self.N
        z = np.concatenate([np.diff(U[:N], prepend=up[0]), np.diff(U[N:], prepend=up[1])])
        return np.clip(z, *self._rate_bounds(first))

    def solve(self, x0, ref, u_prev=(0.0, 0.0), first: float = 1.0) -> MPCResult:
        """first: the share of a step Δt since u_prev was commanded (control.react: solved again on a new path
        before the step is over); the first move's rate limits shrink with it, so the commands keep to dv_max and
        dw_max per second however often they are computed.  The reference starts now either way."""
        first = min(1.0, max(0.0, float(first)))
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
        self.last_guess = guess = self.initial_guess(up, ref, shift=first >= 0.5)
        p = np.concatenate([x0, ref.reshape(-1), up])
        lbz, ubz = self._rate_bounds(first)
        args = dict(x0=self._rates(guess, up, first), p=p, lbx=lbz, ubx=ubz, lbg=self.lbu, ubg=self.ubu)
        status = "?"
        solvers = (("sqp", self.solver), ("sqp-convex", self.solver_convex), ("ipopt", self.solver_ipopt))
        for name, solver in solvers:
            try:
                sol = solver(**args)
                st = solver.stats()
                status = f"{name}: {st.get('return_status', '?')}"
                z = np.array(sol["x"]).reshape(-1)
                if st.get("success", False) and np.all(np.isfinite(z)):
                    U = np.concatenate([up[0] + np.cumsum(z[:N]), up[1] + np.cumsum(z[N:])])
                    U = self._enforce(U, up, first)
                    self._u_warm = U
                    pred = self.rollout(x0, U)
                    return MPCResult(float(U[0]), float(U[N]), pred, status[:MAX_SOLVER_STATUS_LEN], time.perf_counter() - t0,
                                     True, np.column_stack([U[:N], U[N:]]))
            except RuntimeError as e:           # CasADi raises on evaluation errors
                status = f"error: {e}"[:MAX_SOLVER_STATUS_LEN]
            log.debug("mpc: %s failed (%s)", name, status)
        return self.fallback(u_prev, status, x0, t0)
