"""Every dataset the package reads, by name: training sets and benchmarks, and where their roots are.

Training adapters register in :data:`bdtrack.data.datasets.TRAIN_DATASETS`, benchmark loaders in
:data:`bdtrack.evaluation.benchmarks.BENCHMARKS`. Each entry is a :class:`DatasetSpec`. Roots come from
the config, the command line or ``$BDTRACK_DATA/<default_dir>``; never from a generated path file.
"""

from __future__ import annotations

import os
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

from bdtrack.data.sequence import Sequence


class DatasetLayoutError(ValueError):
    """A dataset tree that does not have the expected layout; the message names the path."""


@dataclass
class CheckReport:
    """What ``bdtrack data check`` found in a tree."""

    dataset: str
    root: str
    sequences: int = 0
    frames: int = 0
    invalid_rows: int = 0
    problems: list[str] = field(default_factory=list)
    notes: list[str] = field(default_factory=list)

    @property
    def ok(self) -> bool:
        return not self.problems


@dataclass(frozen=True)
class DatasetSpec:
    """A dataset adapter.

    Attributes:
        name: Registry name (``got10k``, ``uav123``, ...).
        load: ``load(root, split) -> list[Sequence]``; raises DatasetLayoutError on a broken layout.
        default_dir: Folder name under ``$BDTRACK_DATA``.
        splits: Known split names; the first is the default.
        check: Optional extra checks ``check(root, split, sequences, report)`` (e.g. official lengths).
        description: One line for ``--help`` and docs.
        cache_root: The root is a cache the loader fills (it is created when missing).
    """

    name: str
    load: Callable[[Path, str], list[Sequence]]
    default_dir: str
    splits: tuple[str, ...] = ("",)
    check: Callable[[Path, str, list[Sequence], CheckReport], None] | None = None
    description: str = ""
    cache_root: bool = False


def all_datasets() -> dict[str, DatasetSpec]:
    """Training datasets and benchmarks together (benchmarks win on a name clash)."""
    specs: dict[str, DatasetSpec] = {}
    try:
        from bdtrack.data.datasets import TRAIN_DATASETS

        specs.update(TRAIN_DATASETS)
    except ImportError:
        pass
    try:
        from bdtrack.evaluation.benchmarks import BENCHMARKS

        specs.update(BENCHMARKS)
    except ImportError:
        pass
    return specs


def get_dataset(name: str) -> DatasetSpec:
    specs = all_datasets()
    if name not in specs:
        raise DatasetLayoutError(f"unknown dataset {name!r}; known: {', '.join(sorted(specs))}")
    return specs[name]


def resolve_root(spec: DatasetSpec, root: str | Path | None, where: str = "--root") -> Path:
    """The dataset root: ``root`` if given, else ``$BDTRACK_DATA/<default_dir>``."""
    if root:
        path = Path(root).expanduser()
        source = where
    else:
        base = os.environ.get("BDTRACK_DATA")
        if not base:
            raise DatasetLayoutError(
                f"no root given for dataset {spec.name!r}: pass {where} or set BDTRACK_DATA "
                f"(the dataset is then looked for in $BDTRACK_DATA/{spec.default_dir})"
            )
        path = Path(base).expanduser() / spec.default_dir
        source = "BDTRACK_DATA"
    if spec.cache_root and not path.exists():
        path.mkdir(parents=True)
    if not path.is_dir():
        raise DatasetLayoutError(f"root {str(path)!r} of dataset {spec.name!r} (from {source}) is not a folder")
    return path


def load_dataset(name: str, root: str | Path | None = None, split: str | None = None) -> list[Sequence]:
    spec = get_dataset(name)
    return spec.load(resolve_root(spec, root), split if split is not None else spec.splits[0])
