"""`pillars replay REC.mcap`: republish a recording on the bus, or replay one pillar against it.

* `pillars replay REC.mcap [--rate R] [--loop] [--keys ...]` republishes the recorded payloads on their
  keys with the recorded timing (R times faster), and the recorded time on <namespace>/@clock, so a service
  started with clock.mode "follow" runs on the recording's time.

* `pillars replay REC.mcap --service NAME` starts the real service process (its own router on a free port,
  the recorded configuration, clock.mode "lockstep"), feeds it its recorded inputs in order and steps its
  loops to the recorded tick times (common.clock: the service's Rate loops tick only when told, and
  acknowledge when they are waiting again, after publishing).  Each recorded output marks one tick:
  - its time is the output's header.stamp (every pillar stamps its output with the tick's clock.now()),
    except x_v, whose stamp is that of the x_imu it comes from: then the recorder's arrival time;
  - outputs that name the input they were computed from pin the tick between that input and the next one
    on the same key: x_v <- x_imu (stamp), bboxes <- camera (image_stamp), control_cmds <- path (path_seq)
    and x_v (predicted[0] is the state the MPC started from), path <- x_v (points[0] is the robot position)
    and map_obj (its obstacles are the map's objects), map_obj <- p_obj (the newest last_seen).
    So races between an input's arrival and a tick in the original run are replayed as they happened.
  Inputs are those recorded from when the service started (first tick minus one period) on.  The outputs
  of each tick are compared with the recorded ones: counts first, then every field with absolute and
  relative tolerances, ignoring wall-clock fields (header.source, header.seq, plan_time, solve_time).  A
  readable diff is printed (and written with --diff); the exit status is 1 on any difference.
  --pace recorded waits for the recorded time between events (scaled by --rate) instead of going as fast
  as the service answers (lockstep, the default); the comparison is the same.
  Planning: PRRT* has an anytime wall-time budget.  When no recorded plan was cut by it (every plan ran
  planning.max_iter iterations), the replay lifts the budget so machine load cannot change a plan;
  otherwise the recorded budget is kept and the plans it cut are named in the report.
"""
from __future__ import annotations

import logging
import math
import tempfile
import threading
import time
from dataclasses import dataclass, field
from pathlib import Path

import msgpack
import yaml
import zenoh

from common.clock import ACK_KEY, CLOCK_KEY, in_order
from common.config import config_from_dict, deep_merge, dump_config
from pillars.system.processes import PROCESSES, process
from pillars.system.record import Recorded, Recording, read_recording
from common.topics import TOPICS

log = logging.getLogger("pillars.replay")

# The Rate loop that publishes each output (the `name` each service gives its Rate).
OUTPUT_LOOPS = {"bboxes": "perception", "x_v": "estimation", "map_obj": "mapping", "t_obj": "prediction",
                "path": "planning", "control_cmds": "control"}
# Fields that depend on the wall clock or on the process, not on the algorithm.
IGNORED_FIELDS = ("header.source", "header.seq", "plan_time", "solve_time")
PIN_EPS = 1e-7                 # s: "just before the next input"
STARTUP_TIMEOUT = 120.0        # wall s for the service to start and reach its first tick (CasADi builds)
TICK_TIMEOUT = 60.0            # wall s for one tick's acknowledgement
MAX_LINES_PER_MESSAGE = 8
MAX_MESSAGES_PER_TOPIC = 15


def _close(a: float, b: float, tol: float = 1e-9) -> bool:
    return abs(float(a) - float(b)) <= tol


def _pos_matches(point: dict, x_v: dict) -> bool:
    return _close(point["x"], x_v["x"]) and _close(point["y"], x_v["y"])


def _map_used(path: dict, map_obj: dict) -> bool | None:
    """Did the plan use this map?  Every mapped object is among the plan's obstacles (by id), and the ones
    that are single static points there (not replaced by a prediction of the same id) sit where the map has
    them.  None when the plan carries no obstacles to tell by."""
    obstacles = path.get("obstacles") or []
    if not obstacles and not map_obj.get("objects"):
        return None
    points: dict[int, list[dict]] = {}
    for ob in obstacles:
        points.setdefault(ob["id"], []).append(ob)
    for mo in map_obj.get("objects", []):
        pts = points.get(mo["id"])
        if pts is None:
            return False
        if len(pts) == 1 and not (_close(pts[0]["x"], mo["x"]) and _close(pts[0]["y"], mo["y"])):
            return False
    return True


NONE_YET = "none_yet"          # a rule's verdict: the output used no input of that key yet
# output name -> [(input name, rule(output, input) -> True/False, NONE_YET, or None when it does not apply)]
REFERENCES = {
    "x_v": [("x_imu", lambda o, i: i["header"]["stamp"] == o["header"]["stamp"])],
    "bboxes": [("camera", lambda o, i: i["header"]["stamp"] == o["image_stamp"])],
    "control_cmds": [
        # path_seq -1: the tick came before any path arrived
        ("path", lambda o, i: NONE_YET if o.get("path_seq", -1) < 0 else i["header"]["seq"] == o["path_seq"]),
        ("x_v", lambda o, i: _pos_matches(o["predicted"][0], i) if o.get("predicted") else None),
    ],
    "path": [("x_v", lambda o, i: _pos_matches(o["points"][0], i)
              if o.get("status") in ("straight", "rrt", "hold") and o.get("points") else None),
             ("map_obj", _map_used)],
    # the newest detection on the map is the newest p_obj the mapping had taken in
    "map_obj": [("p_obj", lambda o, i: i["header"]["stamp"] == max(ob["last_seen"] for ob in o["objects"])
                 if o.get("objects") else None)],
}
PIN_MAX_SHIFT = 0.1            # s: a named input further than this from the tick is not a race: no pin
# Recorded outputs that are not a loop tick.
NOT_A_TICK = {"control_cmds": lambda o: o.get("solver_status") == "shutdown"}


# ---- comparison --------------------------------------------------------------------------------------------
def _ignored(path: str) -> bool:
    return any(path == f or path.endswith("." + f) for f in IGNORED_FIELDS)


def compare(rec, rep, atol: float, rtol: float, path: str = "") -> list[str]:
    """Differences between two decoded messages, one readable line each ('' path = the message)."""
    if _ignored(path):
        return []
    where = path or "(message)"
    if isinstance(rec, dict) and isinstance(rep, dict):
        out = []
        for k in list(rec) + [k for k in rep if k not in rec]:
            p = f"{path}.{k}" if path else str(k)
            if _ignored(p):
                continue
            if k not in rep:
                out.append(f"{p}: missing in the replay")
            elif k not in rec:
                out.append(f"{p}: only in the replay")
            else:
                out += compare(rec[k], rep[k], atol, rtol, p)
        return out
    if isinstance(rec, list) and isinstance(rep, list):
        out = []
        if len(rec) != len(rep):
            out.append(f"{where}: {len(rec)} items recorded, {len(rep)} replayed")
        for i, (a, b) in enumerate(zip(rec, rep)):
            out += compare(a, b, atol, rtol, f"{path}[{i}]")
        return out
    num = (int, float)
    if isinstance(rec, num) and isinstance(rep, num) and not isinstance(rec, bool) and not isinstance(rep, bool):
        if isinstance(rec, int) and isinstance(rep, int):
            return [] if rec == rep else [f"{where}: recorded {rec}, replayed {rep}"]
        if math.isclose(float(rec), float(rep), rel_tol=rtol, abs_tol=atol):
            return []
        return [f"{where}: recorded {rec:.6g}, replayed {rep:.6g} (Δ {float(rep) - float(rec):+.3g})"]
    if isinstance(rec, bytes) and isinstance(rep, bytes):
        if rec == rep:
            return []
        first = next((i for i, (a, b) in enumerate(zip(rec, rep)) if a != b), min(len(rec), len(rep)))
        return [f"{where}: {len(rec)} bytes recorded, {len(rep)} replayed, first difference at byte {first}"]
    if rec == rep and type(rec) is type(rep):
        return []
    return [f"{where}: recorded {rec!r}, replayed {rep!r}"]


# ---- lockstep schedule -------------------------------------------------------------------------------------
@dataclass
class Tick:
    t: float                     # pipeline time the loop ticks at (its clock.now())
    loop: str
    output: Recorded             # the recorded output of this tick
    order: float = -1.0          # where it goes among the inputs (by their arrival times); default t
    pinned: list[str] = field(default_factory=list)     # inputs the tick was pinned to
    unresolved: list[str] = field(default_factory=list)  # references that could not be honoured


def _dt_of(cfg, topic_name: str) -> float:
    obj = cfg
    for part in TOPICS[topic_name].rate_param.split("."):
        obj = getattr(obj, part)
    return float(obj)


def _grid(log_times: list[float], dt: float) -> list[float]:
    """Tick times of a Rate loop from the arrival times of its outputs: the loop ticks on a grid
    phase + k*dt, and each output arrives a little (latency >= 0) after its tick."""
    if not log_times:
        return []
    t0 = log_times[0]
    r = [((t - t0) % dt) for t in log_times]
    ang = math.atan2(sum(math.sin(2 * math.pi * x / dt) for x in r), sum(math.cos(2 * math.pi * x / dt) for x in r))
    centre = (ang / (2 * math.pi) * dt) % dt
    centred = sorted(((x - centre + dt / 2) % dt) - dt / 2 for x in r)
    phase = t0 + centre + centred[len(centred) // 20]      # 5th percentile: robust to a few early outliers
    return [phase + math.floor((t - phase) / dt + 1e-9) * dt for t in log_times]


def _pin(tick: Tick, inputs: list[Recorded], rule, name: str) -> None:
    """Place the tick (tick.order) between the input the output names and the next one on that key."""
    o = tick.output.msg
    window = [k for k, r in enumerate(inputs) if -30.0 <= r.log_time - tick.order <= 2.0]
    best, best_cost = None, math.inf
    applies = False
    for k in window:
        verdict = rule(o, inputs[k].msg)
        if verdict is None:
            return
        if verdict == NONE_YET:
            # the tick ran before the first input of that key: keep it there if it raced just past it
            first = inputs[0].log_time
            if first <= tick.order <= first + PIN_MAX_SHIFT:
                tick.order = first - PIN_EPS
                tick.pinned.append(name)
            return
        applies = True
        if not verdict:
            continue
        lo = inputs[k].log_time
        hi = inputs[k + 1].log_time if k + 1 < len(inputs) else math.inf
        cost = 0.0 if lo <= tick.order < hi else min(abs(tick.order - lo), abs(tick.order - hi))
        if cost < best_cost:
            best, best_cost = (lo, hi), cost
    if not applies:
        return
    if best is None:
        tick.unresolved.append(name)
        return
    if best_cost > PIN_MAX_SHIFT:
        return
    lo, hi = best
    if tick.order < lo:
        tick.order = lo
    elif tick.order >= hi:
        tick.order = max(lo, hi - PIN_EPS)
    tick.pinned.append(name)


def schedule(rec: Recording, spec, cfg) -> tuple[list[Tick], list[Recorded], float]:
    """Ticks (one per recorded output) and the inputs to feed, in time order; and the window start."""
    outputs = [n for n in spec.publishes if n in OUTPUT_LOOPS]
    input_names = [n for n in spec.subscribes if n not in spec.publishes]
    by_name = {n: rec.of(n) for n in input_names}
    ticks: list[Tick] = []
    starts = []
    for name in outputs:
        recorded = [r for r in rec.of(name) if not NOT_A_TICK.get(name, lambda _o: False)(r.msg)]
        # x_v carries the stamp of its x_imu: its tick time is estimated from the loop's grid
        grid = _grid([r.log_time for r in recorded], _dt_of(cfg, name)) if name == "x_v" else None
        for j, r in enumerate(recorded):
            o = r.msg
            # (never before the x_imu it comes from)
            t = max(grid[j], float(o["header"]["stamp"])) if grid else float(o["header"]["stamp"])
            tick = Tick(t, OUTPUT_LOOPS[name], r, t)
            for in_name, rule in REFERENCES.get(name, []):
                if by_name.get(in_name):
                    _pin(tick, by_name[in_name], rule, in_name)
            ticks.append(tick)
        first = [tk.t for tk in ticks if tk.output.name == name]
        if first:
            starts.append(min(first) - _dt_of(cfg, name))
    if not ticks:
        raise ValueError(f"the recording has no output of {spec.name} ({', '.join(outputs)})")
    start = min(starts)
    ticks.sort(key=lambda tk: tk.order)
    inputs = [r for r in rec.messages if r.name in input_names and start <= r.log_time <= ticks[-1].order]
    inputs.sort(key=lambda r: r.log_time)        # stable: file order among equal times
    return ticks, inputs, start


# ---- the clock driver --------------------------------------------------------------------------------------
class ClockDriver:
    """The replay's side of common.clock's driven modes: publishes the time, answers time queries, and
    (lockstep) waits for the service's acknowledgements."""

    def __init__(self, session, namespace: str, t0: float):
        self.session, self.t, self.seq = session, float(t0), 0
        key = f"{namespace}/{CLOCK_KEY}"
        self._pub = session.declare_publisher(key, congestion_control=zenoh.CongestionControl.BLOCK)
        self._qbl = session.declare_queryable(key, self._on_query)
        self._cond = threading.Condition()
        self.acks: dict[str, dict] = {}
        self._ack_sub = session.declare_subscriber(f"{namespace}/{ACK_KEY}/*", in_order(self._on_ack))

    def _on_query(self, query) -> None:
        query.reply(query.key_expr, msgpack.packb({"t": self.t}))

    def _on_ack(self, sample) -> None:
        source = str(sample.key_expr).rsplit("/", 1)[-1]
        body = msgpack.unpackb(sample.payload.to_bytes())
        with self._cond:
            self.acks[source] = body
            self._cond.notify_all()

    def publish_time(self, t: float) -> None:
        self.t = float(t)
        self._pub.put(msgpack.packb({"t": self.t, "seq": -1, "tick": []}))

    def wait_ready(self, source: str, loops: set[str], timeout: float, alive=lambda: True) -> bool:
        deadline = time.monotonic() + timeout
        with self._cond:
            while time.monotonic() < deadline and alive():
                a = self.acks.get(source)
                if a is not None and loops <= set(a.get("waiting", ())):
                    return True
                self._cond.wait(0.1)
        return False

    def step(self, t: float, tick: list[str], source: str, timeout: float = TICK_TIMEOUT,
             alive=lambda: True) -> bool:
        """Set the time to t, tick the named loops, wait until the service acknowledges."""
        self.seq += 1
        self.t = max(self.t, float(t))
        seq = self.seq
        self._pub.put(msgpack.packb({"t": self.t, "seq": seq, "tick": list(tick)}))
        deadline = time.monotonic() + timeout
        with self._cond:
            while time.monotonic() < deadline:
                a = self.acks.get(source)
                if a is not None and a.get("seq") == seq:
                    return True
                if not alive():
                    return False
                self._cond.wait(0.05)
        return False

    def close(self) -> None:
        for x in (self._ack_sub, self._qbl, self._pub):
            try:
                x.undeclare()
            except Exception:
                pass


# ---- replay of one service ---------------------------------------------------------------------------------
@dataclass
class TopicResult:
    name: str
    recorded: int = 0
    replayed: int = 0
    compared: int = 0
    different: int = 0
    lines: list[str] = field(default_factory=list)


@dataclass
class ReplayResult:
    service: str
    recording: Path
    inputs_fed: int
    ticks: int
    topics: dict[str, TopicResult]
    notes: list[str]
    error: str = ""

    @property
    def differences(self) -> int:
        return sum(t.different + abs(t.recorded - t.replayed) for t in self.topics.values())

    @property
    def ok(self) -> bool:
        return not self.error and self.differences == 0

    def report(self) -> str:
        lines = [f"pillars replay {self.recording} --service {self.service}",
                 f"inputs fed {self.inputs_fed}, ticks {self.ticks}"]
        lines += [f"note: {n}" for n in self.notes]
        for t in self.topics.values():
            lines.append(f"{t.name}: recorded {t.recorded}, replayed {t.replayed}, compared {t.compared}, "
                         f"different {t.different}")
            lines += ["  " + x for x in t.lines]
        if self.error:
            lines.append(f"ERROR: {self.error}")
        lines.append("RESULT: identical" if self.ok else
                     f"RESULT: {self.differences} difference(s)" + (" (replay failed)" if self.error else ""))
        return "\n".join(lines)


def _parse_sets(sets: list[str]) -> dict:
    out: dict = {}
    for s in sets or ():
        if "=" not in s:
            raise ValueError(f"--set expects KEY=VALUE (dotted key), got {s!r}")
        key, value = s.split("=", 1)
        d = out
        parts = key.strip().split(".")
        for p in parts[:-1]:
            d = d.setdefault(p, {})
        d[parts[-1]] = yaml.safe_load(value)
    return out


def replay_service(rec_path: str | Path, service: str, atol: float = 1e-6, rtol: float = 1e-6,
                   pace: str = "lockstep", speed: float = 1.0, sets: list[str] | None = None,
                   keep_budget: bool = False, work_dir: Path | None = None, echo: bool = False) -> ReplayResult:
    from common.bus import open_client, open_router
    from pillars.system.launcher import Launcher, free_port

    rec = read_recording(rec_path)
    spec = process(service)
    if spec.role != "pillar":
        raise ValueError(f"{service} is not a pillar; replay one of "
                         + ", ".join(p.name for p in PROCESSES if p.role == "pillar"))
    if not rec.config_yaml:
        raise ValueError(f"{rec_path} holds no pipeline configuration (metadata {'pillars.config'!r})")
    notes = [] if rec.complete else ["the recording is incomplete (recorder killed); read to its last chunk"]
    recorded_cfg = yaml.safe_load(rec.config_yaml)
    cfg0 = config_from_dict(recorded_cfg, f"{rec_path}:pillars.config")
    ticks, inputs, start = schedule(rec, spec, cfg0)
    overrides = _parse_sets(sets or [])
    if overrides:
        notes.append(f"configuration changed for the replay: {overrides}")

    if service == "planning" and not keep_budget:
        cut = [r for r in rec.of("path") if 0 < r.msg.get("iterations", 0) < cfg0.planning.max_iter]
        if cut:
            notes.append(f"{len(cut)} recorded plan(s) stopped by planning.time_budget before max_iter "
                         f"(first at t={cut[0].msg['header']['stamp']:.3f}); the budget is kept, those plans "
                         "may differ with machine load")
        else:
            overrides = deep_merge({"planning": {"time_budget": 1e6}}, overrides)
            notes.append("no recorded plan was cut by planning.time_budget: replayed without the budget")
    unresolved = [tk for tk in ticks if tk.unresolved]
    if unresolved:
        notes.append(f"{len(unresolved)} tick(s) whose named input is not in the recording "
                     f"(first: {unresolved[0].output.name} at t={unresolved[0].t:.3f}, {unresolved[0].unresolved})")

    work = Path(work_dir or tempfile.mkdtemp(prefix=f"replay-{service}-"))
    work.mkdir(parents=True, exist_ok=True)
    endpoint = f"tcp/127.0.0.1:{free_port()}"
    cfg = config_from_dict(deep_merge(deep_merge(recorded_cfg, overrides), {
        "transport": {"router_listen": endpoint, "connect": endpoint},
        "clock": {"mode": "lockstep"}}), "replay configuration")
    cfg_file = work / "config.yaml"
    cfg_file.write_text(dump_config(cfg))
    ns = cfg.namespace

    router = open_router(endpoint)
    session = open_client(endpoint)
    driver = ClockDriver(session, ns, start)
    outputs = [n for n in spec.publishes if n in OUTPUT_LOOPS]
    got: list[tuple[str, bytes]] = []
    lock = threading.Lock()

    def keeper(name):
        def keep(sample):
            with lock:
                got.append((name, sample.payload.to_bytes()))
        return keep

    # in_order: a tick's outputs are seen before its acknowledgement (the service sends them first)
    subs = [session.declare_subscriber(TOPICS[n].key(ns), in_order(keeper(n))) for n in outputs]
    pubs = {n: session.declare_publisher(TOPICS[n].key(ns), congestion_control=zenoh.CongestionControl.BLOCK)
            for n in {r.name for r in inputs}}
    launcher = Launcher(work / "logs", echo=echo)
    per_tick: list[list[tuple[str, bytes]]] = []
    error = ""
    try:
        child = launcher.start(spec, ["--config", str(cfg_file)])
        loops = {tk.loop for tk in ticks}
        if not driver.wait_ready(service, loops, STARTUP_TIMEOUT, child.alive):
            raise RuntimeError(f"{service} did not reach its loops {sorted(loops)} (acks: "
                               f"{driver.acks.get(service)}):\n" + "\n".join(child.lines[-20:]))
        events = [(r.log_time, 0, k) for k, r in enumerate(inputs)] + [(tk.order, 1, k) for k, tk in enumerate(ticks)]
        events.sort()
        wall0, t_first = time.monotonic(), events[0][0]
        scale = max(1e-9, rec.clock_rate * speed)
        for t, kind, k in events:
            if pace == "recorded":
                wait = wall0 + (t - t_first) / scale - time.monotonic()
                if wait > 0:
                    time.sleep(wait)
            if kind == 0:
                pubs[inputs[k].name].put(inputs[k].data)
                continue
            with lock:
                mark = len(got)
            if not driver.step(ticks[k].t, [ticks[k].loop], service, alive=child.alive):
                raise RuntimeError(f"{service} did not acknowledge tick {k} ({ticks[k].loop} at t={t:.3f}):\n"
                                   + "\n".join(child.lines[-20:]))
            with lock:
                per_tick.append(got[mark:])
    except RuntimeError as e:
        error = str(e)
    finally:
        launcher.stop_all()
        for s in subs:
            s.undeclare()
        driver.close()
        session.close()
        router.close()

    results = {n: TopicResult(n) for n in outputs}
    for tk, outs in zip(ticks, per_tick):
        name = tk.output.name
        tr = results[name]
        mine = [msgpack.unpackb(d, raw=False) for n, d in outs if n == name]
        tr.recorded += 1
        tr.replayed += len(mine)
        stamp = float(tk.output.msg["header"]["stamp"])
        if not mine:
            if len(tr.lines) < MAX_MESSAGES_PER_TOPIC * MAX_LINES_PER_MESSAGE:
                tr.lines.append(f"{name} #{tr.recorded - 1} (t={stamp:.3f}): no output in the replay")
            continue
        tr.compared += 1
        diffs = compare(tk.output.msg, mine[0], atol, rtol)
        if len(mine) > 1:
            diffs.append(f"{len(mine)} messages replayed for this tick")
        if diffs:
            tr.different += 1
            if tr.different <= MAX_MESSAGES_PER_TOPIC:
                tr.lines.append(f"{name} #{tr.recorded - 1} (t={stamp:.3f}, {len(diffs)} field(s)):")
                tr.lines += ["  " + d for d in diffs[:MAX_LINES_PER_MESSAGE]]
                if len(diffs) > MAX_LINES_PER_MESSAGE:
                    tr.lines.append(f"  ... {len(diffs) - MAX_LINES_PER_MESSAGE} more")
    for tr in results.values():
        if tr.different > MAX_MESSAGES_PER_TOPIC:
            tr.lines.append(f"... {tr.different - MAX_MESSAGES_PER_TOPIC} more different {tr.name} messages")
    if not error and len(per_tick) != len(ticks):
        error = f"only {len(per_tick)} of {len(ticks)} ticks ran"
    return ReplayResult(service, Path(rec_path), len(inputs), len(per_tick), results, notes, error)


# ---- republish on the bus ----------------------------------------------------------------------------------
def republish(rec_path: str | Path, endpoint: str, rate: float = 1.0, loop: bool = False,
              names: list[str] | None = None, stop: threading.Event | None = None,
              clock_period: float = 0.02) -> int:
    """Publish the recording's payloads with the recorded timing (`rate` times faster) and the recorded
    time on @clock; returns the number of messages published."""
    from common.bus import open_client

    rec = read_recording(rec_path)
    msgs = [r for r in rec.messages if not names or r.name in names]
    if not msgs:
        raise ValueError(f"{rec_path}: nothing to publish")
    msgs.sort(key=lambda r: r.log_time)
    stop = stop or threading.Event()
    session = open_client(endpoint)
    token = session.liveliness().declare_token(f"{rec.namespace}/@alive/pillars_replay")
    driver = ClockDriver(session, rec.namespace, msgs[0].log_time)
    pubs = {n: session.declare_publisher(f"{rec.namespace}/{n}") for n in {r.name for r in msgs}}
    scale = rec.clock_rate * rate
    n = 0
    try:
        while not stop.is_set():
            wall0, t0 = time.monotonic(), msgs[0].log_time
            for r in msgs:
                due = wall0 + (r.log_time - t0) / scale
                while not stop.is_set():
                    now = time.monotonic()
                    driver.publish_time(t0 + (min(now, due) - wall0) * scale)
                    if now >= due:
                        break
                    time.sleep(min(clock_period, due - now))
                if stop.is_set():
                    break
                pubs[r.name].put(r.data)
                n += 1
            if not loop:
                break
    finally:
        driver.close()
        token.undeclare()
        session.close()
    return n


# ---- CLI ---------------------------------------------------------------------------------------------------
def _cmd_replay(a) -> int:
    from common.runtime import setup_logging
    setup_logging("WARNING")
    if a.service:
        try:
            res = replay_service(a.recording, a.service, atol=a.atol, rtol=a.rtol, pace=a.pace, speed=a.rate,
                                 sets=a.set, keep_budget=a.keep_budget, echo=a.verbose)
        except (ValueError, KeyError, OSError) as e:
            print(f"pillars replay: {e}")
            return 2
        text = res.report()
        print(text)
        if a.diff:
            Path(a.diff).write_text(text + "\n")
        return 0 if res.ok else 1
    import signal

    from common.config import load_config
    from common.env import env
    cfg = load_config(a.config or env("PILLARS_CONFIG"))
    endpoint = a.connect or env("PILLARS_ROUTER") or cfg.transport.connect
    stop = threading.Event()
    for sig in (signal.SIGINT, signal.SIGTERM):
        signal.signal(sig, lambda *_: stop.set())
    try:
        n = republish(a.recording, endpoint, rate=a.rate, loop=a.loop, names=a.keys or None, stop=stop)
    except (ValueError, OSError, ConnectionError) as e:
        print(f"pillars replay: {e}")
        return 2
    print(f"pillars replay: {n} messages published on {endpoint}")
    return 0


def register(sub) -> None:
    p = sub.add_parser("replay", help="republish a recording, or replay one pillar against it (--service)")
    p.add_argument("recording", help="MCAP file made by pillars record / pillars run --record")
    p.add_argument("--service", choices=[s.name for s in PROCESSES if s.role == "pillar"],
                   help="start this pillar, feed it its recorded inputs, compare its outputs")
    p.add_argument("--rate", type=float, default=1.0, help="speed-up of the recorded timing")
    p.add_argument("--loop", action="store_true", help="republish: start again at the end")
    p.add_argument("--keys", nargs="+", help="republish: only these Table 1 names")
    p.add_argument("--config", help="republish: configuration (transport.connect)")
    p.add_argument("--connect", help="republish: Zenoh router endpoint")
    p.add_argument("--pace", choices=["lockstep", "recorded"], default="lockstep",
                   help="--service: as fast as the service answers, or with the recorded timing")
    p.add_argument("--atol", type=float, default=1e-6, help="absolute tolerance of numeric fields")
    p.add_argument("--rtol", type=float, default=1e-6, help="relative tolerance of numeric fields")
    p.add_argument("--set", action="append", metavar="KEY=VALUE",
                   help="change a configuration value for the replay, e.g. planning.psi_max=0.6")
    p.add_argument("--keep-budget", action="store_true", help="planning: keep the recorded time budget")
    p.add_argument("--diff", metavar="FILE", help="also write the report to FILE")
    p.add_argument("-v", "--verbose", action="store_true", help="echo the service's log")
    p.set_defaults(fn=_cmd_replay)
