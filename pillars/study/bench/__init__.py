"""`pillars bench NAME`: benchmarks that print median / p99 against a baseline measured in the same run.

Each benchmark is a module pillars/study/bench/<name>.py with `add_arguments(parser)` and `run(args) -> int`.
"""
from __future__ import annotations

import importlib

BENCHMARKS = ("planning", "control")


def register(sub) -> None:
    p = sub.add_parser("bench", help="benchmarks with figures against a same-run baseline")
    bsub = p.add_subparsers(dest="bench", required=True)
    for name in BENCHMARKS:
        try:
            mod = importlib.import_module(f"pillars.study.bench.{name}")
        except ModuleNotFoundError as e:
            if e.name != f"pillars.study.bench.{name}":
                raise
            continue
        bp = bsub.add_parser(name, help=(mod.__doc__ or "").strip().splitlines()[0] if mod.__doc__ else None)
        mod.add_arguments(bp)
        bp.set_defaults(fn=mod.run)
