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


@pytest.mark.parametrize("kind, radius, rng, bearing", [("object", 0.12, 2.0, 0.0), ("object", 0.3, 1.5, 0.3),
                                                      ("object", 0.4, 4.0, -0.3), ("object", 0.08, 3.0, 0.2),
                                                      ("person", 0.25, 2.5, 0.1)])
def test_extent_through_the_simulated_camera_and_the_robot_depth_lookup(kind, radius, rng, bearing):
    """A body rendered by the simulator, its visible box, the robot-side depth lookup, then object_extent: the
    radius within a pixel of the drawn body's for markers (persons up to +40 %: arms and shoulders) and the
    point on the body (the simulated depth is the body's axis)."""
    from common.loomo import Box
    from services.loomo_sim.camera import RenderBody, SceneRenderer
    from services.loomo_sim.depth import DepthLookup
    cam = PinholeCamera.loomo(2)
    x, y = rng * math.cos(bearing), rng * math.sin(bearing)
    body = RenderBody(kind, x, y, radius, 1.7 if kind == "person" else 5 * radius)
    _, depth, labels = SceneRenderer(cam).render([body], labels=True)
    x0, y0, x1, y1 = labels[0].box
    box = Box((x0 + x1 + 1) / 2, (y0 + y1 + 1) / 2, x1 - x0 + 1, y1 - y0 + 1, 1.0)
    px, py = DepthLookup(cam).position(box, depth)
    cx, cy, r = object_extent(px, py, box.w, focal_length_px(2))
    assert (cx, cy) == (px, py)
    one_px = rng / focal_length_px(2)                      # the box's pixel quantisation, in metres at that range
    assert radius - one_px <= r <= radius * (1.4 if kind == "person" else 1.0) + one_px
    assert math.hypot(cx - x, cy - y) < 0.16 * radius + 0.02


@pytest.mark.parametrize("radius, dist, bearing", [(0.4, 1.2, 0.0), (0.4, 1.2, 0.45), (0.25, 1.6, -0.45),
                                                   (0.08, 3.0, 0.3), (0.4, 0.6, -0.3), (0.3, 6.0, 0.4)])
def test_extent_inverts_the_tangent_bearings_of_a_cylinder(radius, dist, bearing):
    """The box of a cylinder spans fx·tan(b ± a), sin a = r / D: object_extent gives r back exactly, where the
    small-angle form (w·x / 2 fx) was 6 % high at 1.2 m and 11-21 % high off the image centre."""
    fx = focal_length_px(2)
    a = math.asin(radius / dist)
    w = fx * (math.tan(bearing + a) - math.tan(bearing - a))
    x, y = dist * math.cos(bearing), dist * math.sin(bearing)
    assert object_extent(x, y, w, fx)[2] == pytest.approx(radius, rel=1e-9)


def test_extent_unknown_without_a_box_or_behind_the_camera():
    assert object_extent(1.0, 0.2, 0.0, 180.0) == (1.0, 0.2, 0.0)
    assert object_extent(-1.0, 0.2, 30.0, 180.0)[2] == 0.0
    # a box across the whole image at 6 m is not an object 10 m wide
    assert object_extent(6.0, 0.0, 320.0, 180.0)[2] <= 3.0


def test_positions_to_objects_carries_the_radius_of_each_slot():
    objs = positions_to_objects([(2.0, 0.0), None, (1.0, 0.5)], ["object", "object", "person"],
                                [36.0, 10.0, 90.0], 180.0)
    assert [o.label for o in objs] == ["object", "person"]
    # centred: the sides' bearings are ±atan(w / 2 fx), tangent to the circle at the point's distance
    assert objs[0].radius == pytest.approx(2.0 * math.sin(math.atan(0.5 * 36.0 / 180.0)))
    assert objs[1].radius == pytest.approx(math.hypot(1.0, 0.5) * math.sin(0.5 * (
        math.atan(0.5 + 45.0 / 180.0) - math.atan(0.5 - 45.0 / 180.0))), rel=0.02)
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


def test_safety_radius_follows_the_extent_of_objects_and_never_shrinks_a_person():
    assert safety_radius(PC, "object", 0.0, FP) == (PC.safety_radius_object, PC.safety_radius_object - PC.margin_object)
    assert safety_radius(PC, "object", 0.05, FP) == pytest.approx((0.05 + FP + PC.margin_object, 0.05 + FP))
    assert safety_radius(PC, "person", 0.1, FP)[0] == PC.safety_radius_person       # a person's box is his own
    r, contact = safety_radius(PC, "object", 0.4, FP)
    assert r == pytest.approx(0.4 + FP + PC.margin_object) and contact == pytest.approx(0.4 + FP)
    r, contact = safety_radius(PC, "person", 0.3125, FP)             # a 0.3125 m box: a 0.25 m body
    assert r == pytest.approx(PC.safety_radius_person)
    r, contact = safety_radius(PC, "person", 0.5, FP)                # a 0.5 m box: a 0.40 m body
    assert r == pytest.approx(0.4 + FP + PC.margin_person) and contact == pytest.approx(0.4 + FP)


def test_a_wide_map_object_is_a_wide_circle_and_the_fallback_keeps_contact_clear():
    msg = m.MapObj(header=m.Header(stamp=0.0, seq=0, source="t", frame="world"),
                   objects=[m.MappedObject(id=1, x=2.0, y=0.0, label="object", first_seen=0, last_seen=0, n_obs=3,
                                           radius=1.5)])
    (ob,) = obstacles_from_map_obj(msg, PC, FP)
    assert ob.radius == pytest.approx(1.5 + FP + PC.margin_object)
    shrunk = ob.scaled(0.5)
    assert shrunk.radius == pytest.approx(1.5 + FP)                  # contact, not 0.5 x the circle
    assert ob.scaled(0.5, floor=0.08).radius == pytest.approx(1.5 + FP + 0.08)
    assert ob.scaled(0.99, floor=0.5).radius == pytest.approx(ob.radius)   # a floor never grows a circle
    small = Obstacle.static(2, 0.0, 0.0, 0.5, contact_radius=0.37).scaled(0.8)
    assert small.radius == pytest.approx(0.4)
    assert np.all(small.spread == 0)


def test_a_box_cut_by_the_image_side_gives_no_extent():
    from common.loomo import Box
    from services.loomo_gateway.gateway import extent_width
    assert extent_width(Box(100.0, 120.0, 30.0, 60.0, 1.0), 320) == 30.0
    assert extent_width(Box(10.0, 120.0, 20.0, 60.0, 1.0), 320) == 0.0        # touches x = 0
    assert extent_width(Box(310.0, 120.0, 20.0, 60.0, 1.0), 320) == 0.0       # touches x = 320


def test_a_cut_box_gives_the_edge_of_the_body_it_shows():
    """p_obj's edge_y: the base_link y, at the point's depth, of a cut box's side inside the image (the column
    through the intrinsics, positive to the left); None for a box the image does not cut."""
    from common.loomo import Box, principal_column_px
    from services.loomo_gateway.gateway import inner_edge_px
    fx, cx = focal_length_px(2), principal_column_px(2)
    right = Box(300.0, 120.0, 40.0, 200.0, 1.0)       # touches x = 320: the body goes on to the right
    left = Box(12.0, 120.0, 24.0, 200.0, 1.0)         # touches x = 0
    assert inner_edge_px(right, 320) == 280.0 and inner_edge_px(left, 320) == 24.0
    assert inner_edge_px(Box(100.0, 120.0, 30.0, 60.0, 1.0), 320) is None
    x = 2.0
    y_centre = -x * (300.0 - cx) / fx
    objs = positions_to_objects([(x, y_centre), (x, 1.0)], ["person", "person"], [0.0, 30.0], fx,
                                [inner_edge_px(right, 320), None], cx)
    assert objs[0].cut and objs[0].edge_y == pytest.approx(-x * (280.0 - cx) / fx)
    assert objs[0].edge_y > objs[0].y                 # the edge is towards the image centre of the visible part
    assert not objs[1].cut and objs[1].edge_y is None


def test_a_detection_without_extent_does_not_drag_a_known_object():
    """A box cut by the image side gives radius 0 and the bearing of the visible part only: it confirms the
    object but does not move it (a person, who walks, is still moved)."""
    mp = SimpleMapping(min_obs=1)
    pose = (0.0, 0.0, 0.0)
    mp.update([m.ObjectPosition(x=1.0, y=0.6, radius=0.4)], pose, 0.0)
    mp.update([m.ObjectPosition(x=1.15, y=0.45, radius=0.0)], pose, 0.2)
    (o,) = mp.objects
    assert (o.x, o.y, o.radius, o.n_obs) == (1.0, 0.6, 0.4, 2) and o.last_seen == 0.2
    mp.update([m.ObjectPosition(x=2.0, y=0.0, radius=0.25, label="person")], pose, 0.4)
    mp.update([m.ObjectPosition(x=2.2, y=0.0, radius=0.0, label="person")], pose, 0.6)
    person = [o for o in mp.objects if o.label == "person"][0]
    assert person.x > 2.0


@pytest.mark.parametrize("algo", ["simple", "tracking"])
def test_the_sliver_of_a_body_half_hidden_behind_another_is_not_taken_for_the_front_one(algo):
    """Suite cluster_pair: two touching 0.2 m bodies one behind the other; the visible sliver of the back one (r
    0.05, 0.49 m from the front one's centre) was associated within motion_max 0.5 m with the front one, which
    shrank to 0.15 m and moved towards it, and the back one was never mapped (and was hit).  A static object of
    known extent takes detections within its radius + STATIC_GATE_NOISE only: the sliver is an object of its own,
    and the front one keeps its size and place.  Near its centre it still gets its own detections."""
    from services.estimation.mapping import STATIC_GATE_NOISE, TrackingMapping
    cfg = PillarsConfig().estimation.mapping.model_copy(update={"min_obs": 1})
    mp = (TrackingMapping if algo == "tracking" else SimpleMapping).from_config(cfg)
    pose = (0.0, 0.0, 0.0)
    for k in range(5):
        mp.update([m.ObjectPosition(x=1.2, y=0.4, radius=0.2)], pose, 0.1 * k)
    mp.update([m.ObjectPosition(x=1.2 + 0.15, y=0.4, radius=0.2)], pose, 0.5)     # 0.15 m off: its own
    assert len(mp.objects) == 1 and STATIC_GATE_NOISE > 0.15                  # within the gate: the same body
    front = (mp.objects[0].x, mp.objects[0].y, mp.objects[0].radius)
    for k in range(3):
        mp.update([m.ObjectPosition(x=1.70, y=0.40, radius=0.05)], pose, 0.6 + 0.1 * k)
    objs = sorted(mp.objects, key=lambda o: o.x)
    assert len(objs) == 2
    assert (objs[0].x, objs[0].y, objs[0].radius) == front
    assert (objs[1].x, objs[1].y) == pytest.approx((1.70, 0.40)) and objs[1].radius == pytest.approx(0.05)
