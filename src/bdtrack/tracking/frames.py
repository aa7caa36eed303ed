"""Checking and converting the frames and boxes a user hands to the tracker."""

from __future__ import annotations

import math
import re

import cv2
import numpy as np


class InvalidFrameError(ValueError):
    """A frame that the tracker cannot use: wrong type, shape or dtype, or an empty image."""


class InvalidBoxError(ValueError):
    """A box that cannot start or describe a track: not 4 finite numbers, no area, or outside the frame."""


def to_rgb(frame: np.ndarray, color: str = "bgr", where: str = "frame") -> np.ndarray:
    """A contiguous (H, W, 3) uint8 RGB image from BGR/RGB, BGRA/RGBA or grayscale input.

    Args:
        frame: (H, W), (H, W, 1), (H, W, 3) or (H, W, 4) uint8 array.
        color: Channel order of colour input: ``bgr`` (OpenCV's) or ``rgb``.
        where: What the frame is, for error messages.
    """
    if not isinstance(frame, np.ndarray):
        raise InvalidFrameError(f"{where} is a {type(frame).__name__}, not a numpy array")
    if frame.dtype != np.uint8:
        raise InvalidFrameError(f"{where} has dtype {frame.dtype}; the tracker takes uint8 images")
    if frame.ndim == 3 and frame.shape[2] == 1:
        frame = frame[:, :, 0]
    if frame.ndim == 2:
        if frame.size == 0:
            raise InvalidFrameError(f"{where} is empty (shape {frame.shape})")
        return np.ascontiguousarray(np.repeat(frame[:, :, None], 3, axis=2))
    if frame.ndim != 3 or frame.shape[2] not in (3, 4) or frame.shape[0] == 0 or frame.shape[1] == 0:
        raise InvalidFrameError(f"{where} has shape {frame.shape}; expected (H, W), (H, W, 3) or (H, W, 4)")
    if color not in ("bgr", "rgb"):
        raise ValueError(f"color {color!r} is not one of bgr, rgb")
    if frame.shape[2] == 4:
        code = cv2.COLOR_BGRA2RGB if color == "bgr" else cv2.COLOR_RGBA2RGB
        return cv2.cvtColor(frame, code)
    if color == "bgr":
        return cv2.cvtColor(frame, cv2.COLOR_BGR2RGB)
    return np.ascontiguousarray(frame)


def check_box(box: object, image_hw: tuple[int, int] | None = None, where: str = "init box") -> np.ndarray:
    """Validates an (x, y, w, h) box and returns it as float64.

    Raises:
        InvalidBoxError: with the value and ``where`` in the message.
    """
    try:
        values = np.asarray(box, dtype=np.float64).reshape(-1)
    except (TypeError, ValueError):
        raise InvalidBoxError(f"{where} {box!r} is not 4 numbers (x, y, w, h)") from None
    if values.size != 4:
        raise InvalidBoxError(f"{where} {box!r} has {values.size} values; expected 4 (x, y, w, h)")
    shown = tuple(float(v) if not float(v).is_integer() else int(v) for v in values if math.isfinite(v))
    if not np.all(np.isfinite(values)):
        raise InvalidBoxError(f"{where} {tuple(values.tolist())} contains NaN or infinity")
    x, y, w, h = values
    if w == 0:
        raise InvalidBoxError(f"{where} {shown} has zero width")
    if h == 0:
        raise InvalidBoxError(f"{where} {shown} has zero height")
    if w < 0 or h < 0:
        raise InvalidBoxError(f"{where} {shown} has a negative {'width' if w < 0 else 'height'}")
    if image_hw is not None:
        ih, iw = image_hw
        if x >= iw or y >= ih or x + w <= 0 or y + h <= 0:
            raise InvalidBoxError(f"{where} {shown} lies outside the {iw}x{ih} frame")
    return values


def parse_box(text: str, where: str = "--init") -> np.ndarray:
    """Reads ``x,y,w,h`` (commas or spaces between the numbers, not both empty) from the command line."""
    fields = re.split(r"\s*,\s*|\s+", text.strip())
    try:
        if len(fields) != 4 or "" in fields:
            raise ValueError
        values = [float(p) for p in fields]
    except ValueError:
        raise InvalidBoxError(f"{where} {text!r} is not four numbers x,y,w,h".strip()) from None
    return check_box(values, None, f"{where} box".strip())
