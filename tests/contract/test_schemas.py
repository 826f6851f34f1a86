"""The committed JSON Schemas are what the models generate, and real messages validate against them."""
import json

import pytest

from common import schema
from common.topics import TOPICS
from tests.samples import sample


def test_committed_schemas_up_to_date():
    assert schema.stale() == [], "run `pillars schema --write` and commit schemas/"


@pytest.mark.parametrize("name", list(TOPICS))
def test_schema_describes_key(name):
    s = json.loads((schema.SCHEMA_DIR / f"{name}.json").read_text())
    assert s["x-pillars"]["key"] == f"<namespace>/{name}"
    assert s["x-pillars"]["table1"] == TOPICS[name].n
    assert "header" in s["required"]


@pytest.mark.parametrize("name", list(TOPICS))
def test_sample_validates_against_schema(name):
    jsonschema = pytest.importorskip("jsonschema")
    s = json.loads((schema.SCHEMA_DIR / f"{name}.json").read_text())
    doc = sample(name).model_dump(mode="json")
    jsonschema.validate(doc, s)
    doc["header"]["seq"] = -1
    with pytest.raises(jsonschema.ValidationError):
        jsonschema.validate(doc, s)
