"""What every dataset loader is and shares: :class:`DatasetSpec`, its layout error, the loop over
sequences, the check report, and where a dataset's root is.

The loaders (``data/datasets/``, ``data/benchmarks/``) import this module; the catalogue of them by name
is :mod:`bdtrack.data.catalog`. Roots come from the config, the command line or
``$BDTRACK_DATA/<default_dir>``; never from a generated path file.
"""

from __future__ import annotations

import contextlib
import contextvars
import os
from collections.abc import Callable, Iterable, Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import TypeVar

from bdtrack.data.sequence import Sequence


class DatasetLayoutError(ValueError):
    """A dataset tree that does not have the expected layout; the message names the path."""


T = TypeVar("T")
_COLLECTED: contextvars.ContextVar[list[str] | None] = contextvars.ContextVar("dataset_problems", default=None)


@contextlib.contextmanager
def collect_problems() -> Iterator[list[str]]:
    """Within it, :func:`load_each` records a sequence that cannot be loaded and goes on with the others
    (``bdtrack data check`` reports every broken sequence of a tree in one run); outside it, loading stops
    at the first."""
    problems: list[str] = []
    token = _COLLECTED.set(problems)
    try:
        yield problems
    finally:
        _COLLECTED.reset(token)


def load_each(items: Iterable[T], load_one: Callable[[T], Sequence]) -> list[Sequence]:
    """``[load_one(item) for item in items]``, the loaders' loop over sequences (see :func:`collect_problems`)."""
    problems = _COLLECTED.get()
    sequences = []
    for item in items:
        try:
            sequences.append(load_one(item))
        except (ValueError, OSError) as err:  # layout, annotation and read errors; they name the file
            if problems is None:
                raise
            problems.append(str(err))
    return sequences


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
