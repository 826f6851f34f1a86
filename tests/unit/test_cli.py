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
