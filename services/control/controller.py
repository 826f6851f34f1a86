"""The control pillar's decision per Δt_control, without I/O: stop rules, reference selection, MPC.

`Controller(cfg).update(path, path_age, x_v, x_v_age) -> ControlOutput`
* no path / empty / "no_path" / "no_state" / older than control.path_timeout  -> (0, 0) "stop_no_path"
* X_V missing or older than control.state_timeout                             -> (0, 0) "stop_stale_input"
* path "goal_reached", or the robot at the end of the path within the arrive tolerance -> (0, 0) "goal_reached"
* else the MPC command ("ok"), or its safe deceleration ("solver_fallback").  Never NaN.
"""
from __future__ import annotations

import logging
import math
from dataclasses import dataclass, field

import numpy as np

from common import messages as m
from common.geometry import wrap
from services.control.algorithms import CONTROL_ALGOS
from services.control.mpc import MPC
from services.control.tracker import PathTracker, path_array

log = logging.getLogger("control")


@dataclass
class ControlOutput:
    v: float
    w: float
    status: str                    # ok | solver_fallback | stop_no_path | stop_stale_input | goal_reached
    solver_status: str = ""
    solve_time: float = 0.0
    path_seq: int = -1
    predicted: np.ndarray = field(default_factory=lambda: np.zeros((0, 3)))

    def fields(self) -> dict:
        """Fields of a common.messages.ControlCmds (everything but the header); finite by construction."""
        pred = [m.PredictedState(x=float(p[0]), y=float(p[1]),
                                 theta=float(wrap(p[2])))
                for p in self.predicted[:m.MAX_PREDICTED_STATES] if np.all(np.isfinite(p))]
        v = float(self.v) if math.isfinite(self.v) else 0.0
        w = float(self.w) if math.isfinite(self.w) else 0.0
        return dict(v=v, w=w, status=self.status, solver_status=self.solver_status[:m.MAX_SOLVER_STATUS_LEN],
                    solve_time=max(0.0, float(self.solve_time)), path_seq=max(-1, int(self.path_seq)),
                    predicted=pred)


def _pose(x_v) -> np.ndarray:
    if hasattr(x_v, "x"):
        return np.array([x_v.x, x_v.y, x_v.theta], dtype=float)
    return np.asarray(x_v, dtype=float).reshape(-1)[:3]


PATH_END_TOLERANCE = 0.05      # [m] the robot this near the end of its path, with nothing of it beyond: stop


class Controller:
    def __init__(self, cfg, mpc: MPC | None = None):
        self.cfg = cfg
        self.mpc = mpc or CONTROL_ALGOS.make(cfg.control.algo, cfg.control, cfg.robot)
        # the end of a path is reached within PATH_END_TOLERANCE, not planning.arrive_tolerance: arriving at the goal
        # is the planner's to say (path status goal_reached, within arrive_tolerance of it), and a path that ends
        # short of the goal (a goal moved out of a safety circle) stopped that much short again
        self.tracker = PathTracker(self.mpc.N, min(cfg.planning.arrive_tolerance, PATH_END_TOLERANCE))
        self.u_prev = np.zeros(2)

    def _stop(self, status: str, path_seq: int = -1, solver_status: str = "") -> ControlOutput:
        self.u_prev = np.zeros(2)
        self.mpc.reset()
        return ControlOutput(0.0, 0.0, status, solver_status, 0.0, path_seq)

    def update(self, path, path_age: float, x_v, x_v_age: float, first: float = 1.0) -> ControlOutput:
        """first: the share of control.dt since the last command (MPC.solve: below 1 when control.react solves
        again on a new path within a step)."""
        c = self.cfg.control
        seq = int(path.header.seq) if path is not None else -1
        if (path is None or not path.points or path.status in ("no_path", "no_state")
                or not path.header.valid or not (path_age <= c.path_timeout)):
            return self._stop("stop_no_path", seq)
        x_v_valid = getattr(getattr(x_v, "header", None), "valid", True)
        if x_v is None or not (x_v_age <= c.state_timeout) or not x_v_valid:
            return self._stop("stop_stale_input", seq)
        if path.status == "goal_reached":
            return self._stop("goal_reached", seq)
        pose = _pose(x_v)
        if not np.all(np.isfinite(pose)):
            return self._stop("stop_stale_input", seq, "non-finite x_v")
        # a new path (new seq) restarts the progress search at its first point
        self.tracker.set_path(path_array(path), key=(path.header.source, path.header.seq))
        ref = self.tracker.update(pose)
        if ref.goal_reached:
            return self._stop("goal_reached", seq)
        res = self.mpc.solve(pose, ref.ref, self.u_prev, first)
        self.u_prev = np.array([res.v, res.w])
        status = "ok" if res.success else "solver_fallback"
        if not res.success:
            log.warning("control: MPC failed (%s), decelerating", res.status)
        return ControlOutput(res.v, res.w, status, res.status, res.solve_time, seq, res.predicted)
