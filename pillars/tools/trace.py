"""`pillars trace [REC.mcap]`: per-frame latency along the pipeline, from the provenance in every envelope.

Each message's `header.inputs` (common.messages.Header) names the stamp of every input it was computed from.
Following those links back from each `control_cmds` (and each `safety` decision, the command the gateway sent)
gives the camera frame and the x_imu sample it answers.  What a command was computed from covers every
older root as well (the map holds every detection it took before; the newest x_v supersedes the older ones),
so a root (one camera frame, one x_imu sample) is answered by the *first* command whose chain reaches it or a
newer one of its key: end to end is that command's arrival minus the root's (every root counts, whether its
own detections or a later frame's reached the planner), except the roots older than the first whose own chain
came through that no stage took in: those the pipeline was not up for yet (perception loads its network for
seconds after the gateway sends its first frame), reported apart as start-up.  The stages are those of the chains that reach their
own root: each stage's latency is the child's arrival minus its parent's.  Arrival: the recorder's log_time (pipeline clock) in a recording, the tool's own receipt time live.
A root that was not recorded (camera is not, by default) is placed at its header.stamp: the gateway stamps
camera and x_imu when it publishes them.

CHAINS lists the chains (head first); a chain is only reported where a run has it (Mapping off has no map_obj,
Prediction off no t_obj).  Live, `pillars trace` subscribes to every key and prints the table every --window s.
"""
from __future__ import annotations

import json
import math
import threading
import time
from collections import defaultdict
from dataclasses import dataclass, field
from pathlib import Path

import msgpack
import numpy as np

from common.topics import TOPICS

# head (the command) first, root last
CHAINS: dict[str, tuple[str, ...]] = {
    "camera -> control_cmds": ("control_cmds", "path", "map_obj", "p_obj", "bboxes", "camera"),
    "camera -> control_cmds (via t_obj)": ("control_cmds", "path", "t_obj", "map_obj", "p_obj", "bboxes", "camera"),
    "camera -> control_cmds (Mapping off)": ("control_cmds", "path", "p_obj", "bboxes", "camera"),
    "camera -> command sent": ("safety", "control_cmds", "path", "map_obj", "p_obj", "bboxes", "camera"),
    "x_imu -> control_cmds": ("control_cmds", "x_v", "x_imu"),
    "x_imu -> command sent": ("safety", "control_cmds", "x_v", "x_imu"),
}
ROOTS = ("camera", "x_imu")       # stamped by the gateway when it publishes them (arrival ~ stamp)
WINDOW = 30.0                     # [s] live: messages older than this are forgotten


def _pct(v) -> dict:
    if not len(v):
        return {"p50": math.nan, "p99": math.nan, "max": math.nan}
    return {"p50": float(np.percentile(v, 50)), "p99": float(np.percentile(v, 99)), "max": float(np.max(v))}


@dataclass
class ChainStats:
    """The traced roots of one chain: per root, the stage latencies (root side first) and end to end."""
    chain: tuple[str, ...]
    stages: list[list[float]] = field(default_factory=list)
    end_to_end: list[float] = field(default_factory=list)
    roots: set = field(default_factory=set)
    # start-up: roots older than the first whose own chain came through that no stage took in (frames the
    # gateway sent before perception had loaded its network, 3 s): answered, but not reacted to; counted apart
    first_own: float | None = None
    startup: list[float] = field(default_factory=list)

    def summary(self) -> dict:
        names = [f"{a} -> {b}" for a, b in zip(self.chain[::-1], self.chain[-2::-1])]
        st = np.array(self.stages) if self.stages else np.zeros((0, len(names)))
        e2e = np.array(self.end_to_end)
        return {"chain": " -> ".join(self.chain[::-1]), "n": len(e2e),
                "stages": [{"stage": n, **_pct(st[:, i])} for i, n in enumerate(names)], "end_to_end": _pct(e2e),
                "startup": {"n": len(self.startup), "max": max(self.startup) if self.startup else math.nan}}


class Tracer:
    """Feed messages in arrival order (`add`); `report()` per chain.  Pure: no bus, no file."""

    def __init__(self, chains: dict[str, tuple[str, ...]] | None = None, window: float = math.inf):
        self.chains = dict(CHAINS if chains is None else chains)
        self.window = window
        # key -> stamp -> (arrival, inputs), the first arrival of each stamp
        self.seen: dict[str, dict[float, tuple[float, dict]]] = defaultdict(dict)
        self.stats = {name: ChainStats(c) for name, c in self.chains.items()}
        self.roots_seen: dict[str, dict[float, float]] = defaultdict(dict)   # root key -> stamp -> its time
        self.taken: dict[str, set] = defaultdict(set)       # root key -> stamps a stage took in (named as input)
        self._heads = defaultdict(list)
        for name, c in self.chains.items():
            self._heads[c[0]].append(name)
        self._newest = -math.inf

    def add(self, key: str, arrival: float, stamp: float, inputs: dict | None = None) -> None:
        inputs = dict(inputs or {})
        self.seen[key].setdefault(float(stamp), (float(arrival), inputs))
        if key in ROOTS:
            self.roots_seen[key][float(stamp)] = float(arrival)
        for r in ROOTS:
            if r in inputs:                   # a root named by a message (camera is not recorded by default)
                self.roots_seen[r].setdefault(float(inputs[r]), float(inputs[r]))
                self.taken[r].add(float(inputs[r]))
        self._newest = max(self._newest, float(arrival))
        for name in self._heads.get(key, ()):
            self._follow(self.stats[name], key, float(arrival), inputs)
        if self.window != math.inf:
            self._prune()

    def _follow(self, st: ChainStats, head: str, arrival: float, inputs: dict) -> None:
        times, cur, root = [arrival], inputs, None
        for key in st.chain[1:]:
            stamp = cur.get(key)
            if stamp is None:
                return
            root = float(stamp)
            got = self.seen.get(key, {}).get(root)
            if got is None:
                if key not in ROOTS:
                    return
                got = (root, {})                  # a root that was not recorded: published at its stamp
            times.append(got[0])
            cur = got[1]
        if root is None:
            return
        if root not in st.roots:                  # its own chain: the stages
            times_up = times[::-1]                # root first
            st.stages.append([b - a for a, b in zip(times_up, times_up[1:])])
            if st.first_own is None:
                st.first_own = root
        for r, t_r in self.roots_seen.get(st.chain[-1], {}).items():
            if r <= root and r not in st.roots:   # answered now: this one, and every older one not answered yet
                st.roots.add(r)
                early = r < st.first_own and r not in self.taken[st.chain[-1]]
                (st.startup if early else st.end_to_end).append(arrival - t_r)

    def _prune(self) -> None:
        old = self._newest - self.window
        for key, by_stamp in self.seen.items():
            for s in [s for s, (t, _) in by_stamp.items() if t < old]:
                del by_stamp[s]
        for by_stamp in self.roots_seen.values():
            for s in [s for s, t in by_stamp.items() if t < old]:
                del by_stamp[s]
        for key, stamps in self.taken.items():
            self.taken[key] = {s for s in stamps if s >= old}
        for st in self.stats.values():            # (answered roots: only the window's matter any more)
            st.roots = {r for r in st.roots if r >= old}

    def report(self) -> list[dict]:
        out = []
        for name, st in self.stats.items():
            if st.end_to_end:
                s = st.summary()
                root = st.chain[-1]
                s["name"] = name
                s["roots"] = len(self.roots_seen.get(root, ())) or len(st.roots)
                s["chains"] = len(st.stages)
                out.append(s)
        return out


def trace_recording(path: str | Path) -> Tracer:
    from pillars.system.record import read_recording
    rec = read_recording(path)
    tr = Tracer()
    for r in sorted(rec.messages, key=lambda r: r.log_time):
        h = r.msg.get("header", {})
        tr.add(r.name, r.log_time, float(h.get("stamp", 0.0)), h.get("inputs") or {})
    return tr


def format_report(rows: list[dict]) -> str:
    if not rows:
        return ("no chain traced: the recording's messages carry no header.inputs (recorded before issue 15?) "
                "or it lacks control_cmds")
    lines = []
    for r in rows:
        e = r["end_to_end"]
        su = r.get("startup", {"n": 0})
        lines.append(f"{r['name']}: {r['n']} of {r['roots']} roots answered; end to end p50 {e['p50'] * 1e3:.0f} ms, "
                     f"p99 {e['p99'] * 1e3:.0f} ms, max {e['max'] * 1e3:.0f} ms"
                     + (f" (and {su['n']} at start-up, before the first that went through every stage: up to "
                        f"{su['max'] * 1e3:.0f} ms)" if su["n"] else "")
                     + f"; stages of the {r['chains']} chains that reach their own root:")
        for s in r["stages"]:
            lines.append(f"    {s['stage']:<28} p50 {s['p50'] * 1e3:7.1f} ms  p99 {s['p99'] * 1e3:7.1f} ms  "
                         f"max {s['max'] * 1e3:7.1f} ms")
    return "\n".join(lines)


def figure(tracer: Tracer, out: str | Path) -> None:
    """Per chain: the stages' median latencies stacked, and the end-to-end distribution (CDF)."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    rows = [(n, st) for n, st in tracer.stats.items() if st.end_to_end]
    fig, (ax1, ax2) = plt.subplots(1, 2, figsize=(12, 1.2 + 0.6 * max(1, len(rows))))
    for k, (name, st) in enumerate(rows):
        med = np.median(np.array(st.stages), axis=0)
        left = 0.0
        for i, v in enumerate(med):
            ax1.barh(k, v * 1e3, left=left, color=f"C{i}", edgecolor="white")
            if v * 1e3 > 15:
                ax1.text(left + v * 5e2, k, st.chain[::-1][i + 1], ha="center", va="center", fontsize=7)
            left += v * 1e3
        e = np.sort(np.array(st.end_to_end)) * 1e3
        ax2.plot(e, np.arange(1, len(e) + 1) / len(e), label=name)
    ax1.set_yticks(range(len(rows)), [n for n, _ in rows], fontsize=8)
    ax1.set_xlabel("median latency per stage [ms] (label: the stage's output)")
    ax2.set_xlabel("end to end [ms]")
    ax2.set_ylabel("share of roots")
    ax2.axvline(300, color="grey", ls="--", lw=0.8)
    ax2.legend(fontsize=7)
    fig.tight_layout()
    fig.savefig(out, dpi=120)
    plt.close(fig)


# ---- CLI ---------------------------------------------------------------------------------------------------
def _cmd_trace(a) -> int:
    if a.recording:
        try:
            tr = trace_recording(a.recording)
        except (OSError, ValueError) as e:
            print(f"pillars trace: {a.recording}: {e}")
            return 2
        rows = tr.report()
        print(json.dumps(rows, indent=1) if a.json else format_report(rows))
        if a.figure and rows:
            figure(tr, a.figure)
            print(a.figure)
        return 0 if rows else 1
    return _live(a)


def _live(a) -> int:
    from pillars.tools.topics import session_or_status
    opened = session_or_status(a, "trace")
    if isinstance(opened, int):
        return opened
    session, ns = opened
    tr = Tracer(window=WINDOW)
    lock = threading.Lock()
    t0 = time.monotonic()

    def keeper(name):
        def keep(sample) -> None:
            t = time.monotonic() - t0
            try:
                h = msgpack.unpackb(sample.payload.to_bytes(), raw=False)["header"]
                stamp, inputs = float(h["stamp"]), h.get("inputs") or {}
            except Exception:
                return
            with lock:
                tr.add(name, t, stamp, inputs)
        return keep

    subs = [session.declare_subscriber(TOPICS[n].key(ns), keeper(n)) for n in TOPICS]
    t_end = time.monotonic() + a.duration if a.duration else math.inf
    try:
        while time.monotonic() < t_end:
            time.sleep(min(a.window, max(0.0, t_end - time.monotonic())))
            with lock:
                rows = tr.report()
            print(format_report(rows), flush=True)
    except KeyboardInterrupt:
        pass
    finally:
        for s in subs:
            s.undeclare()
        session.close()
    return 0


def register(sub) -> None:
    from common.runtime import add_deployment_arguments as common_args
    p = sub.add_parser("trace", help="per-frame latency camera -> command and x_imu -> command, from the "
                                     "provenance in the envelopes (a recording, or live on the bus)")
    p.add_argument("recording", nargs="?", help="an MCAP recording (pillars record / run); live on the bus if left out")
    p.add_argument("--figure", help="write the figure (stages and end-to-end CDF) to this PNG")
    p.add_argument("--json", action="store_true", help="the report as JSON")
    common_args(p)
    p.add_argument("--window", type=float, default=5.0, help="live: seconds between reports")
    p.add_argument("--duration", type=float, default=0.0, help="live: stop after this many seconds")
    p.set_defaults(fn=_cmd_trace)
