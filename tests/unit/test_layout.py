"""The floors of the house: common/ (foundation) <- services/<name>/ <- pillars/ (the tool), no arrow back up,
no service importing another, no import circle.  The rules are import-linter contracts in pyproject.toml
([tool.importlinter]); these tests run them, check that they cover every service, and show that they catch a
violation (a rule that cannot fail checks nothing)."""
from __future__ import annotations

import os
import sys
import textwrap
import tomllib
from pathlib import Path

import pytest
from importlinter.cli import lint_imports

ROOT = Path(__file__).resolve().parents[2]
CONTRACTS = tomllib.loads((ROOT / "pyproject.toml").read_text())["tool"]["importlinter"]["contracts"]


def _lint(cwd: Path, capsys) -> tuple[int, str]:
    old = os.getcwd()
    os.chdir(cwd)
    try:
        rc = lint_imports(config_filename=str(cwd / "pyproject.toml"), no_cache=True, no_logo=True)
    finally:
        os.chdir(old)
    return rc, capsys.readouterr().out


def test_the_repository_keeps_every_contract(capsys):
    rc, out = _lint(ROOT, capsys)
    assert rc == 0, out


def test_independence_contract_lists_every_service():
    services = {f"services.{p.parent.name}" for p in (ROOT / "services").glob("*/__init__.py")}
    independent = next(c for c in CONTRACTS if c["type"] == "independence")["modules"]
    assert set(independent) == services, "a service package the independence rule does not cover"


@pytest.fixture
def toy_tree(tmp_path, monkeypatch):
    """A copy of the contracts over a toy tree with the same top-level names, importable from tmp_path."""
    for mod in [m for m in sys.modules if m.split(".")[0] in ("common", "services", "pillars")]:
        monkeypatch.delitem(sys.modules, mod)
    monkeypatch.syspath_prepend(str(tmp_path))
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
def test_a_violation_is_caught(toy_tree, capsys, module, source, broken):
    if module == "common/clock.py":
        (toy_tree / "common/bus.py").write_text("import common.clock\n")
    (toy_tree / module).write_text(source)
    rc, out = _lint(toy_tree, capsys)
    assert rc != 0, out
    assert f"{broken}" in out.split("Broken contracts", 1)[1], out
