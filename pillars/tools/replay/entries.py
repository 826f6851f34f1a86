"""What the replay knows of each pillar: one ReplayEntry per pillar of the process table (like openpilot's
process_replay CONFIGS).  The outputs and inputs of a pillar, and the Rate loop publishing each output, come
from the process table (pillars.system.processes: spec.publishes, spec.subscribes, spec.loops); an entry adds
only what the general machinery (schedule.py, service.py) cannot know:

* references: the recorded input each output names, and the rule that tells (schedule.pin places the tick
  between that input and the next one on the same key):
  x_v <- x_imu (stamp), bboxes <- camera (image_stamp), control_cmds <- path (path_seq) and x_v
  (predicted[0] is the state the MPC started from, heading included), path <- x_v (state_stamp), map_obj
  (map_stamp), t_obj (t_obj_stamp) and p_obj (p_obj_stamp), map_obj <- p_obj (the newest last_seen) and
  x_imu (the first covering it, unless it was snapped to one).
* not_a_tick: recorded outputs that no loop tick published (control's shutdown command).
* stamped_by_input: outputs whose header.stamp is that of their input, not the tick's time (x_v: the
  x_imu's), so the tick time is estimated from the loop's grid.
* ignored_fields: the wall-clock fields of its outputs, beyond the envelope (plan_time, solve_time).
* prepare(recording, recorded configuration, keep_budget) -> (configuration overrides, notes): planning's
  PRRT* has an anytime wall-time budget.  When no recorded plan was cut by it (every plan ran
  at least planning.max_iter iterations; with only static objects a search that reaches no goal runs on to
  max_iter_unfound, so such a cut there is not seen), the replay lifts the budget so machine load cannot change a plan; otherwise
  (or with --keep-budget) the recorded budget is kept and the plans it cut are named in the report.
"""
from __future__ import annotations

from dataclasses import dataclass, field
from typing import Callable, NamedTuple

from common.config import PillarsConfig
from common.geometry import wrap
from pillars.system.processes import ProcessSpec, process
from pillars.system.record import Recording
from pillars.tools.replay.compare import ENVELOPE_FIELDS
from pillars.tools.replay.schedule import NONE_YET, Rule
from services.estimation.service import POSE_SNAP


class Reference(NamedTuple):
    input: str          # the input topic the output names
    rule: Rule          # rule(output, input) -> True/False, NONE_YET, or None (does not apply)


# prepare(recording, recorded configuration, keep_budget) -> (configuration overrides, notes for the report)
Prepare = Callable[[Recording, PillarsConfig, bool], tuple[dict, list[str]]]


def _nothing_to_prepare(_rec: Recording, _cfg: PillarsConfig, _keep_budget: bool) -> tuple[dict, list[str]]:
    return {}, []


@dataclass(frozen=True)
class ReplayEntry:
    process: str                                                  # its name in the process table
    references: dict[str, tuple[Reference, ...]] = field(default_factory=dict)   # output -> its references
    not_a_tick: dict[str, Callable[[dict], bool]] = field(default_factory=dict)  # output -> is not a tick
    stamped_by_input: tuple[str, ...] = ()                        # outputs timed by their loop's grid
    ignored_fields: tuple[str, ...] = ()                          # beyond ENVELOPE_FIELDS
    prepare: Prepare = _nothing_to_prepare

    @property
    def spec(self) -> ProcessSpec:
        return process(self.process)

    @property
    def outputs(self) -> list[str]:
        """The outputs a loop publishes: one tick each."""
        spec = self.spec
        return [n for n in spec.publishes if n in spec.loops]

    @property
    def inputs(self) -> list[str]:
        spec = self.spec
        return [n for n in spec.subscribes if n not in spec.publishes]

    @property
    def compare_ignores(self) -> tuple[str, ...]:
        return ENVELOPE_FIELDS + self.ignored_fields


# ---- rules -------------------------------------------------------------------------------------------------
def _close(a: float, b: float, tol: float = 1e-9) -> bool:
    return abs(float(a) - float(b)) <= tol


def _pos_matches(point: dict, x_v: dict) -> bool:
    return _close(point["x"], x_v["x"]) and _close(point["y"], x_v["y"])


def _pose_matches(state: dict, x_v: dict) -> bool:
    """Position and heading: while the robot turns in place, successive x_v share x and y (seen: a control tick
    pinned to the x_v before its own, 0.05 rad off, and 48 commands differed after it)."""
    return _pos_matches(state, x_v) and _close(wrap(float(state["theta"]) - float(x_v["theta"])), 0.0)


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


def _newest_seen(map_obj: dict) -> float:
    return max(ob["last_seen"] for ob in map_obj["objects"])


def _covers_newest_seen(map_obj: dict, x_imu: dict) -> bool | None:
    """The x_imu covered the map's newest detection: the mapping took that p_obj in once one had come.  None
    (does not apply) for the x_imu it was snapped to (estimation's POSE_SNAP: taken in at its own arrival).
    The schedule asks the older inputs first, so a snapped detection never gets to the covering ones."""
    newest = map_obj.get("p_obj_stamp", -1.0)
    if newest < 0.0:
        if "p_obj_stamp" in map_obj or not map_obj.get("objects"):
            return None
        newest = _newest_seen(map_obj)
    t = x_imu["header"]["stamp"]
    if abs(t - newest) <= POSE_SNAP:
        return None
    return t >= newest


def _stamp_rule(key: str, before_the_field: Rule) -> Rule:
    """The output names the input it used by header.stamp (path.map_stamp, t_obj_stamp, p_obj_stamp; map_obj.p_obj_stamp): an exact
    pin.  -1: it used none of that key yet (a no_state plan used no input at all).  Recordings from before the
    field fall back to `before_the_field`: map_obj by its objects, which cannot tell two maps with the same
    objects apart (seen in CI: a plan pinned to the map before its own, 3 obstacles recorded, 2 replayed)."""
    def rule(o: dict, i: dict):
        if key not in o:
            return before_the_field(o, i)
        if o.get("status") == "no_state":
            return None
        if o[key] < 0.0:
            return NONE_YET
        return i["header"]["stamp"] == o[key]
    return rule


def _planning_budget(rec: Recording, cfg: PillarsConfig, keep_budget: bool) -> tuple[dict, list[str]]:
    """Lift PRRT*'s wall-time budget when no recorded plan was cut by it: path.budget_cut says so; a recording
    from before that field is judged by the iteration count (blind to cuts past max_iter)."""
    if keep_budget:
        return {}, []
    paths = rec.of("path")
    if all("budget_cut" in r.msg for r in paths):
        cut = [r for r in paths if r.msg["budget_cut"]]
    else:
        cut = [r for r in paths if 0 < r.msg.get("iterations", 0) < cfg.planning.max_iter]
    if cut:
        return {}, [f"{len(cut)} recorded plan(s) stopped by planning.time_budget before max_iter "
                    f"(first at t={cut[0].msg['header']['stamp']:.3f}); the budget is kept, those plans "
                    "may differ with machine load"]
    return ({"planning": {"time_budget": 1e6}},
            ["no recorded plan was cut by planning.time_budget: replayed without the budget"])


# ---- the table ---------------------------------------------------------------------------------------------
ENTRIES: tuple[ReplayEntry, ...] = (
    ReplayEntry("perception", references={
        "bboxes": (Reference("camera", lambda o, i: i["header"]["stamp"] == o["image_stamp"]),)}),
    ReplayEntry("estimation", stamped_by_input=("x_v",), references={
        "x_v": (Reference("x_imu", lambda o, i: i["header"]["stamp"] == o["header"]["stamp"]),),
        # the newest detection on the map is the newest p_obj the mapping had taken in, and it was taken in once
        # an x_imu covered its stamp (the pose is interpolated there): the tick comes after both arrived
        # (map_obj.p_obj_stamp names it; recordings from before that field: the newest last_seen)
        "map_obj": (Reference("p_obj", _stamp_rule("p_obj_stamp", lambda o, i: i["header"]["stamp"] == _newest_seen(o)
                                                   if o.get("objects") else None)),
                    Reference("x_imu", _covers_newest_seen))}),
    ReplayEntry("prediction"),
    ReplayEntry("planning", ignored_fields=("plan_time", "budget_cut"), prepare=_planning_budget, references={
        # the plan names its x_v (state_stamp).  Recordings from before that field: a new plan starts at the
        # robot's pose, heading included (turning in place, successive x_v share x and y), a held plan's first
        # point has the robot's position and the plan's heading; so had a kept rrt plan, which made these rules
        # pin 15 of 39 plans of a CI-loaded run to no x_v at all (and position alone is ambiguous in a turn)
        # (any status: a goal_reached plan carries the robot's heading too)
        "path": (Reference("x_v", lambda o, i: i["header"]["stamp"] == o["state_stamp"]
                           if o.get("state_stamp", -1.0) >= 0.0 else
                           ((_pos_matches(o["points"][0], i) if o.get("status") == "hold"
                             else _pose_matches(o["points"][0], i))
                            if o.get("status") in ("straight", "rrt", "hold") and o.get("points") else None)),
                 Reference("map_obj", _stamp_rule("map_stamp", _map_used)),
                 Reference("t_obj", _stamp_rule("t_obj_stamp", lambda o, i: None)),
                 Reference("p_obj", _stamp_rule("p_obj_stamp", lambda o, i: None)))}),
    ReplayEntry("control", ignored_fields=("solve_time",), references={
        "control_cmds": (
            # path_seq -1: the tick came before any path arrived
            Reference("path", lambda o, i: NONE_YET if o.get("path_seq", -1) < 0
                      else i["header"]["seq"] == o["path_seq"]),
            Reference("x_v", lambda o, i: _pose_matches(o["predicted"][0], i) if o.get("predicted") else None))},
        not_a_tick={"control_cmds": lambda o: o.get("solver_status") == "shutdown"}),
)


def entry(name: str) -> ReplayEntry:
    for e in ENTRIES:
        if e.process == name:
            return e
    raise KeyError(f"no replay entry for {name!r}; replay one of {', '.join(e.process for e in ENTRIES)}")
