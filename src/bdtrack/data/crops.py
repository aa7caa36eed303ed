"""Square crops around a box, as one affine warp, and the maps between image and crop coordinates.

Used by the tracker (template and search crops, map-back) and by the training pipeline (jittered crops),
so both see exactly the same geometry. Boxes are ``(x, y, w, h)`` with (x, y) the top-left corner, in
pixels, with the continuous convention: a box covers [x, x + w).

Crop modes:

* ``ostrack``: side = ceil(sqrt(w·h)·factor), origin rounded to whole pixels, as OSTrack's
  ``sample_target`` (crop, zero-pad, ``cv2.resize``). The warp below has that resize's geometry (pixel
  centres aligned); its values agree within one grey level (fixed-point rounding), except that when a
  crop is enlarged its outermost output pixels blend in the image just beyond the crop, where
  ``cv2.resize`` repeats the crop's edge.
* ``exact``: side = sqrt(w·h)·factor and a sub-pixel origin.

In both modes the map back from crop to image uses the crop's true origin. (OSTrack maps back with
``cx_prev − side/2``, which is off by the origin's rounding, up to half a pixel.)
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import cv2
import numpy as np


@dataclass(frozen=True)
class CropWindow:
    """A square window of the image: origin (x0, y0), side in image pixels, and output side."""

    x0: float
    y0: float
    side: float
    out_size: int

    @property
    def scale(self) -> float:
        """Crop pixels per image pixel (OSTrack's ``resize_factor``)."""
        return self.out_size / self.side


def crop_window(
    box: np.ndarray | tuple, factor: float, out_size: int, mode: str = "ostrack", min_target: float = 0.0
) -> CropWindow:
    """The window of side ``factor·max(sqrt(w·h), min_target)`` centred on ``box``."""
    x, y, w, h = (float(v) for v in box)
    area = w * h
    if not (area > 0 and math.isfinite(area)):
        raise ValueError(f"box {tuple(box)} has no positive finite area; cannot crop around it")
    cx, cy = x + 0.5 * w, y + 0.5 * h
    target = max(math.sqrt(area), min_target)
    if mode == "ostrack":
        side = float(max(math.ceil(target * factor), 1))
        return CropWindow(float(round(cx - 0.5 * side)), float(round(cy - 0.5 * side)), side, out_size)
    if mode == "exact":
        side = target * factor
        return CropWindow(cx - 0.5 * side, cy - 0.5 * side, side, out_size)
    raise ValueError(f"crop mode {mode!r} is not one of ostrack, exact")


def warp_matrix(win: CropWindow) -> np.ndarray:
    """2×3 affine map from image pixels to crop pixels (pixel centres aligned as ``cv2.resize`` does)."""
    s = win.scale
    return np.array([[s, 0.0, -s * win.x0 + 0.5 * s - 0.5], [0.0, s, -s * win.y0 + 0.5 * s - 0.5]], dtype=np.float64)


def warp_crop(
    image: np.ndarray,
    win: CropWindow,
    out: np.ndarray | None = None,
    border_mode: int = cv2.BORDER_CONSTANT,
    border_value: tuple[float, ...] = (0, 0, 0, 0),
) -> np.ndarray:
    """The window resized to ``out_size``², bilinear, zero outside the image unless told; one
    ``cv2.warpAffine``.

    Args:
        image: (H, W, C) uint8 image.
        win: The window.
        out: Optional preallocated (out_size, out_size, C) buffer to write into.
        border_mode: OpenCV's border mode outside the image (``cv2.BORDER_CONSTANT``: ``border_value``).
        border_value: The constant outside the image.
    """
    size = (win.out_size, win.out_size)
    return cv2.warpAffine(
        image,
        warp_matrix(win),
        size,
        dst=out,
        flags=cv2.INTER_LINEAR,
        borderMode=border_mode,
        borderValue=border_value,
    )


def valid_mask(win: CropWindow, image_hw: tuple[int, int], size: int | None = None) -> np.ndarray:
    """Boolean (size, size) map of crop cells whose centres fall inside the image (False = padding)."""
    size = size or win.out_size
    step = win.side / size
    centres = (np.arange(size) + 0.5) * step
    xs = win.x0 + centres
    ys = win.y0 + centres
    h, w = image_hw
    return np.outer((ys >= 0) & (ys < h), (xs >= 0) & (xs < w))


def box_to_crop(box: np.ndarray, win: CropWindow) -> np.ndarray:
    """Image box (x, y, w, h) → crop-pixel box."""
    box = np.asarray(box, dtype=np.float64)
    s = win.scale
    return np.array([(box[0] - win.x0) * s, (box[1] - win.y0) * s, box[2] * s, box[3] * s])


def box_from_crop(box: np.ndarray, win: CropWindow) -> np.ndarray:
    """Crop-pixel box (x, y, w, h) → image box."""
    box = np.asarray(box, dtype=np.float64)
    s = win.scale
    return np.array([box[0] / s + win.x0, box[1] / s + win.y0, box[2] / s, box[3] / s])


def cxcywh_norm_to_image(pred: np.ndarray, win: CropWindow) -> np.ndarray:
    """A normalised (cx, cy, w, h) prediction in the crop → image (x, y, w, h)."""
    cx, cy, w, h = (float(v) * win.out_size for v in pred)
    return box_from_crop(np.array([cx - 0.5 * w, cy - 0.5 * h, w, h]), win)


def clip_box(box: np.ndarray, image_hw: tuple[int, int], margin: float = 10.0) -> np.ndarray:
    """Clips to the image keeping at least ``margin`` pixels of width and height inside (OSTrack's rule).

    The box is also made at least ``margin`` wide and high: with OSTrack's 10 every target becomes at
    least 10×10, so the tracker passes a small margin (``TrackConfig.clip_margin``, 2) for tiny targets.
    The margin shrinks to the image side for images smaller than it, so the result always lies inside.
    """
    h, w = image_hw
    mx, my = min(margin, w), min(margin, h)
    x1, y1, bw, bh = (float(v) for v in box)
    x2, y2 = x1 + bw, y1 + bh
    x1 = min(max(0.0, x1), w - mx)
    y1 = min(max(0.0, y1), h - my)
    x2 = min(max(mx, x2), float(w))
    y2 = min(max(my, y2), float(h))
    return np.array([x1, y1, max(mx, x2 - x1), max(my, y2 - y1)])
