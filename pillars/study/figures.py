"""Figures of a run in the manner of the paper's Figures 6-10: planned paths, MPC predictions, obstacles
with their safety circles, mapped detections and the robot's ground-truth trace."""
from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
from matplotlib.patches import Circle, Rectangle  # noqa: E402


def plot_run(png: Path, scn, cfg, truth: dict, messages: dict, duration: float | None = None) -> Path:
    """duration: the driving time to print (from the first motion command); default the simulator's time."""
    fig, ax = plt.subplots(figsize=(9, 6.5), dpi=110)
    x0, x1, y0, y1 = cfg.planning.work_area
    ax.add_patch(Rectangle((x0, y0), x1 - x0, y1 - y0, fill=False, ls=":", color="0.5", label="work area"))
    paths = messages.get("path", [])
    first = True
    for p in paths:
        if len(p.points) < 2:
            continue
        ax.plot([q.x for q in p.points], [q.y for q in p.points], color="tab:red", alpha=0.15, lw=0.8,
                label="planned paths" if first else None)
        first = False
    last = next((p for p in reversed(paths) if p.status in ("rrt", "straight") and len(p.points) > 1), None)
    if last is not None:
        ax.plot([q.x for q in last.points], [q.y for q in last.points], "--", color="tab:red", lw=1.6,
                label=f"last plan ({last.status})")
        for o in last.obstacles:
            ax.add_patch(Circle((o.x, o.y), o.radius, fill=False, ls="--", color="tab:blue", alpha=0.7))
    cmds = messages.get("control_cmds", [])
    for c in cmds[:: max(1, len(cmds) // 25)]:
        if c.predicted:
            ax.plot([s.x for s in c.predicted], [s.y for s in c.predicted], ".", color="tab:cyan", ms=2)
    for i, o in enumerate(truth.get("objects", [])):
        ax.add_patch(Circle((o["x"], o["y"]), o["radius"], color="tab:green", alpha=0.8,
                            label="objects (truth)" if i == 0 else None))
    for i, p in enumerate(truth.get("persons", [])):
        track = p.get("track", p)          # truth.json keeps a person's walked positions under "track"
        ax.plot(track["x"], track["y"], color="tab:purple", lw=1, label="person (truth)" if i == 0 else None)
        if track["x"]:
            ax.add_patch(Circle((track["x"][-1], track["y"][-1]), p["radius"], color="tab:purple", alpha=0.4))
    maps = messages.get("map_obj", [])
    if maps and maps[-1].objects:
        ax.plot([o.x for o in maps[-1].objects], [o.y for o in maps[-1].objects], "x", color="darkgreen",
                ms=8, label="map_obj (last)")
    tr = truth.get("trace", {})
    if tr.get("x"):
        ax.plot(tr["x"], tr["y"], color="k", lw=1.8, label="robot trace (truth)")
        ax.annotate("", xy=(tr["x"][0] + 0.25, tr["y"][0]), xytext=(tr["x"][0], tr["y"][0]),
                    arrowprops=dict(arrowstyle="->", color="tab:blue", lw=2))
    for c in truth.get("collisions", []):
        ax.plot(c.get("x", 0), c.get("y", 0), "r*", ms=14)
    gx, gy = cfg.planning.goal
    ax.plot(gx, gy, "rx", ms=12, mew=3, label="goal")
    ax.set_aspect("equal")
    ax.set_xlabel("x [m] (start frame)")
    ax.set_ylabel("y [m]")
    outcome = truth.get("outcome", "?")
    ax.set_title(f"{scn.name}: {outcome}, {len(truth.get('collisions', []))} collisions, "
                 f"path {truth.get('path_length', 0):.2f} m, "
                 f"{truth.get('duration', 0) if duration is None else duration:.1f} s")
    ax.legend(loc="upper left", fontsize=7, framealpha=0.8)
    ax.grid(alpha=0.3)
    fig.tight_layout()
    fig.savefig(png)
    plt.close(fig)
    return png
