"""The simulated Loomo's robot loop: six protocol servers around the world model.

It serves base_port+0..+5 (original-system.md §d) in one of two app loops (robot.app_loop):

* lockstep (default), the paper-era app (§c.6), on one thread: send one image (+1) and one state (+2), block on
  the 100-byte box frame (+5, one recv()), look its boxes up in *this* image's depth and send the positions to
  +4 and +3, block on the 8-byte command (+0, one recv()), apply the app's rules, sleep 0.1 s.  Reads and sends
  block without a timeout, as the app's do; meanwhile the base drives on (physics on its own thread).  The
  app's rules: a command with |w| >= 2 rad/s is ignored (the base keeps the last one); under 0.5 m of front
  ultrasonic range (mean of the last three readings) v becomes min(0, 0.2 - v_now) and w 0, v_now the base's
  measured speed (original-system.md §c.6: a brake, whatever was asked: a robot under 0.2 m/s stands, one faster
  is sent backwards by the excess, and none backs away or turns).  A short read (a frame
  the PC split) is decoded as the app would, zero-filled, and counted: the app never finds the framing again.
* stream: the image every 0.1 s and odometry every 0.05 s whatever the PC does (each client has its own
  threads; a slow image reader loses frames in a one-frame mailbox, its kernel send buffer bounded to one
  image), every box frame answered, the newest command applied as it comes.

Both: physics runs at 100 Hz of pipeline time whatever the clients do.  A command the base cannot drive
(|v| above robot.v_max_physical: a float packed with the wrong byte order reads as one) is refused, not clipped,
and the robot stops.  Losing the +0 client stops the robot (v = w = 0), and so does a client that stops sending: no
command frame for robot.command_timeout and the robot stands (v = w = 0) until the next one (a gateway frozen with
SIGSTOP kept its connection open, and the robot drove its last command on for 3 s and 0.74 m; the real app has
no such watchdog: this simulator's base does).
"""
from __future__ import annotations

import logging
import math
import threading
from collections import deque
from dataclasses import replace

import numpy as np

from common import loomo as lp
from common.clock import Clock
from common.geometry import world_to_body

from .camera import Appearance, BodyStyle, PinholeCamera, RenderBody, SceneRenderer
from .depth import DepthLookup
from .truth import Truth, TruthRecorder
from .world import PHYSICS_DT, GoalMonitor, World

IMAGE_PERIOD_STEPS = 10      # 0.1 s of pipeline time (stream)
APP_SLEEP = 0.1              # [s] the lock-step app's sleep between two steps (§c.6)
APP_W_IGNORED = 2.0          # [rad/s] the app ignores a command with |w| at least this
APP_ULTRASONIC_MEAN = 3      # readings averaged (robot.ultrasonic_stop: the app's threshold)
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
        self.app_loop = cfg.robot.app_loop
        self.cmd_refused = 0                   # commands the base cannot drive (|v| > v_max_physical)
        # lock-step app: the world is stepped on the physics thread and read (render, odometry) on the app's
        self._world_lock = threading.Lock()
        self._ultrasonic: deque[float] = deque(maxlen=APP_ULTRASONIC_MEAN)
        self.app = {"cycles": 0, "cmd_ignored_w": 0, "ultrasonic_stops": 0, "short_reads": 0, "cmd_backlog": 0,
                    "no_client": 0}
        self.cycle_periods: list[float] = []   # [s] pipeline time between two steps' starts
        # [s] pipeline time each command read had waited in the socket (the kernel's arrival stamp; with a command
        # queued behind it the kernel may have merged the two and stamped the newer: such reads are cmd_backlog)
        self.cmd_waits: list[float] = []
        self.box_waits: list[float] = []       # [s] pipeline time blocked on each box frame

    # -- servers ----------------------------------------------------------------------------------------------
    def open(self) -> "SimRobot":
        """Bind all six ports (raises OSError naming the port if one is taken)."""
        specs = {s.offset: s for s in lp.PORTS}
        direct = self.app_loop == "lockstep"
        try:
            for off, spec in specs.items():
                port = spec.port(self.base_port)
                # an active client keeps its port (wall seconds: the watchdog's time at this clock's rate)
                kw = dict(logger=self.log, takeover_idle=self.cfg.robot.command_timeout / self.clock.rate)
                if direct:
                    # the app's own thread reads and sends (blocking, one recv() per read); a lock-step client
                    # is active once per cycle, so it keeps its port for a few cycles of silence
                    kw["takeover_idle"] = max(kw["takeover_idle"], 4 * APP_SLEEP / self.clock.rate)
                    srv = lp.ProtocolServer(self.host, port, spec.name, transmit=not spec.to_robot, direct=True,
                                            on_disconnect=self._on_cmd_disconnect if off == lp.PORT_CMD else None,
                                            **kw)
                elif off == lp.PORT_CMD:
                    srv = lp.ProtocolServer(self.host, port, spec.name, transmit=False,
                                            frame_size=spec.frame_size(self.ds), on_frame=self._on_cmd_frame,
                                            on_disconnect=self._on_cmd_disconnect, **kw)
                elif off == lp.PORT_BOXES:
                    srv = lp.ProtocolServer(self.host, port, spec.name, transmit=False,
                                            frame_size=spec.frame_size(self.ds), on_frame=self._on_box_frame, **kw)
                else:
                    srv = lp.ProtocolServer(self.host, port, spec.name, transmit=True,
                                            send_buffer=spec.frame_size(self.ds), **kw)
                try:
                    srv.start()
                except OSError as e:
                    raise OSError(f"cannot listen on {self.host}:{port} ({spec.name}): {e.strerror or e}") from None
                self.servers[off] = srv
        except OSError:
            self.close()
            raise
        self.log.info("simulated Loomo listening on %s:%d..%d (image %dx%d BGR, %s app loop)", self.host,
                      self.base_port, self.base_port + 5, self.camera.width, self.camera.height, self.app_loop)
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

    def _refused(self, cmd: tuple[float, float]) -> bool:
        """A command the base cannot drive is a client's bug (seen: floats packed big-endian, driven backwards
        at 1.9 m/s once clipped): refused, and the robot stops."""
        if abs(cmd[0]) <= self.cfg.robot.v_max_physical:
            return False
        self.cmd_refused += 1
        if self.cmd_refused <= 5 or self.cmd_refused % 100 == 0:
            self.log.error("command (%.3g, %.3g) refused (#%d): |v| above the base's %.1f m/s (byte order?); "
                           "robot stops", cmd[0], cmd[1], self.cmd_refused, self.cfg.robot.v_max_physical)
        return True

    def _execute(self, cmd: tuple[float, float]) -> None:
        """A command frame's (v, w), as the base takes it (the watchdog counts from here)."""
        with self._cmd_lock:
            if self._cmd_timed_out:
                self._cmd_timed_out = False
                self.log.info("command frames resumed")
            self._cmd, self._cmd_at = cmd, self.clock.now()
            self.cmd_frames += 1

    def _on_cmd_frame(self, frame: bytes) -> None:
        cmd = self._cmd_validator(frame)
        if cmd is None:
            return
        self._execute((0.0, 0.0) if self._refused(cmd) else cmd)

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

    def _state_frame(self) -> bytes:
        o = self.world.odom
        return lp.encode_state(o.pose[0], o.pose[1], o.pose[2], o.v, o.w)

    def _send_state(self) -> None:
        srv = self.servers.get(lp.PORT_STATE)
        if srv is not None and srv.connected:
            srv.send(self._state_frame())

    # -- loop -------------------------------------------------------------------------------------------------
    def run(self, stop: threading.Event, endless: bool = False) -> str:
        """Run until goal_reached, timeout (scenario.duration_max) or `stop` (interrupted).
        endless (`pillars up`): goal and timeout are logged, and the robot keeps serving until `stop`."""
        self.t0 = self.clock.now()
        self._duration_max = self.scenario.duration_max
        self._next_record = 0
        if endless:
            self.recorder.keep = ENDLESS_TRACE_KEEP
        if self.app_loop == "lockstep":
            return self._run_lockstep(stop, endless)
        return self._run_stream(stop, endless)

    def _advance(self, endless: bool) -> str | None:
        """Physics up to now (pipeline time): "goal_reached" or "timeout" when the run ends, else None."""
        w = self.world
        target = int(math.floor((self.clock.now() - self.t0) / PHYSICS_DT + 1e-9))
        ended = None
        while w.steps < target:
            if w.steps >= self._next_record:
                self.recorder.sample(*self.command)
                self._next_record = w.steps + RECORD_PERIOD_STEPS
            v, wc = self.command
            w.step(v, wc, PHYSICS_DT)
            if self.goal.update(w.t, w.robot.pose[:2], w.robot.v):
                ended = "goal_reached"
                break
            if w.t >= self._duration_max - 1e-9:
                ended = "timeout"
                break
        if ended and endless:
            if self.outcome != ended:
                self.log.info("%s at t=%.1f s; still serving (endless mode)", ended, w.t)
            self.outcome = ended
            self._duration_max = float("inf")
            ended = None
        if ended:
            self.recorder.sample(*self.command)
            self.outcome = ended
        return ended

    def _wait_next_step(self, stop: threading.Event) -> None:
        wait = (self.world.steps + 1) * PHYSICS_DT - (self.clock.now() - self.t0)
        if wait > 0:
            self.clock.sleep(wait, stop)

    def _run_stream(self, stop: threading.Event, endless: bool) -> str:
        w = self.world
        next_image = next_state = 0
        while True:
            if stop.is_set():
                self.outcome = "interrupted"
                break
            if self._advance(endless):
                break
            # sensors at the newest physics state (missed periods are skipped, not bunched)
            if w.steps >= next_state:
                self._send_state()
                next_state = (w.steps // STATE_PERIOD_STEPS + 1) * STATE_PERIOD_STEPS
            if w.steps >= next_image:
                self._send_image()
                next_image = (w.steps // IMAGE_PERIOD_STEPS + 1) * IMAGE_PERIOD_STEPS
            self._wait_next_step(stop)
        return self.outcome

    # -- the lock-step app ----------------------------------------------------------------------------------
    def _run_lockstep(self, stop: threading.Event, endless: bool) -> str:
        done = threading.Event()        # the run ended (goal, timeout, stop): the app's blocking calls return

        def physics() -> None:
            try:
                while not stop.is_set():
                    with self._world_lock:
                        ended = self._advance(endless)
                    if ended:
                        return
                    self._wait_next_step(stop)
                self.outcome = "interrupted"
            finally:
                done.set()

        thread = threading.Thread(target=physics, name="loomo-sim-physics", daemon=True)
        thread.start()
        try:
            last_start = None
            while not done.is_set():
                t_start = self.clock.now()
                if last_start is not None:
                    self.cycle_periods.append(t_start - last_start)
                last_start = t_start
                self._app_step(done)
                self.clock.sleep(APP_SLEEP, done)
        finally:
            done.set()
            thread.join(timeout=5.0)
        return self.outcome

    def _app_step(self, done: threading.Event) -> None:
        """One step of the paper-era app (original-system.md §c.6)."""
        srv = self.servers
        # without a command client the app stops the base and skips the step (§c.6); the reference does not say
        # what it does with another port lacking its client (its recv() on 8085 would block for good): the same
        if len(srv) < len(lp.PORTS) or not all(s.connected for s in srv.values()):
            self.app["no_client"] += 1
            with self._cmd_lock:           # ExecuteCmd(0, 0): not a command frame (the watchdog is not fed)
                self._cmd = (0.0, 0.0)
            return
        self.app["cycles"] += 1
        with self._world_lock:
            image, depth = self.render()
            state = self._state_frame()
            rc = self.cfg.robot
            self._ultrasonic.append(self.world.ultrasonic(rc.footprint_radius, rc.ultrasonic_half_angle,
                                                          rc.ultrasonic_range))
        srv[lp.PORT_IMAGE].send_direct(lp.encode_image(image, self.ds), done)
        srv[lp.PORT_STATE].send_direct(state, done)
        # block on the 25 floats, look them up in this image's depth, answer on +4 and +3
        t_box = self.clock.now()
        r = srv[lp.PORT_BOXES].read_once(lp.PORTS[lp.PORT_BOXES].frame_size(self.ds), done)
        if r is not None:
            self.box_waits.append(self.clock.now() - t_box)
            boxes = self._box_validator(self._as_read(r, lp.PORTS[lp.PORT_BOXES].frame_size(self.ds), "boxes (+5)"))
            if boxes is not None:
                self.box_frames += 1
                out = lp.encode_positions(self.lookup.update(boxes, depth))
                for off in (lp.PORT_POS_PRED, lp.PORT_POS_MAP):
                    srv[off].send_direct(out, done)
        # block on the 2 floats
        r = srv[lp.PORT_CMD].read_once(lp.PORTS[lp.PORT_CMD].frame_size(self.ds), done)
        if r is None:
            return
        self.cmd_waits.append(r.waited * self.clock.rate)
        if r.queued:
            self.app["cmd_backlog"] += 1     # a newer command was already waiting: this one was stale
        cmd = self._cmd_validator(self._as_read(r, 8, "cmd (+0)"))
        if cmd is None:
            return
        v, w = cmd
        if abs(w) >= APP_W_IGNORED:
            self.app["cmd_ignored_w"] += 1
            return
        if self._refused(cmd):
            self._execute((0.0, 0.0))
            return
        if sum(self._ultrasonic) / len(self._ultrasonic) < self.cfg.robot.ultrasonic_stop:   # the app's safeControl
            ruled = (min(0.0, 0.2 - self.world.robot.v), 0.0)      # v_now: the base's speed, not the command
            if ruled != (v, w):             # counted when the rule changed the command (reversing included)
                self.app["ultrasonic_stops"] += 1
            v, w = ruled
        self._execute((v, w))

    def _as_read(self, r: "lp.DirectRead", size: int, name: str) -> bytes:
        """The app's buffer after one recv(): a short read leaves the rest zero (and the app's framing lost)."""
        if len(r.data) >= size:
            return r.data[:size]
        self.app["short_reads"] += 1
        if self.app["short_reads"] <= 5:
            self.log.error("%s: one recv() returned %d of %d bytes (the PC split a frame): the real app reads "
                           "the rest as the next frame", name, len(r.data), size)
        return r.data + bytes(size - len(r.data))

    def stats(self) -> dict:
        out = {"cmd_frames": self.cmd_frames, "cmd_timeouts": self.cmd_timeouts, "box_frames": self.box_frames,
               "cmd_rejected": self._cmd_validator.rejected, "box_rejected": self._box_validator.rejected}
        for off, srv in self.servers.items():
            out[f"port{off}_accepts"] = srv.accepts
            out[f"port{off}_refused"] = srv.refused
            if srv.transmit:
                out[f"port{off}_sent"] = srv.frames_sent
                out[f"port{off}_dropped"] = srv.frames_dropped
        out["cmd_refused"] = self.cmd_refused
        if self.app_loop == "lockstep":
            out.update({f"app_{k}": v for k, v in self.app.items()})
            for name, xs in (("cycle", self.cycle_periods), ("cmd_wait", self.cmd_waits), ("box_wait", self.box_waits)):
                if xs:
                    q = np.percentile(xs, [50, 99])
                    out[f"app_{name}_p50"], out[f"app_{name}_p99"] = round(float(q[0]), 4), round(float(q[1]), 4)
                    out[f"app_{name}_max"] = round(float(max(xs)), 4)
        return out

    def truth(self) -> Truth:
        return self.recorder.result(self.scenario, self.cfg, self.outcome or "interrupted", self.t0 or 0.0,
                                    self.stats())
