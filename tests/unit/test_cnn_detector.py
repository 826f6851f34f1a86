"""The learned detector ("cnn", services/perception/cnn.py): the shipped weights load and find a marker and a
person in a frame of the simulated camera; a wrong weights file fails naming it; decoding honours max_boxes."""
import json

import pytest
import torch

from services.loomo_sim.camera import PinholeCamera, RenderBody, SceneRenderer
from services.perception import cnn
from services.perception.cnn import CnnDetector, WeightsError


@pytest.fixture(scope="module")
def detector():
    return CnnDetector()


def _inside(d, lb) -> bool:
    x0, y0, x1, y1 = lb.box
    return x0 <= d.cx <= x1 + 1 and y0 <= d.cy <= y1 + 1


def test_shipped_weights_have_provenance():
    assert cnn.WEIGHTS.is_file() and cnn.WEIGHTS.stat().st_size <= 5_000_000
    prov = json.loads(cnn.WEIGHTS.with_suffix(".json").read_text())
    for key in ("data_generator", "train_seeds", "command", "torch", "train_data_sha256", "validation_metrics",
                "train_seconds"):
        assert key in prov


def test_finds_a_marker_and_a_person_in_a_rendered_frame(detector):
    renderer = SceneRenderer(PinholeCamera.loomo(2))
    image, _, labels = renderer.render([RenderBody("object", 2.0, 0.4, 0.12, 0.6),
                                        RenderBody("person", 3.0, -0.6, 0.25, 1.7, 0.5)], labels=True)
    marker, person = labels
    dets = detector.update(image)
    assert all(0.0 < d.score <= 1.0 and d.label in ("object", "person") for d in dets)
    assert any(d.label == "object" and _inside(d, marker) for d in dets)
    assert any(d.label == "person" and _inside(d, person) for d in dets)
    assert not any(d.label == "person" and _inside(d, marker) for d in dets)


def test_empty_scene_gives_nothing(detector):
    image, _ = SceneRenderer(PinholeCamera.loomo(2)).render([])
    assert detector.update(image) == []


def test_batched_inference_equals_one_at_a_time(detector):
    renderer = SceneRenderer(PinholeCamera.loomo(2))
    frames = [renderer.render([RenderBody("object", d, 0.1, 0.12, 0.6)])[0] for d in (1.5, 3.0)]
    one = [detector.update(f) for f in frames]
    batch = detector.detect_batch(frames)
    assert [[d.label for d in x] for x in one] == [[d.label for d in x] for x in batch]
    for a, b in zip(one, batch):
        for da, db in zip(a, b):
            assert da.cx == pytest.approx(db.cx, abs=1e-3) and da.w == pytest.approx(db.w, abs=1e-3)


def test_missing_weights_name_the_file(tmp_path):
    missing = tmp_path / "nope.pt"
    with pytest.raises(WeightsError, match="nope.pt"):
        CnnDetector(weights=missing)


def test_wrong_weights_name_the_file(tmp_path):
    junk = tmp_path / "junk.pt"
    junk.write_bytes(b"not a torch file")
    with pytest.raises(WeightsError, match="junk.pt"):
        CnnDetector(weights=junk)
    other = tmp_path / "other.pt"
    torch.save({"state_dict": {}}, other)
    with pytest.raises(WeightsError, match="other.pt.*not a"):
        CnnDetector(weights=other)
    wide = tmp_path / "wide.pt"
    cnn.save_weights(cnn.CenterNetSmall((8, 16, 32, 64, 64)), wide)
    blob = torch.load(wide, weights_only=True)
    blob["channels"] = [8, 16, 48, 64, 64]          # the state dict no longer fits the network it names
    torch.save(blob, wide)
    with pytest.raises(WeightsError, match="wide.pt.*do not fit"):
        CnnDetector(weights=wide)


def test_decoding_honours_max_boxes():
    out = torch.full((1, 6, 30, 40), -10.0)
    out[:, 2:6] = 0.0                                # boxes one cell (8 px) wide and tall, no offset
    for k, (y, x) in enumerate([(3, 3), (3, 10), (10, 3), (10, 10), (20, 20), (25, 35), (15, 30)]):
        out[0, k % 2, y, x] = 5.0 - 0.1 * k
    assert len(cnn.decode(out, max_boxes=7)[0]) == 7
    dets = cnn.decode(out, max_boxes=3)[0]
    assert len(dets) == 3
    assert [round(d.score, 4) for d in dets] == sorted((round(d.score, 4) for d in dets), reverse=True)
    d0 = dets[0]
    assert d0.label == "object" and d0.cx == pytest.approx(3 * 8) and d0.w == pytest.approx(8)


def test_detector_max_boxes(tmp_path):
    det = CnnDetector(max_boxes=1)
    renderer = SceneRenderer(PinholeCamera.loomo(2))
    image, _ = renderer.render([RenderBody("object", 2.0, y, 0.12, 0.6) for y in (-0.8, -0.3, 0.3, 0.8)])
    assert len(det.update(image)) == 1
    with pytest.raises(ValueError):
        CnnDetector(max_boxes=0)


def test_a_near_marker_cut_by_the_bottom_edge_gives_one_box():
    """A second peak on the upper half of a near marker reaching the image's bottom edge is the same body (it made
    two map entries 1 cm apart); a marker standing above-behind another in open view is kept."""
    from services.perception.detector import Detection
    near = Detection(107.0, 202.0, 50.0, 76.0, 0.76, "object")       # reaches y = 240, the bottom edge
    upper = Detection(108.0, 179.0, 38.0, 58.0, 0.41, "object")
    assert cnn._duplicate(near, upper, 0.5, 0.8, image_h=240)
    lifted = Detection(107.0, 150.0, 50.0, 76.0, 0.76, "object")     # the same pair 52 px higher: two markers
    assert not cnn._duplicate(lifted, Detection(108.0, 127.0, 38.0, 58.0, 0.41, "object"), 0.5, 0.8, image_h=240)
    assert not cnn._duplicate(near, Detection(108.0, 179.0, 38.0, 58.0, 0.41, "person"), 0.5, 0.8, image_h=240)
