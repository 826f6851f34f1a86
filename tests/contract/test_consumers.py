"""Property-based contract: the real consumer code of each key accepts every valid message (hypothesis).

For each (key, consumer) of the topic table the functions the service calls on each message get generated
valid messages; they must not raise, and what they produce must be sane (finite, within the robot's limits)
and publishable (it validates as the consumer's own output message, which the service's publish() requires).
Two regimes (tests/contract/strategies.py): physical magnitudes with output checks, and any finite float the
schema allows ("wide") where the consumer only has to survive without an unhandled exception.
"""
from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from common import loomo as lp
from common import messages as m
from common.clock import Clock
from common.config import config_from_dict
from services.control.controller import Controller
from services.estimation.algorithms import MAPPING_ALGOS, ROBOT_STATE_ALGOS
from common.pose_history import PoseHistory
from services.loomo_gateway.gateway import IMAGE_WAIT, LoomoGateway
from services.perception.algorithms import DETECTORS
from services.perception.detector import decode_image
from services.planning.obstacles import (merge_obstacles, obstacles_from_map_obj, obstacles_from_p_obj,
                                         obstacles_from_t_obj)
from services.planning.planner import Planner
from services.prediction.algorithms import PREDICTORS
from services.prediction.service import PObjTracker, map_observations
from tests.contract.strategies import camera_messages, messages
from tests.samples import sample

NOW = 1000.0
N_EXAMPLES = 50
SETTINGS = settings(max_examples=N_EXAMPLES, deadline=None, derandomize=True,
                    suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large])
WIDE = settings(SETTINGS, max_examples=30)
# the planner's anytime search is capped so that 60 examples take seconds, not minutes
CFG = config_from_dict({"planning": {"max_iter": 60, "time_budget": 0.05}, "prediction": {"active": True}})


def header(stamp=NOW, frame="world"):
    return m.Header(stamp=stamp, seq=1, source="contract", frame=frame)


def finite(*values) -> bool:
    return all(math.isfinite(float(v)) for v in values)


# ---- fakes around the gateway: a bus whose publishers keep what they are given, clients that keep frames ----
class _Pub:
    def __init__(self, model):
        self.model, self.sent = model, []

    def publish(self, stamp=None, valid=True, **fields):
        msg = self.model(header=header(NOW if stamp is None else stamp), **fields)
        self.sent.append(msg)
        return msg


class _Bus:
    def __init__(self):
        from common.topics import topic
        self.pubs = {}
        self._topic = topic

    def publisher(self, name):
        return self.pubs.setdefault(name, _Pub(self._topic(name).model))

    def subscribe(self, name, cb):
        pass


def make_gateway(safety: bool = False, clock=None):
    """A gateway whose robot ports record what is sent.  safety False: the command gate alone (these tests are
    about what the gate forwards; the supervisor has its own below and in tests/unit/test_safety_supervisor.py)."""
    cfg = CFG if safety else CFG.model_copy(update={"safety": CFG.safety.model_copy(update={"active": False})})
    gw = LoomoGateway(cfg, "127.0.0.1", _Bus(), clock or Clock())
    frames = {lp.PORT_BOXES: [], lp.PORT_CMD: []}
    for off in frames:
        gw.clients[off].send = lambda frame, off=off: frames[off].append(frame) or True
    return gw, frames


def robot_image(gw) -> None:
    """The robot sent an image: the gateway owes it one box frame (a lock-step robot blocks on it)."""
    gw._on_image(bytes(gw.width * gw.height * 3))


def tick(gw):
    """One robot cycle: the robot sent its state, and the gateway's next tick (once an image of the same step
    would have come) sends the command it is owed."""
    gw._on_state(lp.encode_state(0.0, 0.0, 0.0, 0.0, 0.0))
    return gw.tick(gw.clock.now() + IMAGE_WAIT)


# ---- 1. camera -> perception ---------------------------------------------------------------------------------
DETECTOR = DETECTORS.make(CFG.perception.algo, CFG.perception)


def perceive(msg):
    """What perception does with one frame (services/perception/service.py)."""
    image = decode_image(msg.width, msg.height, msg.encoding, msg.data)
    return image, DETECTOR.update(image)


def test_camera_perception_one_pixel():
    msg = m.Camera(header=header(frame="camera"), width=1, height=1, data=bytes(3))
    assert perceive(msg)[1] == []


# frames from 1x1 up to the
# largest the protocol sends (640x480), fewer examples: the detector is the slow part
@settings(SETTINGS, max_examples=30)
@given(msg=camera_messages(now=NOW, min_side=1))
def test_camera_perception(msg):
    image = decode_image(msg.width, msg.height, msg.encoding, msg.data)
    assert image.shape == (msg.height, msg.width, 3)
    dets = DETECTOR.update(image)
    assert len(dets) <= CFG.perception.max_boxes
    boxes = [m.BBox(cx=d.cx, cy=d.cy, w=d.w, h=d.h, score=d.score, label=d.label) for d in dets]
    for b in boxes:
        assert 0 <= b.cx <= msg.width and 0 <= b.cy <= msg.height
        assert 0 < b.w <= msg.width and 0 < b.h <= msg.height
    m.BBoxes(header=header(frame="camera"), image_width=msg.width, image_height=msg.height,
             image_stamp=msg.header.stamp, boxes=boxes)


# ---- 2. bboxes -> loomo_gateway ----------------------------------------------------------------------------
@SETTINGS
@given(msg=messages("bboxes", now=NOW))
def test_bboxes_gateway(msg):
    gw, frames = make_gateway()
    robot_image(gw)
    gw.on_bboxes(msg)
    if not msg.header.valid:
        assert frames[lp.PORT_BOXES] == [] and gw.counts["bboxes_refused"] == 1
        return
    (frame,) = frames[lp.PORT_BOXES]
    sent = lp.decode_boxes(frame)
    assert len(sent) == lp.N_SLOTS
    sx, sy = gw.width / msg.image_width, gw.height / msg.image_height
    for b, src in zip(sent, msg.boxes):
        if b is None:                              # the protocol's empty slot: a box without area
            assert src.w * sx < 1e-30 or src.h * sy < 1e-30 or float(np.float32(src.w * sx)) == 0 \
                or float(np.float32(src.h * sy)) == 0
            continue
        assert b.cx == pytest.approx(src.cx * sx, rel=1e-6, abs=1e-3)
        assert b.h == pytest.approx(src.h * sy, rel=1e-6, abs=1e-3)


@WIDE
@given(msg=messages("bboxes", wide=True))
def test_bboxes_gateway_wide(msg):
    gw, frames = make_gateway()
    robot_image(gw)
    gw.on_bboxes(msg)                          # out-of-float32 boxes are refused and counted, never raised
    assert len(frames[lp.PORT_BOXES]) + gw.counts["bboxes_refused"] == 1


# ---- 3. p_obj -> estimation (mapping), planning and prediction (mapping off) ----------------------------------
@SETTINGS
@given(msgs=st.lists(messages("p_obj", now=NOW), min_size=1, max_size=5),
       pose=st.tuples(st.floats(-5, 5), st.floats(-5, 5), st.floats(-4, 4)))
def test_p_obj_consumers(msgs, pose):
    mapping = MAPPING_ALGOS.make(CFG.estimation.mapping.algo, CFG.estimation.mapping, CFG.robot)
    tracker = PObjTracker(CFG.estimation.mapping.range_max, CFG.estimation.mapping.motion_max, 1.0)
    x_v = m.XV(header=header(), x=pose[0], y=pose[1], theta=pose[2], v=0.0, w=0.0)
    for k, msg in enumerate(sorted(msgs, key=lambda p: p.header.stamp)):
        objs = mapping.update(msg.objects, pose, msg.header.stamp)
        m.MapObj(header=header(), objects=objs[:m.MAX_MAP_OBJECTS])               # what estimation publishes
        for o in objs:
            assert finite(o.x, o.y) and o.n_obs >= 1 and o.id >= 1
        obs = obstacles_from_p_obj(msg, x_v, CFG.planning)
        assert len(obs) == len(msg.objects)
        assert all(finite(ob.x[0], ob.y[0]) and ob.radius > 0 for ob in obs)
        for ob in tracker.update(msg.objects, pose, msg.header.stamp):
            assert finite(ob.x, ob.y) and ob.id >= 1
    near = [o for msg in msgs for o in msg.objects
            if 0 < math.hypot(o.x, o.y) <= CFG.estimation.mapping.range_max]
    if not near:                                # nothing out of range gets in (an in-range detection may still
        assert len(mapping) == 0                # be tentative, or dropped unconfirmed: mapping.min_obs)


# ---- 4. x_imu -> estimation -----------------------------------------------------------------------------------
@SETTINGS
@given(msgs=st.lists(messages("x_imu", now=NOW), min_size=1, max_size=8))
def test_x_imu_estimation(msgs):
    est = ROBOT_STATE_ALGOS.make(CFG.estimation.algo, CFG.estimation, CFG.robot)
    history = PoseHistory()
    for msg in sorted(msgs, key=lambda x: x.header.stamp):
        s = est.update(msg)
        assert finite(s.x, s.y, s.theta, s.v, s.w)
        assert -math.pi <= s.theta <= math.pi
        history.add(s.stamp, s.pose)
        m.XV(header=header(s.stamp), x=s.x, y=s.y, theta=s.theta, v=s.v, w=s.w)   # what estimation publishes
    if len(msgs) == 1:
        assert (s.x, s.y, s.theta) == (0.0, 0.0, 0.0)             # Eq. 3: x_v starts at the origin
    assert history.at(s.stamp) == pytest.approx(s.pose)


# ---- 5. x_v -> planning, control, prediction ------------------------------------------------------------------
def check_path_fields(fields):
    path = m.Path(header=header(), **fields)            # the planner's output must be publishable
    for p in path.points:
        assert abs(p.v) <= CFG.robot.v_max + 1e-9
    return path


@SETTINGS
@given(x_v=messages("x_v", now=NOW))
def test_x_v_planning(x_v):
    planner = Planner(CFG)
    obstacles = obstacles_from_map_obj(sample("map_obj"), CFG.planning)
    out = planner.update(x_v, obstacles, NOW)
    path = check_path_fields(out.path_fields())
    if path.status in ("straight", "rrt", "hold"):
        assert path.points and math.hypot(path.points[0].x - x_v.x, path.points[0].y - x_v.y) < 0.3


@SETTINGS
@given(x_v=messages("x_v", now=NOW), age=st.floats(0, 2))
def test_x_v_control(x_v, age):
    ctrl = Controller(CFG)
    path = sample("path")
    out = ctrl.update(path, 0.1, x_v, age)
    cmd = m.ControlCmds(header=header(), **out.fields())
    assert abs(cmd.v) <= CFG.robot.v_max + 1e-6 and abs(cmd.w) <= CFG.robot.w_max + 1e-6
    if not x_v.header.valid or age > CFG.control.state_timeout:
        assert (cmd.v, cmd.w, cmd.status) == (0.0, 0.0, "stop_stale_input")


@SETTINGS
@given(x_vs=st.lists(messages("x_v", now=NOW), min_size=1, max_size=6), t=st.floats(NOW - 31, NOW + 2))
def test_x_v_prediction(x_vs, t):
    history = PoseHistory()
    for x_v in sorted(x_vs, key=lambda x: x.header.stamp):      # prediction's on_x_v
        if x_v.header.valid:
            history.add(x_v.header.stamp, (x_v.x, x_v.y, x_v.theta))
    pose = history.at(t)
    assert pose is None or finite(*pose)


# ---- 6. map_obj -> planning, prediction -----------------------------------------------------------------------
@SETTINGS
@given(msg=messages("map_obj", now=NOW))
def test_map_obj_planning(msg):
    obs = obstacles_from_map_obj(msg, CFG.planning)
    assert len(obs) == len(msg.objects)
    out = Planner(CFG).update(sample("x_v"), obs, NOW)
    check_path_fields(out.path_fields())


@SETTINGS
@given(msgs=st.lists(messages("map_obj", now=NOW), min_size=1, max_size=4))
def test_map_obj_prediction(msgs):
    predictor = PREDICTORS.make(CFG.prediction.algo, CFG.prediction)
    for msg in msgs:
        predictor.observe(map_observations(msg))
        trajectories = predictor.predict(NOW)
        t_obj = m.TObj(header=header(), trajectories=trajectories[:256])   # what prediction publishes
        for tr in t_obj.trajectories:
            assert len(tr.points) == CFG.prediction.n_pred + 1
            assert finite(tr.vx, tr.vy)


# ---- 7. t_obj -> planning -------------------------------------------------------------------------------------
@SETTINGS
@given(msg=messages("t_obj", now=NOW), now=st.floats(NOW - 5, NOW + 5))
def test_t_obj_planning(msg, now):
    moving = obstacles_from_t_obj(msg, CFG.planning, now)
    assert len(moving) == len(msg.trajectories)
    for ob in moving:
        assert ob.t[0] == 0.0 and np.all(np.diff(ob.t) > 0) and ob.t[-1] <= CFG.planning.horizon
        assert np.all(np.isfinite(ob.x)) and np.all(np.isfinite(ob.y))
    merged = merge_obstacles(obstacles_from_map_obj(sample("map_obj"), CFG.planning), moving)
    check_path_fields(Planner(CFG).update(sample("x_v"), merged, now).path_fields())


# ---- 8. path -> control ---------------------------------------------------------------------------------------
@SETTINGS
@given(path=messages("path", now=NOW, max_list=12), age=st.floats(0, 4))
def test_path_control(path, age):
    ctrl = Controller(CFG)
    out = ctrl.update(path, age, sample("x_v"), 0.05)
    cmd = m.ControlCmds(header=header(), **out.fields())
    assert abs(cmd.v) <= CFG.robot.v_max + 1e-6 and abs(cmd.w) <= CFG.robot.w_max + 1e-6
    assert cmd.path_seq == path.header.seq
    if not path.points or path.status in ("no_path", "no_state") or not path.header.valid \
            or age > CFG.control.path_timeout:
        assert (cmd.v, cmd.w, cmd.status) == (0.0, 0.0, "stop_no_path")


# ---- 9. control_cmds -> loomo_gateway -------------------------------------------------------------------------
@SETTINGS
@given(msg=messages("control_cmds", now=NOW), from_control=st.booleans())
def test_control_cmds_gateway(msg, from_control):
    """Only a valid command from control (the topic table's publisher and frame), fresh, within robot.v_max and
    robot.w_max reaches the robot; anything else makes it stop."""
    gw, frames = make_gateway()
    if from_control:               # as control sends it: its source and frame, stamped now
        msg = msg.model_copy(update={"header": msg.header.model_copy(update={
            "source": "control", "frame": "world", "stamp": gw.clock.now()})})
    gw.on_control_cmds(msg)
    v, w = tick(gw)
    (frame,) = frames[lp.PORT_CMD]
    assert lp.decode_cmd(frame) == pytest.approx((v, w), rel=1e-6, abs=1e-6)
    h = msg.header
    passes = (h.valid and h.source == "control" and h.frame == "world"
              and abs(msg.v) <= CFG.robot.v_max and abs(msg.w) <= CFG.robot.w_max
              and abs(gw.clock.now() - h.stamp) <= CFG.gateway.command_deadline)
    if passes:
        assert (v, w) == (msg.v, msg.w)
    else:                          # invalid, someone else's, stale, or beyond the configured limits: stop
        assert (v, w) == (0.0, 0.0)


@pytest.mark.parametrize("case", ["beyond v_max", "beyond w_max", "other source", "x_imu payload", "stale",
                                  "from the future"])
def test_control_cmds_gateway_refuses(case):
    """Issue 12: a stray client's 0.9 m/s (under the physical 2 m/s, over v_max 0.5) was executed, and so was an
    x_imu payload published on control_cmds."""
    gw, frames = make_gateway()
    now = gw.clock.now()
    hdr = dict(stamp=now, seq=1, source="control", frame="world")
    v, w = 0.2, 0.1
    if case == "beyond v_max":
        v = CFG.robot.v_max + 0.4
    elif case == "beyond w_max":
        w = -(CFG.robot.w_max + 0.1)
    elif case == "other source":
        hdr["source"] = "teleop"
    elif case == "x_imu payload":          # what the gateway itself publishes on x_imu, decoded as control_cmds
        xi = m.XImu(header=m.Header(stamp=now, seq=1, source="loomo_gateway", frame="odom"), x=0.3, y=0.2,
                    theta=0.1, v=0.4, w=0.5)
        msg = m.ControlCmds.model_validate(xi.model_dump())
        assert (msg.v, msg.w) == (0.4, 0.5)                   # it decodes: only its header tells
        hdr = msg.header.model_dump()
        v, w = msg.v, msg.w
    elif case == "stale":
        hdr["stamp"] = now - CFG.gateway.command_deadline - 0.1
    elif case == "from the future":
        hdr["stamp"] = now + CFG.gateway.command_deadline + 0.1
    gw.on_control_cmds(m.ControlCmds(header=m.Header(**hdr), v=v, w=w))
    assert tick(gw) == (0.0, 0.0)
    assert frames[lp.PORT_CMD] == [lp.encode_cmd(0.0, 0.0)]
    expected = {"beyond v_max": "limits", "beyond w_max": "limits", "stale": "stale", "from the future": "stale"}
    assert gw.gate.refused == {expected.get(case, "source"): 1}
    # the same command from control, fresh and within limits, passes
    gw.on_control_cmds(m.ControlCmds(header=m.Header(stamp=gw.clock.now(), seq=2, source="control", frame="world"),
                                     v=0.2, w=0.1))
    assert tick(gw) == pytest.approx((0.2, 0.1))


def control_header(stamp):
    return m.Header(stamp=stamp, seq=1, source="control", frame="world")


def test_control_cmds_gateway_supervised():
    """With the safety supervisor on, a valid command reaches the robot only with a fresh robot state and map, and
    not towards an object it could not stop for; every decision is published on `safety`."""
    from common.bus import Latest
    gw, frames = make_gateway(safety=True)
    assert gw.supervisor is not None
    clock = gw.clock
    gw.on_control_cmds(m.ControlCmds(header=control_header(clock.now()), v=0.1, w=0.0))
    assert tick(gw) == (0.0, 0.0)                           # no x_v yet: stop
    x_v, map_obj = Latest(), Latest()
    gw._latest.update({"x_v": x_v, "map_obj": map_obj})
    x_v.set(m.XV(header=header(clock.now(), frame="world"), x=0.0, y=0.0, theta=0.0, v=0.0, w=0.0), clock.now())
    map_obj.set(m.MapObj(header=header(clock.now(), frame="world"), objects=[]), clock.now())
    assert tick(gw) == (0.0, 0.0)                           # no detections from perception yet: stop
    robot_image(gw)
    gw.on_bboxes(m.BBoxes(header=header(clock.now(), frame="camera"), image_width=320, image_height=240,
                          image_stamp=clock.now(), boxes=[]))
    gw._on_positions(lp.encode_positions([]))                # the robot answers the box frame
    assert tick(gw) == (0.0, 0.0)                           # perception up for less than its warm-up: stop
    gw._perception_since -= CFG.safety.perception_warmup
    assert tick(gw) == pytest.approx((0.0, CFG.robot.w_max))   # the first drive: the look-around begins
    gw.supervisor.scan_done = True                           # (the look-around itself: tests/unit/test_safety_...)
    assert tick(gw) == pytest.approx((0.1, 0.0))            # a crawl with nothing about: as sent
    map_obj.set(m.MapObj(header=header(clock.now(), frame="world"), objects=[m.MappedObject(
        id=1, x=0.385, y=0.0, label="object", first_seen=0.0, last_seen=0.0, n_obs=3)]), clock.now())
    v, w = tick(gw)                                         # 0.015 m from the footprint: 0.1 m/s would touch
    assert v < 0.1 * 0.5 and w == 0.0
    decisions = gw.bus.pubs["safety"].sent
    assert [d.action for d in decisions][:5] == ["no_state", "no_perception", "no_perception", "look", "pass"]
    assert decisions[-1].action in ("slow", "stop") and decisions[-1].clearance >= CFG.safety.margin
    assert decisions[-1].object_id == 1 and decisions[-1].cmd_v == pytest.approx(0.1)


F32_MAX = float(np.finfo(np.float32).max)


def test_control_cmds_gateway_beyond_physical_limits():
    """Beyond what the robot can do (and beyond float32): refused, the robot is told to stop."""
    gw, frames = make_gateway()
    gw.on_control_cmds(m.ControlCmds(header=control_header(Clock().now()), v=0.0, w=1e39))
    tick(gw)
    assert frames[lp.PORT_CMD] == [lp.encode_cmd(0.0, 0.0)]     # refused: the robot is told to stop


@WIDE
@given(msg=messages("control_cmds", wide=True).filter(lambda c: abs(c.v) <= F32_MAX and abs(c.w) <= F32_MAX))
def test_control_cmds_gateway_wide(msg):
    """Any valid control_cmds within float32 (beyond the robot's limits it is refused): the gateway's tick does not
    raise, and what reaches the robot is a finite float32 pair."""
    gw, frames = make_gateway()
    gw.on_control_cmds(msg)
    tick(gw)
    (frame,) = frames[lp.PORT_CMD]
    assert finite(*lp.decode_cmd(frame))


class _ManualClock:
    def __init__(self, t: float = 1000.0):
        self.t = t

    def now(self) -> float:
        return self.t


def test_the_gateway_sends_one_command_per_robot_step_at_the_answer_of_its_box_exchange():
    """Issue 13: the lock-step robot reads one command per step, after answering the step's box frame.  The
    command goes at that answer, however far apart the gateway handled the step's image and state (pairing them
    by a 0.03 s window counted one step as two under load: a command too many, and every later one stale);
    no state frame, no command, but for one after a second of silence with none sent since the robot's last
    frame."""
    clock = _ManualClock()
    gw, frames = make_gateway(clock=clock)
    image, state = bytes(gw.width * gw.height * 3), lp.encode_state(0.0, 0.0, 0.0, 0.0, 0.0)
    boxes = m.BBoxes(header=header(clock.t, frame="camera"), image_width=320, image_height=240,
                     image_stamp=clock.t, boxes=[])
    for _step in range(3):
        gw._on_image(image)
        clock.t += 0.06                                  # the state handled 60 ms after the image
        gw._on_state(state)
        for _ in range(3):                               # ticks while perception works: nothing yet
            clock.t += 0.05
            assert gw.tick() is None
        gw.on_bboxes(boxes.model_copy(update={"image_stamp": clock.t}))
        n = len(frames[lp.PORT_CMD])
        gw._on_positions(lp.encode_positions([]))        # the robot answers: its command goes now
        assert len(frames[lp.PORT_CMD]) == n + 1
        for _ in range(4):                               # the robot sleeps: no second command this step
            clock.t += 0.05
            assert gw.tick() is None
    assert len(frames[lp.PORT_CMD]) == 3 and len(frames[lp.PORT_BOXES]) == 3
    # a stream robot's state between images: sent at the tick (no exchange waits for it)
    clock.t += 0.05
    gw._on_state(state)
    clock.t += IMAGE_WAIT + 1e-3
    assert gw.tick() is not None and len(frames[lp.PORT_CMD]) == 4
    # silence after a command: nothing; silence with none sent since the robot's last frame: one, once
    clock.t += 2.0
    assert gw.tick() is None
    gw._on_image(image)                                  # (its state frame lost)
    clock.t += 0.5
    assert gw.tick() is None                             # (the empty box frame of box_deadline goes meanwhile)
    gw._on_positions(lp.encode_positions([]))
    clock.t += 1.1
    assert gw.tick() is not None and gw.counts["cmds_keepalive"] == 1
    clock.t += 1.1
    assert gw.tick() is None and len(frames[lp.PORT_CMD]) == 5
