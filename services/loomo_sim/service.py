"""`python -m services.loomo_sim --scenario FILE [--config FILE] --out RUN_DIR [--bind ADDR] [--base-port N]`

Runs one scenario: serves the Loomo protocol on robot.host:robot.base_port..+5 until the goal is reached, the
scenario's duration_max passes (pipeline time, clock.rate may be > 1) or SIGTERM/SIGINT arrives; then writes
RUN_DIR/truth.json, prints a one-line summary and exits 0.  Exit 2: bad configuration or scenario; 3: a port is
taken.  Deliberately free of Zenoh: a robot speaks only its socket protocol.
"""
from __future__ import annotations

import argparse
import logging
import sys
import threading

from common.clock import Clock
from common.config import ConfigError
from common.runtime import install_stop_handlers, resolve_config_path, setup_logging
from services.loomo_sim.scenario import load_scenario

from .robot import SimRobot
from .truth import write_truth

EXIT_CONFIG = 2
EXIT_PORT = 3


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="python -m services.loomo_sim",
                                description="Simulated Loomo robot (TCP server side of the Loomo protocol).")
    p.add_argument("--scenario", required=True, help="scenario file, or the name of one in scenarios/")
    p.add_argument("--config", help="base configuration (default: $PILLARS_CONFIG or common/pillars.yaml); "
                                    "the scenario's overrides are merged on top")
    p.add_argument("--out", required=True, help="run directory; truth.json is written there")
    p.add_argument("--bind", "--host", dest="bind", metavar="ADDR",
                   help="address the six servers bind, e.g. 0.0.0.0 (default: robot.host)")
    p.add_argument("--base-port", type=int, help="first protocol port (overrides robot.base_port)")
    p.add_argument("--endless", action="store_true",
                   help="keep serving after goal or timeout until SIGTERM/SIGINT (pillars up)")
    p.add_argument("--log-level", default="INFO")
    return p


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    setup_logging(args.log_level)
    log = logging.getLogger("loomo_sim")
    try:
        scenario = load_scenario(args.scenario)
        cfg = scenario.pipeline_config(resolve_config_path(args.config))
    except ConfigError as e:
        print(f"loomo_sim: {e}", file=sys.stderr)
        return EXIT_CONFIG

    stop = threading.Event()
    install_stop_handlers(stop)

    robot = SimRobot(scenario, cfg, Clock.from_config(cfg.clock), log, host=args.bind, base_port=args.base_port)
    try:
        robot.open()
    except OSError as e:
        print(f"loomo_sim: {e}", file=sys.stderr)
        return EXIT_PORT
    log.info("scenario %s (seed %d): %d objects, %d persons, goal %s, duration_max %.0f s, clock rate %.2f",
             scenario.name, scenario.seed, len(scenario.objects), len(scenario.persons), tuple(cfg.planning.goal),
             scenario.duration_max, cfg.clock.rate)
    try:
        outcome = robot.run(stop, endless=args.endless)
    finally:
        robot.close()
    result = robot.truth()
    path = write_truth(args.out, result)
    print(f"loomo_sim: scenario={scenario.name} outcome={outcome} duration={result.duration:.2f}s "
          f"path_length={result.path_length:.2f}m goal_distance={result.final_goal_distance:.2f}m "
          f"collisions={result.n_collisions} truth={path}", flush=True)
    return 0
