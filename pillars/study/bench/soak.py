"""Soak: the whole stack on the endless simulated Loomo for --minutes, every process's memory and restarts.

Every process's resident memory (VmRSS) is sampled every --every s; after --warmup s the growth of each is a
least-squares slope [MB/min] (a leak shows as a steady slope; a one-off allocation does not).  Printed: per
process the RSS at the end of the warm-up, the peak, at the end, the slope and its restarts; the baseline is the
same stack's own warm-up level, measured in the same run.  Exit 1 if a process died for good, or grew by more
than --max-growth MB/min.
"""
from __future__ import annotations

import time
from pathlib import Path

import numpy as np


def add_arguments(p) -> None:
    p.add_argument("--minutes", type=float, default=30.0, help="how long the stack runs (default 30)")
    p.add_argument("--every", type=float, default=10.0, help="seconds between samples (default 10)")
    p.add_argument("--warmup", type=float, default=60.0, help="seconds not counted in the growth (default 60)")
    p.add_argument("--max-growth", type=float, default=1.0, help="MB/min a process may grow (default 1)")
    p.add_argument("--scenario", default="scenarios/static_objects.yaml", help="world of the simulated Loomo")
    p.add_argument("--out", default=None, help="session folder (default runs/soak-<time>)")


def rss_mb(pid: int) -> float | None:
    try:
        for line in Path(f"/proc/{pid}/status").read_text().splitlines():
            if line.startswith("VmRSS:"):
                return int(line.split()[1]) / 1024.0
    except (OSError, ValueError, IndexError):
        return None
    return None


def slope_mb_per_min(t: list[float], mb: list[float]) -> float:
    if len(t) < 3:
        return 0.0
    return float(np.polyfit(np.asarray(t) / 60.0, np.asarray(mb), 1)[0])


def run(args) -> int:
    import yaml

    from common.config import dump_config
    from pillars.system.launcher import Launcher, RestartSupervisor, free_port, free_port_block
    from pillars.system.run import _start_stack, session_env
    from services.loomo_sim.scenario import load_scenario

    scn = load_scenario(args.scenario)
    out = Path(args.out or Path("runs") / f"soak-{time.strftime('%Y%m%d-%H%M%S')}")
    out.mkdir(parents=True, exist_ok=True)
    endpoint = f"tcp/127.0.0.1:{free_port()}"
    cfg = scn.pipeline_config(None, {"transport": {"router_listen": endpoint, "connect": endpoint},
                                     "robot": {"host": "127.0.0.1", "base_port": free_port_block(6)},
                                     "clock": {"rate": 1.0, "epoch": time.time()}})
    (out / "scenario.yaml").write_text(yaml.safe_dump(scn.model_dump(mode="json"), sort_keys=False))
    cfg_file = out / "config.yaml"
    cfg_file.write_text(dump_config(cfg))
    launcher = Launcher(out / "logs", echo=False, env=session_env(out))
    supervisor = RestartSupervisor(launcher, "on-failure", never=("tool",))
    samples: dict[str, tuple[list[float], list[float]]] = {}
    t_end = time.monotonic() + 60.0 * args.minutes
    try:
        _start_stack(launcher, cfg, cfg_file, ["--scenario", str(out / "scenario.yaml"), "--config", str(cfg_file),
                                                "--out", str(out), "--endless"], [])
        t0 = time.monotonic()
        print(f"soak: {len(launcher.children)} processes for {args.minutes:g} min, logs in {out}", flush=True)
        next_sample = t0
        while time.monotonic() < t_end:
            supervisor.poll()
            if time.monotonic() >= next_sample:
                t = time.monotonic() - t0
                for c in launcher.children.values():
                    mb = rss_mb(c.proc.pid) if c.alive() else None
                    if mb is not None:
                        ts, ms = samples.setdefault(c.name, ([], []))
                        ts.append(t)
                        ms.append(mb)
                next_sample += args.every
            time.sleep(0.5)
    finally:
        launcher.stop_all()
    dead = [c.name for c in launcher.children.values() if c.proc.returncode not in (0, None, -15)
            and not supervisor.pending(c.name)]
    print(f"\n| process | RSS after {args.warmup:g} s [MB] | peak [MB] | end [MB] | growth after warm-up "
          "[MB/min] | restarts |")
    print("|---|---|---|---|---|---|")
    bad = []
    for name, (ts, ms) in samples.items():
        keep = [i for i, t in enumerate(ts) if t >= args.warmup]
        if not keep:
            continue
        base = ms[keep[0]]
        growth = slope_mb_per_min([ts[i] for i in keep], [ms[i] for i in keep])
        if growth > args.max_growth:
            bad.append(name)
        print(f"| {name} | {base:.1f} | {max(ms):.1f} | {ms[-1]:.1f} | {growth:+.2f} | "
              f"{supervisor.restarts.get(name, 0)} |")
    if bad or dead:
        print(f"\nsoak: FAILED: growing {bad or '-'}, died {dead or '-'}")
        return 1
    print(f"\nsoak: ok: no process grew more than {args.max_growth:g} MB/min after the warm-up, none died")
    return 0
