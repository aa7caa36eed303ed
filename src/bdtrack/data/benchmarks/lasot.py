"""LaSOT test set, Protocol II (Fan et al., CVPR 2019): 280 sequences.

The evaluation view of :mod:`bdtrack.data.datasets.lasot`, which holds the layout, the test list and the
one rule of both views (every listed sequence present). The split is ``test`` (the tree's own
``testing_set.txt`` when it has one, else the shipped list of 280 names) or a path to a file of names.
Frames flagged fully occluded or out of view are marked not visible; the metrics treat them as invalid
frames.
"""

from __future__ import annotations

from pathlib import Path

from bdtrack.data.benchmarks.common import check_count
from bdtrack.data.datasets import lasot
from bdtrack.data.registry import CheckReport, DatasetSpec
from bdtrack.data.sequence import Sequence


def load_lasot_test(root: Path, split: str = "test") -> list[Sequence]:
    return lasot.load(root, split or "test", dataset="lasot_test")


def _check(root: Path, split: str, sequences: list[Sequence], report: CheckReport) -> None:
    check_count(report, sequences, len(lasot.test_list(root)), "LaSOT test")


SPECS = (DatasetSpec("lasot_test", load_lasot_test, "LaSOT", ("test",), _check, "LaSOT test set (280 sequences)"),)
