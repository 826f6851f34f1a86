"""Loomo gateway pieces without Zenoh: the command gate (deadline, invalid commands) and box rescaling."""
import logging

import pytest

from common import loomo as lp
from common import messages as m
from services.loomo_gateway.command_gate import CommandGate
from services.loomo_gateway.gateway import (bboxes_to_boxes, depth_frame_mismatch, person_depth_implausible,
                                            positions_to_objects)


def hdr(valid=True, stamp=1.0):
    return m.Header(stamp=stamp, seq=0, source="control", frame="world", valid=valid)


def test_command_gate_deadline_on_receipt_time(caplog):
    gate = CommandGate(0.6)
    assert gate.command(0.0) == (0.0, 0.0)                 # nothing received yet
    # the deadline runs from receipt (pipeline clock), not from the stamp
    assert gate.accept(m.ControlCmds(header=hdr(stamp=9.5), v=0.3, w=-0.1), received=10.0)
    assert gate.command(10.5) == (0.3, -0.1)
    with caplog.at_level(logging.INFO, logger="loomo_gateway"):
        assert gate.command(10.61) == (0.0, 0.0)
        assert gate.command(10.7) == (0.0, 0.0)
        assert gate.command(11.0) == (0.0, 0.0)
    assert sum("no fresh control_cmds" in r.message for r in caplog.records) == 1   # logged once
    gate.accept(m.ControlCmds(header=hdr(stamp=12.0), v=0.2, w=0.0), received=12.0)
    caplog.clear()
    with caplog.at_level(logging.INFO, logger="loomo_gateway"):
        assert gate.command(12.05) == (0.2, 0.0)
        assert gate.command(12.1) == (0.2, 0.0)
    assert sum("resumed" in r.message for r in caplog.records) == 1


def test_command_gate_sends_nothing_computed_before_the_robot_came_back():
    gate = CommandGate(0.6)
    gate.accept(m.ControlCmds(header=hdr(stamp=10.0), v=0.3, w=0.0), received=10.0)
    assert gate.command(10.1) == (0.3, 0.0)
    gate.hold_until_state()                               # the command port reconnected at 10.2
    assert gate.command(10.25) == (0.0, 0.0)              # fresh by its receipt, but for the robot of before
    gate.accept(m.ControlCmds(header=hdr(stamp=10.3), v=0.3, w=0.0), received=10.3)
    assert gate.command(10.32) == (0.0, 0.0)              # no state from the robot yet
    gate.state_received(10.35)
    gate.state_received(10.40)                            # (only the first one after the reconnect counts)
    assert gate.command(10.36) == (0.0, 0.0)              # computed before that state
    gate.accept(m.ControlCmds(header=hdr(stamp=10.5), v=0.2, w=0.1), received=10.5)
    assert gate.command(10.55) == (0.2, 0.1)


def test_command_gate_refuses_invalid_foreign_stale_and_over_the_limits():
    gate = CommandGate(0.6, v_limit=0.5, w_limit=1.0, source="control", frame="world")
    ok = m.Header(stamp=5.0, seq=0, source="control", frame="world")
    assert gate.accept(m.ControlCmds(header=ok, v=0.5, w=-1.0), received=5.0)             # at the limits: passes
    for h, v, w, reason in [(ok, 0.51, 0.0, "limits"), (ok, 0.0, 1.01, "limits"),
                            (ok.model_copy(update={"source": "teleop"}), 0.1, 0.0, "source"),
                            (ok.model_copy(update={"frame": "odom"}), 0.1, 0.0, "source"),
                            (ok.model_copy(update={"stamp": 4.3}), 0.1, 0.0, "stale"),
                            (ok.model_copy(update={"stamp": 5.7}), 0.1, 0.0, "stale")]:
        assert not gate.accept(m.ControlCmds(header=h, v=v, w=w), received=5.0), reason
    assert gate.refused == {"limits": 2, "source": 2, "stale": 2}
    assert gate.command(5.1) == (0.5, -1.0)                # the refused ones changed nothing


def test_command_gate_refuses_invalid():
    gate = CommandGate(0.6)
    gate.accept(m.ControlCmds(header=hdr(), v=0.1, w=0.0), received=1.0)
    assert not gate.accept(m.ControlCmds(header=hdr(valid=False), v=0.5, w=0.5), received=1.1)
    assert gate.command(1.2) == (0.1, 0.0)
    assert gate.command(1.7) == (0.0, 0.0)                 # an invalid message does not refresh the deadline
    assert gate.rejected == 1
    with pytest.raises(Exception):                          # NaN never gets as far as the gate
        m.ControlCmds(header=hdr(), v=float("nan"), w=0.0)


def test_bboxes_rescaled_to_robot_image_and_capped():
    boxes = [m.BBox(cx=160, cy=120, w=40, h=80), m.BBox(cx=10, cy=20, w=4, h=6, label="person")]
    msg = m.BBoxes(header=m.Header(stamp=1, seq=0, source="p", frame="camera"), image_width=320, image_height=240,
                   image_stamp=1, boxes=boxes)
    out = bboxes_to_boxes(msg, 160, 120)
    assert out == [lp.Box(80, 60, 20, 40, 1.0), lp.Box(5, 10, 2, 3, 1.0)]
    frame = lp.encode_boxes(out)
    assert lp.decode_boxes(frame)[:2] == out


def test_positions_to_objects_keeps_non_empty_slots():
    objs = positions_to_objects([(1.0, 0.0), None, (0.0, 0.5), None, None])
    assert [(o.x, o.y, o.label) for o in objs] == [(1.0, 0.0, "object"), (0.0, 0.5, "object")]


def test_a_person_answered_further_than_his_box_height_allows_is_dropped():
    """two_persons: a crosser 1 m away, his box 217 px tall in the 320 x 240 image, was answered at 2.5 m (the
    lookup missed him while the robot turned) and taken for a walker further out.  No person is over 2.1 m:
    a box h px tall is at most 2.1 fy / h away (times the slack for regressed box edges)."""
    fy = lp.focal_length_px(2)                       # the 320 x 240 image: about 180 px
    h_1m = 1.7 * fy / 1.0                            # a 1.7-m person at 1 m, cut by the image (240 px): still tall
    assert person_depth_implausible((2.5, -1.7), 217.0, fy)
    assert not person_depth_implausible((1.0, -0.3), 217.0, fy)
    # a whole person at 1-6 m, 1.5-2.0 m tall, answered at his depth +10 %: kept
    for x in (1.0, 2.0, 4.0, 6.0):
        for height in (1.5, 1.7, 2.0):
            assert not person_depth_implausible((1.1 * x, 0.0), height * fy / x, fy), (x, height)
    # where the image cuts his box (only its visible part), the bound holds all the more
    assert not person_depth_implausible((1.0, 0.0), min(h_1m, 240.0), fy)
    # no height: no evidence, kept
    assert not person_depth_implausible((9.0, 0.0), 0.0, fy)


def test_depth_frame_mismatch_drops_a_slot_the_turn_moved_off_its_box():
    """The robot looks boxes up in its newest depth image: a turn between the boxes' image and that one moves the
    object across the image; more than half its box's width and the lookup measured something else."""
    fx = lp.focal_length_px(1)
    p = (2.0, 0.3)                                   # a marker 2 m ahead, 0.3 m to the left
    pose = (0.0, 0.0, 0.0)
    # 0.1 s at 1 rad/s: the column moves fx * (tan 8.5° − tan(8.5° − 5.7°)) ≈ 31 px, more than half a 20-px box
    assert depth_frame_mismatch(p, pose, (0.0, 0.0, 0.1), 20.0, fx)
    assert not depth_frame_mismatch(p, pose, (0.0, 0.0, 0.1), 80.0, fx)      # a wide box still covers it
    # 0.1 s at 0.1 rad/s: 3 px, kept
    assert not depth_frame_mismatch(p, pose, (0.0, 0.0, 0.01), 20.0, fx)
    # driving straight at 0.5 m/s for 0.1 s barely moves an object 2 m ahead
    assert not depth_frame_mismatch(p, pose, (0.05, 0.0, 0.0), 20.0, fx)
    # behind the camera in the depth frame: nothing of it can be in the lookup
    assert depth_frame_mismatch((0.5, 0.0), pose, (0.0, 0.0, 2.0), 200.0, fx)
    # no width or no focal length: no evidence, kept
    assert not depth_frame_mismatch(p, pose, (0.0, 0.0, 0.5), 0.0, fx)
