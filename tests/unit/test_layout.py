"""The floors of the house: common/ (foundation) <- services/<name>/ <- pillars/ (the tool), no arrow back up,
no service importing another, no import circle.  The rules are import-linter contracts in pyproject.toml
([tool.importlinter]); these tests run them, check that they cover every service, and show that they catch a
violation (a rule that cannot fail checks nothing)."""
from __future__ import annotations

import os
import subprocess
import sys
import textwrap
import tomllib
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]
CONTRACTS = tomllib.loads((ROOT / "pyproject.toml").read_text())["tool"]["importlinter"]["contracts"]


LINT = ("from importlinter.cli import lint_imports; "
        "raise SystemExit(lint_imports(config_filename='pyproject.toml', no_cache=True, no_logo=True))")


def _lint(cwd: Path) -> tuple[int, str]:
    """import-linter on the tree at `cwd`, in a process of its own (it reconfigures logging, which would
    silence the loggers of every later test in this one)."""
    env = dict(os.environ, PYTHONPATH=str(cwd))        # the tree at cwd shadows the installed packages
    p = subprocess.run([sys.executable, "-c", LINT], cwd=cwd, env=env, capture_output=True, text=True,
                       timeout=120)
    return p.returncode, p.stdout + p.stderr


def test_the_repository_keeps_every_contract():
    rc, out = _lint(ROOT)
    assert rc == 0, out


def test_independence_contract_lists_every_service():
    services = {f"services.{p.parent.name}" for p in (ROOT / "services").glob("*/__init__.py")}
    independent = next(c for c in CONTRACTS if c["type"] == "independence")["modules"]
    assert set(independent) == services, "a service package the independence rule does not cover"


@pytest.fixture
def toy_tree(tmp_path):
    """A copy of the contracts over a toy tree with the same top-level names."""
    (tmp_path / "pyproject.toml").write_text((ROOT / "pyproject.toml").read_text())
    files = {
        "common/__init__.py": "", "common/bus.py": "",
        "pillars/__init__.py": "", "pillars/cli.py": "", "pillars/study/__init__.py": "",
        "pillars/tools/__init__.py": "", "pillars/system/__init__.py": "",
        **{f"services/{s.split('.')[1]}/__init__.py": ""
           for s in next(c for c in CONTRACTS if c["type"] == "independence")["modules"]},
        "services/__init__.py": "",
    }
    for name, text in files.items():
        p = tmp_path / name
        p.parent.mkdir(parents=True, exist_ok=True)
        p.write_text(textwrap.dedent(text))
    return tmp_path


@pytest.mark.parametrize("module, source, broken", [
    ("common/bus.py", "import pillars.cli\n", "Floors"),                           # foundation -> tool
    ("common/bus.py", "from services.planning import x\n", "Floors"),              # foundation -> service
    ("services/prediction/tracker.py", "import services.estimation\n", "A service imports only"),
    ("pillars/system/run.py", "import pillars.study\n", "The tool's own floors"),
    ("common/clock.py", "import common.bus\n", "No import circle"),                # with bus -> clock below
])
def test_a_violation_is_caught(toy_tree, module, source, broken):
    if module == "common/clock.py":
        (toy_tree / "common/bus.py").write_text("import common.clock\n")
    (toy_tree / module).write_text(source)
    rc, out = _lint(toy_tree)
    assert rc != 0, out
    assert f"{broken}" in out.split("Broken contracts", 1)[1], out
