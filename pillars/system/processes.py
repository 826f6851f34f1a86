"""The process table: every process of a Pillars deployment, described once.

`pillars up`, `pillars run` (and the compose file of issue 4) are generated from this table.
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Callable

from common.config import PillarsConfig


@dataclass(frozen=True)
class ProcessSpec:
    name: str
    module: str                                   # run as `python -m <module>`
    role: str                                     # "router" | "robot" | "gateway" | "pillar"
    enabled: Callable[[PillarsConfig], bool] = lambda cfg: True
    publishes: tuple[str, ...] = ()
    subscribes: tuple[str, ...] = ()


PROCESSES: tuple[ProcessSpec, ...] = (
    ProcessSpec("router", "pillars.system.router", "router"),
    ProcessSpec("loomo_sim", "services.loomo_sim", "robot"),
    ProcessSpec("loomo_gateway", "services.loomo_gateway", "gateway",
                publishes=("camera", "x_imu", "p_obj"), subscribes=("bboxes", "control_cmds")),
    ProcessSpec("perception", "services.perception", "pillar", publishes=("bboxes",), subscribes=("camera",)),
    ProcessSpec("estimation", "services.estimation", "pillar", publishes=("x_v", "map_obj"),
                subscribes=("x_imu", "p_obj")),
    # Paper §3: Prediction is an optional node; when it is off it is not started at all.
    ProcessSpec("prediction", "services.prediction", "pillar", enabled=lambda cfg: cfg.prediction.active,
                publishes=("t_obj",), subscribes=("map_obj", "p_obj", "x_v")),
    ProcessSpec("planning", "services.planning", "pillar", publishes=("path",),
                subscribes=("x_v", "map_obj", "t_obj", "p_obj")),
    ProcessSpec("control", "services.control", "pillar", publishes=("control_cmds",), subscribes=("path", "x_v")),
)


def process(name: str) -> ProcessSpec:
    for p in PROCESSES:
        if p.name == name:
            return p
    raise KeyError(f"unknown process {name!r}")


def enabled_processes(cfg: PillarsConfig, with_sim: bool = True) -> list[ProcessSpec]:
    return [p for p in PROCESSES if p.enabled(cfg) and (with_sim or p.role != "robot")]
