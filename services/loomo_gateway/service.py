"""`python -m services.loomo_gateway [--config FILE] [--connect ENDPOINT] [--robot HOST] [--log-level L]`

The robot address is --robot, else $PILLARS_ROBOT_HOST, else robot.host; its ports are robot.base_port..+5.
The loop ticks every gateway.command_period (pipeline time): an empty box frame for an image that waited too
long, and the robot cycle's command when it is due there (gateway.py: one per robot cycle, most at the answer
of the cycle's box exchange, on the protocol client's thread); everything else runs on the protocol clients'
and Zenoh's threads.  On SIGTERM/SIGINT it sends (0, 0) to the robot, then closes.
"""
from __future__ import annotations

from common.clock import Rate
from common.runtime import ServiceContext, base_parser, resolve_robot_host, service_main

from .gateway import LoomoGateway

NAME = "loomo_gateway"


def robot_host(ctx: ServiceContext) -> str:
    return resolve_robot_host(getattr(ctx.args, "robot", None), ctx.cfg)


def run(ctx: ServiceContext) -> None:
    gw = LoomoGateway(ctx.cfg, robot_host(ctx), ctx.bus, ctx.clock, ctx.log)
    ctx.extra["gateway"] = gw
    gw.start()
    rate = Rate(ctx.cfg.gateway.command_period, ctx.clock, f"{NAME}.commands", ctx.log)
    try:
        while rate.sleep(ctx.stop):
            gw.tick()
    finally:
        gw.shutdown()


def build_parser():
    p = base_parser(NAME, "Bridge between a Loomo (or the simulated Loomo) and the Zenoh pipeline.")
    p.add_argument("--robot", help="robot address (default: $PILLARS_ROBOT_HOST or robot.host)")
    return p


def main(argv: list[str] | None = None) -> int:
    return service_main(NAME, run, argv, build_parser())
