"""The safety supervisor: the last check on every command before it reaches the robot, apart from planning.

The role the original system left to the Loomo's ultrasonic sensor, and that Autoware gives its obstacle-stop
and command gate.  `SafetySupervisor.update(cmd, x_v, objects, now) -> Decision`, once per command sent:

1. State.  No robot state (x_v) younger than state_timeout, or no obstacle knowledge (map_obj, or p_obj
   with Mapping off) or no detections (bboxes, empty ones included) younger than obstacle_timeout, or
   perception up for less than perception_warmup (its detections must reach the map and a plan first), while
   the robot is asked to move: stop ("no_state" / "no_map" / "no_perception"; asked to stand still, (0, 0)
   passes).  Driving blind is never the fallback.
1b. Looking around.  Before its first drive (the first command that moves it once step 1 lets it), the robot
   turns in place to scan_angle on either side of its heading and back ("look"; once begun it goes on while
   control is alive, whatever control asks, and pauses when it is not; step 4 waits for it): at start-up it
   has seen only ±fov_half ahead, and a person standing beside it, who walks into its path later, would stay
   unseen (step 4).
2. Unseen ground.  The camera and its depth lookup only locate what lies within ±robot.camera_fov_half of the
   heading.  The point where the robot would stand still after braking from the command (below) must have
   been inside that cone both now and `seen_time` ago (perception, mapping and planning need that long to
   put an object there on the map); otherwise the forward speed is capped at v_unseen (the robot may still
   turn: turning in place moves no part of a round footprint, and it is how the camera gets to see).
2b. Degraded inputs.  An input the robot can drive without, stale (the gateway names it in `degraded`: Prediction
   on and its t_obj older than obstacle_timeout, as when the process died): forwards at no more than v_degraded,
   v and w scaled together (same arc) ("limit_degraded").  Persons are then checked on the map's velocities
   (below) instead of Prediction's; slowing is what keeps that fit's larger errors small.
2c. Ground never seen.  Step 2 judges the stop point's direction, not what the camera could see there: the back
   one of two touching objects, hidden behind the front one on the way in and outside the cone while the robot
   drove round the front one, was never mapped and was driven into (suite cluster_pair).  The ground the camera
   has seen, up to the bodies that hide what lies behind them, is kept (known_ground.py); forwards, new ground
   within UNSEEN_MARGIN of the footprint along the stop must have been seen seen_time ago, else the robot
   stands and turns towards it ("unseen_ground"; the turn under 3b's rule).  Off by default (safety.known_ground):
   looking behind it for ground to drive onto, goal_behind's robot turned an object it had not mapped into the
   lock-step app's ultrasonic stop and was frozen there (0/5 reached).
3. Stopping check.  The robot keeps the command for `latency` (command period, actuation lag, x_v age), then
   brakes at `decel` along the same arc (v and w fall together) to a stop, and stands there until
   `look_ahead`.  Along that trajectory the footprint must keep `margin` from every object's extent
   (map_obj's static objects; persons walking on at t_obj's tracked velocity, their circle grown to hold the
   predicted points where a forecast leaves that track: objects_from_t_obj), or at
   least not get closer than it already is (a robot already that close may back off or turn away, never
   approach).  If the command fails, v and w are scaled down together (same arc, shorter stop) to the
   largest of SCALES that passes, then the turn alone (0, w), then braking (0, 0); if none passes (a person walking at the
   robot reaches it even where it brakes), the candidate with the most clearance if kept up until look_ahead, and
   standing after that while the persons walk on (until EVADE_HOLD × look_ahead, their predictions extrapolated)
   is sent, backing off at v_back (straight or turning) and turning in place to one of EVADE_HEADINGS headings
   and driving off (escape_trajectory) among them: moving aside beats standing in his way, and leaving his line
   beats backing off along it, which keeps the distance only while it lasts.  Every trajectory is judged as
   commanded and as the lock-step app would cut it short (`_app_stopped`: under robot.ultrasonic_stop of front
   range to a body the app brakes and lets the robot neither drive nor turn), the worse of the two.
3b. The app's ultrasonic stop (robot.ultrasonic_stop): forward motion or a turn that ends nearer than it plus
   ultrasonic_margin to a static object in the beam (the map's, and the newest detections the gateway placed:
   the map confirms an object only after a few) is refused ("ultrasonic"): inside, the robot stays for good.
   Not where the robot stops within planning.arrive_tolerance of the goal: held there, it has arrived.
   Every decision says whether the map puts a body inside already (`held`: the app holds the robot whatever is sent;
   a run held for good ends `blocked`, not at duration_max).
3c. Giving way.  A walker coming at the robot (faster than APPROACH_MIN towards it, on a tracker's velocity:
   seen, or remembered out of sight) has a lane: the strip his body sweeps over the next LANE_TIME × look_ahead,
   as wide as his body, the footprint and LANE_MARGIN, widening per metre ahead of him by his heading's error
   (LANE_SPREAD, or his tracked heading's 1-σ, v_std / speed, where wider: Walker.spread) (`in_lane`).  A robot inside a lane steps out of it across his line ("give_way"): to the
   side that is quickest to leave by (turning in place, then forwards or backing off), kept once chosen
   unless his line is re-estimated LANE_SWITCH over, if that way keeps `margin` from everything else (else the
   other side; else the way that keeps furthest, unless standing keeps further, "stop"), until LANE_EXIT outside;
   each way out is judged against everything, the walkers' tracks too (across a crosser's line in front of him
   is no way out).  A robot outside every lane is not let into one, nor nearer a walker's line while within the
   app's ultrasonic stop and its margin of the lane (a crosser passing right in front freezes the lock-step
   robot): a command whose stop does so is turned into its turn alone ("give_way").  Standing passes step 3 while he
   is more than look_ahead away, and by the time nothing passes, leaving his line takes longer than he takes
   to arrive.  Walkers are remembered for their lane (LANE_MEMORY, walked on from their last estimate) until
   their track has passed the robot, the camera sees them (not walking at the robot, by more than their
   velocity's 1-σ) or someone where they would be, or it has looked there for look_wait: turning off a walker's line turns him out of sight, and the plan of the moment drove
   the robot back into his way.  A map track younger than LANE_TRACK_MIN where a remembered walker would be is
   him, with his old velocity until it has settled; an estimate that jumps further than he can have walked off
   his track, or whose velocity jumps by more than he can have changed it (LANE_VEL_GATE: one detection of
   someone else, 0.6 m short of him, doubled a head-on walker's speed, and his walked-on track passed the robot
   while he was still 2 m out), keeps the old track as a second hypothesis (_GHOST), walked on, until the
   memory's rules drop it.  "Someone where he would be" is only a person whose track began after his last
   estimate (him under a new id) or, for a second hypothesis, him: a crosser the map had tracked beside him all
   along, passing where the head-on walker would be, is not him, and taking him for the walker forgot the
   walker (two_persons).
4. Persons out of sight.  A person the map held and the camera no longer sees (not detected for seen_time: he
   walked out of the ±fov_half cone, or the robot turned away) is not gone: he is where his tracked velocity
   (t_obj) takes him, give or take what a change of velocity (at up to person_accel_unseen, by up to
   person_speed_unseen) adds since he was seen (`reach_distance`).  And a person crossing the robot's path on a
   collision course stays outside a forward camera's view until contact: two bodies on a collision course keep
   a constant bearing, atan(v_person / v_robot), 58° for 0.4 m/s against 0.25 m/s.  So the supervisor
   remembers every mapped person (UnseenPerson, for unseen_memory after his last detection, also after the map
   has dropped him), and checks where a translating command takes the robot until it has stopped against each
   one's growing disc too, and, for a command that does not (standing or turning in place), whether a disc
   reaches the robot where it stands within look_ahead (not persons behind the robot, behind its axle and on
   the way it came, who do not walk towards it: it drives away from them), unless he was walking at the robot and the command, judged as step 3 judges
   its no-pass candidates, keeps further from the disc than standing would (evading a walker turns him out of
   sight; turning back to look put the robot in his way again), or his track runs through where the robot
   stands and one of step 3's no-pass candidates keeps further from it than standing (a walker hidden behind
   another person: standing to look let him walk into the robot); that candidate is sent.  Otherwise the robot
   looks instead ("look"): it stands and turns towards the
   disc's centre (at robot.w_max; standing still once the centre is within half the field of view) until
   Mapping sees him again (his memory restarts from the new detection) or the centre has been in view for
   look_wait with nobody there (he is not where he could have gone: forgotten).  Turning in place sweeps
   nothing, so looking is always safe.  With Mapping off (p_obj) there are no person ids and no memory.
   Persons' velocities: t_obj's; with Prediction off (or for a person it has no trajectory for) map_obj's
   (the tracking map's filter), or else the supervisor's own least-squares fit over map_obj's positions of
   the last second (MapPersonVelocity), for steps 3 and 4.
Decisions are published on `safety` (every command) and logged when the action changes.
"""
from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass, field, replace

import numpy as np

from common.config import GatewayConfig, RobotConfig, SafetyConfig
from common.geometry import front_range, front_ranges, wrap
from common.messages import PERSON_WIDTH_RATIO
from services.loomo_gateway.known_ground import KnownGround

UNSEEN_MARGIN = 0.15                 # [m] step 2c: ground within this of the footprint's stop must have been seen
UNSEEN_NEW = 0.05                    # [m] ... and further than the margin around the robot now by this
STAYS_SPREAD = 0.05                  # [m] an object whose predicted points spread less than this stays where it is
APPROACH_MIN = 0.1                   # [m/s] a person out of sight behind the robot is checked if he walks at it
SCAN_TOLERANCE = 0.1                 # [rad] a look-around heading counts as reached within this
SCALES = (0.75, 0.5, 0.25)          # v, w scalings tried when a command fails the stopping check
STEP_S = 0.03                        # [s] time step of the stopping trajectory
APPROACH_EPS = 1e-3                  # [m] "not getting closer" tolerance for a robot already inside the margin
EVADE_HOLD = 2.0                     # the no-pass candidates (step 3) are judged until this × look_ahead
EVADE_STICK = 0.05                   # [m] clearance advantage of the no-pass candidate chosen last time
EVADE_HEADINGS = 12                  # turn-then-drive escapes (step 3): world headings k·360°/12
LANE_TIME = 2.0                      # giving way (step 3c): a walker's lane runs as far ahead of him as he
#                                      walks in this × look_ahead
LANE_MARGIN = 0.1                    # [m] footprint to his body across the lane (planning.margin_person)
LANE_SPREAD = 0.1                    # [m per m] the lane widens ahead of him: his heading is known to about ±6°,
LANE_HEADING_MAX = 0.5               # [rad] ... or to his heading's 1-σ (his tracked velocity's v_std / speed,
#                                      the tracking map's) where that is wider, up to this (tan 0.5 = 0.55 m per m)
LANE_EXIT = 0.05                     # [m] a robot stepping out of a lane goes on until this far outside it
LANE_FACE = 0.35                     # [rad] ... driving once facing its way within this (turning meanwhile)
LANE_SWITCH = 0.5                    # [m] ... on the side it chose, unless his line is re-estimated this far over
#                                      (a 2.5-m-distant walker's line jumped 0.6 m between two estimates, and at 0.3
#                                      the robot switched sides into his true way: two_persons)
LANE_TRACK_MIN = 1.5                 # [s] a map track younger than this near a remembered walker is that walker
LANE_GATE = 0.5                      # [m] a person seen this near a remembered walker's walked-on track is him,
LANE_GATE_GROWTH = 0.2               # [m/s] ... and this much further per second since his last estimate
_GHOST = -1_000_000                  # step 3c: the memory keeps a walker's superseded track under _GHOST - id
LANE_VEL_GATE = 0.4                  # [m/s] ... also where his velocity jumps by more than this (a walker's filter
#                                      takes a few 0.2-s updates to change it by that much) plus
LANE_VEL_GROWTH = 0.3                # [m/s²] this much per second since the last estimate
LANE_MEMORY = 10.0                   # [s] a walker out of sight keeps his lane (his track walked on) at most this
#                                      long after his last detection, and only until his track has passed the robot
TRAVEL_WINDOW = 3.0                  # [s] the robot's way behind it (step 4's "behind") is its displacement over this
TRAVEL_MIN = 0.3                     # [m] ... if at least this long
BEHIND_COS = 0.5                     # "behind" (step 4): within acos(0.5) = 60° of straight behind the robot
AWAY_MIN = 0.02                      # [m] a move beats standing (step 4) by at least this clearance to a disc


@dataclass(frozen=True)
class SupervisedObject:
    """An object the robot must not touch: a circle of `radius` (the object's own extent) that is static or
    follows (t, x, y) (seconds from now; held before the first and after the last point); a person out of sight
    grows by where he can be by then (`reach`)."""
    id: int
    label: str
    radius: float
    t: np.ndarray
    x: np.ndarray
    y: np.ndarray
    reach: tuple[float, float, float] | None = None   # (age at t = 0 [s], accel [m/s²], speed [m/s]): a person
    #                                               out of sight, whose circle grows by reach_distance(age + t)
    predicted: bool = False          # the trajectory is a tracker's (t_obj, or the tracking map's filter's
    #                                  velocity), not the supervisor's own fit
    track_age: float = math.inf      # [s] since the map first saw it (map_obj first_seen; inf: not known)
    spread: np.ndarray | None = None  # [m] per t: the circle grows by this (objects_from_t_obj: a forecast that
    #                                   leaves the person's constant-velocity track)
    v_std: float = 0.0               # [m/s] 1-σ of a person's tracked velocity (map_obj v_std; 0: not known)

    def radius_at(self, t: np.ndarray):
        r = self.radius if self.spread is None else self.radius + np.interp(t, self.t, self.spread)
        if self.reach is None:
            return r
        age, accel, speed = self.reach
        return r + reach_distance(age + t, accel, speed)

    def position(self, t: np.ndarray, extrapolate: bool = False) -> tuple[np.ndarray, np.ndarray]:
        """Held after the last point, or with `extrapolate`, walking on at the last segment's velocity."""
        if len(self.t) == 1:
            return np.full(t.shape, self.x[0]), np.full(t.shape, self.y[0])
        x, y = np.interp(t, self.t, self.x), np.interp(t, self.t, self.y)
        if extrapolate:
            dt = self.t[-1] - self.t[-2]
            after = np.maximum(0.0, t - self.t[-1])
            x = x + after * (self.x[-1] - self.x[-2]) / dt
            y = y + after * (self.y[-1] - self.y[-2]) / dt
        return x, y


def reach_distance(tau, accel: float, speed: float):
    """How far a person can be from his constant-velocity track `tau` seconds after he was seen: he changes his
    velocity at up to `accel` and by up to `speed` (½·a·τ², then speed·τ − speed²/2a)."""
    tau = np.maximum(0.0, tau)
    if accel <= 0.0 or speed <= 0.0:
        return np.zeros_like(tau) if isinstance(tau, np.ndarray) else 0.0
    t1 = speed / accel
    return np.where(tau < t1, 0.5 * accel * tau ** 2, speed * tau - 0.5 * speed * t1)


@dataclass
class Decision:
    action: str                      # pass | limit_unseen | limit_degraded | slow | stop | look | no_state | no_map
    #                                  | no_perception
    v: float                         # what is sent [m/s]
    w: float                         # [rad/s]
    cmd_v: float                     # what control asked for
    cmd_w: float
    clearance: float = math.inf      # smallest footprint-to-extent distance along the sent command's stop [m]
    object_id: int = 0               # the object that limited the command (0: none)
    stop_distance: float = 0.0       # [m] travelled before standing still, for the sent command
    reason: str = ""
    held: bool = False               # a body (where it is now) is under ultrasonic_stop of front range


_SAFETY = SafetyConfig()     # the defaults below are the configuration's (common/config.py SafetyConfig)


@dataclass
class SupervisorParams:
    """What the supervisor reads: the safety section (same names and meanings), the robot's footprint and
    depth field of view, and the radius an object of unknown extent is taken to have."""
    footprint: float = RobotConfig().footprint_radius
    fov_half: float = RobotConfig().camera_fov_half
    see_range: float = _SAFETY.see_range
    decel: float = _SAFETY.decel
    latency: float = _SAFETY.latency
    margin: float = _SAFETY.margin
    v_unseen: float = _SAFETY.v_unseen
    seen_time: float = _SAFETY.seen_time
    look_ahead: float = _SAFETY.look_ahead
    perception_warmup: float = _SAFETY.perception_warmup
    state_timeout: float = _SAFETY.state_timeout
    obstacle_timeout: float = _SAFETY.obstacle_timeout
    v_degraded: float = _SAFETY.v_degraded
    person_speed_unseen: float = _SAFETY.person_speed_unseen
    person_accel_unseen: float = _SAFETY.person_accel_unseen
    unseen_memory: float = _SAFETY.unseen_memory
    look_wait: float = _SAFETY.look_wait
    v_back: float = _SAFETY.v_back
    known_ground: bool = _SAFETY.known_ground   # step 2c on
    scan_angle: float = _SAFETY.scan_angle
    ultrasonic_margin: float = _SAFETY.ultrasonic_margin
    command_period: float = GatewayConfig().command_period
    ultrasonic_stop: float = RobotConfig().ultrasonic_stop
    ultrasonic_half_angle: float = RobotConfig().ultrasonic_half_angle
    ultrasonic_range: float = RobotConfig().ultrasonic_range
    w_look: float = RobotConfig().w_max
    v_evade: float = RobotConfig().v_max        # driving out of a walker's way (step 3's turn-then-drive escapes)
    default_radius: dict[str, float] = field(default_factory=lambda: {"object": 0.12, "person": 0.25})
    goal: tuple[float, float] | None = None      # planning.goal: 3b does not hold the robot from arriving there
    arrive_tolerance: float = 0.15               # planning.arrive_tolerance

    @classmethod
    def from_config(cls, cfg) -> "SupervisorParams":
        pc, fp = cfg.planning, cfg.robot.footprint_radius
        # an object of unknown extent is what the planner's default circle assumes it is
        default_radius = {"object": pc.safety_radius_object - pc.margin_object - fp,
                          "person": pc.safety_radius_person - pc.margin_person - fp}
        rc = cfg.robot
        return cls(footprint=fp, fov_half=rc.camera_fov_half, default_radius=default_radius,
                   w_look=rc.w_max, v_evade=rc.v_max, ultrasonic_stop=rc.ultrasonic_stop,
                   command_period=cfg.gateway.command_period,
                   ultrasonic_half_angle=rc.ultrasonic_half_angle, ultrasonic_range=rc.ultrasonic_range,
                   goal=(float(pc.goal[0]), float(pc.goal[1])), arrive_tolerance=pc.arrive_tolerance,
                   **cfg.safety.model_dump(exclude={"active"}))


def stopping_trajectory(pose, v: float, w: float, v_now: float, latency: float, decel: float,
                        hold_until: float = 0.0) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """(t, x, y, theta) of the robot holding (v, w) for `latency`, then braking at `decel` along the same arc,
    then standing where it stopped until `hold_until` (a person walking on may still reach it there).
    The speed during the latency is the larger of |v| and the measured |v_now| (the robot cannot shed its
    momentum faster than that), in the direction of v (of v_now if v is 0)."""
    sign = math.copysign(1.0, v if v != 0.0 else (v_now if v_now != 0.0 else 1.0))
    v0 = max(abs(v), abs(v_now)) * sign
    curv_w = w / v0 if abs(v0) > 1e-6 else 0.0          # w per unit of v: keeps the arc while braking
    t_brake = abs(v0) / decel
    t_end = max(latency + t_brake, hold_until)
    t = np.arange(0.0, t_end + STEP_S, STEP_S)
    t[-1] = min(t[-1], t_end) if len(t) > 1 else 0.0
    speed = np.where(t <= latency, abs(v0), np.maximum(0.0, abs(v0) - decel * (t - latency))) * sign
    if t_brake == 0.0:
        speed = np.where(t <= latency, speed, 0.0)
    if abs(v0) > 1e-6:
        omega = speed * curv_w
    else:                                               # turning in place: the footprint does not sweep
        omega = np.where(t <= latency, w, 0.0)
    dt = np.diff(t, prepend=0.0)
    theta = pose[2] + np.cumsum(omega * dt)
    x = pose[0] + np.cumsum(speed * np.cos(theta - 0.5 * omega * dt) * dt)
    y = pose[1] + np.cumsum(speed * np.sin(theta - 0.5 * omega * dt) * dt)
    return t, x, y, theta


def escape_trajectory(pose, heading: float, v_now: float, p: "SupervisorParams", drive_for: float,
                      hold_until: float, reverse: bool = False) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """(t, x, y, theta) of a turn-then-drive escape (step 3): the robot keeps its speed for `latency` and brakes
    at `decel` on its heading, meanwhile turning in place towards `heading` at w_look; once facing it, it drives
    forwards at v_unseen for seen_time (step 2: the camera has not seen that ground yet) and then at v_evade,
    for `drive_for`; then it brakes and stands until `hold_until`.  `reverse`: facing `heading`, it backs off
    at v_back instead."""
    err = wrap(heading - pose[2])
    t_face = p.latency + abs(err) / p.w_look
    t_fast = t_face + p.seen_time
    t_stop = t_face + drive_for
    v_top = max(p.v_evade, p.v_unseen) if not reverse else p.v_back
    t_end = max(hold_until, t_stop + v_top / p.decel)
    t = np.arange(0.0, t_end + STEP_S, STEP_S)
    v0 = abs(v_now)
    brake0 = np.maximum(0.0, v0 - p.decel * np.maximum(0.0, t - p.latency)) * math.copysign(1.0, v_now or 1.0)
    # (backing off: the camera never sees that ground, and v_back is the speed the robot may back off at)
    drive = np.where(t < t_face, 0.0, v_top if reverse else np.where(t < t_fast, p.v_unseen, v_top))
    drive = np.where(t <= t_stop, drive, np.maximum(0.0, np.minimum(drive, v_top - p.decel * (t - t_stop))))
    speed = np.where(t < t_face, brake0, -drive if reverse else drive)
    omega = np.where((t > p.latency) & (t <= t_face), math.copysign(p.w_look, err), 0.0)
    dt = np.diff(t, prepend=0.0)
    theta = pose[2] + np.cumsum(omega * dt)
    x = pose[0] + np.cumsum(speed * np.cos(theta) * dt)
    y = pose[1] + np.cumsum(speed * np.sin(theta) * dt)
    return t, x, y, theta


def _in_view(pose, px: float, py: float, fov_half: float, see_range: float) -> bool:
    dx, dy = px - pose[0], py - pose[1]
    c, s = math.cos(pose[2]), math.sin(pose[2])
    bx, by = c * dx + s * dy, -s * dx + c * dy
    return bx > 0.0 and math.hypot(bx, by) <= see_range and abs(math.atan2(by, bx)) <= fov_half


@dataclass(frozen=True)
class Walker:
    """A person walking at the robot, for step 3c: where he is now (world frame), his tracked velocity, his body."""
    id: int
    x: float
    y: float
    vx: float
    vy: float
    radius: float
    v_std: float = 0.0               # [m/s] 1-σ of his tracked velocity (0: not known)

    @property
    def spread(self) -> float:
        """How fast his lane widens ahead of him [m per m]: LANE_SPREAD, or tan of his heading's 1-σ
        (v_std / speed, at most LANE_HEADING_MAX) where that is wider.  A slow walker's heading is poorly
        known (0.2 m/s with the map's 0.12 m/s: ±35°): a head-on walker at the edge of the view, his line
        estimated 15° off, had the robot step out "to his right" across his true line into his way (towards)."""
        speed = math.hypot(self.vx, self.vy)
        heading_std = min(LANE_HEADING_MAX, self.v_std / speed) if speed > 0.0 else LANE_HEADING_MAX
        return max(LANE_SPREAD, math.tan(heading_std))


def in_lane(walker: Walker, t, x, y, footprint: float, horizon: float, slack: float = 0.0):
    """Whether the robot's centre at (x, y), `t` seconds from now, is inside `walker`'s lane (step 3c): the strip
    his body sweeps as he walks on for `horizon` s from now, widened by the footprint, LANE_MARGIN and
    his spread per metre ahead of him (Walker.spread: his heading's error), plus `slack`.  Ahead of where he is at time t
    only: the ground he has walked over is free again.  Returns (inside, lateral offset, half width) per point."""
    speed = math.hypot(walker.vx, walker.vy)
    ux, uy = walker.vx / speed, walker.vy / speed
    dx, dy = np.asarray(x) - walker.x, np.asarray(y) - walker.y
    along = dx * ux + dy * uy - speed * np.asarray(t)          # from where he is at time t
    lateral = ux * dy - uy * dx                                 # > 0: on his left
    r = walker.radius + footprint + LANE_MARGIN
    half = r + walker.spread * np.maximum(0.0, along) + slack
    inside = (along >= -r) & (along <= speed * (horizon - np.asarray(t)) + r) & (np.abs(lateral) < half)
    return inside, lateral, half


@dataclass
class UnseenPerson:
    """What the supervisor remembers of one mapped person (step 4): where and when he was last detected, his
    tracked velocity then, and his body radius."""
    id: int
    t_seen: float                    # pipeline time of his last detection (map_obj last_seen)
    x: float                         # world frame, at t_seen [m]
    y: float
    vx: float                        # tracked velocity at t_seen [m/s] (t_obj; 0 when not predicted)
    vy: float
    radius: float
    in_view_since: float | None = None   # since when the centre of his disc has been in the camera's view
    predicted: bool = False              # the velocity is a tracker's (t_obj, or the tracking map's filter),
    #                                      not the supervisor's own fit
    first_seen: float = math.inf         # pipeline time the map first saw him (map_obj first_seen; inf: unknown,
    #                                      taken as a track begun just now)
    v_std: float = 0.0                   # [m/s] 1-σ of his tracked velocity (map_obj v_std; 0: not known)

    def centre(self, t: float) -> tuple[float, float]:
        dt = max(0.0, t - self.t_seen)
        return self.x + self.vx * dt, self.y + self.vy * dt

    def approach_speed(self, now: float, pose) -> float:
        """His tracked speed towards the robot at `pose` [m/s] (negative: walking away from it)."""
        return _speed_towards(self.vx, self.vy, *self.centre(now), pose)

    def disc(self, now: float, accel: float, speed: float, horizon: float) -> SupervisedObject:
        """Where he can be, as a SupervisedObject, times from now (centre moving on his track, radius growing)."""
        (x0, y0), (x1, y1) = self.centre(now), self.centre(now + horizon)
        return SupervisedObject(self.id, "person", self.radius, np.array([0.0, horizon]), np.array([x0, x1]),
                                np.array([y0, y1]), reach=(max(0.0, now - self.t_seen), accel, speed))


class SafetySupervisor:
    """`update(cmd_v, cmd_w, state, objects, now, objects_age, perception_age)` -> Decision (see the module
    docstring).

    state: (x, y, theta, v, w, age) of the robot (world frame, age [s] of the estimate) or None;
    objects: list[SupervisedObject] (times from now); objects_age: age [s] of the newest obstacle input
    (None: none received); perception_age: age [s] of the newest bboxes (perception's heartbeat: it publishes
    one per frame, empty or not; None: none received)."""

    def __init__(self, params: SupervisorParams):
        p = params
        if min(p.decel, p.v_unseen, p.v_degraded, p.seen_time, p.state_timeout, p.obstacle_timeout) <= 0 \
                or p.latency < 0:
            raise ValueError("safety: decel, v_unseen, v_degraded, seen_time and the timeouts must be > 0, "
                             "latency >= 0")
        if (p.person_speed_unseen < 0 or p.person_accel_unseen < 0 or p.unseen_memory < 0 or p.look_wait <= 0
                or p.w_look <= 0 or p.v_back < 0):
            raise ValueError("safety: person_speed_unseen, person_accel_unseen, unseen_memory and v_back must be >= 0, "
                             "look_wait and w_look > 0")
        self.p = p
        self._poses: list[tuple[float, tuple[float, float, float]]] = []    # (time, pose), oldest first
        self._way: deque[tuple[float, float, float]] = deque()               # (time, x, y) over TRAVEL_WINDOW
        self.persons: dict[int, UnseenPerson] = {}                           # step 4's memory, by map id
        self._scan: list[float] | None = None      # step 1b: headings still to look at (None: not begun)
        self.scan_done = p.scan_angle <= 0.0
        self._lane_side: dict[int, tuple[float, bool]] = {}   # step 3c: walker id -> (side, backing off) of the exit
        self._lane_inherit: dict[int, tuple[float, float]] = {}   # step 3c: young track id -> velocity it took over
        self._lane_walkers: dict[int, tuple[float, Walker, float | None]] = {}  # step 3c's memory: id -> (time
        #                                                     of the estimate, Walker then, in view since)
        self._evading: tuple | None = None   # step 3's last no-pass choice (EVADE_STICK): ("arc", v, w) or ("escape", heading)
        self.ground = KnownGround(p.fov_half, p.see_range, p.footprint, p.seen_time)   # step 2c

    def observe_persons(self, persons: list[UnseenPerson], now: float, pose=None) -> None:
        """Step 4's memory: `persons` are the mapped persons now (UnseenPerson with their last detection);
        `pose` the robot's, for the look-and-forget rule (None: not known now)."""
        p = self.p
        for q in persons:
            old = self.persons.get(q.id)
            # a newer detection replaces the memory; the same one only if it is no less informed: Prediction
            # drops an unseen person's trajectory before the map drops him, and for that last 0.05 s the map's
            # velocity overwrote Prediction's, so the head-on walker B of two_persons lost `predicted`, step 4
            # turned the robot back to look for him in the middle of its escape, and he walked into it
            if old is None or q.t_seen > old.t_seen or (q.t_seen == old.t_seen and (q.predicted or not old.predicted)):
                self.persons[q.id] = q
        fresh = [q for q in persons if now - q.t_seen < p.seen_time]
        for id_, h in list(self.persons.items()):
            age = now - h.t_seen
            if age > p.unseen_memory:
                del self.persons[id_]
                continue
            if age < p.seen_time:
                h.in_view_since = None
                continue
            cx, cy = h.centre(now)
            reach = h.radius + float(reach_distance(age, p.person_accel_unseen, p.person_speed_unseen))
            # someone seen now where he could be whose track began after his last detection: that is him (the
            # map gave him a new id) or someone the map tracks in his place; either way the seen one is checked
            # from his own track.  Not someone the map tracked beside him before: a crosser passing where a
            # hidden head-on walker could be (his reach grows by 1 m/s) is not him (two_persons)
            if any(q.id != id_ and q.first_seen > h.t_seen and math.hypot(q.x - cx, q.y - cy) <= reach
                   for q in fresh):
                del self.persons[id_]
                continue
            if pose is not None and _in_view(pose, cx, cy, p.fov_half, p.see_range):
                if h.in_view_since is None:
                    h.in_view_since = now
                elif now - h.in_view_since >= p.look_wait:
                    del self.persons[id_]              # looked where he would be, nobody there
            else:
                h.in_view_since = None

    def _look_around(self, pose, cmd_v: float, cmd_w: float) -> Decision | None:
        """Step 1b: before its first drive the robot turns to scan_angle on either side and back (it has seen
        only ±fov_half ahead, and a person standing beside it would walk into its path unseen); None once done."""
        if self._scan is None:
            a = self.p.scan_angle
            self._scan = [pose[2] + a, pose[2] - a, pose[2]]
        while self._scan:
            err = wrap(self._scan[0] - pose[2])
            if abs(err) > SCAN_TOLERANCE:
                # slower over the last part of each turn: the base's lag would carry it past the heading
                w = math.copysign(min(self.p.w_look, max(0.3, 2.0 * abs(err))), err)
                return Decision("look", 0.0, w, float(cmd_v), float(cmd_w),
                                reason=f"looking around before the first drive ({4 - len(self._scan)} of 3: "
                                       f"{math.degrees(err):+.0f}° to go)")
            self._scan.pop(0)
        self.scan_done = True
        return None

    def unseen_discs(self, now: float, pose=None) -> list[SupervisedObject]:
        """The discs of the persons out of sight (not detected for seen_time), for step 4; with the robot's `pose`,
        not those behind it who are not walking towards it (APPROACH_MIN): the robot drives away from them, and
        looking back at everyone it has passed kept it turning on the spot.  Behind: within 60° of straight
        behind (BEHIND_COS), both by its heading and by the way it has come (its displacement over TRAVEL_WINDOW,
        if at least TRAVEL_MIN).  Not a person abeam: behind the axle by 0.05 m at 2.6 m to the right, a standing
        person was not looked for and set off unseen into the robot's way; nor one a swinging heading puts
        behind the axle beside the way ahead."""
        p = self.p
        out = []
        travel = self._travel(pose) if pose is not None else None
        for h in self.persons.values():
            if now - h.t_seen < p.seen_time:
                continue
            if pose is not None:
                cx, cy = h.centre(now)
                dx, dy = pose[0] - cx, pose[1] - cy
                reach = BEHIND_COS * math.hypot(dx, dy)
                behind = dx * math.cos(pose[2]) + dy * math.sin(pose[2]) > reach
                if travel is not None:
                    behind = behind and dx * travel[0] + dy * travel[1] > reach
                if behind and not h.approach_speed(now, pose) > APPROACH_MIN:
                    continue
            out.append(h.disc(now, p.person_accel_unseen, p.person_speed_unseen, p.look_ahead))
        return out

    def _remember(self, now: float, pose) -> None:
        self._poses.append((now, pose))
        # keep one pose older than seen_time (the reference), drop the rest of the old ones
        while len(self._poses) > 2 and self._poses[1][0] <= now - self.p.seen_time:
            self._poses.pop(0)
        self._way.append((now, pose[0], pose[1]))
        while len(self._way) > 2 and self._way[1][0] <= now - TRAVEL_WINDOW:
            self._way.popleft()

    def _travel(self, pose) -> tuple[float, float] | None:
        """The unit vector of the robot's displacement over the last TRAVEL_WINDOW; None if under TRAVEL_MIN."""
        if not self._way:
            return None
        _, x0, y0 = self._way[0]
        d = math.hypot(pose[0] - x0, pose[1] - y0)
        return None if d < TRAVEL_MIN else ((pose[0] - x0) / d, (pose[1] - y0) / d)

    def _pose_seen_time_ago(self, now: float):
        if self._poses and self._poses[0][0] <= now - self.p.seen_time:
            return self._poses[0][1]
        return None

    def _app_stopped(self, traj, objects: list[SupervisedObject], extrapolate: bool = False):
        """The trajectory as the lock-step app lets the robot run it (robot.ultrasonic_stop), or None where the
        app would not step in: from the first point where the front ultrasonic range to a body (a mapped object,
        a person where he is at that time; not the grown disc of one out of sight, whose body the sensor need not
        meet) falls under ultrasonic_stop, the app gives v = min(0, 0.2 − v_now), w = 0: the robot brakes on its
        heading and stands, whatever is commanded (a robot backing off a walker froze as he came within 0.5 m,
        and he walked into it)."""
        p = self.p
        if p.ultrasonic_stop <= 0.0:
            return None
        t, x, y, th = traj
        bodies = [(*ob.position(t, extrapolate), ob.radius) for ob in objects if ob.reach is None]
        near = front_ranges(x, y, th, p.footprint, p.ultrasonic_half_angle, p.ultrasonic_stop + 1.0,
                            bodies) < p.ultrasonic_stop
        if not near.any():
            return None
        i = int(np.argmax(near))
        if i + 1 >= len(t):
            return None
        j, k = i + 1, max(i - 1, 0)          # its speed and direction at i, from the neighbouring points
        v_i = float(np.hypot(x[j] - x[k], y[j] - y[k]) / (t[j] - t[k]))
        ahead = 1.0 if (x[j] - x[i]) * math.cos(th[i]) + (y[j] - y[i]) * math.sin(th[i]) >= 0.0 else -1.0
        tau = t[i:] - t[i]
        s_brake = ahead * np.where(tau < v_i / p.decel, v_i * tau - 0.5 * p.decel * tau ** 2,
                                   0.5 * v_i ** 2 / p.decel)
        x, y, th = x.copy(), y.copy(), th.copy()
        x[i:], y[i:], th[i:] = x[i] + s_brake * math.cos(th[i]), y[i] + s_brake * math.sin(th[i]), th[i]
        return t, x, y, th

    def _min_clearance(self, traj, objects: list[SupervisedObject], extrapolate: bool = False
                       ) -> tuple[float, float, int]:
        """(smallest clearance along the trajectory, clearance at its start, id of the closest object), the worse
        of the trajectory as commanded and as the lock-step app's ultrasonic stop would cut it short (the sensor
        may or may not meet what the map holds: both must keep clear)."""
        best = self._clearance(traj, objects, extrapolate)
        stopped = self._app_stopped(traj, objects, extrapolate)
        if stopped is not None:
            best = min(best, self._clearance(stopped, objects, extrapolate))
        return best

    def _clearance(self, traj, objects: list[SupervisedObject], extrapolate: bool = False
                   ) -> tuple[float, float, int]:
        t, x, y, _ = traj
        best, start, best_id = math.inf, math.inf, 0
        for ob in objects:
            ox, oy = ob.position(t, extrapolate)
            gap = np.hypot(x - ox, y - oy) - ob.radius_at(t) - self.p.footprint
            g = float(gap.min())
            if g < best:
                best, best_id, start = g, ob.id, float(gap[0])
        return best, start, best_id

    def _ground_seen(self, pose, v: float, w: float, v_now: float, latency: float, now: float) -> bool:
        """Step 2: the point where (v, w) would have the robot stand after braking was in the camera's view now
        and seen_time ago."""
        p = self.p
        _, x, y, _ = stopping_trajectory(pose, v, w, v_now, latency, p.decel)
        before = self._pose_seen_time_ago(now)
        end = (float(x[-1]), float(y[-1]))
        return (before is not None and _in_view(pose, *end, p.fov_half, p.see_range)
                and _in_view(before, *end, p.fov_half, p.see_range))

    def _beam(self, pose, state, v_now: float, latency: float, objects: list[SupervisedObject],
              detections: list[SupervisedObject]) -> "_Beam":
        """The app's front beam from here, over the bodies that stay where they are (3b, 2c, step 4's look)."""
        return _Beam(self.p, pose, float(state[4]), v_now, latency,
                     _body_circles(objects + detections, staying_only=True))

    def _unseen_ground(self, pose, v: float, w: float, v_now: float, latency: float, now: float,
                       bodies: list[SupervisedObject]) -> tuple[float, float] | None:
        """Step 2c: the nearest point ahead of the robot, within UNSEEN_MARGIN of the footprint along the stop of
        (v, w), that the camera has not seen (KnownGround), or None.  Points inside a body's circle are not asked
        about (the shadow of a mapped object starts at its near face; the object itself is known to be there)."""
        p = self.p
        t, x, y, _ = stopping_trajectory(pose, v, w, v_now, latency, p.decel)
        k = np.unique(np.linspace(0, len(t) - 1, min(len(t), 6)).round().astype(int))
        ang = np.linspace(-math.pi, math.pi, 16, endpoint=False)
        rad = np.array([0.5 * p.footprint, p.footprint, p.footprint + UNSEEN_MARGIN])
        px = (x[k][:, None, None] + rad[None, :, None] * np.cos(ang)[None, None, :]).ravel()
        py = (y[k][:, None, None] + rad[None, :, None] * np.sin(ang)[None, None, :]).ravel()
        c, s = math.cos(pose[2]), math.sin(pose[2])
        # new ground only: ahead of the robot, and UNSEEN_NEW beyond the margin around where it stands now (the
        # margin's ring beside the robot is no way it goes: counted, a robot that had looked ±90° round at its
        # start turned on the spot for 4.5 s looking at the ground beside it, which kept turning with it)
        keep = (((px - pose[0]) * c + (py - pose[1]) * s > 0.0)
                & (np.hypot(px - pose[0], py - pose[1]) > p.footprint + UNSEEN_MARGIN + UNSEEN_NEW))
        for bx, by, br in _body_circles(bodies):
            keep &= np.hypot(px - bx, py - by) > br + self.ground.cell
        if not keep.any():
            return None
        px, py = px[keep], py[keep]
        unk = self.ground.unknown(px, py, now)
        if not unk.any():
            return None
        d = np.hypot(px[unk] - pose[0], py[unk] - pose[1])
        i = int(np.argmin(d))
        return float(px[unk][i]), float(py[unk][i])

    def _escape_command(self, pose, heading: float, v_now: float, latency: float, now: float) -> tuple[float, float]:
        """The command of a turn-then-drive escape now: turn in place until facing `heading` (slower over the last
        part, as the look-around), then forwards at v_evade, or v_unseen towards ground not seen (step 2)."""
        p = self.p
        err = wrap(heading - pose[2])
        if abs(err) > SCAN_TOLERANCE:
            return 0.0, math.copysign(min(p.w_look, max(0.3, 2.0 * abs(err))), err)
        w = max(-p.w_look, min(p.w_look, 2.0 * err))
        v = p.v_evade if self._ground_seen(pose, p.v_evade, w, v_now, latency, now) else p.v_unseen
        return v, w

    def _evasion(self, pose, v: float, w: float, v_now: float, objects: list[SupervisedObject], ahead: bool,
                 hold: float | None = None):
        """Step 3's choice when no command passes (a person reaches the robot wherever it stops): the candidate
        with the most clearance, (candidate, trajectory, clearance, clearance at the start, object id); a
        candidate is ("arc", v, w) or ("escape", heading).  Each is judged as kept up until look_ahead (the check
        runs again at the next command), then standing while the walkers walk on, until EVADE_HOLD × look_ahead
        when some are `ahead` (Prediction's trajectories, extrapolated): backing off along a walker's line keeps
        its distance only as long as it backs off.  Not on the supervisor's own 1-s fit (MapPersonVelocity):
        extrapolated that far, it made the robot dither in front of a head-on walker with Prediction off (RRT*
        17/20 runs with a collision).  The candidates: (v, w) and its scalings, turn-then-drive escapes to every
        side (escape_trajectory: an arc from the current heading only curls, and the way out of a walker's line
        may lie across it; seen: backing off 0.3 m beside the line of a walker coming at 0.8 m/s), backing off
        at v_back, straight or turning (control's MPC drives forwards only, and the way out is often behind the
        robot, on the ground it has just driven over), the turn alone, braking.  Ties, to the millimetre: the
        more cautious, later candidate; the one chosen last time keeps EVADE_STICK of advantage (alternating arcs
        to the left and to the right backed off straight along the walker's line, with Prediction off)."""
        p = self.p
        if hold is None:
            hold = EVADE_HOLD * p.look_ahead if ahead else p.look_ahead
        cands = ([("arc", v, w)] + [("arc", v * s, w * s) for s in SCALES]
                 + [("escape", 2.0 * math.pi * j / EVADE_HEADINGS) for j in range(EVADE_HEADINGS)]
                 + [("arc", -p.v_back, 0.0), ("arc", -p.v_back, 0.5 * p.w_look), ("arc", -p.v_back, -0.5 * p.w_look),
                    ("arc", 0.0, w), ("arc", 0.0, 0.0)])

        def kept(c):
            tr = (stopping_trajectory(pose, c[1], c[2], v_now, p.look_ahead, p.decel, hold) if c[0] == "arc"
                  else escape_trajectory(pose, c[1], v_now, p, p.look_ahead - p.latency, hold))
            return (tr, *self._min_clearance(tr, objects, extrapolate=ahead))

        tried = [(k, *kept(c)) for k, c in enumerate(cands)]
        k, traj, clearance, start, oid = max(tried, key=lambda c: (
            round(c[2] + (EVADE_STICK if cands[c[0]] == self._evading else 0.0), 3), c[0]))
        return cands[k], traj, clearance, start, oid

    def _walkers(self, objects: list[SupervisedObject], now: float, pose) -> list[Walker]:
        """Step 3c's walkers: the persons coming at the robot (faster than APPROACH_MIN) on a tracker's velocity,
        seen (objects) or remembered out of sight (step 4's memory); and, from step 3c's own memory, each walker
        of the last LANE_MEMORY s who is neither of those now, walked on from his last estimate: his track
        flickers out of both as the robot turns off his line (out of the camera's view, a speed estimate under
        APPROACH_MIN for a moment), and the plan of the moment drove the robot back into his way.  Forgotten
        once his track has passed the robot, when the camera sees him (or someone where he would be) again, or
        when it has looked where he would be for look_wait and found nobody."""
        p = self.p
        current: dict[int, Walker] = {}
        persons = [ob for ob in objects if ob.label == "person" and ob.reach is None]
        seen_ids = {ob.id for ob in persons}
        seen_v: dict[int, tuple[float, float]] = {}       # each seen person's tracked velocity (0: not tracked)
        unsure: set[int] = set()      # seen persons slower towards the robot than APPROACH_MIN, but not by 1 σ
        for ob in persons:
            (x0,), (y0,) = ob.position(np.array([0.0]), True)
            vx = vy = 0.0
            if len(ob.t) >= 2 and ob.predicted:
                t1 = min(1.0, float(ob.t[-1])) if ob.t[-1] > 0 else 1.0
                (x1,), (y1,) = ob.position(np.array([t1]), True)
                vx, vy = float(x1 - x0) / t1, float(y1 - y0) / t1
            seen_v[ob.id] = (vx, vy)
            if ob.track_age < LANE_TRACK_MIN:
                # a young track where a walker of the memory would be is that walker seen again (the map lost
                # him and started a new id): his velocity is the old track's until the new one has settled (a
                # 0.9-s-old track of a head-on walker pointed 70° off his way and sent the robot back into it)
                if ob.id not in self._lane_inherit:
                    for id_, (t_est, wk, _) in self._lane_walkers.items():
                        age = now - t_est
                        if id_ != ob.id and math.hypot(wk.x + wk.vx * age - x0,
                                                       wk.y + wk.vy * age - y0) <= _lane_gate(wk, age):
                            self._lane_inherit[ob.id] = (wk.vx, wk.vy)
                            # and the side the robot steps out to: the new id reset it, and the robot turned
                            # back and forth between his two ids' sides for 1.2 s while he came (two_persons)
                            if id_ in self._lane_side:
                                self._lane_side.setdefault(ob.id, self._lane_side[id_])
                            break
                vx, vy = self._lane_inherit.get(ob.id, (vx, vy))
                if (vx, vy) == (0.0, 0.0) or ob.id not in self._lane_inherit and not ob.predicted:
                    continue
            else:
                self._lane_inherit.pop(ob.id, None)
                if len(ob.t) < 2 or not ob.predicted:
                    continue
            towards = _speed_towards(vx, vy, x0, y0, pose)
            if towards > APPROACH_MIN:
                current[ob.id] = Walker(ob.id, float(x0), float(y0), float(vx), float(vy), ob.radius, ob.v_std)
            elif towards + ob.v_std > APPROACH_MIN:
                unsure.add(ob.id)
        for id_ in [k for k in self._lane_inherit if k not in seen_ids]:
            del self._lane_inherit[id_]
        for h in self.persons.values():
            if (now - h.t_seen >= p.seen_time and h.id not in seen_ids and h.predicted
                    and h.approach_speed(now, pose) > APPROACH_MIN):
                current[h.id] = Walker(h.id, *h.centre(now), h.vx, h.vy, h.radius, h.v_std)
        for id_, wk in current.items():
            old = self._lane_walkers.get(id_)
            if old is not None:
                age = now - old[0]
                ox, oy = old[1].x + old[1].vx * age, old[1].y + old[1].vy * age
                if (math.hypot(wk.x - ox, wk.y - oy) > _lane_gate(old[1], age)
                        or math.hypot(wk.vx - old[1].vx, wk.vy - old[1].vy) > LANE_VEL_GATE + LANE_VEL_GROWTH * age):
                    # his estimate jumped further than he can have walked off his track (the map matched another
                    # detection as he left the view: 1.3 m, and his speed doubled): the old track is kept as a
                    # second hypothesis, walked on, until the memory's rules forget it
                    self._lane_walkers[_GHOST - id_] = (old[0], replace(old[1], id=_GHOST - id_), None)
            self._lane_walkers[id_] = (now, wk, None)
        out = list(current.values())
        for id_, (t_est, wk, in_view_since) in list(self._lane_walkers.items()):
            if id_ in current:
                continue
            age = now - t_est
            cx, cy = wk.x + wk.vx * age, wk.y + wk.vy * age
            r = wk.radius + p.footprint + LANE_MARGIN
            passed = (pose[0] - cx) * wk.vx + (pose[1] - cy) * wk.vy < -r * math.hypot(wk.vx, wk.vy)
            reach = _lane_gate(wk, age)
            # someone seen where he would be: him under a new id (a track begun since his last estimate, settled
            # or taken over as him), or, for a second hypothesis, him, walking as it does (his estimate back on
            # it); not another person tracked beside him
            def him(ob):
                if id_ <= _GHOST and ob.id == _GHOST - id_:
                    vx, vy = seen_v[ob.id]
                    return math.hypot(vx - wk.vx, vy - wk.vy) <= LANE_VEL_GATE
                return (ob.track_age == math.inf or LANE_TRACK_MIN <= ob.track_age <= age   # (inf: not known)
                        or ob.id in self._lane_inherit)
            there = any(math.hypot(float(ob.position(np.array([0.0]))[0][0]) - cx,
                                   float(ob.position(np.array([0.0]))[1][0]) - cy) <= reach
                        for ob in persons if him(ob))
            if _in_view(pose, cx, cy, p.fov_half, p.see_range):
                in_view_since = now if in_view_since is None else in_view_since
            else:
                in_view_since = None
            looked = in_view_since is not None and now - in_view_since >= p.look_wait
            # (seen, he is forgotten only where his estimate is sure he no longer walks at the robot: a 0.2 m/s
            # walker's last detection at the edge of the view, as the robot turned off his line, put him at
            # 0.09 ± 0.12 m/s; forgotten, step 4 turned the robot back to look for him, in his way: towards)
            if age > LANE_MEMORY or passed or there or looked or (id_ in seen_ids and id_ not in unsure):
                del self._lane_walkers[id_]
                continue
            self._lane_walkers[id_] = (t_est, wk, in_view_since)
            out.append(Walker(id_, cx, cy, wk.vx, wk.vy, wk.radius, wk.v_std))
        return out

    def _give_way(self, pose, v: float, w: float, v_now: float, latency: float, now: float,
                  objects: list[SupervisedObject], walkers: list[Walker], passing_found: bool):
        """Step 3c: (v, w, trajectory, clearance, object id, action, reason) or None (the command stands).
        Inside a walker's lane (the first to arrive): out of it across his line, on the side the robot is on
        (kept once chosen), forwards or backing off, whichever turn is shorter (kept too), if that way keeps
        `margin` from everything else (else the other side; else standing).  Outside every lane: a command
        whose stop would end up inside one is turned into its turn alone."""
        p = self.p
        horizon = LANE_TIME * p.look_ahead
        for id_ in [k for k in self._lane_side if k not in {wk.id for wk in walkers}]:
            del self._lane_side[id_]
        inside = []
        for wk in walkers:
            ins, lat, half = in_lane(wk, 0.0, pose[0], pose[1], p.footprint, horizon,
                                     LANE_EXIT if wk.id in self._lane_side else 0.0)
            if bool(ins):
                inside.append((math.hypot(wk.x - pose[0], wk.y - pose[1]) / math.hypot(wk.vx, wk.vy), wk,
                               float(lat), float(half) - (LANE_EXIT if wk.id in self._lane_side else 0.0)))
            else:
                self._lane_side.pop(wk.id, None)
        seen_walkers = {ob.id for ob in objects}
        walker_tracks = [SupervisedObject(wk.id, "person", wk.radius, np.array([0.0, 1.0]),
                                          np.array([wk.x, wk.x + wk.vx]), np.array([wk.y, wk.y + wk.vy]),
                                          predicted=True) for wk in walkers if wk.id not in seen_walkers]
        if inside:
            _, wk, lat, half = min(inside, key=lambda c: c[0])
            speed = math.hypot(wk.vx, wk.vy)
            ux, uy = wk.vx / speed, wk.vy / speed
            side0, back0 = self._lane_side.get(wk.id, (None, None))
            if side0 is not None and side0 * lat < -LANE_SWITCH:   # his line, re-estimated, lies well over now
                side0, back0 = None, None
            options = []
            for side in (1.0, -1.0):
                across = math.atan2(side * ux, -side * uy)            # his left (side +1) or his right
                need = max(0.0, half + LANE_EXIT - side * lat)
                for back in ((False, True) if p.v_back > 0.0 else (False,)):
                    face = wrap(across + math.pi) if back else across
                    if back:
                        drive_for = need / p.v_back
                    else:
                        slow = p.v_unseen * p.seen_time
                        drive_for = (need / p.v_unseen if need <= slow
                                     else p.seen_time + (need - slow) / max(p.v_evade, p.v_unseen))
                    tr = escape_trajectory(pose, face, v_now, p, drive_for, p.look_ahead, reverse=back)
                    # against everything, the walkers too (their tracks walked on): the way out of one lane
                    # must not cross a walker's body (across a crosser's line at v_evade, into the crosser)
                    gap = self._min_clearance(tr, objects + walker_tracks, extrapolate=True)
                    takes = abs(wrap(face - pose[2])) / p.w_look + drive_for
                    # kept once chosen, the side and then the way of driving (each switch costs a turn); else
                    # the quickest way out
                    options.append((not self._passes(gap[0], gap[1]), side0 is not None and side != side0,
                                    back0 is not None and back != back0, takes, side, back, face, tr, gap))
            best = min(options, key=lambda o: o[:4])
            if best[0]:
                # no way out keeps clear of everything: the one that keeps furthest (stepping aside beats
                # standing in his way), unless standing keeps further than that
                stand_tr = stopping_trajectory(pose, 0.0, 0.0, v_now, latency, p.decel, p.look_ahead)
                stand_gap = self._min_clearance(stand_tr, objects + walker_tracks, extrapolate=True)[0]
                # (the side kept once chosen unless the other keeps EVADE_STICK further: two ways out of nearly
                # the same clearance traded places from one estimate to the next, and the robot turned back and
                # forth while the walker came: two_persons); and so is the way of driving out, forwards or
                # backing off (the two ways out on one side face opposite ways: traded, the robot turned ±1 rad/s
                # on the spot for 2.4 s and never drove off: two_persons with react, seed 1101)
                far = _furthest(options, side0, back0)
                if stand_gap < far[8][0] + AWAY_MIN:
                    best = far
            if best[0] and best is not far:
                traj = stopping_trajectory(pose, 0.0, 0.0, v_now, latency, p.decel, p.look_ahead)
                self._lane_side.pop(wk.id, None)
                return (0.0, 0.0, traj, self._min_clearance(traj, objects)[0], wk.id, "stop",
                        f"person {wk.id} walks at the robot, {lat:+.2f} m from his line: no way out of his lane "
                        "keeps clear of the rest: standing")
            _, _, _, _, side, back, face, tr, gap = best
            self._lane_side[wk.id] = (side, back)
            err = wrap(face - pose[2])
            w_face = max(-p.w_look, min(p.w_look, 2.0 * err))
            if abs(err) > LANE_FACE:                     # turn in place first (a round footprint sweeps nothing)
                cmd = (0.0, math.copysign(min(p.w_look, max(0.3, 2.0 * abs(err))), err))
            elif back:
                cmd = (-p.v_back, w_face)
            else:
                fwd = p.v_evade if self._ground_seen(pose, p.v_evade, w_face, v_now, latency, now) else p.v_unseen
                cmd = (fwd, w_face)
            return (*cmd, tr, gap[0], wk.id, "give_way",
                    f"person {wk.id} walks at the robot, {lat:+.2f} m from his line (lane half width {half:.2f} m): "
                    f"stepping out to his {'left' if side > 0 else 'right'}, "
                    + ("backing off" if back else "forwards") + f" facing {math.degrees(face):+.0f}°")
        if not passing_found or (v == 0.0 and v_now == 0.0):
            return None
        t, x, y, _ = stopping_trajectory(pose, v, w, v_now, latency, p.decel)
        # kept further off than the lane itself by the lock-step app's ultrasonic stop and its margin, without
        # getting nearer than it is: a robot waiting at the edge of a crosser's lane had him pass 0.27 m in front
        # of it, the app froze it for 2.5 s, and the head-on walker behind him arrived before it could step aside
        slack = p.ultrasonic_stop + p.ultrasonic_margin if p.ultrasonic_stop > 0.0 else 0.0
        entered = []
        for wk in walkers:
            if bool(in_lane(wk, t, x, y, p.footprint, horizon)[0].any()):
                entered.append(wk)
                continue
            near, lat, _ = in_lane(wk, t, x, y, p.footprint, horizon, slack)
            if bool(near.any()) and float(np.abs(lat[near]).min()) < abs(float(lat[0])) - 1e-3:
                entered.append(wk)                              # nearer his line, within the slack
        if not entered or v == 0.0:
            return None
        wk = entered[0]
        traj = stopping_trajectory(pose, 0.0, w, v_now, latency, p.decel, p.look_ahead)
        return (0.0, w, traj, self._min_clearance(traj, objects)[0], wk.id, "give_way",
                f"person {wk.id} walks at the robot: ({v:.2f}, {w:.2f}) would take it into his lane; waiting for "
                "him to pass")

    def _command(self, cand: tuple, pose, v_now: float, latency: float, now: float) -> tuple[float, float]:
        return cand[1:] if cand[0] == "arc" else self._escape_command(pose, cand[1], v_now, latency, now)

    def _passes(self, clearance: float, start: float) -> bool:
        return clearance >= self.p.margin or clearance >= start - APPROACH_EPS

    def update(self, cmd_v: float, cmd_w: float, state, objects: list[SupervisedObject], now: float,
               objects_age: float | None, perception_age: float | None = 0.0,
               perception_up: float = math.inf, control_alive: bool = True, degraded: str = "",
               robot_cycle: float = 0.0, detections: list[SupervisedObject] = ()) -> Decision:
        """detections: the newest p_obj placed with the robot's pose, counted for the ultrasonic zone only (step
        3b and `held`): what the camera sees now that the map has not confirmed yet."""
        detections = list(detections)
        d = self._update(cmd_v, cmd_w, state, objects, now, objects_age, perception_age, perception_up,
                         control_alive, degraded, robot_cycle, detections)
        if self.p.ultrasonic_stop > 0.0 and state is not None:
            circles = _body_circles(objects + detections)        # every body (the sensor meets a person too)
            d.held = front_range(state[:3], self.p.footprint, self.p.ultrasonic_half_angle, self.p.ultrasonic_range,
                                 circles) < self.p.ultrasonic_stop
        return d

    def _update(self, cmd_v: float, cmd_w: float, state, objects: list[SupervisedObject], now: float,
                objects_age: float | None, perception_age: float | None, perception_up: float,
                control_alive: bool, degraded: str, robot_cycle: float,
                detections: list[SupervisedObject]) -> Decision:
        p = self.p
        # a look-around once begun goes on while control is alive, whatever it asks meanwhile (its plan comes
        # and goes; left halfway, the robot stood at 56° to its way); a dead controller stops it
        moving = (cmd_v != 0.0 or cmd_w != 0.0
                  or (control_alive and self._scan is not None and not self.scan_done))
        if state is None or not (state[5] <= p.state_timeout):
            return Decision("no_state" if moving else "pass", 0.0, 0.0, cmd_v, cmd_w,
                            reason="no robot state" if state is None else f"robot state {state[5]:.2f} s old")
        pose = (float(state[0]), float(state[1]), float(state[2]))
        v_now = float(state[3])
        self._remember(now, pose)
        if p.known_ground:
            self.ground.observe(pose, _body_circles(objects + detections), now)
        if moving and (objects_age is None or not (objects_age <= p.obstacle_timeout)):
            return Decision("no_map", 0.0, 0.0, cmd_v, cmd_w,
                            reason="no obstacle input" if objects_age is None
                            else f"obstacle input {objects_age:.2f} s old")
        if moving and (perception_age is None or not (perception_age <= p.obstacle_timeout)):
            # a map without perception behind it is an old picture (and at start-up, perception loads its
            # network for seconds after the other pillars are up)
            return Decision("no_perception", 0.0, 0.0, cmd_v, cmd_w,
                            reason="no detections from perception yet" if perception_age is None
                            else f"newest detections {perception_age:.2f} s old")
        if moving and perception_up < p.perception_warmup:
            # the first detections must reach the map and a plan before the first metre: a plan made on the
            # empty map of the first second drove the robot at the first marker
            return Decision("no_perception", 0.0, 0.0, cmd_v, cmd_w,
                            reason=f"perception up for {perception_up:.2f} s of {p.perception_warmup:.2f} s")
        if moving and not self.scan_done:
            d = self._look_around(pose, cmd_v, cmd_w)
            if d is not None:
                return d
        # safety.latency is the gateway's command period plus the base's lag; a robot that reads one command per
        # cycle (the lock-step app: 0.2 s, up to 0.45 s) holds each that long
        latency = p.latency + max(0.0, robot_cycle - p.command_period) + max(0.0, float(state[5]))
        action, reason = "pass", ""
        v, w = float(cmd_v), float(cmd_w)
        # 2: unseen ground
        if abs(v) > p.v_unseen:
            if not self._ground_seen(pose, v, w, v_now, latency, now):
                v = math.copysign(p.v_unseen, v)
                action, reason = "limit_unseen", "the ground ahead was not in the camera's view " \
                                                 f"{p.seen_time:.1f} s ago"
        # 2b: an input the robot can drive without is stale (`degraded` says which): slowly, on the same arc
        if degraded and abs(v) > p.v_degraded:
            k = p.v_degraded / abs(v)
            v, w = v * k, w * k
            action, reason = "limit_degraded", degraded
        # 3: stopping check, scaling down until it passes; if nothing passes (a person walking at the robot), the
        # candidate with the most clearance, braking included: stepping aside beats standing in his way
        def check(cv, cw):
            tr = stopping_trajectory(pose, cv, cw, v_now, latency, p.decel, p.look_ahead)
            return (tr, *self._min_clearance(tr, objects))

        traj, clearance, start, oid = check(v, w)
        passing_found = True
        if not self._passes(clearance, start):
            first_clearance, first_id = clearance, oid
            # v and w scaled together (same arc, shorter stop), then the turn alone (a round footprint turning
            # in place comes no closer to anything: it lets the controller face away from what it is too close
            # to, where a full stop left it pushing against the same refusal for good), then braking
            options = [(v, w)] + [(v * s, w * s) for s in SCALES] + [(0.0, w), (0.0, 0.0)]
            tried = [(k, *check(cv, cw)) for k, (cv, cw) in enumerate(options)]
            passing = [c for c in tried if self._passes(c[2], c[3])]
            passing_found = bool(passing)
            if passing:
                k, traj, clearance, start, oid = passing[0]
                chosen = ("arc", *options[k])
            else:       # a person reaches the robot wherever it stops: step out of his way
                ahead = any(ob.predicted for ob in objects if len(ob.t) > 1)
                chosen, traj, clearance, start, oid = self._evasion(pose, v, w, v_now, objects, ahead)
            v, w = self._command(chosen, pose, v_now, latency, now)
            action = "slow" if (v, w) != (0.0, 0.0) else "stop"
            label = next((ob.label for ob in objects if ob.id == first_id), "object")
            escape = f", escaping towards {math.degrees(wrap(chosen[1])):+.0f}°" if chosen[0] == "escape" else ""
            reason = (f"{label} {first_id}: {first_clearance:.2f} m from the footprint at the stop "
                      f"(margin {p.margin:.2f} m)" + ("" if passing else "; no command keeps it: the one with "
                                                      f"the most clearance ({clearance:.2f} m){escape}"))
        self._evading = None if passing_found else chosen
        # 3b: the lock-step app's ultrasonic stop (robot.ultrasonic_stop): inside it the app lets the robot neither
        # drive nor turn, so a robot that drove in facing an object stands there for good (an external pure-pursuit
        # controller: 242 refused steps, stuck beside the second marker of static_objects).  Forward motion that ends nearer than
        # the stop plus a margin to a mapped object in the beam is refused, the turn kept (outside the zone the
        # app lets it turn, and the turn takes the object out of the beam).  Inside already, it is the app's to say
        # A turn that sweeps the beam onto a near object freezes it the same way: then it stands.
        # (not while stepping out of a walker's way: that choice has judged where the app's stop would leave the
        # robot already, markers included, and standing in his way is no way out)
        if (v != 0.0 or w != 0.0) and p.ultrasonic_stop > 0.0 and passing_found:
            # objects that stay where they are only (t_obj predicts the markers too, standing): a walker in the
            # beam freezes the robot until he has walked on, and what that does to the clearance step 3 has
            # judged already (_app_stopped)
            beam = self._beam(pose, state, v_now, latency, objects, detections)
            _, at_stop = beam.swept(v, w)
            # (only what brings something nearer into the beam: turning away from what is in it is the way out)
            # (nor where the robot stops within arrive_tolerance of the goal: the app holding it there holds it
            # where it has arrived; the planner lets a path into the zone only that near the goal, where no
            # heading that arrives keeps it clear, services/planning/ultrasonic.py)
            arriving = p.goal is not None and math.hypot(traj[1][-1] - p.goal[0],
                                                         traj[2][-1] - p.goal[1]) <= p.arrive_tolerance
            if (beam.now_range >= p.ultrasonic_stop and at_stop < min(beam.zone, beam.now_range - 1e-3)
                    and not arriving):
                new_w = w if beam.turn_clear(w) else 0.0
                if (0.0, new_w) != (v, w):
                    v, w, traj = 0.0, new_w, beam.swept(0.0, new_w)[0]
                    clearance = self._min_clearance(traj, objects)[0]
                    action = "ultrasonic"
                    reason = (f"{at_stop:.2f} m of front range at the stop (the robot app stops under "
                              f"{p.ultrasonic_stop:.2f} m and then lets it neither drive nor turn): "
                              + ("turning only" if new_w != 0.0 else "standing"))
        # 2c: ground never seen (known_ground.py; after 3b, whose turn it keeps): forwards, the footprint's stop and UNSEEN_MARGIN around it must
        # lie on ground the camera saw seen_time ago at least, behind no body; else the robot stands and looks
        # (not while stepping out of a walker's way: that choice is step 3's and 3c's)
        if p.known_ground and v > 0.0 and passing_found and action != "ultrasonic":
            gap = self._unseen_ground(pose, v, w, v_now, latency, now, objects + detections)
            if gap is not None:
                ux, uy = gap
                bearing = wrap(math.atan2(uy - pose[1], ux - pose[0]) - pose[2])
                w_look = 0.0 if abs(bearing) <= 0.5 * p.fov_half else math.copysign(p.w_look, bearing)
                if w_look != 0.0 and p.ultrasonic_stop > 0.0 and self._beam(
                        pose, state, v_now, latency, objects, detections).freezes(w_look):
                    w_look = 0.0
                v, w, action = 0.0, w_look, "unseen_ground"
                traj = stopping_trajectory(pose, v, w, v_now, latency, p.decel, p.look_ahead)
                clearance = self._min_clearance(traj, objects)[0]
                reason = (f"ground {math.hypot(ux - pose[0], uy - pose[1]):.2f} m away at {math.degrees(bearing):+.0f}° "
                          "on the way not seen by the camera (hidden or out of its cone): "
                          + ("looking" if w_look != 0.0 else "standing until it is"))
        # 3c: giving way to walkers coming at the robot (see the module docstring): out of a walker's lane, or
        # not into it.  Judged by a strip along his line rather than by clearance over a time window: a window
        # that moved with every fresh estimate of his speed put the robot's best escape heading 60° one way and
        # then the other from one command to the next, and it turned on the spot until he arrived
        if action != "look":
            walkers = self._walkers(objects, now, pose)
            if walkers:
                gave = self._give_way(pose, v, w, v_now, latency, now, objects, walkers, passing_found)
                if gave is not None:
                    v, w, traj, clearance, oid, action, reason = gave
            else:
                self._lane_side.clear()
        # 4: persons out of sight: look instead of driving into where one can be, or, standing (turning in place
        # included), instead of waiting where one could walk into the robot (not while stepping out of the way of
        # one it sees: step 3's evasion comes first)
        evading = (action == "slow" and not passing_found) or action == "give_way"
        discs = (self.unseen_discs(now, pose) if self.scan_done and not evading else [])
        if discs:
            if v != 0.0:        # where the robot goes until it has stopped
                tr = stopping_trajectory(pose, v, w, v_now, latency, p.decel)
            else:               # where it stands, until look_ahead
                tr = stopping_trajectory(pose, 0.0, 0.0, 0.0, 0.0, p.decel, p.look_ahead)
            hc, _, hid = self._min_clearance(tr, discs)
            h = self.persons[hid]
            # walkers out of sight coming at the robot: whichever disc is nearest, standing to look for it is
            # judged against them too (the look for a crosser who had walked away stopped the robot's move off a
            # head-on walker's line, and he walked into it: two_persons)
            walkers = [q for q in (self.persons[d.id] for d in discs)
                       if q.predicted and q.approach_speed(now, pose) > APPROACH_MIN]
            if hc < p.margin and walkers:
                wk = min(walkers, key=lambda q: math.hypot(q.centre(now)[0] - pose[0], q.centre(now)[1] - pose[1]))
                # a move that, kept up, keeps the robot further from the track of a walker coming at it than
                # standing would (evading him: turning away from him puts him out of sight) is not turned back
                # towards him; both judged as step 3 judges its no-pass candidates (kept up until look_ahead,
                # then standing while he walks on, until EVADE_HOLD × look_ahead: stepping off his line gains
                # little within look_ahead, and its stop alone is the same as standing's), against his track
                # (his body on it, not the growing disc, whose growth the end of that time would decide).  A
                # crossing walker timed to meet the robot also comes at it, but driving on meets him and
                # standing lets him pass: that one is looked for.  Not for one who stood when last seen: where
                # he is now is unknown, and looking tells
                # he is looked for only if neither that move nor a step out of his way (step 3's candidates, against
                # the objects and his track) keeps further from him than standing: standing to look for a walker
                # hidden behind another person let him walk into the robot
                hold = EVADE_HOLD * p.look_ahead
                tracks = [replace(d, reach=None) for d in discs]
                stand = stopping_trajectory(pose, 0.0, 0.0, v_now, latency, p.decel, hold)
                standing = self._min_clearance(stand, tracks, extrapolate=True)[0]
                if v != 0.0 and self._min_clearance(
                        stopping_trajectory(pose, v, w, v_now, p.look_ahead, p.decel, hold), tracks,
                        extrapolate=True)[0] >= standing + AWAY_MIN:
                    hc = math.inf
                elif standing < p.margin:       # his track runs through where the robot stands
                    cand, e_traj, e_clear, _, _ = self._evasion(pose, v, w, v_now, objects + tracks, True)
                    if e_clear >= self._min_clearance(stand, objects + tracks, extrapolate=True)[0] + AWAY_MIN:
                        hc, traj, clearance, oid, action = math.inf, e_traj, e_clear, wk.id, "slow"
                        v, w = self._command(cand, pose, v_now, latency, now)
                        self._evading = cand
                        reason = (f"person {wk.id} out of sight for {now - wk.t_seen:.1f} s walks at the robot: "
                                  f"stepping out of his way ({e_clear:.2f} m"
                                  + (f", towards {math.degrees(wrap(cand[1])):+.0f}°)" if cand[0] == "escape"
                                     else ")"))
            if hc < p.margin:
                cx, cy = h.centre(now)
                bearing = wrap(math.atan2(cy - pose[1], cx - pose[0]) - pose[2])
                # turn towards him (a turn in place sweeps nothing), stand once he would be well in view
                w = 0.0 if abs(bearing) <= 0.5 * p.fov_half else math.copysign(p.w_look, bearing)
                how = ""
                if w != 0.0 and p.ultrasonic_stop > 0.0:
                    # but not the beam onto a marker (step 3b's rule): a look that turned the robot to face one
                    # 0.35 m away had the app freeze it there, and the walker it looked for walked into it
                    # (walker_and_markers).  Then the long way round, unless he would be in view already
                    beam = self._beam(pose, state, v_now, latency, objects, detections)
                    if beam.freezes(w):
                        w = -w if abs(bearing) > p.fov_half and beam.turn_clear(-w) else 0.0
                        how = (" the long way round" if w != 0.0 else "") + " (the short way turns the ultrasonic " \
                              "beam onto an object)"
                v, action, oid = 0.0, "look", hid
                traj = stopping_trajectory(pose, v, w, v_now, latency, p.decel, p.look_ahead)
                clearance = self._min_clearance(traj, objects)[0]
                reason = (f"person {hid} out of sight for {now - h.t_seen:.1f} s could be "
                          + ("on the way" if cmd_v != 0.0 else "walking into the robot")
                          + f" ({hc:.2f} m from the footprint): looking {math.degrees(bearing):+.0f}°{how}")
        _, x, y, _ = traj
        dist = float(np.sum(np.hypot(np.diff(x), np.diff(y)))) if len(x) > 1 else 0.0
        return Decision(action, v, w, float(cmd_v), float(cmd_w), clearance, oid, dist, reason)


class _Beam:
    """The lock-step app's front ultrasonic beam over the robot's next moves (step 3b, and step 4's look): the
    nearest it comes to a body that stays where it is (`circles`), from where the robot is (`pose`, its yaw rate
    `w_now`)."""

    def __init__(self, p: SupervisorParams, pose, w_now: float, v_now: float, latency: float,
                 circles: list[tuple[float, float, float]]):
        self.p, self.pose, self.w_now, self.v_now, self.latency, self.circles = p, pose, w_now, v_now, latency, circles
        self.zone = p.ultrasonic_stop + p.ultrasonic_margin
        self.now_range = front_range(pose, p.footprint, p.ultrasonic_half_angle, p.ultrasonic_range, circles)

    def stop_range(self, tr) -> float:
        """The nearest the beam comes to a body along the trajectory, not only where the robot stops: an arc that
        turned the beam off a marker by its end passed and drove through the zone on the way, and the app held
        the robot there (small_markers)."""
        _, tx, ty, tth = tr
        p = self.p
        return float(np.min(front_ranges(tx, ty, tth, p.footprint, p.ultrasonic_half_angle, p.ultrasonic_range,
                                         self.circles)))

    def swept(self, cv: float, cw: float):
        """(the stopping trajectory of (cv, cw) as commanded, the nearest range along it or along the same
        command at the yaw rate the robot has): the base's yaw rate lags the command, and over the latency the
        robot may go on turning as it does (large_objects: turning at 0.63 rad/s, commanded 0.3, the heading
        swung 0.4 rad past its plan, onto an object beside the way, and the app froze the robot there for good)."""
        p = self.p
        tr = stopping_trajectory(self.pose, cv, cw, self.v_now, self.latency, p.decel, p.look_ahead)
        if abs(self.w_now) <= abs(cw) and self.w_now * cw >= 0.0:
            return tr, self.stop_range(tr)
        lag = stopping_trajectory(self.pose, cv, self.w_now, self.v_now, self.latency, p.decel, p.look_ahead)
        return tr, min(self.stop_range(tr), self.stop_range(lag))

    def turn_clear(self, w: float) -> bool:
        """Whether turning in place at `w` keeps the beam off every body nearer than the zone, or at least no
        nearer than standing would (the robot's momentum it cannot help), both as commanded and at the yaw rate
        it has: "no worse than standing" alone let a turn towards a near object go on (0.75 -> 0.25 rad/s,
        refused drives) until the beam met it and the app froze the robot for good (suite large_objects,
        mixed_sizes_clear: blocked)."""
        if w == 0.0:
            return False
        turn, turn_range = self.swept(0.0, w)
        stand, stand_range = self.swept(0.0, 0.0)
        return (turn_range >= min(self.zone, stand_range - 1e-3)
                and self.stop_range(turn) >= min(self.zone, self.stop_range(stand) - 1e-3))

    def freezes(self, w: float) -> bool:
        """Turning at `w` from outside the app's stop would sweep the beam onto a body (not turn_clear)."""
        return self.now_range >= self.p.ultrasonic_stop and not self.turn_clear(w)


def _furthest(options: list[tuple], side0: float | None, back0: bool | None) -> tuple:
    """Step 3c's way out when none keeps clear: the one whose stop keeps furthest (options' o[8][0]), the side
    (o[4]) and the way of driving (o[5], backing off) chosen last time each counting EVADE_STICK more."""
    return max(options, key=lambda o: o[8][0] + (EVADE_STICK if side0 is not None and o[4] == side0 else 0.0)
               + (EVADE_STICK if back0 is not None and o[5] == back0 else 0.0))


def _lane_gate(wk: Walker, age: float) -> float:
    """How near his walked-on track a person seen `age` s after a walker's last estimate must be to be him (step
    3c): his body, LANE_GATE, and LANE_GATE_GROWTH per second.  Not step 4's reach (where he can be at all):
    that grew past a crosser 1.4 m from a hidden head-on walker within 2 s, the walker was taken for the
    crosser and forgotten, and walked into the robot (two_persons)."""
    return wk.radius + LANE_GATE + LANE_GATE_GROWTH * max(0.0, age)


def _stays(ob: SupervisedObject) -> bool:
    return len(ob.t) == 1 or (float(np.ptp(ob.x)) <= STAYS_SPREAD and float(np.ptp(ob.y)) <= STAYS_SPREAD)


def _speed_towards(vx: float, vy: float, px: float, py: float, pose) -> float:
    """The component of a velocity at (px, py) towards the robot's position [m/s] (negative: away from it)."""
    dx, dy = pose[0] - px, pose[1] - py
    return (vx * dx + vy * dy) / max(1e-9, math.hypot(dx, dy))


def _approach_speed(ob: SupervisedObject, pose) -> float:
    """How fast a moving object's track (its mean velocity over it) comes at the robot's position [m/s]."""
    span = float(ob.t[-1] - ob.t[0])
    if span <= 0.0:
        return 0.0
    return _speed_towards((float(ob.x[-1]) - float(ob.x[0])) / span, (float(ob.y[-1]) - float(ob.y[0])) / span,
                          float(ob.x[0]), float(ob.y[0]), pose)


def _body_circles(objects: list[SupervisedObject], staying_only: bool = False) -> list[tuple[float, float, float]]:
    """(x, y, radius) of each body where it is now (not a grown disc of one out of sight), for the front range;
    `staying_only`: not those whose predicted points move."""
    return [(float(ob.x[0]), float(ob.y[0]), float(ob.radius)) for ob in objects
            if ob.reach is None and (not staying_only or _stays(ob))]


# ---- the supervisor's view of the pipeline's messages ------------------------------------------------------
def _radius(params: SupervisorParams, label: str, extent: float) -> float:
    """An object's own radius, by the planner's rule (services.planning.obstacles.safety_radius less the robot's
    footprint and margin): a static object's estimate when there is one, else what the planner assumes for its
    class; a person's body radius under his box's width, never less than the default (his box is his widest
    pose's, arms and legs change it frame by frame).  The two must agree: the planner's fallback plans keep a
    floor of this supervisor's margin plus the controller's tracking error from the contact radius, and with a
    0.12 m floor here for a 0.09 m marker, a fallback plan past it left 0.03 m instead of 0.06 m; the robot
    tracking it was pinned against the marker for good (mixed_sizes, blocked).  A box cut by the image's side
    carries no extent (the gateway's extent_width), and the map shrinks an estimate only slowly."""
    default = params.default_radius.get(label, params.default_radius.get("object", 0.12))
    if not (extent > 0 and math.isfinite(extent)):
        return default
    if label == "person":
        return max(default, float(extent) / PERSON_WIDTH_RATIO)
    return float(extent)


class MapPersonVelocity:
    """The velocity of each person map_obj holds, from his own positions (least-squares slope over the detections
    of the last `window` seconds, at least MIN_SAMPLES spanning MIN_SPAN): what the supervisor predicts persons
    with when Prediction is off or has no trajectory for one (the last check must not depend on an optional
    pillar).  Written here, not taken from services.prediction: a pillar does not import another.  A person the
    map tracks (map_obj v_std > 0: the tracking map's Kalman filter) has the map's velocity instead."""
    MIN_SAMPLES = 3
    MIN_SPAN = 0.3            # [s]

    def __init__(self, window: float = 1.0):
        self.window = float(window)
        self._hist: dict[int, list[tuple[float, float, float]]] = {}     # id -> (last_seen, x, y), oldest first
        self._tracked: dict[int, tuple[float, float]] = {}                # id -> the map's (vx, vy)

    def update(self, msg) -> None:
        ids = set()
        for o in msg.objects:
            if o.label != "person":
                continue
            ids.add(o.id)
            h = self._hist.setdefault(o.id, [])
            if not h or o.last_seen > h[-1][0]:
                h.append((float(o.last_seen), float(o.x), float(o.y)))
            while h and h[0][0] < h[-1][0] - self.window:
                h.pop(0)
            if getattr(o, "v_std", 0.0) > 0.0:
                self._tracked[o.id] = (float(o.vx), float(o.vy))
            else:
                self._tracked.pop(o.id, None)
        for id_ in [i for i in self._hist if i not in ids]:
            del self._hist[id_]
            self._tracked.pop(id_, None)

    def tracked(self, id_: int) -> bool:
        """His velocity is the tracking map's filter's (as good as Prediction's first step), not the 1-s fit."""
        return id_ in self._tracked

    def velocity(self, id_: int) -> tuple[float, float]:
        if id_ in self._tracked:
            return self._tracked[id_]
        h = self._hist.get(id_, [])
        if len(h) < self.MIN_SAMPLES or h[-1][0] - h[0][0] < self.MIN_SPAN:
            return 0.0, 0.0
        t, x, y = (np.array(c) for c in zip(*h))
        t = t - t.mean()
        d = float(np.dot(t, t))
        return float(np.dot(t, x - x.mean()) / d), float(np.dot(t, y - y.mean()) / d)


def objects_from_map_obj(msg, params: SupervisorParams, now: float | None = None,
                         velocity: MapPersonVelocity | None = None) -> list[SupervisedObject]:
    """Map_obj's objects where they are; with `velocity` (and `now`), its persons move on at their own velocity
    from their last detection until look_ahead (a t_obj trajectory, merged after, wins)."""
    out = []
    for o in msg.objects:
        r = _radius(params, o.label, o.radius)
        vx, vy = velocity.velocity(o.id) if (velocity is not None and o.label == "person") else (0.0, 0.0)
        if (vx, vy) == (0.0, 0.0) or now is None:
            out.append(SupervisedObject(o.id, o.label, r, np.zeros(1), np.array([o.x]), np.array([o.y])))
            continue
        age = max(0.0, now - o.last_seen)
        t = np.array([0.0, params.look_ahead])
        out.append(SupervisedObject(o.id, o.label, r, t, o.x + vx * (age + t), o.y + vy * (age + t),
                                    predicted=velocity.tracked(o.id), track_age=max(0.0, now - o.first_seen),
                                    v_std=float(o.v_std)))
    return out


FORECAST_SPREAD_MIN = 1e-3          # [m] points this near a person's constant-velocity track are on it


def tracked_velocity(tr) -> tuple[float, float]:
    """A trajectory's tracked velocity: its (vx, vy); where both are 0 (a predictor that does not fill them in)
    the velocity of its first segment."""
    if tr.vx != 0.0 or tr.vy != 0.0:
        return float(tr.vx), float(tr.vy)
    pts = sorted(tr.points, key=lambda q: q.t)
    if len(pts) >= 2 and pts[1].t > pts[0].t:
        dt = pts[1].t - pts[0].t
        return (pts[1].x - pts[0].x) / dt, (pts[1].y - pts[0].y) / dt
    return 0.0, 0.0


def objects_from_t_obj(msg, params: SupervisorParams, now: float) -> list[SupervisedObject]:
    """Predicted trajectories, point times shifted to "seconds from now" (held outside their span).  A person
    follows his constant-velocity track from the first point at the trajectory's tracked (vx, vy); where the
    predictor's points leave it (a learned forecast: prediction.algo lstm), his circle grows by the distance to
    them, so it holds both.  The safety layer keeps to physics and does not inherit a learned model's errors
    (head-on, the LSTM had a slow walker stop where he walked on); with the linear predictor the points are that
    track and nothing changes."""
    age = max(0.0, now - msg.header.stamp)
    out = []
    for tr in msg.trajectories:
        pts = sorted(tr.points, key=lambda q: q.t)
        t = np.array([q.t for q in pts]) - age
        keep = np.concatenate([[True], np.diff(t) > 1e-9])
        t, x, y = t[keep], np.array([q.x for q in pts])[keep], np.array([q.y for q in pts])[keep]
        spread = None
        if tr.label == "person" and len(t) > 1:
            vx, vy = tracked_velocity(tr)
            cx, cy = x[0] + vx * (t - t[0]), y[0] + vy * (t - t[0])
            d = np.hypot(x - cx, y - cy)
            if float(d.max()) > FORECAST_SPREAD_MIN:
                x, y, spread = cx, cy, d
        out.append(SupervisedObject(tr.id, tr.label, _radius(params, tr.label, tr.radius), t, x, y,
                                    predicted=True, spread=spread))
    return out


def objects_from_p_obj(msg, pose, params: SupervisorParams) -> list[SupervisedObject]:
    """Detections (base_link) placed with the robot pose `pose` (Mapping off); ids are negative slot numbers."""
    c, s = math.cos(pose[2]), math.sin(pose[2])
    return [SupervisedObject(-(k + 1), o.label, _radius(params, o.label, o.radius), np.zeros(1),
                             np.array([pose[0] + c * o.x - s * o.y]), np.array([pose[1] + s * o.x + c * o.y]))
            for k, o in enumerate(msg.objects)]


def persons_from_map_obj(msg, t_obj, params: SupervisorParams,
                         velocity: MapPersonVelocity | None = None) -> list[UnseenPerson]:
    """Step 4's input: map_obj's persons at their last detection, with the tracked velocity of the same id's
    t_obj trajectory (tracked_velocity: its constant-velocity track, as objects_from_t_obj), else the map's own
    (`velocity`), else 0."""
    vel: dict[int, tuple[float, float]] = {}
    for tr in (t_obj.trajectories if t_obj is not None else ()):
        if len(tr.points) >= 2:
            vel[tr.id] = tracked_velocity(tr)
    own = velocity.velocity if velocity is not None else (lambda _id: (0.0, 0.0))
    tracked = velocity.tracked if velocity is not None else (lambda _id: False)
    return [UnseenPerson(o.id, float(o.last_seen), float(o.x), float(o.y), *vel.get(o.id, own(o.id)),
                         _radius(params, o.label, o.radius), predicted=o.id in vel or tracked(o.id),
                         first_seen=float(o.first_seen), v_std=float(o.v_std))
            for o in msg.objects if o.label == "person"]


def merge_objects(*lists: list[SupervisedObject]) -> list[SupervisedObject]:
    """By id, a later list winning (map_obj, then t_obj: a predicted object is checked where it will be)."""
    by_id: dict[int, SupervisedObject] = {}
    for lst in lists:
        for ob in lst:
            old = by_id.get(ob.id)
            # (the map's track age stays: t_obj does not carry it)
            if old is not None and ob.track_age == math.inf:
                ob = replace(ob, track_age=old.track_age)
            if old is not None and ob.v_std == 0.0 and old.v_std > 0.0:
                ob = replace(ob, v_std=old.v_std)        # (nor its velocity's 1-σ)
            by_id[ob.id] = ob
    return list(by_id.values())
