"""pillars trace's Tracer on hand-made provenance: stage and end-to-end latencies, one reaction per root."""
import pytest

from pillars.tools.trace import Tracer, format_report


def feed(tr: Tracer, events):
    for key, arrival, stamp, inputs in events:
        tr.add(key, arrival, stamp, inputs)


def pipeline_events(t_cam: float, path_at: float):
    """One camera frame through perception, the gateway, the map, planning (at path_at) and control."""
    return [
        ("bboxes", t_cam + 0.05, t_cam + 0.05, {"camera": t_cam}),
        ("p_obj", t_cam + 0.10, t_cam, {"camera": t_cam, "bboxes": t_cam + 0.05}),   # p_obj: the image's stamp
        ("map_obj", t_cam + 0.20, t_cam + 0.20, {"p_obj": t_cam}),
        ("x_imu", path_at - 0.049, path_at - 0.05, {}),
        ("x_v", path_at - 0.04, path_at - 0.05, {"x_imu": path_at - 0.05}),
        ("path", path_at, path_at, {"map_obj": t_cam + 0.20, "x_v": path_at - 0.05}),
        ("control_cmds", path_at + 0.1, path_at + 0.1, {"path": path_at, "x_v": path_at - 0.05}),
        ("control_cmds", path_at + 0.35, path_at + 0.35, {"path": path_at, "x_v": path_at - 0.05}),
    ]


def test_each_camera_frame_is_traced_once_through_its_first_command():
    tr = Tracer()
    feed(tr, pipeline_events(1.0, 1.9))
    (cam,) = [r for r in tr.report() if r["name"] == "camera -> control_cmds"]
    assert cam["n"] == 1
    assert cam["end_to_end"]["p50"] == pytest.approx(1.0)          # 1.0 -> 2.0: the first command, not 2.25
    stages = [(s["stage"], round(s["p50"], 3)) for s in cam["stages"]]
    assert stages == [("camera -> bboxes", 0.05), ("bboxes -> p_obj", 0.05), ("p_obj -> map_obj", 0.1),
                      ("map_obj -> path", 0.7), ("path -> control_cmds", 0.1)]
    (imu,) = [r for r in tr.report() if r["name"] == "x_imu -> control_cmds"]
    assert imu["n"] == 1 and imu["end_to_end"]["p50"] == pytest.approx(0.149)


def test_percentiles_over_frames_and_a_broken_link_is_not_traced():
    tr = Tracer()
    for k in range(10):
        feed(tr, pipeline_events(10.0 + k, 10.0 + k + 0.3 + 0.05 * k))
    (cam,) = [r for r in tr.report() if r["name"] == "camera -> control_cmds"]
    assert cam["n"] == 10
    assert cam["end_to_end"]["max"] == pytest.approx(0.4 + 0.45)
    assert cam["end_to_end"]["p50"] == pytest.approx(0.4 + 0.225)
    # a path that names a map_obj never seen: that frame does not reach a command
    tr2 = Tracer()
    ev = pipeline_events(1.0, 1.9)
    ev[5] = ("path", 1.9, 1.9, {"map_obj": 0.5, "x_v": 1.85})
    feed(tr2, ev)
    assert [r["name"] for r in tr2.report()] == ["x_imu -> control_cmds"]


def test_live_window_forgets_old_messages():
    tr = Tracer(window=2.0)
    feed(tr, pipeline_events(1.0, 1.9))
    tr.add("x_imu", 10.0, 10.0, {})
    assert 1.05 not in tr.seen["bboxes"] and 10.0 in tr.seen["x_imu"]


def test_live_trace_on_the_bus(router_endpoint, capsys):
    """`pillars trace` without a recording: subscribes to every key and prints the chains it has traced."""
    import threading
    import time
    from types import SimpleNamespace

    from common.bus import Bus, open_client
    from common.clock import Clock
    from pillars.tools.trace import _live

    args = SimpleNamespace(config=None, connect=router_endpoint, window=1.0, duration=2.5)
    out = {}
    t = threading.Thread(target=lambda: out.setdefault("rc", _live(args)))
    t.start()
    time.sleep(1.0)                                  # the tool's subscribers are declared
    bus = Bus(open_client(router_endpoint, None), "loomo", "test", Clock())
    imu, xv, cmds = bus.publisher("x_imu"), bus.publisher("x_v"), bus.publisher("control_cmds")
    for k in range(5):
        s = 100.0 + 0.1 * k
        imu.publish(stamp=s, x=0.0, y=0.0, theta=0.0, v=0.0, w=0.0)
        time.sleep(0.01)
        xv.publish(stamp=s, inputs={"x_imu": s}, x=0.0, y=0.0, theta=0.0, v=0.0, w=0.0)
        time.sleep(0.02)
        cmds.publish(stamp=s + 0.03, inputs={"x_v": s}, v=0.0, w=0.0, status="ok")
        time.sleep(0.05)
    t.join(timeout=10)
    bus.close()
    text = capsys.readouterr().out
    assert out.get("rc") == 0
    assert "x_imu -> control_cmds: 5 of 5 roots answered" in text, text


def test_a_frame_whose_detections_a_later_frame_carried_is_answered_by_that_command():
    """The map holds every detection it took: a path planned from a map_obj that names frame k answers every
    frame up to k.  Frame 1.0's own p_obj never becomes a path's newest input; it is answered by the command of
    frame 1.1's chain, 1.1 s after it."""
    tr = Tracer()
    ev = pipeline_events(1.1, 2.0)
    feed(tr, [("bboxes", 1.05, 1.05, {"camera": 1.0}), ("p_obj", 1.08, 1.0, {"camera": 1.0, "bboxes": 1.05})] + ev)
    (cam,) = [r for r in tr.report() if r["name"] == "camera -> control_cmds"]
    assert cam["n"] == 2 and cam["chains"] == 1
    assert sorted(tr.stats["camera -> control_cmds"].end_to_end) == pytest.approx([1.0, 1.1])


def test_frames_before_the_pipeline_was_up_are_counted_apart_as_start_up():
    """Frames the gateway sent before perception had its network loaded were answered seconds later by the
    first command, but no stage took them in: they are start-up, not reaction, and reported apart."""
    tr = Tracer()
    early = [("camera", t, t, {}) for t in (0.2, 0.4)]          # nobody took these in
    feed(tr, early + pipeline_events(1.1, 2.0))
    (cam,) = [r for r in tr.report() if r["name"] == "camera -> control_cmds"]
    assert cam["n"] == 1 and cam["startup"]["n"] == 2 and cam["startup"]["max"] == pytest.approx(2.1 - 0.2)
    assert "2 at start-up" in format_report(tr.report())
