"""UAVTrack112 and its long-term subset UAVTrack112_L (Fu et al., SiamAPN).

Layout: ``<root>/data_seq/<seq>/00001.jpg``, ``<root>/anno/<seq>.txt`` (commas or whitespace),
``<root>/att/<seq>.txt`` (13 flags) and, for the 45 long-term sequences, ``<root>/anno_l/<seq>.txt``.
Names contain spaces and hyphens (``air conditioning box1``, ``dark car1-n``; ``-n`` = night).
UAVTrack112_L takes its sequence list and ground truth from ``anno_l/``, as AVTrack (``uavtrack`` key)
and TATrack do. Frames are the folder's images sorted by number.

Attribute columns (SiamAPN's README): FM fast motion, LR low resolution, LT long-term tracking, ARC,
SV, POC, FOC, CM, OV, IV, LI low illumination, VC, SO similar object.
"""

from __future__ import annotations

from pathlib import Path

from bdtrack.data.annotations import read_boxes
from bdtrack.data.benchmarks.common import check_count, list_frames, make_sequence, read_attributes
from bdtrack.data.frames import natural_key
from bdtrack.data.registry import CheckReport, DatasetLayoutError, DatasetSpec, load_each
from bdtrack.data.sequence import Sequence

ATTRIBUTES = ("FM", "LR", "LT", "ARC", "SV", "POC", "FOC", "CM", "OV", "IV", "LI", "VC", "SO")


def _load(root: Path, anno_dir: str, dataset: str) -> list[Sequence]:
    root = Path(root)
    anno = root / anno_dir
    if not anno.is_dir() or not (root / "data_seq").is_dir():
        raise DatasetLayoutError(f"{dataset}: expected {str(anno)!r} and {str(root / 'data_seq')!r} folders")
    files = sorted(anno.glob("*.txt"), key=lambda p: natural_key(p.stem))
    if not files:
        raise DatasetLayoutError(f"{dataset}: no <seq>.txt annotation files in {str(anno)!r}")

    def one(path: Path) -> Sequence:
        name = path.stem
        att = root / "att" / f"{name}.txt"
        attributes = read_attributes(att, ATTRIBUTES, where=dataset) if att.is_file() else {}
        frames = list_frames(root / "data_seq" / name)
        return make_sequence(name, frames, read_boxes(path), dataset, attributes)

    return load_each(files, one)


def load_uavtrack112(root: Path, split: str = "") -> list[Sequence]:
    return _load(root, "anno", "uavtrack112")


def load_uavtrack112_l(root: Path, split: str = "") -> list[Sequence]:
    return _load(root, "anno_l", "uavtrack112_l")


def _check(expected: int, label: str):
    def check(root: Path, split: str, sequences: list[Sequence], report: CheckReport) -> None:
        check_count(report, sequences, expected, label)

    return check


SPECS = (
    DatasetSpec(
        "uavtrack112", load_uavtrack112, "UAVTrack112", ("",), _check(112, "UAVTrack112"), "UAVTrack112 (112 sequences)"
    ),
    DatasetSpec(
        "uavtrack112_l",
        load_uavtrack112_l,
        "UAVTrack112",
        ("",),
        _check(45, "UAVTrack112_L"),
        "UAVTrack112_L (45 long-term sequences, ground truth from anno_l/)",
    ),
)
