"""The process table: every process of a Pillars deployment, described once.

`pillars up`, `pillars run`, `pillars compose` and `pillars replay` are driven by this table.  What each
process publishes and subscribes is not restated here: it is derived from the topic table (common.topics),
the one statement of the wiring.  `loops` names the Rate loop (common.clock.Rate's `name`) that publishes
each output; replay ticks those loops, and tests/unit/test_wiring.py checks the names against the code.
"""
from __future__ import annotations

from dataclasses import dataclass, field
from typing import Callable

from common.config import PillarsConfig
from common.topics import TOPICS


@dataclass(frozen=True)
class ProcessSpec:
    name: str
    module: str                                   # run as `python -m <module>`
    role: str                                     # "router" | "robot" | "gateway" | "pillar" | "tool"
    enabled: Callable[[PillarsConfig], bool] = lambda cfg: True
    loops: dict[str, str] = field(default_factory=dict)   # output topic -> name of the Rate loop publishing it

    @property
    def publishes(self) -> tuple[str, ...]:
        return tuple(t.name for t in TOPICS.values() if t.publisher == self.name)

    @property
    def subscribes(self) -> tuple[str, ...]:
        return tuple(t.name for t in TOPICS.values() if self.name in t.subscribers)


PROCESSES: tuple[ProcessSpec, ...] = (
    ProcessSpec("router", "pillars.system.router", "router"),
    ProcessSpec("loomo_sim", "services.loomo_sim", "robot"),
    # the gateway publishes what the robot sends, when it sends it: no loop paces those outputs
    ProcessSpec("loomo_gateway", "services.loomo_gateway", "gateway"),
    ProcessSpec("perception", "services.perception", "pillar", loops={"bboxes": "perception"}),
    ProcessSpec("estimation", "services.estimation", "pillar", loops={"x_v": "estimation", "map_obj": "mapping"}),
    # Paper §3: Prediction is an optional node; when it is off it is not started at all.
    ProcessSpec("prediction", "services.prediction", "pillar", enabled=lambda cfg: cfg.prediction.active,
                loops={"t_obj": "prediction"}),
    ProcessSpec("planning", "services.planning", "pillar", loops={"path": "planning"}),
    ProcessSpec("control", "services.control", "pillar", loops={"control_cmds": "control"}),
)


def process(name: str) -> ProcessSpec:
    for p in PROCESSES:
        if p.name == name:
            return p
    raise KeyError(f"unknown process {name!r}")


def enabled_processes(cfg: PillarsConfig, with_sim: bool = True) -> list[ProcessSpec]:
    return [p for p in PROCESSES if p.enabled(cfg) and (with_sim or p.role != "robot")]
