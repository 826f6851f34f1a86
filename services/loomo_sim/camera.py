"""The simulated Loomo's RealSense: a pinhole colour camera plus a co-registered depth image.

Intrinsics are the Loomo colour camera's (original-system.md §e.8: fx 359.5382, fy 358.7130, cx 327.4261,
cy 251.9224 at 640x480) divided by IMG_DOWNSCALE.  The camera sits at the robot origin, 0.80 m above the floor,
pitch 0, looking along the body +x axis; so image column u <-> bearing psi = -atan((u - cx) / fx) (positive to
the left) and the horizon is the row v = cy.

Simplification (documented in the depth lookup too): the real Loomo's depth camera is a separate 320x240 sensor
mapped onto the colour image through a pitch-dependent homography; here the depth image has the colour image's
size and intrinsics (perfectly co-registered), so a box found in the colour image indexes the depth image
directly.  Depth is the z-depth along the optical axis in mm (uint16); 0 = no return (beyond DEPTH_MAX_MM or sky).

Scene: grey floor below the horizon, a light background above, then every object and person drawn as a
vertical billboard facing the camera through its centre, far to near (painter's algorithm; the depth image is
overwritten in the same order, so nearer things hide farther ones in both images).  Colours are flat and drawn
without anti-aliasing, so every pixel of a marker's yellow is exactly MARKER_YELLOW_BGR.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import cv2
import numpy as np

from common.loomo.frames import image_size

# ---- Loomo colour intrinsics at 640x480 (§e.8) -------------------------------------------------------------
LOOMO_FX, LOOMO_FY, LOOMO_CX, LOOMO_CY = 359.5382, 358.7130, 327.4261, 251.9224
CAMERA_HEIGHT = 0.80        # [m] above the floor
DEPTH_MAX_MM = 6000         # beyond this the depth camera gives no return (0)

# ---- colours (BGR) -----------------------------------------------------------------------------------------
# The "minion" marker.  MARKER_YELLOW_BGR in HSV (OpenCV scale H 0..179, S, V 0..255) is (25, 255, 255);
# MARKER_YELLOW_HSV_LO/HI is the range a detector should threshold (nothing else in the scene falls in it).
MARKER_YELLOW_BGR = (0, 210, 255)
MARKER_GOGGLE_BGR = (40, 40, 40)
MARKER_OVERALLS_BGR = (160, 80, 20)
MARKER_YELLOW_HSV_LO = (20, 150, 150)
MARKER_YELLOW_HSV_HI = (30, 255, 255)
MARKER_GOGGLE_CENTRE = 0.78     # fraction of the marker height
MARKER_GOGGLE_HEIGHT = 0.12
MARKER_OVERALLS_TOP = 0.25

FLOOR_BGR = (118, 118, 118)
BACKGROUND_BGR = (222, 222, 214)
PERSON_SKIN_BGR = (150, 180, 228)
PERSON_HAIR_BGR = (30, 35, 45)
PERSON_SHIRT_BGR = (45, 45, 190)      # red: far from the marker's yellow hue
PERSON_TROUSERS_BGR = (50, 55, 65)    # dark, low saturation: outside both marker yellow and overalls blue
PERSON_SHOES_BGR = (25, 25, 25)

__all__ = [
    "LOOMO_FX", "LOOMO_FY", "LOOMO_CX", "LOOMO_CY", "CAMERA_HEIGHT", "DEPTH_MAX_MM",
    "MARKER_YELLOW_BGR", "MARKER_GOGGLE_BGR", "MARKER_OVERALLS_BGR", "MARKER_YELLOW_HSV_LO", "MARKER_YELLOW_HSV_HI",
    "PERSON_SKIN_BGR", "PERSON_SHIRT_BGR", "PERSON_TROUSERS_BGR", "PinholeCamera", "SceneRenderer", "RenderBody",
    "BodyLabel", "LABEL_OF_KIND",
]

_SHIFT = 4                  # sub-pixel precision for OpenCV polygon filling
_SCALE = float(1 << _SHIFT)


@dataclass(frozen=True)
class PinholeCamera:
    width: int
    height: int
    fx: float
    fy: float
    cx: float
    cy: float
    mount_height: float = CAMERA_HEIGHT

    @classmethod
    def loomo(cls, image_downscale: int) -> "PinholeCamera":
        ds = float(image_downscale)
        w, h = image_size(image_downscale)
        return cls(w, h, LOOMO_FX / ds, LOOMO_FY / ds,
                   LOOMO_CX / ds, LOOMO_CY / ds)

    def project(self, x, y, z):
        """Body-frame point(s) (x fwd, y left, z up from the floor) -> pixel (u, v)."""
        x = np.asarray(x, dtype=float)
        return self.cx - self.fx * np.asarray(y) / x, self.cy - self.fy * (np.asarray(z) - self.mount_height) / x

    def bearing(self, u):
        """Bearing psi [rad] of image column u, positive to the left (x forward, y left)."""
        return -np.arctan((np.asarray(u, dtype=float) - self.cx) / self.fx)


@dataclass(frozen=True)
class RenderBody:
    """Something to draw, in the robot body frame: a marker ('object') or a person."""
    kind: str                 # "object" | "person"
    x: float                  # centre [m], body frame
    y: float
    radius: float
    height: float
    phase: float = 0.0        # person gait phase [rad]


LABEL_OF_KIND = {"object": "marker", "person": "person", "distractor": "distractor"}


@dataclass(frozen=True)
class BodyLabel:
    """Exact label of one rendered body, from the drawn mask (SceneRenderer.render(..., labels=True)).

    Boxes are inclusive pixel indices (x0, y0, x1, y1) = (first column, first row, last column, last row), in the
    coordinates of PinholeCamera.project (pixel centres on integers): width = x1 - x0 + 1, centre
    ((x0 + x1) / 2, (y0 + y1) / 2)."""
    index: int                          # position of the body in the list given to render()
    label: str                          # "marker" | "person" | "distractor"
    box: tuple[int, int, int, int]      # the body's VISIBLE pixels (after occlusion by nearer bodies, clipped)
    full_box: tuple[int, int, int, int]  # its whole silhouette, unoccluded and unclipped (may leave the image)
    pixels: int                         # number of visible pixels
    visible_fraction: float             # pixels / pixels of the whole silhouette (occlusion and clipping)
    occluded_fraction: float            # share of its in-image pixels hidden by nearer bodies
    cut: bool                           # the silhouette crosses the image border
    range: float                        # [m] camera to the body's centre axis (horizontal)
    bearing: float                      # [rad] of the centre axis, positive to the left
    body: "RenderBody"                  # what was drawn

    def as_dict(self) -> dict:
        b = self.body
        return {"index": self.index, "label": self.label, "box": list(self.box), "full_box": list(self.full_box),
                "pixels": self.pixels, "visible_fraction": round(self.visible_fraction, 5),
                "occluded_fraction": round(self.occluded_fraction, 5), "cut": self.cut,
                "range": round(self.range, 5), "bearing": round(self.bearing, 6),
                "x": b.x, "y": b.y, "radius": b.radius, "height": b.height}


def _silhouette(parts) -> tuple[tuple[int, int, int, int], int]:
    """(box, pixel count) of the union of drawn parts on an unbounded image (same rasterisation as drawing:
    the parts are shifted by whole pixels onto a canvas around them)."""
    lo = np.full(2, np.iinfo(np.int64).max)
    hi = np.full(2, np.iinfo(np.int64).min)
    for kind, geom, _ in parts:
        if kind == "poly":
            g = geom.reshape(-1, 2)
            lo, hi = np.minimum(lo, g.min(axis=0)), np.maximum(hi, g.max(axis=0))
        else:
            (cu, cv), r = geom
            lo = np.minimum(lo, [cu - r, cv - r])
            hi = np.maximum(hi, [cu + r, cv + r])
    o = (lo >> _SHIFT) - 2                       # canvas origin [px]
    size = (hi >> _SHIFT) - o + 3
    canvas = np.zeros((int(size[1]), int(size[0])), np.uint8)
    off = (o << _SHIFT).astype(np.int64)
    for kind, geom, _ in parts:
        if kind == "poly":
            cv2.fillConvexPoly(canvas, (geom.reshape(-1, 2) - off).astype(np.int32), 255, cv2.LINE_8, _SHIFT)
        else:
            (cu, cv), r = geom
            cv2.circle(canvas, (int(cu - off[0]), int(cv - off[1])), r, 255, -1, cv2.LINE_8, _SHIFT)
    rows = np.flatnonzero(canvas.any(axis=1))
    cols = np.flatnonzero(canvas.any(axis=0))
    if rows.size == 0:
        return (0, 0, -1, -1), 0
    box = (int(o[0] + cols[0]), int(o[1] + rows[0]), int(o[0] + cols[-1]), int(o[1] + rows[-1]))
    return box, int(np.count_nonzero(canvas))


class SceneRenderer:
    """Renders (BGR image, depth mm) from the robot's pose.  Static background and floor depth are
    precomputed; a frame costs one copy plus a few fillConvexPoly calls per body."""

    NEAR = 0.12               # [m] bodies closer than this to the camera plane are not drawn

    def __init__(self, camera: PinholeCamera):
        self.cam = camera
        h, w = camera.height, camera.width
        rows = np.arange(h, dtype=float)
        below = rows > camera.cy + 1e-6
        with np.errstate(divide="ignore"):
            z_floor = np.where(below, camera.fy * camera.mount_height / np.maximum(rows - camera.cy, 1e-9), np.inf)
        z_mm = np.where(z_floor * 1000.0 <= DEPTH_MAX_MM, np.round(z_floor * 1000.0), 0)
        self._depth_bg = np.repeat(z_mm.astype(np.uint16)[:, None], w, axis=1)
        img = np.empty((h, w, 3), np.uint8)
        img[:] = BACKGROUND_BGR
        # the floor darkens slightly towards the horizon, like a lit floor seen at grazing angles
        shade = np.clip(np.where(below, 1.0 - 0.25 * np.exp(-(rows - camera.cy) / (0.1 * h)), 1.0), 0.7, 1.0)
        for c in range(3):
            img[below, :, c] = np.round(FLOOR_BGR[c] * shade[below])[:, None]
        self._image_bg = img
        self._mask = np.zeros((h, w), np.uint8)
        self._cols = np.arange(w, dtype=float)

    # -- public -----------------------------------------------------------------------------------------------
    def render(self, bodies: list[RenderBody], labels: bool = False):
        """(BGR image, depth mm); with labels=True (BGR image, depth mm, [BodyLabel]) — one label per body with
        at least one visible pixel, in the order of `bodies` (BodyLabel.index is the position in `bodies`)."""
        image = self._image_bg.copy()
        depth = self._depth_bg.copy()
        ids = np.zeros(depth.shape, np.int16) if labels else None
        drawn = []
        order = sorted(range(len(bodies)), key=lambda i: -(bodies[i].x ** 2 + bodies[i].y ** 2))
        for i in order:
            d = self._draw(image, depth, bodies[i], ids, i + 1)
            if d is not None:
                drawn.append((i, d))
        if not labels:
            return image, depth
        return image, depth, self._labels(bodies, drawn, ids)

    # -- internals --------------------------------------------------------------------------------------------
    def _labels(self, bodies, drawn, ids) -> list["BodyLabel"]:
        out = []
        for i, (roi, parts, in_image) in sorted(drawn):
            u0, v0, u1, v1 = roi
            vis = ids[v0:v1, u0:u1] == i + 1
            n = int(np.count_nonzero(vis))
            if n == 0:
                continue
            rows = np.flatnonzero(vis.any(axis=1))
            cols = np.flatnonzero(vis.any(axis=0))
            full_box, full_n = _silhouette(parts)
            b = bodies[i]
            cam = self.cam
            cut = full_box[0] < 0 or full_box[1] < 0 or full_box[2] >= cam.width or full_box[3] >= cam.height
            # clipped and unclipped rasterisation may differ by a pixel or two along an edge
            full_n = in_image if not cut else max(full_n, in_image)
            out.append(BodyLabel(
                index=i, label=LABEL_OF_KIND.get(b.kind, b.kind),
                box=(u0 + int(cols[0]), v0 + int(rows[0]), u0 + int(cols[-1]), v0 + int(rows[-1])),
                full_box=full_box, pixels=n,
                visible_fraction=n / max(full_n, 1),
                occluded_fraction=1.0 - n / max(in_image, 1),
                cut=cut,
                range=math.hypot(b.x, b.y), bearing=math.atan2(b.y, b.x), body=b))
        return out

    def _draw(self, image: np.ndarray, depth: np.ndarray, b: RenderBody, ids: np.ndarray | None = None,
              body_id: int = 0):
        """Draw one body (image, depth and, if given, its id into `ids`); returns (roi, parts, in-image pixels)
        or None when nothing of it is drawn."""
        rho = math.hypot(b.x, b.y)
        if rho < 1e-6:
            return None
        dx, dy = b.x / rho, b.y / rho                 # viewing ray; the billboard is perpendicular to it
        px, py = -dy, dx                              # billboard lateral axis (to the left)
        half = b.radius if b.kind == "object" else max(b.radius, 0.3 * b.height)
        if min(b.x + half * px, b.x - half * px) < self.NEAR:
            return None
        cam = self.cam

        def to_px(s, z):
            """Billboard coords (lateral s [m], height z [m]) -> fixed-point pixel polygon."""
            s = np.asarray(s, dtype=float)
            u, v = cam.project(b.x + s * px, b.y + s * py, np.asarray(z, dtype=float))
            return np.round(np.stack([u, v], axis=-1) * _SCALE).astype(np.int32)

        parts = self._parts_object(b, to_px) if b.kind == "object" else self._parts_person(b, to_px)
        mask = self._mask
        mask[:] = 0
        all_pts = []
        for kind, geom, colour in parts:
            if kind == "poly":
                cv2.fillConvexPoly(image, geom, colour, cv2.LINE_8, _SHIFT)
                cv2.fillConvexPoly(mask, geom, 255, cv2.LINE_8, _SHIFT)
                all_pts.append(geom)
            else:
                (cu, cv), r = geom
                cv2.circle(image, (cu, cv), r, colour, -1, cv2.LINE_8, _SHIFT)
                cv2.circle(mask, (cu, cv), r, 255, -1, cv2.LINE_8, _SHIFT)
                all_pts.append(np.array([[cu - r, cv - r], [cu + r, cv + r]], np.int32))
        pts = np.concatenate(all_pts) / _SCALE
        u0 = max(0, int(math.floor(pts[:, 0].min())) - 1)
        u1 = min(cam.width, int(math.ceil(pts[:, 0].max())) + 2)
        v0 = max(0, int(math.floor(pts[:, 1].min())) - 1)
        v1 = min(cam.height, int(math.ceil(pts[:, 1].max())) + 2)
        if u1 <= u0 or v1 <= v0:
            return None
        # z-depth of the billboard plane n.p = rho (n = viewing ray) along each column's ray (1, -(u-cx)/fx)
        denom = dx - dy * (self._cols[u0:u1] - cam.cx) / cam.fx
        z_mm = np.where(denom > 1e-6, 1000.0 * rho / np.maximum(denom, 1e-6), np.inf)
        z_mm = np.where(z_mm <= DEPTH_MAX_MM, np.round(z_mm), 0).astype(np.uint16)
        m = mask[v0:v1, u0:u1] > 0
        droi = depth[v0:v1, u0:u1]
        droi[m] = np.broadcast_to(z_mm[None, :], m.shape)[m]
        if ids is not None:
            ids[v0:v1, u0:u1][m] = body_id
        n_in = int(np.count_nonzero(m))
        if n_in == 0:
            return None
        return (u0, v0, u1, v1), parts, n_in

    @staticmethod
    def _parts_object(b: RenderBody, to_px):
        """Minion marker: yellow body, dark goggle band at 78 % of the height (12 % tall), blue overalls on the
        lowest 25 %."""
        r, h = b.radius, b.height
        s = [-r, r, r, -r]

        def rect(z0, z1):
            return to_px(s, [z0, z0, z1, z1])
        g0 = (MARKER_GOGGLE_CENTRE - 0.5 * MARKER_GOGGLE_HEIGHT) * h
        g1 = (MARKER_GOGGLE_CENTRE + 0.5 * MARKER_GOGGLE_HEIGHT) * h
        return [("poly", rect(0.0, h), MARKER_YELLOW_BGR),
                ("poly", rect(0.0, MARKER_OVERALLS_TOP * h), MARKER_OVERALLS_BGR),
                ("poly", rect(g0, g1), MARKER_GOGGLE_BGR)]

    @staticmethod
    def _parts_person(b: RenderBody, to_px):
        """A human figure with adult proportions (head ~1/8 of the height, legs ~1/2), legs and arms swinging
        with the gait phase."""
        H = b.height
        swing = 0.12 * math.sin(b.phase)          # leg swing angle [rad] (small: the figure faces the camera)

        def limb(s0, z0, length, width, angle):
            """A quad from the joint (s0, z0) hanging down, rotated by `angle` (positive swings to +s)."""
            ex, ez = math.sin(angle) * length, -math.cos(angle) * length
            nx, nz = math.cos(angle) * 0.5 * width, math.sin(angle) * 0.5 * width
            s = [s0 - nx, s0 + nx, s0 + nx + ex, s0 - nx + ex]
            z = [z0 - nz, z0 + nz, z0 + nz + ez, z0 - nz + ez]
            return to_px(s, z), (s0 + ex, z0 + ez)

        def circle(s, z, r):
            c = to_px([s, s + r], [z, z])
            return (int(c[0, 0]), int(c[0, 1])), max(1, int(abs(c[1, 0] - c[0, 0])))

        hip_z, shoulder_z = 0.52 * H, 0.81 * H
        parts = []
        # far arm and leg first (they pass behind the torso)
        arm_len, arm_w = 0.35 * H, 0.055 * H
        leg_len, leg_w = hip_z, 0.085 * H
        for sgn in (1.0, -1.0):
            leg, foot = limb(sgn * 0.05 * H, hip_z, leg_len, leg_w, sgn * (swing + 0.05))
            parts.append(("poly", leg, PERSON_TROUSERS_BGR))
            shoe = to_px([foot[0] - 0.05 * H, foot[0] + 0.06 * H, foot[0] + 0.06 * H, foot[0] - 0.05 * H],
                         [max(foot[1], 0.0), max(foot[1], 0.0), max(foot[1], 0.0) + 0.035 * H,
                          max(foot[1], 0.0) + 0.035 * H])
            parts.append(("poly", shoe, PERSON_SHOES_BGR))
        torso = to_px([-0.095 * H, 0.095 * H, 0.115 * H, -0.115 * H], [hip_z, hip_z, shoulder_z, shoulder_z])
        parts.append(("poly", torso, PERSON_SHIRT_BGR))
        for sgn in (1.0, -1.0):
            arm, hand = limb(sgn * 0.13 * H, shoulder_z - 0.02 * H, arm_len, arm_w, -sgn * 0.8 * swing + sgn * 0.06)
            parts.append(("poly", arm, PERSON_SHIRT_BGR))
            parts.append(("circle", circle(hand[0], hand[1], 0.035 * H), PERSON_SKIN_BGR))
        neck = to_px([-0.03 * H, 0.03 * H, 0.03 * H, -0.03 * H], [shoulder_z - 0.01 * H, shoulder_z - 0.01 * H,
                                                                   0.87 * H, 0.87 * H])
        parts.append(("poly", neck, PERSON_SKIN_BGR))
        parts.append(("circle", circle(0.0, 0.935 * H, 0.066 * H), PERSON_HAIR_BGR))
        parts.append(("circle", circle(0.0, 0.925 * H, 0.062 * H), PERSON_SKIN_BGR))
        return parts
