"""LaSOT test set, Protocol II (Fan et al., CVPR 2019): 280 sequences.

Layout: ``<root>/<class>/<class>-<n>/img/00000001.jpg``, ``groundtruth.txt`` (comma),
``full_occlusion.txt`` and ``out_of_view.txt`` (one comma-separated 0/1 line each); the class level may
be absent (``<root>/<class>-<n>/``). The test list is ``<root>/testing_set.txt`` when the tree has one,
else the packaged ``specs/lasot_test.txt`` (the 280 names of pytracking's LaSOT loader). Frames flagged
fully occluded or out of view are marked not visible; the metrics treat them as invalid frames.
"""

from __future__ import annotations

from importlib import resources
from pathlib import Path

import numpy as np

from bdtrack.data.annotations import read_boxes
from bdtrack.data.registry import CheckReport, DatasetLayoutError, DatasetSpec, load_each
from bdtrack.data.sequence import Sequence
from bdtrack.evaluation.benchmarks.common import check_count, make_sequence, numbered_frames, read_column


def test_list(root: Path | None = None) -> list[str]:
    """The 280 test sequence names (the tree's own ``testing_set.txt`` first)."""
    own = Path(root) / "testing_set.txt" if root is not None else None
    if own is not None and own.is_file():
        text = own.read_text()
    else:
        text = resources.files("bdtrack.evaluation").joinpath("specs/lasot_test.txt").read_text()
    return [line.strip() for line in text.splitlines() if line.strip() and not line.startswith("#")]


def _folder(root: Path, name: str) -> Path | None:
    for path in (root / name.rsplit("-", 1)[0] / name, root / name):
        if (path / "groundtruth.txt").is_file():
            return path
    return None


def _flags(path: Path, n: int, name: str) -> np.ndarray:
    if not path.is_file():
        return np.zeros(n, dtype=bool)
    values = read_column(path, "lasot_test")
    if len(values) != n:
        raise DatasetLayoutError(f"lasot_test: {path} has {len(values)} flags for {n} frames of {name!r}")
    return values > 0


def load_lasot_test(root: Path, split: str = "test") -> list[Sequence]:
    root = Path(root)
    names = test_list(root)
    found = [(name, folder) for name in names if (folder := _folder(root, name)) is not None]

    def one(entry: tuple[str, Path]) -> Sequence:
        name, folder = entry
        boxes = read_boxes(folder / "groundtruth.txt")
        n = len(boxes)
        hidden = _flags(folder / "full_occlusion.txt", n, name) | _flags(folder / "out_of_view.txt", n, name)
        frames = numbered_frames(folder / "img", 1, n, 8)
        return make_sequence(name, frames, boxes, "lasot_test", visible=~hidden)

    sequences = load_each(found, one)
    if not found:
        raise DatasetLayoutError(
            f"lasot_test: none of the {len(names)} test sequences found under {str(root)!r} "
            "(expected <root>/<class>/<class>-<n>/groundtruth.txt)"
        )
    return sequences


def _check(root: Path, split: str, sequences: list[Sequence], report: CheckReport) -> None:
    check_count(report, sequences, len(test_list(root)), "LaSOT test")


SPECS = (DatasetSpec("lasot_test", load_lasot_test, "LaSOT", ("test",), _check, "LaSOT test set (280 sequences)"),)
