"""GOT-10k (Huang et al., TPAMI 2019): one reader of the published folders, with a training and an
evaluation view. The vot-train and vot-val splits of pytracking ship in the package.

Layout, as published::

    <root>/train/list.txt                      one sequence folder name per line (9335)
    <root>/train/GOT-10k_Train_000001/00000001.jpg ...   8 digits, from 1
                                     groundtruth.txt       x,y,w,h per frame
                                     absence.label         1 = target absent, one per line
                                     cover.label           visible ratio bin 0..8, one per line
    <root>/val/list.txt, <root>/val/GOT-10k_Val_000001/...   (same, 180 sequences)
    <root>/test/list.txt, <root>/test/GOT-10k_Test_000001/... (180; groundtruth.txt holds the first box
                                                               only, no label files)

One rule for which frames count, in both views: a frame is visible when it is not marked absent, its
cover bin is above 0 and its box has positive width and height. That is pytracking's rule for training
and the official toolkit's for scoring (it drops frames whose ``cover.label`` is 0). The label files are
read by :func:`read_labels`, one value per box row or an error naming the file.

* Training (``got10k``, :func:`load`): splits ``vottrain`` (7086 sequences, indices into
  ``train/list.txt``), ``votval`` (1249), ``train`` (all of train), ``val`` (the official 180), or a path
  to a file of indices into ``train/list.txt`` or of sequence folder names. ``absence.label`` and
  ``cover.label`` must be there. Frames are named by the pattern, never listed (9335 folders), and the
  first and last are checked at load time. The root is the folder that holds ``train/``.
* Evaluation (``got10k_val``, ``got10k_test``, :func:`load_benchmark`, registered by
  :mod:`bdtrack.data.benchmarks.got10k`): every sequence of ``<split>/list.txt``; the root is the GOT-10k
  folder or the split folder itself. Frames are listed from the folder, which gives the length of a
  test sequence: its rows after the first box are NaN (it runs, and the server scores it). The label
  files are optional (the test split has none); without them only the boxes decide.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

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
from bdtrack.data.frames import list_images, number_order
from bdtrack.data.registry import CheckReport, DatasetLayoutError, load_each
from bdtrack.data.sequence import Sequence

SPLITS = ("vottrain", "votval", "train", "val")
BENCHMARK_SPLITS = ("val", "test")
FULL_TRAIN_SIZE = 9335
_SHIPPED = {"vottrain": "got10k_vottrain.txt", "votval": "got10k_votval.txt"}
LABEL_FILES = ("absence.label", "cover.label")


def read_labels(seq_dir: Path, rows: int, boxes_file: Path, required: bool) -> np.ndarray | None:
    """The visibility the label files give: ``absence == 0`` and ``cover > 0``.

    Args:
        seq_dir: The sequence folder.
        rows: Rows of its ``groundtruth.txt``; each label file holds one value per row.
        boxes_file: That file, named when a label file's length differs.
        required: Raise when a label file is missing (training); else a missing file says nothing, and
            None comes back when both are missing.
    """
    visible = None
    for name in LABEL_FILES:
        path = seq_dir / name
        if not required and not path.is_file():
            continue
        flags = read_flags(path, rows, boxes_file)
        shown = flags == 0 if name == "absence.label" else flags > 0
        visible = shown if visible is None else visible & shown
    return visible


def _boxes(seq_dir: Path, name: str, listed_in: Path) -> tuple[Path, np.ndarray]:
    gt = seq_dir / "groundtruth.txt"
    if not seq_dir.is_dir():
        raise DatasetLayoutError(f"GOT-10k sequence folder {str(seq_dir)!r} (listed in {listed_in}) is missing")
    if not gt.is_file():
        raise DatasetLayoutError(f"GOT-10k sequence {name}: {str(gt)!r} (listed in {listed_in}) is missing")
    boxes = load_boxes(gt)
    if len(boxes) == 0:
        raise DatasetLayoutError(f"{gt} has no boxes")
    return gt, boxes


# ---------------------------------------------------------------------------------------------- training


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
    """One sequence in the training view (module docstring)."""
    seq_dir = folder / name
    gt, boxes = _boxes(seq_dir, name, folder / "list.txt")
    visible = read_labels(seq_dir, len(boxes), gt, required=True)
    frames = FramePattern(seq_dir, "{:08d}.jpg", len(boxes), start=1)
    check_first_last(seq_dir, frames, name)
    return Sequence(name, frames, boxes, visible=visible, dataset="got10k")  # type: ignore[arg-type]


def load(root: Path, split: str = "vottrain") -> list[Sequence]:
    """The sequences of ``split`` under the GOT-10k root, in the training view."""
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


# ---------------------------------------------------------------------------------------------- evaluation


def _benchmark_dir(root: Path, split: str) -> Path:
    for path in (root / split, root):
        if (path / "list.txt").is_file():
            return path
    raise DatasetLayoutError(
        f"got10k_{split}: neither {str(root / split / 'list.txt')!r} nor {str(root / 'list.txt')!r} exists"
    )


def load_benchmark_sequence(folder: Path, name: str, dataset: str) -> Sequence:
    """One sequence in the evaluation view (module docstring)."""
    seq_dir = folder / name
    gt, boxes = _boxes(seq_dir, name, folder / "list.txt")
    # Frame-number order, as every benchmark loader lists a folder; [] when it is missing, so that the
    # check and the runner report the sequence.
    frames = list_images(seq_dir, order=number_order, missing_ok=True)
    if len(boxes) == 1 and len(frames) > 1:  # the test split: the first box, the rest withheld
        boxes = np.vstack([boxes, np.full((len(frames) - 1, 4), np.nan)])
    visible = read_labels(seq_dir, len(boxes), gt, required=False)
    return Sequence(name, frames[: len(boxes)], boxes, visible=visible, dataset=dataset)


def load_benchmark(root: Path, split: str) -> list[Sequence]:
    """Every sequence of ``<split>/list.txt`` (``val`` or ``test``), in the evaluation view; the sequences
    carry the benchmark's name, ``got10k_<split>``."""
    if split not in BENCHMARK_SPLITS:
        raise DatasetLayoutError(f"GOT-10k benchmark split {split!r}: known {', '.join(BENCHMARK_SPLITS)}")
    base = _benchmark_dir(Path(root), split)
    names = read_name_list(base / "list.txt")
    return load_each(names, lambda name: load_benchmark_sequence(base, name, f"got10k_{split}"))
