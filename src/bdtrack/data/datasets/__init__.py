"""Training-set adapters by name (the catalogue of every dataset is :mod:`bdtrack.data.catalog`).

Each adapter turns a dataset tree in its published layout into :class:`bdtrack.data.sequence.Sequence`
objects (``load(root, split)``), marks absent or invalid boxes through ``Sequence.visible`` and raises
:class:`bdtrack.data.registry.DatasetLayoutError` naming the file (and line) that is wrong. Layouts and
splits are described in ``docs/data.md``.
"""

from __future__ import annotations

from bdtrack.data.datasets import coco, folder, got10k, lasot, trackingnet
from bdtrack.data.datasets.source import PairSource, TrainDatasetSpec, source_from_spec
from bdtrack.data.registry import DatasetSpec

TRAIN_DATASETS: dict[str, DatasetSpec] = {
    "got10k": TrainDatasetSpec(
        "got10k",
        got10k.load,
        "GOT-10k",
        splits=got10k.SPLITS,
        check=got10k.check,
        description="GOT-10k train/val; vottrain (7086) and votval (1249) splits shipped",
    ),
    "lasot": TrainDatasetSpec(
        "lasot",
        lasot.load,
        "LaSOT",
        splits=lasot.SPLITS,
        check=lasot.check,
        description="LaSOT; train (1120) and test (280) lists shipped",
    ),
    "trackingnet": TrainDatasetSpec(
        "trackingnet",
        trackingnet.load,
        "TrackingNet",
        splits=trackingnet.SPLITS,
        check=trackingnet.check,
        description="TrackingNet TRAIN_0..TRAIN_11 chunks",
    ),
    "coco": TrainDatasetSpec(
        "coco",
        coco.load,
        "COCO",
        splits=coco.SPLITS,
        check=coco.check,
        description="COCO instances json, each object a one-frame video",
        source=coco.source,
        is_video=False,
    ),
    "folder": TrainDatasetSpec(
        "folder",
        folder.load,
        "folder",
        splits=("",),
        check=folder.check,
        description="your own videos: <root>/<seq>/groundtruth.txt and frames",
    ),
}


__all__ = ["TRAIN_DATASETS", "PairSource", "TrainDatasetSpec", "source_from_spec"]
