"""GOT-10k validation and test splits (Huang et al., TPAMI 2019), 180 sequences each.

The evaluation view of :mod:`bdtrack.data.datasets.got10k`, which holds the layout, the one reader of a
sequence folder and the rule of both views: a frame is scored (visible) when ``absence.label`` is 0,
``cover.label`` is above 0 and its box is valid, as the official toolkit drops frames of cover 0. The
root is the GOT-10k folder or the split folder itself; the label files are optional (the test split has
none). Test sequences get NaN ground truth after frame 1: they run, and the server scores them.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from bdtrack.data.benchmarks.common import check_count
from bdtrack.data.datasets import got10k
from bdtrack.data.registry import CheckReport, DatasetSpec
from bdtrack.data.sequence import Sequence


def load_got10k_val(root: Path, split: str = "val") -> list[Sequence]:
    return got10k.load_benchmark(root, "val")


def load_got10k_test(root: Path, split: str = "test") -> list[Sequence]:
    return got10k.load_benchmark(root, "test")


def _check(root: Path, split: str, sequences: list[Sequence], report: CheckReport) -> None:
    check_count(report, sequences, 180, "GOT-10k " + (split or "val"))
    withheld = sum(1 for s in sequences if len(s.boxes) > 1 and np.isnan(s.boxes[1:]).all())
    if withheld:
        report.notes.append(
            f"{withheld} sequences have only the first box (ground truth withheld; "
            "the NaN rows after it are counted as invalid rows)"
        )


SPECS = (
    DatasetSpec("got10k_val", load_got10k_val, "GOT-10k", ("val",), _check, "GOT-10k validation split (180)"),
    DatasetSpec(
        "got10k_test",
        load_got10k_test,
        "GOT-10k",
        ("test",),
        _check,
        "GOT-10k test split (180; first box only, scored by the server)",
    ),
)
