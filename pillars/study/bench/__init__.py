"""`pillars bench NAME`: benchmarks that print median / p99 against a baseline measured in the same run.

Each benchmark is a module of this package with `add_arguments(parser)` and `run(args) -> int`; its
docstring's first line is its help.  The heavy imports (CasADi, the planners) are inside `run`.
"""
from __future__ import annotations

from pillars.study.bench import bus, control, flood, planning, soak

BENCHMARKS = {"planning": planning, "control": control, "soak": soak, "flood": flood, "bus": bus}


def register(sub) -> None:
    p = sub.add_parser("bench", help="benchmarks with figures against a same-run baseline")
    bsub = p.add_subparsers(dest="bench", required=True)
    for name, mod in BENCHMARKS.items():
        bp = bsub.add_parser(name, help=(mod.__doc__ or "").strip().splitlines()[0] if mod.__doc__ else None)
        mod.add_arguments(bp)
        bp.set_defaults(fn=mod.run)
