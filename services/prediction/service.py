"""Prediction service: tracked objects -> t_obj (trajectories, world frame) every prediction.dt, and with
prediction.react on each input with new detections too.

Input, chosen by estimation.mapping.active:
* mapping on: map_obj (world frame, ids from the map); each object's last_seen is its observation time,
  so an object the map did not see again adds no observation; a tracked person's velocity (vx, vy, v_std)
  comes with it;
* mapping off: p_obj (base_link) placed in the world with the x_v interpolated at the p_obj stamp (never
  robot-frame positions published as global, bug §f.8), ids from a short-memory nearest-neighbour tracker
  (tracker.py: Mapping's one-to-one association, raw positions, forgotten after prediction.track_memory s
  unseen).
"""
from __future__ import annotations

import threading
from collections import deque

from common.clock import Rate
from common.messages import MAX_TRAJECTORIES
from common.pose_history import PoseHistory
from common.runtime import ServiceContext, service_main

from .algorithms import PREDICTORS
from .linear import Observation
from .tracker import PObjTracker

POSE_WAIT = 0.2           # how long a p_obj may wait for an x_v covering its stamp [s]


def map_observations(map_msg) -> list[Observation]:
    return [Observation(o.id, o.last_seen, o.x, o.y, o.label, o.radius, o.vx, o.vy, o.v_std) for o in map_msg.objects]


def run(ctx: ServiceContext) -> None:
    cfg = ctx.cfg.prediction
    mcfg = ctx.cfg.estimation.mapping
    predictor = PREDICTORS.make(cfg.algo, cfg)
    pub = ctx.bus.publisher("t_obj")
    rate = Rate(cfg.dt, ctx.clock, "prediction", ctx.log)
    warn = ctx.warn.warn              # throttled on the pipeline clock (common.runtime)

    wake = threading.Event() if cfg.react else None
    fresh = {"p_obj_stamp": None}

    def new_detections(msg) -> bool:
        # (the map publishes every mapping.dt, mostly unchanged: only one that took in a p_obj wakes the loop)
        changed = msg.p_obj_stamp != fresh["p_obj_stamp"]
        fresh["p_obj_stamp"] = msg.p_obj_stamp
        return changed

    if mcfg.active:
        map_obj = ctx.bus.latest("map_obj", wake=wake, wake_if=new_detections)
        ctx.log.info("prediction: algo %s from map_obj, horizon %.2fs, n_pred %d, n_past %d",
                     cfg.algo, cfg.horizon, cfg.n_pred, cfg.n_past)
    else:
        history = PoseHistory()
        queue: deque = deque(maxlen=100)
        tracker = PObjTracker(mcfg.range_max, mcfg.motion_max, memory=ctx.cfg.prediction.track_memory)

        def on_x_v(msg) -> None:
            if msg.header.valid:
                history.add(msg.header.stamp, (msg.x, msg.y, msg.theta))

        ctx.bus.subscribe("x_v", on_x_v)
        def on_p_obj(msg) -> None:
            queue.append(msg)
            if wake is not None:
                wake.set()
        ctx.bus.subscribe("p_obj", on_p_obj)
        ctx.log.info("prediction: algo %s from p_obj + x_v (mapping off), horizon %.2fs, n_pred %d, n_past %d",
                     cfg.algo, cfg.horizon, cfg.n_pred, cfg.n_past)

    used: dict[str, float] = {}       # provenance (header.inputs): the newest input taken in
    while rate.sleep(ctx.stop, wake):
        now = ctx.clock.now()
        if mcfg.active:
            msg = map_obj.get()
            if msg is not None:
                predictor.observe(map_observations(msg))
                used = {"map_obj": msg.header.stamp}
        else:
            while queue:
                msg = queue[0]
                t = msg.header.stamp
                newest = history.newest_stamp()
                if (newest is None or t > newest) and now - t < POSE_WAIT:
                    break
                queue.popleft()
                if not msg.header.valid:
                    continue
                pose = history.at(t)
                if pose is None:
                    warn("pose", "prediction: no valid x_v near p_obj time %.3f; detections dropped", t)
                    continue
                predictor.observe(tracker.update(msg.objects, pose, t))
                used = {"p_obj": t}
        trajectories = predictor.predict(now)
        if len(trajectories) > MAX_TRAJECTORIES:
            warn("size", "prediction: %d trajectories, publishing the first %d", len(trajectories),
                 MAX_TRAJECTORIES)
            trajectories = trajectories[:MAX_TRAJECTORIES]
        pub.publish(stamp=now, trajectories=trajectories, inputs=used)


def main(argv: list[str] | None = None) -> int:
    return service_main("prediction", run, argv)
