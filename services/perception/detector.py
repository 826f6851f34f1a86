"""Perception algorithms: camera image (BGR, HxWx3 uint8) -> bounding boxes.

`MarkerDetector` ("marker") is the fast classical detector of the simulator's static-object markers
(the paper's "minion" detector, §3.1, done with colour segmentation instead of the original tiny CNN).
A marker is a vertical billboard: saturated yellow body, a dark goggle band (12 % of its height, centred
at 78 % of its height from the bottom) and blue overalls on its lowest 25 %.

Steps: BGR -> HSV; threshold the yellow; close it vertically (kernel scaled to the image height) and keep
of the filled pixels only the dark grey ones, so the goggle band joins the two yellow parts of a marker
while the floor between a far marker and a near one below it in the image, or the background between two
markers side by side, is never filled; connected components; re-join the two halves of a marker too
large for the kernel when the rows between them are goggle-dark; drop blobs under min_box_area_px;
extend each box over the blue overalls directly below it.

Boxes use the pixel-edge convention: a box covers columns [cx - w/2, cx + w/2), so a blob spanning
columns 10..19 has w = 10 and cx = 15.
"""
from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np

from common.messages import MAX_BOXES

# HSV ranges on OpenCV's scale (H 0-180, S and V 0-255).  Marker yellow BGR (0, 210, 255) is
# H 24.7, S 255, V 255.  H >= 20 and S >= 130 keep skin tones (H 5-18, S ~60-170) and orange out.
YELLOW_HSV_LO = (20, 130, 110)
YELLOW_HSV_HI = (32, 255, 255)
# Overalls BGR (160, 80, 20) is H 107, S 223, V 160.
BLUE_HSV_LO = (98, 120, 60)
BLUE_HSV_HI = (120, 255, 255)
# Goggle band BGR (40, 40, 40): dark and grey.  The chroma (max - min channel) is tested, not HSV's S,
# which is relative and large for noisy dark pixels; a person's dark-blue trousers (70, 45, 35) fail it.
DARK_V_MAX = 90
DARK_CHROMA_MAX = 30

# Vertical closing kernel height as a fraction of the image height: bridges a goggle band (12 % of the
# marker) for markers up to ~1.25 image heights tall; larger ones are re-joined by the goggle test.
CLOSE_KERNEL_FRAC = 0.15
# Geometry of the marker (fractions of its full height).
GOGGLE_FRAC = 0.12
OVERALLS_FRAC = 0.25
# Expected share of yellow pixels in a whole-marker box: body minus goggles = 1 - 0.25 - 0.12.
EXPECTED_YELLOW_FILL = 1.0 - OVERALLS_FRAC - GOGGLE_FRAC


@dataclass(frozen=True)
class Detection:
    cx: float          # box centre [px]
    cy: float
    w: float           # box size [px]
    h: float
    score: float       # 0..1
    label: str = "object"

    @property
    def area(self) -> float:
        return self.w * self.h


def _close_kernel(image_height: int) -> np.ndarray:
    k = max(3, int(round(CLOSE_KERNEL_FRAC * image_height)))
    return np.ones((k | 1, 1), np.uint8)    # odd height, one column wide: closes vertically only


class MarkerDetector:
    """Yellow/blue marker detector.  `update(image_bgr) -> list[Detection]`, largest first."""

    name = "marker"

    def __init__(self, max_boxes: int = MAX_BOXES, min_box_area_px: int = 12):
        if max_boxes < 1:
            raise ValueError("max_boxes must be >= 1")
        self.max_boxes = int(max_boxes)
        self.min_box_area_px = int(min_box_area_px)

    @classmethod
    def from_config(cls, perception_cfg) -> "MarkerDetector":
        return cls(perception_cfg.max_boxes, perception_cfg.min_box_area_px)

    def update(self, image_bgr: np.ndarray) -> list[Detection]:
        img = np.asarray(image_bgr)
        if img.ndim != 3 or img.shape[2] != 3 or img.dtype != np.uint8:
            raise ValueError(f"expected an HxWx3 uint8 BGR image, got shape {img.shape} dtype {img.dtype}")
        hsv = cv2.cvtColor(img, cv2.COLOR_BGR2HSV)
        yellow = cv2.inRange(hsv, YELLOW_HSV_LO, YELLOW_HSV_HI)
        blue = cv2.inRange(hsv, BLUE_HSV_LO, BLUE_HSV_HI)
        b, g, r = cv2.split(img)
        v = hsv[:, :, 2]                                           # = max channel
        chroma = cv2.subtract(v, cv2.min(cv2.min(b, g), r))
        # numpy, not cv2.compare: OpenCV treats a 1x1 Mat as a scalar there and raises
        dark = ((v <= DARK_V_MAX) & (chroma <= DARK_CHROMA_MAX)).astype(np.uint8) * 255   # 0 / 255

        closed = cv2.morphologyEx(yellow, cv2.MORPH_CLOSE, _close_kernel(img.shape[0]))
        body = cv2.bitwise_or(yellow, cv2.bitwise_and(closed, dark))   # yellow plus the goggles it encloses
        n, _, stats, _ = cv2.connectedComponentsWithStats(body, connectivity=8)
        # [x0, y0, x1, y1) boxes of the yellow blobs; tiny specks are dropped before merging.
        boxes = [[int(s[0]), int(s[1]), int(s[0] + s[2]), int(s[1] + s[3])]
                 for s in stats[1:n] if s[cv2.CC_STAT_AREA] >= 2]
        boxes = self._join_goggle_halves(boxes, dark)

        out: list[Detection] = []
        for x0, y0, x1, y1 in boxes:
            y_yellow_end = y1
            y1 = self._extend_over_overalls(blue, x0, x1, y0, y1)
            w, h = x1 - x0, y1 - y0
            if w * h < self.min_box_area_px:
                continue
            n_yellow = int(np.count_nonzero(yellow[y0:y_yellow_end, x0:x1]))
            fill = n_yellow / float(w * h)
            # Score: how much of the box is marker yellow, relative to a whole, ideal marker.
            score = float(min(1.0, fill / EXPECTED_YELLOW_FILL))
            out.append(Detection(x0 + w / 2.0, y0 + h / 2.0, float(w), float(h), score))
        out.sort(key=lambda d: d.area, reverse=True)
        return out[:self.max_boxes]

    @staticmethod
    def _join_goggle_halves(boxes: list[list[int]], dark: np.ndarray) -> list[list[int]]:
        """Merge a yellow blob with the one below it when their columns overlap and the rows between
        them are mostly dark: the goggle band of a marker taller than the closing kernel can bridge."""
        merged = True
        while merged and len(boxes) > 1:
            merged = False
            boxes.sort(key=lambda b: b[1])
            for i in range(len(boxes)):
                for j in range(len(boxes)):
                    a, b = boxes[i], boxes[j]
                    if i == j or b[1] < a[3]:
                        continue                      # b must start below a's bottom
                    ox0, ox1 = max(a[0], b[0]), min(a[2], b[2])
                    if ox1 - ox0 < 0.6 * min(a[2] - a[0], b[2] - b[0]):
                        continue
                    gap = b[1] - a[3]
                    union_h = b[3] - a[1]
                    # The band is 12 % of the marker; allow for antialiasing and a cut-off overalls part.
                    if gap > 0.2 * union_h + 2:
                        continue
                    if gap > 0 and np.mean(dark[a[3]:b[1], ox0:ox1] > 0) < 0.6:
                        continue
                    boxes[i] = [min(a[0], b[0]), a[1], max(a[2], b[2]), b[3]]
                    del boxes[j]
                    merged = True
                    break
                if merged:
                    break
        return boxes

    @staticmethod
    def _extend_over_overalls(blue: np.ndarray, x0: int, x1: int, y0: int, y1: int) -> int:
        """New bottom edge after adding the blue overalls directly below the yellow blob (if any).

        Only the blob's own columns are looked at, and at most 0.6 of the yellow height (the overalls
        are 25 % of a marker, i.e. a third of its yellow part; unbounded for a blob cut by the top
        border), so blue clothes of a person standing below or beside a marker are not swallowed."""
        H = blue.shape[0]
        # A blob cut by the top border shows less yellow than its overalls: no height bound then.
        max_rows = H if y0 == 0 else int(np.ceil(0.6 * (y1 - y0))) + 2
        y_end = min(H, y1 + max_rows)
        if y_end <= y1:
            return y1
        frac = np.mean(blue[y1:y_end, x0:x1] > 0, axis=1)
        rows = frac >= 0.5
        # The overalls must start right below the yellow (a row of antialiasing is tolerated).
        start = 0
        while start < min(2, len(rows)) and not rows[start]:
            start += 1
        if start >= len(rows) or not rows[start]:
            return y1
        stop = start
        while stop < len(rows) and rows[stop]:
            stop += 1
        return y1 + stop


def decode_image(width: int, height: int, encoding: str, data: bytes) -> np.ndarray:
    """Camera message bytes -> HxWx3 BGR uint8 (a view when already BGR)."""
    if len(data) != width * height * 3:
        raise ValueError(f"image data has {len(data)} bytes, expected {width}x{height}x3")
    img = np.frombuffer(data, dtype=np.uint8).reshape(height, width, 3)
    if encoding == "bgr8":
        return img
    if encoding == "rgb8":
        return cv2.cvtColor(img, cv2.COLOR_RGB2BGR)
    raise ValueError(f"unsupported image encoding {encoding!r} (bgr8 or rgb8)")
