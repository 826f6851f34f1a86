"""`pillars experiment NAME --runs 20`: the paper's §4.2 experiments, repeated with seeds, on the simulated Loomo.

Every run goes through the whole process pipeline (`pillars.system.run.run_scenario`: router, simulated Loomo, gateway,
pillars; Zenoh and the socket protocol, nothing bypassed).  Run i of a batch has seed seed0 + i: it seeds the
simulator's noise (scenario.seed) and the planner's sampling (planning.seed); the same seeds are used for every
variant, so PRRT* and RRT* meet the same noise.  A run folder keeps scenario.yaml and config.yaml exactly as run:
`pillars run RUN/scenario.yaml --config RUN/config.yaml` repeats it (the noise sequences are identical; the
processes' scheduling is not, so a repeat is close, not bit-identical).

Runs go `--jobs` at a time, each at clock rate `--rate` (pipeline time runs rate x wall time, see README
"Time and the simulation clock").  Honesty check: every pillar's Rate loop logs how many ticks overran their dt;
runs.csv has the share per run and the report prints the median and worst, so a batch run too fast shows.

Output (--out, default experiments/): OUT/NAME/runs.csv (one row per run), OUT/NAME/experiment.json, OUT/NAME/
<variant>-<i>/ (run folders), OUT/NAME/fig_*.png and traces_*.png, and OUT/report.md with the tables of every
experiment found under OUT beside the paper's.

`pillars experiment suite` runs every layout of scenarios/suite/ (one world each, no `config:`: the one default
configuration) as a variant of its own, N seeds each, and checks each against its expected outcome
(SUITE_EXPECTED: reached or blocked); it exits 1 if any layout has a run with a collision or another outcome.
"""
from __future__ import annotations

import json
import logging
import threading
import time
from concurrent.futures import ThreadPoolExecutor, as_completed
from dataclasses import dataclass, field
from pathlib import Path
from typing import Literal

from common.config import ConfigError
from pillars.study import report as er
from services.loomo_sim.scenario import SCENARIO_DIR

log = logging.getLogger("pillars.experiment")


@dataclass(frozen=True)
class Variant:
    key: str                       # run folder prefix and CSV "variant"
    label: str
    overrides: dict = field(default_factory=dict)   # pipeline configuration overrides
    scenario: str = ""             # the variant's own world (scenario file); "" = the experiment's scenario


@dataclass(frozen=True)
class Experiment:
    name: str
    scenario: str                  # scenario file name in scenarios/
    variants: tuple[Variant, ...]
    rate: float                    # default clock rate (measured: no pillar overruns its dt at this rate, 2 jobs)
    jobs: int = 2
    description: str = ""


PERSON_VARIANTS = (Variant("prrt", "PRRT* (Prediction on)", {"prediction": {"active": True}}),
                   Variant("rrt", "RRT* (Prediction off)", {"prediction": {"active": False}}))

# Issue 10's closed loop: the same world with the classical person detector and with the learned one.
DETECTOR_VARIANTS = (Variant("hog", "colour markers + HOG persons", {"perception": {"algo": "marker+hog"}}),
                     Variant("cnn", "CNN (markers and persons)", {"perception": {"algo": "cnn"}}))

# Issue 14's closed loop: the same person worlds with Prediction on, constant velocity against the learned model.
PREDICTOR_VARIANTS = (Variant("linear", "PRRT*, constant-velocity prediction", {"prediction": {"active": True,
                                                                                              "algo": "linear"}}),
                      Variant("lstm", "PRRT*, LSTM prediction (ETH/UCY)", {"prediction": {"active": True,
                                                                                         "algo": "lstm"}}))

# Issue 11's scenario suite: worlds only (no `config:`), each with the outcome it must end with: "reached" (the
# goal, no collision) or "blocked" (no way to the goal exists inside the work area, or the robot may not move at all:
# the lock-step app holds it inside its ultrasonic stop; the robot stops, no collision).
# Each layout's description says the same in words; a test keeps this table and the folder in step.
SUITE_DIR = SCENARIO_DIR / "suite"
SUITE_LAYOUTS = sorted(SUITE_DIR.glob("*.yaml"))
Expectation = Literal["reached", "blocked"]
SUITE_EXPECTED: dict[str, Expectation] = {
    "small_markers": "reached",
    "large_objects": "reached",
    "mixed_sizes": "blocked",             # starts inside the lock-step app's ultrasonic stop: held for good
    "mixed_sizes_clear": "reached",
    "cluster_pair": "reached",
    "cluster_row": "reached",
    "wall_gap": "reached",
    "wall_closed": "blocked",
    "goal_enclosed": "blocked",
    "narrow_passage": "reached",
    "goal_behind": "reached",
    "goal_by_obstacle": "reached",
    "goal_before_pole": "reached",
    "gap_two_sizes": "reached",
    "cross_left": "reached",
    "cross_right": "reached",
    "cross_right_fast": "reached",
    "front_diagonal": "reached",
    "ahead_slow": "reached",
    "towards": "reached",
    "towards_fast": "reached",
    "two_persons": "reached",
    "walker_and_markers": "reached",      # written after the rest, as a layout nothing was tuned on
}


def suite_expected(layouts: list[str] | None = None) -> dict[str, Expectation]:
    """The expectation of every layout of scenarios/suite/ (or of `layouts`), after checking that each layout
    file loads, has no `config:` section and has an expectation, and that every expectation has its file;
    ConfigError names what is wrong."""
    import yaml

    from services.loomo_sim.scenario import load_scenario
    files = {p.stem: p for p in SUITE_LAYOUTS}
    problems = [f"{SUITE_DIR / (n + '.yaml')}: listed in SUITE_EXPECTED but missing" for n in SUITE_EXPECTED
                if n not in files and (not layouts or n in layouts)]
    for name, path in files.items():
        if layouts and name not in layouts:
            continue
        load_scenario(path)                      # ConfigError names the file and the field
        if "config" in (yaml.safe_load(path.read_text()) or {}):
            problems.append(f"{path}: has a config: section (a suite layout describes the world only)")
        if name not in SUITE_EXPECTED:
            problems.append(f"{path}: no expected outcome in pillars/study/experiment.py SUITE_EXPECTED")
    if problems:
        raise ConfigError("scenario suite:\n  " + "\n  ".join(problems))
    return {n: SUITE_EXPECTED[n] for n in files if not layouts or n in layouts}


EXP_TEXT = {
    "person": "Paper §4.2.3, Tables 20-25: one person from (1.0, 0.2) towards (5.0, 1.0) at 0.25 m/s.",
    "person_crossing": "Crossing person (2.8, -0.2) -> (0.2, 1.3) at 0.25 m/s, diagonally across the path from the "
                       "front right.",
    "person_head_on": "Head-on person (3.63, 1.21) -> (0, 0) through the goal at 0.25 m/s (the original code's notes).",
}
EXPERIMENTS: dict[str, Experiment] = {e.name: e for e in (
    Experiment("no_detections", "no_detections",
               (Variant("v025", "v = 0.25 m/s", {"planning": {"speed": 0.25}}),
                Variant("v050", "v = 0.5 m/s", {"planning": {"speed": 0.5}})), rate=2.0,
               description="Paper §4.2.1, Tables 14-16: no obstacles, goal (3, 1) needs a heading change."),
    Experiment("static_objects", "static_objects",
               (Variant("rrt", "RRT* (Object)", {"prediction": {"active": False}}),), rate=2.0,     # as the paper
               description="Paper §4.2.2, Tables 17-19: three markers on the straight path (Figure 8)."),
    Experiment("person", "person", PERSON_VARIANTS, rate=1.5,
               description=EXP_TEXT["person"]),
    Experiment("person_crossing", "person_crossing", PERSON_VARIANTS, rate=1.0,
               description=EXP_TEXT["person_crossing"]),
    Experiment("person_head_on", "person_head_on", PERSON_VARIANTS, rate=1.0,
               description=EXP_TEXT["person_head_on"]),
    *(Experiment(f"detectors_{name}", name, DETECTOR_VARIANTS, rate=1.0, description=text) for name, text in (
        ("static_objects", "Paper 4.2.2's markers, colour detector vs CNN."),
        ("person_cross_left", "A person crossing at right angles from the left (enters the view at its edge)."),
        ("person_cross_right", "A person crossing at right angles from the right (enters the view at its edge)."),
        ("person_ahead", "A person walking ahead of the robot, slower than it (near, cut by the image edges)."),
        ("person_at_edge", "A person standing at the edge of the camera's view beside the path."))),
    *(Experiment(f"predictors_{name}", name, PREDICTOR_VARIANTS, rate=rate, description=EXP_TEXT[name])
      for name, rate in (("person", 1.5), ("person_crossing", 1.0), ("person_head_on", 1.0))),
    Experiment("suite", "", tuple(Variant(p.stem, p.stem, scenario=str(p)) for p in SUITE_LAYOUTS), rate=1.0,
               description="Issue 11's scenario suite (scenarios/suite/): sized objects, clusters, walls with and "
                           "without a gap, a narrow passage, goals behind the robot and beside an obstacle, persons "
                           "from every side at 0.15-1.0 m/s; one default configuration, each layout its own world."),
)}


def run_one(exp: Experiment, variant: Variant, i: int, seed: int, exp_dir: Path, rate: float,
            extra_overrides: dict | None = None, scenario_overrides: dict | None = None) -> dict:
    """One seeded run through the whole pipeline; returns its runs.csv row (the run folder keeps run.mcap)."""
    from common.config import deep_merge
    from pillars.system.run import run_scenario
    run_dir = exp_dir / f"{variant.key}-{i:02d}"
    overrides = deep_merge(deep_merge(variant.overrides, {"planning": {"seed": seed}}), extra_overrides or {})
    t0 = time.monotonic()
    row = {"variant": variant.key, "run": i, "seed": seed, "run_dir": str(run_dir.relative_to(exp_dir))}
    try:
        res = run_scenario(variant.scenario or exp.scenario, run_dir, rate=rate, overrides=overrides,
                           scenario_overrides=deep_merge({"seed": seed}, scenario_overrides or {}))
    except Exception as e:          # one broken run must not lose the batch; it shows as "failed"
        log.error("run %s-%02d failed: %s", variant.key, i, e)
        row.update(outcome="failed", died=str(e)[:200], wall_s=time.monotonic() - t0)
        return row
    from pillars.system.artifacts import load_summary
    if res.truth:
        from common.config import load_config
        cfg = load_config(run_dir / "config.yaml")
        row.update(er.run_metrics(res.truth, res.series, cfg.control.path_timeout))
    # the run's outcome, not the simulator's: a collision makes it failed, no path at the end blocked
    row.update(outcome=res.outcome, no_path_for=res.no_path_for)
    share, worst = er.overruns(load_summary(run_dir).loops)
    row.update(overrun_share=round(share, 4), worst_overrun=worst, died=" ".join(res.died),
               wall_s=round(time.monotonic() - t0, 1))
    return row


def run_experiment(name: str, runs: int = 20, out: Path | str = "experiments", rate: float | None = None,
                   jobs: int | None = None, seed0: int = 1, variants: list[str] | None = None,
                   overrides: dict | None = None, scenario_overrides: dict | None = None, progress: bool = True,
                   figures: bool = True) -> Path:
    """Run the batch of experiment `name`, write its CSV, figures and the report; returns the report path."""
    exp = EXPERIMENTS[name]
    rate = rate or exp.rate
    jobs = max(1, jobs or exp.jobs)
    chosen = [v for v in exp.variants if not variants or v.key in variants]
    if not chosen:
        raise ConfigError(f"experiment {name}: no variant to run (variants: {', '.join(v.key for v in exp.variants)}"
                          f"{'; scenarios/suite/ has no layouts' if name == er.SUITE and not exp.variants else ''})")
    expected = suite_expected([v.key for v in chosen]) if name == er.SUITE else None
    out = Path(out)
    exp_dir = out / name
    exp_dir.mkdir(parents=True, exist_ok=True)
    tasks = [(v, i, seed0 + i) for v in chosen for i in range(runs)]
    rows: list[dict] = []
    t_start = time.monotonic()
    bar = None
    if progress:
        from tqdm import tqdm
        bar = tqdm(total=len(tasks), desc=f"{name} ({len(chosen)}x{runs} runs, rate {rate:g}, {jobs} jobs)",
                   unit="run")
    lock = threading.Lock()
    with ThreadPoolExecutor(max_workers=jobs) as pool:
        futs = [pool.submit(run_one, exp, v, i, s, exp_dir, rate, overrides, scenario_overrides) for v, i, s in tasks]
        for f in as_completed(futs):
            row = f.result()
            with lock:
                rows.append(row)
                if bar:
                    bar.set_postfix_str(f"{row['variant']}-{row['run']:02d} {row.get('outcome')} "
                                        f"coll {row.get('collisions', '?')}")
                    bar.update(1)
    if bar:
        bar.close()
    wall = time.monotonic() - t_start
    rows.sort(key=lambda r: (r["variant"], r["run"]))
    er.write_csv(exp_dir / "runs.csv", rows)
    (exp_dir / "experiment.json").write_text(json.dumps({
        "name": name, "scenario": exp.scenario, "description": exp.description, "runs": runs, "rate": rate,
        "jobs": jobs, "seed0": seed0, "variants": [v.key for v in chosen], "wall_s": round(wall, 1),
        "overrides": overrides or {}, "scenario_overrides": scenario_overrides or {},
        **({"expected": expected} if expected is not None else {})}, indent=2))
    if figures:
        write_figures(exp, exp_dir, chosen, rows)
    report = out / "report.md"
    report.write_text(er.build_report(out))
    return report


def write_figures(exp: Experiment, exp_dir: Path, chosen, rows: list[dict]) -> None:
    """Per variant: the median-length run in the manner of Figures 6-10, and all traces together."""
    from common.config import load_config
    from pillars.study.figures import figure_traces, plot_run
    from pillars.system.artifacts import load_series, load_truth
    for v in chosen:
        vr = [r for r in rows if r["variant"] == v.key and (exp_dir / r["run_dir"] / "truth.json").exists()]
        if not vr:
            continue
        cfg = load_config(exp_dir / vr[0]["run_dir"] / "config.yaml")
        area = cfg.planning.work_area
        # the figure shows a run with a collision if there is one (what went wrong), else the median length
        hit = [r for r in vr if r.get("collisions", 0)]
        pick = hit[0] if hit else sorted(vr, key=lambda r: r.get("path_length", 0))[len(vr) // 2]
        run = exp_dir / pick["run_dir"]
        plot_run(exp_dir / f"fig_{v.key}.png", load_truth(run), load_series(run), area, f"{exp.name} {v.label}")
        figure_traces(exp_dir / f"traces_{v.key}.png", [exp_dir / r["run_dir"] for r in vr], area,
                         f"{exp.name} {v.label}")


def _parse_set(items: list[str]) -> dict:
    import yaml

    from common.config import deep_merge
    out: dict = {}
    for it in items or []:
        key, _, val = it.partition("=")
        if not key or not _:
            raise SystemExit(f"--set expects KEY=VALUE, got {it!r}")
        d: dict = {}
        cur = d
        parts = key.split(".")
        for p in parts[:-1]:
            cur = cur.setdefault(p, {})
        cur[parts[-1]] = yaml.safe_load(val)
        out = deep_merge(out, d)
    return out


def _cmd(a) -> int:
    from common.runtime import setup_logging
    setup_logging("WARNING")
    if a.report_only:
        p = Path(a.out) / "report.md"
        p.write_text(er.build_report(Path(a.out)))
        print(p)
        return 0
    names = list(EXPERIMENTS) if a.name == "all" else [a.name]
    failed = False
    for n in names:
        report = run_experiment(n, a.runs, a.out, a.rate, a.jobs, a.seed, a.variant or None, _parse_set(a.set),
                                _parse_set(a.scenario_set) or None)
        print(f"{n}: {Path(a.out) / n / 'runs.csv'}; report {report}")
        if n == er.SUITE:
            failed |= not print_suite(Path(a.out) / n)
    return 1 if failed else 0


def print_suite(exp_dir: Path) -> bool:
    """Print the suite's table from its runs.csv; True if every layout passed."""
    rows = er.read_csv(exp_dir / "runs.csv")
    expected = json.loads((exp_dir / "experiment.json").read_text()).get("expected", {})
    print("\n".join(er.table_suite(rows, expected)))
    return all(er.suite_verdicts(rows, expected).values())


def register(sub) -> None:
    p = sub.add_parser("experiment", help="repeat a paper §4.2 experiment with seeds and report Tables 15-26; "
                                          "`suite`: every layout of scenarios/suite/ (exit 1 if one fails)")
    p.add_argument("name", choices=[*EXPERIMENTS, "all"])
    p.add_argument("--runs", type=int, default=20, help="runs per variant (paper: 20)")
    p.add_argument("--out", default="experiments", help="report folder (default experiments/)")
    p.add_argument("--rate", type=float, help="clock speed-up (default: the experiment's measured honest rate)")
    p.add_argument("--jobs", type=int, help="runs in parallel (default 2: the machine's cores)")
    p.add_argument("--seed", type=int, default=1, help="seed of run 0; run i has seed + i")
    p.add_argument("--variant", action="append", help="only this variant (repeatable), e.g. prrt")
    p.add_argument("--set", action="append", metavar="KEY=VALUE",
                   help="pipeline configuration override, e.g. planning.algo=straight")
    p.add_argument("--scenario-set", action="append", metavar="KEY=VALUE",
                   help="scenario override, e.g. noise.p_spurious=0")
    p.add_argument("--report-only", action="store_true", help="rebuild OUT/report.md from the runs already there")
    p.set_defaults(fn=_cmd)
