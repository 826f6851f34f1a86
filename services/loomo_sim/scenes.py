"""Random labelled camera scenes for datasets: a deterministic sampler over the simulated camera.

    rng = np.random.default_rng(seed)
    scene = random_scene(rng, SceneSettings())      # bodies, appearance, camera pose and robot motion
    image, labels = render_labelled(scene)          # BGR uint8 (W = 640 / ds), [BodyLabel] (camera.BodyLabel)

The same seed (the same sequence of draws from `rng`) gives the same scene, image and labels.  A scene holds
"minion" markers (label "marker"), persons ("person") and distractors ("distractor": boxes, cylinders and balls,
many of them marker yellow, some with a dark band like the goggles, none with goggles *and* overalls), at ranges
0.5-8 m and at every bearing including partly outside the image.  In a share of the scenes two bodies touch
(side by side, their circles tangent) and one body partly hides another (same bearing, behind it, shifted by a
part of its width), on purpose.  Each label's `body.style` and kind say what was drawn; the body's geometry
(x, y, radius, height) is the truth of its extent.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from .camera import (MARKER_GOGGLE_BGR, MARKER_OVERALLS_BGR, MARKER_YELLOW_BGR, Appearance, BodyLabel, BodyStyle,
                     PinholeCamera, RenderBody, SceneRenderer)

__all__ = ["SceneSettings", "Scene", "random_scene", "render_labelled"]


@dataclass(frozen=True)
class SceneSettings:
    """Ranges a random scene is drawn from (counts inclusive)."""
    image_downscale: int = 2
    n_markers: tuple[int, int] = (0, 4)
    n_persons: tuple[int, int] = (0, 2)
    n_distractors: tuple[int, int] = (0, 4)
    range_m: tuple[float, float] = (0.5, 8.0)        # body centre from the camera [m]
    bearing_out: float = 0.12                        # [rad] bearings reach this far beyond the image's half field
    marker_radius: tuple[float, float] = (0.08, 0.4)
    marker_aspect: tuple[float, float] = (1.3, 6.0)  # height / radius (today's marker: 0.6 / 0.12 = 5)
    p_pole: float = 0.15                             # share of markers drawn as thin poles instead
    pole_radius: tuple[float, float] = (0.04, 0.08)  # (a 0.06-m pole 1.2 m tall went unseen by a CNN trained
    pole_height: tuple[float, float] = (0.4, 1.6)    # on 0.08-0.4 m markers only)
    person_height: tuple[float, float] = (1.5, 1.95)
    person_radius: tuple[float, float] = (0.2, 0.3)
    distractor_radius: tuple[float, float] = (0.06, 0.4)
    p_touching: float = 0.3                          # share of scenes with a touching pair
    p_occluding: float = 0.3                         # share of scenes with one body partly behind another
    p_yellow_distractor: float = 0.5
    p_band: float = 0.35                             # a distractor with a dark (goggle-like) band
    p_yellow_shirt: float = 0.15
    appearance: bool = True                          # False: the default flat look (and plain colours)
    strength: tuple[float, float] = (0.0, 1.0)       # appearance strength (lighting, noise, blur)
    p_moving: float = 0.5                            # share of scenes with the robot moving (motion blur)
    v_max: float = 0.6                               # [m/s]
    w_max: float = 1.5                               # [rad/s]


@dataclass(frozen=True)
class Scene:
    bodies: tuple[RenderBody, ...]
    appearance: Appearance | None
    motion: tuple[float, float] = (0.0, 0.0)                   # robot (v [m/s], w [rad/s])
    pose: tuple[float, float, float] = (0.0, 0.0, 0.0)         # camera pose in the world (textures)
    image_downscale: int = 2
    tags: tuple[str, ...] = field(default=())                  # "touching", "occluding" when placed on purpose


def _u(rng, lo_hi):
    return float(rng.uniform(*lo_hi))


def _jitter(rng, c, amount=20):
    return tuple(int(np.clip(x + rng.normal(0, amount), 0, 255)) for x in c)


def _yellow(rng):
    """A yellow near the marker's (hue ~ 20-32 on OpenCV's scale), possibly darker or paler."""
    b = rng.uniform(0, 60)
    g = rng.uniform(170, 235)
    r = rng.uniform(220, 255)
    return int(b), int(g), int(r)


def _random_colour(rng):
    return tuple(int(c) for c in rng.uniform(10, 245, 3))


class _Placer:
    """Rejection sampling of body positions that do not interpenetrate."""

    def __init__(self, rng, settings: SceneSettings, half_fov: float):
        self.rng, self.s = rng, settings
        self.bmax = half_fov + settings.bearing_out
        self.placed: list[tuple[float, float, float]] = []

    def _free(self, x, y, r, skip=None):
        for i, (px, py, pr) in enumerate(self.placed):
            if i != skip and math.hypot(x - px, y - py) < r + pr + 0.02:
                return False
        return True

    def draw_range(self):
        lo, hi = self.s.range_m
        if self.rng.random() < 0.5:                       # half uniform, half log-uniform (more near ones)
            return float(self.rng.uniform(lo, hi))
        return float(math.exp(self.rng.uniform(math.log(lo), math.log(hi))))

    def anywhere(self, r, tries=30):
        for _ in range(tries):
            d, b = self.draw_range(), float(self.rng.uniform(-self.bmax, self.bmax))
            x, y = d * math.cos(b), d * math.sin(b)
            if x > r + 0.15 and self._free(x, y, r):
                self.placed.append((x, y, r))
                return x, y
        return None

    def touching(self, r, tries=20):
        """Beside a placed body, circles tangent (left or right of it as seen from the camera)."""
        for _ in range(tries):
            if not self.placed:
                return None
            k = int(self.rng.integers(len(self.placed)))
            px, py, pr = self.placed[k]
            d = math.hypot(px, py)
            side = 1.0 if self.rng.random() < 0.5 else -1.0
            ang = math.atan2(py, px) + side * math.pi / 2 + float(self.rng.uniform(-0.6, 0.6))
            x, y = px + (r + pr) * math.cos(ang), py + (r + pr) * math.sin(ang)
            if x > r + 0.15 and d > 0 and self._free(x, y, r, skip=k):
                self.placed.append((x, y, r))
                return x, y
        return None

    def behind(self, r, tries=20):
        """Behind a placed body on nearly its bearing: partly hidden by it."""
        for _ in range(tries):
            if not self.placed:
                return None
            px, py, pr = self.placed[int(self.rng.integers(len(self.placed)))]
            d0 = math.hypot(px, py)
            d = d0 + pr + r + float(self.rng.uniform(0.1, 2.0))
            if d > self.s.range_m[1]:
                continue
            shift = float(self.rng.uniform(-1.0, 1.0)) * (pr + r) / d0      # lateral offset: a part of the width
            b = math.atan2(py, px) + shift
            x, y = d * math.cos(b), d * math.sin(b)
            if x > r + 0.15 and self._free(x, y, r):
                self.placed.append((x, y, r))
                return x, y
        return None


def random_scene(rng: np.random.Generator, settings: SceneSettings = SceneSettings()) -> Scene:
    """One random scene per `settings`, drawn from `rng` only (deterministic for a seeded generator)."""
    s = settings
    cam = PinholeCamera.loomo(s.image_downscale)
    placer = _Placer(rng, s, math.atan(cam.cx / cam.fx))
    touching = rng.random() < s.p_touching
    occluding = rng.random() < s.p_occluding
    styled = s.appearance
    light = float(rng.uniform(-1, 1))

    kinds = (["object"] * int(rng.integers(s.n_markers[0], s.n_markers[1] + 1))
             + ["person"] * int(rng.integers(s.n_persons[0], s.n_persons[1] + 1))
             + ["distractor"] * int(rng.integers(s.n_distractors[0], s.n_distractors[1] + 1)))
    rng.shuffle(kinds)
    specials = []
    if touching and len(kinds) >= 2:
        specials.append("touching")
    if occluding and len(kinds) >= 2:
        specials.append("occluding")
    bodies: list[RenderBody] = []
    tags = []
    for i, kind in enumerate(kinds):
        if kind == "object":
            if rng.random() < s.p_pole:
                r, h = _u(rng, s.pole_radius), _u(rng, s.pole_height)
            else:
                r = _u(rng, s.marker_radius)
                h = min(2.0, r * _u(rng, s.marker_aspect))
            style = None
            if styled:
                style = BodyStyle(colour=_jitter(rng, MARKER_YELLOW_BGR, 10), colour2=_jitter(rng, MARKER_OVERALLS_BGR),
                                  colour3=_jitter(rng, MARKER_GOGGLE_BGR, 10), light=light,
                                  round=float(rng.uniform(0, 0.6)))
        elif kind == "person":
            h = _u(rng, s.person_height)
            r = _u(rng, s.person_radius)
            style = None
            if styled:
                shirt = _yellow(rng) if rng.random() < s.p_yellow_shirt else _random_colour(rng)
                skin = _jitter(rng, (int(rng.uniform(40, 170)), int(rng.uniform(70, 200)), int(rng.uniform(110, 235))), 5)
                style = BodyStyle(colour=shirt, colour2=_random_colour(rng) if rng.random() < 0.6 else
                                  _jitter(rng, (60, 50, 40), 25), colour3=skin,
                                  colour4=_jitter(rng, (30, 35, 45), 25), colour5=_jitter(rng, (25, 25, 25), 15),
                                  light=light, round=float(rng.uniform(0, 0.4)))
        else:
            shape = str(rng.choice(["box", "cylinder", "ball"]))
            r = _u(rng, s.distractor_radius)
            h = 2.0 * r if shape == "ball" else min(2.0, r * float(rng.uniform(1.0, 6.0)))
            colour = _yellow(rng) if rng.random() < s.p_yellow_distractor else _random_colour(rng)
            band = _jitter(rng, (35, 35, 35), 15) if rng.random() < s.p_band else None
            style = BodyStyle(shape=shape, colour=colour, colour2=band, band_at=float(rng.uniform(0.2, 0.9)),
                              band_height=float(rng.uniform(0.06, 0.2)),
                              light=light if styled else 0.0,
                              round=float(rng.uniform(0.2, 0.7)) if styled and shape != "box" else 0.0)
        pos = None
        if i > 0 and specials:
            how = specials.pop(0)
            pos = placer.touching(r) if how == "touching" else placer.behind(r)
            if pos is not None:
                tags.append(how)
        if pos is None:
            pos = placer.anywhere(r)
        if pos is None:
            continue
        phase = float(rng.uniform(0, 2 * math.pi)) if kind == "person" else 0.0
        bodies.append(RenderBody(kind, pos[0], pos[1], r, h, phase, style))

    appearance = None
    if styled:
        appearance = Appearance.random(int(rng.integers(2 ** 31)), _u(rng, s.strength))
    pose = (float(rng.uniform(-20, 20)), float(rng.uniform(-20, 20)), float(rng.uniform(-math.pi, math.pi)))
    motion = (0.0, 0.0)
    if rng.random() < s.p_moving:
        motion = (float(rng.uniform(0, s.v_max)), float(rng.uniform(-s.w_max, s.w_max)))
    return Scene(tuple(bodies), appearance, motion, pose, s.image_downscale, tuple(tags))


_CAMERAS: dict[int, PinholeCamera] = {}


def render_labelled(scene: Scene) -> tuple[np.ndarray, list[BodyLabel]]:
    """(BGR image, labels) of a scene: labels of the visible bodies (camera.BodyLabel), in the order of
    scene.bodies.  A fresh renderer per scene, so frame 0's sensor noise: the same scene, the same image."""
    cam = _CAMERAS.setdefault(scene.image_downscale, PinholeCamera.loomo(scene.image_downscale))
    image, _, labels = SceneRenderer(cam, scene.appearance).render(list(scene.bodies), labels=True,
                                                                   pose=scene.pose, motion=scene.motion)
    return image, labels
