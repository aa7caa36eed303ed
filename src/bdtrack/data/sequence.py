"""One video with its boxes: the common currency of training datasets and benchmarks."""

from __future__ import annotations

import re
from dataclasses import dataclass, field
from pathlib import Path, PurePosixPath, PureWindowsPath

import cv2
import numpy as np


class FrameReadError(OSError):
    """A frame file that is missing or cannot be decoded; the message names the file and the sequence."""


def read_frame(path: str | Path, sequence: str = "") -> np.ndarray:
    """Reads an image as BGR uint8, or raises FrameReadError naming it (also for a truncated JPEG, which
    OpenCV decodes with its missing part grey)."""
    path = Path(path)
    image = cv2.imread(str(path), cv2.IMREAD_COLOR)
    where = f" in sequence {sequence}" if sequence else ""
    if image is None:
        state = "does not exist" if not path.exists() else "cannot be decoded"
        raise FrameReadError(f"frame {path.name}{where} {state} ({path})")
    if truncated_jpeg(path):
        raise FrameReadError(
            f"frame {path.name}{where} is a truncated JPEG: its image data has no end-of-image marker, and "
            f"the missing part would decode grey ({path})"
        )
    return image


# A marker inside entropy-coded data: FF then anything but 00 (a stuffed data byte), FF (fill) or RST0-7.
_SCAN_MARKER = re.compile(rb"\xff[^\x00\xff\xd0-\xd7]")
_STANDALONE = {0x01, *range(0xD0, 0xD8)}  # markers without a length field


def truncated_jpeg(path: str | Path) -> bool:
    """A JPEG file that ends before its end-of-image marker (a cut-off download or copy), which OpenCV
    decodes without an error, its missing part grey.

    Walks the marker segments by their lengths and each scan's entropy-coded data up to the next marker
    (a data ``FF`` is always followed by ``00``), so markers inside an EXIF thumbnail do not count and
    data after the end marker (a camera's trailer) is allowed. Files that are not JPEG are False.
    """
    data = Path(path).read_bytes()
    if data[:2] != b"\xff\xd8":
        return False
    pos, size = 2, len(data)
    while pos < size:
        if data[pos] != 0xFF:
            return False  # not a marker where one must be: a damaged file that the decoder judges
        while pos < size and data[pos] == 0xFF:  # fill bytes before a marker
            pos += 1
        if pos >= size:
            return True
        marker = data[pos]
        pos += 1
        if marker == 0xD9:
            return False  # end of image
        if marker in _STANDALONE:
            continue
        if pos + 2 > size:
            return True
        pos += int.from_bytes(data[pos : pos + 2], "big")
        if marker == 0xDA:  # start of scan: entropy-coded data up to the next marker
            found = _SCAN_MARKER.search(data, pos)
            if found is None:
                return True
            pos = found.start()
    return True


@dataclass
class Sequence:
    """A sequence of frames with one (x, y, w, h) box per frame.

    Attributes:
        name: Sequence name as the dataset spells it.
        frames: Frame files in order.
        boxes: (N, 4) float64 boxes; rows are NaN where the dataset marks the target absent.
        visible: (N,) bool: the box is valid (finite, w > 0, h > 0) and not flagged absent.
        attributes: Per-sequence attribute flags by short name (``FM``, ``CM``, ...).
        dataset: The dataset it comes from.
        invalid_rows: How many rows of the annotation were NaN or non-positive.
    """

    name: str
    frames: list[Path]
    boxes: np.ndarray
    visible: np.ndarray | None = None
    attributes: dict[str, bool] = field(default_factory=dict)
    dataset: str = ""
    invalid_rows: int = 0

    def __post_init__(self) -> None:
        self.boxes = np.asarray(self.boxes, dtype=np.float64).reshape(-1, 4)
        valid = valid_boxes(self.boxes)
        self.visible = valid if self.visible is None else (np.asarray(self.visible, bool) & valid)
        self.invalid_rows = int((~valid).sum())

    def __len__(self) -> int:
        return len(self.frames)

    def frame(self, index: int) -> np.ndarray:
        """Frame ``index`` (0-based) as BGR uint8."""
        return read_frame(self.frames[index], self.name)


def escapes(name: str) -> bool:
    """A sequence name that, joined to a folder, would leave it: empty, absolute, or with a ``..`` part."""
    posix = PurePosixPath(name.replace("\\", "/"))
    return not name.strip() or posix.is_absolute() or bool(PureWindowsPath(name).drive) or ".." in posix.parts


def length_mismatch(name: str, frames: int, rows: int) -> str:
    """The one message for a sequence whose frame count differs from its annotation rows (``data check``,
    training and evaluation all refuse it; docs/data.md)."""
    return (
        f"sequence {name}: {frames} frames but {rows} annotation rows; they must match one to one "
        "(annotate every frame, or move the unannotated frames out)"
    )


def valid_boxes(boxes: np.ndarray) -> np.ndarray:
    """Rows that are finite with positive width and height."""
    boxes = np.asarray(boxes, dtype=np.float64).reshape(-1, 4)
    with np.errstate(invalid="ignore"):
        return np.isfinite(boxes).all(axis=1) & (boxes[:, 2] > 0) & (boxes[:, 3] > 0)
