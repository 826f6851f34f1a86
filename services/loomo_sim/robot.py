"""The simulated Loomo's robot loop: six protocol servers around the world model.

To the gateway it is indistinguishable from the real robot's app (original-system.md §c.6 / §d): it serves
base_port+0..+5, streams the image (+1, every 0.1 s) and odometry (+2, every 0.05 s), answers every 100-byte
box frame (+5) with the five positions on +3 and +4, and applies the newest (v, w) from +0.  Unlike the
paper-era app it never blocks on the PC: physics runs at 100 Hz of pipeline time whatever the clients do
(each client has its own threads; a slow image reader loses frames, never gets a torn one).  As on the real
robot, losing the +0 client stops the robot (v = w = 0), and so does a client that stops sending: no command
frame for robot.command_timeout and the robot stands (v = w = 0) until the next one (a gateway frozen with SIGSTOP
kept its connection open, and the robot drove its last command on for 3 s and 0.74 m).
"""
from __future__ import annotations

import logging
import math
import threading
from dataclasses import replace

import numpy as np

from common import loomo as lp
from common.clock import Clock
from common.geometry import world_to_body

from .camera import Appearance, BodyStyle, PinholeCamera, RenderBody, SceneRenderer
from .depth import DepthLookup
from .truth import Truth, TruthRecorder
from .world import PHYSICS_DT, GoalMonitor, World

IMAGE_PERIOD_STEPS = 10      # 0.1 s of pipeline time
STATE_PERIOD_STEPS = 5       # 0.05 s
RECORD_PERIOD_STEPS = 5      # 20 Hz truth
ENDLESS_TRACE_KEEP = 20 * 600     # endless mode: truth keeps the last 10 min (20 Hz), not a trace growing 0.6 MB/min


def appearance_of(scenario) -> Appearance | None:
    """The camera look of a scenario's `appearance:` section (None: the default flat look)."""
    spec = scenario.appearance
    if spec is None:
        return None
    ap = Appearance.random(scenario.seed if spec.seed is None else spec.seed, spec.strength)
    kw = {}
    if spec.floor is not None:
        kw["floor"] = spec.floor
    if spec.wall is not None:
        kw["wall"] = spec.wall
    if not spec.motion_blur:
        kw["exposure"] = 0.0
    if not spec.sensor_noise:
        kw["noise_std"] = kw["shot_noise"] = 0.0
    if spec.jpeg_quality is not None:
        kw["jpeg_quality"] = spec.jpeg_quality
    return replace(ap, **kw)


class SimRobot:
    def __init__(self, scenario, cfg, clock: Clock | None = None, log: logging.Logger | None = None,
                 host: str | None = None, base_port: int | None = None):
        self.scenario, self.cfg = scenario, cfg
        self.clock = clock or Clock.from_config(cfg.clock)
        self.log = log or logging.getLogger("loomo_sim")
        self.host = host or cfg.robot.host
        self.base_port = base_port or cfg.robot.base_port
        self.ds = cfg.robot.image_downscale
        self.camera = PinholeCamera.loomo(self.ds)
        self.appearance = appearance_of(scenario)
        self.renderer = SceneRenderer(self.camera, self.appearance)
        self.world = World(scenario, cfg)
        self.lookup = DepthLookup(self.camera, scenario.noise.depth_std, scenario.noise.p_miss,
                                  np.random.default_rng([scenario.seed, 1]), p_spurious=scenario.noise.p_spurious)
        self.recorder = TruthRecorder(self.world)
        self.goal = GoalMonitor(tuple(cfg.planning.goal), cfg.planning.arrive_tolerance + 0.05)
        self._cmd_lock = threading.Lock()
        self._cmd = (0.0, 0.0)                 # newest (v, w) received on +0
        self._cmd_at: float | None = None      # pipeline time of its receipt
        self.cmd_timeout = float(cfg.robot.command_timeout)
        self._cmd_timed_out = False
        self.cmd_timeouts = 0                  # times the watchdog stopped the robot
        self.cmd_frames = 0
        self.box_frames = 0
        self._depth: np.ndarray | None = None  # depth image of the newest sent frame
        self.outcome: str | None = None
        self.t0: float | None = None
        self._cmd_validator = lp.FrameValidator("cmd (+0)", lp.decode_cmd, self.log)
        self._box_validator = lp.FrameValidator("boxes (+5)", lp.decode_boxes, self.log)
        self.servers: dict[int, lp.ProtocolServer] = {}
        self._closing = False

    # -- servers ----------------------------------------------------------------------------------------------
    def open(self) -> "SimRobot":
        """Bind all six ports (raises OSError naming the port if one is taken)."""
        specs = {s.offset: s for s in lp.PORTS}
        try:
            for off, spec in specs.items():
                port = spec.port(self.base_port)
                # an active client keeps its port (wall seconds: the watchdog's time at this clock's rate)
                kw = dict(logger=self.log, takeover_idle=self.cfg.robot.command_timeout / self.clock.rate)
                if off == lp.PORT_CMD:
                    srv = lp.ProtocolServer(self.host, port, spec.name, transmit=False,
                                            frame_size=spec.frame_size(self.ds), on_frame=self._on_cmd_frame,
                                            on_disconnect=self._on_cmd_disconnect, **kw)
                elif off == lp.PORT_BOXES:
                    srv = lp.ProtocolServer(self.host, port, spec.name, transmit=False,
                                            frame_size=spec.frame_size(self.ds), on_frame=self._on_box_frame, **kw)
                else:
                    srv = lp.ProtocolServer(self.host, port, spec.name, transmit=True, **kw)
                try:
                    srv.start()
                except OSError as e:
                    raise OSError(f"cannot listen on {self.host}:{port} ({spec.name}): {e.strerror or e}") from None
                self.servers[off] = srv
        except OSError:
            self.close()
            raise
        self.log.info("simulated Loomo listening on %s:%d..%d (image %dx%d BGR)", self.host, self.base_port,
                      self.base_port + 5, self.camera.width, self.camera.height)
        return self

    def close(self) -> None:
        self._closing = True
        for srv in self.servers.values():   # kept in the dict (closed) so stats() still reads them
            srv.close()

    @property
    def command(self) -> tuple[float, float]:
        """The (v, w) the base executes now: the newest command, or (0, 0) once it is command_timeout old."""
        now = self.clock.now()
        with self._cmd_lock:
            if self._cmd_at is None or now - self._cmd_at <= self.cmd_timeout:
                return self._cmd
            if not self._cmd_timed_out:
                self._cmd_timed_out = True
                if self._cmd != (0.0, 0.0):         # counted when it stops a moving robot
                    self.cmd_timeouts += 1
                    self.log.warning("no command frame for %.2f s (timeout %.2f s): robot stops", now - self._cmd_at,
                                     self.cmd_timeout)
            return 0.0, 0.0

    def _on_cmd_frame(self, frame: bytes) -> None:
        cmd = self._cmd_validator(frame)
        if cmd is None:
            return
        with self._cmd_lock:
            if self._cmd_timed_out:
                self._cmd_timed_out = False
                self.log.info("command frames resumed")
            self._cmd, self._cmd_at = cmd, self.clock.now()
            self.cmd_frames += 1

    def _on_cmd_disconnect(self, reason: str) -> None:
        with self._cmd_lock:
            self._cmd = (0.0, 0.0)
        if not self._closing:
            self.log.warning("command client gone (%s): robot stops", reason)

    def _on_box_frame(self, frame: bytes) -> None:
        boxes = self._box_validator(frame)
        if boxes is None:
            return
        self.box_frames += 1
        depth = self._depth
        positions = [None] * lp.N_SLOTS if depth is None else self.lookup.update(boxes, depth)
        out = lp.encode_positions(positions)
        for off in (lp.PORT_POS_MAP, lp.PORT_POS_PRED):
            srv = self.servers.get(off)
            if srv is not None:
                srv.send(out)

    # -- sensors ----------------------------------------------------------------------------------------------
    def render_bodies(self) -> list[RenderBody]:
        """Everything visible, in the robot body frame at the current truth pose."""
        pose = self.world.robot.pose
        bodies = []
        for o in self.world.objects:
            bx, by = world_to_body(pose, o.x, o.y)
            bodies.append(RenderBody("object", bx, by, o.radius, o.height))
        for d in self.world.distractors:
            bx, by = world_to_body(pose, d.x, d.y)
            h = 2.0 * d.radius if d.shape == "ball" else d.height
            bodies.append(RenderBody("distractor", bx, by, d.radius, h,
                                     style=BodyStyle(shape=d.shape, colour=tuple(d.colour),
                                                     colour2=None if d.band is None else tuple(d.band),
                                                     band_at=d.band_at, round=0.4 if d.shape != "box" else 0.0)))
        for i, p in enumerate(self.world.persons):
            tp = self.world.person_time(i)
            px, py = p.position(tp)
            bx, by = world_to_body(pose, px, py)
            stride = 0.45 * p.height
            bodies.append(RenderBody("person", bx, by, p.radius, p.height,
                                     phase=2.0 * math.pi * p.walked(tp) / stride))
        return bodies

    def render(self) -> tuple[np.ndarray, np.ndarray]:
        r = self.world.robot
        return self.renderer.render(self.render_bodies(), pose=r.pose, motion=(r.v, r.w))

    def _send_image(self) -> None:
        image, depth = self.render()
        self._depth = depth     # boxes that arrive from now on refer to this frame (the newest the PC can have)
        srv = self.servers.get(lp.PORT_IMAGE)
        if srv is not None and srv.connected:
            srv.send(lp.encode_image(image, self.ds))

    def _send_state(self) -> None:
        srv = self.servers.get(lp.PORT_STATE)
        if srv is not None and srv.connected:
            o = self.world.odom
            srv.send(lp.encode_state(o.pose[0], o.pose[1], o.pose[2], o.v, o.w))

    # -- loop -------------------------------------------------------------------------------------------------
    def run(self, stop: threading.Event, endless: bool = False) -> str:
        """Run until goal_reached, timeout (scenario.duration_max) or `stop` (interrupted).
        endless (`pillars up`): goal and timeout are logged, and the robot keeps serving until `stop`."""
        self.t0 = self.clock.now()
        w = self.world
        duration_max = self.scenario.duration_max
        if endless:
            self.recorder.keep = ENDLESS_TRACE_KEEP
        next_image = next_state = next_record = 0
        while True:
            if stop.is_set():
                self.outcome = "interrupted"
                break
            now = self.clock.now() - self.t0
            target = int(math.floor(now / PHYSICS_DT + 1e-9))
            ended = None
            while w.steps < target:
                if w.steps >= next_record:
                    self.recorder.sample(*self.command)
                    next_record = w.steps + RECORD_PERIOD_STEPS
                v, wc = self.command
                w.step(v, wc, PHYSICS_DT)
                if self.goal.update(w.t, w.robot.pose[:2], w.robot.v):
                    ended = "goal_reached"
                    break
                if w.t >= duration_max - 1e-9:
                    ended = "timeout"
                    break
            if ended and endless:
                if self.outcome != ended:
                    self.log.info("%s at t=%.1f s; still serving (endless mode)", ended, w.t)
                self.outcome = ended
                duration_max = float("inf")
                ended = None
            if ended:
                self.recorder.sample(*self.command)
                self.outcome = ended
                break
            # sensors at the newest physics state (missed periods are skipped, not bunched)
            if w.steps >= next_state:
                self._send_state()
                next_state = (w.steps // STATE_PERIOD_STEPS + 1) * STATE_PERIOD_STEPS
            if w.steps >= next_image:
                self._send_image()
                next_image = (w.steps // IMAGE_PERIOD_STEPS + 1) * IMAGE_PERIOD_STEPS
            wait = (w.steps + 1) * PHYSICS_DT - (self.clock.now() - self.t0)
            if wait > 0:
                self.clock.sleep(wait, stop)
        return self.outcome

    def stats(self) -> dict:
        out = {"cmd_frames": self.cmd_frames, "cmd_timeouts": self.cmd_timeouts, "box_frames": self.box_frames,
               "cmd_rejected": self._cmd_validator.rejected, "box_rejected": self._box_validator.rejected}
        for off, srv in self.servers.items():
            out[f"port{off}_accepts"] = srv.accepts
            out[f"port{off}_refused"] = srv.refused
            if srv.transmit:
                out[f"port{off}_sent"] = srv.frames_sent
                out[f"port{off}_dropped"] = srv.frames_dropped
        return out

    def truth(self) -> Truth:
        return self.recorder.result(self.scenario, self.cfg, self.outcome or "interrupted", self.t0 or 0.0,
                                    self.stats())
