"""pillars replay's table (pillars/tools/replay/entries.py): one entry per pillar, naming only what the
process table says the pillar publishes and subscribes; and the schedule's pinning on a hand-made recording
(no processes)."""
from collections import Counter
from pathlib import Path

import msgpack
import pytest

from common.config import config_from_dict
from common.topics import TOPICS
from pillars.system.processes import PROCESSES
from pillars.system.record import Recorded, Recording
from pillars.tools.replay.compare import ENVELOPE_FIELDS, WALL_CLOCK_FIELDS
from pillars.tools.replay.entries import ENTRIES, entry
from pillars.tools.replay.schedule import PIN_EPS, grid, schedule

PILLARS = [p.name for p in PROCESSES if p.role == "pillar"]


def test_every_pillar_has_exactly_one_entry():
    assert Counter(e.process for e in ENTRIES) == Counter(PILLARS)
    with pytest.raises(KeyError):
        entry("router")


@pytest.mark.parametrize("e", ENTRIES, ids=lambda e: e.process)
def test_entry_names_only_what_the_pillar_publishes_and_subscribes(e):
    spec = e.spec
    assert spec.role == "pillar"
    # every output is ticked by a loop the process table names
    assert set(e.outputs) == set(spec.publishes) == set(spec.loops) and e.outputs
    assert e.inputs and not set(e.inputs) & set(spec.publishes)
    for out, refs in e.references.items():
        assert out in spec.publishes, f"{e.process}: {out} is not one of its outputs"
        assert refs
        for ref in refs:
            assert ref.input in spec.subscribes and ref.input not in spec.publishes, \
                f"{e.process}: {out} names {ref.input}, which it does not subscribe"
            assert callable(ref.rule)
    assert set(e.not_a_tick) <= set(spec.publishes)
    for out in e.stamped_by_input:
        assert out in spec.publishes and TOPICS[out].rate_param      # its loop's period sets the grid
    for f in e.ignored_fields:                                        # a field of one of its outputs
        assert any(f in TOPICS[out].model.model_fields for out in spec.publishes), f
    assert e.compare_ignores[:len(ENVELOPE_FIELDS)] == ENVELOPE_FIELDS


def test_the_comparison_default_ignores_what_the_entries_ignore():
    assert set(WALL_CLOCK_FIELDS) == set(ENVELOPE_FIELDS).union(*(e.ignored_fields for e in ENTRIES))


# ---- a hand-made recording ---------------------------------------------------------------------------------
def _rec(*messages: tuple[str, float, dict]) -> Recording:
    return Recording(Path("hand-made.mcap"),
                     [Recorded(name, f"loomo/{name}", t, msgpack.packb(msg)) for name, t, msg in messages],
                     {}, {}, {}, True)


def _cmd(stamp: float, path_seq: int, **kw) -> dict:
    return {"header": {"stamp": stamp, "seq": 0, "source": "control"}, "path_seq": path_seq, **kw}


def _path(seq: int) -> dict:
    return {"header": {"stamp": 0.0, "seq": seq, "source": "planning"}, "points": []}


def test_control_ticks_are_pinned_between_the_path_they_name_and_the_next():
    cfg = config_from_dict({})                                        # control.dt 0.25
    dt = cfg.control.dt
    rec = _rec(
        ("x_v", 0.50, {"header": {"stamp": 0.5}, "x": 0.0, "y": 0.0}),   # before the window: not fed
        ("control_cmds", 1.03, _cmd(1.02, -1)),        # a: no path yet, raced just past the first one
        ("path", 1.00, _path(0)),
        ("camera", 1.10, {"header": {"stamp": 1.1}}),  # not an input of control
        ("path", 1.50, _path(1)),
        ("control_cmds", 1.53, _cmd(1.52, 0)),         # b: used path 0, path 1 arrived (at the recorder) before
        ("control_cmds", 1.76, _cmd(1.75, 1)),         # c: already between path 1 and path 2
        ("control_cmds", 1.99, _cmd(1.98, 2)),         # d: used path 2, recorded as arriving just after
        ("path", 2.00, _path(2)),
        ("control_cmds", 2.26, _cmd(2.25, 7)),         # f: names a path that is not in the recording
        ("control_cmds", 2.51, _cmd(2.50, 0)),         # e: path 0 is a second away: not a race, no pin
        ("control_cmds", 2.60, _cmd(2.60, 2, solver_status="shutdown")),   # not a tick
        ("x_v", 3.00, {"header": {"stamp": 3.0}, "x": 0.0, "y": 0.0}),   # after the last tick: not fed
    )
    ticks, inputs, start = schedule(rec, entry("control"), cfg)
    by_t = {tk.t: tk for tk in ticks}
    assert [tk.t for tk in ticks] == [1.02, 1.52, 1.75, 1.98, 2.25, 2.50]     # ordered by order; no shutdown
    assert all(tk.loop == "control" for tk in ticks)
    assert by_t[1.02].order == pytest.approx(1.00 - PIN_EPS, abs=1e-12) and by_t[1.02].pinned == ["path"]
    assert by_t[1.52].order == pytest.approx(1.50 - PIN_EPS, abs=1e-12) and by_t[1.52].pinned == ["path"]
    assert by_t[1.75].order == 1.75 and by_t[1.75].pinned == ["path"]
    assert by_t[1.98].order == 2.00 and by_t[1.98].pinned == ["path"]
    assert by_t[2.25].order == 2.25 and by_t[2.25].unresolved == ["path"] and not by_t[2.25].pinned
    assert by_t[2.50].order == 2.50 and not by_t[2.50].pinned and not by_t[2.50].unresolved
    assert start == pytest.approx(1.02 - dt)
    assert [(r.name, r.log_time) for r in inputs] == [("path", 1.00), ("path", 1.50), ("path", 2.00)]
    # what the replay feeds: inputs by arrival, each tick at its order (an input first at equal times)
    events = sorted([(r.log_time, 0, r.msg["header"]["seq"]) for r in inputs]
                    + [(tk.order, 1, tk.output.msg["path_seq"]) for tk in ticks])
    seen, fed = [], -1
    for _t, kind, seq in events:
        if kind == 0:
            fed = seq
        else:
            seen.append((seq, fed))
    assert seen == [(-1, -1), (0, 0), (1, 1), (2, 2), (7, 2), (0, 2)]


def test_a_recording_without_the_outputs_has_no_schedule():
    with pytest.raises(ValueError, match="no output of control"):
        schedule(_rec(("path", 1.0, _path(0))), entry("control"), config_from_dict({}))


def test_the_loop_grid_of_exact_arrivals_is_the_arrivals():
    times = [0.03 + 0.1 * k for k in range(50)]
    assert grid(times, 0.1) == pytest.approx(times, abs=1e-9)
    assert grid([t + 0.004 for t in times], 0.1) == pytest.approx([t + 0.004 for t in times], abs=1e-9)


def test_planning_lifts_the_budget_only_when_no_recorded_plan_was_cut():
    cfg = config_from_dict({})
    full = {"header": {"stamp": 1.0}, "iterations": cfg.planning.max_iter}
    cut = {"header": {"stamp": 2.0}, "iterations": cfg.planning.max_iter - 1}
    prepare = entry("planning").prepare
    overrides, notes = prepare(_rec(("path", 1.0, full)), cfg, False)
    assert overrides == {"planning": {"time_budget": 1e6}} and len(notes) == 1
    overrides, notes = prepare(_rec(("path", 1.0, full), ("path", 2.0, cut)), cfg, False)
    assert overrides == {} and "1 recorded plan(s) stopped" in notes[0] and "t=2.000" in notes[0]
    assert prepare(_rec(("path", 1.0, full)), cfg, True) == ({}, [])
    assert entry("control").prepare(_rec(("path", 1.0, full)), cfg, False) == ({}, [])


def test_planning_reads_budget_cuts_from_path_budget_cut_when_the_recording_has_it():
    """A search past max_iter (max_iter_unfound) that the budget stopped has more iterations than max_iter:
    only path.budget_cut tells; the iteration rule is for recordings from before that field."""
    cfg = config_from_dict({})
    prepare = entry("planning").prepare
    long_cut = {"header": {"stamp": 1.0}, "iterations": cfg.planning.max_iter + 900, "budget_cut": True}
    full = {"header": {"stamp": 2.0}, "iterations": cfg.planning.max_iter - 1, "budget_cut": False}
    overrides, notes = prepare(_rec(("path", 1.0, long_cut), ("path", 2.0, full)), cfg, False)
    assert overrides == {} and "1 recorded plan(s) stopped" in notes[0] and "t=1.000" in notes[0]
    overrides, _ = prepare(_rec(("path", 2.0, full)), cfg, False)
    assert overrides == {"planning": {"time_budget": 1e6}}


def test_a_plan_is_pinned_to_the_x_v_it_names():
    """Kept plans start at the robot's position with the plan's heading, and in a turn in place many x_v share
    the position: path.state_stamp names the one the plan started from."""
    cfg = config_from_dict({})
    def x_v(t, theta):
        return {"header": {"stamp": t}, "x": 1.0, "y": 0.5, "theta": theta, "v": 0.0, "w": 0.5}
    kept = {"header": {"stamp": 2.0, "seq": 0, "source": "planning"}, "status": "rrt", "kept": True,
            "state_stamp": 1.95, "points": [{"x": 1.0, "y": 0.5, "theta": 0.3, "v": 0.0, "t": 0.0}]}
    rec = _rec(("x_v", 1.90, x_v(1.90, 0.10)), ("x_v", 1.95, x_v(1.95, 0.12)),
               ("path", 2.01, kept), ("x_v", 2.00, x_v(2.00, 0.14)), ("x_v", 2.05, x_v(2.05, 0.16)))
    ticks, _inputs, _start = schedule(rec, entry("planning"), cfg)
    (tk,) = ticks
    assert tk.pinned == ["x_v"] and 1.95 < tk.order <= 2.00


def test_a_plan_is_pinned_to_the_map_it_names():
    """Two maps whose objects all sit among a plan's obstacles cannot be told apart by their objects (seen in
    CI: a plan pinned to the map before its own, 3 obstacles recorded, 2 replayed); path.map_stamp names the
    one used.  A plan from before the field is still pinned by its objects."""
    cfg = config_from_dict({})
    ob = {"id": 1, "x": 2.0, "y": 0.0, "radius": 0.3}
    m1 = {"header": {"stamp": 1.90}, "objects": [{"id": 1, "x": 2.0, "y": 0.0}]}
    m2 = {"header": {"stamp": 1.98}, "objects": [{"id": 1, "x": 2.0, "y": 0.0}, {"id": 2, "x": 3.0, "y": 1.0}]}
    both = [ob, {"id": 2, "x": 3.0, "y": 1.0, "radius": 0.3}]
    path = {"header": {"stamp": 1.97, "seq": 0, "source": "planning"}, "status": "rrt", "obstacles": both,
            "points": [{"x": 0.0, "y": 0.0, "theta": 0.0, "v": 0.0, "t": 0.0}]}
    for stamp, lo, hi in ((1.98, 1.98, 10.0), (1.90, 1.90, 1.98)):
        named = dict(path, map_stamp=stamp)
        (tk,), _inputs, _start = schedule(_rec(("map_obj", 1.90, m1), ("map_obj", 1.98, m2),
                                               ("path", 1.97, named)), entry("planning"), cfg)
        assert tk.pinned == ["map_obj"] and lo <= tk.order < hi
    # without the field: m1's objects are among the obstacles too, so the nearest interval (m1's) wins
    (tk,), _inputs, _start = schedule(_rec(("map_obj", 1.90, m1), ("map_obj", 1.98, m2), ("path", 1.97, path)),
                                      entry("planning"), cfg)
    assert tk.pinned == ["map_obj"] and 1.90 <= tk.order < 1.98
    # -1: no map yet; the tick that raced just past the first map is kept before it
    (tk,), _inputs, _start = schedule(_rec(("map_obj", 1.95, m1), ("path", 1.97, dict(path, map_stamp=-1.0))),
                                      entry("planning"), cfg)
    assert tk.pinned == ["map_obj"] and tk.order < 1.95


def test_two_pins_that_disagree_move_the_inputs_not_the_tick():
    """Seen in a reference recording: the plan at 21.552 started from the x_v that reached the recorder at
    21.5514 but avoided the map before the one that reached it at 21.549 (the planner had not taken that one
    in yet).  No tick time satisfies both pins; the newer map is fed just after the tick instead."""
    from pillars.tools.replay.schedule import reorder
    cfg = config_from_dict({})
    m1 = {"header": {"stamp": 21.4978}, "objects": [{"id": 1, "x": 2.0, "y": 0.0}]}
    m2 = {"header": {"stamp": 21.5480}, "objects": [{"id": 1, "x": 2.0, "y": 0.0}]}
    x1 = {"header": {"stamp": 21.3117}, "x": 0.298, "y": -0.151, "theta": -0.4, "v": 0.25, "w": 0.0}
    x2 = {"header": {"stamp": 21.5116}, "x": 0.339, "y": -0.181, "theta": -0.39, "v": 0.25, "w": 0.0}
    path = {"header": {"stamp": 21.5522, "seq": 0, "source": "planning"}, "status": "rrt", "state_stamp": 21.5116,
            "map_stamp": 21.4978, "obstacles": [{"id": 1, "x": 2.0, "y": 0.0, "radius": 0.3}],
            "points": [{"x": 0.339, "y": -0.181, "theta": -0.39, "v": 0.25, "t": 0.0}]}
    rec = _rec(("x_v", 21.3494, x1), ("map_obj", 21.4990, m1), ("map_obj", 21.5490, m2), ("x_v", 21.5514, x2),
               ("path", 21.6816, path), ("x_v", 21.5998, x2))
    (tk,), inputs, _start = schedule(rec, entry("planning"), cfg)
    assert tk.pinned == ["x_v", "map_obj"]
    before = [r for r in inputs if r.log_time < tk.order]
    after = [r for r in inputs if r.log_time > tk.order]
    assert [r.msg["header"]["stamp"] for r in before if r.name == "x_v"][-1] == 21.5116
    assert [r.msg["header"]["stamp"] for r in before if r.name == "map_obj"][-1] == 21.4978
    assert [r.msg["header"]["stamp"] for r in after if r.name == "map_obj"] == [21.5480]
    assert all(abs(r.log_time - o.log_time) <= 0.1 for r, o in zip(
        sorted(inputs, key=lambda r: r.msg["header"]["stamp"]), sorted(
            [x for x in rec.messages if x.name != "path"], key=lambda r: r.msg["header"]["stamp"])))
    assert reorder([]) == {}
