"""Algo_control: control.algo -> the optimiser that turns the reference into commands, built with
`from_config(control_cfg, robot_cfg)`.  `Controller` (stop rules, reference selection) is the same for all;
what it asks of one is MPC's interface: N, solve(pose, ref, u_prev) -> MPCResult, reset()."""
from __future__ import annotations

from common.registry import Registry

from .mpc import MPC

CONTROL_ALGOS = Registry("control.algo", {
    MPC.name: MPC,
})
