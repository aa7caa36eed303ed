"""A generic layout for your own videos: one folder per sequence with frames and ``groundtruth.txt``.

Layout (also in ``docs/data.md``)::

    <root>/<sequence>/groundtruth.txt    one x,y,w,h per frame (commas, tabs or spaces), top-left corner,
                                         pixels; NaN or a zero/negative width or height = target absent
                                         (``groundtruth_rect.txt`` is accepted too, as OTB names it)
    <root>/<sequence>/img/*.jpg          the frames (.jpg, .jpeg, .png, .bmp), in natural order
                                         (frame2 before frame10); or directly in <root>/<sequence>/
    <root>/<sequence>/absence.label      optional: one 0/1 per frame, 1 = target absent
    <root>/<sequence>/attributes.txt     optional: ``NAME 0|1`` lines (or ``NAME,1``), per-attribute scores

Split: empty (every sequence folder that holds a ``groundtruth.txt``) or a path to a file of sequence
names. This one implementation serves both registries under the name ``folder``, so one tree serves
for training and for evaluation:

* training (:func:`load`): the number of frames must equal the number of annotation rows;
* evaluation and ``bdtrack data check`` (:func:`load_benchmark`, registered by
  :mod:`bdtrack.data.benchmarks.folder`): the frames are kept as they are, so that the check
  reports a sequence whose frame count differs from its rows and the runner fails it, instead of the
  whole tree failing to load. Nothing is dropped: the rule is the training one, one row per frame.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from bdtrack.data.datasets.common import load_boxes, read_flags, read_name_list, split_file
from bdtrack.data.frames import list_images, natural_key
from bdtrack.data.registry import CheckReport, DatasetLayoutError, load_each
from bdtrack.data.sequence import Sequence, escapes, length_mismatch

ANNOTATION_NAMES = ("groundtruth.txt", "groundtruth_rect.txt")


def frame_dir(seq_dir: Path) -> Path:
    return seq_dir / "img" if (seq_dir / "img").is_dir() else seq_dir


def annotation_file(seq_dir: Path) -> Path | None:
    for name in ANNOTATION_NAMES:
        if (seq_dir / name).is_file():
            return seq_dir / name
    return None


def read_named_flags(path: Path) -> dict[str, bool]:
    """``NAME 0|1`` per line (commas allowed), as ``{NAME: flag}``."""
    flags: dict[str, bool] = {}
    for lineno, line in enumerate(path.read_text(encoding="utf-8", errors="replace").splitlines(), 1):
        parts = line.replace(",", " ").split()
        if not parts:
            continue
        if len(parts) != 2 or parts[1] not in ("0", "1"):
            raise DatasetLayoutError(f"{path}:{lineno}: {line.strip()!r} is not 'NAME 0|1'")
        flags[parts[0]] = parts[1] == "1"
    return flags


def load_sequence(
    seq_dir: Path, dataset: str = "folder", exact_length: bool = True, name: str | None = None
) -> Sequence:
    """One sequence folder.

    Args:
        seq_dir: The folder.
        dataset: Dataset name recorded in the sequence.
        name: Sequence name (default: the folder's name); a split file's ``day/s1`` keeps its path, so
            that ``day/s1`` and ``night/s1`` get their own result files.
        exact_length: Raise when the frame count differs from the annotation's rows (training); else
            keep every frame, so that ``data check`` and the runner report the sequence (evaluation).
    """
    gt = annotation_file(seq_dir)
    if gt is None:
        raise DatasetLayoutError(f"sequence folder {seq_dir} has no groundtruth.txt")
    boxes = load_boxes(gt)
    frames = list_images(frame_dir(seq_dir))
    if exact_length and len(frames) != len(boxes):
        where = f"frames in {frame_dir(seq_dir)}, rows in {gt}"
        raise DatasetLayoutError(f"{length_mismatch(name or seq_dir.name, len(frames), len(boxes))} ({where})")
    visible = None
    if (seq_dir / "absence.label").is_file():
        visible = read_flags(seq_dir / "absence.label", len(boxes), gt) == 0
    att = seq_dir / "attributes.txt"
    attributes = read_named_flags(att) if att.is_file() else {}
    return Sequence(name or seq_dir.name, frames, boxes, visible=visible, attributes=attributes, dataset=dataset)


def _names(root: Path, split: str) -> list[str]:
    path = split_file(split) if split else None
    if split and path is None:
        raise DatasetLayoutError(f"folder dataset split {split!r} is not a list file; leave it empty for all sequences")
    if path is not None:
        names = read_name_list(path)
        outside = [n for n in names if escapes(n)]
        if outside:
            raise DatasetLayoutError(
                f"{path} names {outside[0]!r}, which is not a folder under {root}: "
                "names are relative paths without '..'"
            )
        missing = [n for n in names if not (root / n).is_dir()]
        if missing:
            raise DatasetLayoutError(f"{path} names sequences missing under {root}: {', '.join(missing[:5])}")
        return names
    names = sorted((p.name for p in root.iterdir() if p.is_dir() and annotation_file(p)), key=natural_key)
    if not names:
        raise DatasetLayoutError(
            f"folder dataset: no <sequence>/groundtruth.txt under {str(root)!r} (see docs/data.md for the layout)"
        )
    return names


def load(root: Path, split: str = "") -> list[Sequence]:
    """The sequences for training: each folder's frame count must equal its annotation's rows."""
    root = Path(root)
    return load_each(_names(root, split), lambda n: load_sequence(root / n, name=n))


def load_benchmark(root: Path, split: str = "") -> list[Sequence]:
    """The sequences for evaluation and ``data check``: frame counts are not enforced (see the module)."""
    root = Path(root)
    return load_each(_names(root, split), lambda n: load_sequence(root / n, exact_length=False, name=n))


def check(root: Path, split: str, sequences: list[Sequence], report: CheckReport) -> None:
    short = [s.name for s in sequences if len(s) < 20 or int(np.sum(s.visible)) < 5]
    if short:
        report.notes.append(
            f"{len(short)} sequences have fewer than 20 frames or 5 visible boxes and are not sampled for "
            f"training pairs with the default data.min_sequence_length / min_visible_frames: {', '.join(short[:5])}"
        )
