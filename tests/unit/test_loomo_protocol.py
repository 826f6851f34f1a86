"""The Loomo socket protocol (original-system.md §d): sizes, byte order, round trips, framing, validation."""
import random
import socket
import struct
import threading
import time

import numpy as np
import pytest

from common import loomo as lp
def test_port_table_matches_the_original_protocol():
    sizes = {s.offset: s.frame_size(4) for s in lp.PORTS}
    assert sizes == {0: 8, 1: 160 * 120 * 3, 2: 20, 3: 40, 4: 40, 5: 100}
    assert lp.PORTS[lp.PORT_IMAGE].frame_size(8) == 14400          # the paper-era 80x60 frame
    assert lp.PORTS[lp.PORT_IMAGE].frame_size(2) == 230400         # the repo cfg's 320x240 frame
    assert [s.to_robot for s in lp.PORTS] == [True, False, False, False, False, True]
    assert lp.PORTS[5].port(8080) == 8085


def test_cmd_round_trip_little_endian():
    frame = lp.encode_cmd(0.25, -0.5)
    assert frame == struct.pack("<ff", 0.25, -0.5)
    assert lp.decode_cmd(frame) == (0.25, -0.5)


def test_state_round_trip():
    frame = lp.encode_state(2.0, -1.5, 0.6, 0.3, -0.1)
    assert len(frame) == 20
    s = lp.decode_state(frame)
    assert s.x == 2.0 and s.y == -1.5
    assert s.theta == pytest.approx(0.6, abs=1e-7) and s.v == pytest.approx(0.3, abs=1e-7)
    assert s.w == pytest.approx(-0.1, abs=1e-7)


def test_positions_all_five_slots_and_on_axis_objects_kept():
    slots = [(1.0, 0.0), None, (0.0, -0.7), (2.5, 0.4), (3.0, 1.25)]
    frame = lp.encode_positions(slots)
    assert len(frame) == 40
    out = lp.decode_positions(frame)
    assert len(out) == 5
    assert out[1] is None                                        # (0, 0) = empty slot
    assert out[0] == (1.0, 0.0)                                  # lies on the x axis: kept (original dropped it)
    assert out[2] == pytest.approx((0.0, -0.7), abs=1e-7)        # lies on the y axis: kept
    assert out[4] == pytest.approx((3.0, 1.25))                  # the fifth slot is read (original read 4)
    assert lp.decode_positions(lp.encode_positions([])) == [None] * 5


def test_boxes_round_trip_and_validity():
    boxes = [lp.Box(80.5, 60.0, 20.0, 30.0, 1.0), lp.Box(10, 10, 4, 4, 0.2)]
    frame = lp.encode_boxes(boxes)
    assert len(frame) == 100
    out = lp.decode_boxes(frame)
    assert out[0] == lp.Box(80.5, 60.0, 20.0, 30.0, 1.0)
    assert out[1] is None                 # label <= 0.5
    assert out[2:] == [None, None, None]  # zero padding
    with pytest.raises(lp.ProtocolError):
        lp.encode_boxes([lp.Box(1, 1, 1, 1)] * 6)


def test_image_round_trip_is_bgr_row_major():
    img = np.zeros((120, 160, 3), np.uint8)
    img[0, 1] = (1, 2, 3)                 # B, G, R of pixel row 0, column 1
    frame = lp.encode_image(img, 4)
    assert frame[3:6] == bytes((1, 2, 3))
    back = lp.decode_image(frame, 4)
    assert np.array_equal(back, img)
    with pytest.raises(lp.ProtocolError):
        lp.decode_image(frame[:-1], 4)
    with pytest.raises(lp.ProtocolError):
        lp.encode_image(np.zeros((60, 80, 3), np.uint8), 4)


@pytest.mark.parametrize("bad", [float("nan"), float("inf"), -float("inf")])
def test_non_finite_frames_rejected(bad):
    with pytest.raises(lp.ProtocolError):
        lp.decode_cmd(struct.pack("<2f", 0.1, bad))
    with pytest.raises(lp.ProtocolError):
        lp.decode_state(struct.pack("<5f", 0, 0, 0, bad, 0))
    with pytest.raises(lp.ProtocolError):
        lp.decode_positions(struct.pack("<10f", *([1.0] * 9 + [bad])))
    with pytest.raises(lp.ProtocolError):
        lp.decode_boxes(struct.pack("<25f", *([bad] + [0.0] * 24)))
    with pytest.raises(lp.ProtocolError):
        lp.encode_cmd(bad, 0.0)
    with pytest.raises(lp.ProtocolError):
        lp.encode_cmd(1e39, 0.0)          # beyond float32


def test_frame_validator_counts_rejections():
    val = lp.FrameValidator("cmd", lp.decode_cmd)
    assert val(lp.encode_cmd(0.1, 0.2)) == pytest.approx((0.1, 0.2))
    assert val(struct.pack("<2f", float("nan"), 0.0)) is None
    assert val(b"123") is None
    assert (val.accepted, val.rejected) == (1, 2)


def _stream(n_frames, size, seed):
    rng = random.Random(seed)
    frames = [bytes(rng.randrange(256) for _ in range(size)) for _ in range(n_frames)]
    return frames, b"".join(frames)


def test_frame_reader_one_byte_at_a_time():
    frames, data = _stream(7, 20, 1)
    r = lp.FrameReader(20)
    out = []
    for i in range(len(data)):
        out += r.feed(data[i:i + 1])
    assert out == frames and r.pending == 0


def test_frame_reader_random_chunks_keeps_partial_frames():
    frames, data = _stream(50, 100, 2)
    rng = random.Random(3)
    for _ in range(20):
        r = lp.FrameReader(100)
        out, i = [], 0
        while i < len(data):
            n = rng.randint(1, 350)
            out += r.feed(data[i:i + n])
            i += n
        assert out == frames
    r = lp.FrameReader(100)
    assert r.feed(data[:150]) == frames[:1] and r.pending == 50
    r.reset()                              # a new connection starts framing afresh
    assert r.feed(data[100:200]) == [frames[1]]


def _free_port():
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _wait(cond, timeout=3.0):
    t_end = time.monotonic() + timeout
    while time.monotonic() < t_end:
        if cond():
            return True
        time.sleep(0.01)
    return False


def test_server_client_stream_reconnect_and_replacement():
    port = _free_port()
    got = []
    client = lp.ProtocolClient("127.0.0.1", port, "state", frame_size=20, on_frame=got.append,
                               reconnect_min=0.05, reconnect_max=0.2)
    client.start()                      # the server is not there yet: back-off
    time.sleep(0.2)
    assert not client.connected
    server = lp.ProtocolServer("127.0.0.1", port, "state", transmit=True).start()
    try:
        assert client.wait_connected(3.0)
        assert _wait(lambda: server.connected)
        for i in range(20):
            server.send(lp.encode_state(i, 0, 0, 0, 0))
            time.sleep(0.002)
        assert _wait(lambda: len(got) > 0 and lp.decode_state(got[-1]).x == 19.0)
        xs = [lp.decode_state(f).x for f in got]
        assert xs == sorted(xs)                    # frames may be dropped for a slow reader, never reordered/torn
        server.close()                             # the robot goes away ...
        assert _wait(lambda: not client.connected)
        server = lp.ProtocolServer("127.0.0.1", port, "state", transmit=True).start()   # ... and comes back
        assert _wait(lambda: client.connected and server.connected, 3.0)
        assert client.connects == 2 and client.disconnects == 1
        # a second client replaces the first, as on the original robot
        other = socket.create_connection(("127.0.0.1", port))
        assert _wait(lambda: server.accepts == 2)
        # the replaced gateway client notices, reconnects, and in turn replaces `other`
        assert _wait(lambda: client.connects == 3 and client.connected, 3.0)
        other.settimeout(2.0)
        assert other.recv(100) == b""
        other.close()
    finally:
        client.close()
        server.close()


def test_an_active_client_keeps_the_command_port_against_one_that_reconnects_over_and_over():
    """Issue 12 case 6: a hostile client reconnecting in a loop (and sending a command each time) used to replace
    the gateway on the command port again and again (87 % of 6 s).  With takeover_idle the active gateway keeps
    it: none of the hostile commands arrives, the gateway's keep coming; once the gateway goes quiet (frozen,
    socket open) it is replaced; a client that closed gives way to a newcomer at once."""
    port = _free_port()
    got: list[tuple[float, float]] = []
    server = lp.ProtocolServer("127.0.0.1", port, "cmd", transmit=False, frame_size=8,
                               on_frame=lambda f: got.append(lp.decode_cmd(f)), takeover_idle=0.5).start()
    gateway = lp.ProtocolClient("127.0.0.1", port, "cmd", reconnect_min=0.05, reconnect_max=0.2).start()
    stop = threading.Event()

    def hostile():
        while not stop.is_set():
            try:
                with socket.create_connection(("127.0.0.1", port), timeout=0.5) as h:
                    h.sendall(lp.encode_cmd(0.9, 0.9))
                    time.sleep(0.01)
            except OSError:
                time.sleep(0.01)
    try:
        assert gateway.wait_connected(3.0) and _wait(lambda: server.connected)
        attacker = threading.Thread(target=hostile, daemon=True)
        attacker.start()
        t_end = time.monotonic() + 2.0
        while time.monotonic() < t_end:
            gateway.send(lp.encode_cmd(0.1, 0.0))
            time.sleep(0.05)
        stop.set()
        attacker.join(2.0)
        # the gateway keeps sending until the listen backlog has drained (no refusal for 1 s, which also covers a
        # handshake the full queue deferred): hostile connections still queued there (data sent, closed) were
        # otherwise taken one by one once the gateway went quiet, and one held the port when the newcomer below
        # arrived (a CI run under load: six of them, the queue's length, were taken after the gateway's freeze)
        refused, t_stable, t_give_up = server.refused, time.monotonic(), time.monotonic() + 8.0
        while time.monotonic() - t_stable < 1.0 and time.monotonic() < t_give_up:
            gateway.send(lp.encode_cmd(0.1, 0.0))
            time.sleep(0.05)
            if server.refused != refused:
                refused, t_stable = server.refused, time.monotonic()
        assert server.refused > 20
        assert (0.9, 0.9) not in [tuple(round(x, 3) for x in c) for c in got]
        assert len([c for c in got if c[0] == pytest.approx(0.1)]) >= 30      # of at least 40 sent
        assert gateway.connects == 1 and server.accepts == 1
        # the gateway freezes (socket open, nothing sent): after takeover_idle a newcomer replaces it
        time.sleep(0.6)
        with socket.create_connection(("127.0.0.1", port)) as newcomer:
            newcomer.sendall(lp.encode_cmd(0.2, 0.0))
            assert _wait(lambda: got[-1] == pytest.approx((0.2, 0.0)))
            assert server.accepts == 2
        # it closed: the next client is taken at once, active or not
        assert _wait(lambda: not server.connected)
        with socket.create_connection(("127.0.0.1", port)):
            assert _wait(lambda: server.accepts == 3)
    finally:
        stop.set()
        gateway.close()
        server.close()


def test_server_receives_whole_frames_from_split_sends():
    port = _free_port()
    got, gone = [], threading.Event()
    server = lp.ProtocolServer("127.0.0.1", port, "cmd", transmit=False, frame_size=8, on_frame=got.append,
                               on_disconnect=lambda reason: gone.set()).start()
    try:
        s = socket.create_connection(("127.0.0.1", port))
        s.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
        data = lp.encode_cmd(0.3, 0.1) + lp.encode_cmd(-0.2, 0.5)
        for i in range(0, len(data), 3):           # torn across TCP segments
            s.sendall(data[i:i + 3])
            time.sleep(0.01)
        assert _wait(lambda: len(got) == 2)
        assert lp.decode_cmd(got[1]) == pytest.approx((-0.2, 0.5))
        s.close()
        assert gone.wait(2.0)
    finally:
        server.close()


def test_slow_reader_gets_whole_image_frames_only():
    port = _free_port()
    ds = 2
    size = lp.PORTS[lp.PORT_IMAGE].frame_size(ds)
    server = lp.ProtocolServer("127.0.0.1", port, "image", transmit=True).start()
    try:
        s = socket.create_connection(("127.0.0.1", port))
        assert _wait(lambda: server.connected)
        t0 = time.monotonic()
        for k in range(40):                        # 9 MB offered to a client that does not read yet
            server.send(bytes([k]) * size)
        assert time.monotonic() - t0 < 0.5         # the sender never blocks
        time.sleep(0.3)
        reader, frames = lp.FrameReader(size), []
        s.settimeout(2.0)
        t_end = time.monotonic() + 5
        while time.monotonic() < t_end and not (frames and frames[-1][0] == 39):
            try:
                frames += reader.feed(s.recv(1 << 16))
            except socket.timeout:
                break
        assert frames and frames[-1][0] == 39
        for f in frames:                           # every frame is one whole, untorn image
            assert f == bytes([f[0]]) * size
        assert server.frames_dropped > 0
        s.close()
    finally:
        server.close()


# ---- odometry plausibility and resynchronisation (issue 12) --------------------------------------------------
class _Clock:
    def __init__(self):
        self.t = 0.0

    def __call__(self):
        return self.t


def _walk(n, x0=2.0, v=0.4, dt=0.05):
    """n odometry frames of a robot driving along x at v, one per dt."""
    return [lp.encode_state(x0 + v * dt * k, -1.5, 0.6, v, 0.0) for k in range(n)]


def _reader():
    clock = _Clock()
    check = lp.StatePlausibility(3.0, 10.0, clock=clock)
    return lp.FrameReader(lp.STATE.size, check, check.pair), check, clock


def _feed(reader, clock, chunks, dt=0.05):
    out = []
    for c in chunks:
        out += [lp.decode_state(f) for f in reader.feed(c)]
        clock.t += dt
    return out


def test_stray_byte_on_odometry_is_resynchronised_and_nothing_torn_is_published():
    reader, check, clock = _reader()
    frames = _walk(60)
    stream = frames[:20] + [b"\x7f" + frames[20]] + frames[21:]       # one stray byte before frame 20
    got = _feed(reader, clock, stream)
    assert reader.resyncs == 1
    assert all(abs(s.v - 0.4) < 1e-6 and abs(s.y + 1.5) < 1e-6 for s in got)    # only real frames
    xs = [s.x for s in got]
    assert xs == sorted(xs) and len(got) >= 60 - 2 - lp.frames.RESYNC_AFTER - 2   # lost: the start-up, the torn
    assert got[-1].x == pytest.approx(2.0 + 0.4 * 0.05 * 59, abs=1e-5)


def test_implausible_odometry_is_dropped_and_the_stream_goes_on():
    reader, check, clock = _reader()
    frames = _walk(30)
    frames[10] = lp.encode_state(1e38, -1.5, 0.6, 0.4, 0.0)              # beyond bounds
    frames[11] = lp.encode_state(2.5, -1.5, 0.6, -1.07e8, 0.0)          # impossible speed
    frames[12] = lp.encode_state(9.0, -1.5, 0.6, 0.4, 0.0)              # 7 m in 50 ms: a jump
    got = _feed(reader, clock, frames)
    assert all(s.x < 3.0 and abs(s.v) < 1.0 for s in got)
    assert len(got) == 30 - 2 - 3                                       # start-up (2) and the three bad ones
    assert check.rejected["bounds"] == 2 and check.rejected["jump"] == 1 and reader.resyncs == 0


def test_random_bytes_on_odometry_publish_nothing():
    rng = np.random.default_rng(7)
    reader, check, clock = _reader()
    got = _feed(reader, clock, [rng.integers(0, 256, 2000, dtype=np.uint8).tobytes() for _ in range(20)])
    # 2,000 frames' worth of noise (was: every one decoded, v = 1e8 m/s among them): what passes (2 %) is what
    # random floats near zero make, a robot near the odometry origin, never a jump nor an impossible speed
    assert len(got) < 0.05 * 2000 and check.rejected["bounds"] > 1500
    assert all(abs(s.x) < 0.1 and abs(s.y) < 0.1 and abs(s.v) <= 3.0 and abs(s.w) <= 10.0 for s in got)


def test_a_base_at_rest_reporting_tiny_rates_is_plausible():
    """w = 9e-13 rad/s: what a simulated base slowing down reports (a rule against tiny floats had dropped such
    odometry for seconds and left the robot without a state)."""
    reader, check, clock = _reader()
    frames = [lp.encode_state(2.29, -1.44, -0.035, 2.19e-10, 9.0e-13) for _ in range(20)]
    assert len(_feed(reader, clock, frames)) == 20 - 2 and check.rejected["bounds"] == 0


def test_odometry_that_really_jumped_becomes_the_new_reference():
    reader, check, clock = _reader()
    got = _feed(reader, clock, _walk(20) + _walk(40, x0=-3.0))           # the app reset its odometry
    assert check.reanchors == 1
    assert got[-1].x == pytest.approx(-3.0 + 0.4 * 0.05 * 39, abs=1e-5)
    assert sum(1 for s in got if s.x < 0) >= 40 - lp.StatePlausibility.REANCHOR_AFTER


def test_client_resynchronises_torn_odometry_over_tcp():
    """A robot whose odometry stream gets one stray byte: the client's frame check drops what is torn, finds the
    boundary again, and hands on only real frames (before: every later frame misaligned, published as odometry)."""
    listener = socket.create_server(("127.0.0.1", 0))
    port = listener.getsockname()[1]
    got = []
    check = lp.StatePlausibility(3.0, 10.0)
    client = lp.ProtocolClient("127.0.0.1", port, "state (+2)", frame_size=20, on_frame=got.append,
                               reconnect_min=0.05, reconnect_max=0.2, frame_check=check).start()
    try:
        conn, _ = listener.accept()
        frames = _walk(80, v=0.4)
        for k, f in enumerate(frames):
            conn.sendall((b"\x01" if k == 30 else b"") + f)
            time.sleep(0.01)
        assert _wait(lambda: got and abs(lp.decode_state(got[-1]).x - (2.0 + 0.02 * 79)) < 1e-5)
        states = [lp.decode_state(f) for f in got]
        assert all(abs(s.y + 1.5) < 1e-6 and abs(s.v - 0.4) < 1e-6 for s in states)
        assert client.resyncs == 1 and len(states) >= 80 - 2 - 5
        conn.close()
    finally:
        client.close()
        listener.close()


@pytest.mark.parametrize("bounded", [True, False])
def test_a_slow_image_reader_falls_behind_in_the_mailbox_not_in_the_kernel(bounded):
    """Issue 13: a client reading one image every 0.1 s while the robot streams 50 per second.  With the kernel's
    send buffer bounded to about one frame, the mailbox drops the old ones and the lag stays that of the few
    frames in the buffers; with the kernel's own (megabytes on loopback) it grows (a client written for the
    lock-step app fell 16 s behind, 158 frames, before anything was dropped)."""
    port, size = _free_port(), 50_000
    server = lp.ProtocolServer("127.0.0.1", port, "image", transmit=True,
                               send_buffer=size if bounded else 0).start()
    client = socket.socket()
    client.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, size)    # the reader's own buffer: about one frame
    client.connect(("127.0.0.1", port))
    stop = threading.Event()
    posted = [0]

    def stream():
        while not stop.is_set():
            posted[0] += 1
            server.send(posted[0].to_bytes(4, "little") * (size // 4))
            time.sleep(0.02)
    try:
        assert _wait(lambda: server.connected)
        t = threading.Thread(target=stream, daemon=True)
        t.start()
        lags = []
        for _ in range(15):
            time.sleep(0.1)
            frame = b""
            while len(frame) < size:
                frame += client.recv(size - len(frame))
            lags.append(posted[0] - int.from_bytes(frame[:4], "little"))
        stop.set()
        t.join(1.0)
        # lag: frames posted since the one read (50 a second): the frames in the kernel's buffers, times 5
        if bounded:     # about three frames in the buffers (0.3 s), however long it goes on
            assert max(lags[5:]) <= 30 and server.frames_dropped > 30, lags
        else:           # what the bound prevents: the lag grows by about four frames with each one read
            assert lags[-1] >= 40 and lags[-1] - lags[7] >= 15, lags
    finally:
        stop.set()
        client.close()
        server.close()
