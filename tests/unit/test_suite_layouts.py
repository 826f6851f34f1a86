"""Issue 11's scenario suite (scenarios/suite/): worlds only, at least 15, covering the issue's list; the
`suite` experiment runs every one and judges each against its expected outcome."""
import json

import pytest
import yaml

from common.config import ConfigError
from pillars.cli import build_parser
from pillars.study import experiment as ex
from pillars.study import report as er
from services.loomo_sim.scenario import load_scenario

LAYOUTS = {p.stem: p for p in ex.SUITE_LAYOUTS}


def test_at_least_15_layouts_each_a_world_without_config():
    assert len(LAYOUTS) >= 15
    for name, path in LAYOUTS.items():
        raw = yaml.safe_load(path.read_text())
        assert "config" not in raw, f"{path}: a suite layout describes the world only"
        scn = load_scenario(path)
        assert scn.name == name, f"{path}: name {scn.name!r} is not the file's"
        assert scn.config == {}
        # the description says what it tests and what it must end with, the same as SUITE_EXPECTED
        assert f"Expected: {ex.SUITE_EXPECTED[name]}" in scn.description, path


def test_every_layout_has_an_expectation_and_every_expectation_a_layout():
    assert set(ex.SUITE_EXPECTED) == set(LAYOUTS)
    assert ex.suite_expected() == ex.SUITE_EXPECTED
    assert {"reached", "blocked"} <= set(ex.SUITE_EXPECTED.values())


def test_the_suite_covers_the_issues_list():
    scn = {n: load_scenario(p) for n, p in LAYOUTS.items()}
    radii = [o.radius for s in scn.values() for o in s.objects]
    assert min(radii) <= 0.08 and max(radii) >= 0.4
    speeds = [p.speed for s in scn.values() for p in s.persons]
    assert min(speeds) <= 0.2 and max(speeds) >= 1.0
    assert any(len(s.persons) >= 2 for s in scn.values())
    assert any(s.goal[0] < 0 for s in scn.values())                           # goal behind the robot
    blocked = [n for n, e in ex.SUITE_EXPECTED.items() if e == "blocked"]
    assert "wall_closed" in blocked and ex.SUITE_EXPECTED["wall_gap"] == "reached"

    def touching(s):
        return any(abs(((a.x - b.x) ** 2 + (a.y - b.y) ** 2) ** 0.5 - a.radius - b.radius) < 0.03
                   for i, a in enumerate(s.objects) for b in s.objects[i + 1:])
    assert sum(touching(s) for s in scn.values()) >= 3                       # clusters and walls


def test_the_suite_experiment_is_registered_with_one_variant_per_layout():
    exp = ex.EXPERIMENTS["suite"]
    assert [v.key for v in exp.variants] == sorted(LAYOUTS)
    assert all(v.overrides == {} and v.scenario.endswith(f"suite/{v.key}.yaml") for v in exp.variants)
    args = build_parser().parse_args(["experiment", "suite", "--runs", "5"])
    assert args.name == "suite" and args.runs == 5 and callable(args.fn)


def test_a_layout_with_config_or_without_expectation_is_refused(tmp_path, monkeypatch):
    good = tmp_path / "wall_gap.yaml"
    good.write_text("name: wall_gap\nobjects: [{x: 1.0, y: 0.0}]\n")
    tuned = tmp_path / "tuned.yaml"
    tuned.write_text("name: tuned\nconfig: {prediction: {active: true}}\n")
    monkeypatch.setattr(ex, "SUITE_LAYOUTS", [good, tuned])
    with pytest.raises(ConfigError) as e:
        ex.suite_expected()
    text = str(e.value)
    assert "tuned.yaml: has a config: section" in text and "tuned.yaml: no expected outcome" in text
    assert "wall_closed.yaml: listed in SUITE_EXPECTED but missing" in text
    assert ex.suite_expected(["wall_gap"]) == {"wall_gap": "reached"}   # a selection checks only its layouts...
    monkeypatch.setattr(ex, "SUITE_EXPECTED", {"wall_gap": "reached"})
    assert ex.suite_expected(["wall_gap"]) == {"wall_gap": "reached"}


def _row(layout, run, outcome, collisions=0, goal_reached=None, clearance=0.3, length=3.4, goal_distance=0.05):
    return {"variant": layout, "run": run, "seed": run + 1, "outcome": outcome, "collisions": collisions,
            "goal_reached": outcome == "goal_reached" if goal_reached is None else goal_reached,
            "hits": {"object1": collisions} if collisions else {}, "min_clearance": {"object1": clearance},
            "path_length": length, "final_goal_distance": goal_distance}


def test_suite_verdicts_and_table():
    expected = {"wall_gap": "reached", "wall_closed": "blocked", "cluster_row": "reached", "towards": "reached"}
    rows = [_row("wall_gap", 0, "goal_reached"), _row("wall_gap", 1, "goal_reached"),
            _row("wall_closed", 0, "blocked", length=1.1, goal_distance=2.0),
            _row("cluster_row", 0, "goal_reached"),
            _row("cluster_row", 1, "failed", collisions=1, goal_reached=True, clearance=-0.05)]
    v = er.suite_verdicts(rows, expected)
    assert v == {"wall_gap": True, "wall_closed": True, "cluster_row": False, "towards": False}   # towards: no runs
    # reaching the goal of a layout that should be blocked is a failure too (the robot found a way that isn't)
    assert not er.suite_verdicts([_row("wall_closed", 0, "goal_reached")], expected)["wall_closed"]
    table = "\n".join(er.table_suite(rows, expected))
    assert "| cluster_row | reached | 2 | 2 | 0 | 1 (object) | -0.05 |" in table and "**no**" in table
    assert "| wall_closed | blocked | 1 | 0 | 1 | 0 | 0.30 | 1.10 ± 0.00 | 2.00 ± 0.00 | yes |" in table
    assert "2/4 layouts passed" in table


def test_the_suite_report_and_exit_status_come_from_the_files(tmp_path):
    d = tmp_path / "suite"
    d.mkdir()
    rows = [_row("wall_gap", 0, "goal_reached"), _row("wall_closed", 0, "timeout", length=1.2)]
    er.write_csv(d / "runs.csv", [{**r, "hits": json.dumps(r["hits"]), "min_clearance": json.dumps(r["min_clearance"])}
                                  for r in rows])
    (d / "experiment.json").write_text(json.dumps({"rate": 1.0, "jobs": 2, "wall_s": 10, "description": "suite",
                                                   "expected": {"wall_gap": "reached", "wall_closed": "blocked"}}))
    assert ex.print_suite(d) is False                      # wall_closed timed out instead of ending blocked
    text = er.build_report(tmp_path)
    assert "## Scenario suite" in text and "| wall_gap | reached | 1 | 1 | 0 | 0 |" in text
    rows[1]["outcome"] = "blocked"
    er.write_csv(d / "runs.csv", [{**r, "hits": json.dumps(r["hits"]), "min_clearance": json.dumps(r["min_clearance"])}
                                  for r in rows])
    assert ex.print_suite(d) is True
