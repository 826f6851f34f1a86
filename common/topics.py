"""The topic table: the single source of truth for every Table 1 connection (and the one topic added since,
`safety`: the gateway's supervisor decisions, issue 11).

Table 1 name -> key expression (under the robot namespace), message model, nominal rate, publisher,
subscribers.  Services, the CLI, the recorder, replay and the tests all read it.  This is the one statement
of the wiring: the process table (pillars.system.processes) derives what each process publishes and
subscribes from it, and tests/unit/test_wiring.py checks every service's publisher/subscribe/latest calls
against it, so code and table cannot drift apart.  `subscribers` are the processes that may subscribe (some
only in some configurations, e.g. planning reads p_obj only with Mapping off).
"""
from __future__ import annotations

from dataclasses import dataclass

from common import messages as m


@dataclass(frozen=True)
class Topic:
    name: str                  # Table 1 name, also the last key segment
    n: int                     # Table 1 label N
    description: str
    model: type[m.Message]
    frame: str
    rate_param: str            # dotted config path of the sample time that paces it ("" = robot-paced)
    nominal_hz: float          # at the default configuration
    publisher: str             # service that publishes it
    subscribers: tuple[str, ...]
    react_param: str = ""      # dotted config path of the flag that has its loop also run on each new input
    #                            (issue 15): then it comes at most every common.clock.REACT_GAP, not every dt

    def key(self, namespace: str = "loomo") -> str:
        return f"{namespace}/{self.name}"


TOPICS: dict[str, Topic] = {t.name: t for t in (
    Topic("camera", 1, "Raw image", m.Camera, "camera", "", 10.0, "loomo_gateway", ("perception",)),
    Topic("bboxes", 2, "Boxes with detections", m.BBoxes, "camera", "perception.dt", 10.0, "perception",
          ("loomo_gateway",), "perception.react"),
    Topic("p_obj", 3, "Detection's position", m.PObj, "base_link", "", 10.0, "loomo_gateway",
          ("estimation", "prediction", "planning", "loomo_gateway")),
    Topic("x_imu", 4, "State given by IMU", m.XImu, "odom", "", 20.0, "loomo_gateway", ("estimation",)),
    Topic("x_v", 5, "Robot's estimated state", m.XV, "world", "estimation.dt", 20.0, "estimation",
          ("prediction", "planning", "control", "loomo_gateway")),
    Topic("map_obj", 6, "Map of all detections", m.MapObj, "world", "estimation.mapping.dt", 20.0, "estimation",
          ("prediction", "planning", "loomo_gateway"), "estimation.mapping.react"),
    Topic("t_obj", 7, "Predicted trajectories", m.TObj, "world", "prediction.dt", 5.0, "prediction",
          ("planning", "loomo_gateway"), "prediction.react"),
    Topic("path", 8, "Robot's planned path", m.Path, "world", "planning.dt", 1.0 / 0.9, "planning", ("control",),
          "planning.react"),
    Topic("control_cmds", 9, "Optimal Control commands", m.ControlCmds, "world", "control.dt", 4.0, "control",
          ("loomo_gateway",), "control.react"),
    # added by issue 11 (not in the paper): the gateway's safety supervisor, one decision per command sent
    Topic("safety", 10, "Safety supervisor decisions", m.SafetyDecision, "world", "gateway.command_period", 20.0,
          "loomo_gateway", ()),
)}


def sample_time(name: str, cfg) -> float | None:
    """The sample time [s, pipeline time] of the loop publishing topic `name` in configuration `cfg` (its
    rate_param); None for a robot-paced topic."""
    t = topic(name)
    if not t.rate_param:
        return None
    return float(_param(cfg, t.rate_param))


def _param(cfg, dotted: str):
    obj = cfg
    for part in dotted.split("."):
        obj = getattr(obj, part)
    return obj


def reacts(name: str, cfg) -> bool:
    """Whether the loop publishing topic `name` also runs on each new input in configuration `cfg` (its
    react_param): its messages then come up to every common.clock.REACT_GAP."""
    t = topic(name)
    return bool(t.react_param) and bool(_param(cfg, t.react_param))


def topic(name: str) -> Topic:
    try:
        return TOPICS[name]
    except KeyError:
        raise KeyError(f"unknown topic {name!r}; known: {', '.join(TOPICS)}") from None


def by_key(key: str, namespace: str = "loomo") -> Topic:
    prefix = namespace + "/"
    if not key.startswith(prefix):
        raise KeyError(f"key {key!r} is not under namespace {namespace!r}")
    return topic(key[len(prefix):])
