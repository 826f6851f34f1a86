"""The simulated camera's exact labels (visible boxes, occlusion, image-border cuts) and its randomised look."""
from __future__ import annotations

import math

import numpy as np
import pytest

from services.loomo_sim.camera import PinholeCamera, RenderBody, SceneRenderer


@pytest.fixture(scope="module")
def cam():
    return PinholeCamera.loomo(2)


def _pixels_of(renderer, body):
    """Pixels where the body changes the empty image (drawn alone)."""
    img, _ = renderer.render([body])
    empty, _ = renderer.render([])
    return (img != empty).any(axis=2)


def test_plain_render_unchanged_by_labels(cam):
    r = SceneRenderer(cam)
    bodies = [RenderBody("object", 2.0, 0.3, 0.12, 0.6), RenderBody("person", 3.0, -0.5, 0.25, 1.7, 0.4)]
    img, depth = r.render(bodies)
    img2, depth2, labels = r.render(bodies, labels=True)
    assert np.array_equal(img, img2) and np.array_equal(depth, depth2)
    assert [lb.index for lb in labels] == [0, 1]
    assert [lb.label for lb in labels] == ["marker", "person"]


def test_lone_marker_box_is_its_pixels(cam):
    r = SceneRenderer(cam)
    body = RenderBody("object", 2.0, 0.2, 0.12, 0.6)
    drawn = _pixels_of(r, body)
    ys, xs = np.nonzero(drawn)
    _, _, labels = r.render([body], labels=True)
    (lb,) = labels
    assert lb.box == (xs.min(), ys.min(), xs.max(), ys.max())
    assert lb.full_box == lb.box
    assert lb.pixels == drawn.sum()
    assert lb.visible_fraction == pytest.approx(1.0)
    assert lb.occluded_fraction == pytest.approx(0.0)
    assert not lb.cut
    assert lb.range == pytest.approx(math.hypot(2.0, 0.2))
    assert lb.bearing == pytest.approx(math.atan2(0.2, 2.0))
    # the box centre is where the camera projects the body's axis
    u, _ = cam.project(2.0, 0.2, 0.3)
    assert 0.5 * (lb.box[0] + lb.box[2]) == pytest.approx(float(u), abs=1.0)


def test_lone_person_label(cam):
    r = SceneRenderer(cam)
    body = RenderBody("person", 3.0, -0.4, 0.25, 1.8, 1.0)
    drawn = _pixels_of(r, body)
    ys, xs = np.nonzero(drawn)
    (lb,) = r.render([body], labels=True)[2]
    assert lb.label == "person" and lb.box == (xs.min(), ys.min(), xs.max(), ys.max())
    assert lb.pixels == drawn.sum() and not lb.cut


def test_marker_behind_another_is_partly_occluded(cam):
    r = SceneRenderer(cam)
    near = RenderBody("object", 1.5, 0.0, 0.12, 1.2)       # taller in the image than the far one
    far = RenderBody("object", 3.0, 0.15, 0.2, 0.6)        # sticks out to the left of the near one
    _, _, labels = r.render([far, near], labels=True)
    by = {lb.index: lb for lb in labels}
    alone = r.render([far], labels=True)[2][0]
    assert by[1].visible_fraction == pytest.approx(1.0) and by[1].occluded_fraction == 0.0
    f = by[0]
    assert 0.05 < f.visible_fraction < 0.9
    assert f.occluded_fraction == pytest.approx(1.0 - f.pixels / alone.pixels)
    assert f.full_box == alone.full_box and not f.cut
    # the visible box shrinks from the right (the near marker hides the far one's right part)
    assert f.box[0] == alone.box[0] and f.box[2] < alone.box[2]
    assert f.box[2] < by[1].box[0]


def test_fully_hidden_and_off_image_bodies_give_no_label(cam):
    r = SceneRenderer(cam)
    near = RenderBody("object", 1.0, 0.0, 0.3, 1.2)
    hidden = RenderBody("object", 4.0, 0.0, 0.1, 0.5)
    behind = RenderBody("object", -2.0, 0.0, 0.12, 0.6)
    aside = RenderBody("object", 0.5, 3.0, 0.12, 0.6)
    labels = r.render([hidden, near, behind, aside], labels=True)[2]
    assert [lb.index for lb in labels] == [1]


def test_marker_at_image_edge_is_cut(cam):
    r = SceneRenderer(cam)
    # bearing of the left image border at 2 m: u = 0 <-> y = cx * x / fx
    y_edge = cam.cx * 2.0 / cam.fx
    body = RenderBody("object", 2.0, y_edge, 0.12, 0.6)
    (lb,) = r.render([body], labels=True)[2]
    assert lb.cut and lb.box[0] == 0
    assert lb.full_box[0] < 0 and lb.full_box[2] == lb.box[2]
    assert 0.3 < lb.visible_fraction < 0.7
    assert lb.occluded_fraction == 0.0
    # a near person's feet leave the bottom of the image
    (lp,) = r.render([RenderBody("person", 0.8, 0.0, 0.25, 1.7)], labels=True)[2]
    assert lp.cut and lp.box[3] == cam.height - 1 and lp.full_box[3] > cam.height - 1


def test_labels_as_dict_is_json_ready(cam):
    import json
    (lb,) = SceneRenderer(cam).render([RenderBody("object", 2.0, 0.0, 0.12, 0.6)], labels=True)[2]
    d = json.loads(json.dumps(lb.as_dict()))
    assert d["label"] == "marker" and len(d["box"]) == 4


# ---- appearance randomisation -------------------------------------------------------------------------------
from dataclasses import replace  # noqa: E402

from services.loomo_sim.camera import FLOOR_KINDS, WALL_KINDS, Appearance, BodyStyle  # noqa: E402

SCENE = [RenderBody("object", 2.0, 0.3, 0.12, 0.6),
         RenderBody("person", 3.0, -0.6, 0.25, 1.75, 1.0, BodyStyle(colour=(0, 200, 250), colour2=(120, 60, 30))),
         RenderBody("distractor", 1.5, -0.2, 0.15, 0.4, style=BodyStyle(shape="box", colour=(0, 210, 255))),
         RenderBody("distractor", 2.5, 0.9, 0.15, 0.9,
                    style=BodyStyle(shape="cylinder", colour=(0, 190, 240), colour2=(30, 30, 30), band_at=0.6)),
         RenderBody("distractor", 1.8, 0.7, 0.12, 0.24, style=BodyStyle(shape="ball", colour=(200, 50, 50)))]


def test_no_appearance_is_the_default_look(cam):
    a = SceneRenderer(cam).render(SCENE[:2])
    b = SceneRenderer(cam, None).render(SCENE[:2], pose=(1.0, 2.0, 0.5), motion=(0.5, 1.0))
    assert np.array_equal(a[0], b[0]) and np.array_equal(a[1], b[1])


@pytest.mark.parametrize("ds", [2, 4])
def test_appearance_keeps_the_image_format_and_is_seeded(ds):
    c = PinholeCamera.loomo(ds)
    ap = Appearance.random(7)
    assert ap == Appearance.random(7) and ap != Appearance.random(8)
    img, depth = SceneRenderer(c, ap).render(SCENE, motion=(0.3, 0.4))
    assert img.shape == (c.height, c.width, 3) and img.dtype == np.uint8 and img.shape[1] == 640 // ds
    img2, depth2 = SceneRenderer(c, ap).render(SCENE, motion=(0.3, 0.4))
    assert np.array_equal(img, img2)
    assert np.array_equal(depth, SceneRenderer(c).render(SCENE)[1])       # depth never depends on the look
    other, _ = SceneRenderer(c, Appearance.random(8)).render(SCENE)
    assert not np.array_equal(img, other)


def test_labels_do_not_depend_on_the_appearance(cam):
    plain = SceneRenderer(cam).render(SCENE, labels=True)[2]
    for seed in range(4):
        looked = SceneRenderer(cam, Appearance.random(seed)).render(SCENE, labels=True, pose=(0.2, 0.1, 0.3))[2]
        assert [(lb.index, lb.label, lb.box, lb.pixels) for lb in looked] == \
            [(lb.index, lb.label, lb.box, lb.pixels) for lb in plain]
    assert [lb.label for lb in plain] == ["marker", "person", "distractor", "distractor", "distractor"]


@pytest.mark.parametrize("floor", FLOOR_KINDS)
@pytest.mark.parametrize("wall", WALL_KINDS)
def test_every_texture_renders(cam, floor, wall):
    ap = replace(Appearance.random(3), floor=floor, wall=wall, wall_distance=6.0)
    img, _ = SceneRenderer(cam, ap).render(SCENE)
    assert img.shape == (cam.height, cam.width, 3)
    assert img[int(cam.cy) + 5:].std() > 0.5 or floor in ("plain", "gradient")


def test_floor_texture_stays_in_the_world(cam):
    ap = replace(Appearance(), floor="checker", floor_bgr=(40, 40, 40), floor_bgr2=(200, 200, 200), floor_scale=0.5)
    r = SceneRenderer(cam, ap)
    a, _ = r.render([], pose=(0.0, 0.0, 0.0))
    b, _ = r.render([], pose=(1.0, 0.0, 0.0))       # two tiles forward: the same floor
    c, _ = r.render([], pose=(0.5, 0.0, 0.0))       # one tile: the checker flips
    near = slice(cam.height - 40, cam.height)
    assert np.abs(a[near].astype(int) - b[near].astype(int)).mean() < 3
    assert np.abs(a[near].astype(int) - c[near].astype(int)).mean() > 40


def test_motion_blur_smears_horizontally_when_turning(cam):
    ap = replace(Appearance(), exposure=0.04)
    r = SceneRenderer(cam, ap)
    sharp, _ = r.render(SCENE[:1], motion=(0.0, 0.0))
    turning, _ = r.render(SCENE[:1], motion=(0.0, 1.5))       # 1.5 rad/s x 40 ms x fx ~ 11 px
    dx = lambda im: np.abs(np.diff(im.astype(int), axis=1)).max()      # noqa: E731
    assert dx(turning) < 0.5 * dx(sharp)


def test_sensor_noise_changes_per_frame_but_is_seeded(cam):
    ap = replace(Appearance(), noise_std=5.0, seed=3)
    r1, r2 = SceneRenderer(cam, ap), SceneRenderer(cam, ap)
    f0, f1 = r1.render(SCENE)[0], r1.render(SCENE)[0]
    assert not np.array_equal(f0, f1)
    assert np.array_equal(f0, r2.render(SCENE)[0])


# ---- random labelled scenes (datasets) ----------------------------------------------------------------------
from services.loomo_sim.scenes import SceneSettings, random_scene, render_labelled  # noqa: E402


def test_random_scene_is_seeded():
    a = random_scene(np.random.default_rng(11))
    b = random_scene(np.random.default_rng(11))
    assert a == b
    ia, la = render_labelled(a)
    ib, lb = render_labelled(b)
    assert np.array_equal(ia, ib) and [x.as_dict() for x in la] == [x.as_dict() for x in lb]
    assert random_scene(np.random.default_rng(12)) != a


def test_random_scenes_cover_the_ranges():
    rng = np.random.default_rng(0)
    labels, tags, kinds, poles = [], [], set(), 0
    for _ in range(120):
        sc = random_scene(rng)
        img, lbs = render_labelled(sc)
        assert img.shape == (240, 320, 3) and img.dtype == np.uint8
        labels += lbs
        tags += sc.tags
        kinds |= {(b.kind, (b.style.shape if b.style else "")) for b in sc.bodies}
        for b in sc.bodies:
            assert 0.5 - 0.45 <= math.hypot(b.x, b.y) <= 8.0 + 2.5
            if b.kind == "person":
                assert 1.5 <= b.height <= 1.95
            if b.kind == "object":
                assert 0.04 <= b.radius <= 0.4 and b.height <= 2.0
                poles += b.radius < 0.08 and b.height > 10 * b.radius     # a thin pole
    assert {"marker", "person", "distractor"} <= {lb.label for lb in labels}
    assert {("distractor", "box"), ("distractor", "cylinder"), ("distractor", "ball")} <= kinds
    assert any(lb.cut for lb in labels) and any(lb.occluded_fraction > 0.2 for lb in labels)
    assert "touching" in tags and "occluding" in tags
    assert poles >= 3
    ranges = [lb.range for lb in labels]
    assert min(ranges) < 1.0 and max(ranges) > 6.0
    for lb in labels:
        x0, y0, x1, y1 = lb.box
        assert 0 <= x0 <= x1 < 320 and 0 <= y0 <= y1 < 240 and lb.pixels > 0


def test_flat_look_scenes_use_the_default_renderer():
    sc = random_scene(np.random.default_rng(3), SceneSettings(appearance=False, n_distractors=(0, 0)))
    assert sc.appearance is None and all(b.style is None for b in sc.bodies)
    img, labels = render_labelled(sc)
    ref, _ = SceneRenderer(PinholeCamera.loomo(2)).render(list(sc.bodies))
    assert np.array_equal(img, ref)
