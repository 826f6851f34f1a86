"""Learned detector ("cnn"): a small single-shot CNN for markers and persons, trained on randomised simulator
frames (`pillars train perception`, pillars/study/perception/train.py; judged by `pillars eval perception`).

CenterNet-style (Zhou et al., "Objects as Points", 2019), shrunk for one CPU thread:
- input: the 320x240 BGR frame as is (another size is resized to it), scaled to [-0.5, 0.5];
- backbone: 3x3 conv + batch norm + ReLU stages at strides 2, 4, 8, 16 and 32, the stride-32 and stride-16
  features added back onto stride 8 (nearest upsampling after a 1x1 conv: a small feature pyramid, so a near
  person filling the image is seen whole while a marker 8 m away, 3-5 px wide, keeps its own cells);
- head at stride 8 (a 40x30 grid): per class a centre heatmap (sigmoid), per cell the box size as
  log(w / 8), log(h / 8) and the sub-cell offset of the centre.
Decoding: peaks of the heatmap (3x3 max), score >= score_threshold, centre = (cell + offset) x 8, then greedy
same-class suppression of boxes overlapping a better one by IoU > nms_iou or lying with their centre inside it and
mostly (nms_inside) within it (a second peak on one body), best max_boxes first.  Per-class score thresholds,
chosen on the validation frames when training, are folded into the heatmap bias, so one score_threshold (0.35)
serves both classes.  Boxes are the
box of the body's VISIBLE pixels (what the simulator's labels give), in the pixel-edge convention of
detector.Detection; class "marker" is reported with the label "object" like MarkerDetector's boxes.

The weights (services/perception/weights/cnn_detector.pt, with cnn_detector.json: how they were made) hold the
architecture's channel widths and a format tag; a missing, unreadable or non-fitting file raises WeightsError
naming it.  Torch's intra-op threads are capped (`threads`, default 1: the pipeline runs one process per
pillar); `detect_batch` runs several frames in one forward pass (the evaluation).
"""
from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np
import torch
from torch import nn
from torch.nn import functional as F

from common.messages import MAX_BOXES
from common.weights import WeightsError, read_weights  # noqa: F401 - WeightsError is part of this module's API

from .detector import Detection

FORMAT = "pillars-cnn-detector/1"
WEIGHTS = Path(__file__).resolve().parent / "weights" / "cnn_detector.pt"
INPUT_W, INPUT_H = 320, 240
STRIDE = 8
CLASSES = ("object", "person")             # heatmap channel -> Detection.label (the simulator's "marker" = object)
DEFAULT_CHANNELS = (8, 16, 32, 64, 64)     # strides 2, 4, 8, 16, 32 (the shipped weights name their own)
DEFAULT_SCORE_THRESHOLD = 0.35             # training folds per-class thresholds into the heatmap bias to this


def _cbr(cin: int, cout: int, stride: int = 1) -> nn.Sequential:
    return nn.Sequential(nn.Conv2d(cin, cout, 3, stride, 1, bias=False), nn.BatchNorm2d(cout), nn.ReLU(inplace=True))


class CenterNetSmall(nn.Module):
    """Image (N, 3, 240, 320) in [-0.5, 0.5] -> (N, 2 + 2 + 2, 30, 40): heatmap logits per class, log size, offset."""

    def __init__(self, channels: tuple[int, ...] = DEFAULT_CHANNELS, n_classes: int = len(CLASSES)):
        super().__init__()
        c2, c4, c8, c16, c32 = channels
        self.channels, self.n_classes = tuple(int(c) for c in channels), int(n_classes)
        self.s2 = _cbr(3, c2, 2)
        self.s4 = _cbr(c2, c4, 2)
        self.s8 = nn.Sequential(_cbr(c4, c8, 2), _cbr(c8, c8))
        self.s16 = nn.Sequential(_cbr(c8, c16, 2), _cbr(c16, c16))
        self.s32 = nn.Sequential(_cbr(c16, c32, 2), _cbr(c32, c32))
        self.lat32 = nn.Conv2d(c32, c16, 1)
        self.lat16 = nn.Conv2d(c16, c8, 1)
        self.head = _cbr(c8, c8)
        self.out = nn.Conv2d(c8, n_classes + 4, 1)
        nn.init.constant_(self.out.bias[:n_classes], -4.0)        # start with "nothing here" (focal-loss prior)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        f8 = self.s8(self.s4(self.s2(x)))
        f16 = self.s16(f8)
        f32 = self.s32(f16)
        f16 = f16 + F.interpolate(self.lat32(f32), size=f16.shape[-2:], mode="nearest")
        f8 = f8 + F.interpolate(self.lat16(f16), size=f8.shape[-2:], mode="nearest")
        return self.out(self.head(f8))


def to_input(images: list[np.ndarray] | np.ndarray) -> torch.Tensor:
    """BGR uint8 frames (HxWx3 each) -> (N, 3, 240, 320) float tensor in [-0.5, 0.5]."""
    if isinstance(images, np.ndarray) and images.ndim == 4:
        arr = images
    else:
        frames = []
        for img in images:
            img = np.asarray(img)
            if img.ndim != 3 or img.shape[2] != 3 or img.dtype != np.uint8:
                raise ValueError(f"expected an HxWx3 uint8 BGR image, got shape {img.shape} dtype {img.dtype}")
            if img.shape[:2] != (INPUT_H, INPUT_W):
                img = cv2.resize(img, (INPUT_W, INPUT_H), interpolation=cv2.INTER_AREA)
            frames.append(img)
        arr = np.stack(frames) if frames else np.zeros((0, INPUT_H, INPUT_W, 3), np.uint8)
    t = torch.from_numpy(np.ascontiguousarray(arr)).permute(0, 3, 1, 2).float()
    return t.mul_(1.0 / 255.0).sub_(0.5)


def _iou(a: Detection, b: Detection) -> float:
    iw = min(a.cx + a.w / 2, b.cx + b.w / 2) - max(a.cx - a.w / 2, b.cx - b.w / 2)
    ih = min(a.cy + a.h / 2, b.cy + b.h / 2) - max(a.cy - a.h / 2, b.cy - b.h / 2)
    if iw <= 0 or ih <= 0:
        return 0.0
    inter = iw * ih
    return inter / (a.area + b.area - inter)


def _inside_share(a: Detection, b: Detection) -> float:
    """Share of the smaller box's area inside the other box."""
    iw = min(a.cx + a.w / 2, b.cx + b.w / 2) - max(a.cx - a.w / 2, b.cx - b.w / 2)
    ih = min(a.cy + a.h / 2, b.cy + b.h / 2) - max(a.cy - a.h / 2, b.cy - b.h / 2)
    if iw <= 0 or ih <= 0:
        return 0.0
    return iw * ih / min(a.area, b.area)


def _duplicate(better: Detection, d: Detection, nms_iou: float, nms_inside: float, image_h: float = INPUT_H) -> bool:
    """d repeats `better` (same class): IoU above nms_iou, or d's centre inside `better` with more than nms_inside
    of the smaller box inside the other (a second peak on one body: its legs, its head)."""
    if better.label != d.label:
        return False
    if _iou(better, d) > nms_iou:
        return True
    inside = abs(d.cx - better.cx) <= better.w / 2 and abs(d.cy - better.cy) <= better.h / 2
    return (inside and _inside_share(better, d) > nms_inside) or _stacked(better, d, image_h)


STACKED_OVERLAP = 0.8       # share of the narrower box's width that must lie within the other's columns


def _stacked(better: Detection, d: Detection, image_h: float) -> bool:
    """d is the upper part of a near body cut by the image's bottom edge: `better` reaches that edge, d lies
    above it within its columns (more than STACKED_OVERLAP of the narrower width) and the two boxes touch or
    overlap.  Such a marker gave a second box on its upper half, and the robot's depth lookup made one position
    of each: two map entries 1 cm apart for one marker.  (Without the edge condition the rule also dropped a
    marker standing behind another: 2 % less marker recall on the held-out set.)"""
    if better.cy + better.h / 2 < image_h - 1 or d.cy >= better.cy:
        return False
    left, right = max(better.cx - better.w / 2, d.cx - d.w / 2), min(better.cx + better.w / 2, d.cx + d.w / 2)
    if right - left < STACKED_OVERLAP * min(better.w, d.w):
        return False
    top, bottom = max(better.cy - better.h / 2, d.cy - d.h / 2), min(better.cy + better.h / 2, d.cy + d.h / 2)
    return bottom >= top


def decode(out: torch.Tensor, max_boxes: int = MAX_BOXES, score_threshold: float = DEFAULT_SCORE_THRESHOLD,
           nms_iou: float = 0.5, image_size: tuple[int, int] = (INPUT_W, INPUT_H), n_classes: int = len(CLASSES),
           nms_inside: float = 0.8) -> list[list[Detection]]:
    """Network output (N, C + 4, h, w) -> per image at most max_boxes detections, best first, in pixels of an
    image of `image_size` (W, H).  Same-class duplicates (_duplicate) of a better box are dropped;
    nms_inside >= 1 turns the containment rule off."""
    W, H = image_size
    sx, sy = W / (out.shape[-1] * STRIDE), H / (out.shape[-2] * STRIDE)
    heat = torch.sigmoid(out[:, :n_classes])
    peaks = (heat == F.max_pool2d(heat, 3, 1, 1)) & (heat >= score_threshold)
    result: list[list[Detection]] = []
    for n in range(out.shape[0]):
        cls, iy, ix = torch.nonzero(peaks[n], as_tuple=True)
        scores = heat[n, cls, iy, ix]
        order = torch.argsort(scores, descending=True)[:max(4 * max_boxes, 20)]
        dets: list[Detection] = []
        for k in order.tolist():
            c, y, x = int(cls[k]), int(iy[k]), int(ix[k])
            lw, lh, ox, oy = (float(v) for v in out[n, n_classes:n_classes + 4, y, x])
            cx, cy = (x + ox) * STRIDE * sx, (y + oy) * STRIDE * sy
            w, h = float(np.exp(np.clip(lw, -3, 6))) * STRIDE * sx, float(np.exp(np.clip(lh, -3, 6))) * STRIDE * sy
            x0, x1 = max(0.0, cx - w / 2), min(float(W), cx + w / 2)
            y0, y1 = max(0.0, cy - h / 2), min(float(H), cy + h / 2)
            if x1 <= x0 or y1 <= y0:
                continue
            d = Detection(0.5 * (x0 + x1), 0.5 * (y0 + y1), x1 - x0, y1 - y0, float(scores[k]), CLASSES[c])
            if any(_duplicate(o, d, nms_iou, nms_inside, H) for o in dets):
                continue
            dets.append(d)
            if len(dets) >= max_boxes:
                break
        result.append(dets)
    return result


def load_weights(path: Path | str | None = None) -> tuple[CenterNetSmall, dict]:
    """(network in eval mode, the file's metadata); WeightsError naming the file if it is missing or does not fit."""
    path = Path(path) if path else WEIGHTS
    blob = read_weights(path, "CNN detector", FORMAT, "pillars train perception")
    try:
        net = CenterNetSmall(tuple(blob["channels"]), len(blob["classes"]))
        net.load_state_dict(blob["state_dict"])
    except (KeyError, RuntimeError, TypeError, ValueError) as e:
        raise WeightsError(f"CNN detector weights {path} do not fit the network: {e}") from e
    if tuple(blob["classes"]) != CLASSES:
        raise WeightsError(f"CNN detector weights {path} have classes {blob['classes']}, expected {CLASSES}")
    net.eval()
    return net, {k: v for k, v in blob.items() if k != "state_dict"}


def save_weights(net: CenterNetSmall, path: Path | str, **meta) -> Path:
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    state = {k: v.detach().clone() for k, v in net.state_dict().items()}
    torch.save({"format": FORMAT, "channels": list(net.channels), "classes": list(CLASSES),
                "input": [INPUT_W, INPUT_H], "stride": STRIDE, "state_dict": state, **meta}, path)
    return path


class CnnDetector:
    """`update(image_bgr) -> list[Detection]` (labels "object" and "person"), best first;
    `detect_batch(images)` for many frames at once."""

    name = "cnn"

    def __init__(self, max_boxes: int = MAX_BOXES, weights: Path | str | None = None, score_threshold: float = 0.35,
                 threads: int = 1, nms_iou: float = 0.5):
        if max_boxes < 1:
            raise ValueError("max_boxes must be >= 1")
        if threads < 1:
            raise ValueError("threads must be >= 1")
        self.max_boxes, self.score_threshold, self.nms_iou = int(max_boxes), float(score_threshold), float(nms_iou)
        torch.set_num_threads(int(threads))       # per process: the pipeline runs one process per pillar
        self.net, self.meta = load_weights(weights)

    @classmethod
    def from_config(cls, c) -> "CnnDetector":
        return cls(c.max_boxes, getattr(c, "cnn_weights", None) or None, getattr(c, "cnn_score_threshold", 0.35),
                   getattr(c, "cnn_threads", 1))

    def detect_batch(self, images: list[np.ndarray], batch_size: int = 32) -> list[list[Detection]]:
        out: list[list[Detection]] = []
        for i in range(0, len(images), batch_size):
            chunk = images[i:i + batch_size]
            sizes = {(im.shape[1], im.shape[0]) for im in chunk}
            if len(sizes) != 1:
                raise ValueError("detect_batch needs frames of one size")
            with torch.inference_mode():
                raw = self.net(to_input(chunk))
            out += decode(raw, self.max_boxes, self.score_threshold, self.nms_iou, image_size=sizes.pop())
        return out

    def update(self, image_bgr: np.ndarray) -> list[Detection]:
        img = np.asarray(image_bgr)
        if img.ndim != 3 or img.shape[2] != 3 or img.dtype != np.uint8:
            raise ValueError(f"expected an HxWx3 uint8 BGR image, got shape {img.shape} dtype {img.dtype}")
        return self.detect_batch([img])[0]
