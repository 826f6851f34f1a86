"""Object extent (issue 11): box width + depth -> radius in p_obj, fused in map_obj, passed on in t_obj, and the
planner's circle sized by it (never a small point for a wide object, never shrunk below contact)."""
import math

import numpy as np
import pytest

from common import messages as m
from common.config import PillarsConfig
from common.loomo import focal_length_px
from services.estimation.mapping import SimpleMapping
from services.loomo_gateway.gateway import object_extent, positions_to_objects
from services.loomo_sim.camera import PinholeCamera
from services.planning.obstacles import Obstacle, obstacles_from_map_obj, safety_radius
from services.prediction.linear import ConstantVelocityPredictor, Observation

CFG = PillarsConfig()
PC = CFG.planning
FP = CFG.robot.footprint_radius


@pytest.mark.parametrize("radius, x, y", [(0.12, 2.0, 0.0), (0.3, 1.5, 0.4), (0.4, 4.0, -1.0)])
def test_extent_of_a_cylinder_from_its_projected_width(radius, x, y):
    """A cylinder of radius r whose front face is at (x, y): its image width through the Loomo intrinsics at
    the face's z-depth gives r back, and the centre lies r further along the ray."""
    cam = PinholeCamera.loomo(2)
    d = math.hypot(x, y)
    # the camera sees the cylinder's silhouette: width 2 r at the depth of its centre, about the face's depth
    z_centre = x * (d + radius) / d
    u0, u1 = cam.project(z_centre, y * (d + radius) / d + radius, 0.8)[0], cam.project(
        z_centre, y * (d + radius) / d - radius, 0.8)[0]
    w_px = float(u1 - u0)
    cx, cy, r = object_extent(x, y, w_px, focal_length_px(2))
    assert r == pytest.approx(radius, rel=1e-6)
    assert math.hypot(cx, cy) == pytest.approx(d + r)
    assert math.atan2(cy, cx) == pytest.approx(math.atan2(y, x))


def test_extent_unknown_without_a_box_or_behind_the_camera():
    assert object_extent(1.0, 0.2, 0.0, 180.0) == (1.0, 0.2, 0.0)
    assert object_extent(-1.0, 0.2, 30.0, 180.0)[2] == 0.0
    # a box across the whole image at 6 m is not an object 10 m wide
    assert object_extent(6.0, 0.0, 320.0, 180.0)[2] <= 3.0


def test_positions_to_objects_carries_the_radius_of_each_slot():
    objs = positions_to_objects([(2.0, 0.0), None, (1.0, 0.5)], ["object", "object", "person"],
                                [36.0, 10.0, 90.0], 180.0)
    assert [o.label for o in objs] == ["object", "person"]
    k = 0.1                                                     # 36 px / (2 x 180 px)
    assert objs[0].radius == pytest.approx(k * 2.0 / (1 - k))
    assert objs[1].radius > 0.5 * 90.0 * 1.0 / 180.0            # the face is nearer than the centre
    assert all(isinstance(o, m.ObjectPosition) for o in objs)
    # without widths the radius is unknown (0) and the positions are the robot's
    assert [(o.x, o.y, o.radius) for o in positions_to_objects([(2.0, 0.0)], ["object"])] == [(2.0, 0.0, 0.0)]


def test_mapping_fuses_the_radius_and_keeps_it_through_detections_without_one():
    mp = SimpleMapping(min_obs=1)
    pose = (0.0, 0.0, 0.0)
    mp.update([m.ObjectPosition(x=2.0, y=0.0, radius=0.30)], pose, 0.0)
    mp.update([m.ObjectPosition(x=2.0, y=0.0, radius=0.34)], pose, 0.2)
    assert mp.objects[0].radius == pytest.approx(0.32)
    mp.update([m.ObjectPosition(x=2.0, y=0.0)], pose, 0.4)          # radius 0: not estimated this time
    assert mp.objects[0].radius == pytest.approx(0.32)


def test_prediction_passes_the_radius_on_to_t_obj():
    pr = ConstantVelocityPredictor(horizon=1.0, n_pred=2, n_past=2)
    traj = pr.update([Observation(3, 0.0, 1.0, 0.0, "person", 0.27)], 0.1)
    assert traj[0].radius == pytest.approx(0.27)


def test_safety_radius_grows_with_extent_and_never_below_the_default():
    assert safety_radius(PC, "object", 0.0, FP) == (PC.safety_radius_object, PC.safety_radius_object - PC.margin_object)
    assert safety_radius(PC, "object", 0.05, FP)[0] == PC.safety_radius_object        # a thin pole: the default
    r, contact = safety_radius(PC, "object", 0.4, FP)
    assert r == pytest.approx(0.4 + FP + PC.margin_object) and contact == pytest.approx(0.4 + FP)
    r, contact = safety_radius(PC, "person", 0.35, FP)
    assert r == pytest.approx(0.35 + FP + PC.margin_person) and contact == pytest.approx(0.35 + FP)


def test_a_wide_map_object_is_a_wide_circle_and_the_fallback_keeps_contact_clear():
    msg = m.MapObj(header=m.Header(stamp=0.0, seq=0, source="t", frame="world"),
                   objects=[m.MappedObject(id=1, x=2.0, y=0.0, label="object", first_seen=0, last_seen=0, n_obs=3,
                                           radius=1.5)])
    (ob,) = obstacles_from_map_obj(msg, PC, FP)
    assert ob.radius == pytest.approx(1.5 + FP + PC.margin_object)
    shrunk = ob.scaled(0.5)
    assert shrunk.radius == pytest.approx(1.5 + FP)                  # contact, not 0.5 x the circle
    small = Obstacle.static(2, 0.0, 0.0, 0.5, contact_radius=0.37).scaled(0.8)
    assert small.radius == pytest.approx(0.4)
    assert np.all(small.spread == 0)


def test_a_box_cut_by_the_image_side_gives_no_extent():
    from common.loomo import Box
    from services.loomo_gateway.gateway import extent_width
    assert extent_width(Box(100.0, 120.0, 30.0, 60.0, 1.0), 320) == 30.0
    assert extent_width(Box(10.0, 120.0, 20.0, 60.0, 1.0), 320) == 0.0        # touches x = 0
    assert extent_width(Box(310.0, 120.0, 20.0, 60.0, 1.0), 320) == 0.0       # touches x = 320
