"""The `pillars` command: every command of the README is there, registered by a plain import."""
import re
from pathlib import Path

from pillars.cli import build_parser

README = Path(__file__).resolve().parents[2] / "README.md"


def _commands() -> set[str]:
    parser = build_parser()
    sub = next(a for a in parser._actions if a.dest == "cmd")
    return set(sub.choices)


def test_every_readme_command_exists():
    documented = set(re.findall(r"`pillars ([a-z]+)", README.read_text()))
    assert documented, "the README names no pillars command"
    missing = documented - _commands()
    assert not missing, f"README documents commands the CLI lacks: {sorted(missing)}"


def test_bench_has_its_benchmarks():
    args = build_parser().parse_args(["bench", "planning"])
    assert callable(args.fn)
    args = build_parser().parse_args(["bench", "control"])
    assert callable(args.fn)


def test_soak_measures_growth_as_a_slope_and_reads_this_process_memory():
    import os

    from pillars.study.bench.soak import rss_mb, slope_mb_per_min
    args = build_parser().parse_args(["bench", "soak", "--minutes", "0.5"])
    assert callable(args.fn) and args.minutes == 0.5
    t = [60.0 * i for i in range(10)]
    assert abs(slope_mb_per_min(t, [100.0 + 2.0 * i for i in range(10)]) - 2.0) < 1e-9    # 2 MB a minute
    assert abs(slope_mb_per_min(t, [100.0] * 5 + [150.0] + [100.0] * 4)) < 6.0          # one spike, no trend
    assert 5.0 < rss_mb(os.getpid()) < 5000.0 and rss_mb(2 ** 22 + 12345) is None
