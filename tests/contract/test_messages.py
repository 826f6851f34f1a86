"""Encode / decode / validate, for every key of the topic table."""
import math

import msgpack
import pytest

from common import messages as m
from common.topics import TOPICS
from tests.samples import sample

NAMES = list(TOPICS)


@pytest.mark.parametrize("name", NAMES)
def test_round_trip(name):
    msg = sample(name)
    assert m.decode(m.encode(msg), TOPICS[name].model) == msg


@pytest.mark.parametrize("name", NAMES)
def test_random_bytes_rejected(name):
    with pytest.raises(m.DecodeError):
        m.decode(b"\xc1\x00garbage", TOPICS[name].model)


@pytest.mark.parametrize("name", NAMES)
def test_not_a_map_rejected(name):
    with pytest.raises(m.DecodeError, match="expected a map"):
        m.decode(msgpack.packb([1, 2, 3]), TOPICS[name].model)


@pytest.mark.parametrize("name", NAMES)
def test_missing_header_rejected(name):
    d = sample(name).model_dump()
    del d["header"]
    with pytest.raises(m.DecodeError, match="header"):
        m.decode(msgpack.packb(d, use_bin_type=True), TOPICS[name].model)


@pytest.mark.parametrize("name", NAMES)
def test_nan_and_inf_rejected(name):
    d = sample(name).model_dump()
    for bad in (math.nan, math.inf):
        d["header"]["stamp"] = bad
        with pytest.raises(m.DecodeError, match="stamp"):
            m.decode(msgpack.packb(d, use_bin_type=True), TOPICS[name].model)


@pytest.mark.parametrize("name", NAMES)
def test_wrong_type_rejected(name):
    d = sample(name).model_dump()
    d["header"]["seq"] = "three"
    with pytest.raises(m.DecodeError, match="seq"):
        m.decode(msgpack.packb(d, use_bin_type=True), TOPICS[name].model)


@pytest.mark.parametrize("name", NAMES)
def test_unknown_fields_ignored(name):
    """Schema rule: a newer producer may add fields; an older consumer keeps working."""
    d = sample(name).model_dump()
    d["added_in_a_later_version"] = [1, 2]
    assert m.decode(msgpack.packb(d, use_bin_type=True), TOPICS[name].model) == sample(name)


def test_nested_nan_rejected():
    d = sample("path").model_dump()
    d["points"][1]["x"] = math.nan
    with pytest.raises(m.DecodeError, match="points.1.x"):
        m.decode(msgpack.packb(d, use_bin_type=True), m.Path)
    d = sample("control_cmds").model_dump()
    d["v"] = math.inf
    with pytest.raises(m.DecodeError, match="v"):
        m.decode(msgpack.packb(d, use_bin_type=True), m.ControlCmds)


def test_image_size_must_match():
    d = sample("camera").model_dump()
    d["data"] = d["data"][:-1]
    with pytest.raises(m.DecodeError, match="expected 4x2x3"):
        m.decode(msgpack.packb(d, use_bin_type=True), m.Camera)


def test_oversize_image_rejected():
    d = sample("camera").model_dump()
    d.update(width=1280, height=960, data=bytes(1280 * 960 * 3))
    with pytest.raises(m.DecodeError):
        m.decode(msgpack.packb(d, use_bin_type=True), m.Camera)


def test_too_many_boxes_rejected():
    d = sample("bboxes").model_dump()
    d["boxes"] = d["boxes"] * 6
    with pytest.raises(m.DecodeError, match="boxes"):
        m.decode(msgpack.packb(d, use_bin_type=True), m.BBoxes)


def test_frame_must_be_known():
    d = sample("x_v").model_dump()
    d["header"]["frame"] = "map"
    with pytest.raises(m.DecodeError, match="frame"):
        m.decode(msgpack.packb(d, use_bin_type=True), m.XV)
