"""Frame sources (video file, folder of frames, camera) and the annotated-video writer."""

from __future__ import annotations

from collections.abc import Iterator
from pathlib import Path

import cv2
import numpy as np

from bdtrack.data.frames import IMAGE_SUFFIXES, list_images
from bdtrack.data.sequence import FrameReadError, read_frame


class FrameSource:
    """Iterates ``(name, BGR frame)`` from a video file, a folder of frames or a camera index.

    Args:
        source: A path to a video or a folder, or a camera index such as ``0``.
    """

    def __init__(self, source: str | Path | int) -> None:
        self.source = source
        self.frames: list[Path] | None = None
        self.capture: cv2.VideoCapture | None = None
        text = str(source)
        if isinstance(source, int) or text.isdigit():
            self.kind = "camera"
            self.capture = cv2.VideoCapture(int(text))
            if not self.capture.isOpened():
                raise FileNotFoundError(f"camera {text} cannot be opened")
        elif Path(text).is_dir():
            self.kind = "folder"
            # Natural order of the names (``2.jpg`` before ``10.jpg``), every image format OpenCV reads.
            self.frames = list_images(text, IMAGE_SUFFIXES)
            if not self.frames:
                raise FileNotFoundError(
                    f"folder {str(Path(text))!r} holds no image files ({', '.join(IMAGE_SUFFIXES)})"
                )
        elif Path(text).is_file():
            self.kind = "video"
            self.capture = cv2.VideoCapture(text)
            if not self.capture.isOpened():
                raise FileNotFoundError(f"video {text!r} cannot be opened (not a video OpenCV can decode)")
        else:
            raise FileNotFoundError(f"source {text!r} is not a video file, a folder or a camera index")

    @property
    def fps(self) -> float:
        if self.capture is not None:
            fps = self.capture.get(cv2.CAP_PROP_FPS)
            if fps and np.isfinite(fps) and fps > 0:
                return float(fps)
        return 30.0

    def __len__(self) -> int:
        if self.frames is not None:
            return len(self.frames)
        if self.kind == "video" and self.capture is not None:
            return max(int(self.capture.get(cv2.CAP_PROP_FRAME_COUNT)), 0)
        return 0

    def __iter__(self) -> Iterator[tuple[str, np.ndarray]]:
        if self.frames is not None:
            for path in self.frames:
                yield path.name, read_frame(path, str(self.source))
            return
        assert self.capture is not None
        index = 0
        while True:
            ok, frame = self.capture.read()
            if not ok:
                if index == 0:
                    raise FrameReadError(f"no frame could be decoded from {self.source!s}")
                return
            index += 1
            yield f"{index:06d}", frame

    def close(self) -> None:
        if self.capture is not None:
            self.capture.release()


def draw_result(
    frame: np.ndarray,
    box: tuple[float, ...],
    score: float | None = None,
    exit_layer: int | None = None,
    color: tuple[int, int, int] = (0, 220, 0),
) -> np.ndarray:
    """Draws the box and a label (score, exit layer) on a BGR frame, in place, and returns it."""
    x, y, w, h = (round(float(v)) for v in box)
    cv2.rectangle(frame, (x, y), (x + w, y + h), color, 2)
    parts = []
    if score is not None:
        parts.append(f"score {score:.2f}")
    if exit_layer is not None:
        parts.append(f"blocks {exit_layer}")
    if parts:
        text = "  ".join(parts)
        (tw, th), _ = cv2.getTextSize(text, cv2.FONT_HERSHEY_SIMPLEX, 0.5, 1)
        ty = max(y - 6, th + 4)
        cv2.rectangle(frame, (x, ty - th - 4), (x + tw + 4, ty + 2), (0, 0, 0), -1)
        cv2.putText(frame, text, (x + 2, ty - 2), cv2.FONT_HERSHEY_SIMPLEX, 0.5, color, 1, cv2.LINE_AA)
    return frame


class VideoWriter:
    """MP4 writer that opens on the first frame (so the size is known) and fails loudly."""

    def __init__(self, path: str | Path, fps: float = 30.0) -> None:
        self.path = Path(path)
        self.fps = fps
        self._writer: cv2.VideoWriter | None = None

    def write(self, frame: np.ndarray) -> None:
        if self._writer is None:
            self.path.parent.mkdir(parents=True, exist_ok=True)
            h, w = frame.shape[:2]
            self._writer = cv2.VideoWriter(str(self.path), cv2.VideoWriter_fourcc(*"mp4v"), self.fps, (w, h))
            if not self._writer.isOpened():
                raise OSError(f"cannot write video {str(self.path)!r}")
        if frame.ndim == 2:
            frame = cv2.cvtColor(frame, cv2.COLOR_GRAY2BGR)
        self._writer.write(frame)

    def close(self) -> None:
        if self._writer is not None:
            self._writer.release()
            self._writer = None

    def __enter__(self) -> VideoWriter:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()
