"""Labelled frames from the simulated camera for training and judging perception (issue 10).

A frame is the 320x240 BGR image the simulated Loomo streams plus the exact label of every body in it
(`services.loomo_sim.camera.BodyLabel`: visible box after occlusion and border clipping, visible fraction, cut
flag, "marker" | "person" | "distractor", range, bearing), from the renderer itself, never from a detector.

Seeds and splits.  Frame k of a call `labelled_frames(seed, n, settings)` is drawn from its own generator
`numpy.random.default_rng([seed + k, settings.salt])`, so a frame depends on its seed and settings only (not on n
or on the frames before it).  The splits use disjoint seed ranges (SPLITS): train [0, 10^6), validation
[10^6, 2*10^6), held-out [2*10^6, 3*10^6); the held-out split is also rendered with other settings than training
and validation (HELD_OUT: other floor and wall texture families, appearance strength -- lighting, noise, blur --
drawn from 0.3-1 instead of 0-0.8, more distractors, more of them yellow, more yellow shirts), so the evaluation measures more than memory of the training look.

The scene sampler is the simulator's (services.loomo_sim.scenes.random_scene: markers, persons and distractors
at 0.5-8 m and every bearing, touching and occluding pairs, randomised appearance; render_labelled); this module
only chooses its settings per split and the floor/wall texture families (DataSettings).  `render_frame` is
the one place that calls the sampler.

Nothing is cached in the repository: frames live in memory, or `write_frames(folder, frames)` writes PNGs plus
labels.jsonl into a folder the caller names (`python -m pillars.study.perception.dataset OUT --split held_out`).
"""
from __future__ import annotations

import argparse
import hashlib
import json
from dataclasses import asdict, dataclass, field, replace
from pathlib import Path

import cv2
import numpy as np

from services.loomo_sim.camera import BodyLabel
from services.loomo_sim.scenes import SceneSettings, random_scene, render_labelled

DATASET_VERSION = "pillars-perception-frames/3 (services.loomo_sim.scenes random_scene + render_labelled)"

SPLIT_SIZE = 1_000_000
SPLITS = {"train": 0, "validation": SPLIT_SIZE, "held_out": 2 * SPLIT_SIZE}    # first seed of each split


@dataclass(frozen=True)
class DataSettings:
    """How a split's scenes are drawn: the simulator's scene settings plus the floor and wall texture families
    its appearances may use (the appearance's other fields are the simulator's random draw)."""
    name: str = "train"
    salt: int = 0                                       # part of every frame's generator seed
    scene: SceneSettings = SceneSettings(strength=(0.0, 0.8))
    floors: tuple[str, ...] = ("plain", "tiles", "checker", "noise")
    walls: tuple[str, ...] = ("plain", "stripes", "panels")

    def as_dict(self) -> dict:
        return asdict(self)


TRAIN = DataSettings()
VALIDATION = replace(TRAIN, name="validation")
HELD_OUT = DataSettings(name="held_out", salt=1,
                        scene=SceneSettings(strength=(0.3, 1.0), n_distractors=(1, 5), p_yellow_distractor=0.6,
                                            p_yellow_shirt=0.25),
                        floors=("planks", "gradient"), walls=("noise", "gradient"))
SETTINGS = {"train": TRAIN, "validation": VALIDATION, "held_out": HELD_OUT}

# Hard-example emphasis for training (pillars train perception --hard-share): the training texture families, but
# more distractors (most of them yellow, many with a goggle-like band), more yellow shirts, more touching and
# occluding pairs and the whole appearance-strength range.  Drawn from the upper half of the train and validation
# seed ranges (HARD_OFFSET) with their own salt, so they never repeat a plain train or validation frame and never
# touch the held-out seeds or texture families.
HARD_OFFSET = SPLIT_SIZE // 2
TRAIN_HARD = DataSettings(name="train_hard", salt=2,
                          scene=SceneSettings(strength=(0.0, 1.0), n_distractors=(1, 5), p_yellow_distractor=0.8,
                                              p_band=0.5, p_yellow_shirt=0.3, p_touching=0.5, p_occluding=0.5))
VALIDATION_HARD = replace(TRAIN_HARD, name="validation_hard")


def mixed(name: str, n: int, hard_share: float, jobs: int = 1) -> list[Frame]:
    """n frames of split "train" or "validation": round(n * hard_share) of them drawn with the hard settings
    (TRAIN_HARD / VALIDATION_HARD, seeds from the split's first seed + HARD_OFFSET), the rest the plain split."""
    if name not in ("train", "validation"):
        raise ValueError(f"mixed() draws train or validation frames, not {name!r}")
    n_hard = int(round(n * hard_share))
    if n - n_hard > HARD_OFFSET:
        raise ValueError(f"at most {HARD_OFFSET} plain frames")
    hard = TRAIN_HARD if name == "train" else VALIDATION_HARD
    return split(name, n - n_hard, jobs=jobs) + labelled_frames(SPLITS[name] + HARD_OFFSET, n_hard, hard, jobs)


# Labels the detectors are asked for (simulator label -> Detection.label); distractors are negatives.
DETECTION_LABEL = {"marker": "object", "person": "person"}
# "Don't care": a body with less than this share of its silhouette visible (occlusion or the image border), or
# fewer visible pixels, is neither required (recall) nor an error when found (precision); training ignores it too.
DONT_CARE_VISIBLE = 0.25
DONT_CARE_PIXELS = 20


def is_dont_care(lb: BodyLabel) -> bool:
    return lb.visible_fraction < DONT_CARE_VISIBLE or lb.pixels < DONT_CARE_PIXELS


def edge_box(lb: BodyLabel) -> tuple[float, float, float, float]:
    """The label's visible box in the pixel-edge convention of Detection: (x0, y0, x1, y1), x1 exclusive."""
    x0, y0, x1, y1 = lb.box
    return float(x0), float(y0), float(x1 + 1), float(y1 + 1)


@dataclass
class Frame:
    seed: int
    image: np.ndarray                     # HxWx3 uint8 BGR
    labels: list[BodyLabel] = field(default_factory=list)


def render_frame(seed: int, settings: DataSettings = TRAIN) -> Frame:
    """One labelled frame, a function of (seed, settings) alone: the simulator's random scene
    (services.loomo_sim.scenes) with the floor and wall families of `settings`."""
    rng = np.random.default_rng([int(seed), int(settings.salt)])
    scene = random_scene(rng, settings.scene)
    if scene.appearance is not None:
        look = replace(scene.appearance, floor=str(rng.choice(settings.floors)), wall=str(rng.choice(settings.walls)))
        scene = replace(scene, appearance=look)
    image, labels = render_labelled(scene)
    return Frame(int(seed), image, labels)


def _render_range(args) -> list[Frame]:
    seed, n, settings = args
    return [render_frame(seed + k, settings) for k in range(n)]


def labelled_frames(seed: int, n: int, settings: DataSettings = TRAIN, jobs: int = 1) -> list[Frame]:
    """Frames seed, seed + 1, ..., seed + n - 1 drawn with `settings` (the one place that knows the sampler);
    `jobs` > 1 renders in that many processes (same frames: each depends on its seed alone)."""
    if jobs <= 1 or n < 64:
        return _render_range((seed, n, settings))
    import multiprocessing as mp
    chunk = -(-n // (4 * jobs))
    parts = [(seed + k, min(chunk, n - k), settings) for k in range(0, n, chunk)]
    with mp.get_context("fork").Pool(jobs) as pool:
        return [f for part in pool.map(_render_range, parts) for f in part]


def split(name: str, n: int, offset: int = 0, jobs: int = 1) -> list[Frame]:
    """n frames of split `name` ("train" | "validation" | "held_out"), from its seed range."""
    if name not in SPLITS:
        raise ValueError(f"unknown split {name!r}; known: {', '.join(SPLITS)}")
    if offset + n > SPLIT_SIZE:
        raise ValueError(f"split {name!r} holds {SPLIT_SIZE} frames")
    return labelled_frames(SPLITS[name] + offset, n, SETTINGS[name], jobs)


def split_seeds(name: str, n: int, offset: int = 0) -> range:
    return range(SPLITS[name] + offset, SPLITS[name] + offset + n)


def label_dict(lb: BodyLabel) -> dict:
    return lb.as_dict()


def frames_hash(frames: list[Frame]) -> str:
    """sha256 over the images and labels (the data hash of the provenance file)."""
    h = hashlib.sha256()
    for f in frames:
        h.update(f.seed.to_bytes(8, "little"))
        h.update(np.ascontiguousarray(f.image).tobytes())
        h.update(json.dumps([label_dict(lb) for lb in f.labels], sort_keys=True).encode())
    return h.hexdigest()


def write_frames(folder: Path, frames: list[Frame], settings: DataSettings | None = None) -> Path:
    """PNG per frame plus labels.jsonl (one line per frame: seed, file, labels) and meta.json into `folder`."""
    folder = Path(folder)
    folder.mkdir(parents=True, exist_ok=True)
    with open(folder / "labels.jsonl", "w") as fh:
        for f in frames:
            name = f"{f.seed:08d}.png"
            cv2.imwrite(str(folder / name), f.image)
            fh.write(json.dumps({"seed": f.seed, "file": name, "labels": [label_dict(lb) for lb in f.labels]}) + "\n")
    meta = {"version": DATASET_VERSION, "n": len(frames), "hash": frames_hash(frames),
            "settings": settings.as_dict() if settings else None}
    (folder / "meta.json").write_text(json.dumps(meta, indent=1))
    return folder


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description="write labelled simulator frames (PNG + labels.jsonl) into a folder")
    p.add_argument("out", help="folder to write into (outside the repository)")
    p.add_argument("--split", default="held_out", choices=list(SPLITS))
    p.add_argument("--n", type=int, default=100)
    p.add_argument("--offset", type=int, default=0)
    a = p.parse_args(argv)
    frames = split(a.split, a.n, a.offset)
    print(write_frames(Path(a.out), frames, SETTINGS[a.split]))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
