"""Person detector ("hog"): OpenCV's HOG + linear-SVM people detector (Dalal & Triggs, the INRIA model that
ships inside OpenCV 4), standing in for the paper's OpenPifPaf, which cannot run here (environment notes).

Steps per frame:
1. upscale the image by `hog_upscale` (the 64x128 INRIA window needs a person about 100 px tall: at 320x240 that
   is a person 3 m away; upscaling 1.25x reaches ~3.7 m, and the pyramid of detectMultiScale covers nearer ones
   down to ~1.7 m, where the window with its margins no longer fits the 240 rows);
2. near persons (optional, `hog_pad_frac` > 0): a second pass on the image scaled by `hog_near_scale` and
   padded at the top and bottom (`hog_pad_frac` of its height, border replicated), so a person 1.3-1.7 m away,
   whose window sticks out of the image, can be scored.  A separate small image, because padding the
   upscaled one (as this detector first did) doubled the cost of every frame for windows only the coarsest
   pyramid levels use: 162 against 80 ms of CPU per 320x240 frame; the two passes cost about 1.3x one;
3. detectMultiScale on each (stride `hog_win_stride`, pyramid factor `hog_scale`, SVM threshold
   `hog_hit_threshold`), then non-maximum suppression of overlapping windows of both (IoU > `hog_nms_iou`);
4. ground-plane check: the camera is level, so a person standing on the floor always crosses the horizon row
   (`horizon_row` x image height; the Loomo's cy / 480): windows that do not are dropped (false positives in
   the floor texture or the background);
4b. whole persons only: a window must reach above the horizon by at least `hog_min_above_horizon` of
   how far it reaches below (a whole person 1.5-2 m tall reaches about as far above the camera's 0.8 m as below
   it).  What fails is a leg scored alone, at a person cut by the image side or mid-stride, and its centre is
   a half stride off the person's (0.15-0.2 m, measured on the rendered walker); such biased positions would
   pull the map's person track sideways, so fewer, unbiased detections are better;
5. the window is shrunk to the body (`hog_body_frac` of its width and height: the INRIA window has margins
   around the person), so the robot's depth lookup sees the person's pixels, not the floor beside them.
Score = logistic of the SVM margin.  Label "person".
"""
from __future__ import annotations

import math

import cv2
import numpy as np

from common.messages import MAX_BOXES

from .detector import Detection, MarkerDetector


def nms(rects: np.ndarray, scores: np.ndarray, iou_max: float) -> list[int]:
    """Greedy non-maximum suppression of (x, y, w, h) boxes; a box also goes when it lies mostly (> iou_max of
    its own area) inside a better one (HOG gives nested windows at neighbouring scales)."""
    x0, y0 = rects[:, 0], rects[:, 1]
    x1, y1 = x0 + rects[:, 2], y0 + rects[:, 3]
    area = rects[:, 2] * rects[:, 3]
    keep: list[int] = []
    for i in np.argsort(-scores):
        ok = True
        for j in keep:
            iw = max(0.0, min(x1[i], x1[j]) - max(x0[i], x0[j]))
            ih = max(0.0, min(y1[i], y1[j]) - max(y0[i], y0[j]))
            inter = iw * ih
            if inter / (area[i] + area[j] - inter) > iou_max or inter / area[i] > 0.7:
                ok = False
                break
        if ok:
            keep.append(int(i))
    return keep


class HogPersonDetector:
    """`update(image_bgr) -> list[Detection]` (label "person"), highest score first."""

    name = "hog"

    def __init__(self, max_boxes: int = MAX_BOXES, upscale: float = 1.5, scale: float = 1.05, hit_threshold: float = 0.0,
                 win_stride: int = 8, pad_frac: float = 0.15, nms_iou: float = 0.3, horizon_row: float = 0.525,
                 body_frac: tuple[float, float] = (0.5, 0.8), min_box_area_px: int = 12,
                 min_above_horizon: float = 0.4, near_scale: float = 0.6):
        if not hasattr(cv2, "HOGDescriptor"):
            raise RuntimeError("this OpenCV has no HOGDescriptor (OpenCV 5 removed it): install "
                               "opencv-python-headless<5")
        if upscale <= 0 or scale <= 1.0 or win_stride < 1 or near_scale <= 0:
            raise ValueError("hog upscale and near_scale must be > 0, scale > 1 and win_stride >= 1")
        self.max_boxes = int(max_boxes)
        self.upscale, self.scale, self.hit_threshold = float(upscale), float(scale), float(hit_threshold)
        self.win_stride, self.pad_frac, self.nms_iou = int(win_stride), float(pad_frac), float(nms_iou)
        self.horizon_row = float(horizon_row)
        self.body_frac = (float(body_frac[0]), float(body_frac[1]))
        self.min_box_area_px = int(min_box_area_px)
        self.min_above_horizon = float(min_above_horizon)
        self.near_scale = float(near_scale)
        self._hog = cv2.HOGDescriptor()
        self._hog.setSVMDetector(cv2.HOGDescriptor_getDefaultPeopleDetector())

    @classmethod
    def from_config(cls, c) -> "HogPersonDetector":
        return cls(c.max_boxes, c.hog_upscale, c.hog_scale, c.hog_hit_threshold, c.hog_win_stride, c.hog_pad_frac,
                   c.hog_nms_iou, c.horizon_row, tuple(c.hog_body_frac), c.min_box_area_px,
                   c.hog_min_above_horizon, c.hog_near_scale)

    def _detect(self, img: np.ndarray, k: float, pad_frac: float) -> tuple[np.ndarray, np.ndarray]:
        """detectMultiScale on the image scaled by k and padded by pad_frac of its height at the top and the
        bottom: windows (x, y, w, h) in the original image's pixels, and their SVM margins."""
        H, W = img.shape[:2]
        big = img if k == 1.0 else cv2.resize(img, (int(round(W * k)), int(round(H * k))),
                                              interpolation=cv2.INTER_AREA if k < 1 else cv2.INTER_LINEAR)
        pad = int(round(pad_frac * big.shape[0]))
        if pad:
            big = cv2.copyMakeBorder(big, pad, pad, 0, 0, cv2.BORDER_REPLICATE)
        s = self.win_stride
        rects, weights = self._hog.detectMultiScale(big, hitThreshold=self.hit_threshold, winStride=(s, s),
                                                    padding=(8, 8), scale=self.scale)
        rects = np.asarray(rects, dtype=float).reshape(-1, 4)
        weights = np.asarray(weights, dtype=float).reshape(-1)
        rects[:, 1] -= pad
        return rects / k, weights

    def update(self, image_bgr: np.ndarray) -> list[Detection]:
        img = np.asarray(image_bgr)
        if img.ndim != 3 or img.shape[2] != 3 or img.dtype != np.uint8:
            raise ValueError(f"expected an HxWx3 uint8 BGR image, got shape {img.shape} dtype {img.dtype}")
        H, W = img.shape[:2]
        passes = [(self.upscale, 0.0)] + ([(self.near_scale, self.pad_frac)] if self.pad_frac > 0 else [])
        found_r, found_w = [], []
        for k, pad_frac in passes:
            r, w = self._detect(img, k, pad_frac)
            found_r.append(r)
            found_w.append(w)
        rects, weights = np.concatenate(found_r), np.concatenate(found_w)
        if len(rects) == 0:
            return []
        horizon = self.horizon_row * H
        above, below = horizon - rects[:, 1], rects[:, 1] + rects[:, 3] - horizon
        whole = (above >= 0) & (below >= 0) & (above >= self.min_above_horizon * below)      # steps 4 and 4b
        rects, weights = rects[whole], weights[whole]
        keep = nms(rects, weights, self.nms_iou)                  # after 4b: a leg suppresses nothing
        rects, weights = rects[keep], weights[keep]
        out = []
        for (x, y, w, h), weight in zip(rects, weights):
            cx, cy = x + 0.5 * w, y + 0.5 * h
            bw, bh = self.body_frac[0] * w, self.body_frac[1] * h
            # clip to the image (a near person's window may stick out at the top or bottom)
            x0, x1 = max(0.0, cx - 0.5 * bw), min(float(W), cx + 0.5 * bw)
            y0, y1 = max(0.0, cy - 0.5 * bh), min(float(H), cy + 0.5 * bh)
            if (x1 - x0) * (y1 - y0) < self.min_box_area_px:
                continue
            score = 1.0 / (1.0 + math.exp(-float(weight)))
            out.append(Detection(0.5 * (x0 + x1), 0.5 * (y0 + y1), x1 - x0, y1 - y0, score, "person"))
        out.sort(key=lambda d: d.score, reverse=True)
        return out[:self.max_boxes]


class MarkerAndPersonDetector:
    """"marker+hog": the marker detector and the person detector on the same frame; persons first (they
    matter most for safety when the five slots of the robot protocol are not enough)."""

    name = "marker+hog"

    def __init__(self, marker, person, max_boxes: int = MAX_BOXES):
        self.marker, self.person, self.max_boxes = marker, person, int(max_boxes)

    @classmethod
    def from_config(cls, c) -> "MarkerAndPersonDetector":
        return cls(MarkerDetector.from_config(c), HogPersonDetector.from_config(c), c.max_boxes)

    def update(self, image_bgr: np.ndarray) -> list[Detection]:
        return (self.person.update(image_bgr) + self.marker.update(image_bgr))[:self.max_boxes]
