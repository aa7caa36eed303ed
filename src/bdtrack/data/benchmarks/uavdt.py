"""UAVDT, single-object part (Du et al., ECCV 2018): 50 sequences, 37,084 frames.

Two layouts are read (root = the folder holding them):

* the official release: ``UAV-benchmark-S/<S>/img000001.jpg``,
  ``UAV-benchmark-SOT_v1.0/anno/<S>_gt.txt``, ``UAV-benchmark-SOT_v1.0/anno/att/<S>_att.txt``;
* the re-arranged copy AVTrack and TATrack expect: ``anno/<S>_gt.txt``, ``anno/att/<S>_att.txt``,
  ``sequences/<S>/img000001.jpg``.

Frames are the folder's images sorted by number. Attribute files hold one line of 9 flags, read in the
order two independent third-party scripts agree on: BC background clutter, CM camera motion, OM object
motion, SO small object, IV illumination variation, OB object blur, SV scale variation, LT long-term
tracking, LO large occlusion. (The UAVDT paper lists 8 SOT attributes; a file with 8 columns is read as
BC CM OM SO IV OB SV LO. Neither order could be checked on the real files here.)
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

ATTRIBUTES_9 = ("BC", "CM", "OM", "SO", "IV", "OB", "SV", "LT", "LO")
ATTRIBUTES_8 = ("BC", "CM", "OM", "SO", "IV", "OB", "SV", "LO")

UAVDT_LENGTHS: dict[str, int] = parse_lengths(
    """
        S0101 1784, S0102 350, S0103 1135, S0201 948, S0301 695, S0302 440, S0303 200, S0304 359,
        S0305 706, S0306 295, S0307 414, S0308 319, S0309 214, S0310 118, S0401 501, S0402 561, S0501 232,
        S0601 82, S0602 292, S0701 596, S0801 526, S0901 350, S1001 353, S1101 298, S1201 2534, S1202 329,
        S1301 537, S1302 403, S1303 1112, S1304 519, S1305 1378, S1306 2435, S1307 742, S1308 983,
        S1309 1302, S1310 805, S1311 456, S1312 1919, S1313 2045, S1401 188, S1501 254, S1601 468,
        S1602 838, S1603 2969, S1604 624, S1605 605, S1606 655, S1607 563, S1701 324,
        S1702 329"""
)


def _layout(root: Path) -> tuple[Path, Path, Path]:
    """(annotation folder, attribute folder, image root) of whichever layout ``root`` holds."""
    if (root / "anno").is_dir() and (root / "sequences").is_dir():
        return root / "anno", root / "anno" / "att", root / "sequences"
    official = root / "UAV-benchmark-SOT_v1.0" / "anno"
    if official.is_dir() and (root / "UAV-benchmark-S").is_dir():
        return official, official / "att", root / "UAV-benchmark-S"
    raise DatasetLayoutError(
        f"uavdt: {str(root)!r} holds neither anno/ + sequences/ (AVTrack layout) nor "
        "UAV-benchmark-SOT_v1.0/anno/ + UAV-benchmark-S/ (official release)"
    )


def _flags(path: Path) -> dict[str, bool]:
    text = path.read_text(encoding="utf-8", errors="replace").replace(",", " ").split()
    names = ATTRIBUTES_8 if len(text) == len(ATTRIBUTES_8) else ATTRIBUTES_9
    return read_attributes(path, names, where="uavdt")


def load_uavdt(root: Path, split: str = "") -> list[Sequence]:
    anno, att, images = _layout(Path(root))
    files = sorted(anno.glob("*_gt.txt"), key=lambda p: natural_key(p.name))
    if not files:
        raise DatasetLayoutError(f"uavdt: no <S>_gt.txt annotation files in {str(anno)!r}")

    def one(path: Path) -> Sequence:
        name = path.name[: -len("_gt.txt")]
        att_path = att / f"{name}_att.txt"
        attributes = _flags(att_path) if att_path.is_file() else {}
        return make_sequence(name, list_frames(images / name), read_boxes(path), "uavdt", attributes)

    return load_each(files, one)


def _check(root: Path, split: str, sequences: list[Sequence], report: CheckReport) -> None:
    check_official(report, sequences, UAVDT_LENGTHS, "UAVDT")
    columns = {len(s.attributes) for s in sequences if s.attributes}
    if len(ATTRIBUTES_8) in columns:
        report.notes.append("some attribute files have 8 columns: read as BC CM OM SO IV OB SV LO")
    if not columns:
        report.notes.append("no attribute files anno/att/<S>_att.txt")


SPECS = (DatasetSpec("uavdt", load_uavdt, "UAVDT", ("",), _check, "UAVDT single-object part (50 sequences)"),)
