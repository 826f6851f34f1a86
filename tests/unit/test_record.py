"""pillars record: MCAP with JSON Schemas, msgpack payloads as on the wire, the configuration; kill -9 safe."""
import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import msgpack
import pytest
from mcap.reader import make_reader

from common.bus import Bus, open_client
from common.clock import Clock
from pillars.system.record import READY_LINE, Recorder, read_recording, trim
from pillars.tools.replay.compare import compare
from common.schema import topic_schema

ROOT = Path(__file__).resolve().parents[2]


def _publish_x_v(ep, n, period=0.01):
    bus = Bus(open_client(ep, None), "loomo", "test_pub", Clock())
    pub = bus.publisher("x_v")
    sent = []
    for i in range(n):
        sent.append(pub.publish(x=0.1 * i, y=-0.5, theta=0.2, v=0.3, w=0.0))
        time.sleep(period)
    return bus, sent


def test_recording_round_trip(router_endpoint, tmp_path):
    s = open_client(router_endpoint, None)
    out = tmp_path / "r.mcap"
    rec = Recorder(s, out, "loomo", Clock(), ["x_v", "path"], "planning:\n  seed: 3\n")
    time.sleep(0.3)
    bus, sent = _publish_x_v(router_endpoint, 30)
    time.sleep(0.3)
    rec.close()
    bus.close()
    s.close()
    r = read_recording(out)
    assert r.complete and r.counts() == {"x_v": 30}
    assert [m.msg["x"] for m in r.messages] == pytest.approx([m.x for m in sent])
    assert "seed: 3" in r.config_yaml and r.attachments["pillars.config.yaml"].decode() == r.config_yaml
    assert r.schemas["x_v"] == json.loads(json.dumps(topic_schema("x_v")))
    with open(out, "rb") as f:                 # the standard reader: summary, schemas, encodings
        reader = make_reader(f)
        assert reader.get_summary().statistics.message_count == 30
        schema, channel, message = next(reader.iter_messages())
        assert (schema.encoding, channel.message_encoding, channel.topic) == ("jsonschema", "msgpack", "loomo/x_v")
        assert msgpack.unpackb(message.data)["header"]["source"] == "test_pub"
        assert message.publish_time == int(round(sent[0].header.stamp * 1e9))
    n = trim(out, tmp_path / "t.mcap", start=r.messages[10].log_time)
    assert n == 20 and read_recording(tmp_path / "t.mcap").counts() == {"x_v": 20}


def test_a_scaled_clock_is_recorded_at_wall_times_and_read_back_in_pipeline_time(router_endpoint, tmp_path):
    """pillars run --rate 2: pipeline time starts near 0, and a file of pipeline times showed 1970 in viewers.
    The file holds wall time (epoch + t / rate); read_recording gives pipeline seconds back, to the ns."""
    epoch = time.time() - 5.0
    clock = Clock(rate=2.0, epoch=epoch)
    s = open_client(router_endpoint, None)
    out = tmp_path / "r.mcap"
    rec = Recorder(s, out, "loomo", clock, ["x_v"])
    time.sleep(0.3)
    bus = Bus(open_client(router_endpoint, None), "loomo", "test_pub", clock)
    pub = bus.publisher("x_v")
    sent = [pub.publish(x=0.1 * i, y=0.0, theta=0.0, v=0.0, w=0.0) for i in range(5)]
    time.sleep(0.3)
    rec.close()
    bus.close()
    s.close()
    r = read_recording(out)
    assert all(9.0 < m.log_time < 11.0 for m in r.messages)           # pipeline time: 2 x (5 s since epoch)
    with open(out, "rb") as f:
        raw = [msg for _, _, msg in make_reader(f).iter_messages()]
    for m, got, msg in zip(sent, r.messages, raw):
        assert msg.publish_time == int(round(epoch * 1e9)) + int(round(m.header.stamp / 2.0 * 1e9))
        assert abs(msg.log_time / 1e9 - time.time()) < 60.0                       # wall time
        assert got.log_time == pytest.approx((msg.log_time - int(round(epoch * 1e9))) / 1e9 * 2.0, abs=1e-9)
    n = trim(out, tmp_path / "t.mcap", start=r.messages[2].log_time)
    t = read_recording(tmp_path / "t.mcap")
    assert n == 3 and [m.log_time for m in t.messages] == pytest.approx([m.log_time for m in r.messages[2:]],
                                                                          abs=2e-9)


def test_kill_9_keeps_the_complete_chunks(router_endpoint, tmp_path):
    out = tmp_path / "k.mcap"
    proc = subprocess.Popen([sys.executable, "-m", "pillars.system.record", str(out), "x_v",
                             "--connect", router_endpoint, "--flush-every", "0.2"],
                            cwd=ROOT, stdout=subprocess.PIPE, text=True)
    try:
        deadline = time.monotonic() + 20
        line = ""
        while READY_LINE not in line and time.monotonic() < deadline:
            line = proc.stdout.readline()
        assert READY_LINE in line
        bus, sent = _publish_x_v(router_endpoint, 100, 0.015)       # 1.5 s
        time.sleep(0.6)                                       # > flush_every: all on disk
        os.kill(proc.pid, signal.SIGKILL)
        proc.wait(5)
        bus.close()
    finally:
        if proc.poll() is None:
            proc.kill()
    r = read_recording(out)
    assert not r.complete                                      # no footer: read as a stream
    assert r.counts()["x_v"] == 100
    assert r.config_yaml                                       # metadata written first, outside chunks
    # a file cut in the middle of a chunk: the chunks before the cut are read
    data = out.read_bytes()
    (tmp_path / "cut.mcap").write_bytes(data[: len(data) - 200])
    cut = read_recording(tmp_path / "cut.mcap")
    assert not cut.complete and 0 < cut.counts()["x_v"] < 100


def test_compare_tolerances_and_ignored_fields():
    a = {"header": {"stamp": 1.0, "seq": 3, "source": "a"}, "points": [{"x": 1.0}], "plan_time": 0.2,
         "status": "rrt"}
    b = {"header": {"stamp": 1.0, "seq": 9, "source": "b"}, "points": [{"x": 1.0 + 1e-9}], "plan_time": 0.5,
         "status": "rrt"}
    assert compare(a, b, 1e-6, 1e-6) == []
    b["points"].append({"x": 2.0})
    b["points"][0]["x"] = 1.1
    b["status"] = "hold"
    d = compare(a, b, 1e-6, 1e-6)
    assert any("points: 1 items recorded, 2 replayed" in x for x in d)
    assert any(x.startswith("points[0].x: recorded 1, replayed 1.1") for x in d)
    assert "status: recorded 'rrt', replayed 'hold'" in d
