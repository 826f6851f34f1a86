"""Metrics, tables and figures of `pillars experiment` (paper §4.2, Tables 15-26, Figures 6-10).

Everything here is computed from the runs' files: truth.json (the simulator's ground truth), run.mcap (what the
pipeline published, recorded by the run's recorder; read as pillars.system.artifacts.RunSeries) and summary.json
(the loops' overrun counters).  Definitions (also in the report):

* Table 15, MSE between planned and estimated states: for every x_v sample while a plan is being followed
  (newest path straight or rrt, younger than control.path_timeout), the planned state is the newest path
  interpolated at the same pipeline time (points carry t after the path's stamp; after its last point the
  last point holds).  The error (x_v - planned) is taken in the planned state's local frame, as the paper's
  MPC does (§4.2.1: x along the path = speed error, y across = lateral error), θ wrapped.  MSE = mean of the
  squared errors over the run [m², rad²]; RMSE is its square root [m, rad].  The paper prints "MSE [m]"; we
  give both, and compare the paper's numbers with both.
* Table 16, rates of the control outputs: mean |Δv| and |Δw| between consecutive control_cmds while driving.
* Collisions (Tables 18, 21, 24, 26): ground-truth contacts (robot footprint circle vs object / person circle)
  counted by the simulator; a table cell is the number of runs in which that body was hit.
* Path length (Tables 19, 22, 25, 26): the distance the robot drove (truth).  Side: at the robot's closest
  approach to object 1 (the first in x) or to the person, "right" if the body was on the robot's left, i.e.
  the robot passed on its right (looking along its direction of travel).
"""
from __future__ import annotations

import csv
import json
import math
from pathlib import Path

import numpy as np

from common import messages as cm
from common.geometry import wrap
from pillars.system.artifacts import LoopCounters, RunSeries, Truth, body_clearances, closest_approach, truth_bodies

# ---- the paper's numbers (paper.md §4.2) -------------------------------------------------------------------
PAPER = {
    "t15": {"0.25": {"x": 0.026, "y": 0.018, "theta": 0.084}, "0.5": {"x": 0.049, "y": 0.054, "theta": 0.137}},
    "t16": {"0.25": {"v": 0.055, "w": 0.004}, "0.5": {"v": 0.135, "w": 0.004}},
    "t18": [2, 0, 0],
    "t19": {"min": 3.36, "max": 3.88, "mean": 3.52, "side": ("Right", "Left", "Right")},
    "t21": 2, "t22": {"min": 3.48, "max": 4.27, "mean": 3.9, "side": ("Left", "Right", "Right")},
    "t24": 4, "t25": {"min": 3.57, "max": 4.16, "mean": 3.86, "side": ("Left", "Right", "Right")},
    "t26": {"object": (3.57, 0.15, 2), "prrt": (3.9, 0.23, 2), "rrt": (3.86, 0.18, 4)},
}

SPEED_VARIANT = {"0.25": "v025", "0.5": "v050"}     # Table 15/16 column -> no_detections variant

CSV_FIELDS = ("variant", "run", "seed", "outcome", "goal_reached", "duration", "path_length", "collisions",
              "hits", "min_clearance", "side", "final_goal_distance", "no_path_for", "mse_x", "mse_y", "mse_theta",
              "du_v", "du_w", "n_plans", "n_rrt_plans", "n_person_pobj", "overrun_share", "worst_overrun", "died",
              "wall_s", "run_dir")


# ---- per-run metrics ------------------------------------------------------------------------------------------
def _plans(series: RunSeries) -> list[cm.Path]:
    """Plans the robot follows (straight or rrt, at least two points), by stamp."""
    return sorted((p for p in series.path if p.status in ("straight", "rrt") and len(p.points) > 1),
                  key=lambda p: p.header.stamp)


def planned_vs_estimated(series: RunSeries, path_timeout: float = 3.0) -> dict:
    """Table 15 errors (see the module docstring). Returns arrays ex (along), ey (across), eth and their MSE."""
    paths = _plans(series)
    xv = [s for s in series.x_v if s.header.valid]
    ex, ey, eth = [], [], []
    if paths and xv:
        stamps = np.array([p.header.stamp for p in paths])
        points = [np.array([[q.x, q.y, q.theta, q.v, q.t] for q in p.points], dtype=float) for p in paths]
        for s in xv:
            t = s.header.stamp
            k = int(np.searchsorted(stamps, t, side="right")) - 1
            if k < 0 or t - stamps[k] > path_timeout:
                continue
            pts = points[k]
            tau = t - stamps[k]
            px, py = np.interp(tau, pts[:, 4], pts[:, 0]), np.interp(tau, pts[:, 4], pts[:, 1])
            pth = float(np.interp(tau, pts[:, 4], np.unwrap(pts[:, 2])))
            dx, dy = s.x - px, s.y - py
            c, sn = math.cos(pth), math.sin(pth)
            ex.append(c * dx + sn * dy)
            ey.append(-sn * dx + c * dy)
            eth.append(wrap(s.theta - pth))
    ex, ey, eth = np.array(ex), np.array(ey), np.array(eth)

    def mse(e):
        return float(np.mean(e ** 2)) if len(e) else float("nan")
    return {"ex": ex, "ey": ey, "eth": eth, "mse_x": mse(ex), "mse_y": mse(ey), "mse_theta": mse(eth)}


def control_rates(series: RunSeries) -> tuple[float, float]:
    cmds = sorted((c for c in series.control_cmds if c.status == "ok"), key=lambda c: c.header.stamp)
    if len(cmds) < 2:
        return float("nan"), float("nan")
    v = np.array([c.v for c in cmds])
    w = np.array([c.w for c in cmds])
    return float(np.mean(np.abs(np.diff(v)))), float(np.mean(np.abs(np.diff(w))))


def _side(truth: Truth, bx, by) -> str:
    """The side the robot passed body (bx, by) on, at its closest approach (see the module docstring)."""
    _, i = closest_approach(truth, bx, by)
    if i < 0:
        return ""
    tr = truth.trace
    px, py = (float(np.asarray(c, float)[i]) if np.ndim(c) else float(c) for c in (bx, by))
    cross = math.cos(tr.theta[i]) * (py - tr.y[i]) - math.sin(tr.theta[i]) * (px - tr.x[i])
    return "Right" if cross > 0 else "Left"


def run_metrics(truth: Truth, series: RunSeries, path_timeout: float = 3.0) -> dict:
    """One row of runs.csv from a run's truth and series.  outcome / goal_reached here are the simulator's;
    pillars.study.experiment.run_one replaces outcome with the run's (summary.json: collisions -> failed,
    blocked)."""
    hits: dict[str, int] = {}
    for c in truth.collisions:
        key = f"{c.kind}{c.index + 1}"
        hits[key] = hits.get(key, 0) + 1
    bl = truth_bodies(truth)
    # object 1 = the first object in x (paper Table 18), else the first person
    objs = sorted([b for b in bl if b[0] == "object"], key=lambda b: b[2])
    first = objs[0] if objs else next((b for b in bl if b[0] == "person"), None)
    side = _side(truth, first[2], first[3]) if first is not None else ""
    e = planned_vs_estimated(series, path_timeout)
    du_v, du_w = control_rates(series)
    plans = series.path
    return {
        "seed": truth.seed, "outcome": truth.outcome, "goal_reached": truth.outcome == "goal_reached",
        "duration": truth.driving_time(), "path_length": truth.path_length,
        "collisions": len(truth.collisions), "hits": json.dumps(hits, sort_keys=True),
        "min_clearance": json.dumps(body_clearances(truth), sort_keys=True), "side": side,
        "final_goal_distance": truth.final_goal_distance,
        "mse_x": e["mse_x"], "mse_y": e["mse_y"], "mse_theta": e["mse_theta"], "du_v": du_v, "du_w": du_w,
        "n_plans": sum(1 for p in plans if p.status in ("straight", "rrt")),
        "n_rrt_plans": sum(1 for p in plans if p.status == "rrt"),
        # p_obj messages with at least one person (did the detector see the person at all?)
        "n_person_pobj": sum(1 for p in series.p_obj if any(o.label == "person" for o in p.objects)),
    }


def overruns(loops: dict[str, dict[str, LoopCounters]]) -> tuple[float, str]:
    """Share of all Rate-loop ticks of the run that overran their dt, and the loop with the largest share
    ("process/loop overruns/ticks"), from summary.json's loops (RunSummary.loops)."""
    flat = {f"{p}/{name}": lp for p, ls in loops.items() for name, lp in ls.items()}
    n = sum(lp.ticks for lp in flat.values())
    if not n:
        return 0.0, ""
    worst = max(flat, key=lambda k: flat[k].overruns / max(1, flat[k].ticks))
    share = sum(lp.overruns for lp in flat.values()) / n
    return share, (f"{worst} {flat[worst].overruns}/{flat[worst].ticks}" if flat[worst].overruns else "")


# ---- CSV ------------------------------------------------------------------------------------------------------
def write_csv(path: Path, rows: list[dict]) -> None:
    with open(path, "w", newline="") as f:
        w = csv.DictWriter(f, fieldnames=CSV_FIELDS, extrasaction="ignore")
        w.writeheader()
        for r in rows:
            w.writerow(r)


def read_csv(path: Path) -> list[dict]:
    rows = []
    with open(path, newline="") as f:
        for r in csv.DictReader(f):
            for k in ("duration", "path_length", "final_goal_distance", "no_path_for", "mse_x", "mse_y", "mse_theta",
                      "du_v", "du_w", "overrun_share", "wall_s"):
                r[k] = float(r[k]) if r.get(k) not in (None, "") else float("nan")
            for k in ("run", "seed", "collisions", "n_plans", "n_rrt_plans", "n_person_pobj"):
                r[k] = int(r[k]) if r.get(k) not in (None, "") else 0
            r["goal_reached"] = r.get("goal_reached") in ("True", "true", "1")
            r["hits"] = json.loads(r.get("hits") or "{}")
            r["min_clearance"] = json.loads(r.get("min_clearance") or "{}")
            rows.append(r)
    return rows


# ---- tables ---------------------------------------------------------------------------------------------------
def _f(x, nd=3):
    return "–" if x is None or (isinstance(x, float) and math.isnan(x)) else f"{x:.{nd}f}"


def _ms(vals, nd=3):
    v = np.asarray([x for x in vals if not math.isnan(x)], dtype=float)
    if not len(v):
        return "–"
    return f"{v.mean():.{nd}f} ± {v.std(ddof=1) if len(v) > 1 else 0.0:.{nd}f}"


def hit_runs(rows: list[dict], key: str) -> int:
    """Number of runs in which body `key` (e.g. object1, person1) was hit at least once."""
    return sum(1 for r in rows if r["hits"].get(key, 0) > 0)


def completed(rows: list[dict]) -> list[dict]:
    """Runs that reached the goal: path lengths (Tables 19, 22, 25, 26) are those of driven-through runs, as in
    the paper; a run that stopped on the way (timeout) is counted apart, not averaged in."""
    return [r for r in rows if r["goal_reached"]]


def length_stats(rows: list[dict]) -> dict:
    rows = completed(rows)
    L = np.array([r["path_length"] for r in rows], dtype=float)
    if not len(L):
        return {}
    i0, i1 = int(np.argmin(L)), int(np.argmax(L))
    sides = [r["side"] for r in rows if r["side"]]
    majority = max(set(sides), key=sides.count) if sides else "–"
    return {"min": L[i0], "max": L[i1], "mean": L.mean(), "std": L.std(ddof=1) if len(L) > 1 else 0.0,
            "side": (rows[i0]["side"] or "–", rows[i1]["side"] or "–", majority),
            "n_right": sides.count("Right"), "n_left": sides.count("Left")}


def table_lengths(title: str, rows: list[dict], paper: dict | None, planner: str) -> list[str]:
    s = length_stats(rows)
    out = [f"**{title}** ({len(rows)} runs, {len(completed(rows))} reached the goal and give the lengths; side: "
           f"{s.get('n_right', 0)} right, {s.get('n_left', 0)} left)", "",
           f"| {planner} | Minimum | Maximum | Average |", "|---|---|---|---|"]
    if s:
        pl = (lambda k: f" (paper {paper[k]:.2f} m)") if paper else (lambda k: "")
        out.append(f"| Length | {s['min']:.2f} m{pl('min')} | {s['max']:.2f} m{pl('max')} | "
                   f"{s['mean']:.2f} m{pl('mean')} |")
        ps = paper["side"] if paper else ("", "", "")
        out.append("| Side | " + " | ".join(f"{a}" + (f" (paper {b})" if b else "")
                                           for a, b in zip(s["side"], ps)) + " |")
    return out + [""]


def table_collisions(title: str, rows: list[dict], keys: list[str], paper: list[int] | None) -> list[str]:
    head = [k.replace("object", "Object ").replace("person", "Person ") for k in keys]
    out = [f"**{title}** ({len(rows)} runs; cell = runs with at least one ground-truth contact)", "",
           "| | " + " | ".join(head) + " |", "|---|" + "---|" * len(keys)]
    out.append("| Collisions (ours) | " + " | ".join(str(hit_runs(rows, k)) for k in keys) + " |")
    if paper is not None:
        out.append("| Collisions (paper) | " + " | ".join(str(p) for p in paper) + " |")
    return out + [""]


def anova(groups: dict[str, list[float]]) -> tuple[float, float] | None:
    from scipy.stats import f_oneway
    g = [np.asarray(v, dtype=float) for v in groups.values() if len(v) >= 2]
    if len(g) < 2 or all(np.ptp(x) == 0 for x in g):
        return None
    res = f_oneway(*g)
    return float(res.statistic), float(res.pvalue)


def build_report(root: Path) -> str:
    """Markdown report of every experiment found under `root` (one folder per experiment with runs.csv)."""
    root = Path(root)
    exps = {p.parent.name: read_csv(p) for p in sorted(root.glob("*/runs.csv"))}
    meta = {p.parent.name: json.loads(p.read_text()) for p in sorted(root.glob("*/experiment.json"))}

    def rows_of(exp, variant):
        return [r for r in exps.get(exp, []) if r["variant"] == variant]

    L = ["# Experiments of paper §4.2 in simulation", "",
         "Generated by `pillars experiment` from the runs' files (runs.csv in each experiment folder, one row per "
         "run; every run folder keeps scenario.yaml, config.yaml, truth.json, run.mcap, summary.json and the logs).", "",
         "Definitions: see `pillars/study/report.py` (module docstring). Collisions are ground truth from the "
         "simulator; path length is the distance the robot drove.", ""]
    for name, m in meta.items():
        rows = exps.get(name, [])
        L.append(f"- `{name}`: {len(rows)} runs, clock rate {m.get('rate')}, {m.get('jobs')} in parallel, "
                 f"batch wall time {m.get('wall_s', 0):.0f} s, goal reached in "
                 f"{sum(r['goal_reached'] for r in rows)}/{len(rows)}, pillar ticks overrunning their dt: "
                 f"median {100 * float(np.median([r['overrun_share'] for r in rows] or [0])):.1f} %, worst "
                 f"{100 * max([r['overrun_share'] for r in rows] or [0]):.1f} %; seeds "
                 f"{min([r['seed'] for r in rows] or [0])}..{max([r['seed'] for r in rows] or [0])}")
    L.append("")

    if "no_detections" in exps:
        L += ["## 4.2.1 No detections (Tables 14-16)", "",
              "Table 14: Prediction off, Mapping off, detector marker (the paper's Minion).", "",
              "**Table 15: MSE between planned and estimated states** (mean ± σ over runs; RMSE = √MSE in brackets)",
              "", "| MSE | v=0.25 m/s (ours) | paper | v=0.5 m/s (ours) | paper |", "|---|---|---|---|---|"]
        for k, unit in (("x", "m²"), ("y", "m²"), ("theta", "rad²")):
            cells = []
            for v in ("0.25", "0.5"):
                rows = rows_of("no_detections", SPEED_VARIANT[v])
                vals = [r[f"mse_{k}"] for r in rows]
                mean = float(np.nanmean(vals)) if vals else float("nan")
                cells += [f"{_ms(vals, 4)} [{unit}] (RMSE {_f(math.sqrt(mean) if mean == mean else mean)})",
                          f"{PAPER['t15'][v][k]}"]
            L.append(f"| {k} | " + " | ".join(cells) + " |")
        L += ["", "**Table 16: rate of control outputs** (mean |Δu| per control step)", "",
              "| Δu | v=0.25 m/s (ours) | paper | v=0.5 m/s (ours) | paper |", "|---|---|---|---|---|"]
        for k, unit in (("v", "m/s"), ("w", "rad/s")):
            cells = []
            for v in ("0.25", "0.5"):
                rows = rows_of("no_detections", SPEED_VARIANT[v])
                cells += [f"{_ms([r[f'du_{k}'] for r in rows], 4)} {unit}", f"{PAPER['t16'][v][k]}"]
            L.append(f"| {k} | " + " | ".join(cells) + " |")
        L += ["", "Figures: `no_detections/fig_v025.png`, `no_detections/fig_v050.png` (Figures 6-7), "
              "`no_detections/traces_*.png` (all runs).", ""]

    if "static_objects" in exps:
        rows = rows_of("static_objects", "rrt")
        L += ["## 4.2.2 Static objects (Tables 17-19)", "",
              "Table 17: Prediction off, Mapping on, detector marker.", ""]
        L += table_collisions("Table 18: collisions per object", rows, ["object1", "object2", "object3"],
                              PAPER["t18"])
        L += table_lengths("Table 19: RRT* path lengths", rows, PAPER["t19"], "RRT*")
        L += ["Figures: `static_objects/fig_rrt.png` (Figures 8-9), `static_objects/traces_rrt.png`.", ""]

    for exp, title in (("person", "4.2.3 Person (Tables 20-25)"),
                       ("person_crossing", "Crossing person (variant of 4.2.3)"),
                       ("person_head_on", "Head-on person (variant of 4.2.3, original code's set-up)")):
        if exp not in exps:
            continue
        paper = exp == "person"
        L += [f"## {title}", "", exps_desc(meta.get(exp, {})), "",
              "Tables 20 / 23: Mapping on, detector: the project's CNN (the paper's OpenPifPaf cannot run here); Prediction on "
              "(PRRT*) / off (RRT*).", ""]
        L += table_collisions("Table 21: person collisions, with Prediction (PRRT*)", rows_of(exp, "prrt"),
                              ["person1"], [PAPER["t21"]] if paper else None)
        L += table_lengths("Table 22: PRRT* path lengths", rows_of(exp, "prrt"), PAPER["t22"] if paper else None,
                           "PRRT*")
        L += table_collisions("Table 24: person collisions, without Prediction (RRT*)", rows_of(exp, "rrt"),
                              ["person1"], [PAPER["t24"]] if paper else None)
        L += table_lengths("Table 25: RRT* path lengths without Prediction", rows_of(exp, "rrt"),
                           PAPER["t25"] if paper else None, "RRT*")
        cl = {v: [r["min_clearance"].get("person1", float("nan")) for r in rows_of(exp, v)] for v in ("prrt", "rrt")}
        seen = {v: [float(r.get("n_person_pobj", 0)) for r in rows_of(exp, v)] for v in ("prrt", "rrt")}
        L += [f"Closest ground-truth clearance robot-person (footprint to body) [m]: PRRT* {_ms(cl['prrt'], 2)}, "
              f"RRT* {_ms(cl['rrt'], 2)}. p_obj messages with the person per run (the detector saw him): PRRT* "
              f"{_ms(seen['prrt'], 1)}, RRT* {_ms(seen['rrt'], 1)}.", "",
              f"Figures: `{exp}/fig_prrt.png`, `{exp}/fig_rrt.png` (Figure 10), `{exp}/traces_*.png`.", ""]
        if not paper:
            L += t26(rows_of("static_objects", "rrt"), rows_of(exp, "prrt"), rows_of(exp, "rrt"), False, exp)

    if SUITE in exps:
        L += ["## Scenario suite", "", exps_desc(meta.get(SUITE, {})), "",
              "One default configuration for every layout; outcomes as in summary.json (RunSummary: any collision "
              "-> failed; blocked = no path and standing still at the end).", ""]
        L += table_suite(exps[SUITE], meta.get(SUITE, {}).get("expected", {}))

    for exp in [e for e in exps if e.startswith("detectors_")]:
        L += [f"## Detectors in the closed loop: `{exp}`", "", exps_desc(meta.get(exp, {})), ""]
        L += table_variants(exps[exp])

    for exp in [e for e in exps if e.startswith("predictors_")]:
        L += [f"## Predictors in the closed loop: `{exp}`", "", exps_desc(meta.get(exp, {})), "",
              "Prediction on in both; `linear` is constant velocity, `lstm` the model trained on ETH/UCY.", ""]
        L += table_variants(exps[exp])

    if "person" in exps or "static_objects" in exps:
        L += t26(rows_of("static_objects", "rrt"), rows_of("person", "prrt"), rows_of("person", "rrt"), True,
                 "person")
    return "\n".join(L) + "\n"


def table_variants(rows: list[dict]) -> list[str]:
    """Per variant: runs, reached the goal, runs with a collision (per body kind), path length, clearance."""
    out = ["| variant | runs | reached the goal | runs with a collision | path length [m] | closest clearance [m] |",
           "|---|---|---|---|---|---|"]
    variants = list(dict.fromkeys(r["variant"] for r in rows))
    for v in variants:
        vr = [r for r in rows if r["variant"] == v]
        hit = sum(1 for r in vr if r["collisions"] > 0)
        kinds = sorted({k.rstrip("0123456789") for r in vr for k in r["hits"]})
        clear = [min(r["min_clearance"].values()) for r in vr if r["min_clearance"]]
        out.append(f"| {v} | {len(vr)} | {sum(r['goal_reached'] for r in vr)} | {hit}"
                   + (f" ({', '.join(kinds)})" if kinds else "") + f" | {_ms([r['path_length'] for r in completed(vr)], 2)}"
                   f" | {_ms(clear, 2)} |")
    out.append("")
    for what, of in (("path lengths (runs that reached the goal)",
                      lambda vr: [r["path_length"] for r in completed(vr)]),
                     ("closest clearances", lambda vr: [min(r["min_clearance"].values()) for r in vr
                                                        if r["min_clearance"]])):
        a = anova({v: of([r for r in rows if r["variant"] == v]) for v in variants})
        if len(variants) > 1:
            out.append(f"- One-way ANOVA of the {what} (scipy.stats.f_oneway): " + (
                f"F = {a[0]:.2f}, p = {a[1]:.3g} -> means {'differ' if a[1] < 0.05 else 'not distinguishable'} "
                "at 5 %" if a else "not testable (under 2 runs per variant, or the same value in every run)"))
    return out + [""]


# ---- the scenario suite (pillars experiment suite) ----------------------------------------------------------
SUITE = "suite"
EXPECTED_OUTCOME = {"reached": "goal_reached", "blocked": "blocked"}    # a layout's expectation -> the outcome


def run_passed(row: dict, expected: str) -> bool:
    """A suite run passes: no collision, and the outcome the layout expects (goal_reached or blocked)."""
    return row["collisions"] == 0 and row["outcome"] == EXPECTED_OUTCOME[expected]


def suite_verdicts(rows: list[dict], expected: dict[str, str]) -> dict[str, bool]:
    """Layout -> passed: it has runs and every one of them passed (run_passed).  A layout of `expected` without
    runs fails; so does a run of a layout without an expectation."""
    out = {}
    for layout in dict.fromkeys([*expected, *(r["variant"] for r in rows)]):
        lr = [r for r in rows if r["variant"] == layout]
        out[layout] = bool(lr) and layout in expected and all(run_passed(r, expected[layout]) for r in lr)
    return out


def table_suite(rows: list[dict], expected: dict[str, str]) -> list[str]:
    """Per layout: expected outcome, runs, reached the goal, blocked, runs with a collision, closest clearance
    (worst run), distance driven and final distance to the goal (mean ± σ over all runs), passed."""
    verdict = suite_verdicts(rows, expected)
    out = ["| layout | expected | runs | reached | blocked | runs with a collision | min clearance [m] | "
           "path length [m] | goal distance at the end [m] | passed |", "|---|---|---|---|---|---|---|---|---|---|"]
    for layout, ok in verdict.items():
        lr = [r for r in rows if r["variant"] == layout]
        clear = [min(r["min_clearance"].values()) for r in lr if r["min_clearance"]]
        hit = sum(1 for r in lr if r["collisions"] > 0)
        kinds = sorted({k.rstrip("0123456789") for r in lr for k in r["hits"]})
        out.append(f"| {layout} | {expected.get(layout, '?')} | {len(lr)} | {sum(r['goal_reached'] for r in lr)} | "
                   f"{sum(r['outcome'] == 'blocked' for r in lr)} | {hit}" + (f" ({', '.join(kinds)})" if kinds else "")
                   + f" | {_f(min(clear) if clear else None, 2)} | {_ms([r['path_length'] for r in lr], 2)} | "
                   f"{_ms([r['final_goal_distance'] for r in lr], 2)} | {'yes' if ok else '**no**'} |")
    n_ok = sum(verdict.values())
    return out + ["", f"{n_ok}/{len(verdict)} layouts passed (every run: 0 collisions and the expected outcome).", ""]


def exps_desc(m: dict) -> str:
    return m.get("description", "")


def t26(obj, prrt, rrt, with_paper: bool, exp: str) -> list[str]:
    P = PAPER["t26"]
    name = "Table 26: comparison" if with_paper else f"Table 26 equivalent for `{exp}`"
    L = [f"## {name}", "", "| Evaluation | RRT* (Object) | PRRT* (Person) | RRT* (Person) |", "|---|---|---|---|"]

    def cell(rows, k, fmt):
        if not rows:
            return "–"
        L_ = np.array([r["path_length"] for r in completed(rows)] or [float("nan")], dtype=float)
        val = {"mu": L_.mean(), "sd": L_.std(ddof=1) if len(L_) > 1 else 0.0,
               "n": sum(1 for r in rows if r["collisions"] > 0)}[k]
        return fmt(val)
    idx = {"mu": 0, "sd": 1, "n": 2}
    for k, label, fmt in (("mu", "μ Length [m]", lambda v: f"{v:.2f}"), ("sd", "σ Length [m]", lambda v: f"{v:.2f}"),
                          ("n", "N Collisions (runs)", lambda v: f"{v:d}")):
        cells = []
        for rows, key in ((obj, "object"), (prrt, "prrt"), (rrt, "rrt")):
            c = cell(rows, k, fmt)
            if with_paper:
                pv = P[key][idx[k]]
                c += f" (paper {pv if k == 'n' else f'{pv:.2f}'})"
            cells.append(c)
        L.append(f"| {label} | " + " | ".join(cells) + " |")
    L.append(f"| Runs (reached the goal) | {len(obj)} ({len(completed(obj))}) | {len(prrt)} ({len(completed(prrt))}) "
             f"| {len(rrt)} ({len(completed(rrt))}) |")
    L.append("")
    lens = {k: [r["path_length"] for r in completed(v)] for k, v in (("object", obj), ("prrt", prrt), ("rrt", rrt))}
    a3 = anova(lens)
    a2 = anova({k: lens[k] for k in ("prrt", "rrt")})
    L.append("One-way ANOVA of the path lengths (scipy.stats.f_oneway), as in §4.2.3:")
    L.append("")
    L.append("- all three groups: " + (f"F = {a3[0]:.2f}, p = {a3[1]:.3g}" if a3 else "not enough runs"))
    L.append("- PRRT* (Person) vs RRT* (Person): " + (
        f"F = {a2[0]:.2f}, p = {a2[1]:.3g} -> means {'differ' if a2[1] < 0.05 else 'not distinguishable'} at 5 %"
        if a2 else "not enough runs"))
    L.append("")
    return L
