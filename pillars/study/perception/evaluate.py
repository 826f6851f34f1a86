"""`pillars eval perception`: the detectors side by side on the held-out frames (issue 10's table).

Frames: the held-out split of pillars.study.perception.dataset (seeds 2,000,000 + k, other textures, lighting,
noise and more distractors than training).  Every detector sees the same frames, one at a time, on one CPU
thread (torch and OpenCV capped to 1).

Matching rule (centre rule, not IoU: HOG's boxes are shrunk windows and would fail an IoU test while pointing
at the right person): per class, detections best score first; a detection matches the unmatched label of its
class whose visible box contains the detection's centre (nearest label centre first).  A detection matching a
"don't care" label (less than 25 % of its silhouette visible, or fewer than 20 visible pixels: dataset.is_dont_care)
counts neither way; one matching no label is a false positive (a second detection on a matched label is one too).

Bands are the label's: range (camera to the body's axis) 0.5-1, 1-2, 2-4, 4-8 m; bearing "centre"
(|bearing| <= 20 deg), "side" (whole silhouette inside the image's width), "partly out" (the silhouette crosses the
left or right border).  "Touching": labels whose visible boxes touch or overlap another marker's or person's
(within 1 px).  Centre error: distance [px] between a matched detection's box centre and the label's visible-box
centre.  The targets row is the issue's: recall over 0.8-6 m and every bearing.  "marker+hog" is the combination
the pipeline runs (services.perception.person.MarkerAndPersonDetector: persons first, then markers, max_boxes
together), composed from the two detectors' outputs on each frame; its time is the sum of theirs.
"""
from __future__ import annotations

import math
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from pillars.study.perception import dataset as ds

RANGE_BANDS = ((0.5, 1.0), (1.0, 2.0), (2.0, 4.0), (4.0, 8.0))
BEARING_BANDS = ("centre", "side", "partly out")
CENTRE_DEG = 20.0
TARGET_RANGE = (0.8, 6.0)
TARGETS = {"object": 0.98, "person": 0.95, "fp_per_100": 1.0, "centre_px": 3.0, "ms": 15.0}
CLASS_NAMES = {"object": "marker", "person": "person"}
THIN_RADIUS = 0.08        # [m] thinner markers: poles (frames version 3), which the first CNN missed


@dataclass
class LabelRecord:
    cls: str                  # Detection label: "object" | "person"
    range: float
    bearing_band: str
    touching: bool
    found: bool
    centre_err: float | None
    radius: float = 0.0       # the body's [m] (markers thinner than THIN_RADIUS: the generator's poles)


@dataclass
class Tally:
    """Everything one detector did on one set of frames."""
    labels: list[LabelRecord] = field(default_factory=list)
    tp: dict[str, int] = field(default_factory=lambda: {"object": 0, "person": 0})
    fp: dict[str, int] = field(default_factory=lambda: {"object": 0, "person": 0})
    frames: int = 0
    cpu_s: float = 0.0

    def recall(self, cls: str, pred=lambda r: True) -> tuple[float | None, int]:
        rs = [r for r in self.labels if r.cls == cls and pred(r)]
        return (sum(r.found for r in rs) / len(rs) if rs else None), len(rs)

    def precision(self, cls: str) -> float | None:
        n = self.tp[cls] + self.fp[cls]
        return self.tp[cls] / n if n else None

    def fp_per_100(self) -> float:
        return 100.0 * sum(self.fp.values()) / max(self.frames, 1)

    def centre_errors(self, cls: str | None = None) -> np.ndarray:
        return np.array([r.centre_err for r in self.labels if r.found and (cls is None or r.cls == cls)], float)

    def ms_per_frame(self) -> float:
        return 1e3 * self.cpu_s / max(self.frames, 1)


def bearing_band(lb, width: int) -> str:
    x0, _, x1, _ = lb.full_box
    if x0 < 0 or x1 >= width:
        return "partly out"
    return "centre" if abs(math.degrees(lb.bearing)) <= CENTRE_DEG else "side"


def _touching(labels) -> set[int]:
    boxes = [(i, ds.edge_box(lb)) for i, lb in enumerate(labels) if lb.label in ds.DETECTION_LABEL]
    out = set()
    for i, a in boxes:
        for j, b in boxes:
            if i < j and a[0] <= b[2] + 1 and b[0] <= a[2] + 1 and a[1] <= b[3] + 1 and b[1] <= a[3] + 1:
                out |= {i, j}
    return out


def score_frame(tally: Tally, dets, labels, width: int) -> None:
    """Match one frame's detections against its labels (the rule in the module docstring) into `tally`."""
    tally.frames += 1
    touching = _touching(labels)
    for cls in ("object", "person"):
        idx = [i for i, lb in enumerate(labels) if ds.DETECTION_LABEL.get(lb.label) == cls]
        matched: dict[int, float] = {}
        for d in sorted((d for d in dets if d.label == cls), key=lambda d: -d.score):
            best, best_dist = None, math.inf
            for i in idx:
                if i in matched:
                    continue
                x0, y0, x1, y1 = ds.edge_box(labels[i])
                if x0 <= d.cx <= x1 and y0 <= d.cy <= y1:
                    dist = math.hypot(d.cx - 0.5 * (x0 + x1), d.cy - 0.5 * (y0 + y1))
                    if dist < best_dist:
                        best, best_dist = i, dist
            if best is None:
                tally.fp[cls] += 1
                continue
            matched[best] = best_dist
            if not ds.is_dont_care(labels[best]):
                tally.tp[cls] += 1
        for i in idx:
            lb = labels[i]
            if ds.is_dont_care(lb):
                continue
            tally.labels.append(LabelRecord(cls, lb.range, bearing_band(lb, width), i in touching, i in matched,
                                            matched.get(i), float(lb.body.radius)))


# ---- detectors -------------------------------------------------------------------------------------------------
def make_detectors(names: list[str], weights: str | None = None) -> dict:
    """name -> (callable frame -> detections); "marker+hog" is composed from "marker" and "hog" (see docstring)."""
    from common.config import PerceptionConfig
    from services.perception.detector import MarkerDetector
    cfg = PerceptionConfig()
    out = {}
    if any(n in names for n in ("marker", "marker+hog")):
        out["marker"] = MarkerDetector.from_config(cfg)
    if any(n in names for n in ("hog", "marker+hog")):
        from services.perception.person import HogPersonDetector
        out["hog"] = HogPersonDetector.from_config(cfg)
    if "ssdlite" in names:                      # the pretrained real-image person detector
        from services.perception.ssdlite import SsdlitePersonDetector
        out["ssdlite"] = SsdlitePersonDetector(cfg.max_boxes, num_threads=1)
    if "cnn" in names:
        from services.perception.cnn import CnnDetector
        out["cnn"] = CnnDetector(cfg.max_boxes, weights, threads=1)
    return out


def evaluate(frames: list[ds.Frame], names: list[str], weights: str | None = None, log=print) -> dict[str, Tally]:
    import cv2
    import torch
    cv2.setNumThreads(1)
    torch.set_num_threads(1)
    from common.messages import MAX_BOXES
    dets = make_detectors(names, weights)
    width = frames[0].image.shape[1] if frames else 320
    results: dict[str, list] = {}
    tallies: dict[str, Tally] = {}
    for name, det in dets.items():
        t0 = time.process_time()
        w0 = time.perf_counter()
        results[name] = [det.update(f.image) for f in frames]
        t = Tally()
        t.cpu_s = time.process_time() - t0
        tallies[name] = t
        log(f"  {name}: {len(frames)} frames, {1e3 * t.cpu_s / max(len(frames), 1):.1f} ms CPU per frame "
            f"({time.perf_counter() - w0:.1f} s wall)")
    if "marker+hog" in names:
        results["marker+hog"] = [(p + m)[:MAX_BOXES] for p, m in zip(results["hog"], results["marker"])]
        t = Tally()
        t.cpu_s = tallies["hog"].cpu_s + tallies["marker"].cpu_s
        tallies["marker+hog"] = t
    out = {}
    for name in names:
        t = tallies[name]
        for f, d in zip(frames, results[name]):
            score_frame(t, d, f.labels, width)
        out[name] = t
    return out


# ---- the table ---------------------------------------------------------------------------------------------------
def _fmt(v, n=None, digits=3) -> str:
    if v is None:
        return "–"
    s = f"{v:.{digits}f}"
    return f"{s} ({n})" if n is not None else s


def classes_of(name: str) -> tuple[str, ...]:
    return {"marker": ("object",), "hog": ("person",), "ssdlite": ("person",)}.get(name, ("object", "person"))


def table(tallies: dict[str, Tally], n_frames: int) -> str:
    names = list(tallies)
    lo, hi = TARGET_RANGE

    def in_target(r) -> bool:
        return lo <= r.range <= hi
    rows: list[tuple[str, list[str], str]] = []

    def per_class(title, cls, pred, target=""):
        cells = []
        for n in names:
            if cls not in classes_of(n):
                cells.append("n/a")
                continue
            v, k = tallies[n].recall(cls, pred)
            cells.append(_fmt(v, k))
        rows.append((title, cells, target))

    for cls in ("object", "person"):
        c = CLASS_NAMES[cls]
        per_class(f"**{c} recall, {lo}–{hi} m, whole field of view**", cls, in_target, f"≥ {TARGETS[cls]}")
        rows.append((f"{c} precision", [_fmt(tallies[n].precision(cls)) if cls in classes_of(n) else "n/a"
                                        for n in names], ""))
        for b0, b1 in RANGE_BANDS:
            per_class(f"{c} recall {b0}–{b1} m", cls, lambda r, b0=b0, b1=b1: b0 <= r.range < b1 or
                      (b1 == RANGE_BANDS[-1][1] and r.range == b1))
        for band in BEARING_BANDS:
            per_class(f"{c} recall, bearing {band}", cls, lambda r, band=band: r.bearing_band == band)
        per_class(f"{c} recall, partly out of the image, {lo}–{hi} m", cls,
                  lambda r: r.bearing_band == "partly out" and in_target(r))
        per_class(f"{c} recall, touching others", cls, lambda r: r.touching)
        if cls == "object":
            per_class(f"{c} recall, thin (radius < {THIN_RADIUS} m), {lo}–{hi} m", cls,
                      lambda r: r.radius < THIN_RADIUS and in_target(r))
    rows.append(("false positives per 100 frames", [_fmt(tallies[n].fp_per_100(), digits=1) for n in names],
                 f"≤ {TARGETS['fp_per_100']:.0f}"))
    for cls in ("object", "person"):
        cells = []
        for n in names:
            e = tallies[n].centre_errors(cls)
            cells.append("n/a" if cls not in classes_of(n) else
                         (f"{np.mean(e):.2f} / {np.percentile(e, 95):.1f}" if len(e) else "–"))
        rows.append((f"{CLASS_NAMES[cls]} centre error mean / p95 [px]", cells, f"≤ {TARGETS['centre_px']:.0f}"))
    rows.append(("CPU ms per frame (1 thread)", [f"{tallies[n].ms_per_frame():.1f}" for n in names],
                 f"≤ {TARGETS['ms']:.0f}"))
    head = "| metric | " + " | ".join(names) + " | target |\n|---|" + "---|" * len(names) + "---|\n"
    body = "".join(f"| {t} | " + " | ".join(c) + f" | {g} |\n" for t, c, g in rows)
    note = (f"\n{n_frames} held-out frames; recall cells: value (number of labels).  Matching: detection centre "
            f"inside the label's visible box, one-to-one per class; don't care: visible fraction < "
            f"{ds.DONT_CARE_VISIBLE} or < {ds.DONT_CARE_PIXELS} visible px.\n")
    return head + body + note


def summary(t: Tally) -> dict:
    """The few numbers the training's provenance keeps."""
    lo, hi = TARGET_RANGE
    out = {"frames": t.frames, "fp_per_100": round(t.fp_per_100(), 2), "ms_per_frame": round(t.ms_per_frame(), 2)}
    for cls in ("object", "person"):
        c = CLASS_NAMES[cls]
        r, n = t.recall(cls, lambda r: lo <= r.range <= hi)
        out[f"{c}_recall_{lo}-{hi}m"] = None if r is None else round(r, 4)
        out[f"{c}_labels_{lo}-{hi}m"] = n
        p = t.precision(cls)
        out[f"{c}_precision"] = None if p is None else round(p, 4)
        e = t.centre_errors(cls)
        out[f"{c}_centre_err_px_mean"] = round(float(np.mean(e)), 3) if len(e) else None
    return out


# ---- command line (the parser: pillars/study/perception/commands.py) ------------------------------------------
def run_eval(a) -> int:
    t0 = time.perf_counter()
    frames = ds.split("held_out", a.frames, a.offset, jobs=a.jobs)
    print(f"rendered {len(frames)} held-out frames in {time.perf_counter() - t0:.1f} s ({ds.DATASET_VERSION})")
    tallies = evaluate(frames, list(a.detectors), a.weights)
    text = table(tallies, len(frames))
    print(text)
    if a.out:
        Path(a.out).parent.mkdir(parents=True, exist_ok=True)
        Path(a.out).write_text(f"# Perception on the held-out simulator frames\n\n{text}")
        print(f"wrote {a.out}")
    return 0
