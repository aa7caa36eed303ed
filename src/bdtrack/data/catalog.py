"""The one catalogue of datasets, by name: training adapters and benchmark loaders, and the look-ups.

Training adapters register in :data:`bdtrack.data.datasets.TRAIN_DATASETS`, benchmark loaders in
:data:`bdtrack.data.benchmarks.BENCHMARKS`; a family with both views (GOT-10k, LaSOT, ``folder``) has one
reader in ``data/datasets/`` and its benchmark entry on top. Each entry is a
:class:`~bdtrack.data.registry.DatasetSpec`. Both tables are imported here at the top: an adapter that
fails to import makes this module fail to import, never a dataset go missing.
"""

from __future__ import annotations

from pathlib import Path

from bdtrack.data.benchmarks import BENCHMARKS
from bdtrack.data.datasets import TRAIN_DATASETS
from bdtrack.data.registry import DatasetLayoutError, DatasetSpec, resolve_root
from bdtrack.data.sequence import Sequence


def all_datasets() -> dict[str, DatasetSpec]:
    """Training datasets and benchmarks together (benchmarks win on a name clash: ``folder``'s evaluation
    view, which keeps a sequence whose frame count differs from its rows for the check to report)."""
    return {**TRAIN_DATASETS, **BENCHMARKS}


def get_dataset(name: str) -> DatasetSpec:
    specs = all_datasets()
    if name not in specs:
        raise DatasetLayoutError(f"unknown dataset {name!r}; known: {', '.join(sorted(specs))}")
    return specs[name]


def train_spec(name: str) -> DatasetSpec:
    """The adapter the pair sampler uses for ``name``: a training adapter, else a benchmark loader (e.g.
    ``uav123``: benchmark trees in their own layout, such as the synthetic UAV123-layout train split,
    are used for training through the benchmark's loader)."""
    if name in TRAIN_DATASETS:
        return TRAIN_DATASETS[name]
    if name in BENCHMARKS:
        return BENCHMARKS[name]
    known = sorted(set(TRAIN_DATASETS) | set(BENCHMARKS))
    raise DatasetLayoutError(f"unknown training dataset {name!r}; known: {', '.join(known)}")


def load_dataset(name: str, root: str | Path | None = None, split: str | None = None) -> list[Sequence]:
    """The sequences of dataset ``name`` (root: ``root``, else ``$BDTRACK_DATA/<default_dir>``; split:
    ``split``, else the dataset's default)."""
    spec = get_dataset(name)
    return spec.load(resolve_root(spec, root), split if split is not None else spec.splits[0])
