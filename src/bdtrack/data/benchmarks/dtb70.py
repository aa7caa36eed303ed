"""DTB70 (Li and Yeung, AAAI 2017): 70 sequences, 15,777 frames, OTB50 layout.

Layout: ``<root>/<Seq>/img/00001.jpg`` (5 digits) and ``<root>/<Seq>/groundtruth_rect.txt``. The absent
target is ``0,0,0,0`` (Car6 frames 274–292); those rows are kept and counted as invalid.

Attributes are not part of the dataset download; they ship with the MATLAB toolkit
(``flyers/drone-tracking``, ``experiments/anno/att/<Seq>.txt``). Copy that folder to ``<root>/att/`` to
score per attribute. Its 11 columns: SV, ARV aspect-ratio variation, OCC, DEF, FCM fast camera motion,
IPR, OPR, OV, BC, SOA similar objects around, and an 11th that the toolkit's ``perfPlot.m`` leaves
unnamed; it is read as MB (motion blur, the DTB70 paper's 11th attribute, not verified here).
"""

from __future__ import annotations

from pathlib import Path

from bdtrack.data.annotations import read_boxes
from bdtrack.data.benchmarks.common import (
    check_official,
    list_frames,
    make_sequence,
    parse_lengths,
    read_attributes,
)
from bdtrack.data.frames import natural_key
from bdtrack.data.registry import CheckReport, DatasetLayoutError, DatasetSpec, load_each
from bdtrack.data.sequence import Sequence

ATTRIBUTES = ("SV", "ARV", "OCC", "DEF", "FCM", "IPR", "OPR", "OV", "BC", "SOA", "MB")

DTB70_LENGTHS: dict[str, int] = parse_lengths(
    """
        Animal1 147, Animal2 149, Animal3 309, Animal4 167, BMX2 160, BMX3 121, BMX4 364, BMX5 277,
        Basketball 427, Car2 74, Car4 217, Car5 84, Car6 381, Car8 319, ChasingDrones 212, Girl1 218,
        Girl2 626, Gull1 120, Gull2 237, Horse1 149, Horse2 126, Kiting 129, ManRunning1 619,
        ManRunning2 260, Motor1 78, Motor2 68, MountainBike1 109, MountainBike5 107, MountainBike6 81,
        Paragliding3 211, Paragliding5 220, RaceCar 80, RaceCar1 249, RcCar3 202, RcCar4 699, RcCar5 330,
        RcCar6 210, RcCar7 287, RcCar8 211, RcCar9 208, SUP2 133, SUP4 295, SUP5 222, Sheep1 391,
        Sheep2 251, SkateBoarding4 201, Skiing1 87, Skiing2 178, SnowBoarding2 117, SnowBoarding4 109,
        SnowBoarding6 100, Soccer1 613, Soccer2 233, SpeedCar2 308, SpeedCar4 164, StreetBasketball1 241,
        StreetBasketball2 114, StreetBasketball3 501, Surfing03 117, Surfing04 158, Surfing06 106,
        Surfing10 165, Surfing12 135, Vaulting 171, Wakeboarding1 77, Wakeboarding2 76, Walking 395,
        Yacht2 239, Yacht4 461, Zebra 177"""
)


def load_dtb70(root: Path, split: str = "") -> list[Sequence]:
    root = Path(root)
    folders = sorted(
        (p for p in root.iterdir() if (p / "groundtruth_rect.txt").is_file()), key=lambda p: natural_key(p.name)
    )
    if not folders:
        raise DatasetLayoutError(f"dtb70: no <Seq>/groundtruth_rect.txt under {str(root)!r}")

    def one(folder: Path) -> Sequence:
        att = root / "att" / f"{folder.name}.txt"
        attributes = read_attributes(att, ATTRIBUTES, where="dtb70") if att.is_file() else {}
        boxes = read_boxes(folder / "groundtruth_rect.txt")
        return make_sequence(folder.name, list_frames(folder / "img"), boxes, "dtb70", attributes)

    return load_each(folders, one)


def _check(root: Path, split: str, sequences: list[Sequence], report: CheckReport) -> None:
    check_official(report, sequences, DTB70_LENGTHS, "DTB70")
    if not any(s.attributes for s in sequences):
        report.notes.append("no attribute files: copy the toolkit's experiments/anno/att/ to <root>/att/")


SPECS = (DatasetSpec("dtb70", load_dtb70, "DTB70", ("",), _check, "DTB70 (70 sequences)"),)
