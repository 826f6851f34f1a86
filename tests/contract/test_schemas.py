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
    assert schema.table_entry(s)["key"] == f"<namespace>/{name}"
    assert schema.table_entry(s)["table1"] == TOPICS[name].n
    assert "header" in s["required"]


# The JSON Schema 2020-12 vocabularies (core, applicator, unevaluated, validation, meta-data, format-annotation,
# content): a strict validator (ajv's strict mode) rejects any other keyword
KEYWORDS_2020_12 = {
    "$schema", "$id", "$ref", "$anchor", "$dynamicRef", "$dynamicAnchor", "$vocabulary", "$comment", "$defs",
    "prefixItems", "items", "contains", "additionalProperties", "properties", "patternProperties", "dependentSchemas",
    "propertyNames", "if", "then", "else", "allOf", "anyOf", "oneOf", "not", "unevaluatedItems",
    "unevaluatedProperties", "type", "const", "enum", "multipleOf", "maximum", "exclusiveMaximum", "minimum",
    "exclusiveMinimum", "maxLength", "minLength", "pattern", "maxItems", "minItems", "uniqueItems", "maxContains",
    "minContains", "maxProperties", "minProperties", "required", "dependentRequired", "title", "description",
    "default", "deprecated", "readOnly", "writeOnly", "examples", "format", "contentEncoding", "contentMediaType",
    "contentSchema"}
FORMATS_2020_12 = {"date-time", "date", "time", "duration", "email", "idn-email", "hostname", "idn-hostname", "ipv4",
                   "ipv6", "uri", "uri-reference", "iri", "iri-reference", "uuid", "uri-template", "json-pointer",
                   "relative-json-pointer", "regex"}


def _schema_nodes(node, where="#"):
    """Every subschema of a schema (dicts in schema positions), with its location."""
    if not isinstance(node, dict):
        return
    yield where, node
    for k in ("properties", "patternProperties", "$defs", "dependentSchemas"):
        for name, sub in node.get(k, {}).items():
            yield from _schema_nodes(sub, f"{where}/{k}/{name}")
    for k in ("items", "additionalProperties", "contains", "not", "if", "then", "else", "propertyNames",
              "unevaluatedItems", "unevaluatedProperties", "contentSchema"):
        if isinstance(node.get(k), dict):
            yield from _schema_nodes(node[k], f"{where}/{k}")
    for k in ("allOf", "anyOf", "oneOf", "prefixItems"):
        for i, sub in enumerate(node.get(k, [])):
            yield from _schema_nodes(sub, f"{where}/{k}/{i}")


@pytest.mark.parametrize("name", list(TOPICS))
def test_schemas_use_standard_keywords_only(name):
    """Strict validators take the schemas: only 2020-12 keywords and formats, and the meta-schema holds."""
    jsonschema = pytest.importorskip("jsonschema")
    s = json.loads((schema.SCHEMA_DIR / f"{name}.json").read_text())
    jsonschema.Draft202012Validator.check_schema(s)
    for where, node in _schema_nodes(s):
        unknown = set(node) - KEYWORDS_2020_12
        assert not unknown, f"{name}: {where}: non-standard keyword(s) {sorted(unknown)}"
        assert node.get("format", "uri") in FORMATS_2020_12, f"{name}: {where}: format {node['format']!r}"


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
