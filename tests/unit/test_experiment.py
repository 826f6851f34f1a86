"""Experiment metrics and report (pillars/study/report.py) on synthetic runs with known answers."""
import json
import math

import numpy as np
import pytest

from common import messages as m
from pillars.study import report as er
from pillars.system.artifacts import LoopCounters, RunSeries, Truth


def _truth(x, y, theta, objects=(), persons=(), collisions=(), length=None, seed=1, outcome="goal_reached"):
    n = len(x)
    return Truth.model_validate({
        "scenario": "synthetic", "goal": (3.0, 1.0),
        "trace": {"t": list(np.arange(n) * 0.05), "x": list(x), "y": list(y), "theta": list(theta)},
        "objects": [{"x": ox, "y": oy, "radius": 0.12} for ox, oy in objects],
        "persons": [{"start": (0, 0), "goal": (1, 1), "radius": 0.25, "track": {"x": list(px), "y": list(py)}}
                    for px, py in persons],
        "collisions": list(collisions), "footprint_radius": 0.25, "seed": seed, "outcome": outcome,
        "duration": n * 0.05, "path_length": length if length is not None else float(np.sum(np.hypot(
            np.diff(x), np.diff(y))))})


def _hdr(stamp, frame="world"):
    return m.Header(stamp=stamp, seq=0, source="test", frame=frame)


def _xv(t, x, y, th, v=0.0, w=0.0):
    return m.XV(header=_hdr(t), x=x, y=y, theta=th, v=v, w=w)


def _cmd(t, v, w, status="ok"):
    return m.ControlCmds(header=_hdr(t, "base_link"), v=v, w=w, status=status)


def test_planned_vs_estimated_errors_are_in_the_plans_local_frame():
    """Plan along +y (theta = pi/2) at 0.5 m/s; the robot is 0.1 m behind (along) and 0.05 m to the right."""
    pts = [m.PathPoint(x=0.0, y=0.5 * t, theta=math.pi / 2, v=0.5, t=t) for t in np.linspace(0, 4, 41)]
    path = m.Path(header=_hdr(10.0), status="straight", goal_x=0.0, goal_y=2.0, points=pts)
    series = RunSeries(path=[path], x_v=[_xv(10.0 + t, 0.05, 0.5 * t - 0.1, math.pi / 2 + 0.02, 0.5)
                                         for t in np.linspace(0, 2, 21)])
    e = er.planned_vs_estimated(series)
    assert e["mse_x"] == pytest.approx(0.01, rel=1e-6)           # along-track: 0.1 m behind
    assert e["mse_y"] == pytest.approx(0.0025, rel=1e-6)         # cross-track: 0.05 m to the right
    assert e["mse_theta"] == pytest.approx(0.0004, rel=1e-6)
    assert np.all(e["ey"] < 0)                                    # right of the path = negative local y
    # samples before the first plan, or with a plan older than the timeout, do not count
    series.x_v += [_xv(9.0, 5.0, 5.0, 0.0), _xv(20.0, 5.0, 5.0, 0.0)]
    assert er.planned_vs_estimated(series, path_timeout=3.0)["mse_x"] == pytest.approx(0.01, rel=1e-6)
    # an x_v marked invalid by its producer does not count either
    series.x_v.append(m.XV(header=m.Header(stamp=11.0, seq=1, source="t", frame="world", valid=False),
                           x=5.0, y=5.0, theta=0.0, v=0.0, w=0.0))
    assert er.planned_vs_estimated(series, path_timeout=3.0)["mse_x"] == pytest.approx(0.01, rel=1e-6)


def test_control_rates_are_mean_absolute_steps():
    cmds = [_cmd(i, v, w) for i, (v, w) in enumerate([(0, 0), (0.1, 0.02), (0.2, 0.0), (0.2, 0.0)])]
    cmds.append(_cmd(9, 5.0, 5.0, "stop_no_path"))
    dv, dw = er.control_rates(RunSeries(control_cmds=cmds))
    assert dv == pytest.approx(0.2 / 3) and dw == pytest.approx(0.04 / 3)


def test_run_metrics_counts_hits_per_body_and_the_side_taken():
    x = np.linspace(0, 3, 61)
    below = _truth(x, -0.3 * np.sin(np.pi * x / 3), np.zeros(61), objects=[(1.5, 0.0), (0.5, 0.8)],
                   collisions=[{"kind": "object", "index": 1, "t": 1.0}, {"kind": "object", "index": 1, "t": 2.0}])
    r = er.run_metrics(below, RunSeries())
    # the side is taken at the object first in x, (0.5, 0.8): the robot passed below it -> on its right
    assert r["side"] == "Right"
    assert json.loads(r["hits"]) == {"object2": 2}
    clear = json.loads(r["min_clearance"])
    assert clear["object1"] == pytest.approx(0.3 - 0.12 - 0.25, abs=1e-3)   # truth order, (1.5, 0)
    above = _truth(x, 1.2 * np.sin(np.pi * x / 3), np.zeros(61), objects=[(1.5, 0.0)])
    assert er.run_metrics(above, RunSeries())["side"] == "Left"
    # a person: side at the closest approach, with the person where he is at that time
    px, py = np.full(61, 1.5), np.linspace(1.0, -1.0, 61)
    r = er.run_metrics(_truth(x, np.zeros(61), np.zeros(61), persons=[(px, py)]), RunSeries())
    assert "person1" in json.loads(r["min_clearance"]) and r["side"] in ("Left", "Right")


def _rows(variant, lengths, coll_runs, key="object1"):
    return [{"variant": variant, "run": i, "seed": i + 1, "outcome": "goal_reached", "goal_reached": True,
             "duration": 20.0, "path_length": L, "collisions": int(i < coll_runs),
             "hits": {key: 1} if i < coll_runs else {}, "min_clearance": {}, "side": "Right" if i % 3 else "Left",
             "mse_x": 0.01, "mse_y": 0.004, "mse_theta": 0.02, "du_v": 0.01, "du_w": 0.02, "n_plans": 5,
             "n_rrt_plans": 3, "overrun_share": 0.0, "worst_overrun": "", "died": "", "wall_s": 30.0,
             "run_dir": f"{variant}-{i:02d}"} for i, L in enumerate(lengths)]


def test_report_tables_come_from_the_csv(tmp_path):
    rng = np.random.default_rng(0)
    obj = _rows("rrt", 3.5 + 0.1 * rng.standard_normal(6), 1)
    prrt = _rows("prrt", 3.9 + 0.1 * rng.standard_normal(6), 0, "person1")
    rrt = _rows("rrt", 3.9 + 0.1 * rng.standard_normal(6), 3, "person1")
    for name, rows in (("static_objects", obj), ("person", prrt + rrt)):
        d = tmp_path / name
        d.mkdir()
        er.write_csv(d / "runs.csv", [{**r, "hits": json.dumps(r["hits"]), "min_clearance": "{}"} for r in rows])
        (d / "experiment.json").write_text(json.dumps({"rate": 2.0, "jobs": 2, "wall_s": 10}))
    text = er.build_report(tmp_path)
    L_obj = np.array([r["path_length"] for r in obj])
    assert "| Collisions (ours) | 1 | 0 | 0 |" in text                  # Table 18
    assert f"{L_obj.min():.2f} m (paper 3.36 m)" in text                 # Table 19
    assert f"| μ Length [m] | {L_obj.mean():.2f} (paper 3.57)" in text   # Table 26
    assert "| N Collisions (runs) | 1 (paper 2) | 0 (paper 2) | 3 (paper 4) |" in text
    from scipy.stats import f_oneway
    F = f_oneway(L_obj, [r["path_length"] for r in prrt], [r["path_length"] for r in rrt]).statistic
    assert f"F = {F:.2f}" in text
    # read back as written
    back = er.read_csv(tmp_path / "person" / "runs.csv")
    assert [r["collisions"] for r in back] == [r["collisions"] for r in prrt + rrt]


def test_detector_experiments_get_a_table_per_variant(tmp_path):
    hog = _rows("hog", [3.1, 3.1, 3.2], 2, "person1")
    cnn = _rows("cnn", [3.4, 3.6, 3.5], 0, "person1")
    for r in hog + cnn:
        r["min_clearance"] = {"person1": -0.1 if r["collisions"] else 0.3}
    d = tmp_path / "detectors_person_ahead"
    d.mkdir()
    er.write_csv(d / "runs.csv", [{**r, "hits": json.dumps(r["hits"]), "min_clearance": json.dumps(r["min_clearance"])}
                                  for r in hog + cnn])
    (d / "experiment.json").write_text(json.dumps({"rate": 1.0, "jobs": 2, "wall_s": 10, "description": "ahead"}))
    text = er.build_report(tmp_path)
    assert "## Detectors in the closed loop: `detectors_person_ahead`" in text
    assert "| hog | 3 | 3 | 2 (person) | 3.13 ± 0.06 | 0.03 ± 0.23 |" in text
    assert "| cnn | 3 | 3 | 0 | 3.50 ± 0.10 | 0.30 ± 0.00 |" in text
    from scipy.stats import f_oneway
    F = f_oneway([3.1, 3.1, 3.2], [3.4, 3.6, 3.5]).statistic
    assert f"- One-way ANOVA of the path lengths (runs that reached the goal) (scipy.stats.f_oneway): F = {F:.2f}" in text


def test_predictor_experiments_compare_linear_and_lstm_in_one_batch(tmp_path):
    from pillars.study.experiment import EXPERIMENTS
    for name in ("person", "person_crossing", "person_head_on"):
        exp = EXPERIMENTS[f"predictors_{name}"]
        assert exp.scenario == name and exp.rate == EXPERIMENTS[name].rate
        assert [(v.key, v.overrides["prediction"]) for v in exp.variants] == [
            ("linear", {"active": True, "algo": "linear"}), ("lstm", {"active": True, "algo": "lstm"})]
    rows = _rows("linear", [3.4, 3.5, 3.6], 1, "person1") + _rows("lstm", [3.3, 3.4, 3.5], 0, "person1")
    for r in rows:
        r["min_clearance"] = {"person1": -0.05 if r["collisions"] else 0.2}
    d = tmp_path / "predictors_person"
    d.mkdir()
    er.write_csv(d / "runs.csv", [{**r, "hits": json.dumps(r["hits"]), "min_clearance": json.dumps(r["min_clearance"])}
                                  for r in rows])
    (d / "experiment.json").write_text(json.dumps({"rate": 1.5, "jobs": 2, "wall_s": 10, "description": "p"}))
    text = er.build_report(tmp_path)
    assert "## Predictors in the closed loop: `predictors_person`" in text
    assert "| linear | 3 | 3 | 1 (person) |" in text and "| lstm | 3 | 3 | 0 |" in text
    assert "- One-way ANOVA of the closest clearances (scipy.stats.f_oneway): F = " in text


def test_overruns_come_from_the_loop_counters_of_summary_json():
    loops = {"planning": {"planning": LoopCounters(dt=0.9, ticks=20, overruns=3, worst_lag=0.5)},
             "control": {"control": LoopCounters(dt=0.1, ticks=180, overruns=1, worst_lag=0.06)}}
    share, worst = er.overruns(loops)
    assert share == pytest.approx(4 / 200) and worst == "planning/planning 3/20"
    assert er.overruns({}) == (0.0, "")
    assert er.overruns({"control": {"control": LoopCounters(dt=0.1, ticks=5, overruns=0, worst_lag=0)}}) == (0.0, "")
