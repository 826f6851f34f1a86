"""Robot-side depth lookup: boxes from Perception + the depth image -> P_obj in the robot frame (paper Eq. 1).

Per valid box (label > 0.5), as the original robot does (original-system.md §c.1), simplified:
1. take the depth pixels inside the box padded x1.2 around its centre, clipped to the image;
2. histogram them in 15 bins over 0-6000 mm (400 mm each); zero pixels (no return) and bin 0 (< 0.4 m, the
   robot's own body / too close for the sensor) are ignored; the fullest remaining bin wins;
3. z = the MEDIAN of the pixels in that bin (the paper says median; the original code took a weighted mean,
   §f.11); fewer than MIN_PIXELS pixels in it -> no return for that slot;
4. bearing psi from the box centre column through the intrinsics, positive to the left; range d = z / cos(psi);
   P_obj = (d cos psi, d sin psi), x forward, y left, origin at the robot (no camera offset: the simulated
   camera sits at the origin).
Simplifications against the original: the depth image is co-registered with the colour image (same size and
intrinsics), so there is no pitch-dependent homography, no +50 % box height, no 5x weighting of the top
centre, no edge rate limit and no head yaw (the head is fixed looking forward).
Noise (scenario.noise, seeded): z is scaled by (1 + N(0, depth_std)); with probability p_miss a valid box gives
no return; with probability p_spurious its depth comes from a wrong surface (uniform over SPURIOUS_RANGE), so
the position is on the box's bearing at a wrong range (a spurious detection).
"""
from __future__ import annotations

import math
import threading

import numpy as np

from common.loomo import Box

from .camera import DEPTH_MAX_MM, PinholeCamera

N_BINS = 15
PAD = 1.2
MIN_PIXELS = 20
SPURIOUS_RANGE = (0.5, 6.0)   # [m] z-depth of a spurious return


class DepthLookup:
    def __init__(self, camera: PinholeCamera, depth_std: float = 0.0, p_miss: float = 0.0,
                 rng: np.random.Generator | None = None, p_spurious: float = 0.0):
        self.cam = camera
        self.depth_std, self.p_miss, self.p_spurious = depth_std, p_miss, p_spurious
        self.rng = rng or np.random.default_rng(0)
        self._rng_lock = threading.Lock()     # called from the box port's thread
        self._edges = np.linspace(0.0, DEPTH_MAX_MM, N_BINS + 1)

    def z_depth(self, box: Box, depth: np.ndarray) -> float | None:
        """The box's z-depth [m] from the depth image (steps 1-3 without noise), None if too few pixels."""
        h, w = depth.shape
        hw, hh = 0.5 * PAD * box.w, 0.5 * PAD * box.h
        u0, u1 = max(0, int(math.floor(box.cx - hw))), min(w, int(math.ceil(box.cx + hw)))
        v0, v1 = max(0, int(math.floor(box.cy - hh))), min(h, int(math.ceil(box.cy + hh)))
        if u1 <= u0 or v1 <= v0:
            return None
        px = depth[v0:v1, u0:u1].ravel()
        px = px[px > 0].astype(float)
        if px.size < MIN_PIXELS:
            return None
        counts, _ = np.histogram(px, bins=self._edges)
        counts[0] = 0
        k = int(np.argmax(counts))
        if counts[k] < MIN_PIXELS:
            return None
        lo, hi = self._edges[k], self._edges[k + 1]
        in_bin = px[(px >= lo) & ((px < hi) if k < N_BINS - 1 else (px <= hi))]
        return float(np.median(in_bin)) / 1000.0

    def position(self, box: Box, depth: np.ndarray) -> tuple[float, float] | None:
        """P_obj = (x, y) in the robot frame for one valid box, with the scenario's noise; None = no return."""
        z = self.z_depth(box, depth)
        if z is None:
            return None
        with self._rng_lock:
            if self.p_miss > 0 and self.rng.random() < self.p_miss:
                return None
            if self.p_spurious > 0 and self.rng.random() < self.p_spurious:
                z = float(self.rng.uniform(*SPURIOUS_RANGE))
            if self.depth_std > 0:
                z *= 1.0 + self.depth_std * float(self.rng.standard_normal())
        if z <= 0:
            return None
        psi = float(self.cam.bearing(box.cx))
        d = z / math.cos(psi)
        x, y = d * math.cos(psi), d * math.sin(psi)
        if x == 0.0 and y == 0.0:      # cannot happen for z > 0; (0, 0) would read as an empty slot
            return None
        return x, y

    def update(self, boxes: list[Box | None], depth: np.ndarray) -> list[tuple[float, float] | None]:
        """Five slots in, five slots out: slot i answers box i (None = empty / no return)."""
        return [None if b is None else self.position(b, depth) for b in boxes]
