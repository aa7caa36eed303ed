"""What the pair sampler draws from: the sampleable sequences of one dataset, in compact form.

A :class:`PairSource` answers four questions: how many sequences, which frames of sequence ``i`` are
visible, where frame ``j`` is, and what its box is. :class:`SequenceSource` wraps the ``Sequence`` list
of any adapter (or benchmark loader); COCO has its own array-backed source so that ~860 k one-frame
"videos" do not become Python objects in every DataLoader worker.
"""

from __future__ import annotations

import logging
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from bdtrack.data.registry import DatasetLayoutError, DatasetSpec
from bdtrack.data.sequence import Sequence

log = logging.getLogger(__name__)


class PairSource:
    """Base of the sources. Subclasses set ``name`` and ``is_video`` and implement the accessors."""

    name: str = ""
    is_video: bool = True

    def __len__(self) -> int:
        raise NotImplementedError

    def sequence_name(self, i: int) -> str:
        raise NotImplementedError

    def visible(self, i: int) -> np.ndarray:
        raise NotImplementedError

    def frame_path(self, i: int, j: int) -> Path:
        raise NotImplementedError

    def box(self, i: int, j: int) -> np.ndarray:
        raise NotImplementedError


class SequenceSource(PairSource):
    """The sequences of a video dataset that can give a training pair.

    A sequence is kept when it has at least ``min_length`` frames and ``min_visible`` visible boxes
    (pytracking's sampler: more than 2·(1 template + 1 search) = 4 visible frames and at least 20
    frames). Sampling uniformly among the kept ones is the same distribution as pytracking's rejection
    loop.

    Args:
        name: Dataset name, for messages.
        sequences: The adapter's sequences.
        min_length: Fewest frames.
        min_visible: Fewest visible frames.
        is_video: False for still-image datasets: every sequence with a visible first box is kept and
            template and search come from the same frame.
    """

    def __init__(
        self, name: str, sequences: list[Sequence], min_length: int = 20, min_visible: int = 5, is_video: bool = True
    ) -> None:
        self.name = name
        self.is_video = is_video
        if is_video:
            keep = [s for s in sequences if len(s) >= min_length and int(np.sum(s.visible)) >= min_visible]
        else:
            keep = [s for s in sequences if len(s) >= 1 and bool(s.visible[0])]  # type: ignore[index]
        if not keep:
            rule = f"at least {min_length} frames and {min_visible} visible boxes" if is_video else "a valid box"
            raise DatasetLayoutError(f"dataset {name!r}: none of its {len(sequences)} sequences has {rule}")
        self.sequences = keep
        self.dropped = len(sequences) - len(keep)

    def __len__(self) -> int:
        return len(self.sequences)

    def sequence_name(self, i: int) -> str:
        return self.sequences[i].name

    def visible(self, i: int) -> np.ndarray:
        return self.sequences[i].visible  # type: ignore[return-value]

    def frame_path(self, i: int, j: int) -> Path:
        return Path(self.sequences[i].frames[j])

    def box(self, i: int, j: int) -> np.ndarray:
        return self.sequences[i].boxes[j]


class ImageSource(PairSource):
    """Still images with one object box each, held as arrays (COCO). Template and search share the image."""

    is_video = False

    def __init__(self, name: str, files: list[Path], image_index: np.ndarray, boxes: np.ndarray, ids: np.ndarray):
        if len(boxes) == 0:
            raise DatasetLayoutError(f"dataset {name!r} has no usable object box")
        self.name = name
        # One string array instead of a list of Path objects: workers do not copy it page by page.
        self.files = np.asarray([str(f) for f in files])
        self.image_index = np.asarray(image_index, dtype=np.int64)
        self.boxes = np.asarray(boxes, dtype=np.float64).reshape(-1, 4)
        self.ids = np.asarray(ids)
        self._visible = np.ones(1, dtype=bool)

    def __len__(self) -> int:
        return len(self.boxes)

    def sequence_name(self, i: int) -> str:
        return str(self.ids[i])

    def visible(self, i: int) -> np.ndarray:
        return self._visible

    def frame_path(self, i: int, j: int) -> Path:
        return Path(self.files[self.image_index[i]])

    def box(self, i: int, j: int) -> np.ndarray:
        return self.boxes[i]


@dataclass(frozen=True)
class TrainDatasetSpec(DatasetSpec):
    """A training adapter; ``source`` optionally builds a compact :class:`PairSource` directly.

    Attributes:
        source: ``source(root, split) -> PairSource`` (used instead of ``load`` for training).
        is_video: Whether sequences are videos (template and search from different frames).
    """

    source: Callable[[Path, str], PairSource] | None = None
    is_video: bool = True


def source_from_spec(
    spec: DatasetSpec, root: Path, split: str, min_length: int = 20, min_visible: int = 5
) -> PairSource:
    """Loads ``spec`` at ``root`` as a PairSource (training adapters and benchmark loaders alike)."""
    start = time.perf_counter()
    split = split if split else spec.splits[0]
    if isinstance(spec, TrainDatasetSpec) and spec.source is not None:
        source = spec.source(root, split)
    else:
        is_video = spec.is_video if isinstance(spec, TrainDatasetSpec) else True
        source = SequenceSource(spec.name, spec.load(root, split), min_length, min_visible, is_video)
    log.info(
        "dataset %s (%s) at %s: %d sampleable sequences (%d too short or with too few visible boxes), %.1f s",
        spec.name,
        split,
        root,
        len(source),
        getattr(source, "dropped", 0),
        time.perf_counter() - start,
    )
    return source
