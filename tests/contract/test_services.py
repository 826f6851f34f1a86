"""Contract per key with the REAL services (subprocesses, real CLI) around one in-process Zenoh router.

For every (key, consumer process) of the topic table: valid input makes the consumer publish; then malformed
payloads (random bytes, not a map, wrong type, NaN, inf, missing field; for camera also an oversize image and
a wrong image size; for bboxes too many boxes) are put raw on its input key; the consumer must log
"dropped malformed <key> payload", stay alive, and publish again from the next valid input.  At the end every
service is stopped with SIGTERM, must exit 0 and report exactly the expected drop counts per key.  And every
payload the real producers put on the wire validates against schemas/<key>.json.

Each service runs once for the module, in a namespace of its own (ct_<name>), so that the test is the only
producer of its inputs.  The gateway drives a simulated Loomo running in this process.
"""
from __future__ import annotations

import ast
import json
import math
import os
import random
import re
import subprocess
import sys
import threading
import time
from collections import defaultdict
from dataclasses import dataclass, field
from pathlib import Path

import msgpack
import numpy as np
import pytest
import yaml

from common import messages as m
from common.bus import Bus, open_client, open_router
from common.clock import Clock
from common.config import config_from_dict
from pillars.system.launcher import free_port, free_port_block
from common.schema import SCHEMA_DIR
from services.loomo_sim.scenario import Scenario, StaticObject
from common.topics import TOPICS
from tests.samples import sample

pytestmark = pytest.mark.integration
REPO = Path(__file__).resolve().parents[2]
STARTUP = 40.0


# ---- malformed payloads ------------------------------------------------------------------------------------
def _first_float(d, path=()):
    """Path of the first float leaf outside the header (depth first), else header.stamp."""
    for k, v in d.items() if isinstance(d, dict) else enumerate(d):
        if k == "header":
            continue
        if isinstance(v, float):
            return path + (k,)
        if isinstance(v, (dict, list)) and v:
            p = _first_float(v, path + (k,))
            if p:
                return p
    return None if path else ("header", "stamp")


def _set(d, path, value):
    for k in path[:-1]:
        d = d[k]
    d[path[-1]] = value


def malformed(name: str) -> dict[str, bytes]:
    model = TOPICS[name].model
    good = sample(name).model_dump()
    pack = lambda d: msgpack.packb(d, use_bin_type=True)   # noqa: E731
    out = {"random bytes": b"\xc1" + random.Random(name).randbytes(40), "not a map": pack([1, 2, 3])}
    d = sample(name).model_dump()
    d["header"]["seq"] = "three"
    out["wrong type"] = pack(d)
    where = _first_float(good)
    for label, bad in (("NaN", math.nan), ("inf", math.inf)):
        d = sample(name).model_dump()
        _set(d, where, bad)
        out[f"{label} in {'.'.join(map(str, where))}"] = pack(d)
    required = [f for f, info in model.model_fields.items() if info.is_required() and f != "header"]
    d = sample(name).model_dump()
    del d[required[0] if required else "header"]
    out[f"missing {required[0] if required else 'header'}"] = pack(d)
    if name == "camera":
        d = sample(name).model_dump()
        d.update(width=1280, height=960, data=bytes(1280 * 960 * 3))
        out["oversize image"] = pack(d)
        d = sample(name).model_dump()
        d["data"] = d["data"][:-1]
        out["wrong image size"] = pack(d)
    if name == "bboxes":
        d = sample(name).model_dump()
        d["boxes"] = d["boxes"] * 6
        out["too many boxes"] = pack(d)
    for label, payload in out.items():       # the cases must really be invalid
        with pytest.raises(m.DecodeError):
            m.decode(payload, model)
    return out


# ---- the stack ---------------------------------------------------------------------------------------------
SERVICES = {
    # name: (module, config overrides)
    "perception": ("services.perception", {}),
    "estimation": ("services.estimation", {}),
    "planning": ("services.planning", {"prediction": {"active": True},
                                       "planning": {"dt": 0.3, "time_budget": 0.1, "max_iter": 200}}),
    "control": ("services.control", {}),
    "prediction": ("services.prediction", {"prediction": {"active": True}}),
    "prediction_nomap": ("services.prediction", {"prediction": {"active": True},
                                                 "estimation": {"mapping": {"active": False}}}),
    # no look-around before the first drive: the contract is that a valid command reaches the robot
    "loomo_gateway": ("services.loomo_gateway", {"gateway": {"reconnect_min": 0.1, "reconnect_max": 0.5},
                                                 "safety": {"scan_angle": 0.0}}),
}
OUTPUTS = {"perception": ("bboxes",), "estimation": ("x_v", "map_obj"), "planning": ("path",),
           "control": ("control_cmds",), "prediction": ("t_obj",), "prediction_nomap": ("t_obj",),
           "loomo_gateway": ("camera", "x_imu", "p_obj", "safety")}


@dataclass
class Service:
    name: str
    ns: str
    proc: subprocess.Popen
    log_path: Path
    bus: Bus
    out: dict = field(default_factory=lambda: defaultdict(list))       # key -> decoded messages
    raw: dict = field(default_factory=lambda: defaultdict(list))       # key -> payloads (last 50)
    expected_drops: dict = field(default_factory=lambda: defaultdict(int))
    foreign: dict = field(default_factory=dict)                         # (key, source) -> publisher

    def alive(self) -> bool:
        return self.proc.poll() is None

    def log(self) -> str:
        return self.log_path.read_text(errors="replace")

    def pub(self, key):
        return self.bus.publisher(key)

    def pub_as(self, key, source):
        """A publisher whose messages carry header.source `source` (the gateway passes control_cmds only from
        control)."""
        if (key, source) not in self.foreign:
            self.foreign[key, source] = Bus(self.bus.session, self.ns, source, self.bus.clock).publisher(key)
        return self.foreign[key, source]


class Stack:
    def __init__(self, tmp: Path):
        self.tmp = tmp
        self.endpoint = f"tcp/127.0.0.1:{free_port()}"
        self.router = open_router(self.endpoint)
        self.session = open_client(self.endpoint, None)
        self.clock = Clock()
        self.services: dict[str, Service] = {}
        self.sim = None
        self._subs = []
        self._pubs = {}
        self._lock = threading.Lock()

    def now(self) -> float:
        return self.clock.now()

    def start(self) -> None:
        base = free_port_block(6)
        env = {k: v for k, v in os.environ.items() if not k.startswith("PILLARS_")}
        env["PYTHONUNBUFFERED"] = "1"
        for name, (module, overrides) in SERVICES.items():
            ns = f"ct_{name}"
            cfg = config_from_dict({**overrides, "namespace": ns, "robot": {"host": "127.0.0.1", "base_port": base},
                                    "transport": {"connect": self.endpoint}})
            if name == "loomo_gateway":
                self._start_sim(cfg)
            cfg_path = self.tmp / f"{name}.yaml"
            cfg_path.write_text(yaml.safe_dump(cfg.model_dump(mode="json")))
            log_path = self.tmp / f"{name}.log"
            proc = subprocess.Popen([sys.executable, "-m", module, "--config", str(cfg_path), "--connect",
                                     self.endpoint], cwd=REPO, env=env, stdout=open(log_path, "w"),
                                    stderr=subprocess.STDOUT)
            svc = Service(name, ns, proc, log_path, Bus(self.session, ns, "contract_test", self.clock))
            for key in OUTPUTS[name]:
                self._listen(svc, key)
            self.services[name] = svc

    def _start_sim(self, cfg) -> None:
        from services.loomo_sim.robot import SimRobot
        scenario = Scenario(name="contract", duration_max=3600, objects=[StaticObject(x=1.5, y=0.3)])
        self.sim = SimRobot(scenario, cfg, self.clock).open()
        self.sim_stop = threading.Event()
        threading.Thread(target=self.sim.run, args=(self.sim_stop,), daemon=True).start()

    def _listen(self, svc: Service, key: str) -> None:
        model = TOPICS[key].model

        def on_sample(s):
            payload = s.payload.to_bytes()
            msg = m.decode(payload, model)
            with self._lock:
                svc.out[key].append(msg)
                svc.raw[key].append(payload)
                del svc.raw[key][:-50]
                del svc.out[key][:-2000]

        self._subs.append(self.session.declare_subscriber(f"{svc.ns}/{key}", on_sample))

    def outputs(self, svc: Service, key: str) -> list:
        with self._lock:
            return list(svc.out[key])

    def put_raw(self, svc: Service, key: str, payload: bytes) -> None:
        k = f"{svc.ns}/{key}"
        if k not in self._pubs:
            self._pubs[k] = self.session.declare_publisher(k)
        self._pubs[k].put(payload)

    def close(self) -> None:
        for svc in self.services.values():
            if svc.alive():
                svc.proc.kill()
                svc.proc.wait(5)
        if self.sim is not None:
            self.sim_stop.set()
            time.sleep(0.1)
            self.sim.close()
        for s in self._subs:
            s.undeclare()
        self.session.close()
        self.router.close()


@pytest.fixture(scope="module")
def stack(tmp_path_factory):
    st = Stack(tmp_path_factory.mktemp("contract"))
    try:
        st.start()
        deadline = time.monotonic() + STARTUP
        for svc in st.services.values():
            while time.monotonic() < deadline and "started (router" not in svc.log():
                assert svc.alive(), f"{svc.name} exited at start:\n{svc.log()[-3000:]}"
                time.sleep(0.1)
            assert "started (router" in svc.log(), f"{svc.name} did not start:\n{svc.log()[-3000:]}"
        yield st
    finally:
        st.close()


def wait_for(cond, timeout, step=0.1, each=None):
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        if each:
            each()
        if cond():
            return True
        time.sleep(step)
    return bool(cond())


# ---- valid inputs and how the consumer's output shows it used them -----------------------------------------
def _path_msg(pub, stamp):
    pts = [dict(x=0.0625 * i, y=0.0, theta=0.0, v=0.25, t=0.25 * i) for i in range(20)]
    return pub.publish(stamp=stamp, status="straight", goal_x=3.0, goal_y=0.0, points=pts)


class Case:
    """One (key, consumer): feed(k) publishes valid input round k (called repeatedly), used(k) says the
    consumer's output reflects round k."""

    def __init__(self, key, service):
        self.key, self.service = key, service
        self.t0 = 0.0
        self.mark = {}

    def start_round(self, st, k):
        self.t0 = st.now()
        self.mark = {}

    def feed(self, st, svc, k):
        raise NotImplementedError

    def used(self, st, svc, k) -> bool:
        raise NotImplementedError


class CameraPerception(Case):
    def feed(self, st, svc, k):
        img = np.full((240, 320, 3), 90 + 60 * k, np.uint8)
        msg = svc.pub("camera").publish(width=320, height=240, data=img.tobytes())
        self.mark.setdefault("stamps", set()).add(msg.header.stamp)

    def used(self, st, svc, k):
        return any(b.image_stamp in self.mark.get("stamps", ()) for b in st.outputs(svc, "bboxes"))


class BBoxesGateway(Case):
    def feed(self, st, svc, k):
        stamp = st.now()
        svc.pub("bboxes").publish(image_width=320, image_height=240, image_stamp=stamp,
                                  boxes=[dict(cx=160.0, cy=120.0 + 10 * k, w=20.0, h=40.0)])
        self.mark.setdefault("stamps", set()).add(stamp)

    def used(self, st, svc, k):
        return any(p.header.stamp in self.mark.get("stamps", ()) for p in st.outputs(svc, "p_obj"))


class ControlCmdsGateway(Case):
    CMDS = ((0.05, 0.1), (0.0, -0.1))

    def feed(self, st, svc, k):
        v, w = self.CMDS[k]
        # the safety supervisor passes a command only with a fresh robot state and map: a robot at rest, nothing
        # about (the commands are slower than safety.v_unseen)
        svc.pub("x_v").publish(x=0.0, y=0.0, theta=0.0, v=0.0, w=0.0)
        svc.pub("map_obj").publish(objects=[])
        svc.pub("bboxes").publish(image_width=320, image_height=240, image_stamp=0.0, boxes=[])
        svc.pub_as("control_cmds", "control").publish(v=v, w=w)

    def used(self, st, svc, k):
        return st.sim.command == pytest.approx(self.CMDS[k], abs=1e-6)


class XImuEstimation(Case):
    def feed(self, st, svc, k):
        msg = svc.pub("x_imu").publish(x=2.0 + 0.01 * k, y=-1.0, theta=0.3, v=0.0, w=0.0)
        self.mark.setdefault("stamps", set()).add(msg.header.stamp)

    def used(self, st, svc, k):
        return any(x.header.stamp in self.mark.get("stamps", ()) and x.header.valid
                   for x in st.outputs(svc, "x_v"))


class PObjEstimation(Case):
    TARGETS = ((1.0, 0.2), (2.0, -0.6))        # x_imu stays at the odom origin: world = body frame

    def feed(self, st, svc, k):
        svc.pub("x_imu").publish(x=0.0, y=0.0, theta=0.0, v=0.0, w=0.0)
        x, y = self.TARGETS[k]
        svc.pub("p_obj").publish(objects=[dict(x=x, y=y)])

    def used(self, st, svc, k):
        x, y = self.TARGETS[k]
        maps = st.outputs(svc, "map_obj")
        return bool(maps) and any(math.hypot(o.x - x, o.y - y) < 0.05 for o in maps[-1].objects)


class XVPlanning(Case):
    POSES = ((0.0, 0.0, 0.0), (0.4, 0.2, 0.1))

    def feed(self, st, svc, k):
        x, y, th = self.POSES[k]
        svc.pub("x_v").publish(x=x, y=y, theta=th, v=0.0, w=0.0)

    def used(self, st, svc, k):
        x, y, _ = self.POSES[k]
        return any(p.header.stamp > self.t0 and p.status not in ("no_state", "no_path") and p.points
                   and math.hypot(p.points[0].x - x, p.points[0].y - y) < 0.05 for p in st.outputs(svc, "path"))


class MapObjPlanning(Case):
    TARGETS = ((1.5, 0.5), (2.0, -0.5))

    def feed(self, st, svc, k):
        now = st.now()
        svc.pub("x_v").publish(x=0.0, y=0.0, theta=0.0, v=0.0, w=0.0)
        x, y = self.TARGETS[k]
        svc.pub("map_obj").publish(objects=[dict(id=1, x=x, y=y, first_seen=now - 1, last_seen=now, n_obs=3)])

    def used(self, st, svc, k):
        x, y = self.TARGETS[k]
        return any(p.header.stamp > self.t0 and any(o.id == 1 and math.hypot(o.x - x, o.y - y) < 0.01
                                                    for o in p.obstacles) for p in st.outputs(svc, "path"))


class TObjPlanning(Case):
    TARGETS = ((1.0, -0.8), (2.5, 0.8))

    def feed(self, st, svc, k):
        svc.pub("x_v").publish(x=0.0, y=0.0, theta=0.0, v=0.0, w=0.0)
        x, y = self.TARGETS[k]
        svc.pub("t_obj").publish(trajectories=[dict(id=7, label="person", points=[
            dict(x=x, y=y, t=0.0), dict(x=x, y=y, t=1.0)])])

    def used(self, st, svc, k):
        x, y = self.TARGETS[k]
        return any(p.header.stamp > self.t0 and any(o.id == 7 and math.hypot(o.x - x, o.y - y) < 0.01
                                                    for o in p.obstacles) for p in st.outputs(svc, "path"))


class ControlCase(Case):
    """x_v and path -> control: commands "ok" that follow the newest path (path_seq)."""

    def feed(self, st, svc, k):
        svc.pub("x_v").publish(x=0.0, y=0.0, theta=0.0, v=0.0, w=0.0)
        msg = _path_msg(svc.pub("path"), st.now())
        self.mark.setdefault("seqs", set()).add(msg.header.seq)

    def used(self, st, svc, k):
        return any(c.header.stamp > self.t0 and c.status == "ok" and c.path_seq in self.mark.get("seqs", ())
                   and c.v > 0 for c in st.outputs(svc, "control_cmds"))


class PredictionNoMap(Case):
    """x_v and p_obj -> prediction (mapping off): the detection, placed with x_v, becomes a trajectory."""
    POSES = ((0.0, 0.0, 0.0), (1.0, 0.5, 0.0))

    def feed(self, st, svc, k):
        x, y, th = self.POSES[k]
        svc.pub("x_v").publish(x=x, y=y, theta=th, v=0.0, w=0.0)
        svc.pub("p_obj").publish(objects=[dict(x=1.0, y=0.3)])

    def used(self, st, svc, k):
        x, y, _ = self.POSES[k]
        return any(t.header.stamp > self.t0 and any(math.hypot(tr.points[0].x - (x + 1.0),
                                                               tr.points[0].y - (y + 0.3)) < 0.05
                                                    for tr in t.trajectories) for t in st.outputs(svc, "t_obj"))


class MapObjPrediction(Case):
    TARGETS = ((1.2, 0.1), (2.2, -0.4))

    def feed(self, st, svc, k):
        now = st.now()
        x, y = self.TARGETS[k]
        svc.pub("map_obj").publish(objects=[dict(id=3, x=x, y=y, first_seen=now - 1, last_seen=now, n_obs=3)])

    def used(self, st, svc, k):
        x, y = self.TARGETS[k]
        return any(t.header.stamp > self.t0 and any(tr.id == 3 and math.hypot(tr.points[0].x - x,
                                                                              tr.points[0].y - y) < 0.05
                                                    for tr in t.trajectories) for t in st.outputs(svc, "t_obj"))


CASES = [
    CameraPerception("camera", "perception"),
    BBoxesGateway("bboxes", "loomo_gateway"),
    PObjEstimation("p_obj", "estimation"),
    PredictionNoMap("p_obj", "prediction_nomap"),
    XImuEstimation("x_imu", "estimation"),
    XVPlanning("x_v", "planning"),
    ControlCase("x_v", "control"),
    PredictionNoMap("x_v", "prediction_nomap"),
    MapObjPlanning("map_obj", "planning"),
    MapObjPrediction("map_obj", "prediction"),
    TObjPlanning("t_obj", "planning"),
    ControlCase("path", "control"),
    ControlCmdsGateway("control_cmds", "loomo_gateway"),
]


def test_cases_cover_every_consumed_key():
    """Every key with a consumer process is exercised against a real consumer (the table's subscribers that
    listen to it in some configuration)."""
    covered = {c.key for c in CASES}
    consumed = {name for name, t in TOPICS.items() if set(t.subscribers) - {t.publisher}}
    assert covered == consumed
    for c in CASES:
        assert SERVICES[c.service][0].split(".")[1] in TOPICS[c.key].subscribers


def drive(st, case, k, timeout):
    svc = st.services[case.service]
    case.start_round(st, k)
    ok = wait_for(lambda: case.used(st, svc, k), timeout, step=0.15, each=lambda: case.feed(st, svc, k))
    assert ok, f"{case.service} never used valid {case.key} (round {k}):\n{svc.log()[-2500:]}"


@pytest.mark.parametrize("case", CASES, ids=[f"{c.key}->{c.service}" for c in CASES])
def test_malformed_dropped_counted_and_service_keeps_publishing(stack, case):
    svc = stack.services[case.service]
    assert svc.alive(), svc.log()[-2000:]
    drive(stack, case, 0, 20)
    bad = malformed(case.key)
    before = len(re.findall(rf"dropped malformed {case.key} payload #\d+", svc.log()))
    for payload in bad.values():
        stack.put_raw(svc, case.key, payload)
    svc.expected_drops[case.key] += len(bad)
    total = svc.expected_drops[case.key]
    logged = min(total, 5)               # the Bus logs the first five, then every 100th
    assert wait_for(lambda: len(re.findall(rf"dropped malformed {case.key} payload #\d+", svc.log())) >= logged,
                    5), f"no log of the dropped payloads (had {before}):\n{svc.log()[-2000:]}"
    time.sleep(0.3)
    assert svc.alive(), f"{svc.name} died on malformed {case.key}:\n{svc.log()[-3000:]}"
    drive(stack, case, 1, 15)            # and it still works on valid input


def _jsonable(x):
    if isinstance(x, bytes):
        return x.decode("latin-1")       # schema: string, format binary = msgpack bin (length kept)
    if isinstance(x, dict):
        return {k: _jsonable(v) for k, v in x.items()}
    if isinstance(x, list):
        return [_jsonable(v) for v in x]
    return x


def test_real_producers_output_validates_against_schemas(stack):
    """What each real producer put on the wire (raw msgpack, not re-encoded) validates against its schema."""
    jsonschema = pytest.importorskip("jsonschema")
    producers = {}
    for svc in stack.services.values():
        for key in OUTPUTS[svc.name]:
            producers.setdefault(key, []).append(svc)
    assert set(producers) == set(TOPICS)
    # make sure everyone has spoken (this test may run alone)
    for case in CASES:
        svc = stack.services[case.service]
        outs = OUTPUTS[svc.name]
        if not all(svc.raw[k] for k in outs):
            drive(stack, case, 0, 20)
    counts = {}
    for key, svcs in producers.items():
        schema = json.loads((SCHEMA_DIR / f"{key}.json").read_text())
        validator = jsonschema.Draft202012Validator(schema)
        n = 0
        for svc in svcs:
            with stack._lock:
                payloads = list(svc.raw[key])
            for p in payloads:
                doc = msgpack.unpackb(p, raw=False)
                errors = [e.message for e in validator.iter_errors(_jsonable(doc))]
                assert not errors, f"{svc.name} published {key} off-schema: {errors[:3]}"
                assert doc["header"]["frame"] == TOPICS[key].frame
                assert doc["header"]["source"] == SERVICES[svc.name][0].split(".")[1]
                n += 1
        counts[key] = n
        assert n > 0, f"no {key} captured from {[s.name for s in svcs]}"
    print("validated payloads per key:", counts)


def test_services_exit_cleanly_with_exact_drop_counts(stack):
    """SIGTERM: each service exits 0 and its final report names exactly the malformed payloads it got."""
    results = {}
    for svc in stack.services.values():
        svc.proc.terminate()
    for svc in stack.services.values():
        rc = svc.proc.wait(15)
        text = svc.log()
        m_ = re.search(r"dropped malformed payloads: (\{.*\})", text)
        reported = ast.literal_eval(m_.group(1)) if m_ else {}
        results[svc.name] = (rc, reported, dict(svc.expected_drops))
        assert rc == 0, f"{svc.name} exit {rc}:\n{text[-2000:]}"
        assert "Traceback" not in text, f"{svc.name} logged a traceback:\n{text[-3000:]}"
    bad = {n: r for n, r in results.items() if r[1] != r[2]}
    assert not bad, f"reported vs expected drop counts: {bad}"
