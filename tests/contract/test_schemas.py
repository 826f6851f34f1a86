"""The committed JSON Schemas are what the models generate, and real messages validate against them."""
import copy
import json

import msgpack
import pytest

from common import messages as m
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


# ---- the schemas against the models ------------------------------------------------------------------------
def _validator(name):
    jsonschema = pytest.importorskip("jsonschema")
    return jsonschema.Draft202012Validator(json.loads((schema.SCHEMA_DIR / f"{name}.json").read_text()))


def _jsonable(x):
    """A msgpack-decoded payload as JSON Schema sees it: bin -> string of the same length."""
    if isinstance(x, bytes):
        return x.decode("latin-1")
    if isinstance(x, dict):
        return {k: _jsonable(v) for k, v in x.items()}
    if isinstance(x, list):
        return [_jsonable(v) for v in x]
    return x


@pytest.mark.parametrize("name", list(TOPICS))
def test_every_valid_message_validates_against_its_schema(name):
    """Hypothesis: whatever the model accepts (any finite float, any length up to the limits) the exported
    schema accepts too, on the wire form (msgpack decoded)."""
    from hypothesis import HealthCheck, given, settings

    from tests.contract.strategies import camera_messages, messages
    validator = _validator(name)
    strategy = camera_messages(wide=True, max_side=48) if name == "camera" else messages(name, wide=True)

    @settings(max_examples=40, deadline=None, derandomize=True, suppress_health_check=[HealthCheck.too_slow])
    @given(msg=strategy)
    def check(msg):
        wire = msgpack.unpackb(m.encode(msg), raw=False)
        errors = [e.message for e in validator.iter_errors(_jsonable(wire))]
        assert not errors

    check()


def _leaves(d, path=()):
    for k, v in (d.items() if isinstance(d, dict) else enumerate(d)):
        if isinstance(v, (dict, list)) and v:
            yield from _leaves(v, path + (k,))
        else:
            yield path + (k,), v


def _mutations(name):
    """(description, wire dict) that break the declared types, required fields and bounds."""
    good = sample(name).model_dump()
    for path, v in _leaves(good):
        bad = "not a number" if isinstance(v, (int, float)) and not isinstance(v, bool) else 12345
        if isinstance(v, bool) or v is None:         # (an optional field's null: a list is no scalar)
            bad = [True]
        d = copy.deepcopy(good)
        _set(d, path, bad)
        yield f"wrong type at {'.'.join(map(str, path))}", d
    for path, v in [(("header", "seq"), -1), (("header", "stamp"), -0.5), (("header", "frame"), "map")]:
        d = copy.deepcopy(good)
        _set(d, path, v)
        yield f"out of range {'.'.join(path)}={v}", d
    model = TOPICS[name].model
    for f, info in model.model_fields.items():
        if info.is_required():
            d = copy.deepcopy(good)
            del d[f]
            yield f"missing {f}", d
    for f, hf in m.Header.model_fields.items():
        if hf.is_required():
            d = copy.deepcopy(good)
            del d["header"][f]
            yield f"missing header.{f}", d


def _set(d, path, value):
    for k in path[:-1]:
        d = d[k]
    d[path[-1]] = value


@pytest.mark.parametrize("name", list(TOPICS))
def test_schema_and_model_reject_the_same_mutations(name):
    validator = _validator(name)
    n = 0
    for what, d in _mutations(name):
        schema_rejects = bool(list(validator.iter_errors(_jsonable(d))))
        try:
            m.decode(msgpack.packb(d, use_bin_type=True), TOPICS[name].model)
            model_rejects = False
        except m.DecodeError:
            model_rejects = True
        assert schema_rejects and model_rejects, f"{name}: {what}: schema rejects {schema_rejects}, " \
                                                 f"model rejects {model_rejects}"
        n += 1
    assert n >= 8


def test_numeric_strings_rejected_like_the_schema():
    d = sample("control_cmds").model_dump()
    d["v"] = "0.25"
    assert list(_validator("control_cmds").iter_errors(_jsonable(d)))
    with pytest.raises(m.DecodeError):
        m.decode(msgpack.packb(d, use_bin_type=True), m.ControlCmds)
