"""Perception service: every perception.dt (and, with perception.react, as soon as a camera frame arrives) run
the detector on the newest camera frame not processed yet and publish `bboxes` (an empty list when nothing is
seen: the robot must know there is nothing)."""
from __future__ import annotations

import threading
import time

import cv2

from common.clock import Rate
from common.messages import BBox
from common.runtime import ServiceContext, service_main

from .algorithms import DETECTORS
from .detector import decode_image


def frame_key(msg) -> tuple:
    """Identity of one camera frame (a restarted publisher reuses seq numbers, stamps move on)."""
    return (msg.header.source, msg.header.seq, msg.header.stamp)


def run(ctx: ServiceContext) -> None:
    cfg = ctx.cfg.perception
    detector = DETECTORS.make(cfg.algo, cfg)
    wake = threading.Event() if cfg.react else None
    camera = ctx.bus.latest("camera", wake=wake)
    pub = ctx.bus.publisher("bboxes")
    rate = Rate(cfg.dt, ctx.clock, "perception", ctx.log)
    last_key = None
    ctx.warn.ready("camera")           # start-up grace: the first "no new frame" comes one period in
    n_frames, busy = 0, 0.0
    ctx.log.info("perception: algo %s, dt %.3fs%s, max_boxes %d", cfg.algo, cfg.dt,
                 ", and on each frame" if cfg.react else "", cfg.max_boxes)
    while rate.sleep(ctx.stop, wake):
        msg, age = camera.get_with_age(ctx.clock.now())
        if msg is None or frame_key(msg) == last_key:
            if rate.reacted:
                continue                 # (woken by a frame taken in already)
            ctx.warn.warn("camera", "perception: no new camera frame (newest is %s)",
                          "missing" if msg is None else f"{age:.2f}s old")
            continue
        last_key = frame_key(msg)
        try:
            image = decode_image(msg.width, msg.height, msg.encoding, msg.data)
            t0 = time.perf_counter()
            detections = detector.update(image)
            busy += time.perf_counter() - t0
        except (ValueError, cv2.error) as e:     # one bad frame is logged and skipped, never fatal
            ctx.log.error("perception: cannot process camera frame seq %d: %s", msg.header.seq, e)
            continue
        n_frames += 1
        if n_frames % 100 == 0:
            ctx.log.info("perception: %d frames, %.2f ms per frame", n_frames, 1e3 * busy / n_frames)
        pub.publish(inputs={"camera": msg.header.stamp},
                    image_width=msg.width, image_height=msg.height, image_stamp=msg.header.stamp,
                    boxes=[BBox(cx=d.cx, cy=d.cy, w=d.w, h=d.h, score=d.score, label=d.label)
                           for d in detections])


def main(argv: list[str] | None = None) -> int:
    return service_main("perception", run, argv)
