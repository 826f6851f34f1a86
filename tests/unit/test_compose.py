"""compose.yaml comes from the process table and is committed up to date."""
import yaml

from common import compose
from common.processes import PROCESSES


def test_committed_compose_up_to_date():
    assert compose.COMPOSE_PATH.read_text() == compose.render(), "run `pillars compose`"


def test_every_process_is_a_service_running_its_module():
    doc = yaml.safe_load(compose.COMPOSE_PATH.read_text())
    assert set(doc["services"]) == {p.name for p in PROCESSES}
    for p in PROCESSES:
        cmd = doc["services"][p.name]["command"]
        assert cmd[:3] == ["python", "-m", p.module]
        if p.role in ("pillar", "gateway"):
            assert doc["services"][p.name]["environment"]["PILLARS_ROUTER"] == compose.ROUTER
