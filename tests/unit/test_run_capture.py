"""The one capture of a run: the recorder keeps the processes' @stats apart from Table 1, the series and the
summary are typed and read back from the run folder, a missing or malformed file is named."""
import time

import pytest

from common.bus import Bus, open_client
from common.clock import Clock, Rate
from common.runtime import StatsPublisher
from pillars.system.artifacts import LoopCounters, RunFileError, RunSeries, RunSummary, load_series, load_summary
from pillars.system.record import Recorder, read_recording, trim


def test_recorder_keeps_the_final_stats_apart_and_the_series_decodes(router_endpoint, tmp_path):
    rec_session = open_client(router_endpoint, None)
    out = tmp_path / "run" / "run.mcap"
    rec = Recorder(rec_session, out, "loomo", Clock(), ["x_v", "path"])
    clock = Clock()
    bus = Bus(open_client(router_endpoint, None), "loomo", "estimation", clock)
    stats = StatsPublisher(bus.session, "loomo", "estimation", clock, period=0.1)
    rate = Rate(0.01, clock, "estimation")
    pub = bus.publisher("x_v")
    time.sleep(0.3)
    for i in range(20):
        rate.sleep()
        pub.publish(x=0.1 * i, y=0.0, theta=0.0, v=0.1, w=0.0)
    stats.close()                        # the final publication, then the process goes
    bus.close()
    rec.close(final_wait=2.0)
    rec_session.close()
    r = read_recording(out)
    assert r.complete and r.counts() == {"x_v": 20} and set(r.schemas) == {"x_v", "path"}
    body = r.stats["estimation"]
    assert body["final"] and body["loops"][0]["name"] == "estimation" and body["loops"][0]["ticks"] == 20
    series = RunSeries.from_recording(r)
    assert [s.x for s in series.x_v] == pytest.approx([0.1 * i for i in range(20)]) and series.path == []
    assert trim(out, tmp_path / "t.mcap") == 20 and read_recording(tmp_path / "t.mcap").stats == {}
    RunSummary(scenario="s", outcome="timeout", goal_reached=False, collisions=0, path_length=0.0, duration=1.0,
               loops={"estimation": {"estimation": LoopCounters.model_validate(body["loops"][0])}},
               recording="run.mcap").write(out.parent)
    assert load_summary(out.parent).loops["estimation"]["estimation"].ticks == 20
    assert len(load_series(out.parent).x_v) == 20


def test_missing_or_malformed_run_files_are_named(tmp_path):
    with pytest.raises(RunFileError, match="summary.json: cannot read"):
        load_summary(tmp_path)
    (tmp_path / "summary.json").write_text('{"scenario": "s"}')
    with pytest.raises(RunFileError, match="summary.json: not a valid summary.json"):
        load_summary(tmp_path)
    RunSummary(scenario="s", outcome="failed", goal_reached=False, collisions=0, path_length=0.0,
               duration=0.0, recording="run.mcap").write(tmp_path)
    with pytest.raises(RunFileError, match="run.mcap: the run's recording is missing"):
        load_series(tmp_path)
