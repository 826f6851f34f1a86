"""Issue 12 case 6 end to end: a process with credentials floods every key while the robot drives.

The flooder (pillars.study.bench.flood) puts random bytes on all ten keys as fast as it can, with Zenoh's default
congestion control, using perception's own password: the worst the access control lets in.  The router refuses
the nine keys perception does not publish; bboxes reaches the gateway, which must drop what it cannot decode
without missing the real detections or a command period.  Before the bounded queues and the access control, a
default-setting flood stopped the robot for 0.3-1.0 s at a time."""
import pytest

from pillars.study.bench.flood import FLOOD_RE
from pillars.system.processes import ProcessSpec
from pillars.system.run import run_scenario

pytestmark = pytest.mark.integration


def test_a_flood_from_a_process_with_credentials_neither_stops_nor_blinds_the_robot(tmp_path):
    flood = ProcessSpec("flood", "pillars.study.bench.flood", "tool")
    res = run_scenario("scenarios/static_objects.yaml", tmp_path / "run", rate=1.0,
                       side_processes=[(flood, ["--config", "{config}", "--user", "perception"])])
    logs = res.run_dir / "logs"
    flood_log = (logs / "flood.log").read_text()
    m = FLOOD_RE.search(flood_log)
    assert m, flood_log
    assert int(m.group(1)) > 20_000 and float(m.group(2)) > 10.0, flood_log       # it really flooded
    gateway = (logs / "loomo_gateway.log").read_text()
    assert "dropped malformed bboxes payload" in gateway                        # its own key got through
    # no command gap reached the robot's watchdog (robot.command_timeout 0.5 s < gateway.command_deadline)
    assert res.truth.stats["cmd_timeouts"] == 0, res.truth.stats
    assert res.died == [] and res.summary_data.restarts == {}
    assert res.collisions == 0
    assert res.outcome == "goal_reached"
