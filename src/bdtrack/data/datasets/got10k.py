"""GOT-10k (train / val), with the vot-train and vot-val splits of pytracking shipped in the package.

Layout, as published::

    <root>/train/list.txt                      one sequence folder name per line (9335)
    <root>/train/GOT-10k_Train_000001/00000001.jpg ...   8 digits, from 1
                                     groundtruth.txt       x,y,w,h per frame
                                     absence.label         1 = target absent, one per line
                                     cover.label           visible ratio bin 0..8, one per line
    <root>/val/list.txt, <root>/val/GOT-10k_Val_000001/...   (same, 180 sequences)

A frame is visible when it is not marked absent, its cover bin is above 0 and its box has positive
width and height (as pytracking's GOT-10k loader). Splits: ``vottrain`` (7086 sequences, indices into
``train/list.txt``), ``votval`` (1249), ``train`` (all of train), ``val`` (the official 180), or a path
to a file of indices into ``train/list.txt`` or of sequence folder names.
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
from bdtrack.data.registry import CheckReport, DatasetLayoutError, load_each
from bdtrack.data.sequence import Sequence

SPLITS = ("vottrain", "votval", "train", "val")
FULL_TRAIN_SIZE = 9335
_SHIPPED = {"vottrain": "got10k_vottrain.txt", "votval": "got10k_votval.txt"}


def _subset_dir(root: Path, subset: str) -> Path:
    folder = root / subset
    if not (folder / "list.txt").is_file():
        hint = ""
        if (root / "list.txt").is_file():
            hint = f"; {root} holds a list.txt itself: pass its parent, the folder that contains train/ and val/"
        raise DatasetLayoutError(f"GOT-10k {subset} list {str(folder / 'list.txt')!r} does not exist{hint}")
    return folder


def _select(root: Path, split: str) -> list[tuple[Path, str]]:
    """(folder, sequence name) pairs of the split, in the split's order."""
    path = split_file(split)
    if path is None and split not in SPLITS:
        raise unknown_split("GOT-10k", split, SPLITS)
    if split == "val":
        folder = _subset_dir(root, "val")
        return [(folder, name) for name in read_name_list(folder / "list.txt")]
    train = _subset_dir(root, "train")
    names = read_name_list(train / "list.txt")
    if split == "train":
        return [(train, name) for name in names]
    entries = read_name_list(path if path is not None else shipped_split(_SHIPPED[split]))
    source = path if path is not None else f"the shipped {split} split"
    if all(e.isdigit() for e in entries):
        indices = [int(e) for e in entries]
        if indices and max(indices) >= len(names):
            raise DatasetLayoutError(
                f"{source} refers to sequence index {max(indices)} but {train / 'list.txt'} has only "
                f"{len(names)} lines (the full GOT-10k train list has {FULL_TRAIN_SIZE})"
            )
        return [(train, names[i]) for i in indices]
    val = root / "val"
    return [(val if e.startswith("GOT-10k_Val") else train, e) for e in entries]


def load_sequence(folder: Path, name: str) -> Sequence:
    seq_dir = folder / name
    if not seq_dir.is_dir():
        raise DatasetLayoutError(
            f"GOT-10k sequence folder {str(seq_dir)!r} (listed in {folder / 'list.txt'}) is missing"
        )
    gt = seq_dir / "groundtruth.txt"
    boxes = load_boxes(gt)
    if len(boxes) == 0:
        raise DatasetLayoutError(f"{gt} has no boxes")
    absent = read_flags(seq_dir / "absence.label", len(boxes), gt)
    cover = read_flags(seq_dir / "cover.label", len(boxes), gt)
    frames = FramePattern(seq_dir, "{:08d}.jpg", len(boxes), start=1)
    check_first_last(seq_dir, frames, name)
    return Sequence(name, frames, boxes, visible=(absent == 0) & (cover > 0), dataset="got10k")  # type: ignore[arg-type]


def load(root: Path, split: str = "vottrain") -> list[Sequence]:
    """The sequences of ``split`` under the GOT-10k root."""
    return load_each(_select(Path(root), split or "vottrain"), lambda entry: load_sequence(*entry))


def check(root: Path, split: str, sequences: list[Sequence], report: CheckReport) -> None:
    """The size of the train list and how many frames are hidden (frame files: the generic check)."""
    train_list = Path(root) / "train" / "list.txt"
    if train_list.is_file():
        n = len(read_name_list(train_list))
        if n != FULL_TRAIN_SIZE:
            report.notes.append(f"{train_list} lists {n} sequences; the full GOT-10k train set has {FULL_TRAIN_SIZE}")
    hidden = sum(int((~s.visible).sum()) for s in sequences)  # type: ignore[operator]
    report.notes.append(f"{hidden} frames are absent, fully covered or have no valid box (not sampled)")
