"""Reading and writing box files: one ``x,y,w,h`` per line, commas, tabs or spaces, ``NaN`` allowed."""

from __future__ import annotations

import math
import os
import re
from pathlib import Path

import numpy as np

from bdtrack.utils.io import atomic_write_text

_SPLIT = re.compile(r"[,\s;]+")


class AnnotationError(ValueError):
    """A box file that cannot be parsed; the message names the file and the line."""


def read_boxes(path: str | Path, columns: int = 4) -> np.ndarray:
    """Reads an (N, columns) float array; empty lines are skipped, ``nan``/``NaN`` kept as NaN.

    Raises:
        AnnotationError: naming the file and the 1-based line of the first bad row.
    """
    path = Path(path)
    if not path.is_file():
        raise AnnotationError(f"annotation file {str(path)!r} does not exist")
    rows: list[list[float]] = []
    with path.open(encoding="utf-8", errors="replace") as f:
        for lineno, line in enumerate(f, 1):
            text = line.strip()
            if not text:
                continue
            parts = [p for p in _SPLIT.split(text) if p]
            try:
                values = [float(p) for p in parts]
            except ValueError:
                raise AnnotationError(f"{path}:{lineno}: {text!r} is not {columns} numbers") from None
            if len(values) != columns:
                raise AnnotationError(f"{path}:{lineno}: {text!r} has {len(values)} values, expected {columns}")
            rows.append(values)
    return np.asarray(rows, dtype=np.float64).reshape(-1, columns)


# The columns of a ``bdtrack track --boxes`` file, one line per frame: the box, the frame's score and the
# tracker's state (tracked, uncertain, lost; ``init`` on the first frame, whose box was given, score 1).
TRACK_COLUMNS = ("x", "y", "w", "h", "score", "state")
TRACK_STATES = ("init", "tracked", "uncertain", "lost")


def read_track_output(path: str | Path) -> tuple[np.ndarray, np.ndarray, list[str]]:
    """A ``bdtrack track --boxes`` file (:data:`TRACK_COLUMNS`): (N, 4) boxes, (N,) scores, N states.

    Raises:
        AnnotationError: naming the file and the 1-based line of the first bad row.
    """
    path = Path(path)
    if not path.is_file():
        raise AnnotationError(f"box file {str(path)!r} does not exist")
    boxes, scores, states = [], [], []
    with path.open(encoding="utf-8", errors="replace") as f:
        for lineno, line in enumerate(f, 1):
            text = line.strip()
            if not text:
                continue
            parts = text.split(",")
            try:
                values = [float(v) for v in parts[:5]]
            except ValueError:
                values = []
            if len(parts) != len(TRACK_COLUMNS) or len(values) != 5 or parts[5] not in TRACK_STATES:
                raise AnnotationError(
                    f"{path}:{lineno}: {text!r} is not {','.join(TRACK_COLUMNS)} (state one of "
                    f"{', '.join(TRACK_STATES)})"
                )
            boxes.append(values[:4])
            scores.append(values[4])
            states.append(parts[5])
    return np.asarray(boxes, np.float64).reshape(-1, 4), np.asarray(scores, np.float64), states


def format_box(box: np.ndarray, integer: bool = False, sep: str = ",") -> str:
    if integer:
        # pytracking/OSTrack write np.array(boxes).astype(int): truncation towards zero.
        return sep.join(str(int(v)) if math.isfinite(v) else "nan" for v in box)
    return sep.join(f"{v:.4f}".rstrip("0").rstrip(".") if math.isfinite(v) else "nan" for v in box)


def write_boxes(path: str | Path, boxes: np.ndarray, integer: bool = False, sep: str = ",") -> None:
    """Writes boxes atomically; ``integer`` gives the truncated tab-separated pytracking format."""
    lines = [format_box(np.asarray(b, dtype=np.float64), integer, sep) for b in np.asarray(boxes).reshape(-1, 4)]
    atomic_write_text(path, "\n".join(lines) + "\n")


class BoxWriter:
    """Writes boxes one line at a time as they come, so the file is valid at every moment.

    Each box is one ``os.write`` of one whole line to an unbuffered file: a reader (or a run killed, even
    by SIGKILL) finds complete lines only, every box written so far. The file is emptied on opening.
    """

    def __init__(self, path: str | Path, integer: bool = False, sep: str = ",") -> None:
        self.path = Path(path)
        self.integer = integer
        self.sep = sep
        self.count = 0
        self.path.parent.mkdir(parents=True, exist_ok=True)
        self._fd: int | None = os.open(self.path, os.O_WRONLY | os.O_CREAT | os.O_TRUNC, 0o666)

    def write(self, box: object, extra: tuple[str, ...] = ()) -> None:
        """One line: the box, then the ``extra`` fields (e.g. score and state), joined by the separator."""
        if self._fd is None:
            raise ValueError(f"box file {str(self.path)!r} is closed")
        fields = [format_box(np.asarray(box, dtype=np.float64).reshape(4), self.integer, self.sep), *extra]
        line = self.sep.join(fields) + "\n"
        data = line.encode("ascii")
        while data:  # a regular file takes the whole line at once; the loop only guards a short write
            data = data[os.write(self._fd, data) :]
        self.count += 1

    def close(self) -> None:
        if self._fd is not None:
            os.close(self._fd)
            self._fd = None

    def __enter__(self) -> BoxWriter:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()
