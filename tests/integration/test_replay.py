"""pillars replay: each pillar replayed against the reference recordings with zero differences; a changed
planner constant fails with a readable diff; republishing on the bus; a fresh `pillars run --record`."""
from pathlib import Path

import pytest

from common.bus import Bus, open_client
from common.clock import Clock
from pillars.system.record import read_recording
from pillars.tools.replay import replay_service, republish

pytestmark = pytest.mark.integration

DATA = Path(__file__).resolve().parents[1] / "data"
STATIC = DATA / "static_objects.mcap"          # pillars run scenarios/static_objects.yaml --rate 2 --record
PERSON = DATA / "person.mcap"                  # scenarios/person.yaml (Prediction on)
CAMERA = DATA / "static_objects_camera.mcap"   # camera + bboxes only


@pytest.mark.parametrize("recording, service, outputs", [
    (CAMERA, "perception", {"bboxes"}),
    (STATIC, "estimation", {"x_v", "map_obj"}),
    (PERSON, "prediction", {"t_obj"}),
    (STATIC, "planning", {"path"}),
    (PERSON, "planning", {"path"}),
    (STATIC, "control", {"control_cmds"}),
])
def test_pillar_replays_with_zero_differences(recording, service, outputs, tmp_path):
    res = replay_service(recording, service, work_dir=tmp_path)
    assert res.ok, res.report()
    assert set(res.topics) == outputs
    for t in res.topics.values():
        assert t.recorded >= 20 and t.replayed == t.recorded == t.compared and t.different == 0
    assert res.inputs_fed > 100


def test_changed_planner_constant_fails_with_a_readable_diff(tmp_path):
    res = replay_service(STATIC, "planning", sets=["planning.psi_max=0.6"], work_dir=tmp_path)
    assert not res.ok and res.differences > 0
    text = res.report()
    import re
    assert re.search(r"path: recorded (\d+), replayed \1\b", text)
    assert "points[" in text and "recorded" in text and "replayed" in text and "Δ" in text
    assert text.rstrip().endswith("difference(s)")


def test_cli_exit_status(tmp_path):
    from pillars.cli import main
    assert main(["replay", str(CAMERA), "--service", "perception", "--diff", str(tmp_path / "d.txt")]) == 0
    assert "RESULT: identical" in (tmp_path / "d.txt").read_text()


def test_republish_on_the_bus(router_endpoint):
    ep = router_endpoint
    bus = Bus(open_client(ep, None), "loomo", "listener", Clock())
    got = []
    bus.subscribe("path", got.append)
    try:
        n = republish(STATIC, ep, rate=50.0, names=["path"])
    finally:
        import time
        time.sleep(0.3)
        bus.close()
    assert n == len(read_recording(STATIC).of("path")) == len(got)
    assert [p.header.seq for p in got] == sorted(p.header.seq for p in got)


def test_recorded_run_replays_planning_and_control(tmp_path):
    from pillars.system.run import run_scenario
    rec = tmp_path / "run.mcap"
    res = run_scenario("scenarios/static_objects.yaml", tmp_path / "run", rate=2.0, record=rec,
                       record_keys=["p_obj", "x_imu", "x_v", "map_obj", "t_obj", "path", "control_cmds"])
    assert res.outcome in ("goal_reached", "timeout")    # what is tested is the recording, not the drive
    r = read_recording(rec)
    assert r.complete and r.counts()["path"] > 10 and "planning:" in r.config_yaml
    for service in ("planning", "control"):
        out = replay_service(rec, service, work_dir=tmp_path / service)
        # A fresh recording can hold an input that raced its tick by a few ms; the plan names every input it used
        # and the replay pins them (pillars/tools/replay/entries.py): 0 differences in 8 fresh recordings since
        # (before: a plan with the map before its own, 2 races in a CI run of 33 plans).  At most one message
        # differs here (and the kept plans that carry its difference on), as a margin for a race not yet seen.
        different = sum(t.different - t.carried for t in out.topics.values())
        assert out.error == "" and different <= 1, out.report()
        assert all(t.replayed == t.recorded for t in out.topics.values()), out.report()
