"""Things on the ground: cut-out sprites (targets, distractors), occluders, and their paths.

A sprite is a small premultiplied BGRA picture with a mip pyramid and a *nominal outline*: the curve where
its alpha is exactly 0.5, in level-0 sprite pixel coordinates (pixel centres at integers). The ground truth
is the outline projected through the same homography the picture is warped with, so it is exact up to the
bilinear interpolation of the warp.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import cv2
import numpy as np

from bdtrack.data.synth.camera import smoothstep
from bdtrack.data.synth.ground import smooth_noise

ELLIPSE_POINTS = 96


@dataclass
class Sprite:
    """A premultiplied BGRA cut-out.

    Attributes:
        levels: float32 (h, w, 4) premultiplied pictures, level 0 first, each about half the previous.
        outline: (K, 2) nominal footprint outline in level-0 pixel coordinates; empty for occluders.
        source: Name of the image it was cut from.
        crop: (x, y, w, h) of the crop in the source, or () when procedural.
    """

    levels: list[np.ndarray]
    outline: np.ndarray
    source: str = ""
    crop: tuple[int, ...] = ()

    @property
    def size(self) -> tuple[int, int]:
        h, w = self.levels[0].shape[:2]
        return w, h

    def level_to_sprite(self, level: int) -> np.ndarray:
        """3x3 map from level-``level`` pixel coordinates to level-0 pixel coordinates."""
        h0, w0 = self.levels[0].shape[:2]
        hk, wk = self.levels[level].shape[:2]
        sx, sy = w0 / wk, h0 / hk
        # INTER_AREA resizing by (wk / w0) maps pixel edges to pixel edges: x0 + 0.5 = (xk + 0.5) * sx.
        return np.array([[sx, 0, 0.5 * sx - 0.5], [0, sy, 0.5 * sy - 0.5], [0, 0, 1]], dtype=np.float64)


def _pyramid(premult: np.ndarray) -> list[np.ndarray]:
    levels = [premult]
    while min(levels[-1].shape[:2]) >= 16:
        h, w = levels[-1].shape[:2]
        levels.append(
            cv2.resize(levels[-1], (max(1, round(w / 2)), max(1, round(h / 2))), interpolation=cv2.INTER_AREA)
        )
    return levels


def make_sprite(bgr: np.ndarray, alpha: np.ndarray, outline: np.ndarray, source: str = "", crop: tuple = ()) -> Sprite:
    """Builds a sprite from straight (non-premultiplied) BGR uint8 and alpha in [0, 1]."""
    a = np.clip(alpha.astype(np.float32), 0.0, 1.0)
    premult = np.dstack([bgr.astype(np.float32) * a[..., None], a])
    return Sprite(
        _pyramid(np.ascontiguousarray(premult)),
        np.asarray(outline, np.float64).reshape(-1, 2),
        source,
        tuple(int(v) for v in crop),
    )


def _shape_alpha(width: int, height: int, a: float, b: float, shape: str, feather: float) -> np.ndarray:
    """Alpha = clip(0.5 + signed distance / feather): 0.5 exactly on the nominal boundary."""
    cx, cy = (width - 1) / 2.0, (height - 1) / 2.0
    y, x = np.mgrid[0:height, 0:width].astype(np.float64)
    x, y = x - cx, y - cy
    if shape == "rect":
        dx, dy = np.abs(x) - a, np.abs(y) - b
        outside = np.hypot(np.maximum(dx, 0), np.maximum(dy, 0))
        inside = np.minimum(np.maximum(dx, dy), 0)
        sd = -(outside + inside)
    elif shape == "ellipse":
        r = np.sqrt((x / a) ** 2 + (y / b) ** 2)
        grad = np.sqrt((x / a**2) ** 2 + (y / b**2) ** 2) / np.maximum(r, 1e-9)
        sd = (1.0 - r) / np.maximum(grad, 1e-9)
        sd[r < 1e-9] = min(a, b)
    else:
        raise ValueError(f"cut-out shape {shape!r} is not 'rect' or 'ellipse'")
    return np.clip(0.5 + sd / feather, 0.0, 1.0).astype(np.float32)


def shape_outline(width: int, height: int, a: float, b: float, shape: str) -> np.ndarray:
    cx, cy = (width - 1) / 2.0, (height - 1) / 2.0
    if shape == "rect":
        return np.array([[cx - a, cy - b], [cx + a, cy - b], [cx + a, cy + b], [cx - a, cy + b]])
    theta = np.linspace(0.0, 2.0 * math.pi, ELLIPSE_POINTS, endpoint=False)
    # The circumscribed polygon (radius / cos(pi / K)) contains the ellipse, so its box never cuts it.
    grow = 1.0 / math.cos(math.pi / ELLIPSE_POINTS)
    return np.stack([cx + a * grow * np.cos(theta), cy + b * grow * np.sin(theta)], axis=1)


def cut_out(
    image: np.ndarray,
    crop: tuple[int, int, int, int],
    size: tuple[float, float],
    shape: str,
    feather: float,
    source: str = "",
) -> Sprite:
    """Cuts ``crop`` (x, y, w, h) of ``image`` as a ``shape`` cut-out whose nominal size is ``size`` pixels.

    The picture around the nominal boundary comes from the photo itself (the crop is taken with a margin),
    so the feather fades real context rather than a padded border. A BGRA ``image`` keeps its own alpha.
    """
    nw, nh = float(size[0]), float(size[1])
    margin = math.ceil(feather) + 2
    width, height = math.ceil(nw) + 2 * margin, math.ceil(nh) + 2 * margin
    x, y, w, h = crop
    sx, sy = w / nw, h / nh
    # Map sprite pixel centres onto the source: sprite centre <-> crop centre.
    m = np.array([[sx, 0, x + (w - 1) / 2 - sx * (width - 1) / 2], [0, sy, y + (h - 1) / 2 - sy * (height - 1) / 2]])
    inter = cv2.INTER_AREA if min(sx, sy) > 1 else cv2.INTER_LINEAR
    if inter == cv2.INTER_AREA:
        # warpAffine has no area filter: prefilter the source to the sprite's scale.
        blurred = cv2.GaussianBlur(image, (0, 0), max(0.3, 0.5 * (min(sx, sy) - 1)))
        pic = cv2.warpAffine(
            blurred, m, (width, height), flags=cv2.INTER_LINEAR | cv2.WARP_INVERSE_MAP, borderMode=cv2.BORDER_REFLECT101
        )
    else:
        pic = cv2.warpAffine(
            image, m, (width, height), flags=cv2.INTER_LINEAR | cv2.WARP_INVERSE_MAP, borderMode=cv2.BORDER_REFLECT101
        )
    if pic.ndim == 3 and pic.shape[2] == 4:
        # The user's own alpha is the shape; the outline is its 0.5 iso-contour.
        from skimage.measure import find_contours

        alpha = pic[..., 3].astype(np.float32) / 255.0
        alpha = np.pad(alpha, 1)
        contours = find_contours(alpha, 0.5)
        if not contours:
            raise ValueError(f"object image {source!r} has no pixel with alpha >= 0.5 in crop {crop}")
        pts = np.concatenate(contours)[:, ::-1] - 1.0
        hull = cv2.convexHull(pts.astype(np.float32)).reshape(-1, 2).astype(np.float64)
        return make_sprite(pic[..., :3], alpha[1:-1, 1:-1], hull, source, crop)
    alpha = _shape_alpha(width, height, nw / 2, nh / 2, shape, feather)
    return make_sprite(pic, alpha, shape_outline(width, height, nw / 2, nh / 2, shape), source, crop)


def recolour(bgr: np.ndarray, hue_shift: float, saturation: float, gain: float) -> np.ndarray:
    """Hue shift in degrees, saturation and brightness factors: how distractors differ from the target."""
    hsv = cv2.cvtColor(bgr, cv2.COLOR_BGR2HSV).astype(np.float32)
    hsv[..., 0] = np.mod(hsv[..., 0] + hue_shift / 2.0, 180.0)
    hsv[..., 1] = np.clip(hsv[..., 1] * saturation, 0, 255)
    hsv[..., 2] = np.clip(hsv[..., 2] * gain, 0, 255)
    return cv2.cvtColor(hsv.astype(np.uint8), cv2.COLOR_HSV2BGR)


def tree_sprite(rng: np.random.Generator, foliage: np.ndarray, radius: float) -> Sprite:
    """A tree canopy seen from above: a lumpy union of discs, opaque inside, shaded, with a soft rim."""
    r = max(4.0, float(radius))
    side = math.ceil(2.6 * r) + 4
    c = (side - 1) / 2.0
    y, x = np.mgrid[0:side, 0:side].astype(np.float32)
    height_map = np.full((side, side), -1.0, np.float32)
    for _ in range(int(rng.integers(5, 12))):
        ang, rad = rng.uniform(0, 2 * math.pi), r * math.sqrt(rng.uniform(0, 0.45))
        bx, by, br = c + rad * math.cos(ang), c + rad * math.sin(ang), r * rng.uniform(0.45, 0.75)
        blob = 1.0 - ((x - bx) ** 2 + (y - by) ** 2) / br**2
        height_map = np.maximum(height_map, blob)
    # Lumpy rim: the noise moves the edge, the interior stays opaque and the corners stay empty.
    height_map += 0.3 * (smooth_noise(rng, side, side, 6.0) - 0.5)
    alpha = np.clip(height_map * 6.0, 0.0, 1.0)
    tex_side = min(foliage.shape[:2])
    k = int(rng.integers(0, max(1, tex_side - side))) if tex_side > side else 0
    tex = cv2.resize(foliage[k : k + tex_side, k : k + tex_side], (side, side), interpolation=cv2.INTER_AREA)
    gray = cv2.cvtColor(tex, cv2.COLOR_BGR2GRAY).astype(np.float32) / 255.0 if tex.ndim == 3 else tex / 255.0
    green = np.array([rng.uniform(25, 55), rng.uniform(70, 115), rng.uniform(35, 70)], np.float32)
    light = 0.55 + 0.7 * np.clip(height_map, 0, 1)
    bgr = np.clip(green * (0.6 + 0.8 * gray[..., None]) * light[..., None], 0, 255).astype(np.uint8)
    return make_sprite(bgr, alpha, np.zeros((0, 2)), "procedural:tree")


def slab_sprite(image: np.ndarray, crop: tuple[int, int, int, int], size: tuple[float, float], source: str) -> Sprite:
    """An opaque rectangular patch (a roof, a bridge deck) with a thin feather."""
    return cut_out(image, crop, size, "rect", 1.5, source)


@dataclass
class GroundPath:
    """Per-frame ground centre (T, 2) and heading (T,) of a sprite's x axis, radians."""

    centre: np.ndarray
    heading: np.ndarray

    @classmethod
    def still(cls, frames: int, centre: tuple[float, float], heading: float = 0.0) -> GroundPath:
        return cls(np.tile(np.asarray(centre, np.float64), (frames, 1)), np.full(frames, float(heading)))


@dataclass
class Actor:
    """A sprite on a path. ``scale``: world units per level-0 sprite pixel."""

    sprite: Sprite
    path: GroundPath
    scale: float
    role: str

    def sprite_to_world(self, t: int) -> np.ndarray:
        w, h = self.sprite.size
        c, s = math.cos(self.path.heading[t]), math.sin(self.path.heading[t])
        k = self.scale
        cx, cy = (w - 1) / 2.0, (h - 1) / 2.0
        px, py = self.path.centre[t]
        return np.array(
            [[k * c, -k * s, px - k * (c * cx - s * cy)], [k * s, k * c, py - k * (s * cx + c * cy)], [0, 0, 1]],
            dtype=np.float64,
        )

    @property
    def radius(self) -> float:
        """World radius of the sprite's whole picture."""
        w, h = self.sprite.size
        return 0.5 * math.hypot(w, h) * self.scale


def speed_profile(
    rng: np.random.Generator,
    frames: int,
    base: float,
    bursts: tuple[tuple[float, float, float], ...],
    stops: tuple[tuple[float, float], ...] = (),
) -> np.ndarray:
    """Per-frame speed: ``base`` with smooth bursts (start, duration, factor) and stops (start, duration)."""
    t = np.arange(frames, dtype=np.float64)
    wobble = 1.0 + 0.25 * (smooth_noise(rng, frames, 1, max(2.0, frames / 40))[0] - 0.5)
    factor = np.ones(frames)
    for start, dur, amount in bursts:
        ramp = min(6.0, dur / 3)
        bump = smoothstep(t, start, ramp) * (1.0 - smoothstep(t, start + dur - ramp, ramp))
        factor += (amount - 1.0) * bump
    for start, dur in stops:
        ramp = min(8.0, dur / 3)
        factor *= 1.0 - 0.95 * smoothstep(t, start, ramp) * (1.0 - smoothstep(t, start + dur - ramp, ramp))
    return base * wobble * factor


def walk(
    rng: np.random.Generator,
    start: np.ndarray,
    heading0: float,
    speed: np.ndarray,
    turn_sigma: float,
    turns: tuple[tuple[float, float, float], ...] = (),
) -> GroundPath:
    """A smooth path: the heading follows a mean-reverting turn rate plus planned turns (start, dur, rad)."""
    n = len(speed)
    t = np.arange(n, dtype=np.float64)
    rate = np.zeros(n)
    r = 0.0
    for i in range(n):
        r = 0.92 * r + rng.normal(0.0, turn_sigma)
        rate[i] = r
    heading = heading0 + np.cumsum(rate)
    for start, dur, amount in turns:
        heading = heading + amount * smoothstep(t, start, dur)
    step = np.stack([np.cos(heading), np.sin(heading)], axis=1) * speed[:, None]
    centre = np.asarray(start, np.float64) + np.concatenate([np.zeros((1, 2)), np.cumsum(step[:-1], axis=0)])
    return GroundPath(centre, heading)
