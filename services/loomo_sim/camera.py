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

Labels: render(bodies, labels=True) also returns a BodyLabel per visible body, read from the drawn masks (an id
buffer painted in the same order), so boxes, occlusion and image-border cuts are exact.

Appearance (off by default; SceneRenderer(camera, Appearance.random(seed))): procedural floor textures in world
coordinates, a round room's wall textured by azimuth, contact shadows, side light on the bodies, gain / gamma /
colour cast / gradient / vignette, motion blur from (v, w), sensor noise (seeded per frame) and optional JPEG.
Bodies may carry a BodyStyle (colours, distractor shapes "box" | "cylinder" | "ball").  The appearance changes the
colour image only: depth and labels are the same with or without it.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, replace

import cv2
import numpy as np

from common.loomo.frames import LOOMO_CX, LOOMO_CY, LOOMO_FX, LOOMO_FY, image_size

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
    "BodyLabel", "BodyStyle", "LABEL_OF_KIND", "Appearance", "FLOOR_KINDS", "WALL_KINDS",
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
    style: "BodyStyle | None" = None   # colours / shape; None = the default look (exact colours above)


BGR = tuple[int, int, int]


@dataclass(frozen=True)
class BodyStyle:
    """How one body looks (None fields: the default colour of its part).

    object ("minion" marker): colour = body yellow, colour2 = overalls, colour3 = goggles.
    distractor (not a marker): shape "box" | "cylinder" | "ball"; colour = body, colour2 = an optional band
        around it (centred at band_at x height, band_height x height tall).
    person: colour = shirt, colour2 = trousers, colour3 = skin, colour4 = hair, colour5 = shoes.
    light: side light across the body (-1..1, positive: brighter on its left in the image); round: darkening
    towards its edges (0..1, rounded bodies).  Both only change the image, never the depth or the mask."""
    shape: str = ""
    colour: BGR | None = None
    colour2: BGR | None = None
    colour3: BGR | None = None
    colour4: BGR | None = None
    colour5: BGR | None = None
    band_at: float = 0.5
    band_height: float = 0.12
    light: float = 0.0
    round: float = 0.0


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


def _c(style: "BodyStyle | None", name: str, default: BGR) -> BGR:
    v = None if style is None else getattr(style, name)
    return default if v is None else tuple(int(c) for c in v)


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


# ---- appearance randomisation ------------------------------------------------------------------------------
FLOOR_KINDS = ("plain", "tiles", "checker", "planks", "noise", "gradient")
WALL_KINDS = ("plain", "stripes", "panels", "noise", "gradient")


@dataclass(frozen=True)
class Appearance:
    """A randomised look of the scene (all procedural).  `SceneRenderer(camera, appearance)` draws with it;
    None (the default everywhere) is the original flat look, pixel for pixel.  `Appearance.random(seed)` draws
    one; every field is concrete, so an Appearance is a full description of the look (and seeds the per-frame
    sensor noise: frame k of a renderer uses default_rng([seed, k]))."""
    seed: int = 0
    # floor, in world coordinates (it moves under a moving robot): kind, two colours, pattern size [m]
    floor: str = "plain"
    floor_bgr: BGR = FLOOR_BGR
    floor_bgr2: BGR = (100, 100, 100)
    floor_scale: float = 0.5
    floor_grain: float = 0.0           # fine noise on the floor (0..1)
    # wall: a round room of radius wall_distance [m] around the camera; texture by azimuth (turns with the robot)
    wall: str = "plain"
    wall_bgr: BGR = BACKGROUND_BGR
    wall_bgr2: BGR = (200, 200, 200)
    wall_scale: float = 0.4            # pattern period [rad of azimuth]
    wall_distance: float = 1e9         # [m]; the wall's foot hides the floor beyond it
    skirting_bgr: BGR = (90, 90, 90)
    # lighting and exposure
    gain: float = 1.0                  # exposure (multiplies the linear image)
    gamma: float = 1.0                 # output = 255 (x / 255) ** (1 / gamma)
    cast: tuple[float, float, float] = (1.0, 1.0, 1.0)   # per-channel gain (B, G, R): white balance / colour cast
    light_dir: float = 0.0             # side light on the bodies (-1..1)
    light_gradient: float = 0.0        # brightness gradient across the image (-0.5..0.5), left to right
    vignette: float = 0.0              # darkening of the corners (0..0.6)
    shadow: float = 0.0                # contact shadow under each body (darkening 0..0.7)
    shadow_softness: float = 0.5       # 0..1
    # sensor
    noise_std: float = 0.0             # additive Gaussian noise [DN of 255]
    shot_noise: float = 0.0            # signal-dependent noise: std = shot_noise * sqrt(DN)
    exposure: float = 0.0              # exposure time [s] for motion blur from (v, w)
    jpeg_quality: int = 0              # 0: none, else a real JPEG encode/decode at that quality (blockiness)

    @classmethod
    def random(cls, seed: int, strength: float = 1.0) -> "Appearance":
        """A look drawn from the default ranges; strength 0..1 scales lighting, noise and blur (0: textures
        only, clean sensor)."""
        rng = np.random.default_rng([int(seed), 0xA77])
        k = float(strength)

        def colour(lo=30, hi=230, grey=0.4):
            if rng.random() < grey:
                g = rng.uniform(lo, hi)
                return tuple(int(np.clip(g + rng.normal(0, 8), 0, 255)) for _ in range(3))
            return tuple(int(c) for c in rng.uniform(lo, hi, 3))

        def vary(c, amount):
            return tuple(int(np.clip(x * rng.uniform(1 - amount, 1 + amount) + rng.normal(0, 6), 0, 255)) for x in c)

        floor_bgr = colour(40, 200)
        wall_bgr = colour(90, 250, grey=0.5)
        return cls(
            seed=int(seed),
            floor=str(rng.choice(FLOOR_KINDS)), floor_bgr=floor_bgr, floor_bgr2=vary(floor_bgr, 0.35),
            floor_scale=float(rng.uniform(0.15, 1.2)), floor_grain=float(rng.uniform(0, 0.6)),
            wall=str(rng.choice(WALL_KINDS)), wall_bgr=wall_bgr, wall_bgr2=vary(wall_bgr, 0.3),
            wall_scale=float(rng.uniform(0.05, 0.8)),
            wall_distance=float(rng.choice([1e9, rng.uniform(5.0, 12.0)])),
            skirting_bgr=colour(20, 200),
            gain=float(np.exp(rng.normal(0, 0.3 * k))), gamma=float(np.exp(rng.normal(0, 0.2 * k))),
            cast=tuple(float(np.exp(rng.normal(0, 0.1 * k))) for _ in range(3)),
            light_dir=float(rng.uniform(-1, 1) * k), light_gradient=float(rng.uniform(-0.3, 0.3) * k),
            vignette=float(rng.uniform(0, 0.5) * k),
            shadow=float(rng.uniform(0.1, 0.6) * k), shadow_softness=float(rng.uniform(0.2, 1.0)),
            noise_std=float(rng.uniform(0, 8) * k), shot_noise=float(rng.uniform(0, 0.6) * k),
            exposure=float(rng.uniform(0, 0.04) * k),
            jpeg_quality=int(rng.choice([0, 0, int(rng.uniform(30, 90))])) if k > 0 else 0)


def _value_noise(rng: np.random.Generator, n: int = 64) -> np.ndarray:
    """A smooth periodic noise tile (n x n, values 0..1): random grid, bicubic upsampling of a 1/4 grid."""
    g = rng.random((n // 4, n // 4)).astype(np.float32)
    g = np.tile(g, (3, 3))
    up = cv2.resize(g, (3 * n, 3 * n), interpolation=cv2.INTER_CUBIC)[n:2 * n, n:2 * n]
    return np.clip(up, 0.0, 1.0)


def _sample_tile(tile: np.ndarray, a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Bilinear lookup of a periodic tile at continuous coordinates (a = row, b = column, in tile cells)."""
    n0, n1 = tile.shape
    ma = np.mod(a, n0).astype(np.float32)
    mb = np.mod(b, n1).astype(np.float32)
    return cv2.remap(tile, mb, ma, cv2.INTER_LINEAR, borderMode=cv2.BORDER_WRAP)


class _AppearanceLayer:
    """The per-appearance part of a renderer: floor geometry and texture, wall texture, illumination, sensor."""

    def __init__(self, cam: PinholeCamera, ap: Appearance):
        self.cam, self.ap = cam, ap
        h, w = cam.height, cam.width
        rng = np.random.default_rng([ap.seed, 0x7E7])
        rows = np.arange(h, dtype=np.float64)
        cols = np.arange(w, dtype=np.float64)
        below = rows > cam.cy + 1e-6
        X = np.where(below, cam.fy * cam.mount_height / np.maximum(rows - cam.cy, 1e-9), np.inf)
        self.floor_rows = np.flatnonzero(below & (X <= ap.wall_distance))
        self.wall_rows_below = np.flatnonzero(below & (X > ap.wall_distance))
        Xf = X[self.floor_rows][:, None]
        self.X = np.broadcast_to(Xf, (self.floor_rows.size, w)).astype(np.float64)
        self.Y = -(cols[None, :] - cam.cx) * Xf / cam.fx
        self.noise_tile = _value_noise(rng)
        self.grain_tile = _value_noise(rng)
        self.tile_tint = rng.uniform(-1, 1, 64).astype(np.float32)
        # the floor darkens slightly towards the horizon, as in the default look
        self.floor_shade = np.clip(1.0 - 0.25 * np.exp(-(self.floor_rows - cam.cy) / (0.1 * h)), 0.7, 1.0)
        self.wall_tile = _value_noise(rng)
        self.rail_row = rng.uniform(0.2, 0.45) * h
        self.skirting = None
        if ap.wall_distance < 1e8:
            v_foot = cam.cy + cam.fy * cam.mount_height / ap.wall_distance
            self.skirting = (rows >= v_foot - max(1.0, cam.fy * 0.08 / ap.wall_distance)) & (rows <= v_foot + 0.5)
        self.bearings = cam.bearing(cols)
        # illumination: gain x cast x gradient x vignette (linear image)
        uu = (cols - 0.5 * w) / (0.5 * w)
        vv = (rows - 0.5 * h) / (0.5 * h)
        illum = (1.0 + ap.light_gradient * uu[None, :]) * (1.0 - ap.vignette * 0.5 * (uu[None, :] ** 2
                                                                                        + vv[:, None] ** 2))
        cast = np.asarray(ap.cast, np.float32)
        self.illum = (ap.gain * illum[:, :, None] * cast[None, None, :]).astype(np.float32)
        inv = 1.0 / max(ap.gamma, 1e-3)
        self.gamma_lut = np.clip(255.0 * (np.arange(256) / 255.0) ** inv + 0.5, 0, 255).astype(np.uint8)
        self._cache_pose = None
        self._cache_bg = None

    def wall(self, az: np.ndarray) -> np.ndarray:
        """Wall texture seen along azimuths az (one per image column): float32 BGR, image rows x columns."""
        ap, cam = self.ap, self.cam
        h, n = cam.height, az.size
        c1, c2 = np.asarray(ap.wall_bgr, np.float32), np.asarray(ap.wall_bgr2, np.float32)
        rows = np.arange(h, dtype=np.float32)
        period = max(ap.wall_scale, 0.02)
        reps = max(1, int(round(2 * math.pi / period)))       # a whole number of periods around the room
        if ap.wall == "stripes":
            t = np.broadcast_to((np.sin(az * reps) > 0).astype(np.float32)[None, :], (h, n))
        elif ap.wall == "panels":
            ph = (az * reps / (2 * math.pi)) % 1.0
            t = ((ph < 0.06) | (ph > 0.94)).astype(np.float32)[None, :]
            t = np.maximum(t, (np.abs(rows - self.rail_row) < 1.5).astype(np.float32)[:, None])
        elif ap.wall == "noise":
            a = np.broadcast_to(rows[:, None] / (0.15 * h) * 4, (h, n))
            b = np.broadcast_to((az * (reps / (2 * math.pi)) * 16)[None, :], (h, n))
            t = _sample_tile(self.wall_tile, a, b)
        elif ap.wall == "gradient":
            t = np.broadcast_to((rows / h)[:, None], (h, n))
        else:
            t = np.zeros((h, n), np.float32)
        t = t[:, :, None]
        pano = c1 * (1 - t) + c2 * t
        if self.skirting is not None:                         # the wall's foot where the floor ends
            pano[self.skirting] = np.asarray(ap.skirting_bgr, np.float32)
        return pano.astype(np.float32, copy=False)

    def floor(self, pose) -> np.ndarray:
        ap = self.ap
        x0, y0, th = pose
        c, s = math.cos(th), math.sin(th)
        wx = x0 + c * self.X - s * self.Y
        wy = y0 + s * self.X + c * self.Y
        sc = max(ap.floor_scale, 0.02)
        a, b = wx / sc, wy / sc
        kind = ap.floor
        if kind == "tiles":
            fa, fb = a - np.floor(a), b - np.floor(b)
            grout = (fa < 0.04) | (fb < 0.04)
            idx = (np.floor(a).astype(np.int64) * 31 + np.floor(b).astype(np.int64) * 17) % 64
            t = 0.25 * (self.tile_tint[idx] + 1.0) * 0.5
            t = np.where(grout, 1.0, t).astype(np.float32)
        elif kind == "checker":
            t = ((np.floor(a) + np.floor(b)) % 2).astype(np.float32)
        elif kind == "planks":
            row = np.floor(b * 3.0)
            idx = (row.astype(np.int64) * 13 + np.floor(a + 0.37 * row).astype(np.int64) * 7) % 64
            t = 0.5 * (self.tile_tint[idx] + 1.0)
            t = np.where((b * 3.0 - row) < 0.05, 1.0, 0.6 * t).astype(np.float32)
        elif kind == "noise":
            t = _sample_tile(self.noise_tile, a * 4.0, b * 4.0)
        elif kind == "gradient":
            t = np.clip(self.X / 8.0, 0.0, 1.0).astype(np.float32)
        else:
            t = np.zeros(self.X.shape, np.float32)
        # far away a texture is finer than a pixel: fade it to its mean there (no moire)
        fade = np.clip(2.5 * sc / np.maximum(self.X, 1e-3) * (self.cam.fx / 180.0), 0.0, 1.0).astype(np.float32)
        t = 0.5 + (t - 0.5) * fade if kind in ("checker", "tiles", "planks") else t * np.where(
            kind == "gradient", 1.0, fade)
        c1, c2 = np.asarray(ap.floor_bgr, np.float32), np.asarray(ap.floor_bgr2, np.float32)
        img = c1 * (1 - t[:, :, None]) + c2 * t[:, :, None]
        if ap.floor_grain > 0:
            g = _sample_tile(self.grain_tile, wx / 0.02, wy / 0.02) - 0.5
            img *= (1.0 + ap.floor_grain * 0.4 * g * fade)[:, :, None]
        return img * self.floor_shade[:, None, None].astype(np.float32)

    def background(self, pose) -> np.ndarray:
        """uint8 BGR background (wall + floor) for the camera at world pose (x, y, theta)."""
        pose = tuple(float(p) for p in pose)
        if self._cache_pose == pose:
            return self._cache_bg
        cam = self.cam
        img = self.wall((pose[2] + self.bearings) % (2 * math.pi))
        img[self.floor_rows] = self.floor(pose)
        out = np.clip(img + 0.5, 0, 255).astype(np.uint8)
        assert out.shape == (cam.height, cam.width, 3)
        self._cache_pose, self._cache_bg = pose, out
        return out

    def shadows(self, image: np.ndarray, bodies) -> None:
        """Darken the floor under each body (a soft contact shadow), in place."""
        ap, cam = self.ap, self.cam
        if ap.shadow <= 0:
            return
        smap = np.zeros((cam.height, cam.width), np.float32)
        any_ = False
        for b in bodies:
            if b.x < SceneRenderer.NEAR + 0.2:
                continue
            r = b.radius * (1.0 if b.kind != "person" else 0.9)
            (uc, vc), = np.stack(cam.project([b.x], [b.y], [0.0]), axis=-1)
            _, vf = cam.project([b.x - r], [b.y], [0.0])
            _, vb = cam.project([b.x + r], [b.y], [0.0])
            ax = max(1, int(round(1.3 * cam.fx * r / b.x)))
            ay = max(1, int(round(0.7 * abs(vf[0] - vb[0]))))
            if uc + ax < 0 or uc - ax >= cam.width or vc - ay >= cam.height:
                continue
            cv2.ellipse(smap, (int(round(uc)), int(round(vc))), (ax, ay), 0, 0, 360, 1.0, -1)
            any_ = True
        if not any_:
            return
        sigma = 0.5 + 4.0 * ap.shadow_softness
        smap = cv2.GaussianBlur(smap, (0, 0), sigma)
        f = (1.0 - ap.shadow * np.clip(smap, 0, 1))[:, :, None]
        np.multiply(image, f, out=image, casting="unsafe")

    def post(self, image: np.ndarray, motion, frame: int) -> np.ndarray:
        """Lighting, motion blur, sensor noise, gamma, JPEG: the camera's processing of the drawn scene."""
        ap, cam = self.ap, self.cam
        img = image.astype(np.float32) * self.illum
        v, w = motion
        if ap.exposure > 0 and (abs(w) > 1e-6 or abs(v) > 1e-6):
            lx = abs(w) * ap.exposure * cam.fx                  # turning: horizontal smear [px]
            ly = abs(v) * ap.exposure * cam.fy * 0.15           # driving: a little vertical / radial smear
            img = _motion_blur(img, lx, ly)
        rng = np.random.default_rng([ap.seed, 0x5E5, int(frame)])
        if ap.noise_std > 0 or ap.shot_noise > 0:
            std = np.sqrt(ap.noise_std ** 2 + ap.shot_noise ** 2 * np.maximum(img, 0.0))
            img += std * rng.standard_normal(img.shape, dtype=np.float32)
        out = np.clip(img + 0.5, 0, 255).astype(np.uint8)
        if ap.gamma != 1.0:
            out = cv2.LUT(out, self.gamma_lut)
        if ap.jpeg_quality > 0:
            ok, buf = cv2.imencode(".jpg", out, [cv2.IMWRITE_JPEG_QUALITY, int(ap.jpeg_quality)])
            if ok:
                out = cv2.imdecode(buf, cv2.IMREAD_COLOR)
        return out


def _motion_blur(img: np.ndarray, lx: float, ly: float) -> np.ndarray:
    """Box smear of lx px horizontally and ly px vertically (sub-pixel lengths by fractional end taps)."""
    def kernel(length):
        n = int(math.ceil(length)) | 1
        k = np.ones(n, np.float32)
        if n > 1 and length < n:
            k[0] = k[-1] = 0.5 * (1.0 - (n - length))
            k = np.maximum(k, 0.0)
        return k / k.sum()
    kx = kernel(max(1.0, lx))
    ky = kernel(max(1.0, ly))
    if kx.size == 1 and ky.size == 1:
        return img
    return cv2.sepFilter2D(img, -1, kx, ky, borderType=cv2.BORDER_REFLECT)


class SceneRenderer:
    """Renders (BGR image, depth mm) from the robot's pose.  Static background and floor depth are
    precomputed; a frame costs one copy plus a few fillConvexPoly calls per body."""

    NEAR = 0.12               # [m] bodies closer than this to the camera plane are not drawn

    def __init__(self, camera: PinholeCamera, appearance: Appearance | None = None):
        self.cam = camera
        self.appearance = appearance
        self._layer = None if appearance is None else _AppearanceLayer(camera, appearance)
        self.frames = 0                         # frames rendered (frame k's sensor noise: rng [seed, k])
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
    def render(self, bodies: list[RenderBody], labels: bool = False, pose=(0.0, 0.0, 0.0), motion=(0.0, 0.0)):
        """(BGR image, depth mm); with labels=True (BGR image, depth mm, [BodyLabel]) — one label per body with
        at least one visible pixel, in the order of `bodies` (BodyLabel.index is the position in `bodies`).

        pose (x, y, theta) [m, rad]: the camera's pose in the world, and motion (v [m/s], w [rad/s]): the robot's
        speeds; both matter only with an appearance (floor and wall textures stay put in the world; motion
        blur).  Depth and labels never depend on the appearance."""
        layer = self._layer
        frame = self.frames
        self.frames += 1
        if layer is None:
            image = self._image_bg.copy()
        else:
            image = layer.background(pose).copy()
            layer.shadows(image, bodies)
            ap = layer.ap
            bodies = [b if b.style is not None else replace(b, style=BodyStyle(light=ap.light_dir, round=0.3))
                      for b in bodies]
        depth = self._depth_bg.copy()
        ids = np.zeros(depth.shape, np.int16) if labels else None
        drawn = []
        order = sorted(range(len(bodies)), key=lambda i: -(bodies[i].x ** 2 + bodies[i].y ** 2))
        for i in order:
            d = self._draw(image, depth, bodies[i], ids, i + 1)
            if d is not None:
                drawn.append((i, d))
        if layer is not None:
            image = layer.post(image, motion, frame)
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
        half = b.radius if b.kind != "person" else max(b.radius, 0.3 * b.height)
        if min(b.x + half * px, b.x - half * px) < self.NEAR:
            return None
        cam = self.cam

        def to_px(s, z):
            """Billboard coords (lateral s [m], height z [m]) -> fixed-point pixel polygon."""
            s = np.asarray(s, dtype=float)
            u, v = cam.project(b.x + s * px, b.y + s * py, np.asarray(z, dtype=float))
            return np.round(np.stack([u, v], axis=-1) * _SCALE).astype(np.int32)

        def to_px3(s, z, t):
            """(lateral s, height z, t [m] farther along the viewing ray) -> fixed-point pixel polygon."""
            s, t = np.asarray(s, dtype=float), np.asarray(t, dtype=float)
            u, v = cam.project(b.x + s * px + t * dx, b.y + s * py + t * dy, np.asarray(z, dtype=float))
            return np.round(np.stack([u, v], axis=-1) * _SCALE).astype(np.int32)

        if b.kind == "object":
            parts = self._parts_object(b, to_px)
        elif b.kind == "person":
            parts = self._parts_person(b, to_px)
        else:
            parts = self._parts_distractor(b, to_px, to_px3)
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
        st = b.style
        if st is not None and (st.light or st.round):
            ua, ub = (to_px([-half, half], [cam.mount_height] * 2)[:, 0] / _SCALE).tolist()
            # sn: -1 at the body's right edge in the image, +1 at its left edge
            sn = np.clip((0.5 * (ua + ub) - self._cols[u0:u1]) / max(0.5 * abs(ub - ua), 1e-6), -1.0, 1.0)
            f = (1.0 + 0.5 * st.light * sn) * (1.0 - 0.5 * st.round * sn * sn)
            iroi = image[v0:v1, u0:u1]
            shaded = iroi.astype(np.float32) * f[None, :, None].astype(np.float32)
            iroi[m] = np.clip(shaded[m], 0, 255).astype(np.uint8)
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
        st = b.style

        def rect(z0, z1):
            return to_px(s, [z0, z0, z1, z1])
        g0 = (MARKER_GOGGLE_CENTRE - 0.5 * MARKER_GOGGLE_HEIGHT) * h
        g1 = (MARKER_GOGGLE_CENTRE + 0.5 * MARKER_GOGGLE_HEIGHT) * h
        return [("poly", rect(0.0, h), _c(st, "colour", MARKER_YELLOW_BGR)),
                ("poly", rect(0.0, MARKER_OVERALLS_TOP * h), _c(st, "colour2", MARKER_OVERALLS_BGR)),
                ("poly", rect(g0, g1), _c(st, "colour3", MARKER_GOGGLE_BGR))]

    def _parts_distractor(self, b: RenderBody, to_px, to_px3):
        """Something that is not a marker: a box (front face, and its top when below the camera), a cylinder
        (with its cap) or a ball, in one colour with an optional band."""
        r, h = b.radius, b.height
        st = b.style or BodyStyle()
        colour = st.colour or (128, 128, 128)
        top = tuple(int(min(255, 1.15 * c + 12)) for c in colour)
        shape = st.shape or "box"
        parts = []
        if shape == "ball":
            c = to_px([0.0, r], [r, r])
            return [("circle", ((int(c[0, 0]), int(c[0, 1])), max(1, int(abs(c[1, 0] - c[0, 0])))), colour)]
        below = h < self.cam.mount_height
        if shape == "cylinder":
            a = np.linspace(0.0, 2.0 * math.pi, 17)[:-1]
            parts.append(("poly", to_px([-r, r, r, -r], [0.0, 0.0, h, h]), colour))
            parts.append(("poly", to_px3(r * np.cos(a), np.full_like(a, h), r * np.sin(a)), top if below else colour))
        else:
            parts.append(("poly", to_px([-r, r, r, -r], [0.0, 0.0, h, h]), colour))
            if below:
                d = 1.4 * r
                parts.append(("poly", to_px3([-r, r, r, -r], [h, h, h, h], [0.0, 0.0, d, d]), top))
        if st.colour2 is not None:
            z0 = max(0.0, (st.band_at - 0.5 * st.band_height) * h)
            z1 = min(h, (st.band_at + 0.5 * st.band_height) * h)
            parts.append(("poly", to_px([-r, r, r, -r], [z0, z0, z1, z1]), st.colour2))
        return parts

    @staticmethod
    def _parts_person(b: RenderBody, to_px):
        """A human figure with adult proportions (head ~1/8 of the height, legs ~1/2), legs and arms swinging
        with the gait phase."""
        H = b.height
        st = b.style
        shirt, trousers = _c(st, "colour", PERSON_SHIRT_BGR), _c(st, "colour2", PERSON_TROUSERS_BGR)
        skin, hair, shoes = _c(st, "colour3", PERSON_SKIN_BGR), _c(st, "colour4", PERSON_HAIR_BGR), \
            _c(st, "colour5", PERSON_SHOES_BGR)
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
            parts.append(("poly", leg, trousers))
            shoe = to_px([foot[0] - 0.05 * H, foot[0] + 0.06 * H, foot[0] + 0.06 * H, foot[0] - 0.05 * H],
                         [max(foot[1], 0.0), max(foot[1], 0.0), max(foot[1], 0.0) + 0.035 * H,
                          max(foot[1], 0.0) + 0.035 * H])
            parts.append(("poly", shoe, shoes))
        torso = to_px([-0.095 * H, 0.095 * H, 0.115 * H, -0.115 * H], [hip_z, hip_z, shoulder_z, shoulder_z])
        parts.append(("poly", torso, shirt))
        for sgn in (1.0, -1.0):
            arm, hand = limb(sgn * 0.13 * H, shoulder_z - 0.02 * H, arm_len, arm_w, -sgn * 0.8 * swing + sgn * 0.06)
            parts.append(("poly", arm, shirt))
            parts.append(("circle", circle(hand[0], hand[1], 0.035 * H), skin))
        neck = to_px([-0.03 * H, 0.03 * H, 0.03 * H, -0.03 * H], [shoulder_z - 0.01 * H, shoulder_z - 0.01 * H,
                                                                   0.87 * H, 0.87 * H])
        parts.append(("poly", neck, skin))
        parts.append(("circle", circle(0.0, 0.935 * H, 0.066 * H), hair))
        parts.append(("circle", circle(0.0, 0.925 * H, 0.062 * H), skin))
        return parts
