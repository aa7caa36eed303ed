"""Pieces every training adapter uses: frame lists by pattern, flag files, split files, shipped lists.

Real training sets are large (TrackingNet has about 14 M frames), so adapters never list frame folders
at load time: frames are named by the dataset's pattern (``%08d.jpg`` from 1, ``%d.jpg`` from 0, ...)
and the annotation file gives the length. Loading checks the first and last frame of each sequence;
``bdtrack data check`` checks every frame file.
"""

from __future__ import annotations

import re
from collections.abc import Iterator
from collections.abc import Sequence as SequenceABC
from pathlib import Path

import numpy as np

from bdtrack.data.annotations import AnnotationError, read_boxes
from bdtrack.data.registry import DatasetLayoutError

SPLITS_DIR = Path(__file__).resolve().parent.parent / "splits"
_SPLIT = re.compile(r"[,\s;]+")


class FramePattern(SequenceABC):
    """The frame paths of a sequence, computed from a pattern instead of listed.

    Behaves as a read-only list of ``Path`` (``len``, indexing, slicing, iteration), so it can stand for
    :attr:`bdtrack.data.sequence.Sequence.frames`.

    Args:
        folder: Folder of the frames.
        pattern: ``str.format`` pattern of one frame name, e.g. ``"{:08d}.jpg"``.
        count: Number of frames.
        start: Number of the first frame (1 for GOT-10k and LaSOT, 0 for TrackingNet).
    """

    def __init__(self, folder: Path, pattern: str, count: int, start: int = 1) -> None:
        self.folder = Path(folder)
        self.pattern = pattern
        self.count = int(count)
        self.start = int(start)

    def __len__(self) -> int:
        return self.count

    def __getitem__(self, index):  # type: ignore[override]
        if isinstance(index, slice):
            return [self[i] for i in range(*index.indices(self.count))]
        if index < 0:
            index += self.count
        if not 0 <= index < self.count:
            raise IndexError(f"frame {index} out of range for {self.count} frames in {self.folder}")
        return self.folder / self.pattern.format(self.start + index)

    def __iter__(self) -> Iterator[Path]:
        return (self[i] for i in range(self.count))

    def __eq__(self, other: object) -> bool:
        if isinstance(other, FramePattern):
            return (self.folder, self.pattern, self.count, self.start) == (
                other.folder,
                other.pattern,
                other.count,
                other.start,
            )
        return list(self) == other

    def __repr__(self) -> str:
        return f"FramePattern({str(self.folder)!r}, {self.pattern!r}, count={self.count}, start={self.start})"


def load_boxes(path: Path) -> np.ndarray:
    """``read_boxes`` with the error raised as a DatasetLayoutError (same file:line message)."""
    try:
        return read_boxes(path)
    except AnnotationError as err:
        raise DatasetLayoutError(str(err)) from None


def read_flags(path: Path, expected: int, boxes_file: Path | None = None) -> np.ndarray:
    """Integers from a label file: one per line (GOT-10k) or comma-separated on one line (LaSOT).

    Args:
        path: The label file.
        expected: Number of values it must hold (the annotation's rows).
        boxes_file: The annotation file, named in the error when the lengths differ.

    Raises:
        DatasetLayoutError: the file is missing, a value is not an integer (with file:line), or the
            count differs from ``expected``.
    """
    if not path.is_file():
        raise DatasetLayoutError(f"label file {str(path)!r} does not exist")
    values: list[int] = []
    with path.open(encoding="utf-8", errors="replace") as f:
        for lineno, line in enumerate(f, 1):
            for part in _SPLIT.split(line.strip()):
                if not part:
                    continue
                try:
                    values.append(int(float(part)))
                except ValueError:
                    raise DatasetLayoutError(f"{path}:{lineno}: {part!r} is not an integer flag") from None
    if len(values) != expected:
        against = f" ({boxes_file.name} has {expected} rows)" if boxes_file is not None else ""
        raise DatasetLayoutError(f"{path} has {len(values)} values, expected {expected}{against}")
    return np.asarray(values, dtype=np.int64)


def read_name_list(path: Path) -> list[str]:
    """Non-empty stripped lines of a text file (sequence names or indices)."""
    if not path.is_file():
        raise DatasetLayoutError(f"list file {str(path)!r} does not exist")
    with path.open(encoding="utf-8", errors="replace") as f:
        return [line.strip() for line in f if line.strip()]


def shipped_split(name: str) -> Path:
    """A split list shipped in ``bdtrack/data/splits``."""
    path = SPLITS_DIR / name
    if not path.is_file():
        raise DatasetLayoutError(f"shipped split file {str(path)!r} is missing from the package installation")
    return path


def split_file(split: str) -> Path | None:
    """``split`` as a user-supplied list file when it looks like a path (a separator or a suffix such as
    ``.txt``); ``None`` for split names like ``vottrain`` or ``TRAIN_0-11``."""
    if "/" in split or "\\" in split or Path(split).suffix:
        path = Path(split).expanduser()
        if not path.is_file():
            raise DatasetLayoutError(f"split file {str(path)!r} does not exist")
        return path
    return None


def check_first_last(folder: Path, frames: FramePattern, sequence: str) -> None:
    """Cheap layout check at load time: the first and last frame named by the annotation exist."""
    for index in (0, len(frames) - 1):
        if not frames[index].is_file():
            raise DatasetLayoutError(
                f"sequence {sequence}: frame {frames[index].name} (number {index + 1} of {len(frames)}, the "
                f"annotation's length) is missing in {folder}"
            )


def unknown_split(dataset: str, split: str, known: tuple[str, ...]) -> DatasetLayoutError:
    return DatasetLayoutError(
        f"unknown {dataset} split {split!r}; known: {', '.join(known)}, or a path to a list file (with a / or a suffix)"
    )
