"""VisDrone-SOT 2018 and 2019 (Zhu et al.).

Layout of one split folder (e.g. ``VisDrone2018-SOT-test-dev``)::

    sequences/<seq>/img0000001.jpg     (7 digits)
    annotations/<seq>.txt              x,y,w,h per frame
    attributes/<seq>_attr.txt          one line of 12 flags: ARC BC CM FM FOC IV LR OV POC SOB SV VC
    initialization/<seq>.txt           first box only (test-challenge, whose annotations are withheld)

Root is either such a split folder or a folder holding ``VisDrone<year>-SOT-<split>``. The "test" split
is the 35-sequence set with released annotations that the UAV papers call VisDrone2018-SOT-test; it is
looked for as ``-test-dev`` (2019 release name) or ``-test``. A sequence with only an initialization box
gets NaN for every later frame: it can be run but not scored.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from bdtrack.data.annotations import read_boxes
from bdtrack.data.benchmarks.common import check_count, list_frames, make_sequence, read_attributes
from bdtrack.data.frames import natural_key
from bdtrack.data.registry import CheckReport, DatasetLayoutError, DatasetSpec, load_each
from bdtrack.data.sequence import Sequence

ATTRIBUTES = ("ARC", "BC", "CM", "FM", "FOC", "IV", "LR", "OV", "POC", "SOB", "SV", "VC")

# Official README of the 2018 toolkit: (sequences, frames) per split.
OFFICIAL_SIZES = {"train": (86, 69941), "val": (11, 7046), "test-challenge": (35, 29367)}

_SPLIT_DIRS = {
    "test": ("test-dev", "test"),
    "test-dev": ("test-dev",),
    "val": ("val",),
    "train": ("train",),
    "test-challenge": ("test-challenge",),
}


def split_folder(root: Path, year: int, split: str) -> Path:
    """The folder holding ``sequences/`` for ``split``."""
    root = Path(root)
    if (root / "sequences").is_dir():
        return root
    if split not in _SPLIT_DIRS:
        raise DatasetLayoutError(f"visdrone{year}: split {split!r} is not one of {', '.join(_SPLIT_DIRS)}")
    tried = []
    for suffix in _SPLIT_DIRS[split]:
        for y in (year, 2019 if year == 2018 else 2018):
            path = root / f"VisDrone{y}-SOT-{suffix}"
            tried.append(path.name)
            if (path / "sequences").is_dir():
                return path
    raise DatasetLayoutError(
        f"visdrone{year}: {str(root)!r} has no sequences/ folder and none of {', '.join(tried)} with one"
    )


def _load(root: Path, split: str, year: int) -> list[Sequence]:
    dataset = f"visdrone{year}"
    base = split_folder(root, year, split)
    seq_dirs = sorted((p for p in (base / "sequences").iterdir() if p.is_dir()), key=lambda p: natural_key(p.name))
    if not seq_dirs:
        raise DatasetLayoutError(f"{dataset}: no sequence folders in {str(base / 'sequences')!r}")

    def one(folder: Path) -> Sequence:
        name = folder.name
        frames = list_frames(folder)
        anno = base / "annotations" / f"{name}.txt"
        init = base / "initialization" / f"{name}.txt"
        if anno.is_file():
            boxes = read_boxes(anno)
        elif init.is_file():
            first = read_boxes(init)[:1]
            boxes = np.vstack([first, np.full((max(len(frames) - 1, 0), 4), np.nan)])
        else:
            raise DatasetLayoutError(f"{dataset}: sequence {name!r} has neither {anno} nor {init}")
        att = base / "attributes" / f"{name}_attr.txt"
        attributes = read_attributes(att, ATTRIBUTES, where=dataset) if att.is_file() else {}
        return make_sequence(name, frames, boxes, dataset, attributes)

    return load_each(seq_dirs, one)


def load_visdrone2018(root: Path, split: str = "test") -> list[Sequence]:
    return _load(root, split or "test", 2018)


def load_visdrone2019(root: Path, split: str = "test-dev") -> list[Sequence]:
    return _load(root, split or "test-dev", 2019)


def _check(root: Path, split: str, sequences: list[Sequence], report: CheckReport) -> None:
    if split in OFFICIAL_SIZES:
        n, frames = OFFICIAL_SIZES[split]
        check_count(report, sequences, n, f"VisDrone-SOT {split}", frames)
    else:
        report.notes.append(f"no official size recorded for split {split!r}; counts not checked")
    withheld = [s.name for s in sequences if len(s.boxes) > 1 and np.isnan(s.boxes[1:]).all()]
    if withheld:
        report.notes.append(f"{len(withheld)} sequences have only an initialization box (ground truth withheld)")


SPECS = (
    DatasetSpec(
        "visdrone2018",
        load_visdrone2018,
        "VisDrone2018-SOT",
        ("test", "val", "train", "test-challenge"),
        _check,
        "VisDrone2018-SOT (test = the 35 annotated test sequences)",
    ),
    DatasetSpec(
        "visdrone2019",
        load_visdrone2019,
        "VisDrone2019-SOT",
        ("test-dev", "val", "train", "test-challenge"),
        _check,
        "VisDrone2019-SOT",
    ),
)
