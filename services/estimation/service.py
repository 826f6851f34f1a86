"""State estimation service: x_imu -> x_v (every estimation.dt) and, if mapping is active,
p_obj + x_v history -> map_obj (every estimation.mapping.dt).

* Every x_imu is run through the estimator (estimation.algo: Eq. 3-5, or Eq. 3-5 + EKF) as it arrives (so restarts are judged on consecutive
  messages and the pose history is complete); the loop publishes the newest estimate with the stamp of
  the x_imu it comes from.  Nothing is published before the first x_imu.  An estimate older than
  estimation.state_timeout goes out with header.valid False (and a warning): consumers must stop.
* Mapping: p_obj messages are queued (with mapping.react the loop runs as each arrives, as well as every
  mapping.dt); each is placed on the map with the robot pose interpolated at its
  stamp, once the pose history covers that stamp (or POSE_WAIT after it, holding the newest pose); within
  POSE_SNAP of an x_imu, with that x_imu's pose.
  map_obj carries the confirmed objects only (estimation.mapping.min_obs detections within confirm_window).
  With mapping off this part is not started at all.
* The world frame survives a restart of this process: with $PILLARS_STATE_DIR set (`pillars run` and `up` set it),
  the estimator's snapshot (X0 and the last pose) is saved there every SAVE_EVERY and whenever X0 changes, and
  restored at start-up when it is at most RESTORE_MAX_AGE old (older: another session's, ignored and said so).
"""
from __future__ import annotations

import threading
from collections import deque

import numpy as np

from common.clock import Rate
from common.messages import MAX_MAP_OBJECTS
from common.persist import load_state, save_state, state_path
from common.pose_history import PoseHistory
from common.runtime import ServiceContext, service_main

from .algorithms import MAPPING_ALGOS, ROBOT_STATE_ALGOS

# how long a p_obj may wait for the x_imu that covers its stamp [s]: over two x_imu periods of the lock-step
# robot (0.2 s); at 0.2 s a p_obj whose x_imu came a few ms late was placed with the held pose, or, had that
# x_imu been taken in first, interpolated (a race seen in a reference recording: the map 1e-5 m apart)
POSE_WAIT = 0.5
# a p_obj stamped within this of an x_imu is placed with that x_imu's pose, at once (the robot moves under a
# centimetre in it, below the depth noise): the lock-step robot stamps its image 1-2 ms after its x_imu, and
# waiting for the next x_imu to interpolate made the map depend on which of the two came first
POSE_SNAP = 0.02
SAVE_EVERY = 0.5          # [s] pipeline time between two saves of the world frame
RESTORE_MAX_AGE = 60.0    # [s] a saved world frame older than this belongs to another session


def _map_loop(ctx: ServiceContext, history: PoseHistory, wake: threading.Event | None = None) -> None:
    """wake (mapping.react): set by each p_obj, and by each x_imu (the pose a queued p_obj waits for); the loop
    then takes in what it can at once, and publishes only if it took something in."""
    mcfg = ctx.cfg.estimation.mapping
    mapping = MAPPING_ALGOS.make(mcfg.algo, mcfg, ctx.cfg.robot)
    queue: deque = deque(maxlen=100)

    def on_p_obj(msg) -> None:
        queue.append(msg)
        if wake is not None:
            wake.set()
    ctx.bus.subscribe("p_obj", on_p_obj)
    pub = ctx.bus.publisher("map_obj")
    rate = Rate(mcfg.dt, ctx.clock, "mapping", ctx.log)
    warn = ctx.warn.ready             # throttled on the pipeline clock (common.runtime)
    ctx.log.info("mapping: algo %s, range_max %.1f m, motion_max %.2f m, forget_after %.0f s (persons %.1f s), "
                 "confirmed after %d detections within %.1f s", mcfg.algo, mcfg.range_max, mcfg.motion_max,
                 mcfg.forget_after, mcfg.forget_after_person, mcfg.min_obs, mcfg.confirm_window)
    taken = -1.0                            # header.stamp of the newest p_obj taken in (map_obj.p_obj_stamp)
    while rate.sleep(ctx.stop, wake):
        now = ctx.clock.now()
        before = taken
        while queue:
            msg = queue[0]
            t = msg.header.stamp
            newest = history.newest_stamp()
            if (newest is None or t > newest + POSE_SNAP) and now - t < POSE_WAIT:
                break                       # the x_imu for this time may still be on its way
            queue.popleft()
            taken = max(taken, float(t))
            if not msg.header.valid:
                continue
            pose = history.at(t, snap=POSE_SNAP)
            if pose is None:
                if warn("pose"):
                    ctx.log.warning("mapping: no robot pose near p_obj time %.3f (newest x_imu %s); "
                                    "detections dropped", t, "none" if newest is None else f"{newest:.3f}")
                continue
            mapping.update(msg.objects, pose, t)
        if rate.reacted and taken == before:
            continue                        # woken, nothing taken in yet: the map is what it was
        objects = mapping.objects
        if len(objects) > MAX_MAP_OBJECTS:
            if warn("size"):
                ctx.log.warning("mapping: %d objects, publishing the %d seen most recently",
                                len(objects), MAX_MAP_OBJECTS)
            objects = sorted(objects, key=lambda o: o.last_seen, reverse=True)[:MAX_MAP_OBJECTS]
            objects.sort(key=lambda o: o.id)
        pub.publish(objects=objects, p_obj_stamp=taken, inputs={"p_obj": taken} if taken >= 0.0 else None)


def restore_world_frame(estimator, path, now: float, log) -> bool:
    """Restore the estimator's world frame from the state file at `path` if it is this session's."""
    snap = load_state(path, log) if path is not None else None
    if snap is None:
        return False
    try:
        age = now - float(snap["last_x_v"][0])
        if not 0.0 <= age <= RESTORE_MAX_AGE:
            log.info("estimation: the saved world frame in %s is %.0f s old: another session's, not used", path, age)
            return False
        estimator.restore(snap)
    except (KeyError, TypeError, ValueError, IndexError) as e:
        log.error("estimation: saved world frame in %s not used: %s", path, e)
        return False
    log.warning("estimation: restarted; world frame restored from %s (saved %.1f s ago, X0 = (%.3f, %.3f, %.3f))",
                path, age, *estimator.x0)
    return True


def run(ctx: ServiceContext) -> None:
    cfg = ctx.cfg.estimation
    estimator = ROBOT_STATE_ALGOS.make(cfg.algo, cfg, ctx.cfg.robot)
    history = PoseHistory()
    lock = threading.Lock()
    newest = {"state": None}
    warn = ctx.warn.ready             # throttled on the pipeline clock (common.runtime)
    path = state_path("estimation")
    restore_world_frame(estimator, path, ctx.clock.now(), ctx.log)
    saved = {"t": -np.inf, "x0": None}

    def save(now: float) -> None:
        if path is None or (now - saved["t"] < SAVE_EVERY and estimator.x0 == saved["x0"]):
            return
        snap = estimator.snapshot()
        if snap is None:
            return
        try:
            save_state(path, snap)
        except OSError as e:
            if warn("save"):
                ctx.log.error("estimation: cannot save the world frame to %s: %s", path, e)
            return
        saved["t"], saved["x0"] = now, estimator.x0

    def on_x_imu(msg) -> None:
        with lock:
            try:
                state = estimator.update(msg)
            except (ValueError, ArithmeticError, np.linalg.LinAlgError) as e:
                if warn("bad_x_imu"):
                    ctx.log.error("estimation: x_imu seq %d rejected: %s", msg.header.seq, e)
                return
            newest["state"] = state
            save(ctx.clock.now())
        history.add(state.stamp, state.pose)
        if map_wake is not None:
            map_wake.set()              # a p_obj may have waited for this pose

    map_wake = threading.Event() if cfg.mapping.active and cfg.mapping.react else None
    ctx.bus.subscribe("x_imu", on_x_imu)
    pub = ctx.bus.publisher("x_v")
    ctx.log.info("estimation: algo %s, dt %.3fs, mapping %s", cfg.algo, cfg.dt,
                 "on" if cfg.mapping.active else "off")

    mapper = None
    if cfg.mapping.active:
        def map_thread() -> None:
            try:
                _map_loop(ctx, history, map_wake)
            except Exception:
                ctx.log.exception("mapping loop failed; stopping the service")
                ctx.stop.set()

        mapper = threading.Thread(target=map_thread, name="mapping", daemon=True)
        mapper.start()

    rate = Rate(cfg.dt, ctx.clock, "estimation", ctx.log)
    try:
        while rate.sleep(ctx.stop):
            with lock:
                s = newest["state"]
            if s is None:
                if warn("none"):
                    ctx.log.warning("estimation: no x_imu yet; x_v not published")
                continue
            age = ctx.clock.now() - s.stamp
            valid = age <= cfg.state_timeout
            if not valid and warn("stale"):
                ctx.log.warning("estimation: newest x_imu is %.2fs old (> state_timeout %.2fs): x_v invalid",
                                age, cfg.state_timeout)
            pub.publish(stamp=s.stamp, valid=valid, inputs={"x_imu": s.stamp}, x=s.x, y=s.y, theta=s.theta, v=s.v,
                        w=s.w)
    finally:
        ctx.stop.set()
        if mapper is not None:
            mapper.join(timeout=2.0)


def main(argv: list[str] | None = None) -> int:
    return service_main("estimation", run, argv)
