"""Field-by-field comparison of a recorded and a replayed message, with tolerances.

Dicts are compared key by key (keys missing on either side are named), lists item by item (a length
difference is named, then the common items), integers exactly, floats with absolute and relative tolerances
(math.isclose), bytes by their first differing byte, anything else by equality and type.  Fields that depend
on the wall clock or on the process rather than on the algorithm are ignored: `ignored` names them by dotted
path, matched as the whole path or its tail ("plan_time" ignores "plan_time" and "a.plan_time").  A replay
ignores its pillar's own fields (pillars/tools/replay/entries.py: ENVELOPE_FIELDS plus the entry's
ignored_fields); the default is every such field of a Table 1 message.
"""
from __future__ import annotations

import math
from collections.abc import Iterable

# Set by the process, not the algorithm: who sent the message, its count since the process started, and its
# provenance (header.inputs: which message of a 20 Hz input was the newest at a tick depends on arrival order
# within milliseconds, which a replay pins only approximately; the content computed is compared all the same).
ENVELOPE_FIELDS = ("header.source", "header.seq", "header.inputs")
# Every field of a Table 1 message that depends on the wall clock or the process (path's plan_time and
# control_cmds' solve_time are wall seconds; path's budget_cut says the wall clock ended a search).
WALL_CLOCK_FIELDS = ENVELOPE_FIELDS + ("plan_time", "budget_cut", "solve_time")


def _ignored(path: str, ignored: Iterable[str]) -> bool:
    return any(path == f or path.endswith("." + f) for f in ignored)


def compare(rec, rep, atol: float, rtol: float, path: str = "",
            ignored: tuple[str, ...] = WALL_CLOCK_FIELDS) -> list[str]:
    """Differences between two decoded messages, one readable line each ('' path = the message)."""
    if _ignored(path, ignored):
        return []
    where = path or "(message)"
    if isinstance(rec, dict) and isinstance(rep, dict):
        out = []
        for k in list(rec) + [k for k in rep if k not in rec]:
            p = f"{path}.{k}" if path else str(k)
            if _ignored(p, ignored):
                continue
            if k not in rep:
                out.append(f"{p}: missing in the replay")
            elif k not in rec:
                out.append(f"{p}: only in the replay")
            else:
                out += compare(rec[k], rep[k], atol, rtol, p, ignored)
        return out
    if isinstance(rec, list) and isinstance(rep, list):
        out = []
        if len(rec) != len(rep):
            out.append(f"{where}: {len(rec)} items recorded, {len(rep)} replayed")
        for i, (a, b) in enumerate(zip(rec, rep)):
            out += compare(a, b, atol, rtol, f"{path}[{i}]", ignored)
        return out
    num = (int, float)
    if isinstance(rec, num) and isinstance(rep, num) and not isinstance(rec, bool) and not isinstance(rep, bool):
        if isinstance(rec, int) and isinstance(rep, int):
            return [] if rec == rep else [f"{where}: recorded {rec}, replayed {rep}"]
        if math.isclose(float(rec), float(rep), rel_tol=rtol, abs_tol=atol):
            return []
        return [f"{where}: recorded {rec:.6g}, replayed {rep:.6g} (Δ {float(rep) - float(rec):+.3g})"]
    if isinstance(rec, bytes) and isinstance(rep, bytes):
        if rec == rep:
            return []
        first = next((i for i, (a, b) in enumerate(zip(rec, rep)) if a != b), min(len(rec), len(rep)))
        return [f"{where}: {len(rec)} bytes recorded, {len(rep)} replayed, first difference at byte {first}"]
    if rec == rep and type(rec) is type(rep):
        return []
    return [f"{where}: recorded {rec!r}, replayed {rep!r}"]
