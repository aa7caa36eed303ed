"""Pieces every benchmark loader shares: frame lists, attribute files, sequence building, length checks."""

from __future__ import annotations

import re
from collections.abc import Iterable, Mapping
from collections.abc import Sequence as Seq
from pathlib import Path

import numpy as np

from bdtrack.data.annotations import AnnotationError
from bdtrack.data.frames import frame_number, list_images, number_order
from bdtrack.data.registry import CheckReport, DatasetLayoutError
from bdtrack.data.sequence import Sequence

_SPLIT = re.compile(r"[,\s;]+")


def parse_table(text: str) -> dict[str, str]:
    """``"name value, name value, ..."`` (line breaks ignored) → ``{name: value}``."""
    pairs = (item.split() for item in text.replace("\n", " ").split(",") if item.strip())
    return {name: value for name, value in pairs}


def parse_lengths(text: str) -> dict[str, int]:
    """``"name n, name n, ..."`` → ``{name: n}``."""
    return {name: int(value) for name, value in parse_table(text).items()}


def list_frames(folder: Path) -> list[Path]:
    """The benchmark rule for a frame folder: its images sorted by frame number (files without a number
    last, ties by name); [] when it does not exist, so ``data check`` and the runner report the sequence."""
    return list_images(folder, order=number_order, missing_ok=True)


def numbered_frames(folder: Path, first: int, count: int, digits: int, ext: str = ".jpg") -> list[Path]:
    """``folder/{i:0{digits}d}{ext}`` for i = first .. first + count − 1, without listing the folder."""
    return [folder / f"{i:0{digits}d}{ext}" for i in range(first, first + count)]


def frames_by_number(folder: Path, first: int, count: int, digits: int = 4) -> list[Path]:
    """Frames numbered first .. first + count − 1 found by listing ``folder`` (any digit count or image
    extension); a number with no file gets a ``{i:0{digits}d}.jpg`` path that does not exist, so that
    ``data check`` and the runner report it."""
    by_number: dict[int, Path] = {}
    for p in list_frames(folder):
        n = frame_number(p)
        if n is not None:
            by_number.setdefault(n, p)
    return [by_number.get(i, folder / f"{i:0{digits}d}.jpg") for i in range(first, first + count)]


def read_attributes(path: Path, names: Seq[str], extra: Seq[str] = (), where: str = "") -> dict[str, bool]:
    """Reads a one-line attribute file of 0/1 flags (commas or whitespace) into ``{name: flag}``.

    Args:
        path: The file.
        names: The dataset's column names, in order.
        extra: Names of optional further columns (e.g. ``MB`` after UAV123's 12).
        where: Dataset name for messages.
    """
    text = path.read_text(encoding="utf-8", errors="replace")
    parts = [p for p in _SPLIT.split(text.strip()) if p]
    try:
        values = [float(p) for p in parts]
    except ValueError:
        raise AnnotationError(f"{where}: attribute file {path} holds {text.strip()[:60]!r}, not 0/1 flags") from None
    allowed = [len(names) + k for k in range(len(extra) + 1)]
    if len(values) not in allowed:
        raise AnnotationError(
            f"{where}: attribute file {path} has {len(values)} columns; expected "
            f"{' or '.join(str(a) for a in allowed)} ({', '.join([*names, *extra])})"
        )
    bad = [v for v in values if v not in (0.0, 1.0)]
    if bad:
        raise AnnotationError(f"{where}: attribute file {path} has value {bad[0]} (flags must be 0 or 1)")
    return {n: bool(v) for n, v in zip([*names, *extra], values, strict=False)}


def make_sequence(
    name: str,
    frames: list[Path],
    boxes: np.ndarray,
    dataset: str,
    attributes: Mapping[str, bool] | None = None,
    visible: np.ndarray | None = None,
) -> Sequence:
    """A :class:`Sequence` whose length is the annotation's: extra frames beyond the last box are dropped
    (OTB-style folders hold more images than annotated frames); fewer frames than boxes are kept as they
    are, and ``data check`` and the runner report them."""
    boxes = np.asarray(boxes, dtype=np.float64).reshape(-1, 4)
    frames = list(frames[: len(boxes)])
    if visible is not None:
        visible = np.asarray(visible, dtype=bool).reshape(-1)
        if len(visible) != len(boxes):
            raise DatasetLayoutError(
                f"{dataset}: sequence {name!r} has {len(visible)} visibility flags for {len(boxes)} boxes"
            )
    return Sequence(
        name=name, frames=frames, boxes=boxes, visible=visible, attributes=dict(attributes or {}), dataset=dataset
    )


def sequence_lengths(sequences: Iterable[Sequence]) -> dict[str, int]:
    return {s.name: len(s.boxes) for s in sequences}


def _first(items: list[str], limit: int, sep: str = ", ") -> str:
    """The first ``limit`` items joined, with `` ...`` when there are more."""
    return sep.join(items[:limit]) + (" ..." if len(items) > limit else "")


def check_official(
    report: CheckReport,
    sequences: list[Sequence],
    official: Mapping[str, int],
    label: str,
    custom_ok: bool = False,
) -> None:
    """Compares annotation lengths with the official ones.

    Args:
        report: Where problems and notes go.
        sequences: What the loader read.
        official: Official sequence name → number of frames.
        label: Dataset label for messages (``UAV123``).
        custom_ok: A tree with none of the official names is a custom tree in this layout: say so in a
            note instead of reporting every official sequence missing.
    """
    have = sequence_lengths(sequences)
    known = [n for n in have if n in official]
    if custom_ok and not known:
        report.notes.append(
            f"none of the {len(have)} sequences has an official {label} name: read as a custom tree in the "
            f"{label} layout (whole folders from frame 1); official lengths not checked"
        )
        return
    wrong = [f"{n} has {have[n]} frames, official {official[n]}" for n in known if have[n] != official[n]]
    if wrong:
        report.problems.append(
            f"{len(wrong)} sequences differ from the official {label} lengths: {_first(wrong, 5, '; ')}"
        )
    missing = [n for n in official if n not in have]
    if missing:
        report.problems.append(
            f"{len(missing)} of the {len(official)} official {label} sequences are missing: {_first(missing, 8)}"
        )
    extra = [n for n in have if n not in official]
    if extra:
        report.notes.append(f"{len(extra)} sequences are not in the official {label} list: {_first(extra, 8)}")
    if not wrong and not missing:
        report.notes.append(
            f"all {len(official)} official {label} sequences present with their official "
            f"lengths ({sum(official.values())} frames)"
        )


def check_count(
    report: CheckReport, sequences: list[Sequence], expected: int, label: str, frames: int | None = None
) -> None:
    """Compares the number of sequences (and optionally the total frames) with the official numbers."""
    n = len(sequences)
    total = sum(len(s.boxes) for s in sequences)
    if n != expected:
        report.problems.append(f"{label} has {expected} sequences officially; this tree has {n}")
    elif frames is not None and total != frames:
        report.problems.append(f"{label} has {frames} frames officially; this tree has {total}")
    else:
        report.notes.append(
            f"{n} sequences as in the official {label}" + (f", {total} frames" if frames is not None else "")
        )
