"""The wiring stated once (common.topics) is the wiring the code has.

Each service package under services/<process>/ is read (its source, not run): every `.publisher("k")`,
`.subscribe("k", ...)` and `.latest("k")` call with a literal key, and every `Rate(dt, clock, "name", ...)`
loop name.  They must equal what the topic table says that process publishes and subscribes, and the loops
the process table names for its outputs must exist in its code.  A service that starts reading a key the
table does not list (or stops publishing one it lists) fails here.
"""
from __future__ import annotations

import ast
from pathlib import Path

import pytest

from common.topics import TOPICS
from pillars.system.processes import PROCESSES, process

SERVICES = Path(__file__).resolve().parents[2] / "services"
PUBLISH_CALLS = {"publisher"}
SUBSCRIBE_CALLS = {"subscribe", "latest"}


def bus_calls(source: str) -> tuple[set[str], set[str], set[str]]:
    """(keys published, keys subscribed, Rate loop names) of one module's source."""
    tree = ast.parse(source)
    consts = {t.id: n.value.value for n in tree.body if isinstance(n, ast.Assign)
              for t in n.targets if isinstance(t, ast.Name)
              and isinstance(n.value, ast.Constant) and isinstance(n.value.value, str)}

    def literal(node) -> str | None:
        if isinstance(node, ast.Constant) and isinstance(node.value, str):
            return node.value
        if isinstance(node, ast.Name):
            return consts.get(node.id)
        return None

    pubs, subs, loops = set(), set(), set()
    for node in ast.walk(tree):
        if not isinstance(node, ast.Call):
            continue
        f = node.func
        if isinstance(f, ast.Attribute) and node.args and f.attr in PUBLISH_CALLS | SUBSCRIBE_CALLS:
            key = literal(node.args[0])
            if key in TOPICS:
                (pubs if f.attr in PUBLISH_CALLS else subs).add(key)
        if isinstance(f, ast.Name) and f.id == "Rate":
            arg = node.args[2] if len(node.args) > 2 else next((k.value for k in node.keywords if k.arg == "name"), None)
            name = literal(arg) if arg is not None else None
            if name:
                loops.add(name)
    return pubs, subs, loops


def package_calls(name: str) -> tuple[set[str], set[str], set[str]]:
    pubs, subs, loops = set(), set(), set()
    for f in sorted((SERVICES / name).rglob("*.py")):
        p, s, lo = bus_calls(f.read_text())
        pubs |= p
        subs |= s
        loops |= lo
    return pubs, subs, loops


BUS_PROCESSES = [p.name for p in PROCESSES if (SERVICES / p.name).is_dir() and p.role != "robot"]


def test_every_bus_process_has_a_package():
    assert set(BUS_PROCESSES) == {p.name for p in PROCESSES if p.role in ("gateway", "pillar")}


@pytest.mark.parametrize("name", BUS_PROCESSES)
def test_code_publishes_and_subscribes_what_the_table_says(name):
    pubs, subs, _ = package_calls(name)
    spec = process(name)
    assert pubs == set(spec.publishes), f"{name} publishes {sorted(pubs)}, the topic table says {spec.publishes}"
    assert subs == set(spec.subscribes), f"{name} subscribes {sorted(subs)}, the topic table says {spec.subscribes}"


@pytest.mark.parametrize("name", [p.name for p in PROCESSES if p.role == "pillar"])
def test_every_pillar_output_has_its_loop_in_the_code(name):
    spec = process(name)
    _, _, loops = package_calls(name)
    assert set(spec.loops) == set(spec.publishes), f"{name}: loops {spec.loops} vs outputs {spec.publishes}"
    assert set(spec.loops.values()) <= loops, f"{name}: the code has Rate loops {sorted(loops)}, not {spec.loops}"


def test_the_robot_is_not_on_the_bus():
    """The simulated Loomo is a robot: reached through its sockets only, like the real one."""
    pubs, subs, _ = package_calls("loomo_sim")
    assert not pubs and not subs
    assert not any(t.publisher == "loomo_sim" or "loomo_sim" in t.subscribers for t in TOPICS.values())


def test_scanner_sees_what_it_must():
    """The check above can fail: the scanner finds literal keys, module constants and Rate names."""
    src = ('NAME = "control"\nKEY = "x_v"\n'
           'def run(ctx):\n'
           '    a = ctx.bus.latest(KEY)\n'
           '    ctx.bus.subscribe("path", print)\n'
           '    pub = ctx.bus.publisher("control_cmds")\n'
           '    rate = Rate(0.25, ctx.clock, NAME, ctx.log)\n'
           '    ctx.bus.subscribe("not_a_topic", print)\n')
    assert bus_calls(src) == ({"control_cmds"}, {"x_v", "path"}, {"control"})
