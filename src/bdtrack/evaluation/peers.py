"""Classical CPU trackers from opencv-contrib, and the init box held still, behind the same interface as
:class:`bdtrack.tracking.Tracker`.

``initialize(frame, box)`` / ``track(frame) -> TrackResult``, frames BGR uint8. KCF, CSRT and MIL use
OpenCV's current API (integer rectangles); MOSSE, MedianFlow, TLD and Boosting exist only in
``cv2.legacy`` (float rectangles). On failure OpenCV returns ``ok=False`` and often ``(0, 0, 0, 0)``; the
adapter then keeps the last good box, counts the event in :attr:`OpenCVTracker.fallbacks` and returns
score 0.0 (1.0 otherwise). ``exit_layer`` is always 0: these trackers have no blocks.

:class:`StaticTracker` never moves: every frame gets the first frame's box. It is the floor of every
table: what a benchmark gives a tracker that does not track, which is a lot where the camera and the
target stand still (docs/realclips.md).

The OpenCV trackers need the contrib build: the package depends on ``opencv-contrib-python-headless`` only, because two
OpenCV distributions in one environment overwrite each other's ``cv2``.
"""

from __future__ import annotations

import logging
import math
from collections.abc import Callable

import numpy as np

from bdtrack.tracking import TrackResult
from bdtrack.tracking.frames import InvalidFrameError, check_box

log = logging.getLogger(__name__)

# name → (module path under cv2, factory, legacy API)
_FACTORIES: dict[str, tuple[str, str, bool]] = {
    "kcf": ("", "TrackerKCF_create", False),
    "csrt": ("", "TrackerCSRT_create", False),
    "mil": ("", "TrackerMIL_create", False),
    "mosse": ("legacy", "TrackerMOSSE_create", True),
    "medianflow": ("legacy", "TrackerMedianFlow_create", True),
    "tld": ("legacy", "TrackerTLD_create", True),
    "boosting": ("legacy", "TrackerBoosting_create", True),
}

PEER_NAMES = tuple(_FACTORIES)


def _factory(name: str) -> tuple[Callable[[], object], bool]:
    import cv2

    key = name.lower()
    if key not in _FACTORIES:
        raise ValueError(f"OpenCV tracker {name!r} is not one of {', '.join(PEER_NAMES)}")
    module_name, attr, legacy = _FACTORIES[key]
    module = getattr(cv2, module_name, None) if module_name else cv2
    factory = getattr(module, attr, None) if module is not None else None
    if factory is None:
        where = f"cv2.{module_name + '.' if module_name else ''}{attr}"
        raise RuntimeError(
            f"{where} is missing from OpenCV {cv2.__version__}: the {name} tracker needs the contrib build "
            "(pip install opencv-contrib-python-headless, and no other OpenCV distribution beside it)"
        )
    return factory, legacy


def _check_frame(frame: np.ndarray, where: str) -> np.ndarray:
    if not isinstance(frame, np.ndarray) or frame.dtype != np.uint8 or frame.ndim not in (2, 3) or frame.size == 0:
        shape = getattr(frame, "shape", None)
        raise InvalidFrameError(f"{where} must be a non-empty uint8 image, got {type(frame).__name__} {shape}")
    if frame.ndim == 2:
        return np.repeat(frame[:, :, None], 3, axis=2)
    return frame[:, :, :3] if frame.shape[2] == 4 else frame


class OpenCVTracker:
    """An OpenCV tracker as a bdtrack tracker.

    Args:
        name: ``kcf``, ``csrt``, ``mil``, ``mosse``, ``medianflow``, ``tld`` or ``boosting``.
    """

    def __init__(self, name: str) -> None:
        self.name = name.lower()
        self._factory, self.legacy = _factory(self.name)
        self._tracker = None
        self._box: np.ndarray | None = None
        self.fallbacks = 0

    @property
    def box(self) -> tuple[float, float, float, float] | None:
        return None if self._box is None else tuple(float(v) for v in self._box)

    def initialize(self, frame: np.ndarray, box: object, where: str = "init box") -> None:
        """Starts a track (a fresh OpenCV tracker) on ``frame`` with ``box`` = (x, y, w, h)."""
        image = _check_frame(frame, "init frame")
        init = check_box(box, image.shape[:2], where)
        self._tracker = self._factory()
        if self.legacy:
            rect = tuple(float(v) for v in init)
        else:
            x, y = round(init[0]), round(init[1])
            rect = (int(x), int(y), max(1, round(init[0] + init[2]) - x), max(1, round(init[1] + init[3]) - y))
        ok = self._tracker.init(image, rect)
        if ok is False:  # legacy trackers return a flag; the new API returns None
            raise RuntimeError(f"OpenCV {self.name} tracker could not initialise on {where} {tuple(init)}")
        self._box = init.copy()
        self.fallbacks = 0

    def track(self, frame: np.ndarray) -> TrackResult:
        """The box in the next frame; the last good box when OpenCV reports failure."""
        if self._tracker is None or self._box is None:
            raise RuntimeError("OpenCVTracker.track() called before initialize()")
        ok, rect = self._tracker.update(_check_frame(frame, "frame"))
        box = np.asarray(rect, dtype=np.float64).reshape(-1)
        good = bool(ok) and box.size == 4 and all(math.isfinite(v) for v in box) and box[2] > 0 and box[3] > 0
        if good:
            self._box = box
        else:
            self.fallbacks += 1
            log.debug("%s: update failed (ok=%s, box=%s); keeping %s", self.name, ok, tuple(box), tuple(self._box))
        # OpenCV's failure flag is the only state it gives: lost while update() fails.
        return TrackResult(tuple(float(v) for v in self._box), 1.0 if good else 0.0, 0, "tracked" if good else "lost")


class StaticTracker:
    """The init box on every frame: what a benchmark scores without any tracking.

    Its score is 1.0 and its state ``tracked`` on every frame (it cannot tell), its ``exit_layer`` 0.
    """

    name = "static"

    def __init__(self) -> None:
        self._box: np.ndarray | None = None

    @property
    def box(self) -> tuple[float, float, float, float] | None:
        return None if self._box is None else tuple(float(v) for v in self._box)

    def initialize(self, frame: np.ndarray, box: object, where: str = "init box") -> None:
        """Remembers ``box`` = (x, y, w, h), checked against ``frame``."""
        image = _check_frame(frame, "init frame")
        self._box = check_box(box, image.shape[:2], where).copy()

    def track(self, frame: np.ndarray) -> TrackResult:
        """The init box, whatever ``frame`` shows (the frame is still checked)."""
        if self._box is None:
            raise RuntimeError("StaticTracker.track() called before initialize()")
        _check_frame(frame, "frame")
        return TrackResult(tuple(float(v) for v in self._box), 1.0, 0, "tracked")
