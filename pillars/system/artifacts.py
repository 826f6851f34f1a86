"""Typed models of what a `pillars run` leaves in its run folder, and their readers.

* truth.json: the simulator's ground truth, `services.loomo_sim.truth.Truth` (read with `load_truth`); the
  robot-body clearances over a run (`body_clearances`, `min_clearance`) are computed from it here, once;
* summary.json: `RunSummary` (written by pillars.system.run), with the run's `Outcome` (`run_outcome`);
* run.mcap (pillars.system.record; the one capture of a run): `RunSeries`, the decoded Table 1 messages the
  figures and the experiment metrics use (`load_series`), and the processes' final loop counters.

A reader that meets a missing or malformed file raises `RunFileError` naming the file.
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path
from typing import Literal, get_args

import numpy as np
from pydantic import BaseModel, ConfigDict, Field, ValidationError

from common import messages as m
from common.topics import TOPICS
from services.loomo_sim.truth import Truth, TruthFileError, load_truth

__all__ = ["OUTCOMES", "LoopCounters", "Outcome", "OutcomeFacts", "RunFileError", "RunSeries", "RunSummary", "Truth",
           "TruthFileError", "body_clearances", "closest_approach", "load_series", "load_summary", "load_truth",
           "min_clearance", "no_path_since", "run_outcome", "truth_bodies"]

SUMMARY_FILE = "summary.json"


class RunFileError(ValueError):
    """A run file is missing or malformed; the message names the file."""


class LoopCounters(BaseModel):
    """One Rate loop's counters at the end of the run (its process's final @stats, common.clock.LoopStats)."""
    model_config = ConfigDict(extra="ignore")
    dt: float
    ticks: int
    overruns: int
    worst_lag: float


# ---- the outcome of a run ----------------------------------------------------------------------------------
Outcome = Literal["goal_reached", "blocked", "timeout", "interrupted", "failed"]
OUTCOMES: tuple[str, ...] = get_args(Outcome)

# "blocked": the planner has said no_path for this long without a break at the end of the run: more than five
# planning cycles (planning.dt 0.9 s), so one failed search or a person passing through the way is not a verdict.
BLOCKED_WINDOW = 5.0                   # pipeline s
# Consecutive path messages further apart than this are not "continuously" no_path: the planner fell silent
# (control.path_timeout's default: after as long, control stops following a path too).
PATH_GAP_MAX = 3.0                     # pipeline s
# "standing still": over the last STILL_WINDOW s of the truth trace |v| < V_STILL (the simulator's goal test,
# services.loomo_sim.world.GoalMonitor) and |w| < W_STILL (no turning in place either).
STILL_WINDOW = 1.0                     # pipeline s
V_STILL = 0.02                         # m/s
W_STILL = 0.05                         # rad/s


class RunSummary(BaseModel):
    """summary.json: the outcome of one run as `pillars run` prints it, plus what each process measured.

    outcome (`run_outcome`, from truth.json and the run's recording; first rule that applies):
    * failed: any ground-truth collision (whatever else happened: goal_reached still says whether the robot
      stopped at the goal), or the simulator left no truth.json;
    * goal_reached: the simulator saw the robot stop at the goal;
    * blocked: not at the goal, standing still (STILL_WINDOW), and the planner's `path` status has been
      no_path without a break for at least BLOCKED_WINDOW s at the end of the run (no_path_for), or the safety
      supervisor's decisions have said `held` (the lock-step app's ultrasonic stop holds the robot whatever
      is sent) as long (held_for);
    * timeout: duration_max passed otherwise; interrupted: the simulator was stopped otherwise.
    A blocked run ends early (pillars.system.run.EARLY_STOP_AFTER; stopped_early), not at duration_max."""
    model_config = ConfigDict(extra="forbid")
    scenario: str
    outcome: Outcome
    goal_reached: bool                 # the simulator saw the robot stop at the goal (true in a failed run too)
    collisions: int
    path_length: float
    duration: float                    # pipeline seconds from the first motion command to the end
    min_clearance: float | None = None         # closest gap footprint circle - body circle over the run [m]
    #                                            (markers, persons, distractors; None: the world has none)
    final_goal_distance: float | None = None   # robot centre to the goal at the end [m] (None: no truth)
    no_path_for: float = 0.0           # pipeline s of unbroken no_path at the end of the run
    held_for: float = 0.0              # pipeline s of unbroken `held` safety decisions at the end (added)
    stopped_early: bool = False        # the runner ended the run because it was blocked
    cpu_share: dict[str, float] = Field(default_factory=dict)     # process -> share of one core
    died: list[str] = Field(default_factory=list)
    restarts: dict[str, int] = Field(default_factory=dict)       # process -> times the run's supervisor restarted it
    clock_rate: float = 1.0
    loops: dict[str, dict[str, LoopCounters]] = Field(default_factory=dict)   # process -> loop -> counters
    recording: str = ""                # the run's MCAP capture, relative to the run folder if inside it

    def write(self, run_dir: Path) -> Path:
        path = Path(run_dir) / SUMMARY_FILE
        path.write_text(self.model_dump_json(indent=2))
        return path


def load_summary(run_dir: str | Path) -> RunSummary:
    path = Path(run_dir)
    if path.is_dir():
        path = path / SUMMARY_FILE
    try:
        return RunSummary.model_validate_json(path.read_text())
    except OSError as e:
        raise RunFileError(f"{path}: cannot read the run summary ({e.strerror})") from None
    except ValidationError as e:
        raise RunFileError(f"{path}: not a valid summary.json: {e}") from None


SERIES_TOPICS = ("x_v", "path", "control_cmds", "map_obj", "t_obj", "p_obj", "safety")


class RunSeries(BaseModel):
    """What the pipeline published during a run, decoded: the Table 1 messages the figures and the metrics
    read, each list in arrival order."""
    model_config = ConfigDict(extra="forbid")
    x_v: list[m.XV] = Field(default_factory=list)
    path: list[m.Path] = Field(default_factory=list)
    control_cmds: list[m.ControlCmds] = Field(default_factory=list)
    map_obj: list[m.MapObj] = Field(default_factory=list)
    t_obj: list[m.TObj] = Field(default_factory=list)
    p_obj: list[m.PObj] = Field(default_factory=list)
    safety: list[m.SafetyDecision] = Field(default_factory=list)

    @classmethod
    def from_messages(cls, messages: dict[str, list[m.Message]]) -> "RunSeries":
        return cls(**{k: list(messages.get(k, [])) for k in SERIES_TOPICS})

    @classmethod
    def from_recording(cls, rec) -> "RunSeries":
        """Decode the series keys of a pillars.system.record.Recording (keys it lacks stay empty); a payload that
        does not decode is left out, as a consumer on the bus would drop it."""
        out: dict[str, list[m.Message]] = {k: [] for k in SERIES_TOPICS}
        for r in rec.messages:
            if r.name in out:
                try:
                    out[r.name].append(m.decode(r.data, TOPICS[r.name].model))
                except m.DecodeError:
                    pass
        return cls(**out)


def load_series(run_dir: str | Path) -> RunSeries:
    """The series of the run in `run_dir`, decoded from its recording (summary.json's `recording`)."""
    run_dir = Path(run_dir)
    rec = Path(load_summary(run_dir).recording or "run.mcap")
    path = rec if rec.is_absolute() else run_dir / rec
    if not path.exists():
        raise RunFileError(f"{path}: the run's recording is missing")
    from pillars.system.record import read_recording
    return RunSeries.from_recording(read_recording(path))


# ---- clearance (truth.json) -----------------------------------------------------------------------------------
def truth_bodies(truth: Truth) -> list[tuple[str, int, object, object, float]]:
    """(kind, index, x, y, radius) of every body the robot may not touch, as the simulator's collision truth
    has them: objects and distractors (scalars) and persons (tracks aligned with the trace)."""
    out: list[tuple[str, int, object, object, float]] = [
        ("object", i, o.x, o.y, o.radius) for i, o in enumerate(truth.objects)]
    n = len(truth.trace.x)
    for i, p in enumerate(truth.persons):
        px, py = np.asarray(p.track.x, float), np.asarray(p.track.y, float)
        if len(px) == n:
            out.append(("person", i, px, py, p.radius))
    out += [("distractor", i, d.x, d.y, d.radius) for i, d in enumerate(truth.distractors)]
    return out


def closest_approach(truth: Truth, bx, by) -> tuple[float, int]:
    """Smallest centre distance robot-body over the trace [m] and the trace index where it occurs."""
    tr = truth.trace
    x, y = np.asarray(tr.x, dtype=float), np.asarray(tr.y, dtype=float)
    if not len(x):
        return math.inf, -1
    d = np.hypot(np.broadcast_to(np.asarray(bx, dtype=float), x.shape) - x,
                 np.broadcast_to(np.asarray(by, dtype=float), x.shape) - y)
    i = int(np.argmin(d))
    return float(d[i]), i


def body_clearances(truth: Truth) -> dict[str, float]:
    """Per body ("object1", "person2", "distractor1", numbered from 1): the smallest gap between the robot's
    footprint circle and the body's circle over the run [m]; negative = overlap (a collision)."""
    out = {}
    for kind, i, bx, by, r in truth_bodies(truth):
        d, _ = closest_approach(truth, bx, by)
        if math.isfinite(d):
            out[f"{kind}{i + 1}"] = round(d - r - truth.footprint_radius, 4)
    return out


def min_clearance(truth: Truth) -> float | None:
    """The smallest of body_clearances (None: no bodies, or an empty trace)."""
    c = body_clearances(truth)
    return min(c.values()) if c else None


# ---- outcome --------------------------------------------------------------------------------------------------
MOVING_MIN = 0.05      # [m] an obstacle whose predicted points spread further than this is moving


def blocked_status(path: m.Path) -> str:
    """The path's status for the blocked rule: "no_path" only when nothing that moves is among its obstacles.  A
    walker who bars the way for now (a slow one ahead, walking through the goal) makes the robot wait, which is
    not "no way exists"; such a message counts as "waiting"."""
    if path.status != "no_path":
        return path.status
    spread: dict[int, list[tuple[float, float]]] = {}
    for ob in path.obstacles:
        spread.setdefault(ob.id, []).append((ob.x, ob.y))
    for pts in spread.values():
        xs, ys = [q[0] for q in pts], [q[1] for q in pts]
        if max(xs) - min(xs) > MOVING_MIN or max(ys) - min(ys) > MOVING_MIN:
            return "waiting"
    return "no_path"


def no_path_since(paths: list[m.Path], t_end: float, gap_max: float = PATH_GAP_MAX) -> float | None:
    """Pipeline time from which the planner has reported no_path (`blocked_status`: no moving obstacle among the
    message's) without a break up to t_end: the stamp of the first of the trailing no_path messages (stamps up to
    t_end), with no two of them, nor the last and t_end, more than gap_max apart.  None: the last message before
    t_end is not no_path, or the planner fell silent."""
    return _trailing_since([(p.header.stamp, blocked_status(p)) for p in paths], "no_path", t_end, gap_max)


def held_since(decisions: list[m.SafetyDecision], t_end: float, gap_max: float = PATH_GAP_MAX) -> float | None:
    """As no_path_since, for the safety supervisor's decisions that say `held` (the map puts an object under the
    lock-step app's ultrasonic stop: the app holds the robot whatever is sent)."""
    return _trailing_since([(d.header.stamp, "held" if d.held else "free") for d in decisions], "held", t_end,
                           gap_max)


def _trailing_since(stamped: list[tuple[float, str]], status: str, t_end: float, gap_max: float) -> float | None:
    stamps = sorted(q for q in stamped if q[0] <= t_end + 1e-9)
    if not stamps or stamps[-1][1] != status or t_end - stamps[-1][0] > gap_max:
        return None
    since = stamps[-1][0]
    for t, st in reversed(stamps[:-1]):
        if st != status or since - t > gap_max:
            break
        since = t
    return since


@dataclass(frozen=True)
class OutcomeFacts:
    """What run_outcome found: the outcome and the numbers it was decided on (also in summary.json)."""
    outcome: Outcome
    goal_reached: bool
    collisions: int
    min_clearance: float | None
    final_goal_distance: float | None
    no_path_for: float                 # pipeline s of unbroken no_path at the end (0: none)
    still: bool                        # standing still over the trace's last STILL_WINDOW s
    held_for: float = 0.0              # pipeline s of unbroken `held` safety decisions at the end (0: none)


def standing_still(truth: Truth, window: float = STILL_WINDOW) -> bool:
    """|v| < V_STILL and |w| < W_STILL over the truth trace's last `window` s (the base's actual speeds)."""
    tr = truth.trace
    if not tr.t:
        return False
    t = np.asarray(tr.t, dtype=float)
    last = t >= t[-1] - window - 1e-9
    return bool(np.all(np.abs(np.asarray(tr.v, float)[last]) < V_STILL)
                and np.all(np.abs(np.asarray(tr.w, float)[last]) < W_STILL))


def run_outcome(truth: Truth | None, series: RunSeries) -> OutcomeFacts:
    """The outcome of a run from its truth.json and its recording (rules: RunSummary)."""
    if truth is None:
        return OutcomeFacts("failed", False, 0, None, None, 0.0, False)
    reached = truth.outcome == "goal_reached"
    t_end = truth.t0_pipeline + truth.duration      # the trace's end on the pipeline clock (message stamps)
    since = no_path_since(series.path, t_end)
    no_path_for = round(t_end - since, 3) if since is not None else 0.0
    held = held_since(series.safety, t_end)
    held_for = round(t_end - held, 3) if held is not None else 0.0
    still = standing_still(truth)
    n = len(truth.collisions)
    if n:
        outcome: Outcome = "failed"
    elif reached:
        outcome = "goal_reached"
    elif still and max(no_path_for, held_for) >= BLOCKED_WINDOW:
        outcome = "blocked"
    else:
        outcome = truth.outcome
    return OutcomeFacts(outcome, reached, n, min_clearance(truth), truth.final_goal_distance, no_path_for, still,
                        held_for)
