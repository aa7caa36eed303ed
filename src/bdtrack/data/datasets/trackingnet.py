"""TrackingNet training chunks TRAIN_0 … TRAIN_11.

Layout, as published::

    <root>/TRAIN_<k>/anno/<video>.txt            x,y,w,h per frame (comma)
    <root>/TRAIN_<k>/frames/<video>/0.jpg ...    0-based, no zero padding

TrackingNet has no absence flags; a frame is visible when its box has positive width and height (as
pytracking's loader). Splits name chunks: ``TRAIN_0-11`` (default, the paper's), ``TRAIN_4``,
``TRAIN_0-3``, ``TRAIN_0,TRAIN_5``; or a path to a file of ``TRAIN_<k>/<video>`` lines. ``TEST`` has
first-frame boxes only and is refused.
"""

from __future__ import annotations

import re
from pathlib import Path

from bdtrack.data.datasets.common import (
    FramePattern,
    check_first_last,
    load_boxes,
    read_name_list,
    split_file,
)
from bdtrack.data.frames import natural_key
from bdtrack.data.registry import CheckReport, DatasetLayoutError
from bdtrack.data.sequence import Sequence

SPLITS = ("TRAIN_0-11",)
NUM_CHUNKS = 12
_RANGE = re.compile(r"^TRAIN_(\d+)(?:-(\d+))?$")


def parse_chunks(split: str) -> list[int]:
    """``TRAIN_0-11`` → [0..11]; ``TRAIN_0,TRAIN_5`` → [0, 5]."""
    chunks: list[int] = []
    for part in (p.strip() for p in split.split(",")):
        if part.upper() == "TEST":
            raise DatasetLayoutError("TrackingNet TEST has only first-frame boxes and cannot be used for training")
        m = _RANGE.match(part)
        if not m:
            raise DatasetLayoutError(
                f"TrackingNet split part {part!r} is not TRAIN_<k> or TRAIN_<a>-<b> (in split {split!r})"
            )
        lo = int(m.group(1))
        hi = int(m.group(2)) if m.group(2) is not None else lo
        if not 0 <= lo <= hi < NUM_CHUNKS:
            raise DatasetLayoutError(f"TrackingNet chunks {part!r} outside TRAIN_0..TRAIN_{NUM_CHUNKS - 1}")
        chunks.extend(k for k in range(lo, hi + 1) if k not in chunks)
    return chunks


def _entries(root: Path, split: str) -> list[tuple[str, str]]:
    """(chunk folder, video) pairs."""
    path = split_file(split)
    if path is not None:
        out = []
        for lineno, line in enumerate(read_name_list(path), 1):
            if "/" not in line:
                raise DatasetLayoutError(f"{path}:{lineno}: {line!r} is not TRAIN_<k>/<video>")
            chunk, video = line.split("/", 1)
            out.append((chunk, video))
        return out
    out = []
    for k in parse_chunks(split):
        anno = root / f"TRAIN_{k}" / "anno"
        if not anno.is_dir():
            raise DatasetLayoutError(
                f"TrackingNet chunk folder {str(anno)!r} does not exist; download the chunk or name the ones "
                f"you have in the split (e.g. TRAIN_0-3)"
            )
        videos = sorted((p.stem for p in anno.iterdir() if p.suffix == ".txt"), key=natural_key)
        if not videos:
            raise DatasetLayoutError(f"{anno} holds no <video>.txt annotation")
        out.extend((f"TRAIN_{k}", v) for v in videos)
    return out


def load_sequence(root: Path, chunk: str, video: str) -> Sequence:
    gt = root / chunk / "anno" / f"{video}.txt"
    boxes = load_boxes(gt)
    if len(boxes) == 0:
        raise DatasetLayoutError(f"{gt} has no boxes")
    folder = root / chunk / "frames" / video
    frames = FramePattern(folder, "{:d}.jpg", len(boxes), start=0)
    check_first_last(folder, frames, video)
    return Sequence(video, frames, boxes, dataset="trackingnet")  # type: ignore[arg-type]


def load(root: Path, split: str = "TRAIN_0-11") -> list[Sequence]:
    root = Path(root)
    return [load_sequence(root, chunk, video) for chunk, video in _entries(root, split or "TRAIN_0-11")]


def check(root: Path, split: str, sequences: list[Sequence], report: CheckReport) -> None:
    invalid = sum(s.invalid_rows for s in sequences)
    report.notes.append(f"{invalid} rows have no positive-area box (not sampled)")
