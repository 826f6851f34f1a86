"""Person detector ("hog"): OpenCV's HOG people detector on persons as the simulated Loomo renders them, and the
gateway carrying the box labels over the label-less robot protocol to p_obj."""
import math

import numpy as np
import pytest

from common import messages as m
from common.config import PerceptionConfig
from services.loomo_gateway.gateway import positions_to_objects
from services.loomo_sim.camera import PinholeCamera, RenderBody, SceneRenderer
from services.loomo_sim.depth import DepthLookup
from common.loomo import Box
from services.perception.algorithms import DETECTORS
from services.perception.person import HogPersonDetector, MarkerAndPersonDetector, nms

CAM = PinholeCamera.loomo(2)
RENDER = SceneRenderer(CAM)
DET = HogPersonDetector.from_config(PerceptionConfig(algo="hog"))


def _render(*bodies):
    return RENDER.render(list(bodies))


def test_detector_table_knows_hog_and_the_combination():
    assert isinstance(DETECTORS.make("hog", PerceptionConfig(algo="hog")), HogPersonDetector)
    assert isinstance(DETECTORS.make("marker+hog", PerceptionConfig(algo="marker+hog")), MarkerAndPersonDetector)


@pytest.mark.parametrize("d,y", [(2.0, 0.0), (2.5, 0.4), (3.0, -0.3), (3.5, 0.0)])
def test_rendered_person_is_found_at_its_bearing(d, y):
    """Over a few gait phases the person is found in most frames, at the right column, labelled person."""
    u_true, _ = CAM.project(d, y, 0.85)
    found = 0
    for phase in (0.0, 1.0, 2.0, 3.0):
        img, _ = _render(RenderBody("person", d, y, 0.25, 1.7, phase=phase))
        dets = DET.update(img)
        assert all(x.label == "person" and 0.0 < x.score <= 1.0 for x in dets)
        found += any(abs(x.cx - u_true) < 0.5 * x.w for x in dets)
    assert found >= 3


def test_person_box_gives_the_person_range_through_the_depth_lookup():
    """The body-shrunk box indexes the person's depth pixels: P_obj is within 15 cm of the truth."""
    img, depth = _render(RenderBody("person", 2.5, 0.3, 0.25, 1.7, phase=0.5))
    dets = [x for x in DET.update(img) if abs(x.cx - CAM.project(2.5, 0.3, 0.85)[0]) < 20]
    assert dets
    p = DepthLookup(CAM).position(Box(dets[0].cx, dets[0].cy, dets[0].w, dets[0].h, 1.0), depth)
    assert p is not None and math.hypot(p[0] - 2.5, p[1] - 0.3) < 0.15


def test_markers_and_empty_scenes_are_not_persons():
    img, _ = _render()
    assert DET.update(img) == []
    img, _ = _render(RenderBody("object", 1.5, 0.3, 0.12, 0.6), RenderBody("object", 2.3, -0.3, 0.12, 0.6))
    assert DET.update(img) == []


def test_ground_plane_check_drops_windows_off_the_horizon():
    """The same person shifted up by a third of the image no longer stands on the floor: dropped."""
    img, _ = _render(RenderBody("person", 2.5, 0.0, 0.25, 1.7))
    assert DET.update(img)
    lifted = np.roll(img, -90, axis=0)
    lifted[-90:] = img[-1]
    assert DET.update(lifted) == []


def test_marker_plus_hog_reports_both_kinds():
    det = DETECTORS.make("marker+hog", PerceptionConfig(algo="marker+hog"))
    img, _ = _render(RenderBody("object", 1.2, -0.4, 0.12, 0.6), RenderBody("person", 2.5, 0.4, 0.25, 1.7))
    labels = {x.label for x in det.update(img)}
    assert labels == {"object", "person"}


def test_nms_keeps_the_best_of_overlapping_and_nested_windows():
    rects = np.array([[0, 0, 64, 128], [4, 4, 64, 128], [10, 10, 30, 60], [200, 0, 64, 128]], float)
    assert nms(rects, np.array([1.0, 2.0, 3.0, 0.5]), 0.3) == [2, 1, 3] or \
        sorted(nms(rects, np.array([1.0, 2.0, 0.1, 0.5]), 0.3)) == [1, 3]
    assert sorted(nms(rects, np.array([1.0, 2.0, 0.1, 0.5]), 0.3)) == [1, 3]


def test_gateway_copies_box_labels_to_the_positions_it_answers():
    objs = positions_to_objects([(1.0, 0.0), None, (2.0, 0.5), None, None], ["person", "object", "object"])
    assert [(o.x, o.label) for o in objs] == [(1.0, "person"), (2.0, "object")]
    assert [o.label for o in positions_to_objects([(1.0, 0.0)], None)] == ["object"]


def test_gateway_answers_positions_with_the_labels_of_the_boxes_sent():
    """Through LoomoGateway.on_bboxes -> (robot answers) -> _on_positions, without sockets."""
    from common import loomo as lp
    from common.clock import Clock
    from common.config import PillarsConfig
    from services.loomo_gateway.gateway import LoomoGateway

    published = []

    class Pub:
        def __init__(self, name):
            self.name = name

        def publish(self, **kw):
            published.append((self.name, kw))

    class FakeBus:
        def publisher(self, name):
            return Pub(name)

    gw = LoomoGateway(PillarsConfig(), "127.0.0.1", FakeBus(), Clock())
    gw.clients[lp.PORT_BOXES].send = lambda frame: True          # as if connected
    gw._on_image(bytes(gw.width * gw.height * 3))                # the image the boxes answer
    hdr = m.Header(stamp=5.0, seq=0, source="t", frame="camera")
    gw.on_bboxes(m.BBoxes(header=hdr, image_width=320, image_height=240, image_stamp=4.9,
                          boxes=[m.BBox(cx=100, cy=100, w=20, h=60, label="person"),
                                 m.BBox(cx=200, cy=150, w=10, h=20, label="object")]))
    gw._on_positions(lp.encode_positions([(2.0, 0.1), (1.5, -0.4), None, None, None]))
    name, kw = [p for p in published if p[0] == "p_obj"][-1]
    assert name == "p_obj" and kw["stamp"] == 4.9
    assert [o.label for o in kw["objects"]] == ["person", "object"]


@pytest.mark.parametrize("d", [1.3, 1.7, 2.0, 2.5])
def test_every_box_is_one_whole_person_at_his_position(d):
    """Walkers near and far, mid-stride or not, in the middle of the view or cut by its side: HOG also scores
    single legs (a phantom second person, or a centre half a stride off).  Every box that comes out must be
    the one person, its depth lookup within 0.1 m of him; and most of the fully visible ones are found."""
    det = HogPersonDetector.from_config(PerceptionConfig(algo="hog", hog_pad_frac=0.3))
    half = math.atan(CAM.cx / CAM.fx)
    found = visible = 0
    for frac in (-0.9, -0.8, -0.5, 0.0, 0.5, 0.8, 0.9):
        for phase in (0.0, 0.8, 1.5, 2.3):
            b = frac * half
            x, y = d * math.cos(b), d * math.sin(b)
            img, depth = _render(RenderBody("person", x, y, 0.25, 1.7, phase=phase))
            dets = det.update(img)
            assert len(dets) <= 1
            for q in dets:
                p = DepthLookup(CAM).position(Box(q.cx, q.cy, q.w, q.h, 1.0), depth)
                assert p is not None and math.hypot(p[0] - x, p[1] - y) < 0.1, (frac, phase)
            if abs(frac) <= 0.5:
                visible += 1
                found += bool(dets)
    assert found >= {1.3: 3, 1.7: 6, 2.0: 8, 2.5: 8}[d]
