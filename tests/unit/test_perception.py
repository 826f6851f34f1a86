"""Perception: the marker detector on synthetic frames drawn as the simulated Loomo renders them."""
import time

import cv2
import numpy as np
import pytest

from common.config import PerceptionConfig
from services.perception.algorithms import DETECTORS
from services.perception.detector import MarkerDetector, decode_image

W, H = 320, 240
YELLOW, GOGGLE, OVERALLS = (0, 210, 255), (40, 40, 40), (160, 80, 20)


def scene(w=W, h=H, horizon=0.45):
    img = np.empty((h, w, 3), np.uint8)
    img[:] = (235, 232, 228)                     # light background
    img[int(horizon * h):] = (128, 128, 128)     # grey floor
    return img


def draw_marker(img, x0, y0, mw, mh):
    """Marker covering columns [x0, x0+mw) and rows [y0, y0+mh) (may run past the image border)."""
    def rect(ya, yb, colour):
        xa, xb = max(0, x0), min(img.shape[1], x0 + mw)
        ya, yb = max(0, ya), min(img.shape[0], yb)
        if xa < xb and ya < yb:
            img[ya:yb, xa:xb] = colour
    rect(y0, y0 + mh, YELLOW)
    band_top = y0 + int(round(mh * (1 - 0.78 - 0.06)))
    band_bot = y0 + int(round(mh * (1 - 0.78 + 0.06)))
    rect(band_top, band_bot, GOGGLE)
    rect(y0 + int(round(0.75 * mh)), y0 + mh, OVERALLS)
    xa, xb = max(0, x0), min(img.shape[1], x0 + mw)
    ya, yb = max(0, y0), min(img.shape[0], y0 + mh)
    return xa, ya, xb, yb                        # the visible box, [x0, x1) x [y0, y1)


def draw_person(img, cx, top, height):
    """A human figure: skin head, dark hair, red shirt, blue trousers, dark shoes."""
    s = height / 170.0
    cv2.ellipse(img, (cx, int(top + 12 * s)), (int(9 * s), int(12 * s)), 0, 0, 360, (120, 160, 220), -1)
    cv2.ellipse(img, (cx, int(top + 6 * s)), (int(9 * s), int(6 * s)), 0, 180, 360, (30, 40, 60), -1)
    cv2.rectangle(img, (int(cx - 20 * s), int(top + 25 * s)), (int(cx + 20 * s), int(top + 85 * s)), (40, 40, 200), -1)
    cv2.rectangle(img, (int(cx - 30 * s), int(top + 28 * s)), (int(cx - 21 * s), int(top + 80 * s)), (40, 40, 200), -1)
    cv2.rectangle(img, (int(cx + 21 * s), int(top + 28 * s)), (int(cx + 30 * s), int(top + 80 * s)), (40, 40, 200), -1)
    cv2.rectangle(img, (int(cx - 18 * s), int(top + 85 * s)), (int(cx - 2 * s), int(top + 162 * s)), (150, 70, 30), -1)
    cv2.rectangle(img, (int(cx + 2 * s), int(top + 85 * s)), (int(cx + 18 * s), int(top + 162 * s)), (150, 70, 30), -1)
    cv2.rectangle(img, (int(cx - 20 * s), int(top + 162 * s)), (int(cx + 20 * s), int(top + 170 * s)), (20, 20, 20), -1)


def edges(d):
    return (d.cx - d.w / 2, d.cy - d.h / 2, d.cx + d.w / 2, d.cy + d.h / 2)


def assert_box(d, expected, tol=2.0):
    got = edges(d)
    assert np.allclose(got, expected, atol=tol), f"box {got} != drawn {expected}"


def detector(**kw):
    return MarkerDetector(**{"max_boxes": 5, "min_box_area_px": 12, **kw})


@pytest.mark.parametrize("x0,y0,mw,mh", [(150, 90, 6, 18), (40, 70, 20, 60), (120, 30, 60, 180),
                                         (100, -40, 90, 270)])
def test_single_marker_sizes(x0, y0, mw, mh):
    img = scene()
    drawn = draw_marker(img, x0, y0, mw, mh)
    dets = detector().update(img)
    assert len(dets) == 1, dets
    assert_box(dets[0], drawn)
    assert dets[0].label == "object"
    assert 0.5 < dets[0].score <= 1.0


def test_marker_cut_by_border():
    img = scene()
    left = draw_marker(img, -12, 80, 30, 90)          # cut on the left
    bottom = draw_marker(img, 200, 190, 24, 80)       # cut at the bottom: overalls and part of body missing
    dets = detector().update(img)
    assert len(dets) == 2
    by_x = sorted(dets, key=lambda d: d.cx)
    assert_box(by_x[0], left)
    assert_box(by_x[1], bottom)


def test_big_marker_goggles_wider_than_kernel_not_split():
    # Marker taller than the image: its goggle band (12 % of 400 = 48 px) exceeds the closing kernel.
    img = scene()
    drawn = draw_marker(img, 110, -10, 100, 400)
    dets = detector().update(img)
    assert len(dets) == 1
    assert_box(dets[0], drawn)


def test_two_markers_side_by_side_and_overlapping_rows():
    img = scene()
    a = draw_marker(img, 60, 60, 30, 90)
    b = draw_marker(img, 93, 75, 24, 72)      # 3 px of background between them, rows overlap
    c = draw_marker(img, 200, 100, 12, 36)
    dets = detector().update(img)
    assert len(dets) == 3
    assert [round(d.area) for d in dets] == sorted([round(d.area) for d in dets], reverse=True)
    by_x = sorted(dets, key=lambda d: d.cx)
    for d, e in zip(by_x, (a, b, c)):
        assert_box(d, e)


def test_far_marker_above_a_near_one_in_the_same_columns():
    # Perspective: a farther marker appears higher and smaller; 20 px of floor between the two
    # (less than the closing kernel) must not join them.
    img = scene()
    far = draw_marker(img, 150, 110, 16, 48)
    near = draw_marker(img, 130, 178, 60, 62)
    dets = detector().update(img)
    assert len(dets) == 2
    assert_box(dets[0], near)
    assert_box(dets[1], far)


def test_noise():
    rng = np.random.default_rng(3)
    img = scene()
    a = draw_marker(img, 50, 60, 24, 72)
    b = draw_marker(img, 220, 90, 14, 42)
    noisy = np.clip(img.astype(np.int16) + rng.normal(0, 10, img.shape), 0, 255).astype(np.uint8)
    dets = detector().update(noisy)
    assert len(dets) == 2
    by_x = sorted(dets, key=lambda d: d.cx)
    assert_box(by_x[0], a)
    assert_box(by_x[1], b)


def test_person_not_detected_but_marker_beside_is():
    img = scene()
    draw_person(img, 90, 30, 190)
    draw_person(img, 250, 70, 100)
    assert detector().update(img) == []
    m = draw_marker(img, 160, 90, 20, 60)
    dets = detector().update(img)
    assert len(dets) == 1
    assert_box(dets[0], m)


def test_blue_below_a_person_is_not_merged_into_a_marker_far_below():
    img = scene()
    m = draw_marker(img, 100, 50, 20, 60)
    img[115:200, 95:130] = (150, 70, 30)      # blue trousers 5 px below the marker's overalls
    dets = detector().update(img)
    assert len(dets) == 1
    assert_box(dets[0], m)


def test_min_area_and_max_boxes():
    img = scene()
    draw_marker(img, 10, 100, 2, 5)            # 10 px: below min_box_area_px 12
    assert detector().update(img) == []
    for i in range(7):
        draw_marker(img, 20 + 40 * i, 80, 10 + 2 * i, 30 + 6 * i)
    dets = detector(max_boxes=5).update(img)
    assert len(dets) == 5
    assert dets[0].w == pytest.approx(22, abs=1) and dets[-1].w == pytest.approx(14, abs=1)


def test_empty_and_other_sizes():
    assert detector().update(scene()) == []
    img = scene(80, 60)
    drawn = draw_marker(img, 30, 20, 8, 24)
    dets = detector().update(img)
    assert len(dets) == 1
    assert_box(dets[0], drawn)


def test_decode_image_encodings_and_registry():
    img = scene(16, 12)
    img[3, 5] = (1, 2, 3)
    bgr = decode_image(16, 12, "bgr8", img.tobytes())
    rgb = decode_image(16, 12, "rgb8", img[:, :, ::-1].tobytes())
    assert np.array_equal(bgr, img) and np.array_equal(rgb, img)
    with pytest.raises(ValueError):
        decode_image(16, 12, "bgr8", img.tobytes()[:-1])
    with pytest.raises(ValueError):
        detector().update(np.zeros((10, 10), np.uint8))
    assert DETECTORS.get("marker") is MarkerDetector
    assert isinstance(DETECTORS.make("marker", PerceptionConfig()), MarkerDetector)


def test_speed_320x240():
    img = scene()
    draw_marker(img, 60, 60, 30, 90)
    draw_marker(img, 200, 100, 12, 36)
    draw_person(img, 140, 40, 150)
    det = detector()
    det.update(img)
    t0 = time.perf_counter()
    n = 50
    for _ in range(n):
        det.update(img)
    per_frame = (time.perf_counter() - t0) / n
    assert per_frame < 0.02, f"{per_frame * 1e3:.1f} ms per frame"


# ---- the service over Zenoh --------------------------------------------------------------------------------
def test_service_publishes_boxes_and_empty_lists():
    from common.config import config_from_dict
    from services.perception.service import run
    from tests.harness import in_process_service, wait_until

    cfg = config_from_dict({"perception": {"dt": 0.05, "algo": "marker"}})    # the drawn marker's detector
    got = []
    with in_process_service("perception", run, cfg, join_timeout=3.0) as (tb, start):
        tb.subscribe("bboxes", got.append)
        cam = tb.publisher("camera")
        th = start()
        assert wait_until(cam.matched, timeout=30.0), "the service never subscribed to camera"
        img = scene()
        drawn = draw_marker(img, 40, 70, 20, 60)
        sent = cam.publish(width=W, height=H, encoding="rgb8", data=img[:, :, ::-1].tobytes())
        assert wait_until(lambda: len(got) >= 1)
        time.sleep(0.2)
        assert len(got) == 1                              # one frame -> one bboxes, not one per tick
        msg = got[0]
        assert (msg.image_width, msg.image_height, msg.image_stamp) == (W, H, sent.header.stamp)
        assert len(msg.boxes) == 1 and msg.boxes[0].label == "object"
        assert_box(msg.boxes[0], drawn)
        cam.publish(width=W, height=H, encoding="bgr8", data=scene().tobytes())
        assert wait_until(lambda: len(got) >= 2)
        assert got[1].boxes == []                         # nothing seen is said, too
    assert not th.is_alive()
