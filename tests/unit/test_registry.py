"""The algorithm tables: each one's names are exactly the choices its configuration field accepts, every entry
loads and builds from the default configuration's section, and an unknown name is a clear error."""
from __future__ import annotations

import subprocess
import sys
import typing

import pytest
from pydantic import BaseModel

from common.config import PillarsConfig
from common.registry import Registry
from services.control.algorithms import CONTROL_ALGOS
from services.estimation.algorithms import MAPPING_ALGOS, ROBOT_STATE_ALGOS
from services.perception.algorithms import DETECTORS
from services.prediction.algorithms import PREDICTORS

REGISTRIES = [DETECTORS, ROBOT_STATE_ALGOS, MAPPING_ALGOS, PREDICTORS, CONTROL_ALGOS]
# planning.algo has no table: "straight" is the Planner with its PRRT* step switched off, not another class
# (services/planning/planner.py); this pins its choices, so a new one is seen to need a place in Planner.
PLANNING_ALGOS = ("prrt_star", "straight")


def field_choices(path: str) -> tuple[str, ...]:
    """The Literal[...] choices of a dotted configuration field, e.g. "estimation.mapping.algo"."""
    model: type[BaseModel] = PillarsConfig
    *sections, name = path.split(".")
    for s in sections:
        model = model.model_fields[s].annotation
    annotation = model.model_fields[name].annotation
    assert typing.get_origin(annotation) is typing.Literal, f"{path} is not a Literal"
    return typing.get_args(annotation)


def algo_fields(model: type[BaseModel] = PillarsConfig, prefix: str = "") -> list[str]:
    """Every field named `algo` in the configuration, as dotted paths."""
    out = []
    for name, f in model.model_fields.items():
        if name == "algo":
            out.append(prefix + name)
        elif isinstance(f.annotation, type) and issubclass(f.annotation, BaseModel):
            out += algo_fields(f.annotation, f"{prefix}{name}.")
    return out


@pytest.mark.parametrize("registry", REGISTRIES, ids=lambda r: r.field)
def test_names_are_the_config_choices(registry):
    assert set(registry.names()) == set(field_choices(registry.field))


def test_every_algo_field_has_a_table():
    covered = {r.field for r in REGISTRIES} | {"planning.algo"}
    assert set(algo_fields()) == covered
    assert field_choices("planning.algo") == PLANNING_ALGOS


@pytest.mark.parametrize("registry", [DETECTORS, ROBOT_STATE_ALGOS, MAPPING_ALGOS, PREDICTORS],
                         ids=lambda r: r.field)
def test_every_entry_builds_from_the_default_config(registry):
    cfg = PillarsConfig()
    section = {"perception.algo": (cfg.perception,), "estimation.algo": (cfg.estimation, cfg.robot),
               "estimation.mapping.algo": (cfg.estimation.mapping, cfg.robot),
               "prediction.algo": (cfg.prediction,)}[registry.field]
    for name in registry.names():
        assert type(registry.make(name, *section)) is registry.get(name)


def test_the_mpc_entry_resolves():
    # built in test_control (CasADi takes seconds to build one); here only that the entry loads
    assert hasattr(CONTROL_ALGOS.get("mpc"), "from_config")


def test_unknown_name_names_the_field_and_the_known_ones():
    with pytest.raises(ValueError, match=r"unknown estimation\.mapping\.algo 'kalman'; known: simple, tracking"):
        MAPPING_ALGOS.make("kalman", PillarsConfig().estimation.mapping)
    with pytest.raises(ValueError, match=r"unknown perception\.algo 'yolo'"):
        DETECTORS.get("yolo")
    assert "yolo" not in DETECTORS and "hog" in DETECTORS


class _Algo:
    def __init__(self, k):
        self.k = k

    @classmethod
    def from_config(cls, k):
        return cls(k)


def test_loaders_run_once_and_only_when_asked():
    calls = []

    def loader():
        calls.append(1)
        return _Algo

    reg = Registry("x.algo", {"plain": _Algo, "lazy": loader, "named": f"{__name__}:_Algo"})
    assert reg.names() == ("plain", "lazy", "named")
    assert calls == []
    assert reg.make("lazy", 3).k == 3 and reg.get("lazy") is _Algo
    assert calls == [1]
    assert reg.get("named") is _Algo and reg.make("plain", 1).k == 1


def test_person_detectors_load_on_first_use():
    """Importing the perception table (and the service) does not import person.py: a marker-only pipeline
    never loads cv2's HOG model; asking for "hog" does."""
    code = ("import sys, services.perception.service\n"
            "from services.perception.algorithms import DETECTORS\n"
            "assert 'services.perception.person' not in sys.modules\n"
            "DETECTORS.get('hog')\n"
            "assert 'services.perception.person' in sys.modules\n")
    subprocess.run([sys.executable, "-c", code], check=True)
