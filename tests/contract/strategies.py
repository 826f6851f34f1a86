"""Hypothesis strategies for every message model, derived from the pydantic field definitions.

`messages(name)` draws valid messages of a topic: every field within its declared constraints (ge/gt/le,
max_length, Literal choices, allow_inf_nan=False), camera images with the exact byte count.  Two float
regimes:
* `wide=True`: any finite float64 the schema allows (what a buggy or hostile producer may legally send);
* default: magnitudes of the robot's world (positions within 50 m, speeds within 5 m/s, angles within
  ±10 rad, stamps near a given time), so that consumer outputs can be checked for sanity, not just survival.
Lists are kept short (`max_list`) so a property test stays fast.
"""
from __future__ import annotations

import types
import typing
from typing import Any, Literal

import annotated_types as at
import numpy as np
from hypothesis import strategies as st
from pydantic import BaseModel

from common import messages as m
from common.topics import TOPICS

# physical bounds by field name (default regime)
PHYSICAL = {
    "x": 50.0, "y": 50.0, "goal_x": 50.0, "goal_y": 50.0, "theta": 10.0, "v": 5.0, "w": 5.0, "vx": 5.0, "vy": 5.0,
    "cx": 700.0, "cy": 500.0, "radius": 2.0,
}
TIME_FIELDS = ("stamp", "image_stamp", "first_seen", "last_seen")
LABELS = st.sampled_from(["object", "person"]) | st.text(max_size=32)


def _bounds(metadata) -> dict:
    b: dict[str, Any] = {}
    for c in metadata:
        if isinstance(c, at.Ge):
            b["min_value"] = c.ge
        elif isinstance(c, at.Gt):
            b["min_value"], b["exclude_min"] = c.gt, True
        elif isinstance(c, at.Le):
            b["max_value"] = c.le
        elif isinstance(c, at.Lt):
            b["max_value"], b["exclude_max"] = c.lt, True
        elif isinstance(c, at.MaxLen):
            b["max_size"] = c.max_length
        elif isinstance(c, at.MinLen):
            b["min_size"] = c.min_length
    return b


def _float(name: str, b: dict, wide: bool, now: float):
    lo, hi = b.get("min_value"), b.get("max_value")
    if not wide:
        if name in TIME_FIELDS:
            lo, hi = max(lo if lo is not None else 0.0, now - 30.0), now + 1.0
        elif name == "t":
            lo, hi = max(lo or 0.0, 0.0), 10.0 if hi is None else hi
        elif name in PHYSICAL:
            r = PHYSICAL[name]
            lo = -r if lo is None else max(lo, -r)
            hi = r if hi is None else min(hi, r)
        else:
            lo = -1e3 if lo is None else lo
            hi = 1e3 if hi is None else min(hi, max(lo + 1.0, 1e3))
    return st.floats(lo, hi, allow_nan=False, allow_infinity=False, exclude_min=b.get("exclude_min", False),
                     exclude_max=b.get("exclude_max", False))


def _int(name: str, b: dict, wide: bool):
    lo, hi = b.get("min_value"), b.get("max_value")
    if b.get("exclude_min"):
        lo += 1
    if b.get("exclude_max"):
        hi -= 1
    if not wide:
        hi = min(hi, lo + 1000) if hi is not None and lo is not None else (hi if hi is not None else (lo or 0) + 1000)
    else:
        hi = (2 ** 63 - 1) if hi is None else hi
    lo = -(2 ** 63) if lo is None else lo
    return st.integers(lo, hi)


def field_strategy(name: str, annotation, metadata, wide: bool, now: float, max_list: int):
    b = _bounds(metadata)
    origin = typing.get_origin(annotation)
    if origin is Literal:
        return st.sampled_from(typing.get_args(annotation))
    if origin in (typing.Union, types.UnionType):
        return st.one_of([field_strategy(name, a, metadata, wide, now, max_list) for a in typing.get_args(annotation)])
    if origin is typing.Annotated:
        base, *extra = typing.get_args(annotation)
        more = [x for e in extra for x in (getattr(e, "metadata", None) or [e])]
        return field_strategy(name, base, list(metadata) + more, wide, now, max_list)
    if origin is list:
        (item,) = typing.get_args(annotation)
        lo, hi = b.get("min_size", 0), min(b.get("max_size", max_list), max(max_list, b.get("min_size", 0)))
        return st.lists(field_strategy(name, item, [], wide, now, max_list), min_size=lo, max_size=hi)
    if origin is dict:
        # header.inputs: Table 1 names -> stamps (time-like floats, as any stamp)
        k, v = typing.get_args(annotation)
        return st.dictionaries(st.sampled_from(sorted(TOPICS)), field_strategy("stamp", v, [], wide, now, max_list),
                               max_size=min(b.get("max_size", max_list), max_list))
    if origin is tuple:
        return st.tuples(*(field_strategy(name, a, [], wide, now, max_list) for a in typing.get_args(annotation)))
    if isinstance(annotation, type) and issubclass(annotation, BaseModel):
        return model_dicts(annotation, wide, now, max_list)
    if annotation is type(None):
        return st.none()
    if annotation is bool:
        return st.booleans()
    if annotation is float:
        return _float(name, b, wide, now)
    if annotation is int:
        return _int(name, b, wide)
    if annotation is str:
        if name == "label":
            return LABELS
        return st.text(max_size=min(b.get("max_size", 16), 16))
    if annotation is bytes:
        return st.binary(max_size=min(b.get("max_size", 64), 64))
    raise TypeError(f"no strategy for field {name}: {annotation!r}")


def model_dicts(model: type[BaseModel], wide: bool = False, now: float = 1000.0, max_list: int = 4):
    """Field dicts that `model` accepts (its model-level validators are enforced by `messages`)."""
    fields = {}
    for name, f in model.model_fields.items():
        s = field_strategy(name, f.annotation, f.metadata, wide, now, max_list)
        if not f.is_required():
            s = st.none() | s          # None here means: leave the field out, use the default
        fields[name] = s
    return st.fixed_dictionaries(fields).map(lambda d: {k: v for k, v in d.items() if v is not None})


@st.composite
def camera_messages(draw, wide: bool = False, now: float = 1000.0, max_side: int | None = None, min_side: int = 1):
    """Camera frames: any size from min_side up to 640x480 (or max_side), noise or a few coloured rectangles."""
    header = draw(model_dicts(m.Header, wide, now))
    w = draw(st.integers(min_side, min(640, max_side or 640)))
    h = draw(st.integers(min_side, min(480, max_side or 480)))
    rng = np.random.default_rng(draw(st.integers(0, 2 ** 32 - 1)))
    if draw(st.booleans()):
        img = rng.integers(0, 256, (h, w, 3), dtype=np.uint8)
    else:
        img = np.empty((h, w, 3), np.uint8)
        img[:] = rng.integers(0, 256, 3)
        for _ in range(draw(st.integers(0, 6))):
            x0, y0 = rng.integers(0, w), rng.integers(0, h)
            x1, y1 = rng.integers(x0, w + 1), rng.integers(y0, h + 1)
            img[y0:y1, x0:x1] = draw(st.sampled_from([(0, 220, 230), (200, 90, 30), (20, 20, 20), (0, 0, 255)]))
    return m.Camera(header=header, width=w, height=h, encoding=draw(st.sampled_from(["bgr8", "rgb8"])),
                    data=img.tobytes())


def messages(name: str, wide: bool = False, now: float = 1000.0, max_list: int = 4):
    model = TOPICS[name].model
    if model is m.Camera:
        return camera_messages(wide=wide, now=now)
    return model_dicts(model, wide, now, max_list).map(model.model_validate)
