"""OTB-100 / OTB-2015 (Wu, Lim and Yang, TPAMI 2015).

Layout: ``<root>/<Seq>/img/0001.jpg`` and ``<root>/<Seq>/groundtruth_rect.txt`` (commas, tabs or
spaces). Special cases follow the benchmark's configuration (as pytracking's table):

* a few sequences start later: BlurCar1 247–988, BlurCar3 3–359, BlurCar4 18–397, David 300–770;
  annotation row i belongs to frame start + i;
* Tiger1 omits its first 5 frames and rows (``initOmit``);
* Jogging and Skating2 hold two targets, ``groundtruth_rect.1.txt`` / ``.2.txt`` → ``Jogging_1`` and
  ``Jogging_2``; Human4 is only scored as ``Human4_2`` from ``groundtruth_rect.2.txt``;
* images are found by number in ``img/`` (or ``jpg/``) whatever their digit count (Board uses 5) or
  extension (KiteSurf is PNG).

A folder not in the table is read as a whole sequence from frame 1. Lengths come from the annotation;
``data check`` compares them with the table's.
"""

from __future__ import annotations

from pathlib import Path

from bdtrack.data.annotations import read_boxes
from bdtrack.data.benchmarks.common import (
    check_official,
    frames_by_number,
    make_sequence,
    parse_table,
)
from bdtrack.data.frames import natural_key
from bdtrack.data.registry import CheckReport, DatasetLayoutError, DatasetSpec, load_each
from bdtrack.data.sequence import Sequence

# name → (first frame, last frame): pytracking's OTB special cases and the OTB configuration's end frames.
OTB100_RANGES: dict[str, tuple[int, int]] = {}
for _name, _span in parse_table(
    """
    Basketball 725, Biker 142, Bird1 408, Bird2 99, BlurBody 334, BlurCar1 247-988, BlurCar2 585,
    BlurCar3 3-359, BlurCar4 18-397, BlurFace 493, BlurOwl 631, Board 698, Bolt 350, Bolt2 293, Box 1161,
    Boy 602, Car1 1020, Car2 913, Car24 3059, Car4 659, CarDark 393, CarScale 252, ClifBar 472, Coke 291,
    Couple 140, Coupon 327, Crossing 120, Crowds 347, Dancer 225, Dancer2 150, David 300-770, David2 537,
    David3 252, Deer 71, Diving 215, Dog 127, Dog1 1350, Doll 3872, DragonBaby 113, Dudek 1145,
    FaceOcc1 892, FaceOcc2 812, Fish 476, FleetFace 707, Football 362, Football1 74, Freeman1 326,
    Freeman3 460, Freeman4 283, Girl 500, Girl2 1500, Gym 767, Human2 1128, Human3 1698, Human4_2 667,
    Human5 713, Human6 792, Human7 250, Human8 128, Human9 305, Ironman 166, Jogging_1 307, Jogging_2 307,
    Jump 122, Jumping 313, KiteSurf 84, Lemming 1336, Liquor 1741, Man 134, Matrix 100, Mhyang 1490,
    MotorRolling 164, MountainBike 228, Panda 1000, RedTeam 1918, Rubik 1997, Shaking 365, Singer1 351,
    Singer2 366, Skater 160, Skater2 435, Skating1 400, Skating2_1 473, Skating2_2 473, Skiing 81,
    Soccer 392, Subway 175, Surfer 376, Suv 945, Sylvester 1345, Tiger1 354, Tiger2 365, Toy 271,
    Trans 124, Trellis 569, Twinnings 472, Vase 271, Walking 412, Walking2 500, Woman 597"""
).items():
    _first, _, _last = _span.rpartition("-")
    OTB100_RANGES[_name] = (int(_first or 1), int(_last))

INIT_OMIT = {"Tiger1": 5}


def official_lengths() -> dict[str, int]:
    return {n: last - first + 1 - INIT_OMIT.get(n, 0) for n, (first, last) in OTB100_RANGES.items()}


def _annotations(folder: Path) -> list[tuple[str, Path]]:
    """(sequence name, annotation file) pairs of one OTB folder."""
    numbered = sorted(folder.glob("groundtruth_rect.*.txt"), key=lambda p: natural_key(p.name))
    if numbered:
        return [(f"{folder.name}_{p.name.split('.')[1]}", p) for p in numbered]
    plain = folder / "groundtruth_rect.txt"
    return [(folder.name, plain)] if plain.is_file() else []


def load_otb100(root: Path, split: str = "") -> list[Sequence]:
    root = Path(root)
    entries = []
    for folder in sorted((p for p in root.iterdir() if p.is_dir()), key=lambda p: natural_key(p.name)):
        image_dir = folder / "img" if (folder / "img").is_dir() else folder / "jpg"
        entries += [(name, anno, image_dir) for name, anno in _annotations(folder)]

    def one(entry: tuple[str, Path, Path]) -> Sequence:
        name, anno, image_dir = entry
        boxes = read_boxes(anno)
        first, _ = OTB100_RANGES.get(name, (1, 0))
        omit = INIT_OMIT.get(name, 0)
        boxes = boxes[omit:]
        frames = frames_by_number(image_dir, first + omit, len(boxes), 4)
        return make_sequence(name, frames, boxes, "otb100")

    sequences = load_each(entries, one)
    if not entries:
        raise DatasetLayoutError(f"otb100: no <Seq>/groundtruth_rect*.txt under {str(root)!r}")
    return sequences


def _check(root: Path, split: str, sequences: list[Sequence], report: CheckReport) -> None:
    check_official(report, sequences, official_lengths(), "OTB100")


SPECS = (DatasetSpec("otb100", load_otb100, "OTB100", ("",), _check, "OTB-100 (100 sequences)"),)
