"""UAV123, UAV123@10fps and UAV20L (Mueller et al., ECCV 2016).

Layout (root = the ``UAV123`` folder)::

    anno/UAV123/<seq>.txt             one x,y,w,h per frame, NaN rows where the target is out of view
    anno/UAV123/att/<seq>.txt         one line of 12 flags (SV ARC LR FM FOC POC OV BC IV VC CM SOB)
    anno/UAV20L/<seq>.txt, anno/UAV20L/att/<seq>.txt
    anno/UAV123_10fps/<seq>.txt       (@10fps; att/ assumed to mirror the 30 fps one)
    data_seq/UAV123/<folder>/000001.jpg        (UAV20L reads the same folders)
    data_seq/UAV123_10fps/<folder>/000001.jpg

Sequences are the annotation files that exist. 51 of the 123 UAV123 sequences are consecutive pieces of
19 folders (:data:`UAV123_SPLITS`): their frames start at the piece's official start frame, adjacent
pieces share their boundary frame, and ``uav1_3`` starts at 2473 (frames 2378–2472 belong to no
sequence). A name that is not in the official table is a whole folder of the same name from frame 1;
that is how custom trees in this layout are read (the synthetic benchmark among them). Every sequence
is as long as its annotation file; ``data check`` compares the lengths with the official ones.

Attribute files may carry a 13th column, read as ``MB`` (motion blur). The official files have 12; the
synthetic benchmark writes the 13th so motion-blur subsets can be scored.
"""

from __future__ import annotations

from pathlib import Path

from bdtrack.data.annotations import read_boxes
from bdtrack.data.benchmarks.common import (
    check_official,
    make_sequence,
    numbered_frames,
    parse_lengths,
    read_attributes,
)
from bdtrack.data.frames import natural_key
from bdtrack.data.registry import CheckReport, DatasetLayoutError, DatasetSpec, load_each
from bdtrack.data.sequence import Sequence

ATTRIBUTES = ("SV", "ARC", "LR", "FM", "FOC", "POC", "OV", "BC", "IV", "VC", "CM", "SOB")
EXTRA_ATTRIBUTES = ("MB",)

# folder → pieces (name, first frame, last frame) at 30 fps; the lists of got10k's uav123.json and
# pytracking's uavdataset.py, which agree.
UAV123_SPLITS: dict[str, tuple[tuple[str, int, int], ...]] = {
    "bird1": (("bird1_1", 1, 253), ("bird1_2", 775, 1477), ("bird1_3", 1573, 2437)),
    "car1": (("car1_1", 1, 751), ("car1_2", 751, 1627), ("car1_3", 1627, 2629)),
    "car6": (
        ("car6_1", 1, 487),
        ("car6_2", 487, 1807),
        ("car6_3", 1807, 2953),
        ("car6_4", 2953, 3925),
        ("car6_5", 3925, 4861),
    ),
    "car8": (("car8_1", 1, 1357), ("car8_2", 1357, 2575)),
    "car16": (("car16_1", 1, 415), ("car16_2", 415, 1993)),
    "group1": (("group1_1", 1, 1333), ("group1_2", 1333, 2515), ("group1_3", 2515, 3925), ("group1_4", 3925, 4873)),
    "group2": (("group2_1", 1, 907), ("group2_2", 907, 1771), ("group2_3", 1771, 2683)),
    "group3": (("group3_1", 1, 1567), ("group3_2", 1567, 2827), ("group3_3", 2827, 4369), ("group3_4", 4369, 5527)),
    "person2": (("person2_1", 1, 1189), ("person2_2", 1189, 2623)),
    "person4": (("person4_1", 1, 1501), ("person4_2", 1501, 2743)),
    "person5": (("person5_1", 1, 877), ("person5_2", 877, 2101)),
    "person7": (("person7_1", 1, 1249), ("person7_2", 1249, 2065)),
    "person8": (("person8_1", 1, 1075), ("person8_2", 1075, 1525)),
    "person12": (("person12_1", 1, 601), ("person12_2", 601, 1621)),
    "person14": (("person14_1", 1, 847), ("person14_2", 847, 1813), ("person14_3", 1813, 2923)),
    "person17": (("person17_1", 1, 1501), ("person17_2", 1501, 2347)),
    "person19": (("person19_1", 1, 1243), ("person19_2", 1243, 2791), ("person19_3", 2791, 4357)),
    "truck4": (("truck4_1", 1, 577), ("truck4_2", 577, 1261)),
    "uav1": (("uav1_1", 1, 1555), ("uav1_2", 1555, 2377), ("uav1_3", 2473, 3469)),
}

# The 72 sequences that are a whole folder from frame 1, with their 30 fps lengths.
UAV123_WHOLE: dict[str, int] = parse_lengths(
    """
        bike1 3085, bike2 553, bike3 433, boat1 901, boat2 799, boat3 901, boat4 553, boat5 505, boat6 805,
        boat7 535, boat8 685, boat9 1399, building1 469, building2 577, building3 829, building4 787,
        building5 481, car2 1321, car3 1717, car4 1345, car5 745, car7 1033, car9 1879, car10 1405,
        car11 337, car12 499, car13 415, car14 1327, car15 469, car17 1057, car18 1207, car1_s 1475,
        car2_s 320, car3_s 1300, car4_s 830, person1 799, person3 643, person6 901, person9 661,
        person10 1021, person11 721, person13 883, person15 1339, person16 1147, person18 1393,
        person20 1783, person21 487, person22 199, person23 397, person1_s 1600, person2_s 250,
        person3_s 505, truck1 463, truck2 385, truck3 535, uav2 133, uav3 265, uav4 157, uav5 139,
        uav6 109, uav7 373, uav8 301, wakeboard1 421, wakeboard2 733, wakeboard3 823, wakeboard4 697,
        wakeboard5 1675, wakeboard6 1165, wakeboard7 199, wakeboard8 1543, wakeboard9 355,
        wakeboard10 469"""
)

UAV20L_LENGTHS: dict[str, int] = parse_lengths(
    """
        bike1 3085, bird1 2437, car1 2629, car3 1717, car6 4861, car8 2575, car9 1879, car16 1993,
        group1 4873, group2 2683, group3 5527, person2 2623, person4 2743, person5 2101, person7 2065,
        person14 2923, person17 2347, person19 4357, person20 1783, uav1 3469"""
)


def to_10fps(frame_30: int) -> int:
    """The @10fps frame that holds 30 fps frame ``frame_30`` (every third frame is kept)."""
    return (frame_30 - 1) // 3 + 1


def sequence_table(fps10: bool = False) -> dict[str, tuple[str, int, int]]:
    """Official UAV123 sequence → (folder, first frame, last frame), at 30 fps or @10fps."""
    conv = to_10fps if fps10 else (lambda f: f)
    table: dict[str, tuple[str, int, int]] = {}
    for folder, pieces in UAV123_SPLITS.items():
        for name, first, last in pieces:
            table[name] = (folder, conv(first), conv(last))
    for name, n in UAV123_WHOLE.items():
        table[name] = (name, 1, conv(n))
    return dict(sorted(table.items(), key=lambda kv: natural_key(kv[0])))


def official_lengths(fps10: bool = False) -> dict[str, int]:
    return {name: last - first + 1 for name, (_, first, last) in sequence_table(fps10).items()}


def _load(
    root: Path, subset: str, data_subset: str, table: dict[str, tuple[str, int, int]], dataset: str
) -> list[Sequence]:
    anno = root / "anno" / subset
    data = root / "data_seq" / data_subset
    if not anno.is_dir():
        raise DatasetLayoutError(
            f"{dataset}: {str(anno)!r} is not a folder; expected <root>/anno/{subset}/<seq>.txt and "
            f"<root>/data_seq/{data_subset}/<folder>/000001.jpg with root = the UAV123 folder"
        )
    files = sorted((p for p in anno.glob("*.txt") if p.is_file()), key=lambda p: natural_key(p.stem))
    if not files:
        raise DatasetLayoutError(f"{dataset}: no annotation files <seq>.txt in {str(anno)!r}")

    def one(path: Path) -> Sequence:
        name = path.stem
        boxes = read_boxes(path)
        folder, first, _ = table.get(name, (name, 1, 0))
        frames = numbered_frames(data / folder, first, len(boxes), 6)
        att_path = anno / "att" / f"{name}.txt"
        attributes = read_attributes(att_path, ATTRIBUTES, EXTRA_ATTRIBUTES, dataset) if att_path.is_file() else {}
        return make_sequence(name, frames, boxes, dataset, attributes)

    return load_each(files, one)


def load_uav123(root: Path, split: str = "UAV123") -> list[Sequence]:
    """UAV123 at 30 fps; ``split`` names the subset folder under ``anno/`` and ``data_seq/``."""
    split = split or "UAV123"
    return _load(Path(root), split, split, sequence_table(), "uav123")


def load_uav123_10fps(root: Path, split: str = "UAV123_10fps") -> list[Sequence]:
    split = split or "UAV123_10fps"
    return _load(Path(root), split, split, sequence_table(fps10=True), "uav123_10fps")


def load_uav20l(root: Path, split: str = "UAV20L") -> list[Sequence]:
    """UAV20L: whole folders of ``data_seq/UAV123`` from frame 1."""
    table = {name: (name, 1, n) for name, n in UAV20L_LENGTHS.items()}
    return _load(Path(root), split or "UAV20L", "UAV123", table, "uav20l")


def _attribute_note(report: CheckReport, sequences: list[Sequence]) -> None:
    with_att = [s for s in sequences if s.attributes]
    if len(with_att) < len(sequences):
        report.notes.append(f"{len(sequences) - len(with_att)} sequences have no attribute file att/<seq>.txt")
    if any("MB" in s.attributes for s in with_att):
        report.notes.append("attribute files carry a 13th column, read as MB (motion blur)")


def _check(official: dict[str, int], label: str):
    def check(root: Path, split: str, sequences: list[Sequence], report: CheckReport) -> None:
        check_official(report, sequences, official, label, custom_ok=True)
        _attribute_note(report, sequences)

    return check


SPECS = (
    DatasetSpec(
        "uav123",
        load_uav123,
        "UAV123",
        ("UAV123",),
        _check(official_lengths(), "UAV123"),
        "UAV123 (123 sequences at 30 fps; any UAV123-layout tree)",
    ),
    DatasetSpec(
        "uav123_10fps",
        load_uav123_10fps,
        "UAV123_10fps",
        ("UAV123_10fps",),
        _check(official_lengths(fps10=True), "UAV123@10fps"),
        "UAV123@10fps (123 sequences)",
    ),
    DatasetSpec(
        "uav20l",
        load_uav20l,
        "UAV123",
        ("UAV20L",),
        _check(UAV20L_LENGTHS, "UAV20L"),
        "UAV20L (20 long sequences of the UAV123 release)",
    ),
)
