"""Robot state estimation (paper §3.2.1, Eq. 3-5): x_imu in the odometry frame -> x_v in the start frame.

The first x_imu becomes X0 (Eq. 3); every later one is expressed relative to it (Eq. 4-5):
position R(θ0)⁻¹·(p − p0), heading θ − θ0 wrapped to (−π, π].  v and w are body-frame rates and pass through.

Odometry restart (the robot app restarted and its odometry began again somewhere else).  Rule:
consecutive x_imu messages whose position jumps by more than max(jump_min, jump_speed·Δt) or whose heading
jumps by more than max(turn_min, turn_rate·Δt), Δt = the stamp difference, are a restart: no robot moves
that fast (v_max_physical 2 m/s, so 2·v_max_physical covers noise), and the Δt term stops a long gap in the
messages from counting as a jump.  A seq going backwards only means the *publisher* restarted (the gateway);
the odometry itself may well have continued, so it is logged and the jump rule alone decides.

On a restart a new X0 is chosen (and a warning logged).  With `on_restart="continue"` (default) X0 is
chosen so that x_v continues from its last value: the world frame, the goal and the map stay valid (the
robot is assumed not to have moved during the gap, which is short and without commands).  With
`on_restart="reset"` the new first message becomes X0, as at start-up (x_v jumps back to (0, 0, 0)).

Restart of the estimator itself (the process was killed and started again): `snapshot()` gives what defines the
world frame (X0, the last x_imu and x_v), `restore(snapshot)` takes it back before the first x_imu.  Restarting
without it took the mid-run pose as the new origin: the markers were mapped 0.9 m off and the robot stopped 1 m
from its goal, reporting it reached.  While estimation is down the gateway's supervisor stops the robot (no x_v),
except for a look-around once begun, which turns it on in place; so the first x_imu after a restore must lie within
RESTORE_JUMP of the last one saved, whatever the time since, and within max(RESTORE_TURN, turn_rate·Δt) of its
heading; further off, the odometry restarted too, and the restart rule above applies.
"""
from __future__ import annotations

import logging
from dataclasses import dataclass

from common.geometry import compose, relative, wrap

log = logging.getLogger("estimation.robot_state")

RESTORE_JUMP = 0.5      # [m] the robot drives nowhere while estimation is down (no x_v: the supervisor stops it)
RESTORE_TURN = 0.5      # [rad] at least; more at turn_rate over the gap (a look-around goes on)


@dataclass(frozen=True)
class RobotState:
    stamp: float
    x: float           # world (start) frame [m]
    y: float
    theta: float       # [rad], (−π, π]
    v: float           # [m/s] body frame
    w: float           # [rad/s]
    restarted: bool = False   # this message re-initialised X0

    @property
    def pose(self) -> tuple[float, float, float]:
        return (self.x, self.y, self.theta)


class RobotStateEstimator:
    """Eq. 3-5 with odometry-restart detection.  `update(x_imu) -> RobotState`.

    `x_imu` is any object with header.stamp, header.seq, x, y, theta, v, w (common.messages.XImu)."""

    name = "default"

    def __init__(self, jump_min: float = 1.0, jump_speed: float = 4.0, turn_min: float = 1.0,
                 turn_rate: float = 6.0, on_restart: str = "continue"):
        if on_restart not in ("continue", "reset"):
            raise ValueError("on_restart must be 'continue' or 'reset'")
        self.jump_min, self.jump_speed = jump_min, jump_speed
        self.turn_min, self.turn_rate = turn_min, turn_rate
        self.on_restart = on_restart
        self.x0: tuple[float, float, float] | None = None
        self.restarts = 0
        self._last_imu = None          # (stamp, seq, x, y, theta) of the previous x_imu
        self._last: RobotState | None = None
        self._restored = False         # the next x_imu is the first after restore()

    @classmethod
    def from_config(cls, estimation_cfg, robot_cfg=None) -> "RobotStateEstimator":
        v_phys = robot_cfg.v_max_physical if robot_cfg is not None else 2.0
        return cls(jump_min=estimation_cfg.restart_jump_min, jump_speed=2.0 * v_phys,
                   turn_min=estimation_cfg.restart_turn_min, on_restart=estimation_cfg.on_restart)

    @property
    def initialised(self) -> bool:
        return self.x0 is not None

    def snapshot(self) -> dict | None:
        """What defines the world frame now (JSON-able), None before the first x_imu."""
        if self.x0 is None or self._last is None:
            return None
        return {"x0": list(self.x0), "last_imu": list(self._last_imu), "restarts": self.restarts,
                "last_x_v": [self._last.stamp, self._last.x, self._last.y, self._last.theta]}

    def restore(self, snap: dict) -> None:
        """Take back a snapshot() before the first x_imu (raises ValueError on a malformed one)."""
        try:
            x0 = tuple(float(v) for v in snap["x0"])
            last_imu = tuple(float(v) for v in snap["last_imu"])
            t, x, y, th = (float(v) for v in snap["last_x_v"])
            restarts = int(snap.get("restarts", 0))
        except (KeyError, TypeError, ValueError) as e:
            raise ValueError(f"malformed estimation snapshot: {e!r}") from None
        if len(x0) != 3 or len(last_imu) != 5:
            raise ValueError("malformed estimation snapshot: x0 needs 3 values, last_imu 5")
        self.x0, self.restarts = x0, restarts
        self._last_imu = (last_imu[0], int(last_imu[1]), *last_imu[2:])
        self._last = RobotState(t, x, y, th, 0.0, 0.0)
        self._restored = True

    def _is_restart(self, stamp: float, seq: int, p: tuple[float, float, float]) -> bool:
        t_prev, seq_prev, x_prev, y_prev, th_prev = self._last_imu
        if self._restored:
            # without x_v the supervisor lets the robot drive nowhere, but a look-around once begun turns on in
            # place (seen: 0.58 rad in 8.6 s taken for an odometry restart, and the world frame turned with it):
            # the position must stay, the heading may turn at up to turn_rate
            dt = max(0.0, stamp - t_prev)
            jump = ((p[0] - x_prev) ** 2 + (p[1] - y_prev) ** 2) ** 0.5
            return jump > RESTORE_JUMP or abs(wrap(p[2] - th_prev)) > max(RESTORE_TURN, self.turn_rate * dt)
        if seq < seq_prev:
            log.info("x_imu seq went back %d -> %d: its publisher restarted", seq_prev, seq)
        dt = max(0.0, stamp - t_prev)
        jump = ((p[0] - x_prev) ** 2 + (p[1] - y_prev) ** 2) ** 0.5
        turn = abs(wrap(p[2] - th_prev))
        return jump > max(self.jump_min, self.jump_speed * dt) or turn > max(self.turn_min, self.turn_rate * dt)

    def update(self, x_imu) -> RobotState:
        stamp, seq = float(x_imu.header.stamp), int(x_imu.header.seq)
        p = (float(x_imu.x), float(x_imu.y), float(x_imu.theta))
        restarted = False
        if self.x0 is None:
            self.x0 = p                                   # Eq. 3
            log.info("X0 = (%.3f, %.3f, %.3f)", *p)
        elif self._is_restart(stamp, seq, p):
            restarted = True
            self.restarts += 1
            if self.on_restart == "continue" and self._last is not None:
                # X0 ⊕ x_v_last = p  =>  X0 = p ⊕ x_v_last⁻¹
                lx, ly, lth = self._last.pose
                inv_last = relative((lx, ly, lth), (0.0, 0.0, 0.0))
                self.x0 = compose(p, inv_last)
            else:
                self.x0 = p
            log.warning("odometry restart detected (x_imu jumped to (%.2f, %.2f, %.2f)); new X0 = "
                        "(%.3f, %.3f, %.3f), mode %s", *p, *self.x0, self.on_restart)
        if self._restored:
            self._restored = False
            log.info("world frame continued from the snapshot: X0 = (%.3f, %.3f, %.3f)%s", *self.x0,
                     " (odometry restarted meanwhile)" if restarted else "")
        self._last_imu = (stamp, seq, *p)
        x, y, th = relative(self.x0, p)                   # Eq. 4-5
        self._last = RobotState(stamp, x, y, th, float(x_imu.v), float(x_imu.w), restarted)
        return self._last
