"""Language-neutral description of every key's payload: JSON Schema generated from the message models.

The files under schemas/ are committed; tests/contract/test_schemas.py fails when they are out of date
(regenerate with `pillars schema --write`).  On the wire the payload is msgpack: JSON Schema "string" with
contentMediaType "application/octet-stream" is a msgpack bin, "number" a float64, "integer" an int.  Only
2020-12 keywords: the topic table entry is JSON text in `$comment` (table_entry).
"""
from __future__ import annotations

import json
from pathlib import Path

from common.topics import TOPICS

SCHEMA_DIR = Path(__file__).resolve().parent.parent / "schemas"


def topic_schema(name: str, namespace: str = "loomo") -> dict:
    t = TOPICS[name]
    schema = t.model.model_json_schema()
    schema["$schema"] = "https://json-schema.org/draft/2020-12/schema"
    schema["$id"] = f"pillars/{name}.json"
    # the topic table entry, as JSON text in the standard $comment: a vendor keyword ("x-pillars" before) made
    # strict validators (ajv's strict mode) reject every schema
    schema["$comment"] = json.dumps({
        "topic": name, "table1": t.n, "key": t.key(namespace).replace(namespace, "<namespace>", 1),
        "description": t.description, "frame": t.frame, "publisher": t.publisher,
        "subscribers": list(t.subscribers), "nominal_hz": round(t.nominal_hz, 3), "rate_param": t.rate_param,
        "encoding": "msgpack map (see docs/wire-format.md)",
    }, sort_keys=True)
    return _standard(schema)


def _standard(node):
    """Pydantic's `format: binary` (not a 2020-12 format) -> contentMediaType application/octet-stream, the
    standard annotation of a byte string (a msgpack bin on the wire)."""
    if isinstance(node, dict):
        out = {k: _standard(v) for k, v in node.items()}
        if out.get("format") == "binary":
            del out["format"]
            out["contentMediaType"] = "application/octet-stream"
        return out
    if isinstance(node, list):
        return [_standard(v) for v in node]
    return node


def table_entry(schema: dict) -> dict:
    """The topic table entry a schema carries ($comment)."""
    return json.loads(schema["$comment"])


def render_all() -> dict[str, str]:
    return {f"{n}.json": json.dumps(topic_schema(n), indent=2, sort_keys=True) + "\n" for n in TOPICS}


def write_all(directory: Path = SCHEMA_DIR) -> list[Path]:
    directory.mkdir(parents=True, exist_ok=True)
    out = []
    for fname, text in render_all().items():
        p = directory / fname
        p.write_text(text)
        out.append(p)
    return out


def stale(directory: Path = SCHEMA_DIR) -> list[str]:
    """Files that are missing or differ from what the models generate."""
    bad = []
    for fname, text in render_all().items():
        p = directory / fname
        if not p.exists() or p.read_text() != text:
            bad.append(fname)
    return bad
