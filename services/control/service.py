"""Control service: path + x_v -> control_cmds every control.dt (paper §3.5, Table 10), and with control.react
on each new path too (a replan reaches the robot at once; the MPC keeps to its rate limits per second).

The loop only does I/O and pacing; the decision is `Controller.update` (controller.py).  A stop is always
an explicit (0, 0) message with the reason in `status`, so the gateway and the logs can tell why.
"""
from __future__ import annotations

import threading
import time

from common.clock import Rate
from common.runtime import ServiceContext, base_parser, service_main
from services.control.controller import ControlOutput, Controller

NAME = "control"


def run(ctx: ServiceContext) -> None:
    cfg = ctx.cfg
    controller = Controller(cfg)
    ctx.log.info("MPC built: N=%d, dt=%.3fs, Q=%s, dR=%s", controller.mpc.N, cfg.control.dt,
                 [round(float(q), 3) for q in controller.mpc.Q], [round(float(r), 3) for r in controller.mpc.dR])
    wake = threading.Event() if cfg.control.react else None
    path_latest = ctx.bus.latest("path", wake=wake)
    x_v_latest = ctx.bus.latest("x_v")
    pub = ctx.bus.publisher("control_cmds")
    rate = Rate(cfg.control.dt, ctx.clock, NAME, ctx.log)
    last_status = None
    last_cmd = None             # pipeline time of the last command (control.react: the share of a step since)
    while rate.sleep(ctx.stop, wake):
        now = ctx.clock.now()
        path, path_age = path_latest.get_with_age(now)
        x_v, x_v_age = x_v_latest.get_with_age(now)
        first = 1.0 if wake is None or last_cmd is None else min(1.0, (now - last_cmd) / cfg.control.dt)
        last_cmd = now
        try:
            out = controller.update(path, path_age, x_v, x_v_age, first)
        except Exception:                     # a bug here must stop the robot, not the service
            ctx.log.exception("control: update failed; sending stop")
            controller.u_prev[:] = 0.0
            controller.mpc.reset()
            out = ControlOutput(0.0, 0.0, "stop_no_path", "exception")
        if out.status != last_status:
            ctx.log.info("control: %s (path age %.2fs, x_v age %.2fs)", out.status, path_age, x_v_age)
            last_status = out.status
        # provenance (header.inputs): the path and the x_v this command was computed from
        used = {k: float(msg.header.stamp) for k, msg in (("path", path), ("x_v", x_v)) if msg is not None}
        pub.publish(stamp=now, inputs=used, **out.fields())
    # leaving: one explicit stop
    try:
        pub.publish(**ControlOutput(0.0, 0.0, "stop_no_path", "shutdown").fields())
        time.sleep(0.05)
    except Exception:
        pass


def main(argv: list[str] | None = None) -> int:
    return service_main(NAME, run, argv, base_parser(NAME, "Kinematic MPC following the planned path"))
