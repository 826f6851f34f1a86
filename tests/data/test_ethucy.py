"""The ETH/UCY data (../shared/data/ethucy_sgan, SOURCES.md there) as the prediction study reads it: the files
are there and unchanged (SHA-256 as SOURCES.md lists them), the loader finds the protocol's windows, and constant
velocity on them gives the figures SOURCES.md publishes.  A missing folder FAILS (CI has the data): a skipped
test would let the prediction figures go unchecked without anyone noticing."""
from __future__ import annotations

import numpy as np
import pytest

from pillars.study.prediction import data
from pillars.study.prediction.evaluate import constant_velocity

# SOURCES.md: SHA-256 (first 16 hex digits) of all_data/
SHA16 = {"biwi_eth": "cf8d3fd342a15f40", "biwi_hotel": "9caa771bb9153d6b", "crowds_zara01": "1147a1962a09abfb",
         "crowds_zara02": "8a649d0f8c9ae75c", "crowds_zara03": "16b3e899932c4baa", "students001": "a6d87f278d94136f",
         "students003": "e25798b660634330", "uni_examples": "61f432c0ab3070ed"}
# measured with this loader (Social GAN's windowing: stride 1, more than one pedestrian in the window)
TEST_WINDOWS = {"eth": 181, "hotel": 1053, "zara1": 2253}
CV = {"eth": (1.00, 2.23), "hotel": (0.32, 0.62), "zara1": (0.43, 0.96)}     # SOURCES.md, per scene


@pytest.fixture(scope="module")
def root():
    try:
        return data.data_dir()
    except data.DataMissing as e:
        pytest.fail(f"{e}\nThe prediction study and its tests need the ETH/UCY files; CI has them at "
                    f"{data.DATA_DIR}.", pytrace=False)


def test_every_file_is_there_and_unchanged(root):
    for stem, h in SHA16.items():
        assert data.sha256(root / "all_data" / f"{stem}.txt")[:16] == h, stem
        for split in ("train", "val"):
            assert (root / split / f"{stem}_{split}.txt").is_file()


def test_splits_leave_the_scene_out(root):
    for scene, stems in data.TEST_STEMS.items():
        train = {p.name for p in data.scene_files("train", scene)}
        assert not any(n.startswith(s) for n in train for s in stems)
        assert len(train) == 8 - len(stems)
        assert [p.stem for p in data.scene_files("test", scene)] == list(stems)


@pytest.mark.parametrize("scene", sorted(TEST_WINDOWS))
def test_windows_and_constant_velocity_match_the_published_figures(root, scene):
    w = data.load_windows(data.scene_files("test", scene))
    assert len(w) == TEST_WINDOWS[scene]
    assert w.obs.shape == (len(w), 8, 2) and w.fut.shape == (len(w), 12, 2)
    # consecutive positions are 0.4 s apart: nobody walks 5 m/s
    steps = np.linalg.norm(np.diff(np.concatenate([w.obs, w.fut], axis=1), axis=1), axis=-1)
    assert np.percentile(steps, 99) < 2.0
    e = np.linalg.norm(constant_velocity(w) - w.fut, axis=-1)
    assert (round(float(e.mean()), 2), round(float(e[:, -1].mean()), 2)) == CV[scene]
    assert w.nb_mask.any(axis=1).mean() > 0.5           # most windows have a neighbour (min_ped)


def test_a_missing_folder_is_named(tmp_path):
    with pytest.raises(data.DataMissing, match=str(tmp_path)):
        data.data_dir(tmp_path)
