"""The augmentations of the training pairs (OSTrack's, kept by Aba-ViTrack and AVTrack), as small pure functions.

Joint (one decision for template and search frame): grayscale with p 0.05, horizontal flip with p 0.5,
both on the full frames. Per crop (independent decisions for template and search): brightness ×U(0.8,
1.2) with clamping to [0, 1], then a horizontal flip with p 0.5. Box jitter before cropping:
size·exp(N(0,1)·scale) per side and centre + (U(0,1) − 0.5)·sqrt(w'·h')·centre, with w', h' the
jittered size (pytracking's ``_get_jittered_box``).

Boxes use the continuous convention of :mod:`bdtrack.data.crops` (a box covers [x, x + w)), so a
flip of an image of width W maps x to W − x − w. (pytracking flips corner pixel indices, x → W − 1 −
(x + w): one pixel apart.) All random numbers come from the ``numpy.random.Generator`` passed in.
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np


@dataclass(frozen=True)
class JointRoll:
    gray: bool
    flip: bool


@dataclass(frozen=True)
class CropRoll:
    brightness: float
    flip: bool


def roll_joint(rng: np.random.Generator, gray_prob: float, flip_prob: float) -> JointRoll:
    """One decision for both frames of a pair (draws two uniforms: gray, then flip)."""
    return JointRoll(gray=bool(rng.random() < gray_prob), flip=bool(rng.random() < flip_prob))


def roll_crop(rng: np.random.Generator, brightness: float, flip_prob: float) -> CropRoll:
    """One decision for one crop (draws two uniforms: brightness factor, then flip)."""
    factor = float(rng.uniform(max(0.0, 1.0 - brightness), 1.0 + brightness))
    return CropRoll(brightness=factor, flip=bool(rng.random() < flip_prob))


def to_gray(frame: np.ndarray) -> np.ndarray:
    """Grayscale replicated to three channels (BGR in, BGR out), as pytracking's ``ToGrayscale``."""
    return cv2.cvtColor(cv2.cvtColor(frame, cv2.COLOR_BGR2GRAY), cv2.COLOR_GRAY2BGR)


def flip_frame(frame: np.ndarray) -> np.ndarray:
    return cv2.flip(frame, 1)


def flip_box(box: np.ndarray, width: float) -> np.ndarray:
    """The box of a horizontally flipped image of ``width`` pixels."""
    x, y, w, h = (float(v) for v in box)
    return np.array([width - x - w, y, w, h])


def apply_joint(frame: np.ndarray, box: np.ndarray, roll: JointRoll) -> tuple[np.ndarray, np.ndarray]:
    """Grayscale, then flip, of a full frame and its box."""
    if roll.gray:
        frame = to_gray(frame)
    if roll.flip:
        frame = flip_frame(frame)
        box = flip_box(box, frame.shape[1])
    return frame, np.asarray(box, dtype=np.float64)


def jitter_box(box: np.ndarray, center_jitter: float, scale_jitter: float, rng: np.random.Generator) -> np.ndarray:
    """pytracking's ``_get_jittered_box``; always draws 2 normals then 2 uniforms (zero jitter = same box)."""
    box = np.asarray(box, dtype=np.float64)
    size = box[2:4] * np.exp(rng.standard_normal(2) * scale_jitter)
    max_offset = np.sqrt(size[0] * size[1]) * center_jitter
    center = box[0:2] + 0.5 * box[2:4] + max_offset * (rng.random(2) - 0.5)
    return np.concatenate([center - 0.5 * size, size])


def to_float_rgb(crop_bgr: np.ndarray, brightness: float) -> np.ndarray:
    """(S, S, 3) uint8 BGR → (3, S, S) float32 RGB in [0, 1], times the brightness factor, clamped."""
    rgb = crop_bgr[:, :, ::-1].astype(np.float32)
    rgb *= np.float32(brightness / 255.0)
    np.clip(rgb, 0.0, 1.0, out=rgb)
    return np.ascontiguousarray(rgb.transpose(2, 0, 1))


def flip_crop(image: np.ndarray, mask: np.ndarray, box_norm: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Horizontal flip of a (3, S, S) crop, its (S, S) mask and its normalised (x, y, w, h) box."""
    x, y, w, h = (float(v) for v in box_norm)
    return (
        np.ascontiguousarray(image[:, :, ::-1]),
        np.ascontiguousarray(mask[:, ::-1]),
        np.array([1.0 - x - w, y, w, h]),
    )
