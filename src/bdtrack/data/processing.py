"""From two frames and their boxes to one training pair: joint augmentation, jittered crops, per-crop
augmentation and the validity checks (OSTrack's pipeline, kept by AVTrack; pytracking's ``STARKProcessing``).

Crops use :mod:`bdtrack.data.crops` (``crop_window``, ``warp_crop``, ``box_to_crop``,
``valid_mask``), the tracker's own geometry, so training and inference see the same crops. The GT box
is mapped into the crop with the crop's true origin and divided by the crop side; it is not clipped
(it may leave [0, 1] after jitter; the losses clamp it).

A pair is rejected (:class:`RejectedPair`) when a jittered crop would have a side under one pixel, or
when a crop's valid-pixel mask is all padding, at full resolution or nearest-downsampled to its token
grid (size / patch_size)², as pytracking checks its attention masks.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from bdtrack.data.augment import apply_joint, flip_box, flip_crop, jitter_box, roll_crop, roll_joint, to_float_rgb
from bdtrack.data.config import DataConfig
from bdtrack.data.crops import box_to_crop, crop_window, valid_mask, warp_crop


class RejectedPair(Exception):
    """A sampled pair fails a validity check; the sampler draws another. The message says which."""


@dataclass(frozen=True)
class CropSettings:
    factor: float
    size: int
    center_jitter: float
    scale_jitter: float


def template_settings(cfg: DataConfig) -> CropSettings:
    return CropSettings(cfg.template_factor, cfg.template_size, cfg.template_center_jitter, cfg.template_scale_jitter)


def search_settings(cfg: DataConfig) -> CropSettings:
    return CropSettings(cfg.search_factor, cfg.search_size, cfg.search_center_jitter, cfg.search_scale_jitter)


def grid_mask(mask: np.ndarray, grid: int) -> np.ndarray:
    """Nearest down-sampling of a square mask to grid×grid (``F.interpolate(mode='nearest')`` indices)."""
    idx = (np.arange(grid) * mask.shape[0]) // grid
    return mask[np.ix_(idx, idx)]


def jittered_crop(
    frame: np.ndarray,
    box: np.ndarray,
    settings: CropSettings,
    rng: np.random.Generator,
    mode: str = "ostrack",
    patch_size: int = 16,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Crops around the jittered ``box``.

    Returns:
        (crop uint8 (S, S, 3) as the frame's channels, valid mask (S, S) bool, GT box normalised by S).

    Raises:
        RejectedPair: crop side under one pixel, or a mask that is all padding (also on the token grid).
    """
    jittered = jitter_box(box, settings.center_jitter, settings.scale_jitter, rng)
    side = math.sqrt(max(jittered[2] * jittered[3], 0.0)) * settings.factor
    if not math.isfinite(side) or math.ceil(side) < 1:
        raise RejectedPair(f"crop side {side:.3g} px is under 1 (jittered box {np.round(jittered, 2).tolist()})")
    win = crop_window(jittered, settings.factor, settings.size, mode)
    mask = valid_mask(win, frame.shape[:2])
    if not mask.any():
        raise RejectedPair("the crop lies entirely outside the frame")
    grid = settings.size // patch_size
    if not grid_mask(mask, grid).any():
        raise RejectedPair(f"the crop's {grid}x{grid} token grid is all padding")
    crop = warp_crop(frame, win)
    box_norm = box_to_crop(box, win) / settings.size
    return crop, mask, box_norm


def simulate_borders(
    crop: np.ndarray, mask: np.ndarray, box_norm: np.ndarray, margin: float, rng: np.random.Generator
) -> tuple[np.ndarray, np.ndarray]:
    """Blackens the crop outside a random frame around the target (``data.border_prob``).

    Each side, with probability ½, gets a border at U(0, ``margin``)·sqrt(w·h) from the box's edge (never
    inside the box); pixels beyond it become 0 and leave the valid mask, as the tracker's padding does.
    """
    size = crop.shape[0]
    x, y, w, h = (float(v) * size for v in box_norm)
    side = math.sqrt(max(w * h, 0.0))
    draws = rng.random(8)
    edges = [0.0, 0.0, float(size), float(size)]  # left, top, right, bottom (crop pixels)
    for i, (lo, hi) in enumerate(((x, None), (y, None), (None, x + w), (None, y + h))):
        if draws[2 * i] < 0.5:
            d = draws[2 * i + 1] * margin * side
            edges[i] = max(0.0, lo - d) if lo is not None else min(float(size), hi + d)
    left, top, right, bottom = (round(v) for v in edges)
    keep = np.zeros((size, size), dtype=bool)
    keep[max(top, 0) : max(bottom, 0), max(left, 0) : max(right, 0)] = True
    crop = crop.copy()
    crop[~keep] = 0
    return crop, mask & keep


def process_pair(
    template_frame: np.ndarray,
    template_box: np.ndarray,
    search_frame: np.ndarray,
    search_box: np.ndarray,
    cfg: DataConfig,
    rng: np.random.Generator,
) -> dict[str, np.ndarray]:
    """One training pair from two BGR uint8 frames (the same array twice for still images).

    Returns:
        ``template`` (3, Ht, Wt) and ``search`` (3, Hs, Ws) float32 RGB in [0, 1]; ``template_box`` and
        ``search_box`` (4,) float32 normalised (x1, y1, w, h); ``template_valid`` and ``search_valid``
        bool masks (True = inside the frame).

    Raises:
        RejectedPair: when a check fails.
    """
    joint = roll_joint(rng, cfg.gray_prob, cfg.joint_flip_prob)
    if template_frame is search_frame:  # one image: transform it once
        width = template_frame.shape[1]
        template_frame, template_box = apply_joint(template_frame, template_box, joint)
        search_frame = template_frame
        search_box = flip_box(search_box, width) if joint.flip else np.asarray(search_box, dtype=np.float64)
    else:
        template_frame, template_box = apply_joint(template_frame, template_box, joint)
        search_frame, search_box = apply_joint(search_frame, search_box, joint)
    out: dict[str, np.ndarray] = {}
    for name, frame, box, settings in (
        ("template", template_frame, template_box, template_settings(cfg)),
        ("search", search_frame, search_box, search_settings(cfg)),
    ):
        crop, mask, box_norm = jittered_crop(frame, box, settings, rng, cfg.crop_mode, cfg.patch_size)
        if cfg.border_prob > 0 and rng.random() < cfg.border_prob:  # no draw at 0: the paper's stream stays
            crop, mask = simulate_borders(crop, mask, box_norm, cfg.border_margin, rng)
        roll = roll_crop(rng, cfg.brightness, cfg.crop_flip_prob)
        image = to_float_rgb(crop, roll.brightness)
        if roll.flip:
            image, mask, box_norm = flip_crop(image, mask, box_norm)
        out[name] = image
        out[f"{name}_box"] = box_norm.astype(np.float32)
        out[f"{name}_valid"] = mask
    return out
