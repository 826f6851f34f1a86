"""`pillars experiment` end to end through every process (reduced batches): the report is produced and its numbers
come from the runs, e.g. a planner forced to drive straight through the markers must count the collisions."""
import csv
import json

import pytest

from pillars.study.experiment import run_experiment

pytestmark = pytest.mark.integration


def test_forced_straight_planner_collides_and_the_report_counts_it(tmp_path):
    """A blind perception (no box is ever large enough) and the straight-line planner: the pipeline believes the
    way is free and drives through the markers; the simulator's ground truth must count it."""
    # the colour detector with a box-size floor nothing reaches: no detection, so neither the planner nor the
    # safety supervisor knows of any marker
    # the stream robot: the lock-step app's ultrasonic stop would halt the blind robot short of the marker
    blind_straight = {"planning": {"algo": "straight"}, "perception": {"algo": "marker", "min_box_area_px": 10_000_000},
                      "robot": {"app_loop": "stream"}}
    # 45 s: with the look-around and a slow start on a loaded CI machine, 30 s once ended before the blind
    # robot reached the first marker (0 collisions, the assertion below failed)
    report = run_experiment("static_objects", runs=2, out=tmp_path, rate=2.0, jobs=2, progress=False,
                            overrides=blind_straight, scenario_overrides={"duration_max": 45.0})
    rows = list(csv.DictReader(open(tmp_path / "static_objects" / "runs.csv")))
    assert len(rows) == 2
    for r in rows:
        truth = json.loads((tmp_path / "static_objects" / r["run_dir"] / "truth.json").read_text())
        assert int(r["collisions"]) == len(truth["collisions"]) > 0
        assert json.loads(r["hits"]).get("object1", 0) >= 1          # object 1 lies on the straight line
        run = tmp_path / "static_objects" / r["run_dir"]
        assert (run / "run.mcap").stat().st_size > 10_000 and not (run / "series.json").exists()
        summary = json.loads((run / "summary.json").read_text())
        assert summary["loops"]["planning"]["planning"]["ticks"] > 10 and summary["recording"] == "run.mcap"
    text = report.read_text()
    assert "| Collisions (ours) | 2 |" in text
    assert "Table 26" in text and "(paper 2)" in text
    assert (tmp_path / "static_objects" / "fig_rrt.png").stat().st_size > 20_000
    assert (tmp_path / "static_objects" / "traces_rrt.png").stat().st_size > 10_000


def test_no_detections_both_speeds_give_table_15_and_16(tmp_path):
    report = run_experiment("no_detections", runs=1, out=tmp_path, rate=2.0, jobs=2, progress=False)
    rows = {r["variant"]: r for r in csv.DictReader(open(tmp_path / "no_detections" / "runs.csv"))}
    assert set(rows) == {"v025", "v050"}
    for r in rows.values():
        assert r["outcome"] == "goal_reached" and int(r["collisions"]) == 0
        assert 0.0 <= float(r["mse_y"]) < 0.05 and 0.0 < float(r["du_v"]) < 0.2
        assert float(r["overrun_share"]) < 0.05
    # the faster run takes less time
    assert float(rows["v050"]["duration"]) < float(rows["v025"]["duration"])
    text = report.read_text()
    assert "Table 15" in text and "Table 16" in text
    assert (tmp_path / "no_detections" / "fig_v050.png").exists()
