"""The lockstep schedule of a pillar replay: one tick per recorded output, placed among the recorded inputs.

Each recorded output marks one tick of the Rate loop that publishes it (the process table's `loops`), except
the outputs an entry says are not a tick (`not_a_tick`: control's shutdown command):
- the tick's time is the output's header.stamp (every pillar stamps its output with the tick's clock.now()),
  except for outputs stamped with the input they come from (`stamped_by_input`: x_v carries the stamp of its
  x_imu).  Their tick times are estimated from the grid of the loop (`grid`: the loop ticks on phase + k*dt
  and each output arrives at the recorder a little after its tick), never before that stamp;
- outputs that name the input they were computed from pin the tick between that input and the next one on
  the same key (`pin`, with the entry's `references` rules: pillars/tools/replay/entries.py).  So races
  between an input's arrival and a tick in the original run are replayed as they happened.  A named input
  further than PIN_MAX_SHIFT from the tick is not a race: the tick is left where it is.  A tick whose named
  input is not in the recording is marked `unresolved` (the replay notes it).  Where two pins of one tick
  disagree, the inputs are moved rather than the tick (`reorder`).
Ticks are ordered among the inputs by `order` (the inputs by their arrival times at the recorder).  Inputs
are those recorded from when the service started (its first tick minus one period) on.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field, replace
from typing import TYPE_CHECKING, Callable

from common.topics import sample_time
from pillars.system.record import Recorded, Recording

if TYPE_CHECKING:
    from pillars.tools.replay.entries import ReplayEntry

PIN_EPS = 1e-7                 # s: "just before the next input"
PIN_MAX_SHIFT = 0.1            # s: a named input further than this from the tick is not a race: no pin
PIN_WINDOW = (-30.0, 2.0)      # s: inputs looked at, relative to the tick (by arrival time)

NONE_YET = "none_yet"          # a rule's verdict: the output used no input of that key yet
# rule(output, input) -> True / False (the output was / was not computed from this input), NONE_YET, or None
# when the rule does not apply to this output (it carries nothing to tell by)
Rule = Callable[[dict, dict], "bool | str | None"]


@dataclass
class Tick:
    t: float                     # pipeline time the loop ticks at (its clock.now())
    loop: str
    output: Recorded             # the recorded output of this tick
    order: float = -1.0          # where it goes among the inputs (by their arrival times); default t
    pinned: list[str] = field(default_factory=list)     # inputs the tick was pinned to
    unresolved: list[str] = field(default_factory=list)  # references that could not be honoured
    # per pinned key: its recorded inputs and the index of the one named; the tick belongs after that one's
    # arrival and before the next one's (reorder() enforces it where two pins disagree)
    bounds: list[tuple[list[Recorded], int]] = field(default_factory=list)


def dt_of(cfg, topic_name: str) -> float:
    """The sample time of the loop publishing a topic (its TOPICS rate_param in the configuration)."""
    return sample_time(topic_name, cfg)


def grid(log_times: list[float], dt: float) -> list[float]:
    """Tick times of a Rate loop from the arrival times of its outputs: the loop ticks on a grid
    phase + k*dt, and each output arrives a little (latency >= 0) after its tick."""
    if not log_times:
        return []
    t0 = log_times[0]
    r = [((t - t0) % dt) for t in log_times]
    ang = math.atan2(sum(math.sin(2 * math.pi * x / dt) for x in r), sum(math.cos(2 * math.pi * x / dt) for x in r))
    centre = (ang / (2 * math.pi) * dt) % dt
    centred = sorted(((x - centre + dt / 2) % dt) - dt / 2 for x in r)
    phase = t0 + centre + centred[len(centred) // 20]      # 5th percentile: robust to a few early outliers
    return [phase + math.floor((t - phase) / dt + 1e-9) * dt for t in log_times]


def pin(tick: Tick, inputs: list[Recorded], rule: Rule, name: str) -> None:
    """Place the tick (tick.order) between the input the output names and the next one on that key.

    `inputs` are the recorded inputs of one key, by arrival time.  The rule is asked about each input within
    PIN_WINDOW of the tick; of the inputs it names, the one whose interval [its arrival, the next arrival)
    is nearest the tick wins.  NONE_YET (the output used no input of that key yet) keeps the tick before the
    first input when it raced just past it."""
    o = tick.output.msg
    window = [k for k, r in enumerate(inputs) if PIN_WINDOW[0] <= r.log_time - tick.order <= PIN_WINDOW[1]]
    best, best_cost, best_k = None, math.inf, -1
    applies = False
    for k in window:
        verdict = rule(o, inputs[k].msg)
        if verdict is None:
            return
        if verdict == NONE_YET:
            # the tick ran before the first input of that key: keep it there if it raced just past it
            first = inputs[0].log_time
            if first <= tick.order <= first + PIN_MAX_SHIFT:
                tick.order = first - PIN_EPS
                tick.pinned.append(name)
            return
        applies = True
        if not verdict:
            continue
        lo = inputs[k].log_time
        hi = inputs[k + 1].log_time if k + 1 < len(inputs) else math.inf
        cost = 0.0 if lo <= tick.order < hi else min(abs(tick.order - lo), abs(tick.order - hi))
        if cost < best_cost:
            best, best_cost, best_k = (lo, hi), cost, k
    if not applies:
        return
    if best is None:
        tick.unresolved.append(name)
        return
    if best_cost > PIN_MAX_SHIFT:
        return
    tick.bounds.append((inputs, best_k))
    lo, hi = best
    if tick.order < lo:
        tick.order = lo
    elif tick.order >= hi:
        tick.order = max(lo, hi - PIN_EPS)
    tick.pinned.append(name)


def reorder(ticks: list[Tick]) -> dict[int, float]:
    """Where two pins of a tick disagree (the service took in one key's input, but not yet another's that the
    recorder saw first: seen, a plan with the newest x_v and the map before the newest), the tick stays where
    its last pin put it and the inputs are moved instead, by at most PIN_MAX_SHIFT: the one named to just
    before the tick, the ones after it on that key that arrived by the tick to just after it.  Returns
    id(recorded input) -> the arrival time it is fed at."""
    moved: dict[int, float] = {}
    for tk in ticks:
        for inputs, k in tk.bounds:
            named = inputs[k]
            if named.log_time > tk.order and named.log_time - tk.order <= PIN_MAX_SHIFT:
                moved[id(named)] = tk.order - PIN_EPS
            for later in inputs[k + 1:]:
                if later.log_time > tk.order:
                    break
                if tk.order - later.log_time <= PIN_MAX_SHIFT:
                    moved[id(later)] = tk.order + PIN_EPS
    return moved


def schedule(rec: Recording, entry: ReplayEntry, cfg) -> tuple[list[Tick], list[Recorded], float]:
    """Ticks (one per recorded output) and the inputs to feed, in time order; and the window start."""
    spec = entry.spec
    outputs, input_names = entry.outputs, entry.inputs
    by_name = {n: rec.of(n) for n in input_names}
    ticks: list[Tick] = []
    starts = []
    for name in outputs:
        not_a_tick = entry.not_a_tick.get(name, lambda _o: False)
        recorded = [r for r in rec.of(name) if not not_a_tick(r.msg)]
        times = grid([r.log_time for r in recorded], dt_of(cfg, name)) if name in entry.stamped_by_input else None
        for j, r in enumerate(recorded):
            stamp = float(r.msg["header"]["stamp"])
            t = max(times[j], stamp) if times else stamp     # (never before the input it comes from)
            tick = Tick(t, spec.loops[name], r, t)
            for in_name, rule in entry.references.get(name, ()):
                if by_name.get(in_name):
                    pin(tick, by_name[in_name], rule, in_name)
            ticks.append(tick)
        first = [tk.t for tk in ticks if tk.output.name == name]
        if first:
            starts.append(min(first) - dt_of(cfg, name))
    if not ticks:
        raise ValueError(f"the recording has no output of {spec.name} ({', '.join(outputs)})")
    start = min(starts)
    ticks.sort(key=lambda tk: tk.order)
    moved = reorder(ticks)
    inputs = [replace(r, log_time=moved[id(r)]) if id(r) in moved else r
              for r in rec.messages if r.name in input_names]
    inputs = [r for r in inputs if start <= r.log_time <= ticks[-1].order + PIN_MAX_SHIFT]
    inputs.sort(key=lambda r: r.log_time)        # stable: file order among equal times
    return ticks, inputs, start
