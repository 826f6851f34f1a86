"""Labelled simulator frames for perception (pillars/study/perception/dataset.py): seeded, disjoint splits."""
import numpy as np

from pillars.study.perception import dataset as ds


def _same(a, b) -> bool:
    return (a.seed == b.seed and np.array_equal(a.image, b.image)
            and [lb.as_dict() for lb in a.labels] == [lb.as_dict() for lb in b.labels])


def test_same_seed_same_frames_and_labels():
    a = ds.labelled_frames(7, 3, ds.TRAIN)
    b = ds.labelled_frames(7, 3, ds.TRAIN)
    assert all(_same(x, y) for x, y in zip(a, b))
    assert ds.frames_hash(a) == ds.frames_hash(b)
    assert not np.array_equal(a[0].image, a[1].image)


def test_a_frame_depends_on_its_seed_only():
    assert _same(ds.labelled_frames(5, 1)[0], ds.labelled_frames(4, 2)[1])


def test_processes_give_the_same_frames():
    a = ds.labelled_frames(100, 64, ds.TRAIN, jobs=1)
    b = ds.labelled_frames(100, 64, ds.TRAIN, jobs=2)
    assert ds.frames_hash(a) == ds.frames_hash(b)


def test_splits_are_disjoint_and_held_out_looks_different():
    seeds = {name: set(ds.split_seeds(name, ds.SPLIT_SIZE)) for name in ds.SPLITS}
    assert not seeds["train"] & seeds["validation"]
    assert not seeds["train"] & seeds["held_out"]
    assert not seeds["validation"] & seeds["held_out"]
    assert not set(ds.TRAIN.floors) & set(ds.HELD_OUT.floors) and not set(ds.TRAIN.walls) & set(ds.HELD_OUT.walls)
    assert ds.HELD_OUT.scene != ds.TRAIN.scene and ds.HELD_OUT.salt != ds.TRAIN.salt
    assert ds.split("held_out", 1)[0].seed == ds.SPLITS["held_out"]


def test_frames_carry_exact_labels():
    frames = ds.split("train", 20)
    labels = [lb for f in frames for lb in f.labels]
    assert {"marker", "person", "distractor"} <= {lb.label for lb in labels}
    for f in frames:
        assert f.image.shape == (240, 320, 3) and f.image.dtype == np.uint8
        for lb in f.labels:
            x0, y0, x1, y1 = lb.box
            assert 0 <= x0 <= x1 < 320 and 0 <= y0 <= y1 < 240
            assert 0.0 < lb.visible_fraction <= 1.0 and 0.4 < lb.range < 8.5


def test_write_frames(tmp_path):
    frames = ds.labelled_frames(0, 2)
    out = ds.write_frames(tmp_path / "d", frames, ds.TRAIN)
    assert len(list(out.glob("*.png"))) == 2
    assert len((out / "labels.jsonl").read_text().splitlines()) == 2
