"""Simple Mapping (paper §3.2.2): p_obj detections (base_link) + the robot pose -> map of objects (world).

For each p_obj message (every slot is read, unlike the original's 4 of 5, bug §f.7):
1. Range gate: keep detections with sqrt(x² + y²) <= range_max.  A slot at exactly (0, 0) is the robot's
   "no detection" filler (original §c.1 step 9) and is skipped: nothing can be detected at the camera.
2. Transform to world with the robot pose at the detection time (`common.geometry.body_to_world`).
3. One-to-one association (`common.association.associate`): the distances between the detections and the
   map objects of the same label form a cost matrix; `scipy.optimize.linear_sum_assignment` gives the
   assignment of least total distance, and only pairs closer than motion_max count.  So two detections
   never update the same object and two close objects stay two.  A matched object moves to
   the exponential moving average  p <- p + α (p_det − p), α = max(alpha, 1 / n_obs):
   the running mean for the first 1/alpha observations, then an exponential average.  Not a plain running
   mean, because the map also holds persons: a running mean would freeze a walking person at his average
   position and the predictor reading the map would see him static.  With α = 0.5 the depth noise
   variance falls to α/(2−α) = 1/3 of one detection's, and a walker seen every Δt lags by
   v·Δt·(1−α)/α (5 cm at the paper's 0.25 m/s and 5 Hz), a constant lag that leaves his velocity unbiased.
   Unmatched detections become new *tentative* entries.  A static object of known extent gates its detections
   tighter: within its radius plus STATIC_GATE_NOISE, as two solid bodies cannot overlap (the sliver of a
   body half hidden behind another, 0.49 m from the front one's centre, was taken for it within motion_max:
   the front one shrank from 0.20 to 0.15 m and moved towards the hidden one, which was never mapped and was
   hit; suite cluster_pair).
3a. Extent: a detection's radius (p_obj's, from the box width and depth) is folded into the entry's the same
   way (running mean, then EMA); detections without one (radius 0) leave it as it is, and do not move a static
   object whose extent is known (the gateway gives none for a box cut by the image's side, whose bearing is
   that of the visible part only).
3b. Confirmation: one detection is no evidence (the depth image has spurious returns, and a phantom near
   the goal blocks the planner for good).  A tentative entry is confirmed once it has been detected
   min_obs times within confirm_window seconds of its first detection, and dropped if it is not confirmed
   by then.  Only confirmed objects are published (`objects`); tentative ones still take part in the
   association, so their later detections count.  A confirmed object gets the next id 1, 2, 3, ... at its
   confirmation (tentative entries take none, so the ids consumers see have no gaps; never reused).
   min_obs = 1 confirms every detection at once.
3c. Overlap: a static entry whose centre lies inside another's extent is part of it and is merged into it
   (`_merge_inside`).
4. Forgetting: an object is dropped when it has not been seen for forget_after seconds *while it should
   have been visible*: only updates in which the object lay inside the camera's view (range <= range_max
   and |bearing| <= fov_half_angle from the robot's heading) add to its unseen time, and every match
   resets it.  Objects behind the robot or beside it are kept: the robot cannot see them, so not seeing
   them says nothing.  Occlusion is not modelled (an occluded object is forgotten after forget_after).
   The time between two updates counts for at most MAX_UPDATE_GAP: when p_obj stops coming (perception
   down) there is no evidence either way.
   fov_half_angle None: plain time-based forgetting, stamp − last_seen > forget_after.
   Persons (label "person") move: not seeing one where he was says nothing about where he is, so the
   view rule does not apply; a person is dropped after forget_after_person seconds without a match, in
   view or not (the same gap-capped unseen time; fov_half_angle None: stamp − last_seen).
   Forgetting is applied before the association, for the time up to this update.
4a. Negative evidence (clear view): a static object with fewer than weak_obs detections in all is dropped
   after weak_forget_after seconds undetected in *clear view*: wholly inside the field of view (its bearing
   plus its angular half-width), between CLEAR_RANGE_MIN and clear_range from the robot, and hidden by no
   nearer entry (their angular extents overlap).  A real object there is detected at nearly every frame
   (the CNN's held-out recall at 1-4 m is 0.92-0.94 per frame), so it has many detections within a second;
   a phantom (a spurious depth return, a false box repeated a few times) has the few that confirmed it, and
   held a passage closed for the whole run (mixed_sizes: the robot never moved).  Objects seen many times
   keep the forget_after rule.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from common.association import associate
from common.geometry import body_to_world, world_to_body, wrap
from common.messages import MappedObject

# Half of the Loomo camera's horizontal field of view: atan(160 / 314.14) for the 320-px depth image
# (original §c.1 step 7).
LOOMO_FOV_HALF = math.atan(160.0 / 314.14313)
MAX_UPDATE_GAP = 1.0   # [s] longest gap between two p_obj that still counts as unseen time
RADIUS_SHRINK = 4.0    # an object's radius estimate shrinks this many times slower than it grows
STATIC_ALPHA_MIN = 0.05   # "tracking": a static object's position is a running mean down to this gain
REACQUIRE_GAP = 1.0       # [s] a person seen again after this long unseen takes his chord velocity (PersonTrack)
CUT_LATERAL_STD = 0.3     # a cut person's centre, placed his radius beyond his box's inner side, is known across the
#                           line of sight to this fraction of his radius (box edges, his width seen from another side)
CLEAR_RANGE_MIN = 0.8     # [m] nearer, a body's box is cut by the image's bottom edge (4a's clear view)
UNKNOWN_RADIUS = 0.12     # [m] extent of an entry that has none yet (4a's occlusion check)
STATIC_GATE_NOISE = 0.2   # [m] a detection of a static object of known extent lies within its radius plus this of
#                           its centre (detections' position error: 5-10 cm mean, 16 cm for a part cut by the image)


@dataclass
class _Entry:
    key: int                   # internal, for tentative and confirmed entries alike
    id: int | None             # published id, given at confirmation
    x: float
    y: float
    label: str
    first_seen: float
    last_seen: float
    n_obs: int
    unseen: float = 0.0        # seconds it was in view without being detected
    clear_unseen: float = 0.0  # seconds it was in clear view (4a) without being detected
    radius: float = 0.0        # estimated radius [m] (0: no detection carried one)
    n_radius: int = 0          # detections that carried a radius

    def message(self) -> MappedObject:
        return MappedObject(id=self.id, x=self.x, y=self.y, label=self.label, first_seen=self.first_seen,
                            last_seen=self.last_seen, n_obs=self.n_obs, radius=self.radius)

    def absorb_radius(self, r: float, alpha: float) -> None:
        """Fold one detection's radius estimate in: running mean, then EMA with alpha, but shrinking
        RADIUS_SHRINK times slower than growing (a partial view, an object half out of the image or behind
        another, only ever makes a box narrower)."""
        if r > 0.0:
            self.n_radius += 1
            a = max(alpha, 1.0 / self.n_radius)
            self.radius += (a if r >= self.radius or self.n_radius == 1 else a / RADIUS_SHRINK) * (r - self.radius)


class SimpleMapping:
    """`update(detections, pose, stamp) -> list[MappedObject]` (ids ascending).

    detections: iterable of objects with x, y (base_link, m) and label (common.messages.ObjectPosition);
    pose: robot (x, y, theta) in the world frame at `stamp`, the detections' time."""

    name = "simple"

    def __init__(self, range_max: float = 10.0, motion_max: float = 0.5, forget_after: float = 30.0,
                 alpha: float = 0.5, fov_half_angle: float | None = LOOMO_FOV_HALF, min_obs: int = 1,
                 confirm_window: float = 1.5, forget_after_person: float | None = None,
                 weak_obs: int = 0, weak_forget_after: float = 3.0, clear_range: float = 4.0):
        # min_obs 1 and forget_after_person None (= forget_after) switch the two checks off (tests build the
        # class directly); the estimation service takes every value from MappingConfig.
        if not 0 < alpha <= 1:
            raise ValueError("alpha must be in (0, 1]")
        if min_obs < 1 or confirm_window <= 0:
            raise ValueError("min_obs must be >= 1 and confirm_window > 0")
        self.range_max, self.motion_max, self.forget_after = range_max, motion_max, forget_after
        self.alpha, self.fov_half_angle = alpha, fov_half_angle
        self.min_obs, self.confirm_window = int(min_obs), float(confirm_window)
        self.forget_after_person = forget_after if forget_after_person is None else forget_after_person
        if weak_obs < 0 or weak_forget_after <= 0 or clear_range <= CLEAR_RANGE_MIN:
            raise ValueError(f"weak_obs must be >= 0, weak_forget_after > 0, clear_range > {CLEAR_RANGE_MIN}")
        # weak_obs 0 switches 4a off (tests build the class directly)
        self.weak_obs, self.weak_forget_after, self.clear_range = int(weak_obs), weak_forget_after, clear_range
        self._objects: dict[int, _Entry] = {}      # key -> entry, tentative ones included
        self._next_key = 1
        self._next_id = 1
        self._last_stamp: float | None = None

    @classmethod
    def from_config(cls, mapping_cfg, robot_cfg=None, **extra) -> "SimpleMapping":
        """`extra`: the keyword arguments a subclass adds (from the same MappingConfig)."""
        fov = robot_cfg.camera_fov_half if robot_cfg is not None else LOOMO_FOV_HALF
        return cls(mapping_cfg.range_max, mapping_cfg.motion_max, mapping_cfg.forget_after,
                   alpha=mapping_cfg.alpha, fov_half_angle=fov, min_obs=mapping_cfg.min_obs,
                   confirm_window=mapping_cfg.confirm_window,
                   forget_after_person=mapping_cfg.forget_after_person, weak_obs=mapping_cfg.weak_obs,
                   weak_forget_after=mapping_cfg.weak_forget_after, clear_range=mapping_cfg.clear_range, **extra)

    @property
    def objects(self) -> list[MappedObject]:
        """The confirmed objects (what map_obj publishes), ids ascending."""
        return [e.message() for e in sorted((e for e in self._objects.values() if e.id is not None),
                                            key=lambda e: e.id)]

    def __len__(self) -> int:
        """Entries held, tentative ones included (`objects` has the confirmed ones)."""
        return len(self._objects)

    def _confirm(self, e: _Entry) -> None:
        if e.id is None and e.n_obs >= self.min_obs:
            e.id = self._next_id
            self._next_id += 1

    def _in_view(self, pose, e: _Entry) -> bool:
        if self.fov_half_angle is None:
            return True
        bx, by = world_to_body(pose, e.x, e.y)
        return math.hypot(bx, by) <= self.range_max and bx > 0 and abs(math.atan2(by, bx)) <= self.fov_half_angle

    def _clear_view(self, pose, e: _Entry) -> bool:
        """4a: e lies wholly inside the field of view, within CLEAR_RANGE_MIN..clear_range, hidden by no nearer
        entry."""
        if self.fov_half_angle is None:
            return False
        bx, by = world_to_body(pose, e.x, e.y)
        d = math.hypot(bx, by)
        if bx <= 0 or not CLEAR_RANGE_MIN <= d <= self.clear_range:
            return False
        bearing = math.atan2(by, bx)
        half = math.asin(min(1.0, (e.radius or UNKNOWN_RADIUS) / d))
        if abs(bearing) + half > self.fov_half_angle:
            return False
        for o in self._objects.values():
            if o is e:
                continue
            ox, oy = world_to_body(pose, o.x, o.y)
            do = math.hypot(ox, oy)
            if ox <= 0 or do >= d:
                continue
            o_half = math.asin(min(1.0, (o.radius or UNKNOWN_RADIUS) / max(do, 1e-6)))
            if abs(wrap(math.atan2(oy, ox) - bearing)) < half + o_half:
                return False
        return True

    def update(self, detections, pose, stamp: float) -> list[MappedObject]:
        stamp = float(stamp)
        dt = 0.0 if self._last_stamp is None else min(MAX_UPDATE_GAP, max(0.0, stamp - self._last_stamp))
        self._last_stamp = stamp if self._last_stamp is None else max(self._last_stamp, stamp)

        # 1-2: range gate, then world frame.
        dets, radii, cuts, edges = [], [], [], []
        for d in detections:
            x, y = float(d.x), float(d.y)
            if x == 0.0 and y == 0.0:
                continue
            if math.hypot(x, y) > self.range_max:
                continue
            wx, wy = body_to_world(pose, x, y)
            dets.append((wx, wy, getattr(d, "label", "object")))
            r = float(getattr(d, "radius", 0.0) or 0.0)
            radii.append(r if math.isfinite(r) and r > 0.0 else 0.0)
            cuts.append(bool(getattr(d, "cut", False)))
            ey = getattr(d, "edge_y", None)
            edges.append((x, y, float(ey)) if ey is not None and math.isfinite(ey) else None)

        # 4 (done first, so an object that expired by now is not revived by this detection): forget
        # objects that should have been seen in the time since the previous update but were not.
        for e in list(self._objects.values()):
            person = e.label == "person"
            limit = self.forget_after_person if person else self.forget_after
            if self.fov_half_angle is None:
                expired = stamp - e.last_seen > limit
            else:
                if person or self._in_view(pose, e):
                    e.unseen += dt
                expired = e.unseen > limit
                if not person and e.n_obs < self.weak_obs and self._clear_view(pose, e):
                    e.clear_unseen += dt           # 4a: negative evidence
                    expired = expired or e.clear_unseen > self.weak_forget_after
            # 3b: a tentative entry not confirmed within confirm_window of its first detection.
            if e.id is None and stamp - e.first_seen > self.confirm_window:
                expired = True
            if expired:
                del self._objects[e.key]

        # 3: one-to-one association within each entry's gate (motion_max here).
        entries = list(self._objects.values())
        expected = [self._expected(e, stamp) for e in entries] if dets else []
        matched_dets = set()
        for r, c in associate(dets, [(ex, ey, e.label) for e, (ex, ey, _) in zip(entries, expected)],
                              [gate for _, _, gate in expected]):
            e = entries[c]
            e.n_obs += 1
            if radii[r] > 0.0 or e.n_radius == 0 or e.label == "person":
                self._absorb(e, dets[r][0], dets[r][1], stamp, cut=cuts[r], pose=pose, edge=edges[r])
            # else: a detection without an extent does not move a static object whose extent is known: its box
            # is cut by the image's side (loomo_gateway.extent_width), so its bearing is that of the visible
            # part (a large object near the robot was dragged 0.2 m towards the image centre this way)
            e.absorb_radius(radii[r], self.alpha)
            e.last_seen = max(e.last_seen, stamp)
            e.unseen = e.clear_unseen = 0.0
            matched_dets.add(r)
            self._confirm(e)

        for r, (wx, wy, lab) in enumerate(dets):
            if r not in matched_dets:
                e = self._new_entry(wx, wy, lab, stamp)
                e.absorb_radius(radii[r], self.alpha)
                self._objects[e.key] = e
                self._next_key += 1
                self._confirm(e)
        self._merge_inside()
        return self.objects

    def _merge_inside(self) -> None:
        """3c: two solid bodies cannot overlap, so a static entry whose centre lies inside another's extent (the
        distance between them under the larger radius) is a part of it, not an object of its own: a second box on
        one face of a 0.3-m crate was mapped as a 0.05-m object on its surface and closed the passage beside it
        (the run ended blocked).  The entry of the smaller radius goes, its detections counted into the other's;
        the one that stays keeps its id.  An entry of unknown extent (radius 0) inside one of known extent goes too.
        Persons move, and are left alone."""
        statics = [e for e in self._objects.values() if e.label != "person"]
        gone: set[int] = set()
        for a in sorted(statics, key=lambda e: e.radius, reverse=True):
            if a.key in gone or a.radius <= 0.0 or a.id is None:     # only a confirmed object absorbs others
                continue
            for b in statics:
                if b.key == a.key or b.key in gone or b.radius > a.radius:
                    continue
                if math.hypot(a.x - b.x, a.y - b.y) < a.radius:
                    gone.add(b.key)
                    a.n_obs += b.n_obs
                    a.last_seen = max(a.last_seen, b.last_seen)
        for k in gone:
            del self._objects[k]

    # -- the parts a tracking map replaces ----------------------------------------------------------------
    def _expected(self, e: _Entry, stamp: float) -> tuple[float, float, float]:
        """Where a detection of `e` is expected at `stamp`, and the association radius: (x, y, gate)."""
        if e.label != "person" and e.n_radius > 0 and e.radius > 0.0:
            return e.x, e.y, min(self.motion_max, e.radius + STATIC_GATE_NOISE)
        return e.x, e.y, self.motion_max

    def _absorb(self, e: _Entry, wx: float, wy: float, stamp: float, cut: bool = False, pose=None,
                edge=None) -> None:
        """Fold one associated detection (world frame) into the entry (n_obs already counts it); `cut`: it
        is p_obj's `cut` (its box touches the image's side), seen from `pose`; `edge`: (x, y, edge_y) of a cut
        detection in base_link (p_obj's edge_y), or None."""
        a = max(self.alpha, 1.0 / e.n_obs)
        e.x += a * (wx - e.x)
        e.y += a * (wy - e.y)

    def _new_entry(self, wx: float, wy: float, label: str, stamp: float) -> _Entry:
        return _Entry(self._next_key, None, wx, wy, label, stamp, stamp, 1)


class PersonTrack:
    """Constant-velocity Kalman filter of one person on the floor: state (x, y, vx, vy) in the world frame.
    Process noise: white acceleration of std accel_std (the discrete Wiener model, per axis
    Q = σa² [[Δt⁴/4, Δt³/2], [Δt³/2, Δt²]]); measurement: the detected position with std meas_std per axis.
    Written here (40 lines) rather than taken from filterpy: that package is not among the project's
    dependencies, and the filter is the textbook one."""

    def __init__(self, x: float, y: float, t: float, meas_std: float, accel_std: float, speed0_std: float):
        self.s = np.array([x, y, 0.0, 0.0])
        self.P = np.diag([meas_std ** 2, meas_std ** 2, speed0_std ** 2, speed0_std ** 2])
        self.t = float(t)
        self.r2, self.q2 = meas_std ** 2, accel_std ** 2

    def predicted(self, t: float) -> tuple[np.ndarray, np.ndarray]:
        """(state, covariance) at time t (no change for t <= the filter's time: stamps may come out of order)."""
        dt = max(0.0, float(t) - self.t)
        if dt == 0.0:
            return self.s.copy(), self.P.copy()
        F = np.eye(4)
        F[0, 2] = F[1, 3] = dt
        q = self.q2 * np.array([[dt ** 4 / 4, dt ** 3 / 2], [dt ** 3 / 2, dt ** 2]])
        Q = np.zeros((4, 4))
        Q[np.ix_([0, 2], [0, 2])] = q
        Q[np.ix_([1, 3], [1, 3])] = q
        return F @ self.s, F @ self.P @ F.T + Q

    def update(self, x: float, y: float, t: float, along: tuple[float, float] | None = None,
               lateral: tuple[tuple[float, float], float] | None = None) -> None:
        """A detected position; with `along` (a unit vector), only its component along that direction; with
        `lateral` ((unit vector n, std)), the position with that much more error along n."""
        s, P = self.predicted(t)
        H = np.eye(2, 4) if along is None else np.array([[along[0], along[1], 0.0, 0.0]])
        z = np.array([x, y]) if along is None else np.array([along[0] * x + along[1] * y])
        Rm = self.r2 * np.eye(len(z))
        if lateral is not None and along is None:
            n = np.asarray(lateral[0], dtype=float)
            Rm = Rm + lateral[1] ** 2 * np.outer(n, n)
        S = H @ P @ H.T + Rm
        K = P @ H.T @ np.linalg.inv(S)
        gap = float(t) - self.t
        before = self.s[:2].copy()
        s = s + K @ (z - H @ s)
        P = P - K @ H @ P
        if gap > REACQUIRE_GAP and along is None:
            # seen again after seconds unseen: the white-acceleration model puts the whole change of velocity at
            # the end of the gap and about doubles it (a 0.8 m/s walker, 0.43 m/s before a 2.4-s gap, came back
            # at 1.20 m/s, and his walked-on track passed the robot while he was still 2 m out: two_persons).
            # His mean velocity over the gap is the chord from where he was to where he is: taken instead.
            s[2:] = (s[:2] - before) / gap
        self.s, self.P, self.t = s, 0.5 * (P + P.T), max(self.t, float(t))

    @property
    def velocity(self) -> tuple[float, float]:
        return float(self.s[2]), float(self.s[3])

    @property
    def velocity_std(self) -> float:
        """1-σ of the velocity estimate, the larger of the two axes [m/s]."""
        return float(math.sqrt(max(self.P[2, 2], self.P[3, 3], 0.0)))


class TrackingMapping(SimpleMapping):
    """"tracking": Simple Mapping for static objects, and a constant-velocity Kalman filter per person.

    Why: a walking person is out of the camera's view for seconds at a time (the robot turns; he walks past
    the image edge; HOG misses him), and the simple map holds him where he was last seen, so his next
    detection, 0.5-0.8 m further on, starts a new entry: Prediction loses the track and its velocity.  Here a
    person entry is a PersonTrack: a detection is expected at the track's position predicted to the detection
    time, within motion_max plus 3 σ of that prediction (capped at person_speed_max × the time since he was
    seen), and it updates the filter instead of the moving average.  The published position is the filtered
    one at last_seen, so map_obj keeps its meaning (where the object was at last_seen), with the filter's
    velocity and its 1-σ (vx, vy, v_std), which Prediction takes instead of its own fit.  Static objects are associated as in
    "simple", but their position is the running mean of their detections (gain down to STATIC_ALPHA_MIN), not
    the moving average the simple map needs for the persons it also holds."""

    name = "tracking"

    def __init__(self, *args, person_meas_std: float = 0.1, person_accel_std: float = 0.3,
                 person_speed0_std: float = 0.7, person_speed_max: float = 2.0, **kw):
        super().__init__(*args, **kw)
        if min(person_meas_std, person_accel_std, person_speed0_std, person_speed_max) <= 0:
            raise ValueError("person_meas_std, person_accel_std, person_speed0_std and person_speed_max must be > 0")
        self.person_meas_std, self.person_accel_std = float(person_meas_std), float(person_accel_std)
        self.person_speed0_std, self.person_speed_max = float(person_speed0_std), float(person_speed_max)
        self._tracks: dict[int, PersonTrack] = {}       # entry key -> filter (persons only)

    @classmethod
    def from_config(cls, mapping_cfg, robot_cfg=None) -> "TrackingMapping":
        c = mapping_cfg
        return super().from_config(c, robot_cfg, person_meas_std=c.person_meas_std,
                                   person_accel_std=c.person_accel_std, person_speed0_std=c.person_speed0_std,
                                   person_speed_max=c.person_speed_max)

    @property
    def objects(self) -> list[MappedObject]:
        """The confirmed objects; a person's with his filter's velocity and its 1-σ (map_obj vx, vy, v_std)."""
        keys = {e.id: k for k, e in self._objects.items() if e.id is not None}
        out = []
        for o in super().objects:
            tr = self._tracks.get(keys[o.id])
            if tr is not None:
                vx, vy = tr.velocity
                o = o.model_copy(update={"vx": vx, "vy": vy, "v_std": tr.velocity_std})
            out.append(o)
        return out

    def velocity(self, id_: int) -> tuple[float, float] | None:
        """The tracked velocity (world frame, m/s) of the published person `id_`; None for other ids."""
        for key, e in self._objects.items():
            if e.id == id_ and key in self._tracks:
                return self._tracks[key].velocity
        return None

    def update(self, detections, pose, stamp: float) -> list[MappedObject]:
        out = super().update(detections, pose, stamp)
        for key in [k for k in self._tracks if k not in self._objects]:
            del self._tracks[key]                        # forgotten entries
        return out

    def _expected(self, e: _Entry, stamp: float) -> tuple[float, float, float]:
        tr = self._tracks.get(e.key)
        if tr is None:
            return super()._expected(e, stamp)
        s, P = tr.predicted(stamp)
        sigma = math.sqrt(max(P[0, 0], P[1, 1]))
        reach = self.person_speed_max * max(0.0, stamp - e.last_seen)
        return float(s[0]), float(s[1]), self.motion_max + min(3.0 * sigma, reach)

    def _absorb(self, e: _Entry, wx: float, wy: float, stamp: float, cut: bool = False, pose=None,
                edge=None) -> None:
        tr = self._tracks.get(e.key)
        if tr is None:
            # a static object does not move: the running mean is its least-squares position, and late, near
            # views of a large object (part of it out of the image) cannot drag it (a moving average followed
            # them by 0.14 m); the gain stops at STATIC_ALPHA_MIN so a wrong early association still heals
            a = max(STATIC_ALPHA_MIN, 1.0 / e.n_obs)
            e.x += a * (wx - e.x)
            e.y += a * (wy - e.y)
            return
        along = lateral = None
        if cut and pose is not None:
            # a person whose box the image's side cuts is seen by the part inside the image: the box's bearing,
            # and so the point the depth lookup returns, is off towards the image centre by up to his half
            # width, always the same way (a walker at the edge seemed to walk into the robot's way, 0.3 m in
            # 2 s): such a detection gives his range (the depth of the visible part), not his bearing.  But the
            # box's side inside the image is his edge: with his half width known (his radius, from boxes the
            # image did not cut), his centre is that far beyond it, known to CUT_LATERAL_STD of his radius
            # across the line of sight.  Range only, a crosser at the image's edge kept the cross-range velocity
            # of his first detections: mapped 20° off his heading and 0.3 m off his line, and the robot stepped
            # out of his way onto his true line (person_crossing)
            placed = edge is not None and e.n_radius > 0 and e.radius > 0.0
            if placed:
                bx, by, ey = edge
                by = min(by, ey - e.radius) if ey > by else max(by, ey + e.radius)
                wx, wy = body_to_world(pose, bx, by)
            ux, uy = wx - float(pose[0]), wy - float(pose[1])
            n = math.hypot(ux, uy)
            if n > 1e-6:
                if placed:
                    lateral = ((-uy / n, ux / n), CUT_LATERAL_STD * e.radius)
                else:
                    along = (ux / n, uy / n)
        tr.update(wx, wy, stamp, along, lateral)
        e.x, e.y = float(tr.s[0]), float(tr.s[1])

    def _new_entry(self, wx: float, wy: float, label: str, stamp: float) -> _Entry:
        e = super()._new_entry(wx, wy, label, stamp)
        if label == "person":
            self._tracks[e.key] = PersonTrack(wx, wy, stamp, self.person_meas_std, self.person_accel_std,
                                              self.person_speed0_std)
        return e
