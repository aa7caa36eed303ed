"""The generic layout for one's own clips: ``<root>/<seq>/groundtruth.txt`` plus the frames.

Frames are the images in ``<seq>/img/`` when that folder exists, else in ``<seq>/``, sorted by their
number. ``groundtruth.txt`` holds one ``x,y,w,h`` per frame (commas, tabs or spaces; NaN or ``0,0,0,0``
where the target is absent). ``groundtruth_rect.txt`` is accepted too. An optional
``<seq>/attributes.txt`` holds ``NAME 0|1`` lines (or ``NAME,1``) for per-attribute scores.
"""

from __future__ import annotations

from pathlib import Path

from bdtrack.data.annotations import AnnotationError, read_boxes
from bdtrack.data.frames import natural_key
from bdtrack.data.registry import DatasetLayoutError, DatasetSpec
from bdtrack.data.sequence import Sequence
from bdtrack.evaluation.benchmarks.common import list_frames, make_sequence

_ANNOTATIONS = ("groundtruth.txt", "groundtruth_rect.txt")


def _annotation(folder: Path) -> Path | None:
    for name in _ANNOTATIONS:
        if (folder / name).is_file():
            return folder / name
    return None


def read_named_flags(path: Path) -> dict[str, bool]:
    """``NAME 0|1`` per line."""
    flags: dict[str, bool] = {}
    for lineno, line in enumerate(path.read_text(encoding="utf-8", errors="replace").splitlines(), 1):
        parts = line.replace(",", " ").split()
        if not parts:
            continue
        if len(parts) != 2 or parts[1] not in ("0", "1"):
            raise AnnotationError(f"{path}:{lineno}: {line.strip()!r} is not 'NAME 0|1'")
        flags[parts[0]] = parts[1] == "1"
    return flags


def load_folder(root: Path, split: str = "") -> list[Sequence]:
    root = Path(root)
    folders = sorted((p for p in root.iterdir() if p.is_dir() and _annotation(p)), key=lambda p: natural_key(p.name))
    if not folders:
        raise DatasetLayoutError(f"folder: no <seq>/groundtruth.txt under {str(root)!r}")
    sequences = []
    for folder in folders:
        images = folder / "img" if (folder / "img").is_dir() else folder
        att = folder / "attributes.txt"
        attributes = read_named_flags(att) if att.is_file() else {}
        sequences.append(
            make_sequence(folder.name, list_frames(images), read_boxes(_annotation(folder)), "folder", attributes)
        )
    return sequences


SPECS = (
    DatasetSpec(
        "folder",
        load_folder,
        "folder",
        ("",),
        None,
        "generic layout: <root>/<seq>/groundtruth.txt with frames in <seq>/ or <seq>/img/",
    ),
)
