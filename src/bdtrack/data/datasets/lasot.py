"""LaSOT, with its 1120-sequence train list (and the 280-sequence test list) shipped in the package.

Layout, as published::

    <root>/<class>/<class>-<n>/img/00000001.jpg ...    8 digits, from 1
                              groundtruth.txt          x,y,w,h per frame (comma)
                              full_occlusion.txt       one comma-separated 0/1 line, 1 = fully occluded
                              out_of_view.txt          one comma-separated 0/1 line, 1 = out of view

A frame is visible when it is neither fully occluded nor out of view and its box has positive width and
height (as pytracking's LaSOT loader). Splits: ``train`` (1120), ``test`` (280), ``all`` (every sequence
found under the root) or a path to a file of sequence names (``airplane-1``, one per line).
"""

from __future__ import annotations

from pathlib import Path

from bdtrack.data.datasets.common import (
    FramePattern,
    check_first_last,
    load_boxes,
    read_flags,
    read_name_list,
    shipped_split,
    split_file,
    unknown_split,
)
from bdtrack.data.frames import natural_key
from bdtrack.data.registry import CheckReport, DatasetLayoutError, load_each
from bdtrack.data.sequence import Sequence

SPLITS = ("train", "test", "all")


def class_of(name: str) -> str:
    """``airplane-10`` → ``airplane``."""
    return name.rsplit("-", 1)[0]


def _names(root: Path, split: str) -> list[str]:
    path = split_file(split)
    if path is not None:
        return read_name_list(path)
    if split in ("train", "test"):
        return read_name_list(shipped_split(f"lasot_{split}.txt"))
    if split == "all":
        found = [
            p.parent.name for p in root.glob("*/*/groundtruth.txt") if p.parent.parent.name == class_of(p.parent.name)
        ]
        if not found:
            raise DatasetLayoutError(f"no LaSOT sequence (<class>/<class>-<n>/groundtruth.txt) under {root}")
        return sorted(found, key=natural_key)
    raise unknown_split("LaSOT", split, SPLITS)


def load_sequence(root: Path, name: str) -> Sequence:
    seq_dir = root / class_of(name) / name
    gt = seq_dir / "groundtruth.txt"
    boxes = load_boxes(gt)
    if len(boxes) == 0:
        raise DatasetLayoutError(f"{gt} has no boxes")
    occluded = read_flags(seq_dir / "full_occlusion.txt", len(boxes), gt)
    out_of_view = read_flags(seq_dir / "out_of_view.txt", len(boxes), gt)
    frames = FramePattern(seq_dir / "img", "{:08d}.jpg", len(boxes), start=1)
    check_first_last(seq_dir / "img", frames, name)
    visible = (occluded == 0) & (out_of_view == 0)
    return Sequence(name, frames, boxes, visible=visible, dataset="lasot")  # type: ignore[arg-type]


def load(root: Path, split: str = "train") -> list[Sequence]:
    """The sequences of ``split``; every listed sequence must be present."""
    root = Path(root)
    names = _names(root, split or "train")
    missing = [n for n in names if not (root / class_of(n) / n).is_dir()]
    if missing:
        shown = ", ".join(missing[:5]) + (", ..." if len(missing) > 5 else "")
        raise DatasetLayoutError(
            f"{len(missing)} of the {len(names)} LaSOT {split!r} sequences are missing under {root} ({shown}); "
            f"expected <root>/<class>/<class>-<n>/. To train on what is there, pass split: all or a list file"
        )
    return load_each(names, lambda n: load_sequence(root, n))


def check(root: Path, split: str, sequences: list[Sequence], report: CheckReport) -> None:
    classes = {class_of(s.name) for s in sequences}
    report.notes.append(f"{len(sequences)} sequences in {len(classes)} classes")
    hidden = sum(int((~s.visible).sum()) for s in sequences)  # type: ignore[operator]
    report.notes.append(f"{hidden} frames are fully occluded, out of view or have no valid box (not sampled)")
