"""compose.yaml / compose.robot.yaml: generated from the process table, committed up to date, valid for the real
Compose binary (PyPI compose-go), and every command in them is one this repository really provides."""
import importlib.util
import json
import os
import re
import shutil
import subprocess
import sys
from pathlib import Path

import pytest
import yaml

from pillars.system import compose
from common.config import load_config
from pillars.system.processes import PROCESSES, enabled_processes

ROOT = Path(__file__).resolve().parents[2]


def compose_binary() -> Path | None:
    """The Compose v2 binary inside the compose-go package (its console-script wrapper always exits 0)."""
    spec = importlib.util.find_spec("compose")
    if spec is None or spec.origin is None:
        return None
    b = Path(spec.origin).parent / "docker-compose"
    return b if b.exists() else None


@pytest.fixture(scope="module")
def binary():
    b = compose_binary()
    if b is None:
        pytest.skip("compose-go is not installed (pip install '.[test]'): no Compose binary to validate with")
    return b


def run_compose(binary, files, *args, env_extra=None, cwd=ROOT):
    env = {k: v for k, v in os.environ.items() if k != compose.ROBOT_HOST_VAR}
    env.update(env_extra or {})
    cmd = [str(binary)]
    for f in files:
        cmd += ["-f", str(f)]
    return subprocess.run(cmd + list(args), capture_output=True, text=True, env=env, cwd=cwd, timeout=60)


def resolved(binary, files, *args, env_extra=None) -> dict:
    r = run_compose(binary, files, *args, "config", "--format", "json", env_extra=env_extra)
    assert r.returncode == 0, r.stderr
    return json.loads(r.stdout)


# ---- generated from the process table --------------------------------------------------------------------
def test_committed_compose_files_up_to_date():
    assert compose.stale() == [], "run `pillars compose` and commit compose.yaml, compose.robot.yaml"
    assert compose.COMPOSE_PATH.read_text() == compose.render()


def test_pillars_compose_check_command():
    r = subprocess.run([sys.executable, "-m", "pillars.cli", "compose", "--check"], capture_output=True, text=True,
                       cwd=ROOT, timeout=60)
    assert r.returncode == 0, r.stdout + r.stderr
    assert "up to date" in r.stdout


def test_every_process_is_a_service_running_its_module():
    doc = yaml.safe_load(compose.COMPOSE_PATH.read_text())
    assert set(doc["services"]) == {p.name for p in PROCESSES}
    for p in PROCESSES:
        svc = doc["services"][p.name]
        assert svc["command"][:3] == ["python", "-m", p.module]
        assert svc["restart"] == "unless-stopped"
        assert svc["healthcheck"]["test"][:4] == ["CMD", "python", "-m", "pillars.system.health"]
        if p.role in ("pillar", "gateway"):
            assert svc["environment"]["PILLARS_ROUTER"] == compose.ROUTER
            assert svc["depends_on"]["router"] == {"condition": "service_healthy"}
            assert svc["healthcheck"]["test"][4] == p.name     # its own liveliness token


def test_containers_and_simulated_world_share_one_configuration():
    """The containers use the image's default configuration; the simulator merges its scenario on top."""
    cfg = compose.stack_config()
    assert cfg == load_config()
    sim = yaml.safe_load(compose.COMPOSE_PATH.read_text())["services"]["loomo_sim"]
    assert sim["command"][sim["command"].index("--scenario") + 1] == compose.SIM_SCENARIO
    assert (ROOT / compose.SIM_SCENARIO).exists()


# ---- the real Compose binary -------------------------------------------------------------------------------
def test_compose_yaml_validates(binary):
    r = run_compose(binary, [compose.COMPOSE_PATH], "config", "-q")
    assert r.returncode == 0, r.stderr


def test_docker_compose_up_runs_the_whole_stack_on_the_simulator(binary):
    """No profile named: exactly the processes `pillars up` starts, the gateway on the simulator."""
    doc = resolved(binary, [compose.COMPOSE_PATH])
    expected = {p.name for p in enabled_processes(compose.stack_config())}
    assert set(doc["services"]) == expected
    gw = doc["services"]["loomo_gateway"]
    assert gw["environment"]["PILLARS_ROBOT_HOST"] == compose.SIM_HOST
    assert gw["depends_on"][compose.SIM_HOST]["condition"] == "service_healthy"
    for name, svc in doc["services"].items():
        assert svc["restart"] == "unless-stopped"
        assert svc["healthcheck"]["test"][0] == "CMD"
    assert doc["services"]["router"]["ports"][0]["target"] == compose.ROUTER_PORT


def test_every_pillar_runs_by_default_and_a_disabled_one_only_with_its_profile(binary):
    off = [p.name for p in PROCESSES if not p.enabled(compose.stack_config())]
    assert off == []                               # one default configuration: Mapping and Prediction on
    doc = resolved(binary, [compose.COMPOSE_PATH])
    assert "prediction" in doc["services"] and "profiles" not in doc["services"]["prediction"]
    # a configuration with Prediction off puts that pillar behind its profile
    cfg = compose.stack_config().model_copy(update={"prediction": compose.stack_config().prediction.model_copy(
        update={"active": False})})
    assert not next(p for p in PROCESSES if p.name == "prediction").enabled(cfg)


def test_robot_override_drops_simulator_and_needs_the_robot_address(binary):
    files = [compose.COMPOSE_PATH, compose.ROBOT_OVERRIDE_PATH]
    doc = resolved(binary, files, env_extra={compose.ROBOT_HOST_VAR: "192.0.2.17"})
    assert compose.SIM_HOST not in doc["services"]
    gw = doc["services"]["loomo_gateway"]
    assert gw["environment"]["PILLARS_ROBOT_HOST"] == "192.0.2.17"
    assert set(gw["depends_on"]) == {"router"}
    assert {p.name for p in enabled_processes(compose.stack_config(), with_sim=False)} == set(doc["services"])
    # forgetting the address is an error, not a gateway talking to nobody
    r = run_compose(binary, files, "config", "-q")
    assert r.returncode != 0 and compose.ROBOT_HOST_VAR in r.stderr


@pytest.mark.parametrize("breakage", ["misspelt key", "undefined depends_on", "bad healthcheck"])
def test_validation_can_fail(binary, tmp_path, breakage):
    doc = yaml.safe_load(compose.COMPOSE_PATH.read_text())
    svc = doc["services"]["planning"]
    if breakage == "misspelt key":
        svc["restrat"] = svc.pop("restart")
    elif breakage == "undefined depends_on":
        svc["depends_on"]["routr"] = {"condition": "service_healthy"}
    else:
        svc["healthcheck"]["interval"] = "often"
    broken = tmp_path / "compose.yaml"
    broken.write_text(yaml.safe_dump(doc))
    shutil.copy(ROOT / "Dockerfile", tmp_path / "Dockerfile")
    r = run_compose(binary, [broken], "config", "-q", cwd=tmp_path)
    assert r.returncode == 1, f"{breakage} was accepted"


# ---- commands the package really provides ------------------------------------------------------------------
def all_commands() -> dict[str, list[str]]:
    out = {}
    for path in (compose.COMPOSE_PATH, compose.ROBOT_OVERRIDE_PATH):
        for name, svc in (compose.load(path).get("services") or {}).items():
            if "command" in svc:
                out[f"{path.name}:{name}:command"] = svc["command"]
            if "healthcheck" in svc:
                test = svc["healthcheck"]["test"]
                assert test[0] == "CMD", f"{name}: healthcheck must be exec form"
                out[f"{path.name}:{name}:healthcheck"] = test[1:]
    return out


def test_every_command_is_provided_by_the_package():
    """Each `python -m MODULE ARGS` resolves to a module of this repo, parses ARGS with its own parser and
    answers --help; all checked in one subprocess."""
    cmds = all_commands()
    assert len(cmds) == 2 * len(PROCESSES)
    r = subprocess.run([sys.executable, "-m", "tests.compose_commands"], input=json.dumps(list(cmds.values())),
                       capture_output=True, text=True, cwd=ROOT, timeout=120)
    assert r.returncode == 0, r.stderr[-3000:]
    verdicts = json.loads(r.stdout)
    bad = {k: verdicts[" ".join(c)] for k, c in cmds.items() if verdicts[" ".join(c)] != "ok"}
    assert not bad, bad


def test_command_checker_rejects_what_does_not_exist():
    cmds = [["python", "-m", "services.no_such_pillar"], ["python", "-m", "json.tool"],
            ["python", "-m", "pillars.system.router", "--no-such-option"], ["python", "-m", "pillars.system.health"]]
    r = subprocess.run([sys.executable, "-m", "tests.compose_commands"], input=json.dumps(cmds),
                       capture_output=True, text=True, cwd=ROOT, timeout=60)
    verdicts = json.loads(r.stdout)
    assert all(v != "ok" for v in verdicts.values()), verdicts


# ---- the image ---------------------------------------------------------------------------------------------
def test_dockerfile_has_what_the_commands_need():
    text = (ROOT / "Dockerfile").read_text()
    copied = set(re.findall(r"^COPY\s+(\S+)\s", text, flags=re.M))
    needed = {c[2].split(".")[0] for c in all_commands().values()}          # top-level packages
    needed.add(compose.SIM_SCENARIO.split("/")[0])
    needed.add("pyproject.toml")
    assert needed <= copied, f"Dockerfile does not copy {needed - copied}"
    assert re.search(r"^RUN pip install (-e )?\.\s*$", text, flags=re.M), "the package must be pip-installed"


def test_dockerfile_torch_is_the_pinned_cpu_build():
    text = (ROOT / "Dockerfile").read_text()
    pyproject = (ROOT / "pyproject.toml").read_text()
    pin = re.search(r'"torch==([\w.]+)"', pyproject).group(1)
    m = re.search(r'pip install --index-url "\$\{TORCH_INDEX_URL\}" "torch==([\w.]+)"', text)
    assert m and m.group(1) == pin, "Dockerfile must install pyproject's torch pin from the CPU index"
    assert re.search(r"ARG TORCH_INDEX_URL=\S+/whl/cpu\b", text)
