"""A minimal Control pillar written from docs/wire-format.md and schemas/ alone: no import from the project.

`python tests/external/minimal_controller.py --config FILE` (FILE: what `pillars up --external control` prints,
or `pillars config --scenario NAME`).  It reads `<namespace>/x_v` and `<namespace>/path` (msgpack maps), and
every control.dt of pipeline time publishes `<namespace>/control_cmds`: a pure-pursuit command towards a point
LOOKAHEAD ahead on the path (turning in place only when that point lies behind: the lock-step app refuses
to turn with less than 0.5 m of ultrasonic range ahead), slowing down on the last metre, or (0, 0) with the matching status when there is no fresh state or no path to follow.
Zenoh: client mode, multicast scouting off, the router from transport.connect (or $PILLARS_ROUTER), user and
password from $PILLARS_CREDENTIALS/control.cred when that variable is set.
"""
from __future__ import annotations

import argparse
import json
import math
import os
import signal
import threading
import time

import msgpack
import yaml
import zenoh

NAME = "control"
LOOKAHEAD = 0.35        # [m]
TURN_IN_PLACE = 1.6     # [rad] heading error beyond which the robot turns on the spot (the target behind it)
K_W = 1.5               # [1/s] turn rate per radian of heading error, turning in place
STATE_TIMEOUT = 0.5     # [s] an older x_v is not used
FOLLOWING = ("straight", "rrt", "hold")


def wrap(a: float) -> float:
    return (a + math.pi) % (2.0 * math.pi) - math.pi


class PipelineClock:
    """Pipeline time = clock.rate * (unix time - clock.epoch) (docs/wire-format.md, Clock)."""

    def __init__(self, rate: float, epoch: float):
        self.rate, self.epoch = rate, epoch

    def now(self) -> float:
        return self.rate * (time.time() - self.epoch)


def command(x_v: dict | None, path: dict | None, now: float, cfg: dict) -> tuple[float, float, str]:
    """(v, w, status) for the newest state and path."""
    v_max, w_max = cfg["robot"]["v_max"], cfg["robot"]["w_max"]
    if x_v is None or not x_v["header"]["valid"] or now - x_v["header"]["stamp"] > STATE_TIMEOUT:
        return 0.0, 0.0, "stop_stale_input"
    if path is not None and path["status"] == "goal_reached":
        return 0.0, 0.0, "goal_reached"
    if (path is None or path["status"] not in FOLLOWING or not path["points"] or not path["header"]["valid"]
            or now - path["header"]["stamp"] > cfg["control"]["path_timeout"]):
        return 0.0, 0.0, "stop_no_path"
    pts = path["points"]
    x, y, th = x_v["x"], x_v["y"], x_v["theta"]
    near = min(range(len(pts)), key=lambda i: math.hypot(pts[i]["x"] - x, pts[i]["y"] - y))
    target = pts[-1]
    for p in pts[near:]:
        if math.hypot(p["x"] - x, p["y"] - y) >= LOOKAHEAD:
            target = p
            break
    end = pts[-1]
    d_end = math.hypot(end["x"] - x, end["y"] - y)
    speed = max((p["v"] for p in pts), default=0.0)
    dx, dy = target["x"] - x, target["y"] - y
    d = math.hypot(dx, dy)
    if d < 1e-6:
        return 0.0, 0.0, "ok"
    alpha = wrap(math.atan2(dy, dx) - th)
    if abs(alpha) > TURN_IN_PLACE:                        # the target is behind: turn on the spot
        return 0.0, max(-w_max, min(w_max, K_W * alpha)), "ok"
    # slower the further the target is off the heading (the arc stays short), and on the last metre
    v = min(speed, v_max, 0.8 * d_end) * max(0.2, math.cos(alpha))
    w = 2.0 * v * math.sin(alpha) / max(d, 1e-6)          # pure pursuit: the arc through the target
    if abs(w) > w_max:                                    # keep the arc, slower
        v, w = v * w_max / abs(w), math.copysign(w_max, w)
    return v, w, "ok"


def zenoh_session(cfg: dict) -> zenoh.Session:
    conf = zenoh.Config()
    conf.insert_json5("mode", json.dumps("client"))
    conf.insert_json5("scouting/multicast/enabled", "false")
    conf.insert_json5("connect/endpoints", json.dumps([os.environ.get("PILLARS_ROUTER") or cfg["transport"]["connect"]]))
    conf.insert_json5("listen/endpoints", "[]")
    creds_dir = os.environ.get("PILLARS_CREDENTIALS")
    if creds_dir:
        with open(os.path.join(creds_dir, f"{NAME}.cred")) as f:
            user, password = f.read().strip().split(":", 1)
        conf.insert_json5("transport/auth/usrpwd", json.dumps({"user": user, "password": password}))
    return zenoh.open(conf)


def main() -> int:
    ap = argparse.ArgumentParser()
    ap.add_argument("--config", required=True)
    args = ap.parse_args()
    with open(args.config) as f:
        cfg = yaml.safe_load(f)
    ns = cfg["namespace"]
    clock = PipelineClock(cfg["clock"]["rate"], cfg["clock"]["epoch"])
    latest: dict[str, dict | None] = {"x_v": None, "path": None}
    lock = threading.Lock()

    def keep(name):
        def on_sample(sample):
            try:
                msg = msgpack.unpackb(sample.payload.to_bytes(), raw=False)
            except Exception as e:              # malformed: dropped, and said so (wire-format rule 5)
                print(f"{NAME}: {name} payload dropped: {e}", flush=True)
                return
            with lock:
                latest[name] = msg
        return on_sample

    stop = threading.Event()
    signal.signal(signal.SIGTERM, lambda *_: stop.set())
    signal.signal(signal.SIGINT, lambda *_: stop.set())
    session = zenoh_session(cfg)
    subs = [session.declare_subscriber(f"{ns}/{n}", keep(n)) for n in latest]
    pub = session.declare_publisher(f"{ns}/control_cmds")
    token = session.liveliness().declare_token(f"{ns}/@alive/{NAME}")
    print(f"{NAME}: external minimal controller on {ns}/control_cmds", flush=True)
    dt_wall = cfg["control"]["dt"] / cfg["clock"]["rate"]
    seq, next_t = 0, time.monotonic()
    try:
        while not stop.is_set():
            now = clock.now()
            with lock:
                x_v, path = latest["x_v"], latest["path"]
            v, w, status = command(x_v, path, now, cfg)
            msg = {"header": {"stamp": now, "seq": seq, "source": NAME, "frame": "world", "valid": True},
                   "v": float(v), "w": float(w), "status": status, "solver_status": "pure_pursuit",
                   "solve_time": 0.0, "path_seq": path["header"]["seq"] if path else -1, "predicted": []}
            pub.put(msgpack.packb(msg, use_bin_type=True))
            seq += 1
            next_t += dt_wall
            stop.wait(max(0.0, next_t - time.monotonic()))
    finally:
        pub.put(msgpack.packb({"header": {"stamp": clock.now(), "seq": seq, "source": NAME, "frame": "world",
                                          "valid": True}, "v": 0.0, "w": 0.0, "status": "stop_no_path",
                               "solver_status": "shutdown", "solve_time": 0.0, "path_seq": -1, "predicted": []},
                              use_bin_type=True))
        token.undeclare()
        for s in subs:
            s.undeclare()
        pub.undeclare()
        session.close()
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
