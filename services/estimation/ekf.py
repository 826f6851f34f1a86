"""Robot state EKF (paper §3.2.1, Algo_Robot = ekf): Eq. 3-5, then an extended Kalman filter on a kinematic
unicycle model fusing the odometry's x, y, θ, v, w.

State s = [x, y, θ, v, w] in the world (start) frame, θ in (−π, π].  Every x_imu is first calibrated by
Eq. 3-5 (`RobotStateEstimator`, which also detects odometry restarts); the result is the measurement
z = [x, y, θ, v, w] with H = I and R = diag(σ_xy², σ_xy², σ_θ², σ_v², σ_w²).

Prediction over the real Δt between two x_imu stamps (not an assumed rate: the original used
dt = 1/0.05 = 20 s, bug §f.10), with the heading at mid-step (exact for a constant-w arc to second order):
    θ_m = θ + w·Δt/2,  x += v·Δt·cos θ_m,  y += v·Δt·sin θ_m,  θ += w·Δt,  v, w constant.
Process noise: white linear / angular accelerations a ~ N(0, σ_a²), α ~ N(0, σ_α²) held over the step,
Q = G·diag(σ_a², σ_α²)·Gᵀ with G = ∂s'/∂(a, α) = [[Δt²/2·cos θ_m, 0], [Δt²/2·sin θ_m, 0], [0, Δt²/2], [Δt, 0], [0, Δt]].
The measurement vector and the state share one order, [x, y, θ, v, w] (the original fed [x, y, θ, v, w, a]
into a state ordered [x, y, θ, v, a, w], §f.10).  The heading innovation is wrapped; the covariance update
uses the Joseph form (stays symmetric positive definite).

(Re)initialisation at the measurement, with P = R: the first x_imu; an odometry restart when
estimation.on_restart is "reset" (x_v jumps back to the origin, the filter must follow); a stamp going
backwards (a restarted clock) or a gap longer than ekf.max_gap (the model's prediction is worthless by then).
With on_restart "continue" the calibration keeps the measurement continuous, so the filter simply goes on.
"""
from __future__ import annotations

import logging
import math

import numpy as np

from common.geometry import wrap

from .robot_state import RobotState, RobotStateEstimator

log = logging.getLogger("estimation.ekf")


class UnicycleEKF:
    """The filter alone: `init(z, t)`, `predict(dt)`, `correct(z)`, state `s` and covariance `P`."""

    def __init__(self, sigma_xy=0.02, sigma_theta=0.02, sigma_v=0.05, sigma_w=0.05, sigma_accel=0.5,
                 sigma_alpha=1.0):
        self.R = np.diag([sigma_xy ** 2, sigma_xy ** 2, sigma_theta ** 2, sigma_v ** 2, sigma_w ** 2])
        self.q_acc = np.array([sigma_accel ** 2, sigma_alpha ** 2])
        self.s = np.zeros(5)
        self.P = self.R.copy()

    def init(self, z) -> None:
        self.s = np.asarray(z, dtype=float).reshape(5).copy()
        self.s[2] = wrap(self.s[2])
        self.P = self.R.copy()

    @staticmethod
    def transition(s: np.ndarray, dt: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """s' = f(s, dt), F = ∂f/∂s, G = ∂f/∂(a, α)."""
        x, y, th, v, w = s
        thm = th + 0.5 * w * dt
        c, sn = math.cos(thm), math.sin(thm)
        s_new = np.array([x + v * dt * c, y + v * dt * sn, wrap(th + w * dt), v, w])
        F = np.eye(5)
        F[0, 2], F[0, 3], F[0, 4] = -v * dt * sn, dt * c, -0.5 * v * dt * dt * sn
        F[1, 2], F[1, 3], F[1, 4] = v * dt * c, dt * sn, 0.5 * v * dt * dt * c
        F[2, 4] = dt
        h = 0.5 * dt * dt
        G = np.array([[h * c, 0.0], [h * sn, 0.0], [0.0, h], [dt, 0.0], [0.0, dt]])
        return s_new, F, G

    def predict(self, dt: float) -> None:
        if dt <= 0.0:
            return
        self.s, F, G = self.transition(self.s, dt)
        self.P = F @ self.P @ F.T + (G * self.q_acc) @ G.T

    def correct(self, z) -> None:
        z = np.asarray(z, dtype=float).reshape(5)
        y = z - self.s                                   # H = I
        y[2] = wrap(y[2])
        S = self.P + self.R
        K = np.linalg.solve(S.T, self.P.T).T             # P·S⁻¹ (S symmetric)
        self.s = self.s + K @ y
        self.s[2] = wrap(self.s[2])
        I_K = np.eye(5) - K
        self.P = I_K @ self.P @ I_K.T + K @ self.R @ K.T


class EKFRobotStateEstimator:
    """Eq. 3-5 + restart handling (`RobotStateEstimator`) + `UnicycleEKF`.  `update(x_imu) -> RobotState`."""

    name = "ekf"

    def __init__(self, calibration: RobotStateEstimator | None = None, max_gap: float = 1.0, **noise):
        self.calibration = calibration or RobotStateEstimator()
        self.filter = UnicycleEKF(**noise)
        self.max_gap = float(max_gap)
        self.reinits = 0
        self._t: float | None = None
        self._last: RobotState | None = None

    @classmethod
    def from_config(cls, estimation_cfg, robot_cfg=None) -> "EKFRobotStateEstimator":
        e = estimation_cfg.ekf
        return cls(RobotStateEstimator.from_config(estimation_cfg, robot_cfg), max_gap=e.max_gap,
                   sigma_xy=e.sigma_xy, sigma_theta=e.sigma_theta, sigma_v=e.sigma_v, sigma_w=e.sigma_w,
                   sigma_accel=e.sigma_accel, sigma_alpha=e.sigma_alpha)

    # the calibration's view, so the service and tests can treat both estimators alike
    @property
    def x0(self):
        return self.calibration.x0

    @property
    def restarts(self) -> int:
        return self.calibration.restarts

    def snapshot(self) -> dict | None:
        return self.calibration.snapshot()

    def restore(self, snap: dict) -> None:
        self.calibration.restore(snap)

    @property
    def initialised(self) -> bool:
        return self._t is not None

    def update(self, x_imu) -> RobotState:
        m = self.calibration.update(x_imu)               # Eq. 3-5, restart detection
        z = np.array([m.x, m.y, m.theta, m.v, m.w])
        t = m.stamp
        reason = None
        if not np.all(np.isfinite(z)):
            raise ValueError(f"ekf: non-finite x_imu {z.tolist()}")
        if self._t is None:
            reason = "first x_imu"
        elif m.restarted and self.calibration.on_restart == "reset":
            reason = "odometry restart"
        elif t < self._t:
            reason = f"stamp went back {self._t:.3f} -> {t:.3f}"
        elif t - self._t > self.max_gap:
            reason = f"{t - self._t:.2f}s gap"
        if reason is not None:
            if self._t is not None:
                self.reinits += 1
                log.warning("ekf: re-initialised at the measurement (%s)", reason)
            self.filter.init(z)
        else:
            self.filter.predict(t - self._t)
            self.filter.correct(z)
        self._t = t
        x, y, th, v, w = (float(a) for a in self.filter.s)
        self._last = RobotState(t, x, y, th, v, w, m.restarted)
        return self._last
