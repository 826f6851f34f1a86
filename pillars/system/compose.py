"""compose.yaml and compose.robot.yaml generated from the process table (`pillars compose`), so `pillars up`
and Docker Compose describe the same stack.  tests/unit/test_compose.py checks the committed files are up to
date, validates them with the real Compose binary and checks every command in them exists.

* compose.yaml: `docker compose up` runs router, simulated Loomo, gateway and the enabled pillars of the
  default stack configuration (the simulated world's configuration, as `pillars up` runs it), one container
  each, from one image (Dockerfile).  A pillar the configuration disables (Prediction by default, paper §3)
  sits in a profile of its own name and is only started with `--profile NAME` (turn it on in the
  configuration too, or it has no consumer).
* compose.robot.yaml: an override that drops the simulator and points the gateway at a real Loomo:
  `LOOMO_HOST=<robot address> docker compose -f compose.yaml -f compose.robot.yaml up`.

Every container gets the router endpoint from PILLARS_ROUTER (common.env), its own Zenoh credentials only (one
file of ./credentials, written by `pillars credentials --out credentials`, mounted read-only at PILLARS_CREDENTIALS;
the router gets the dictionary and enforces pillars.system.access), a state directory (PILLARS_STATE_DIR, in
the container: kept over its restarts, gone with `docker compose down`), restarts unless stopped and has
a real liveness check (pillars.system.health): the router must answer a Zenoh session, each pillar and the gateway
must hold its liveliness token, and the simulated Loomo must listen on its command port.
"""
from __future__ import annotations

import argparse
import copy
from pathlib import Path

import yaml

from common.config import PillarsConfig, load_config
from pillars.system.access import CRED_SUFFIX, DICTIONARY, OBSERVER, ROUTER_USER
from pillars.system.processes import PROCESSES, ProcessSpec
from services.loomo_sim.scenario import load_scenario

ROOT = Path(__file__).resolve().parents[2]
COMPOSE_PATH = ROOT / "compose.yaml"
ROBOT_OVERRIDE_PATH = ROOT / "compose.robot.yaml"

ROUTER_PORT = 7447
ROUTER = f"tcp/router:{ROUTER_PORT}"
ROUTER_LISTEN = f"tcp/0.0.0.0:{ROUTER_PORT}"
SIM_SCENARIO = "scenarios/static_objects.yaml"      # the world `docker compose up` drives in
SIM_HOST = "loomo_sim"                              # the simulator's service name = its host name
ROBOT_HOST_VAR = "LOOMO_HOST"                       # compose variable: the real Loomo's address
IMAGE = "pillars:latest"
STATE_DIR = "/tmp/pillars-state"                    # PILLARS_STATE_DIR in every pillar's container
CREDENTIALS_HOST = "./credentials"                  # `pillars credentials --out credentials` before `up`
CREDENTIALS_DIR = "/run/pillars/credentials"        # PILLARS_CREDENTIALS in every container
HEALTH = {"interval": "10s", "timeout": "5s", "retries": 3, "start_period": "30s"}


class _Override(dict):
    """A mapping written with Compose's `!override` tag: it replaces the base file's value, not merges."""


class _Dumper(yaml.SafeDumper):
    pass


_Dumper.add_representer(_Override, lambda d, data: d.represent_mapping("!override", dict(data)))


class _Loader(yaml.SafeLoader):
    pass


_Loader.add_constructor("!override", lambda loader, node: _Override(loader.construct_mapping(node, deep=True)))


def load(path: Path) -> dict:
    """Read a compose file written here (knows Compose's `!override` tag)."""
    return yaml.load(Path(path).read_text(), Loader=_Loader)


def stack_config() -> PillarsConfig:
    """The configuration the containers run with: the image's default file.  It must be the simulated
    world's configuration too (the simulator merges its scenario on top), or the pillars would plan for
    another goal than the simulator judges; `pillars up` has no such problem (it writes one file for all)."""
    cfg = load_config()
    sim_cfg = load_scenario(ROOT / SIM_SCENARIO).pipeline_config()
    if sim_cfg != cfg:
        raise ValueError(f"{SIM_SCENARIO} changes the pipeline configuration; the containers run the default "
                         "configuration, so make the scenario agree with common/pillars.yaml")
    return cfg


def _python(module: str, *args: str) -> list[str]:
    return ["python", "-m", module, *args]


def _healthcheck(*cmd: str) -> dict:
    return {"test": ["CMD", *cmd], **HEALTH}


def _secrets(*files: str) -> list[dict]:
    """Read-only bind mounts of single credential files; a missing file stops `docker compose up` with an error
    (never an empty directory created in its place)."""
    return [{"type": "bind", "source": f"{CREDENTIALS_HOST}/{f}", "target": f"{CREDENTIALS_DIR}/{f}",
             "read_only": True, "bind": {"create_host_path": False}} for f in files]


def _service(p: ProcessSpec, cfg: PillarsConfig) -> dict:
    svc: dict = {"build": ".", "image": IMAGE, "restart": "unless-stopped"}
    if p.role == "router":
        svc["command"] = _python(p.module, "--listen", ROUTER_LISTEN)
        # published on this host's loopback only; a stack spread over several hosts publishes it on the
        # interface they share (and keeps the credentials)
        svc["ports"] = [f"127.0.0.1:{ROUTER_PORT}:{ROUTER_PORT}"]
        svc["environment"] = {"PILLARS_CREDENTIALS": CREDENTIALS_DIR}
        # its dictionary, its own pair, and the observer's for its health check
        svc["volumes"] = _secrets(DICTIONARY, f"{ROUTER_USER}{CRED_SUFFIX}", f"{OBSERVER}{CRED_SUFFIX}")
        svc["healthcheck"] = _healthcheck(*_python("pillars.system.health", "--router", "--connect",
                                                   f"tcp/127.0.0.1:{ROUTER_PORT}", "--quiet"))
        return svc
    if p.role == "robot":
        svc["command"] = _python(p.module, "--scenario", SIM_SCENARIO, "--bind", "0.0.0.0", "--out", "/tmp/run",
                                 "--endless")
        # never connect to a protocol port to probe it: the robot serves one client per port
        svc["healthcheck"] = _healthcheck(*_python("pillars.system.health", "--listening", str(cfg.robot.base_port),
                                                   "--quiet"))
        return svc
    svc["command"] = _python(p.module)
    # in the container's own filesystem: it survives the restart policy's restarts, not `docker compose down`
    svc["environment"] = {"PILLARS_ROUTER": ROUTER, "PILLARS_STATE_DIR": STATE_DIR,
                          "PILLARS_CREDENTIALS": CREDENTIALS_DIR}
    svc["volumes"] = _secrets(f"{p.name}{CRED_SUFFIX}")        # its own credentials only
    svc["depends_on"] = {"router": {"condition": "service_healthy"}}
    if p.role == "gateway":
        svc["environment"]["PILLARS_ROBOT_HOST"] = SIM_HOST
        svc["depends_on"][SIM_HOST] = {"condition": "service_healthy"}
    if not p.enabled(cfg):
        svc["profiles"] = [p.name]
    svc["healthcheck"] = _healthcheck(*_python("pillars.system.health", p.name, "--quiet"))
    return svc


def compose_dict() -> dict:
    cfg = stack_config()
    return {"name": "pillars", "services": {p.name: copy.deepcopy(_service(p, cfg)) for p in PROCESSES}}


def robot_override_dict() -> dict:
    gateway = next(p for p in PROCESSES if p.role == "gateway")
    robot = next(p for p in PROCESSES if p.role == "robot")
    return {"services": {
        # a profile nobody names: the simulator is never started with this override
        robot.name: {"profiles": ["simulator"]},
        gateway.name: {
            "environment": {"PILLARS_ROBOT_HOST": f"${{{ROBOT_HOST_VAR}:?set {ROBOT_HOST_VAR} to the Loomo's address}}"},
            "depends_on": _Override(router={"condition": "service_healthy"}),
        },
    }}


def _dump(doc: dict) -> str:
    return yaml.dump(doc, Dumper=_Dumper, sort_keys=False)


def render() -> str:
    return ("# Generated by `pillars compose` from pillars/system/processes.py; do not edit by hand.\n"
            "# `docker compose up` runs the whole stack on the simulated Loomo;\n"
            f"# `{ROBOT_HOST_VAR}=<robot address> docker compose -f compose.yaml -f compose.robot.yaml up` "
            "drives a real Loomo.\n"
            + _dump(compose_dict()))


def render_robot_override() -> str:
    return ("# Generated by `pillars compose` from pillars/system/processes.py; do not edit by hand.\n"
            "# Real Loomo instead of the simulator:\n"
            f"#   {ROBOT_HOST_VAR}=<robot address> docker compose -f compose.yaml -f compose.robot.yaml up\n"
            + _dump(robot_override_dict()))


def rendered() -> dict[Path, str]:
    return {COMPOSE_PATH: render(), ROBOT_OVERRIDE_PATH: render_robot_override()}


def stale() -> list[str]:
    """Generated files that are missing or differ from what the process table gives."""
    return [p.name for p, text in rendered().items() if not p.exists() or p.read_text() != text]


def write_all() -> list[Path]:
    out = []
    for p, text in rendered().items():
        p.write_text(text)
        out.append(p)
    return out


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m pillars.system.compose", description="write (or --check) "
                                 "compose.yaml and compose.robot.yaml from the process table")
    ap.add_argument("--check", action="store_true")
    a = ap.parse_args(argv)
    if a.check:
        bad = stale()
        if bad:
            print(f"out of date (run `pillars compose`): {', '.join(bad)}")
            return 1
        print("compose files up to date")
        return 0
    for p in write_all():
        print(p)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
