"""The ground plane: one large mosaic of tinted textures, roads and photo patches, built per sequence.

Ground coordinates are mosaic pixels at level 0 offset by ``origin``: the world point (X, Y) on the plane
is level-0 pixel (X - origin_x, Y - origin_y). A half-resolution level serves frames where the camera is
high, so that one warp never minifies by much more than two.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, field

import cv2
import numpy as np

from bdtrack.data.synth.sources import ImageSource, load_source

MAX_MOSAIC_SIDE = 4096
# BGR tints of the grey package textures: grass, soil, gravel, pavement, asphalt-ish, dry field.
_TINTS = {
    "skimage:grass": [(70, 140, 95), (55, 120, 110), (80, 150, 120), (60, 110, 100)],
    "skimage:gravel": [(150, 150, 150), (120, 140, 160), (140, 155, 170), (110, 110, 115)],
    "skimage:brick": [(75, 95, 150), (125, 130, 135), (90, 110, 140)],
    "pywt:aero": [(120, 135, 130), (105, 130, 125), (135, 145, 150)],
}


@dataclass
class Ground:
    """The rendered ground.

    Attributes:
        levels: Level 0 (BGR uint8) and level 1 (``cv2.pyrDown`` of level 0).
        origin: World coordinates of level-0 pixel (0, 0).
        sources: Names of the images the mosaic was built from.
    """

    levels: list[np.ndarray]
    origin: tuple[float, float]
    sources: list[str] = field(default_factory=list)

    def level_to_world(self, level: int) -> np.ndarray:
        """3x3 map from level-``level`` pixel coordinates to world coordinates."""
        # pyrDown keeps the even samples: level-1 pixel x is level-0 pixel 2x.
        s = float(2**level)
        return np.array([[s, 0, self.origin[0]], [0, s, self.origin[1]], [0, 0, 1]], dtype=np.float64)


def smooth_noise(
    rng: np.random.Generator,
    width: int,
    height: int,
    cells: float,
    transform: Callable[[np.ndarray], np.ndarray] | None = None,
) -> np.ndarray:
    """A smooth random float32 field in [0, 1] with about ``cells`` blobs across the larger side.

    ``transform`` (e.g. a sigmoid) is applied at an eighth of the resolution, before the final upsampling,
    which is what keeps full-size fields cheap.
    """
    gw = max(2, math.ceil(cells * width / max(width, height)) + 2)
    gh = max(2, math.ceil(cells * height / max(width, height)) + 2)
    grid = rng.random((gh, gw)).astype(np.float32)
    grid = (grid - grid.min()) / max(float(grid.max() - grid.min()), 1e-6)
    mid_w, mid_h = min(width, max(4 * gw, width // 8)), min(height, max(4 * gh, height // 8))
    mid = cv2.resize(grid, (max(1, mid_w), max(1, mid_h)), interpolation=cv2.INTER_CUBIC)
    mid = np.clip(mid, 0.0, 1.0)
    if transform is not None:
        mid = transform(mid).astype(np.float32)
    return cv2.resize(mid, (width, height), interpolation=cv2.INTER_LINEAR)


def _scale_u8(image: np.ndarray, factor: np.ndarray) -> np.ndarray:
    """``image * factor`` per pixel, saturated to uint8."""
    f = factor.astype(np.float32)
    return cv2.multiply(image, cv2.merge([f, f, f]), dtype=cv2.CV_8U)


def _tint(gray_or_bgr: np.ndarray, tint: tuple[int, int, int] | None, rng: np.random.Generator) -> np.ndarray:
    if tint is None:
        return gray_or_bgr
    gray = cv2.cvtColor(gray_or_bgr, cv2.COLOR_BGR2GRAY) if gray_or_bgr.ndim == 3 else gray_or_bgr
    mean = max(float(gray.mean()), 1.0)
    contrast = rng.uniform(0.7, 1.2)
    ramp = (np.arange(256, dtype=np.float32) - mean) * contrast / mean
    chans = [np.clip(c * (1.0 + ramp), 0, 255).astype(np.uint8) for c in tint]
    return cv2.merge([cv2.LUT(gray, lut) for lut in chans])


# How large one tile of each package texture looks in the image (px at the start of the flight): grass and
# gravel are close-ups, the aerial photo covers a whole field.
TILE_APPARENT_PX = {
    "skimage:grass": (140.0, 260.0),
    "skimage:gravel": (90.0, 180.0),
    "skimage:brick": (110.0, 220.0),
    "pywt:aero": (500.0, 1000.0),
}
DEFAULT_TILE_APPARENT_PX = (300.0, 700.0)


def _mirror_tile(tile: np.ndarray, width: int, height: int, rng: np.random.Generator) -> np.ndarray:
    """Covers (width, height) with mirrored copies of ``tile``: continuous across every seam."""
    side_y, side_x = tile.shape[:2]
    oy, ox = int(rng.integers(side_y)), int(rng.integers(side_x))
    big = cv2.copyMakeBorder(tile, oy, max(0, height - side_y + 1), ox, max(0, width - side_x + 1), cv2.BORDER_REFLECT)
    return np.ascontiguousarray(big[:height, :width])


def texture_layer(
    source: ImageSource, width: int, height: int, rng: np.random.Generator, tile_side: float, tinted: bool = True
) -> np.ndarray:
    """Covers (width, height) with ``source`` tiled at ``tile_side`` world units per tile.

    Two mirror-tiled copies (one turned a quarter and flipped, with other offsets) are blended through a
    smooth random field, which hides the mirror symmetry; mirroring itself leaves no seams.
    """
    image = load_source(source)[..., :3]
    tint = None
    if tinted and source.name in _TINTS:
        options = _TINTS[source.name]
        base = np.array(options[int(rng.integers(len(options)))], dtype=np.float64)
        tint = tuple(int(v) for v in np.clip(base * rng.uniform(0.85, 1.15, 3), 20, 235))
    side = min(image.shape[:2])
    tile = _tint(np.ascontiguousarray(image[:side, :side]), tint, rng) if tint else image[:side, :side]
    px = max(16, round(tile_side))
    tile = cv2.resize(tile, (px, px), interpolation=cv2.INTER_AREA if px < side else cv2.INTER_CUBIC)
    first = _mirror_tile(tile, width, height, rng)
    second = _mirror_tile(np.ascontiguousarray(np.rot90(tile)[:, ::-1]), width, height, rng)
    weight = smooth_noise(
        rng, width, height, max(2.0, 1.5 * max(width, height) / px), lambda f: np.clip((f - 0.5) * 4.0 + 0.5, 0.0, 1.0)
    )
    return _blend(first, second, weight)


def tile_side_for(source: ImageSource, rng: np.random.Generator, scale0: float) -> float:
    """World size of one tile of ``source``, drawn so that it looks right at image scale ``scale0``."""
    lo, hi = TILE_APPARENT_PX.get(source.name, DEFAULT_TILE_APPARENT_PX)
    return rng.uniform(lo, hi) / scale0


def _blend(base: np.ndarray, layer: np.ndarray, weight: np.ndarray) -> np.ndarray:
    """``layer * weight + base * (1 - weight)``; weight is float32 in [0, 1]."""
    weight = weight.astype(np.float32, copy=False)
    return cv2.blendLinear(layer, base, weight, 1.0 - weight)


@dataclass(frozen=True)
class Road:
    """A road drawn on the ground: a world-space polyline, its width and whether it has a centre line."""

    points: np.ndarray
    width: float
    marked: bool = True


@dataclass(frozen=True)
class Patch:
    """A photo patch laid on the ground (a plaza, a roof, a field): source crop and world pose."""

    source: ImageSource
    crop: tuple[int, int, int, int]
    centre: tuple[float, float]
    size: tuple[float, float]
    angle: float


def build_ground(
    rng: np.random.Generator,
    textures: tuple[ImageSource, ...],
    extent: tuple[float, float, float, float],
    roads: list[Road],
    patches: list[Patch],
    scale0: float = 1.0,
) -> Ground:
    """Renders the mosaic covering ``extent`` (world x0, y0, x1, y1), clipped to MAX_MOSAIC_SIDE per side."""
    x0, y0, x1, y1 = extent
    width = int(min(MAX_MOSAIC_SIDE, math.ceil(x1 - x0) + 1))
    height = int(min(MAX_MOSAIC_SIDE, math.ceil(y1 - y0) + 1))
    # Centre the clipped mosaic on the requested extent; beyond it the warp reflects the mosaic.
    ox = math.floor((x0 + x1) / 2 - (width - 1) / 2)
    oy = math.floor((y0 + y1) / 2 - (height - 1) / 2)
    n_layers = int(rng.integers(2, 4)) if len(textures) > 1 else 1
    chosen = [textures[int(i)] for i in rng.choice(len(textures), size=min(n_layers, len(textures)), replace=False)]
    used = [s.name for s in chosen]
    mosaic = texture_layer(chosen[0], width, height, rng, tile_side_for(chosen[0], rng, scale0))
    for source in chosen[1:]:
        layer = texture_layer(source, width, height, rng, tile_side_for(source, rng, scale0))
        sharp, level = rng.uniform(6.0, 14.0), rng.uniform(0.45, 0.7)
        weight = smooth_noise(
            rng, width, height, rng.uniform(2.0, 5.0), lambda f, k=sharp, c=level: 1.0 / (1.0 + np.exp(-k * (f - c)))
        )
        mosaic = _blend(mosaic, layer, weight)

    # Low-frequency brightness and colour variation across the field.
    mosaic = _scale_u8(mosaic, smooth_noise(rng, width, height, rng.uniform(3.0, 8.0), lambda f: 0.82 + 0.3 * f))

    to_px = np.array([ox, oy], dtype=np.float64)
    asphalt_src = next((s for s in textures if s.name == "skimage:gravel"), textures[0])
    if roads:
        # All roads share one asphalt layer and one blend; their markings share another.
        mask = np.zeros((height, width), np.uint8)
        line = np.zeros((height, width), np.uint8)
        for road in roads:
            pts = np.round(road.points - to_px).astype(np.int32).reshape(-1, 1, 2)
            cv2.polylines(mask, [pts], False, 255, max(2, round(road.width)), cv2.LINE_AA)
            if road.marked:
                _dashes(line, road, to_px)
        mask = cv2.GaussianBlur(mask, (0, 0), max(1.0, float(np.mean([r.width for r in roads])) * 0.06))
        tone = rng.uniform(60, 110)
        asphalt = texture_layer(asphalt_src, width, height, rng, rng.uniform(60, 120) / scale0, tinted=False)
        asphalt = cv2.addWeighted(asphalt, 0.35, np.full_like(asphalt, int(tone)), 0.65, 0)
        mosaic = _blend(mosaic, asphalt, mask.astype(np.float32) / 255.0)
        if line.any():
            paint = np.full_like(mosaic, int(rng.uniform(190, 235)))
            mosaic = _blend(mosaic, paint, line.astype(np.float32) / 255.0 * 0.85)

    for patch in patches:
        mosaic = _lay_patch(mosaic, patch, to_px)
        used.append(patch.source.name)
    mosaic = np.ascontiguousarray(mosaic)
    return Ground([mosaic, cv2.pyrDown(mosaic)], (float(ox), float(oy)), sorted(set(used)))


def _dashes(canvas: np.ndarray, road: Road, to_px: np.ndarray) -> None:
    """Draws a dashed centre line along ``road`` into ``canvas``."""
    dash = max(6.0, road.width * 0.6)
    thick = max(1, round(road.width * 0.06))
    walked = 0.0
    for a, b in zip(road.points[:-1], road.points[1:], strict=True):
        length = float(np.linalg.norm(b - a))
        for k in range(max(1, int(length // dash))):
            if int((walked + k * dash) // dash) % 2 == 0:
                p = a + (b - a) * (k * dash / length) - to_px
                q = a + (b - a) * (min(length, (k + 0.5) * dash) / length) - to_px
                cv2.line(
                    canvas,
                    tuple(int(v) for v in np.round(p)),
                    tuple(int(v) for v in np.round(q)),
                    255,
                    thick,
                    cv2.LINE_AA,
                )
        walked += length


def _lay_patch(mosaic: np.ndarray, patch: Patch, to_px: np.ndarray) -> np.ndarray:
    image = load_source(patch.source)[..., :3]
    x, y, w, h = patch.crop
    crop = np.ascontiguousarray(image[y : y + h, x : x + w])
    pw, ph = max(4, round(patch.size[0])), max(4, round(patch.size[1]))
    crop = cv2.resize(crop, (pw, ph), interpolation=cv2.INTER_AREA)
    feather = max(2, min(pw, ph) // 10)
    alpha = np.zeros((ph, pw), np.float32)
    alpha[feather:-feather, feather:-feather] = 1.0
    alpha = cv2.GaussianBlur(alpha, (0, 0), feather / 2)
    c, s = math.cos(patch.angle), math.sin(patch.angle)
    cx, cy = patch.centre[0] - to_px[0], patch.centre[1] - to_px[1]
    m = np.array(
        [[c, -s, cx - (c * (pw - 1) / 2 - s * (ph - 1) / 2)], [s, c, cy - (s * (pw - 1) / 2 + c * (ph - 1) / 2)]]
    )
    size = (mosaic.shape[1], mosaic.shape[0])
    warped = cv2.warpAffine(crop, m, size, flags=cv2.INTER_LINEAR, borderMode=cv2.BORDER_CONSTANT)
    weight = cv2.warpAffine(alpha, m, size, flags=cv2.INTER_LINEAR, borderMode=cv2.BORDER_CONSTANT)
    return _blend(mosaic, warped, weight)


def bake_shadows(ground: Ground, shadows: list[tuple[np.ndarray, np.ndarray]], strength: float) -> None:
    """Darkens the mosaic under static objects: each shadow is (map from mask pixels to world, mask)."""
    level0 = ground.levels[0]
    height, width = level0.shape[:2]
    world_to_px = np.linalg.inv(ground.level_to_world(0))
    for mask_to_world, mask in shadows:
        m = world_to_px @ mask_to_world
        h, w = mask.shape[:2]
        corners = cv2.perspectiveTransform(np.array([[[0, 0], [w - 1, 0], [w - 1, h - 1], [0, h - 1]]], np.float64), m)[
            0
        ]
        xa, ya = np.floor(corners.min(axis=0)).astype(int) - 1
        xb, yb = np.ceil(corners.max(axis=0)).astype(int) + 1
        xa, ya, xb, yb = max(xa, 0), max(ya, 0), min(xb, width - 1), min(yb, height - 1)
        if xb < xa or yb < ya:
            continue
        shift = np.array([[1, 0, -xa], [0, 1, -ya], [0, 0, 1]], np.float64) @ m
        warped = cv2.warpPerspective(mask.astype(np.float32), shift, (xb - xa + 1, yb - ya + 1), flags=cv2.INTER_LINEAR)
        roi = level0[ya : yb + 1, xa : xb + 1]
        factor = 1.0 - strength * np.clip(warped, 0.0, 1.0)
        roi[:] = _scale_u8(roi, factor)
    ground.levels[1] = cv2.pyrDown(level0)
