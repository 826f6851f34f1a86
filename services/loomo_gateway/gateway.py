"""The gateway proper: six protocol clients <-> Zenoh topics.

robot -> pipeline:  +1 image -> camera (bgr8), +2 odometry -> x_imu (odom frame), +3 positions -> p_obj
(base_link, non-empty slots only).  +4 carries the same ten floats as +3 (the original fed prediction from
it); it is connected so the robot sees the same clients as in the original set-up, checked and counted, and
not published twice.
pipeline -> robot:  bboxes -> +5 (rescaled to the robot's image size, at most five), control_cmds -> +0 through
the CommandGate and then the safety supervisor (supervisor.py: it reads x_v, map_obj or p_obj, and t_obj, and
publishes each decision on `safety`).

The robot's cycle sets the pace, so that neither direction builds a backlog against a lock-step robot (the
paper-era app: image and state, then it blocks on one box frame, then on one command, original-system.md §c.6)
nor starves a streaming one (images at 10 Hz, odometry at 20 Hz, commands read as they come):
* one box frame per image: bboxes go out only while the robot's newest image has had none; bboxes for no waiting
  image are dropped (counted).  No bboxes gateway.box_deadline after the image: an empty box frame instead, and its
  answer is not published (it would say "nothing there").
* one command per robot cycle, the newest fresh one (or (0, 0)) as the supervisor lets it through.  Each step
  of either app loop sends one state frame: that is the cycle.  When an image of the same step (within
  CYCLE_WINDOW) awaits its box exchange, the robot reads its command after it: the command goes at the
  exchange's answer (the freshest it can be); else at the first tick (every gateway.command_period) IMAGE_WAIT
  after the state.  A command more than the robot reads waits in its socket, and every later one is a cycle
  stale (the original's bug): so nothing is sent without a state frame, except one command after
  KEEPALIVE_SILENCE without any frame from the robot and none sent since its last (a lock-step app blocked on
  its command read would never start the next step, and a real base drives on meanwhile; the supervisor, with
  no fresh state, lets only (0, 0) through).  Pairing by arrival times failed under load: an image and its
  state handled more than 0.03 s apart counted as two cycles, and 5 steps of a CI run read a stale command.
Stamps are the pipeline time of receipt, except p_obj: the robot answers every box frame with one position
frame, computed from the image the boxes were found in (to within one camera period), so p_obj carries the
image_stamp of the bboxes it answers.  Stamping it on receipt instead would place objects with the robot
pose of up to 0.3 s later, about 10 cm off at 2 m range while the robot turns at 0.5 rad/s.  Each port reconnects on its own with exponential back-off.
"""
from __future__ import annotations

import logging
import math
import threading
from collections import deque
from dataclasses import dataclass, field
from types import SimpleNamespace

from common import loomo as lp
from common import messages as m
from common.clock import Clock
from common.geometry import body_to_world, world_to_body, wrap
from common.pose_history import PoseHistory
from common.topics import topic

from .command_gate import CommandGate
from .supervisor import (MapPersonVelocity, SafetySupervisor, SupervisorParams, merge_objects, objects_from_map_obj,
                         objects_from_p_obj, objects_from_t_obj, persons_from_map_obj)

LOG_EVERY = 1.0     # [s] pipeline time between two log lines of the same supervisor action
CYCLE_WINDOW = 0.1        # [s] an image this close to a state frame is of the same robot step (sent together)
IMAGE_WAIT = 0.03         # [s] a state frame's command waits this long for the image of its step
LOCKSTEP_SHARE = 0.9      # steps with an image above this share: the robot sends one with every state
IMAGE_SHARE_GAIN = 0.2    # of the running share, per step
KEEPALIVE_SILENCE = 1.0   # [s] no frame from the robot this long: one command all the same (once per silence)


def bboxes_to_boxes(msg: m.BBoxes, width: int, height: int) -> list[lp.Box]:
    """Boxes in the pixels of the image they were detected on -> boxes in the robot's W x H image."""
    sx, sy = width / msg.image_width, height / msg.image_height
    return [lp.Box(b.cx * sx, b.cy * sy, b.w * sx, b.h * sy, 1.0) for b in msg.boxes[:lp.N_SLOTS]]


MAX_EXTENT_RADIUS = 3.0     # [m] a wider estimate is a box/depth mismatch (a box across the room), not an object


def object_extent(x: float, y: float, box_w_px: float, fx_px: float) -> tuple[float, float, float]:
    """One answered slot -> (x, y, radius): the position as the robot gave it and the object's radius.

    An upright cylinder of radius r whose axis is at distance D and bearing b from the camera is seen between the
    two bearings tangent to it, b ± a with sin a = r / D; on the image plane those are fx·tan(b ± a), so the box
    is w = fx (tan(b + a) − tan(b − a)) = 2 fx sin 2a / (cos 2b + cos 2a) wide.  Solved for a (k = w / fx):
    2a = atan2(k, 2) + asin(k cos 2b / √(4 + k²)), and r = D sin a, with D and b those of (x, y) (the robot's
    depth lookup puts the point at the body's axis, on the box's bearing).  Before, r = w·x / (2 fx), the
    small-angle form, which is too large by 1/cos a near the object and 1/cos b off the image centre: +6 % for a
    0.4 m object at 1.2 m, +11 % at 0.45 rad bearing; with the map keeping the larger estimates, a 0.83 m gap
    between two objects was mapped 0.73 m wide and closed (mixed_sizes_clear).  The position is not moved: the
    lookup's depth is the median inside the box, which the simulated depth camera gives at the body's axis
    (measured: within 0.16 r of it for markers of radius 0.08-0.4 m and persons at 0.8-5 m) and a real one
    somewhere on the face turned to the camera, up to r nearer (r is then low by up to sin a / (1 − sin a) of
    itself; the planner's margin covers that near by, where it matters); a circle of r around that point covers
    the face the robot approaches.  The simulated widths give r to within a pixel of the body for markers and
    +30 % for persons (arms and shoulders are wider than their collision circle).  A box cut by the image border
    gives too small a radius (extent_width: unknown instead)."""
    if not (box_w_px > 0 and fx_px > 0 and x > 0):
        return x, y, 0.0
    k = box_w_px / fx_px
    b = math.atan2(y, x)
    two_a = math.atan2(k, 2.0) + math.asin(max(-1.0, min(1.0, k * math.cos(2.0 * b) / math.sqrt(4.0 + k * k))))
    return x, y, min(MAX_EXTENT_RADIUS, math.hypot(x, y) * math.sin(0.5 * two_a))


BORDER_PX = 8.0    # a box this close to the image's left or right edge is cut by it: its width says nothing
#                   (the CNN's box edges are regressed, a few px short of the border for a body cut by it: a
#                   walker's last box, 16 px wide, began 5 px from it and put him 0.28 m off his track)


def extent_width(box: lp.Box, image_w: float) -> float:
    """The box's width [px] for the extent estimate, 0 (unknown) when the image's side border cuts it."""
    if box.cx - 0.5 * box.w <= BORDER_PX or box.cx + 0.5 * box.w >= image_w - BORDER_PX:
        return 0.0
    return box.w


DEPTH_SHIFT_MAX = 0.5   # a slot is dropped when its object moved more than this fraction of its box's width in the
#                        image between the boxes' frame and the robot's depth frame (depth_frame_mismatch)


def depth_frame_mismatch(p: tuple[float, float], pose_image, pose_depth, box_w_px: float, fx_px: float) -> bool:
    """True when the robot's depth lookup of one slot cannot have hit the object its box was drawn around.

    The robot looks every box frame up in the newest depth image it has sent (original-system.md §c.1), not in
    the image the boxes were found in: while the robot turns at 1 rad/s, one camera period (0.1 s) moves a
    marker 31 px across the image, more than its box is wide, and the lookup measures the floor or the wall
    behind: the answer is a phantom on the box's bearing at a wrong range (seen here as two phantom markers
    after a turn in place, one 0.3 m from the goal, which blocked the run for good).  p: the answered point
    (body frame at pose_image, the boxes' image time); pose_image, pose_depth: the odometry poses at the
    two frames' times.  The object's column moves by fx·|y/x − y'/x'| (p' = p seen from pose_depth); more
    than DEPTH_SHIFT_MAX of the box's width leaves less than half the box on it."""
    if box_w_px <= 0.0 or fx_px <= 0.0 or p[0] <= 0.0:
        return False
    wx, wy = body_to_world(pose_image, p[0], p[1])
    x2, y2 = world_to_body(pose_depth, wx, wy)
    if x2 <= 0.0:
        return True
    return fx_px * abs(p[1] / p[0] - y2 / x2) > DEPTH_SHIFT_MAX * box_w_px


PERSON_HEIGHT_MAX = 2.1   # [m] no person is taller (person_depth_implausible)
DEPTH_SLACK = 1.25        # ... and the box's height may be this much short of his (regressed box edges)


def person_depth_implausible(p: tuple[float, float], box_h_px: float, fy_px: float) -> bool:
    """True when a person's box is too tall for the depth the robot's lookup answered (body frame point p).

    A person of height H at depth x is H·fy/x px tall in a level camera (pitch 0; fy = fx within 0.3 %,
    original-system.md §e.8), and no less where the image's edges cut him, so his depth is at most
    PERSON_HEIGHT_MAX·fy/h (times DEPTH_SLACK).  A lookup further than that missed him and measured what
    lies behind: a crosser 1 m away, his box 217 px tall and cut by the image's side while the robot turned,
    was answered at 2.5 m, beside a head-on walker 3.2 m out, was taken for the walker, and doubled his speed
    (two_persons).  Only too far: a lookup that hits the floor in front of him cannot be told apart from a
    smaller person that way."""
    if box_h_px <= 0.0 or fy_px <= 0.0 or p[0] <= 0.0:
        return False
    return p[0] > DEPTH_SLACK * PERSON_HEIGHT_MAX * fy_px / box_h_px


def inner_edge_px(box: lp.Box, image_w: float) -> float | None:
    """The column [px] of a cut box's side inside the image (the edge of the body the camera sees), None for a
    box the image's side does not cut (extent_width)."""
    if box.cx - 0.5 * box.w <= BORDER_PX:
        return box.cx + 0.5 * box.w
    if box.cx + 0.5 * box.w >= image_w - BORDER_PX:
        return box.cx - 0.5 * box.w
    return None


def positions_to_objects(slots: list[tuple[float, float] | None], labels: list[str] | None = None,
                         widths_px: list[float] | None = None, fx_px: float = 0.0,
                         edges_px: list[float | None] | None = None, cx_px: float = 0.0) -> list[m.ObjectPosition]:
    """Answered slots -> p_obj objects.  The robot protocol has no class (only a 0/1 valid flag), so the label of
    slot i is that of box i of the box frame the positions answer (`labels`), "object" when unknown; with that
    box's width (`widths_px`, pixels of the robot's image, focal length fx_px) the object's extent is estimated
    (object_extent), else radius 0 (unknown) and the position as the robot gave it; `cut` says the box's width
    was 0 because the image's side cuts it (extent_width), and `edge_y` where that box's side inside the image
    lies, at the point's depth (its column `edges_px`, principal point cx_px: y = −x (u − cx) / fx)."""
    labels, widths_px, edges_px = labels or [], widths_px or [], edges_px or []
    out = []
    for i, p in enumerate(slots):
        if p is None:
            continue
        x, y, r = object_extent(p[0], p[1], widths_px[i], fx_px) if i < len(widths_px) else (p[0], p[1], 0.0)
        cut = i < len(widths_px) and widths_px[i] == 0.0           # extent_width: the image's side cuts it
        u = edges_px[i] if cut and i < len(edges_px) else None
        edge_y = -x * (u - cx_px) / fx_px if u is not None and fx_px > 0.0 and x > 0.0 else None
        out.append(m.ObjectPosition(x=x, y=y, radius=r, label=labels[i] if i < len(labels) else "object",
                                    cut=cut, edge_y=edge_y))
    return out


@dataclass
class SentBoxes:
    """A box frame sent to the robot and not yet answered: its positions get the image's stamp (the boxes'
    camera frame), the boxes' labels and extent widths, and depth_stamp (the newest camera frame when sent)
    tells which depth image the robot looked them up in (depth_frame_mismatch).  Lists by slot, robot px."""
    image_stamp: float
    labels: list[str] = field(default_factory=list)
    widths: list[float] = field(default_factory=list)            # extent widths (0: cut by the image's side)
    box_w: list[float] = field(default_factory=list)
    box_h: list[float] = field(default_factory=list)
    edges: list[float | None] = field(default_factory=list)      # cut boxes' inner edge columns (inner_edge_px)
    depth_stamp: float | None = None
    filler: bool = False               # an empty frame sent for want of bboxes (its answer is not published)
    bboxes_stamp: float | None = None  # header.stamp of the bboxes message (provenance)


class LoomoGateway:
    def __init__(self, cfg, host: str, bus, clock: Clock, log: logging.Logger | None = None):
        self.cfg, self.host, self.bus, self.clock = cfg, host, bus, clock
        self.log = log or logging.getLogger("loomo_gateway")
        self.ds = cfg.robot.image_downscale
        self.width, self.height = lp.image_size(self.ds)
        self.fx = lp.focal_length_px(self.ds)
        self.cx = lp.principal_column_px(self.ds)
        # the configured operational limits (control's MPC keeps within them; the supervisor only ever lowers a
        # command), and only control's messages (the topic table's publisher and frame)
        cmds = topic("control_cmds")
        self.gate = CommandGate(cfg.gateway.command_deadline, self.log, v_limit=cfg.robot.v_max,
                                w_limit=cfg.robot.w_max, source=cmds.publisher, frame=cmds.frame)
        self._pub_camera = bus.publisher("camera")
        self._pub_x_imu = bus.publisher("x_imu")
        self._pub_p_obj = bus.publisher("p_obj")
        self.supervisor = SafetySupervisor(SupervisorParams.from_config(cfg)) if cfg.safety.active else None
        self._pub_safety = bus.publisher("safety") if self.supervisor else None
        self._map_velocity = MapPersonVelocity()
        self.safety_counts: dict[str, int] = {}
        self._safety_last: tuple[str, float] = ("pass", -1e9)     # (action, pipeline time logged)
        self._latest: dict = {}
        self._bboxes_received: float | None = None
        self._perception_since = 0.0
        self._detections: tuple[float, list] | None = None   # the newest p_obj this gateway published (stamp, objects)
        self._state = lp.FrameValidator("state (+2)", lp.decode_state, self.log)
        self._positions = lp.FrameValidator("positions (+3)", lp.decode_positions, self.log)
        self._positions_pred = lp.FrameValidator("positions (+4)", lp.decode_positions, self.log)
        self.counts = {"camera": 0, "x_imu": 0, "p_obj": 0, "bboxes_sent": 0, "cmds_sent": 0, "bboxes_refused": 0}
        # box frames sent and not yet answered (FIFO; cleared when either port reconnects): the answer's
        # positions get their stamp, labels and extents (SentBoxes)
        self._box_stamps: deque[SentBoxes] = deque(maxlen=8)
        self._newest_image: float | None = None
        self._odom = PoseHistory(horizon=3.0, tolerance=0.25)      # x_imu poses, for depth_frame_mismatch
        self._drops_logged: dict[str, float] = {}                 # counter -> when last logged (_count_dropped)
        self._box_lock = threading.Lock()
        self._degraded = False          # Prediction on and its t_obj stale (logged on each change)
        # the robot's cycle (module docstring): the newest image and whether its box exchange is answered, the
        # state frame whose command is not sent yet, the newest state, the last command sent [pipeline s]
        self._cycle_lock = threading.Lock()
        self._image_waiting: float | None = None     # the newest image, while no box frame has gone for it
        self._exchange: tuple[float, bool] | None = None    # (newest image's time, its box frame answered)
        self._cycle_at = -math.inf                   # the current robot cycle's start
        self._cycle_periods: deque[float] = deque(maxlen=20)    # the last robot cycles' lengths, for the supervisor
        self._credit: float | None = None            # the current cycle's start, while its command is not sent
        self._last_frame = clock.now()               # the newest frame from the robot (any port)
        self._sent_since_frame = False               # a command went out since the robot's newest frame
        # the share of recent steps whose state came with an image: 1 for a lock-step robot (then a state's command
        # waits up to CYCLE_WINDOW for the image its step is sending: 230 kB can come tens of ms after the
        # state), about 0.5 for a stream one (then IMAGE_WAIT: half its states come alone)
        self._image_share = 0.0
        self._step_image = False
        self._filler_logged = -math.inf
        g = cfg.gateway
        handlers = {lp.PORT_IMAGE: self._on_image, lp.PORT_STATE: self._on_state,
                    lp.PORT_POS_MAP: self._on_positions, lp.PORT_POS_PRED: self._positions_pred}
        self.clients: dict[int, lp.ProtocolClient] = {}
        for spec in lp.PORTS:
            kw = {}
            if spec.offset in (lp.PORT_BOXES, lp.PORT_POS_MAP):
                kw["on_connect"] = self._forget_box_stamps
            if spec.offset in (lp.PORT_CMD, lp.PORT_STATE):
                # the robot is back (or new): no command computed for its state before that
                kw["on_connect"] = self.gate.hold_until_state
            if not spec.to_robot:
                kw = dict(frame_size=spec.frame_size(self.ds), on_frame=handlers[spec.offset])
            if spec.offset == lp.PORT_STATE:
                # odometry must be physically possible and continuous, or it is a torn frame (resynchronised)
                # (on the pipeline clock: at a clock rate above 1 the robot covers more per wall second)
                kw["frame_check"] = self.state_check = lp.StatePlausibility(
                    1.5 * cfg.robot.v_max_physical, 1.5 * 2.0 * cfg.robot.v_max_physical / cfg.robot.wheelbase,
                    self.log, clock=self.clock.now)
            self.clients[spec.offset] = lp.ProtocolClient(
                host, spec.port(cfg.robot.base_port), f"{spec.name} (+{spec.offset})",
                reconnect_min=g.reconnect_min, reconnect_max=max(g.reconnect_max, g.reconnect_min),
                logger=self.log, **kw)

    def _forget_box_stamps(self) -> None:
        with self._box_lock:
            self._box_stamps.clear()

    # -- lifecycle --------------------------------------------------------------------------------------------
    def start(self) -> None:
        self.bus.subscribe("control_cmds", self.on_control_cmds)
        self.bus.subscribe("bboxes", self.on_bboxes)
        if self.supervisor:
            self._latest["x_v"] = self.bus.latest("x_v")
            if self.cfg.estimation.mapping.active:
                self._latest["map_obj"] = self.bus.latest("map_obj")
            else:
                self._latest["p_obj"] = self.bus.latest("p_obj")
            if self.cfg.prediction.active:
                self._latest["t_obj"] = self.bus.latest("t_obj")
        for c in self.clients.values():
            c.start()
        self.log.info("connecting to the robot at %s:%d..%d (image %dx%d)", self.host, self.cfg.robot.base_port,
                      self.cfg.robot.base_port + 5, self.width, self.height)

    def shutdown(self) -> None:
        """Stop the robot (send (0, 0)) before closing every connection."""
        cmd = self.clients[lp.PORT_CMD]
        if cmd.send(lp.encode_cmd(0.0, 0.0)):
            self.log.info("sent (0, 0) to the robot")
        else:
            self.log.warning("could not send the final (0, 0): command port not connected")
        cmd.close_gracefully()
        for off, c in self.clients.items():
            if off != lp.PORT_CMD:
                c.close()
        self.log.info("gateway counts: %s; rejected frames: state %d (implausible %s, resyncs %d, re-anchored %d), "
                      "positions %d/%d; commands refused %d %s; safety decisions %s", self.counts,
                      self._state.rejected, self.state_check.rejected, self.clients[lp.PORT_STATE].resyncs,
                      self.state_check.reanchors, self._positions.rejected, self._positions_pred.rejected,
                      self.gate.rejected, self.gate.refused, self.safety_counts or "(supervisor off)")

    # -- pipeline -> robot ------------------------------------------------------------------------------------
    def on_control_cmds(self, msg: m.ControlCmds) -> None:
        self.gate.accept(msg, self.clock.now())

    def supervise(self, v: float, w: float, now: float):
        """The safety supervisor's decision on (v, w) from the newest inputs; published on `safety`."""
        p = self.supervisor.p
        x_v, age = self._latest["x_v"].get_with_age(now) if "x_v" in self._latest else (None, math.inf)
        state = None if x_v is None or not x_v.header.valid else (x_v.x, x_v.y, x_v.theta, x_v.v, x_v.w, age)
        lists = []
        # the static source (map_obj, or p_obj with Mapping off) decides staleness: it comes at a steady rate,
        # while t_obj may pause when nothing is tracked
        static_name = "map_obj" if "map_obj" in self._latest else "p_obj"
        static, static_age = (self._latest[static_name].get_with_age(now) if static_name in self._latest
                              else (None, math.inf))
        t_obj, degraded = None, ""
        if "t_obj" in self._latest:
            t_obj, t_age = self._latest["t_obj"].get_with_age(now)
            if not t_age <= p.obstacle_timeout:         # Prediction on, and stale or dead: slow (supervisor 2b)
                degraded = ("no trajectories from prediction" if t_obj is None else
                            f"prediction's newest t_obj {t_age:.2f} s old") + ": persons on the map's velocities"
            if t_obj is None or t_age > p.obstacle_timeout + 2 * self.cfg.prediction.horizon:
                t_obj = None
            if bool(degraded) != self._degraded:        # each change once, whatever the commands meanwhile
                self._degraded = bool(degraded)
                if degraded:
                    self.log.warning("safety: %s; driving at most %.2f m/s until it is back", degraded,
                                     p.v_degraded)
                else:
                    self.log.info("safety: prediction's t_obj is fresh again (%.2f s old)", t_age)
        if static is not None and static_name == "map_obj":
            self._map_velocity.update(static)
            lists.append(objects_from_map_obj(static, p, now, self._map_velocity))
            # the persons it holds, for the memory of persons out of sight (supervisor step 4)
            self.supervisor.observe_persons(persons_from_map_obj(static, t_obj, p, self._map_velocity), now,
                                            None if state is None else state[:3])
        elif static is not None and state is not None:
            lists.append(objects_from_p_obj(static, state, p))
        if t_obj is not None:                            # after map_obj: merge_objects lets the later list win
            lists.append(objects_from_t_obj(t_obj, p, now))
        # the newest detections too, for the ultrasonic zone (supervisor 3b): the map confirms an object after a
        # few detections, and a map rebuilt after an estimation restart was empty for 7 s while the camera saw the
        # marker the robot then drove up to
        detections = []
        if self._detections is not None and state is not None and now - self._detections[0] <= p.obstacle_timeout:
            detections = objects_from_p_obj(SimpleNamespace(objects=self._detections[1]), state, p)
        d = self.supervisor.update(v, w, state, merge_objects(*lists), now,
                                   static_age if static is not None else None,
                                   None if self._bboxes_received is None else now - self._bboxes_received,
                                   now - self._perception_since, control_alive=self.gate.fresh(now),
                                   degraded=degraded, robot_cycle=max(self._cycle_periods, default=0.0),
                                   detections=detections)
        self.safety_counts[d.action] = self.safety_counts.get(d.action, 0) + 1
        # one line per change of action, at most one per LOG_EVERY (a change inside the window is logged when
        # it ends, if it still holds); every decision is on `safety` anyway
        last, logged = self._safety_last
        if d.action != last and now - logged >= LOG_EVERY:
            lvl = logging.INFO if d.action in ("pass", "limit_unseen") else logging.WARNING
            self.log.log(lvl, "safety: %s (v %.2f -> %.2f, w %.2f -> %.2f)%s", d.action, d.cmd_v, d.v, d.cmd_w,
                         d.w, f": {d.reason}" if d.reason else "")
            self._safety_last = (d.action, now)
        # provenance (header.inputs): the command it judged (if it was fresh) and the inputs it judged it on
        used = {k: float(msg.header.stamp) for k, msg in ((static_name, static), ("t_obj", t_obj), ("x_v", x_v))
                if msg is not None}
        if self.gate.fresh(now):
            used["control_cmds"] = self.gate.stamp
        self._pub_safety.publish(stamp=now, inputs=used, action=d.action, v=d.v, w=d.w, cmd_v=d.cmd_v,
                                 cmd_w=d.cmd_w, clearance=d.clearance if math.isfinite(d.clearance) else None,
                                 object_id=d.object_id, stop_distance=d.stop_distance, reason=d.reason[:160],
                                 held=d.held)
        return d

    def tick(self, now: float | None = None) -> tuple[float, float] | None:
        """Called every gateway.command_period: an empty box frame for an image that waited box_deadline, and
        the robot cycle's command if it is due (module docstring).  The (v, w) sent, or None."""
        now = self.clock.now() if now is None else now
        self._box_deadline(now)
        return self._cycle_command(now, answered=False)

    def _cycle_command(self, now: float, answered: bool) -> tuple[float, float] | None:
        """The command of the robot's cycle, if due: at most one per state frame (answered: the cycle's box
        exchange has just been answered, the robot reads its command next)."""
        with self._cycle_lock:
            if self._credit is None:
                # the robot went quiet and nothing was sent since its last frame: it may be blocked on its
                # command read (this cycle's state frame lost); once, until it sends again
                if self._sent_since_frame or now - self._last_frame < KEEPALIVE_SILENCE:
                    return None
                self.counts["cmds_keepalive"] = self.counts.get("cmds_keepalive", 0) + 1
                self.log.warning("no frame from the robot for %.1f s: one command all the same (%d so far)",
                                 now - self._last_frame, self.counts["cmds_keepalive"])
            elif not answered:
                wait = CYCLE_WINDOW if self._image_share > LOCKSTEP_SHARE else IMAGE_WAIT
                if now - self._credit < wait and not self._step_image:
                    return None          # the image of this step may still be on its way
                t_image, done = self._exchange if self._exchange is not None else (-math.inf, True)
                if (not done and t_image >= self._credit - CYCLE_WINDOW
                        and now - t_image <= self.cfg.gateway.box_deadline + 2 * self.cfg.gateway.command_period):
                    return None          # the robot reads this cycle's command after its box exchange
            self._credit, self._sent_since_frame = None, True
            return self._send_command(now)

    def _robot_frame(self, now: float, state: bool) -> None:
        """Any frame from the robot; a state frame starts a cycle (each step of either app loop sends one)."""
        with self._cycle_lock:
            self._last_frame, self._sent_since_frame = now, False
            if state:
                if math.isfinite(self._cycle_at) and now - self._cycle_at < KEEPALIVE_SILENCE:
                    self._cycle_periods.append(now - self._cycle_at)
                    self._image_share += IMAGE_SHARE_GAIN * (float(self._step_image) - self._image_share)
                self._cycle_at = self._credit = now
                # an image handled just before this state is of this step
                self._step_image = self._exchange is not None and now - self._exchange[0] <= CYCLE_WINDOW

    def _box_deadline(self, now: float) -> None:
        """No bboxes for the waiting image within gateway.box_deadline: an empty box frame (a lock-step robot is
        blocked on it while its base drives on)."""
        with self._box_lock:
            t_image = self._image_waiting
            if t_image is None or now - t_image <= self.cfg.gateway.box_deadline:
                return
            self._image_waiting = None
            if self.clients[lp.PORT_BOXES].send(lp.encode_boxes([])):
                self._box_stamps.append(SentBoxes(t_image, depth_stamp=self._newest_image, filler=True))
                self.counts["bboxes_filler"] = self.counts.get("bboxes_filler", 0) + 1
        if now - self._filler_logged >= 5.0:
            self._filler_logged = now
            self.log.warning("no bboxes %.2f s after the robot's image: empty box frame sent so the robot's "
                             "loop goes on (%d so far)", now - t_image, self.counts.get("bboxes_filler", 0))

    def _send_command(self, now: float) -> tuple[float, float]:
        """The newest fresh command (or (0, 0)) once the safety supervisor has checked it, sent on +0."""
        v, w = self.gate.command(now)
        if self.supervisor:
            d = self.supervise(v, w, now)
            v, w = d.v, d.w
        try:
            frame = lp.encode_cmd(v, w)
        except lp.ProtocolError as e:          # defence in depth: the gate already refuses such commands
            self.log.error("command (%r, %r) not encodable (%s): sending (0, 0)", v, w, e)
            v, w = 0.0, 0.0
            frame = lp.encode_cmd(v, w)
        if self.clients[lp.PORT_CMD].send(frame):
            self.counts["cmds_sent"] += 1
        return v, w

    def on_bboxes(self, msg: m.BBoxes) -> None:
        if not msg.header.valid:
            self.counts["bboxes_refused"] += 1
            if self.counts["bboxes_refused"] <= 5:
                self.log.warning("bboxes with header.valid False not forwarded")
            return
        now = self.clock.now()
        if self._bboxes_received is None or now - self._bboxes_received > self.cfg.safety.obstacle_timeout:
            self._perception_since = now                # perception (re)started
        self._bboxes_received = now                     # perception's heartbeat, for the safety supervisor
        try:
            boxes = bboxes_to_boxes(msg, self.width, self.height)
            frame = lp.encode_boxes(boxes)
        except lp.ProtocolError as e:
            self.counts["bboxes_refused"] += 1
            self.log.error("bboxes not forwarded: %s", e)
            return
        with self._box_lock:
            if self._image_waiting is None:
                # a second box frame for one image would wait in a lock-step robot's socket and answer the next
                self.counts["bboxes_unasked"] = self.counts.get("bboxes_unasked", 0) + 1
                return
            if self.clients[lp.PORT_BOXES].send(frame):
                self._image_waiting = None
                self.counts["bboxes_sent"] += 1
                self._box_stamps.append(SentBoxes(
                    msg.image_stamp, [b.label for b in msg.boxes[:lp.N_SLOTS]],
                    [extent_width(b, self.width) for b in boxes], [b.w for b in boxes], [b.h for b in boxes],
                    [inner_edge_px(b, self.width) for b in boxes], self._newest_image,
                    bboxes_stamp=msg.header.stamp))

    # -- robot -> pipeline ------------------------------------------------------------------------------------
    def _on_image(self, frame: bytes) -> None:
        now = self.clock.now()
        self._pub_camera.publish(stamp=now, width=self.width, height=self.height, encoding="bgr8", data=frame)
        with self._box_lock:
            self._newest_image = self._image_waiting = now
        with self._cycle_lock:
            self._exchange = (now, False)
            if now - self._cycle_at <= CYCLE_WINDOW:
                self._step_image = True
        self._robot_frame(now, state=False)
        self.counts["camera"] += 1

    def _drop_mismatched(self, slots, image_stamp: float, depth_stamp: float | None, box_w: list[float]):
        """Slots whose depth lookup missed their object (depth_frame_mismatch) -> None (no detection), counted in
        counts["p_obj_mismatched"] and logged at most once per LOG_EVERY.  Kept as they are when either pose
        is unknown: no evidence of a mismatch."""
        if depth_stamp is None or depth_stamp <= image_stamp:
            return slots
        pose_image, pose_depth = self._odom.at(image_stamp), self._odom.at(depth_stamp)
        if pose_image is None or pose_depth is None:
            return slots
        out, dropped = list(slots), 0
        for i, p in enumerate(slots):
            if p is not None and i < len(box_w) and depth_frame_mismatch(p, pose_image, pose_depth, box_w[i],
                                                                         self.fx):
                out[i], dropped = None, dropped + 1
        if dropped:
            self._count_dropped("p_obj_mismatched", dropped, "the robot turned %.1f° between the boxes' image and its "
                                "depth image, the lookup missed them" % math.degrees(abs(wrap(pose_depth[2]
                                                                                             - pose_image[2]))))
        return out

    def _count_dropped(self, counter: str, dropped: int, reason: str) -> None:
        """Dropped p_obj slots: counted in counts[counter], logged at most once per LOG_EVERY per counter."""
        self.counts[counter] = self.counts.get(counter, 0) + dropped
        now = self.clock.now()
        if now - self._drops_logged.get(counter, -1e9) >= LOG_EVERY:
            self._drops_logged[counter] = now
            self.log.info("p_obj: %d slot(s) dropped: %s (%d so far)", dropped, reason, self.counts[counter])

    def _drop_implausible(self, slots, labels: list[str], box_h: list[float]):
        """Person slots whose depth is further than their box's height allows (person_depth_implausible) -> None,
        counted in counts["p_obj_implausible"] and logged at most once per LOG_EVERY."""
        out, dropped = list(slots), 0
        for i, p in enumerate(slots):
            if (p is not None and i < len(labels) and labels[i] == "person" and i < len(box_h)
                    and person_depth_implausible(p, box_h[i], self.fx)):
                out[i], dropped = None, dropped + 1
        if dropped:
            self._count_dropped("p_obj_implausible", dropped,
                                "persons answered further than their boxes' height allows")
        return out

    def _on_state(self, frame: bytes) -> None:
        s = self._state(frame)
        if s is None:
            return
        now = self.clock.now()
        self.gate.state_received(now)
        self._pub_x_imu.publish(stamp=now, x=s.x, y=s.y, theta=wrap(s.theta), v=s.v, w=s.w)
        self._odom.add(now, (s.x, s.y, s.theta))
        self._robot_frame(now, state=True)
        self.counts["x_imu"] += 1

    def _on_positions(self, frame: bytes) -> None:
        slots = self._positions(frame)
        if slots is None:
            return
        with self._box_lock:
            sent = self._box_stamps.popleft() if self._box_stamps else SentBoxes(self.clock.now())
        stamp = sent.image_stamp
        if not sent.filler:
            slots = self._drop_mismatched(slots, stamp, sent.depth_stamp, sent.box_w)
            slots = self._drop_implausible(slots, sent.labels, sent.box_h)
            objects = positions_to_objects(slots, sent.labels, sent.widths, self.fx, sent.edges, self.cx)
            # provenance (header.inputs): the box frame and the camera frame the positions answer
            used = {"camera": stamp} | ({} if sent.bboxes_stamp is None else {"bboxes": sent.bboxes_stamp})
            self._pub_p_obj.publish(stamp=stamp, objects=objects, inputs=used)
            self._detections = (stamp, objects)
            self.counts["p_obj"] += 1
        now = self.clock.now()
        with self._cycle_lock:
            if self._exchange is not None:
                self._exchange = (self._exchange[0], True)
        self._robot_frame(now, state=False)
        self._cycle_command(now, answered=True)
