"""GOT-10k validation and test splits (Huang et al., TPAMI 2019), 180 sequences each.

Layout: ``<root>/{val,test}/list.txt``, ``<root>/<split>/<seq>/00000001.jpg`` (8 digits),
``groundtruth.txt`` (comma; the test split has only the first line), ``absence.label`` (one 0/1 per
frame). Root is the GOT-10k folder or the split folder itself. Frames flagged absent are not visible.
Test sequences get NaN ground truth after frame 1: they run, and the server scores them.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from bdtrack.data.annotations import read_boxes
from bdtrack.data.benchmarks.common import check_count, list_frames, make_sequence, read_column
from bdtrack.data.registry import CheckReport, DatasetLayoutError, DatasetSpec, load_each
from bdtrack.data.sequence import Sequence


def _split_dir(root: Path, split: str) -> Path:
    for path in (root / split, root):
        if (path / "list.txt").is_file():
            return path
    raise DatasetLayoutError(
        f"got10k_{split}: neither {str(root / split / 'list.txt')!r} nor {str(root / 'list.txt')!r} exists"
    )


def _load(root: Path, split: str) -> list[Sequence]:
    dataset = f"got10k_{split}"
    base = _split_dir(Path(root), split)
    names = [n.strip() for n in (base / "list.txt").read_text().splitlines() if n.strip()]

    def one(name: str) -> Sequence:
        folder = base / name
        if not (folder / "groundtruth.txt").is_file():
            raise DatasetLayoutError(f"{dataset}: {str(folder / 'groundtruth.txt')!r} (listed in list.txt) is missing")
        frames = list_frames(folder)
        boxes = read_boxes(folder / "groundtruth.txt")
        if len(boxes) == 1 and len(frames) > 1:
            boxes = np.vstack([boxes, np.full((len(frames) - 1, 4), np.nan)])
        visible = None
        absence = folder / "absence.label"
        if absence.is_file():
            flags = read_column(absence, dataset)
            if len(flags) == len(boxes):
                visible = flags == 0
        return make_sequence(name, frames, boxes, dataset, visible=visible)

    return load_each(names, one)


def load_got10k_val(root: Path, split: str = "val") -> list[Sequence]:
    return _load(root, "val")


def load_got10k_test(root: Path, split: str = "test") -> list[Sequence]:
    return _load(root, "test")


def _check(root: Path, split: str, sequences: list[Sequence], report: CheckReport) -> None:
    check_count(report, sequences, 180, "GOT-10k " + (split or "val"))
    withheld = sum(1 for s in sequences if len(s.boxes) > 1 and np.isnan(s.boxes[1:]).all())
    if withheld:
        report.notes.append(
            f"{withheld} sequences have only the first box (ground truth withheld; "
            "the NaN rows after it are counted as invalid rows)"
        )


SPECS = (
    DatasetSpec("got10k_val", load_got10k_val, "GOT-10k", ("val",), _check, "GOT-10k validation split (180)"),
    DatasetSpec(
        "got10k_test",
        load_got10k_test,
        "GOT-10k",
        ("test",),
        _check,
        "GOT-10k test split (180; first box only, scored by the server)",
    ),
)
