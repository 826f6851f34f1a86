"""Figures of runs: one run in the manner of the paper's Figures 6-10 (`plot_run`, drawn by `pillars run` and by
`pillars experiment` for the run it shows) and all runs of a variant together (`figure_traces`)."""
from __future__ import annotations

import math
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
from matplotlib.patches import Circle, Rectangle  # noqa: E402

from pillars.system.artifacts import RunSeries, Truth, load_truth  # noqa: E402

__all__ = ["figure_traces", "plot_run"]


def plot_run(png: Path, truth: Truth, series: RunSeries, work_area, title: str,
             duration: float | None = None, outcome: str | None = None) -> Path:
    """One run: every plan faintly, the first avoiding plan (else the first plan) with the obstacles as the
    planner saw them then (safety circles: solid = detection, dashed = prediction), the robot's pose and the MPC's
    predicted states at that time, the last plan, mapped detections, the true objects and person tracks, the
    robot's ground-truth trace, collisions where they happened and the goal.
    duration: the driving time for the title (default: from the first motion command, Truth.driving_time);
    outcome: the run's outcome for the title (RunSummary.outcome: failed on any collision, blocked, ...; default
    the simulator's own, truth.outcome)."""
    t0 = truth.t0_pipeline
    tr = truth.trace
    fig, ax = plt.subplots(figsize=(8.5, 6.5), dpi=110)
    x0, x1, y0, y1 = work_area
    ax.add_patch(Rectangle((x0, y0), x1 - x0, y1 - y0, fill=False, ls=":", color="0.5", label="work area"))
    for j, p in enumerate(p for p in series.path if len(p.points) > 1):
        ax.plot([q.x for q in p.points], [q.y for q in p.points], color="tab:red", alpha=0.12, lw=0.7,
                label="all plans" if j == 0 else None)
    paths = [p for p in series.path if p.status in ("straight", "rrt") and len(p.points) > 1]
    show = next((p for p in paths if p.status == "rrt"), paths[0] if paths else None)

    def trace_index(t_pipeline: float) -> int:
        return int(np.argmin(np.abs(np.asarray(tr.t) - (t_pipeline - t0))))
    if show is not None:
        stamp = show.header.stamp
        ax.plot([q.x for q in show.points], [q.y for q in show.points], "--", color="tab:red", lw=1.8,
                label=f"planned path ({'PRRT*/RRT*' if show.status == 'rrt' else 'straight'}, t={stamp - t0:.1f} s)")
        for j, o in enumerate(show.obstacles):
            now = o.t == 0
            ax.add_patch(Circle((o.x, o.y), o.radius, fill=False, ls="-" if now else "--", color="tab:blue", lw=1.2,
                                alpha=1.0 if now else 0.6,
                                label="safety circles (solid: detection, dashed: predictions)" if j == 0 else None))
            ax.plot(o.x, o.y, "o" if now else ".", color="tab:blue", ms=4)
        if tr.t:
            k = trace_index(stamp)
            ax.annotate("", xy=(tr.x[k] + 0.25 * math.cos(tr.theta[k]), tr.y[k] + 0.25 * math.sin(tr.theta[k])),
                        xytext=(tr.x[k], tr.y[k]), arrowprops=dict(arrowstyle="->", color="tab:blue", lw=2))
        cmds = [c for c in series.control_cmds if c.predicted and c.header.stamp >= stamp]
        for j, c in enumerate(cmds[:12:2]):
            ax.plot([s.x for s in c.predicted], [s.y for s in c.predicted], ".", color="tab:cyan", ms=4,
                    label="MPC predicted states" if j == 0 else None)
    if paths and paths[-1] is not show:
        last = paths[-1]
        ax.plot([q.x for q in last.points], [q.y for q in last.points], ":", color="tab:red", lw=1.2,
                label=f"last plan ({last.status})")
    mapped = [(o.x, o.y) for mm in series.map_obj[::5] for o in mm.objects]
    if mapped:
        a = np.asarray(mapped)
        ax.plot(a[:, 0], a[:, 1], "x", color="darkgreen", ms=3, alpha=0.4, label="mapped detections")
    for i, o in enumerate(truth.objects):
        ax.add_patch(Circle((o.x, o.y), o.radius, color="tab:green", alpha=0.8,
                            label="objects (truth)" if i == 0 else None))
    for i, p in enumerate(truth.persons):
        if p.track.x:
            ax.plot(p.track.x, p.track.y, color="tab:purple", lw=1, label="person (truth)" if i == 0 else None)
            k = trace_index(show.header.stamp) if show is not None and tr.t else -1
            k = min(k, len(p.track.x) - 1)
            ax.add_patch(Circle((p.track.x[k], p.track.y[k]), p.radius, color="tab:purple", alpha=0.4))
    if tr.x:
        ax.plot(tr.x, tr.y, color="k", lw=1.8, label="robot trace (truth)")
    for j, c in enumerate(truth.collisions):
        if tr.t:
            k = int(np.argmin(np.abs(np.asarray(tr.t) - c.t)))
            ax.plot(tr.x[k], tr.y[k], "r*", ms=14, label="collision" if j == 0 else None)
    gx, gy = truth.goal
    ax.plot(gx, gy, "rx", ms=12, mew=3, label="goal")
    ax.set_aspect("equal")
    ax.set_xlim(min(x0, -0.3) - 0.2, max(x1, gx) + 0.5)
    ax.set_ylim(min(y0, -1.0) - 0.5, max(y1, gy) + 0.8)
    ax.set_xlabel("x [m] (start frame)")
    ax.set_ylabel("y [m]")
    d = truth.driving_time() if duration is None else duration
    ax.set_title(f"{title}: {outcome or truth.outcome}, {len(truth.collisions)} collisions, {truth.path_length:.2f} m, "
                 f"{d:.1f} s (seed {truth.seed})")
    ax.legend(loc="upper left", fontsize=7, framealpha=0.85)
    ax.grid(alpha=0.3)
    fig.tight_layout()
    fig.savefig(png)
    plt.close(fig)
    return png


def figure_traces(png: Path, run_dirs: list[Path], work_area, title: str) -> Path:
    """All runs of one variant: ground-truth traces (red = a run with a collision), objects, person tracks.
    Runs without a truth.json (failed) are left out."""
    fig, ax = plt.subplots(figsize=(8.5, 6.0), dpi=110)
    x0, x1, y0, y1 = work_area
    ax.add_patch(Rectangle((x0, y0), x1 - x0, y1 - y0, fill=False, ls=":", color="0.5"))
    truth = None
    n_coll = 0
    for d in run_dirs:
        if not (d / "truth.json").exists():
            continue
        truth = load_truth(d)
        hit = bool(truth.collisions)
        n_coll += hit
        ax.plot(truth.trace.x, truth.trace.y, color="tab:red" if hit else "k", lw=1.0, alpha=0.9 if hit else 0.45)
        for p in truth.persons:
            ax.plot(p.track.x, p.track.y, color="tab:purple", lw=0.6, alpha=0.3)
    if truth:
        for o in truth.objects:
            ax.add_patch(Circle((o.x, o.y), o.radius, color="tab:green", alpha=0.8))
        gx, gy = truth.goal
        ax.plot(gx, gy, "rx", ms=12, mew=3)
    ax.set_aspect("equal")
    ax.set_xlim(min(x0, -0.3) - 0.2, x1 + 0.5)
    ax.set_ylim(y0 - 0.5, y1 + 0.8)
    ax.set_title(f"{title}: {len(run_dirs)} runs, {n_coll} with a collision (red)")
    ax.set_xlabel("x [m]")
    ax.set_ylabel("y [m]")
    ax.grid(alpha=0.3)
    fig.tight_layout()
    fig.savefig(png)
    plt.close(fig)
    return png
