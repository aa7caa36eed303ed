"""COCO instances (2017 by default) as one-frame videos: each object annotation is a sequence.

Layout::

    <root>/annotations/instances_<split>.json
    <root>/images/<split>/000000000009.jpg     (pytracking's layout)  or
    <root>/<split>/000000000009.jpg            (the official zip's layout)

The json is read with the standard library (what pycocotools does too; it is not needed). Kept: every
annotation with ``iscrowd == 0`` whose box has width and height of at least :data:`MIN_BOX_SIDE` pixels.
pytracking/OSTrack keep every non-crowd box and let degenerate ones fail the crop checks later; the
only difference is that sub-pixel boxes are left out here. For training the annotations stay in compact
arrays (:class:`CocoTable`), not in ~860 k ``Sequence`` objects.
"""

from __future__ import annotations

import functools
import json
import logging
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from bdtrack.data.registry import CheckReport, DatasetLayoutError
from bdtrack.data.sequence import Sequence

log = logging.getLogger(__name__)

SPLITS = ("train2017", "val2017", "train2014", "val2014")
MIN_BOX_SIDE = 1.0


@dataclass
class CocoTable:
    """The kept annotations of one split.

    Attributes:
        files: Image file of each image, indexed by ``image_index``.
        image_index: (N,) index into ``files`` of each annotation.
        boxes: (N, 4) float64 (x, y, w, h) in pixels.
        ann_ids: (N,) COCO annotation ids.
        skipped_crowd / skipped_small: How many annotations were left out and why.
    """

    files: list[Path]
    image_index: np.ndarray
    boxes: np.ndarray
    ann_ids: np.ndarray
    skipped_crowd: int = 0
    skipped_small: int = 0

    def __len__(self) -> int:
        return len(self.ann_ids)

    def sequences(self) -> list[Sequence]:
        return [
            Sequence(str(int(a)), [self.files[int(i)]], b[None], dataset="coco")
            for a, i, b in zip(self.ann_ids, self.image_index, self.boxes, strict=True)
        ]


def image_dir(root: Path, split: str) -> Path:
    for folder in (root / "images" / split, root / split):
        if folder.is_dir():
            return folder
    raise DatasetLayoutError(
        f"COCO image folder for {split} not found: tried {root / 'images' / split} and {root / split}"
    )


def _read_json(path: Path) -> dict:
    if not path.is_file():
        raise DatasetLayoutError(f"COCO annotation file {str(path)!r} does not exist")
    try:
        with path.open("rb") as f:
            data = json.load(f)
    except json.JSONDecodeError as err:
        raise DatasetLayoutError(f"{path}:{err.lineno}:{err.colno}: not valid JSON ({err.msg})") from None
    if (
        not isinstance(data, dict)
        or not isinstance(data.get("images"), list)
        or not isinstance(data.get("annotations"), list)
    ):
        raise DatasetLayoutError(f"{path} is not a COCO instances file (needs lists 'images' and 'annotations')")
    return data


def load_table(root: Path, split: str = "train2017", min_side: float = MIN_BOX_SIDE) -> CocoTable:
    """Reads ``annotations/instances_<split>.json`` into a :class:`CocoTable`."""
    root = Path(root)
    split = split or "train2017"
    if split not in SPLITS:
        raise DatasetLayoutError(f"unknown COCO split {split!r}; known: {', '.join(SPLITS)}")
    path = root / "annotations" / f"instances_{split}.json"
    start = time.perf_counter()
    data = _read_json(path)
    folder = image_dir(root, split)
    index_of: dict[int, int] = {}
    files: list[Path] = []
    for k, img in enumerate(data["images"]):
        try:
            index_of[int(img["id"])] = len(files)
            files.append(folder / str(img["file_name"]))
        except (KeyError, TypeError, ValueError):
            raise DatasetLayoutError(f"{path}: images[{k}] = {img!r} lacks an integer 'id' or a 'file_name'") from None
    image_index: list[int] = []
    boxes: list[list[float]] = []
    ann_ids: list[int] = []
    crowd = small = 0
    for k, ann in enumerate(data["annotations"]):
        try:
            if ann.get("iscrowd", 0):
                crowd += 1
                continue
            box = [float(v) for v in ann["bbox"]]
            image_id = int(ann["image_id"])
            ann_id = int(ann["id"])
        except (KeyError, TypeError, ValueError, AttributeError):
            raise DatasetLayoutError(
                f"{path}: annotations[{k}] lacks an integer 'id', 'image_id' or a 4-number 'bbox'"
            ) from None
        if len(box) != 4:
            raise DatasetLayoutError(f"{path}: annotation {ann_id} has bbox {box} (not 4 numbers)")
        if image_id not in index_of:
            raise DatasetLayoutError(f"{path}: annotation {ann_id} refers to image_id {image_id}, not in 'images'")
        if not (box[2] >= min_side and box[3] >= min_side):  # also drops NaN
            small += 1
            continue
        image_index.append(index_of[image_id])
        boxes.append(box)
        ann_ids.append(ann_id)
    del data
    log.info(
        "COCO %s: %d annotations kept, %d crowd and %d under %g px skipped (%.1f s)",
        split,
        len(ann_ids),
        crowd,
        small,
        min_side,
        time.perf_counter() - start,
    )
    return CocoTable(
        files,
        np.asarray(image_index, dtype=np.int64),
        np.asarray(boxes, dtype=np.float64).reshape(-1, 4),
        np.asarray(ann_ids, dtype=np.int64),
        crowd,
        small,
    )


@functools.lru_cache(maxsize=4)
def cached_table(root: str, split: str) -> CocoTable:
    """:func:`load_table` with the default threshold, read once per process (check and training reuse it)."""
    return load_table(Path(root), split)


def load(root: Path, split: str = "train2017") -> list[Sequence]:
    return cached_table(str(root), split or "train2017").sequences()


def check(root: Path, split: str, sequences: list[Sequence], report: CheckReport) -> None:
    """Every referenced image exists; how many annotations were skipped."""
    table = cached_table(str(root), split or "train2017")
    used = sorted(set(table.image_index.tolist()))
    missing = [table.files[i] for i in used if not table.files[i].is_file()]
    for path in missing[:20]:
        report.problems.append(f"image {path} is missing")
    if len(missing) > 20:
        report.problems.append(f"... and {len(missing) - 20} more missing images")
    report.notes.append(
        f"{len(table)} annotations on {len(used)} images; skipped {table.skipped_crowd} crowd and "
        f"{table.skipped_small} with a side under {MIN_BOX_SIDE:g} px"
    )


def source(root: Path, split: str = "train2017"):
    """The kept annotations as an array-backed training source."""
    from bdtrack.data.datasets.source import ImageSource

    table = cached_table(str(root), split or "train2017")
    return ImageSource("coco", table.files, table.image_index, table.boxes, table.ann_ids)
