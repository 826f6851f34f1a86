"""`pillars view`: the pipeline live in Foxglove; `pillars export REC.mcap --foxglove OUT.mcap`: a recording
Foxglove decodes.

Table 1 messages become Foxglove's well-known types (protobuf, foxglove-sdk), one channel each:

| channel                | from          | Foxglove type     | what |
|------------------------|---------------|-------------------|------|
| /tf                    | x_v           | FrameTransform    | world -> base_link (the robot's pose) |
| /robot/pose            | x_v           | PoseInFrame       | the pose, in world |
| /robot/trace           | x_v           | SceneUpdate       | the last TRACE_POINTS poses as a line |
| /path                  | path          | SceneUpdate       | the planned path (line) and its goal |
| /map                   | map_obj       | SceneUpdate       | each object a cylinder of its radius; persons orange |
| /persons/predicted     | t_obj         | SceneUpdate       | each trajectory a line, a circle of its sigma at each point |
| /camera                | camera        | RawImage          | the robot's image (bgr8) |
| /camera/boxes          | bboxes        | ImageAnnotations  | perception's boxes, label and score |
| /control_cmds, /safety | control_cmds, safety | JSON       | v, w, status / the supervisor's action (plots) |
| /loops                 | @stats        | JSON              | each process's loop counters (ticks, overruns, lag) |

`FoxgloveBridge.on(name, msg, log_time_ns)` does the conversion (no Zenoh): the live view feeds it from the bus
(an observer session), the export from a recording.  The server listens on 127.0.0.1 only (--host to widen).
Log times: wall time in nanoseconds (a recording's pipeline times are converted with its clock metadata:
wall = epoch + t / rate), so Foxglove shows the date the run happened.
"""
from __future__ import annotations

import json
import math
import threading
import time
from collections import deque
from pathlib import Path

from common import messages as m
from common.topics import TOPICS

TRACE_POINTS = 600            # the robot trace: the last 600 x_v (30 s at 20 Hz)
PERSON = (1.0, 0.55, 0.1)     # colours (r, g, b)
OBJECT = (0.3, 0.5, 1.0)
PATH = (0.1, 0.8, 0.2)
TRACE = (0.6, 0.6, 0.6)
PREDICTED = (1.0, 0.3, 0.3)
OBJECT_HEIGHT = {"person": 1.7}   # [m] the cylinder's height (markers: 0.6 m)
CHANNELS = ("/tf", "/robot/pose", "/robot/trace", "/path", "/map", "/persons/predicted", "/camera",
            "/camera/boxes", "/control_cmds", "/safety", "/loops")


def _fg():
    import foxglove
    import foxglove.channels as ch
    import foxglove.messages as fm
    return foxglove, ch, fm


def _stamp(fm, t: float):
    sec = int(math.floor(t))
    return fm.Timestamp(sec, int(round((t - sec) * 1e9)) % 1_000_000_000)


def _color(fm, rgb, a: float = 1.0):
    return fm.Color(r=rgb[0], g=rgb[1], b=rgb[2], a=a)


def _yaw(fm, theta: float):
    return fm.Quaternion(x=0.0, y=0.0, z=math.sin(0.5 * theta), w=math.cos(0.5 * theta))


def _pose(fm, x: float, y: float, z: float = 0.0, theta: float = 0.0):
    return fm.Pose(position=fm.Vector3(x=x, y=y, z=z), orientation=_yaw(fm, theta))


def _circle(fm, x: float, y: float, r: float, n: int = 24):
    return [fm.Point3(x=x + r * math.cos(2 * math.pi * k / n), y=y + r * math.sin(2 * math.pi * k / n), z=0.02)
            for k in range(n + 1)]


class FoxgloveBridge:
    """Pipeline messages -> Foxglove channels of one foxglove Context (a server or an MCAP file is its sink).
    `wall(t)` turns a pipeline time into wall seconds (the header stamps become the messages' timestamps)."""

    def __init__(self, context, wall=lambda t: t):
        foxglove, ch, fm = _fg()
        self.fm, self.wall = fm, wall
        c = dict(context=context)
        self.ch = {
            "/tf": ch.FrameTransformChannel("/tf", **c),
            "/robot/pose": ch.PoseInFrameChannel("/robot/pose", **c),
            "/robot/trace": ch.SceneUpdateChannel("/robot/trace", **c),
            "/path": ch.SceneUpdateChannel("/path", **c),
            "/map": ch.SceneUpdateChannel("/map", **c),
            "/persons/predicted": ch.SceneUpdateChannel("/persons/predicted", **c),
            "/camera": ch.RawImageChannel("/camera", **c),
            "/camera/boxes": ch.ImageAnnotationsChannel("/camera/boxes", **c),
            "/control_cmds": foxglove.Channel("/control_cmds", message_encoding="json", **c),
            "/safety": foxglove.Channel("/safety", message_encoding="json", **c),
            "/loops": foxglove.Channel("/loops", message_encoding="json", **c),
        }
        self._trace: deque = deque(maxlen=TRACE_POINTS)
        self.logged: dict[str, int] = {k: 0 for k in self.ch}

    def _log(self, channel: str, msg, log_time_ns: int) -> None:
        self.ch[channel].log(msg, log_time=log_time_ns)
        self.logged[channel] += 1

    def on(self, name: str, msg: m.Message, log_time_ns: int) -> None:
        """One Table 1 message (decoded) -> its channel(s)."""
        fm = self.fm
        ts = _stamp(fm, self.wall(msg.header.stamp))
        if name == "x_v":
            self._log("/tf", fm.FrameTransform(timestamp=ts, parent_frame_id="world", child_frame_id="base_link",
                                               translation=fm.Vector3(x=msg.x, y=msg.y, z=0.0),
                                               rotation=_yaw(fm, msg.theta)), log_time_ns)
            self._log("/robot/pose", fm.PoseInFrame(timestamp=ts, frame_id="world",
                                                    pose=_pose(fm, msg.x, msg.y, 0.0, msg.theta)), log_time_ns)
            self._trace.append(fm.Point3(x=msg.x, y=msg.y, z=0.01))
            line = fm.LinePrimitive(type=fm.LinePrimitiveLineType.LineStrip, thickness=0.03,
                                    points=list(self._trace), color=_color(fm, TRACE))
            self._log("/robot/trace", fm.SceneUpdate(entities=[fm.SceneEntity(
                timestamp=ts, frame_id="world", id="trace", lines=[line])]), log_time_ns)
        elif name == "path":
            pts = [fm.Point3(x=p.x, y=p.y, z=0.02) for p in msg.points]
            ents = [fm.SceneEntity(timestamp=ts, frame_id="world", id="path", lines=[fm.LinePrimitive(
                type=fm.LinePrimitiveLineType.LineStrip, thickness=0.05, points=pts, color=_color(fm, PATH))]
                if len(pts) >= 2 else None)]
            ents.append(fm.SceneEntity(timestamp=ts, frame_id="world", id="goal", spheres=[fm.SpherePrimitive(
                pose=_pose(fm, msg.goal_x, msg.goal_y, 0.05), size=fm.Vector3(x=0.15, y=0.15, z=0.15),
                color=_color(fm, PATH))], texts=[fm.TextPrimitive(
                    pose=_pose(fm, msg.goal_x, msg.goal_y, 0.4), billboard=True, font_size=14.0,
                    scale_invariant=True, color=_color(fm, PATH), text=f"goal ({msg.status})")]))
            self._log("/path", fm.SceneUpdate(entities=ents), log_time_ns)
        elif name == "map_obj":
            ents = []
            for o in msg.objects:
                person = o.label == "person"
                r = o.radius if o.radius > 0 else (0.25 if person else 0.12)
                h = OBJECT_HEIGHT.get(o.label, 0.6)
                ents.append(fm.SceneEntity(
                    timestamp=ts, frame_id="world", id=f"obj{o.id}",
                    lifetime=fm.Duration(1, 0),
                    cylinders=[fm.CylinderPrimitive(pose=_pose(fm, o.x, o.y, 0.5 * h),
                                                    size=fm.Vector3(x=2 * r, y=2 * r, z=h), bottom_scale=1.0,
                                                    top_scale=1.0, color=_color(fm, PERSON if person else OBJECT, 0.6))],
                    texts=[fm.TextPrimitive(pose=_pose(fm, o.x, o.y, h + 0.15), billboard=True, font_size=12.0,
                                            scale_invariant=True, color=_color(fm, (1, 1, 1)),
                                            text=f"{o.label} {o.id}" + (f" {math.hypot(o.vx, o.vy):.2f} m/s"
                                                                       if person and o.v_std > 0 else ""))]))
            self._log("/map", fm.SceneUpdate(entities=ents), log_time_ns)
        elif name == "t_obj":
            ents = []
            for tr in msg.trajectories:
                if tr.label != "person" or len(tr.points) < 2:
                    continue
                lines = [fm.LinePrimitive(type=fm.LinePrimitiveLineType.LineStrip, thickness=0.04,
                                          points=[fm.Point3(x=p.x, y=p.y, z=0.03) for p in tr.points],
                                          color=_color(fm, PREDICTED))]
                lines += [fm.LinePrimitive(type=fm.LinePrimitiveLineType.LineStrip, thickness=0.01,
                                           points=_circle(fm, p.x, p.y, p.sigma), color=_color(fm, PREDICTED, 0.5))
                          for p in tr.points if p.sigma > 0]
                ents.append(fm.SceneEntity(timestamp=ts, frame_id="world", id=f"pred{tr.id}",
                                           lifetime=fm.Duration(1, 0), lines=lines))
            self._log("/persons/predicted", fm.SceneUpdate(entities=ents), log_time_ns)
        elif name == "camera":
            self._log("/camera", fm.RawImage(timestamp=ts, frame_id="camera", width=msg.width, height=msg.height,
                                             encoding=msg.encoding, step=3 * msg.width, data=bytes(msg.data)),
                      log_time_ns)
        elif name == "bboxes":
            its = _stamp(fm, self.wall(msg.image_stamp))
            boxes, texts = [], []
            for b in msg.boxes:
                x0, y0, x1, y1 = b.cx - b.w / 2, b.cy - b.h / 2, b.cx + b.w / 2, b.cy + b.h / 2
                col = _color(fm, PERSON if b.label == "person" else OBJECT)
                boxes.append(fm.PointsAnnotation(timestamp=its, type=fm.PointsAnnotationType.LineLoop,
                                                 points=[fm.Point2(x=x0, y=y0), fm.Point2(x=x1, y=y0),
                                                         fm.Point2(x=x1, y=y1), fm.Point2(x=x0, y=y1)],
                                                 outline_color=col, thickness=2.0))
                texts.append(fm.TextAnnotation(timestamp=its, position=fm.Point2(x=x0, y=max(0.0, y0 - 2)),
                                               text=f"{b.label} {b.score:.2f}", font_size=10.0, text_color=col))
            self._log("/camera/boxes", fm.ImageAnnotations(points=boxes, texts=texts), log_time_ns)
        elif name == "control_cmds":
            self._log("/control_cmds", {"stamp": msg.header.stamp, "v": msg.v, "w": msg.w, "status": msg.status,
                                        "solve_time": msg.solve_time}, log_time_ns)
        elif name == "safety":
            self._log("/safety", {"stamp": msg.header.stamp, "action": msg.action, "v": msg.v, "w": msg.w,
                                  "cmd_v": msg.cmd_v, "cmd_w": msg.cmd_w, "held": msg.held, "reason": msg.reason},
                      log_time_ns)

    def on_stats(self, process: str, body: dict, log_time_ns: int) -> None:
        """A process's loop counters (<namespace>/@stats/<process>, docs/wire-format.md) -> /loops."""
        self._log("/loops", {"process": process, **body}, log_time_ns)


# ---- live --------------------------------------------------------------------------------------------------
def start_view(session, namespace: str, host: str = "127.0.0.1", port: int = 8765):
    """A Foxglove WebSocket server fed from the bus; returns (server, bridge, subscribers)."""
    import msgpack

    from common.clock import STATS_KEY
    foxglove, _, _ = _fg()
    ctx = foxglove.Context()
    server = foxglove.start_server(name="pillars", host=host, port=port, context=ctx)
    bridge = FoxgloveBridge(ctx)
    lock = threading.Lock()

    def keeper(name):
        model = TOPICS[name].model

        def keep(sample) -> None:
            try:
                msg = m.decode(sample.payload.to_bytes(), model)
            except m.DecodeError:
                return
            with lock:
                bridge.on(name, msg, time.time_ns())
        return keep

    def stats(sample) -> None:
        try:
            body = msgpack.unpackb(sample.payload.to_bytes(), raw=False)
        except Exception:
            return
        with lock:
            bridge.on_stats(str(sample.key_expr).rsplit("/", 1)[-1], body if isinstance(body, dict) else {},
                            time.time_ns())

    subs = [session.declare_subscriber(TOPICS[n].key(namespace), keeper(n)) for n in TOPICS]
    subs.append(session.declare_subscriber(f"{namespace}/{STATS_KEY}/*", stats))
    return server, bridge, subs


def _cmd_view(a) -> int:
    from pillars.tools.topics import session_or_status
    opened = session_or_status(a, "view")
    if isinstance(opened, int):
        return opened
    session, ns = opened
    server, bridge, subs = start_view(session, ns, a.host, a.port)
    print(f"Foxglove: open a connection to ws://{a.host}:{server.port} (Ctrl-C to stop)", flush=True)
    t_end = time.monotonic() + a.duration if a.duration else math.inf
    try:
        while time.monotonic() < t_end:
            time.sleep(min(1.0, max(0.0, t_end - time.monotonic())))
    except KeyboardInterrupt:
        pass
    finally:
        for s in subs:
            s.undeclare()
        server.stop()
        session.close()
    print(json.dumps(bridge.logged))
    return 0


# ---- export ------------------------------------------------------------------------------------------------
def export_foxglove(src: str | Path, dst: str | Path) -> dict[str, int]:
    """A pillars recording -> an MCAP file of Foxglove's well-known types, at wall times."""
    from pillars.system.record import FileTimes, read_recording
    foxglove, _, _ = _fg()
    rec = read_recording(src)
    times = FileTimes.wall_of(rec.metadata)

    def wall(t: float) -> float:
        return times.to_ns(t) / 1e9

    ctx = foxglove.Context()
    with foxglove.open_mcap(str(dst), allow_overwrite=True, context=ctx):
        bridge = FoxgloveBridge(ctx, wall)
        for r in sorted(rec.messages, key=lambda r: r.log_time):
            try:
                msg = m.decode(r.data, TOPICS[r.name].model)
            except (m.DecodeError, KeyError):
                continue
            bridge.on(r.name, msg, times.to_ns(r.log_time))
    return {k: v for k, v in bridge.logged.items() if v}


def _cmd_export(a) -> int:
    if not a.foxglove:
        print("pillars export: say the output: --foxglove OUT.mcap")
        return 2
    try:
        counts = export_foxglove(a.recording, a.foxglove)
    except (OSError, ValueError) as e:
        print(f"pillars export: {e}")
        return 2
    print(f"{a.foxglove}: " + ", ".join(f"{k} {v}" for k, v in counts.items()))
    return 0


def register(sub) -> None:
    from common.runtime import add_deployment_arguments as common_args
    p = sub.add_parser("view", help="the pipeline live in Foxglove (a foxglove-sdk WebSocket server fed from "
                                    "the bus)")
    common_args(p)
    p.add_argument("--host", default="127.0.0.1", help="address the WebSocket server listens on")
    p.add_argument("--port", type=int, default=8765, help="its port (0: any free one)")
    p.add_argument("--duration", type=float, default=0.0, help="stop after this many seconds")
    p.set_defaults(fn=_cmd_view)
    p = sub.add_parser("export", help="a recording in another format: --foxglove OUT.mcap (Foxglove's types)")
    p.add_argument("recording")
    p.add_argument("--foxglove", metavar="OUT", help="write an MCAP of Foxglove well-known types here")
    p.set_defaults(fn=_cmd_export)
