"""pillars view: the Foxglove bridge's server, read by a plain WebSocket client speaking the Foxglove protocol
(subprotocol foxglove.sdk.v1; the framing of ws-protocol v1): it subscribes to every channel and decodes each message, protobuf through the schema
the server advertised, JSON as JSON."""
import base64
import json
import struct
import time

import foxglove
import pytest
import websockets.sync.client as websockets_sync
from google.protobuf import descriptor_pb2, descriptor_pool, message_factory

from common.topics import TOPICS
from pillars.tools.view import CHANNELS, FoxgloveBridge
from tests.samples import sample

SUBPROTOCOL = "foxglove.sdk.v1"          # foxglove-sdk 0.30 (the ws-protocol spec's v1 under its new name)


def _decoder(ch: dict):
    if ch["encoding"] == "json":
        return lambda payload: json.loads(payload)
    assert ch["encoding"] == "protobuf" and ch.get("schemaEncoding", "protobuf") == "protobuf"
    fds = descriptor_pb2.FileDescriptorSet.FromString(base64.b64decode(ch["schema"]))
    pool = descriptor_pool.DescriptorPool()
    for f in fds.file:
        pool.Add(f)
    cls = message_factory.GetMessageClass(pool.FindMessageTypeByName(ch["schemaName"]))
    return cls.FromString


def test_every_channel_is_advertised_subscribed_and_decoded():
    ctx = foxglove.Context()
    server = foxglove.start_server(name="test", host="127.0.0.1", port=0, context=ctx)
    try:
        bridge = FoxgloveBridge(ctx)
        with websockets_sync.connect(f"ws://127.0.0.1:{server.port}", subprotocols=[SUBPROTOCOL],
                                     open_timeout=5) as ws:
            assert ws.subprotocol == SUBPROTOCOL
            channels: dict[int, dict] = {}
            deadline = time.monotonic() + 5.0
            while set(c["topic"] for c in channels.values()) != set(CHANNELS) and time.monotonic() < deadline:
                msg = json.loads(ws.recv(timeout=5))
                if msg["op"] == "advertise":
                    channels.update({c["id"]: c for c in msg["channels"]})
            assert {c["topic"] for c in channels.values()} == set(CHANNELS)
            subs = {k: cid for k, cid in enumerate(channels)}
            ws.send(json.dumps({"op": "subscribe", "subscriptions": [{"id": k, "channelId": cid}
                                                                      for k, cid in subs.items()]}))
            time.sleep(0.3)                      # the server takes the subscription on its own thread
            for name in TOPICS:
                bridge.on(name, sample(name), time.time_ns())
            bridge.on_stats("planning", {"dt": 0.9, "ticks": 10, "overruns": 0}, time.time_ns())
            decoded: dict[str, object] = {}
            decoders = {cid: _decoder(c) for cid, c in channels.items()}
            deadline = time.monotonic() + 5.0
            while len(decoded) < len(CHANNELS) and time.monotonic() < deadline:
                frame = ws.recv(timeout=5)
                if isinstance(frame, str):
                    continue
                assert frame[0] == 0x01                                   # Message Data
                sub_id, log_time = struct.unpack_from("<IQ", frame, 1)
                cid = subs[sub_id]
                decoded[channels[cid]["topic"]] = decoders[cid](frame[13:])
                assert log_time > 1.6e18                                  # wall time, not 1970
    finally:
        server.stop()
    assert set(decoded) == set(CHANNELS)
    x_v = sample("x_v")
    assert decoded["/robot/pose"].pose.position.x == pytest.approx(x_v.x)
    assert decoded["/tf"].child_frame_id == "base_link"
    assert len(decoded["/map"].entities) == len(sample("map_obj").objects)
    assert decoded["/map"].entities[0].cylinders[0].size.x == pytest.approx(2 * 0.12)
    assert len(decoded["/path"].entities[0].lines[0].points) == len(sample("path").points)
    assert len(decoded["/persons/predicted"].entities) == 1
    cam = sample("camera")
    assert (decoded["/camera"].width, decoded["/camera"].height, decoded["/camera"].data) == \
        (cam.width, cam.height, cam.data)
    assert len(decoded["/camera/boxes"].points) == len(sample("bboxes").boxes)
    assert decoded["/control_cmds"]["v"] == pytest.approx(sample("control_cmds").v)
    assert decoded["/safety"]["action"] == "slow"
    assert decoded["/loops"]["process"] == "planning"


def test_export_writes_an_mcap_of_foxglove_types_at_wall_times(tmp_path):
    """pillars export REC --foxglove: every recorded key Foxglove shows, as its well-known types (protobuf with
    their schemas) or JSON, at wall times (the recording's pipeline times through its clock metadata)."""
    from mcap.reader import make_reader

    from pillars.system.record import read_recording
    from pillars.tools.view import export_foxglove
    src = "tests/data/person.mcap"
    out = tmp_path / "fox.mcap"
    counts = export_foxglove(src, out)
    rec = read_recording(src)
    assert counts["/robot/pose"] == len(rec.of("x_v")) and counts["/map"] == len(rec.of("map_obj"))
    assert counts["/path"] == len(rec.of("path")) and counts["/control_cmds"] == len(rec.of("control_cmds"))
    with open(out, "rb") as f:
        reader = make_reader(f)
        summary = reader.get_summary()
        encodings = {c.topic: (c.message_encoding, summary.schemas[c.schema_id].encoding if c.schema_id else "")
                     for c in summary.channels.values()}
        first = next(reader.iter_messages())[2]
    assert encodings["/map"] == ("protobuf", "protobuf") and encodings["/control_cmds"][0] == "json"
    assert first.log_time > 1.6e18                                       # 2020s, not 1970
