"""LaSOT, with its 1120-sequence train list and 280-sequence test list shipped in the package.

Layout, as published::

    <root>/<class>/<class>-<n>/img/00000001.jpg ...    8 digits, from 1
                              groundtruth.txt          x,y,w,h per frame (comma)
                              full_occlusion.txt       one comma-separated 0/1 line, 1 = fully occluded
                              out_of_view.txt          one comma-separated 0/1 line, 1 = out of view

A listed sequence may also sit without its class level (``<root>/<class>-<n>/``). A frame is visible when
it is neither fully occluded nor out of view and its box has positive width and height (as pytracking's
LaSOT loader). Splits: ``train`` (1120), ``test`` (the tree's own ``testing_set.txt`` when it has one,
else the shipped 280), ``all`` (every ``<class>/<class>-<n>`` found under the root) or a path to a file
of sequence names (``airplane-1``, one per line).

One loader for both views, training (``lasot``) and evaluation (``lasot_test``, registered by
:mod:`bdtrack.data.benchmarks.lasot`), with one rule: every sequence of the split must be present,
else loading stops naming the missing ones. A benchmark scored on part of its list would read as the full
benchmark, and a training mixture would silently lose a part; ``split: all`` or a list file is the explicit
way to use part of a tree.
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


def test_list(root: Path | None = None) -> list[str]:
    """The test sequence names: ``<root>/testing_set.txt`` when the tree has one, else the shipped 280."""
    own = Path(root) / "testing_set.txt" if root is not None else None
    return read_name_list(own if own is not None and own.is_file() else shipped_split("lasot_test.txt"))


def _names(root: Path, split: str) -> list[str]:
    path = split_file(split)
    if path is not None:
        return read_name_list(path)
    if split == "train":
        return read_name_list(shipped_split("lasot_train.txt"))
    if split == "test":
        return test_list(root)
    if split == "all":
        found = [
            p.parent.name for p in root.glob("*/*/groundtruth.txt") if p.parent.parent.name == class_of(p.parent.name)
        ]
        if not found:
            raise DatasetLayoutError(f"no LaSOT sequence (<class>/<class>-<n>/groundtruth.txt) under {root}")
        return sorted(found, key=natural_key)
    raise unknown_split("LaSOT", split, SPLITS)


def sequence_dir(root: Path, name: str) -> Path | None:
    """``<root>/<class>/<name>``, else ``<root>/<name>``: the first that is a folder (None: neither)."""
    for path in (root / class_of(name) / name, root / name):
        if path.is_dir():
            return path
    return None


def load_sequence(seq_dir: Path, name: str, dataset: str = "lasot") -> Sequence:
    gt = seq_dir / "groundtruth.txt"
    boxes = load_boxes(gt)
    if len(boxes) == 0:
        raise DatasetLayoutError(f"{gt} has no boxes")
    occluded = read_flags(seq_dir / "full_occlusion.txt", len(boxes), gt)
    out_of_view = read_flags(seq_dir / "out_of_view.txt", len(boxes), gt)
    frames = FramePattern(seq_dir / "img", "{:08d}.jpg", len(boxes), start=1)
    check_first_last(seq_dir / "img", frames, name)
    visible = (occluded == 0) & (out_of_view == 0)
    return Sequence(name, frames, boxes, visible=visible, dataset=dataset)  # type: ignore[arg-type]


def load(root: Path, split: str = "train", dataset: str = "lasot") -> list[Sequence]:
    """The sequences of ``split``; every listed sequence must be present (module docstring).

    Args:
        root: The LaSOT root.
        split: See the module docstring.
        dataset: The name the sequences carry (``lasot``, or ``lasot_test`` for the benchmark).
    """
    root = Path(root)
    split = split or "train"
    names = _names(root, split)
    folders = {n: sequence_dir(root, n) for n in names}
    missing = [n for n, path in folders.items() if path is None]
    if missing:
        shown = ", ".join(missing[:5]) + (", ..." if len(missing) > 5 else "")
        raise DatasetLayoutError(
            f"{dataset}: {len(missing)} of the {len(names)} LaSOT {split!r} sequences are missing under {root} "
            f"({shown}); expected <root>/<class>/<class>-<n>/. To use what is there, pass split all or a list "
            "file (bdtrack eval --split)"
        )
    return load_each(names, lambda n: load_sequence(folders[n], n, dataset))  # type: ignore[arg-type]


def check(root: Path, split: str, sequences: list[Sequence], report: CheckReport) -> None:
    classes = {class_of(s.name) for s in sequences}
    report.notes.append(f"{len(sequences)} sequences in {len(classes)} classes")
    hidden = sum(int((~s.visible).sum()) for s in sequences)  # type: ignore[operator]
    report.notes.append(f"{hidden} frames are fully occluded, out of view or have no valid box (not sampled)")
