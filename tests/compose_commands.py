"""Checks that commands of the form `python -m MODULE ARGS...` are real: MODULE is a module of this repository
with a main(), ARGS parse with its own argument parser, and `--help` runs.

Used by tests/unit/test_compose.py in ONE subprocess (importing every service once is the slow part):
    python -m tests.compose_commands < commands.json   ->   JSON {command string: "ok" | reason}
Nothing runs past argument parsing: parse_args is wrapped so that it stops the program right after parsing.
"""
from __future__ import annotations

import argparse
import contextlib
import importlib.util
import io
import json
import runpy
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent


class _Parsed(Exception):
    pass


def _stop_after_parsing(real):
    def parse_args(self, args=None, namespace=None):
        real(self, args, namespace)          # errors exit with argparse's status 2, as for a user
        raise _Parsed
    return parse_args


def _run_as_main(name: str, argv: list[str]) -> None:
    """What `python -m name argv...` does, in this process."""
    saved = sys.argv
    sys.argv = [name, *argv]
    try:
        runpy.run_module(name, run_name="__main__", alter_sys=True)
    finally:
        sys.argv = saved


def check(cmd: list[str]) -> str:
    if cmd[:2] != ["python", "-m"] or len(cmd) < 3:
        return "not of the form python -m MODULE"
    name, args = cmd[2], cmd[3:]
    try:
        spec = importlib.util.find_spec(name)
    except ImportError as e:
        return f"cannot find {name}: {e}"
    if spec is None or spec.origin is None:
        return f"no module {name}"
    origin = Path(spec.origin).resolve()
    if ROOT not in origin.parents:
        return f"{name} is not a module of this repository ({origin})"
    entry = origin.parent / "__main__.py" if spec.submodule_search_locations else origin
    if not entry.exists() or "main(" not in entry.read_text():
        return f"{name} has no entry point calling main()"
    real = argparse.ArgumentParser.parse_args
    argparse.ArgumentParser.parse_args = _stop_after_parsing(real)
    err = io.StringIO()
    try:
        with contextlib.redirect_stderr(err), contextlib.redirect_stdout(io.StringIO()):
            _run_as_main(name, list(args))
        return "the entry point returned without parsing its arguments"
    except _Parsed:
        pass
    except SystemExit as e:
        return f"arguments {args} rejected (exit {e.code}): {err.getvalue().strip()[-300:]}"
    except Exception as e:
        return f"failed before parsing: {type(e).__name__}: {e}"
    finally:
        argparse.ArgumentParser.parse_args = real
    out = io.StringIO()
    try:
        with contextlib.redirect_stdout(out), contextlib.redirect_stderr(io.StringIO()):
            _run_as_main(name, ["--help"])
        return "--help did not exit"
    except SystemExit as e:
        if e.code not in (0, None):
            return f"--help exited {e.code}"
    if "usage:" not in out.getvalue():
        return "--help printed no usage"
    return "ok"


def main() -> int:
    commands = json.load(sys.stdin)
    json.dump({" ".join(c): check(c) for c in commands}, sys.stdout)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
