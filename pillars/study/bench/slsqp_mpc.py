"""The original system's MPC solver method (original-system.md §c.5), as the baseline of `pillars bench control`.

The same problem as services.control.mpc.MPC (Eq. 10 model, Eq. 12 cost with the errors along / across the
reference heading and the heading wrapped, the same normalised weights and bounds), solved the way the
original code did: decision vector [v_1..v_N, w_1..w_N], box bounds on v and w, the rate limits as
inequality constraints, `scipy.optimize.minimize(method="SLSQP")` with no gradient (SciPy differentiates the
cost and the constraints by finite differences).  Only the method is the original's: the cost here is the
corrected one (dR on the right variables, §f.1; heading wrapped), so both solvers minimise the same J.
The cost is vectorised numpy, so the baseline is not slowed by a slow objective.
"""
from __future__ import annotations

import time
from dataclasses import dataclass

import numpy as np
from scipy.optimize import minimize

from common.geometry import wrap


@dataclass
class SLSQPResult:
    u: np.ndarray            # (N, 2) planned (v, w)
    cost: float
    solve_time: float        # wall seconds
    success: bool
    status: str
    nfev: int


class SLSQPMPC:
    """`solve(x0, ref, u_prev, guess=None) -> SLSQPResult`; parameters taken from an MPC instance."""

    def __init__(self, mpc, maxiter: int = 100, ftol: float = 1e-6):
        self.N, self.dt = mpc.N, mpc.dt
        self.Q, self.dR = np.asarray(mpc.Q, float), np.asarray(mpc.dR, float)
        self.dv, self.dw = mpc.dv, mpc.dw
        self.bounds = [(0.0, mpc.v_max)] * self.N + [(-mpc.w_max, mpc.w_max)] * self.N
        self.maxiter, self.ftol = maxiter, ftol
        self._u_warm: np.ndarray | None = None

    def reset(self) -> None:
        self._u_warm = None

    def cost(self, U: np.ndarray, x0: np.ndarray, ref: np.ndarray, u_prev: np.ndarray) -> float:
        """Eq. 12 exactly as services.control.mpc builds it (k = 1..N, errors in the reference frame)."""
        N, dt = self.N, self.dt
        V, W = U[:N], U[N:]
        th = x0[2] + np.cumsum(W) * dt
        x = x0[0] + np.cumsum(V * dt * np.cos(th))
        y = x0[1] + np.cumsum(V * dt * np.sin(th))
        xr, yr, tr = ref[1:, 0], ref[1:, 1], ref[1:, 2]
        dx, dy = x - xr, y - yr
        c, s = np.cos(tr), np.sin(tr)
        ex, ey = c * dx + s * dy, -s * dx + c * dy
        d = th - tr
        eth = wrap(d)
        dV = np.diff(V, prepend=u_prev[0])
        dW = np.diff(W, prepend=u_prev[1])
        return float(self.Q[0] * ex @ ex + self.Q[1] * ey @ ey + self.Q[2] * eth @ eth
                     + self.dR[0] * dV @ dV + self.dR[1] * dW @ dW)

    def _rates(self, U, u_prev):
        N = self.N
        dV = np.diff(U[:N], prepend=u_prev[0])
        dW = np.diff(U[N:], prepend=u_prev[1])
        # >= 0 when |Δv| <= dv and |Δw| <= dw
        return np.concatenate([self.dv - dV, self.dv + dV, self.dw - dW, self.dw + dW])

    def solve(self, x0, ref, u_prev, guess: np.ndarray | None = None) -> SLSQPResult:
        t0 = time.perf_counter()
        N = self.N
        x0 = np.asarray(x0, float).reshape(3)
        ref = np.asarray(ref, float).reshape(N + 1, 3)
        up = np.asarray(u_prev, float).reshape(2)
        if guess is None:
            if self._u_warm is not None:      # the previous solution shifted by one step, as the MPC does
                Vw, Ww = self._u_warm[:N], self._u_warm[N:]
                guess = np.concatenate([Vw[1:], Vw[-1:], Ww[1:], Ww[-1:]])
            else:
                guess = np.concatenate([np.full(N, up[0]), np.full(N, up[1])])
        res = minimize(self.cost, guess, args=(x0, ref, up), method="SLSQP", bounds=self.bounds,
                       constraints=[{"type": "ineq", "fun": self._rates, "args": (up,)}],
                       options={"maxiter": self.maxiter, "ftol": self.ftol})
        U = np.clip(res.x, [b[0] for b in self.bounds], [b[1] for b in self.bounds])
        self._u_warm = U
        return SLSQPResult(np.column_stack([U[:N], U[N:]]), self.cost(U, x0, ref, up),
                           time.perf_counter() - t0, bool(res.success), str(res.message), int(res.nfev))
