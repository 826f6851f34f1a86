"""Issue 13: a pillar replaced from outside.  `run_scenario(external=("control",))` (`pillars run/up --external
control`) starts everything but control; a controller written only from docs/ and schemas/
(tests/external/minimal_controller.py: no import from the project) stands in for it as its own process, and
drives the simulated (lock-step) Loomo to the goal."""
import ast
from pathlib import Path

import pytest

from pillars.system.processes import ProcessSpec
from pillars.system.record import read_recording
from pillars.system.run import run_scenario

pytestmark = pytest.mark.integration
CONTROLLER = Path(__file__).resolve().parents[1] / "external" / "minimal_controller.py"
PROJECT_PACKAGES = {"common", "services", "pillars", "tests"}


def test_the_minimal_controller_imports_nothing_of_the_project():
    tree = ast.parse(CONTROLLER.read_text())
    roots = {(n.module or "").split(".")[0] for n in ast.walk(tree) if isinstance(n, ast.ImportFrom)}
    roots |= {a.name.split(".")[0] for n in ast.walk(tree) if isinstance(n, ast.Import) for a in n.names}
    assert roots and not roots & PROJECT_PACKAGES, roots


def test_an_external_controller_written_from_the_docs_drives_the_robot_to_the_goal(tmp_path):
    ext = ProcessSpec("minimal_controller", "tests.external.minimal_controller", "tool")
    res = run_scenario("scenarios/static_objects.yaml", tmp_path / "run", rate=2.0, external=("control",),
                       side_processes=[(ext, ["--config", "{config}"])])
    logs = res.run_dir / "logs"
    assert not (logs / "control.log").exists()                     # the project's control never started
    assert res.outcome == "goal_reached", (logs / "minimal_controller.log").read_text()[-3000:]
    assert res.collisions == 0
    cmds = read_recording(res.run_dir / "run.mcap").of("control_cmds")
    assert len(cmds) > 40 and all(c.msg["header"]["source"] == "control" for c in cmds)
    assert {c.msg["solver_status"] for c in cmds} <= {"pure_pursuit", "shutdown"}
    moving = [c for c in cmds if c.msg["status"] == "ok" and c.msg["v"] > 0.05]
    assert len(moving) > 20                                         # it drove on its commands
