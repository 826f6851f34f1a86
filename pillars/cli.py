"""`pillars`: the command-line tool of the pipeline."""
from __future__ import annotations

import argparse
import sys
from pathlib import Path

from common.config import ConfigError
from pillars.study import bench, experiment
from pillars.study.perception import commands as perception_commands
from pillars.study.prediction import commands as prediction_commands
from pillars.system import access, record
from pillars.system.launcher import RESTART_POLICIES
from pillars.tools import replay, topics, trace, view


def _cmd_up(a) -> int:
    from pillars.system.run import check_external, up
    try:
        check_external(a.external)
    except ValueError as e:
        print(f"pillars up: {e}", file=sys.stderr)
        return 2
    return up(a.config, robot_host=a.robot, scenario=a.scenario, restart=a.restart, external=tuple(a.external))


def _cmd_config(a) -> int:
    """The configuration a process of `pillars up` / `pillars run` gets: the base file with the scenario's
    overrides merged on top (what an external process is started with)."""
    from common.config import dump_config, load_config
    from services.loomo_sim.scenario import load_scenario
    try:
        cfg = load_scenario(a.scenario).pipeline_config(a.config) if a.scenario else load_config(a.config)
    except ConfigError as e:
        print(f"pillars config: {e}", file=sys.stderr)
        return 2
    text = dump_config(cfg)
    if a.out:
        Path(a.out).write_text(text)
        print(a.out)
    else:
        print(text, end="")
    return 0


# `pillars run` exit codes by outcome (pillars.system.artifacts.RunSummary); 2 is a bad configuration or scenario
RUN_EXIT = {"goal_reached": 0, "failed": 1, "blocked": 3, "timeout": 4, "interrupted": 4}
RUN_EXIT_HELP = ("exit codes: 0 goal reached without collision; 1 failed (any collision, or the run broke); "
                 "2 bad configuration or scenario; 3 blocked (no path, robot stopped); 4 timeout or interrupted")


def _cmd_run(a) -> int:
    from common.runtime import setup_logging
    from pillars.study.figures import plot_run     # matplotlib only for this command
    from pillars.system.run import run_scenario
    setup_logging("WARNING")
    res = run_scenario(a.scenario, Path(a.out) if a.out else None, rate=a.rate, config_path=a.config,
                       echo=a.verbose, record=a.record, record_keys=a.record_keys or None, figure=plot_run,
                       restart=a.restart, external=tuple(a.external))
    print(res.summary())
    return RUN_EXIT[res.outcome]


def _cmd_schema(a) -> int:
    from common import schema
    if a.write:
        for p in schema.write_all():
            print(p)
        return 0
    bad = schema.stale()
    if bad:
        print("out of date (run `pillars schema --write`): " + ", ".join(bad))
        return 1
    print("schemas up to date")
    return 0


def _cmd_compose(a) -> int:
    from pillars.system import compose
    return compose.main(["--check"] if a.check else [])


def _cmd_topics_table(a) -> int:
    from common.runtime import resolve_config
    from common.topics import TOPICS
    cfg = resolve_config(a.config)
    print(f"{'N':>2}  {'key':<20} {'model':<12} {'Hz':>6}  publisher -> subscribers")
    for t in TOPICS.values():
        print(f"{t.n:>2}  {t.key(cfg.namespace):<20} {t.model.__name__:<12} {t.nominal_hz:>6.2f}  "
              f"{t.publisher} -> {', '.join(t.subscribers)}")
    return 0


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="pillars", description="Pillars: modular autonomous-driving pipeline over Zenoh")
    sub = p.add_subparsers(dest="cmd", required=True)

    s = sub.add_parser("up", help="start router, (simulated) Loomo, gateway and pillars until Ctrl-C")
    s.add_argument("--config", help="configuration file")
    s.add_argument("--robot", metavar="HOST", help="drive a real Loomo at HOST instead of the simulator")
    s.add_argument("--scenario", default="static_objects", help="world of the simulated Loomo")
    s.add_argument("--restart", choices=RESTART_POLICIES, default="unless-stopped",
                   help="restart policy for a process that exits (as compose's; default unless-stopped)")
    s.add_argument("--external", action="append", default=[], metavar="PROCESS",
                   help="do not start this gateway or pillar (you start it, e.g. in another language, against "
                        "the printed configuration file and router); repeatable")
    s.set_defaults(fn=_cmd_up)

    s = sub.add_parser("config", help="print the configuration the processes get (base file + the scenario's "
                                      "overrides), for a process started by hand")
    s.add_argument("--config", help="base configuration file (default: $PILLARS_CONFIG or common/pillars.yaml)")
    s.add_argument("--scenario", help="merge this scenario's overrides (a file, or a name in scenarios/)")
    s.add_argument("--out", help="write it to this file instead of printing it")
    s.set_defaults(fn=_cmd_config)

    s = sub.add_parser("run", help="run one scenario headless to its end and report the outcome",
                       epilog=RUN_EXIT_HELP)
    s.add_argument("scenario", help="scenario file (or the name of one in scenarios/)")
    s.add_argument("--config", help="base configuration file")
    s.add_argument("--out", help="run folder (default runs/<scenario>-<time>)")
    s.add_argument("--rate", type=float, default=1.0, help="simulation clock speed-up (default 1 = real time)")
    s.add_argument("-v", "--verbose", action="store_true", help="echo every process's log")
    s.add_argument("--record", metavar="FILE", help="record into FILE instead of RUN_DIR/run.mcap (see pillars record)")
    s.add_argument("--record-keys", nargs="+", metavar="KEY",
                   help="Table 1 names to record (default: all but camera)")
    s.add_argument("--restart", choices=RESTART_POLICIES, default="on-failure",
                   help="restart policy for a gateway or pillar that exits mid-run (default on-failure; "
                        "restarts are counted in summary.json)")
    s.add_argument("--external", action="append", default=[], metavar="PROCESS",
                   help="do not start this gateway or pillar (someone else runs it); repeatable")
    s.set_defaults(fn=_cmd_run)

    s = sub.add_parser("schema", help="check (or --write) the JSON Schemas under schemas/")
    s.add_argument("--write", action="store_true")
    s.set_defaults(fn=_cmd_schema)

    s = sub.add_parser("compose", help="write compose.yaml and compose.robot.yaml from the process table (--check: verify)")
    s.add_argument("--check", action="store_true")
    s.set_defaults(fn=_cmd_compose)

    s = sub.add_parser("table", help="print the topic table")
    s.add_argument("--config")
    s.set_defaults(fn=_cmd_topics_table)

    # Further commands live beside the code they drive; each module has register(subparsers).  Plain imports:
    # a broken or missing module is an error here, never a command that silently vanishes.
    for module in (bench, record, replay, topics, trace, view, experiment, access):
        module.register(sub)
    # learned models: `pillars train NAME`, `pillars eval NAME` (perception, prediction)
    s = sub.add_parser("train", help="train a learned model reproducibly (weights + provenance)")
    t = s.add_subparsers(dest="train", required=True)
    perception_commands.add_train_parser(t)
    prediction_commands.add_train_parser(t)
    s = sub.add_parser("eval", help="evaluate a learned model against the classical methods")
    e = s.add_subparsers(dest="eval", required=True)
    perception_commands.add_eval_parser(e)
    prediction_commands.add_eval_parser(e)
    return p


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    try:
        return args.fn(args)
    except ConfigError as e:
        print(f"pillars: {e}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    raise SystemExit(main())
