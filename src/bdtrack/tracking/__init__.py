"""Inference: the tracker, its engines, and video input/output. Its crops are :mod:`bdtrack.data.crops`,
the geometry it shares with training."""

from bdtrack.tracking.frames import InvalidBoxError, InvalidFrameError
from bdtrack.tracking.tracker import Tracker, TrackResult

__all__ = ["InvalidBoxError", "InvalidFrameError", "TrackResult", "Tracker"]
