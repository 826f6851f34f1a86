"""Figures of runs: all runs of a variant together (`figure_traces`); the figure of one run in the manner of the
paper's Figures 6-10 is pillars.system.figure.plot_run (re-exported here), the one `pillars run` draws."""
from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
from matplotlib.patches import Circle, Rectangle  # noqa: E402

from pillars.system.artifacts import load_truth  # noqa: E402
from pillars.system.figure import plot_run  # noqa: E402

__all__ = ["figure_traces", "plot_run"]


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
