"""Inference: the tracker, its crops and engines, and video input/output."""

from bdtrack.tracking.frames import InvalidBoxError, InvalidFrameError
from bdtrack.tracking.tracker import Tracker, TrackResult

__all__ = ["InvalidBoxError", "InvalidFrameError", "TrackResult", "Tracker"]
