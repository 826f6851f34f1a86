"""`pillars replay REC.mcap --service NAME`: replay one pillar against its recorded inputs, in lockstep.

The real service process is started (its own router on a free port, the recorded configuration with the
entry's and --set's overrides, clock.mode "lockstep"), fed its recorded inputs in order, and its loops are
stepped to the recorded tick times (schedule.py says which tick goes where; driver.py steps them; common.clock:
the service's Rate loops tick only when told, and acknowledge when they are waiting again, after publishing).
The outputs of each tick are compared with the recorded ones (compare.py): counts first, then every field
with absolute and relative tolerances, ignoring the pillar's wall-clock fields (entries.py).  A readable diff
is the report (the CLI prints it, writes it with --diff, and exits 1 on any difference).
--pace recorded waits for the recorded time between events (scaled by --rate) instead of going as fast as
the service answers (lockstep, the default); the comparison is the same.
"""
from __future__ import annotations

import logging
import tempfile
import threading
import time
from dataclasses import dataclass, field
from pathlib import Path

import msgpack
import yaml
import zenoh

from common.clock import in_order
from common.config import config_from_dict, deep_merge, dump_config
from common.topics import TOPICS
from pillars.system.processes import PROCESSES, process
from pillars.system.record import read_recording
from pillars.tools.replay.compare import compare
from pillars.tools.replay.driver import ClockDriver
from pillars.tools.replay.entries import entry
from pillars.tools.replay.schedule import schedule

log = logging.getLogger("pillars.replay")

STARTUP_TIMEOUT = 120.0        # wall s for the service to start and reach its first tick (CasADi builds)
MAX_LINES_PER_MESSAGE = 8
MAX_MESSAGES_PER_TOPIC = 15


@dataclass
class TopicResult:
    name: str
    recorded: int = 0
    replayed: int = 0
    compared: int = 0
    different: int = 0
    carried: int = 0          # of those, messages that are the rest of the one before (path `kept`) which differed too
    lines: list[str] = field(default_factory=list)
    _last_differed: bool = field(default=False, repr=False)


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


def parse_sets(sets: list[str]) -> dict:
    """--set KEY=VALUE (dotted key, YAML value) -> a nested configuration override."""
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


def _in_current_schema(name: str, msg: dict) -> dict:
    """A message as the current schema decodes it: a field added since a recording was made takes its default
    (docs/wire-format.md: old messages decode with it), so a replay compares values, not schema versions; a
    message the schema refuses is compared as it is."""
    try:
        return TOPICS[name].model.model_validate(msg).model_dump(mode="python")
    except Exception:
        return msg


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
    ent = entry(service)
    if not rec.config_yaml:
        raise ValueError(f"{rec_path} holds no pipeline configuration (metadata {'pillars.config'!r})")
    notes = [] if rec.complete else ["the recording is incomplete (recorder killed); read to its last chunk"]
    recorded_cfg = yaml.safe_load(rec.config_yaml)
    cfg0 = config_from_dict(recorded_cfg, f"{rec_path}:pillars.config")
    ticks, inputs, start = schedule(rec, ent, cfg0)
    overrides = parse_sets(sets or [])
    if overrides:
        notes.append(f"configuration changed for the replay: {overrides}")
    prepared, prepare_notes = ent.prepare(rec, cfg0, keep_budget)
    overrides = deep_merge(prepared, overrides)          # --set wins over the entry's overrides
    notes += prepare_notes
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

    router = open_router(endpoint)              # private and open: no credentials on either side
    session = open_client(endpoint, None)
    driver = ClockDriver(session, ns, start)
    outputs = ent.outputs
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
        child = launcher.start(spec, ["--config", str(cfg_file)], env={"PILLARS_CREDENTIALS": None})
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
        diffs = compare(_in_current_schema(name, tk.output.msg), _in_current_schema(name, mine[0]), atol, rtol,
                        ignored=ent.compare_ignores)
        if len(mine) > 1:
            diffs.append(f"{len(mine)} messages replayed for this tick")
        if diffs:
            tr.different += 1
            # a kept plan is the rest of the one before: one race that changed that one shows again here
            tr.carried += bool(tk.output.msg.get("kept")) and tr._last_differed
            if tr.different <= MAX_MESSAGES_PER_TOPIC:
                tr.lines.append(f"{name} #{tr.recorded - 1} (t={stamp:.3f}, {len(diffs)} field(s)):")
                tr.lines += ["  " + d for d in diffs[:MAX_LINES_PER_MESSAGE]]
                if len(diffs) > MAX_LINES_PER_MESSAGE:
                    tr.lines.append(f"  ... {len(diffs) - MAX_LINES_PER_MESSAGE} more")
        tr._last_differed = bool(diffs)
    for tr in results.values():
        if tr.different > MAX_MESSAGES_PER_TOPIC:
            tr.lines.append(f"... {tr.different - MAX_MESSAGES_PER_TOPIC} more different {tr.name} messages")
    if not error and len(per_tick) != len(ticks):
        error = f"only {len(per_tick)} of {len(ticks)} ticks ran"
    return ReplayResult(service, Path(rec_path), len(inputs), len(per_tick), results, notes, error)
